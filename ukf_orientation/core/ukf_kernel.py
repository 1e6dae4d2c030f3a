"""The UKF step of :mod:`ukf_reference`, compiled with numba.

Same arithmetic, written as scalar loops so numba turns it into one machine-code function
without temporary arrays (a numpy call on a 4-vector costs about a microsecond; a whole
step here costs a few). ``test_ukf_kernel`` holds it equal to the reference to 1e-9.

Importing this module raises ImportError when numba is missing; :mod:`ukf` then falls
back to the reference implementation.
"""
from __future__ import annotations

import math

import numba
import numpy as np

from .ukf_params import N_STATE, FilterParams

__all__ = ["pack_params", "step", "PARAM_ORDER"]

#: Order of the parameters in the packed float64 vector the kernel receives.
PARAM_ORDER = (
    "gravity", "attitude_noise", "rate_noise", "bias_noise", "scale_noise", "gyro_noise",
    "accel_noise", "accel_norm_tolerance", "accel_rate_tolerance", "rate_decay_time",
    "missing_gyro_rate_std", "max_heading_std", "mean_iterations", "max_dt",
)
_N = N_STATE
_M = 2 * N_STATE


def pack_params(p: FilterParams) -> np.ndarray:
    """The float64 parameter vector of :data:`PARAM_ORDER`, then the rate variance a gap
    adds once (``initial_rate_std²``)."""
    return np.array([float(getattr(p, k)) for k in PARAM_ORDER] + [p.initial_rate_std ** 2])


_jit = numba.njit(cache=True, fastmath=False, nogil=True)


@_jit
def _qmul(a0, a1, a2, a3, b0, b1, b2, b3):
    return (a0 * b0 - a1 * b1 - a2 * b2 - a3 * b3,
            a0 * b1 + a1 * b0 + a2 * b3 - a3 * b2,
            a0 * b2 - a1 * b3 + a2 * b0 + a3 * b1,
            a0 * b3 + a1 * b2 - a2 * b1 + a3 * b0)


@_jit
def _qexp(r0, r1, r2):
    th = math.sqrt(r0 * r0 + r1 * r1 + r2 * r2)
    if th < 1e-8:
        k = 0.5 - th * th / 48.0
    else:
        k = math.sin(0.5 * th) / th
    return math.cos(0.5 * th), k * r0, k * r1, k * r2


@_jit
def _qlog(w, x, y, z):
    if w < 0.0:
        w, x, y, z = -w, -x, -y, -z
    s = math.sqrt(x * x + y * y + z * z)
    if s < 1e-12:
        k = 2.0 / w
    else:
        k = 2.0 * math.atan2(s, min(w, 1.0)) / s
    return k * x, k * y, k * z


@_jit
def _up_in_body(w, x, y, z):
    """R(q)ᵀ · (0, 0, 1): the world vertical in body coordinates."""
    return 2.0 * (x * z - w * y), 2.0 * (y * z + w * x), 1.0 - 2.0 * (x * x + y * y)


@_jit
def _cholesky(A, L, n):
    for j in range(n):
        s = A[j, j]
        for k in range(j):
            s -= L[j, k] * L[j, k]
        if not (s > 0.0):
            return False
        d = math.sqrt(s)
        L[j, j] = d
        for i in range(j + 1, n):
            t = A[i, j]
            for k in range(j):
                t -= L[i, k] * L[j, k]
            L[i, j] = t / d
        for i in range(j):
            L[i, j] = 0.0
    return True


@_jit
def step(q, x, P, dt, a, g, gyro_valid, prm):
    """One predict + update in place on ``q`` (4,), ``x`` (9,), ``P`` (12, 12).

    Returns False (state untouched or unusable) when a Cholesky factor fails.
    """
    n = _N
    m = _M
    att_n, rate_n, bias_n, scale_n = prm[1], prm[2], prm[3], prm[4]
    gyro_n, acc_n, norm_tol, rate_tol = prm[5], prm[6], prm[7], prm[8]
    decay_t, miss_std, max_head, iters = prm[9], prm[10], prm[11], int(prm[12])
    grav = prm[0]

    # 1. process noise and sigma points (ω noise is added after the propagation)
    if gyro_valid:
        q_rate = rate_n * rate_n * dt
        decay = 1.0
    else:
        q_rate = miss_std * miss_std * (1.0 - math.exp(-2.0 * dt / decay_t))
        decay = math.exp(-dt / decay_t)
    A = np.empty((n, n))
    for i in range(n):
        for j in range(n):
            A[i, j] = n * P[i, j]
    for i in range(3):
        A[i, i] += n * att_n * att_n * dt
        A[6 + i, 6 + i] += n * bias_n * bias_n * dt
        A[9 + i, 9 + i] += n * scale_n * scale_n * dt
    L = np.empty((n, n))
    if not _cholesky(A, L, n):
        return False

    qs = np.empty((m, 4))
    xs = np.empty((m, n - 3))
    for j in range(m):
        sign = 1.0 if j < n else -1.0
        c = j if j < n else j - n
        w0, w1, w2, w3 = _qexp(sign * L[0, c], sign * L[1, c], sign * L[2, c])
        a0, a1, a2, a3 = _qmul(q[0], q[1], q[2], q[3], w0, w1, w2, w3)
        for k in range(n - 3):
            xs[j, k] = x[k] + sign * L[3 + k, c]
        for k in range(3):
            xs[j, k] *= decay
        d0, d1, d2, d3 = _qexp(xs[j, 0] * dt, xs[j, 1] * dt, xs[j, 2] * dt)
        b0, b1, b2, b3 = _qmul(a0, a1, a2, a3, d0, d1, d2, d3)
        qs[j, 0], qs[j, 1], qs[j, 2], qs[j, 3] = b0, b1, b2, b3

    # 2. intrinsic mean of the quaternions, mean of the rest
    d0, d1, d2, d3 = _qexp(x[0] * dt, x[1] * dt, x[2] * dt)
    m0, m1, m2, m3 = _qmul(q[0], q[1], q[2], q[3], d0, d1, d2, d3)
    E = np.empty((m, 3))
    for it in range(iters):
        s0 = s1 = s2 = 0.0
        for j in range(m):
            r0, r1, r2, r3 = _qmul(m0, -m1, -m2, -m3, qs[j, 0], qs[j, 1], qs[j, 2], qs[j, 3])
            v0, v1, v2 = _qlog(r0, r1, r2, r3)
            s0 += v0
            s1 += v1
            s2 += v2
        s0 /= m
        s1 /= m
        s2 /= m
        d0, d1, d2, d3 = _qexp(s0, s1, s2)
        m0, m1, m2, m3 = _qmul(m0, m1, m2, m3, d0, d1, d2, d3)
        nn = math.sqrt(m0 * m0 + m1 * m1 + m2 * m2 + m3 * m3)
        m0, m1, m2, m3 = m0 / nn, m1 / nn, m2 / nn, m3 / nn
        if s0 * s0 + s1 * s1 + s2 * s2 < 1e-18:
            break
    xm = np.zeros(n - 3)
    for j in range(m):
        r0, r1, r2, r3 = _qmul(m0, -m1, -m2, -m3, qs[j, 0], qs[j, 1], qs[j, 2], qs[j, 3])
        E[j, 0], E[j, 1], E[j, 2] = _qlog(r0, r1, r2, r3)
        for k in range(n - 3):
            xm[k] += xs[j, k]
    for k in range(n - 3):
        xm[k] /= m
    Wp = np.empty((m, n))
    for j in range(m):
        Wp[j, 0], Wp[j, 1], Wp[j, 2] = E[j, 0], E[j, 1], E[j, 2]
        for k in range(n - 3):
            Wp[j, 3 + k] = xs[j, k] - xm[k]
    Pp = np.zeros((n, n))
    for j in range(m):
        for r in range(n):
            wr = Wp[j, r]
            for c in range(r, n):
                Pp[r, c] += wr * Wp[j, c]
    for r in range(n):
        for c in range(r, n):
            Pp[r, c] /= m
            Pp[c, r] = Pp[r, c]
    for i in range(3):
        Pp[3 + i, 3 + i] += q_rate

    # 3. measurement: gravity direction (if |a| > 0) and gyro (if valid)
    an = math.sqrt(a[0] * a[0] + a[1] * a[1] + a[2] * a[2])
    use_acc = an > 1e-6
    nz = (3 if use_acc else 0) + (3 if gyro_valid else 0)
    if nz == 0:
        q[0], q[1], q[2], q[3] = m0, m1, m2, m3
        for k in range(n - 3):
            x[k] = xm[k]
        for r in range(n):
            for c in range(n):
                P[r, c] = Pp[r, c]
        _cap_heading(q, P, max_head)
        return True
    Z = np.empty((m, nz))
    z = np.empty(nz)
    R = np.empty(nz)
    off = 0
    if use_acc:
        wn = math.sqrt(xm[0] * xm[0] + xm[1] * xm[1] + xm[2] * xm[2])
        dev = (an / grav - 1.0) / norm_tol
        rr = wn / rate_tol
        var = acc_n * acc_n * (1.0 + dev * dev + rr * rr)
        for j in range(m):
            Z[j, 0], Z[j, 1], Z[j, 2] = _up_in_body(qs[j, 0], qs[j, 1], qs[j, 2], qs[j, 3])
        for k in range(3):
            z[k] = a[k] / an
            R[k] = var
        off = 3
    if gyro_valid:
        for j in range(m):
            for k in range(3):
                Z[j, off + k] = (1.0 + xs[j, 6 + k]) * xs[j, k] + xs[j, 3 + k]
        for k in range(3):
            z[off + k] = g[k]
            R[off + k] = gyro_n * gyro_n
    zm = np.zeros(nz)
    for j in range(m):
        for k in range(nz):
            zm[k] += Z[j, k]
    for k in range(nz):
        zm[k] /= m
    for j in range(m):
        for k in range(nz):
            Z[j, k] -= zm[k]
    Pzz = np.zeros((nz, nz))
    Pxz = np.zeros((n, nz))
    for j in range(m):
        for r in range(nz):
            zr = Z[j, r]
            for c in range(r, nz):
                Pzz[r, c] += zr * Z[j, c]
            for c in range(n):
                Pxz[c, r] += Wp[j, c] * zr
    for r in range(nz):
        for c in range(r, nz):
            Pzz[r, c] /= m
            Pzz[c, r] = Pzz[r, c]
        Pzz[r, r] += R[r]
        for c in range(n):
            Pxz[c, r] /= m
    # K = Pxz Pzz⁻¹ via the Cholesky factor of Pzz
    Lz = np.empty((nz, nz))
    if not _cholesky(Pzz, Lz, nz):
        return False
    K = np.empty((n, nz))
    for r in range(n):
        # solve Lz y = Pxz[r]; then Lzᵀ k = y
        y = np.empty(nz)
        for i in range(nz):
            t = Pxz[r, i]
            for k in range(i):
                t -= Lz[i, k] * y[k]
            y[i] = t / Lz[i, i]
        for i in range(nz - 1, -1, -1):
            t = y[i]
            for k in range(i + 1, nz):
                t -= Lz[k, i] * K[r, k]
            K[r, i] = t / Lz[i, i]
    innov = np.empty(nz)
    for k in range(nz):
        innov[k] = z[k] - zm[k]
    dx = np.zeros(n)
    for r in range(n):
        t = 0.0
        for k in range(nz):
            t += K[r, k] * innov[k]
        dx[r] = t
    d0, d1, d2, d3 = _qexp(dx[0], dx[1], dx[2])
    b0, b1, b2, b3 = _qmul(m0, m1, m2, m3, d0, d1, d2, d3)
    nn = math.sqrt(b0 * b0 + b1 * b1 + b2 * b2 + b3 * b3)
    q[0], q[1], q[2], q[3] = b0 / nn, b1 / nn, b2 / nn, b3 / nn
    for k in range(n - 3):
        x[k] = xm[k] + dx[3 + k]
    # P = Pp - K Pzz Kᵀ = Pp - K Pxzᵀ, symmetrised
    for r in range(n):
        for c in range(r, n):
            t = 0.0
            for k in range(nz):
                t += K[r, k] * Pxz[c, k] + K[c, k] * Pxz[r, k]
            v = Pp[r, c] - 0.5 * t
            P[r, c] = v
            P[c, r] = v
    _cap_heading(q, P, max_head)
    return True


@_jit
def _cap_heading(q, P, max_std):
    """In place: limit the attitude variance about the world vertical (see reference)."""
    u0, u1, u2 = _up_in_body(q[0], q[1], q[2], q[3])
    u = (u0, u1, u2)
    var = 0.0
    for r in range(3):
        for c in range(3):
            var += u[r] * P[r, c] * u[c]
    if var <= max_std * max_std:
        return
    f = max_std / math.sqrt(var) - 1.0
    n = P.shape[0]
    # P ← T P Tᵀ with T = I + f u uᵀ on the attitude block.
    for c in range(n):          # rows: T P
        s = u[0] * P[0, c] + u[1] * P[1, c] + u[2] * P[2, c]
        for r in range(3):
            P[r, c] += f * u[r] * s
    for r in range(n):          # columns: (T P) Tᵀ
        s = P[r, 0] * u[0] + P[r, 1] * u[1] + P[r, 2] * u[2]
        for c in range(3):
            P[r, c] += f * s * u[c]


# Result codes of :func:`update` (mirrored by ukf.StepResult).
UPDATED, INITIALIZED, REJECTED_NONFINITE, REJECTED_DT, GAP, RESET = 0, 1, 2, 3, 4, 5


@_jit
def _finite3(v):
    return math.isfinite(v[0]) and math.isfinite(v[1]) and math.isfinite(v[2])


@_jit
def initialize(q, x, P, P0, a, g, gyro_valid):
    """Start from the first sample: zero yaw, gravity direction from ``a``, ω from ``g``."""
    an = math.sqrt(a[0] * a[0] + a[1] * a[1] + a[2] * a[2])
    if an < 1e-9:
        q[0], q[1], q[2], q[3] = 1.0, 0.0, 0.0, 0.0
    else:
        roll = math.atan2(a[1], a[2])
        pitch = math.atan2(-a[0], math.sqrt(a[1] * a[1] + a[2] * a[2]))
        cr, sr = math.cos(0.5 * roll), math.sin(0.5 * roll)
        cp, sp = math.cos(0.5 * pitch), math.sin(0.5 * pitch)
        q[0], q[1], q[2], q[3] = cr * cp, sr * cp, cr * sp, -sr * sp
    for k in range(x.shape[0]):
        x[k] = 0.0
    if gyro_valid:
        x[0], x[1], x[2] = g[0], g[1], g[2]
    for r in range(P.shape[0]):
        for c in range(P.shape[1]):
            P[r, c] = P0[r, c]


@_jit
def _healthy(q, x, P, definite):
    """The state is usable: unit ``q``, finite ``x``, ``P`` finite, symmetric (to 1e-9
    relative), not absurdly large and (with ``definite``) positive definite (its Cholesky
    factor exists)."""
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
            if not (abs(P[r, c] - P[c, r]) <= 1e-9 * (abs(P[r, c]) + abs(P[c, r]))):
                return False
    if not definite:
        return True
    L = np.empty((n, n))
    return _cholesky(P, L, n)


@_jit
def update(q, x, P, meta, stamp, a, g, gyro_valid, prm, P0, gap_q):
    """The whole streaming update of :class:`ukf.OrientationUKF` for one sample.

    ``meta`` = [initialised (0/1), last stamp]; ``gap_q`` = per-axis variance added per
    second of a gap beyond ``max_dt`` (with ``prm[13]`` = max_dt, ``prm[14]`` = the rate
    variance added once for a gap). Returns one of the result codes above.
    """
    if not (math.isfinite(stamp) and _finite3(a)):
        return REJECTED_NONFINITE
    if gyro_valid and not _finite3(g):
        return REJECTED_NONFINITE
    if meta[0] == 0.0:
        initialize(q, x, P, P0, a, g, gyro_valid)
        meta[0] = 1.0
        meta[1] = stamp
        return INITIALIZED
    dt = stamp - meta[1]
    if not (dt > 0.0):
        return REJECTED_DT
    if not _healthy(q, x, P, False):
        # The state was damaged from outside the filter (every step's own result is
        # checked below): start again from this sample.
        initialize(q, x, P, P0, a, g, gyro_valid)
        meta[1] = stamp
        return RESET
    code = UPDATED
    max_dt = prm[13]
    if dt > max_dt:
        extra = dt - max_dt
        for k in range(P.shape[0]):
            P[k, k] += gap_q[k] * extra
        for k in range(3, 6):
            P[k, k] += prm[14]
        dt = max_dt
        code = GAP
    meta[1] = stamp
    if not step(q, x, P, dt, a, g, gyro_valid, prm) or not _healthy(q, x, P, True):
        initialize(q, x, P, P0, a, g, gyro_valid)
        return RESET
    return code
