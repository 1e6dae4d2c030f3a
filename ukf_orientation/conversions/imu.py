"""``sensor_msgs/Imu`` and ``geometry_msgs/Quaternion[Stamped]`` ↔ numpy.

Conventions
-----------
* The core's quaternions are scalar-first ``(w, x, y, z)``; ROS messages carry
  ``x, y, z, w``. Only :func:`quaternion_to_msg` / :func:`quaternion_from_msg` cross over.
* An orientation is body→world (the message's ``header.frame_id`` names the world frame of
  a ``QuaternionStamped``; for ``Imu`` the header names the body/sensor frame).
* Covariances are row-major 3×3 (``float64[9]``). Element 0 set to ``-1`` means "no data
  for this field" (the ``sensor_msgs/Imu`` convention):

  - ``orientation_covariance[0] = -1`` on raw IMU data (no orientation estimate);
  - ``angular_velocity_covariance[0] = -1`` marks a sample whose gyro reading carries no
    information (the known frozen-gyro fault of the ESE 650 IMU). The values are still the
    recorded ones; consumers must treat the gyro as missing (:func:`parse_imu` returns
    ``gyro_valid=False``);
  - ``linear_acceleration_covariance[0] = -1`` likewise marks a missing accelerometer
    sample (``accel_valid=False``).

Stamps are set from integer nanoseconds (see :mod:`.stamp`).
"""
from __future__ import annotations

from typing import NamedTuple

import numpy as np
from geometry_msgs.msg import Quaternion, QuaternionStamped
from sensor_msgs.msg import Imu

from .stamp import nanoseconds_to_stamp, stamp_to_seconds

__all__ = [
    "NO_DATA", "ImuSample", "quaternion_to_msg", "quaternion_from_msg",
    "quaternion_stamped", "fill_imu", "imu_message", "parse_imu", "set_orientation",
    "diagonal_covariance",
]

#: Value of element 0 of a covariance that means "this field carries no data".
NO_DATA = -1.0


class ImuSample(NamedTuple):
    """What the filter needs from one ``Imu`` message (accel / gyro as 3-tuples, SI)."""

    stamp: float
    accel: tuple[float, float, float]
    gyro: tuple[float, float, float]
    gyro_valid: bool
    accel_valid: bool = True


def quaternion_to_msg(q_wxyz, msg: Quaternion | None = None) -> Quaternion:
    """Scalar-first ``(w, x, y, z)`` → ``geometry_msgs/Quaternion`` (fills ``msg`` if given)."""
    if msg is None:
        msg = Quaternion()
    msg.w = float(q_wxyz[0])
    msg.x = float(q_wxyz[1])
    msg.y = float(q_wxyz[2])
    msg.z = float(q_wxyz[3])
    return msg


def quaternion_from_msg(msg: Quaternion) -> np.ndarray:
    """``geometry_msgs/Quaternion`` → scalar-first ``(w, x, y, z)`` array."""
    return np.array([msg.w, msg.x, msg.y, msg.z])


def quaternion_stamped(ns: int, frame_id: str, q_wxyz,
                       msg: QuaternionStamped | None = None) -> QuaternionStamped:
    """``geometry_msgs/QuaternionStamped`` at ``ns`` nanoseconds in ``frame_id``."""
    if msg is None:
        msg = QuaternionStamped()
    nanoseconds_to_stamp(ns, msg.header.stamp)
    msg.header.frame_id = frame_id
    quaternion_to_msg(q_wxyz, msg.quaternion)
    return msg


def diagonal_covariance(diag) -> np.ndarray:
    """Three variances → row-major 3×3 ``float64[9]``."""
    d = np.asarray(diag, dtype=np.float64).reshape(3)
    c = np.zeros(9)
    c[0], c[4], c[8] = d
    return c


_NO_DATA_COV = np.array([NO_DATA, 0, 0, 0, 0, 0, 0, 0, 0], dtype=np.float64)


def fill_imu(msg: Imu, ns: int, frame_id: str, accel, gyro, *, accel_cov: np.ndarray,
             gyro_cov: np.ndarray, gyro_valid: bool = True) -> Imu:
    """Fill a raw ``sensor_msgs/Imu`` in place (no orientation: its covariance[0] = -1).

    ``accel`` in m/s² (specific force), ``gyro`` in rad/s, both body frame; ``accel_cov``
    and ``gyro_cov`` are row-major ``float64[9]`` (see :func:`diagonal_covariance`). With
    ``gyro_valid=False`` the gyro values are kept as given and the gyro covariance becomes
    ``[-1, 0, ...]``."""
    nanoseconds_to_stamp(ns, msg.header.stamp)
    msg.header.frame_id = frame_id
    o = msg.orientation
    o.x = o.y = o.z = 0.0
    o.w = 1.0
    msg.orientation_covariance = _NO_DATA_COV.copy()
    v = msg.angular_velocity
    v.x, v.y, v.z = float(gyro[0]), float(gyro[1]), float(gyro[2])
    msg.angular_velocity_covariance = (np.array(gyro_cov, dtype=np.float64) if gyro_valid
                                       else _NO_DATA_COV.copy())
    a = msg.linear_acceleration
    a.x, a.y, a.z = float(accel[0]), float(accel[1]), float(accel[2])
    msg.linear_acceleration_covariance = np.array(accel_cov, dtype=np.float64)
    return msg


def imu_message(ns: int, frame_id: str, accel, gyro, *, accel_cov, gyro_cov,
                gyro_valid: bool = True) -> Imu:
    """A new raw ``sensor_msgs/Imu``; see :func:`fill_imu`."""
    return fill_imu(Imu(), ns, frame_id, accel, gyro, accel_cov=accel_cov,
                    gyro_cov=gyro_cov, gyro_valid=gyro_valid)


_new_tuple = tuple.__new__


def parse_imu(msg: Imu) -> ImuSample:
    """``sensor_msgs/Imu`` → :class:`ImuSample` (stamp in float seconds, exact for stamps
    made from float seconds; ``gyro_valid`` is False when angular_velocity_covariance[0]
    is -1)."""
    # (the ukf node's callback runs this for every sample: the tuple is made directly,
    # without the NamedTuple's keyword handling, a third faster)
    a = msg.linear_acceleration
    g = msg.angular_velocity
    return _new_tuple(ImuSample, (stamp_to_seconds(msg.header.stamp), (a.x, a.y, a.z),
                                  (g.x, g.y, g.z),
                                  bool(msg.angular_velocity_covariance[0] != NO_DATA),
                                  bool(msg.linear_acceleration_covariance[0] != NO_DATA)))


def set_orientation(msg: Imu, q_wxyz, covariance: np.ndarray) -> Imu:
    """Fill the orientation (body→world) and its 3×3 covariance (rad², rotation vector about
    the world axes, row-major) of an ``Imu`` in place."""
    quaternion_to_msg(q_wxyz, msg.orientation)
    msg.orientation_covariance = np.ascontiguousarray(covariance, dtype=np.float64).reshape(9)
    return msg
