"""The quaternion UKF, written for reading: numpy, vectorised over the sigma points.

This is the definition of the algorithm; :mod:`ukf_orientation.core.filter.kernel` is the same
arithmetic compiled with numba, and the tests hold the two equal.

State
-----
Nominal: ``q`` (body→world unit quaternion, scalar-first ``(w, x, y, z)``) and
``x = [b, s, v, c]`` — gyro bias ``b`` (rad/s), gyro scale error ``s`` (1), world-frame
velocity ``v`` (m/s) and accelerometer bias ``c`` (m/s², body frame). The error state
(dimension 15, :data:`~.params.STATE_LAYOUT`) is ``[δθ, δb, δs, δv, δc]`` with the
attitude error a rotation vector on the body side: ``q_true = q ⊗ exp(δθ)`` (Kraft 2003).

Sensor model (body frame: x forward, y left, z up)::

    gyro  = ω / (1 − s) + b + noise                 (ω = (1 − s)∘(gyro − b))
    accel = Rᵀ (v̇ + g ẑ) + c + noise                 (specific force, +g up at rest)

Step for one sample (``dt`` seconds after the previous one)
-----------------------------------------------------------
1. **Rest detector** (:func:`detect_rest`): the bias-corrected rate and the specific force,
   averaged over ``rest_detect_time``, must stay within their thresholds (plus the noise
   and the bias uncertainty) for ``rest_min_time``.
2. **Prediction** — the gyro drives the attitude (strapdown), the accelerometer drives the
   velocity; the unscented transform runs on the sub-state that enters non-linearly,
   ``u = [δθ, δb, δs]`` (9-D, 18 sigma points ``±√9·chol(P_uu)``, weights 1/18):
   each sigma point turns by ``(1 − s)∘(gyro − b)·dt`` plus a two-sample coning term and
   adds ``dt·(R (accel − c) − g ẑ)`` to the velocity, ``R`` the attitude at
   ``accel_timing`` of the step (the middle for an averaging sensor, the specific force then
   corrected for the rotation within the sample). The attitudes are averaged with Kraft's
   gradient-descent quaternion mean. The velocity forgets with
   ``velocity_decay_time`` (``v ← e^(−dt/τ) v + Δv``: a constant velocity is not read as
   a tilt). The rest of the state (``v``, ``c``) enters linearly; its covariance with the sigma-point outputs follows exactly from Gaussian
   conditioning (``cov(f(u), l) = cov(f(u), u) P_uu⁻¹ P_ul``), so the new covariance is
   ``M P Mᵀ + (UT residual) + Q`` with ``M`` the statistical linearisation. ``Q`` holds
   the densities × dt: gyro noise on the attitude — white noise plus a part that grows
   with the rotation rate, ``(gyro_rate_noise·|ω|)²``: a real gyro's residual scale,
   cross-axis and non-linearity errors, which make the attitude less certain the faster
   the body turns —, accelerometer noise on the velocity, the random walks of the biases
   (the gyro scale error does not walk by default: a sensitivity is a constant of the
   part, and where the motion cannot observe it the state keeps its prior).
3. **Updates** (each after the process noise is in, so every measurement sees it):

   * velocity ``0 = v + n`` with density ``2·(σ_v² + |ω|²·lever_arm²)·velocity_time``
     (at rest ``rest_velocity_std``): the accelerometer's gravity information, from which linear,
     centripetal and vibration accelerations average out because they integrate to a
     small velocity — a low-pass in an inertial frame, done the Kalman way. The spread
     ``σ_v²`` is, on each world axis, the larger of ``velocity_std²`` and what the
     estimated velocity asks for there (:func:`adapted_spread`: its running variance
     plus its running mean squared, the mean counted up to ``velocity_persistent_max``;
     time constant ``velocity_adapt_time``, :data:`MEM_VEL_VAR`, :data:`MEM_VEL_MEAN`): a
     body moving at metres per second (fast hand-held translation, a vehicle along its
     path) is not held to the spread of one that barely moves, a vehicle's still vertical
     keeps its tight constraint, and the velocity a tilt error builds — one that holds its
     direction and grows — does not loosen the constraint that corrects it. Once a
     magnetometer has set the heading (:data:`FLAG_FIELD_HEADING`), this update in motion
     corrects the tilt only: its gain along the world vertical is removed and the
     covariance follows in Joseph form (the field owns the heading; a zero mean velocity
     read as a heading is wrong for a vehicle and weak for a hand, :mod:`.magnetometer`).
     Without a magnetometer it is the full update, as it always was;
   * at rest, zero rate: the averaged gyro reads the bias (``rest_average_time``);
   * optionally (``gravity_direction_noise > 0``) the direction of ``accel − c`` against
     ``Rᵀ ẑ``, an unscented update on ``[δθ, δc]`` with sigma points redrawn from the
     updated mean and covariance, its variance growing with ``|accel|/g − 1`` and the
     rotation rate.

   The correction is applied on the right of ``q``; ``s`` and ``c`` are clipped to their
   bounds; the heading spread of the sigma points is capped at ``max_heading_std`` (the
   part removed is kept aside, :data:`MEM_HEADING_EXTRA`, so the published covariance
   still grows while heading is unobservable).

Without a gyro sample the last rate decays to 0 with ``missing_gyro_decay_time`` and the
attitude random-walks with ``missing_gyro_noise``; without an accelerometer sample the
velocity keeps its value and only the prior's diffusion is added.
"""
from __future__ import annotations

import math

import numpy as np

from .. import quaternion as quat
from .params import N_STATE, FilterParams

__all__ = ["MEM_SIZE", "FLAG_SIZE", "initialize", "detect_rest", "step", "process_noise_per_second",
           "orientation_covariance"]

GRAVITY_DIR_WORLD = np.array([0.0, 0.0, 1.0])

# --- what a step carries over besides q, x, P: the memory (float64 quantities, each
# with its unit) and the flags (booleans); no entry is both.
MEM_STAMP = 0           # stamp of the last sample used (s)
MEM_REST_TIME = 1       # how long the body has been still (s)
MEM_HEADING_EXTRA = 2   # heading variance removed by the cap (rad²)
MEM_RATE_FAST = 3       # 3: fast average of the bias-corrected rate (rad/s)
MEM_ACCEL_FAST = 6      # 3: fast average of the specific force (m/s²)
MEM_GYRO_SLOW = 9       # 3: slow average of the gyro while still (rad/s)
MEM_ACCEL_SLOW = 12     # 3: slow average of the specific force while still (m/s²)
MEM_RATE = 15           # 3: the last nominal body rate (rad/s)
MEM_INCREMENT = 18      # 3: the last rotation increment (rad)
MEM_VEL_VAR = 21       # 3: running mean square of the velocity per world axis (m²/s²)
MEM_VEL_MEAN = 24      # 3: running mean of the velocity per world axis (m/s)
MEM_SIZE = 27
FLAG_INIT = 0           # initialised
FLAG_REST = 1           # at rest
FLAG_CONING = 2         # MEM_INCREMENT holds the previous sample's rotation
FLAG_FIELD_HEADING = 3  # the heading is the magnetometer's (set by its alignment)
FLAG_SIZE = 4

_NU = 9     # the sub-state of the prediction's unscented transform: δθ, δb, δs
_I_V = 9    # first error index of the velocity
_I_C = 12   # first error index of the accelerometer bias


#: Tilt standard deviation (rad) when the filter starts without an accelerometer sample.
UNKNOWN_TILT_STD = 1.0


def initialize(q, x, P, mem, flags, a, g, gyro_valid: bool, accel_valid: bool,
               p: FilterParams) -> None:
    """Start from one sample (in place): tilt from ``a`` (zero heading), zero biases; with
    no accelerometer sample, level with a tilt uncertainty of :data:`UNKNOWN_TILT_STD`."""
    tilt_std = p.initial_tilt_std
    if accel_valid and float(a @ a) > 0.0:
        roll = math.atan2(a[1], a[2])
        pitch = math.atan2(-a[0], math.hypot(a[1], a[2]))
        q[:] = quat.from_euler([roll, pitch, 0.0])
    else:
        q[:] = quat.identity()
        tilt_std = UNKNOWN_TILT_STD
    x[:] = 0.0
    P[:] = 0.0
    u = quat.rotate_inverse(q, GRAVITY_DIR_WORLD)            # world up in body axes
    P[0:3, 0:3] = tilt_std ** 2 * (np.eye(3) - np.outer(u, u)) + 1e-12 * np.outer(u, u)
    P[3:6, 3:6] = np.eye(3) * p.initial_gyro_bias_std ** 2
    P[6:9, 6:9] = np.eye(3) * p.gyro_scale_std ** 2
    P[9:12, 9:12] = np.eye(3) * p.velocity_std ** 2
    P[12:15, 12:15] = np.eye(3) * p.initial_accel_bias_std ** 2
    mem[:] = 0.0
    flags[:] = False
    flags[FLAG_INIT] = True
    mem[MEM_ACCEL_FAST:MEM_ACCEL_FAST + 3] = a
    mem[MEM_ACCEL_SLOW:MEM_ACCEL_SLOW + 3] = a
    if gyro_valid:
        mem[MEM_GYRO_SLOW:MEM_GYRO_SLOW + 3] = g
        mem[MEM_RATE:MEM_RATE + 3] = g


def detect_rest(mem, x, P, dt: float, a, g, p: FilterParams) -> bool:
    """Update the rest detector with one sample (both sensors valid); True at rest."""
    if p.rest_min_time <= 0.0:
        mem[MEM_REST_TIME] = 0.0
        return False
    k_fast = 1.0 - math.exp(-dt / p.rest_detect_time)
    k_slow = 1.0 - math.exp(-dt / p.rest_average_time)
    rate = mem[MEM_RATE_FAST:MEM_RATE_FAST + 3]
    acc = mem[MEM_ACCEL_FAST:MEM_ACCEL_FAST + 3]
    gyro_slow = mem[MEM_GYRO_SLOW:MEM_GYRO_SLOW + 3]
    acc_slow = mem[MEM_ACCEL_SLOW:MEM_ACCEL_SLOW + 3]
    rate += k_fast * ((g - x[0:3]) - rate)
    acc += k_fast * (a - acc)
    bias_var = float(np.trace(P[3:6, 3:6]))
    lim_rate = (p.rest_gyro_threshold ** 2 + 9.0 * p.gyro_noise_density ** 2
                / (2.0 * p.rest_detect_time) + 9.0 * bias_var)
    lim_acc = (p.rest_accel_threshold ** 2 + 9.0 * p.accel_noise_density ** 2
               / (2.0 * p.rest_detect_time))
    da = acc - acc_slow
    if float(rate @ rate) < lim_rate and float(da @ da) < lim_acc:
        gyro_slow += k_slow * (g - gyro_slow)
        acc_slow += k_slow * (a - acc_slow)
        mem[MEM_REST_TIME] += dt
    else:
        gyro_slow[:] = g
        acc_slow[:] = acc
        mem[MEM_REST_TIME] = 0.0
    return bool(mem[MEM_REST_TIME] >= p.rest_min_time)


def _skew(v):
    return np.array([[0.0, -v[2], v[1]], [v[2], 0.0, -v[0]], [-v[1], v[0], 0.0]])


def quaternion_mean(qs, start, iterations: int):
    """Kraft's gradient-descent mean of unit quaternions ``qs`` (N, 4) from ``start``."""
    qm = start
    for _ in range(iterations):
        em = quat.to_rotvec(quat.multiply(quat.conjugate(qm), qs)).mean(axis=0)
        qm = quat.normalize(quat.multiply(qm, quat.from_rotvec(em)))
        if float(em @ em) < 1e-18:
            break
    return qm


def process_noise_per_second(p: FilterParams, gyro_valid: bool = True,
                             rate2: float = 0.0) -> np.ndarray:
    """Diagonal of the process noise added per second of prediction (variance / s);
    ``rate2`` is the squared rotation rate (rad²/s²) that scales the gyro's
    rate-proportional error (``gyro_rate_noise``)."""
    att = (p.gyro_noise_density ** 2 + p.gyro_rate_noise ** 2 * rate2
           + (0.0 if gyro_valid else p.missing_gyro_noise ** 2))
    return np.concatenate([np.full(3, att), np.full(3, p.gyro_bias_walk ** 2),
                           np.full(3, p.gyro_scale_walk ** 2),
                           np.full(3, p.accel_noise_density ** 2),
                           np.full(3, p.accel_bias_walk ** 2)])


def _linear_update(dx, P, i0: int, innovation, r, keep_heading=None) -> None:
    """Kalman update with ``z = state[i0:i0+3] + n``, ``n ~ N(0, diag(r))`` (in place; ``r``
    a scalar or one variance per axis); ``innovation`` is ``z`` minus the prediction
    before ``dx``. With ``keep_heading`` (the world vertical in body axes, unit) the gain's
    attitude part along it is removed, so the update cannot turn the heading, and the
    covariance follows in Joseph form (valid for that gain)."""
    S = P[i0:i0 + 3, i0:i0 + 3] + np.diag(np.broadcast_to(np.asarray(r, dtype=float), 3))
    Hp = P[i0:i0 + 3, :]
    K = np.linalg.solve(S, Hp).T
    if keep_heading is None:
        dx += K @ (innovation - dx[i0:i0 + 3])
        P -= K @ Hp
    else:
        u = np.asarray(keep_heading, dtype=float)
        K[0:3] -= np.outer(u, u @ K[0:3])
        dx += K @ (innovation - dx[i0:i0 + 3])
        KH = K @ Hp
        P += K @ S @ K.T - KH - KH.T
    P[:] = 0.5 * (P + P.T)


def _gravity_update(qm, xm, dx, P, dt, a, rate, p: FilterParams) -> None:
    """Unscented update with the direction of ``a − c`` against ``Rᵀ ẑ`` (in place)."""
    sub = np.r_[0:3, _I_C:_I_C + 3]
    Pss = P[np.ix_(sub, sub)]
    ns = sub.size
    L = math.sqrt(ns) * np.linalg.cholesky(Pss)
    sig = np.concatenate([L.T, -L.T])                               # (2 ns, ns) offsets
    qs = quat.multiply(qm, quat.from_rotvec(dx[0:3] + sig[:, 0:3]))
    Z = quat.rotate_inverse(qs, GRAVITY_DIR_WORLD)
    zm = Z.mean(axis=0)
    f = a - (xm[9:12] + dx[_I_C:_I_C + 3])
    fn = float(np.linalg.norm(f))
    dev = (fn / p.gravity - 1.0) / p.accel_norm_tolerance
    rr = float(np.linalg.norm(rate)) / p.accel_rate_tolerance
    r = p.gravity_direction_noise ** 2 / dt * (1.0 + dev * dev + rr * rr)
    dZ = Z - zm
    Pzz = dZ.T @ dZ / (2 * ns) + r * np.eye(3)
    Psz = sig.T @ dZ / (2 * ns)
    Pxz = P[:, sub] @ np.linalg.solve(Pss, Psz)
    K = np.linalg.solve(Pzz, Pxz.T).T
    dx += K @ (f / fn - zm)
    P -= K @ Pzz @ K.T
    P[:] = 0.5 * (P + P.T)


def step(q, x, P, mem, flags, dt: float, a, g, gyro_valid: bool, accel_valid: bool,
         p: FilterParams) -> None:
    """One predict + update in place. ``q`` (4,), ``x`` (12,), ``P`` (15, 15), ``mem``
    (:data:`MEM_SIZE`,) float64, ``flags`` (:data:`FLAG_SIZE`,) bool. Raises
    ``numpy.linalg.LinAlgError`` when a covariance is not positive definite."""
    rest = (detect_rest(mem, x, P, dt, a, g, p) if (gyro_valid and accel_valid)
            else False)
    if not (gyro_valid and accel_valid):
        mem[MEM_REST_TIME] = 0.0
    flags[FLAG_REST] = rest
    w, coning = _nominal_rate(mem, flags, x, dt, g, gyro_valid, p)
    qm, xm = _predict(q, x, P, dt, a, g, w, coning, gyro_valid, accel_valid, p)
    dx = _updates(qm, xm, P, mem, dt, a, w, rest, accel_valid, p,
                  bool(flags[FLAG_FIELD_HEADING]))
    # ---- inject
    q[:] = quat.normalize(quat.multiply(qm, quat.from_rotvec(dx[0:3])))
    x[:] = xm + dx[3:]
    np.clip(x[3:6], -p.max_gyro_scale_error, p.max_gyro_scale_error, out=x[3:6])
    np.clip(x[9:12], -p.max_accel_bias, p.max_accel_bias, out=x[9:12])
    mem[MEM_HEADING_EXTRA] += cap_heading(q, P, p.max_heading_std)
    if p.velocity_adapt_time > 0.0 and accel_valid:
        k = 1.0 - math.exp(-dt / p.velocity_adapt_time)
        mem[MEM_VEL_VAR:MEM_VEL_VAR + 3] += k * (x[6:9] ** 2 - mem[MEM_VEL_VAR:MEM_VEL_VAR + 3])
        mem[MEM_VEL_MEAN:MEM_VEL_MEAN + 3] += k * (x[6:9] - mem[MEM_VEL_MEAN:MEM_VEL_MEAN + 3])


def _nominal_rate(mem, flags, x, dt: float, g, gyro_valid: bool, p: FilterParams):
    """The bias- and scale-corrected rate ω (rad/s; without a gyro the last one, decaying)
    and the coning term (rad) from the previous increment; updates the memory."""
    b, s = x[0:3], x[3:6]
    if gyro_valid:
        w = (1.0 - s) * (g - b)
        mem[MEM_RATE:MEM_RATE + 3] = w
    else:
        mem[MEM_RATE:MEM_RATE + 3] *= math.exp(-dt / p.missing_gyro_decay_time)
        w = mem[MEM_RATE:MEM_RATE + 3].copy()
    coning = np.zeros(3)
    if gyro_valid and flags[FLAG_CONING]:
        coning = np.cross(mem[MEM_INCREMENT:MEM_INCREMENT + 3], w * dt) / 12.0
    if gyro_valid:
        mem[MEM_INCREMENT:MEM_INCREMENT + 3] = w * dt
    flags[FLAG_CONING] = gyro_valid
    return w, coning


def _predict(q, x, P, dt: float, a, g, w, coning, gyro_valid: bool, accel_valid: bool,
             p: FilterParams):
    """The prediction: unscented transform on u = [δθ, δb, δs], exact for the rest of the
    state; ``P`` updated in place. Returns the predicted attitude (Kraft's quaternion
    mean) and vector state."""
    n = N_STATE
    b, s, v, c = x[0:3], x[3:6], x[6:9], x[9:12]
    Puu = P[0:_NU, 0:_NU]
    L = np.linalg.cholesky(Puu)
    S = math.sqrt(_NU) * L
    sig = np.concatenate([S.T, -S.T])                           # (18, 9) offsets
    qi = quat.multiply(q, quat.from_rotvec(sig[:, 0:3]))
    if gyro_valid:
        wi = (1.0 - s - sig[:, 6:9]) * (g - b - sig[:, 3:6])
    else:
        wi = np.broadcast_to(w, (2 * _NU, 3))
    rot = wi * dt + coning
    q_end = quat.multiply(qi, quat.from_rotvec(rot))
    tau = p.accel_timing
    if accel_valid:
        q_acc = quat.multiply(qi, quat.from_rotvec(tau * rot))
        f = a - c
        # An averaged reading of a force constant in the world is mean(Rᵀ) F: undo the
        # second-order part (exact for tau = 0.5, tapered to 0 for a point sample).
        k = (dt * dt / 24.0) * max(0.0, 1.0 - 2.0 * abs(tau - 0.5))
        f_i = f - k * np.cross(wi, np.cross(wi, f))
        dv_i = dt * quat.rotate(q_acc, f_i)
        dv_i[:, 2] -= dt * p.gravity
    else:
        dv_i = np.zeros((2 * _NU, 3))
    qm = quaternion_mean(q_end, quat.multiply(q, quat.from_rotvec(w * dt + coning)),
                         p.mean_iterations)
    e_i = quat.to_rotvec(quat.multiply(quat.conjugate(qm), q_end))
    dv_m = dv_i.mean(axis=0)
    Y = np.concatenate([e_i, dv_i - dv_m], axis=1)             # (18, 6): θ' and Δv
    Cyy = Y.T @ Y / (2 * _NU)
    Cyu = Y.T @ sig / (2 * _NU)
    A = np.linalg.solve(Puu, Cyu.T).T                           # statistical linearisation
    leak = math.exp(-dt / p.velocity_decay_time)
    M = np.eye(n)
    M[_I_V:_I_V + 3, _I_V:_I_V + 3] *= leak
    M[0:3, :] = 0.0
    M[0:3, 0:_NU] = A[0:3]
    M[_I_V:_I_V + 3, 0:_NU] = A[3:6]
    if accel_valid:
        M[_I_V:_I_V + 3, _I_C:_I_C + 3] = -dt * quat.to_matrix(
            quat.multiply(q, quat.from_rotvec(tau * (w * dt + coning))))
    Pn = M @ P @ M.T
    idx = np.r_[0:3, _I_V:_I_V + 3]
    Pn[np.ix_(idx, idx)] += Cyy - A @ Cyu.T                     # what M cannot carry
    Qd = process_noise_per_second(p, gyro_valid, float(w @ w)) * dt
    if not accel_valid:
        Qd[_I_V:_I_V + 3] = 2.0 * p.velocity_std ** 2 / p.velocity_time * dt
    Pn[np.diag_indices(n)] += Qd
    P[:] = 0.5 * (Pn + Pn.T)
    xm = x.copy()
    xm[6:9] = leak * v + dv_m
    return qm, xm


def _updates(qm, xm, P, mem, dt: float, a, w, rest: bool, accel_valid: bool,
             p: FilterParams, field_heading: bool = False):
    """The measurement updates of one step (``P`` in place); returns the error ``dx``:
    the velocity pseudo-measurement (zero, looser in motion), at rest the gyro bias from
    the slow gyro average, and the gravity direction. With ``field_heading`` (a
    magnetometer sets the heading) the velocity pseudo-measurement in motion does not
    turn the heading."""
    dx = np.zeros(N_STATE)
    if accel_valid:
        if rest:
            var = p.rest_velocity_std ** 2
        else:
            spread = np.full(3, p.velocity_std ** 2)
            if p.velocity_adapt_time > 0.0:
                spread = np.maximum(spread, adapted_spread(mem, p.velocity_persistent_max))
            var = spread + float(w @ w) * p.lever_arm ** 2
        keep = (quat.rotate_inverse(qm, GRAVITY_DIR_WORLD) if field_heading and not rest
                else None)
        _linear_update(dx, P, _I_V, -xm[6:9], 2.0 * var * p.velocity_time / dt, keep)
    if rest:
        r = (p.gyro_noise_density ** 2 + 2.0 * p.rest_rate_noise ** 2 * p.rest_average_time) / dt
        _linear_update(dx, P, 3, mem[MEM_GYRO_SLOW:MEM_GYRO_SLOW + 3] - xm[0:3], r)
    if accel_valid and p.gravity_direction_noise > 0.0:
        _gravity_update(qm, xm, dx, P, dt, a, w, p)
    return dx


def adapted_spread(mem, persistent_max: float) -> np.ndarray:
    """The velocity spread the motion asks for, per world axis (m²/s²): the running
    variance of the estimated velocity plus its running mean squared, the mean counted up
    to ``persistent_max`` (m/s). A body that moves back and forth, or a vehicle that
    speeds up and brakes, varies its velocity; a tilt error builds one that holds its
    direction, and a spread widened for that would weaken the correction of the error that
    made it (the loop that let a filter started in a moving vehicle tilt by 25°)."""
    ms = mem[MEM_VEL_VAR:MEM_VEL_VAR + 3]
    m2 = mem[MEM_VEL_MEAN:MEM_VEL_MEAN + 3] ** 2
    return ms - m2 + np.minimum(m2, persistent_max * persistent_max)


def cap_heading(q, P, max_std: float) -> float:
    """Limit the attitude variance about the world vertical to ``max_std²`` (in place);
    returns the variance removed.

    Heading is unobservable from gravity; left alone its variance grows without bound,
    the sigma points spread over half a turn and the transform loses its meaning. Scaling
    the covariance along the vertical (axis ``u`` in body coordinates) keeps every
    correlation consistent; the removed variance is added back to the published
    covariance (:func:`orientation_covariance`).
    """
    u = quat.rotate_inverse(q, GRAVITY_DIR_WORLD)
    var = float(u @ P[0:3, 0:3] @ u)
    if var <= max_std * max_std:
        return 0.0
    f = max_std / math.sqrt(var)
    T = np.eye(P.shape[0])
    T[0:3, 0:3] += (f - 1.0) * np.outer(u, u)
    P[:] = T @ P @ T.T
    return var - max_std * max_std


def orientation_covariance(q, P, heading_extra: float) -> np.ndarray:
    """3×3 covariance (rad²) of the orientation error as a rotation vector about the fixed
    world axes (``q_true ≈ exp(e) ⊗ q``), as ``sensor_msgs/Imu`` carries it: the filter's
    attitude block rotated into the world plus the heading variance the cap removed."""
    R = quat.to_matrix(q)
    C = R @ P[0:3, 0:3] @ R.T
    C[2, 2] += heading_extra
    return C
