"""Scenario -> :class:`vbi_ros.drive.Drive`: kinematics, road, coupled physics, sensors.

1. The speed profile is integrated (piecewise constant acceleration, exact) to the front-axle
   chainage at every solver step; the rear axle is one wheelbase behind.
2. The road R(x) is evaluated under both axles along the wheel path ``wander_m`` (Eqs. 8-9).
3. :func:`vbi_ros.physics.coupled.simulate_coupled` solves Eqs. 1-9.
4. Sensors: axle accelerations decimated to the IMU rate plus white noise (the paper's rule or
   an absolute sigma), odometry and ground truth at the odometry rate, GPS fixes.
"""
from __future__ import annotations

import functools
from pathlib import Path

import numpy as np

from vbi_ros.drive import BridgeSite, Drive, ImuSeries, SimulationTrace, TruthSeries
from vbi_ros.errors import ScenarioError, UserError
from vbi_ros.physics import road as road_mod
from vbi_ros.physics.coupled import simulate_coupled
from vbi_ros.scenario import Scenario, scenario_to_dict, speed_plan, validate_scenario
from vbi_ros.sensors import decimate_zero_phase, gps_fixes, imu_sigma_mps2, add_white_noise, odometry

# independent random streams per sensor: np.random.default_rng([seed, STREAM])
STREAM_IMU_FRONT, STREAM_IMU_REAR, STREAM_GPS = 1, 2, 3
PATCH_SEED_OFFSET = 1000

TRACE_CSV_COLUMNS = (
    "t_s", "x_front_m", "x_rear_m", "acc_front_axle_m_s2", "acc_rear_axle_m_s2",
    "bridge_midspan_disp_m", "profile_under_front_m", "profile_under_rear_m",
    "contact_force_front_N", "contact_force_rear_N",
)


@functools.lru_cache(maxsize=6)
def _iso_surface(gd: float, waviness: float, n_min: float, n_max: float, seed: int,
                 period_m: float) -> road_mod.IsoSurface:
    """Surfaces are reused across drives (a sweep drives the same road many times)."""
    return road_mod.IsoSurface(gd, waviness=waviness, n_min_cpm=n_min, n_max_cpm=n_max,
                               seed=seed, period_m=period_m)


def build_road(s: Scenario) -> road_mod.Road:
    """The road surface of a scenario (base type plus features), before the fade-in."""
    r = s.road
    if r.type == "smooth":
        base: road_mod.Road = road_mod.SmoothRoad()
    elif r.type == "iso":
        base = _iso_surface(r.gd(), r.waviness, r.n_min_cpm, r.n_max_cpm, s.road_seed, r.period_m)
    elif r.type == "csv":
        base = road_mod.CsvRoad(r.csv)
    else:
        raise ScenarioError(f"road.type must be smooth, iso or csv, got {r.type!r}")
    if not r.features:
        return base
    feats = []
    for i, f in enumerate(r.features):
        if f.type in ("pothole", "joint"):
            feats.append(road_mod.Dip(f.at_m, f.length_m, f.depth_m))
        else:
            gd = f.gd_n0_m3 if f.gd_n0_m3 is not None else road_mod.ISO_CLASSES_M3[str(f.road_class).upper()]
            seed = f.seed if f.seed is not None else s.road_seed + PATCH_SEED_OFFSET + i
            surf = _iso_surface(float(gd), r.waviness, r.n_min_cpm, r.n_max_cpm, int(seed), r.period_m)
            feats.append(road_mod.Patch(surf, f.from_m, f.to_m))
    return road_mod.RoadWithFeatures(base, feats)


def road_line(s: Scenario) -> road_mod.FadedLine:
    """R(x) along the scenario's wheel path, faded in from ``start_m`` (not for a smooth road)."""
    fade = s.road.fade_in_m if s.road.type != "smooth" else 0.0
    return road_mod.FadedLine(build_road(s), y_m=float(s.wander_m), x_start_m=float(s.start_m),
                              fade_in_m=float(fade))


def _add_traffic(s: Scenario, t, x_front, x_rear, r_front, r_rear) -> np.ndarray:
    """Add the deck deflection under the other vehicles (:mod:`vbi_ros.physics.traffic`) to the
    road under each wheel (in place); returns its share of the first bridge's midspan deflection."""
    mid = np.zeros(len(t))
    if not s.traffic:
        return mid
    from vbi_ros.physics.beam import assemble_beam
    from vbi_ros.physics.traffic import traffic_deflection_m
    for j, b in enumerate(s.bridges):
        model = assemble_beam(b)
        r_front += traffic_deflection_m(model, s.traffic, t, x_front, b.start_chainage_m)
        r_rear += traffic_deflection_m(model, s.traffic, t, x_rear, b.start_chainage_m)
        if j == 0:
            mid += traffic_deflection_m(model, s.traffic, t, np.full(len(t), b.start_chainage_m + 0.5 * b.span_m),
                                        b.start_chainage_m)
    return mid


def simulate(s: Scenario) -> Drive:
    """Simulate one drive of the scenario (validated first); deterministic for a given seed."""
    validate_scenario(s)
    plan = speed_plan(s.speed, s.start_m, s.end_m)
    solver_hz = s.solver_hz
    dt = 1.0 / solver_hz
    t = plan.sample_times_s(solver_hz)
    x_front = plan.position_m(t)
    wheelbase = s.vehicle.wheelbase_m
    x_rear = x_front - wheelbase
    line = road_line(s)
    r_front, r_rear = line(x_front), line(x_rear)
    traffic_mid = _add_traffic(s, t, x_front, x_rear, r_front, r_rear)
    res = simulate_coupled(s.vehicle, list(s.bridges), x_front, r_front, r_rear, dt,
                           vehicle_dynamics=s.vehicle_dynamics)
    acc_f = np.asarray(res.acc_front_axle_mps2, dtype=float)
    acc_r = np.asarray(res.acc_rear_axle_mps2, dtype=float)
    n = t.size
    midspan = (np.asarray(res.bridge_midspan_disp_m)[:, 0] + traffic_mid if s.bridges else np.full(n, np.nan))
    force = np.asarray(res.contact_force_n, dtype=float)
    trace = SimulationTrace(t_s=t, x_front_m=x_front, x_rear_m=x_rear, acc_front_mps2=acc_f,
                            acc_rear_mps2=acc_r, midspan_disp_m=midspan,
                            profile_under_front_m=r_front, profile_under_rear_m=r_rear,
                            contact_force_front_n=force[:, 0], contact_force_rear_n=force[:, 1])

    imu_spec = s.sensors.imu
    q = int(round(solver_hz / imu_spec.fs_hz))
    clean_f = decimate_zero_phase(acc_f, q)
    clean_r = decimate_zero_phase(acc_r, q)
    t_imu = np.arange(clean_f.size) / float(imu_spec.fs_hz)
    sig_f = imu_sigma_mps2(clean_f, imu_spec.noise_pct, imu_spec.sigma_mps2)
    sig_r = imu_sigma_mps2(clean_r, imu_spec.noise_pct, imu_spec.sigma_mps2)
    meas_f = add_white_noise(clean_f, sig_f, np.random.default_rng([s.seed, STREAM_IMU_FRONT]))
    meas_r = add_white_noise(clean_r, sig_r, np.random.default_rng([s.seed, STREAM_IMU_REAR]))
    imu = ImuSeries(t_s=t_imu, acc_front_mps2=meas_f, acc_rear_mps2=meas_r,
                    sigma_front_mps2=sig_f, sigma_rear_mps2=sig_r)

    odo = s.sensors.odom
    t_odo = plan.sample_times_s(odo.rate_hz)
    x_odo, v_odo = plan.position_m(t_odo), plan.speed_mps(t_odo)
    odom = odometry(t_odo, x_odo, v_odo, odo.scale_error)
    truth = TruthSeries(t_s=t_odo, chainage_m=x_odo, speed_mps=v_odo)

    g = s.sensors.gps
    gps = gps_fixes(plan.sample_times_s(g.rate_hz), plan.position_m, offset_m=g.offset_m,
                    sigma_m=g.sigma_m, origin_lat_deg=s.route.origin_lat_deg,
                    origin_lon_deg=s.route.origin_lon_deg, heading_deg=s.route.heading_deg,
                    altitude_m=s.route.altitude_m, rng=np.random.default_rng([s.seed, STREAM_GPS]),
                    lag_s=g.lag_s, dropouts=g.dropouts, jumps=g.jumps)

    metadata = {
        "generator": "vbi_ros.simulate",
        "scenario": scenario_to_dict(s),
        "gravity_mps2": float(s.vehicle.gravity_mps2),
        "solver_rate_hz": float(solver_hz),
        "duration_s": float(plan.end_s),
        "noise_free_max_abs_acc_mps2": [float(np.max(np.abs(clean_f), initial=0.0)),
                                        float(np.max(np.abs(clean_r), initial=0.0))],
        "road_rms_m": float(np.std(r_front)),
    }
    bridges = [BridgeSite(b.bridge_id, float(b.start_chainage_m), float(b.end_chainage_m))
               for b in sorted(s.bridges, key=lambda b: b.start_chainage_m)]
    return Drive(t0_ns=int(s.t0_ns), fs_hz=float(imu_spec.fs_hz), imu=imu, odom=odom, gps=gps,
                 truth=truth, trace=trace, bridges=bridges, wheelbase_m=float(wheelbase),
                 metadata=metadata)


def write_trace_csv(drive: Drive, path: str | Path) -> Path:
    """Write the noise-free per-step trace (issue 2's CSV columns; NaN contact force off bridges)."""
    tr = drive.trace
    cols = [tr.t_s, tr.x_front_m, tr.x_rear_m, tr.acc_front_mps2, tr.acc_rear_mps2, tr.midspan_disp_m,
            tr.profile_under_front_m, tr.profile_under_rear_m, tr.contact_force_front_n,
            tr.contact_force_rear_n]
    path = Path(path)
    tmp = path.with_name(f".{path.name}.partial")
    try:
        np.savetxt(tmp, np.column_stack(cols), delimiter=",", fmt="%.10g",
                   header=",".join(TRACE_CSV_COLUMNS), comments="")
        tmp.replace(path)
    except OSError as exc:
        tmp.unlink(missing_ok=True)
        raise UserError(f"--csv {path}: cannot write ({exc.strerror or exc})") from None
    return path
