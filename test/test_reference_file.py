"""Reference signature files: round trip, validation of bad files, libraries, geo fit."""
from __future__ import annotations

import json

import numpy as np
import pytest

from vbi_ros.detector.reference import (FORMAT, VERSION, fit_geo_at, load_library, load_reference,
                                        make_reference, save_reference)
from vbi_ros.dsp.window import DistanceWindow
from vbi_ros.errors import ReferenceFileError
from vbi_ros.geo import chainage_to_latlon, distance_m


def _grid(n=12000, x0=-5.0, seed=0):
    rng = np.random.default_rng(seed)
    x = x0 + 0.01 * np.arange(n)
    f = rng.normal(0, 0.05, n)
    r = rng.normal(0, 0.05, n)
    return DistanceWindow(x0, 0.01, f, r, np.full(n, 10.0), (1_000_000_000 * x / 10.0).astype(np.int64) + 10**18)


def _gps(x_from=-5.0, x_to=115.0, c0=500.0, offset=0.0, noise=0.3, seed=1):
    rng = np.random.default_rng(seed)
    odo = np.arange(x_from, x_to, 1.0)
    lat, lon = chainage_to_latlon(c0 + odo + offset + rng.normal(0, noise, odo.size), 36.08, 140.11, 60.0)
    return odo, lat, lon


@pytest.fixture()
def ref():
    odo, lat, lon = _gps()
    return make_reference(_grid(), odo, lat, lon, bridge_id="B1", entry_m=40.0, exit_m=70.0,
                          ends_source="surveyed", meta={"fs_hz": 1000.0, "source_bag": "x.mcap"})


def test_round_trip(tmp_path, ref):
    p = save_reference(ref, tmp_path / "b1.npz")
    back = load_reference(p)
    assert back.bridge_id == "B1" and back.ends_source == "surveyed"
    assert (back.entry_m, back.exit_m, back.span_m) == (40.0, 70.0, 30.0)
    w, w0 = back.window, ref.window
    assert w.x0_m == pytest.approx(w0.x0_m) and w.step_m == w0.step_m and len(w) == len(w0)
    assert np.allclose(w.front_mps2, w0.front_mps2, atol=1e-7)      # float32 storage
    assert np.array_equal(w.stamp_ns, w0.stamp_ns)
    assert (back.entry_lat, back.entry_lon, back.exit_lat) == (ref.entry_lat, ref.entry_lon, ref.exit_lat)
    assert back.meta["format"] == FORMAT and back.meta["version"] == VERSION
    assert back.meta["fs_hz"] == 1000.0 and back.meta["source_bag"] == "x.mcap"
    # the window is cut to entry - search - context .. exit + search + context (50 m each side)
    assert w.x0_m == pytest.approx(-5.0) and w.x_end_m == pytest.approx(114.99)
    assert p.stat().st_size < 200_000
    assert "B1" in back.describe()


def test_window_cut_to_search_plus_context():
    g = _grid(n=40000, x0=-100.0)
    odo, lat, lon = _gps(-100, 300)
    r = make_reference(g, odo, lat, lon, bridge_id="B", entry_m=100.0, exit_m=130.0, ends_source="surveyed",
                       search_m=25.0, context_m=10.0)
    assert r.window.x0_m == pytest.approx(65.0) and r.window.x_end_m == pytest.approx(165.0)


def test_geo_fit_of_the_ends():
    """Ends' lat/lon from a straight-line fit of noisy fixes: well under the 0.3 m noise."""
    odo, lat, lon = _gps(noise=0.3)
    (la, lo), (lb, lob) = fit_geo_at(odo, lat, lon, [40.0, 70.0])
    ta, tb = chainage_to_latlon(np.array([540.0, 570.0]), 36.08, 140.11, 60.0)
    assert distance_m(la, lo, ta[0], tb[0]) < 0.15
    assert distance_m(lb, lob, ta[1], tb[1]) < 0.15
    with pytest.raises(ReferenceFileError, match="GPS"):
        fit_geo_at(odo[:2], lat[:2], lon[:2], [40.0, 70.0])


def test_along_and_cross_track(ref):
    lat, lon = chainage_to_latlon(np.array([540.0 - 12.0, 555.0]), 36.08, 140.11, 60.0)
    along, cross = ref.along_cross_m(lat, lon)
    assert along == pytest.approx([-12.0, 15.0], abs=0.2)
    assert np.all(np.abs(cross) < 0.2)


def test_reference_with_gap_on_the_bridge_is_refused():
    g = _grid()
    f = g.front_mps2.copy()
    f[5000:5100] = np.nan                     # 1 m gap at 45 m, on the bridge
    g = DistanceWindow(g.x0_m, g.step_m, f, g.rear_mps2, g.speed_mps, g.stamp_ns)
    odo, lat, lon = _gps()
    with pytest.raises(ReferenceFileError, match="gap"):
        make_reference(g, odo, lat, lon, bridge_id="B", entry_m=40.0, exit_m=70.0, ends_source="surveyed")


def test_ends_outside_the_pass_are_refused():
    odo, lat, lon = _gps()
    with pytest.raises(ReferenceFileError, match="outside"):
        make_reference(_grid(), odo, lat, lon, bridge_id="B", entry_m=100.0, exit_m=130.0, ends_source="surveyed")
    with pytest.raises(ReferenceFileError, match="entry < exit"):
        make_reference(_grid(), odo, lat, lon, bridge_id="B", entry_m=70.0, exit_m=40.0, ends_source="surveyed")


def _rewrite(path, out, *, meta_update=None, arrays_update=None, drop=None):
    with np.load(path, allow_pickle=False) as z:
        d = {k: z[k] for k in z.files}
    meta = json.loads(d["meta"].tobytes().decode())
    meta.update(meta_update or {})
    d["meta"] = np.frombuffer(json.dumps(meta).encode(), np.uint8)
    d.update(arrays_update or {})
    for k in drop or ():
        d.pop(k)
    np.savez(out, **d)
    return out


@pytest.mark.parametrize("case,match", [
    ("version", "version 2 is not supported"),
    ("format", "not a vbi_ros reference"),
    ("nan", "NaN or inf"),
    ("missing", "missing array"),
    ("ends", "not ordered inside"),
    ("latitude", "entry_lat"),
    ("shape", "shape"),
    ("subtraction", "does not equal"),
    ("bridge_id", "bridge_id"),
])
def test_invalid_content_is_a_clear_error(tmp_path, ref, case, match):
    p = save_reference(ref, tmp_path / "ok.npz")
    out = tmp_path / "bad.npz"
    f = np.asarray(ref.window.front_mps2, np.float32).copy()
    if case == "version":
        _rewrite(p, out, meta_update={"version": 2})
    elif case == "format":
        _rewrite(p, out, meta_update={"format": "something/else"})
    elif case == "nan":
        f[10] = np.nan
        _rewrite(p, out, arrays_update={"front_mps2": f, "subtraction_mps2": f - ref.window.rear_mps2.astype(np.float32)})
    elif case == "missing":
        _rewrite(p, out, drop=["rear_mps2"])
    elif case == "ends":
        _rewrite(p, out, meta_update={"entry_m": 80.0})
    elif case == "latitude":
        _rewrite(p, out, meta_update={"entry_lat": 123.0})
    elif case == "shape":
        _rewrite(p, out, arrays_update={"speed_mps": np.ones(5, np.float32)})
    elif case == "subtraction":
        _rewrite(p, out, arrays_update={"subtraction_mps2": f})
    elif case == "bridge_id":
        _rewrite(p, out, meta_update={"bridge_id": 7})
    with pytest.raises(ReferenceFileError, match=match):
        load_reference(out)


def test_corrupt_truncated_pickled_and_missing_files(tmp_path, ref):
    p = save_reference(ref, tmp_path / "ok.npz")
    raw = p.read_bytes()
    (tmp_path / "trunc.npz").write_bytes(raw[: len(raw) // 2])
    with pytest.raises(ReferenceFileError, match="corrupt|truncated|unreadable"):
        load_reference(tmp_path / "trunc.npz")
    garbage = bytearray(raw)
    garbage[len(raw) // 3: len(raw) // 3 + 200] = b"\x00" * 200
    (tmp_path / "garbage.npz").write_bytes(bytes(garbage))
    with pytest.raises(ReferenceFileError):
        load_reference(tmp_path / "garbage.npz")
    (tmp_path / "text.npz").write_text("hello")
    with pytest.raises(ReferenceFileError):
        load_reference(tmp_path / "text.npz")
    # an object array would need pickle: refused, never unpickled
    np.savez(tmp_path / "pickle.npz", meta=np.array([{"a": 1}], dtype=object), front_mps2=np.zeros(3))
    with pytest.raises(ReferenceFileError, match="pickle|unreadable|corrupt"):
        load_reference(tmp_path / "pickle.npz")
    with pytest.raises(ReferenceFileError, match="no such"):
        load_reference(tmp_path / "nope.npz")
    # meta that is not JSON
    with np.load(p) as z:
        d = {k: z[k] for k in z.files}
    d["meta"] = np.frombuffer(b"{not json", np.uint8)
    np.savez(tmp_path / "badmeta.npz", **d)
    with pytest.raises(ReferenceFileError, match="JSON"):
        load_reference(tmp_path / "badmeta.npz")


def test_library_directory_and_duplicates(tmp_path, ref):
    lib = tmp_path / "lib"
    save_reference(ref, lib / "b1.npz")
    odo, lat, lon = _gps(c0=2000.0)
    other = make_reference(_grid(seed=3), odo, lat, lon, bridge_id="B2", entry_m=30.0, exit_m=50.0,
                           ends_source="estimated:maxmin")
    save_reference(other, lib / "b2.npz")
    refs = load_library([lib])
    assert [r.bridge_id for r in refs] == ["B1", "B2"]
    assert refs[1].ends_source == "estimated:maxmin"
    save_reference(ref, tmp_path / "dup.npz")
    with pytest.raises(ReferenceFileError, match="also in"):
        load_library([lib, tmp_path / "dup.npz"])
    (tmp_path / "empty").mkdir()
    with pytest.raises(ReferenceFileError, match="no \\*.npz"):
        load_library(tmp_path / "empty")
