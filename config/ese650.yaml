# Sensor profile of the ESE650 rig (10-bit IMU at ~100 Hz, datasheet sensitivities off by
# −8 / −5 / +3.5 % on the gyro axes, the gyro freezing now and then). A ROS 2 parameters file
# and nothing more: the ukf node takes it with --params-file, the launch file and
# `ukf-orientation run` pass it to the nodes, and every command that reads ESE650 .mat
# recordings (estimate, evaluate, stitch, run) applies it unless --profile says otherwise;
# convert takes its calibration. calibration_file names the board's calibration,
# config/ese650_calibration.yaml (fitted on the public sets 1–6 by `make
# board-calibration`): the player calibrates the raw counts with it (the gyro bias
# re-measured at rest, rest_bias gyro), the ukf node takes its gyro_scale_std;
# `--calibration datasheet` (calibration_file: datasheet) runs without it.
# Written by benchmarks/tune_profile.py (real sets 1–6 and the simulated ESE650-like board);
# it lists every filter parameter, so the generic defaults can change without moving it.
# See docs/filter.md.
player:
  ros__parameters:
    calibration_file: 'ese650_calibration.yaml'  # config/ese650_calibration.yaml, the board's
    angular_velocity_covariance: [0.00011, 0.00011, 0.00011]
    linear_acceleration_covariance: [0.0015, 0.0015, 0.0015]
ukf:
  ros__parameters:
    gravity: 9.80665  # m/s²
    gyro_noise_density: 0.0005  # rad/s/√Hz
    accel_noise_density: 0.04  # m/s²/√Hz
    gyro_bias_walk: 2.0e-05  # rad/s/√s
    gyro_scale_walk: 0.0  # 1/√s
    accel_bias_walk: 0.0001  # m/s²/√s
    velocity_std: 0.2  # m/s
    velocity_time: 0.3  # s
    velocity_decay_time: 2.0  # s
    gyro_rate_noise: 0.003  # 1/√Hz
    accel_timing: 1.0  # 1 (fraction of dt)
    velocity_adapt_time: 2.0  # s
    velocity_persistent_max: 1.0  # m/s
    lever_arm: 0.03  # m
    gravity_direction_noise: 0.08  # rad/√Hz
    accel_norm_tolerance: 0.4  # 1 (fraction of g)
    accel_rate_tolerance: 30.0  # rad/s
    initial_tilt_std: 0.1  # rad
    initial_gyro_bias_std: 0.002  # rad/s
    gyro_scale_std: 0.08  # 1
    max_gyro_scale_error: 0.15  # 1
    initial_accel_bias_std: 0.02  # m/s²
    max_accel_bias: 1.0  # m/s²
    max_heading_std: 0.1  # rad
    missing_gyro_noise: 2.0  # rad/√s
    missing_gyro_decay_time: 0.05  # s
    rest_min_time: 0.5  # s
    rest_gyro_threshold: 0.005  # rad/s
    rest_accel_threshold: 0.5  # m/s²
    rest_detect_time: 0.05  # s
    rest_average_time: 0.5  # s
    rest_rate_noise: 0.002  # rad/s
    rest_velocity_std: 0.003  # m/s
    max_dt: 0.1  # s
    mean_iterations: 5  # 1
    camera_map_tilt_floor: 0.012  # rad
    calibration_file: 'ese650_calibration.yaml'  # config/ese650_calibration.yaml, the board's
