"""Direct CDR (XCDR1, little endian, as ROS 2 Jazzy's rmw writes it) encoding of the three
messages a replay publishes: ``sensor_msgs/msg/Imu``, ``geometry_msgs/msg/QuaternionStamped``
and ``sensor_msgs/msg/Image``. Pure ``struct`` (no ROS imports).

Why not ``rclpy.serialization.serialize_message``: it leaves the alignment padding bytes
uninitialised (two serialisations of one message differ there, and whatever was in that
memory ends up in a bag), and building an rclpy ``Image`` first copies a frame three times.
Encoding straight to bytes is deterministic (padding is zero, like rosbags' serialiser) and
copies a frame once. ``test_conversions`` checks the bytes against rosbags' serialiser and
rclpy's deserialiser.
"""
from __future__ import annotations

import struct

import numpy as np

__all__ = ["ENCAPSULATION", "header", "header_stamp_ns", "imu", "quaternion_stamped",
           "image"]

#: CDR encapsulation: representation CDR_LE, options 0.
ENCAPSULATION = b"\x00\x01\x00\x00"
_NS = 1_000_000_000


def header(ns: int, frame_id: str, align: int) -> bytes:
    """Encapsulation + ``std_msgs/Header`` (stamp from integer nanoseconds), padded so that
    the next field (of alignment ``align``) starts aligned. Offsets count from after the
    encapsulation, as CDR does."""
    sec, nsec = divmod(int(ns), _NS)
    fid = frame_id.encode() + b"\x00"
    body = struct.pack("<iII", sec, nsec, len(fid)) + fid
    return ENCAPSULATION + body + b"\x00" * (-len(body) % align)


def header_stamp_ns(cdr: bytes) -> int | None:
    """The ``header.stamp`` (integer ns) of a serialized message that begins with a
    ``std_msgs/Header`` (``sensor_msgs/Imu``, any encapsulation byte order); None when
    ``cdr`` is too short. The reading side of :func:`header`."""
    if len(cdr) < 12:
        return None
    order = "<" if cdr[1] & 1 else ">"
    sec, nsec = struct.unpack_from(order + "iI", cdr, 4)
    return sec * _NS + nsec


_F37 = struct.Struct("<37d")
_F4 = struct.Struct("<4d")


def imu(head: bytes, values) -> bytes:
    """``sensor_msgs/Imu`` after :func:`header` (``align=8``): ``values`` are the 37 doubles
    orientation (x y z w), its covariance (9), angular_velocity (3), its covariance (9),
    linear_acceleration (3), its covariance (9)."""
    return head + _F37.pack(*values)


def quaternion_stamped(head: bytes, x: float, y: float, z: float, w: float) -> bytes:
    """``geometry_msgs/QuaternionStamped`` after :func:`header` (``align=8``)."""
    return head + _F4.pack(x, y, z, w)


def image(ns: int, frame_id: str, frame: np.ndarray, encoding: str = "rgb8") -> bytes:
    """``sensor_msgs/Image`` of an ``(H, W, C)`` uint8 frame (``step = W C``,
    ``is_bigendian = 0``), the pixels copied once."""
    h, w = int(frame.shape[0]), int(frame.shape[1])
    ch = int(frame.shape[2]) if frame.ndim == 3 else 1
    head = header(ns, frame_id, 4)
    enc = encoding.encode() + b"\x00"
    off = len(head) - 4 + 8 + 4 + len(enc) + 1          # after is_bigendian
    mid = (struct.pack("<III", h, w, len(enc)) + enc + b"\x00"
           + b"\x00" * (-off % 4) + struct.pack("<II", w * ch, h * w * ch))
    data = np.ascontiguousarray(frame, dtype=np.uint8).reshape(-1)
    return b"".join((head, mid, data))
