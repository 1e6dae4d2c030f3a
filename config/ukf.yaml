# Defaults of the `ukf` node (a ROS 2 parameters file): the generic defaults of
# ukf_orientation.core.filter.params.PARAMETER_SPECS and the node's own parameters, written by
# benchmarks/write_defaults.py (a test keeps them equal). Meanings: docs/filter.md and the
# README (ROS 2 nodes); sensor profiles: config/ese650.yaml.
# Use: ukf --ros-args --params-file config/ukf.yaml
ukf:
  ros__parameters:
    gravity: 9.80665  # m/s², [9, 10.5]
    gyro_noise_density: 0.0002  # rad/s/√Hz, [1e-07, 1]
    accel_noise_density: 0.005  # m/s²/√Hz, [1e-06, 10]
    gyro_bias_walk: 2.0e-05  # rad/s/√s, [0, 0.1]
    gyro_scale_walk: 0.0  # 1/√s, [0, 0.1]
    accel_bias_walk: 0.001  # m/s²/√s, [0, 1]
    velocity_std: 0.2  # m/s, [0.001, 100]
    velocity_time: 0.5  # s, [0.01, 100]
    velocity_decay_time: 5.0  # s, [0.1, 1e+06]
    gyro_rate_noise: 0.001  # 1/√Hz, [0, 0.1]
    accel_timing: 0.5  # 1 (fraction of dt), [0, 1]
    velocity_adapt_time: 2.0  # s, [0, 1000]
    lever_arm: 0.0  # m, [0, 10]
    gravity_direction_noise: 0.0  # rad/√Hz, [0, 10]
    accel_norm_tolerance: 0.1  # 1 (fraction of g), [0.001, 10]
    accel_rate_tolerance: 3.0  # rad/s, [0.001, 1000]
    initial_tilt_std: 0.05  # rad, [1e-06, 3.2]
    initial_gyro_bias_std: 0.03  # rad/s, [1e-08, 1]
    gyro_scale_std: 0.012  # 1, [1e-08, 0.5]
    max_gyro_scale_error: 0.15  # 1, [1e-06, 0.5]
    initial_accel_bias_std: 0.05  # m/s², [1e-08, 10]
    max_accel_bias: 1.0  # m/s², [1e-06, 10]
    max_heading_std: 0.7  # rad, [0.0001, 1.5]
    missing_gyro_noise: 0.3  # rad/√s, [1e-06, 100]
    missing_gyro_decay_time: 0.05  # s, [0.001, 1000]
    rest_min_time: 1.0  # s, [0, 1000]
    rest_gyro_threshold: 0.002  # rad/s, [0, 1]
    rest_accel_threshold: 0.5  # m/s², [0, 100]
    rest_detect_time: 0.05  # s, [0.001, 10]
    rest_average_time: 0.5  # s, [0.001, 100]
    rest_rate_noise: 0.002  # rad/s, [0, 1]
    rest_velocity_std: 0.01  # m/s, [1e-06, 10]
    max_dt: 0.1  # s, [0.001, 10]
    mean_iterations: 5  # 1, [1, 50]
    world_frame: 'odom'
    reliable: true
    qos_depth: 0  # [0, 100000]
    calibration_file: ''
    reset_on_time_jump: 1.0  # [0, 1e+09]
    reset_after_rejected: 100  # [0, 1e+06]
    warn_period: 5.0  # [0, 3600]
    diagnostics_period: 1.0  # [0, 3600]
