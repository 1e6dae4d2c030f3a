"""Streaming orientation filter: one IMU sample at a time, dt from the stamps.

:class:`OrientationUKF` wraps the step of :mod:`.reference` (readable numpy) or of
:mod:`.kernel` (the same arithmetic compiled with numba, the default when numba is
installed) and adds what a stream needs: initialisation from the first accelerometer
sample, rejection of non-finite samples and of steps with ``dt <= 0``, integration of long
gaps as ``max_dt`` with the covariance inflated for the whole gap, and a health guard that
resets the filter if its state ever stops being usable. :func:`estimate` runs a whole
recording, with the kernel in one compiled loop.

Orientation: body→world, scalar-first ``(w, x, y, z)``. Inputs: specific force in m/s² and
angular velocity in rad/s, both in the body frame (x forward, y left, z up).

Magnetometer (optional, :mod:`.magnetometer`): :meth:`OrientationUKF.update_mag` takes one
sample (tesla, body frame, REP 145) at its own stamp and rate; the heading is then
absolute, in ENU with magnetic north along world +y. Without magnetometer samples the
filter is the 6-axis one, bit for bit.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from enum import Enum

import numpy as np
from numpy.typing import NDArray

from .. import quaternion as quat
from . import magnetometer as magm
from . import reference as ref
from .params import N_STATE, FilterParams

__all__ = ["OrientationUKF", "StepResult", "MagStepResult", "FilterCounters",
           "MagFilterCounters", "estimate",
           "healthy", "initial_attitude", "kernel_available", "params_for"]


class StepResult(Enum):
    """What :meth:`OrientationUKF.update` did with a sample."""

    UPDATED = "updated"
    INITIALIZED = "initialized"
    REJECTED_NONFINITE = "rejected_nonfinite"
    REJECTED_DT = "rejected_dt"          # dt <= 0 (a repeated or older stamp)
    GAP = "gap"                          # dt > max_dt: integrated as max_dt, P inflated
    RESET = "reset"                      # the health guard re-initialised the filter


#: Result codes shared with the kernel (index = code).
CODES = (StepResult.UPDATED, StepResult.INITIALIZED, StepResult.REJECTED_NONFINITE,
         StepResult.REJECTED_DT, StepResult.GAP, StepResult.RESET)


class MagStepResult(Enum):
    """What :meth:`OrientationUKF.update_mag` did with a magnetometer sample (the codes of
    :mod:`.magnetometer`, same order)."""

    USED = "used"                        # heading update at full weight
    ALIGNED = "aligned"                  # the heading was set from the field
    WEAKENED = "weakened"                # norm or dip off the learnt field: less weight
    REJECTED = "rejected"                # a disturbed field: skipped, the gyro carries on
    STALE = "stale"                      # no IMU sample yet, or too far from the last one
    REJECTED_NONFINITE = "rejected_nonfinite"
    REJECTED_STAMP = "rejected_stamp"    # not after the previous magnetometer sample
    LEARNING = "learning"                # heading update while the field is being learnt


MAG_CODES = tuple(MagStepResult)


def params_for(params: FilterParams, calibration) -> FilterParams:
    """``params`` adjusted to what a calibration knows: a calibration that states its gyro
    scale uncertainty (``gyro_scale_std``, e.g. a motion-capture fit) sets the prior of the
    filter's gyro-scale-error state."""
    sd = getattr(calibration, "gyro_scale_std", None)
    if sd is None:
        return params
    return replace(params, gyro_scale_std=float(sd),
                   max_gyro_scale_error=max(params.max_gyro_scale_error, float(sd)))


def kernel_available() -> bool:
    """True when the numba kernel can be used."""
    try:
        from . import kernel  # noqa: F401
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
    accel_missing: int = 0


@dataclass
class MagFilterCounters(FilterCounters):
    """:class:`FilterCounters` of a run with a magnetometer (what :func:`estimate` returns
    then), with ``mag``: the magnetometer samples by what was done with them
    (:class:`MagStepResult` values)."""

    mag: dict = field(default_factory=dict)


def gap_noise(p: FilterParams) -> np.ndarray:
    """Variance added per second of a gap beyond ``max_dt`` (per error-state axis): the
    process noise with the gyro missing, and the velocity prior's diffusion."""
    q = ref.process_noise_per_second(p, gyro_valid=False)
    q[9:12] = 2.0 * p.velocity_std ** 2 / p.velocity_time
    return q


class OrientationUKF:
    """The streaming quaternion UKF (see :mod:`.reference` for the algorithm).

    ``use_kernel`` picks the numba kernel (default when numba is installed) or the
    readable numpy reference; both give the same numbers.
    """

    def __init__(self, params: FilterParams | None = None, *, use_kernel: bool | None = None):
        self.params = params or FilterParams()
        if use_kernel is None:
            use_kernel = kernel_available()
        self.use_kernel = bool(use_kernel)
        self._gap_q = gap_noise(self.params)
        if self.use_kernel:
            from . import kernel as ukf_kernel
            self._kernel_update = ukf_kernel.update
            self._pvec = ukf_kernel.pack_params(self.params)
        self.counters = FilterCounters()
        self.q = quat.identity()
        self.x = np.zeros(N_STATE - 3)
        self.P = np.eye(N_STATE)
        self.mem = np.zeros(ref.MEM_SIZE)             # carried quantities (float64)
        self.flags = np.zeros(ref.FLAG_SIZE, bool)    # initialised, at rest, coning
        self.magmem = np.zeros(magm.MAG_MEM_SIZE)     # the magnetometer's memory
        self._mpvec = magm.pack_mag_params(self.params)
        # The compiled magnetometer step with the kernel; plain Python with the reference,
        # which thus never compiles anything (the node relies on that, see kernel_loader).
        self._mag_update = (magm.mag_update if self.use_kernel
                            else magm.plain_python().mag_update)
        self._buf_m = np.zeros(3)
        self._buf_w = np.zeros(3)
        #: magnetometer samples by what was done with them (:class:`MagStepResult` values)
        self.mag_counters: dict[str, int] = {}
        self._buf_a = np.zeros(3)
        self._buf_g = np.zeros(3)

    # ---- state ------------------------------------------------------------------------
    def reset(self) -> None:
        """Forget everything; the next sample initialises the filter."""
        self.q[:] = quat.identity()
        self.x[:] = 0.0
        self.P[:] = np.eye(N_STATE)
        self.mem[:] = 0.0
        self.flags[:] = False
        self.magmem[:] = 0.0

    @property
    def initialized(self) -> bool:
        return bool(self.flags[ref.FLAG_INIT])

    @property
    def stamp(self) -> float | None:
        """Stamp (s) of the last sample used, or None before the first."""
        return float(self.mem[ref.MEM_STAMP]) if self.initialized else None

    @property
    def at_rest(self) -> bool:
        """True while the rest detector holds the body still (zero-rate updates on)."""
        return bool(self.flags[ref.FLAG_REST])

    @property
    def rate(self) -> NDArray[np.float64]:
        """Estimated body angular velocity of the last sample, rad/s."""
        return self.mem[ref.MEM_RATE:ref.MEM_RATE + 3].copy()

    @property
    def gyro_bias(self) -> NDArray[np.float64]:
        """Estimated gyro bias, rad/s, body axes (on top of the calibration's)."""
        return self.x[0:3].copy()

    @property
    def gyro_scale_error(self) -> NDArray[np.float64]:
        """Estimated gyro scale error ``s`` (ω = (1 − s)∘(gyro − b)), body axes."""
        return self.x[3:6].copy()

    @property
    def velocity(self) -> NDArray[np.float64]:
        """Estimated velocity in the world frame (m/s) — a by-product, near zero by design."""
        return self.x[6:9].copy()

    @property
    def accel_bias(self) -> NDArray[np.float64]:
        """Estimated accelerometer bias, m/s², body axes."""
        return self.x[9:12].copy()

    @property
    def mag_bias(self) -> NDArray[np.float64]:
        """Estimated hard iron (magnetometer bias), T, body axes (0 until the sphere fit
        could be used)."""
        return self.magmem[magm.MM_BIAS:magm.MM_BIAS + 3].copy()

    @property
    def mag_reference(self) -> tuple[float, float] | None:
        """The learnt field: ``(norm in T, dip in rad, positive down)``, or None before the
        first magnetometer sample was used."""
        if self.magmem[magm.MM_PHASE] == 0.0:
            return None
        return float(self.magmem[magm.MM_NORM]), float(self.magmem[magm.MM_DIP])

    @property
    def heading_absolute(self) -> bool:
        """True once the heading has been set from the magnetic field (ENU, magnetic north
        along +y) since the filter last (re)started."""
        return bool(self.magmem[magm.MM_ALIGNED])

    def heading_std(self) -> float:
        """Standard deviation (rad) of the published heading (about world z)."""
        return math.sqrt(max(float(self.orientation_covariance()[2, 2]), 0.0))

    def orientation_covariance(self) -> NDArray[np.float64]:
        """3×3 covariance (rad²) of the orientation error as a rotation vector about the
        fixed world axes (``q_true ≈ exp(e) ⊗ q``), as ``sensor_msgs/Imu`` carries it."""
        R = quat.to_matrix(self.q)           # the scalar path: once per message in the node
        C = R @ self.P[:3, :3] @ R.T
        C[2, 2] += self.mem[ref.MEM_HEADING_EXTRA]
        return C

    def with_params(self, params: FilterParams) -> "OrientationUKF":
        """A filter with new ``params`` that continues from this one's state (orientation,
        biases, scale, covariance, rest detector, last stamp and counters). The prior
        parameters take effect at the next reset."""
        new = OrientationUKF(params, use_kernel=self.use_kernel)
        new.q[:] = self.q
        new.x[:] = self.x
        new.P[:] = self.P
        new.mem[:] = self.mem
        new.flags[:] = self.flags
        new.magmem[:] = self.magmem
        new.counters = self.counters
        new.mag_counters = self.mag_counters
        return new

    def warm_up(self) -> None:
        """Load (or compile) the numba kernel now, on a throwaway filter, so that the first
        real sample is not held up by it (0.3 s from numba's cache on an idle machine,
        several seconds while other processes start; a node calls this before it
        subscribes). This filter's state is untouched."""
        if self.use_kernel:
            scratch = OrientationUKF(self.params, use_kernel=True)
            for k in range(3):
                scratch.update(0.01 * k, (0.0, 0.0, self.params.gravity), (0.0, 0.0, 0.0))

    # ---- stream -----------------------------------------------------------------------
    def update(self, stamp: float, accel, gyro, gyro_valid: bool = True,
               accel_valid: bool = True) -> StepResult:
        """Feed one sample taken at ``stamp`` seconds (accel m/s², gyro rad/s, body frame);
        returns what was done with it. ``gyro_valid=False`` / ``accel_valid=False`` mark a
        sensor as missing (e.g. the ESE650's frozen gyro); its values are then ignored."""
        if self.use_kernel:
            a = self._buf_a
            g = self._buf_g
            if accel_valid:
                a[0], a[1], a[2] = accel[0], accel[1], accel[2]
            else:
                a[:] = 0.0
            if gyro_valid:
                g[0], g[1], g[2] = gyro[0], gyro[1], gyro[2]
            else:
                g[:] = 0.0
            code = self._kernel_update(self.q, self.x, self.P, self.mem, self.flags,
                                       float(stamp), a, g,
                                       bool(gyro_valid), bool(accel_valid), self._pvec,
                                       self._gap_q)
            result = CODES[code]
        else:
            result = self._update_reference(
                float(stamp), np.asarray(accel, dtype=np.float64) if accel_valid else np.zeros(3),
                np.asarray(gyro, dtype=np.float64) if gyro_valid else np.zeros(3),
                bool(gyro_valid), bool(accel_valid))
        if result is StepResult.INITIALIZED or result is StepResult.RESET:
            self.magmem[magm.MM_ALIGNED] = 0.0       # magm.mag_on_reset, without a jit call
        self._count(result, gyro_valid, accel_valid)
        return result

    def update_mag(self, stamp: float, mag) -> MagStepResult:
        """Feed one magnetometer sample taken at ``stamp`` seconds: the field in tesla in the
        body frame (``sensor_msgs/MagneticField``). It is used against the filter's state
        at its last IMU sample, turned into the body there with the last rate when the two
        stamps differ (by at most ``mag_max_age``), so the magnetometer may come at its own
        rate, before or after the IMU sample of the same time. Returns what was done with
        it (see :mod:`.magnetometer`)."""
        m = self._buf_m
        m[0], m[1], m[2] = mag[0], mag[1], mag[2]
        w = self._buf_w
        w[:] = self.mem[ref.MEM_RATE:ref.MEM_RATE + 3]
        code = self._mag_update(self.q, self.x, self.P, self.mem, self.magmem,
                               self.flags, float(self.mem[ref.MEM_STAMP]),
                               w, float(stamp), m, ref.MEM_HEADING_EXTRA, self._mpvec)
        result = MAG_CODES[code]
        self.mag_counters[result.value] = self.mag_counters.get(result.value, 0) + 1
        return result

    def _count(self, result: StepResult, gyro_valid: bool, accel_valid: bool) -> None:
        c = self.counters
        if result is StepResult.UPDATED or result is StepResult.GAP:
            c.updates += 1
            c.gyro_missing += not gyro_valid
            c.accel_missing += not accel_valid
            if result is StepResult.GAP:
                c.gaps += 1
        elif result is StepResult.REJECTED_DT:
            c.rejected_dt += 1
        elif result is StepResult.REJECTED_NONFINITE:
            c.rejected_nonfinite += 1
        elif result is StepResult.RESET:
            c.resets += 1

    def _update_reference(self, stamp: float, a, g, gyro_valid: bool,
                          accel_valid: bool) -> StepResult:
        """The same logic as ``ukf_kernel.update``, in numpy."""
        if not (math.isfinite(stamp) and np.isfinite(a).all() and np.isfinite(g).all()):
            return StepResult.REJECTED_NONFINITE
        p = self.params
        if accel_valid and not float(a @ a) > 0.0:
            accel_valid = False
        if not self.flags[ref.FLAG_INIT]:
            ref.initialize(self.q, self.x, self.P, self.mem, self.flags, a, g, gyro_valid,
                           accel_valid, p)
            self.mem[ref.MEM_STAMP] = stamp
            return StepResult.INITIALIZED
        dt = stamp - self.mem[ref.MEM_STAMP]
        if not dt > 0.0:
            return StepResult.REJECTED_DT
        if not healthy(self.q, self.x, self.P, definite=False):
            # Damaged from outside (every step's own result is checked below).
            return self._reinitialize(stamp, a, g, gyro_valid, accel_valid)
        result = StepResult.UPDATED
        if dt > p.max_dt:
            # Integrate the gap as max_dt but let the covariance grow as for the whole gap.
            self.P[np.diag_indices(N_STATE)] += self._gap_q * (dt - p.max_dt)
            dt = p.max_dt
            result = StepResult.GAP
        self.mem[ref.MEM_STAMP] = stamp
        state = (self.q.copy(), self.x.copy(), self.P.copy(), self.mem.copy(),
                 self.flags.copy())
        try:
            ref.step(self.q, self.x, self.P, self.mem, self.flags, dt, a, g, gyro_valid,
                     accel_valid, p)
            ok = healthy(self.q, self.x, self.P)
        except np.linalg.LinAlgError:
            ok = False
        if not ok:
            self.q[:], self.x[:], self.P[:], self.mem[:], self.flags[:] = state
            return self._reinitialize(stamp, a, g, gyro_valid, accel_valid)
        return result

    def _reinitialize(self, stamp, a, g, gyro_valid, accel_valid) -> StepResult:
        ref.initialize(self.q, self.x, self.P, self.mem, self.flags, a, g, gyro_valid,
                       accel_valid, self.params)
        self.mem[ref.MEM_STAMP] = stamp
        return StepResult.RESET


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
             *, accel_valid: NDArray[np.bool_] | None = None, use_kernel: bool | None = None,
             return_counters: bool = False, covariance: bool = False,
             mag: NDArray[np.float64] | None = None, mag_ts: NDArray[np.float64] | None = None,
             start: "OrientationUKF | None" = None):
    """Run the streaming filter over a whole recording; ``(N, 4)`` orientations, one per
    sample (body→world, scalar-first). Rejected samples repeat the previous estimate.

    With the kernel the whole loop runs compiled (no Python call per sample). With
    ``covariance`` also the ``(N, 3, 3)`` published orientation covariances (world axes);
    with ``return_counters`` also the :class:`FilterCounters`: the return value is then a
    tuple ``(orientations[, covariances][, counters])``.

    ``mag`` ``(M, 3)``: magnetometer samples, tesla, body frame, at ``mag_ts`` ``(M,)``
    seconds (non-decreasing; default: the IMU's stamps, ``M = N``). After IMU sample ``i``
    the magnetometer samples stamped up to ``ts[i]`` are used (:meth:`OrientationUKF.
    update_mag`), so ``orientations[i]`` includes them. Without ``mag`` this is the
    6-axis filter, bit for bit.

    ``start``: a filter to continue (its state is changed in place; ``params`` and
    ``use_kernel`` are then its own), e.g. one started from a given state (the smoother's
    backward pass, :mod:`.smoother`); default a fresh one."""
    if mag is not None:
        return _estimate_with_mag(ts, accel, gyro, gyro_valid, params, accel_valid,
                                  use_kernel, return_counters, covariance, mag, mag_ts,
                                  start)
    n, ts, accel, gyro, gv, av = _input_arrays(ts, accel, gyro, gyro_valid, accel_valid)
    f = OrientationUKF(params, use_kernel=use_kernel) if start is None else start
    out = np.empty((n, 4))
    cov = np.empty((n, 3, 3)) if covariance else np.empty((0, 3, 3))
    if f.use_kernel:
        from . import kernel as ukf_kernel
        codes = np.empty(n, dtype=np.int8)
        ukf_kernel.run(f.q, f.x, f.P, f.mem, f.flags, ts, accel, gyro, gv, av, f._pvec, f._gap_q,
                       out, codes, cov, covariance)
        for i, k in zip(*np.unique(codes, return_counts=True)):
            result = CODES[int(i)]
            c = f.counters
            if result in (StepResult.UPDATED, StepResult.GAP):
                c.updates += int(k)
            if result is StepResult.GAP:
                c.gaps += int(k)
            elif result is StepResult.REJECTED_DT:
                c.rejected_dt += int(k)
            elif result is StepResult.REJECTED_NONFINITE:
                c.rejected_nonfinite += int(k)
            elif result is StepResult.RESET:
                c.resets += int(k)
        used = (codes == 0) | (codes == 4)
        f.counters.gyro_missing = int((used & ~gv).sum())
        f.counters.accel_missing = int((used & ~av).sum())
    else:
        for i in range(n):
            f.update(float(ts[i]), accel[i], gyro[i], bool(gv[i]), bool(av[i]))
            out[i] = f.q
            if covariance:
                cov[i] = f.orientation_covariance()
    return _returned(out, cov if covariance else None,
                     f.counters if return_counters else None)


def _returned(out, cov, counters):
    """What :func:`estimate` returns: ``out``, then ``cov`` and ``counters`` where asked
    for (not None); a lone array when neither is."""
    result = (out,) + tuple(r for r in (cov, counters) if r is not None)
    return result[0] if len(result) == 1 else result


def _input_arrays(ts, accel, gyro, gyro_valid, accel_valid):
    """:func:`estimate`'s inputs as the contiguous float64 / bool arrays the compiled loops
    take (validity flags all True where not given): ``(n, ts, accel, gyro, gv, av)``."""
    n = len(ts)
    ts = np.ascontiguousarray(ts, dtype=np.float64)
    accel = np.ascontiguousarray(accel, dtype=np.float64).reshape(n, 3)
    gyro = np.ascontiguousarray(gyro, dtype=np.float64).reshape(n, 3)
    gv = (np.ones(n, dtype=np.bool_) if gyro_valid is None
          else np.ascontiguousarray(gyro_valid, dtype=np.bool_))
    av = (np.ones(n, dtype=np.bool_) if accel_valid is None
          else np.ascontiguousarray(accel_valid, dtype=np.bool_))
    return n, ts, accel, gyro, gv, av


def _estimate_with_mag(ts, accel, gyro, gyro_valid, params, accel_valid, use_kernel,
                       return_counters, covariance, mag, mag_ts, start=None):
    """:func:`estimate` with magnetometer samples (see there)."""
    n, ts, accel, gyro, gv, av = _input_arrays(ts, accel, gyro, gyro_valid, accel_valid)
    mag = np.ascontiguousarray(mag, dtype=np.float64)
    if mag.ndim != 2 or mag.shape[1] != 3:
        raise ValueError(f"mag must be (M, 3) tesla, got shape {mag.shape}")
    mts = ts if mag_ts is None else np.ascontiguousarray(mag_ts, dtype=np.float64)
    if mts.shape != (mag.shape[0],):
        raise ValueError(f"mag_ts must have one stamp per magnetometer sample "
                         f"({mag.shape[0]}), got shape {mts.shape}")
    if mts.size > 1 and not bool(np.all(np.diff(mts) >= 0)):
        raise ValueError("mag_ts must be non-decreasing")
    f = OrientationUKF(params, use_kernel=use_kernel) if start is None else start
    f.counters = MagFilterCounters()
    out = np.empty((n, 4))
    cov = np.empty((n, 3, 3)) if covariance else np.empty((0, 3, 3))
    mag_codes = np.empty(mts.size, dtype=np.int64)
    if f.use_kernel:
        from . import kernel_mag
        codes = np.empty(n, dtype=np.int8)
        kernel_mag.run_with_mag(f.q, f.x, f.P, f.mem, f.flags, f.magmem, ts, accel, gyro, gv,
                                av, f._pvec, f._gap_q, mts, mag, f._mpvec, out, codes,
                                mag_codes, cov, covariance)
        c = f.counters
        for code, result in enumerate(CODES):
            k = int((codes == code).sum())
            if result in (StepResult.UPDATED, StepResult.GAP):
                c.updates += k
            if result is StepResult.GAP:
                c.gaps += k
            elif result is StepResult.REJECTED_DT:
                c.rejected_dt += k
            elif result is StepResult.REJECTED_NONFINITE:
                c.rejected_nonfinite += k
            elif result is StepResult.RESET:
                c.resets += k
        used = (codes == 0) | (codes == 4)
        c.gyro_missing = int((used & ~gv).sum())
        c.accel_missing = int((used & ~av).sum())
        for code, result in enumerate(MAG_CODES):
            k = int((mag_codes == code).sum())
            if k:
                c.mag[result.value] = k
    else:
        j = 0
        for i in range(n):
            f.update(float(ts[i]), accel[i], gyro[i], bool(gv[i]), bool(av[i]))
            while j < mts.size and not mts[j] > ts[i]:
                f.update_mag(float(mts[j]), mag[j])
                j += 1
            out[i] = f.q
            if covariance:
                cov[i] = f.orientation_covariance()
        f.counters.mag = dict(f.mag_counters)
    return _returned(out, cov if covariance else None,
                     f.counters if return_counters else None)
