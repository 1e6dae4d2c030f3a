"""Read an IMU stream and a ground-truth orientation stream out of a rosbag2 bag as numpy
arrays (``rosbags`` deserialisation, no rclpy).

* :func:`read_imu`: ``sensor_msgs/msg/Imu`` → :class:`ImuStream`. Stamps come from the
  message headers (integer nanoseconds), units are SI as REP 145 says (rad/s, m/s²), the
  ``-1`` markers of ``angular_velocity_covariance[0]`` / ``linear_acceleration_covariance[0]``
  mark that sensor as missing in that message.
* :func:`read_orientations`: ``geometry_msgs/msg/QuaternionStamped`` or ``PoseStamped`` →
  stamps and body→world quaternions (scalar-first, as the core uses them).
* :func:`read_mag`: ``sensor_msgs/msg/MagneticField`` → :class:`MagStream` (tesla, the
  sensor's frame, REP 145; stamps from the headers); :func:`mag_topic` finds the topic.

The topic defaults to the bag's only (or first) topic of a suitable type.
"""
from __future__ import annotations

from dataclasses import dataclass, field as dc_field
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from . import BagError, BagReader, _one_line, jazzy_typestore, open_bag

__all__ = ["ImuStream", "MagStream", "read_imu", "read_mag", "mag_topic", "mag_like_topics",
           "read_orientations", "IMU_TYPE", "MAG_TYPE", "ORIENTATION_TYPES", "pick_topic"]

IMU_TYPE = "sensor_msgs/msg/Imu"
MAG_TYPE = "sensor_msgs/msg/MagneticField"
ORIENTATION_TYPES = ("geometry_msgs/msg/QuaternionStamped", "geometry_msgs/msg/PoseStamped")
_NO_DATA = -1.0
_NS = 1_000_000_000


@dataclass
class ImuStream:
    """``sensor_msgs/Imu`` messages of one topic, in bag order."""

    topic: str
    ns: NDArray[np.int64]               # header stamps, integer nanoseconds
    accel: NDArray[np.float64]          # (N, 3) m/s²
    gyro: NDArray[np.float64]           # (N, 3) rad/s
    gyro_valid: NDArray[np.bool_]       # False where angular_velocity_covariance[0] == -1
    accel_valid: NDArray[np.bool_]      # False where linear_acceleration_covariance[0] == -1
    frame_id: str
    #: log (receive) times, integer nanoseconds: where each message sits in the bag
    log_ns: NDArray[np.int64] = dc_field(default_factory=lambda: np.zeros(0, np.int64))

    @property
    def ts(self) -> NDArray[np.float64]:
        """Header stamps in seconds (float64)."""
        return self.ns / 1e9

    @property
    def relative_ts(self) -> NDArray[np.float64]:
        """Seconds since the first stamp, exact to the nanosecond (what the filter
        integrates: float seconds at the ROS epoch only resolve 0.24 µs)."""
        return (self.ns - self.ns[0]) / 1e9

    def __len__(self) -> int:
        return int(self.ns.size)


def pick_topic(bag: BagReader, types: tuple[str, ...], topic: str | None, what: str) -> str:
    """``topic`` checked against ``types``, or the bag's only/first topic of those types."""
    offered = [t for t in bag.topics if t.msgtype in types]
    if topic is not None:
        for t in bag.topics:
            if t.name == topic:
                if t.msgtype not in types:
                    raise BagError(f"{bag.path}: topic {topic} is {t.msgtype}, not "
                                   f"{' or '.join(types)}")
                return topic
        names = ", ".join(t.name for t in offered) or "none"
        raise BagError(f"{bag.path}: no topic {topic} (topics of type "
                       f"{' or '.join(types)}: {names})")
    if not offered:
        raise BagError(f"{bag.path}: no {what} topic ({' or '.join(types)}) in the bag; "
                       f"its topics: {', '.join(t.name + ' ' + t.msgtype for t in bag.topics)}")
    return offered[0].name


def _stamp_ns(header, where: str) -> int:
    sec, nsec = int(header.stamp.sec), int(header.stamp.nanosec)
    if not (0 <= nsec < _NS):
        raise BagError(f"{where}: a header stamp has nanosec {nsec} (must be 0 .. 999999999)")
    return sec * _NS + nsec


def _deserialized(bag: BagReader, store, name: str, msgtype: str, where: str):
    """``(log time ns, message)`` of topic ``name`` deserialized as ``msgtype``, in bag
    order; a damaged one is a :class:`BagError` naming ``where``."""
    for _, log_ns, data in bag.messages([name]):
        try:
            m = store.deserialize_cdr(data, msgtype)
        except Exception as exc:  # noqa: BLE001 - a damaged message
            raise BagError(f"{where}: a message does not deserialize as {msgtype} "
                           f"({_one_line(exc)})") from None
        yield log_ns, m


def read_imu(path: str | Path, topic: str | None = None) -> ImuStream:
    """The Imu messages of ``topic`` (default: the bag's only/first Imu topic)."""
    store = jazzy_typestore()
    with open_bag(path) as bag:
        name = pick_topic(bag, (IMU_TYPE,), topic, "IMU")
        ns, acc, gyr, gv, av, logs = [], [], [], [], [], []
        frame = ""
        where = f"{bag.path} {name}"
        for log_ns, m in _deserialized(bag, store, name, IMU_TYPE, where):
            logs.append(log_ns)
            ns.append(_stamp_ns(m.header, where))
            a, g = m.linear_acceleration, m.angular_velocity
            acc.append((a.x, a.y, a.z))
            gyr.append((g.x, g.y, g.z))
            gv.append(float(m.angular_velocity_covariance[0]) != _NO_DATA)
            av.append(float(m.linear_acceleration_covariance[0]) != _NO_DATA)
            frame = frame or m.header.frame_id
        if not ns:
            raise BagError(f"{where}: no messages on the IMU topic")
    return ImuStream(name, np.asarray(ns, dtype=np.int64), np.asarray(acc, dtype=np.float64),
                     np.asarray(gyr, dtype=np.float64), np.asarray(gv, dtype=np.bool_),
                     np.asarray(av, dtype=np.bool_), frame, np.asarray(logs, dtype=np.int64))


def read_orientations(path: str | Path, topic: str | None = None
                      ) -> tuple[str, NDArray[np.int64], NDArray[np.float64]]:
    """``(topic, stamps ns, (N, 4) quaternions w, x, y, z)`` of a QuaternionStamped or
    PoseStamped topic (default: the bag's only/first one). Messages whose quaternion is
    not finite or far from unit length are dropped."""
    store = jazzy_typestore()
    with open_bag(path) as bag:
        name = pick_topic(bag, ORIENTATION_TYPES, topic, "ground-truth orientation")
        msgtype = next(t.msgtype for t in bag.topics if t.name == name)
        where = f"{bag.path} {name}"
        ns, qs = [], []
        for _, m in _deserialized(bag, store, name, msgtype, where):
            q = m.quaternion if msgtype.endswith("QuaternionStamped") else m.pose.orientation
            ns.append(_stamp_ns(m.header, where))
            qs.append((q.w, q.x, q.y, q.z))
    if not ns:
        raise BagError(f"{where}: no messages on the ground-truth topic")
    ns_a = np.asarray(ns, dtype=np.int64)
    q_a = np.asarray(qs, dtype=np.float64)
    norm = np.linalg.norm(q_a, axis=1)
    ok = np.isfinite(q_a).all(axis=1) & (np.abs(norm - 1.0) < 1e-3)
    if ok.sum() < 2:
        raise BagError(f"{where}: fewer than two usable (finite, unit) orientations")
    order = np.argsort(ns_a[ok], kind="stable")
    return name, ns_a[ok][order], q_a[ok][order] / norm[ok][order, None]


@dataclass
class MagStream:
    """``sensor_msgs/MagneticField`` messages of one topic, in bag order."""

    topic: str
    ns: NDArray[np.int64]               # header stamps, integer nanoseconds
    field: NDArray[np.float64]          # (M, 3) T, the sensor's frame
    frame_id: str
    #: log (receive) times, integer nanoseconds: where each message sits in the bag
    log_ns: NDArray[np.int64] = dc_field(default_factory=lambda: np.zeros(0, np.int64))

    def __len__(self) -> int:
        return int(self.ns.size)


def mag_topic(path: str | Path, topic: str | None = None) -> str | None:
    """``topic`` checked to be a MagneticField topic of the bag, or the bag's only one;
    None when ``topic`` is None and the bag has none. A bag with several and no ``topic``
    is a :class:`BagError` asking for one (they were paired with the IMU silently, the
    first one)."""
    with open_bag(path) as bag:
        return _mag_topic(bag, topic)


def _mag_topic(bag: BagReader, topic: str | None) -> str | None:
    if topic is None:
        names = [t.name for t in bag.topics if t.msgtype == MAG_TYPE]
        if not names:
            return None
        if len(names) > 1:
            raise BagError(f"{bag.path}: {len(names)} {MAG_TYPE} topics "
                           f"({', '.join(names)}): say which magnetometer to use with "
                           f"--mag-topic")
    return pick_topic(bag, (MAG_TYPE,), topic, "magnetometer")


def mag_like_topics(path: str | Path) -> list[tuple[str, str]]:
    """``(name, type)`` of the bag's topics named like a magnetometer (a last name part
    with ``mag`` in it, e.g. ``/imu/mag``) that are not ``sensor_msgs/msg/MagneticField``:
    what a user may have meant as the magnetometer."""
    with open_bag(path) as bag:
        return [(t.name, t.msgtype) for t in bag.topics if t.msgtype != MAG_TYPE
                and "mag" in t.name.rstrip("/").rsplit("/", 1)[-1].lower()]


def read_mag(path: str | Path, topic: str | None = None) -> MagStream:
    """The MagneticField messages of ``topic`` (default: the bag's only one; several:
    :class:`BagError` asking for one, :func:`mag_topic`)."""
    store = jazzy_typestore()
    with open_bag(path) as bag:
        name = _mag_topic(bag, topic) or pick_topic(bag, (MAG_TYPE,), topic, "magnetometer")
        where = f"{bag.path} {name}"
        ns, field, logs = [], [], []
        frame = ""
        for log_ns, m in _deserialized(bag, store, name, MAG_TYPE, where):
            logs.append(log_ns)
            ns.append(_stamp_ns(m.header, where))
            f = m.magnetic_field
            field.append((f.x, f.y, f.z))
            frame = frame or m.header.frame_id
        if not ns:
            raise BagError(f"{where}: no messages on the magnetometer topic")
    return MagStream(name, np.asarray(ns, dtype=np.int64),
                     np.asarray(field, dtype=np.float64).reshape(-1, 3), frame,
                     np.asarray(logs, dtype=np.int64))
