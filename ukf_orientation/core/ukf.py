"""Streaming orientation filter: one IMU sample at a time, dt from the stamps.

:class:`OrientationUKF` wraps the step of :mod:`ukf_reference` (readable numpy) or of
:mod:`ukf_kernel` (the same arithmetic compiled with numba, the default when numba is
installed) and adds what a stream needs: initialisation from the first accelerometer
sample, rejection of non-finite samples and of steps with ``dt <= 0``, integration of long
gaps as ``max_dt`` with the covariance inflated for the whole gap, and a health guard that
resets the filter if its covariance ever stops being finite and positive definite.

Orientation: body→world, scalar-first ``(w, x, y, z)``. Inputs: specific force in m/s² and
angular velocity in rad/s, both in the body frame (x forward, y left, z up).
"""
from __future__ import annotations

import math
from dataclasses import dataclass, replace
from enum import Enum

import numpy as np
from numpy.typing import NDArray

from . import quaternion as quat
from . import ukf_reference
from .ukf_params import N_STATE, FilterParams

__all__ = ["OrientationUKF", "StepResult", "FilterCounters", "estimate", "healthy", "initial_attitude",
           "kernel_available", "params_for"]


class StepResult(Enum):
    """What :meth:`OrientationUKF.update` did with a sample."""

    UPDATED = "updated"
    INITIALIZED = "initialized"
    REJECTED_NONFINITE = "rejected_nonfinite"
    REJECTED_DT = "rejected_dt"          # dt <= 0 (a repeated or older stamp)
    GAP = "gap"                          # dt > max_dt: integrated as max_dt, P inflated
    RESET = "reset"                      # the health guard re-initialised the filter


def params_for(params: FilterParams, calibration) -> FilterParams:
    """``params`` adjusted to what a calibration knows: a calibration that states its gyro
    scale uncertainty (``gyro_scale_std``, e.g. a motion-capture fit) sets the initial
    uncertainty of the filter's gyro-scale-error state."""
    sd = getattr(calibration, "gyro_scale_std", None)
    return params if sd is None else replace(params, initial_scale_std=float(sd))


def kernel_available() -> bool:
    """True when the numba kernel can be used."""
    try:
        from . import ukf_kernel  # noqa: F401
    except ImportError:
        return False
    return True


def initial_attitude(accel: NDArray[np.float64]) -> NDArray[np.float64]:
    """Body→world quaternion with zero yaw whose gravity direction matches ``accel``."""
    a = np.asarray(accel, dtype=np.float64)
    n = np.linalg.norm(a)
    if not np.isfinite(n) or n < 1e-9:
        return quat.identity()
    u = a / n
    roll = math.atan2(u[1], u[2])
    pitch = math.atan2(-u[0], math.hypot(u[1], u[2]))
    return quat.from_euler([roll, pitch, 0.0])


@dataclass
class FilterCounters:
    updates: int = 0
    rejected_nonfinite: int = 0
    rejected_dt: int = 0
    gaps: int = 0
    resets: int = 0
    gyro_missing: int = 0


class OrientationUKF:
    """The streaming quaternion UKF (see :mod:`ukf_reference` for the algorithm).

    ``use_kernel`` picks the numba kernel (default when numba is installed) or the
    readable numpy reference; both give the same numbers.
    """

    _CODES = (StepResult.UPDATED, StepResult.INITIALIZED, StepResult.REJECTED_NONFINITE,
              StepResult.REJECTED_DT, StepResult.GAP, StepResult.RESET)

    def __init__(self, params: FilterParams | None = None, *, use_kernel: bool | None = None):
        self.params = params or FilterParams()
        if use_kernel is None:
            use_kernel = kernel_available()
        self.use_kernel = bool(use_kernel)
        p = self.params
        self._P0 = np.diag(np.concatenate([
            np.full(3, p.initial_attitude_std ** 2),
            np.full(3, p.initial_rate_std ** 2),
            np.full(3, p.initial_bias_std ** 2),
            np.full(3, p.initial_scale_std ** 2),
        ]))
        # Variance added per second of a gap beyond max_dt (the process noise densities).
        self._gap_q = ukf_reference.process_noise(p, 1.0)
        if self.use_kernel:
            from . import ukf_kernel
            self._kernel_update = ukf_kernel.update
            self._pvec = ukf_kernel.pack_params(p)
        self.counters = FilterCounters()
        self.q = quat.identity()
        self.x = np.zeros(N_STATE - 3)
        self.P = self._P0.copy()
        self._meta = np.zeros(2)          # [initialised, last stamp]
        self._buf_a = np.zeros(3)
        self._buf_g = np.zeros(3)

    # ---- state ------------------------------------------------------------------------
    def reset(self) -> None:
        """Forget everything; the next sample initialises the filter."""
        self.q[:] = quat.identity()
        self.x[:] = 0.0
        self.P[:] = self._P0
        self._meta[:] = 0.0

    @property
    def initialized(self) -> bool:
        return bool(self._meta[0])

    @property
    def stamp(self) -> float | None:
        """Stamp (s) of the last sample used, or None before the first."""
        return float(self._meta[1]) if self._meta[0] else None

    @property
    def rate(self) -> NDArray[np.float64]:
        """Estimated body angular velocity, rad/s."""
        return self.x[0:3].copy()

    @property
    def gyro_bias(self) -> NDArray[np.float64]:
        """Estimated gyro bias, rad/s, body axes (on top of the calibration's)."""
        return self.x[3:6].copy()

    @property
    def gyro_scale_error(self) -> NDArray[np.float64]:
        """Estimated gyro scale error (gyro = (1 + s)·ω + b), body axes."""
        return self.x[6:9].copy()

    def orientation_covariance(self) -> NDArray[np.float64]:
        """3×3 covariance (rad²) of the orientation error as a rotation vector about the
        fixed world axes (``q_true ≈ exp(e) ⊗ q``), as ``sensor_msgs/Imu`` carries it."""
        # quat.to_matrix written out for one quaternion: this runs once per message in the
        # ukf node, where the vectorised version costs ~25 µs.
        w, x, y, z = self.q.tolist()
        R = np.array([
            [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
            [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
            [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
        ])
        return R @ self.P[:3, :3] @ R.T

    def with_params(self, params: FilterParams) -> "OrientationUKF":
        """A filter with new ``params`` that continues from this one's state (orientation,
        rate, bias, scale, covariance, last stamp and counters). The initial-uncertainty
        parameters take effect at the next reset."""
        new = OrientationUKF(params, use_kernel=self.use_kernel)
        new.q[:] = self.q
        new.x[:] = self.x
        new.P[:] = self.P
        new._meta[:] = self._meta
        new.counters = self.counters
        return new

    # ---- stream -----------------------------------------------------------------------
    def update(self, stamp: float, accel, gyro, gyro_valid: bool = True) -> StepResult:
        """Feed one sample taken at ``stamp`` seconds (accel m/s², gyro rad/s, body frame);
        returns what was done with it. ``gyro_valid=False`` marks the gyro as missing
        (e.g. frozen); its values are then ignored."""
        if self.use_kernel:
            a = self._buf_a
            g = self._buf_g
            a[0], a[1], a[2] = accel[0], accel[1], accel[2]
            if gyro_valid:
                g[0], g[1], g[2] = gyro[0], gyro[1], gyro[2]
            code = self._kernel_update(self.q, self.x, self.P, self._meta, float(stamp), a, g,
                                       bool(gyro_valid), self._pvec, self._P0, self._gap_q)
            result = self._CODES[code]
        else:
            result = self._update_reference(float(stamp), np.asarray(accel, dtype=np.float64),
                                            np.asarray(gyro, dtype=np.float64), bool(gyro_valid))
        self._count(result, gyro_valid)
        return result

    def _count(self, result: StepResult, gyro_valid: bool) -> None:
        c = self.counters
        if result is StepResult.UPDATED or result is StepResult.GAP:
            c.updates += 1
            if not gyro_valid:
                c.gyro_missing += 1
            if result is StepResult.GAP:
                c.gaps += 1
        elif result is StepResult.REJECTED_DT:
            c.rejected_dt += 1
        elif result is StepResult.REJECTED_NONFINITE:
            c.rejected_nonfinite += 1
        elif result is StepResult.RESET:
            c.resets += 1

    def _initialize(self, a, g, gyro_valid: bool) -> None:
        self.q[:] = initial_attitude(a)
        self.x[:] = 0.0
        if gyro_valid:
            self.x[0:3] = g
        self.P[:] = self._P0

    def _update_reference(self, stamp: float, a, g, gyro_valid: bool) -> StepResult:
        """The same logic as ``ukf_kernel.update``, in numpy."""
        if not (math.isfinite(stamp) and np.isfinite(a).all()):
            return StepResult.REJECTED_NONFINITE
        if gyro_valid and not np.isfinite(g).all():
            return StepResult.REJECTED_NONFINITE
        if not self._meta[0]:
            self._initialize(a, g, gyro_valid)
            self._meta[:] = (1.0, stamp)
            return StepResult.INITIALIZED
        dt = stamp - self._meta[1]
        if not dt > 0.0:
            return StepResult.REJECTED_DT
        if not healthy(self.q, self.x, self.P, definite=False):
            # Damaged from outside (every step's own result is checked below).
            self._initialize(a, g, gyro_valid)
            self._meta[1] = stamp
            return StepResult.RESET
        result = StepResult.UPDATED
        p = self.params
        if dt > p.max_dt:
            # Integrate the gap as max_dt but let the covariance grow as for the whole gap.
            self.P[np.diag_indices(N_STATE)] += self._gap_q * (dt - p.max_dt)
            self.P[3:6, 3:6] += np.eye(3) * p.initial_rate_std ** 2
            dt = p.max_dt
            result = StepResult.GAP
        self._meta[1] = stamp
        if not gyro_valid:
            g = np.zeros(3)
        try:
            q, x, P = ukf_reference.step(self.q, self.x, self.P, dt, a, g, gyro_valid, p)
            ok = True
        except np.linalg.LinAlgError:
            ok = False
        if ok:
            self.q[:], self.x[:], self.P[:] = q, x, P
        if not ok or not self._healthy():
            self._initialize(a, g, gyro_valid)
            return StepResult.RESET
        return result

    def _healthy(self) -> bool:
        """Unit ``q``, finite ``x``; ``P`` finite, symmetric (1e-9 relative), positive
        definite and not absurdly large (the same test as ``ukf_kernel._healthy``)."""
        return healthy(self.q, self.x, self.P)


def healthy(q: NDArray[np.float64], x: NDArray[np.float64], P: NDArray[np.float64], *,
            definite: bool = True) -> bool:
    """True when a filter state is usable: ``q`` unit (to 1e-6), ``x`` finite, ``P``
    finite, symmetric (to 1e-9 relative) with every variance in (0, 1e6) and (with
    ``definite``) positive definite (Cholesky succeeds). The health guard of
    :class:`OrientationUKF` re-initialises the filter from the current sample (a
    :attr:`StepResult.RESET`, counted) after any step that leaves the state otherwise, and
    before a step whose input state fails the cheap part (the state was changed from
    outside)."""
    if not (np.isfinite(q).all() and np.isfinite(P).all() and np.isfinite(x).all()):
        return False
    if abs(float(q @ q) - 1.0) > 1e-6:
        return False
    d = np.diagonal(P)
    if not bool((d > 0.0).all() and d.max() < 1e6):
        return False
    if not bool((np.abs(P - P.T) <= 1e-9 * (np.abs(P) + np.abs(P.T))).all()):
        return False
    if not definite:
        return True
    try:
        np.linalg.cholesky(P)
    except np.linalg.LinAlgError:
        return False
    return True


def estimate(ts: NDArray[np.float64], accel: NDArray[np.float64], gyro: NDArray[np.float64],
             gyro_valid: NDArray[np.bool_] | None = None, params: FilterParams | None = None,
             *, use_kernel: bool | None = None, return_counters: bool = False):
    """Run the streaming filter over a whole recording; ``(N, 4)`` orientations, one per
    sample (body→world, scalar-first). Rejected samples repeat the previous estimate.
    With ``return_counters``: ``(orientations, FilterCounters)`` (gaps, rejections,
    resets)."""
    f = OrientationUKF(params, use_kernel=use_kernel)
    n = len(ts)
    if gyro_valid is None:
        gyro_valid = np.ones(n, dtype=bool)
    out = np.empty((n, 4))
    for i in range(n):
        f.update(float(ts[i]), accel[i], gyro[i], bool(gyro_valid[i]))
        out[i] = f.q
    return (out, f.counters) if return_counters else out
