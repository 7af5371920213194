"""Vectorised numpy CDR codec for the fixed-layout contract messages (Imu, Odometry, NavSatFix).

ROS 2 serialises messages as XCDR1 (little endian: encapsulation header ``00 01 00 00``); a
primitive of size n is aligned to n bytes counted from the end of that 4-byte header. With the
string fields (``frame_id``, ``child_frame_id``) of fixed length, every message of a topic has the
same byte layout, so a whole array of messages is encoded by patching a template (serialised
once by rosbags) and decoded by gathering fields at fixed offsets -- no per-message Python.

Layouts (offsets in bytes from the start of the serialised message):

* header: ``stamp.sec`` int32 @4, ``stamp.nanosec`` uint32 @8, ``frame_id`` uint32 length @12
  (including the NUL), characters @16.
* Imu: 37 float64 from ``o = align8(after frame_id)``: orientation x,y,z,w, orientation_covariance
  [9], angular_velocity [3], angular_velocity_covariance [9], linear_acceleration [3] @o+200,
  linear_acceleration_covariance [9] @o+224.
* Odometry: ``child_frame_id`` at align4; then 85 float64 from align8: pose.position @o,
  orientation @o+24, pose covariance [36] @o+56, twist.linear @o+344, angular @o+368, covariance.
* NavSatFix: status int8 @p, service uint16 @align2(p+1), latitude/longitude/altitude float64
  from align8, position_covariance [9], position_covariance_type uint8.
"""
from __future__ import annotations

import struct
from dataclasses import dataclass
from functools import lru_cache
from typing import Any, cast

import numpy as np
from numpy.lib.stride_tricks import as_strided

from vbi_ros.bag.typestore import IMU, NAVSATFIX, ODOMETRY, get_typestore

CDR_LE_HEADER = b"\x00\x01\x00\x00"
NS_PER_S = 1_000_000_000


def _align(pos: int, n: int) -> int:
    """Align an absolute offset to ``n`` bytes relative to the end of the encapsulation header."""
    return 4 + ((pos - 4 + n - 1) // n) * n


def _after_string(pos: int, nbytes_with_nul: int) -> int:
    """Offset after a CDR string whose uint32 length field is at ``align4(pos)``."""
    return _align(pos, 4) + 4 + nbytes_with_nul


@dataclass(frozen=True)
class Layout:
    """Byte offsets of the fields we read/write, for one combination of string lengths."""

    size: int
    fields: dict[str, tuple[int, str]]  # name -> (offset, numpy dtype string)


def imu_layout(frame_len: int) -> Layout:
    """Layout of a sensor_msgs/msg/Imu whose frame_id has ``frame_len`` characters."""
    o = _align(_after_string(12, frame_len + 1), 8)
    return Layout(
        size=o + 37 * 8,
        fields={
            "sec": (4, "<i4"), "nanosec": (8, "<u4"),
            "orientation_w": (o + 24, "<f8"),
            "acc_x": (o + 200, "<f8"), "acc_y": (o + 208, "<f8"), "acc_z": (o + 216, "<f8"),
        },
    )


def odometry_layout(frame_len: int, child_len: int) -> Layout:
    """Layout of a nav_msgs/msg/Odometry with the given frame_id / child_frame_id lengths."""
    o = _align(_after_string(_after_string(12, frame_len + 1), child_len + 1), 8)
    return Layout(
        size=o + 85 * 8,
        fields={
            "sec": (4, "<i4"), "nanosec": (8, "<u4"),
            "pos_x": (o, "<f8"), "pos_y": (o + 8, "<f8"), "pos_z": (o + 16, "<f8"),
            "twist_x": (o + 344, "<f8"),
        },
    )


def odometry_child_offset(frame_len: int) -> int:
    """Offset of the child_frame_id length field of an Odometry."""
    return _align(_after_string(12, frame_len + 1), 4)


def navsatfix_layout(frame_len: int) -> Layout:
    """Layout of a sensor_msgs/msg/NavSatFix whose frame_id has ``frame_len`` characters."""
    p = _after_string(12, frame_len + 1)
    service = _align(p + 1, 2)
    o = _align(service + 2, 8)
    return Layout(
        size=o + 12 * 8 + 1,
        fields={
            "sec": (4, "<i4"), "nanosec": (8, "<u4"),
            "status": (p, "<i1"), "service": (service, "<u2"),
            "lat": (o, "<f8"), "lon": (o + 8, "<f8"), "alt": (o + 16, "<f8"),
            "cov_type": (o + 96, "<u1"),
        },
    )


# ---------------------------------------------------------------------------------------------
# encoding


def split_stamp(stamp_ns: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(sec int32, nanosec uint32) of non-negative integer nanosecond stamps."""
    stamp_ns = np.asarray(stamp_ns, dtype=np.int64)
    if stamp_ns.size and (stamp_ns.min() < 0 or stamp_ns.max() // NS_PER_S >= 2**31):
        raise ValueError("stamps must be in [0, 2**31) s for builtin_interfaces/Time")
    return (stamp_ns // NS_PER_S).astype(np.int32), (stamp_ns % NS_PER_S).astype(np.uint32)


def patch_template(template: bytes, layout: Layout, columns: dict[str, np.ndarray]) -> np.ndarray:
    """``(n, len(template))`` uint8 rows: the template repeated with ``columns`` written in."""
    if len(template) != layout.size:
        raise AssertionError(f"template is {len(template)} B, layout says {layout.size} B")
    n = len(next(iter(columns.values()))) if columns else 0
    rows = np.empty((n, layout.size), dtype=np.uint8)
    rows[:] = np.frombuffer(template, dtype=np.uint8)
    flat = rows.reshape(-1)
    for name, values in columns.items():
        offset, dtype = layout.fields[name]
        view = np.ndarray(shape=(n,), dtype=np.dtype(dtype), buffer=flat, offset=offset,
                          strides=(layout.size,))
        view[:] = values
    return rows


def _header(store, stamp_ns: int, frame_id: str):
    t = store.types
    sec, nsec = divmod(int(stamp_ns), NS_PER_S)
    return t["std_msgs/msg/Header"](stamp=t["builtin_interfaces/msg/Time"](sec=sec, nanosec=nsec),
                                    frame_id=frame_id)


def imu_message(stamp_ns: int, frame_id: str, acc_xyz=(0.0, 0.0, 0.0), acc_variance: float = 0.0):
    """One rosbags Imu object as the contract specifies (orientation/angular velocity unknown)."""
    store = get_typestore()
    t = store.types
    ori_cov = np.zeros(9)
    ori_cov[0] = -1.0
    av_cov = np.zeros(9)
    av_cov[0] = -1.0
    acc_cov = np.zeros(9)
    acc_cov[[0, 4, 8]] = acc_variance
    return t[IMU](
        header=_header(store, stamp_ns, frame_id),
        orientation=t["geometry_msgs/msg/Quaternion"](x=0.0, y=0.0, z=0.0, w=1.0),
        orientation_covariance=ori_cov,
        angular_velocity=t["geometry_msgs/msg/Vector3"](x=0.0, y=0.0, z=0.0),
        angular_velocity_covariance=av_cov,
        linear_acceleration=t["geometry_msgs/msg/Vector3"](x=float(acc_xyz[0]), y=float(acc_xyz[1]),
                                                           z=float(acc_xyz[2])),
        linear_acceleration_covariance=acc_cov,
    )


def odometry_message(stamp_ns: int, frame_id: str, child_frame_id: str, x_m: float = 0.0,
                     speed_mps: float = 0.0):
    store = get_typestore()
    t = store.types
    pose = t["geometry_msgs/msg/Pose"](
        position=t["geometry_msgs/msg/Point"](x=float(x_m), y=0.0, z=0.0),
        orientation=t["geometry_msgs/msg/Quaternion"](x=0.0, y=0.0, z=0.0, w=1.0))
    twist = t["geometry_msgs/msg/Twist"](
        linear=t["geometry_msgs/msg/Vector3"](x=float(speed_mps), y=0.0, z=0.0),
        angular=t["geometry_msgs/msg/Vector3"](x=0.0, y=0.0, z=0.0))
    return t[ODOMETRY](
        header=_header(store, stamp_ns, frame_id), child_frame_id=child_frame_id,
        pose=t["geometry_msgs/msg/PoseWithCovariance"](pose=pose, covariance=np.zeros(36)),
        twist=t["geometry_msgs/msg/TwistWithCovariance"](twist=twist, covariance=np.zeros(36)))


def navsatfix_message(stamp_ns: int, frame_id: str, lat_deg: float = 0.0, lon_deg: float = 0.0,
                      alt_m: float = 0.0, sigma_m: float = 0.0):
    """A NavSatFix with STATUS_FIX, SERVICE_GPS and a diagonal known covariance (E, N, U)."""
    store = get_typestore()
    t = store.types
    status_cls: Any = t["sensor_msgs/msg/NavSatStatus"]   # generated classes: constants as attributes
    cov = np.zeros(9)
    cov[[0, 4, 8]] = sigma_m**2
    return t[NAVSATFIX](
        header=_header(store, stamp_ns, frame_id),
        status=status_cls(status=status_cls.STATUS_FIX, service=status_cls.SERVICE_GPS),
        latitude=float(lat_deg), longitude=float(lon_deg), altitude=float(alt_m),
        position_covariance=cov,
        position_covariance_type=cast(Any, t[NAVSATFIX]).COVARIANCE_TYPE_DIAGONAL_KNOWN)


@lru_cache(maxsize=64)
def _template(kind: str, frame_id: str, child_or_variance) -> bytes:
    """A serialised message with zero stamp and values (the patching template), cached.

    Written from the layouts above rather than by rosbags, whose typestore costs a command about
    0.1 s to load: the constant fields are what :func:`imu_message`, :func:`odometry_message` and
    :func:`navsatfix_message` put there (the byte-identity tests compare the two).
    """
    frame = frame_id.encode()
    if kind == IMU:
        layout = imu_layout(len(frame))
        o = layout.fields["orientation_w"][0] - 24
        var = float(child_or_variance)
        # orientation w; orientation / angular velocity "unknown" (-1); acceleration variance diagonal
        doubles = {o + 24: 1.0, o + 32: -1.0, o + 128: -1.0, o + 224: var, o + 256: var, o + 288: var}
        buf = _blank(layout.size, frame)
    elif kind == ODOMETRY:
        child = str(child_or_variance).encode()
        layout = odometry_layout(len(frame), len(child))
        doubles = {layout.fields["pos_x"][0] + 48: 1.0}                       # orientation w
        buf = _blank(layout.size, frame)
        _put_string(buf, odometry_child_offset(len(frame)), child)
    else:
        layout = navsatfix_layout(len(frame))
        o = layout.fields["lat"][0]
        var = float(child_or_variance) ** 2
        doubles = {o + 24: var, o + 56: var, o + 88: var}                     # E, N, U variance
        buf = _blank(layout.size, frame)
        buf[layout.fields["status"][0]] = 0                                    # STATUS_FIX
        struct.pack_into("<H", buf, layout.fields["service"][0], 1)           # SERVICE_GPS
        buf[layout.fields["cov_type"][0]] = 2                                  # DIAGONAL_KNOWN
    for offset, value in doubles.items():
        struct.pack_into("<d", buf, offset, value)
    return bytes(buf)


def _blank(size: int, frame: bytes) -> bytearray:
    """``size`` zero bytes with the little-endian CDR header and the header's ``frame_id``."""
    buf = bytearray(size)
    buf[:4] = CDR_LE_HEADER
    _put_string(buf, 12, frame)
    return buf


def _put_string(buf: bytearray, length_at: int, text: bytes) -> None:
    """A CDR string: uint32 length (with the NUL) at ``length_at``, then the characters and NUL."""
    struct.pack_into("<I", buf, length_at, len(text) + 1)
    buf[length_at + 4:length_at + 4 + len(text)] = text


def encode_imu(stamp_ns: np.ndarray, acc_z: np.ndarray, frame_id: str, acc_variance: float,
               acc_x: np.ndarray | None = None, acc_y: np.ndarray | None = None) -> np.ndarray:
    """Serialised Imu messages, one row each, byte-identical to rosbags' ``serialize_cdr``."""
    layout = imu_layout(len(frame_id.encode()))
    template = _template(IMU, frame_id, float(acc_variance))
    sec, nsec = split_stamp(stamp_ns)
    cols = {"sec": sec, "nanosec": nsec, "acc_z": np.asarray(acc_z, dtype=float)}
    if acc_x is not None:
        cols["acc_x"] = acc_x
    if acc_y is not None:
        cols["acc_y"] = acc_y
    return patch_template(template, layout, cols)


def encode_odometry(stamp_ns: np.ndarray, x_m: np.ndarray, speed_mps: np.ndarray, frame_id: str,
                    child_frame_id: str) -> np.ndarray:
    """Serialised Odometry messages (pose.position.x, twist.linear.x), one row each."""
    layout = odometry_layout(len(frame_id.encode()), len(child_frame_id.encode()))
    template = _template(ODOMETRY, frame_id, child_frame_id)
    sec, nsec = split_stamp(stamp_ns)
    return patch_template(template, layout, {"sec": sec, "nanosec": nsec, "pos_x": x_m,
                                             "twist_x": speed_mps})


def encode_navsatfix(stamp_ns: np.ndarray, lat_deg: np.ndarray, lon_deg: np.ndarray,
                     alt_m: np.ndarray, frame_id: str, sigma_m: float) -> np.ndarray:
    """Serialised NavSatFix messages, one row each."""
    layout = navsatfix_layout(len(frame_id.encode()))
    template = _template(NAVSATFIX, frame_id, float(sigma_m))
    sec, nsec = split_stamp(stamp_ns)
    return patch_template(template, layout, {"sec": sec, "nanosec": nsec, "lat": lat_deg,
                                             "lon": lon_deg, "alt": alt_m})


# ---------------------------------------------------------------------------------------------
# decoding


def gather(buf: np.ndarray, base: np.ndarray, rel: int, dtype: str, count: int = 1) -> np.ndarray:
    """Values of ``dtype`` at ``buf[base + rel]`` for every base offset (``count`` consecutive)."""
    dt = np.dtype(dtype)
    k = dt.itemsize * count
    out = byte_rows(buf, base + rel, k).view(dt)
    return out.reshape(-1) if count == 1 else out.reshape(len(base), count)


def byte_rows(buf: np.ndarray, starts: np.ndarray, width: int) -> np.ndarray:
    """``[n, width]`` copy of ``buf[s:s + width]`` for every start (IndexError if out of range).

    Row-indexing a strided window view is several times faster than a 2-D fancy index.
    """
    if width > len(buf):
        raise IndexError(f"{width} bytes requested from a {len(buf)}-byte buffer")
    win = as_strided(buf, shape=(len(buf) - width + 1, width), strides=(buf.strides[0],) * 2,
                     writeable=False)
    return win[starts]


def _strings(buf: np.ndarray, base: np.ndarray, rel: int, nbytes: int
             ) -> tuple[np.ndarray, np.ndarray]:
    """Strings of ``nbytes`` characters at ``base + rel``: (distinct names, index per message)."""
    if nbytes == 0:
        return np.array([""], dtype=object), np.zeros(len(base), dtype=np.intp)
    raw = np.ascontiguousarray(byte_rows(buf, base + rel, nbytes))
    if np.array_equal(raw, np.broadcast_to(raw[0], raw.shape)):  # all the same: skip the sort
        return (np.array([bytes(raw[0]).decode("utf-8", "replace")], dtype=object),
                np.zeros(len(base), dtype=np.intp))
    uniq, inverse = np.unique(raw.view(f"S{nbytes}").reshape(-1), return_inverse=True)
    names = np.array([u.decode("utf-8", "replace") for u in uniq], dtype=object)
    return names, inverse.reshape(-1)


def empty_values(kind: str, n: int) -> dict[str, np.ndarray]:
    """NaN-filled value arrays (keys as :func:`decode_fixed`) for ``n`` messages of ``kind``."""
    f = np.full(n, np.nan)
    if kind == IMU:
        return {"acc_x": f.copy(), "acc_y": f.copy(), "acc_z": f, "frame_id": np.full(n, "", dtype=object)}
    if kind == ODOMETRY:
        return {"pos_x": f.copy(), "twist_x": f, "frame_id": np.full(n, "", dtype=object)}
    return {"lat": f.copy(), "lon": f.copy(), "alt": f, "status": np.zeros(n, dtype=np.int8),
            "frame_id": np.full(n, "", dtype=object)}


def decode_fixed(msgtype: str, buf: np.ndarray, data_off: np.ndarray, data_len: np.ndarray
                 ) -> tuple[np.ndarray, dict[str, np.ndarray], np.ndarray]:
    """Decode many messages of one type lying in ``buf`` at ``data_off`` (lengths ``data_len``).

    Returns ``(stamp_ns, values, ok)``; ``ok[i]`` is False where message i is not little-endian
    CDR of the expected layout (the caller decodes those with rosbags instead). ``frame_id`` is a
    ``str`` when every message has the same one, else an object array. ``values`` keys:
    Imu ``acc_x/acc_y/acc_z/frame_id``; Odometry ``pos_x/twist_x/frame_id``; NavSatFix
    ``lat/lon/alt/status/frame_id``.
    """
    n = len(data_off)
    if n:
        uniform = _decode_uniform(msgtype, buf, data_off, data_len)
        if uniform is not None:
            return uniform
    stamp = np.zeros(n, dtype=np.int64)
    values: dict[str, Any] = empty_values(msgtype, n)   # frame_id may become a str
    ok = np.zeros(n, dtype=bool)
    if n == 0:
        return stamp, values, ok
    data_off = data_off.astype(np.int64)
    data_len = data_len.astype(np.int64)
    cand = data_len >= 16
    head = np.zeros(n, dtype=_CDR_HEAD)
    head[cand] = byte_rows(buf, data_off[cand], 16).view(_CDR_HEAD).reshape(-1)
    cand &= head["encapsulation"] == 0x0001
    flen = head["frame_len"].astype(np.int64) - 1
    cand &= (flen >= 0) & (flen + 17 <= data_len)
    all_stamps = head["sec"].astype(np.int64) * NS_PER_S + head["nanosec"]
    frames: set[str] = set()
    for fl in np.unique(flen[cand]).tolist():
        sel = np.flatnonzero(cand & (flen == fl))
        if msgtype == ODOMETRY:
            coff = odometry_child_offset(fl)
            sel = sel[data_len[sel] >= coff + 4]
            clen = gather(buf, data_off[sel], coff, "<u4").astype(np.int64) - 1
            groups = [(sel[clen == c], odometry_layout(fl, c)) for c in np.unique(clen).tolist()
                      if c >= 0]
        elif msgtype == IMU:
            groups = [(sel, imu_layout(fl))]
        else:
            groups = [(sel, navsatfix_layout(fl))]
        for idx, layout in groups:
            idx = idx[data_len[idx] == layout.size]
            if idx.size == 0:
                continue
            whole = idx.size == n  # the usual case: assign arrays, no scatter
            at = slice(None) if whole else idx
            base = data_off if whole else data_off[idx]
            f = layout.fields
            cols: dict[str, np.ndarray] = {}
            if msgtype == IMU:  # acc x, y, z are contiguous: one gather
                acc = gather(buf, base, f["acc_x"][0], "<f8", 3)
                cols = {"acc_x": acc[:, 0], "acc_y": acc[:, 1], "acc_z": acc[:, 2]}
            elif msgtype == NAVSATFIX:
                pos = gather(buf, base, f["lat"][0], "<f8", 3)
                cols = {"lat": pos[:, 0], "lon": pos[:, 1], "alt": pos[:, 2],
                        "status": gather(buf, base, *f["status"])}
            else:
                cols = {"pos_x": gather(buf, base, *f["pos_x"]),
                        "twist_x": gather(buf, base, *f["twist_x"])}
            names, inverse = _strings(buf, base, 16, fl)
            frames.update(names.tolist())
            if whole:
                stamp = all_stamps
                values.update(cols)
                values["frame_id"] = names[inverse] if len(names) > 1 else None
            else:
                stamp[idx] = all_stamps[idx]
                for name, col in cols.items():
                    values[name][idx] = col
                values["frame_id"][idx] = names[inverse]
            ok[at] = True
    if len(frames) == 1 and ok.all():
        values["frame_id"] = frames.pop()  # one frame for all: a plain str
    elif values["frame_id"] is None:
        values["frame_id"] = np.full(n, next(iter(frames)), dtype=object)
    return stamp, values, ok


_OUT_FIELDS = {IMU: ("acc_x", "acc_y", "acc_z"), ODOMETRY: ("pos_x", "twist_x"),
               NAVSATFIX: ("lat", "lon", "alt", "status")}


def _decode_uniform(msgtype: str, buf: np.ndarray, data_off: np.ndarray, data_len: np.ndarray):
    """Fast path of :func:`decode_fixed` when every message has the layout (and frame ids) of
    the first: one gather of each message's leading bytes, fields read as strided views.
    Returns None when the messages are not uniform (the general path handles them)."""
    o0 = int(data_off[0])
    if int(data_len[0]) < 16 or bytes(buf[o0:o0 + 2]) != b"\x00\x01":
        return None
    fl = int(buf[o0 + 12:o0 + 16].view("<u4")[0]) - 1
    if fl < 0 or 17 + fl > int(data_len[0]):
        return None
    if msgtype == IMU:
        layout = imu_layout(fl)
    elif msgtype == NAVSATFIX:
        layout = navsatfix_layout(fl)
    else:
        coff = odometry_child_offset(fl)
        if coff + 4 > int(data_len[0]):
            return None
        layout = odometry_layout(fl, int(buf[o0 + coff:o0 + coff + 4].view("<u4")[0]) - 1)
    if int(data_len[0]) != layout.size or np.any(data_len != layout.size):
        return None
    names = ["sec", "nanosec", *_OUT_FIELDS[msgtype]]
    width = max(layout.fields[k][0] + np.dtype(layout.fields[k][1]).itemsize for k in names)
    rows = byte_rows(buf, data_off, width)
    first = rows[0]
    if msgtype == ODOMETRY:  # header, frame_id and child_frame_id length must all match
        if not np.array_equal(rows[:, 12:coff + 4], np.broadcast_to(first[12:coff + 4],
                                                                     (len(rows), coff - 8))):
            return None
    elif not np.array_equal(rows[:, 12:16 + fl], np.broadcast_to(first[12:16 + fl],
                                                                  (len(rows), 4 + fl))):
        return None
    if np.any(rows[:, 0] != 0) or np.any(rows[:, 1] != 1):
        return None
    dt = np.dtype({"names": names, "formats": [layout.fields[k][1] for k in names],
                   "offsets": [layout.fields[k][0] for k in names], "itemsize": width})
    view = rows.view(dt).reshape(-1)
    stamp = view["sec"].astype(np.int64) * NS_PER_S + view["nanosec"]
    values: dict[str, object] = {k: np.ascontiguousarray(view[k]) for k in _OUT_FIELDS[msgtype]}
    values["frame_id"] = bytes(first[16:16 + fl]).decode("utf-8", "replace")
    return stamp, values, np.ones(len(rows), dtype=bool)


_CDR_HEAD = np.dtype([("encapsulation", ">u2"), ("options", "<u2"), ("sec", "<i4"),
                      ("nanosec", "<u4"), ("frame_len", "<u4")])  # first 16 bytes of a message


def decode_with_rosbags(msgtype: str, raw: bytes) -> tuple[int, dict[str, object]]:
    """Slow path for one message: rosbags' deserialiser, same keys as :func:`decode_fixed`."""
    msg: Any = get_typestore().deserialize_cdr(raw, msgtype)   # a generated message class
    stamp = int(msg.header.stamp.sec) * NS_PER_S + int(msg.header.stamp.nanosec)
    frame = msg.header.frame_id
    if msgtype == IMU:
        a = msg.linear_acceleration
        return stamp, {"acc_x": a.x, "acc_y": a.y, "acc_z": a.z, "frame_id": frame}
    if msgtype == ODOMETRY:
        return stamp, {"pos_x": msg.pose.pose.position.x, "twist_x": msg.twist.twist.linear.x,
                       "frame_id": frame}
    return stamp, {"lat": msg.latitude, "lon": msg.longitude, "alt": msg.altitude,
                   "status": msg.status.status, "frame_id": frame}
