"""Read an IMU stream, a magnetometer stream and a ground-truth orientation stream out of a
rosbag2 bag as numpy arrays (no rclpy).

* :func:`read_streams`: the topics a command needs (IMU, magnetometer, ground truth) in
  **one pass** over an opened bag (:meth:`~ukf_orientation.bags.BagReader.read_topics`),
  each decoded straight from its CDR bytes into arrays
  (:func:`~ukf_orientation.conversions.cdr_decode.decode_stamped`), rosbags' general
  deserialiser for any message that does not have the fixed layout (big-endian CDR, an
  odd size): the same arrays, the same errors, as deserialising every message;

* :func:`read_imu`: ``sensor_msgs/msg/Imu`` → :class:`ImuStream`. Stamps come from the
  message headers (integer nanoseconds), units are SI as REP 145 says (rad/s, m/s²), the
  ``-1`` markers of ``angular_velocity_covariance[0]`` / ``linear_acceleration_covariance[0]``
  mark that sensor as missing in that message.
* :func:`read_orientations`: ``geometry_msgs/msg/QuaternionStamped`` or ``PoseStamped`` →
  stamps and body→world quaternions (scalar-first, as the core uses them).
* :func:`read_mag`: ``sensor_msgs/msg/MagneticField`` → :class:`MagStream` (tesla, the
  sensor's frame, REP 145; stamps from the headers); :func:`mag_topic` finds the topic.

The topic defaults to the bag's only (or first) topic of a suitable type. The ``read_*``
functions open the bag for one stream; a command that needs several opens it once and
calls :func:`read_streams`.
"""
from __future__ import annotations

import re

from dataclasses import dataclass, field as dc_field
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from . import BagError, BagReader, _one_line, jazzy_typestore, open_bag

__all__ = ["ImuStream", "MagStream", "BagStreams", "read_streams", "read_imu", "read_mag",
           "mag_topic", "choose_mag_topic", "mag_like_topics", "read_orientations",
           "IMU_TYPE", "MAG_TYPE", "ORIENTATION_TYPES", "pick_topic"]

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


# Columns of the float64 blocks (cdr_decode.LAYOUTS) that the streams use.
_IMU_COLUMNS = (25, 26, 27, 13, 14, 15, 16, 28)   # accel xyz, gyro xyz, their covariance[0]
_MAG_COLUMNS = (0, 1, 2)                          # the field xyz
_QUAT_COLUMNS = {"geometry_msgs/msg/QuaternionStamped": (3, 0, 1, 2),   # w x y z
                 "geometry_msgs/msg/PoseStamped": (6, 3, 4, 5)}


@dataclass
class _Decoded:
    ns: NDArray[np.int64]               # header stamps, integer nanoseconds
    values: NDArray[np.float64]         # (N, C) the columns asked for
    frame_id: str                       # the first non-empty header.frame_id
    log_ns: NDArray[np.int64]


def _decode(raw, msgtype: str, columns, where: str) -> _Decoded:
    """The messages ``raw`` (:class:`~ukf_orientation.bags.RawMessages`) of ``msgtype``:
    stamps, the float64 ``columns`` and the first non-empty frame_id, as deserialising each
    one with rosbags would give them; the first message that does not deserialize, or
    whose stamp has an impossible nanosec, is a :class:`BagError` naming ``where``."""
    from ..conversions.cdr_decode import LAYOUTS, decode_stamped, flatten

    block = decode_stamped(raw.buffer, raw.offsets, raw.sizes, LAYOUTS[msgtype], columns)
    sec, nsec, values = block.sec, block.nanosec, block.values
    frame_ids: dict[int, str] = {}          # of the messages rosbags decoded
    failed = None
    slow = np.flatnonzero(~block.ok)
    if slow.size:
        store = jazzy_typestore()
        cols = list(columns)
        for i in slow.tolist():
            try:
                m = store.deserialize_cdr(raw.message(i), msgtype)
            except Exception as exc:  # noqa: BLE001 - a damaged message
                failed = (i, f"{where}: a message does not deserialize as {msgtype} "
                             f"({_one_line(exc)})")
                break
            sec[i], nsec[i] = int(m.header.stamp.sec), int(m.header.stamp.nanosec)
            flat = flatten(m, msgtype)
            values[i] = [flat[c] for c in cols]
            frame_ids[i] = m.header.frame_id
    bad = np.flatnonzero((nsec < 0) | (nsec >= _NS))
    if bad.size and (failed is None or bad[0] < failed[0]):
        raise BagError(f"{where}: a header stamp has nanosec {int(nsec[bad[0]])} (must be "
                       f"0 .. 999999999)")
    if failed is not None:
        raise BagError(failed[1])
    return _Decoded(sec * _NS + nsec, values, _first_frame(block, frame_ids), raw.log_ns)


def _first_frame(block, frame_ids: dict[int, str]) -> str:
    """The first non-empty frame_id in message order (``frame = frame or frame_id``)."""
    nonempty = [k for k, f in enumerate(block.frames) if f]
    fast = np.flatnonzero(np.isin(block.frame, nonempty)) if nonempty else np.zeros(0, int)
    best = (int(fast[0]), block.frames[int(block.frame[fast[0]])]) if fast.size else None
    for i, f in frame_ids.items():
        if f and (best is None or i < best[0]):
            best = (i, f)
    return best[1] if best else ""


@dataclass
class BagStreams:
    """What :func:`read_streams` read in its one pass (None: not asked for)."""

    imu: "ImuStream | None" = None
    mag: "MagStream | None" = None
    #: ``(topic, stamps ns, (N, 4) quaternions w, x, y, z)`` (see :func:`read_orientations`)
    truth: tuple | None = None


def read_streams(bag: BagReader, *, imu: str | None = None, mag: str | None = None,
                 truth: str | None = None) -> BagStreams:
    """The topics named (already chosen: :func:`pick_topic`, :func:`choose_mag_topic`)
    read in one pass over ``bag``: ``imu`` (``sensor_msgs/msg/Imu``) as an
    :class:`ImuStream`, ``mag`` (``sensor_msgs/msg/MagneticField``) as a
    :class:`MagStream`, ``truth`` (QuaternionStamped or PoseStamped) as
    :func:`read_orientations` returns it."""
    names = [t for t in (imu, mag, truth) if t is not None]
    raw = bag.read_topics(list(dict.fromkeys(names)))
    out = BagStreams()
    if truth is not None:           # first: what evaluate said first when it read it alone
        out.truth = _orientations(bag, truth, raw[truth])
    if imu is not None:
        where = f"{bag.path} {imu}"
        d = _decode(raw[imu], IMU_TYPE, _IMU_COLUMNS, where)
        if not d.ns.size:
            raise BagError(f"{where}: no messages on the IMU topic")
        v = d.values
        out.imu = ImuStream(imu, d.ns, np.ascontiguousarray(v[:, 0:3]),
                            np.ascontiguousarray(v[:, 3:6]), v[:, 6] != _NO_DATA,
                            v[:, 7] != _NO_DATA, d.frame_id, d.log_ns)
    if mag is not None:
        where = f"{bag.path} {mag}"
        d = _decode(raw[mag], MAG_TYPE, _MAG_COLUMNS, where)
        if not d.ns.size:
            raise BagError(f"{where}: no messages on the magnetometer topic")
        out.mag = MagStream(mag, d.ns, d.values.reshape(-1, 3), d.frame_id, d.log_ns)
    return out


def read_imu(path: str | Path, topic: str | None = None) -> ImuStream:
    """The Imu messages of ``topic`` (default: the bag's only/first Imu topic)."""
    with open_bag(path) as bag:
        name = pick_topic(bag, (IMU_TYPE,), topic, "IMU")
        return read_streams(bag, imu=name).imu


def read_orientations(path: str | Path, topic: str | None = None
                      ) -> tuple[str, NDArray[np.int64], NDArray[np.float64]]:
    """``(topic, stamps ns, (N, 4) quaternions w, x, y, z)`` of a QuaternionStamped or
    PoseStamped topic (default: the bag's only/first one). Messages whose quaternion is
    not finite or far from unit length are dropped."""
    with open_bag(path) as bag:
        name = pick_topic(bag, ORIENTATION_TYPES, topic, "ground-truth orientation")
        return read_streams(bag, truth=name).truth


def _orientations(bag: BagReader, name: str, raw):
    msgtype = next(t.msgtype for t in bag.topics if t.name == name)
    where = f"{bag.path} {name}"
    d = _decode(raw, msgtype, _QUAT_COLUMNS[msgtype], where)
    if not d.ns.size:
        raise BagError(f"{where}: no messages on the ground-truth topic")
    ns_a, q_a = d.ns, d.values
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
    """:func:`choose_mag_topic` of the bag at ``path``."""
    with open_bag(path) as bag:
        return choose_mag_topic(bag, topic)


def choose_mag_topic(bag: BagReader, topic: str | None) -> str | None:
    """``topic`` checked to be a MagneticField topic of the bag, or the bag's only one;
    None when ``topic`` is None and the bag has none. A bag with several and no ``topic``
    is a :class:`BagError` asking for one (they were paired with the IMU silently, the
    first one)."""
    if topic is None:
        names = [t.name for t in bag.topics if t.msgtype == MAG_TYPE]
        if not names:
            return None
        if len(names) > 1:
            raise BagError(f"{bag.path}: {len(names)} {MAG_TYPE} topics "
                           f"({', '.join(names)}): say which magnetometer to use with "
                           f"--mag-topic")
    return pick_topic(bag, (MAG_TYPE,), topic, "magnetometer")


def named_like_magnetometer(topic: str) -> bool:
    """Whether the last part of ``topic`` has a word starting with ``mag`` (words split at
    ``_``, ``-``, digits' edges and camelCase): ``/imu/mag``, ``/mag_raw``,
    ``/imu/magnetic_field``, ``/imuMag``; not ``/camera/image_raw``."""
    last = topic.rstrip("/").rsplit("/", 1)[-1]
    words = re.split(r"[^A-Za-z]+|(?<=[a-z])(?=[A-Z])", last)
    return any(w.lower().startswith("mag") for w in words)


def mag_like_topics(bag: str | Path | BagReader) -> list[tuple[str, str]]:
    """``(name, type)`` of the bag's topics named like a magnetometer
    (:func:`named_like_magnetometer`, e.g. ``/imu/mag``) that are not
    ``sensor_msgs/msg/MagneticField``: what a user may have meant as the magnetometer.
    ``bag``: a path or an opened bag."""
    if not isinstance(bag, BagReader):
        with open_bag(bag) as opened:
            return mag_like_topics(opened)
    return [(t.name, t.msgtype) for t in bag.topics if t.msgtype != MAG_TYPE
            and named_like_magnetometer(t.name)]


def read_mag(path: str | Path, topic: str | None = None) -> MagStream:
    """The MagneticField messages of ``topic`` (default: the bag's only one; several:
    :class:`BagError` asking for one, :func:`choose_mag_topic`)."""
    with open_bag(path) as bag:
        name = choose_mag_topic(bag, topic) or pick_topic(bag, (MAG_TYPE,), topic,
                                                          "magnetometer")
        return read_streams(bag, mag=name).mag
