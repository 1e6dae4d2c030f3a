"""The world frame a published orientation is expressed in, and the heading offsets.

The filter's world is ENU (REP 103: x east, y north, z up), with magnetic north along +y
once a magnetometer has been used (:mod:`.magnetometer`). What the ukf node publishes is

``q_out = W ⊗ Rz(yaw_offset − declination) ⊗ q``   (body→world, scalar-first),

* ``Rz(a)`` a rotation by ``a`` radians about the ENU up axis;
* ``declination`` (rad, east positive: magnetic north lies that far clockwise of true
  north) turns the magnetic-north frame into a true-north one: a compass heading
  (clockwise from north) gains ``declination``, the ENU yaw (counter-clockwise from east)
  loses it. This is imu_filter_madgwick's ``yaw_offset − declination`` in ENU. It applies
  only while the heading is absolute (set from the field); without a magnetometer the
  heading is relative and the node applies ``yaw_offset`` alone;
* ``W`` the change of world axes, the body frame (the IMU's own, REP 103 x forward, y
  left, z up) unchanged, as imu_tools' filters do:

  - ``enu``: ``W = (1, 0, 0, 0)``;
  - ``ned`` (x north, y east, z down): ``x_ned = y_enu, y_ned = x_enu, z_ned = −z_enu``,
    a half turn about ``(1, 1, 0)/√2``: ``W = (0, √½, √½, 0)``; for ``q = (w, x, y, z)``,
    ``W ⊗ q = √½ (−(x + y), w + z, w − z, y − x)``. A body facing north, level
    (ENU ``(√½, 0, 0, √½)``), is ``(0, 1, 0, 0)`` in NED: a half turn about north, since
    its y points west and its z up;
  - ``nwu`` (x north, y west, z up): ``x_nwu = y_enu, y_nwu = −x_enu``, a quarter turn
    about up by −90°: ``W = (√½, 0, 0, −√½)``.

The 3×3 orientation covariance (a rotation-vector error about the fixed world axes) turns
with the same rotations: ``C_out = M C Mᵀ``, ``M`` the matrix of ``W ⊗ Rz(·)``.
"""
from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

from .. import quaternion as quat

__all__ = ["WORLD_FRAMES", "world_axes", "world_rotation", "yaw_rotation", "output_rotation",
           "apply_rotation"]

_H = math.sqrt(0.5)

#: ``world_frame`` value → ``W`` (scalar-first), the ENU→that-frame rotation of the world.
WORLD_FRAMES: dict[str, tuple[float, float, float, float]] = {
    "enu": (1.0, 0.0, 0.0, 0.0),
    "ned": (0.0, _H, _H, 0.0),
    "nwu": (_H, 0.0, 0.0, -_H),
}


def world_axes(value: object) -> str | None:
    """The axes a ``world_frame`` value names, as a key of :data:`WORLD_FRAMES`, in any
    case (``NED``, ``Ned`` and ``ned`` are NED: imu_filter_madgwick's users write either);
    None when it names none (the node then takes it as a frame id)."""
    if not isinstance(value, str):
        return None
    key = value.strip().lower()
    return key if key in WORLD_FRAMES else None


def world_rotation(name: str) -> NDArray[np.float64]:
    """``W`` for ``name`` (``enu``, ``ned``, ``nwu``, any case); KeyError for anything
    else."""
    axes = world_axes(name)
    if axes is None:
        raise KeyError(name)
    return np.array(WORLD_FRAMES[axes], dtype=np.float64)


def yaw_rotation(angle: float) -> NDArray[np.float64]:
    """``Rz(angle)``: a rotation by ``angle`` rad about the ENU up axis."""
    return np.array([math.cos(0.5 * angle), 0.0, 0.0, math.sin(0.5 * angle)])


def output_rotation(world_frame: str, yaw: float) -> NDArray[np.float64] | None:
    """``W ⊗ Rz(yaw)``, or None when it is the identity (ENU, no offset: the orientation
    is published as the filter has it, bit for bit)."""
    if world_frame == "enu" and yaw == 0.0:
        return None
    return quat.multiply(world_rotation(world_frame), yaw_rotation(yaw))


def apply_rotation(a: NDArray[np.float64] | None, q: NDArray[np.float64],
                   cov: NDArray[np.float64] | None = None
                   ) -> tuple[NDArray[np.float64], NDArray[np.float64] | None]:
    """``(a ⊗ q, M cov Mᵀ)`` with ``M`` the matrix of ``a`` (``a`` None: unchanged)."""
    if a is None:
        return q, cov
    out = quat.multiply(a, q)
    if cov is None:
        return out, None
    m = quat.to_matrix(a)
    return out, m @ cov @ m.T
