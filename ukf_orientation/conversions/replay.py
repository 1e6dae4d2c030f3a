"""The messages of a replay (:class:`ukf_orientation.core.replay.Replay`): the ONE place
that builds them, used by the ``player`` node (which publishes them) and by
``ukf-orientation convert`` (which serialises them into a bag).

* ``imu/data_raw`` (``sensor_msgs/Imu``): calibrated, SI, body frame, no orientation
  (``orientation_covariance[0] = -1``); a frozen-gyro sample keeps its recorded values with
  ``angular_velocity_covariance[0] = -1``;
* ``ground_truth/orientation`` (``geometry_msgs/QuaternionStamped``);
* ``camera/image_raw`` (``sensor_msgs/Image``, rgb8, ``step = 3 W``), one frame at a time.

The Imu and QuaternionStamped messages are reused between calls (publish or serialise one
before asking for the next); each Image is new.
"""
from __future__ import annotations

import array

import numpy as np
from geometry_msgs.msg import QuaternionStamped
from sensor_msgs.msg import Image, Imu

from ..core.replay import CAMERA, IMU, VICON, Replay
from .imu import NO_DATA, diagonal_covariance, quaternion_to_msg
from .stamp import nanoseconds_to_stamp

__all__ = ["ReplayMessages", "TOPICS", "TYPES", "DEFAULT_FRAMES", "GYRO_VAR", "ACCEL_VAR",
           "KIND_TOPIC"]

#: Topic names of the player (relative, except /clock).
TOPICS = {"imu": "imu/data_raw", "camera": "camera/image_raw",
          "ground_truth": "ground_truth/orientation", "clock": "/clock"}
#: Their ROS 2 type names.
TYPES = {"imu": "sensor_msgs/msg/Imu", "camera": "sensor_msgs/msg/Image",
         "ground_truth": "geometry_msgs/msg/QuaternionStamped",
         "clock": "rosgraph_msgs/msg/Clock"}
#: Event kind → key of TOPICS / TYPES.
KIND_TOPIC = {IMU: "imu", VICON: "ground_truth", CAMERA: "camera"}
#: Default frame ids.
DEFAULT_FRAMES = {"imu": "imu_link", "camera": "camera_optical_frame",
                  "ground_truth": "vicon"}
GYRO_VAR = 0.005 ** 2        # the filter's default gyro_noise, (rad/s)²
ACCEL_VAR = 0.1 ** 2         # about one ADC count, (m/s²)²


class ReplayMessages:
    """Builds the messages of ``replay``'s events (see the module docstring).

    ``gyro_cov`` / ``accel_cov``: row-major 3×3 ``float64[9]`` (``diagonal_covariance``)."""

    def __init__(self, replay: Replay, *, imu_frame: str = DEFAULT_FRAMES["imu"],
                 camera_frame: str = DEFAULT_FRAMES["camera"],
                 ground_truth_frame: str = DEFAULT_FRAMES["ground_truth"],
                 gyro_cov=None, accel_cov=None):
        self.replay = replay
        self.camera_frame = str(camera_frame)
        self._gyro_cov = (diagonal_covariance([GYRO_VAR] * 3) if gyro_cov is None
                          else np.array(gyro_cov, dtype=np.float64).reshape(9))
        accel_cov = (diagonal_covariance([ACCEL_VAR] * 3) if accel_cov is None
                     else np.array(accel_cov, dtype=np.float64).reshape(9))
        m = self._imu_msg = Imu()
        m.header.frame_id = str(imu_frame)
        m.orientation_covariance[0] = NO_DATA
        m.linear_acceleration_covariance = accel_cov
        self._gyro_valid_state = None
        self._gt_msg = QuaternionStamped()
        self._gt_msg.header.frame_id = str(ground_truth_frame)

    def event(self, i: int):
        """``(kind, message)`` of schedule event ``i``."""
        r = self.replay
        kind, j, ns = r.kind[i], r.index[i], r.ns[i]
        if kind == IMU:
            return kind, self.imu(j, ns)
        if kind == VICON:
            return kind, self.ground_truth(j, ns)
        return kind, self.image(j, ns)

    def imu(self, j: int, ns: int) -> Imu:
        """IMU sample ``j`` of the slice, stamped ``ns`` (the reused message)."""
        r = self.replay
        m = self._imu_msg
        nanoseconds_to_stamp(ns, m.header.stamp)
        a = m.linear_acceleration
        acc = r.accel[j]
        a.x, a.y, a.z = float(acc[0]), float(acc[1]), float(acc[2])
        g = m.angular_velocity
        gyr = r.gyro[j]
        g.x, g.y, g.z = float(gyr[0]), float(gyr[1]), float(gyr[2])
        valid = bool(r.gyro_valid[j])
        if valid is not self._gyro_valid_state:
            cov = self._gyro_cov.copy()
            if not valid:
                cov[:] = 0.0
                cov[0] = NO_DATA
            m.angular_velocity_covariance = cov
            self._gyro_valid_state = valid
        return m

    def ground_truth(self, j: int, ns: int) -> QuaternionStamped:
        """Vicon sample ``j`` of the slice (the reused message)."""
        m = self._gt_msg
        nanoseconds_to_stamp(ns, m.header.stamp)
        quaternion_to_msg(self.replay.gt[1][j], m.quaternion)
        return m

    def image(self, j: int, ns: int) -> Image:
        """Camera frame ``j`` of the slice as a new rgb8 ``Image`` (copied once, into it)."""
        frame = self.replay.frame(j)
        h, w, _ = frame.shape
        m = Image()
        nanoseconds_to_stamp(ns, m.header.stamp)
        m.header.frame_id = self.camera_frame
        m.height, m.width = int(h), int(w)
        m.encoding = "rgb8"
        m.is_bigendian = 0
        m.step = 3 * int(w)
        buf = array.array("B")
        buf.frombytes(np.ascontiguousarray(frame).tobytes())
        m.data = buf
        return m
