"""Mutated bags and references for the fuzz test (test_fuzz.py) and bench/bench_fuzz.py.

Seeds: a short drive written by vbi_ros (zstd and uncompressed chunks), by mcap's Writer (lz4
chunks; no chunks at all) and a reference file. A mutation flips, overwrites, inserts, deletes,
truncates or splices bytes, often inside the record/array headers where lengths live. Every
mutated input must be read or refused with BagError / ReferenceFileError, nothing else.
"""
from __future__ import annotations

import tracemalloc
from pathlib import Path

from hypothesis import strategies as st

from vbi_ros.errors import BagError, ReferenceFileError

REPO = Path(__file__).resolve().parents[1]
MEMORY_BOUND_B = 96 << 20   # traced peak per input (the seeds are < 200 kB)


def bag_seeds(directory: Path) -> dict[str, bytes]:
    """name -> bytes of small MCAP files of each layout."""
    import numpy as np
    from mcap.writer import CompressionType, Writer
    from test_bag_io import make_drive

    from vbi_ros.bag import cdr
    from vbi_ros.bag.typestore import IMU, get_typestore
    from vbi_ros.bag.writer import FRONT_IMU_TOPIC, write_drive_bag

    out = {}
    drive = make_drive(duration_s=0.3)
    for comp in ("zstd", None):
        bag = write_drive_bag(drive, directory / f"seed_{comp}")
        out[f"vbi_{comp or 'none'}"] = next(bag.glob("*.mcap")).read_bytes()
    store = get_typestore()
    t = drive.stamp_ns(drive.imu.t_s)[:200]
    rows = cdr.encode_imu(t, np.asarray(drive.imu.acc_front_mps2[:200]) + 9.81, "front_axle", 1e-4)
    for name, kw in (("mcap_lz4", {"compression": CompressionType.LZ4, "chunk_size": 8192}),
                     ("mcap_loose", {"use_chunking": False})):
        p = directory / f"{name}.mcap"
        with open(p, "wb") as fh:
            w = Writer(fh, **kw)
            w.start("ros2", "fuzz seed")
            sid = w.register_schema(IMU, "ros2msg", store.generate_msgdef(IMU)[0].encode())
            cid = w.register_channel(FRONT_IMU_TOPIC, "cdr", sid)
            for i, ti in enumerate(t.tolist()):
                w.add_message(cid, ti, rows[i].tobytes(), ti)
            w.finish()
        out[name] = p.read_bytes()
    return out


def reference_seed() -> bytes:
    return (REPO / "bags" / "references" / "B1.npz").read_bytes()


@st.composite
def mutations(draw, size: int):
    """A list of edits for a buffer of ``size`` bytes (positions biased to the first 2 kB,
    where the MCAP header/schema/channel/chunk headers and the zip/npy headers are)."""
    pos = st.one_of(st.integers(0, max(0, min(size, 2048) - 1)), st.integers(0, max(0, size - 1)))
    edit = st.one_of(
        st.tuples(st.just("flip"), pos, st.integers(0, 7)),
        st.tuples(st.just("set"), pos, st.binary(min_size=1, max_size=8)),
        st.tuples(st.just("u64"), pos, st.sampled_from([0, 1, 2**31, 2**32 - 1, 2**40, 2**63, 2**64 - 1])),
        st.tuples(st.just("insert"), pos, st.binary(min_size=1, max_size=32)),
        st.tuples(st.just("delete"), pos, st.integers(1, 64)),
        st.tuples(st.just("truncate"), pos, st.just(0)),
        st.tuples(st.just("splice"), pos, pos),
    )
    return draw(st.lists(edit, min_size=1, max_size=4))


def apply(data: bytes, edits) -> bytes:
    b = bytearray(data)
    for kind, at, arg in edits:
        at = min(at, max(0, len(b) - 1))
        if kind == "flip" and b:
            b[at] ^= 1 << arg
        elif kind == "set":
            b[at:at + len(arg)] = arg
        elif kind == "u64":
            b[at:at + 8] = int(arg).to_bytes(8, "little")
        elif kind == "insert":
            b[at:at] = arg
        elif kind == "delete":
            del b[at:at + arg]
        elif kind == "truncate":
            del b[at:]
        elif kind == "splice":
            b[at:at] = b[arg:arg + 256]
    return bytes(b)


def read_or_refuse_bag(path: Path) -> str:
    """'read' / 'refused'; anything but BagError propagates. Returns the traced peak too."""
    from vbi_ros.bag.reader import bag_info, read_bag

    try:
        read_bag(path, allow_truncated=True)
        bag_info(path, allow_truncated=True)
        return "read"
    except BagError:
        return "refused"


def read_or_refuse_reference(path: Path) -> str:
    from vbi_ros.detector.reference import load_reference

    try:
        load_reference(path)
        return "read"
    except ReferenceFileError:
        return "refused"


def traced(fn, *args) -> tuple[str, int]:
    """(outcome, traced peak bytes) of ``fn(*args)``."""
    tracemalloc.start()
    try:
        return fn(*args), tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
