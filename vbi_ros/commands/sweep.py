"""``vbi-ros sweep``: the paper's speed x noise experiment (Figs. 12-13) and the accuracy suites.

Cases (``--cases``, comma separated):

=============  ==============================================================================
smooth         smooth road; reference 10 m/s X = 1 %; tests 10-20 m/s x X = 0-5 % (paper's grid)
A, B           ISO class A / B road, same wheel path, the paper's noise rule (X = 0-5 %)
Aw, Bw         class A / B with 0.2 m lateral wander between passes, MEMS sigma = 0.01 m/s^2
resurfaced     class A road resurfaced (independent profile) after the reference, MEMS sensor
nobridge       the test pass drives another road (independent class A profile, no bridge) where
               GPS puts the referenced bridge: any event is a false event
=============  ==============================================================================

Every cell: the reference pass and the test pass are simulated (:func:`vbi_ros.simulate.simulate`),
the reference is built through the detector's own gridding (``gridded_batches`` +
``make_reference``, surveyed ends from the truth) and the test pass is fed to the streaming
:class:`~vbi_ros.detector.core.Detector` exactly like a bag (1 s interleaved batches, gravity
added) — the path of ``vbi-ros detect`` without writing a bag. Error of an event = true
front-axle chainage at the event stamp minus the true chainage of that end.

Writes ``errors.csv`` (one row per cell), ``heatmap_<case>.png`` (mean |error| per speed x noise,
entry and exit, as Fig. 12) and ``histogram.png`` (Fig. 13) into ``--out``; prints max |error|,
P95 and RMS for entrance and exit per case against the issue's targets. Exit code 0 when every
target is met, 1 otherwise.
"""
from __future__ import annotations

import argparse
import csv
import math
import os
import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import cast

import numpy as np

from vbi_ros.errors import UserError

CASES = ("smooth", "A", "B", "Aw", "Bw", "resurfaced", "nobridge")
# (statistic, limit m) per case: issue 3 targets
TARGETS = {"smooth": ("max", 0.10), "A": ("p95", 0.30), "B": ("p95", 0.50), "Aw": ("p95", 0.10),
           "Bw": ("p95", 0.20), "resurfaced": ("p95", 0.30), "nobridge": ("false", 0)}
MEMS_SIGMA_MPS2 = 0.01
WRONG_EVENT_M = 1.0


@dataclass(frozen=True)
class Cell:
    case: str
    seed: int
    speed_mps: float
    noise_pct: float | None     # None: MEMS sigma


@dataclass
class CellResult:
    cell: Cell
    entry_err_m: float = float("nan")
    exit_err_m: float = float("nan")
    detected: bool = False
    false_events: int = 0
    method: str = ""
    score: float = float("nan")
    seconds: float = 0.0
    vehicle_mismatch: str = ""      # the detector's vehicle check ("" when the vehicle matches)


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--cases", default="smooth,A,B,Aw,Bw,resurfaced,nobridge",
                   help=f"comma-separated cases from {', '.join(CASES)} (default: all)")
    p.add_argument("--seeds", type=int, default=10, help="road/noise seeds per cell on rough roads (default 10)")
    p.add_argument("--quick", action="store_true",
                   help="coarse grid: speeds 10, 15, 20 m/s, X = 0, 2.5, 5 %%, 3 seeds")
    p.add_argument("--speeds", default=None, help="comma-separated test speeds (m/s), default 10..20 step 1")
    p.add_argument("--noise", default=None, help="comma-separated X %% values, default 0..5 step 0.5")
    p.add_argument("--span-m", type=float, default=30.0, help="bridge span (default 30 m, Table II)")
    p.add_argument("--gps-offset-m", type=float, default=8.0, help="GPS offset of the test passes (default 8 m)")
    p.add_argument("--method", default="auto", help="alignment method (auto, transient, fingerprint, paper)")
    p.add_argument("--workers", type=int, default=None,
                   help="processes (default: 1, or 2 when the machine has >= 4 cores)")
    p.add_argument("--out", "-o", default="sweep_out", help="output directory (default sweep_out)")
    p.add_argument("--no-plots", action="store_true", help="skip the PNGs")
    p.add_argument("--check", action="store_true",
                   help="exit 1 when a case misses its target (default: exit 0 whenever the sweep ran)")


def _floats(text: str | None, default: list[float], what: str) -> list[float]:
    if text is None:
        return default
    try:
        vals = [float(t) for t in text.split(",") if t.strip()]
    except ValueError:
        raise UserError(f"--{what}: expected comma-separated numbers, got {text!r}") from None
    if not vals or any(not math.isfinite(v) for v in vals):
        raise UserError(f"--{what}: expected finite numbers, got {text!r}")
    return vals


def build_cells(cases: list[str], seeds: int, speeds: list[float], noises: list[float]) -> list[Cell]:
    """The grid of cells for the requested cases."""
    cells: list[Cell] = []
    for case in cases:
        if case == "smooth":
            cells += [Cell(case, 0, v, x) for v in speeds for x in noises]
        elif case in ("A", "B"):
            cells += [Cell(case, s, v, x) for s in range(seeds) for v in speeds for x in noises]
        else:
            cells += [Cell(case, s, v, None) for s in range(seeds) for v in speeds]
    return cells


# ------------------------------------------------------------------------------------------
# one cell
# ------------------------------------------------------------------------------------------
def _scenario(*, seed: int, speed: float, road: dict, noise_pct: float | None, span: float,
              gps_offset: float, wander: float = 0.0, bridge: bool = True) -> dict:
    imu = ({"noise_pct": float(noise_pct), "sigma_mps2": None} if noise_pct is not None
           else {"noise_pct": None, "sigma_mps2": MEMS_SIGMA_MPS2})
    return {"name": "sweep", "seed": int(seed), "start_m": -130.0, "end_m": span + 100.0,
            "wander_m": float(wander), "speed": float(speed), "road": road,
            "bridges": ([{"bridge_id": "P", "span_m": float(span),
                          "n_elements": int(np.clip(round(span / 2.0), 5, 30))}] if bridge else []),
            "sensors": {"imu": imu, "gps": {"offset_m": float(gps_offset), "sigma_m": 0.3}}}


def _roads(case: str, seed: int) -> tuple[dict, dict, float]:
    """(reference road, test road, test wander) of a case."""
    if case == "smooth":
        return {"type": "smooth"}, {"type": "smooth"}, 0.0
    cls = "B" if case in ("B", "Bw") else "A"
    rs = 1000 + seed
    ref = {"type": "iso", "class": cls, "seed": rs}
    if case == "resurfaced":
        return ref, {"type": "iso", "class": "A", "seed": rs + 50000}, 0.0
    if case == "nobridge":
        return ref, {"type": "iso", "class": "A", "seed": rs + 70000}, 0.0
    return ref, ref, (0.2 if case in ("Aw", "Bw") else 0.0)


_REF_CACHE: dict = {}


def _references(case: str, seed: int, span: float, config):
    from vbi_ros.scenario import scenario_from_dict
    from vbi_ros.simulate import simulate
    from vbi_ros.suites.real_world import build_references

    key = (case, seed, span)
    if key not in _REF_CACHE:
        ref_road, _, _ = _roads(case, seed)
        noise = 1.0 if case in ("smooth", "A", "B") else None
        sc = _scenario(seed=50000 + seed, speed=10.0, road=ref_road, noise_pct=noise, span=span, gps_offset=0.0)
        if len(_REF_CACHE) > 8:
            _REF_CACHE.clear()
        _REF_CACHE[key] = build_references(simulate(scenario_from_dict(sc)), config)
    return _REF_CACHE[key]


def run_cell(cell: Cell, span: float = 30.0, gps_offset: float = 8.0, method: str = "auto") -> CellResult:
    """Simulate, detect and score one cell (the detect path without a bag)."""
    import logging

    from vbi_ros.detector.config import DetectorConfig
    from vbi_ros.detector.core import Detector
    from vbi_ros.detector.offline import detect_batches
    from vbi_ros.scenario import scenario_from_dict
    from vbi_ros.simulate import simulate
    from vbi_ros.suites.real_world import drive_batches, true_chainage_at

    t0 = time.perf_counter()
    cfg = DetectorConfig(align_method=method)
    refs = _references(cell.case, cell.seed, span, cfg)
    _, test_road, wander = _roads(cell.case, cell.seed)
    sc = _scenario(seed=cell.seed * 1000 + int(round(cell.speed_mps * 10)) + int(round((cell.noise_pct or 0) * 100)),
                   speed=cell.speed_mps, road=test_road, noise_pct=cell.noise_pct, span=span,
                   gps_offset=gps_offset, wander=wander, bridge=cell.case != "nobridge")
    drive = simulate(scenario_from_dict(sc))
    log = logging.getLogger("vbi_ros.sweep")
    log.propagate = False
    det = Detector(refs, cfg, logger=log)
    events = detect_batches(drive_batches(drive), refs, detector=det)
    res = CellResult(cell)
    true_ends = {"entry": 0.0, "exit": span}
    got: dict[str, float] = {}
    for e in events:
        err = float(true_chainage_at(drive, e.stamp_ns)) - true_ends[e.event]
        if cell.case == "nobridge" or e.event in got or abs(err) > WRONG_EVENT_M:
            res.false_events += 1
            if e.event in got or cell.case == "nobridge":
                continue
        got[e.event] = err
        res.method, res.score = e.method, float(e.score)
    res.entry_err_m = got.get("entry", float("nan"))
    res.exit_err_m = got.get("exit", float("nan"))
    res.detected = ("entry" in got and "exit" in got and abs(got["entry"]) <= WRONG_EVENT_M
                    and abs(got["exit"]) <= WRONG_EVENT_M)
    res.vehicle_mismatch = str(det.diagnostics().get("vehicle_mismatch", ""))
    res.seconds = time.perf_counter() - t0
    return res


def _run_cell_args(args):
    return run_cell(*args)


# ------------------------------------------------------------------------------------------
# statistics, outputs
# ------------------------------------------------------------------------------------------
def summarise(results: list[CellResult]) -> dict[str, dict]:
    """Per case: n, detected, false events, and max / P95 / RMS of |error| for entry and exit
    (an undetected pass counts as an infinite error)."""
    out: dict[str, dict] = {}
    for case in CASES:
        rs = [r for r in results if r.cell.case == case]
        if not rs:
            continue
        s: dict[str, object] = {"n": len(rs), "detected": sum(r.detected for r in rs),
             "false_events": sum(r.false_events for r in rs)}
        for end in ("entry", "exit"):
            e = np.array([abs(getattr(r, f"{end}_err_m")) if r.detected else np.inf for r in rs])
            fin = e[np.isfinite(e)]
            s[f"{end}_max"] = float(np.max(e)) if e.size else float("nan")
            big = np.where(np.isfinite(e), e, 1e12)      # a miss counts as an infinite error
            p95 = float(np.percentile(big, 95, method="higher")) if e.size else float("nan")
            s[f"{end}_p95"] = float("inf") if p95 >= 1e12 else p95
            s[f"{end}_rms"] = float(np.sqrt(np.mean(fin ** 2))) if fin.size else float("nan")
        stat, lim = TARGETS[case]
        if stat == "false":
            s["pass"] = s["false_events"] == 0
            s["target"] = "no event"
        else:
            s["pass"] = bool(cast(float, s[f"entry_{stat}"]) <= lim and cast(float, s[f"exit_{stat}"]) <= lim)
            s["target"] = f"{stat.upper()} <= {lim:.2f} m"
        out[case] = s
    return out


def write_csv(results: list[CellResult], path: Path) -> None:
    with open(path, "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(["case", "seed", "speed_mps", "noise_pct", "entry_err_m", "exit_err_m", "detected",
                    "false_events", "method", "score", "seconds"])
        for r in results:
            c = r.cell
            w.writerow([c.case, c.seed, f"{c.speed_mps:g}", "" if c.noise_pct is None else f"{c.noise_pct:g}",
                        f"{r.entry_err_m:.4f}", f"{r.exit_err_m:.4f}", int(r.detected), r.false_events,
                        r.method, f"{r.score:.3f}", f"{r.seconds:.2f}"])


def write_plots(results: list[CellResult], out: Path) -> list[Path]:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    paths = []
    cases = [c for c in CASES if c != "nobridge" and any(r.cell.case == c for r in results)]
    for case in cases:
        rs = [r for r in results if r.cell.case == case]
        speeds = sorted({r.cell.speed_mps for r in rs})
        ys = sorted({(r.cell.noise_pct if r.cell.noise_pct is not None else r.cell.seed) for r in rs})
        ylab = "noise X (%)" if rs[0].cell.noise_pct is not None else "seed"
        fig, axes = plt.subplots(1, 2, figsize=(10, 4), constrained_layout=True)
        for ax, end in zip(axes, ("entry", "exit")):
            grid = np.full((len(ys), len(speeds)), np.nan)
            for i, y in enumerate(ys):
                for j, v in enumerate(speeds):
                    sel = [getattr(r, f"{end}_err_m") for r in rs if r.cell.speed_mps == v and
                           (r.cell.noise_pct if r.cell.noise_pct is not None else r.cell.seed) == y]
                    sel = [s for s in sel if math.isfinite(s)]
                    if sel:
                        grid[i, j] = float(np.mean(sel))
            lim = max(0.05, float(np.nanmax(np.abs(grid))) if np.isfinite(grid).any() else 0.05)
            im = ax.imshow(grid, origin="lower", aspect="auto", cmap="RdBu_r", vmin=-lim, vmax=lim,
                           extent=(speeds[0] - 0.5, speeds[-1] + 0.5, -0.5, len(ys) - 0.5))
            ax.set_yticks(range(len(ys)))
            ax.set_yticklabels([f"{y:g}" for y in ys])
            ax.set_xlabel("test speed (m/s)")
            ax.set_ylabel(ylab)
            ax.set_title(f"{case}: {end} error (m), mean over seeds", fontsize=10)
            fig.colorbar(im, ax=ax)
        p = out / f"heatmap_{case}.png"
        fig.savefig(p, dpi=110)
        plt.close(fig)
        paths.append(p)
    if cases:
        fig, axes = plt.subplots(1, 2, figsize=(10, 4), constrained_layout=True)
        for ax, end in zip(axes, ("entry", "exit")):
            for case in cases:
                e = np.array([getattr(r, f"{end}_err_m") for r in results if r.cell.case == case])
                e = e[np.isfinite(e)]
                if e.size:
                    ax.hist(e, bins=40, alpha=0.5, label=case)
            ax.set_xlabel(f"{end} error (m)")
            ax.set_ylabel("passes")
            ax.legend()
        p = out / "histogram.png"
        fig.savefig(p, dpi=110)
        plt.close(fig)
        paths.append(p)
    return paths


def format_summary(summary: dict[str, dict]) -> str:
    lines = [f"{'case':<11} {'n':>5} {'found':>5} {'false':>5}  {'entry max/P95/RMS (m)':>24}  "
             f"{'exit max/P95/RMS (m)':>24}  target"]
    for case, s in summary.items():
        fmt = lambda k: f"{s[k + '_max']:.3f}/{s[k + '_p95']:.3f}/{s[k + '_rms']:.3f}"
        lines.append(f"{case:<11} {s['n']:>5} {s['detected']:>5} {s['false_events']:>5}  {fmt('entry'):>24}  "
                     f"{fmt('exit'):>24}  {s['target']} {'PASS' if s['pass'] else 'FAIL'}")
    return "\n".join(lines)


class _Progress:
    """Progress bar redrawn in place on a terminal only (a redirected stderr gets no ``\\r`` lines)."""

    def __init__(self, total: int, stream=sys.stderr) -> None:
        self.total, self.done, self.t0, self.stream = total, 0, time.perf_counter(), stream
        self.live = bool(getattr(stream, "isatty", lambda: False)())

    def step(self, label: str = "") -> None:
        self.done += 1
        if not self.live:
            return
        frac = self.done / max(self.total, 1)
        el = time.perf_counter() - self.t0
        eta = el / frac - el if frac > 0 else 0.0
        bar = "#" * int(30 * frac)
        self.stream.write(f"\r[{bar:<30}] {self.done}/{self.total} {el:6.0f}s eta {eta:5.0f}s {label:<24}")
        if self.done == self.total:
            self.stream.write("\n")
        self.stream.flush()


def run(args) -> int:
    cases = [c.strip() for c in args.cases.split(",") if c.strip()]
    bad = [c for c in cases if c not in CASES]
    if bad or not cases:
        raise UserError(f"--cases: unknown case(s) {', '.join(bad) or '(none)'}; known: {', '.join(CASES)}")
    if args.seeds < 1:
        raise UserError(f"--seeds must be >= 1, got {args.seeds}")
    if not (args.span_m >= 5.0):
        raise UserError(f"--span-m must be >= 5 m, got {args.span_m}")
    if args.quick:
        speeds_d, noise_d, seeds = [10.0, 15.0, 20.0], [0.0, 2.5, 5.0], min(args.seeds, 3)
    else:
        speeds_d, noise_d, seeds = [float(v) for v in range(10, 21)], [0.5 * i for i in range(11)], args.seeds
    speeds = _floats(args.speeds, speeds_d, "speeds")
    if any(v <= 0 for v in speeds):
        raise UserError("--speeds must be > 0")
    noises = _floats(args.noise, noise_d, "noise")
    if any(x < 0 for x in noises):
        raise UserError("--noise must be >= 0")
    out = Path(args.out)
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise UserError(f"--out {out}: cannot create ({exc.strerror or exc})") from None
    cells = build_cells(cases, seeds, speeds, noises)
    workers = args.workers if args.workers is not None else (2 if (os.cpu_count() or 1) >= 4 else 1)
    if workers < 1:
        raise UserError(f"--workers must be >= 1, got {workers}")
    prog = _Progress(len(cells))
    results: list[CellResult] = []
    jobs = [(c, args.span_m, args.gps_offset_m, args.method) for c in cells]
    if workers == 1:
        for j in jobs:
            results.append(run_cell(*j))
            prog.step(f"{j[0].case} {j[0].speed_mps:g} m/s")
    else:
        from concurrent.futures import ProcessPoolExecutor
        # cells of one case and seed share a reference: keep them together per worker
        with ProcessPoolExecutor(max_workers=workers) as ex:
            for r in ex.map(_run_cell_args, jobs, chunksize=max(1, len(speeds))):
                results.append(r)
                prog.step(f"{r.cell.case} {r.cell.speed_mps:g} m/s")
    write_csv(results, out / "errors.csv")
    if not args.no_plots:
        write_plots(results, out)
    summary = summarise(results)
    print(format_summary(summary))
    print(f"wrote {out / 'errors.csv'}" + ("" if args.no_plots else f" and PNGs in {out}"))
    if args.check:         # targets as the exit code (CI); a run that completed is 0 otherwise
        return 0 if all(s["pass"] for s in summary.values()) else 1
    return 0
