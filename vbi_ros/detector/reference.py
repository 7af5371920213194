"""Bridge reference signatures: one small, versioned, pickle-free file per bridge.

File format ``vbi_ros/reference`` version 1: a NumPy ``.npz`` (zip, loaded with
``allow_pickle=False``) holding

=================== ======== ==========================================================
key                 dtype    content
=================== ======== ==========================================================
``meta``            uint8    UTF-8 JSON object (below)
``front_mps2``      float32  S1(x): front axle vertical acceleration, gravity removed
``rear_mps2``       float32  S2(x): rear axle acceleration when the REAR axle was at x
``subtraction_mps2`` float32 D(x) = S1 - S2 (Eq. 12), stored for inspection; must match
``speed_mps``       float32  speed when the front axle was at x
``stamp_ns``        int64    time the front axle was at x (reference pass)
=================== ======== ==========================================================

on the grid ``x = x0_m + i * step_m`` (reference pass odometer metres, front-axle coordinate).
``meta``: ``format`` ("vbi_ros/reference"), ``version`` (1), ``bridge_id``, ``x0_m``,
``step_m``, ``entry_m``/``exit_m`` (odometer metres of the ends on that grid), ``entry_lat``/
``entry_lon``/``exit_lat``/``exit_lon`` (degrees, from that pass's GPS: a straight-line fit of
the fixes' local east/north against odometer within 100 m of the bridge), ``ends_source``
("surveyed" or "estimated:<method>"), ``speed_mps`` (mean over the bridge), ``fs_hz``,
``wheelbase_m``, ``search_m``/``context_m`` (the window is [entry - search - context,
exit + search + context], clipped to the recording), ``vehicle`` (VehicleParams fields),
``created_utc``, ``source_bag``, ``software``; optional ``odometer_scale_error_est`` (that
pass's odometer scale error, from the front/rear lag on the road before the bridge; live
passes are rescaled to the reference's metres before alignment).
"""
from __future__ import annotations

import dataclasses
import datetime as _dt
import json
import zipfile
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from vbi_ros.alignment.gaps import fill_short_gaps
from vbi_ros.dsp.window import DistanceWindow
from vbi_ros.errors import ReferenceFileError
from vbi_ros.geo import EARTH_RADIUS_M, latlon_to_local_m
from vbi_ros.outputs import atomic_output

FORMAT = "vbi_ros/reference"
VERSION = 1
SUFFIX = ".npz"
_ARRAYS = ("front_mps2", "rear_mps2", "subtraction_mps2", "speed_mps", "stamp_ns")
_MAX_BYTES = 64 * 1024 * 1024


@dataclass(frozen=True)
class ReferenceSignature:
    """One bridge's stored signature (satisfies :class:`vbi_ros.dsp.window.ReferenceLike`)."""

    bridge_id: str
    window: DistanceWindow
    entry_m: float
    exit_m: float
    entry_lat: float
    entry_lon: float
    exit_lat: float
    exit_lon: float
    ends_source: str
    speed_mps: float
    meta: dict = field(default_factory=dict)

    @property
    def span_m(self) -> float:
        return self.exit_m - self.entry_m

    @property
    def bridge_length_geo_m(self) -> float:
        e, n = latlon_to_local_m(self.exit_lat, self.exit_lon, self.entry_lat, self.entry_lon)
        return float(np.hypot(e, n))

    def along_cross_m(self, lat_deg, lon_deg) -> tuple[np.ndarray, np.ndarray]:
        """Along-track (from the entry, positive towards the exit) and cross-track metres."""
        e, n = latlon_to_local_m(lat_deg, lon_deg, self.entry_lat, self.entry_lon)
        ue, un = latlon_to_local_m(self.exit_lat, self.exit_lon, self.entry_lat, self.entry_lon)
        norm = float(np.hypot(ue, un))
        if norm <= 0:
            raise ReferenceFileError(f"reference {self.bridge_id}: entry and exit coordinates coincide")
        ue, un = ue / norm, un / norm
        return e * ue + n * un, -e * un + n * ue

    def describe(self) -> str:
        m = self.meta
        w = self.window
        lines = [
            f"bridge_id     {self.bridge_id}",
            f"format        {FORMAT} v{m.get('version', VERSION)}",
            f"ends          entry {self.entry_m:.3f} m, exit {self.exit_m:.3f} m (span {self.span_m:.3f} m), "
            f"{self.ends_source}",
            f"entry lat/lon {self.entry_lat:.7f}, {self.entry_lon:.7f}",
            f"exit lat/lon  {self.exit_lat:.7f}, {self.exit_lon:.7f}",
            f"window        {w.x0_m:.2f} .. {w.x_end_m:.2f} m, step {w.step_m} m, {len(w)} samples",
            f"speed         {self.speed_mps:.2f} m/s over the bridge",
            f"sampling      {m.get('fs_hz', float('nan')):.1f} Hz, wheelbase {m.get('wheelbase_m')} m",
            f"created       {m.get('created_utc', '?')} from {m.get('source_bag', '?')}",
        ]
        if isinstance(m.get("odometer_scale_error_est"), (int, float)):
            lines.append(f"odometer      scale error {100 * m['odometer_scale_error_est']:+.3f} % (from the "
                         f"front/rear lag)")
        return "\n".join(lines)


def fit_geo_at(odom_m: np.ndarray, lat: np.ndarray, lon: np.ndarray, at_m: list[float],
               radius_m: float = 100.0) -> list[tuple[float, float]]:
    """Lat/lon at odometer positions ``at_m`` from a local straight-line fit of GPS fixes."""
    odom_m, lat, lon = (np.asarray(a, float) for a in (odom_m, lat, lon))
    ok = np.isfinite(odom_m) & np.isfinite(lat) & np.isfinite(lon)
    lo, hi = min(at_m) - radius_m, max(at_m) + radius_m
    ok &= (odom_m >= lo) & (odom_m <= hi)
    if np.count_nonzero(ok) < 3 or np.ptp(odom_m[ok]) < 10.0:
        raise ReferenceFileError(
            f"not enough GPS fixes near the bridge to geo-reference its ends "
            f"({int(np.count_nonzero(ok))} fixes within {radius_m:.0f} m)")
    lat0, lon0 = float(lat[ok][0]), float(lon[ok][0])
    e, n = latlon_to_local_m(lat[ok], lon[ok], lat0, lon0)
    A = np.stack([np.ones(np.count_nonzero(ok)), odom_m[ok]], axis=1)
    ce, *_ = np.linalg.lstsq(A, e, rcond=None)
    cn, *_ = np.linalg.lstsq(A, n, rcond=None)
    out = []
    for x in at_m:
        ee, nn = ce[0] + ce[1] * x, cn[0] + cn[1] * x
        la = lat0 + np.rad2deg(nn / EARTH_RADIUS_M)
        lo_ = lon0 + np.rad2deg(ee / (EARTH_RADIUS_M * np.cos(np.deg2rad(lat0))))
        out.append((float(la), float(lo_)))
    return out


def make_reference(grid: DistanceWindow, gps_odom_m, gps_lat, gps_lon, *, bridge_id: str,
                   entry_m: float, exit_m: float, ends_source: str, search_m: float = 30.0,
                   context_m: float = 20.0, meta: dict | None = None) -> ReferenceSignature:
    """Cut the reference window out of a whole gridded pass and geo-reference its ends."""
    if not bridge_id or not isinstance(bridge_id, str):
        raise ReferenceFileError("bridge id must be a non-empty string")
    if not (np.isfinite(entry_m) and np.isfinite(exit_m) and exit_m > entry_m):
        raise ReferenceFileError(f"bridge ends must satisfy entry < exit, got {entry_m!r}, {exit_m!r}")
    if not (grid.x0_m <= entry_m and exit_m <= grid.x_end_m):
        raise ReferenceFileError(
            f"bridge ends {entry_m:.2f}..{exit_m:.2f} m lie outside the recorded pass "
            f"({grid.x0_m:.2f}..{grid.x_end_m:.2f} m of odometer)")
    w = grid.slice_m(entry_m - search_m - context_m, exit_m + search_m + context_m)
    max_fill = max(1, int(round(0.2 / w.step_m)))
    front, lf = fill_short_gaps(w.front_mps2, max_fill)
    rear, lr = fill_short_gaps(w.rear_mps2, max_fill)
    speed, _ = fill_short_gaps(w.speed_mps, max_fill)
    w = DistanceWindow(w.x0_m, w.step_m, w.front_mps2, w.rear_mps2, speed, w.stamp_ns)
    if lf or lr or not np.all(np.isfinite(w.speed_mps)):
        # keep the longest finite stretch that still holds the bridge and 1 m on either side
        finite = np.isfinite(front) & np.isfinite(rear) & np.isfinite(w.speed_mps)
        x = w.x_m
        core = (x >= entry_m - 1.0) & (x <= exit_m + 1.0)
        if not finite[core].all():
            raise ReferenceFileError(
                f"the reference pass has a data gap on or next to bridge {bridge_id} "
                f"(longest {max(lf, lr) * w.step_m:.2f} m); record another pass")
        i_core = np.flatnonzero(core)
        lo = i_core[0]
        while lo > 0 and finite[lo - 1]:
            lo -= 1
        hi = i_core[-1]
        while hi < finite.size - 1 and finite[hi + 1]:
            hi += 1
        w = DistanceWindow(w.x0_m + lo * w.step_m, w.step_m, front[lo:hi + 1], rear[lo:hi + 1],
                           w.speed_mps[lo:hi + 1], w.stamp_ns[lo:hi + 1])
    else:
        w = DistanceWindow(w.x0_m, w.step_m, front, rear, w.speed_mps, w.stamp_ns)
    (elat, elon), (xlat, xlon) = fit_geo_at(gps_odom_m, gps_lat, gps_lon, [entry_m, exit_m])
    # odometer scale of this pass (the alignment's lag measurement on the steady-speed road
    # before the bridge), so that a live pass can be rescaled to this reference's metres
    from vbi_ros.alignment.odometer import odometer_scale_error
    wheelbase = float((meta or {}).get("wheelbase_m", 3.75))
    pre = grid.slice_m(entry_m - search_m - context_m - 100.0, entry_m - 2.0)
    # >= 16 m of road (a snippet's first metres would bias it)
    scale_est = odometer_scale_error(pre, entry_m - 2.0, wheelbase) if len(pre) * grid.step_m >= 16.0 else None
    on = (w.x_m >= entry_m) & (w.x_m <= exit_m)
    speed = float(np.mean(w.speed_mps[on]))
    m = dict(meta or {})
    m.update(format=FORMAT, version=VERSION, bridge_id=bridge_id, search_m=float(search_m),
             context_m=float(context_m))
    m.setdefault("wheelbase_m", wheelbase)  # always stored: a reference without it is refused
    if scale_est is not None:
        m.setdefault("odometer_scale_error_est", scale_est)
    m.setdefault("created_utc", _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds"))
    ref = ReferenceSignature(bridge_id, w, float(entry_m), float(exit_m), elat, elon, xlat, xlon,
                             ends_source, speed, m)
    return ref


def save_reference(ref: ReferenceSignature, path) -> Path:
    """Write ``ref`` as a version-1 ``.npz`` (see module docstring), atomically
    (:func:`vbi_ros.outputs.atomic_output`). The library call makes missing directories; the
    ``reference build`` command refuses a missing ``-o`` directory before any work."""
    path = Path(path)
    w = ref.window
    meta = dict(ref.meta)
    meta.update(format=FORMAT, version=VERSION, bridge_id=ref.bridge_id, x0_m=float(w.x0_m),
                step_m=float(w.step_m), entry_m=float(ref.entry_m), exit_m=float(ref.exit_m),
                entry_lat=ref.entry_lat, entry_lon=ref.entry_lon, exit_lat=ref.exit_lat,
                exit_lon=ref.exit_lon, ends_source=ref.ends_source, speed_mps=float(ref.speed_mps))
    blob = np.frombuffer(json.dumps(meta, sort_keys=True, default=_json_default).encode("utf-8"),
                         dtype=np.uint8)
    front = np.asarray(w.front_mps2, np.float32)
    rear = np.asarray(w.rear_mps2, np.float32)
    path.parent.mkdir(parents=True, exist_ok=True)
    with atomic_output(path, "wb", what="reference") as fh:
        np.savez_compressed(fh, meta=blob, front_mps2=front, rear_mps2=rear,
                            subtraction_mps2=front - rear,
                            speed_mps=np.asarray(w.speed_mps, np.float32),
                            stamp_ns=np.asarray(w.stamp_ns, np.int64))
    return path


def _json_default(o):
    if dataclasses.is_dataclass(o):
        return dataclasses.asdict(o)
    if isinstance(o, (np.floating, np.integer)):
        return o.item()
    if isinstance(o, Path):
        return str(o)
    raise TypeError(f"cannot store {type(o).__name__} in reference metadata")


_MAX_SAMPLES = 5_000_000  # 50 km of window at 1 cm: far beyond any bridge + search + context
_MAX_META_BYTES = 1 << 20


def _read_npz(path: Path, where: str) -> dict[str, np.ndarray]:
    """The reference's arrays, each refused by its declared dtype/shape (``.npy`` header) and
    zip sizes before anything is allocated, and read with a bounded decompression (a small
    file declaring a huge array is refused, not inflated). No pickle is ever loaded."""
    try:
        zf = zipfile.ZipFile(path)
    except (zipfile.BadZipFile, OSError, ValueError, EOFError) as exc:
        raise ReferenceFileError(f"{where}: corrupt, truncated or not a reference file (not an .npz zip "
                                 f"archive: {exc})") from None
    out: dict[str, np.ndarray] = {}
    with zf:
        names = set(zf.namelist())
        missing = [k for k in ("meta",) + _ARRAYS if f"{k}.npy" not in names]
        if missing:
            raise ReferenceFileError(f"{where}: missing array(s) {', '.join(missing)}")
        for key in ("meta",) + _ARRAYS:
            try:
                out[key] = _read_member(zf, key, where)
            except ReferenceFileError:
                raise
            except Exception as exc:  # noqa: BLE001 - zip/zlib/npy-header parsers raise many types
                raise ReferenceFileError(f"{where}: corrupt reference file (array {key!r}: "
                                         f"{type(exc).__name__}: {exc})") from None
    return out


def _read_member(zf: zipfile.ZipFile, key: str, where: str) -> np.ndarray:
    info = zf.getinfo(f"{key}.npy")
    limit = _MAX_META_BYTES if key == "meta" else _MAX_SAMPLES * 8
    if info.file_size > limit + 4096:
        raise ReferenceFileError(f"{where}: array {key!r} declares {info.file_size} bytes "
                                 f"(more than {limit} for a reference): refused")
    with zf.open(info) as fh:
        version = np.lib.format.read_magic(fh)
        if version == (1, 0):
            shape, _fortran, dtype = np.lib.format.read_array_header_1_0(fh, max_header_size=4096)
        elif version == (2, 0):
            shape, _fortran, dtype = np.lib.format.read_array_header_2_0(fh, max_header_size=4096)
        else:
            raise ReferenceFileError(f"{where}: array {key!r} has .npy format {version}")
        if dtype.hasobject or dtype.kind not in "biuf" or len(shape) != 1:
            raise ReferenceFileError(f"{where}: array {key!r} must be a 1-D numeric array, got "
                                     f"dtype {dtype} shape {shape}")
        nbytes = int(shape[0]) * dtype.itemsize
        if nbytes > limit:
            raise ReferenceFileError(f"{where}: array {key!r} declares {shape[0]} samples "
                                     f"({nbytes} bytes, more than {limit} for a reference): refused")
        data = fh.read(nbytes + 1)   # bounded: never more than the declared size
    if len(data) != nbytes:
        raise ReferenceFileError(f"{where}: array {key!r} holds {len(data)} bytes, its header "
                                 f"declares {nbytes} (corrupt reference file)")
    return np.frombuffer(data, dtype=dtype).copy()


def _read_meta(path: Path, where: str) -> tuple[dict, dict]:
    """The file's arrays and its metadata object, with format and version checked."""
    if not path.is_file():
        raise ReferenceFileError(f"{where}: no such reference file")
    if path.stat().st_size > _MAX_BYTES:
        raise ReferenceFileError(f"{where}: {path.stat().st_size} bytes is too large for a reference")
    arrays = _read_npz(path, where)
    try:
        meta = json.loads(arrays["meta"].astype(np.uint8).tobytes().decode("utf-8"))
    except (ValueError, UnicodeDecodeError) as exc:
        raise ReferenceFileError(f"{where}: metadata is not valid JSON ({exc})") from None
    if not isinstance(meta, dict):
        raise ReferenceFileError(f"{where}: metadata must be a JSON object")
    if meta.get("format") != FORMAT:
        raise ReferenceFileError(f"{where}: not a vbi_ros reference (format {meta.get('format')!r})")
    if meta.get("version") != VERSION:
        raise ReferenceFileError(f"{where}: reference format version {meta.get('version')!r} is not "
                                 f"supported (this software reads version {VERSION})")
    return arrays, meta


def _check_arrays(arrays: dict, where: str) -> int:
    """Shapes, dtypes and finiteness of the signal arrays; their common length."""
    n = arrays["front_mps2"].shape
    for k in _ARRAYS:
        a = arrays[k]
        if a.ndim != 1 or a.shape != n:
            raise ReferenceFileError(f"{where}: array {k!r} has shape {a.shape}, expected {n}")
        if k == "stamp_ns":
            if a.dtype.kind not in "iu":
                raise ReferenceFileError(f"{where}: array 'stamp_ns' must be integer, got {a.dtype}")
        elif a.dtype.kind != "f":
            raise ReferenceFileError(f"{where}: array {k!r} must be floating point, got {a.dtype}")
        elif not np.all(np.isfinite(a)):
            raise ReferenceFileError(f"{where}: array {k!r} contains NaN or inf "
                                     f"({int(np.count_nonzero(~np.isfinite(a)))} samples)")
    if n[0] < 2:
        raise ReferenceFileError(f"{where}: reference window has {n[0]} samples")
    if np.any(np.diff(arrays["stamp_ns"].astype(np.int64)) < 0):
        raise ReferenceFileError(f"{where}: array 'stamp_ns' is not non-decreasing")
    return int(n[0])


def load_reference(path) -> ReferenceSignature:
    """Load and validate one reference file; :class:`ReferenceFileError` says what is wrong."""
    path = Path(path)
    where = str(path)
    arrays, meta = _read_meta(path, where)

    def num(key: str, lo: float = -np.inf, hi: float = np.inf) -> float:
        v = meta.get(key)
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not np.isfinite(v) or not (lo <= v <= hi):
            raise ReferenceFileError(f"{where}: metadata field {key!r} must be a finite number in "
                                     f"[{lo}, {hi}], got {v!r}")
        return float(v)

    bridge_id = meta.get("bridge_id")
    if not isinstance(bridge_id, str) or not bridge_id:
        raise ReferenceFileError(f"{where}: metadata field 'bridge_id' must be a non-empty string")
    step = num("step_m", 1e-4, 0.1)
    num("wheelbase_m", 0.5, 20.0)  # the detector refuses a reference of another wheelbase
    x0 = num("x0_m")
    entry, exit_ = num("entry_m"), num("exit_m")
    geo = [num("entry_lat", -90, 90), num("entry_lon", -180, 180), num("exit_lat", -90, 90),
           num("exit_lon", -180, 180)]
    speed = num("speed_mps", 0.0, 100.0)
    ends_source = meta.get("ends_source")
    if not isinstance(ends_source, str):
        raise ReferenceFileError(f"{where}: metadata field 'ends_source' must be a string")
    n_samples = _check_arrays(arrays, where)
    front = arrays["front_mps2"].astype(float)
    rear = arrays["rear_mps2"].astype(float)
    if np.max(np.abs(front - rear - arrays["subtraction_mps2"].astype(float))) > 1e-5:
        raise ReferenceFileError(f"{where}: 'subtraction_mps2' does not equal front - rear")
    x_end = x0 + step * (n_samples - 1)
    if not (x0 <= entry < exit_ <= x_end + 1e-9):
        raise ReferenceFileError(f"{where}: ends entry={entry} / exit={exit_} m are not ordered inside "
                                 f"the window {x0:.3f}..{x_end:.3f} m")
    w = DistanceWindow(x0, step, front, rear, arrays["speed_mps"].astype(float),
                       arrays["stamp_ns"].astype(np.int64))
    ref = ReferenceSignature(bridge_id, w, entry, exit_, *geo, ends_source, speed, meta)
    if ref.bridge_length_geo_m <= 0.0:
        raise ReferenceFileError(f"{where}: entry and exit coordinates coincide")
    return ref


def load_library(paths) -> list[ReferenceSignature]:
    """Load files and/or directories of ``*.npz`` references; bridge ids must be unique."""
    if isinstance(paths, (str, Path)):
        paths = [paths]
    files: list[Path] = []
    for p in map(Path, paths):
        if p.is_dir():
            found = sorted(p.glob(f"*{SUFFIX}"))
            if not found:
                raise ReferenceFileError(f"{p}: reference directory holds no *{SUFFIX} files")
            files.extend(found)
        else:
            files.append(p)
    refs, seen = [], {}
    for f in files:
        r = load_reference(f)
        if r.bridge_id in seen:
            raise ReferenceFileError(f"{f}: bridge id {r.bridge_id!r} also in {seen[r.bridge_id]}")
        seen[r.bridge_id] = f
        refs.append(r)
    return refs
