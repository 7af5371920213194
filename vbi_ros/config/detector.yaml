# detector_node parameters (the single source; config/detector.yaml links here).
#   detector_node --ros-args --params-file config/detector.yaml -p 'references:=["bags/references"]'
# The key matches the node in any namespace (-r __ns:=/bus042). Floats must be written as floats.
/**/detector_node:
  ros__parameters:
    # references: ["bags/references"]   # reference files or directories (a library); set per deployment
    # --- detection core (vbi_ros.detector.config.DetectorConfig); the paper's vehicle (Table I) ---
    vehicle_id: vehicle
    # vehicle_file: /etc/vbi/bus042.yaml   # the half-car (vbi_ros.vehicle_file); sets wheelbase_m to d1_m + d2_m
    wheelbase_m: 3.75          # d1 + d2 = 1.875 + 1.875 m
    step_m: 0.01               # distance grid, m
    adopt_measured_wheelbase: true  # the axles show another wheelbase (> 2 % off wheelbase_m): synchronise with it
    search_m: 45.0             # look for a referenced bridge when GPS is within this, m (covers +-40 m GPS errors)
    search_narrow_m: 30.0      # align within this first; widen to search_m only if nothing convincing, m
    context_m: 20.0            # extra window on both sides for the road fingerprint, m
    approach_m: 250.0          # no fix in the search region (dropout): dead-reckon from fixes this far before/after it, m
    min_score: 0.5             # no event below this alignment score
    align_method: auto
    # --- topic map: contract stream -> topic (the node resolves relative names in its namespace;
    #     offline tools read it with --detector-config and a bag's root namespace, --topic NAME=TOPIC overrides)
    topics:
      front_imu: vehicle/front_axle/imu
      rear_imu: vehicle/rear_axle/imu
      gps: gps/fix
      odom: vehicle/odom
    # --- the alignment's thresholds (vbi_ros.alignment.AlignParams; ROS parameters align.<name>;
    #     every field may be set here, the rest keep their defaults) ---
    align:
      fp_min_peak: 0.5         # road fingerprint accepted from this normalised correlation peak ...
      fp_min_clarity: 1.4      # ... and this ratio to the best rival 1.5 m away
      env_min_peak: 0.4        # bridge envelope correlation needed for a coarse guess
      tr_min_sharpness: 0.005  # a kink is resolved from this residual rise 5 cm off its optimum
      act_min_ratio: 1.5       # du rms bridge side / road side at an end
      lag_min_peak: 0.9        # u1/u2 correlation needed to trust the wheel-input lag
    # --- the confidence model (vbi_ros.detector.confidence.ConfidenceConfig; ROS parameters
    #     confidence.<name>, read-only; calibrated on bench/bench_envelope.py: change with care) ---
    confidence:
      max_uncertainty_m: 0.25  # abstain (no event) when an end's 1-sigma exceeds this, m
      min_event_score: 0.5     # abstain when the score P(|error| <= 0.3 m) falls below this
      sigma_scale: 1.0         # every end's sigma x this (1.0: |error| / sigma ~ N(0, 1) on the envelope)
    # --- live plumbing ---
    imu_queue_depth: 1000      # 1 s at 1 kHz (depth 5 loses bursts)
    odom_queue_depth: 200
    gps_queue_depth: 50
    lossless: false            # true (with sim_node lossless): reliable keep-all input, the publisher waits when we lag
    max_pending_messages: 20000  # per topic; beyond it: dropped and counted (lossless: left in the middleware queue)
    events_depth: 100          # bridge_events kept for late subscribers (transient local)
    process_period_s: 0.2      # decode + detect period away from a decision (within 10 m of one: the 10 ms poll period)
    diagnostics_period_s: 1.0
    silent_error_s: 1.0        # /diagnostics ERROR when a flowing input is silent this long, s
    event_format: both         # json | typed (vbi_ros_interfaces/BridgeEvent on bridge_events_typed) | both
    publish_tf: true           # front_axle, rear_axle, gps relative to base_link on /tf_static
    flush_after_silence_s: 3.0 # no input this long = end of drive: flush the core
    break_backjump_s: 0.5      # stamps going back more than this: drop the pass, restart
    break_gap_s: 2.0           # a hole in the stamps longer than this: drop the pass, restart
    break_odom_drop_m: 1.0     # odometer going back more than this: drop the pass, restart
