"""The camera as a measurement of the filter: a registered frame's rotation.

The stitcher registers each frame to the panorama it composes and publishes the body's
orientation in the **panorama's frame** ``p`` (body→panorama, ``R_pb``), computed with the
camera–IMU rotation it assumes. This module turns that into a rotation measurement of
the filter's body→world attitude::

    R_wb = R_wp · R_pb · X

* ``R_wp`` (:class:`PanoramaFrame`): the panorama's frame in the gravity-aligned world.
  Its heading is a gauge, fixed when the first registered frame arrives (the filter's
  heading then; the map has no heading of its own). Its tilt is learnt from the
  accelerometer, independently of the filter's attitude: at each registered frame the
  unit specific force ``a`` (body, the filter's accelerometer bias removed) is a reading
  ``a = (R_pb X)ᵀ u + b + n`` of the panorama's up ``u`` (panorama axes), ``b`` the
  accelerometer's body-fixed error of direction (prior ``camera_map_tilt_floor``), ``n``
  its noise (weights ``1 / (camera_map_tilt_noise² + (|a|/g − 1)²)``, frames within
  ``velocity_time`` sharing one; the filter's own up at the anchoring frame the first
  reading, weighted by its tilt variance then). Linear least squares in ``(u, b)``
  separates the two as the body turns; ``u`` is turned onto the world's +z. The
  covariance of its noise part (``σ² / Σw`` on the two horizontal axes, world, 0 about
  the vertical: the gauge) goes into each frame's measurement noise, the whole (``b``'s
  part included, shared by every frame) into the published covariance once.
* ``X`` (:class:`CameraMounting`): the error of the stitcher's camera–IMU rotation, on
  the body side. Between two registered frames the gyro sees the body turn by ``G``
  (the filter's attitude just after the first frame's update and just before the
  second's: gyro propagation only) and the camera by ``A = R_pb(1)ᵀ R_pb(2)``; then
  ``log A = X log G``. ``X`` is the rotation that best maps the gyro's rotation vectors
  onto the camera's (a weighted Kabsch fit with a prior ``camera_extrinsic_std`` towards
  the identity); its covariance is the inverse of the fit's information. Rotation about
  one axis only leaves the other directions at the prior: learnt where observable.
* the camera's clock: a frame stamped ``t`` is taken at IMU time ``t − δ``; ``δ`` starts
  at ``camera_time_offset`` and is learnt (a scalar Kalman filter, prior
  ``camera_time_offset_std``) from how the innovations follow the rate: applied at
  ``t − δ̂`` a frame taken at ``t − δ`` reads ``q ⊗ exp(ω (δ̂ − δ))``, so
  ``ν ≈ ω (δ̂ − δ)``. The offset's variance and the stamp's
  jitter (``camera_time_noise``) add ``(σ_δ² + σ_j²) ω ωᵀ`` to the measurement noise:
  in fast turns the camera weighs less, as its timing then matters more.
* :func:`rotation_update`: the Kalman update of the filter's error state with the
  measured attitude, innovation ``ν = log(q⁻¹ ⊗ q_meas)`` on the body side (the filter's
  error convention, ``q_true = q ⊗ exp(δθ)``), noise ``camera_noise² I + Rᵀ Σ_map R +
  Σ_X`` (body axes), a Mahalanobis gate at ``camera_gate`` standard deviations, the
  covariance in Joseph form. The heading variance the cap kept aside is put back into
  ``P`` first, so the gate sees the published uncertainty; the update reaches the biases
  through their correlations with the attitude.

Why this is not the filter hearing itself: the registration aligns the frame's image with
the panorama's pixels; the filter's orientation is only where the search starts
(``IncrementalRegistration`` seeds it with its carried correction, and a seed wrong by
less than the search bound converges to the same rotation). The panorama's own frame is
anchored once, by the first frame; its tilt comes from the accelerometer, not from the
filter's attitude; ``X`` from the gyro's relative rotations, not from the filter's
absolute one.

Units: radians, seconds, m/s². Quaternions scalar-first ``(w, x, y, z)``; rotations
body→world (``R_wb``), body→panorama (``R_pb``), panorama→world (``R_wp``).
"""
from __future__ import annotations

import bisect
import math
from enum import Enum

import numpy as np
from numpy.typing import NDArray

from .. import quaternion as quat
from . import reference as ref
from .params import FilterParams

__all__ = ["CameraResult", "CameraFusion", "PanoramaFrame", "CameraMounting",
           "rotation_update", "CAMERA_RATE_SPAN"]

_Z = np.array([0.0, 0.0, 1.0])

#: Seconds of registered frames in a row beyond the gate, agreeing with each other (each
#: innovation within the gate of the one before), after which the filter is taken to be
#: wrong, not the camera (a frozen gyro, a saturated turn): its attitude is set from the
#: frame. Each registration is checked against the panorama's pixels (inliers,
#: ambiguity, photometric error); a lasting, self-consistent disagreement is the body's
#: motion. Shorter runs stay rejected: a camera stream rendered from a motion-capture
#: track that glitches for half a second (ESE650 set 2 at 35 s) is one.
REALIGN_TIME = 1.0

#: Seconds over which two registered frames give the body's rate while the gyro is
#: missing: the newer frame at most this long before the sample, the two at most this
#: far apart (beyond, the rate decays as without a camera).
CAMERA_RATE_SPAN = 0.3


class CameraResult(Enum):
    """What the filter did with a registered camera rotation."""

    USED = "used"                        # rotation update made
    ANCHORED = "anchored"                # the first frame: it fixed the panorama's frame
    ALIGNED = "aligned"                  # after a filter (re)start: heading set from it;
                                         # after REALIGN_TIME of rejections: attitude too
    REJECTED = "rejected"                # beyond camera_gate: an outlier, nothing changed
    TOO_OLD = "too_old"                  # older than the history (camera_max_delay)
    TOO_EARLY = "too_early"              # stamped > MAX_AHEAD after the newest IMU sample
    REJECTED_NONFINITE = "rejected_nonfinite"
    DROPPED = "dropped"                  # left the queue unused (the filter was reset)


# ---- scalar quaternion helpers (one rotation at a time: the vectorised ones of
# core.quaternion cost tens of µs each on a single quaternion), scalar first

def _qmul(a, b) -> NDArray:
    """``a ⊗ b``."""
    aw, ax, ay, az = a
    bw, bx, by, bz = b
    return np.array([aw * bw - ax * bx - ay * by - az * bz,
                     aw * bx + ax * bw + ay * bz - az * by,
                     aw * by - ax * bz + ay * bw + az * bx,
                     aw * bz + ax * by - ay * bx + az * bw])


def _qconj(q) -> NDArray:
    return np.array([q[0], -q[1], -q[2], -q[3]])


def _qexp(v) -> NDArray:
    """Quaternion of rotation vector ``v`` (rad)."""
    x, y, z = v
    th = math.sqrt(x * x + y * y + z * z)
    k = 0.5 - th * th / 48.0 if th < 1e-8 else math.sin(0.5 * th) / th
    return np.array([math.cos(0.5 * th), k * x, k * y, k * z])


def _qlog(q) -> NDArray:
    """Rotation vector (rad, angle in [0, π]) of unit quaternion ``q``."""
    w, x, y, z = q
    if w < 0.0:
        w, x, y, z = -w, -x, -y, -z
    s = math.sqrt(x * x + y * y + z * z)
    k = 2.0 / w if s < 1e-12 else 2.0 * math.atan2(s, min(w, 1.0)) / s
    return np.array([k * x, k * y, k * z])


def _q_from_m(r: NDArray) -> NDArray:
    """Unit quaternion (w ≥ 0) of rotation matrix ``r`` (Shepperd's method)."""
    t = r[0, 0] + r[1, 1] + r[2, 2]
    if t > 0.0:
        s = 2.0 * math.sqrt(1.0 + t)
        q = [0.25 * s, (r[2, 1] - r[1, 2]) / s, (r[0, 2] - r[2, 0]) / s, (r[1, 0] - r[0, 1]) / s]
    elif r[0, 0] > r[1, 1] and r[0, 0] > r[2, 2]:
        s = 2.0 * math.sqrt(1.0 + r[0, 0] - r[1, 1] - r[2, 2])
        q = [(r[2, 1] - r[1, 2]) / s, 0.25 * s, (r[0, 1] + r[1, 0]) / s, (r[0, 2] + r[2, 0]) / s]
    elif r[1, 1] > r[2, 2]:
        s = 2.0 * math.sqrt(1.0 + r[1, 1] - r[0, 0] - r[2, 2])
        q = [(r[0, 2] - r[2, 0]) / s, (r[0, 1] + r[1, 0]) / s, 0.25 * s, (r[1, 2] + r[2, 1]) / s]
    else:
        s = 2.0 * math.sqrt(1.0 + r[2, 2] - r[0, 0] - r[1, 1])
        q = [(r[1, 0] - r[0, 1]) / s, (r[0, 2] + r[2, 0]) / s, (r[1, 2] + r[2, 1]) / s, 0.25 * s]
    q = np.array(q)
    return _qnorm(-q if q[0] < 0.0 else q)


def _qnorm(q) -> NDArray:
    return np.asarray(q, dtype=float) / math.sqrt(float(np.dot(q, q)))


def _mat_log(r: NDArray) -> NDArray:
    """Rotation vector (rad) of rotation matrix ``r`` (angles below π)."""
    c = max(-1.0, min(1.0, 0.5 * (r[0, 0] + r[1, 1] + r[2, 2] - 1.0)))
    th = math.acos(c)
    v = np.array([r[2, 1] - r[1, 2], r[0, 2] - r[2, 0], r[1, 0] - r[0, 1]])
    if th < 1e-6:
        return 0.5 * v
    if th > math.pi - 1e-6:
        return quat.to_rotvec(quat.from_matrix(r))
    return (0.5 * th / math.sin(th)) * v


def _rotation_between(a: NDArray, b: NDArray) -> NDArray:
    """The smallest rotation matrix turning unit vector ``a`` onto unit vector ``b``."""
    v = np.array([a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2],
                  a[0] * b[1] - a[1] * b[0]])
    c = float(a @ b)
    s = float(np.linalg.norm(v))
    if s < 1e-15:
        if c > 0.0:
            return np.eye(3)
        axis = np.cross(a, [1.0, 0.0, 0.0] if abs(a[0]) < 0.9 else [0.0, 1.0, 0.0])
        return quat.to_matrix(quat.from_rotvec(math.pi * axis / np.linalg.norm(axis)))
    k = ref._skew(v)
    return np.eye(3) + k + k @ k * ((1.0 - c) / (s * s))


class PanoramaFrame:
    """The panorama's frame in the gravity-aligned world, ``R_wp`` (see the module text):
    heading anchored by the first frame, tilt from the accelerometer.

    Each reading is a unit specific force ``a`` (body) at the camera's ``R_pb``; with the
    mounting correction ``X``, ``a = (R_pb X)ᵀ u + b + n``: ``u`` the panorama's up
    (panorama axes), ``b`` the accelerometer's body-fixed error of direction (its
    calibration: a board calibrated level at rest while resting tilted, axis
    misalignment; in units of g, prior ``tilt_floor`` per axis) and ``n`` the reading's
    noise (``tilt_noise``, plus the linear acceleration). Both are linear unknowns: the
    weighted least squares over the readings separates them as the body turns (``b`` turns
    with the body, ``u`` does not); with little rotation ``b`` stays at its prior and the
    tilt's covariance keeps it (:meth:`covariance`)."""

    def __init__(self, tilt_noise: float, tilt_floor: float = 0.0) -> None:
        self.tilt_noise = float(tilt_noise)
        self.tilt_floor = float(tilt_floor)
        self.reset()

    def reset(self) -> None:
        self.anchored = False
        self._r_wb0 = np.eye(3)
        self._r_pb0 = np.eye(3)
        self._t = np.zeros((3, 3, 3))       # Σ w R_pb[i, j] a[l]
        self._sr = np.zeros((3, 3))         # Σ w R_pb
        self._sa = np.zeros(3)              # Σ w a
        self._wsum = 0.0
        self._cache: tuple | None = None
        self._cov_cache: tuple | None = None

    def _add(self, w: float, r_pb: NDArray, a: NDArray) -> None:
        self._t += w * np.einsum("ij,l->ijl", r_pb, a)
        self._sr += w * r_pb
        self._sa += w * a
        self._wsum += w
        self._cache = self._cov_cache = None

    def anchor(self, r_wb: NDArray, r_pb: NDArray, tilt_var: float) -> None:
        """Fix the gauge: the panorama's frame is where the filter (``r_wb``) put the body
        when the camera saw it at ``r_pb``; the filter's up then is the first reading of
        the panorama's up, with the filter's tilt variance ``tilt_var`` (rad²): the
        accelerometer's readings refine it from there (one reading alone is worse)."""
        self._r_wb0 = np.array(r_wb, dtype=float)
        self._r_pb0 = np.array(r_pb, dtype=float)
        self.anchored = True
        self._add(1.0 / max(float(tilt_var), 1e-12), self._r_pb0, self._r_wb0[2, :])

    def observe(self, r_pb: NDArray, accel: NDArray, gravity: float, share: float) -> None:
        """One registered frame's specific force ``accel`` (m/s², body, bias removed);
        ``share``: the fraction of an independent reading it is worth (the time since the
        previous frame over the motion's correlation time, at most 1)."""
        n = float(np.linalg.norm(accel))
        if not n > 0.0 or not math.isfinite(n):
            return
        w = share / (self.tilt_noise ** 2 + (n / gravity - 1.0) ** 2)
        self._add(w, np.asarray(r_pb, float), np.asarray(accel, float) / n)

    def _solve(self, x: NDArray) -> tuple[NDArray, NDArray]:
        """``(u, C_u)``: the panorama's up (unit, panorama axes) and its covariance (the
        least squares' ``u`` block) for the mounting correction ``x``."""
        key = x.tobytes()
        if self._cache is not None and self._cache[0] == key:
            return self._cache[1], self._cache[2]
        n = np.zeros((6, 6))
        n[0:3, 0:3] = self._wsum * np.eye(3)
        n[0:3, 3:6] = self._sr @ x
        n[3:6, 0:3] = n[0:3, 3:6].T
        n[3:6, 3:6] = self._wsum * np.eye(3)
        r = np.empty(6)
        r[0:3] = np.einsum("ijl,jl->i", self._t, x)
        r[3:6] = self._sa
        if self.tilt_floor > 0.0:
            n[3:6, 3:6] += np.eye(3) / self.tilt_floor ** 2
            cov = np.linalg.inv(n)
            sol = cov @ r
        else:                                   # no body-fixed error: u alone
            cov = np.zeros((6, 6))
            cov[0:3, 0:3] = np.eye(3) / self._wsum
            sol = np.concatenate([r[0:3] / self._wsum, np.zeros(3)])
        u = sol[0:3]
        nrm = float(np.linalg.norm(u))
        u = u / nrm if nrm > 0.0 else u
        self._cache = (key, u, cov[0:3, 0:3])
        return u, cov[0:3, 0:3]

    def rotation(self, x: NDArray) -> NDArray:
        """``R_wp`` (3×3) for the mounting correction ``x``."""
        r_wp0 = self._r_wb0 @ (self._r_pb0 @ x).T
        if self._wsum <= 0.0:
            return r_wp0
        up_p, _ = self._solve(x)
        if not float(up_p @ up_p) > 0.0:
            return r_wp0
        v = r_wp0 @ up_p
        return _rotation_between(v, _Z) @ r_wp0

    def noise_covariance(self) -> NDArray:
        """The tilt's covariance (rad², world axes) from the readings' noise alone
        (``1 / Σw`` on the two horizontal axes, none about the vertical): what one frame's
        measurement inherits as its own."""
        var = 1.0 / self._wsum if self._wsum > 0.0 else 1.0
        return np.diag([var, var, 0.0])

    def covariance(self, x: NDArray) -> NDArray:
        """The tilt's covariance (rad², world axes), the accelerometer's body-fixed error
        included (the least squares' ``u`` block turned into the world, its vertical
        removed: the heading is the gauge, the up's length is not a rotation)."""
        if self._wsum <= 0.0:
            return np.diag([1.0, 1.0, 0.0])
        key = x.tobytes()
        if self._cov_cache is not None and self._cov_cache[0] == key:
            return self._cov_cache[1].copy()     # (published with every sample)
        _, c = self._solve(x)
        r = self.rotation(x)
        cw = r @ c @ r.T
        cw[2, :] = 0.0
        cw[:, 2] = 0.0
        self._cov_cache = (key, cw)
        return cw.copy()

    def tilt(self, x: NDArray) -> float:
        """Angle (rad) between the panorama's up and the world's, ``R_wp``'s tilt."""
        return float(math.acos(min(1.0, max(-1.0, float(self.rotation(x)[2, 2])))))


class CameraMounting:
    """The error ``X`` of the camera–IMU rotation the stitcher assumes (body side), learnt
    from the rotations between frames (see the module text)."""

    def __init__(self, prior_std: float) -> None:
        self.prior_std = float(prior_std)
        self.reset()

    def reset(self) -> None:
        lam = 0.0 if self.prior_std <= 0.0 else 1.0 / (2.0 * self.prior_std ** 2)
        self._m = lam * np.eye(3)                       # Σ w a gᵀ + λ I
        self._info = (np.eye(3) / self.prior_std ** 2 if self.prior_std > 0.0
                      else np.full((3, 3), 0.0))
        self.x = np.eye(3)

    @property
    def learning(self) -> bool:
        return self.prior_std > 0.0

    def covariance(self) -> NDArray:
        """Covariance (rad², body axes) of ``X``; 0 when it is not learnt."""
        if not self.learning:
            return np.zeros((3, 3))
        return np.linalg.inv(self._info)

    def observe(self, g: NDArray, a: NDArray, var: float) -> None:
        """One pair of frames: the gyro's rotation vector ``g`` and the camera's ``a``
        (rad, body axes at the first frame), ``var`` the variance of their difference."""
        if not self.learning:
            return
        w = 1.0 / var
        self._m += w * np.outer(a, g)
        gg = float(g @ g)
        self._info += w * (gg * np.eye(3) - np.outer(g, g))
        u, _, vt = np.linalg.svd(self._m)
        d = np.sign(np.linalg.det(u @ vt)) or 1.0
        self.x = u @ np.diag([1.0, 1.0, d]) @ vt

    def error_deg(self) -> float:
        """Angle (degrees) of the learnt correction."""
        return math.degrees(float(np.linalg.norm(quat.to_rotvec(quat.from_matrix(self.x)))))


def _unstash(q: NDArray, P: NDArray, mem: NDArray) -> None:
    """The heading variance the cap kept aside (``MEM_HEADING_EXTRA``), back into ``P``."""
    extra = float(mem[ref.MEM_HEADING_EXTRA])
    if extra <= 0.0:
        return
    u = quat.to_matrix(q)[2, :]               # the world's up in body axes: Rᵀ ẑ
    v = float(u @ P[0:3, 0:3] @ u)
    f = math.sqrt((v + extra) / v) if v > 0.0 else 1.0
    t = np.eye(P.shape[0])
    t[0:3, 0:3] += (f - 1.0) * np.outer(u, u)
    P[:] = t @ P @ t.T
    mem[ref.MEM_HEADING_EXTRA] = 0.0


def _set_heading(q: NDArray, P: NDArray, mem: NDArray, q_meas: NDArray, var: float) -> None:
    """Turn ``q`` about the world vertical onto ``q_meas``'s heading and make the heading
    independent of the rest of the state with variance ``var`` (after a filter start,
    whose heading is 0 with no variance: it was relative, the panorama's is not)."""
    d = quat.rotate(quat.multiply(q_meas, quat.conjugate(q)), [1.0, 0.0, 0.0])
    phi = math.atan2(d[1], d[0]) if abs(d[2]) < 0.99 else 0.0
    q[:] = quat.normalize(quat.multiply(quat.from_rotvec(phi * _Z), q))
    u = quat.rotate_inverse(q, _Z)
    t = np.eye(P.shape[0])
    t[0:3, 0:3] -= np.outer(u, u)
    P[:] = t @ P @ t.T
    P[0:3, 0:3] += var * np.outer(u, u)
    mem[ref.MEM_HEADING_EXTRA] = 0.0


def _set_attitude(q: NDArray, P: NDArray, mem: NDArray, q_meas: NDArray,
                  r_body: NDArray) -> None:
    """The attitude set to ``q_meas``, independent of the rest of the state, with the
    measurement's covariance ``r_body`` (body axes)."""
    q[:] = quat.normalize(q_meas)
    P[0:3, :] = 0.0
    P[:, 0:3] = 0.0
    P[0:3, 0:3] = 0.5 * (r_body + r_body.T)
    mem[ref.MEM_HEADING_EXTRA] = 0.0


def rotation_update(q: NDArray, x: NDArray, P: NDArray, mem: NDArray, q_meas: NDArray,
                    r_body: NDArray, p: FilterParams) -> tuple[bool, float]:
    """The filter's update with a measured body→world attitude ``q_meas`` of noise
    covariance ``r_body`` (rad², body axes), in place (see the module text). Returns
    ``(used, distance)``: whether it passed the gate, and its Mahalanobis distance in
    standard deviations. A rejected measurement changes nothing but the heading variance
    the cap had kept aside, now in ``P`` (the published covariance is the same)."""
    _unstash(q, P, mem)
    nu = _qlog(_qmul(_qconj(q), q_meas))
    s = P[0:3, 0:3] + r_body
    sinv_nu = np.linalg.solve(s, nu)
    dist = math.sqrt(max(float(nu @ sinv_nu), 0.0))
    if not dist <= p.camera_gate:
        mem[ref.MEM_HEADING_EXTRA] += ref.cap_heading(q, P, p.max_heading_std)
        return False, dist
    hp = P[0:3, :]
    k = np.linalg.solve(s, hp).T
    dx = k @ nu
    kh = k @ hp
    P += k @ s @ k.T - kh - kh.T
    P[:] = 0.5 * (P + P.T)
    q[:] = _qnorm(_qmul(q, _qexp(dx[0:3])))
    x += dx[3:]
    np.clip(x[3:6], -p.max_gyro_scale_error, p.max_gyro_scale_error, out=x[3:6])
    np.clip(x[9:12], -p.max_accel_bias, p.max_accel_bias, out=x[9:12])
    mem[ref.MEM_HEADING_EXTRA] += ref.cap_heading(q, P, p.max_heading_std)
    return True, dist


class CameraFusion:
    """What the filter keeps for the camera: the panorama's frame, the mounting
    correction, the previous registered frame (for the mounting) and the counters.

    :meth:`fuse` applies one registered rotation to a filter state at the rotation's own
    stamp (the caller, :class:`~.delayed.DelayedFilter`, restores that state first)."""

    def __init__(self, params: FilterParams) -> None:
        self.params = params
        self.frame = PanoramaFrame(params.camera_map_tilt_noise,
                                   params.camera_map_tilt_floor)
        self.mounting = CameraMounting(params.camera_extrinsic_std)
        self.counters: dict[str, int] = {}
        #: the learnt camera clock offset (s, on top of camera_time_offset) and its variance
        self.time_offset = 0.0
        self.time_offset_var = params.camera_time_offset_std ** 2
        self._rejected: list[tuple[float, NDArray]] = []  # a run of rejections: t, ν (world)
        self.realign = True             # the filter's heading is not yet the panorama's
        self._prev: tuple[float, NDArray, NDArray] | None = None   # t, q_post, R_pb
        self.last_distance = math.nan
        self._tilt_t = -math.inf
        #: the attitudes the last used frames measured: (stamp, q_meas), by stamp
        self._seen: list[tuple[float, NDArray]] = []

    def filter_restarted(self) -> None:
        """The filter started again (heading 0, relative): the next frame sets it."""
        self.realign = True
        self._prev = None
        self._seen.clear()

    def count(self, result: CameraResult) -> CameraResult:
        self.counters[result.value] = self.counters.get(result.value, 0) + 1
        return result

    def measurement(self, r_pb: NDArray) -> tuple[NDArray, NDArray]:
        """The attitude the frame measures (quaternion) and the part of its covariance
        that the panorama's frame and the mounting add, in world axes and body axes:
        ``(q_meas, r_wp_world, r_x_body)``."""
        x = self.mounting.x
        r_wb = self.frame.rotation(x) @ r_pb @ x
        return _q_from_m(r_wb), self.frame.noise_covariance(), \
            self.mounting.covariance()

    def published_covariance(self) -> NDArray:
        """What the published orientation covariance (rad², world axes) carries on top of
        the filter's once the camera is in the loop: the panorama frame's tilt covariance,
        the accelerometer's body-fixed error included (:meth:`PanoramaFrame.covariance`).
        The frames all share that error, so only its noise part is weighted into each
        update (the filter's covariance would average the rest away), and the attitude
        they give inherits it."""
        if not self.frame.anchored:
            return np.zeros((3, 3))
        return self.frame.covariance(self.mounting.x)

    def map_rotation(self) -> NDArray:
        """``R_wp`` as a quaternion (panorama→world, scalar first)."""
        return quat.normalize(quat.from_matrix(self.frame.rotation(self.mounting.x)))

    def map_tilt(self) -> float:
        """The panorama frame's tilt (rad) from the world's vertical."""
        return self.frame.tilt(self.mounting.x)

    def fuse(self, t: float, q: NDArray, x: NDArray, P: NDArray, mem: NDArray,
             q_pb: NDArray, accel: NDArray | None,
             variance: float = math.nan, rate: NDArray | None = None,
             gyro_missing_at: float = -math.inf) -> CameraResult:
        """One registered rotation ``q_pb`` (body→panorama) at stamp ``t``, against the
        filter state ``(q, x, P, mem)`` at that stamp (in place); ``accel`` the specific
        force there (m/s², body) or None; ``variance`` the registration's (rad² per axis,
        at least ``camera_noise²``); ``rate`` the body rate there (rad/s), for the
        camera clock; ``gyro_missing_at`` the stamp of the last IMU sample without a gyro
        reading (the rotation since then is not the gyro's: no mounting pair)."""
        p = self.params
        r_pb = quat.to_matrix(quat.normalize(q_pb))
        if not self.frame.anchored:
            rq = quat.to_matrix(q)
            c = rq @ P[0:3, 0:3] @ rq.T
            self.frame.anchor(rq, r_pb, 0.5 * (c[0, 0] + c[1, 1]))
            self.realign = False
            self._observe_tilt(t, r_pb, x, accel)
            self._prev = (t, q.copy(), r_pb)
            return self.count(CameraResult.ANCHORED)
        q_meas, c_world, c_x = self.measurement(r_pb)
        rq = quat.to_matrix(q)
        var = p.camera_noise ** 2
        if math.isfinite(variance) and variance > var:
            var = variance
        r_body = var * np.eye(3) + rq.T @ c_world @ rq + c_x
        w = np.zeros(3) if rate is None else np.asarray(rate, float)
        r_body += (self.time_offset_var + p.camera_time_noise ** 2) * np.outer(w, w)
        q_before = q.copy()
        s_before = P[0:3, 0:3] + r_body
        result = CameraResult.USED
        if self.realign:
            _set_heading(q, P, mem, q_meas, float(_Z @ (rq @ r_body @ rq.T) @ _Z))
            result = CameraResult.ALIGNED
        used, self.last_distance = rotation_update(q, x, P, mem, q_meas, r_body, p)
        if not used and result is CameraResult.USED:
            if not self._run_of_rejections(t, q, q_meas, r_body):
                # An outlier teaches nothing: the frame's tilt and mounting are not kept,
                # and the next frame pairs with the last one used.
                return self.count(CameraResult.REJECTED)
            _set_attitude(q, P, mem, q_meas, r_body)
            result = CameraResult.ALIGNED
        self._rejected.clear()
        self.realign = False
        self._remember(t, q_meas)
        # What this frame teaches the panorama's frame and the mounting, for the next
        # frames (this one was measured with what the frames before it taught).
        if result is CameraResult.USED and not (self._prev is not None
                                                and gyro_missing_at >= self._prev[0]):
            self._observe_mounting(t, q_before, r_pb)
            self._observe_clock(q_before, q_meas, w, s_before)
        self._observe_tilt(t, r_pb, x, accel)
        self._prev = (t, q.copy(), r_pb)
        return self.count(result)

    def _remember(self, t: float, q_meas: NDArray) -> None:
        """Keep a used frame's measured attitude for :meth:`rate_at` (the last few, by
        stamp: a late frame goes in its place)."""
        seen = self._seen
        seen.insert(self._seen_until(t), (t, np.array(q_meas, float)))
        if len(seen) > 8:
            del seen[0]

    def _seen_until(self, t: float) -> int:
        """How many of the kept frames are stamped at or before ``t``."""
        return bisect.bisect_right(self._seen, t, key=lambda e: e[0])

    def rate_at(self, t: float) -> NDArray | None:
        """The body's rate (rad/s, body axes) at stamp ``t`` as the camera saw it: the
        rotation between the two last used frames stamped at or before ``t``, over their
        interval; None unless both are within :data:`CAMERA_RATE_SPAN` (a stand-in for
        a missing gyro sample, not a measurement of the filter)."""
        seen = self._seen
        k = self._seen_until(t)
        if k < 2:
            return None
        (t0, q0), (t1, q1) = seen[k - 2], seen[k - 1]
        if not (t - t1 <= CAMERA_RATE_SPAN and 0.0 < t1 - t0 <= CAMERA_RATE_SPAN):
            return None
        return _qlog(_qmul(_qconj(q0), q1)) / (t1 - t0)

    def _run_of_rejections(self, t: float, q: NDArray, q_meas: NDArray,
                           r_body: NDArray) -> bool:
        """This rejected frame and the ones just before it: whether they have agreed with
        each other for :data:`REALIGN_TIME` (the filter is off by what they all say: a
        lasting disagreement, not an outlier)."""
        nu_w = quat.to_matrix(q) @ _qlog(_qmul(_qconj(q), q_meas))
        if self._rejected:
            rq = quat.to_matrix(q)
            c = 2.0 * rq @ r_body @ rq.T
            d = nu_w - self._rejected[-1][1]
            if float(d @ np.linalg.solve(c, d)) > (3.0 * self.params.camera_gate) ** 2:
                self._rejected.clear()          # they disagree: outliers, not a motion
        self._rejected.append((t, nu_w))
        return t - self._rejected[0][0] >= REALIGN_TIME

    def _observe_clock(self, q: NDArray, q_meas: NDArray, w: NDArray, s: NDArray) -> None:
        """The frame's timing: its innovation ``ν`` against ``ω ε`` (a frame ``ε`` late),
        a scalar Kalman update of the learnt offset (``s``: the innovation's covariance
        without the offset's own part)."""
        v = self.time_offset_var
        if not v > 0.0 or not float(w @ w) > 0.0:
            return
        nu = _qlog(_qmul(_qconj(q), q_meas))
        s0 = s - v * np.outer(w, w)
        hs = np.linalg.solve(s0, w)                 # S⁻¹ ω
        info = float(w @ hs)                         # ωᵀ S⁻¹ ω
        k = v / (1.0 + v * info)                     # (1/v + ωᵀS⁻¹ω)⁻¹
        self.time_offset -= k * float(hs @ nu)      # ν ≈ ω (δ̂ − δ)
        self.time_offset_var = k

    def _observe_tilt(self, t: float, r_pb: NDArray, x: NDArray,
                      accel: NDArray | None) -> None:
        """The frame's reading of the panorama's up; readings closer together than the
        body's velocity correlation time (``velocity_time``) share their weight (the
        accelerations of a motion are correlated over it)."""
        if accel is None:
            return
        last, self._tilt_t = self._tilt_t, t
        share = min(1.0, max(0.0, t - last) / self.params.velocity_time)
        self.frame.observe(r_pb, np.asarray(accel, float) - x[9:12], self.params.gravity,
                           share)

    def _observe_mounting(self, t: float, q: NDArray, r_pb: NDArray) -> None:
        """The previous registered frame and this one: the gyro's rotation between the
        filter's attitude just after that frame's update and just before this one's, the
        camera's between the two registrations."""
        prev = self._prev
        if prev is None or not self.mounting.learning:
            return
        dt = t - prev[0]
        if not 0.0 < dt <= 0.5:
            return
        g = _qlog(_qmul(_qconj(prev[1]), q))
        a = _mat_log(prev[2].T @ r_pb)
        p = self.params
        var = (2.0 * p.camera_noise ** 2 + p.gyro_noise_density ** 2 * dt
               + p.gyro_rate_noise ** 2 * float(g @ g) / dt)
        if float(np.sum((a - self.mounting.x @ g) ** 2)) > 25.0 * 3.0 * var:
            return                        # not the gyro's rotation (beyond 5σ): skipped
        self.mounting.observe(g, a, var)
