"""Fuzz run of the bag reader and the reference loader (issue 11): thousands of mutated inputs
(hypothesis, the mutations of test/fuzz_inputs.py), each read or refused with BagError /
ReferenceFileError; prints the counts, the outcome split, the largest traced peak per input and
the process RSS before and after, against the bound the test uses.

    python bench/bench_fuzz.py [--bags 3000] [--references 2000]
"""
from __future__ import annotations

import argparse
import resource
import sys
import tempfile
import time
from collections import Counter
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))
sys.path.insert(0, str(REPO / "test"))

from fuzz_inputs import (
    MEMORY_BOUND_B,
    apply,
    bag_seeds,
    mutations,
    read_or_refuse_bag,
    read_or_refuse_reference,
    reference_seed,
    traced,
)
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st


def rss_mb() -> float:
    with open("/proc/self/status") as fh:
        for line in fh:
            if line.startswith("VmRSS:"):
                return int(line.split()[1]) / 1024
    return float("nan")


def run(kind: str, n: int, seeds: dict[str, bytes], work: Path) -> tuple[Counter, int, list]:
    outcomes: Counter = Counter()
    peak = [0]
    failures: list = []

    @settings(max_examples=n, deadline=None, database=None,
              suppress_health_check=list(HealthCheck))
    @given(data=st.data())
    def one(data):
        name = data.draw(st.sampled_from(sorted(seeds)))
        edits = data.draw(mutations(len(seeds[name])))
        p = work / (f"m.{kind}")
        p.write_bytes(apply(seeds[name], edits))
        fn = read_or_refuse_bag if kind == "mcap" else read_or_refuse_reference
        try:
            outcome, pk = traced(fn, p)
        except Exception as exc:  # noqa: BLE001 - counted: the fuzz target is "no other error"
            failures.append((name, edits, f"{type(exc).__name__}: {exc}"))
            outcomes["other error"] += 1
            return
        outcomes[outcome] += 1
        peak[0] = max(peak[0], pk)

    one()
    return outcomes, peak[0], failures


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--bags", type=int, default=3000)
    ap.add_argument("--references", type=int, default=2000)
    args = ap.parse_args(argv)
    import logging
    logging.disable(logging.WARNING)   # truncated/corrupt inputs log a warning each
    work = Path(tempfile.mkdtemp(prefix="vbi_fuzz_"))
    seeds = bag_seeds(work)
    rss0 = rss_mb()
    total_bad = 0
    for kind, n, s in (("mcap", args.bags, seeds), ("npz", args.references, {"B1": reference_seed()})):
        t0 = time.perf_counter()
        outcomes, peak, failures = run(kind, n, s, work)
        total_bad += len(failures)
        print(f"{kind:4s}: {sum(outcomes.values())} mutated inputs in {time.perf_counter() - t0:.0f} s: "
              f"{dict(outcomes)}; largest traced peak {peak / 2**20:.1f} MiB "
              f"(bound {MEMORY_BOUND_B / 2**20:.0f} MiB)")
        for f in failures[:5]:
            print("   other error:", f)
    print(f"RSS {rss0:.0f} MiB before, {rss_mb():.0f} MiB after; max RSS "
          f"{resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024:.0f} MiB")
    return 1 if total_bad else 0


if __name__ == "__main__":
    sys.exit(main())
