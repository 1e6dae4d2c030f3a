"""Float seconds → integer nanoseconds, exactly (no ROS types: the core's side of
:mod:`ukf_orientation.conversions.stamp`, which re-exports these)."""
from __future__ import annotations

import math

__all__ = ["NS_PER_S", "seconds_to_nanoseconds", "seconds_to_nanoseconds_array",
           "format_nanoseconds"]

NS_PER_S = 1_000_000_000


def seconds_to_nanoseconds(t: float) -> int:
    """Float seconds → integer nanoseconds, rounded to the nearest nanosecond.

    The whole seconds are split off first (``t - floor(t)`` is exact in floating point),
    so no precision is lost at large ``t``."""
    t = float(t)
    if not math.isfinite(t):
        raise ValueError(f"a stamp must be finite, got {t!r}")
    sec = math.floor(t)
    ns = int(round((t - sec) * NS_PER_S))
    return int(sec) * NS_PER_S + ns


def seconds_to_nanoseconds_array(ts) -> "np.ndarray":
    """:func:`seconds_to_nanoseconds` of every element of ``ts`` (int64), the same integers:
    the whole seconds split off (exact), the rest times 10⁹ in float64 and rounded half to
    even (``round`` and ``np.rint`` alike). A non-finite stamp raises ValueError as
    there; with a stamp beyond ±9·10⁹ s all go through the scalar function (OverflowError
    past int64 nanoseconds, the year 2262)."""
    import numpy as np

    t = np.asarray(ts, dtype=np.float64).reshape(-1)
    finite = np.isfinite(t)
    if not finite.all():
        seconds_to_nanoseconds(float(t[np.flatnonzero(~finite)[0]]))   # raises
    if t.size and float(np.abs(t).max()) >= 9e9:
        return np.array([seconds_to_nanoseconds(x) for x in t.tolist()], dtype=np.int64)
    sec = np.floor(t)
    return sec.astype(np.int64) * NS_PER_S + np.rint((t - sec) * NS_PER_S).astype(np.int64)


def format_nanoseconds(ns: int) -> str:
    """Integer nanoseconds → decimal seconds with all nine digits (``1700000000.000000001``),
    exactly: what the CSV files write, so stamps 1 ns apart stay apart (``%.6f`` of a float
    merged them)."""
    ns = int(ns)
    sign = "-" if ns < 0 else ""
    sec, nsec = divmod(abs(ns), NS_PER_S)
    return f"{sign}{sec}.{nsec:09d}"
