# sim_node parameters (the single source; config/sim.yaml links here).
#   sim_node --ros-args --params-file config/sim.yaml -p scenario:=vbi_ros/config/demo_route.yaml
/**/sim_node:
  ros__parameters:
    mode: realtime             # realtime (stamps follow the wall clock) | fast (publishes /clock)
    rate: 1.0                  # simulated seconds per wall second (fast mode: 0 = unpaced)
    repeat: 1                  # passes of the drive (0 = forever)
    gap_s: 1.0                 # stamp gap between passes, s
    batch_period_s: 0.005      # publish batches every 5 ms (<= 10 ms)
    publish_truth: true        # ground_truth/odom (evaluation only)
    lossless: false            # true: reliable keep-all topics, wait for lagging lossless subscribers (playback, tests)
    ack_timeout_s: 120.0       # lossless: at the end wait this long for every message to be acknowledged
    wait_for_subscribers: 0    # wait for this many front-IMU subscribers before playing
    wait_timeout_s: 20.0
    linger_s: 0.5
    # overrides of the scenario (leave out to keep the scenario's values):
    # noise_pct: 1.0           # paper's rule, 3.5 sigma = X % of the max noise-free amplitude
    # noise_sigma_mps2: 0.01   # or an absolute sigma (MEMS class)
    # gps_offset_m: 8.0
    # gps_sigma_m: 0.3
    # seed: 7
