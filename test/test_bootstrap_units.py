"""Bootstrap building blocks: the inventory's GeoJSON rules, the robust consensus, pass geometry.

The end-to-end bootstrap on simulated passes (and detection against its references) is
test_bootstrap_quick.py.
"""
from __future__ import annotations

import json
import math
import subprocess
import sys
from types import SimpleNamespace

import numpy as np
import pytest

from vbi_ros.bootstrap.consensus import (
    PassInFrame,
    consensus_ends,
    densest_cluster,
    robust_center,
)
from vbi_ros.bootstrap.inventory import InventoryError, load_inventory, parse_inventory
from vbi_ros.bootstrap.passes import BootstrapConfig, pass_geometry
from vbi_ros.geo import chainage_to_latlon

LAT0, LON0 = 36.08, 140.11


def _line(bid, a, b, north=0.0, **props):
    def pt(c):
        lat, lon = chainage_to_latlon(c, LAT0, LON0)
        return [float(lon), float(lat) + north / 111_320.0]
    return {"type": "Feature", "properties": {"bridge_id": bid, **props},
            "geometry": {"type": "LineString", "coordinates": [pt(a), pt(b)]}}


def _fc(*feats):
    return {"type": "FeatureCollection", "features": list(feats)}


def test_inventory_linestring_point_and_lengths():
    lat, lon = chainage_to_latlon(100.0, LAT0, LON0)
    inv = parse_inventory(_fc(_line("B1", 0.0, 30.0, name="river"),
                              {"type": "Feature", "properties": {"bridge_id": 7, "span_m": 20},
                               "geometry": {"type": "Point", "coordinates": [float(lon), float(lat)]}},
                              {"type": "Feature", "properties": {"bridge_id": "X"},
                               "geometry": {"type": "Polygon", "coordinates": []}}))
    b1, b7 = inv.bridges
    assert (b1.bridge_id, b1.name, b7.bridge_id) == ("B1", "river", "7")
    assert b1.length_m() == pytest.approx(30.0, abs=0.01)      # from the coordinates
    assert b7.is_point and b7.length_m() == 20.0
    assert inv.skipped == 1


@pytest.mark.parametrize("doc, needle", [
    ({"type": "Topology"}, "not GeoJSON"),
    (_fc({"type": "Feature", "properties": {"bridge_id": "A"}, "geometry": {"type": "Polygon", "coordinates": []}}),
     "no LineString or Point"),
    (_fc(_line("A", 0, 10), _line("A", 50, 60)), "duplicate bridge_id 'A'"),
    (_fc({"type": "Feature", "properties": {"bridge_id": "A"},
          "geometry": {"type": "LineString", "coordinates": [[140.1, 36.0], [190.0, 36.0]]}}), "outside [-180, 180]"),
    (_fc({"type": "Feature", "properties": {"bridge_id": "A"},
          "geometry": {"type": "LineString", "coordinates": [[36.0, 140.1], [36.0, 140.2]]}}), "outside [-180, 180]"),
    (_fc({"type": "Feature", "properties": {"bridge_id": "A"},
          "geometry": {"type": "Point", "coordinates": [140.1, 36.0]}}), "Point without span_m"),
    (_fc({"type": "Feature", "properties": {}, "geometry": {"type": "Point", "coordinates": [140.1, 36.0]}}),
     "no 'bridge_id'"),
])
def test_inventory_bad_input_names_the_problem(doc, needle):
    with pytest.raises(InventoryError) as exc:
        parse_inventory(doc)
    assert needle in str(exc.value) and "\n" not in str(exc.value)


def test_inventory_file_not_json(tmp_path):
    p = tmp_path / "b.geojson"
    p.write_text("<osm>not json</osm>")
    with pytest.raises(InventoryError, match="not GeoJSON"):
        load_inventory(p)


def test_cli_bad_inventory_exits_2_with_one_line(tmp_path):
    p = tmp_path / "dup.geojson"
    p.write_text(json.dumps(_fc(_line("A", 0, 10), _line("A", 50, 60))))
    r = subprocess.run([sys.executable, "-m", "vbi_ros.cli", "reference", "bootstrap", "--inventory", str(p),
                        str(tmp_path), "-o", str(tmp_path / "refs")], check=False, capture_output=True, text=True, timeout=120)
    assert r.returncode == 2
    lines = [ln for ln in r.stderr.splitlines() if ln.strip()]
    assert len(lines) == 1 and "duplicate bridge_id" in lines[0] and "Traceback" not in r.stderr
    assert not (tmp_path / "refs").exists()


def test_robust_center_one_bad_pass_cannot_move_it():
    cfg = BootstrapConfig()
    good = [10.00, 10.01, 9.99, 10.02, 9.98, 10.00]
    med, _, keep = robust_center(good + [13.5], cfg)
    assert med == pytest.approx(10.0, abs=0.005) and not keep[-1] and keep[:-1].all()
    med2, _, _ = robust_center(good + [1e6], cfg)
    assert med2 == pytest.approx(med, abs=1e-12)      # how bad it is does not matter


def test_densest_cluster_finds_the_agreeing_minority():
    # 3 passes agree, the other 4 are metres off in different directions
    v, n = densest_cluster([0.01, 4.4, -2.0, 0.03, 6.1, 0.02, 2.2], 0.1)
    assert n == 3 and v == pytest.approx(0.02)


def _rec(key, e, x, link="fingerprint", span=None):
    return PassInFrame(key, "bus", 12.0, (x - e) if span is None else span, link=link, entry_ref_m=e, exit_ref_m=x,
                       own_mid_m=0.5 * (e + x), own_entry_m=e, own_exit_m=x, ends_from="kinks")


def test_consensus_linked_rejects_an_outlier_and_states_uncertainty():
    rng = np.random.default_rng(1)
    e0, x0 = 50.0, 80.0
    recs = [_rec(f"p{i}", e0 + rng.normal(0, 0.01), x0 + rng.normal(0, 0.01), link="seed" if i == 0 else "fingerprint")
            for i in range(8)]
    recs.append(_rec("bad", e0 + 0.6, x0 + 0.6))      # the same span, shifted: only the link shows it
    ends = consensus_ends(recs, recs[0], BootstrapConfig())
    assert ends.mode == "linked" and ends.n_used == 8
    assert abs(ends.entry_m - e0) < 0.02 and abs(ends.exit_m - x0) < 0.02
    assert not recs[-1].used and "far from the consensus" in recs[-1].reason
    # stated = k x 1.2533 x sigma / sqrt(n) (+ link term): a few cm for 1 cm scatter
    assert 0.005 < ends.entry_u_m < 0.05


def test_consensus_span_only_does_not_divide_the_seed_error_by_n():
    rng = np.random.default_rng(2)
    recs = [_rec(f"p{i}", 0.0, 30.0 + rng.normal(0, 0.02), link="seed" if i == 0 else "none") for i in range(10)]
    for r in recs[1:]:
        r.entry_ref_m = r.exit_ref_m = math.nan
    ends = consensus_ends(recs, recs[0], BootstrapConfig())
    assert ends.mode == "span-only"
    assert ends.exit_m - ends.entry_m == pytest.approx(30.0, abs=0.03)
    sig_span = 1.4826 * np.median(np.abs([r.span_m - np.median([q.span_m for q in recs]) for r in recs]))
    # the middle is one pass: its standard error is sigma_end/sqrt(2) = sigma_span/2, not /sqrt(n)
    assert ends.entry_u_m >= BootstrapConfig().coverage_factor * 0.5 * sig_span * 0.99


def _gp(chainages, north=0.0, start=-100.0):
    lat, lon = chainage_to_latlon(np.asarray(chainages, float), LAT0, LON0)
    return SimpleNamespace(gps_odom_m=np.asarray(chainages, float) - start,
                           gps_lat=np.asarray(lat) + north / 111_320.0, gps_lon=np.asarray(lon))


def test_pass_geometry_predicts_the_entry_and_sees_another_road():
    inv = parse_inventory(_fc(_line("B", 10.0, 40.0), _line("P", 10.0, 40.0, north=20.0)))
    cfg = BootstrapConfig()
    c = np.arange(-100.0, 200.0, 1.0)
    g = pass_geometry(_gp(c), inv.bridges[0], cfg)
    assert g.along_at_entry_odom_m == pytest.approx(110.0, abs=0.05) and g.direction == 1
    assert g.cross_track_m < 0.5
    gp_par = pass_geometry(_gp(c), inv.bridges[1], cfg)
    assert gp_par.cross_track_m == pytest.approx(20.0, abs=0.3)
    back = _gp(c[::-1])
    back.gps_odom_m = np.arange(c.size, dtype=float)
    assert pass_geometry(back, inv.bridges[0], cfg).direction == -1
    assert pass_geometry(_gp(np.arange(500.0, 800.0)), inv.bridges[0], cfg) is None     # never near


def test_fleet_with_inventory_passes_the_vehicle_and_topics_to_measurement_and_detection(tmp_path, monkeypatch):
    """`vbi-ros fleet --inventory ... --vehicle V.yaml --topic ...`: the bootstrap's measurement
    (the bags gridded with that topic map, the consensus with that half-car) and the detection
    get the same options as a plain fleet run (they were dropped with --inventory)."""
    import dataclasses

    import yaml

    import vbi_ros.bootstrap.fleet as bfleet
    import vbi_ros.bootstrap.run as brun
    from vbi_ros.cli import main
    from vbi_ros.suites.envelope import VEHICLES

    truck = VEHICLES["light_truck"]
    vf = tmp_path / "truck.yaml"
    vf.write_text(yaml.safe_dump(dataclasses.asdict(truck)), encoding="utf-8")
    inv = tmp_path / "inv.geojson"
    inv.write_text(json.dumps({"type": "FeatureCollection", "features": [{
        "type": "Feature", "properties": {"bridge_id": "B1"},
        "geometry": {"type": "LineString", "coordinates": [[140.11, 36.08], [140.1103, 36.08]]}}]}))
    seen: dict = {}

    def fake(bags, out_dir, options, inventory_path, **kw):
        seen["options"] = options
        return {"bootstrap": {}, "report": "", "measure": SimpleNamespace(n_processed=0, n_failed=0, failures=[]),
                "detect": None, "references": []}
    monkeypatch.setattr(bfleet, "run_fleet_with_inventory", fake)
    assert main(["fleet", "bags/sample_drive", "--inventory", str(inv), "--vehicle", str(vf),
                 "--topic", "front_imu=/imu_front/data", "-o", str(tmp_path / "out"), "--quiet"]) == 0
    opts = seen["options"]
    assert opts["vehicle"] == dataclasses.asdict(truck) and opts["detector"]["wheelbase_m"] == truck.wheelbase_m
    assert opts["topics"]["front_imu"] == "/imu_front/data"

    def fake_measure(bag, inventory, config, dcfg, vehicle_id="", window_dir=None, topic_map=None):
        seen.update(vehicle=dcfg.vehicle, wheelbase=dcfg.wheelbase_m, topics=dict(topic_map.topics))
        return []
    monkeypatch.setattr(brun, "measure_bag", fake_measure)
    bfleet.bootstrap_task("bag", {**opts, "inventory": str(inv), "window_dir": str(tmp_path / "w"),
                                  "vehicle_id": "bus-1"})
    assert seen["vehicle"] == truck and seen["wheelbase"] == truck.wheelbase_m
    assert seen["topics"]["front_imu"] == "/imu_front/data"
