"""``sensor_msgs/MagneticField`` ↔ numpy.

The field is in tesla, in the sensor's (body) frame named by ``header.frame_id``
(REP 145); ``magnetic_field_covariance`` is row-major 3×3 (T²), element 0 = 0 meaning
"unknown", as the message's definition says. Stamps from integer nanoseconds
(:mod:`.stamp`).
"""
from __future__ import annotations

import numpy as np
from sensor_msgs.msg import MagneticField

from .stamp import nanoseconds_to_stamp, stamp_to_seconds

__all__ = ["parse_magnetic_field", "magnetic_field_message"]


def parse_magnetic_field(msg: MagneticField) -> tuple[float, tuple[float, float, float]]:
    """``(stamp in float seconds, (x, y, z) in T)`` of a ``MagneticField`` message."""
    f = msg.magnetic_field
    return stamp_to_seconds(msg.header.stamp), (f.x, f.y, f.z)


def magnetic_field_message(ns: int, frame_id: str, field, covariance=None,
                           msg: MagneticField | None = None) -> MagneticField:
    """A ``MagneticField`` at ``ns`` nanoseconds in ``frame_id`` with ``field`` (T, 3);
    ``covariance``: row-major ``float64[9]`` (T²), default all zero (unknown)."""
    if msg is None:
        msg = MagneticField()
    nanoseconds_to_stamp(ns, msg.header.stamp)
    msg.header.frame_id = frame_id
    f = msg.magnetic_field
    f.x, f.y, f.z = float(field[0]), float(field[1]), float(field[2])
    if covariance is not None:
        msg.magnetic_field_covariance = np.asarray(covariance, dtype=np.float64).reshape(9)
    return msg
