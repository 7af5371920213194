rosbag2_bagfile_information:
  compression_format: ''
  compression_mode: ''
  custom_data:
    vbi_ros: '{"version": 1, "t0_ns": 1767225600000000000, "fs_hz": 1000.0, "wheelbase_m":
      3.75, "gravity_mps2": 9.81, "bridges": [{"bridge_id": "B1", "entry_chainage_m":
      0.0, "exit_chainage_m": 30.0}, {"bridge_id": "B2", "entry_chainage_m": 140.0,
      "exit_chainage_m": 160.0}], "imu_sigma_mps2": {"front": 0.01, "rear": 0.01},
      "gps_sigma_m": 0.3, "metadata": {"generator": "vbi_ros.simulate", "scenario":
      {"name": "demo-route", "seed": 11, "t0_ns": 1767225600000000000, "start_m":
      -50.0, "end_m": 250.0, "wander_m": 0.0, "vehicle_dynamics": true, "solver_rate_hz":
      null, "vehicle": {"body_mass_kg": 18000.0, "pitch_inertia_kgm2": 65000.0, "suspension_damping_front_nspm":
      10000.0, "suspension_damping_rear_nspm": 10000.0, "suspension_stiffness_front_npm":
      1000000.0, "suspension_stiffness_rear_npm": 1000000.0, "axle_mass_front_kg":
      1100.0, "axle_mass_rear_kg": 1100.0, "tyre_stiffness_front_npm": 3500000.0,
      "tyre_stiffness_rear_npm": 3500000.0, "tyre_damping_front_nspm": 0.0, "tyre_damping_rear_nspm":
      0.0, "d1_m": 1.875, "d2_m": 1.875, "gravity_mps2": 9.81}, "bridges": [{"bridge_id":
      "B1", "span_m": 30.0, "n_elements": 15, "mass_per_length_kgpm": 3000.0, "flexural_rigidity_nm2":
      15600000000.0, "damping_ratio": 0.0, "start_chainage_m": 0.0}, {"bridge_id":
      "B2", "span_m": 20.0, "n_elements": 10, "mass_per_length_kgpm": 2500.0, "flexural_rigidity_nm2":
      8000000000.0, "damping_ratio": 0.0, "start_chainage_m": 140.0}], "road": {"type":
      "iso", "class": "A", "gd_n0_m3": null, "waviness": 2.0, "n_min_cpm": 0.01, "n_max_cpm":
      10.0, "seed": 3, "period_m": 16384.0, "csv": null, "fade_in_m": 10.0, "features":
      []}, "speed": {"initial_mps": 14.0, "segments": []}, "sensors": {"imu": {"fs_hz":
      1000.0, "noise_pct": null, "sigma_mps2": 0.01}, "gps": {"rate_hz": 10.0, "offset_m":
      -7.0, "sigma_m": 0.3, "lag_s": 0.0, "dropouts": [], "jumps": []}, "odom": {"rate_hz":
      100.0, "scale_error": 0.0}}, "route": {"origin_lat_deg": 36.08, "origin_lon_deg":
      140.11, "heading_deg": 90.0, "altitude_m": 0.0}}, "gravity_mps2": 9.81, "solver_rate_hz":
      1000.0, "duration_s": 21.428571428571427, "noise_free_max_abs_acc_mps2": [17.438050629720166,
      17.43623360064653], "road_rms_m": 0.0037478307591791585}}'
  duration:
    nanoseconds: 21428000000
  files:
  - duration:
      nanoseconds: 21428000000
    message_count: 47359
    path: sample_drive.mcap
    starting_time:
      nanoseconds_since_epoch: 1767225600000000000
  message_count: 47359
  relative_file_paths:
  - sample_drive.mcap
  ros_distro: rosbags
  starting_time:
    nanoseconds_since_epoch: 1767225600000000000
  storage_identifier: mcap
  topics_with_message_count:
  - message_count: 21429
    topic_metadata:
      name: /vehicle/front_axle/imu
      offered_qos_profiles: []
      serialization_format: cdr
      type: sensor_msgs/msg/Imu
      type_description_hash: 
        RIHS01_7d9a00ff131080897a5ec7e26e315954b8eae3353c3f995c55faf71574000b5b
  - message_count: 21429
    topic_metadata:
      name: /vehicle/rear_axle/imu
      offered_qos_profiles: []
      serialization_format: cdr
      type: sensor_msgs/msg/Imu
      type_description_hash: 
        RIHS01_7d9a00ff131080897a5ec7e26e315954b8eae3353c3f995c55faf71574000b5b
  - message_count: 215
    topic_metadata:
      name: /gps/fix
      offered_qos_profiles: []
      serialization_format: cdr
      type: sensor_msgs/msg/NavSatFix
      type_description_hash: 
        RIHS01_62223ab3fe210a15976021da7afddc9e200dc9ec75231c1b6a557fc598a65404
  - message_count: 2143
    topic_metadata:
      name: /vehicle/odom
      offered_qos_profiles: []
      serialization_format: cdr
      type: nav_msgs/msg/Odometry
      type_description_hash: 
        RIHS01_3cc97dc7fb7502f8714462c526d369e35b603cfc34d946e3f2eda2766dfec6e0
  - message_count: 2143
    topic_metadata:
      name: /ground_truth/odom
      offered_qos_profiles: []
      serialization_format: cdr
      type: nav_msgs/msg/Odometry
      type_description_hash: 
        RIHS01_3cc97dc7fb7502f8714462c526d369e35b603cfc34d946e3f2eda2766dfec6e0
  version: 9
