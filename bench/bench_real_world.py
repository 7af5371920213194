"""Issue 6 real-world drives suite: one command, tables against the targets.

    python bench/bench_real_world.py [--seeds N] [--first-seed K] [--scenarios a,b] [--quick] [--verbose] [--update-readme]

For each scenario and seed: simulate a reference pass and a test pass, build surveyed
references, run the streaming detector on the test pass, score the events against truth
(vbi_ros.suites.real_world). Prints per scenario P95 / max of |entry| and |exit| error, the
detection rate, false events (per 10 km on the bridge-free road), compared with the targets
(P95 <= 0.30 m, <= 0.50 m at 100 Hz and on resurfaced/patched roads; >= 99 % detected;
<= 1 false event per 10 km), then the axle-equalisation road cancellation and the bridge
discovery figures. Writes the markdown to bench/results_real_world.md (--out to change).
Baseline measured in the same run: the paper's plain cross-correlation of D (method "paper")
on the baseline scenario's seeds, for comparison with the hybrid alignment.
"""
from __future__ import annotations

import argparse
import datetime as dt
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from vbi_ros.suites import real_world as rw  # noqa: E402


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--seeds", type=int, default=None, help="seeds per scenario (default 20, --quick 5)")
    p.add_argument("--first-seed", type=int, default=0,
                   help="first seed (default 0; e.g. 20 for a second, independent set)")
    p.add_argument("--scenarios", default=None, help=f"comma list (default all): {', '.join(rw.SCENARIOS)}")
    p.add_argument("--quick", action="store_true", help="the hardest scenarios only, 5 seeds")
    p.add_argument("--verbose", action="store_true", help="one line per seed")
    p.add_argument("--out", default=str(ROOT / "bench" / "results_real_world.md"))
    p.add_argument("--no-extras", action="store_true", help="skip the equalisation and discovery figures")
    p.add_argument("--update-readme", action="store_true",
                   help="also copy the tables into README.md between the real-world markers")
    a = p.parse_args(argv)
    seeds = a.seeds if a.seeds is not None else (5 if a.quick else 20)
    names = a.scenarios.split(",") if a.scenarios else None
    unknown = [n for n in names or () if n not in rw.SCENARIOS]
    if unknown:
        p.error(f"unknown scenario(s) {', '.join(unknown)} (known: {', '.join(rw.SCENARIOS)})")
    t0 = time.perf_counter()
    prog = (lambda s: print("  " + s, flush=True)) if a.verbose else None
    out = []
    allres = []
    for name in (names or [n for n, s in rw.SCENARIOS.items() if s.quick or not a.quick]):
        res = rw.run_suite([name], seeds, progress=prog, extras=not a.no_extras, first_seed=a.first_seed)
        s = res[0][0]
        out.append(s)
        allres += res
        v = s.meets()
        print(f"{s.scenario:18s} P95 {s.p95_entry_m:.3f}/{s.p95_exit_m:.3f} m  max {s.max_entry_m:.3f}/"
              f"{s.max_exit_m:.3f} m  detected {s.detected}/{s.bridges}  false {s.false_events}  "
              f"verdicts {v}  ({s.seconds:.0f} s)", flush=True)
        for reason, n in s.top_reasons:
            print(f"{'':18s}   missed x{n}: {reason}", flush=True)
    table = rw.markdown_table(out)
    extras = rw.equalisation_table(allres) + "\n" + rw.discovery_table(allres)
    total = time.perf_counter() - t0
    md = (f"# Real-world drives suite (issue 6)\n\n"
          f"`python bench/bench_real_world.py --seeds {seeds}"
          f"{' --first-seed %d' % a.first_seed if a.first_seed else ''}"
          f"{' --quick' if a.quick else ''}{' --scenarios ' + a.scenarios if a.scenarios else ''}` — "
          f"{dt.datetime.now(dt.timezone.utc):%Y-%m-%d %H:%M} UTC, {total:.0f} s.\n\n"
          f"Errors: true front-axle chainage at the event stamp minus the true end (entry and exit), "
          f"P95 over spans >= 15 m; an event more than {rw.WRONG_EVENT_M:g} m off counts as false "
          f"(and the bridge as missed). False events counted per event (entry and exit each).\n\n"
          + table + "\n" + extras)
    print()
    print(md)
    Path(a.out).write_text(md, encoding="utf-8")
    print(f"wrote {a.out} ({total:.0f} s)")
    if a.update_readme:
        update_readme(ROOT / "README.md", md)
    return 0


README_BEGIN = "<!-- real-world tables: begin (bench/bench_real_world.py --update-readme) -->"
README_END = "<!-- real-world tables: end -->"


def update_readme(readme: Path, md: str) -> None:
    """Replace the text between the README's real-world markers by ``md`` (its headings one
    level down); the markers must exist."""
    text = readme.read_text(encoding="utf-8")
    i, j = text.find(README_BEGIN), text.find(README_END)
    if i < 0 or j < i:
        raise SystemExit(f"{readme}: markers not found ({README_BEGIN!r} ... {README_END!r})")
    body = "\n".join(("##" + line[1:]) if line.startswith("#") else line for line in md.splitlines()
                     if not line.startswith("# "))
    readme.write_text(text[:i + len(README_BEGIN)] + "\n" + body.strip() + "\n" + text[j:], encoding="utf-8")
    print(f"updated {readme}")


if __name__ == "__main__":
    raise SystemExit(main())
