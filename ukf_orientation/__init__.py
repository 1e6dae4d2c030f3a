"""ukf_orientation: quaternion UKF orientation estimation and panorama stitching for ROS 2.

Layers: :mod:`ukf_orientation.core` (pure numpy, never imports rclpy), message
conversions, and thin ROS 2 nodes.
"""

__version__ = "0.1.0"
