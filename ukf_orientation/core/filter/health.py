"""How the ukf node is doing, as a ``/diagnostics`` level and a sentence (pure: the node
turns it into a ``diagnostic_msgs/DiagnosticStatus``).

:func:`filter_health` compares the counters now with those of the previous report:
* ERROR — nothing arrived since the last report although samples came before (the
  driver stopped), or the health guard reset the filter since the last report;
* WARN — samples were rejected or gaps integrated since the last report, or the tilt
  uncertainty is above ``max_tilt_std_deg`` (the filter has not settled);
* OK — otherwise ("running"), or "waiting for imu/data_raw" before the first sample.
"""
from __future__ import annotations

from typing import Mapping

__all__ = ["OK", "WARN", "ERROR", "filter_health", "stitcher_health"]

OK, WARN, ERROR = 0, 1, 2


def filter_health(now: Mapping[str, int], before: Mapping[str, int], *, tilt_std_deg: float,
                  max_tilt_std_deg: float = 5.0) -> tuple[int, str]:
    """``(level, message)`` from two snapshots of the node's counters."""
    def d(key: str) -> int:
        return int(now.get(key, 0)) - int(before.get(key, 0))

    if now.get("received", 0) == 0:
        return OK, "waiting for imu/data_raw"
    if d("received") == 0:
        return ERROR, "no imu/data_raw since the last report (the driver stopped?)"
    if d("resets") > 0:
        return ERROR, f"{d('resets')} health reset(s) of the filter since the last report"
    problems = []
    rejected = d("rejected_nonfinite") + d("rejected_dt") + d("rejected_stamp")
    if rejected:
        problems.append(f"{rejected} sample(s) rejected")
    if d("gaps"):
        problems.append(f"{d('gaps')} gap(s) longer than max_dt")
    if tilt_std_deg > max_tilt_std_deg:
        problems.append(f"tilt uncertain ({tilt_std_deg:.1f}° 1σ)")
    if problems:
        return WARN, ", ".join(problems) + " since the last report"
    return OK, "running"


#: Stitcher counters that mean a frame was not stitched.
DROPPED = ("frames_lost", "frames_too_old", "frames_overflow",
           "frames_bad_size", "frames_bad_message")


def stitcher_health(now: Mapping[str, int], before: Mapping[str, int]) -> tuple[int, str]:
    """``(level, message)`` for the stitcher: WARN when frames were dropped since the last
    report (which kinds, how many), else OK (stitching, or waiting for frames)."""
    dropped = {k: int(now.get(k, 0)) - int(before.get(k, 0)) for k in DROPPED}
    dropped = {k: v for k, v in dropped.items() if v}
    if dropped:
        return WARN, "frames not stitched since the last report: " + ", ".join(
            f"{k[len('frames_'):]} {v}" for k, v in dropped.items())
    if now.get("frames_received", 0) == 0:
        return OK, "waiting for camera/image_raw"
    return OK, "stitching"
