# ukf_orientation IMU calibration: bias in raw counts, signed scale in SI per
# count (m/s² and rad/s), body axes x, y, z. See ukf_orientation.core.data.calibration.
#
# Written by: ukf-orientation calibrate ../shared/data/ese650 --sets 1,2,3,4,5,6 -o config/ese650_calibration.yaml
# Fitted on these 6 recordings (IMU + Vicon, under ../shared/data/ese650):
#   set 1: imu/imuRaw1.mat + vicon/viconRot1.mat
#   set 2: imu/imuRaw2.mat + vicon/viconRot2.mat
#   set 3: imu/imuRaw3.mat + vicon/viconRot3.mat
#   set 4: imu/imuRaw4.mat + vicon/viconRot4.mat
#   set 5: imu/imuRaw5.mat + vicon/viconRot5.mat
#   set 6: imu/imuRaw6.mat + vicon/viconRot6.mat
# fitted_on: each recording's fingerprint (of its stamps and counts); `evaluate`
# marks the scores of these recordings in-sample, whatever their files are called.
accel_bias:
- 511.71345509192594
- 500.540640606899
- 502.16013646736184
accel_scale:
- -0.09361123174147123
- -0.09441834642431493
- 0.09478463988115417
gyro_bias:
- 373.3837021711211
- 375.31875253314047
- 369.58131157726194
gyro_scale:
- 0.015511612830548768
- 0.016030278121291888
- 0.017502849615648096
gyro_freeze:
- 382.6
- 383.7
- 382.0
gyro_freeze_tolerance: 1.5
gyro_scale_std: 0.005
source: factory (sets 1, 2, 3, 4, 5, 6)
fitted_on:
  '1': 3853387960d2dc95
  '2': e07d9e3a1af433f2
  '3': d34fae36980a4b04
  '4': 0f7a1f43f03861e4
  '5': 4b43df47c360a865
  '6': fdd1f6ba673d576a
