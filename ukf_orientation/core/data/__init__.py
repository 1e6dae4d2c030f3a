"""Recordings and what is measured from them: ESE650 data sets, IMU calibration and its
fit, replay schedules, accuracy against ground truth."""
