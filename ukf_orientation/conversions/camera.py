"""A registered camera frame as ``geometry_msgs/PoseWithCovarianceStamped`` ↔ numpy.

The stitcher publishes, for every frame it registered to its panorama, the body's
orientation in the panorama's frame (body→panorama, the message's ``header.frame_id``
names that frame) with the registration's uncertainty: the rotation block of the 6×6
covariance (row-major, ``x y z`` then rotations about the frame's ``x y z`` axes, rad²).
The position is not measured: 0 with variance :data:`UNKNOWN_POSITION_VARIANCE`.
Quaternions in the core are scalar first; the message carries ``x, y, z, w``.
"""
from __future__ import annotations

import numpy as np
from geometry_msgs.msg import PoseWithCovarianceStamped

from .imu import quaternion_from_msg, quaternion_to_msg
from .stamp import stamp_to_seconds

__all__ = ["UNKNOWN_POSITION_VARIANCE", "registration_message", "parse_registration"]

#: Variance (m²) given to the position a camera registration does not measure.
UNKNOWN_POSITION_VARIANCE = 1.0e6


def registration_message(stamp, frame_id: str, q_wxyz, rotation_variance: float,
                         msg: PoseWithCovarianceStamped | None = None
                         ) -> PoseWithCovarianceStamped:
    """The message of one registered frame: ``stamp`` (``builtin_interfaces/Time``), the
    body→panorama rotation ``q_wxyz`` and its variance per axis (rad²)."""
    msg = PoseWithCovarianceStamped() if msg is None else msg
    msg.header.stamp = stamp
    msg.header.frame_id = frame_id
    quaternion_to_msg(q_wxyz, msg.pose.pose.orientation)
    cov = np.zeros(36)
    cov[[0, 7, 14]] = UNKNOWN_POSITION_VARIANCE
    cov[[21, 28, 35]] = float(rotation_variance)
    msg.pose.covariance = cov.tolist()
    return msg


def parse_registration(msg: PoseWithCovarianceStamped) -> tuple[float, np.ndarray, float]:
    """``(stamp s, body→panorama quaternion (w, x, y, z), rotation variance rad²)``; the
    variance is the largest of the rotation block's diagonal (NaN when it holds none)."""
    cov = np.asarray(msg.pose.covariance, dtype=float)
    var = float(np.max(cov[[21, 28, 35]])) if cov.size == 36 else float("nan")
    return (stamp_to_seconds(msg.header.stamp),
            quaternion_from_msg(msg.pose.pose.orientation), var)
