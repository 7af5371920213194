"""Issue 14 envelope suite: one command, tables against the targets.

    python bench/bench_envelope.py [--seeds N] [--first-seed K] [--conditions a,b] [--quick]
                                   [--verbose] [--dump EVENTS.json] [--out FILE.md]

For each condition and seed (vbi_ros.suites.envelope): simulate a reference pass and a test pass
of a drawn vehicle / bridge / speed / road / IMU / GPS / recording, build a surveyed reference,
run the streaming detector on the test pass and score every event against truth. Prints per
condition: passes, found, events, wrong (> 0.5 m off), P95 / max |error|, the observed fraction
within 0.3 m beside the mean score, the events > 0.3 m off that carry uncertainty_m >= 0.15 m,
abstentions; then the reliability tables of the score (emitted events; every decided pass,
scored before abstention). Targets (targeted conditions together): 0
wrong events, 0 false events on bridge-free road, >= 95 % found, P95 <= 0.30 m, every event
> 0.3 m off with uncertainty_m >= 0.15 m. Baseline in the same run: none (the table is the
instrument; compare with an earlier --out file).
"""
from __future__ import annotations

import argparse
import dataclasses
import datetime as dt
import json
import math
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from vbi_ros.suites import envelope as env

SLOW = {"bridge_free": 0.5, "long_drive": 0.5}   # fewer seeds for the long recordings


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--seeds", type=int, default=None, help="seeds per condition (default 8, --quick 3)")
    p.add_argument("--first-seed", type=int, default=0)
    p.add_argument("--conditions", default=None, help=f"comma list (default all): {', '.join(env.CONDITIONS)}")
    p.add_argument("--quick", action="store_true", help="the quick conditions only, 3 seeds")
    p.add_argument("--verbose", action="store_true", help="one line per case")
    p.add_argument("--dump", default=None, help="write every event (and alignment details) as JSON here")
    p.add_argument("--out", default=str(ROOT / "bench" / "results_envelope.md"))
    a = p.parse_args(argv)
    seeds = a.seeds if a.seeds is not None else (3 if a.quick else 8)
    names = a.conditions.split(",") if a.conditions else [n for n, c in env.CONDITIONS.items()
                                                          if c.quick or not a.quick]
    unknown = [n for n in names if n not in env.CONDITIONS]
    if unknown:
        p.error(f"unknown condition(s) {', '.join(unknown)} (known: {', '.join(env.CONDITIONS)})")
    prog = (lambda s: print("  " + s, flush=True)) if a.verbose else None
    t0 = time.perf_counter()
    sums, outs = [], []
    for name in names:
        n = max(1, math.ceil(seeds * SLOW.get(name, 1.0)))
        (s, os_), = env.run_envelope([name], n, first_seed=a.first_seed, progress=prog,
                                     record_alignments=True)
        sums.append(s)
        outs += os_
        print(f"{s.condition:16s} found {s.found}/{s.passes}  wrong {s.wrong}  P95 {s.p95_m:.3f}  max "
              f"{s.max_m:.3f}  within0.3 {s.within_frac:.2f} score {s.mean_score:.2f}  unc {s.unc_covered}  "
              f"abstained {s.abstained}  ({s.seconds:.0f} s)", flush=True)
        for reason, k in s.top_reasons:
            print(f"{'':16s}   x{k}: {reason}", flush=True)
    table = env.markdown_table(sums, outs)
    events = [e for o in outs if env.CONDITIONS[o.condition].targeted for e in o.events]
    rel = env.reliability_table(events)
    rel_all = env.reliability_table(env.decided_ends(outs))
    wall = time.perf_counter() - t0
    t = env.totals(sums)
    stamp = dt.datetime.now(dt.UTC).strftime("%Y-%m-%d %H:%M UTC")
    cmd = "python bench/bench_envelope.py" + (f" --seeds {seeds}" if a.seeds else "") + \
        (" --quick" if a.quick else "") + (f" --conditions {a.conditions}" if a.conditions else "") + \
        (f" --first-seed {a.first_seed}" if a.first_seed else "")
    md = (f"`{cmd}` — {stamp}, {wall:.0f} s, {t['passes']} passes in the targeted conditions.\n\n"
          + table + "\nReliability of `score` (targeted conditions; score = the stated probability that "
          "the end is within 0.3 m):\n\n" + rel
          + "\nReliability over every decided pass (every condition, the not-told ones included; both ends of "
          "the first convincing alignment of each pass, score computed BEFORE abstention, so abstained "
          "passes take part):\n\n" + rel_all)
    print("\n" + md)
    Path(a.out).write_text(md, encoding="utf-8")
    if a.dump:
        Path(a.dump).write_text(json.dumps([{**{k: v for k, v in dataclasses.asdict(o).items()
                                                if k in ("condition", "seed", "label", "passes", "found",
                                                         "reasons", "alignments")},
                                             "events": [dataclasses.asdict(e) for e in o.events]}
                                            for o in outs], default=str), encoding="utf-8")
    ok = t["wrong"] == 0 and t["false_free"] == 0 and t["detection"] >= 0.95
    print(f"targets: wrong {t['wrong']} (0), false on bridge-free road {t['false_free']} (0), detection "
          f"{100 * t['detection']:.1f} % (>= 95 %) -> {'met' if ok else 'NOT met'}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
