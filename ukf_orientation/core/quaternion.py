"""Unit-quaternion algebra, vectorised over leading axes.

Convention used everywhere in the core
--------------------------------------
* A quaternion is an array ``[..., 4]`` in **scalar-first** order ``(w, x, y, z)``.
  ROS messages use ``(x, y, z, w)``; convert only at the message layer with
  :func:`to_xyzw` / :func:`from_xyzw`.
* An orientation ``q`` is the **body→world** rotation: ``rotate(q, v_body)`` gives the
  same vector expressed in the world frame (world z up, REP 103). This is the same
  convention as the Vicon ``rots`` matrices: ``R = to_matrix(q)``, ``v_world = R @ v_body``.
* Composition is the Hamilton product: ``multiply(a, b)`` applies ``b`` first, then ``a``
  (``R(a ⊗ b) = R(a) @ R(b)``).
* Rotation vectors (axis × angle, radians) map to quaternions by :func:`from_rotvec`.

Every function accepts any number of leading axes and broadcasts them.
"""
from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

__all__ = [
    "identity", "normalize", "conjugate", "multiply", "rotate", "rotate_inverse",
    "from_rotvec", "to_rotvec", "to_matrix", "from_matrix", "to_euler", "from_euler",
    "angle_between", "slerp", "interpolate", "canonical", "to_xyzw", "from_xyzw",
    "best_left_rotation",
]

Array = NDArray[np.float64]


def _asq(q: ArrayLike) -> Array:
    a = np.asarray(q, dtype=np.float64)
    if a.shape[-1:] != (4,):
        raise ValueError(f"a quaternion array needs a last axis of length 4, got shape {a.shape}")
    return a


def identity(shape: tuple[int, ...] = ()) -> Array:
    """Identity quaternion(s) ``(1, 0, 0, 0)`` with the given leading shape."""
    q = np.zeros(shape + (4,))
    q[..., 0] = 1.0
    return q


def normalize(q: ArrayLike) -> Array:
    """Scale to unit norm."""
    a = _asq(q)
    return a / np.linalg.norm(a, axis=-1, keepdims=True)


def conjugate(q: ArrayLike) -> Array:
    """Conjugate ``(w, -x, -y, -z)``: the inverse of a unit quaternion."""
    a = _asq(q).copy()
    a[..., 1:] *= -1.0
    return a


def canonical(q: ArrayLike) -> Array:
    """The sign representative with ``w >= 0`` (``q`` and ``-q`` are the same rotation)."""
    a = _asq(q)
    return np.where(a[..., :1] < 0.0, -a, a)


def multiply(a: ArrayLike, b: ArrayLike) -> Array:
    """Hamilton product ``a ⊗ b`` (rotation ``b`` first, then ``a``)."""
    a = _asq(a)
    b = _asq(b)
    aw, ax, ay, az = np.moveaxis(a, -1, 0)
    bw, bx, by, bz = np.moveaxis(b, -1, 0)
    return np.stack([
        aw * bw - ax * bx - ay * by - az * bz,
        aw * bx + ax * bw + ay * bz - az * by,
        aw * by - ax * bz + ay * bw + az * bx,
        aw * bz + ax * by - ay * bx + az * bw,
    ], axis=-1)


def rotate(q: ArrayLike, v: ArrayLike) -> Array:
    """Rotate vectors ``v [..., 3]`` by unit quaternions ``q``: body→world for an orientation."""
    q = _asq(q)
    v = np.asarray(v, dtype=np.float64)
    w = q[..., :1]
    u = q[..., 1:]
    t = 2.0 * np.cross(u, v)
    return v + w * t + np.cross(u, t)


def rotate_inverse(q: ArrayLike, v: ArrayLike) -> Array:
    """Rotate by the inverse of ``q``: world→body for an orientation."""
    return rotate(conjugate(q), v)


def from_rotvec(r: ArrayLike) -> Array:
    """Quaternion of rotation vector(s) ``r [..., 3]`` (axis × angle, radians)."""
    r = np.asarray(r, dtype=np.float64)
    theta = np.linalg.norm(r, axis=-1, keepdims=True)
    half = 0.5 * theta
    # sin(θ/2)/θ with its series near 0 (avoids 0/0).
    small = theta < 1e-8
    k = np.where(small, 0.5 - theta * theta / 48.0, np.sin(half) / np.where(small, 1.0, theta))
    return np.concatenate([np.cos(half), k * r], axis=-1)


def to_rotvec(q: ArrayLike) -> Array:
    """Rotation vector (axis × angle, radians, angle in [0, π]) of unit quaternion(s)."""
    q = canonical(q)
    w = np.clip(q[..., :1], -1.0, 1.0)
    s = np.linalg.norm(q[..., 1:], axis=-1, keepdims=True)
    angle = 2.0 * np.arctan2(s, w)
    small = s < 1e-12
    k = np.where(small, 2.0 / np.where(small, w, 1.0), angle / np.where(small, 1.0, s))
    return k * q[..., 1:]


def _matrix_rows(w, x, y, z):
    """The rotation matrix of a unit quaternion, row by row (scalars or arrays)."""
    return ((1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)),
            (2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)),
            (2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)))


def to_matrix(q: ArrayLike) -> Array:
    """Rotation matrices ``[..., 3, 3]`` of unit quaternions (body→world for an orientation).

    One quaternion (shape ``(4,)``) takes the scalar path: a few microseconds, where the
    vectorised one costs ~25 (the ukf node and the stitcher call it once per message)."""
    q = _asq(q)
    if q.ndim == 1:
        return np.array(_matrix_rows(*q.tolist()))
    w, x, y, z = np.moveaxis(q, -1, 0)
    return np.stack([np.stack(row, -1) for row in _matrix_rows(w, x, y, z)], -2)


def from_matrix(m: ArrayLike) -> Array:
    """Unit quaternions (``w >= 0``) of rotation matrices ``[..., 3, 3]``.

    Uses the numerically stable largest-diagonal branch (Shepperd's method) per element.
    """
    m = np.asarray(m, dtype=np.float64)
    if m.shape[-2:] != (3, 3):
        raise ValueError(f"rotation matrices need trailing shape (3, 3), got {m.shape}")
    tr = m[..., 0, 0] + m[..., 1, 1] + m[..., 2, 2]
    cand = np.stack([tr, m[..., 0, 0], m[..., 1, 1], m[..., 2, 2]], -1)
    best = np.argmax(cand, axis=-1)
    q = np.empty(m.shape[:-2] + (4,))
    # Branch 0: w largest.
    s = np.sqrt(np.maximum(1.0 + tr, 1e-300)) * 2.0
    b0 = np.stack([0.25 * s, (m[..., 2, 1] - m[..., 1, 2]) / s,
                   (m[..., 0, 2] - m[..., 2, 0]) / s, (m[..., 1, 0] - m[..., 0, 1]) / s], -1)
    s = np.sqrt(np.maximum(1.0 + m[..., 0, 0] - m[..., 1, 1] - m[..., 2, 2], 1e-300)) * 2.0
    b1 = np.stack([(m[..., 2, 1] - m[..., 1, 2]) / s, 0.25 * s,
                   (m[..., 0, 1] + m[..., 1, 0]) / s, (m[..., 0, 2] + m[..., 2, 0]) / s], -1)
    s = np.sqrt(np.maximum(1.0 + m[..., 1, 1] - m[..., 0, 0] - m[..., 2, 2], 1e-300)) * 2.0
    b2 = np.stack([(m[..., 0, 2] - m[..., 2, 0]) / s, (m[..., 0, 1] + m[..., 1, 0]) / s,
                   0.25 * s, (m[..., 1, 2] + m[..., 2, 1]) / s], -1)
    s = np.sqrt(np.maximum(1.0 + m[..., 2, 2] - m[..., 0, 0] - m[..., 1, 1], 1e-300)) * 2.0
    b3 = np.stack([(m[..., 1, 0] - m[..., 0, 1]) / s, (m[..., 0, 2] + m[..., 2, 0]) / s,
                   (m[..., 1, 2] + m[..., 2, 1]) / s, 0.25 * s], -1)
    for i, b in enumerate((b0, b1, b2, b3)):
        sel = best == i
        q[sel] = b[sel]
    return canonical(normalize(q))


def to_euler(q: ArrayLike) -> Array:
    """Roll, pitch, yaw (radians) of body→world quaternions, ZYX order (REP 103).

    ``R = Rz(yaw) @ Ry(pitch) @ Rx(roll)``; pitch in [-π/2, π/2].
    """
    q = _asq(q)
    w, x, y, z = np.moveaxis(q, -1, 0)
    sp = 2 * (w * y - z * x)
    roll = np.arctan2(2 * (w * x + y * z), 1 - 2 * (x * x + y * y))
    pitch = np.arcsin(np.clip(sp, -1.0, 1.0))
    yaw = np.arctan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))
    # At pitch ±90° only yaw ∓ roll is defined: report roll 0 and put it all in yaw.
    lock = np.abs(sp) > 1.0 - 1e-12
    if np.any(lock):
        roll = np.where(lock, 0.0, roll)
        yaw = np.where(lock, np.angle(np.exp(2j * np.arctan2(z, w))), yaw)
    return np.stack([roll, pitch, yaw], -1)


def from_euler(rpy: ArrayLike) -> Array:
    """Body→world quaternions of roll, pitch, yaw (radians), ZYX order (inverse of to_euler)."""
    rpy = np.asarray(rpy, dtype=np.float64)
    hr, hp, hy = np.moveaxis(rpy * 0.5, -1, 0)
    cr, sr, cp, sp, cy, sy = np.cos(hr), np.sin(hr), np.cos(hp), np.sin(hp), np.cos(hy), np.sin(hy)
    return np.stack([
        cr * cp * cy + sr * sp * sy,
        sr * cp * cy - cr * sp * sy,
        cr * sp * cy + sr * cp * sy,
        cr * cp * sy - sr * sp * cy,
    ], -1)


def angle_between(a: ArrayLike, b: ArrayLike) -> Array:
    """Geodesic angle (radians, in [0, π]) between rotations; sign-invariant (q ≡ -q)."""
    d = np.abs(np.sum(normalize(a) * normalize(b), axis=-1))
    return 2.0 * np.arccos(np.clip(d, 0.0, 1.0))


def best_left_rotation(q_a: ArrayLike, q_b: ArrayLike) -> Array:
    """The one rotation ``G`` that best maps the quaternions ``q_a`` ``(N, 4)`` onto
    ``q_b`` from the left (``G ⊗ q_a ≈ q_b``; chordal least squares: the principal
    eigenvector of ``Σ g gᵀ`` over ``g = q_b ⊗ q_a⁻¹``), with ``w >= 0``."""
    g = normalize(multiply(_asq(q_b), conjugate(q_a)))
    vals, vecs = np.linalg.eigh(g.T @ g)
    return canonical(vecs[:, int(np.argmax(vals))])


def slerp(a: ArrayLike, b: ArrayLike, t: ArrayLike) -> Array:
    """Spherical linear interpolation from ``a`` (t=0) to ``b`` (t=1) along the short arc."""
    a = normalize(a)
    b = normalize(b)
    t = np.asarray(t, dtype=np.float64)[..., None]
    d = np.sum(a * b, axis=-1, keepdims=True)
    b = np.where(d < 0.0, -b, b)
    d = np.abs(d)
    theta = np.arccos(np.clip(d, -1.0, 1.0))
    s = np.sin(theta)
    lin = s < 1e-9
    safe = np.where(lin, 1.0, s)
    wa = np.where(lin, 1.0 - t, np.sin((1.0 - t) * theta) / safe)
    wb = np.where(lin, t, np.sin(t * theta) / safe)
    return normalize(wa * a + wb * b)


def interpolate(ts: ArrayLike, qs: ArrayLike, t: ArrayLike) -> Array:
    """Orientation at times ``t`` by slerp between the samples ``(ts, qs)`` (``ts``
    increasing, seconds); ``t`` outside ``[ts[0], ts[-1]]`` gets the end sample."""
    ts = np.asarray(ts, dtype=np.float64)
    qs = _asq(qs)
    t = np.asarray(t, dtype=np.float64)
    i = np.clip(np.searchsorted(ts, t, side="right") - 1, 0, len(ts) - 2)
    span = ts[i + 1] - ts[i]
    u = np.clip((t - ts[i]) / np.where(span > 0, span, 1.0), 0.0, 1.0)
    return slerp(qs[i], qs[i + 1], u)


def to_xyzw(q: ArrayLike) -> Array:
    """Scalar-first ``(w, x, y, z)`` → ROS message order ``(x, y, z, w)``."""
    q = _asq(q)
    return np.concatenate([q[..., 1:], q[..., :1]], -1)


def from_xyzw(q: ArrayLike) -> Array:
    """ROS message order ``(x, y, z, w)`` → scalar-first ``(w, x, y, z)``."""
    q = _asq(q)
    return np.concatenate([q[..., 3:], q[..., :3]], -1)
