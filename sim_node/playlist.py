"""A drive as a time-ordered list of serialized messages, re-stamped for live playback (no ROS).

sim_node publishes the very CDR bytes the bag writer produced, so a live run and its bag are
byte-identical apart from the header stamps, which are shifted to the playback's ``t0``: every
contract message starts with ``std_msgs/Header`` whose ``stamp`` (int32 sec, uint32 nanosec)
follows the 4-byte CDR encapsulation header, i.e. bytes 4..12 of the buffer.
"""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Iterator, Sequence

import numpy as np

from vbi_ros.errors import BagError

STAMP_OFFSET = 4            # after the CDR encapsulation header
CDR_LE = b"\x00\x01"


@dataclass
class TopicTrack:
    """One topic's messages: stamps and equal-or-ragged payloads."""

    topic: str                      # bag name, e.g. "/vehicle/front_axle/imu"
    type_name: str
    stamp_ns: np.ndarray            # int64, original header stamps
    payloads: "Sequence[bytes]"     # list, or a lazy encoder (sim_node.source.LazyRows)


@dataclass
class Playlist:
    """All topics of a drive merged by stamp."""

    tracks: list[TopicTrack]
    order_track: np.ndarray         # int32 index into tracks, time ordered
    order_index: np.ndarray         # int64 index into that track's messages
    order_stamp_ns: np.ndarray      # int64 original stamps in that order

    @property
    def t_first_ns(self) -> int:
        return int(self.order_stamp_ns[0])

    @property
    def duration_ns(self) -> int:
        return int(self.order_stamp_ns[-1] - self.order_stamp_ns[0])

    def __len__(self) -> int:
        return int(self.order_stamp_ns.size)

    def batches(self, start: int, stop: int) -> Iterator[tuple[int, list[int]]]:
        """Group messages ``start:stop`` of the merged order by track: ``(track, indices)``."""
        tr = self.order_track[start:stop]
        ix = self.order_index[start:stop]
        for t in np.unique(tr):
            yield int(t), ix[tr == t].tolist()


def header_stamp_ns(buf: bytes) -> int:
    """Stamp of a serialized message whose first field is a std_msgs/Header."""
    if buf[:2] != CDR_LE:
        raise BagError("only little-endian CDR messages can be played back")
    sec = int.from_bytes(buf[4:8], "little", signed=True)
    nsec = int.from_bytes(buf[8:12], "little", signed=False)
    return sec * 1_000_000_000 + nsec


def restamp(buf: bytes, stamp_ns: int) -> bytes:
    """The same message with its header stamp replaced (exact integer nanoseconds)."""
    sec, nsec = divmod(int(stamp_ns), 1_000_000_000)
    return b"".join((buf[:4], int(sec).to_bytes(4, "little", signed=True),
                     int(nsec).to_bytes(4, "little", signed=False), buf[12:]))


def load_bag(path: str | Path, topics: list[str] | None = None) -> Playlist:
    """Read a rosbag2 MCAP (directory or bare ``.mcap``) into a playlist of its raw messages."""
    from mcap.reader import make_reader

    path = Path(path)
    if path.is_dir():
        files = sorted(path.glob("*.mcap"))
        if not files:
            raise BagError(f"{path}: no .mcap file in the bag directory")
    elif path.is_file():
        files = [path]
    else:
        raise BagError(f"{path}: no such bag")
    per_topic: dict[str, tuple[str, list[int], list[bytes]]] = {}
    try:
        for file in files:
            with open(file, "rb") as stream:
                reader = make_reader(stream)
                for schema, channel, message in reader.iter_messages(topics=topics):
                    entry = per_topic.setdefault(channel.topic, (schema.name if schema else "", [], []))
                    entry[1].append(header_stamp_ns(message.data))
                    entry[2].append(bytes(message.data))
    except BagError:
        raise
    except Exception as exc:  # mcap raises several types for corrupt/truncated files
        raise BagError(f"{path}: cannot read MCAP ({type(exc).__name__}: {exc})") from exc
    if not per_topic:
        raise BagError(f"{path}: no messages" + (f" on topics {topics}" if topics else ""))
    tracks = [TopicTrack(t, ty, np.asarray(st, np.int64), pl) for t, (ty, st, pl) in sorted(per_topic.items())]
    return merge_tracks(tracks)


def merge_tracks(tracks: list[TopicTrack]) -> Playlist:
    stamps = np.concatenate([t.stamp_ns for t in tracks])
    track = np.concatenate([np.full(t.stamp_ns.size, i, np.int32) for i, t in enumerate(tracks)])
    index = np.concatenate([np.arange(t.stamp_ns.size, dtype=np.int64) for t in tracks])
    order = np.lexsort((index, track, stamps))
    return Playlist(tracks, track[order], index[order], stamps[order])
