"""``vbi-ros simulate [SCENARIO.yaml] -o BAG [--csv FILE] [--plot PNG]``: one simulated drive.

Without a scenario file the paper's case is simulated (``vbi_ros/config/paper.yaml``). The
shorthand flags override the file. An invalid scenario exits with code 2 and one line naming
the field; the bag is written beside the target and renamed on success (no partial bag).
"""
from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np

from vbi_ros.errors import ScenarioError, UserError
from vbi_ros.outputs import atomic_output, check_output_path

ROAD_CLASSES = ("A", "B", "C", "D", "E")


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("scenario", nargs="?", help="scenario YAML (default: the paper's case)")
    parser.add_argument("-o", "--output", metavar="BAG", help="rosbag2 MCAP directory to write")
    parser.add_argument("--csv", metavar="FILE", help="also write the noise-free per-step trace CSV")
    parser.add_argument("--plot", metavar="PNG", help="also draw the drive (accelerations, subtraction, deflection)")
    parser.add_argument("--force", action="store_true", help="replace an existing bag")
    parser.add_argument("--compression", choices=["none", "zstd"], default="zstd", help="MCAP chunk compression (default zstd: ~12x smaller, faster to read)")
    g = parser.add_argument_group("overrides (replace the scenario file's values)")
    g.add_argument("--speed", type=float, metavar="MPS", help="constant speed (replaces any speed profile)")
    g.add_argument("--road", metavar="ROAD", help="smooth | A | B | C | D | E | PATH.csv")
    g.add_argument("--seed", type=int, metavar="N", help="sensor-noise seed (and road seed unless road.seed is set)")
    g.add_argument("--road-seed", type=int, metavar="N", help="road surface seed")
    g.add_argument("--noise-pct", type=float, metavar="X", help="paper's noise rule: 3.5 sigma = X %% of max |acc|")
    g.add_argument("--sigma-mps2", type=float, metavar="S", help="absolute accelerometer noise sigma (m/s^2)")
    g.add_argument("--gps-offset-m", type=float, metavar="M", help="constant along-road GPS error")
    g.add_argument("--wander-m", type=float, metavar="M", help="lateral offset of the wheel path")
    g.add_argument("--start-m", type=float, metavar="M", help="front-axle start chainage")
    g.add_argument("--end-m", type=float, metavar="M", help="front-axle end chainage")
    g.add_argument("--fs-hz", type=float, metavar="HZ", help="accelerometer sampling rate")


def overrides_from_args(args: argparse.Namespace) -> dict:
    """The nested scenario dict that the shorthand flags stand for."""
    o: dict = {}
    if args.speed is not None:
        o["speed"] = {"initial_mps": args.speed, "segments": []}
    if args.road is not None:
        o["road"] = _road_override(args.road)
    if args.road_seed is not None:
        o.setdefault("road", {})["seed"] = args.road_seed
    if args.seed is not None:
        o["seed"] = args.seed
    imu: dict = {}
    if args.noise_pct is not None and args.sigma_mps2 is not None:
        raise ScenarioError("--noise-pct and --sigma-mps2: give only one")
    if args.noise_pct is not None:
        imu = {"noise_pct": args.noise_pct, "sigma_mps2": None}
    if args.sigma_mps2 is not None:
        imu = {"noise_pct": None, "sigma_mps2": args.sigma_mps2}
    if args.fs_hz is not None:
        imu["fs_hz"] = args.fs_hz
    if imu:
        o.setdefault("sensors", {})["imu"] = imu
    if args.gps_offset_m is not None:
        o.setdefault("sensors", {})["gps"] = {"offset_m": args.gps_offset_m}
    for flag, key in (("wander_m", "wander_m"), ("start_m", "start_m"), ("end_m", "end_m")):
        if getattr(args, flag) is not None:
            o[key] = getattr(args, flag)
    return o


def _road_override(value: str) -> dict:
    clear = {"class": None, "gd_n0_m3": None, "csv": None}
    if value.lower() == "smooth":
        return {**clear, "type": "smooth"}
    if value.upper() in ROAD_CLASSES:
        return {**clear, "type": "iso", "class": value.upper()}
    if value.lower().endswith(".csv") or Path(value).exists():
        return {**clear, "type": "csv", "csv": str(Path(value).resolve())}
    raise ScenarioError(f"--road must be smooth, A, B, C, D, E or a PATH.csv, got {value!r}")


def default_scenario_path() -> Path:
    return Path(__file__).resolve().parents[1] / "config" / "paper.yaml"


def run(args: argparse.Namespace) -> int:
    from vbi_ros.scenario import load_scenario
    from vbi_ros.simulate import simulate, write_trace_csv

    if not (args.output or args.csv or args.plot):
        raise UserError("nothing to write: give -o BAG and/or --csv FILE / --plot PNG")
    if args.output and Path(args.output).exists() and not args.force:
        raise UserError(f"-o {args.output}: exists already (use --force to replace it)")
    for flag, target in (("-o", args.output), ("--csv", args.csv), ("--plot", args.plot)):
        if target:  # a missing directory is refused, never created
            check_output_path(target, flag, allow_dir=flag == "-o")
    path = args.scenario
    if path is None and default_scenario_path().is_file():
        path = default_scenario_path()
    scenario = load_scenario(path, overrides=overrides_from_args(args))
    wall0 = time.perf_counter()
    drive = simulate(scenario)
    wall_sim = time.perf_counter() - wall0
    outputs = []
    if args.output:
        from vbi_ros.bag.writer import write_drive_bag
        written = write_drive_bag(drive, args.output, overwrite=bool(args.force),
                                  compression=None if args.compression in (None, "none") else args.compression)
        outputs.append(str(written))
    if args.csv:
        outputs.append(str(write_trace_csv(drive, args.csv)))
    if args.plot:
        outputs.append(str(plot_drive(drive, args.plot)))
    wall = time.perf_counter() - wall0
    duration = drive.metadata.get("duration_s", float(drive.trace.t_s[-1]))
    bridges = ", ".join(f"{b.bridge_id} {b.entry_chainage_m:g}..{b.exit_chainage_m:g} m" for b in drive.bridges)
    print(f"simulated {scenario.name!r}: {duration:.2f} s, {drive.imu.t_s.size} IMU samples at "
          f"{drive.fs_hz:g} Hz, {len(drive.bridges)} bridge(s){' (' + bridges + ')' if bridges else ''}, "
          f"front axle {scenario.start_m:g}..{scenario.end_m:g} m, wall {wall:.2f} s "
          f"(physics+sensors {wall_sim:.2f} s) -> {', '.join(outputs)}")
    return 0


def _resample_at(x_grid, x, y):
    """y(x) at x_grid for a non-decreasing x (stops give repeated x: keep the first sample)."""
    keep = np.concatenate([[True], np.diff(x) > 0])
    return np.interp(x_grid, x[keep], y[keep], left=np.nan, right=np.nan)


def plot_drive(drive, path: str | Path) -> Path:
    """Axle accelerations vs chainage, their spatially synchronised subtraction S1 - S2 (Eq. 12),
    and the first bridge's midspan deflection; bridges shaded. Matplotlib Agg backend."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    path = Path(path)
    tr, imu = drive.trace, drive.imu
    x_f = np.interp(imu.t_s, tr.t_s, tr.x_front_m)
    x_r = x_f - drive.wheelbase_m
    lo, hi = float(x_f[0]), float(x_r[-1])
    grid = np.arange(lo, hi, 0.01) if hi > lo else np.array([lo])
    s1 = _resample_at(grid, x_f, imu.acc_front_mps2)
    s2 = _resample_at(grid, x_r, imu.acc_rear_mps2)
    # long drives: draw at most ~200k points per line (decimated display only)
    k = max(1, x_f.size // 200_000)
    kg = max(1, grid.size // 200_000)
    kt = max(1, tr.t_s.size // 200_000)
    fig, axes = plt.subplots(3, 1, figsize=(10, 8), sharex=True)
    axes[0].plot(x_f[::k], imu.acc_front_mps2[::k], lw=0.6, label="front axle S1")
    axes[0].plot(x_r[::k], imu.acc_rear_mps2[::k], lw=0.6, alpha=0.7, label="rear axle S2")
    axes[0].set_ylabel("acceleration (m/s²)")
    axes[0].legend(loc="upper right", fontsize=8)
    axes[1].plot(grid[::kg], (s1 - s2)[::kg], lw=0.6, color="k")
    axes[1].set_ylabel("S1 − S2 (m/s²)")
    axes[2].plot(tr.x_front_m[::kt], tr.midspan_disp_m[::kt] * 1e3, lw=0.8, color="C2")
    axes[2].set_ylabel("midspan deflection (mm)")
    axes[2].set_xlabel("front-axle chainage (m); S1, S2 at their own axle chainage")
    for ax in axes:
        for b in drive.bridges:
            ax.axvspan(b.entry_chainage_m, b.exit_chainage_m, color="0.9", zorder=0)
        ax.grid(alpha=0.3)
    sc = drive.metadata.get("scenario", {})
    speed = sc.get("speed", {})
    sigma = (imu.sigma_front_mps2, imu.sigma_rear_mps2)
    fig.suptitle(f"{sc.get('name', 'drive')}: road {sc.get('road', {}).get('type', '?')}"
                 f"{' ' + str(sc['road']['class']) if sc.get('road', {}).get('class') else ''}, "
                 f"initial speed {speed.get('initial_mps', float('nan')):g} m/s, "
                 f"noise σ = {sigma[0]:.3g} / {sigma[1]:.3g} m/s²", fontsize=10)
    fig.tight_layout()
    try:
        with atomic_output(path, "wb", what="--plot") as fh:
            fig.savefig(fh, dpi=110, format=path.suffix.lstrip(".").lower() or "png")
    finally:
        plt.close(fig)
    return path
