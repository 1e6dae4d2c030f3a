"""The quaternion UKF, written for reading: numpy, vectorised over the sigma points.

This is the definition of the algorithm; :mod:`ukf_orientation.core.ukf_kernel` is the same
arithmetic compiled with numba for speed, and the tests hold the two equal.

State (error-state dimension ``n = 12``), after Kraft (2003) with three extensions:

====  =====================================================================
q     body→world unit quaternion, scalar-first ``(w, x, y, z)``
ω     body angular velocity, rad/s
b     gyro bias, rad/s (random walk)                        — beyond Kraft
s     gyro scale error, dimensionless (random walk)         — beyond Kraft
====  =====================================================================

Errors of q are rotation vectors on the right (body side): ``q = q̄ ⊗ exp(e)``.

Step for one sample (dt seconds since the previous one, accelerometer ``a`` m/s², gyro
``g`` rad/s, both body frame):

1. ``Q`` scaled by ``dt``; sigma points ``x̄ ± columns of chol(n (P + Q))`` (the standard
   √n spread with weights ``1/(2n)``, not Kraft's √(2n), which doubles ``P`` every step).
2. Process model: ``q ← q ⊗ exp(ω dt)``; ω, b, s constant (ω decays toward 0 while the
   gyro is missing, so a frozen-gyro stretch does not spin on forever).
3. Intrinsic (gradient-descent) quaternion mean; ``P⁻`` from the sigma-point spread.
4. Measurement ``z = [gravity direction in body frame, (1 + s)·ω + b]`` where the first
   part is compared with ``a / |a|``. The accelerometer's noise grows with the departure of
   ``|a|`` from ``g`` and with the rotation rate (dynamic acceleration), so it is trusted
   less when the body accelerates. Without a valid gyro sample only the first part is used.
5. Kalman update; the quaternion correction is applied on the right.
"""
from __future__ import annotations

import numpy as np

from . import quaternion as quat
from .ukf_params import FilterParams, N_STATE

GRAVITY_DIR_WORLD = np.array([0.0, 0.0, 1.0])   # accelerometer reads +z at rest (world up)


def process_noise(p: FilterParams, dt: float, gyro_valid: bool = True) -> np.ndarray:
    """Diagonal of ``Q`` for a step of ``dt`` seconds (variances per error-state axis).

    Without a gyro sample ω is a first-order Gauss-Markov process that decays with
    ``rate_decay_time`` toward 0 and whose variance settles at ``missing_gyro_rate_std²``.
    """
    if gyro_valid:
        q_rate = p.rate_noise ** 2 * dt
    else:
        q_rate = p.missing_gyro_rate_std ** 2 * (1.0 - np.exp(-2.0 * dt / p.rate_decay_time))
    return np.concatenate([
        np.full(3, p.attitude_noise ** 2 * dt),
        np.full(3, q_rate),
        np.full(3, p.bias_noise ** 2 * dt),
        np.full(3, p.scale_noise ** 2 * dt),
    ])


def accel_variance(p: FilterParams, a: np.ndarray, omega: np.ndarray) -> float:
    """Variance of the unit gravity direction measured by the accelerometer."""
    norm = float(np.linalg.norm(a))
    dev = (norm / p.gravity - 1.0) / p.accel_norm_tolerance
    rate = float(np.linalg.norm(omega)) / p.accel_rate_tolerance
    return p.accel_noise ** 2 * (1.0 + dev * dev + rate * rate)


def step(q: np.ndarray, x: np.ndarray, P: np.ndarray, dt: float, a: np.ndarray,
         g: np.ndarray, gyro_valid: bool, p: FilterParams) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """One predict + update. ``q`` (4,), ``x`` (9,) = [ω, b, s], ``P`` (12, 12).

    Returns the new ``(q, x, P)``; inputs are not modified.
    """
    n = N_STATE
    # 1. sigma points
    Qd = process_noise(p, dt, gyro_valid)
    Q_pre = Qd.copy()
    Q_pre[3:6] = 0.0                      # ω noise is added after the propagation (see 3.)
    S = np.linalg.cholesky(n * (P + np.diag(Q_pre)))
    W = np.concatenate([S.T, -S.T], axis=0)                      # (2n, n) rows = offsets
    qs = quat.multiply(q, quat.from_rotvec(W[:, :3]))            # (2n, 4)
    xs = x + W[:, 3:]                                            # (2n, 9)
    # 2. process model
    omega = xs[:, 0:3]
    if not gyro_valid:
        omega = omega * np.exp(-dt / p.rate_decay_time)
        xs = np.concatenate([omega, xs[:, 3:]], axis=1)
    qs = quat.multiply(qs, quat.from_rotvec(omega * dt))
    # 3. means and predicted covariance
    qm = quat.multiply(q, quat.from_rotvec(x[0:3] * dt))
    for _ in range(p.mean_iterations):
        e = quat.to_rotvec(quat.multiply(quat.conjugate(qm), qs))
        em = e.mean(axis=0)
        qm = quat.normalize(quat.multiply(qm, quat.from_rotvec(em)))
        if em @ em < 1e-18:
            break
    e = quat.to_rotvec(quat.multiply(quat.conjugate(qm), qs))
    xm = xs.mean(axis=0)
    Wp = np.concatenate([e, xs - xm], axis=1)                    # (2n, n)
    Pp = Wp.T @ Wp / (2 * n)
    Pp[3:6, 3:6] += np.diag(Qd[3:6])
    # 4. measurement
    a_norm = float(np.linalg.norm(a))
    use_accel = a_norm > 1e-6
    zs_parts, z_parts, r_parts = [], [], []
    if use_accel:
        zs_parts.append(quat.rotate_inverse(qs, GRAVITY_DIR_WORLD))
        z_parts.append(a / a_norm)
        r_parts.append(np.full(3, accel_variance(p, a, xm[0:3])))
    if gyro_valid:
        zs_parts.append((1.0 + xs[:, 6:9]) * xs[:, 0:3] + xs[:, 3:6])
        z_parts.append(g)
        r_parts.append(np.full(3, p.gyro_noise ** 2))
    if not zs_parts:
        qm = quat.normalize(qm)
        return qm, xm, cap_heading(qm, 0.5 * (Pp + Pp.T), p.max_heading_std)
    Zs = np.concatenate(zs_parts, axis=1)
    z = np.concatenate(z_parts)
    zm = Zs.mean(axis=0)
    dZ = Zs - zm
    Pzz = dZ.T @ dZ / (2 * n) + np.diag(np.concatenate(r_parts))
    Pxz = Wp.T @ dZ / (2 * n)
    K = np.linalg.solve(Pzz, Pxz.T).T
    dx = K @ (z - zm)
    q_new = quat.normalize(quat.multiply(qm, quat.from_rotvec(dx[:3])))
    x_new = xm + dx[3:]
    P_new = Pp - K @ Pzz @ K.T
    return q_new, x_new, cap_heading(q_new, 0.5 * (P_new + P_new.T), p.max_heading_std)


def cap_heading(q: np.ndarray, P: np.ndarray, max_std: float) -> np.ndarray:
    """Limit the attitude variance about the world vertical to ``max_std²``.

    Heading is unobservable from gravity; left alone its variance grows without bound (a
    frozen gyro makes it tens of degrees in a second), the sigma points then spread over
    half a turn and the accelerometer update, no longer linear over that spread, turns
    gravity innovations into heading errors. Scaling the covariance along the vertical
    (axis ``u`` in body coordinates) keeps every correlation consistent.
    """
    u = quat.rotate_inverse(q, GRAVITY_DIR_WORLD)
    var = float(u @ P[:3, :3] @ u)
    if var <= max_std * max_std:
        return P
    f = max_std / np.sqrt(var)
    T = np.eye(P.shape[0])
    T[:3, :3] += (f - 1.0) * np.outer(u, u)
    return T @ P @ T.T
