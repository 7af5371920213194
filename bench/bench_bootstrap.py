"""References without a survey: bootstrap accuracy on our simulator, per road condition.

    python bench/bench_bootstrap.py [--conditions smooth A B] [--passes 10] [--test-passes 3] [--keep DIR]

Per condition (vbi_ros.bootstrap.simulated): a route with three decks of random spans in 15-50 m
(f1 ~ 95/L Hz), an overpass (nothing in the road), a culvert (two joints, no deck) and the twin
of the first deck on a parallel road 20 m away; an inventory with every end off by up to +-15 m
along the road (one bridge as a Point with a +-10 % span); ``--passes`` passes at 8-20 m/s
alternating between the paper's half-car and a lighter one (13 t body), GPS +-10 m, MEMS
sigma 0.01 m/s^2, wheel-path wander 0-0.3 m on the ISO roads, each pass starting elsewhere
(odometers differ). Then

* ``reference bootstrap`` over the passes (vbi_ros.bootstrap.run): which entries are confirmed,
  end errors against the truth in the seed pass's metres, coverage of the stated uncertainty;
* detection on ``--test-passes`` held-out passes against the bootstrapped references and
  against the SAME signatures with the surveyed (true) ends: P95 of the event errors (true
  front-axle chainage at the event stamp minus the true end), events found.

Targets: P95 end error <= 0.10 m; coverage >= 90 %; detection P95 bootstrapped <= surveyed +
0.05 m; 0 references for the non-bridge entries. Prints a markdown table (the README's).
"""
from __future__ import annotations

import argparse
import dataclasses
import json
import logging
import shutil
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from vbi_ros.bootstrap.inventory import load_inventory
from vbi_ros.bootstrap.passes import BootstrapConfig
from vbi_ros.bootstrap.run import bootstrap_library, measure_bag
from vbi_ros.bootstrap.simulated import CaseSpec, make_case


def _p95(v) -> float:
    v = np.abs(np.asarray([x for x in v if x is not None and np.isfinite(x)], float))
    return float(np.percentile(v, 95)) if v.size else float("nan")


def run_condition(root: Path, spec: CaseSpec, n_test: int, config: BootstrapConfig) -> dict:
    """Simulate, bootstrap, score one condition (see module docstring)."""
    t0 = time.perf_counter()
    truth = make_case(root, spec)
    test = make_case(root, dataclasses.replace(spec, first_pass=spec.n_passes, n_passes=n_test), inventory=False) \
        if n_test else {"passes": []}
    t_sim = time.perf_counter() - t0
    inv = load_inventory(root / "inventory.geojson")
    t0 = time.perf_counter()
    evidence = _measured(root, truth, inv, config)
    refdir = root / "references"
    shutil.rmtree(refdir, ignore_errors=True)
    doc = bootstrap_library(inv, evidence, refdir, config, n_bags=len(truth["passes"]))
    t_boot = time.perf_counter() - t0
    starts = {p["path"]: p["start_m"] for p in truth["passes"]}
    errs, covered, rows = [], [], []
    non_bridge_refs = 0
    for e in doc["bridges"]:
        kind = truth["kinds"][e["bridge_id"]]
        if kind != "bridge":
            non_bridge_refs += int(e["status"] == "confirmed")
            rows.append((e["bridge_id"], kind, e["status"], e.get("reason", "")))
            continue
        rows.append((e["bridge_id"], kind, e["status"], e.get("reason", "")))
        if e["status"] != "confirmed":
            continue
        tb = truth["bridges"][e["bridge_id"]]
        s0 = starts[e["seed_pass"]]
        for side in ("entry", "exit"):
            err = e[side]["odom_m"] + s0 - tb[f"{side}_chainage_m"]
            errs.append(err)
            covered.append(abs(err) <= e[side]["uncertainty_m"])
    det = _detection(root, doc, truth, test, starts) if test["passes"] else {}
    return {"road": spec.road, "spans": [round(s, 1) for s in spec.spans_m], "bridges": len(truth["bridges"]),
            "confirmed": sum(1 for e in doc["bridges"] if e["status"] == "confirmed"
                             and truth["kinds"][e["bridge_id"]] == "bridge"),
            "end_errors_m": errs, "p95_end_error_m": _p95(errs),
            "max_end_error_m": float(np.max(np.abs(errs))) if errs else float("nan"), "coverage": float(np.mean(covered)) if covered else float("nan"),
            "non_bridge_entries": sum(1 for k in truth["kinds"].values() if k != "bridge"),
            "non_bridge_refs": non_bridge_refs, "rows": rows, "t_sim_s": t_sim, "t_bootstrap_s": t_boot, **det}


def _measured(root: Path, truth: dict, inv, config: BootstrapConfig) -> list:
    """Every pass measured (cached in root/evidence.json + root/windows with --keep)."""
    from vbi_ros.bootstrap.passes import PassMeasurement
    from vbi_ros.detector.reference import load_reference

    cache = root / "evidence.json"
    if cache.is_file():
        out = []
        for d in json.loads(cache.read_text()):
            m = PassMeasurement.from_dict(d)
            out.append((m, load_reference(m.window_file) if m.window_file else None))
        return out
    evidence = []
    for p in truth["passes"]:
        evidence += measure_bag(p["path"], inv, config, vehicle_id=p["vehicle_id"], window_dir=str(root / "windows"))
    cache.write_text(json.dumps([m.to_dict() for m, _ in evidence]))
    return evidence


def _detection(root: Path, doc: dict, truth: dict, test: dict, starts: dict) -> dict:
    """Events of the held-out passes against bootstrapped vs surveyed ends (same signatures)."""
    from vbi_ros.detector.reference import load_reference, save_reference
    from vbi_ros.fleet.process import process_bag

    refdir = root / "references"
    surveyed = root / "references_surveyed"
    shutil.rmtree(surveyed, ignore_errors=True)
    surveyed.mkdir()
    confirmed = [e for e in doc["bridges"] if e["status"] == "confirmed" and truth["kinds"][e["bridge_id"]] == "bridge"]
    for e in confirmed:
        ref = load_reference(refdir / e["reference_file"])
        tb = truth["bridges"][e["bridge_id"]]
        s0 = starts[e["seed_pass"]]
        save_reference(dataclasses.replace(ref, entry_m=tb["entry_chainage_m"] - s0, exit_m=tb["exit_chainage_m"] - s0,
                                           ends_source="surveyed"), surveyed / e["reference_file"])
    out = {}
    for label, d in (("boot", refdir), ("surv", surveyed)):
        errs, found, wrong = [], 0, 0
        if confirmed:
            for p in test["passes"]:
                res = process_bag(p["path"], {"references": [str(d)]})
                for ev in res["events"]:
                    tb = truth["bridges"].get(ev["bridge_id"])
                    if tb is None or ev.get("truth_chainage_m") is None:
                        continue
                    err = ev["truth_chainage_m"] - tb[f"{ev['event']}_chainage_m"]
                    errs.append(err)
                    found += 1
                    wrong += int(abs(err) > 1.0)
        out[f"det_{label}_p95_m"] = _p95(errs)
        out[f"det_{label}_found"] = found
        out[f"det_{label}_wrong"] = wrong
    out["det_expected"] = 2 * len(confirmed) * len(test["passes"])
    return out


def _fmt(x, nd=3) -> str:
    return "–" if x is None or (isinstance(x, float) and not np.isfinite(x)) else f"{x:.{nd}f}"


def table(results: list[dict]) -> str:
    lines = [("| road | spans (m) | bridges | confirmed | P95 / max end error (m) | coverage of u | "
              "detection P95 bootstrapped / surveyed (m) | events found boot / surv / expected | "
              "non-bridge entries → references |"),
             "|---|---|---|---|---|---|---|---|---|"]
    for r in results:
        lines.append(
            f"| {r['road']} | {', '.join(map(str, r['spans']))} | {r['bridges']} | {r['confirmed']} | "
            f"{_fmt(r['p95_end_error_m'])} / {_fmt(r['max_end_error_m'])} | "
            f"{_fmt(100 * r['coverage'], 0)} % ({len(r['end_errors_m'])} ends) | "
            f"{_fmt(r.get('det_boot_p95_m'))} / {_fmt(r.get('det_surv_p95_m'))} | "
            f"{r.get('det_boot_found', '–')} / {r.get('det_surv_found', '–')} / {r.get('det_expected', '–')} | "
            f"{r['non_bridge_entries']} → {r['non_bridge_refs']} |")
    return "\n".join(lines)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--conditions", nargs="+", default=["smooth", "A", "B"])
    ap.add_argument("--passes", type=int, default=10)
    ap.add_argument("--test-passes", type=int, default=3)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--keep", default=None, help="keep the simulated cases here (reused if present)")
    ap.add_argument("--json", default=None, help="write the results here")
    args = ap.parse_args()
    logging.getLogger("vbi_ros.detector").setLevel(logging.ERROR)
    base = Path(args.keep) if args.keep else Path(tempfile.mkdtemp(prefix="vbi-bootstrap-bench-"))
    t0 = time.perf_counter()
    results = []
    for i, road in enumerate(args.conditions):
        i = {"smooth": 0, "A": 1, "B": 2}.get(road, i)        # a condition's case does not depend on the others
        rng = np.random.default_rng(100 + args.seed * 10 + i)
        spans = tuple(float(round(s, 1)) for s in sorted(rng.uniform(15.0, 50.0, 3)))
        spec = CaseSpec(road=road, spans_m=spans, n_passes=args.passes, seed=args.seed * 10 + i)
        r = run_condition(base / f"{road}-s{args.seed}", spec, args.test_passes, BootstrapConfig())
        results.append(r)
        print(f"{road}: {r['confirmed']}/{r['bridges']} confirmed, end errors "
              f"{', '.join(f'{e:+.3f}' for e in r['end_errors_m'])} m, sim {r['t_sim_s']:.0f} s, "
              f"bootstrap {r['t_bootstrap_s']:.0f} s", flush=True)
        for bid, kind, status, reason in r["rows"]:
            print(f"   {bid:<9} {kind:<14} {status:<15} {reason}")
    print(f"\n`python bench/bench_bootstrap.py` ({args.passes} passes per bridge, {args.test_passes} held-out "
          f"test passes, seed {args.seed}): {time.perf_counter() - t0:.0f} s\n")
    print(table(results))
    if args.json:
        Path(args.json).write_text(json.dumps(results, indent=1, default=float))
    if not args.keep:
        shutil.rmtree(base, ignore_errors=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
