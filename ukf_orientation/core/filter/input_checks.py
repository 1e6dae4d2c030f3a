"""Inputs that cannot be right, noticed once and said in a sentence — the one detector the
ukf node and the offline commands (``estimate``, ``evaluate``, ``stitch``) share.

A driver publishing the accelerometer in g instead of m/s² (REP 145: SI units), or the gyro
in deg/s instead of rad/s, gives a filter that runs and is wrong (98.7° of yaw error on a
bag in deg/s). :class:`UnitsCheck` watches the start of a stream:

* accelerometer: the median |a| over the first ``window`` samples near 1 (0.5–1.5) is g;
  near 1000 (500–1500) is mg. A body at rest or moving as people and vehicles do reads
  ≈ 9.8 m/s² on average.
* gyro, from the data: over windows of :data:`SPAN` seconds in which the accelerometer's
  direction turns by more than :data:`MIN_TURN` (the body tilts; its linear acceleration
  small), the gravity direction is carried from the window's start to its end by the gyro
  read as rad/s and read as deg/s; whichever lands on the accelerometer's direction at the
  end is the gyro's unit. A gyro in deg/s read as rad/s turns 57 times too far; one in
  rad/s read as deg/s hardly turns. :data:`MIN_WINDOWS` windows that agree by a factor
  :data:`DECISIVE` decide (ordinary hand-held motion — 28.6 "rad/s" at most, i.e. deg/s —
  decides in seconds); a body that never tilts leaves it undecided and quiet.
* gyro, any |ω| above 35 rad/s (2000 °/s, beyond the range of nearly every MEMS gyro): deg/s
  at once, even without stamps.

The node feeds it sample by sample (:meth:`UnitsCheck.observe`); the commands feed the same
object the recording's first samples (:func:`check_stream`).

A magnetometer (:class:`MagUnitsCheck`): the median norm of its first samples outside
20–70 µT (the Earth's field is 25–65 µT) is a driver in µT or gauss, or an uncalibrated
sensor (:func:`mag_norm_problem`).
"""
from __future__ import annotations

import math

import numpy as np

__all__ = ["UnitsCheck", "check_stream", "MagUnitsCheck", "mag_norm_problem", "mag_norm_unit", "mag_norm_text",
           "MAG_UNITS", "MAG_NORM_RANGE", "MAX_PLAUSIBLE_RATE", "SPAN", "MIN_TURN",
           "MIN_WINDOWS", "DECISIVE", "MAX_SECONDS"]

#: |ω| (rad/s) above which the gyro is taken to be in deg/s.
MAX_PLAUSIBLE_RATE = 35.0
#: Seconds of one gyro-vs-accelerometer window.
SPAN = 0.5
#: Degrees the accelerometer's direction must turn in a window for it to count.
MIN_TURN = 3.0
#: Windows needed for a decision, and the factor by which one reading must fit better.
MIN_WINDOWS = 5
DECISIVE = 3.0
#: Seconds of stamps after which the check gives up (the stream never tilted enough).
MAX_SECONDS = 120.0
#: A window's |a| may differ from gravity by this fraction (else linear acceleration).
ACCEL_TOLERANCE = 0.25
#: Longest stamp step (s) inside a window; a longer one (a gap) drops the window.
MAX_STEP = 0.1

_DEG = math.pi / 180.0
#: Most integration steps per window (a 1 kHz gyro is summed into 50 pieces).
_STEPS = 50


def _rotate(u: np.ndarray, w: np.ndarray) -> np.ndarray:
    """``u`` rotated by the rotation vector ``w`` (Rodrigues)."""
    a = float(np.linalg.norm(w))
    if a < 1e-15:
        return u
    k = w / a
    return (u * math.cos(a) + np.cross(k, u) * math.sin(a)
            + k * float(k @ u) * (1.0 - math.cos(a)))


def _angle(a: np.ndarray, b: np.ndarray) -> float:
    return math.degrees(math.atan2(float(np.linalg.norm(np.cross(a, b))), float(a @ b)))


def window_errors(ts, accel, gyro) -> tuple[float, float, float] | None:
    """One window (samples in time order, every one valid): ``(turn of the accelerometer's
    direction, error with the gyro read as rad/s, error read as deg/s)`` in degrees, or None
    when the window cannot tell (gaps, too little tilt, strong linear acceleration).

    The gravity direction in the body frame turns opposite to the body:
    ``u ← exp(−ω dt) u``; it starts from the accelerometer's mean direction over the first
    tenth of the window and is compared with the mean over the last tenth."""
    ts, accel, gyro = (np.asarray(x, dtype=np.float64) for x in (ts, accel, gyro))
    n = ts.size
    if n < 4:
        return None
    dt = np.diff(ts)
    if not ((dt > 0).all() and (dt <= MAX_STEP).all()):
        return None
    k = max(1, n // 10)
    a0, a1 = accel[:k].mean(axis=0), accel[-k:].mean(axis=0)
    n0, n1 = float(np.linalg.norm(a0)), float(np.linalg.norm(a1))
    if not (n0 > 0 and n1 > 0):
        return None
    ref = float(np.median(np.linalg.norm(accel, axis=1)))
    if not ref > 0 or max(abs(n0 - ref), abs(n1 - ref)) > ACCEL_TOLERANCE * ref:
        return None                    # accelerating: its direction is not gravity's
    u0, u1 = a0 / n0, a1 / n1
    turn = _angle(u0, u1)
    if turn < MIN_TURN:
        return None
    # From the middle of the first averaging span to the middle of the last one, in at most
    # _STEPS rotation vectors (the gyro's ω dt summed within each).
    i0, i1 = k // 2, n - 1 - k // 2
    steps = gyro[i0:i1] * dt[i0:i1, None]
    if len(steps) > _STEPS:
        edges = np.linspace(0, len(steps), _STEPS + 1).astype(int)
        steps = np.add.reduceat(steps, edges[:-1], axis=0)
    errors = []
    for scale in (1.0, _DEG):
        u = u0.copy()
        for w in steps:
            u = _rotate(u, -w * scale)
        errors.append(_angle(u, u1))
    return turn, errors[0], errors[1]


class UnitsCheck:
    """Feed samples with :meth:`observe`; it returns each problem once (a list of
    sentences, usually empty). ``done`` once there is nothing left to learn: the
    accelerometer after ``window`` samples; the gyro when decided, after
    :data:`MAX_SECONDS` of stamps, or at once when no stamps are given."""

    def __init__(self, window: int = 100, gravity: float = 9.80665,
                 expect: str = "the filter"):
        self.window = int(window)
        self.gravity = float(gravity)
        self.expect = expect
        self._norms: list[float] = []
        self._said: set[str] = set()
        self._accel_done = False
        self._gyro_done = False
        self._buf: list[tuple[float, tuple, tuple]] = []
        self._t0: float | None = None
        #: (turn, error rad/s, error deg/s) of each window that could tell
        self.windows: list[tuple[float, float, float]] = []
        #: "rad/s", "deg/s" or None (undecided)
        self.gyro_unit: str | None = None

    @property
    def done(self) -> bool:
        return self._accel_done and self._gyro_done

    def observe(self, accel, gyro, gyro_valid: bool = True, accel_valid: bool = True,
                t: float | None = None) -> list[str]:
        """One sample (``t``: its stamp in seconds; without stamps only the accelerometer
        and the 35 rad/s bound are checked)."""
        if self.done:
            return []
        out = []
        if gyro_valid and "gyro" not in self._said:
            w = math.sqrt(sum(float(v) * float(v) for v in gyro))
            if w > MAX_PLAUSIBLE_RATE:
                out.append(self._say_gyro(f"the gyro reads {w:.0f} rad/s "
                                          f"({math.degrees(w):.0f} °/s): beyond any MEMS "
                                          f"gyro"))
        if not self._accel_done:
            if accel_valid:
                self._norms.append(math.sqrt(sum(float(v) * float(v) for v in accel)))
            if len(self._norms) >= self.window:
                out += self._accel_verdict()
        if not self._gyro_done:
            if t is None or not math.isfinite(t):
                if t is None:
                    self._gyro_done = True         # no stamps: nothing more to learn
            else:
                out += self._gyro_sample(float(t), accel, gyro, gyro_valid and accel_valid)
        return out

    # ---- accelerometer -----------------------------------------------------------------
    def _accel_verdict(self) -> list[str]:
        self._accel_done = True
        m = float(np.median(self._norms))
        self._norms = []
        if 0.5 <= m <= 1.5:
            return [f"the accelerometer reads |a| ≈ {m:.2f} on average where gravity alone "
                    f"is {self.gravity:.2f} m/s²: is it in g? REP 145 and {self.expect} "
                    f"expect m/s²"]
        if 500.0 <= m <= 1500.0:
            return [f"the accelerometer reads |a| ≈ {m:.0f} on average: is it in mg? REP 145 "
                    f"and {self.expect} expect m/s²"]
        return []

    # ---- gyro --------------------------------------------------------------------------
    def _say_gyro(self, why: str) -> str:
        self._said.add("gyro")
        self._gyro_done = True
        self.gyro_unit = "deg/s"
        return f"{why} — is it in deg/s? REP 145 and {self.expect} expect rad/s"

    def _gyro_sample(self, t: float, accel, gyro, valid: bool) -> list[str]:
        if self._t0 is None:
            self._t0 = t
        if t - self._t0 > MAX_SECONDS:
            self._gyro_done = True
            self._buf = []
            return []
        if not valid:
            self._buf = []                     # a window holds valid samples only
            return []
        self._buf.append((t, tuple(float(v) for v in accel), tuple(float(v) for v in gyro)))
        if t - self._buf[0][0] < SPAN:
            return []
        buf, self._buf = self._buf, [self._buf[-1]]
        r = window_errors([b[0] for b in buf], [b[1] for b in buf], [b[2] for b in buf])
        if r is None:
            return []
        self.windows.append(r)
        if len(self.windows) < MIN_WINDOWS:
            return []
        e_rad = float(np.median([w[1] for w in self.windows]))
        e_deg = float(np.median([w[2] for w in self.windows]))
        if e_deg * DECISIVE < e_rad:
            turn = float(np.median([w[0] for w in self.windows]))
            return [self._say_gyro(
                f"the gyro, integrated as rad/s, turns the gravity direction {e_rad:.0f}° "
                f"away from where the accelerometer sees it (median of {len(self.windows)} "
                f"windows of {SPAN:g} s in which it turned {turn:.0f}°), and {e_deg:.1f}° "
                f"away read as deg/s")]
        if e_rad * DECISIVE < e_deg:
            self.gyro_unit = "rad/s"
            self._gyro_done = True
            self._buf = []
        return []


def check_stream(ts, accel, gyro, gyro_valid=None, accel_valid=None, *,
                 gravity: float = 9.80665, expect: str = "the filter") -> list[str]:
    """:class:`UnitsCheck` over a recorded stream (the commands), fed sample by sample as
    the node is, until it is done: the same sentences the node logs."""
    check = UnitsCheck(gravity=gravity, expect=expect)
    ts = np.asarray(ts, dtype=np.float64)
    n = ts.size
    gv = np.ones(n, bool) if gyro_valid is None else np.asarray(gyro_valid, bool)
    av = np.ones(n, bool) if accel_valid is None else np.asarray(accel_valid, bool)
    a = np.asarray(accel, dtype=np.float64).reshape(n, 3)
    g = np.asarray(gyro, dtype=np.float64).reshape(n, 3)
    out: list[str] = []
    # In blocks: the check is done after seconds of samples, so an hour's recording is not
    # turned into Python floats whole (0.5 s for 360,000 samples) to look at its start.
    for s in range(0, n, _BLOCK):
        e = min(n, s + _BLOCK)
        ab, gb, tb = a[s:e].tolist(), g[s:e].tolist(), ts[s:e].tolist()
        gvb, avb = gv[s:e].tolist(), av[s:e].tolist()
        for i, t in enumerate(tb):
            if check.done:
                return out
            out += check.observe(ab[i], gb[i], gvb[i], avb[i], t)
    return out


#: Samples :func:`check_stream` converts at a time.
_BLOCK = 4096


#: The Earth's field is 25–65 µT at the surface; a calibrated magnetometer in tesla reads
#: a norm in this range (T) wherever people are, away from steel.
MAG_NORM_RANGE = (20e-6, 70e-6)


#: Units a driver may write the field in instead of tesla: (readings per tesla, name).
MAG_UNITS = ((1e6, "µT"), (1e4, "gauss"), (1e7, "mG"))


def mag_norm_unit(norm: float) -> str | None:
    """The unit (:data:`MAG_UNITS`) in which a field of (median) norm ``norm`` (in what
    its driver calls tesla) would be the Earth's, when it is not in tesla; else None."""
    lo, hi = MAG_NORM_RANGE
    if not math.isfinite(norm) or lo <= norm <= hi:
        return None
    for scale, unit in MAG_UNITS:
        if lo * scale <= norm <= hi * scale:
            return unit
    return None


def mag_norm_text(norm: float) -> str:
    """``the magnetic field's norm is … T, outside the Earth's 20–70 µT``."""
    lo, hi = MAG_NORM_RANGE
    return (f"the magnetic field's norm is {norm:.3g} T, outside the Earth's {lo * 1e6:.0f}–"
            f"{hi * 1e6:.0f} µT")


def mag_norm_problem(norm: float) -> str | None:
    """Why a magnetometer whose field has the (median) norm ``norm`` (in what its driver
    calls tesla) looks uncalibrated or not in tesla (REP 145); None when it looks right."""
    lo, hi = MAG_NORM_RANGE
    if not math.isfinite(norm) or lo <= norm <= hi:
        return None
    what = mag_norm_text(norm)
    unit = mag_norm_unit(norm)
    if unit is not None:
        return (f"{what}: is it in {unit}? sensor_msgs/MagneticField is in tesla "
                f"(REP 145); the heading still works, the field's norm does not matter "
                f"to it, but the hard-iron limits are in T")
    return (f"{what}: an uncalibrated magnetometer (hard/soft iron: `ukf-orientation "
            f"calibrate-mag`), a field disturbed near steel or magnets, or not in tesla")


class MagUnitsCheck:
    """The magnetometer's norm over the first ``window`` finite samples, said once
    (:func:`mag_norm_problem`): :meth:`observe` returns the sentences to log."""

    def __init__(self, window: int = 10) -> None:
        self._window = int(window)
        self._norms: list[float] = []
        self.done = False

    def observe(self, field) -> list[str]:
        if self.done:
            return []
        n = math.sqrt(float(field[0]) ** 2 + float(field[1]) ** 2 + float(field[2]) ** 2)
        if math.isfinite(n):
            self._norms.append(n)
        if len(self._norms) < self._window:
            return []
        self.done = True
        problem = mag_norm_problem(float(np.median(self._norms)))
        return [problem] if problem else []
