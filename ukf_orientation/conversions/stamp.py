"""``builtin_interfaces/Time`` ↔ seconds, exactly.

A stamp is an integer pair ``(sec, nanosec)``. Going through integer nanoseconds (never
``t * 1e9`` on a float: at Unix times ~1.3e9 s that product has a resolution of 256 ns)
gives these guarantees:

* ``stamp_to_nanoseconds(nanoseconds_to_stamp(n)) == n`` for every representable ``n``;
* ``stamp_to_seconds(seconds_to_stamp(t)) == t`` bit for bit whenever the float spacing of
  ``t`` is coarser than 2 ns (|t| ≳ 1.7e7 s, i.e. every Unix-time recording), and within
  0.5 ns otherwise (a stamp cannot hold more).
"""
from __future__ import annotations

from builtin_interfaces.msg import Time
from rosgraph_msgs.msg import Clock

from ..core.timestamps import NS_PER_S, seconds_to_nanoseconds

__all__ = [
    "NS_PER_S", "seconds_to_nanoseconds", "seconds_to_stamp", "nanoseconds_to_stamp",
    "stamp_to_nanoseconds", "stamp_to_seconds", "clock_message", "set_stamp",
]

_SEC_MAX = 2 ** 31 - 1


def nanoseconds_to_stamp(ns: int, msg: Time | None = None) -> Time:
    """Integer nanoseconds (≥ 0, < 2³¹ s) → ``builtin_interfaces/Time``; fills ``msg`` if
    given (no allocation), else a new message."""
    sec, nsec = divmod(int(ns), NS_PER_S)
    if not 0 <= sec <= _SEC_MAX:
        raise ValueError(f"stamp {ns} ns is outside builtin_interfaces/Time [0, 2^31) s")
    if msg is None:
        return Time(sec=sec, nanosec=nsec)
    msg.sec = sec
    msg.nanosec = nsec
    return msg


def seconds_to_stamp(t: float, msg: Time | None = None) -> Time:
    """Float seconds → ``builtin_interfaces/Time`` (see the module docstring for exactness)."""
    return nanoseconds_to_stamp(seconds_to_nanoseconds(t), msg)


def stamp_to_nanoseconds(stamp: Time) -> int:
    """``builtin_interfaces/Time`` → integer nanoseconds (exact)."""
    return stamp.sec * NS_PER_S + stamp.nanosec


def stamp_to_seconds(stamp: Time) -> float:
    """``builtin_interfaces/Time`` → float seconds: ``sec + nanosec / 1e9``, both terms
    correctly rounded, so a stamp made by :func:`seconds_to_stamp` gives back its float."""
    return stamp.sec + stamp.nanosec / 1e9


def set_stamp(header, ns: int) -> None:
    """Set ``header.stamp`` in place from integer nanoseconds."""
    nanoseconds_to_stamp(ns, header.stamp)


def clock_message(ns: int, msg: Clock | None = None) -> Clock:
    """``rosgraph_msgs/Clock`` for integer nanoseconds (fills ``msg`` if given)."""
    if msg is None:
        msg = Clock()
    nanoseconds_to_stamp(ns, msg.clock)
    return msg
