"""Fit a "factory" IMU calibration against Vicon ground truth.

This is what a user with one motion-capture session does once: record a few sets with
Vicon, fit the per-axis bias and signed scale of both sensors, save the result as YAML
(:meth:`Calibration.save`) and use it for every later recording.

Method (pure numpy; see :func:`fit_calibration_report` and :class:`FitOptions`):

Vicon rates
    ``ω_body = rotvec(q_k⁻¹ ⊗ q_{k+1}) / dt`` at the interval mid-points. The Vicon frames
    come at a steady 100 Hz but their stamps jitter by 3–5 ms (some consecutive stamps are
    15 µs apart), which makes the raw ``dt`` useless: ``dt`` comes from de-jittered stamps
    (:func:`dejitter_stamps`). The rates are linearly resampled at the IMU stamps shifted
    by the set's time offset (below).

Gyro
    Excluded: frozen-gyro samples (:meth:`Calibration.frozen_samples`), samples next to Vicon
    intervals longer than ``max_vicon_gap`` (dropped frames), the first/last
    ``edge_seconds`` of the overlap, and ADC-saturated samples. Both series get the same
    centred moving average (``smooth_seconds``); the exclusions are dilated by its
    half-width. Per body axis, ``ω = scale · counts + k_set`` by linear least squares with
    one common scale and one intercept per set (the gyro bias drifts a little from set to
    set; the filter refines it online); ``bias_set = -k_set / scale`` and the reported bias
    is the mean over the sets. The raw counts are the regressor because the
    differentiated Vicon rate is the noisier series (regressing the other way shrinks the
    slope by ~1.5 %). Vicon glitches (marker swaps: ±300 °/s for a few frames) are
    removed first: samples whose residual on any axis exceeds
    ``outlier_floor + outlier_fraction · |ω|`` (the honest residual grows with the rate),
    iterated from the base scales.

Time offset
    Per set, the shift ``δ`` in ``±max_offset`` (1 ms steps, parabolic refinement) that
    maximises the mean per-axis correlation of the smoothed gyro counts with the Vicon
    rate sampled at ``t_imu + δ``; ``δ > 0`` means the Vicon stamps are late (Vicon lags
    the IMU clock). It is applied to both fits (it is not part of the calibration).

Accelerometer
    Only quasi-static samples: smoothed Vicon ``|ω| < static_rate`` and ``| |a| - g | <
    static_accel_tolerance · g``. The truth is ``g · Rᵀ [0, 0, 1]`` (specific force of a
    body at rest: +g along world up, in body axes; ``R`` the Vicon body→world matrix
    interpolated at ``t_imu + δ``). Per axis, ``counts = a / scale + bias`` by least
    squares, common to all sets (here the Vicon truth is the precise series, so it is
    the regressor). Two passes: the second re-selects the static samples with the first
    pass's calibration. An axis that the static poses hardly excite keeps the base scale.

Scales are signed; the accelerometer's x and y scales come out negative (those axes read
reversed), as in the datasheet calibration.

Nothing here imports rclpy.
"""
from __future__ import annotations

import math
import re
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from .. import quaternion as quat
from .calibration import (
    ACCEL_ROWS, ADC_COUNTS, GRAVITY, GYRO_ROWS, Calibration, CalibrationError,
)
from .datasets import ImuRecording, ViconRecording

__all__ = [
    "FitOptions", "CalibrationFit", "SetFit", "fit_calibration", "fit_calibration_report",
    "factory_then_rest", "calibration_for", "REST_BIAS_MODES", "factory_sets",
    "vicon_body_rates", "estimate_time_offset",
    "set_label", "dejitter_stamps",
]

#: Relative 1σ uncertainty stated for fitted gyro scales. Leave-one-out fits on the six
#: ESE650 sets move the scales by a few tenths of a percent; 0.5 % leaves margin.
FACTORY_GYRO_SCALE_STD = 0.005

_AXES = ("x", "y", "z")


@dataclass(frozen=True)
class FitOptions:
    """Knobs of the fit (the defaults are the documented method)."""

    max_vicon_gap: float = 0.05        # s: Vicon intervals longer than this are excluded
    edge_seconds: float = 0.2          # s: dropped at both ends of the overlap
    smooth_seconds: float = 0.05       # s: moving-average width applied to both series
    max_offset: float = 0.05           # s: time-offset search range ±
    offset_step: float = 0.001         # s
    static_rate: float = 0.15          # rad/s: quasi-static threshold on Vicon |ω|
    static_accel_tolerance: float = 0.05   # fraction of g
    outlier_floor: float = math.radians(20.0)   # rad/s: gyro outlier threshold, plus ...
    outlier_fraction: float = 0.25              # ... this fraction of the Vicon |ω|
    outlier_iterations: int = 3
    min_gyro_samples: int = 200
    min_accel_samples: int = 50
    #: an axis whose truth spreads less than this (std, fraction of g) keeps the base scale
    min_accel_excitation: float = 0.1


@dataclass(frozen=True)
class SetFit:
    """What the fit saw of one set."""

    label: str
    time_offset: float            # s, Vicon stamp minus IMU stamp of the same instant
    offset_correlation: float     # mean per-axis correlation at that offset
    gyro_bias: tuple[float, float, float]   # this set's fitted gyro bias, counts
    gyro_samples: int
    accel_samples: int


@dataclass(frozen=True)
class CalibrationFit:
    """The fitted calibration and its diagnostics."""

    calibration: Calibration
    sets: tuple[SetFit, ...]
    #: per-axis residual RMS of the gyro fit, rad/s (after the per-set biases)
    gyro_residual_rms: tuple[float, float, float]
    #: per-axis residual RMS of the accelerometer fit, m/s²
    accel_residual_rms: tuple[float, float, float]
    #: per-axis residual RMS of the *datasheet* scales on the same samples (gyro: with the
    #: same per-set biases refitted; accel: bias refitted), for comparison
    gyro_residual_rms_datasheet: tuple[float, float, float]
    accel_residual_rms_datasheet: tuple[float, float, float]
    gyro_samples: int
    accel_samples: int
    notes: tuple[str, ...] = field(default=())


def set_label(imu: ImuRecording) -> str:
    """``'3'`` for ``.../imuRaw3.mat``, else the file stem."""
    m = re.search(r"(\d+)$", Path(imu.path).stem)
    return m.group(1) if m and Path(imu.path).stem.startswith("imuRaw") else Path(imu.path).stem


_FACTORY_RE = re.compile(r"factory \(sets ([^)]*)\)")


def factory_sets(cal: Calibration) -> list[str] | None:
    """The set labels a factory calibration was fitted on (``fitted_on``, else from its
    ``source``: a file written before ``fitted_on`` existed), or None if ``cal`` is not a
    factory calibration."""
    if cal.fitted_on:
        return [label for label, _ in cal.fitted_on]
    m = _FACTORY_RE.search(cal.source)
    if not m:
        return None
    return [s.strip() for s in m.group(1).split(",") if s.strip()]


# ---- helpers -------------------------------------------------------------------------
def _moving_average(x: NDArray, w: int) -> NDArray:
    """Centred moving average along axis 0 (odd width ``w``; edges use a shorter window)."""
    if w <= 1:
        return np.asarray(x, dtype=np.float64).copy()
    x = np.asarray(x, dtype=np.float64)
    k = np.ones(w)
    num = np.stack([np.convolve(x[:, j], k, mode="same") for j in range(x.shape[1])], 1)
    den = np.convolve(np.ones(x.shape[0]), k, mode="same")[:, None]
    return num / den


def _dilate(bad: NDArray[np.bool_], half: int) -> NDArray[np.bool_]:
    if half <= 0:
        return bad
    k = np.ones(2 * half + 1)
    return np.convolve(bad.astype(float), k, mode="same") > 0.5


def dejitter_stamps(ts: NDArray, max_gap: float = 0.05, frames: int = 11) -> NDArray:
    """Vicon stamps with their delivery jitter smoothed out.

    The Vicon frames come at a steady 100 Hz but are stamped with 3–5 ms of jitter
    (outliers over 20 ms, some consecutive stamps only 15 µs apart), so ``dt`` of
    consecutive raw stamps is useless for differentiation. Within each run of frames
    separated by gaps longer than ``max_gap`` the stamps are replaced by a centred moving
    average over up to ``frames`` frames (the window shrinks symmetrically at the run's
    ends, which keeps it unbiased for a steady rate).
    """
    t = np.asarray(ts, dtype=np.float64)
    out = t.copy()
    h = max(0, frames // 2)
    cuts = np.flatnonzero(np.diff(t) > max_gap) + 1
    for seg in np.split(np.arange(t.size), cuts):
        n = seg.size
        if n < 3 or h == 0:
            continue
        x = t[seg]
        c = np.concatenate([[0.0], np.cumsum(x - x[0])])
        k = np.arange(n)
        r = np.minimum(np.minimum(k, n - 1 - k), h)
        out[seg] = x[0] + (c[k + r + 1] - c[k - r]) / (2 * r + 1)
    # A strictly increasing result is guaranteed for sane input; keep the raw stamps
    # anywhere smoothing would break monotonicity.
    bad = np.diff(out) <= 0
    if bad.any():
        return t
    return out


def vicon_body_rates(vicon: ViconRecording, max_gap: float = 0.05,
                     dejitter_frames: int = 11) -> tuple[NDArray, NDArray, NDArray]:
    """``(t_mid, ω_body, dt_raw)`` of each Vicon interval ``k → k+1``.

    ``ω_body = rotvec(q_k⁻¹ ⊗ q_{k+1}) / dt`` (rad/s, body axes) with ``dt`` and the
    mid-point ``t_mid`` from the de-jittered stamps (:func:`dejitter_stamps`);
    ``dt_raw`` is the raw stamps' interval, for gap detection.
    """
    q = vicon.quats
    t = dejitter_stamps(vicon.ts, max_gap, dejitter_frames)
    dt = np.diff(t)
    d = quat.multiply(quat.conjugate(q[:-1]), q[1:])
    w = quat.to_rotvec(d) / dt[:, None]
    return 0.5 * (t[:-1] + t[1:]), w, np.diff(vicon.ts)


def _resample_rates(t_mid: NDArray, w: NDArray, dt: NDArray, t: NDArray,
                    max_gap: float) -> tuple[NDArray, NDArray[np.bool_]]:
    """Vicon rates linearly interpolated at ``t`` and a validity mask (inside the span and
    both neighbouring intervals no longer than ``max_gap``)."""
    out = np.stack([np.interp(t, t_mid, w[:, j]) for j in range(3)], 1)
    i = np.searchsorted(t_mid, t)
    inside = (i >= 1) & (i <= t_mid.size - 1)
    ic = np.clip(i, 1, max(1, t_mid.size - 1))
    ok = inside & (dt[ic - 1] <= max_gap) & (dt[np.minimum(ic, dt.size - 1)] <= max_gap)
    ok &= (t_mid[np.minimum(ic, t_mid.size - 1)] - t_mid[ic - 1]) <= max_gap
    return out, ok


@dataclass
class _Prepared:
    label: str
    imu: ImuRecording
    vicon: ViconRecording
    offset: float
    corr: float
    counts_s: NDArray      # smoothed raw gyro counts, body x, y, z
    rates_s: NDArray       # smoothed Vicon body rates at IMU stamps (+ offset)
    mask: NDArray          # usable gyro samples


def _gyro_series(imu: ImuRecording, vicon: ViconRecording, rates, offset: float,
                 opt: FitOptions, frozen: NDArray) -> tuple[NDArray, NDArray, NDArray]:
    t_mid, w, dt = rates
    t = imu.ts + offset
    v, ok = _resample_rates(t_mid, w, dt, t, opt.max_vicon_gap)
    c = imu.counts[:, GYRO_ROWS]
    dt_imu = float(np.median(np.diff(imu.ts)))
    width = max(1, int(round(opt.smooth_seconds / dt_imu)))
    width += 1 - width % 2
    half = width // 2
    bad = ~ok | frozen | (c <= 1).any(axis=1) | (c >= ADC_COUNTS - 1).any(axis=1)
    t0 = max(imu.ts[0], vicon.ts[0] - offset) + opt.edge_seconds
    t1 = min(imu.ts[-1], vicon.ts[-1] - offset) - opt.edge_seconds
    bad |= (imu.ts < t0) | (imu.ts > t1)
    mask = ~_dilate(bad, half)
    # Fill the excluded samples before smoothing so they cannot leak NaN/garbage (they
    # are excluded anyway, and so are their neighbours within the half-width).
    return _moving_average(c, width), _moving_average(np.where(ok[:, None], v, 0.0), width), mask


def _correlation(c: NDArray, v: NDArray, mask: NDArray) -> float:
    if mask.sum() < 10:
        return -np.inf
    cs, vs = c[mask], v[mask]
    cs = cs - cs.mean(axis=0)
    vs = vs - vs.mean(axis=0)
    num = (cs * vs).sum(axis=0)
    den = np.sqrt((cs * cs).sum(axis=0) * (vs * vs).sum(axis=0))
    r = np.where(den > 0, num / np.where(den > 0, den, 1.0), 0.0)
    return float(np.mean(np.abs(r)))


def estimate_time_offset(imu: ImuRecording, vicon: ViconRecording,
                         options: FitOptions | None = None,
                         frozen: NDArray | None = None) -> tuple[float, float]:
    """``(δ, correlation)``: Vicon stamp minus IMU stamp of the same instant, seconds."""
    opt = options or FitOptions()
    if frozen is None:
        frozen = Calibration().frozen_samples(imu.counts)
    rates = vicon_body_rates(vicon, opt.max_vicon_gap)
    n = int(round(opt.max_offset / opt.offset_step))
    offsets = np.arange(-n, n + 1) * opt.offset_step
    # The mask must not depend on the shift (or the score would compare different
    # samples): use the intersection over the whole search range.
    common = np.ones(len(imu), dtype=bool)
    series = []
    for d in offsets:
        c, v, m = _gyro_series(imu, vicon, rates, float(d), opt, frozen)
        series.append(v)
        common &= m
    scores = np.array([_correlation(c, v, common) for v in series])
    k = int(np.argmax(scores))
    best = float(offsets[k])
    if 0 < k < len(offsets) - 1 and np.isfinite(scores[k - 1:k + 2]).all():
        y0, y1, y2 = scores[k - 1:k + 2]
        den = y0 - 2 * y1 + y2
        if den < 0:
            best += float(np.clip(0.5 * (y0 - y2) / den, -0.5, 0.5)) * opt.offset_step
    return best, float(scores[k])


def _lstsq_line(x: NDArray, y: NDArray, groups: NDArray, n_groups: int):
    """``y ≈ a x + b_g`` by least squares: returns ``(a, b (n_groups,), residuals)``."""
    A = np.zeros((x.size, 1 + n_groups))
    A[:, 0] = x
    A[np.arange(x.size), 1 + groups] = 1.0
    sol, *_ = np.linalg.lstsq(A, y, rcond=None)
    return float(sol[0]), sol[1:], y - A @ sol


def _rms(x: NDArray) -> float:
    return float(np.sqrt(np.mean(np.square(x)))) if x.size else float("nan")


# ---- the fit -------------------------------------------------------------------------
def _prepare(sets: list[tuple[ImuRecording, ViconRecording]], opt: FitOptions,
             base: Calibration) -> list[_Prepared]:
    """Each set's time offset to Vicon and its smoothed gyro counts and Vicon body rates
    (rad/s) at the IMU stamps, with the mask of usable samples."""
    prepared: list[_Prepared] = []
    for imu, vicon in sets:
        label = set_label(imu)
        if len(vicon) < 10 or len(imu) < 10:
            raise CalibrationError(f"set {label}: too few samples to fit a calibration")
        frozen = base.frozen_samples(imu.counts)
        offset, corr = estimate_time_offset(imu, vicon, opt, frozen)
        c, v, m = _gyro_series(imu, vicon, vicon_body_rates(vicon, opt.max_vicon_gap), offset,
                              opt, frozen)
        if m.sum() < opt.min_gyro_samples:
            raise CalibrationError(
                f"set {label}: only {int(m.sum())} usable gyro samples overlap the Vicon "
                f"recording (need {opt.min_gyro_samples})")
        prepared.append(_Prepared(label, imu, vicon, offset, corr, c, v, m))
    return prepared


@dataclass
class _GyroFit:
    scale: list[float]             # rad/s per count, signed, body x, y, z
    bias_sets: NDArray             # counts, one row per set
    bias: NDArray                  # counts, the mean over the sets with samples
    groups: NDArray                # set index of each sample
    keep: NDArray                  # samples that are not outliers
    residual_rms: list[float]      # rad/s, with the fit
    residual_rms_datasheet: list[float]   # rad/s, with the base scales


def _fit_gyro(prepared: list[_Prepared], opt: FitOptions, base: Calibration,
              notes: list[str]) -> _GyroFit:
    """Gyro: counts = ω / scale + bias_set, common scale, per-set bias.

    The Vicon rate has rare glitches (marker swaps: ±300 °/s for a few frames while the
    gyro reads 0 °/s), which plain least squares cannot tolerate. The honest residuals grow
    with the rate (stamp jitter, interpolation), so a sample is an outlier when its
    residual on any axis exceeds ``outlier_floor + outlier_fraction·|ω|``; the fit is
    repeated without the outliers, starting from the base scales."""
    groups = np.concatenate([np.full(int(p.mask.sum()), i) for i, p in enumerate(prepared)])
    n_sets = len(prepared)
    X = np.concatenate([p.rates_s[p.mask] for p in prepared])
    Y = np.concatenate([p.counts_s[p.mask] for p in prepared])
    for j in range(3):
        if np.std(X[:, j]) < 1e-3:
            raise CalibrationError(
                f"gyro {_AXES[j]}: the sets do not rotate about this axis; cannot fit its scale")
    inv = 1.0 / np.asarray(base.gyro_scale)
    R = Y - X * inv
    for i in range(n_sets):
        R[groups == i] -= np.median(R[groups == i], axis=0)
    scale_now = np.abs(np.asarray(base.gyro_scale))
    keep = np.ones(groups.size, dtype=bool)
    for _ in range(opt.outlier_iterations + 1):
        limit = opt.outlier_floor + opt.outlier_fraction * np.abs(X)      # rad/s
        keep = (np.abs(R) * scale_now <= limit).all(axis=1)
        if keep.sum() < opt.min_gyro_samples:
            raise CalibrationError(
                f"only {int(keep.sum())} gyro samples agree with the Vicon rates "
                f"(need {opt.min_gyro_samples}); are the IMU axes those of the Vicon body?")
        g_scale, g_bias_sets = np.zeros(3), np.zeros((n_sets, 3))
        present = np.bincount(groups[keep], minlength=n_sets) > 0
        for j in range(3):
            # ω = scale·counts + k_set, i.e. bias_set = -k_set/scale. The counts are the
            # regressor: the differentiated Vicon rate is much the noisier series, and
            # noise in the regressor would shrink the slope (by ~1.5 % the other way round).
            s_j, k, _ = _lstsq_line(Y[keep, j], X[keep, j], groups[keep], n_sets)
            g_scale[j] = s_j
            g_bias_sets[:, j] = -k / s_j
        R = Y - X / g_scale - g_bias_sets[groups]
        scale_now = np.abs(g_scale)
    g_res = [_rms(R[keep, j] * abs(g_scale[j])) for j in range(3)]
    g_res_ds = []
    for j in range(3):
        r_ds = Y[keep, j] - X[keep, j] * inv[j]
        gk = groups[keep]
        for i in range(n_sets):
            r_ds[gk == i] -= r_ds[gk == i].mean() if (gk == i).any() else 0.0
        g_res_ds.append(_rms(r_ds * abs(base.gyro_scale[j])))
    g_outliers = int((~keep).sum())
    if g_outliers:
        notes.append(f"gyro: {g_outliers} of {keep.size} samples rejected as outliers "
                     f"(residual > {math.degrees(opt.outlier_floor):.0f} °/s + "
                     f"{opt.outlier_fraction:g}·|ω|: Vicon glitches)")
    return _GyroFit(scale=[float(v) for v in g_scale], bias_sets=g_bias_sets,
                    bias=g_bias_sets[present].mean(axis=0), groups=groups, keep=keep,
                    residual_rms=g_res, residual_rms_datasheet=g_res_ds)


def _static_samples(prepared: list[_Prepared], cal: Calibration, opt: FitOptions,
                    per_set: list[int]) -> tuple[NDArray, NDArray]:
    """Quasi-static samples of all sets: gravity in body axes (m/s², from Vicon) and the
    raw accelerometer counts; ``per_set`` receives each set's count."""
    xs, ys = [], []
    for i, p in enumerate(prepared):
        imu = p.imu
        t = imu.ts + p.offset
        inside = (t >= p.vicon.ts[0]) & (t <= p.vicon.ts[-1])
        _, ok = _resample_rates(*vicon_body_rates(p.vicon, opt.max_vicon_gap), t,
                                opt.max_vicon_gap)
        still = inside & ok & (np.linalg.norm(p.rates_s, axis=1) < opt.static_rate)
        acc = cal.accel(imu.counts)
        still &= np.abs(np.linalg.norm(acc, axis=1) / GRAVITY - 1.0) \
            < opt.static_accel_tolerance
        per_set[i] = int(still.sum())
        if not still.any():
            continue
        q = quat.interpolate(dejitter_stamps(p.vicon.ts, opt.max_vicon_gap), p.vicon.quats,
                        t[still])
        up = quat.rotate_inverse(q, np.array([0.0, 0.0, 1.0]))
        xs.append(GRAVITY * up)
        ys.append(imu.counts[still][:, ACCEL_ROWS])
    if not xs:
        return np.zeros((0, 3)), np.zeros((0, 3))
    return np.concatenate(xs), np.concatenate(ys)


def _fit_accel(prepared: list[_Prepared], opt: FitOptions, base: Calibration,
               a_cal: Calibration, notes: list[str]):
    """Accelerometer: counts = a / scale + bias on quasi-static samples, in two passes
    (the second finds the static samples with the first pass's calibration). Returns the
    calibration, the residual RMS with it and with the base scales (m/s²), the number of
    samples and their count per set."""
    per_set = [0] * len(prepared)
    for _pass in range(2):
        XA, YA = _static_samples(prepared, a_cal, opt, per_set)
        n_accel = int(XA.shape[0])
        if n_accel < opt.min_accel_samples:
            raise CalibrationError(
                f"only {n_accel} quasi-static samples found (need "
                f"{opt.min_accel_samples}); cannot fit the accelerometer")
        a_scale, a_bias, a_res, a_res_ds = [], [], [], []
        for j in range(3):
            x, y = XA[:, j], YA[:, j]
            if np.std(x) < opt.min_accel_excitation * GRAVITY:
                scale = base.accel_scale[j]
                bias = float(np.mean(y - x / scale))
                if _pass == 1:
                    notes.append(f"accelerometer {_AXES[j]}: too little excitation "
                                 f"(std {np.std(x) / GRAVITY:.2f} g); kept the base scale")
            else:
                a, b, _ = _lstsq_line(x, y, np.zeros(x.size, dtype=int), 1)
                scale, bias = 1.0 / a, float(b[0])
            a_scale.append(scale)
            a_bias.append(bias)
            a_res.append(_rms((y - bias) * scale - x))
            r_ds = (y - x / base.accel_scale[j])
            a_res_ds.append(_rms((r_ds - r_ds.mean()) * abs(base.accel_scale[j])))
        a_cal = replace(a_cal, accel_scale=tuple(a_scale), accel_bias=tuple(a_bias))
    return a_cal, a_res, a_res_ds, n_accel, per_set


def fit_calibration_report(sets: list[tuple[ImuRecording, ViconRecording]],
                           options: FitOptions | None = None,
                           base: Calibration | None = None) -> CalibrationFit:
    """Fit bias and signed scale of both sensors from IMU recordings with Vicon.

    ``base`` (default: datasheet) supplies the frozen-gyro signature and the starting
    point; raises :class:`CalibrationError` when the data cannot determine the fit.
    """
    opt = options or FitOptions()
    base = base or Calibration.datasheet()
    if not sets:
        raise CalibrationError("fitting a calibration needs at least one set with Vicon")
    notes: list[str] = []
    prepared = _prepare(sets, opt, base)
    gyro = _fit_gyro(prepared, opt, base, notes)
    a_cal = replace(base, gyro_bias=tuple(gyro.bias), gyro_scale=tuple(gyro.scale))
    a_cal, a_res, a_res_ds, n_accel, per_set = _fit_accel(prepared, opt, base, a_cal, notes)
    labels = [p.label for p in prepared]
    cal = replace(a_cal, gyro_scale_std=FACTORY_GYRO_SCALE_STD,
                  source=f"factory (sets {', '.join(labels)})",
                  fitted_on=tuple((p.label, p.imu.fingerprint()) for p in prepared))
    set_fits = tuple(
        SetFit(label=p.label, time_offset=p.offset, offset_correlation=p.corr,
               gyro_bias=tuple(float(v) for v in gyro.bias_sets[i]),
               gyro_samples=int(gyro.keep[gyro.groups == i].sum()),
               accel_samples=int(per_set[i]))
        for i, p in enumerate(prepared))
    return CalibrationFit(
        calibration=cal, sets=set_fits,
        gyro_residual_rms=tuple(gyro.residual_rms), accel_residual_rms=tuple(a_res),
        gyro_residual_rms_datasheet=tuple(gyro.residual_rms_datasheet),
        accel_residual_rms_datasheet=tuple(a_res_ds),
        gyro_samples=int(gyro.keep.sum()), accel_samples=n_accel, notes=tuple(notes))


def fit_calibration(sets: list[tuple[ImuRecording, ViconRecording]]) -> Calibration:
    """The factory calibration fitted on ``sets`` (``source='factory (sets ...)'``)."""
    return fit_calibration_report(sets).calibration


#: What ``rest_bias`` may be (:func:`calibration_for`; ``--rest-bias``, the player's
#: ``rest_bias`` parameter).
REST_BIAS_MODES = ("gyro", "all", "none")


def calibration_for(cal: Calibration | None, counts: NDArray, ts: NDArray,
                    rest_bias: str = "gyro") -> Calibration:
    """The calibration used for one recording (raw ``counts``, stamps ``ts`` in s), the
    one policy of the command line and the player node.

    Without a file (``cal`` None): datasheet scales + both biases from the initial rest
    period (:meth:`Calibration.from_rest`). With one, ``rest_bias`` decides: ``"gyro"``
    re-measures the gyro bias only (:func:`factory_then_rest`), ``"all"`` the
    accelerometer bias too (assuming the body is level at rest), ``"none"`` uses ``cal``
    as it is. Raises :class:`CalibrationError` for another ``rest_bias``.
    """
    if rest_bias not in REST_BIAS_MODES:
        raise CalibrationError(f"rest_bias must be one of {', '.join(REST_BIAS_MODES)}, "
                               f"got {rest_bias!r}")
    if cal is None:
        return Calibration.from_rest(counts, ts)
    if rest_bias == "none":
        return cal
    return factory_then_rest(cal, counts, ts, accel=(rest_bias == "all"))


def factory_then_rest(cal: Calibration, counts: NDArray, ts: NDArray, *,
                      accel: bool = False) -> Calibration:
    """``cal``'s scales (and accelerometer bias) with the gyro bias re-measured over this
    recording's initial rest period.

    :meth:`Calibration.from_rest` with ``base=cal`` keeps the scales but also replaces
    the accelerometer bias by one that assumes the body is level at rest, which throws
    away a fitted accelerometer bias (and re-introduces the 0.4–1.2° rest-tilt floor).
    So only its gyro bias is taken, unless ``accel=True``. Without a rest period ``cal``'s
    own biases are kept (the ``source`` says so).
    """
    rest = Calibration.from_rest(counts, ts, base=cal)
    if rest.gyro_bias == cal.gyro_bias and rest.source.startswith(f"{cal.source} (no rest"):
        return replace(cal, source=f"{cal.source} (no rest period found: its own gyro bias)")
    if accel:
        return rest
    suffix = rest.source[len(cal.source):].replace("rest biases", "rest gyro bias")
    return replace(cal, gyro_bias=rest.gyro_bias, source=f"{cal.source}{suffix}")
