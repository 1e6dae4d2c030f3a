"""The pure core: quaternions, data sets, calibration, the UKF and evaluation.

Nothing in this package imports rclpy.
"""
