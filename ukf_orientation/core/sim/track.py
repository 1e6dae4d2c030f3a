"""Motion replayed from a recorded track: a :class:`~.simulate.Trajectory` built from the
orientations and positions an optical tracker (OptiTrack, Vicon) recorded, so that
:func:`~.sensors.sample_imu` can simulate an IMU on *the same motion* as a real recording.

Pure core (numpy, scipy). :func:`trajectory_from_track` takes

* ``ts`` ``(N,)`` seconds, strictly increasing (evenly spaced or not: the track is
  resampled on an even grid at its median rate);
* ``quats`` ``(N, 4)`` the tracked body's orientation, **scalar-first, body→world** (world
  z up), unit quaternions, NaN rows where the tracking was lost;
* ``positions`` ``(N, 3)`` optional, the tracked point's position in the world, metres,
  NaN rows where lost (without it the body only turns).

and returns a trajectory on ``[0, ts[-1] − ts[0]]`` (``t0 = ts[0]``) whose orientation and
position are smooth functions of time, fit for the fine grid ``sample_imu`` evaluates
(≥ 4 kHz) and differentiates (once for the rate, twice for the specific force):

**Orientation.** The valid samples, signs made continuous, are bridged across gaps by a
cubic spline through them (C² across the gap: slerp would leave a kink in the rate at
each end of it) and resampled; the quaternion components are smoothed with a Gaussian of standard
deviation ``orientation_smoothing`` seconds (the optical orientation's own noise, a few
hundredths of a degree, would be a rate noise of degrees per second once differentiated),
normalised and interpolated by a cubic spline (C²: the rate is continuous and has no kink
at the samples), normalised again where it is evaluated. Gaussian smoothing of σ keeps a
sinusoid of frequency f by ``exp(−(2π f σ)²/2)``: the default σ = 4 ms keeps 99 % of an
8 Hz rotation and halves one at 37 Hz. On BROAD's OptiTrack (285.7 Hz) 3.5–5 ms is where
the replayed rate comes closest to the real gyro (5.6–11 °/s RMS apart at 124–490 °/s:
the optical orientation's noise differentiated; 7–15 °/s without smoothing, 6–20 °/s at
10 ms, where real rotation is lost).

**Position.** The valid samples are bridged across gaps the same way, smoothed with a Gaussian
of ``position_smoothing`` seconds and interpolated by a quintic spline (C⁴: the second
derivative, the acceleration, is smooth). The optical position's noise differentiated
twice at the tracker's rate is metres per second squared (3–14 m/s² RMS on BROAD); the
default σ = 12 ms keeps the acceleration up to 11 Hz (−3 dB), where on BROAD the replayed
specific force comes closest to the real accelerometer (10–20 ms; at 30 ms, the bandwidth
of a Savitzky–Golay cubic over 0.2 s, the fast trials lose a third of their
acceleration).

**Gaps.** Lost samples before the first valid one and after the last are held at that
sample: the rig rests there (BROAD's trials start at rest, some of them with the truth
missing for the first seconds of it; that rest is kept). Gaps inside the track up to
``max_gap`` seconds are bridged (the cubic spline above); at the first longer one the track is cut
(the trajectory ends at the last valid sample before it, and its description says so).

**Mounting.** ``mounting`` (a unit quaternion, scalar-first) is the IMU's frame in the
tracked body's frame: the trajectory's orientation is ``q_track ⊗ mounting`` (body = the
IMU). A fixed rotation of a few tenths of a degree between a real IMU's axes and its
tracked body's is how a tracker's truth disagrees with the IMU it is compared with.

``rest`` is the initial rest in seconds from the start (default: detected, where the
smoothed rate first exceeds 0.2 rad/s or the speed 0.05 m/s, less 0.3 s).

Every bad input raises :class:`TrackError` with a message that says what to fix.
"""
from __future__ import annotations

import math

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .. import quaternion as quat
from ..errors import UkfOrientationError
from .simulate import Trajectory

__all__ = ["TrackError", "trajectory_from_track", "MIN_DURATION", "MIN_SAMPLES"]

#: The shortest track that can be replayed (s) and the fewest valid orientation samples.
MIN_DURATION = 1.0
MIN_SAMPLES = 20


class TrackError(UkfOrientationError):
    """A recorded track that cannot be replayed: its shape, stamps or values are wrong."""


def _lost_runs(valid: NDArray[np.bool_]) -> list[tuple[int, int]]:
    """``[(start, stop), ...]`` index ranges of the runs of ``~valid``."""
    m = np.concatenate([[0], (~valid).astype(np.int8), [0]])
    e = np.flatnonzero(np.diff(m))
    return [(int(a), int(b)) for a, b in zip(e[::2], e[1::2])]


def _first_long_gap(ts: NDArray, valid: NDArray[np.bool_], max_gap: float) -> float | None:
    """The stamp of the last valid sample before the first inner gap longer than
    ``max_gap`` seconds (from that valid sample to the next), or None."""
    for a, b in _lost_runs(valid):
        if a == 0 or b == valid.size:
            continue                       # before the first / after the last valid sample
        if ts[b] - ts[a - 1] > max_gap:
            return float(ts[a - 1])
    return None


def _check_inputs(ts, quats, positions):
    ts = np.asarray(ts, dtype=np.float64)
    if ts.ndim != 1:
        raise TrackError(f"ts must be a 1-D array of stamps in seconds, got shape {ts.shape}")
    n = ts.size
    q = np.asarray(quats, dtype=np.float64)
    if q.shape != (n, 4):
        raise TrackError(f"quats must be (N, 4) scalar-first quaternions with N = {n} (one "
                         f"per stamp), got shape {q.shape}")
    p = None
    if positions is not None:
        p = np.asarray(positions, dtype=np.float64)
        if p.shape != (n, 3):
            raise TrackError(f"positions must be (N, 3) metres with N = {n} (one per "
                             f"stamp), got shape {p.shape}; pass None for a body that only "
                             f"turns")
    if n < 2 or not np.isfinite(ts).all():
        raise TrackError(f"ts must hold at least {MIN_SAMPLES} finite stamps, got "
                         f"{n} ({int((~np.isfinite(ts)).sum())} not finite)")
    d = np.diff(ts)
    if (d <= 0).any():
        i = int(np.argmax(d <= 0))
        raise TrackError(f"ts must increase strictly: stamp {i + 1} ({ts[i + 1]!r}) does not "
                         f"come after stamp {i} ({ts[i]!r}); sort the track and drop "
                         f"repeated stamps")
    if ts[-1] - ts[0] < MIN_DURATION:
        raise TrackError(f"the track lasts {ts[-1] - ts[0]:.3g} s; a replay needs at least "
                         f"{MIN_DURATION:g} s")
    q_ok = np.isfinite(q).all(axis=1)
    if q_ok.sum() < MIN_SAMPLES:
        raise TrackError(f"only {int(q_ok.sum())} of {n} orientation samples are valid (no "
                         f"NaN); a replay needs at least {MIN_SAMPLES}")
    norm = np.linalg.norm(q[q_ok], axis=1)
    off = np.abs(norm - 1.0)
    if off.max() > 1e-3:
        i = int(np.flatnonzero(q_ok)[np.argmax(off)])
        raise TrackError(f"quats row {i} is not a unit quaternion (norm "
                         f"{norm[np.argmax(off)]:.4g}); give unit scalar-first (w, x, y, z) "
                         f"body→world quaternions, NaN rows where the tracking was lost")
    p_ok = None
    if p is not None:
        p_ok = np.isfinite(p).all(axis=1)
        if p_ok.sum() < 2:
            raise TrackError(f"only {int(p_ok.sum())} of {n} position samples are valid; "
                             f"pass positions=None for a body that only turns")
    return ts, q, q_ok, p, p_ok


def _gaussian(x: NDArray, sigma_samples: float) -> NDArray:
    """``x`` (along axis 0) through a Gaussian of ``sigma_samples``, the ends extended by
    odd reflection (``2 x[0] − x[k]``), which keeps a track that starts or ends in motion
    on its slope instead of bending it towards a held value."""
    if sigma_samples <= 0:
        return x
    from scipy.ndimage import gaussian_filter1d

    k = int(min(x.shape[0] - 1, math.ceil(5.0 * sigma_samples)))
    pad = np.concatenate([2.0 * x[:1] - x[k:0:-1], x, 2.0 * x[-1:] - x[-2:-k - 2:-1]])
    out = gaussian_filter1d(pad, sigma_samples, axis=0, mode="nearest", truncate=5.0)
    return out[k:k + x.shape[0]]


def _bridge(t: NDArray, x: NDArray, tg: NDArray) -> NDArray:
    """The valid samples ``(t, x)`` on the grid ``tg``: a cubic spline through them inside
    (C² across a gap, where slerp or a straight line would leave a kink in the rate or the
    velocity), held at the first and last valid sample outside."""
    from scipy.interpolate import CubicSpline

    if t.size < 4:
        return np.stack([np.interp(tg, t, x[:, j]) for j in range(x.shape[1])], -1)
    out = CubicSpline(t, x, axis=0)(np.clip(tg, t[0], t[-1]))
    return out


def _continuous(q: NDArray) -> NDArray:
    """The same rotations with signs chosen so that consecutive quaternions agree."""
    q = q.copy()
    flip = np.sum(q[1:] * q[:-1], axis=-1) < 0
    q[1:] *= np.cumprod(np.where(flip, -1.0, 1.0))[:, None]
    return q


def trajectory_from_track(ts: ArrayLike, quats: ArrayLike, positions: ArrayLike | None = None,
                          *, orientation_smoothing: float = 0.004,
                          position_smoothing: float = 0.012, max_gap: float = 0.5,
                          mounting: ArrayLike | None = None, time_shift: float = 0.0,
                          rest: float | None = None, description: str = "") -> Trajectory:
    """The trajectory of a recorded track (see the module text for every argument).

    ``orientation_smoothing`` and ``position_smoothing``: Gaussian standard deviations in
    seconds (0: none); ``max_gap``: the longest gap (s, from the last valid sample before it
    to the first after) that is bridged; ``mounting``: the IMU's frame in the tracked
    body's (scalar-first unit quaternion); ``time_shift``: the trajectory at ``t`` is the
    track at ``t + time_shift`` (s); ``rest``: the initial rest (s from the start)."""
    ts, q, q_ok, p, p_ok = _check_inputs(ts, quats, positions)
    for name, v in (("orientation_smoothing", orientation_smoothing),
                    ("position_smoothing", position_smoothing), ("max_gap", max_gap)):
        if not (isinstance(v, (int, float)) and math.isfinite(v) and v >= 0):
            raise TrackError(f"{name} must be a number of seconds >= 0, got {v!r}")
    if not (isinstance(time_shift, (int, float)) and math.isfinite(time_shift)
            and abs(time_shift) <= 1.0):
        raise TrackError(f"time_shift must be a number of seconds within ±1, got "
                         f"{time_shift!r}")
    m = None
    if mounting is not None:
        m = np.asarray(mounting, dtype=np.float64)
        if m.shape != (4,) or not np.isfinite(m).all() or abs(np.linalg.norm(m) - 1) > 1e-6:
            raise TrackError(f"mounting must be one unit scalar-first quaternion (4,), got "
                             f"{np.array2string(m, precision=4)}")

    # ---- the part that can be replayed: up to the first gap longer than max_gap ----
    cut = [c for c in (_first_long_gap(ts, q_ok, max_gap),
                       None if p is None else _first_long_gap(ts, p_ok, max_gap)) if c is not None]
    t_end = min(cut) if cut else float(ts[-1])
    if t_end - ts[0] < MIN_DURATION:
        raise TrackError(f"the track has a gap longer than max_gap = {max_gap:g} s at "
                         f"{t_end - ts[0]:.3g} s from its start, which leaves less than "
                         f"{MIN_DURATION:g} s to replay; raise max_gap to bridge it or pass "
                         f"the part after it")

    # ---- an even grid at the track's median rate ----
    fs = 1.0 / float(np.median(np.diff(ts)))
    tg = np.arange(0.0, t_end - ts[0] + 0.5 / fs, 1.0 / fs)
    tg = tg[tg <= t_end - ts[0] + 1e-9]
    if tg.size < 4:
        raise TrackError(f"the track gives only {tg.size} samples at its median rate "
                         f"{fs:.4g} Hz; a replay needs at least 4")
    rel = ts - ts[0]

    from scipy.interpolate import CubicSpline, make_interp_spline

    qv = _continuous(q[q_ok] / np.linalg.norm(q[q_ok], axis=1, keepdims=True))
    qg = _bridge(rel[q_ok], qv, tg)
    qg = quat.normalize(_gaussian(quat.normalize(qg), orientation_smoothing * fs))
    q_spline = CubicSpline(tg, qg, axis=0)

    p_spline = None
    if p is not None:
        pg = _gaussian(_bridge(rel[p_ok], p[p_ok], tg), position_smoothing * fs)
        p_spline = make_interp_spline(tg, pg, k=5, axis=0)

    end = float(tg[-1])

    def shifted(t: NDArray) -> NDArray:
        return np.clip(t + time_shift, 0.0, end) if time_shift else t

    def orientation(t: NDArray) -> NDArray:
        qt = quat.normalize(q_spline(shifted(t)))
        return qt if m is None else quat.multiply(qt, m)

    position = None if p_spline is None else (lambda t: p_spline(shifted(t)))

    if rest is None:
        h = 1.0 / fs
        w = np.linalg.norm(quat.to_rotvec(quat.multiply(quat.conjugate(qg[:-1]), qg[1:])),
                           axis=1) / h
        moving = w > 0.2
        if p_spline is not None:
            moving |= np.linalg.norm(np.diff(pg, axis=0), axis=1) / h > 0.05
        first = np.flatnonzero(moving)
        rest = max(0.0, float(tg[first[0]]) - 0.3) if first.size else float(tg[-1])
    elif not (isinstance(rest, (int, float)) and math.isfinite(rest) and rest >= 0):
        raise TrackError(f"rest must be a number of seconds >= 0, got {rest!r}")

    duration = float(tg[-1])
    note = description or f"replayed track, {duration:.1f} s at {fs:.4g} Hz"
    if cut:
        note += (f" (cut at {duration:.2f} s: a gap longer than max_gap = {max_gap:g} s "
                 f"follows)")
    return Trajectory(orientation, duration, position=position, rest=min(float(rest), duration),
                      t0=float(ts[0]), description=note)
