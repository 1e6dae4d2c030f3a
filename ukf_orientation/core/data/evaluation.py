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
"""
from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np
from numpy.typing import NDArray

from .. import quaternion as quat

__all__ = ["Metrics", "align_heading", "evaluate", "pooled", "tilt_angle", "attitude_nees"]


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


def evaluate(est_ts: NDArray, est_q: NDArray, true_ts: NDArray, true_q: NDArray, *,
             align_seconds: float = 1.0) -> tuple[Metrics, dict[str, NDArray]]:
    """Metrics of an estimate against ground truth, and the aligned series for plotting
    (``t``, ``rpy_est``, ``rpy_true`` in radians, ``total`` and ``tilt`` in radians)."""
    est_ts = np.asarray(est_ts, dtype=np.float64)
    true_ts = np.asarray(true_ts, dtype=np.float64)
    inside = (true_ts >= est_ts[0]) & (true_ts <= est_ts[-1])
    if inside.sum() < 2:
        raise ValueError("the estimate and the ground truth do not overlap in time")
    t = true_ts[inside]
    qt = np.asarray(true_q)[inside]
    qe = quat.interpolate(est_ts, np.asarray(est_q), t)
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
    return m, {"t": t, "rpy_est": rpy_e, "rpy_true": rpy_t, "total": total, "tilt": tilt}
