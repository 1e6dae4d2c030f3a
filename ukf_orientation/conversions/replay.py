"""The messages of a replay (:class:`ukf_orientation.core.data.replay.Replay`): the ONE place
that builds them, as serialized CDR bytes (:mod:`.cdr`), used by the ``player`` node (which
publishes the bytes) and by ``ukf-orientation convert`` (which stores them in a bag).

* ``imu/data_raw`` (``sensor_msgs/Imu``): calibrated, SI, body frame, no orientation
  (``orientation_covariance[0] = -1``, orientation (0, 0, 0, 1)); a frozen-gyro sample
  keeps its recorded values with ``angular_velocity_covariance = [-1, 0, …]``;
* ``ground_truth/orientation`` (``geometry_msgs/QuaternionStamped``);
* ``camera/image_raw`` (``sensor_msgs/Image``, rgb8, ``step = 3 W``), one frame at a time.
"""
from __future__ import annotations

import numpy as np

from ..core.data.replay import CAMERA, IMU, VICON, Replay
from . import cdr
from .imu import NO_DATA, diagonal_covariance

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
#: Per-sample variances of the ESE650 board's calibrated readings (REP 145: the measurement
#: covariance): white noise of 0.55 (gyro) / 0.3 (accelerometer) counts plus the 10-bit
#: quantisation (1/√12 count), at 0.0169 rad/s and 0.0959 m/s² per count.
GYRO_VAR = 1.1e-4     # (rad/s)²: (0.62 count × 0.0169 rad/s)²
ACCEL_VAR = 1.5e-3    # (m/s²)²: (0.41 count × 0.0959 m/s²)²


class ReplayMessages:
    """Serialized messages of ``replay``'s events (see the module docstring).

    ``gyro_cov`` / ``accel_cov``: row-major 3×3 ``float64[9]`` (``diagonal_covariance``).
    The 37 doubles of every IMU message are laid out once, up front (``N × 296`` bytes)."""

    def __init__(self, replay: Replay, *, imu_frame: str = DEFAULT_FRAMES["imu"],
                 camera_frame: str = DEFAULT_FRAMES["camera"],
                 ground_truth_frame: str = DEFAULT_FRAMES["ground_truth"],
                 gyro_cov=None, accel_cov=None):
        self.replay = replay
        self.imu_frame = str(imu_frame)
        self.camera_frame = str(camera_frame)
        self.ground_truth_frame = str(ground_truth_frame)
        gyro_cov = (diagonal_covariance([GYRO_VAR] * 3) if gyro_cov is None
                    else np.array(gyro_cov, dtype=np.float64).reshape(9))
        accel_cov = (diagonal_covariance([ACCEL_VAR] * 3) if accel_cov is None
                     else np.array(accel_cov, dtype=np.float64).reshape(9))
        no_data = np.zeros(9)
        no_data[0] = NO_DATA
        n = replay.imu_ts.size
        v = np.zeros((n, 37))
        v[:, 3] = 1.0                                   # orientation (0, 0, 0, 1): unset
        v[:, 4:13] = no_data                            # orientation_covariance[0] = -1
        v[:, 13:16] = replay.gyro
        v[:, 16:25] = np.where(replay.gyro_valid[:, None], gyro_cov, no_data)
        v[:, 25:28] = replay.accel
        v[:, 28:37] = accel_cov
        self._imu_values = v

    def event(self, i: int) -> tuple[int, bytes]:
        """``(kind, serialized message)`` of schedule event ``i``."""
        r = self.replay
        kind, j, ns = r.kind[i], r.index[i], r.ns[i]
        if kind == IMU:
            return kind, self.imu(j, ns)
        if kind == VICON:
            return kind, self.ground_truth(j, ns)
        return kind, self.image(j, ns)

    def imu(self, j: int, ns: int) -> bytes:
        """IMU sample ``j`` of the slice, stamped ``ns``."""
        return cdr.header(ns, self.imu_frame, 8) + self._imu_values[j].tobytes()

    def ground_truth(self, j: int, ns: int) -> bytes:
        """Vicon sample ``j`` of the slice (the core's w x y z → x y z w)."""
        q = self.replay.gt[1][j]
        return cdr.quaternion_stamped(cdr.header(ns, self.ground_truth_frame, 8),
                                      float(q[1]), float(q[2]), float(q[3]), float(q[0]))

    def image(self, j: int, ns: int) -> bytes:
        """Camera frame ``j`` of the slice as an rgb8 ``Image`` (the frame copied once)."""
        return cdr.image(ns, self.camera_frame, self.replay.frame(j))
