"""Accuracy of an orientation estimate against Vicon ground truth.

Both are body→world. The estimate is interpolated (slerp) at the Vicon stamps that fall
inside the estimate's time span. Heading is unobservable without a magnetometer, so the
initial heading is removed first: the estimate is turned about world z by the yaw offset
that aligns it with Vicon over the first ``align_seconds`` of overlap.

Errors reported (RMS over the overlap, degrees):

* ``roll``, ``pitch``, ``yaw``: ZYX Euler angle differences, wrapped to ±180°;
* ``total``: the geodesic angle between the two rotations;
* ``tilt``: the angle between the true and the estimated gravity direction in the body
  frame (independent of heading).

The BROAD dataset's own metrics (Laidig et al., Data 6(7), 2021; :func:`broad_errors`,
:func:`broad_metrics`) compare sample by sample, with no interpolation and no heading
alignment: with the world-frame error quaternion ``e = q_est ⊗ q_trueᶜ`` (scalar-first),
inclination ``2·acos(√(e_w² + e_z²))``, heading ``2·atan(|e_z / e_w|)``, total
``2·acos(|e_w|)``; NaN truth rows are skipped. :func:`inclination_nees` is the attitude
NEES with heading excluded, for a 6-D estimate whose heading is arbitrary.
"""
from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np
from numpy.typing import NDArray

from .. import quaternion as quat

__all__ = ["Metrics", "align_heading", "evaluate", "pooled", "tilt_angle", "attitude_nees",
           "BroadMetrics", "broad_errors", "broad_metrics", "inclination_nees",
           "two_sided_alignment", "tilt_mounting"]


@dataclass(frozen=True)
class Metrics:
    """RMS errors in degrees and the number of ground-truth samples compared."""

    roll: float
    pitch: float
    yaw: float
    total: float
    tilt: float
    samples: int

    def as_dict(self) -> dict[str, float]:
        return asdict(self)


def pooled(parts: list[Metrics]) -> Metrics:
    """One :class:`Metrics` for several parts scored on their own (a stream whose filter
    started over, each part with its own heading alignment): every RMS over all the
    compared samples together, ``samples`` their sum."""
    n = sum(p.samples for p in parts)
    if n == 0:
        raise ValueError("nothing was compared")

    def rms(name: str) -> float:
        return float(np.sqrt(sum(p.samples * getattr(p, name) ** 2 for p in parts) / n))

    return Metrics(roll=rms("roll"), pitch=rms("pitch"), yaw=rms("yaw"), total=rms("total"),
                   tilt=rms("tilt"), samples=int(n))


def _yaw_quat(psi: NDArray | float) -> NDArray:
    psi = np.asarray(psi, dtype=np.float64)
    return np.stack([np.cos(psi / 2), 0 * psi, 0 * psi, np.sin(psi / 2)], -1)


def align_heading(q_est: NDArray, q_true: NDArray, n_align: int) -> NDArray:
    """``q_est`` turned about world z so that its heading matches ``q_true`` on average over
    the first ``n_align`` samples."""
    d = quat.multiply(q_true[:n_align], quat.conjugate(q_est[:n_align]))  # world-side offset
    # The yaw part of each offset: project onto rotations about z (w, z components).
    psi = 2.0 * np.arctan2(d[:, 3], d[:, 0])
    mean = np.arctan2(np.sin(psi).mean(), np.cos(psi).mean())
    return quat.multiply(_yaw_quat(mean), q_est)


def attitude_nees(q_est: NDArray, cov: NDArray, q_true: NDArray) -> NDArray:
    """Normalised estimation error squared of the attitude, per sample: ``eᵀ C⁻¹ e`` with
    ``e`` the rotation vector of ``q_true ⊗ q_est⁻¹`` (world axes, the convention of the
    published orientation covariance ``C``, ``(N, 3, 3)``). Heading is relative: the
    estimate (and its covariance) is first turned about world z to the truth's heading at
    the first sample. An honest covariance gives a mean of 3 (χ² with 3 degrees of
    freedom)."""
    d = quat.multiply(q_true[0], quat.conjugate(q_est[0]))
    yaw = _yaw_quat(2.0 * np.arctan2(d[3], d[0]))
    e = quat.to_rotvec(quat.multiply(q_true, quat.conjugate(quat.multiply(yaw, q_est))))
    rz = quat.to_matrix(yaw)
    c = rz @ cov @ rz.T
    return np.einsum("ni,nij,nj->n", e, np.linalg.inv(c), e)


def tilt_angle(q_a: NDArray, q_b: NDArray) -> NDArray:
    """Angle (rad) between the gravity directions in the body frame of two orientations."""
    up = np.array([0.0, 0.0, 1.0])
    ga = quat.rotate_inverse(q_a, up)
    gb = quat.rotate_inverse(q_b, up)
    return np.arccos(np.clip(np.sum(ga * gb, axis=-1), -1.0, 1.0))


def tilt_mounting(q_est: NDArray, q_true: NDArray) -> NDArray:
    """The constant body-side rotation ``M`` (a quaternion, scalar first) that best maps the
    estimate's gravity directions onto the truth's, in the body: ``q_est ⊗ M`` has the
    least squared tilt error against ``q_true`` over the samples (both ``(N, 4)``,
    body→world, at the same instants). It is the mounting between the estimator's body
    axes and the truth's (an IMU's and the motion-capture markers'), seen through gravity
    alone, so a heading error does not pull it (as it would the total angle's fit,
    :func:`two_sided_alignment`). Wahba's problem on the body-frame up vectors (Kabsch,
    by SVD); its rotation about the mean up direction is set only by how much the body
    tilts (near zero for a body that stays level)."""
    up = np.array([0.0, 0.0, 1.0])
    a = quat.rotate_inverse(np.asarray(q_est, float), up)      # the estimate's up, body
    b = quat.rotate_inverse(np.asarray(q_true, float), up)     # the truth's up, body
    u, _, vt = np.linalg.svd(a.T @ b)
    d = np.sign(np.linalg.det(u @ vt)) or 1.0
    r = u @ np.diag([1.0, 1.0, d]) @ vt        # r minimises Σ |rᵀ a − b|²: Mᵀ a ≈ b
    return quat.normalize(quat.from_matrix(r))


def evaluate(est_ts: NDArray, est_q: NDArray, true_ts: NDArray, true_q: NDArray, *,
             align_seconds: float | None = 1.0) -> tuple[Metrics, dict[str, NDArray]]:
    """Metrics of an estimate against ground truth, and the aligned series for plotting
    (``t``, ``rpy_est``, ``rpy_true`` in radians, ``total``, ``tilt`` and ``heading`` —
    BROAD's heading error, :func:`broad_errors` — in radians). ``align_seconds`` None: no
    heading alignment (an estimate whose heading is absolute, from a magnetometer, in the
    truth's frame)."""
    est_ts = np.asarray(est_ts, dtype=np.float64)
    true_ts = np.asarray(true_ts, dtype=np.float64)
    inside = (true_ts >= est_ts[0]) & (true_ts <= est_ts[-1])
    if inside.sum() < 2:
        raise ValueError("the estimate and the ground truth do not overlap in time")
    t = true_ts[inside]
    qt = np.asarray(true_q)[inside]
    qe = quat.interpolate(est_ts, np.asarray(est_q), t)
    if align_seconds is not None:
        n_align = max(1, int(np.searchsorted(t, t[0] + align_seconds)))
        qe = align_heading(qe, qt, n_align)
    rpy_e = quat.to_euler(qe)
    rpy_t = quat.to_euler(qt)
    d = np.angle(np.exp(1j * (rpy_e - rpy_t)))
    total = quat.angle_between(qe, qt)
    tilt = tilt_angle(qe, qt)
    rms = lambda x: float(np.degrees(np.sqrt(np.mean(np.square(x)))))  # noqa: E731
    m = Metrics(roll=rms(d[:, 0]), pitch=rms(d[:, 1]), yaw=rms(d[:, 2]), total=rms(total),
                tilt=rms(tilt), samples=int(t.size))
    return m, {"t": t, "rpy_est": rpy_e, "rpy_true": rpy_t, "total": total, "tilt": tilt,
               "heading": broad_errors(qe, qt)[1]}


def two_sided_alignment(q_est: NDArray, q_true: NDArray, iterations: int = 10,
                        ) -> tuple[NDArray, NDArray, NDArray]:
    """``(G, M, angles)``: the constant world rotation ``G`` and body rotation ``M`` that
    best map ``q_est`` onto ``q_true`` (``G ⊗ q_est ⊗ M ≈ q_true``, body→world,
    scalar-first; least squares in the angles: ``G`` from
    :func:`~ukf_orientation.core.quaternion.best_left_rotation`, then
    Gauss–Newton on both) and the angles (rad) left per sample. ``G`` is the two world
    frames' difference (a panorama's, a motion capture's); ``M`` the two body frames' (the
    IMU's axes and the markers' are never quite the same: 0.5–0.9° on the ESE650 board),
    which no estimator of the IMU's attitude can remove and a camera rendered in the
    markers' frame does not have. ``M`` is observable only if the body turns about more
    than one axis; otherwise its unobservable part stays at the identity."""
    q_est = np.asarray(q_est, dtype=np.float64)
    q_true = np.asarray(q_true, dtype=np.float64)
    g = quat.best_left_rotation(q_est, q_true)
    m = np.array([1.0, 0.0, 0.0, 0.0])
    for _ in range(max(0, int(iterations))):
        a = quat.multiply(quat.multiply(g, q_est), m)
        # body-side error e = log(q_true⁻¹ ⊗ a); exp(δg) ⊗ a ⊗ exp(δm) =
        # a ⊗ exp(Rᵀ δg) ⊗ exp(δm), so e moves by Rᵀ δg + δm to first order (R: a's
        # rotation matrix): the (δg, δm) that cancel e in least squares
        e = quat.to_rotvec(quat.multiply(quat.conjugate(q_true), a))
        r_t = np.transpose(quat.to_matrix(a), (0, 2, 1))          # Rᵀ per sample
        jac = np.concatenate([r_t, np.broadcast_to(np.eye(3), r_t.shape)], axis=2)
        jtj = np.einsum("nki,nkj->ij", jac, jac)
        jte = np.einsum("nki,nk->i", jac, e)
        step = -np.linalg.lstsq(jtj, jte, rcond=1e-9)[0]
        g = quat.normalize(quat.multiply(quat.from_rotvec(step[0:3]), g))
        m = quat.normalize(quat.multiply(m, quat.from_rotvec(step[3:6])))
        if float(step @ step) < 1e-20:
            break
    ang = quat.angle_between(quat.multiply(quat.multiply(g, q_est), m), q_true)
    return quat.canonical(g), quat.canonical(m), ang


# ---- the BROAD dataset's metrics -------------------------------------------------------------
@dataclass(frozen=True)
class BroadMetrics:
    """RMS errors in degrees over the scored samples (BROAD's definitions, see the module
    text) and their number. Without a magnetometer only ``inclination`` is comparable:
    the heading of a 6-D estimate is arbitrary."""

    inclination: float
    heading: float
    total: float
    samples: int

    def as_dict(self) -> dict[str, float]:
        return asdict(self)


def _error_quat(q_est: NDArray, q_true: NDArray) -> NDArray:
    q_est = np.asarray(q_est, dtype=np.float64)
    q_true = np.asarray(q_true, dtype=np.float64)
    if q_est.shape != q_true.shape or q_est.shape[-1:] != (4,):
        raise ValueError(f"q_est and q_true must both be (N, 4) scalar-first quaternions, "
                         f"got shapes {q_est.shape} and {q_true.shape}")
    return quat.multiply(quat.normalize(q_est), quat.conjugate(q_true))


def broad_errors(q_est: NDArray, q_true: NDArray) -> tuple[NDArray, NDArray, NDArray]:
    """Per-sample ``(inclination, heading, total)`` errors in radians of body→world
    scalar-first orientations against the truth, by BROAD's definitions with
    ``e = q_est ⊗ q_trueᶜ``: ``2·acos(√(e_w² + e_z²))``, ``2·atan(|e_z / e_w|)``,
    ``2·acos(|e_w|)``. NaN where the truth is NaN (lost)."""
    e = _error_quat(q_est, q_true)
    w, z = e[..., 0], e[..., 3]
    incl = 2.0 * np.arccos(np.clip(np.sqrt(w * w + z * z), 0.0, 1.0))
    heading = 2.0 * np.arctan2(np.abs(z), np.abs(w))
    total = 2.0 * np.arccos(np.clip(np.abs(w), 0.0, 1.0))
    return incl, heading, total


def broad_metrics(q_est: NDArray, q_true: NDArray,
                  mask: NDArray | None = None) -> BroadMetrics:
    """RMS of :func:`broad_errors` in degrees over ``mask`` (BROAD: the ``movement``
    samples; default all), skipping samples whose truth is NaN."""
    incl, heading, total = broad_errors(q_est, q_true)
    use = np.isfinite(incl)
    if mask is not None:
        mask = np.asarray(mask, dtype=bool)
        if mask.shape != use.shape:
            raise ValueError(f"mask must have shape {use.shape}, got {mask.shape}")
        use &= mask
    if not use.any():
        raise ValueError("no sample to score: the mask is empty or the truth is NaN there")
    rms = lambda x: float(np.degrees(np.sqrt(np.mean(np.square(x[use])))))  # noqa: E731
    return BroadMetrics(inclination=rms(incl), heading=rms(heading), total=rms(total),
                        samples=int(use.sum()))


def inclination_nees(q_est: NDArray, cov: NDArray, q_true: NDArray) -> NDArray:
    """Normalised estimation error squared of the inclination alone, per sample: a χ²
    with 2 degrees of freedom (mean 2 when the covariance is honest; divide by 2 for the
    per-dimension figure, the counterpart of :func:`attitude_nees` / 3).

    The heading is excluded sample by sample: the truth is turned about world z into the
    estimate's world frame by the twist of ``e = q_est ⊗ q_trueᶜ`` about z (the smallest
    heading correction), which leaves the error a horizontal rotation ``δ`` whose angle is
    BROAD's inclination error; the NEES is ``δ_xyᵀ C_xy⁻¹ δ_xy`` with ``C_xy`` the
    horizontal 2×2 block of the published world-axis orientation covariance ``cov``
    ``(N, 3, 3)`` (the inclination part: the heading's variance and its correlations drop
    out by marginalisation). NaN where the truth is NaN."""
    e = _error_quat(q_est, q_true)
    cov = np.asarray(cov, dtype=np.float64)
    if cov.shape != e.shape[:-1] + (3, 3):
        raise ValueError(f"cov must have shape {e.shape[:-1] + (3, 3)}, got {cov.shape}")
    twist = e * np.array([1.0, 0.0, 0.0, 1.0])
    norm = np.linalg.norm(twist, axis=-1, keepdims=True)
    twist = np.where(norm > 0, twist / np.where(norm > 0, norm, 1.0), quat.identity())
    swing = quat.multiply(e, quat.conjugate(twist))        # e = swing ⊗ twist; swing_z = 0
    d = quat.to_rotvec(swing)[..., :2]
    c = cov[..., :2, :2]
    return np.einsum("...i,...ij,...j->...", d, np.linalg.inv(c), d)
