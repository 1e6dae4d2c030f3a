"""The UKF of :mod:`.reference`, compiled with numba.

Same arithmetic, written as scalar loops so numba turns it into machine code without
temporary arrays (a numpy call on a 4-vector costs about a microsecond; a whole step here
costs a few). The tests hold it equal to the reference to 1e-9 on synthetic streams.

Two algebraic shortcuts, both exact: with symmetric sigma points ``±√n·L`` (``P = L Lᵀ``),
the statistical linearisation ``cov(y, u) P⁻¹`` of the reference equals ``D L⁻¹ / (2√n)``
and its residual ``cov(y) − cov(y, u) P⁻¹ cov(u, y)`` equals ``Σ H Hᵀ / (4n)``, where
``D`` and ``H`` are the differences and sums of the outputs of each ± pair. So the kernel
needs one triangular solve where the reference solves with ``P``.

The parameters arrive packed in one float64 vector whose layout is :data:`PARAM_LAYOUT`
(:func:`pack_params`); the kernel reads them through the named index constants below.

Importing this module raises ImportError when numba is missing; :mod:`ukf` then falls
back to the reference implementation.
"""
from __future__ import annotations

import math

import numba
import numpy as np

from . import reference as ref
from .params import N_STATE, FilterParams

__all__ = ["PARAM_LAYOUT", "pack_params", "update", "run"]

#: Order of the parameters in the packed vector; the last entries are derived from them.
PARAM_LAYOUT = (
    "gravity", "gyro_noise_density", "accel_noise_density", "gyro_bias_walk",
    "gyro_scale_walk", "accel_bias_walk", "velocity_std", "velocity_time",
    "velocity_decay_time", "velocity_adapt_time", "velocity_persistent_max", "lever_arm",
    "accel_timing", "gyro_rate_noise",
    "gravity_direction_noise", "accel_norm_tolerance", "accel_rate_tolerance",
    "initial_tilt_std", "initial_gyro_bias_std", "gyro_scale_std", "max_gyro_scale_error",
    "initial_accel_bias_std", "max_accel_bias", "max_heading_std", "missing_gyro_noise",
    "missing_gyro_decay_time", "rest_min_time", "rest_gyro_threshold",
    "rest_accel_threshold", "rest_detect_time", "rest_average_time", "rest_rate_noise",
    "rest_velocity_std", "max_dt", "mean_iterations",
    # the magnetometer's (read by :mod:`.magnetometer` from its own packed vector)
    "mag_heading_noise", "mag_norm_tolerance", "mag_dip_tolerance", "mag_learn_time",
    "mag_reference_time", "mag_relearn_time", "mag_max_heading_rate", "mag_max_age",
    "initial_mag_heading_std", "mag_bias_time", "mag_bias_min_spread",
    "mag_bias_max_residual", "max_mag_bias", "mag_innovation_tolerance",
    "mag_disturbance_time",
    # derived
    "rest_velocity_density", "rest_gyro_density",
)
_DERIVED = PARAM_LAYOUT[PARAM_LAYOUT.index("rest_velocity_density"):]

# Named indices into the packed vector (compile-time constants for numba).
P_GRAVITY = PARAM_LAYOUT.index("gravity")
P_GYRO_ND = PARAM_LAYOUT.index("gyro_noise_density")
P_ACCEL_ND = PARAM_LAYOUT.index("accel_noise_density")
P_BIAS_WALK = PARAM_LAYOUT.index("gyro_bias_walk")
P_SCALE_WALK = PARAM_LAYOUT.index("gyro_scale_walk")
P_ABIAS_WALK = PARAM_LAYOUT.index("accel_bias_walk")
P_VEL_STD = PARAM_LAYOUT.index("velocity_std")
P_VEL_TIME = PARAM_LAYOUT.index("velocity_time")
P_LEVER = PARAM_LAYOUT.index("lever_arm")
P_VEL_DECAY = PARAM_LAYOUT.index("velocity_decay_time")
P_ACC_TIMING = PARAM_LAYOUT.index("accel_timing")
P_VEL_ADAPT = PARAM_LAYOUT.index("velocity_adapt_time")
P_VEL_PERSIST = PARAM_LAYOUT.index("velocity_persistent_max")
P_RATE_NOISE = PARAM_LAYOUT.index("gyro_rate_noise")
P_DIR_ND = PARAM_LAYOUT.index("gravity_direction_noise")
P_NORM_TOL = PARAM_LAYOUT.index("accel_norm_tolerance")
P_RATE_TOL = PARAM_LAYOUT.index("accel_rate_tolerance")
P_TILT0 = PARAM_LAYOUT.index("initial_tilt_std")
P_BIAS0 = PARAM_LAYOUT.index("initial_gyro_bias_std")
P_SCALE0 = PARAM_LAYOUT.index("gyro_scale_std")
P_SCALE_MAX = PARAM_LAYOUT.index("max_gyro_scale_error")
P_ABIAS0 = PARAM_LAYOUT.index("initial_accel_bias_std")
P_ABIAS_MAX = PARAM_LAYOUT.index("max_accel_bias")
P_HEAD_MAX = PARAM_LAYOUT.index("max_heading_std")
P_MISS_ND = PARAM_LAYOUT.index("missing_gyro_noise")
P_MISS_DECAY = PARAM_LAYOUT.index("missing_gyro_decay_time")
P_REST_T = PARAM_LAYOUT.index("rest_min_time")
P_REST_G = PARAM_LAYOUT.index("rest_gyro_threshold")
P_REST_A = PARAM_LAYOUT.index("rest_accel_threshold")
P_REST_FAST = PARAM_LAYOUT.index("rest_detect_time")
P_REST_SLOW = PARAM_LAYOUT.index("rest_average_time")
P_MAX_DT = PARAM_LAYOUT.index("max_dt")
P_ITERS = PARAM_LAYOUT.index("mean_iterations")
P_REST_VEL_DENS = PARAM_LAYOUT.index("rest_velocity_density")
P_REST_GYRO_DENS = PARAM_LAYOUT.index("rest_gyro_density")


def pack_params(p: FilterParams) -> np.ndarray:
    """The float64 vector of :data:`PARAM_LAYOUT` for ``p``."""
    derived = {
        "rest_velocity_density": 2.0 * p.rest_velocity_std ** 2 * p.velocity_time,
        "rest_gyro_density": (p.gyro_noise_density ** 2
                              + 2.0 * p.rest_rate_noise ** 2 * p.rest_average_time),
    }
    return np.array([float(derived[k]) if k in _DERIVED else float(getattr(p, k))
                     for k in PARAM_LAYOUT])


_jit = numba.njit(cache=True, fastmath={"contract", "reassoc", "arcp"}, nogil=True)

_N = N_STATE
_NU = 9            # sub-state of the prediction's transform: δθ, δb, δs
_NG = 6            # sub-state of the gravity-direction transform: δθ, δc
_IV = 9            # error index of the velocity
_IC = 12           # error index of the accelerometer bias

MEM_STAMP, MEM_REST_TIME, MEM_HEADING_EXTRA = ref.MEM_STAMP, ref.MEM_REST_TIME, ref.MEM_HEADING_EXTRA
FLAG_INIT, FLAG_REST, FLAG_CONING = ref.FLAG_INIT, ref.FLAG_REST, ref.FLAG_CONING
FLAG_FIELD_HEADING = ref.FLAG_FIELD_HEADING
MEM_RATE_FAST, MEM_ACCEL_FAST = ref.MEM_RATE_FAST, ref.MEM_ACCEL_FAST
MEM_GYRO_SLOW, MEM_ACCEL_SLOW = ref.MEM_GYRO_SLOW, ref.MEM_ACCEL_SLOW
MEM_RATE, MEM_INCREMENT = ref.MEM_RATE, ref.MEM_INCREMENT
MEM_VEL_VAR = ref.MEM_VEL_VAR
MEM_VEL_MEAN = ref.MEM_VEL_MEAN
UNKNOWN_TILT_STD = ref.UNKNOWN_TILT_STD


# ---------------------------------------------------------------- quaternion helpers
@_jit
def _qmul(a0, a1, a2, a3, b0, b1, b2, b3):
    return (a0 * b0 - a1 * b1 - a2 * b2 - a3 * b3,
            a0 * b1 + a1 * b0 + a2 * b3 - a3 * b2,
            a0 * b2 - a1 * b3 + a2 * b0 + a3 * b1,
            a0 * b3 + a1 * b2 - a2 * b1 + a3 * b0)


@_jit
def _qexp(r0, r1, r2):
    """exp of a rotation vector. Below 0.2 rad the Taylor series of cos(θ/2) and
    sin(θ/2)/θ, exact to double precision there, replaces the trigonometric calls (most
    calls of a step are such small rotations)."""
    t2 = r0 * r0 + r1 * r1 + r2 * r2
    if t2 < 0.04:
        h = 0.25 * t2                                        # (θ/2)²
        c = 1.0 - h * (0.5 - h * (1.0 / 24.0 - h * (1.0 / 720.0 - h * (1.0 / 40320.0
                                                                       - h / 3628800.0))))
        k = 0.5 * (1.0 - h * (1.0 / 6.0 - h * (1.0 / 120.0 - h * (1.0 / 5040.0
                                                                   - h * (1.0 / 362880.0
                                                                          - h / 39916800.0)))))
        return c, k * r0, k * r1, k * r2
    th = math.sqrt(t2)
    return math.cos(0.5 * th), math.sin(0.5 * th) / th * r0, math.sin(0.5 * th) / th * r1, \
        math.sin(0.5 * th) / th * r2


@_jit
def _qlog(w, x, y, z):
    """Rotation vector of a unit quaternion (the short way). For small rotations the
    series of atan(t)/t (t = |v|/w < 0.03, exact to double precision) replaces atan2."""
    if w < 0.0:
        w, x, y, z = -w, -x, -y, -z
    s2 = x * x + y * y + z * z
    if s2 < 9e-4 * w * w:
        t2 = s2 / (w * w)
        k = 2.0 / w * (1.0 - t2 * (1.0 / 3.0 - t2 * (1.0 / 5.0 - t2 * (1.0 / 7.0 - t2 * (
            1.0 / 9.0 - t2 * (1.0 / 11.0 - t2 / 13.0))))))
        return k * x, k * y, k * z
    s = math.sqrt(s2)
    k = 2.0 * math.atan2(s, min(w, 1.0)) / s
    return k * x, k * y, k * z


@_jit
def _up_in_body(w, x, y, z):
    """R(q)ᵀ · (0, 0, 1): the world vertical in body coordinates."""
    return 2.0 * (x * z - w * y), 2.0 * (y * z + w * x), 1.0 - 2.0 * (x * x + y * y)


@_jit
def _rotate(w, x, y, z, v0, v1, v2):
    """R(q) · v."""
    return ((1.0 - 2.0 * (y * y + z * z)) * v0 + 2.0 * (x * y - w * z) * v1
            + 2.0 * (x * z + w * y) * v2,
            2.0 * (x * y + w * z) * v0 + (1.0 - 2.0 * (x * x + z * z)) * v1
            + 2.0 * (y * z - w * x) * v2,
            2.0 * (x * z - w * y) * v0 + 2.0 * (y * z + w * x) * v1
            + (1.0 - 2.0 * (x * x + y * y)) * v2)


@_jit
def _rotmat(q, R):
    w, x, y, z = q[0], q[1], q[2], q[3]
    R[0, 0] = 1.0 - 2.0 * (y * y + z * z)
    R[0, 1] = 2.0 * (x * y - w * z)
    R[0, 2] = 2.0 * (x * z + w * y)
    R[1, 0] = 2.0 * (x * y + w * z)
    R[1, 1] = 1.0 - 2.0 * (x * x + z * z)
    R[1, 2] = 2.0 * (y * z - w * x)
    R[2, 0] = 2.0 * (x * z - w * y)
    R[2, 1] = 2.0 * (y * z + w * x)
    R[2, 2] = 1.0 - 2.0 * (x * x + y * y)


# ---------------------------------------------------------------- linear algebra
@_jit
def _cholesky(A, L, n):
    """Lower Cholesky factor of the leading n×n block of A into L (zeros above the
    diagonal: its columns are the sigma-point offsets); False if not positive definite."""
    for j in range(n):
        s = A[j, j]
        for k in range(j):
            s -= L[j, k] * L[j, k]
        if not (s > 0.0):
            return False
        d = math.sqrt(s)
        L[j, j] = d
        inv = 1.0 / d
        for i in range(j + 1, n):
            t = A[i, j]
            for k in range(j):
                t -= L[i, k] * L[j, k]
            L[i, j] = t * inv
        for i in range(j):
            L[i, j] = 0.0
    return True


@_jit
def _positive_definite(A, L, n):
    """True when the n×n block of A has a Cholesky factor (L: scratch, lower part)."""
    for j in range(n):
        s = A[j, j]
        for k in range(j):
            s -= L[j, k] * L[j, k]
        if not (s > 0.0):
            return False
        inv = 1.0 / math.sqrt(s)
        L[j, j] = s * inv
        for i in range(j + 1, n):
            t = A[i, j]
            for k in range(j):
                t -= L[i, k] * L[j, k]
            L[i, j] = t * inv
    return True


@_jit
def _inv3(S, Si):
    """Inverse of a symmetric 3×3 matrix; False if singular or not positive."""
    a, b, c = S[0, 0], S[0, 1], S[0, 2]
    d, e, f = S[1, 1], S[1, 2], S[2, 2]
    A = d * f - e * e
    B = c * e - b * f
    C = b * e - c * d
    det = a * A + b * B + c * C
    if not (det > 0.0) or not (a > 0.0):
        return False
    Si[0, 0] = A / det
    Si[0, 1] = Si[1, 0] = B / det
    Si[0, 2] = Si[2, 0] = C / det
    Si[1, 1] = (a * f - c * c) / det
    Si[1, 2] = Si[2, 1] = (b * c - a * e) / det
    Si[2, 2] = (a * d - b * b) / det
    return True


@_jit
def _symmetrize(P, n):
    for r in range(n):
        for c in range(r + 1, n):
            v = 0.5 * (P[r, c] + P[c, r])
            P[r, c] = v
            P[c, r] = v


# ---------------------------------------------------------------- start, rest
@_jit
def initialize(q, x, P, mem, flags, a, g, gyro_valid, accel_valid, prm):
    """Start from one sample: tilt from ``a`` (zero heading), zero biases (see reference)."""
    tilt = prm[P_TILT0]
    if accel_valid and (a[0] * a[0] + a[1] * a[1] + a[2] * a[2]) > 0.0:
        roll = math.atan2(a[1], a[2])
        pitch = math.atan2(-a[0], math.sqrt(a[1] * a[1] + a[2] * a[2]))
        cr, sr = math.cos(0.5 * roll), math.sin(0.5 * roll)
        cp, sp = math.cos(0.5 * pitch), math.sin(0.5 * pitch)
        q[0], q[1], q[2], q[3] = cr * cp, sr * cp, cr * sp, -sr * sp
    else:
        q[0], q[1], q[2], q[3] = 1.0, 0.0, 0.0, 0.0
        tilt = UNKNOWN_TILT_STD
    for k in range(x.shape[0]):
        x[k] = 0.0
    for r in range(_N):
        for c in range(_N):
            P[r, c] = 0.0
    u0, u1, u2 = _up_in_body(q[0], q[1], q[2], q[3])
    u = (u0, u1, u2)
    t2 = tilt * tilt
    for r in range(3):
        for c in range(3):
            P[r, c] = t2 * ((1.0 if r == c else 0.0) - u[r] * u[c]) + 1e-12 * u[r] * u[c]
    b2 = prm[P_BIAS0] ** 2
    s2 = prm[P_SCALE0] ** 2
    v2 = prm[P_VEL_STD] ** 2
    c2 = prm[P_ABIAS0] ** 2
    for i in range(3):
        P[3 + i, 3 + i] = b2
        P[6 + i, 6 + i] = s2
        P[9 + i, 9 + i] = v2
        P[12 + i, 12 + i] = c2
    for k in range(mem.shape[0]):
        mem[k] = 0.0
    for k in range(flags.shape[0]):
        flags[k] = False
    flags[FLAG_INIT] = True
    for i in range(3):
        mem[MEM_ACCEL_FAST + i] = a[i]
        mem[MEM_ACCEL_SLOW + i] = a[i]
        if gyro_valid:
            mem[MEM_GYRO_SLOW + i] = g[i]
            mem[MEM_RATE + i] = g[i]


@_jit
def _detect_rest(mem, x, P, dt, a, g, prm):
    """The rest detector of the reference (both sensors valid); True at rest."""
    if prm[P_REST_T] <= 0.0:
        mem[MEM_REST_TIME] = 0.0
        return False
    tf = prm[P_REST_FAST]
    k_fast = 1.0 - math.exp(-dt / tf)
    k_slow = 1.0 - math.exp(-dt / prm[P_REST_SLOW])
    rr = 0.0
    da = 0.0
    for i in range(3):
        v = mem[MEM_RATE_FAST + i] + k_fast * ((g[i] - x[i]) - mem[MEM_RATE_FAST + i])
        mem[MEM_RATE_FAST + i] = v
        rr += v * v
        w = mem[MEM_ACCEL_FAST + i] + k_fast * (a[i] - mem[MEM_ACCEL_FAST + i])
        mem[MEM_ACCEL_FAST + i] = w
        d = w - mem[MEM_ACCEL_SLOW + i]
        da += d * d
    bias_var = P[3, 3] + P[4, 4] + P[5, 5]
    lim_rate = (prm[P_REST_G] ** 2 + 9.0 * prm[P_GYRO_ND] ** 2 / (2.0 * tf) + 9.0 * bias_var)
    lim_acc = prm[P_REST_A] ** 2 + 9.0 * prm[P_ACCEL_ND] ** 2 / (2.0 * tf)
    if rr < lim_rate and da < lim_acc:
        for i in range(3):
            mem[MEM_GYRO_SLOW + i] += k_slow * (g[i] - mem[MEM_GYRO_SLOW + i])
            mem[MEM_ACCEL_SLOW + i] += k_slow * (a[i] - mem[MEM_ACCEL_SLOW + i])
        mem[MEM_REST_TIME] += dt
    else:
        for i in range(3):
            mem[MEM_GYRO_SLOW + i] = g[i]
            mem[MEM_ACCEL_SLOW + i] = mem[MEM_ACCEL_FAST + i]
        mem[MEM_REST_TIME] = 0.0
    return mem[MEM_REST_TIME] >= prm[P_REST_T]


# ---------------------------------------------------------------- updates
@_jit
def _linear_update(dx, P, i0, n0, n1, n2, r, r1=-1.0, r2=-1.0, keep=False, u0=0.0, u1=0.0,
                   u2=0.0):
    """Kalman update with ``z = state[i0:i0+3] + N(0, diag(r, r1, r2))`` (``r1``, ``r2``
    negative: ``r`` on every axis); ``(n0, n1, n2)`` is the innovation before ``dx`` (see
    reference). With ``keep`` the gain's attitude part along ``u`` (the world vertical in
    body axes) is removed and the covariance follows in Joseph form. False if the
    innovation covariance is singular."""
    S = np.empty((3, 3))
    for i in range(3):
        for j in range(3):
            S[i, j] = P[i0 + i, i0 + j]
    S[0, 0] += r
    S[1, 1] += r if r1 < 0.0 else r1
    S[2, 2] += r if r2 < 0.0 else r2
    Si = np.empty((3, 3))
    if not _inv3(S, Si):
        return False
    K = np.empty((_N, 3))
    for rr in range(_N):
        p0, p1, p2 = P[rr, i0], P[rr, i0 + 1], P[rr, i0 + 2]
        for j in range(3):
            K[rr, j] = p0 * Si[0, j] + p1 * Si[1, j] + p2 * Si[2, j]
    if keep:
        for j in range(3):
            t = u0 * K[0, j] + u1 * K[1, j] + u2 * K[2, j]
            K[0, j] -= t * u0
            K[1, j] -= t * u1
            K[2, j] -= t * u2
    v0 = n0 - dx[i0]
    v1 = n1 - dx[i0 + 1]
    v2 = n2 - dx[i0 + 2]
    for rr in range(_N):
        dx[rr] += K[rr, 0] * v0 + K[rr, 1] * v1 + K[rr, 2] * v2
    H = np.empty((3, _N))
    for j in range(3):
        for c in range(_N):
            H[j, c] = P[i0 + j, c]
    if keep:                             # Joseph form: P - K H - Hᵀ Kᵀ + K S Kᵀ
        KS = np.empty((_N, 3))
        for rr in range(_N):
            for j in range(3):
                KS[rr, j] = K[rr, 0] * S[0, j] + K[rr, 1] * S[1, j] + K[rr, 2] * S[2, j]
        for rr in range(_N):
            k0, k1, k2 = K[rr, 0], K[rr, 1], K[rr, 2]
            for c in range(rr, _N):
                v = (P[rr, c] - (k0 * H[0, c] + k1 * H[1, c] + k2 * H[2, c])
                     - (H[0, rr] * K[c, 0] + H[1, rr] * K[c, 1] + H[2, rr] * K[c, 2])
                     + (KS[rr, 0] * K[c, 0] + KS[rr, 1] * K[c, 1] + KS[rr, 2] * K[c, 2]))
                P[rr, c] = v
                P[c, rr] = v
        return True
    for rr in range(_N):
        k0, k1, k2 = K[rr, 0], K[rr, 1], K[rr, 2]
        for c in range(rr, _N):
            v = P[rr, c] - (k0 * H[0, c] + k1 * H[1, c] + k2 * H[2, c])
            P[rr, c] = v
            P[c, rr] = v
    return True


@_jit
def _up_sigma_points(qm, dx, L, Z):
    """World up in body axes (``Z``, one row per sigma point) for the attitude sigma
    points ``qm ⊗ exp(dx[0:3] ± √ns·L)`` of the sub-state [δθ, δc]; returns their mean."""
    ns = L.shape[0]
    sq = math.sqrt(ns)
    m = 2 * ns
    for j in range(m):
        c = j if j < ns else j - ns
        sgn = sq if j < ns else -sq
        d0, d1, d2, d3 = _qexp(dx[0] + sgn * L[0, c], dx[1] + sgn * L[1, c],
                               dx[2] + sgn * L[2, c])
        b0, b1, b2, b3 = _qmul(qm[0], qm[1], qm[2], qm[3], d0, d1, d2, d3)
        Z[j, 0], Z[j, 1], Z[j, 2] = _up_in_body(b0, b1, b2, b3)
    zm0 = zm1 = zm2 = 0.0
    for j in range(m):
        zm0 += Z[j, 0]
        zm1 += Z[j, 1]
        zm2 += Z[j, 2]
    return zm0 / m, zm1 / m, zm2 / m


@_jit
def _up_covariance(Z, zm0, zm1, zm2, r, Pzz):
    """The predicted covariance of the measured direction: the spread of ``Z`` plus the
    measurement variance ``r`` on the diagonal."""
    m = Z.shape[0]
    for i in range(3):
        for j in range(3):
            Pzz[i, j] = 0.0
    for j in range(m):
        e0, e1, e2 = Z[j, 0] - zm0, Z[j, 1] - zm1, Z[j, 2] - zm2
        Pzz[0, 0] += e0 * e0
        Pzz[0, 1] += e0 * e1
        Pzz[0, 2] += e0 * e2
        Pzz[1, 1] += e1 * e1
        Pzz[1, 2] += e1 * e2
        Pzz[2, 2] += e2 * e2
    for i in range(3):
        for j in range(i, 3):
            Pzz[i, j] /= m
            Pzz[j, i] = Pzz[i, j]
        Pzz[i, i] += r


@_jit
def _cross_covariance(P, L, Z, sub, Pxz):
    """``Pxz`` = cov(error state, direction) = P[:, sub] Pss⁻¹ Psz, with
    Pss⁻¹ Psz = L⁻ᵀ Dᵀ / (2√ns): solve Lᵀ X = Dᵀ/(2√ns), D the ± differences (3 × ns)."""
    ns = L.shape[0]
    sq = math.sqrt(ns)
    X = np.empty((ns, 3))
    for k in range(3):
        for i in range(ns - 1, -1, -1):
            t = (Z[i, k] - Z[i + ns, k]) / (2.0 * sq)
            for j in range(i + 1, ns):
                t -= L[j, i] * X[j, k]
            X[i, k] = t / L[i, i]
    for rr in range(_N):
        for k in range(3):
            t = 0.0
            for j in range(ns):
                t += P[rr, sub[j]] * X[j, k]
            Pxz[rr, k] = t


@_jit
def _gravity_update(qm, xm, dx, P, dt, a, w0, w1, w2, prm):
    """The unscented gravity-direction update of the reference (in place): the measured
    direction of the specific force against world up seen from the sigma points of
    [δθ, δc], its noise widened by the force's deviation from g and by the rate."""
    sub = (0, 1, 2, _IC, _IC + 1, _IC + 2)
    ns = _NG
    Pss = np.empty((ns, ns))
    for i in range(ns):
        for j in range(ns):
            Pss[i, j] = P[sub[i], sub[j]]
    L = np.empty((ns, ns))
    if not _cholesky(Pss, L, ns):
        return False
    Z = np.empty((2 * ns, 3))
    zm0, zm1, zm2 = _up_sigma_points(qm, dx, L, Z)
    f0 = a[0] - (xm[9] + dx[_IC])
    f1 = a[1] - (xm[10] + dx[_IC + 1])
    f2 = a[2] - (xm[11] + dx[_IC + 2])
    fn = math.sqrt(f0 * f0 + f1 * f1 + f2 * f2)
    if not (fn > 0.0):
        return True
    dev = (fn / prm[P_GRAVITY] - 1.0) / prm[P_NORM_TOL]
    rt = math.sqrt(w0 * w0 + w1 * w1 + w2 * w2) / prm[P_RATE_TOL]
    r = prm[P_DIR_ND] ** 2 / dt * (1.0 + dev * dev + rt * rt)
    Pzz = np.empty((3, 3))
    _up_covariance(Z, zm0, zm1, zm2, r, Pzz)
    Pxz = np.empty((_N, 3))
    _cross_covariance(P, L, Z, sub, Pxz)
    Si = np.empty((3, 3))
    if not _inv3(Pzz, Si):
        return False
    n0, n1, n2 = f0 / fn - zm0, f1 / fn - zm1, f2 / fn - zm2
    K = np.empty((_N, 3))
    for rr in range(_N):
        for j in range(3):
            K[rr, j] = Pxz[rr, 0] * Si[0, j] + Pxz[rr, 1] * Si[1, j] + Pxz[rr, 2] * Si[2, j]
        dx[rr] += K[rr, 0] * n0 + K[rr, 1] * n1 + K[rr, 2] * n2
    # P -= K Pzz Kᵀ = K Pxzᵀ
    for rr in range(_N):
        for c in range(_N):
            P[rr, c] -= K[rr, 0] * Pxz[c, 0] + K[rr, 1] * Pxz[c, 1] + K[rr, 2] * Pxz[c, 2]
    _symmetrize(P, _N)
    return True


@_jit
def _cap_heading(q, P, max_std):
    """In place: limit the attitude variance about the world vertical (see reference);
    returns the variance removed."""
    u0, u1, u2 = _up_in_body(q[0], q[1], q[2], q[3])
    u = (u0, u1, u2)
    var = 0.0
    for r in range(3):
        for c in range(3):
            var += u[r] * P[r, c] * u[c]
    if var <= max_std * max_std:
        return 0.0
    f = max_std / math.sqrt(var) - 1.0
    n = P.shape[0]
    for c in range(n):          # rows: T P
        s = u[0] * P[0, c] + u[1] * P[1, c] + u[2] * P[2, c]
        for r in range(3):
            P[r, c] += f * u[r] * s
    for r in range(n):          # columns: (T P) Tᵀ
        s = P[r, 0] * u[0] + P[r, 1] * u[1] + P[r, 2] * u[2]
        for c in range(3):
            P[r, c] += f * s * u[c]
    return var - max_std * max_std


# ---------------------------------------------------------------- the step, in its parts
@_jit
def _nominal_rate(mem, flags, x, dt, g, gyro_valid, prm):
    """The bias- and scale-corrected rate ω (rad/s) and the coning term of this step
    (rad); without a gyro the last rate, decaying. Updates the rate and increment memory."""
    b0, b1, b2 = x[0], x[1], x[2]
    s0, s1, s2 = x[3], x[4], x[5]
    if gyro_valid:
        w0 = (1.0 - s0) * (g[0] - b0)
        w1 = (1.0 - s1) * (g[1] - b1)
        w2 = (1.0 - s2) * (g[2] - b2)
    else:
        dec = math.exp(-dt / prm[P_MISS_DECAY])
        w0 = mem[MEM_RATE] * dec
        w1 = mem[MEM_RATE + 1] * dec
        w2 = mem[MEM_RATE + 2] * dec
    mem[MEM_RATE], mem[MEM_RATE + 1], mem[MEM_RATE + 2] = w0, w1, w2
    c0 = c1 = c2 = 0.0
    if gyro_valid and flags[FLAG_CONING]:
        i0, i1, i2 = mem[MEM_INCREMENT], mem[MEM_INCREMENT + 1], mem[MEM_INCREMENT + 2]
        r0, r1, r2 = w0 * dt, w1 * dt, w2 * dt
        c0 = (i1 * r2 - i2 * r1) / 12.0
        c1 = (i2 * r0 - i0 * r2) / 12.0
        c2 = (i0 * r1 - i1 * r0) / 12.0
    if gyro_valid:
        mem[MEM_INCREMENT], mem[MEM_INCREMENT + 1], mem[MEM_INCREMENT + 2] = w0 * dt, w1 * dt, w2 * dt
    flags[FLAG_CONING] = gyro_valid
    return w0, w1, w2, c0, c1, c2


@_jit
def _propagate_sigma_points(q, x, L, dt, a, g, gyro_valid, accel_valid, w, c, prm, qs, dv):
    """The 2·nu sigma points of u = [δθ, δb, δs] (``±√nu`` times the columns of ``L``)
    through one step: their propagated attitudes into ``qs`` (w, x, y, z) and, with an
    accelerometer, their world velocity increments into ``dv`` (m/s, gravity removed)."""
    nu = _NU
    sq = math.sqrt(nu)
    b0, b1, b2 = x[0], x[1], x[2]
    s0, s1, s2 = x[3], x[4], x[5]
    f0 = a[0] - x[9]
    f1 = a[1] - x[10]
    f2 = a[2] - x[11]
    grav = prm[P_GRAVITY]
    tau = prm[P_ACC_TIMING]
    half = tau == 0.5
    rest_t = 1.0 - tau
    scul = (dt * dt / 24.0) * max(0.0, 1.0 - 2.0 * abs(tau - 0.5))
    for j in range(2 * nu):
        col = j if j < nu else j - nu
        sgn = sq if j < nu else -sq
        if col < 3:
            d0, d1, d2, d3 = _qexp(sgn * L[0, col], sgn * L[1, col], sgn * L[2, col])
            a0, a1, a2, a3 = _qmul(q[0], q[1], q[2], q[3], d0, d1, d2, d3)
        else:                       # L is lower triangular: no attitude offset here
            a0, a1, a2, a3 = q[0], q[1], q[2], q[3]
        if gyro_valid:
            wi0 = (1.0 - s0 - sgn * L[6, col]) * (g[0] - b0 - sgn * L[3, col])
            wi1 = (1.0 - s1 - sgn * L[7, col]) * (g[1] - b1 - sgn * L[4, col])
            wi2 = (1.0 - s2 - sgn * L[8, col]) * (g[2] - b2 - sgn * L[5, col])
        else:
            wi0, wi1, wi2 = w[0], w[1], w[2]
        r0, r1, r2 = wi0 * dt + c[0], wi1 * dt + c[1], wi2 * dt + c[2]
        d0, d1, d2, d3 = _qexp(tau * r0, tau * r1, tau * r2)
        h0, h1, h2, h3 = _qmul(a0, a1, a2, a3, d0, d1, d2, d3)          # at accel_timing
        if not half:
            d0, d1, d2, d3 = _qexp(rest_t * r0, rest_t * r1, rest_t * r2)
        qs[j, 0], qs[j, 1], qs[j, 2], qs[j, 3] = _qmul(h0, h1, h2, h3, d0, d1, d2, d3)
        if accel_valid:
            # sculling: f − k · ω × (ω × f)
            k0 = wi1 * f2 - wi2 * f1
            k1 = wi2 * f0 - wi0 * f2
            k2 = wi0 * f1 - wi1 * f0
            t = scul
            g0 = f0 - t * (wi1 * k2 - wi2 * k1)
            g1 = f1 - t * (wi2 * k0 - wi0 * k2)
            g2 = f2 - t * (wi0 * k1 - wi1 * k0)
            v0, v1, v2 = _rotate(h0, h1, h2, h3, g0, g1, g2)
            dv[j, 0] = dt * v0
            dv[j, 1] = dt * v1
            dv[j, 2] = dt * v2 - dt * grav


@_jit
def _quaternion_mean(q, qs, dt, w, c, iterations):
    """Kraft's iterative mean of the attitudes ``qs``, started from the nominal
    propagation of ``q``: the mean error rotation is folded in until it vanishes."""
    m = qs.shape[0]
    d0, d1, d2, d3 = _qexp(w[0] * dt + c[0], w[1] * dt + c[1], w[2] * dt + c[2])
    m0, m1, m2, m3 = _qmul(q[0], q[1], q[2], q[3], d0, d1, d2, d3)
    for it in range(iterations):
        e0 = e1 = e2 = 0.0
        for j in range(m):
            r0_, r1_, r2_, r3_ = _qmul(m0, -m1, -m2, -m3, qs[j, 0], qs[j, 1], qs[j, 2], qs[j, 3])
            v0, v1, v2 = _qlog(r0_, r1_, r2_, r3_)
            e0 += v0
            e1 += v1
            e2 += v2
        e0 /= m
        e1 /= m
        e2 /= m
        d0, d1, d2, d3 = _qexp(e0, e1, e2)
        m0, m1, m2, m3 = _qmul(m0, m1, m2, m3, d0, d1, d2, d3)
        nn = math.sqrt(m0 * m0 + m1 * m1 + m2 * m2 + m3 * m3)
        m0, m1, m2, m3 = m0 / nn, m1 / nn, m2 / nn, m3 / nn
        if e0 * e0 + e1 * e1 + e2 * e2 < 1e-18:
            break
    return m0, m1, m2, m3


@_jit
def _sigma_outputs(qm, qs, dv, Y):
    """The outputs y = [θ', Δv] of each sigma point, minus their mean, into ``Y``
    (θ' is the attitude's error against the mean ``qm``); returns the mean Δv."""
    m = qs.shape[0]
    dvm0 = dvm1 = dvm2 = 0.0
    for j in range(m):
        dvm0 += dv[j, 0]
        dvm1 += dv[j, 1]
        dvm2 += dv[j, 2]
    dvm0 /= m
    dvm1 /= m
    dvm2 /= m
    for j in range(m):
        r0_, r1_, r2_, r3_ = _qmul(qm[0], -qm[1], -qm[2], -qm[3],
                                   qs[j, 0], qs[j, 1], qs[j, 2], qs[j, 3])
        Y[j, 0], Y[j, 1], Y[j, 2] = _qlog(r0_, r1_, r2_, r3_)
        Y[j, 3] = dv[j, 0] - dvm0
        Y[j, 4] = dv[j, 1] - dvm1
        Y[j, 5] = dv[j, 2] - dvm2
    return dvm0, dvm1, dvm2


@_jit
def _linearise(Y, L, A, Res):
    """Statistical linearisation of the outputs ``Y`` on u: ``A = D L⁻¹ / (2√nu)`` (solve
    ``A L = D / (2√nu)``) and the residual covariance ``Res = Σ H Hᵀ / (4nu)``."""
    nu = _NU
    sq = math.sqrt(nu)
    for r in range(6):
        for k in range(nu - 1, -1, -1):
            t = (Y[k, r] - Y[k + nu, r]) / (2.0 * sq)
            for j in range(k + 1, nu):
                t -= A[r, j] * L[j, k]
            A[r, k] = t / L[k, k]
    for r in range(6):
        for c in range(6):
            Res[r, c] = 0.0
    for k in range(nu):
        for r in range(6):
            hr = Y[k, r] + Y[k + nu, r]
            for c in range(r, 6):
                Res[r, c] += hr * (Y[k, c] + Y[k + nu, c])
    for r in range(6):
        for c in range(r, 6):
            Res[r, c] /= 4.0 * nu
            Res[c, r] = Res[r, c]


@_jit
def _accel_rotation(q, dt, w, c, accel_valid, tau, Rm):
    """``Rm`` = −dt · R(q at accel_timing within the step): how the accelerometer bias
    enters the velocity increment; zero without an accelerometer."""
    if accel_valid:
        d0, d1, d2, d3 = _qexp(tau * (w[0] * dt + c[0]), tau * (w[1] * dt + c[1]),
                               tau * (w[2] * dt + c[2]))
        h = np.empty(4)
        h[0], h[1], h[2], h[3] = _qmul(q[0], q[1], q[2], q[3], d0, d1, d2, d3)
        _rotmat(h, Rm)
        for i in range(3):
            for k in range(3):
                Rm[i, k] *= -dt
    else:
        for i in range(3):
            for k in range(3):
                Rm[i, k] = 0.0


@_jit
def _propagate_covariance(P, A, Res, Rm, leak):
    """P ← M P Mᵀ + Res on the rows of θ and v, in place. M: θ rows = A[0:3] on u; v rows
    = leak·I + A[3:6] on u + Rm on c; every other row is I — so the other block of P is
    kept and only those six rows (and columns, by symmetry) change."""
    n = _N
    nu = _NU
    SP = (0, 1, 2, _IV, _IV + 1, _IV + 2)
    T = np.empty((6, n))                      # the six rows of M P
    for si in range(6):
        r = SP[si]
        if si < 3:
            for c in range(n):
                t = 0.0
                for k in range(nu):
                    t += A[si, k] * P[k, c]
                T[si, c] = t
        else:
            i = si - 3
            for c in range(n):
                t = leak * P[r, c]
                for k in range(nu):
                    t += A[3 + i, k] * P[k, c]
                for k in range(3):
                    t += Rm[i, k] * P[_IC + k, c]
                T[si, c] = t
    B = np.empty((6, 6))                      # (M P Mᵀ) on the six rows and columns
    for si in range(6):
        for sj in range(si, 6):
            if sj < 3:
                t = 0.0
                for k in range(nu):
                    t += T[si, k] * A[sj, k]
            else:
                j = sj - 3
                t = leak * T[si, SP[sj]]
                for k in range(nu):
                    t += T[si, k] * A[3 + j, k]
                for k in range(3):
                    t += T[si, _IC + k] * Rm[j, k]
            B[si, sj] = t
            B[sj, si] = t
    for si in range(6):                       # rows/columns of θ and v against the others
        r = SP[si]
        for c in range(n):
            if c < 3 or _IV <= c < _IV + 3:
                continue
            P[r, c] = T[si, c]
            P[c, r] = T[si, c]
    for si in range(6):
        for sj in range(6):
            P[SP[si], SP[sj]] = B[si, sj]
    for r in range(6):
        ir = r if r < 3 else _IV + r - 3
        for c in range(6):
            ic = c if c < 3 else _IV + c - 3
            P[ir, ic] += Res[r, c]


@_jit
def _add_process_noise(P, dt, gyro_valid, accel_valid, prm, w2):
    """The process noise of one step of ``dt`` seconds on the diagonal of ``P``; ``w2`` is
    the squared rotation rate (rad²/s²) that scales the gyro's rate-proportional error."""
    qa = prm[P_GYRO_ND] ** 2 + prm[P_RATE_NOISE] ** 2 * w2
    if not gyro_valid:
        qa += prm[P_MISS_ND] ** 2
    if accel_valid:
        qv = prm[P_ACCEL_ND] ** 2
    else:
        qv = 2.0 * prm[P_VEL_STD] ** 2 / prm[P_VEL_TIME]
    for i in range(3):
        P[i, i] += qa * dt
        P[3 + i, 3 + i] += prm[P_BIAS_WALK] ** 2 * dt
        P[6 + i, 6 + i] += prm[P_SCALE_WALK] ** 2 * dt
        P[9 + i, 9 + i] += qv * dt
        P[12 + i, 12 + i] += prm[P_ABIAS_WALK] ** 2 * dt
    _symmetrize(P, _N)


@_jit
def _adapted(ms, mean, c2):
    """One axis of :func:`.reference.adapted_spread`: variance plus the mean squared, the
    mean's square counted up to ``c2``."""
    m2 = mean * mean
    return ms - m2 + min(m2, c2)


@_jit
def _velocity_noise(mem, dt, w, rest, prm):
    """Variances (m²/s², per world axis) of this step's velocity pseudo-measurement: at
    rest ``rest_velocity_std``; in motion the larger of ``velocity_std²`` and the spread
    the motion asks for on the axis (:func:`.reference.adapted_spread`), widened by the
    lever arm's ω×r."""
    if rest:
        r = prm[P_REST_VEL_DENS] / dt
        return r, r, r
    vv = prm[P_VEL_STD] ** 2
    lev = (w[0] * w[0] + w[1] * w[1] + w[2] * w[2]) * prm[P_LEVER] ** 2
    k = 2.0 * prm[P_VEL_TIME] / dt
    if prm[P_VEL_ADAPT] > 0.0:
        c2 = prm[P_VEL_PERSIST] * prm[P_VEL_PERSIST]
        s0 = _adapted(mem[MEM_VEL_VAR], mem[MEM_VEL_MEAN], c2)
        s1 = _adapted(mem[MEM_VEL_VAR + 1], mem[MEM_VEL_MEAN + 1], c2)
        s2 = _adapted(mem[MEM_VEL_VAR + 2], mem[MEM_VEL_MEAN + 2], c2)
        return k * (max(vv, s0) + lev), k * (max(vv, s1) + lev), k * (max(vv, s2) + lev)
    return k * (vv + lev), k * (vv + lev), k * (vv + lev)


@_jit
def _measurement_updates(qm, xm, dx, P, mem, dt, a, w, rest, accel_valid, prm,
                         field_heading):
    """The updates of one step into the error ``dx``: the velocity pseudo-measurement
    (zero velocity, looser in motion; with ``field_heading`` in motion it does not turn
    the heading), at rest the gyro bias from the slow gyro average, and the gravity
    direction. False when a covariance is not positive definite."""
    if accel_valid:
        r0, r1, r2 = _velocity_noise(mem, dt, w, rest, prm)
        keep = field_heading and not rest
        w_, x_, y_, z_ = qm[0], qm[1], qm[2], qm[3]      # the world vertical in body axes
        if not _linear_update(dx, P, _IV, -xm[6], -xm[7], -xm[8], r0, r1, r2, keep,
                              2.0 * (x_ * z_ - w_ * y_), 2.0 * (y_ * z_ + w_ * x_),
                              1.0 - 2.0 * (x_ * x_ + y_ * y_)):
            return False
    if rest:
        r = prm[P_REST_GYRO_DENS] / dt
        if not _linear_update(dx, P, 3, mem[MEM_GYRO_SLOW] - xm[0], mem[MEM_GYRO_SLOW + 1] - xm[1],
                              mem[MEM_GYRO_SLOW + 2] - xm[2], r):
            return False
    if accel_valid and prm[P_DIR_ND] > 0.0:
        if not _gravity_update(qm, xm, dx, P, dt, a, w[0], w[1], w[2], prm):
            return False
    return True


@_jit
def _inject(q, x, qm, xm, dx, mem, P, prm):
    """The error ``dx`` folded into the mean: attitude, then the vector states (clamped to
    their bounds); the heading's standard deviation capped."""
    d0, d1, d2, d3 = _qexp(dx[0], dx[1], dx[2])
    b0_, b1_, b2_, b3_ = _qmul(qm[0], qm[1], qm[2], qm[3], d0, d1, d2, d3)
    nn = math.sqrt(b0_ * b0_ + b1_ * b1_ + b2_ * b2_ + b3_ * b3_)
    q[0], q[1], q[2], q[3] = b0_ / nn, b1_ / nn, b2_ / nn, b3_ / nn
    for k in range(12):
        x[k] = xm[k] + dx[3 + k]
    smax = prm[P_SCALE_MAX]
    cmax = prm[P_ABIAS_MAX]
    for i in range(3):
        x[3 + i] = min(max(x[3 + i], -smax), smax)
        x[9 + i] = min(max(x[9 + i], -cmax), cmax)
    mem[MEM_HEADING_EXTRA] += _cap_heading(q, P, prm[P_HEAD_MAX])


@_jit
def _follow_speed(mem, x, dt, tau):
    """The running mean square and mean of the velocity on each world axis (m²/s², m/s;
    time constant ``tau``): what the spread of the velocity pseudo-measurement follows
    beyond ``velocity_std``."""
    k = 1.0 - math.exp(-dt / tau)
    for i in range(3):
        mem[MEM_VEL_VAR + i] += k * (x[6 + i] * x[6 + i] - mem[MEM_VEL_VAR + i])
        mem[MEM_VEL_MEAN + i] += k * (x[6 + i] - mem[MEM_VEL_MEAN + i])


# ---------------------------------------------------------------- the step
@_jit
def step(q, x, P, mem, flags, dt, a, g, gyro_valid, accel_valid, prm):
    """One predict + update in place (see :func:`.reference.step`). Returns False when
    a covariance is not positive definite (the state is then unusable)."""
    nu = _NU
    if gyro_valid and accel_valid:
        rest = _detect_rest(mem, x, P, dt, a, g, prm)
    else:
        rest = False
        mem[MEM_REST_TIME] = 0.0
    flags[FLAG_REST] = rest
    w0, w1, w2, c0, c1, c2 = _nominal_rate(mem, flags, x, dt, g, gyro_valid, prm)
    w = (w0, w1, w2)                 # tuples: no heap allocation in the per-sample path
    c = (c0, c1, c2)

    # ---- prediction: unscented transform on u = [δθ, δb, δs]
    L = np.empty((nu, nu))
    if not _cholesky(P, L, nu):
        return False
    qs = np.empty((2 * nu, 4))
    dv = np.zeros((2 * nu, 3))
    _propagate_sigma_points(q, x, L, dt, a, g, gyro_valid, accel_valid, w, c, prm, qs, dv)
    qm = np.empty(4)
    qm[0], qm[1], qm[2], qm[3] = _quaternion_mean(q, qs, dt, w, c, int(prm[P_ITERS]))
    Y = np.empty((2 * nu, 6))
    dvm0, dvm1, dvm2 = _sigma_outputs(qm, qs, dv, Y)
    A = np.empty((6, nu))
    Res = np.empty((6, 6))
    _linearise(Y, L, A, Res)
    Rm = np.empty((3, 3))
    _accel_rotation(q, dt, w, c, accel_valid, prm[P_ACC_TIMING], Rm)
    leak = math.exp(-dt / prm[P_VEL_DECAY])
    _propagate_covariance(P, A, Res, Rm, leak)
    _add_process_noise(P, dt, gyro_valid, accel_valid, prm, w0 * w0 + w1 * w1 + w2 * w2)
    xm = np.empty(12)
    for k in range(12):
        xm[k] = x[k]
    xm[6] = leak * xm[6] + dvm0
    xm[7] = leak * xm[7] + dvm1
    xm[8] = leak * xm[8] + dvm2

    # ---- updates, then the error folded into the state
    dx = np.zeros(_N)
    if not _measurement_updates(qm, xm, dx, P, mem, dt, a, w, rest, accel_valid, prm,
                                flags[FLAG_FIELD_HEADING]):
        return False
    _inject(q, x, qm, xm, dx, mem, P, prm)
    if prm[P_VEL_ADAPT] > 0.0 and accel_valid:
        _follow_speed(mem, x, dt, prm[P_VEL_ADAPT])
    return True


# ---------------------------------------------------------------- the stream
# Result codes of :func:`update` (mirrored by ukf.StepResult / ukf.CODES).
UPDATED, INITIALIZED, REJECTED_NONFINITE, REJECTED_DT, GAP, RESET = 0, 1, 2, 3, 4, 5


@_jit
def _finite3(v):
    return math.isfinite(v[0]) and math.isfinite(v[1]) and math.isfinite(v[2])


@_jit
def _healthy(q, x, P, definite):
    """The state is usable: unit ``q``, finite ``x``, ``P`` finite, not absurdly large and
    either (``definite`` False: the check of a state that may have been changed from
    outside) symmetric to 1e-9 relative, or (``definite`` True: the check after a step,
    which writes both triangles alike) positive definite."""
    nq = q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3]
    if not (abs(nq - 1.0) <= 1e-6):
        return False
    for k in range(x.shape[0]):
        if not math.isfinite(x[k]):
            return False
    n = P.shape[0]
    for r in range(n):
        if not (P[r, r] > 0.0 and P[r, r] < 1e6):
            return False
        for c in range(n):
            if not math.isfinite(P[r, c]):
                return False
    if definite:
        L = np.empty((n, n))
        return _positive_definite(P, L, n)
    for r in range(n):
        for c in range(r + 1, n):
            if not (abs(P[r, c] - P[c, r]) <= 1e-9 * (abs(P[r, c]) + abs(P[c, r]))):
                return False
    return True


@_jit
def update(q, x, P, mem, flags, stamp, a, g, gyro_valid, accel_valid, prm, gap_q,
           check_input=True):
    """The whole streaming update of :class:`ukf.OrientationUKF` for one sample.

    ``gap_q`` = per-axis variance added per second of a gap beyond ``max_dt``. Returns one
    of the result codes above."""
    if not (math.isfinite(stamp) and _finite3(a) and _finite3(g)):
        return REJECTED_NONFINITE
    if accel_valid and not ((a[0] * a[0] + a[1] * a[1] + a[2] * a[2]) > 0.0):
        accel_valid = False
    if not flags[FLAG_INIT]:
        initialize(q, x, P, mem, flags, a, g, gyro_valid, accel_valid, prm)
        mem[MEM_STAMP] = stamp
        return INITIALIZED
    dt = stamp - mem[MEM_STAMP]
    if not (dt > 0.0):
        return REJECTED_DT
    if check_input and not _healthy(q, x, P, False):
        initialize(q, x, P, mem, flags, a, g, gyro_valid, accel_valid, prm)
        mem[MEM_STAMP] = stamp
        return RESET
    code = UPDATED
    max_dt = prm[P_MAX_DT]
    if dt > max_dt:
        extra = dt - max_dt
        for k in range(P.shape[0]):
            P[k, k] += gap_q[k] * extra
        dt = max_dt
        code = GAP
    mem[MEM_STAMP] = stamp
    if not step(q, x, P, mem, flags, dt, a, g, gyro_valid, accel_valid, prm) \
            or not _healthy(q, x, P, True):
        initialize(q, x, P, mem, flags, a, g, gyro_valid, accel_valid, prm)
        mem[MEM_STAMP] = stamp
        return RESET
    return code


@_jit
def _world_covariance(q, P, extra, C):
    R = np.empty((3, 3))
    _rotmat(q, R)
    for i in range(3):
        for j in range(3):
            t = 0.0
            for k in range(3):
                for m in range(3):
                    t += R[i, k] * P[k, m] * R[j, m]
            C[i, j] = t
    C[2, 2] += extra


@_jit
def run(q, x, P, mem, flags, ts, acc, gyr, gvalid, avalid, prm, gap_q, out, codes, cov,
        want_cov):
    """:func:`update` over whole arrays in one compiled loop: ``out[i]`` the orientation
    after sample ``i``, ``codes[i]`` its result code, ``cov[i]`` (when ``want_cov``) the
    published world-frame orientation covariance."""
    a = np.empty(3)
    g = np.empty(3)
    for i in range(ts.shape[0]):
        for k in range(3):
            a[k] = acc[i, k] if avalid[i] else 0.0
            g[k] = gyr[i, k] if gvalid[i] else 0.0
        codes[i] = update(q, x, P, mem, flags, ts[i], a, g, gvalid[i], avalid[i], prm, gap_q,
                          i == 0)
        for k in range(4):
            out[i, k] = q[k]
        if want_cov:
            _world_covariance(q, P, mem[MEM_HEADING_EXTRA], cov[i])
