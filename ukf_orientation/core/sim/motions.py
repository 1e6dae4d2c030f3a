"""Motion classes for judging an orientation filter: smooth body→world orientations and
rig positions as functions of time (:class:`~.simulate.Trajectory`).

Pure core (numpy only). Every motion starts with ``rest`` seconds of stillness at a random
attitude (roll and pitch within ±``tilt_deg``, any heading), then fades in its own
movement over 1.5 s. The classes (:data:`MOTIONS`):

==================  ===================================================================
``slow``            hand-held smooth rotation about all axes, 0.03–0.5 Hz (~100–115 °/s
                    RMS, up to ~250 °/s), the hand drifting (~0.11 m/s RMS) and its
                    tremor (2–10 Hz)
``fast``            fast shaking rotation, 1–4.5 Hz (~430–510 °/s RMS, up to ~1100 °/s)
``translation``     gentle rotation (~35–50 °/s RMS) while the rig moves ±0.2 m (up to
                    ~4 m/s²)
``tapping``         hand-held rotation (~130–200 °/s RMS) with tremor; every 1–7 s a tap:
                    a 6–20 ms jolt of 10–160 m/s² with an angular kick of ~1°
``vibration``       slow rotation with a 12–35 Hz vibration of 2–8 m/s² and ~0.3°
``rests``           moderate motion interrupted by rests of 2–6 s at new attitudes
``drive``           a ground vehicle: speeds up at 0.5–2 m/s² to 1–5 m/s, cruises, turns,
                    brakes, stops; slopes of a few degrees and a little ride vibration
==================  ===================================================================

``slow``, ``fast``, ``translation`` and ``tapping`` follow BROAD's trials of the same kind
(``benchmarks/real_vs_sim.py``: rate, velocity and acceleration RMS within the real
trials' spread).

Everything is deterministic for a given ``seed``. Angles in radians inside, degrees in
the arguments named ``*_deg``; positions in metres in the world frame (z up).
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Callable

import numpy as np
from numpy.typing import NDArray

from .. import quaternion as quat
from ..errors import UkfOrientationError
from .simulate import Trajectory

__all__ = ["MotionError", "MOTIONS", "motion", "min_jerk"]


class MotionError(UkfOrientationError):
    """An unknown motion class or a bad duration."""


def min_jerk(x: NDArray) -> NDArray:
    """0 → 1 over ``x`` in [0, 1] with zero velocity and acceleration at both ends."""
    x = np.clip(x, 0.0, 1.0)
    return x * x * x * (10.0 + x * (-15.0 + 6.0 * x))


class _Sines:
    """``Σ a sin(2π f t + φ)`` over ``n`` random components, total amplitude ``amp``."""

    def __init__(self, rng: np.random.Generator, amp: float, freq: tuple[float, float],
                 n: int = 3) -> None:
        self.f = rng.uniform(*freq, size=n)
        self.a = amp * rng.uniform(0.5, 1.0, size=n) / math.sqrt(n)
        self.ph = rng.uniform(0.0, 2.0 * np.pi, size=n)

    def __call__(self, t: NDArray) -> NDArray:
        arg = 2.0 * np.pi * self.f * t[..., None] + self.ph
        return np.sum(self.a * np.sin(arg), axis=-1)


class _Bumps:
    """A sum of raised-cosine bumps ``d·(1 − cos(2π (t − t0)/T))/2`` on ``[t0, t0 + T]``
    (``d`` a vector): a displacement that returns to zero, for taps."""

    def __init__(self, starts: NDArray, widths: NDArray, vectors: NDArray) -> None:
        self.t0 = np.asarray(starts, dtype=np.float64)
        self.w = np.asarray(widths, dtype=np.float64)
        self.d = np.asarray(vectors, dtype=np.float64)

    def __call__(self, t: NDArray) -> NDArray:
        out = np.zeros(t.shape + (self.d.shape[-1],))
        if self.t0.size == 0:
            return out
        idx = np.searchsorted(self.t0, t, side="right") - 1
        ok = idx >= 0
        i = np.where(ok, idx, 0)
        u = (t - self.t0[i]) / self.w[i]
        inside = ok & (u >= 0.0) & (u <= 1.0)
        shape = np.where(inside, 0.5 * (1.0 - np.cos(2.0 * np.pi * np.clip(u, 0, 1))), 0.0)
        return shape[..., None] * self.d[i]


def _taps(rng: np.random.Generator, t_start: float, duration: float, *, period=(0.4, 1.5),
          width=(0.010, 0.025), accel=(10.0, 40.0),
          kick_deg: float = 0.5) -> tuple[_Bumps, _Bumps]:
    """Tap displacements (m) and the small angular kicks (rad, roll/pitch/yaw) with them:
    every ``period`` s (uniform) a raised-cosine jolt ``width`` s long peaking at ``accel``
    m/s², turning the body by N(0, ``kick_deg``²) degrees per axis and back."""
    starts, widths, disp, kick = [], [], [], []
    t = t_start + rng.uniform(*period)
    while t < duration - 0.1:
        w = rng.uniform(*width)
        a = rng.uniform(*accel)
        d = rng.normal(size=3)
        d /= np.linalg.norm(d)
        # peak acceleration of the raised cosine: d (2π/w)² / 2
        disp.append(d * a / (0.5 * (2.0 * np.pi / w) ** 2))
        kick.append(rng.normal(0.0, math.radians(kick_deg), 3))
        starts.append(t)
        widths.append(w * 1.5)
        t += w * 1.5 + rng.uniform(*period)
    starts = np.asarray(starts)
    widths_a = np.asarray(widths)
    return (_Bumps(starts, widths_a / 1.5, np.asarray(disp).reshape(-1, 3)),
            _Bumps(starts, widths_a, np.asarray(kick).reshape(-1, 3)))


def _rest_schedule(rng: np.random.Generator, t_start: float, duration: float):
    """Envelope that is 0 during rests of 2–6 s and 1 while moving (min-jerk edges), and
    the attitude offsets (roll, pitch, yaw) the rig is left at after each move."""
    edges = []       # (t, value): value = 1 moving, 0 resting
    t = t_start
    while t < duration:
        move = rng.uniform(3.0, 8.0)
        rest = rng.uniform(2.0, 6.0)
        edges.append((t, t + move))
        t += move + rest
    starts = np.array([e[0] for e in edges])
    ends = np.array([e[1] for e in edges])

    def envelope(tt: NDArray) -> NDArray:
        env = np.zeros_like(tt)
        for s, e in zip(starts, ends):
            rise = min_jerk((tt - s) / 0.8)
            fall = 1.0 - min_jerk((tt - (e - 0.8)) / 0.8)
            env = np.maximum(env, np.where((tt >= s) & (tt <= e), rise * fall, 0.0))
        return env

    # new attitude after each move: a min-jerk step in roll/pitch/yaw during the move
    steps = rng.uniform(-1.0, 1.0, (len(edges), 3)) * np.radians([35.0, 35.0, 120.0])

    def offsets(tt: NDArray) -> NDArray:
        out = np.zeros(tt.shape + (3,))
        for (s, e), d in zip(edges, steps):
            out += min_jerk((tt - s) / (e - s))[..., None] * d
        return out
    return envelope, offsets


def _rpy_trajectory(rpy: Callable[[NDArray], NDArray], duration: float, rest: float,
                    position: Callable[[NDArray], NDArray] | None, description: str) -> Trajectory:
    def orientation(t: NDArray) -> NDArray:
        return quat.from_euler(rpy(np.asarray(t, dtype=np.float64)))
    return Trajectory(orientation, duration, position=position, rest=rest,
                      description=description)


#: Motion class name → one-line description.
MOTIONS: dict[str, str] = {
    "slow": "hand-held smooth rotation about all axes, up to ~250 °/s",
    "fast": "fast shaking rotation, up to ~1100 °/s",
    "translation": "gentle rotation while the rig moves ±0.2 m",
    "tapping": "hand-held rotation with taps of 10–160 m/s² every 1–7 s",
    "vibration": "slow rotation with a 12–35 Hz vibration of 2–8 m/s²",
    "rests": "moderate motion interrupted by rests of 2–6 s",
    "drive": "a ground vehicle: accelerates to 1–5 m/s, cruises, turns, brakes, stops",
}


def _drive_path(rng: np.random.Generator, t_start: float, duration: float):
    """Speed and yaw-rate profiles of a ground vehicle: legs of speed-up, cruise, turn,
    brake and stop; returns (heading(t), position(t)) with position in metres."""
    dt = 0.01
    t = np.arange(0.0, duration + 1.0, dt)
    speed = np.zeros_like(t)
    yaw_rate = np.zeros_like(t)
    k = int(t_start / dt)
    v = 0.0
    while k < t.size:
        target = rng.uniform(1.0, 5.0)
        acc = rng.uniform(0.5, 2.0)
        legs = [("to", target, acc), ("cruise", rng.uniform(3.0, 8.0)),
                ("turn", rng.uniform(2.0, 4.0), rng.uniform(-0.5, 0.5)),
                ("cruise", rng.uniform(2.0, 5.0)), ("to", 0.0, rng.uniform(0.8, 2.5)),
                ("stop", rng.uniform(1.0, 3.0))]
        for leg in legs:
            if leg[0] == "to":
                n = int(abs(leg[1] - v) / leg[2] / dt) + 1
                seg = np.linspace(v, leg[1], n)
                v = leg[1]
                r = np.zeros(n)
            elif leg[0] == "turn":
                n = int(leg[1] / dt)
                seg, r = np.full(n, v), np.full(n, leg[2]) * min_jerk(np.linspace(0, 2, n)) \
                    * (1 - min_jerk(np.linspace(-1, 1, n)))
            else:
                n = int(leg[1] / dt)
                seg, r = np.full(n, v), np.zeros(n)
            m = min(n, t.size - k)
            speed[k:k + m] = seg[:m]
            yaw_rate[k:k + m] = r[:m]
            k += m
            if k >= t.size:
                break
    # smooth the profiles a little (a real vehicle has no jerk steps)
    ker = np.ones(31) / 31
    speed = np.convolve(speed, ker, mode="same")
    yaw_rate = np.convolve(yaw_rate, ker, mode="same")
    heading = np.cumsum(yaw_rate) * dt
    x = np.cumsum(speed * np.cos(heading)) * dt
    y = np.cumsum(speed * np.sin(heading)) * dt

    def interp(tt, arr):
        return np.interp(tt, t, arr)
    return (lambda tt: interp(tt, heading)), (lambda tt: np.stack(
        [interp(tt, x), interp(tt, y), np.zeros_like(tt)], -1))


@dataclass
class _Setting:
    """What every motion class is built from: its random stream, the base attitude
    (roll, pitch, yaw in rad), the initial rest and the duration (s)."""

    rng: np.random.Generator
    base: NDArray
    rest: float
    duration: float

    def fade(self, t: NDArray) -> NDArray:
        """0 during the initial rest, rising smoothly to 1 over 1.5 s."""
        return min_jerk((t - self.rest) / 1.5)

    def rotation(self, amp_deg, freq, n=3) -> list:
        """One sum of ``n`` random sines per amplitude (degrees), in the band ``freq``."""
        return [_Sines(self.rng, math.radians(a), freq, n) for a in amp_deg]

    def moving(self, r, t: NDArray) -> NDArray:
        """The base attitude plus the faded sines ``r`` (roll, pitch, yaw)."""
        return self.base + self.fade(t)[..., None] * np.stack([f(t) for f in r], -1)

    def hand(self, rate_dps: float = 15.0, accel: float = 0.3, band=(2.0, 10.0)):
        """A hand's tremor: ``(rpy(t) rad, position(t) m)``, sums of sines in ``band`` Hz
        of about ``rate_dps`` °/s RMS per axis and ``accel`` m/s² RMS in all. BROAD's slow
        hand-held trials show 20–35 °/s (all axes) and 0.7–1.1 m/s² between 2 and 20 Hz;
        with what the lever arm makes of the tremor's rotation, the defaults put the
        classes' totals within the trials' spread."""
        f_mid = math.sqrt(band[0] * band[1])
        # a sum of n sines of total amplitude A has an RMS of ~0.54 A
        ang = math.radians(rate_dps) / (2.0 * np.pi * f_mid) / 0.54
        disp = accel / math.sqrt(3.0) / (2.0 * np.pi * f_mid) ** 2 / 0.54
        r = [_Sines(self.rng, ang, band, n=4) for _ in range(3)]
        p = [_Sines(self.rng, disp, band, n=4) for _ in range(3)]
        return (lambda t: np.stack([f(t) for f in r], -1)), \
            (lambda t: np.stack([f(t) for f in p], -1))


def _slow(m: _Setting):
    r = m.rotation((60.0, 50.0), (0.05, 0.5)) + m.rotation((150.0,), (0.03, 0.15))
    rh, ph = m.hand()
    p = [_Sines(m.rng, 0.025, (0.2, 1.0)) for _ in range(3)]

    def position(t):
        return m.fade(t)[..., None] * (np.stack([f(t) for f in p], -1) + ph(t))
    return (lambda t: m.moving(r, t) + m.fade(t)[..., None] * rh(t)), position


def _fast(m: _Setting):
    r = m.rotation((25.0, 23.0, 35.0), (1.0, 4.5), n=4)
    slow = m.rotation((20.0, 20.0, 90.0), (0.05, 0.2))

    def rpy(t):
        e = m.fade(t)[..., None]
        return m.base + e * np.stack([f(t) + g(t) for f, g in zip(r, slow)], -1)
    return rpy, None


def _translation(m: _Setting):
    r = m.rotation((15.0, 12.0, 45.0), (0.05, 0.4))
    p = [_Sines(m.rng, 0.2, (0.2, 0.8)) for _ in range(3)]

    def position(t):
        return m.fade(t)[..., None] * np.stack([f(t) for f in p], -1)
    return (lambda t: m.moving(r, t)), position


def _tapping(m: _Setting):
    r = m.rotation((110.0, 100.0), (0.05, 0.5)) + m.rotation((270.0,), (0.03, 0.15))
    rh, ph = m.hand()
    p = [_Sines(m.rng, 0.035, (0.2, 1.0)) for _ in range(3)]
    disp, kick = _taps(m.rng, m.rest + 1.5, m.duration, period=(1.0, 7.0),
                       width=(0.006, 0.02), accel=(10.0, 160.0), kick_deg=1.0)

    def position(t):
        e = m.fade(t)[..., None]
        return e * (np.stack([f(t) for f in p], -1) + ph(t)) + disp(t)
    return (lambda t: m.moving(r, t) + m.fade(t)[..., None] * rh(t) + kick(t)), position


def _vibration(m: _Setting):
    rng = m.rng
    r = m.rotation((25.0, 25.0, 80.0), (0.03, 0.3))
    fv = rng.uniform(12.0, 35.0)
    av = rng.uniform(2.0, 8.0)
    dv = rng.normal(size=3)
    dv *= av / np.linalg.norm(dv) / (2.0 * np.pi * fv) ** 2
    kv = rng.normal(0.0, math.radians(0.3), 3)
    ph = rng.uniform(0.0, 2.0 * np.pi)

    def rpy(t):
        e = m.fade(t)[..., None]
        s = np.sin(2.0 * np.pi * fv * t + ph)[..., None]
        return m.base + e * (np.stack([f(t) for f in r], -1) + s * kv)

    def position(t):
        s = np.sin(2.0 * np.pi * fv * t + ph)[..., None]
        return m.fade(t)[..., None] * s * dv
    return rpy, position


def _drive(m: _Setting):
    heading, pos = _drive_path(m.rng, m.rest, m.duration)
    slope = m.rotation((4.0, 4.0), (0.02, 0.1))
    vib = [_Sines(m.rng, math.radians(0.2), (4.0, 12.0)) for _ in range(2)]
    base = np.array([0.0, 0.0, m.base[2]])          # a vehicle starts level

    def rpy(t):
        e = m.fade(t)
        roll = e * (slope[0](t) + vib[0](t))
        pitch = e * (slope[1](t) + vib[1](t))
        return base + np.stack([roll, pitch, heading(t)], -1)
    return rpy, pos


def _rests(m: _Setting):
    r = m.rotation((25.0, 25.0, 60.0), (0.1, 0.6))
    p = [_Sines(m.rng, 0.1, (0.3, 1.0)) for _ in range(3)]
    envelope, offsets = _rest_schedule(m.rng, m.rest, m.duration)

    def rpy(t):
        e = envelope(t)[..., None]
        return m.base + offsets(t) + e * np.stack([f(t) for f in r], -1)

    def position(t):
        return envelope(t)[..., None] * np.stack([f(t) for f in p], -1)
    return rpy, position


_BUILDERS = {"slow": _slow, "fast": _fast, "translation": _translation, "tapping": _tapping,
             "vibration": _vibration, "drive": _drive, "rests": _rests}


def motion(name: str, duration: float = 60.0, seed: int = 0, *, rest: float = 3.0,
           tilt_deg: float = 25.0) -> Trajectory:
    """The motion class ``name`` (see :data:`MOTIONS`) for ``duration`` seconds."""
    if name not in MOTIONS:
        raise MotionError(f"unknown motion {name!r}; choose from {', '.join(MOTIONS)}")
    if not (isinstance(duration, (int, float)) and math.isfinite(duration)
            and rest + 2.0 <= duration <= 3600.0):
        raise MotionError(f"duration must be in [rest + 2, 3600] s, got {duration!r}")
    rng = np.random.default_rng(np.random.SeedSequence([int(seed), list(MOTIONS).index(name)]))
    tilt = math.radians(tilt_deg)
    base = np.array([rng.uniform(-tilt, tilt), rng.uniform(-tilt, tilt),
                     rng.uniform(-np.pi, np.pi)])
    rpy, position = _BUILDERS[name](_Setting(rng, base, rest, float(duration)))
    return _rpy_trajectory(rpy, float(duration), rest, position,
                           f"{name}: {MOTIONS[name]}, {duration:g} s (rest {rest:g} s)")
