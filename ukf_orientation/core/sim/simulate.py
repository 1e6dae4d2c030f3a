"""A simulated hand-held rig: ESE650-style IMU, Vicon and camera recordings.

Pure core (numpy, scipy, OpenCV; no rclpy). What is modelled:

**Motion** (:class:`Trajectory`): the body→world orientation (and the rig's position) as
smooth functions of time. :func:`builtin_trajectory` rests for ``rest`` seconds (slightly
tilted, as the real rig), then sweeps in yaw through 360° and back at several camera
elevations (0°, ±30°, ±60°) with smooth (minimum-jerk) moves, a fast shake (rates up to
~4 rad/s) at the end of each cycle, and hand wobble (roll, pitch, yaw) and tremor on top.
:func:`from_vicon` follows a recorded Vicon track instead (NaN frames bridged, marker
glitches dropped, lightly smoothed and splined so that its rates are smooth).

**IMU** (:class:`ImuModel`): the inverse of :class:`~.calibration.Calibration`, in raw
10-bit counts in the real file's row order (``ax, ay, az, wz, wx, wy``) and signs
(accelerometer x and y reversed): datasheet sensitivities times per-axis scale factors (by
default the fitted real ones: gyro 0.918, 0.948, 1.035; accelerometer 0.977, 0.985,
0.989), biases like the real ones, white noise, bias random walks, the specific force of
the rig's motion (a small hand-held sway plus the lever arm of the IMU about the rotation
centre: centripetal and tangential acceleration), quantisation (round, clip to 0..1023)
and, optionally, the frozen-gyro fault (the three gyro channels stuck at
``(wx, wy, wz) = (382.6, 383.7, 382.0) ± 1`` count for 1–3 s while the body moves). Stamps
at ~100 Hz with the real jitter: steps alternate between ~9.55 and ~10.6 ms (median
~9.6 ms), with rare outliers.

**Vicon**: the true orientation at ~100 Hz stamps (optionally lagged), ``rots`` body→world.

**Camera**: 320×240 RGB pinhole frames, horizontal FOV 60°, looking along body x, rendered
from an equirectangular texture (:mod:`.texture`) at ~15 fps with bilinear sampling
(:class:`FrameRenderer`, equal to :func:`.projection.render_view`), stamped on their own
clock (offset, drift and jitter against the IMU's). The camera sits ~10 cm above the IMU;
the scene is treated as infinitely far away (pure rotation), so that offset causes no
parallax and is not modelled. Optionally (both off by default, and then the frames are
exactly those renders): **motion blur**, a global shutter open ``blur`` seconds centred on
each stamp, the frame being the mean of renders along the true motion over that interval
(:func:`exposure_orientations`); and **exposure changes**, a per-frame gain like an
auto-exposure that adjusts in steps (:func:`exposure_gains`) applied to the 8-bit values
(taken as linear), rounded and clipped to 0..255.

Everything is deterministic for a given ``seed``: each part draws from its own
``numpy.random.Generator`` (spawned from one ``SeedSequence``), so switching the camera or
the fault on or off does not change the IMU noise.
"""
from __future__ import annotations

import json
import math
import os
import re
import shutil
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import Callable

import numpy as np
from numpy.typing import NDArray

from .. import quaternion as quat
from ..data.calibration import (ACCEL_ROWS, GRAVITY, GYRO_ROWS, Calibration, _ACCEL_COUNT,
                          _GYRO_COUNT)
from ..data.datasets import ADC_MAX, load_imu, load_vicon
from ..errors import UkfOrientationError

__all__ = [
    "SimulationError", "Trajectory", "builtin_trajectory", "from_vicon", "ImuModel",
    "SimulationConfig", "SimulatedSet", "FrameRenderer", "imu_stamps", "simulate",
    "camera_stamps", "render_camera", "camera_for_recording", "write_set", "write_camera",
    "write_texture", "write_camera_only", "check_config", "set_number_of", "FREEZE_COUNTS",
    "DEFAULT_T0", "exposure_orientations", "exposure_gains", "MAX_BLUR_SAMPLES",
    "MAX_EXPOSURE_STOPS",
]

#: Where the three gyro channels (wx, wy, wz) stick during the frozen-gyro fault.
FREEZE_COUNTS = (382.6, 383.7, 382.0)
#: First IMU stamp of a simulated set with seed 0 (Unix-like seconds; + seed).
DEFAULT_T0 = 1.3e9
#: Most renders averaged into one motion-blurred frame.
MAX_BLUR_SAMPLES = 48
#: Largest exposure change (stops, log2 of the gain) the simulator models.
MAX_EXPOSURE_STOPS = 3.0

ProgressFn = Callable[[str], None]


class SimulationError(UkfOrientationError):
    """A simulation cannot be set up as asked (bad duration, rate, fault or file)."""


def _rngs(seed: int) -> dict[str, np.random.Generator]:
    # New parts go at the end: the earlier ones keep their streams (SeedSequence children
    # are numbered).
    names = ("trajectory", "sensor", "imu", "fault", "vicon", "camera", "exposure")
    try:
        ss = np.random.SeedSequence(int(seed))
    except (TypeError, ValueError):
        raise SimulationError(f"seed must be a whole number >= 0, got {seed!r}") from None
    return {n: np.random.default_rng(s) for n, s in zip(names, ss.spawn(len(names)))}


def _minimum_jerk(x: NDArray) -> NDArray:
    """0 → 1 over x in [0, 1] with zero velocity and acceleration at both ends."""
    x = np.clip(x, 0.0, 1.0)
    return x * x * x * (10.0 + x * (-15.0 + 6.0 * x))


# --------------------------------------------------------------------------- motion

class Trajectory:
    """Orientation (body→world, scalar-first) and rig position (m, world) as smooth
    functions of ``t`` seconds from the start, ``0 <= t <= duration`` (clamped outside).

    ``t0`` is the absolute start (Unix seconds) when the track comes from a recording;
    ``rest`` how long it rests at the start.
    """

    def __init__(self, orientation: Callable[[NDArray], NDArray], duration: float, *,
                 position: Callable[[NDArray], NDArray] | None = None, rest: float = 0.0,
                 t0: float | None = None, description: str = "") -> None:
        self._orientation = orientation
        self._position = position
        self.duration = float(duration)
        self.rest = float(rest)
        self.t0 = t0
        self.description = description

    def _clamp(self, t) -> NDArray:
        return np.clip(np.asarray(t, dtype=np.float64), 0.0, self.duration)

    def orientation(self, t) -> NDArray[np.float64]:
        """``(N, 4)`` body→world quaternions at ``t``."""
        return quat.normalize(self._orientation(self._clamp(t)))

    def position(self, t) -> NDArray[np.float64]:
        """``(N, 3)`` position of the rotation centre in the world (m)."""
        t = self._clamp(t)
        if self._position is None:
            return np.zeros(t.shape + (3,))
        return self._position(t)

    def body_rate(self, t, h: float = 1e-4) -> NDArray[np.float64]:
        """``(N, 3)`` angular velocity in the body frame (rad/s), by central difference."""
        t = np.asarray(t, dtype=np.float64)
        qa = self.orientation(t - h)          # clamped: within h of the ends the rate is
        qb = self.orientation(t + h)          # the one-sided difference, halved
        return quat.to_rotvec(quat.multiply(quat.conjugate(qa), qb)) / (2.0 * h)

    def specific_force(self, t, lever_arm=(0.0, 0.0, 0.0), gravity: float = GRAVITY,
                       h: float = 2e-3) -> NDArray[np.float64]:
        """``(N, 3)`` specific force (m/s², body frame) at an IMU mounted ``lever_arm``
        (m, body axes) from the rotation centre: ``Rᵀ (p̈ + g ẑ)`` with ``p`` the IMU's
        world position (second central difference)."""
        t = np.asarray(t, dtype=np.float64)
        r = np.asarray(lever_arm, dtype=np.float64)

        def p(tt):
            return self.position(tt) + quat.rotate(self.orientation(tt), r)
        acc = (p(t + h) - 2.0 * p(t) + p(t - h)) / (h * h)
        acc[..., 2] += gravity
        return quat.rotate_inverse(self.orientation(t), acc)


class _Moves:
    """A coordinate as a start value plus a sum of minimum-jerk moves."""

    def __init__(self, start: float) -> None:
        self.start = float(start)
        self.moves: list[tuple[float, float, float]] = []

    def add(self, t_start: float, duration: float, delta: float) -> None:
        self.moves.append((float(t_start), float(max(duration, 1e-3)), float(delta)))

    def __call__(self, t: NDArray) -> NDArray:
        out = np.full(np.shape(t), self.start)
        for t_s, d, delta in self.moves:
            out = out + delta * _minimum_jerk((t - t_s) / d)
        return out

    def value_at_end(self) -> float:
        return self.start + sum(m[2] for m in self.moves)


class _Wobble:
    """A sum of sinusoids that fades in over 1.5 s after ``t_start``."""

    def __init__(self, rng: np.random.Generator, t_start: float, amplitude: float,
                 freq: tuple[float, float], n: int) -> None:
        self.t_start = t_start
        self.f = rng.uniform(*freq, size=n)
        self.a = amplitude * rng.uniform(0.5, 1.0, size=n) / math.sqrt(n)
        self.ph = rng.uniform(0, 2 * np.pi, size=n)

    def __call__(self, t: NDArray) -> NDArray:
        env = _minimum_jerk((t - self.t_start) / 1.5)
        s = np.zeros(np.shape(t))
        for f, a, ph in zip(self.f, self.a, self.ph):
            s = s + a * np.sin(2 * np.pi * f * t + ph)
        return env * s


def _sway(rng: np.random.Generator, t_start: float, amplitude: float):
    """Hand-held translation of the rig: three axes of slow sinusoids (m)."""
    if amplitude <= 0:
        return None
    axes = [_Wobble(rng, t_start, amplitude, (0.15, 1.0), 3) for _ in range(3)]

    def position(t: NDArray) -> NDArray:
        return np.stack([w(t) for w in axes], -1)
    return position


def builtin_trajectory(duration: float = 60.0, seed: int = 0, *, rest: float = 4.0,
                       rest_tilt_deg: float = 0.8, sway: float = 0.02,
                       rng: np.random.Generator | None = None) -> Trajectory:
    """The built-in hand-held motion (see the module text), ``duration`` seconds.

    One cycle (~50 s): a 360° yaw sweep at each camera elevation 0°, +30°, −30°, +60°, −60°
    (about 50°/s on average, alternating direction, elevations jittered by ±5°), then back
    to level and a fast shake in yaw and roll; cycles repeat until ``duration``. Roll /
    pitch wobble of a few degrees (0.15–1.2 Hz) and a small tremor ride on top; the rig
    sways by ~``sway`` metres. Before ``rest`` seconds the body is still, tilted by
    ``rest_tilt_deg`` in a random direction.
    """
    if rng is None:
        rng = _rngs(seed)["trajectory"]
    tilt_dir = rng.uniform(0, 2 * np.pi)
    tilt = math.radians(rest_tilt_deg)
    roll = _Moves(tilt * math.cos(tilt_dir))
    pitch = _Moves(tilt * math.sin(tilt_dir))
    yaw = _Moves(rng.uniform(-np.pi, np.pi))
    levels = (0.0, 30.0, -30.0, 60.0, -60.0)
    t = rest
    elevation = 0.0
    direction = 1.0 if rng.uniform() < 0.5 else -1.0
    while t < duration:
        for level in levels:
            target = level + (rng.uniform(-5, 5) if level else 0.0)
            change = target - elevation
            if abs(change) > 0.5:
                d = 0.8 + abs(change) / 40.0
                pitch.add(t, d, -math.radians(change))      # pitch > 0 looks down
                elevation = target
                t += 0.6 * d                                # the sweep starts before it ends
            amount = math.radians(360.0 + rng.uniform(-20, 20))
            d = math.degrees(amount) / rng.uniform(40.0, 60.0)
            yaw.add(t, d, direction * amount)
            roll.add(t + 0.2 * d, 0.6 * d, math.radians(rng.uniform(-8, 8)))
            direction = -direction
            t += d
            if t >= duration:
                break
        if t >= duration:
            break
        # Back to level, then a fast shake: quick yaw swings with roll jerks.
        if abs(elevation) > 0.5:
            d = 0.8 + abs(elevation) / 40.0
            pitch.add(t, d, math.radians(elevation))
            elevation = 0.0
            t += d
        for k in range(6):
            d = rng.uniform(0.35, 0.5)
            yaw.add(t, d, (1 if k % 2 == 0 else -1) * math.radians(rng.uniform(30, 50)))
            roll.add(t + 0.1, d, (1 if k % 2 else -1) * math.radians(rng.uniform(10, 25)))
            t += d
        # Undo the roll of the shake so the next cycle starts upright.
        r_end = roll.value_at_end() - roll.start
        roll.add(t, 1.0, -r_end)
        t += 1.0
    w_roll = _Wobble(rng, rest, math.radians(6.0), (0.15, 1.2), 3)
    w_pitch = _Wobble(rng, rest, math.radians(4.0), (0.15, 1.2), 3)
    w_yaw = _Wobble(rng, rest, math.radians(3.0), (0.1, 0.8), 3)
    tremor = [_Wobble(rng, rest, math.radians(0.12), (6.0, 9.0), 2) for _ in range(3)]

    def orientation(tt: NDArray) -> NDArray:
        rpy = np.stack([roll(tt) + w_roll(tt) + tremor[0](tt),
                        pitch(tt) + w_pitch(tt) + tremor[1](tt),
                        yaw(tt) + w_yaw(tt) + tremor[2](tt)], -1)
        return quat.from_euler(rpy)

    return Trajectory(orientation, duration, position=_sway(rng, rest, sway), rest=rest,
                      description=f"built-in sweeps, {duration:g} s (rest {rest:g} s)")


def _deglitch(ts: NDArray, qs: NDArray, threshold_deg: float = 2.0,
              passes: int = 3) -> tuple[NDArray, NDArray]:
    """Drop Vicon frames that jump away from the path through their neighbours (marker
    glitches): those more than ``threshold_deg`` from the slerp of their neighbours."""
    keep = np.ones(ts.size, bool)
    for _ in range(passes):
        idx = np.flatnonzero(keep)
        if idx.size < 3:
            break
        t, q = ts[idx], qs[idx]
        u = (t[1:-1] - t[:-2]) / (t[2:] - t[:-2])
        mid = quat.slerp(q[:-2], q[2:], u)
        bad = np.degrees(quat.angle_between(mid, q[1:-1])) > threshold_deg
        if not bad.any():
            break
        keep[idx[1:-1][bad]] = False
    return ts[keep], qs[keep]


def _continuous(qs: NDArray) -> NDArray:
    """The same rotations with signs chosen so that consecutive quaternions agree."""
    q = qs.copy()
    flip = np.sum(q[1:] * q[:-1], axis=-1) < 0
    sign = np.cumprod(np.where(flip, -1.0, 1.0))
    q[1:] *= sign[:, None]
    return q


def from_vicon(path: str | Path, *, smooth: float = 0.015, sway: float = 0.02,
               seed: int = 0, rng: np.random.Generator | None = None) -> Trajectory:
    """A trajectory following a recorded Vicon track (``viconRotN.mat``).

    NaN frames (dropped by the loader) are bridged by slerp; marker glitches (frames more
    than 2° off the path through their neighbours) are dropped; the track is resampled at
    200 Hz, smoothed with a Gaussian of ``smooth`` seconds and splined (C²), so the
    simulated gyro sees smooth rates. ``t0`` is the track's first stamp; the rest period is
    taken to end where the rate first exceeds 0.2 rad/s.
    """
    from scipy.interpolate import CubicSpline
    from scipy.ndimage import gaussian_filter1d

    vic = load_vicon(path)
    if vic.ts.size < 10:
        raise SimulationError(f"{path}: only {vic.ts.size} valid Vicon frames; need >= 10")
    ts, qs = _deglitch(vic.ts, vic.quats)
    qs = _continuous(qs)
    fs = 200.0
    tt = np.arange(0.0, ts[-1] - ts[0], 1.0 / fs)
    qq = _continuous(quat.interpolate(ts - ts[0], qs, tt))
    if smooth > 0:
        qq = gaussian_filter1d(qq, smooth * fs, axis=0, mode="nearest")
    qq = quat.normalize(qq)
    spline = CubicSpline(tt, qq, axis=0)
    duration = float(tt[-1])
    rate = np.linalg.norm(quat.to_rotvec(quat.multiply(quat.conjugate(qq[:-1]), qq[1:])),
                          axis=-1) * fs
    moving = np.flatnonzero(rate > 0.2)
    rest = max(0.0, float(tt[moving[0]]) - 0.3) if moving.size else duration
    if rng is None:
        rng = _rngs(seed)["trajectory"]
    return Trajectory(lambda t: spline(t), duration, position=_sway(rng, rest, sway),
                      rest=rest, t0=float(ts[0]),
                      description=f"following {Path(path).name}, {duration:.1f} s")


# --------------------------------------------------------------------------- IMU

_ACCEL_DATASHEET = np.array([-_ACCEL_COUNT, -_ACCEL_COUNT, _ACCEL_COUNT])
_GYRO_DATASHEET = np.array([_GYRO_COUNT, _GYRO_COUNT, _GYRO_COUNT])


@dataclass(frozen=True)
class ImuModel:
    """The simulated IMU, per body axis x, y, z (counts; scale factors × datasheet).

    The defaults are those of the real sensor (README, "The recordings, checked"); white
    noise in counts per sample, bias random walks in counts/√s, ``lever_arm`` the IMU's
    position relative to the rotation centre (m, body axes).
    """

    accel_bias: tuple[float, float, float] = (511.0, 501.0, 502.2)
    accel_scale_factor: tuple[float, float, float] = (0.977, 0.985, 0.989)
    gyro_bias: tuple[float, float, float] = (373.6, 375.4, 369.6)
    gyro_scale_factor: tuple[float, float, float] = (0.918, 0.948, 1.035)
    accel_noise: float = 0.3
    gyro_noise: float = 0.55
    accel_bias_walk: float = 0.005
    gyro_bias_walk: float = 0.01
    lever_arm: tuple[float, float, float] = (0.05, 0.0, 0.03)

    def perturbed(self, rng: np.random.Generator) -> "ImuModel":
        """This model with the small unit-to-unit and day-to-day variation of a real one:
        biases ± ~0.3 counts (accelerometer ± ~0.6), scale factors ± ~0.3 %."""
        def jitter(v, sd):
            return tuple(float(x) for x in np.asarray(v) + rng.normal(0.0, sd, 3))
        return replace(self, accel_bias=jitter(self.accel_bias, 0.6),
                       gyro_bias=jitter(self.gyro_bias, 0.3),
                       accel_scale_factor=jitter(self.accel_scale_factor, 0.003),
                       gyro_scale_factor=jitter(self.gyro_scale_factor, 0.003))

    @property
    def accel_scale(self) -> NDArray[np.float64]:
        """True signed accelerometer scales, m/s² per count."""
        return _ACCEL_DATASHEET * np.asarray(self.accel_scale_factor)

    @property
    def gyro_scale(self) -> NDArray[np.float64]:
        """True gyro scales, rad/s per count."""
        return _GYRO_DATASHEET * np.asarray(self.gyro_scale_factor)

    def calibration(self) -> Calibration:
        """The true calibration (biases at the start of the recording)."""
        return Calibration(accel_bias=self.accel_bias, accel_scale=tuple(self.accel_scale),
                           gyro_bias=self.gyro_bias, gyro_scale=tuple(self.gyro_scale),
                           source="simulator truth")


def imu_stamps(duration: float, rng: np.random.Generator, t0: float = 0.0) -> NDArray[np.float64]:
    """IMU stamps over ``[t0, t0 + duration]`` like the real recordings: steps alternate
    (mostly) between ~9.55 ms and ~10.60 ms (57 % short) with 0.04–0.16 ms jitter (median
    ~9.6 ms, mean ~10.0 ms), one step in ~1000 off by up to ±35 %."""
    n = int(duration / 0.0095) + 16
    long = np.empty(n, bool)
    u = rng.uniform(size=n)
    state = bool(rng.uniform() < 0.5)
    for i in range(n):                        # P(short→long) 0.72, P(long→short) 0.95
        state = (u[i] < 0.72) if not state else (u[i] >= 0.95)
        long[i] = state
    dt = np.where(long, 0.010603 + rng.normal(0, 1.6e-4, n), 0.009551 + rng.normal(0, 4e-5, n))
    odd = rng.uniform(size=n) < 1e-3
    dt[odd] *= rng.uniform(0.65, 1.35, int(odd.sum()))
    dt = np.maximum(dt, 0.005)
    t = np.concatenate([[0.0], np.cumsum(dt)])
    return t0 + t[t <= duration]


# --------------------------------------------------------------------------- camera

class FrameRenderer:
    """Renders camera frames from an equirectangular texture: the same arithmetic as
    :func:`.projection.render_view` (bilinear, wrapping at ±180°, clamped at the poles),
    with the padded texture and the camera rays prepared once instead of per frame."""

    PAD = 2

    def __init__(self, texture: NDArray[np.uint8], camera=None, camera_rotation=None) -> None:
        import cv2

        from ..panorama.projection import PinholeCamera

        self.camera = camera or PinholeCamera.from_fov(320, 240, 60.0)
        self.camera_rotation = camera_rotation
        tex = np.ascontiguousarray(texture)
        if tex.ndim != 3 or tex.shape[2] != 3 or tex.dtype != np.uint8:
            raise SimulationError(f"texture must be (H, W, 3) uint8 RGB, got {tex.dtype} {tex.shape}")
        self.tex_h, self.tex_w = tex.shape[:2]
        p = self.PAD
        padded = cv2.copyMakeBorder(tex, p, p, p, p, cv2.BORDER_WRAP)
        padded[:p] = padded[p]
        padded[-p:] = padded[-p - 1]
        self._padded = padded
        self._rays = self.camera.rays()

    def render(self, q) -> NDArray[np.uint8]:
        """The ``(H, W, 3)`` frame seen from body→world orientation ``q``."""
        import cv2

        from ..panorama.projection import direction_to_pixel, optical_to_world

        d = self._rays @ optical_to_world(q, self.camera_rotation).T
        u, v = direction_to_pixel(d, self.tex_w, self.tex_h)
        p = self.PAD
        return cv2.remap(self._padded, (u + p).astype(np.float32), (v + p).astype(np.float32),
                         cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)

    def render_exposed(self, quats: NDArray, gain: float = 1.0) -> NDArray[np.uint8]:
        """The ``(H, W, 3)`` frame exposed over body→world orientations ``quats``
        ``(n, 4)``: the mean of their renders (a box shutter: motion blur when they
        differ) times ``gain``, rounded and clipped to 0..255. One orientation with gain 1
        is exactly :meth:`render`."""
        quats = np.asarray(quats, dtype=np.float64).reshape(-1, 4)
        acc = self.render(quats[0]).astype(np.float32)
        for q in quats[1:]:
            acc += self.render(q)
        acc *= np.float32(gain / quats.shape[0])
        np.rint(acc, out=acc)
        return np.clip(acc, 0.0, 255.0).astype(np.uint8)


def camera_stamps(t_start: float, t_end: float, fps: float,
                  rng: np.random.Generator) -> NDArray[np.float64]:
    """Frame stamps on the camera's own clock: first frame 0–1 period after ``t_start``,
    period ``1/fps`` with a clock-rate error of up to ±200 ppm and 1 ms jitter."""
    period = (1.0 / fps) * (1.0 + rng.uniform(-2e-4, 2e-4))
    first = t_start + rng.uniform(0.0, period)
    n = int(math.floor((t_end - first) / period)) + 1
    if n <= 0:
        return np.zeros(0)
    jitter = np.clip(rng.normal(0.0, 1e-3, n), -0.3 * period, 0.3 * period)
    ts = first + period * np.arange(n) + jitter
    return ts[(ts >= t_start) & (ts <= t_end)]


def exposure_orientations(orientation: Callable[[NDArray], NDArray], ts: NDArray,
                          blur: float, camera) -> list[NDArray[np.float64]]:
    """Where the camera looks while its shutter is open: for each stamp of ``ts`` (s, on
    the clock of ``orientation``, a function of time returning ``(N, 4)`` body→world
    quaternions) an ``(n, 4)`` array of orientations at the midpoints of ``n`` equal parts
    of ``[t − blur/2, t + blur/2]`` (``blur`` in seconds). ``n`` is the rotation over the
    interval (through its middle) times 1.5 ``fx`` (rad → pixels of ``camera``), rounded
    up, so consecutive renders are at most ~2/3 pixel apart at the image centre; 1 (the
    stamp itself) at rest or with ``blur`` 0; at most :data:`MAX_BLUR_SAMPLES`."""
    ts = np.asarray(ts, dtype=np.float64)
    half = 0.5 * float(blur)
    if half <= 0.0:
        return [q[None] for q in orientation(ts)]
    qa, qm, qb = orientation(ts - half), orientation(ts), orientation(ts + half)
    sweep = quat.angle_between(qa, qm) + quat.angle_between(qm, qb)        # rad
    n = np.clip(np.ceil(1.5 * camera.fx * sweep - 1e-9), 1, MAX_BLUR_SAMPLES).astype(int)
    frac = np.concatenate([(np.arange(k) + 0.5) / k - 0.5 for k in n.tolist()])
    q_all = orientation(np.repeat(ts, n) + 2.0 * half * frac)
    return np.split(q_all, np.cumsum(n)[:-1])


def exposure_gains(ts: NDArray, stops: float, rng: np.random.Generator) -> NDArray[np.float64]:
    """Per-frame gains at stamps ``ts`` (s) of an auto-exposure that adjusts in steps:
    ``log2(gain)`` holds for 0.5–2 s (uniform), then steps to a new value drawn uniformly
    in ``[−stops, +stops]`` (the first one too), so the gain stays in
    ``[2^−stops, 2^stops]``. ``stops`` 0: all ones (and nothing drawn from ``rng``)."""
    ts = np.asarray(ts, dtype=np.float64)
    if stops <= 0.0 or ts.size == 0:
        return np.ones(ts.shape)
    k = int(float(ts[-1] - ts[0]) / 0.5) + 2               # enough holds to cover the span
    # One (level, hold) row per step, drawn in order: a shorter set gets the same first gains.
    u = rng.uniform(size=(k, 2))
    levels = stops * (2.0 * u[:, 0] - 1.0)
    changes = ts[0] + np.cumsum(0.5 + 1.5 * u[:, 1])
    return np.exp2(levels[np.searchsorted(changes, ts, side="right")])


def _check_exposure_options(blur: float, stops: float, fps: float) -> None:
    """:class:`SimulationError` unless ``0 <= blur <= 1/fps`` s and
    ``0 <= stops <= MAX_EXPOSURE_STOPS``."""
    if not (isinstance(blur, (int, float)) and math.isfinite(blur) and 0.0 <= blur):
        raise SimulationError(f"blur (the exposure time) must be a number of seconds >= 0, "
                              f"got {blur!r}")
    if blur > 1.0 / fps + 1e-12:
        raise SimulationError(f"blur ({blur:g} s) cannot exceed the frame period "
                              f"(1/fps = {1.0 / fps:.4g} s)")
    if not (isinstance(stops, (int, float)) and math.isfinite(stops)
            and 0.0 <= stops <= MAX_EXPOSURE_STOPS):
        raise SimulationError(f"exposure changes must be in [0, {MAX_EXPOSURE_STOPS:g}] stops "
                              f"(a gain within 2^-stops..2^stops), got {stops!r}")


def render_camera(renderer: FrameRenderer, quats: NDArray,
                  progress: ProgressFn | None = None, *,
                  samples: list[NDArray] | None = None,
                  gains: NDArray | None = None) -> NDArray[np.uint8]:
    """Frames for ``(K, 4)`` orientations, as the file stores them: one preallocated
    ``H × W × 3 × K`` uint8 array (Fortran order, so each frame is contiguous).

    ``samples`` (K arrays ``(n, 4)``, :func:`exposure_orientations`): each frame is the
    mean of the renders at its ``n`` orientations instead (motion blur); ``gains``
    ``(K,)``: each frame times its gain (:meth:`FrameRenderer.render_exposed`)."""
    cam = renderer.camera
    k = int(quats.shape[0])
    out = np.empty((cam.height, cam.width, 3, k), np.uint8, order="F")
    step = max(1, k // 10)
    plain = samples is None and gains is None
    for i in range(k):
        if plain:
            out[:, :, :, i] = renderer.render(quats[i])
        else:
            out[:, :, :, i] = renderer.render_exposed(
                quats[i:i + 1] if samples is None else samples[i],
                1.0 if gains is None else float(gains[i]))
        if progress is not None and (i + 1) % step == 0 and i + 1 < k:
            progress(f"camera: {i + 1}/{k} frames")
    return out


# --------------------------------------------------------------------------- simulation

@dataclass(frozen=True)
class SimulationConfig:
    """What to simulate. Times in seconds; ``fault_start`` from the start of the set."""

    duration: float = 60.0
    seed: int = 0
    rest: float = 4.0
    rest_tilt_deg: float = 0.8
    sway: float = 0.02
    fault: bool = False
    fault_start: float | None = None
    fault_length: float | None = None
    camera: bool = True
    fps: float = 15.0
    image_width: int = 320
    image_height: int = 240
    fov_deg: float = 60.0
    vicon_rate: float = 100.0
    vicon_lag: float = 0.0
    t0: float | None = None
    perturb_sensor: bool = True
    #: Exposure time of each camera frame (s, centred on its stamp; at most 1/fps): the
    #: frame is the mean of renders along the motion over it. 0: no motion blur.
    blur: float = 0.0
    #: Exposure changes (stops): a per-frame gain within 2^±stops that steps every
    #: 0.5–2 s (:func:`exposure_gains`). 0: gain 1.
    exposure_stops: float = 0.0
    #: The camera's rotation on the body that the stitcher is not told of (roll, pitch,
    #: yaw in rad, body side: each frame is rendered at ``q_body ⊗ R(camera_mounting)``):
    #: the error of its camera–IMU rotation the filter learns.
    camera_mounting: tuple[float, float, float] = (0.0, 0.0, 0.0)
    #: Camera clock minus IMU clock (s): a frame stamped ``t`` shows the body at IMU time
    #: ``t − camera_time_offset``.
    camera_time_offset: float = 0.0

    def __post_init__(self) -> None:
        def bad(msg):
            raise SimulationError(msg)
        if not (isinstance(self.seed, (int, np.integer)) and not isinstance(self.seed, bool)
                and self.seed >= 0):
            bad(f"seed must be a whole number >= 0, got {self.seed!r}")
        for name, lo, hi in (("duration", 1.0, 3600.0), ("rest", 0.0, 600.0),
                             ("fps", 0.1, 120.0), ("vicon_rate", 1.0, 1000.0),
                             ("rest_tilt_deg", 0.0, 45.0), ("sway", 0.0, 1.0),
                             ("vicon_lag", -1.0, 1.0), ("fov_deg", 1.0, 170.0),
                             ("camera_time_offset", -1.0, 1.0)):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and lo <= v <= hi):
                bad(f"{name} must be a number in [{lo:g}, {hi:g}], got {v!r}")
        if self.fault_length is not None and not (0.05 <= self.fault_length <= 30.0):
            bad(f"fault_length must be in [0.05, 30] s, got {self.fault_length!r}")
        _check_exposure_options(self.blur, self.exposure_stops, self.fps)
        m = self.camera_mounting
        if not (len(m) == 3 and all(isinstance(v, (int, float)) and math.isfinite(v)
                                    and abs(v) <= 0.5 for v in m)):
            bad(f"camera_mounting must be three angles in [-0.5, 0.5] rad, got {m!r}")


@dataclass
class SimulatedSet:
    """A simulated recording and its truth. Stamps are absolute seconds."""

    imu_ts: NDArray[np.float64]
    vals: NDArray[np.uint16]                  # (6, N) raw counts, file row order
    vicon_ts: NDArray[np.float64]
    vicon_rots: NDArray[np.float64]           # (M, 3, 3) body→world
    cam_ts: NDArray[np.float64] | None
    cam: NDArray[np.uint8] | None             # (H, W, 3, K), Fortran order
    texture: NDArray[np.uint8] | None
    model: ImuModel
    config: SimulationConfig
    trajectory: Trajectory
    #: Truth at the IMU stamps: orientation (N, 4), body rate (N, 3) rad/s, specific
    #: force (N, 3) m/s², gyro and accelerometer biases (N, 3) counts.
    orientation: NDArray[np.float64] = field(repr=False, default=None)
    body_rate: NDArray[np.float64] = field(repr=False, default=None)
    specific_force: NDArray[np.float64] = field(repr=False, default=None)
    gyro_bias: NDArray[np.float64] = field(repr=False, default=None)
    accel_bias: NDArray[np.float64] = field(repr=False, default=None)
    #: Absolute (start, end) of the frozen-gyro fault, or None.
    fault: tuple[float, float] | None = None
    #: True orientation at each camera stamp (K, 4) (exact; the stamps themselves are
    #: absolute seconds, which cannot give back the simulation time to the last ns). With
    #: motion blur it is the orientation at the middle of the exposure.
    cam_orientation: NDArray[np.float64] | None = field(repr=False, default=None)
    #: Gain of each camera frame (K,) (all ones without exposure changes).
    cam_gain: NDArray[np.float64] | None = field(repr=False, default=None)

    @property
    def calibration(self) -> Calibration:
        """The true calibration (scales, biases at the start)."""
        return self.model.calibration()

    @property
    def counts(self) -> NDArray[np.float64]:
        """``(N, 6)`` float counts, as :func:`.datasets.load_imu` returns them."""
        return self.vals.T.astype(np.float64)

    def summary(self) -> dict:
        """A JSON-able description (written next to the files as ``truth/simN.json``)."""
        cfg = asdict(self.config)
        # The camera options that are off are not listed (a default set's file is as it was).
        for name in ("blur", "exposure_stops"):
            if not cfg[name]:
                del cfg[name]
        out = {
            "trajectory": self.trajectory.description,
            "config": cfg,
            "imu_model": asdict(self.model),
            "true_calibration": self.calibration.to_dict(),
            "imu_samples": int(self.imu_ts.size),
            "imu_span": [float(self.imu_ts[0]), float(self.imu_ts[-1])],
            "median_dt": float(np.median(np.diff(self.imu_ts))),
            "vicon_frames": int(self.vicon_ts.size),
            "camera_frames": 0 if self.cam_ts is None else int(self.cam_ts.size),
            "fault": None if self.fault is None else list(self.fault),
            "fault_from_start_s": None if self.fault is None else
            [float(self.fault[0] - self.imu_ts[0]), float(self.fault[1] - self.imu_ts[0])],
            "max_rate_rad_s": float(np.linalg.norm(self.body_rate, axis=1).max()),
            "camera": {"width": self.config.image_width, "height": self.config.image_height,
                       "fov_deg": self.config.fov_deg, "looks_along": "body +x",
                       "offset_m": [0.0, 0.0, 0.1],
                       "parallax": "ignored (scene at infinity, pure rotation)"},
        }
        out["camera"].update(_exposure_summary(self.config.blur, self.config.exposure_stops,
                                               self.cam_gain))
        return out


def _exposure_summary(blur: float, stops: float, gains: NDArray | None) -> dict:
    """The camera's motion blur and exposure changes for the truth file (empty when off)."""
    out: dict = {}
    if blur:
        out["exposure_time_s"] = float(blur)
    if stops:
        out["exposure_stops"] = float(stops)
        if gains is not None and gains.size:
            out["gain_range"] = [float(gains.min()), float(gains.max())]
            out["gain_steps"] = int((np.diff(gains) != 0).sum())
    return out


def _place_fault(traj: Trajectory, length: float, rng: np.random.Generator,
                 max_turn_deg: float = 15.0) -> float:
    """A start for a gyro freeze of ``length`` s in the middle of the motion, where the
    body moves (mean rate 0.25–1 rad/s) but turns by at most ``max_turn_deg`` over the
    freeze, as in the real recordings (a freeze over a fast 360° sweep would only show
    that heading is lost without a gyro)."""
    lo = traj.rest + 0.15 * (traj.duration - traj.rest)
    hi = min(traj.rest + 0.85 * (traj.duration - traj.rest), traj.duration - length - 0.5)
    if hi <= lo:
        return max(traj.rest + 0.5, traj.duration - length - 0.5)
    starts = rng.uniform(lo, hi, 256)
    best, best_turn = float(starts[0]), math.inf
    for t in starts:
        tt = np.linspace(t, t + length, 25)
        rate = float(np.linalg.norm(traj.body_rate(tt), axis=1).mean())
        turn = float(np.degrees(quat.angle_between(*traj.orientation(np.array([t, t + length])))))
        moving = 0.25 < rate < 1.0
        if moving and turn <= max_turn_deg:
            return float(t)
        if moving and turn < best_turn:
            best, best_turn = float(t), turn
    return best


def _fault_interval(cfg: SimulationConfig, traj: Trajectory,
                    rng: np.random.Generator) -> tuple[float, float] | None:
    if not cfg.fault and cfg.fault_start is None:
        return None
    length = cfg.fault_length if cfg.fault_length is not None else float(rng.uniform(1.0, 3.0))
    duration = traj.duration
    if cfg.fault_start is not None:
        start = float(cfg.fault_start)
    else:
        start = _place_fault(traj, length, rng)
    if start < traj.rest or start + length > duration:
        raise SimulationError(
            f"the frozen-gyro fault ({length:.1f} s from {start:.1f} s) must lie within the "
            f"motion, {traj.rest:.1f}–{duration:.1f} s after the start; lengthen the set or "
            f"move the fault")
    return start, start + length


def check_config(config: SimulationConfig, trajectory: Trajectory | None = None) -> None:
    """Raise :class:`SimulationError` now for a request :func:`simulate` would refuse
    (duration not longer than the rest, a fault outside the motion)."""
    if trajectory is None:
        if config.duration < config.rest + 1.0:
            raise SimulationError(f"duration ({config.duration:g} s) must exceed the rest "
                                  f"({config.rest:g} s) by >= 1 s")
        trajectory = Trajectory(lambda t: quat.identity(np.shape(t)), config.duration,
                                rest=config.rest)
    elif config.duration < trajectory.duration:
        trajectory = Trajectory(trajectory._orientation, config.duration,
                                rest=min(trajectory.rest, config.duration))
    if config.fault_start is not None or config.fault:
        cfg = config if config.fault_length is not None else replace(config, fault_length=3.0)
        _fault_interval(cfg, trajectory, np.random.default_rng(0))


def _cut_trajectory(cfg: SimulationConfig, trajectory: Trajectory | None,
                    rngs: dict) -> Trajectory:
    """The built-in trajectory for ``cfg``, or ``trajectory`` cut to ``cfg.duration``."""
    if trajectory is None:
        return builtin_trajectory(cfg.duration, rest=cfg.rest, rest_tilt_deg=cfg.rest_tilt_deg,
                                  sway=cfg.sway, rng=rngs["trajectory"])
    if cfg.duration < trajectory.duration:
        return Trajectory(trajectory._orientation, cfg.duration,
                          position=trajectory._position, rest=min(trajectory.rest, cfg.duration),
                          t0=trajectory.t0, description=trajectory.description
                          + f", first {cfg.duration:g} s")
    return trajectory


@dataclass
class _ImuTruth:
    ts: NDArray[np.float64]           # absolute stamps, s
    vals: NDArray[np.uint16]          # (6, N) raw counts, file row order
    orientation: NDArray[np.float64]  # (N, 4) body→world
    body_rate: NDArray[np.float64]    # (N, 3) rad/s
    specific_force: NDArray[np.float64]   # (N, 3) m/s²
    gyro_bias: NDArray[np.float64]    # (N, 3) counts
    accel_bias: NDArray[np.float64]   # (N, 3) counts
    fault: tuple[float, float] | None     # absolute (start, end) of the frozen gyro


def _simulate_imu(cfg: SimulationConfig, trajectory: Trajectory, model: ImuModel, t0: float,
                  rngs: dict, say: ProgressFn) -> _ImuTruth:
    """The ESE650-style IMU along ``trajectory``: 10-bit counts with noise, walking biases
    and (``cfg.fault``) a frozen-gyro interval."""
    rng = rngs["imu"]
    ts = imu_stamps(trajectory.duration, rng, t0)
    t = ts - t0
    n = ts.size
    q_true = trajectory.orientation(t)
    omega = trajectory.body_rate(t)
    force = trajectory.specific_force(t, model.lever_arm)
    dt = np.diff(t, prepend=t[0])

    def walk(sd):
        steps = rng.normal(0.0, 1.0, (n, 3)) * (sd * np.sqrt(dt))[:, None]
        return np.cumsum(steps, axis=0)
    gyro_bias = np.asarray(model.gyro_bias) + walk(model.gyro_bias_walk)
    accel_bias = np.asarray(model.accel_bias) + walk(model.accel_bias_walk)
    counts = np.empty((n, 6))
    counts[:, list(GYRO_ROWS)] = (gyro_bias + omega / model.gyro_scale
                                  + rng.normal(0.0, model.gyro_noise, (n, 3)))
    counts[:, list(ACCEL_ROWS)] = (accel_bias + force / model.accel_scale
                                   + rng.normal(0.0, model.accel_noise, (n, 3)))
    fault = _fault_interval(cfg, trajectory, rngs["fault"])
    if fault is not None:
        sel = (t >= fault[0]) & (t < fault[1])
        frozen = np.asarray(FREEZE_COUNTS)
        stuck = np.rint(frozen + rngs["fault"].normal(0.0, 0.45, (int(sel.sum()), 3)))
        counts[np.ix_(sel, list(GYRO_ROWS))] = np.clip(stuck, np.ceil(frozen - 1),
                                                       np.floor(frozen + 1))
        fault = (t0 + fault[0], t0 + fault[1])
    vals = np.clip(np.rint(counts), 0, ADC_MAX).astype(np.uint16).T.copy()
    saturated = int(((counts < -0.5) | (counts > ADC_MAX + 0.5)).any(axis=1).sum())
    say(f"IMU: {n} samples, {trajectory.duration:.1f} s, median dt "
        f"{1e3 * np.median(np.diff(ts)):.2f} ms, max rate "
        f"{np.linalg.norm(omega, axis=1).max():.2f} rad/s"
        + (f", {saturated} saturated" if saturated else "")
        + (f", gyro frozen {fault[0] - t0:.2f}–{fault[1] - t0:.2f} s" if fault else ""))
    return _ImuTruth(ts, vals, q_true, omega, force, gyro_bias, accel_bias, fault)


def _simulate_vicon(cfg: SimulationConfig, trajectory: Trajectory, t0: float,
                    rng) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Vicon stamps (absolute s, starting a little before the IMU, with jitter) and its
    body→world rotation matrices (lagging by ``cfg.vicon_lag``)."""
    step = 1.0 / cfg.vicon_rate
    first = -rng.uniform(0.05, 0.3)
    m = int((trajectory.duration - first + 0.2) / step) + 1
    vt = first + step * np.arange(m) + rng.normal(0.0, 3e-5, m)
    return t0 + vt, quat.to_matrix(trajectory.orientation(vt - cfg.vicon_lag))


def _simulate_camera(cfg: SimulationConfig, trajectory: Trajectory,
                     texture: NDArray[np.uint8], t0: float, rng, exposure_rng, say: ProgressFn,
                     progress: ProgressFn | None):
    """Camera stamps (absolute s, the camera's clock), frames (H, W, 3, K), the true
    orientation each was rendered at (the body's turned by ``cfg.camera_mounting``, at the
    IMU time the frame was taken) and its gain (with ``cfg.blur`` and
    ``cfg.exposure_stops``, see :func:`render_camera`)."""
    from ..panorama.projection import PinholeCamera

    camera = PinholeCamera.from_fov(cfg.image_width, cfg.image_height, cfg.fov_deg)
    renderer = FrameRenderer(texture, camera)
    ct = camera_stamps(0.0, trajectory.duration, cfg.fps, rng)
    say(f"camera: rendering {ct.size} frames {camera.width}x{camera.height} at "
        f"{cfg.fps:g} fps" + _exposure_note(cfg.blur, cfg.exposure_stops))
    mount = quat.from_euler(np.asarray(cfg.camera_mounting, dtype=float))

    def orientation(t):
        q = trajectory.orientation(t)
        return q if not np.any(cfg.camera_mounting) else quat.multiply(q, mount)
    cam_q = orientation(ct)
    samples = (exposure_orientations(orientation, ct, cfg.blur, camera)
               if cfg.blur > 0 else None)
    gains = exposure_gains(ct, cfg.exposure_stops, exposure_rng)
    frames = render_camera(renderer, cam_q, progress, samples=samples,
                           gains=gains if cfg.exposure_stops > 0 else None)
    return t0 + ct + cfg.camera_time_offset, frames, cam_q, gains


def _exposure_note(blur: float, stops: float) -> str:
    return ((f", motion blur {1e3 * blur:g} ms" if blur else "")
            + (f", exposure changes within ±{stops:g} stops" if stops else ""))


def simulate(config: SimulationConfig | None = None, *, trajectory: Trajectory | None = None,
             texture: NDArray[np.uint8] | None = None, model: ImuModel | None = None,
             progress: ProgressFn | None = None) -> SimulatedSet:
    """Simulate one set: IMU, Vicon and (with ``config.camera`` and a ``texture``) camera.

    ``trajectory`` defaults to :func:`builtin_trajectory` (``config.duration``,
    ``config.rest``); a recorded track (:func:`from_vicon`) is cut to ``config.duration``
    and keeps its own start time. ``model`` defaults to :class:`ImuModel` (perturbed per
    seed when ``config.perturb_sensor``).
    """
    cfg = config or SimulationConfig()
    rngs = _rngs(cfg.seed)
    say = progress or (lambda _msg: None)
    check_config(cfg, trajectory)
    trajectory = _cut_trajectory(cfg, trajectory, rngs)
    model = model or ImuModel()
    if cfg.perturb_sensor:
        model = model.perturbed(rngs["sensor"])
    t0 = cfg.t0 if cfg.t0 is not None else (
        trajectory.t0 if trajectory.t0 is not None else DEFAULT_T0 + cfg.seed)
    say(f"motion: {trajectory.description}")
    imu = _simulate_imu(cfg, trajectory, model, t0, rngs, say)
    vicon_ts, vicon_rots = _simulate_vicon(cfg, trajectory, t0, rngs["vicon"])
    cam_ts = cam = cam_q = gains = None
    if cfg.camera and texture is not None:
        cam_ts, cam, cam_q, gains = _simulate_camera(cfg, trajectory, texture, t0,
                                                     rngs["camera"], rngs["exposure"], say,
                                                     progress)
    return SimulatedSet(imu_ts=imu.ts, vals=imu.vals, vicon_ts=vicon_ts, vicon_rots=vicon_rots,
                        cam_ts=cam_ts, cam=cam, texture=texture, model=model, config=cfg,
                        trajectory=trajectory, orientation=imu.orientation,
                        body_rate=imu.body_rate, specific_force=imu.specific_force,
                        gyro_bias=imu.gyro_bias, accel_bias=imu.accel_bias, fault=imu.fault,
                        cam_orientation=cam_q, cam_gain=gains)


def camera_for_recording(vicon_path: str | Path, texture: NDArray[np.uint8], *,
                         imu_path: str | Path | None = None, fps: float = 15.0, seed: int = 0,
                         camera=None, max_gap: float = 0.1, blur: float = 0.0,
                         exposure_stops: float = 0.0,
                         progress: ProgressFn | None = None) -> tuple[NDArray, NDArray]:
    """Camera stamps and frames (``H × W × 3 × K``) for a real recording, rendered from its
    Vicon track (NaN frames and marker glitches removed, slerp between frames).

    The camera clock covers the recording's span: the overlap of the IMU's and Vicon's
    when ``imu_path`` is given, else Vicon's. Frames whose stamp falls in a Vicon gap
    longer than ``max_gap`` seconds are skipped (no truth there). ``blur`` (exposure time,
    s) and ``exposure_stops`` as in :class:`SimulationConfig` (0: off).
    """
    _check_exposure_options(blur, exposure_stops, fps)
    vic = load_vicon(vicon_path)
    ts, qs = _deglitch(vic.ts, vic.quats)
    lo, hi = float(ts[0]), float(ts[-1])
    if imu_path is not None:
        imu = load_imu(imu_path)
        lo, hi = max(lo, float(imu.ts[0])), min(hi, float(imu.ts[-1]))
        if hi <= lo:
            raise SimulationError(f"{imu_path} and {vicon_path} do not overlap in time")
    rngs = _rngs(seed)
    ct = camera_stamps(lo, hi, fps, rngs["camera"])
    i = np.clip(np.searchsorted(ts, ct, side="right") - 1, 0, ts.size - 2)
    ok = (ts[i + 1] - ts[i]) <= max_gap
    ct = ct[ok]
    if ct.size == 0:
        raise SimulationError(f"{vicon_path}: no camera frame falls on valid Vicon data")
    renderer = FrameRenderer(texture, camera)
    if progress is not None:
        progress(f"camera: rendering {ct.size} frames from {Path(vicon_path).name} "
                 f"({hi - lo:.1f} s, {int((~ok).sum())} skipped in Vicon gaps)"
                 + _exposure_note(blur, exposure_stops))

    def track(t):
        return quat.interpolate(ts, qs, t)
    samples = (exposure_orientations(track, ct, blur, renderer.camera) if blur > 0 else None)
    gains = (exposure_gains(ct, exposure_stops, rngs["exposure"]) if exposure_stops > 0
             else None)
    return ct, render_camera(renderer, track(ct), progress, samples=samples, gains=gains)


# --------------------------------------------------------------------------- files

def _savemat(path: Path, data: dict) -> None:
    """``scipy.io.savemat`` (MATLAB v5, uncompressed) via a temporary file, so an
    interrupted write never leaves a truncated ``.mat`` under the final name."""
    import scipy.io

    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.name + ".partial")
    try:
        with open(tmp, "wb") as fh:
            scipy.io.savemat(fh, data, do_compression=False, oned_as="row")
        os.replace(tmp, path)
    finally:
        if tmp.exists():
            tmp.unlink()


def write_camera(path: str | Path, ts: NDArray, cam: NDArray[np.uint8]) -> Path:
    """``camN.mat``: ``cam`` uint8 H×W×3×K, ``ts`` 1×K."""
    path = Path(path)
    _savemat(path, {"cam": cam, "ts": np.asarray(ts, np.float64).reshape(1, -1)})
    return path


def write_texture(root: str | Path, texture: NDArray[np.uint8]) -> Path:
    """``ROOT/texture.png``; refuses to replace a different texture already there (all
    the sets under one root see the same world)."""
    from .texture import load_texture, save_texture

    path = Path(root) / "texture.png"
    if path.is_file():
        try:
            old = load_texture(path)
        except UkfOrientationError:
            old = None
        if old is not None and old.shape == texture.shape and np.array_equal(old, texture):
            return path
        raise SimulationError(
            f"{path} already holds a different texture (the sets under one root share one "
            f"world): write into another root, or pass --texture {path}")
    path.parent.mkdir(parents=True, exist_ok=True)
    save_texture(path, texture)
    return path


def _truth(root: Path, number: int, summary: dict, calibration: Calibration | None) -> list[Path]:
    d = root / "truth"
    d.mkdir(parents=True, exist_ok=True)
    out = []
    js = d / f"sim{number}.json"
    js.write_text(json.dumps(summary, indent=2, default=float) + "\n")
    out.append(js)
    if calibration is not None:
        cal = d / f"calib{number}.yaml"
        calibration.save(cal)
        out.append(cal)
    return out


def write_set(root: str | Path, number: int, sim: SimulatedSet,
              progress: ProgressFn | None = None) -> list[Path]:
    """Write ``sim`` as set ``number`` under ``root`` (ESE650 layout) plus ``texture.png``
    and ``truth/simN.json`` + ``truth/calibN.yaml`` (the true calibration). The camera
    file, the largest, is written last."""
    root = Path(root)
    say = progress or (lambda _msg: None)
    paths = []
    if sim.texture is not None and sim.cam is not None:
        paths.append(write_texture(root, sim.texture))
    p = root / "imu" / f"imuRaw{number}.mat"
    _savemat(p, {"vals": sim.vals, "ts": sim.imu_ts.reshape(1, -1)})
    paths.append(p)
    p = root / "vicon" / f"viconRot{number}.mat"
    _savemat(p, {"rots": np.ascontiguousarray(np.moveaxis(sim.vicon_rots, 0, 2)),
                 "ts": sim.vicon_ts.reshape(1, -1)})
    paths.append(p)
    stale = root / "cam" / f"cam{number}.mat"
    if sim.cam is not None:
        say(f"writing {stale} ({sim.cam.nbytes / 1e6:.0f} MB)")
        paths.append(write_camera(stale, sim.cam_ts, sim.cam))
    elif stale.is_file():
        stale.unlink()                       # an older simulation's frames would not match
    paths += _truth(root, number, sim.summary(), sim.calibration)
    return paths


_VICON_RE = re.compile(r"viconRot(\d+)\.mat$")


def set_number_of(path: str | Path) -> int | None:
    """The set number in a ``viconRotN.mat`` file name, or None."""
    m = _VICON_RE.search(Path(path).name)
    return int(m.group(1)) if m else None


def write_camera_only(root: str | Path, number: int, vicon_path: str | Path,
                      texture: NDArray[np.uint8], *, fps: float = 15.0, seed: int = 0,
                      blur: float = 0.0, exposure_stops: float = 0.0,
                      progress: ProgressFn | None = None) -> list[Path]:
    """Give a real recording a camera stream: ``root/cam/camN.mat`` rendered from its
    Vicon track, with copies of its ``imuRawN.mat`` (when found next to it, in
    ``../imu/``) and ``viconRotN.mat`` under ``root`` so that ``root`` is a complete set
    (``run``, ``stitch``). ``root`` must not be the recording's own data root. ``blur``
    and ``exposure_stops``: see :func:`camera_for_recording`."""
    root = Path(root)
    vicon_path = Path(vicon_path)
    src_root = vicon_path.resolve().parent.parent
    if root.resolve() == src_root:
        raise SimulationError(
            f"{root}: is the recording's own data root; write the camera into a new root")
    imu_path = src_root / "imu" / f"imuRaw{number}.mat"
    have_imu = imu_path.is_file()
    if not have_imu and progress is not None:
        progress(f"note: no {imu_path}; the camera covers the Vicon span only")
    ts, cam = camera_for_recording(vicon_path, texture, imu_path=imu_path if have_imu else None,
                                   fps=fps, seed=seed, blur=blur, exposure_stops=exposure_stops,
                                   progress=progress)
    paths = [write_texture(root, texture)]
    for src, sub, name in ((imu_path, "imu", f"imuRaw{number}.mat"),
                           (vicon_path, "vicon", f"viconRot{number}.mat")):
        if src.is_file():
            dst = root / sub / name
            dst.parent.mkdir(parents=True, exist_ok=True)
            shutil.copyfile(src, dst)
            paths.append(dst)
    paths.append(write_camera(root / "cam" / f"cam{number}.mat", ts, cam))
    summary = {"camera_only": True, "vicon": str(vicon_path), "imu": str(imu_path) if have_imu else None,
               "seed": seed, "fps": fps, "camera_frames": int(ts.size),
               "camera_span": [float(ts[0]), float(ts[-1])],
               "camera": {"width": cam.shape[1], "height": cam.shape[0], "fov_deg": 60.0,
                          "looks_along": "body +x",
                          "parallax": "ignored (scene at infinity, pure rotation)"}}
    summary["camera"].update(_exposure_summary(blur, exposure_stops, None))
    paths += _truth(root, number, summary, None)
    return paths
