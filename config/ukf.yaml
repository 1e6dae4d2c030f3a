# Defaults of the `ukf` node (ROS 2 parameters file). Every filter parameter's unit,
# range and meaning: docs/nodes.md (from ukf_orientation.core.ukf_params.PARAMETER_SPECS).
# Use: ukf --ros-args --params-file config/ukf.yaml
ukf:
  ros__parameters:
    gravity: 9.80665  # m/s², [9, 10.5]
    attitude_noise: 0.0001  # rad/√s, [0, 1]
    rate_noise: 3.0  # rad/s/√s, [0.001, 1000]
    bias_noise: 1.0e-05  # rad/s/√s, [0, 1]
    scale_noise: 0.001  # 1/√s, [0, 1]
    gyro_noise: 0.005  # rad/s, [1e-05, 10]
    accel_noise: 0.15  # 1 (unit vector), [1e-05, 10]
    accel_norm_tolerance: 0.08  # 1 (fraction of g), [0.0001, 10]
    accel_rate_tolerance: 5.0  # rad/s, [0.001, 1000]
    rate_decay_time: 0.05  # s, [0.001, 1000]
    missing_gyro_rate_std: 5.0  # rad/s, [0.001, 100]
    max_heading_std: 0.1  # rad, [0.0001, 3.2]
    initial_attitude_std: 0.05  # rad, [1e-06, 3.2]
    initial_rate_std: 0.05  # rad/s, [1e-06, 100]
    initial_bias_std: 0.002  # rad/s, [1e-08, 1]
    initial_scale_std: 0.05  # 1, [1e-08, 1]
    max_dt: 0.1  # s, [0.001, 10]
    mean_iterations: 5  # 1, [1, 50]
    world_frame: odom
    reliable: true
    qos_depth: 0  # [0, 100000]
    reset_on_time_jump: 1.0  # [0, 1e+09]
    reset_after_rejected: 100  # [0, 1e+06]
    warn_period: 5.0  # [0, 3600]
