# The paper's case (Tables I-II, Sec. III-B): the half-car at a constant 10 m/s over one
# simply supported 30 m bridge (chainage 0..30 m); front axle from -30 m to +60 m; smooth road;
# 1 kHz; accelerometer noise by the paper's rule with X = 1 %.
# Schema: see the docstring of vbi_ros/scenario.py (every key optional; unknown keys are errors).
name: paper
seed: 0
t0_ns: 1767225600000000000     # 2026-01-01T00:00:00Z
start_m: -30.0
end_m: 60.0
wander_m: 0.0
vehicle:                       # Table I
  body_mass_kg: 18000.0
  pitch_inertia_kgm2: 65000.0
  suspension_damping_front_nspm: 1.0e+4
  suspension_damping_rear_nspm: 1.0e+4
  suspension_stiffness_front_npm: 1.0e+6
  suspension_stiffness_rear_npm: 1.0e+6
  axle_mass_front_kg: 1100.0
  axle_mass_rear_kg: 1100.0
  tyre_stiffness_front_npm: 3.5e+6
  tyre_stiffness_rear_npm: 3.5e+6
  d1_m: 1.875
  d2_m: 1.875
bridges:                       # Table II
  - bridge_id: P30
    span_m: 30.0
    n_elements: 15
    mass_per_length_kgpm: 3000.0
    flexural_rigidity_nm2: 1.56e+10
    damping_ratio: 0.0
    start_chainage_m: 0.0
road:
  type: smooth                 # or: {type: iso, class: A, seed: 1} / {type: csv, csv: profile.csv}
speed: 10.0                    # or a profile: {initial_mps: .., segments: [..]}
sensors:
  imu:
    fs_hz: 1000.0
    noise_pct: 1.0             # 3.5 sigma = 1 % of max |noise-free acc|, per axle
  gps:
    rate_hz: 10.0
    offset_m: 0.0
    sigma_m: 0.3
  odom:
    rate_hz: 100.0
    scale_error: 0.0
route:
  origin_lat_deg: 36.08
  origin_lon_deg: 140.11
  heading_deg: 90.0
