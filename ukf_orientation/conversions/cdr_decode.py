"""Vectorised decoding of the fixed-layout stamped messages straight from their CDR bytes
into numpy arrays: the reading side of :mod:`.cdr`. Pure numpy (no ROS imports).

The messages decoded here are a ``std_msgs/Header`` followed by a fixed block of
``float64`` (:data:`LAYOUTS`): ``sensor_msgs/msg/Imu`` (37: orientation x y z w, its
covariance 9, angular_velocity 3, its covariance 9, linear_acceleration 3, its covariance
9, as :func:`.cdr.imu` writes them), ``sensor_msgs/msg/MagneticField`` (12: the field x y z
in T, its covariance 9), ``geometry_msgs/msg/QuaternionStamped`` (4: x y z w) and
``geometry_msgs/msg/PoseStamped`` (7: position x y z, orientation x y z w).

CDR layout (XCDR1, little endian, as ROS 2 Jazzy's rmw and rosbags write it), offsets in
bytes from the message's start::

    0   encapsulation  00 01 (CDR_LE) + 2 option bytes (ignored, as rosbags does)
    4   header.stamp.sec      int32
    8   header.stamp.nanosec  uint32
    12  len(frame_id) + 1     uint32 (the string's bytes with its NUL terminator)
    16  frame_id (UTF-8), NUL, zero padding up to the next multiple of 8 counted from 4
    B   the float64 block: B = 4 + ceil8(12 + len + 1), message size B + 8 K

Only ``frame_id`` varies in length, so a message's place of every field follows from that
one length: :func:`decode_stamped` reads the lengths of all messages at once, checks each
message against the layout (encapsulation, string length and terminator, the exact size,
valid UTF-8) and gathers the stamps and the requested float64 columns with a few numpy
gathers over one buffer holding every message. A message that does not fit (big-endian
CDR, a size that is not the layout's, a damaged string) is marked ``ok = False``: the
caller decodes it with the general deserialiser (rosbags), which also says what is wrong
with it. :func:`flatten` gives the same float64 block from a deserialised message object,
so that both paths fill the same arrays.
"""
from __future__ import annotations

from typing import NamedTuple, Sequence

import numpy as np
from numpy.typing import NDArray

__all__ = ["LAYOUTS", "StampedBlock", "decode_stamped", "flatten", "concatenate"]

#: Message type → number of float64 after the header.
LAYOUTS: dict[str, int] = {
    "sensor_msgs/msg/Imu": 37,
    "sensor_msgs/msg/MagneticField": 12,
    "geometry_msgs/msg/QuaternionStamped": 4,
    "geometry_msgs/msg/PoseStamped": 7,
}

_HEAD = 16          # encapsulation (4) + stamp (8) + string length (4)


class StampedBlock(NamedTuple):
    """What :func:`decode_stamped` read, one row per message (rows where ``ok`` is False
    hold zeros and frame -1: the general deserialiser fills them).

    ``sec`` / ``nanosec`` ``(N,)`` int64: ``header.stamp`` as stored (``nanosec`` is not
    range-checked here); ``frame`` ``(N,)`` int64: index into ``frames``, the distinct
    ``header.frame_id`` strings in order of first appearance; ``values`` ``(N, C)`` float64:
    the requested columns of the float64 block."""

    ok: NDArray[np.bool_]
    sec: NDArray[np.int64]
    nanosec: NDArray[np.int64]
    frame: NDArray[np.int64]
    frames: list[str]
    values: NDArray[np.float64]


def concatenate(messages: Sequence[bytes | memoryview]) -> tuple[bytes, NDArray[np.int64],
                                                                  NDArray[np.int64]]:
    """``(buffer, offsets, sizes)``: the messages one after the other in one buffer (what
    :func:`decode_stamped` takes)."""
    sizes = np.fromiter(map(len, messages), dtype=np.int64, count=len(messages))
    offsets = np.zeros(sizes.size, dtype=np.int64)
    if sizes.size > 1:
        np.cumsum(sizes[:-1], out=offsets[1:])
    return b"".join(messages), offsets, sizes


def _stride(starts: NDArray[np.int64]) -> int | None:
    """The constant step between ``starts`` (messages of one size one after the other, as
    in most bags), or None."""
    if starts.size < 2:
        return None
    d = np.diff(starts)
    step = int(d[0])
    return step if step > 0 and bool((d == step).all()) else None


def _strided(u8: NDArray[np.uint8], starts: NDArray[np.int64], width: int, dtype="u1"
             ) -> NDArray | None:
    """A view of ``width`` bytes at each of ``starts`` as ``(n, width / itemsize)`` of
    ``dtype``, without copying, where ``starts`` advance by one step; else None."""
    step = _stride(starts)
    if step is None or int(starts[-1]) + width > u8.size:
        return None
    dt = np.dtype(dtype)
    return np.ndarray((starts.size, width // dt.itemsize), dtype=dt, buffer=u8,
                      offset=int(starts[0]), strides=(step, dt.itemsize))


def _gather(u8: NDArray[np.uint8], starts: NDArray[np.int64], width: int) -> NDArray[np.uint8]:
    """``(n, width)`` bytes: ``width`` bytes from each of ``starts``."""
    if width == 0 or starts.size == 0:
        return np.zeros((starts.size, width), dtype=np.uint8)
    view = _strided(u8, starts, width)
    if view is not None:
        return view
    return u8[starts[:, None] + np.arange(width, dtype=np.int64)]


def _float64_columns(buf, u8, starts: NDArray[np.int64], cols: NDArray[np.int64]
                     ) -> NDArray[np.float64]:
    """``(n, len(cols))`` float64 (little endian) at byte ``starts + 8 cols`` of ``buf``.
    Messages whose blocks start at the same place modulo 8 share one float64 view of the
    buffer, so that each value is one element gather (not eight byte gathers)."""
    out = np.empty((starts.size, cols.size), dtype=np.float64)
    if starts.size == 0 or cols.size == 0:
        return out
    width = 8 * (int(cols.max()) + 1)
    view = _strided(u8, starts, width, "<f8")
    if view is not None:
        out[:] = view[:, cols]
        return out
    phase = starts % 8
    for a in np.unique(phase).tolist():
        rows = np.flatnonzero(phase == a)
        view = np.frombuffer(buf, dtype="<f8", offset=a, count=(len(buf) - a) // 8)
        first = (starts[rows] - a) // 8
        out[rows] = view[first[:, None] + cols]
    return out


def _frames(u8: NDArray[np.uint8], offsets: NDArray[np.int64], length: NDArray[np.int64],
            ok: NDArray[np.bool_]) -> tuple[NDArray[np.int64], list[str], NDArray[np.bool_]]:
    """Index of each ``ok`` message's frame_id among the distinct ones (in order of first
    appearance), the strings, and ``ok`` with the messages whose frame_id is not UTF-8
    taken out (rosbags then says so)."""
    frame = np.full(offsets.size, -1, dtype=np.int64)
    found: dict[bytes, int] = {}
    firsts: list[tuple[int, bytes]] = []            # (first message, bytes) per string
    groups = []
    for L in np.unique(length[ok]).tolist():
        rows = np.flatnonzero(ok & (length == L))
        base = len(firsts)
        if L == 1:                                  # the empty string
            inverse = np.zeros(rows.size, dtype=np.int64)
            firsts.append((int(rows[0]), b""))
        else:
            raw = _gather(u8, offsets[rows] + _HEAD, int(L) - 1)
            if (raw == raw[0]).all():               # one frame_id (the usual bag)
                uniq, first = raw[:1], np.zeros(1, dtype=np.int64)
                inverse = np.zeros(rows.size, dtype=np.int64)
            else:
                uniq, first, inverse = np.unique(raw, axis=0, return_index=True,
                                                 return_inverse=True)
            firsts += [(int(rows[f]), u.tobytes()) for f, u in zip(first.tolist(), uniq)]
        groups.append((rows, inverse.reshape(-1), base))
    # Number the strings by first appearance (what "the first frame_id" means).
    order = sorted(range(len(firsts)), key=lambda k: firsts[k][0])
    index = np.empty(len(firsts), dtype=np.int64)
    frames: list[str] = []
    bad = np.zeros(len(firsts), dtype=bool)
    for k in order:
        b = firsts[k][1]
        try:
            text = b.decode()
        except UnicodeDecodeError:
            bad[k] = True
            index[k] = -1
            continue
        if b not in found:
            found[b] = len(frames)
            frames.append(text)
        index[k] = found[b]
    ok = ok.copy()
    for rows, inverse, base in groups:
        idx = index[base + inverse]
        frame[rows] = idx
        ok[rows[idx < 0]] = False
    return frame, frames, ok


def decode_stamped(buf: bytes | memoryview, offsets: NDArray[np.int64],
                   sizes: NDArray[np.int64], n_doubles: int,
                   columns: Sequence[int] | None = None) -> StampedBlock:
    """Decode the messages ``buf[offsets[i]:offsets[i] + sizes[i]]`` of a type laid out as
    a header and ``n_doubles`` float64 (:data:`LAYOUTS`; see the module text).
    ``columns``: which of the float64 to return (default all, in order)."""
    offsets = np.asarray(offsets, dtype=np.int64)
    sizes = np.asarray(sizes, dtype=np.int64)
    n = offsets.size
    cols = (np.arange(n_doubles, dtype=np.int64) if columns is None
            else np.asarray(columns, dtype=np.int64))
    if cols.size and (cols.min() < 0 or cols.max() >= n_doubles):
        raise ValueError(f"columns must be in 0 .. {n_doubles - 1}")
    u8 = np.frombuffer(buf, dtype=np.uint8)
    if n and (offsets.min() < 0 or (offsets + sizes).max() > u8.size):
        raise ValueError("a message lies outside the buffer")
    # Room for the encapsulation, the stamp, the string length and its terminator.
    ok = sizes >= _HEAD + 1
    safe = np.where(ok, offsets, 0)
    head = _gather(u8, safe, _HEAD) if u8.size >= _HEAD else np.zeros((n, _HEAD), np.uint8)
    ok &= (head[:, 0] == 0) & (head[:, 1] == 1)
    length = head[:, 12:16].copy().view("<u4").reshape(n).astype(np.int64)
    block = 4 + ((12 + length + 7) & ~7)
    ok &= (length >= 1) & (sizes == block + 8 * n_doubles)
    term = np.where(ok, offsets + _HEAD + length - 1, 0)
    ok &= u8[term] == 0 if u8.size else ok
    frame, frames, ok = _frames(u8, offsets, length, ok)
    sec = np.where(ok, head[:, 4:8].copy().view("<i4").reshape(n), 0).astype(np.int64)
    nanosec = np.where(ok, head[:, 8:12].copy().view("<u4").reshape(n), 0).astype(np.int64)
    values = np.zeros((n, cols.size), dtype=np.float64)
    rows = np.flatnonzero(ok)
    values[rows] = _float64_columns(buf, u8, offsets[rows] + block[rows], cols)
    return StampedBlock(ok, sec, nanosec, frame, frames, values)


def _xyz(v) -> list[float]:
    return [float(v.x), float(v.y), float(v.z)]


def _xyzw(q) -> list[float]:
    return [float(q.x), float(q.y), float(q.z), float(q.w)]


def _nine(c) -> list[float]:
    return [float(x) for x in np.asarray(c, dtype=np.float64).reshape(9)]


def flatten(msg, msgtype: str) -> list[float]:
    """The float64 block of a deserialised message (any object with the message's fields,
    e.g. rosbags'), in the layout's order (:data:`LAYOUTS`)."""
    if msgtype == "sensor_msgs/msg/Imu":
        return (_xyzw(msg.orientation) + _nine(msg.orientation_covariance)
                + _xyz(msg.angular_velocity) + _nine(msg.angular_velocity_covariance)
                + _xyz(msg.linear_acceleration) + _nine(msg.linear_acceleration_covariance))
    if msgtype == "sensor_msgs/msg/MagneticField":
        return _xyz(msg.magnetic_field) + _nine(msg.magnetic_field_covariance)
    if msgtype == "geometry_msgs/msg/QuaternionStamped":
        return _xyzw(msg.quaternion)
    if msgtype == "geometry_msgs/msg/PoseStamped":
        return _xyz(msg.pose.position) + _xyzw(msg.pose.orientation)
    raise ValueError(f"no fixed layout for {msgtype}")
