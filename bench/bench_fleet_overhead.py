"""Per-bag cost of a fleet of short bags: this tree's code next to a baseline's, same run, CPU time.

    python bench/bench_fleet_overhead.py [--bags 20] [--baseline main] [--keep DIR] [--profile]

Snippets of 45 m (~3-4 s of driving, no bridge in reach, vbi_ros.fleet.simfleet's road and
vehicle) and the fleet's two-bridge reference library. For each code tree (the baseline:
``git archive <--baseline>`` into a temporary directory; then this tree) a fresh interpreter
imports it (PYTHONPATH first), warms up (imports, one run_fleet of one bag), then measures, each
the best of ``--repeat``:

  process_bag      the per-bag work alone (read, grid, detect), per bag
  run_fleet        ``run_fleet(bags, OUT, workers=1, merge=False)`` over the N bags and over 1
                   bag, fresh outputs: per-bag cost = (T(N) - T(1)) / (N - 1), so the cluster
                   start and other once-per-run costs are not counted per bag

in CPU seconds of the process (``time.process_time``: the in-process Dask worker threads
included; the figure that does not depend on what else the machine runs) and wall seconds.
Target: run_fleet per-bag <= 0.1 s. ``--profile``: cProfile of this tree's run_fleet (top 25).
"""
from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]

DRIVER = r"""
import json, logging, shutil, sys, time
logging.disable(logging.WARNING)
import vbi_ros
from vbi_ros.fleet.bags import discover_bags
from vbi_ros.fleet.process import process_bag
from vbi_ros.fleet.runner import run_fleet
root, repeat, profile = sys.argv[1], int(sys.argv[2]), sys.argv[3] == "1"
bags = discover_bags([root + "/short"])
opts = {"references": [root + "/references"]}
process_bag(bags[0].path, opts)
run_fleet(bags[:1], root + "/out-warm-" + str(id(bags)), opts, workers=1, progress_stream=None, merge=False)

def best(fn):
    cpu = wall = float("inf")
    for _ in range(repeat):
        c0, w0 = time.process_time(), time.perf_counter()
        fn()
        cpu, wall = min(cpu, time.process_time() - c0), min(wall, time.perf_counter() - w0)
    return cpu, wall

def fleet(k):
    out = root + "/out-bench"
    def go():
        shutil.rmtree(out, ignore_errors=True)
        run_fleet(bags[:k], out, opts, workers=1, progress_stream=None, merge=False)
    return go

res = {"module": vbi_ros.__file__, "n": len(bags)}
res["process_bag"] = [t / len(bags) for t in best(lambda: [process_bag(b.path, opts) for b in bags])]
t1, tn = best(fleet(1)), best(fleet(len(bags)))
res["run_fleet_1"] = t1
res["run_fleet_per_bag"] = [(b - a) / (len(bags) - 1) for a, b in zip(t1, tn)]
if profile:
    import cProfile, io, pstats
    pr = cProfile.Profile()
    pr.enable()
    fleet(len(bags))()
    pr.disable()
    s = io.StringIO()
    pstats.Stats(pr, stream=s).sort_stats("tottime").print_stats(25)
    res["profile"] = s.getvalue()
print("RESULT " + json.dumps(res))
"""


def make_snippets(root: Path, n: int) -> None:
    from bench_fleet import write_snippets   # the same snippets as bench_fleet's short-bag figure

    from vbi_ros.fleet.simfleet import FleetSpec, make_fleet

    spec = FleetSpec(n_bags=1)
    if not (root / "references").is_dir():
        make_fleet(root / "fleet", spec)
        os.symlink(root / "fleet" / "references", root / "references")
    write_snippets(root, spec, n)


def measure(src: Path, root: Path, repeat: int, profile: bool) -> dict:
    env = dict(os.environ, PYTHONPATH=str(src))
    r = subprocess.run([sys.executable, "-c", DRIVER, str(root), str(repeat), "1" if profile else "0"],
                       env=env, capture_output=True, text=True, cwd=str(root))
    line = [x for x in r.stdout.splitlines() if x.startswith("RESULT ")]
    if r.returncode != 0 or not line:
        raise SystemExit(f"driver failed for {src}:\n{r.stderr[-3000:]}")
    return json.loads(line[-1][7:])


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--bags", type=int, default=20)
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--baseline", default="main", help="git revision to compare with ('' to skip)")
    ap.add_argument("--keep", default=None, help="keep the snippets here (reused if present)")
    ap.add_argument("--profile", action="store_true")
    args = ap.parse_args()
    sys.path.insert(0, str(REPO))
    root = Path(args.keep or tempfile.mkdtemp(prefix="vbi-fleet-overhead-")).resolve()
    root.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    make_snippets(root, args.bags)
    print(f"{args.bags} snippets of 45 m in {root} ({time.perf_counter() - t0:.0f} s)")
    trees = []
    with tempfile.TemporaryDirectory(prefix="vbi-baseline-") as base:
        if args.baseline:
            rev = subprocess.run(["git", "-C", str(REPO), "rev-parse", "--short", args.baseline],
                                 capture_output=True, text=True, check=True).stdout.strip()
            arch = subprocess.run(["git", "-C", str(REPO), "archive", args.baseline, "vbi_ros"],
                                  capture_output=True, check=True).stdout
            subprocess.run(["tar", "-x", "-C", base], input=arch, check=True)
            trees.append((f"baseline {args.baseline} ({rev})", Path(base), False))
        trees.append(("this tree", REPO, args.profile))
        results = [(label, measure(src, root, args.repeat, prof)) for label, src, prof in trees]
    print(f"\nper-bag cost, {args.bags} short bags, workers=1 (threads), best of {args.repeat}; "
          f"CPU s of the process (wall s)")
    print(f"{'code':<26}{'process_bag':>20}{'run_fleet per bag':>22}{'fleet overhead':>20}{'run_fleet(1 bag)':>20}")
    for label, r in results:
        pb, rf, r1 = r["process_bag"], r["run_fleet_per_bag"], r["run_fleet_1"]
        print(f"{label:<26}{pb[0] * 1e3:>9.0f} ({pb[1] * 1e3:>4.0f}) ms{rf[0] * 1e3:>11.0f} ({rf[1] * 1e3:>4.0f}) ms"
              f"{(rf[0] - pb[0]) * 1e3:>9.0f} ({(rf[1] - pb[1]) * 1e3:>4.0f}) ms"
              f"{r1[0]:>11.2f} ({r1[1]:.2f}) s")
    print("target: run_fleet per bag <= 100 ms")
    for label, r in results:
        if r.get("profile"):
            print(f"\nprofile ({label}):\n{r['profile']}")
    if not args.keep:
        import shutil
        shutil.rmtree(root, ignore_errors=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
