# The reference pass for the demo's bridges (same road and wheel path, 10 m/s, GPS unbiased).
name: demo-reference
seed: 5
start_m: -100.0
end_m: 280.0
bridges:
  - {bridge_id: B1, span_m: 30.0, n_elements: 15, mass_per_length_kgpm: 3000.0,
     flexural_rigidity_nm2: 1.56e10, start_chainage_m: 0.0}
  - {bridge_id: B2, span_m: 20.0, n_elements: 10, mass_per_length_kgpm: 2500.0,
     flexural_rigidity_nm2: 8.0e9, start_chainage_m: 140.0}
road: {type: iso, class: A, seed: 3}
speed: 10.0
sensors:
  imu: {noise_pct: null, sigma_mps2: 0.01}
  gps: {offset_m: 0.0, sigma_m: 0.3}
