"""Bit-identity check of the detector's events (issue 10: move-only refactors change nothing).

Runs the detector on

* ``bags/sample_drive`` with ``bags/references`` (``detect_bag``),
* a deterministic subset of ``vbi-ros sweep --quick`` (every case, speeds 10/15/20 m/s,
  noise 0/2.5/5 % on the paper's noise cases, ``--sweep-seeds`` seeds, default 3: exactly the cells of ``vbi-ros sweep --quick``),
* a deterministic subset of the real-world suite (``vbi_ros.suites.real_world``, every scenario,
  ``--suite-seeds`` seeds, default 2; ``bridge_free`` shortened to 2 km and 2 sites),

and compares every event (``stamp_ns``, ``odom_m``, ``score``; also bridge, end and method) with
the baseline JSON stored in ``bench/identity_baseline.json``. Exit 0 when identical, 1 otherwise
(differences listed). ``--record`` writes the baseline instead.

    nice -n 10 .venv/bin/python bench/check_identity.py [--record] [--only sample,sweep,suite]
"""
from __future__ import annotations

import argparse
import json
import logging
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

BASELINE = ROOT / "bench" / "identity_baseline.json"
SWEEP_SPEEDS = (10.0, 15.0, 20.0)
SWEEP_NOISE = (0.0, 2.5, 5.0)


WRONG_M = 1.0     # an event further than this from the true end is a wrong event
TRUTH: dict[str, dict] = {}   # run key -> {"ends": {bridge_id: (entry, exit) chainage}, "drive": Drive}


def _event_rows(events) -> list[dict]:
    return [{"bridge_id": e.bridge_id, "event": e.event, "stamp_ns": int(e.stamp_ns),
             "odom_m": float(e.odom_m), "score": float(e.score), "method": e.method} for e in events]


def _quiet(name: str) -> logging.Logger:
    log = logging.getLogger(name)
    log.propagate = False
    log.handlers[:] = [logging.NullHandler()]
    return log


def sample_events() -> dict[str, list[dict]]:
    from vbi_ros.detector.offline import detect_bag
    from vbi_ros.detector.reference import load_reference

    refs = [load_reference(p) for p in sorted((ROOT / "bags" / "references").glob("*.npz"))]
    return {"sample_drive": _event_rows(detect_bag(ROOT / "bags" / "sample_drive", refs))}


def sweep_events(seeds: int) -> dict[str, list[dict]]:
    from vbi_ros.commands import sweep
    from vbi_ros.detector.config import DetectorConfig
    from vbi_ros.detector.core import Detector
    from vbi_ros.detector.offline import detect_batches
    from vbi_ros.scenario import scenario_from_dict
    from vbi_ros.simulate import simulate
    from vbi_ros.suites.real_world import drive_batches

    out = {}
    span, gps_offset = 30.0, 8.0
    for cell in sweep.build_cells(list(sweep.CASES), seeds, list(SWEEP_SPEEDS), list(SWEEP_NOISE)):
        cfg = DetectorConfig()
        refs = sweep._references(cell.case, cell.seed, span, cfg)
        _, test_road, wander = sweep._roads(cell.case, cell.seed)
        sc = sweep._scenario(seed=cell.seed * 1000 + int(round(cell.speed_mps * 10))
                             + int(round((cell.noise_pct or 0) * 100)),
                             speed=cell.speed_mps, road=test_road, noise_pct=cell.noise_pct, span=span,
                             gps_offset=gps_offset, wander=wander, bridge=cell.case != "nobridge")
        drive = simulate(scenario_from_dict(sc))
        det = Detector(refs, cfg, logger=_quiet("vbi_ros.identity.sweep"))
        events = detect_batches(drive_batches(drive), refs, detector=det)
        key = f"sweep/{cell.case}/{cell.seed}/{cell.speed_mps:g}/{cell.noise_pct}"
        out[key] = _event_rows(events)
        TRUTH[key] = {"drive": drive, "ends": {} if cell.case == "nobridge" else {"P": (0.0, span)}}
    return out


def suite_events(seeds: int) -> dict[str, list[dict]]:
    import functools

    from vbi_ros.detector.config import DetectorConfig
    from vbi_ros.detector.core import Detector
    from vbi_ros.detector.offline import detect_batches
    from vbi_ros.scenario import scenario_from_dict
    from vbi_ros.simulate import simulate
    from vbi_ros.suites import real_world as rw

    out = {}
    for name, sc in rw.SCENARIOS.items():
        build = sc.build
        if name == "bridge_free":
            build = functools.partial(rw._bridge_free, length_km=2.0, n_sites=2)
        for seed in range(seeds):
            import numpy as np
            import zlib
            rng = np.random.default_rng([zlib.crc32(name.encode()), int(seed)])
            case = build(rng, int(seed))
            cfg = DetectorConfig(**case.detector)
            refs = []
            for rd in (case.reference if isinstance(case.reference, list) else [case.reference]):
                refs += rw.build_references(simulate(scenario_from_dict(rd)), cfg)
            drive = simulate(scenario_from_dict(case.test))
            det = Detector(refs, cfg, logger=_quiet("vbi_ros.identity.suite"))
            events = detect_batches(rw.drive_batches(drive), refs, detector=det)
            out[f"suite/{name}/{seed}"] = _event_rows(events)
            TRUTH[f"suite/{name}/{seed}"] = {"drive": drive, "ends": {
                b.bridge_id: (b.entry_chainage_m, b.exit_chainage_m) for b in drive.bridges}}
    return out


def score_runs(runs: dict[str, list[dict]]) -> dict[str, dict]:
    """Per group (sample / sweep case / suite scenario): bridges, detected (both ends within
    WRONG_M), wrong or false events, max and P95 |error| of the detected ends (m)."""
    import numpy as np

    from vbi_ros.suites.real_world import true_chainage_at

    groups: dict[str, dict] = {}
    for key, events in runs.items():
        t = TRUTH.get(key)
        if t is None:
            continue
        g = groups.setdefault("/".join(key.split("/")[:2]), {"bridges": 0, "detected": 0, "wrong": 0, "err": []})
        got: dict[str, dict[str, float]] = {}
        for e in events:
            ends = t["ends"].get(e["bridge_id"])
            if ends is None:
                g["wrong"] += 1
                continue
            err = float(true_chainage_at(t["drive"], e["stamp_ns"])) - ends[0 if e["event"] == "entry" else 1]
            if abs(err) > WRONG_M or e["event"] in got.setdefault(e["bridge_id"], {}):
                g["wrong"] += 1
                continue
            got[e["bridge_id"]][e["event"]] = err
        for bid in t["ends"]:
            g["bridges"] += 1
            ends = got.get(bid, {})
            if "entry" in ends and "exit" in ends:
                g["detected"] += 1
                g["err"] += [abs(ends["entry"]), abs(ends["exit"])]
    for g in groups.values():
        e = np.asarray(g.pop("err"))
        g["max_m"] = float(e.max()) if e.size else float("nan")
        g["p95_m"] = float(np.percentile(e, 95)) if e.size else float("nan")
    return groups


def table(base: dict, now: dict) -> str:
    """Before (baseline events) / after (this run) per group, scored against the same truth."""
    a, b = score_runs(base), score_runs(now)
    lines = ["| group | bridges | detected before / after | wrong before / after | max err m before / after "
             "| P95 err m before / after |", "|---|---|---|---|---|---|"]
    for k in sorted(b):
        x, y = a.get(k, {}), b[k]
        lines.append(f"| {k} | {y['bridges']} | {x.get('detected', '-')} / {y['detected']} | "
                     f"{x.get('wrong', '-')} / {y['wrong']} | {x.get('max_m', float('nan')):.4f} / {y['max_m']:.4f} | "
                     f"{x.get('p95_m', float('nan')):.4f} / {y['p95_m']:.4f} |")
    tot = [sum(g[f] for g in s_.values()) for s_ in (a, b) for f in ("detected", "wrong")]
    lines.append(f"| **all** | {sum(g['bridges'] for g in b.values())} | {tot[0]} / {tot[2]} | {tot[1]} / {tot[3]} | | |")
    return "\n".join(lines)


def compare(base: dict, now: dict) -> list[str]:
    diffs = []
    for key in sorted(set(base) | set(now)):
        a, b = base.get(key), now.get(key)
        if a is None or b is None:
            diffs.append(f"{key}: {'missing now' if b is None else 'not in the baseline'}")
            continue
        if len(a) != len(b):
            diffs.append(f"{key}: {len(a)} events in the baseline, {len(b)} now")
            continue
        for i, (ea, eb) in enumerate(zip(a, b)):
            bad = [k for k in ("bridge_id", "event", "stamp_ns", "odom_m", "score", "method") if ea[k] != eb[k]]
            if bad:
                diffs.append(f"{key} #{i} {ea['bridge_id']}/{ea['event']}: " + ", ".join(
                    f"{k} {ea[k]!r} -> {eb[k]!r}" for k in bad))
    return diffs


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--record", action="store_true", help="write the baseline instead of comparing")
    ap.add_argument("--only", default="sample,sweep,suite", help="comma-separated parts (default all)")
    ap.add_argument("--sweep-seeds", type=int, default=3)
    ap.add_argument("--suite-seeds", type=int, default=2)
    ap.add_argument("--baseline", type=Path, default=BASELINE)
    ap.add_argument("--save", type=Path, default=None, help="also write this run's events here")
    ap.add_argument("--table", action="store_true",
                    help="also print a before/after table (baseline vs this run, scored against the truth)")
    args = ap.parse_args(argv)
    parts = [p.strip() for p in args.only.split(",") if p.strip()]
    now: dict[str, list[dict]] = {}
    for part in parts:
        t0 = time.perf_counter()
        if part == "sample":
            got = sample_events()
        elif part == "sweep":
            got = sweep_events(args.sweep_seeds)
        elif part == "suite":
            got = suite_events(args.suite_seeds)
        else:
            print(f"unknown part {part!r}", file=sys.stderr)
            return 2
        now.update(got)
        n_ev = sum(len(v) for v in got.values())
        print(f"{part}: {len(got)} runs, {n_ev} events, {time.perf_counter() - t0:.1f} s", flush=True)
    if args.save:
        args.save.write_text(json.dumps(now, indent=0, sort_keys=True))
    if args.record:
        base = json.loads(args.baseline.read_text()) if args.baseline.exists() else {}
        base.update(now)
        tmp = args.baseline.with_suffix(".tmp")
        tmp.write_text(json.dumps(base, indent=0, sort_keys=True))
        tmp.replace(args.baseline)
        print(f"recorded {len(now)} runs in {args.baseline}")
        return 0
    base = json.loads(args.baseline.read_text())
    base = {k: v for k, v in base.items() if k.split("/")[0] in parts or (k == "sample_drive" and "sample" in parts)}
    diffs = compare(base, now)
    n = sum(len(v) for v in now.values())
    if args.table:
        print(table(base, now))
    if diffs:
        print(f"DIFFERENT: {len(diffs)} of {len(now)} runs differ")
        for d in diffs[:60]:
            print("  " + d)
        return 1
    print(f"IDENTICAL: {len(now)} runs, {n} events (stamp_ns, odom_m, score, method bit for bit)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
