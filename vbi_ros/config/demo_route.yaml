# The demo's test drive (vbi-ros demo, bags/sample_drive): two bridges on an ISO 8608 class A road,
# a MEMS-class accelerometer, consumer GPS 7 m behind the truth. Chainage 0 = entry of B1.
name: demo-route
seed: 11
start_m: -50.0
end_m: 250.0
bridges:
  - {bridge_id: B1, span_m: 30.0, n_elements: 15, mass_per_length_kgpm: 3000.0,
     flexural_rigidity_nm2: 1.56e10, start_chainage_m: 0.0}
  - {bridge_id: B2, span_m: 20.0, n_elements: 10, mass_per_length_kgpm: 2500.0,
     flexural_rigidity_nm2: 8.0e9, start_chainage_m: 140.0}
road: {type: iso, class: A, seed: 3}
speed: 14.0
sensors:
  imu: {noise_pct: null, sigma_mps2: 0.01}
  gps: {offset_m: -7.0, sigma_m: 0.3}
