"""Offline smoothing: the recording seen both ways (a two-filter, forward–backward smoother).

:func:`smooth` runs the streaming filter (:func:`~.ukf.estimate`, unchanged) forward, as
the ukf node does, then the same filter over the recording reversed in time, and fuses
the two per sample on the attitude error:

* **backward pass.** Stamps reversed and negated (so that they increase), the gyro
  negated (the body turns the other way when time runs backward), the accelerometer and
  the magnetometer as they are. The forward step ``k-1 → k`` integrates the readings of
  sample ``k``, which cover ``(t[k-1], t[k]]``; so the backward step ``k → k-1`` gets the
  same sample's gyro and accelerometer (both shifted by one sample against the stamps,
  ``accel_timing`` mirrored). Velocity and gyro bias change sign in that filter; it
  learns them itself from its own (zero) prior. Only the samples the forward pass used
  are fed (rejected ones — non-finite, stamps that did not advance — stay rejected);
  frozen gyro and missing accelerometer samples stay marked, gaps are gaps both ways.
* **start of the backward pass.** Its filter initialises on the last sample as the
  forward one does on the first, then takes the forward's final attitude as its mean —
  only the mean: its covariance is the filter's own initial one (tilt
  ``initial_tilt_std``, heading held) and its biases start at zero. So without an
  absolute heading (6-axis) the backward pass is in the forward's heading gauge, and a
  recording that ends in motion does not start it from a tilt read off one shaken
  accelerometer sample.
* **little information counted twice.** The backward estimate at the stamp of sample
  ``k`` holds the readings of samples ``k+1 .. N-1`` (those of the intervals after
  ``t[k]``), the forward one those of ``0 .. k``: disjoint. What the two share is the
  backward's starting mean (weighted as the initial prior, not with the forward's
  confidence) and the bias priors, so the fusion is the plain two-filter one. At the last
  sample nothing is after it: the smoothed estimate *is* the forward one.
* **magnetometer.** Each pass learns the field itself. Where both passes set the heading
  from the field, a pass's estimates before its first magnetometer sample (the forward's
  before the first field sample, the backward's after the last) are given an unknown
  heading (:data:`UNKNOWN_HEADING_VAR`): their heading is the filter's start, not north.
  From the forward pass's first field sample on, the heading is the forward's and only
  the tilt is smoothed: the backward pass's heading under a disturbed field was worse
  than the forward's without its covariance saying so (BROAD's magnet trials), so it is
  used only where the forward pass has no heading of its own (a magnetometer that starts
  late).
* **fusion** in the axes both covariances are in: the published ones,
  ``q_true ≈ exp(e) ⊗ q`` with ``e`` a rotation vector about the fixed world axes (rad,
  :meth:`~.ukf.OrientationUKF.orientation_covariance`): ``e = log(q_b ⊗ q_f⁻¹)``,
  ``K = C_f (C_f + C_b)⁻¹``, ``q_s = exp(K e) ⊗ q_f``, ``C_s = C_f − K C_f``.

Memory: each pass keeps one quaternion and one 3×3 covariance per sample (104 bytes), the
fusion works in blocks. Quaternions scalar-first ``(w, x, y, z)``, body→world.
"""
from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np
from numpy.typing import NDArray

from .. import quaternion as quat
from .params import FilterParams
from .ukf import OrientationUKF, _input_arrays, estimate

__all__ = ["SmoothResult", "smooth", "smooth_forward", "fuse", "used_samples"]

#: heading variance (rad²) of a pass before its first magnetometer sample in a run whose
#: heading is absolute (its heading is then its own zero, not north's)
UNKNOWN_HEADING_VAR = 1e4

#: samples fused at once (bounds the fusion's temporaries: ~0.2 kB a sample)
BLOCK = 65536


@dataclass
class SmoothResult:
    """What :func:`smooth` gives: ``q`` ``(N, 4)`` smoothed orientations (w, x, y, z,
    body→world), ``cov`` ``(N, 3, 3)`` their covariances (rad², world axes), ``q_forward``
    / ``cov_forward`` the forward (causal) pass's, ``counters`` the forward pass's
    :class:`~.ukf.FilterCounters`."""

    q: NDArray[np.float64]
    cov: NDArray[np.float64]
    q_forward: NDArray[np.float64]
    cov_forward: NDArray[np.float64]
    counters: object
    #: with ``keep_backward``: the backward pass's ``(q, cov)`` at the used samples
    backward: tuple | None = None


def used_samples(ts, accel, gyro, gyro_valid, accel_valid) -> NDArray[np.bool_]:
    """``(N,)`` the samples the filter uses (initialises on or updates with): finite
    (the sensors marked missing aside) and stamped after every usable sample before
    them — the others it rejects and repeats the previous estimate for."""
    finite = (np.isfinite(ts) & (~accel_valid | np.isfinite(accel).all(axis=1))
              & (~gyro_valid | np.isfinite(gyro).all(axis=1)))
    t = np.where(finite, ts, -np.inf)
    before = np.maximum.accumulate(np.concatenate([[-np.inf], t[:-1]]))
    return finite & (t > before)


def fuse(q_f, C_f, q_b, C_b) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Two independent estimates of the same orientations fused: ``(q, C)``. ``q_f``,
    ``q_b`` ``(M, 4)`` (w, x, y, z), ``C_f``, ``C_b`` ``(M, 3, 3)`` rad², world axes
    (``q_true ≈ exp(e) ⊗ q``)."""
    e = quat.to_rotvec(quat.multiply(q_b, quat.conjugate(q_f)))
    S = C_f + C_b
    # K = C_f S^-1  (S, C_f symmetric): K^T = S^-1 C_f
    K = np.swapaxes(np.linalg.solve(S, C_f), 1, 2)
    dq = np.einsum("mij,mj->mi", K, e)
    q = quat.normalize(quat.multiply(quat.from_rotvec(dq), q_f))
    C = C_f - K @ C_f
    C = 0.5 * (C + np.swapaxes(C, 1, 2))
    return q, C


def _backward(ts, accel, gyro_b, gv_b, av, params, use_kernel, q_end, mag, mag_ts):
    """The backward pass over the used samples (``ts`` ... in reverse order, ``gyro_b``
    already negated and shifted): ``(q, cov, counters)`` in that order reversed back (the
    forward order). Its filter starts at the last sample from the forward's final
    attitude ``q_end`` — only the mean, with the filter's own initial covariance and
    zero biases (starting from the forward's biases too measured no better on the
    simulator and would count more of the forward's information twice)."""
    f = OrientationUKF(params, use_kernel=use_kernel)
    f.update(-float(ts[0]), accel[0], gyro_b[0], bool(gv_b[0]), bool(av[0]))
    f.q[:] = q_end
    m = ts.size
    q_b = np.empty((m, 4))
    C_b = np.empty((m, 3, 3))
    q_b[0] = f.q
    C_b[0] = f.orientation_covariance()
    extra = {}
    if mag is not None:
        # A field sample stamped at an IMU stamp t[k] is in the forward estimate at k; the
        # backward one at k holds only what comes after t[k]: one ulp later in reversed
        # time, it is used at the next backward sample (turned there by the rate).
        extra = dict(mag=mag[::-1].copy(), mag_ts=np.nextafter(-mag_ts[::-1], np.inf))
    q_b[1:], C_b[1:], counters = estimate(-ts[1:], accel[1:], gyro_b[1:], gv_b[1:], None,
                                          accel_valid=av[1:], return_counters=True,
                                          covariance=True, start=f, **extra)
    return q_b[::-1], C_b[::-1].copy(), counters


def _mag_inputs(ts, mag, mag_ts) -> dict:
    """``mag`` / ``mag_ts`` as :func:`~.ukf.estimate` takes them (float64 arrays, the
    IMU's stamps when ``mag_ts`` is None), or ``{}`` without a magnetometer."""
    if mag is None:
        return {}
    mts = ts if mag_ts is None else np.ascontiguousarray(mag_ts, dtype=np.float64)
    return dict(mag=np.ascontiguousarray(mag, dtype=np.float64).reshape(-1, 3), mag_ts=mts)


def smooth(ts, accel, gyro, gyro_valid=None, params: FilterParams | None = None, *,
           accel_valid=None, mag=None, mag_ts=None,
           use_kernel: bool | None = None, keep_backward: bool = False) -> SmoothResult:
    """The smoothed orientations of one recording (one part between stamp resets): see
    the module. Arguments as :func:`~.ukf.estimate` (stamps s, accel m/s², gyro rad/s,
    body frame; ``mag`` ``(M, 3)`` T at ``mag_ts`` s)."""
    n, ts, accel, gyro, gv, av = _input_arrays(ts, accel, gyro, gyro_valid, accel_valid)
    extra = _mag_inputs(ts, mag, mag_ts)
    fwd = OrientationUKF(params, use_kernel=use_kernel)
    q_f, C_f, counters = estimate(ts, accel, gyro, gv, accel_valid=av, return_counters=True,
                                  covariance=True, start=fwd, **extra)
    return smooth_forward(ts, accel, gyro, gv, params, q_f, C_f, counters, accel_valid=av,
                          use_kernel=use_kernel, keep_backward=keep_backward, **extra)


def smooth_forward(ts, accel, gyro, gyro_valid, params: FilterParams | None, q_f, C_f,
                   counters, *, accel_valid=None, mag=None, mag_ts=None,
                   use_kernel: bool | None = None,
                   keep_backward: bool = False) -> SmoothResult:
    """:func:`smooth` given the forward pass's estimate ``q_f`` ``(N, 4)`` and published
    covariances ``C_f`` ``(N, 3, 3)`` (rad², world axes) and its ``counters``: the
    backward pass (IMU and magnetometer) and the fusion. The forward pass may have fused
    more than the backward one sees (the camera: :func:`ukf_orientation.core.fusion.
    estimate_with_camera`), which then reaches the smoothed estimate through it."""
    n, ts, accel, gyro, gv, av = _input_arrays(ts, accel, gyro, gyro_valid, accel_valid)
    extra = _mag_inputs(ts, mag, mag_ts)
    C_f0 = C_f
    keep = used_samples(ts, accel, gyro, gv, av)
    idx = np.flatnonzero(keep)
    m = idx.size
    if m < 2:
        return SmoothResult(q_f.copy(), C_f.copy(), q_f, C_f0, counters)
    r = idx[::-1]
    gb = np.empty((m, 3))
    gb[0] = -gyro[r[0]]
    gb[1:] = -gyro[r[:-1]]
    gvb = np.concatenate([gv[r[:1]], gv[r[:-1]]])
    # the accelerometer shifted as the gyro: the reading of the interval (t[k], t[k+1]]
    # is accel[k+1]; its place in the interval is mirrored
    ab = np.concatenate([accel[r[:1]], accel[r[:-1]]])
    avb = np.concatenate([av[r[:1]], av[r[:-1]]])
    pb = params if params is not None else FilterParams()
    pb = replace(pb, accel_timing=1.0 - pb.accel_timing)
    q_b, C_b, bcounters = _backward(ts[r], ab, gb, gvb, avb, pb, use_kernel,
                                    q_f[idx[-1]], mag, extra.get("mag_ts"))
    del gb, gvb, ab, avb
    absolute = all(getattr(c, "mag", {}).get("aligned", 0) for c in (counters, bcounters))
    if absolute:                # before its first field sample a pass's heading is its own
        mts = extra["mag_ts"]
        t_used = ts[idx]
        C_f = C_f.copy()
        C_f[idx[t_used < mts.min()], 2, 2] += UNKNOWN_HEADING_VAR
        C_b[t_used > mts.max(), 2, 2] += UNKNOWN_HEADING_VAR
        # Once the forward pass has the field, the heading stays the forward's (the
        # backward one counts for the tilt): under a disturbed field the backward pass's
        # heading was worse than the forward's and its covariance did not say so (BROAD's
        # magnet trials 30-36: 2.2-3.3 deg total against 1.5-1.9 causal, the 9-D mean
        # 1.55 against 1.31); the backward heading is used where the forward has none.
        C_b[t_used >= mts.min(), 2, 2] += UNKNOWN_HEADING_VAR
    q_s = q_f.copy()
    C_s = C_f0.copy()
    for a in range(0, m - 1, BLOCK):
        b = min(a + BLOCK, m - 1)
        i0 = idx[a:b]
        q_s[i0], C_s[i0] = fuse(q_f[i0], C_f[i0], q_b[a:b], C_b[a:b])
    if m < n:                   # a rejected sample repeats the one before it, as forward
        last = np.maximum.accumulate(np.where(keep, np.arange(n), -1))
        rep = ~keep & (last >= 0)
        q_s[rep] = q_s[last[rep]]
        C_s[rep] = C_s[last[rep]]
    return SmoothResult(q_s, C_s, q_f, C_f0, counters,
                        (idx, q_b, C_b) if keep_backward else None)
