"""Float seconds → integer nanoseconds, exactly (no ROS types: the core's side of
:mod:`ukf_orientation.conversions.stamp`, which re-exports these)."""
from __future__ import annotations

import math

__all__ = ["NS_PER_S", "seconds_to_nanoseconds", "format_nanoseconds"]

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


def format_nanoseconds(ns: int) -> str:
    """Integer nanoseconds → decimal seconds with all nine digits (``1700000000.000000001``),
    exactly: what the CSV files write, so stamps 1 ns apart stay apart (``%.6f`` of a float
    merged them)."""
    ns = int(ns)
    sign = "-" if ns < 0 else ""
    sec, nsec = divmod(abs(ns), NS_PER_S)
    return f"{sign}{sec}.{nsec:09d}"
