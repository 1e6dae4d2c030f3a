"""Inputs that cannot be right, noticed once and said in a sentence.

A driver publishing the accelerometer in g instead of m/s² (REP 145: SI units), or the gyro
in deg/s instead of rad/s, gives a filter that runs and is wrong. :class:`UnitsCheck`
watches the first samples of a stream:

* accelerometer: the median |a| over the first ``window`` samples near 1 (0.5–1.5) is g;
  near 1000 (500–1500) is mg. A body at rest or moving as people and vehicles do reads
  ≈ 9.8 m/s² on average.
* gyro: any |ω| above 35 rad/s (2000 °/s, beyond the range of nearly every MEMS gyro) is
  almost certainly deg/s.
"""
from __future__ import annotations

import math

import numpy as np

__all__ = ["UnitsCheck"]

#: |ω| (rad/s) above which the gyro is taken to be in deg/s.
MAX_PLAUSIBLE_RATE = 35.0


class UnitsCheck:
    """Feed samples with :meth:`observe`; it returns each problem once (a list of
    sentences, usually empty). After ``window`` samples it stops looking."""

    def __init__(self, window: int = 100, gravity: float = 9.80665):
        self.window = int(window)
        self.gravity = float(gravity)
        self._norms: list[float] = []
        self._said: set[str] = set()
        self.done = False

    def observe(self, accel, gyro, gyro_valid: bool = True,
                accel_valid: bool = True) -> list[str]:
        if self.done:
            return []
        out = []
        if gyro_valid:
            w = math.sqrt(sum(float(v) * float(v) for v in gyro))
            if w > MAX_PLAUSIBLE_RATE and "gyro" not in self._said:
                self._said.add("gyro")
                out.append(f"the gyro reads {w:.0f} rad/s ({math.degrees(w):.0f} °/s): "
                           f"beyond any MEMS gyro — is it in deg/s? REP 145 and this node "
                           f"expect rad/s")
        if accel_valid:
            self._norms.append(math.sqrt(sum(float(v) * float(v) for v in accel)))
        if len(self._norms) >= self.window:
            m = float(np.median(self._norms))
            if 0.5 <= m <= 1.5:
                out.append(f"the accelerometer reads |a| ≈ {m:.2f} on average where "
                           f"gravity alone is {self.gravity:.2f} m/s²: is it in g? REP 145 "
                           f"and this node expect m/s²")
            elif 500.0 <= m <= 1500.0:
                out.append(f"the accelerometer reads |a| ≈ {m:.0f} on average: is it in mg? "
                           f"REP 145 and this node expect m/s²")
            self.done = True
        return out
