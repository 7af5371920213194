"""The quick part of bench/bench_bootstrap.py: references bootstrapped from an inventory and
simulated passes, checked against the simulation's truth (detection against known truth).

One class-A route (a 20 m deck, an overpass, a culvert, the deck's twin on a parallel road 20 m
away), inventory ends off by up to +-15 m, passes at 8-20 m/s from two vehicles with GPS +-10 m
and wheel-path wander; each pass starts elsewhere, so odometers differ.
"""
from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

from vbi_ros.bootstrap.simulated import CaseSpec, make_case

pytestmark = pytest.mark.slow
SPEC = CaseSpec(road="A", spans_m=(20.0,), n_passes=6, seed=3)


@pytest.fixture(scope="module")
def case(tmp_path_factory):
    root = tmp_path_factory.mktemp("bootstrap-case")
    truth = make_case(root, SPEC)
    held_out = make_case(root, CaseSpec(**{**SPEC.__dict__, "first_pass": SPEC.n_passes, "n_passes": 1}),
                         inventory=False)
    return root, truth, held_out


def _cli(*args) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "vbi_ros.cli", "reference", "bootstrap", *map(str, args)],
                          check=False, capture_output=True, text=True, timeout=900)


def _end_errors(entry: dict, truth: dict) -> tuple[float, float]:
    start = {p["path"]: p["start_m"] for p in truth["passes"]}[entry["seed_pass"]]
    tb = truth["bridges"][entry["bridge_id"]]
    return (entry["entry"]["odom_m"] + start - tb["entry_chainage_m"],
            entry["exit"]["odom_m"] + start - tb["exit_chainage_m"])


def test_bootstrap_confirms_the_deck_only_and_refines(case, tmp_path):
    root, truth, held_out = case
    bags = [p["path"] for p in truth["passes"]]
    refdir = tmp_path / "refs"
    r = _cli("--inventory", root / "inventory.geojson", *bags[:-1], "-o", refdir)
    assert r.returncode == 0, r.stderr
    doc = json.loads((refdir / "bootstrap.json").read_text())
    by = {b["bridge_id"]: b for b in doc["bridges"]}
    deck = by["BR1"]
    assert deck["status"] == "confirmed", deck
    e_err, x_err = _end_errors(deck, truth)
    assert abs(e_err) <= 0.10 and abs(x_err) <= 0.10, (e_err, x_err)
    assert deck["entry"]["uncertainty_m"] > 0 and deck["ends_source"] == f"bootstrap:{deck['n_used']}"
    # the inventory entries that are not bridges on this road: reported, never a reference
    for bid, why in (("OVERPASS", "no bridge response"), ("CULVERT", "no bridge response"),
                     ("PARALLEL", "another road")):
        assert by[bid]["status"] == "not confirmed" and why in (by[bid]["reason"] + json.dumps(by[bid]["rejected"]))
    assert sorted(p.name for p in refdir.glob("*.npz")) == ["BR1.npz"]
    from vbi_ros.detector.reference import load_reference
    ref = load_reference(refdir / "BR1.npz")
    assert ref.ends_source.startswith("bootstrap:") and "entry_uncertainty_m" in ref.meta

    # a new pass refines the reference (earlier passes are not counted twice)
    r = _cli("--inventory", root / "inventory.geojson", bags[-1], bags[0], "-o", refdir)
    assert r.returncode == 0, r.stderr
    deck2 = {b["bridge_id"]: b for b in json.loads((refdir / "bootstrap.json").read_text())["bridges"]}["BR1"]
    assert deck2["status"] == "confirmed" and "refinement" in deck2
    assert deck2["n_used"] <= deck["n_used"] + 1
    assert len({p["pass_key"] for p in deck2["passes"]}) == len(deck2["passes"])
    e2, x2 = _end_errors(deck2, truth)
    assert abs(e2) <= 0.10 and abs(x2) <= 0.10

    # detection of a held-out pass against the bootstrapped reference, against the truth
    from vbi_ros.fleet.process import process_bag
    res = process_bag(held_out["passes"][0]["path"], {"references": [str(refdir)]})
    tb = truth["bridges"]["BR1"]
    got = {ev["event"]: ev["truth_chainage_m"] - tb[f"{ev['event']}_chainage_m"] for ev in res["events"]}
    assert set(got) == {"entry", "exit"}, res["events"]
    assert all(abs(v) <= 0.10 for v in got.values()), got


def test_too_few_passes_is_reported_without_a_reference(case, tmp_path):
    root, truth, _ = case
    refdir = tmp_path / "few"
    r = _cli("--inventory", root / "inventory.geojson", truth["passes"][0]["path"], truth["passes"][1]["path"],
             "-o", refdir, "--json")
    assert r.returncode == 0, r.stderr
    deck = {b["bridge_id"]: b for b in json.loads((refdir / "bootstrap.json").read_text())["bridges"]}["BR1"]
    assert deck["status"] == "too few passes" and "needs 3" in deck["reason"] and "2" in deck["reason"]
    assert not list(refdir.glob("*.npz"))


def test_fleet_with_inventory_bootstraps_then_detects_resumably(case, tmp_path):
    root, truth, _ = case
    from vbi_ros.bootstrap.fleet import run_fleet_with_inventory
    from vbi_ros.fleet.bags import discover_bags

    bags = discover_bags([str(root / "bags")])
    out = tmp_path / "out"
    res = run_fleet_with_inventory(bags, str(out), {}, str(root / "inventory.geojson"), progress_stream=None)
    assert res["bootstrap"]["confirmed"] == 1 and res["references"] == [str(out / "references")]
    assert res["detect"].n_processed == len(bags)
    events = [json.loads(ln) for f in (out / "bags").glob("*.jsonl") for ln in f.read_text().splitlines()]
    evs = [e for e in events if e.get("kind") == "event"]
    tb = truth["bridges"]["BR1"]
    errs = [e["truth_chainage_m"] - tb[f"{e['event']}_chainage_m"] for e in evs]
    assert len(errs) >= 2 * len(bags) - 2 and max(map(abs, errs)) <= 0.10, errs
    again = run_fleet_with_inventory(bags, str(out), {}, str(root / "inventory.geojson"), progress_stream=None)
    assert again["measure"].n_processed == 0 and again["measure"].n_skipped == len(bags)
    assert again["detect"].n_processed == 0
    from vbi_ros.bootstrap.report import html_section
    assert "BR1" in html_section(out) and "confirmed" in html_section(out)
    assert Path(res["report"]).is_file()


def test_cli_fleet_with_inventory_bootstraps_detects_and_reports(case, tmp_path):
    """`vbi-ros fleet BAGS --inventory BRIDGES.geojson -o OUT` in one command: references made
    from the inventory, events against them (checked against the truth), and `vbi-ros report OUT`
    shows the bootstrap section."""
    root, truth, _ = case
    from vbi_ros.cli import main as cli_main

    out = tmp_path / "out"
    assert cli_main(["fleet", str(root / "bags"), "--inventory", str(root / "inventory.geojson"),
                     "-o", str(out), "--quiet"]) == 0
    doc = json.loads((out / "references" / "bootstrap.json").read_text())
    status = {b["bridge_id"]: b["status"] for b in doc["bridges"]}
    assert status["BR1"] == "confirmed" and sorted(p.name for p in (out / "references").glob("*.npz")) == ["BR1.npz"]
    assert all(s == "not confirmed" for k, s in status.items() if k != "BR1"), status
    events = [json.loads(ln) for f in (out / "bags").glob("*.jsonl") for ln in f.read_text().splitlines()]
    evs = [e for e in events if e.get("kind") == "event"]
    tb = truth["bridges"]["BR1"]
    errs = [e["truth_chainage_m"] - tb[f"{e['event']}_chainage_m"] for e in evs]
    n_bags = len(truth["passes"]) + 1                      # the held-out pass is in root/bags too
    assert len(errs) >= 2 * n_bags - 2 and max(map(abs, errs)) <= 0.10, errs
    assert cli_main(["report", str(out)]) == 0
    page = (out / "report.html").read_text()
    assert "References bootstrapped from the inventory" in page
    assert "BR1</td><td>confirmed" in page and "OVERPASS</td><td>not confirmed" in page
