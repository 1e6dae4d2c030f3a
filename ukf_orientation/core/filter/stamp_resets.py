"""When a stream's stamps alone say the filter must start over (the ``ukf`` node's
``reset_on_time_jump`` and ``reset_after_rejected``), decided once, here, without ROS.

* A stamp more than ``time_jump`` seconds older than the filter's last one is a source that
  restarted (a bag that loops, a replay started again): reset, then take the sample. Smaller
  steps back are rejected by the filter (``StepResult.REJECTED_DT``).
* ``after_rejected`` samples in a row whose stamps did not advance (``REJECTED_DT``; a bag
  shorter than ``time_jump`` that loops never jumps by more than it), and the next one does
  not advance either: reset (0: never).

:meth:`StampResetPolicy.check` before each update, :meth:`StampResetPolicy.record` with
what the update did; :meth:`StampResetPolicy.reset` when the filter is reset for another
reason (the node's ``~/reset`` service).

Offline (``estimate``, ``evaluate`` on a bag) the same policy runs over the whole stream
first: :func:`reset_points` says where the node, fed this stream, would reset, and the
commands start a fresh filter there (a backward jump used to make the offline filter
reject every sample until the stamps passed the old ones again — 5 s dropped without a
word where the node would reset and go on).
"""
from __future__ import annotations

import math

import numpy as np

from .ukf import StepResult

__all__ = ["StampResetPolicy", "reset_points", "TIME_JUMP", "AFTER_REJECTED"]

#: Defaults of ``reset_on_time_jump`` (s) and ``reset_after_rejected`` (node and commands).
TIME_JUMP = 1.0
AFTER_REJECTED = 100

_REJECTED_DT = StepResult.REJECTED_DT
_REJECTED_NONFINITE = StepResult.REJECTED_NONFINITE


class StampResetPolicy:
    """See the module docstring. ``time_jump`` (s, >= 0) and ``after_rejected`` (>= 0) may
    be changed at any time; ``rejected_in_a_row``: the current run of non-advancing
    stamps."""

    __slots__ = ("time_jump", "after_rejected", "rejected_in_a_row")

    def __init__(self, time_jump: float = TIME_JUMP, after_rejected: int = AFTER_REJECTED):
        self.time_jump = float(time_jump)
        self.after_rejected = int(after_rejected)
        self.rejected_in_a_row = 0

    def check(self, t: float, last: float | None) -> str | None:
        """Before updating with a sample stamped ``t`` (s) a filter whose last stamp is
        ``last`` (None: not initialised): why to reset it first (one phrase), or None. A
        reset decided here restarts the count of rejected stamps."""
        if last is None or (t >= last - self.time_jump and not self.rejected_in_a_row):
            return None             # the common case, first (this runs for every sample)
        if t < last - self.time_jump:
            self.rejected_in_a_row = 0
            return (f"time jumped back by {last - t:.3f} s (> reset_on_time_jump "
                    f"{self.time_jump:g} s)")
        n = self.rejected_in_a_row
        if self.after_rejected and n >= self.after_rejected and t <= last:
            self.rejected_in_a_row = 0
            return (f"{n} samples in a row did not advance past {last:.6f} "
                    f"(reset_after_rejected)")
        return None

    def record(self, result: StepResult) -> None:
        """What the update did: a stamp that did not advance lengthens the run, a sample
        taken ends it (a non-finite sample changes nothing)."""
        if result is _REJECTED_DT:
            self.rejected_in_a_row += 1
        elif result is not _REJECTED_NONFINITE:
            self.rejected_in_a_row = 0

    def reset(self) -> None:
        """The filter was reset for another reason: the run starts over."""
        self.rejected_in_a_row = 0


def reset_points(ts, usable=None, policy: StampResetPolicy | None = None
                 ) -> list[tuple[int, str]]:
    """``(index, why)`` of every sample before which the ``ukf`` node, fed the stream with
    stamps ``ts`` (s, in stream order), resets the filter under ``policy`` (default: the
    node's defaults); ``usable[i]`` False for a sample the filter rejects as non-finite.

    The filter's own stamp rule is mirrored exactly: a usable sample initialises the filter
    when it has no stamp yet, is taken when its stamp is later than the last one taken, and
    is rejected (``REJECTED_DT``) otherwise; the policy decides before each sample, as the
    node does. Strictly increasing stamps never reset (checked at once)."""
    ts = np.asarray(ts, dtype=np.float64)
    if ts.size < 2 or (np.diff(ts) > 0).all():
        return []
    policy = policy if policy is not None else StampResetPolicy()
    policy.reset()
    ok = np.ones(ts.size, bool) if usable is None else np.asarray(usable, bool)
    out: list[tuple[int, str]] = []
    last = None
    for i, t in enumerate(ts.tolist()):
        why = policy.check(t, last)
        if why is not None:
            out.append((i, why))
            last = None
        if not ok[i] or not math.isfinite(t):   # rejected as non-finite: nothing changes
            policy.record(_REJECTED_NONFINITE)
        elif last is None or t > last:
            last = t
            policy.record(StepResult.UPDATED)
        else:
            policy.record(_REJECTED_DT)
    return out
