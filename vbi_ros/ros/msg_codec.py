"""Batch decoding of raw (serialized CDR) messages taken from raw subscriptions (no ROS import).

The same numpy decode as the bag reader (:func:`vbi_ros.bag.cdr.decode_fixed`): the buffers of a
batch are joined into one byte array and every field is gathered at its fixed offset for all
messages at once. Messages the fast path rejects (other endianness, unexpected layout) go through
rosbags' deserialiser one by one (:func:`vbi_ros.bag.cdr.decode_with_rosbags`), so the result never
depends on the path taken.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from vbi_ros.bag import cdr
from vbi_ros.bag.typestore import IMU, NAVSATFIX, ODOMETRY

_MSGTYPE = {"imu": IMU, "odom": ODOMETRY, "truth": ODOMETRY, "gps": NAVSATFIX}
# cdr field name -> contract (bag reader Batch.values) name
_RENAME = {
    IMU: {"acc_z": "acc_z_mps2"},
    ODOMETRY: {"pos_x": "distance_m", "twist_x": "speed_mps"},
    NAVSATFIX: {"lat": "latitude_deg", "lon": "longitude_deg", "alt": "altitude_m", "status": "status"},
}


@dataclass
class Decoded:
    """One topic's batch: ``stamp_ns`` and the bag reader's ``Batch.values`` keys."""

    kind: str
    stamp_ns: np.ndarray
    values: dict[str, np.ndarray] = field(default_factory=dict)
    n_rejected: int = 0     # messages that neither path could decode (dropped, counted)

    def __len__(self) -> int:
        return int(self.stamp_ns.size)


def decode_batch(kind: str, buffers: list[bytes]) -> Decoded:
    """Decode serialized messages of one topic kind ("imu", "odom", "truth", "gps")."""
    msgtype = _MSGTYPE.get(kind)
    if msgtype is None:
        raise ValueError(f"unknown topic kind {kind!r}")
    rename = _RENAME[msgtype]
    n = len(buffers)
    if n == 0:
        return Decoded(kind, np.zeros(0, np.int64), {v: np.zeros(0) for v in rename.values()})
    lengths = np.fromiter((len(b) for b in buffers), dtype=np.int64, count=n)
    offsets = np.zeros(n, dtype=np.int64)
    np.cumsum(lengths[:-1], out=offsets[1:])
    buf = np.frombuffer(b"".join(buffers), dtype=np.uint8)
    stamp, values, ok = cdr.decode_fixed(msgtype, buf, offsets, lengths)
    rejected = 0
    if not ok.all():
        for i in np.flatnonzero(~ok):
            try:
                s, vals = cdr.decode_with_rosbags(msgtype, bytes(buffers[i]))
            except Exception:  # corrupt message: counted and dropped
                rejected += 1
                continue
            stamp[i] = s
            for name, v in vals.items():
                values[name][i] = v
            ok[i] = True
    keep = ok if rejected else slice(None)
    out = {new: np.asarray(values[old])[keep] for old, new in rename.items()}
    return Decoded(kind, np.asarray(stamp, np.int64)[keep], out, rejected)
