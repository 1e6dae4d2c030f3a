"""Camera ↔ equirectangular-panorama geometry, a simple incremental panorama, and an
orientation buffer that pairs camera frames with interpolated orientations.

Pure numpy + OpenCV; nothing here imports rclpy.

Frames and conventions (the same everywhere in the package)
-----------------------------------------------------------
* **World**: z up (REP 103). An orientation ``q`` (scalar-first ``(w, x, y, z)``) is the
  body→world rotation, ``v_world = to_matrix(q) @ v_body`` (see :mod:`.quaternion`).
* **Body** (``imu_link``): x forward, y left, z up. The camera looks along body +x.
* **Camera link**: a body-like frame (x forward, y left, z up) fixed to the camera; the
  camera-to-body rotation ``R_body_camera`` (``camera_rotation``, default identity; the
  node builds it from ``camera_rpy`` with :func:`.quaternion.from_euler`) maps
  camera-link vectors into the body frame.
* **Camera optical frame** (REP 103 ``_optical``): z forward, x right, y down. So
  optical z = camera-link x, optical x = −camera-link y, optical y = −camera-link z
  (:data:`OPTICAL_TO_CAMERA`).
* **Pinhole model**: a ray ``(x, y, z)`` in the optical frame with ``z > 0`` hits the image at
  ``(fx x/z + cx, fy y/z + cy)``, where pixel ``(i, j)`` (column, row) has its centre at
  ``(i, j)``. From a horizontal field of view: ``fx = fy = (W/2) / tan(fov/2)``,
  ``cx = W/2 − 0.5``, ``cy = H/2 − 0.5``. This is the real perspective projection, not an
  equal-angle-per-pixel approximation.
* **Camera offset**: the camera sits about 10 cm above the IMU. For a scene many metres away
  the parallax of such an offset is far below a pixel, so the projection ignores it (pure
  rotation); the node keeps it only as a documented parameter.
* **Equirectangular canvas** ``W × H`` (2:1): the centre of pixel ``(u, v)`` (column, row)
  is the world direction ``(cos φ cos λ, cos φ sin λ, sin φ)`` with longitude
  ``λ = π − 2π (u + 0.5) / W`` and latitude ``φ = π/2 − π (v + 0.5) / H``. So the top row
  looks up (+z), the canvas centre looks along world +x, a quarter of the width looks along
  world +y (left), and the left and right borders are the ±180° seam (world −x).

Errors are :class:`ProjectionError` (bad camera or canvas parameters, bad frames).
"""
from __future__ import annotations

import bisect
import enum
import math
from dataclasses import dataclass

import cv2
import numpy as np
from numpy.typing import ArrayLike, NDArray

from .. import quaternion as quat
from ..errors import UkfOrientationError

__all__ = [
    "ProjectionError", "PinholeCamera", "OPTICAL_TO_CAMERA", "pixel_to_direction",
    "direction_to_pixel", "optical_to_world", "canvas_to_camera", "footprint", "render_view",
    "Panorama", "OrientationBuffer", "LookupStatus",
]

#: Rotation matrix from the camera optical frame (z forward, x right, y down) to the
#: camera link / body frame (x forward, y left, z up): its columns are the optical axes
#: expressed in the body frame.
OPTICAL_TO_CAMERA = np.array([[0.0, 0.0, 1.0],
                              [-1.0, 0.0, 0.0],
                              [0.0, -1.0, 0.0]])


class ProjectionError(UkfOrientationError):
    """Invalid camera, canvas or frame for the panorama projection."""


# --------------------------------------------------------------------------- camera

@dataclass(frozen=True)
class PinholeCamera:
    """An ideal pinhole camera (no distortion) of ``width × height`` pixels.

    Use :meth:`from_fov` for a horizontal field of view, or give ``fx, fy, cx, cy``
    (pixels; pixel centres at integer coordinates).
    """

    width: int
    height: int
    fx: float
    fy: float
    cx: float
    cy: float

    def __post_init__(self) -> None:
        if int(self.width) != self.width or int(self.height) != self.height \
                or self.width < 2 or self.height < 2:
            raise ProjectionError(
                f"camera image size must be whole pixels >= 2, got {self.width}x{self.height}")
        for name in ("fx", "fy", "cx", "cy"):
            if not math.isfinite(getattr(self, name)):
                raise ProjectionError(f"camera {name} must be finite, got {getattr(self, name)}")
        if self.fx <= 0 or self.fy <= 0:
            raise ProjectionError(
                f"camera focal lengths must be > 0 pixels, got fx={self.fx}, fy={self.fy}")
        if self.horizontal_fov_deg >= 179.0 or self.vertical_fov_deg >= 179.0:
            raise ProjectionError(
                f"camera field of view must be < 179 deg, got "
                f"{self.horizontal_fov_deg:.1f} x {self.vertical_fov_deg:.1f} deg "
                f"(focal length too short for the image, or cx/cy outside it)")

    @classmethod
    def from_fov(cls, width: int = 320, height: int = 240, fov_deg: float = 60.0) -> PinholeCamera:
        """Square pixels, principal point at the image centre, horizontal FOV ``fov_deg``."""
        if not (math.isfinite(fov_deg) and 1.0 <= fov_deg <= 170.0):
            raise ProjectionError(f"horizontal field of view must be in [1, 170] deg, got {fov_deg}")
        f = (width / 2.0) / math.tan(math.radians(fov_deg) / 2.0)
        return cls(int(width), int(height), f, f, width / 2.0 - 0.5, height / 2.0 - 0.5)

    @property
    def K(self) -> NDArray[np.float64]:
        """The 3×3 intrinsic matrix."""
        return np.array([[self.fx, 0.0, self.cx], [0.0, self.fy, self.cy], [0.0, 0.0, 1.0]])

    @property
    def horizontal_fov_deg(self) -> float:
        """Field of view across the image width (edge to edge of the outer pixels)."""
        left = math.atan((self.cx + 0.5) / self.fx)
        right = math.atan((self.width - 0.5 - self.cx) / self.fx)
        return math.degrees(left + right)

    @property
    def vertical_fov_deg(self) -> float:
        top = math.atan((self.cy + 0.5) / self.fy)
        bottom = math.atan((self.height - 0.5 - self.cy) / self.fy)
        return math.degrees(top + bottom)

    def rays(self) -> NDArray[np.float64]:
        """Optical-frame ray (not normalised, z = 1) through every pixel centre, ``(H, W, 3)``."""
        i = (np.arange(self.width) - self.cx) / self.fx
        j = (np.arange(self.height) - self.cy) / self.fy
        r = np.empty((self.height, self.width, 3))
        r[..., 0] = i[None, :]
        r[..., 1] = j[:, None]
        r[..., 2] = 1.0
        return r

    def project(self, d_optical: ArrayLike) -> tuple[NDArray, NDArray, NDArray]:
        """Image coordinates ``(x, y)`` of optical-frame directions and whether each is in
        front of the camera and inside the image (pixel edges, ``[-0.5, W - 0.5]``)."""
        d = np.asarray(d_optical, dtype=np.float64)
        z = d[..., 2]
        front = z > 1e-9
        zs = np.where(front, z, 1.0)
        x = self.fx * d[..., 0] / zs + self.cx
        y = self.fy * d[..., 1] / zs + self.cy
        inside = front & (x >= -0.5) & (x <= self.width - 0.5) & (y >= -0.5) & (y <= self.height - 0.5)
        return x, y, inside


def _rotation_matrix(camera_rotation: ArrayLike | None) -> NDArray[np.float64]:
    if camera_rotation is None:
        return np.eye(3)
    q = np.asarray(camera_rotation, dtype=np.float64)
    if q.shape != (4,) or not np.isfinite(q).all() or np.linalg.norm(q) < 1e-9:
        raise ProjectionError(
            f"camera_rotation must be a finite (w, x, y, z) quaternion, got {camera_rotation!r}")
    return quat.to_matrix(quat.normalize(q))


def _quaternion_matrix(q: ArrayLike) -> NDArray[np.float64]:
    """Rotation matrix of a finite non-zero ``(w, x, y, z)`` (normalised here)."""
    qa = np.asarray(q, dtype=np.float64)
    if qa.shape != (4,):
        raise ProjectionError(f"orientation must be a finite (w, x, y, z) quaternion, got {q!r}")
    w, x, y, z = qa.tolist()
    n2 = w * w + x * x + y * y + z * z
    if not (math.isfinite(n2) and n2 > 1e-18):
        raise ProjectionError(f"orientation must be a finite (w, x, y, z) quaternion, got {q!r}")
    return quat.to_matrix(qa / math.sqrt(n2))


def body_optical_rotation(camera_rotation: ArrayLike | None = None) -> NDArray[np.float64]:
    """``R_body_optical = R_body_camera @ OPTICAL_TO_CAMERA``: the optical frame's axes in
    the body frame (``camera_rotation``: the camera link in the body, ``None`` = identity)."""
    return _rotation_matrix(camera_rotation) @ OPTICAL_TO_CAMERA


def optical_to_world(q: ArrayLike, camera_rotation: ArrayLike | None = None) -> NDArray[np.float64]:
    """``R_world_optical = R(q) @ R_body_camera @ OPTICAL_TO_CAMERA`` for body→world ``q``."""
    qa = np.asarray(q, dtype=np.float64)
    if qa.shape != (4,) or not np.isfinite(qa).all() or np.linalg.norm(qa) < 1e-9:
        raise ProjectionError(f"orientation must be a finite (w, x, y, z) quaternion, got {q!r}")
    return quat.to_matrix(quat.normalize(qa)) @ _rotation_matrix(camera_rotation) @ OPTICAL_TO_CAMERA


# --------------------------------------------------------------------------- canvas

def _check_canvas(width: int, height: int) -> None:
    if int(width) != width or int(height) != height or width < 4 or height < 2:
        raise ProjectionError(f"canvas size must be whole pixels (>= 4x2), got {width}x{height}")


def pixel_to_direction(u: ArrayLike, v: ArrayLike, width: int, height: int) -> NDArray[np.float64]:
    """World unit direction ``[..., 3]`` of canvas pixel coordinates (pixel centres at
    integers); see the module docstring for the convention."""
    u = np.asarray(u, dtype=np.float64)
    v = np.asarray(v, dtype=np.float64)
    lam = np.pi - 2.0 * np.pi * (u + 0.5) / width
    phi = np.pi / 2.0 - np.pi * (v + 0.5) / height
    c = np.cos(phi)
    return np.stack(np.broadcast_arrays(c * np.cos(lam), c * np.sin(lam), np.sin(phi)), -1)


def direction_to_pixel(d: ArrayLike, width: int, height: int) -> tuple[NDArray, NDArray]:
    """Canvas coordinates ``(u, v)`` of world directions ``[..., 3]`` (any length);
    ``u`` in ``[-0.5, W - 0.5)``."""
    d = np.asarray(d, dtype=np.float64)
    lam = np.arctan2(d[..., 1], d[..., 0])
    phi = np.arctan2(d[..., 2], np.hypot(d[..., 0], d[..., 1]))
    u = (np.pi - lam) * width / (2.0 * np.pi) - 0.5
    u = np.where(u >= width - 0.5, u - width, u)
    v = (np.pi / 2.0 - phi) * height / np.pi - 0.5
    return u, v


class _CanvasTrig:
    """Per-column cos/sin λ and per-row cos/sin φ of a canvas (float32), cached."""

    def __init__(self, width: int, height: int) -> None:
        _check_canvas(width, height)
        self.width, self.height = int(width), int(height)
        lam = np.pi - 2.0 * np.pi * (np.arange(width) + 0.5) / width
        phi = np.pi / 2.0 - np.pi * (np.arange(height) + 0.5) / height
        self.cos_lam = np.cos(lam).astype(np.float32)
        self.sin_lam = np.sin(lam).astype(np.float32)
        self.cos_phi = np.cos(phi).astype(np.float32)
        self.sin_phi = np.sin(phi).astype(np.float32)


_TRIG_CACHE: dict[tuple[int, int], _CanvasTrig] = {}


def _trig(width: int, height: int) -> _CanvasTrig:
    key = (int(width), int(height))
    t = _TRIG_CACHE.get(key)
    if t is None:
        if len(_TRIG_CACHE) > 8:
            _TRIG_CACHE.clear()
        t = _TRIG_CACHE[key] = _CanvasTrig(*key)
    return t


def canvas_to_camera(camera: PinholeCamera, q: ArrayLike, width: int, height: int,
                     rows: slice = slice(None), cols: slice = slice(None),
                     camera_rotation: ArrayLike | None = None,
                     ) -> tuple[NDArray[np.float32], NDArray[np.float32], NDArray[np.bool_]]:
    """Camera image coordinates of the canvas pixels ``[rows, cols]`` for body→world ``q``.

    Returns ``(map_x, map_y, valid)``, float32 maps ready for :func:`cv2.remap` and the mask
    of canvas pixels whose direction is in front of the camera and inside its image
    (within the outer pixels' edges). Invalid pixels have ``map_x = map_y = -1e4``.
    """
    trig = _trig(width, height)
    cl, sl = trig.cos_lam[cols], trig.sin_lam[cols]
    cp, sp = trig.cos_phi[rows], trig.sin_phi[rows]
    m = optical_to_world(q, camera_rotation).T.astype(np.float32)  # world → optical
    # d_world = (cp cl, cp sl, sp); d_opt = m @ d_world, evaluated by broadcasting.
    dx = cp[:, None] * cl[None, :]
    dy = cp[:, None] * sl[None, :]
    spc = sp[:, None]
    z = m[2, 0] * dx + m[2, 1] * dy + m[2, 2] * spc
    x = m[0, 0] * dx + m[0, 1] * dy + m[0, 2] * spc
    y = m[1, 0] * dx + m[1, 1] * dy + m[1, 2] * spc
    front = z > np.float32(1e-6)
    inv = np.float32(1.0) / np.where(front, z, np.float32(1.0))
    map_x = (np.float32(camera.fx) * x * inv + np.float32(camera.cx)).astype(np.float32, copy=False)
    map_y = (np.float32(camera.fy) * y * inv + np.float32(camera.cy)).astype(np.float32, copy=False)
    valid = (front & (map_x >= -0.5) & (map_x <= camera.width - 0.5)
             & (map_y >= -0.5) & (map_y <= camera.height - 0.5))
    map_x[~valid] = -1e4
    map_y[~valid] = -1e4
    return map_x, map_y, valid


def footprint(camera: PinholeCamera, q: ArrayLike, width: int, height: int,
              camera_rotation: ArrayLike | None = None, samples_per_edge: int | None = None,
              margin: int = 2, strip: int = 32, box_cost: int = 10000,
              ) -> list[tuple[slice, slice]]:
    """Canvas boxes ``[(rows, cols), ...]``, disjoint, that together contain every canvas
    pixel the camera can paint at body→world ``q``.

    The outline of the frame's bilinear support (the rectangle one pixel outside the
    outer pixel centres, its four edges sampled) is projected onto the canvas. The
    footprint is spherically convex (the gnomonic image of a rectangle) and less than a
    hemisphere, so each meridian meets it in one arc whose ends lie on the outline, or at
    a pole that is inside it. The canvas columns are cut into strips ``strip`` pixels wide;
    each strip's rows run between the lowest and highest latitude of the outline segments
    that overlap it in longitude (from the pole when a pole is in view), plus ``margin``
    pixels. Neighbouring strips are merged into one box while it holds at most
    ``box_cost`` pixels (about the fixed cost of a box) more than its strips would. Boxes
    never cross the ±180° seam: a footprint across it gives boxes at both borders; with a
    pole in view the boxes span the full width.
    """
    _check_canvas(width, height)
    return _footprint(camera, optical_to_world(q, camera_rotation), int(width), int(height),
                      samples_per_edge, margin, strip, box_cost)


_OUTLINE_CACHE: dict[tuple[PinholeCamera, int], NDArray[np.float64]] = {}


def _outline_rays(camera: PinholeCamera, n: int) -> NDArray[np.float64]:
    """Unit optical-frame rays ``(4n, 3)`` around the frame's bilinear support (the
    rectangle ``[-1, W] × [-1, H]``), in order around the loop, ``n`` per edge at equal
    steps of angle (equal steps in pixels would crowd the samples at the corners of a
    wide-angle camera)."""
    key = (camera, n)
    rays = _OUTLINE_CACHE.get(key)
    if rays is None:
        if len(_OUTLINE_CACHE) > 16:
            _OUTLINE_CACHE.clear()
        t = np.linspace(0.0, 1.0, n, endpoint=False)

        def along(lo: float, hi: float, f: float, c: float) -> NDArray[np.float64]:
            a0, a1 = math.atan((lo - c) / f), math.atan((hi - c) / f)
            return c + f * np.tan(a0 + t * (a1 - a0))

        x0, x1, y0, y1 = -1.0, float(camera.width), -1.0, float(camera.height)
        xf = along(x0, x1, camera.fx, camera.cx)
        yf = along(y0, y1, camera.fy, camera.cy)
        xb = along(x1, x0, camera.fx, camera.cx)
        yb = along(y1, y0, camera.fy, camera.cy)
        xs = np.concatenate([xf, np.full(n, x1), xb, np.full(n, x0)])
        ys = np.concatenate([np.full(n, y0), yf, np.full(n, y1), yb])
        rays = np.stack([(xs - camera.cx) / camera.fx, (ys - camera.cy) / camera.fy,
                         np.ones_like(xs)], -1)
        rays /= np.linalg.norm(rays, axis=-1, keepdims=True)
        rays = _OUTLINE_CACHE[key] = rays
    return rays


_KERNEL: list = []


def _kernel_module():
    """:mod:`.kernel` (numba), or ``None`` when numba is not installed."""
    if not _KERNEL:
        try:
            from . import kernel as panorama_kernel
        except ImportError:
            panorama_kernel = None
        _KERNEL.append(panorama_kernel)
    return _KERNEL[0]


_DENSE_CACHE: dict[PinholeCamera, NDArray[np.float64]] = {}


def _dense_outline(camera: PinholeCamera, max_step_deg: float = 2.0) -> NDArray[np.float64]:
    """:func:`_outline_rays` with the fewest samples per edge (32, 64, ...) that keep every
    step at most ``max_step_deg`` (32 for a 60° camera): between two samples an outline
    edge, a great-circle arc, bulges by less than 0.01° beyond the chord."""
    rays = _DENSE_CACHE.get(camera)
    if rays is None:
        if len(_DENSE_CACHE) > 16:
            _DENSE_CACHE.clear()
        n = 32
        while True:
            rays = _outline_rays(camera, n)
            cos_step = np.einsum("ij,ij->i", rays, np.roll(rays, -1, axis=0)).min()
            if math.degrees(math.acos(min(1.0, float(cos_step)))) <= max_step_deg or n >= 4096:
                break
            n *= 2
        _DENSE_CACHE[camera] = rays
    return rays


def _inside_support(camera: PinholeCamera, d_optical: NDArray) -> bool:
    """Whether an optical-frame direction hits the frame's bilinear support."""
    if d_optical[2] <= 1e-9:
        return False
    x = camera.fx * d_optical[0] / d_optical[2] + camera.cx
    y = camera.fy * d_optical[1] / d_optical[2] + camera.cy
    return bool(-1.0 <= x <= camera.width and -1.0 <= y <= camera.height)


def _footprint(camera: PinholeCamera, r_wo: NDArray, width: int, height: int,
               samples_per_edge: int | None = None, margin: int = 2, strip: int = 32,
               box_cost: int = 10000, use_kernel: bool | None = None,
               ) -> list[tuple[slice, slice]]:
    """:func:`footprint` for the rotation ``R_world_optical`` (numba loop when available
    and ``use_kernel`` is not False, else numpy; the same boxes)."""
    if samples_per_edge is None:
        rays = _dense_outline(camera)
    else:
        rays = _outline_rays(camera, max(int(samples_per_edge), 4))
    d = rays @ r_wo.T
    # Poles in view? World ±z in the optical frame is ±(row 2 of R_world_optical).
    pz = r_wo[2]
    north = _inside_support(camera, pz)
    south = _inside_support(camera, -pz)
    kernel = _kernel_module() if use_kernel is not False else None
    if kernel is not None:
        s = max(int(strip), 1)
        out = np.empty(((width + s - 1) // s, 4), np.int64)
        k = kernel.footprint_boxes(d, width, height, int(margin), s, int(box_cost), north,
                                   south, bool(pz[2] > 0), out)
        return [(slice(int(r0), int(r1)), slice(int(c0), int(c1)))
                for r0, r1, c0, c1 in out[:k].tolist()]
    u, v, north, south = _outline_pixels(d, width, height, north, south, bool(pz[2] > 0))
    r0, r1, c0, c1 = _segment_boxes(u, v, width, margin)
    s = max(int(strip), 1)
    s0, s1, lo, hi, used = _strip_rows(r0, r1, c0, c1, width, height, s, north, south)
    return _merge_strips(s0, s1, lo, hi, used, box_cost)


def _outline_pixels(d: NDArray, width: int, height: int, north: bool, south: bool,
                    axis_up: bool) -> tuple[NDArray, NDArray, bool, bool]:
    """Canvas coordinates (continuous column ``u``, row ``v``) of the closed outline
    ``d`` (world directions), its longitude unwrapped; the first point repeated at the
    end. A loop around a pole that projects just outside the support (rounding) marks
    the pole on the optical axis' side (``axis_up``) as in view."""
    # Neighbouring samples are far less than 180° apart; a loop around a pole winds ±2π.
    raw = np.arctan2(d[:, 1], d[:, 0])
    step = np.diff(raw, append=raw[:1])
    step = (step + np.pi) % (2.0 * np.pi) - np.pi
    lam = np.empty(raw.size + 1)
    lam[0] = raw[0]
    np.cumsum(step, out=lam[1:])
    lam[1:] += raw[0]
    if abs(lam[-1] - lam[0]) > np.pi and not (north or south):
        north, south = (True, False) if axis_up else (False, True)
    phi = np.arcsin(np.clip(d[:, 2], -1.0, 1.0))
    v = (np.pi / 2.0 - np.append(phi, phi[0])) * (height / np.pi) - 0.5
    u = (np.pi - lam) * (width / (2.0 * np.pi)) - 0.5
    return u, v, north, south


def _segment_boxes(u: NDArray, v: NDArray, width: int, margin: int):
    """Row and column ranges ``(r0, r1, c0, c1)`` (inclusive pixels, ``margin`` added) of
    each outline segment (samples i and i + 1), columns wrapped onto ``[0, width)``: a
    segment across the ±180° seam gives two ranges."""
    u0, u1 = np.minimum(u[:-1], u[1:]), np.maximum(u[:-1], u[1:])
    seg_c0 = np.floor(u0).astype(np.int64) - margin
    seg_c1 = np.ceil(u1).astype(np.int64) + margin
    seg_r0 = np.floor(np.minimum(v[:-1], v[1:])).astype(np.int64) - margin
    seg_r1 = np.ceil(np.maximum(v[:-1], v[1:])).astype(np.int64) + margin
    full = seg_c1 - seg_c0 + 1 >= width
    a0 = np.where(full, 0, seg_c0 % width)
    a1 = np.where(full, width - 1, a0 + (seg_c1 - seg_c0))
    over = a1 >= width
    if not over.any():
        return seg_r0, seg_r1, a0, a1
    c0 = np.concatenate([a0, np.zeros(int(over.sum()), np.int64)])
    c1 = np.concatenate([np.minimum(a1, width - 1), a1[over] - width])
    r0 = np.concatenate([seg_r0, seg_r0[over]])
    r1 = np.concatenate([seg_r1, seg_r1[over]])
    return r0, r1, c0, c1


def _strip_rows(r0, r1, c0, c1, width: int, height: int, strip: int, north: bool,
                south: bool):
    """Per column strip of ``strip`` pixels: its columns ``s0..s1``, the rows ``lo..hi``
    of the segments that overlap it, and whether any does (a pole in view extends every
    strip to the top or bottom row)."""
    s0 = np.arange(0, width, strip)
    s1 = np.minimum(s0 + strip, width) - 1
    hit = (c0[None, :] <= s1[:, None]) & (c1[None, :] >= s0[:, None])
    lo = np.where(hit, r0[None, :], height).min(axis=1)
    hi = np.where(hit, r1[None, :], -1).max(axis=1)
    used = hit.any(axis=1)
    if north:
        lo[:] = 0
        used[:] = True
    if south:
        hi[:] = height - 1
        used[:] = True
    lo = np.clip(lo, 0, height - 1)
    hi = np.clip(hi, 0, height - 1)
    return s0, s1, lo, hi, used


def _merge_strips(s0, s1, lo, hi, used, box_cost: int) -> list[tuple[slice, slice]]:
    """Greedy merge of the used strips, left to right: a box grows while it holds at most
    ``box_cost`` pixels more than its strips' own boxes would."""
    s0l, s1l, lo, hi = s0.tolist(), s1.tolist(), lo.tolist(), hi.tolist()
    boxes: list[tuple[slice, slice]] = []
    cur = None  # [col0, col1, row0, row1, pixels of its strips' own boxes]
    for j in np.flatnonzero(used).tolist():
        a, b, r_lo, r_hi = s0l[j], s1l[j], lo[j], hi[j]
        own = (b - a + 1) * (r_hi - r_lo + 1)
        if cur is not None and cur[1] + 1 == a:
            m_lo, m_hi = min(cur[2], r_lo), max(cur[3], r_hi)
            if (b - cur[0] + 1) * (m_hi - m_lo + 1) <= cur[4] + own + box_cost:
                cur = [cur[0], b, m_lo, m_hi, cur[4] + own]
                continue
        if cur is not None:
            boxes.append((slice(cur[2], cur[3] + 1), slice(cur[0], cur[1] + 1)))
        cur = [a, b, r_lo, r_hi, own]
    if cur is not None:
        boxes.append((slice(cur[2], cur[3] + 1), slice(cur[0], cur[1] + 1)))
    return boxes


# --------------------------------------------------------------------------- rendering

def render_view(texture: NDArray, camera: PinholeCamera, q: ArrayLike,
                camera_rotation: ArrayLike | None = None) -> NDArray:
    """The camera image (``(H, W)`` or ``(H, W, C)``, the texture's dtype) of an
    equirectangular ``texture`` seen from body→world orientation ``q``.

    Bilinear sampling; wraps around the ±180° seam and clamps at the poles. It is the exact
    inverse of the stitching geometry, so stitching rendered frames with their true
    orientations reproduces the texture.
    """
    tex = np.asarray(texture)
    if tex.ndim not in (2, 3) or tex.shape[1] < 4 or tex.shape[0] < 2:
        raise ProjectionError(f"texture must be (H, W[, C]) with W >= 4, got shape {tex.shape}")
    th, tw = tex.shape[:2]
    r_wo = optical_to_world(q, camera_rotation)
    d = camera.rays() @ r_wo.T
    u, v = direction_to_pixel(d, tw, th)
    pad = 2
    padded = cv2.copyMakeBorder(tex, pad, pad, pad, pad, cv2.BORDER_WRAP)
    # Wrap is right horizontally; vertically clamp to the pole rows instead.
    padded[:pad] = padded[pad]
    padded[-pad:] = padded[-pad - 1]
    return cv2.remap(padded, (u + pad).astype(np.float32), (v + pad).astype(np.float32),
                     cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)


# --------------------------------------------------------------------------- panorama



class Panorama:
    """An equirectangular panorama composed incrementally from camera frames.

    Each :meth:`add` touches only the canvas pixels inside the frame's footprint boxes
    (:func:`footprint`: per 32-column strip, the rows between the outline's extreme
    latitudes), so it costs the same however many frames were stitched before:

    1. the frame goes into the colour channels of an RGBA source image whose alpha is the
       feather weight, a tent ``255 (1 − |x̂|)(1 − |ŷ|)`` over the image (at least 2),
       tabulated once; the source has a one-pixel ring of replicated colour with alpha 0,
       so that bilinear sampling just outside the image keeps the edge colour while the
       weight fades to zero;
    2. for each box the camera coordinates of every canvas pixel come from per-row
       ``(cos φ, sin φ)`` and per-column ``(cos λ, sin λ)`` tables: the world direction is
       an outer product, so the depth and the projected numerators are
       ``cos φ[r] a[c] + sin φ[r] k`` with ``a`` and ``k`` folding the rotation and the
       intrinsics, then two divisions (float32); pixels behind the camera are sent off
       the image;
    3. one :func:`cv2.remap` (bilinear, zero border) samples the RGBA source: colour and
       weight at once;
    4. ``colour × weight`` and ``weight`` are added to running float32 sums in place and
       the display image is renormalised (sum / weight, rounded to uint8) inside the box
       only, so :attr:`image` is always the blended panorama.

    The footprint and steps 1, 2 and 4 run as fused numba loops (:mod:`.kernel`)
    when numba is installed (``use_kernel=None``, the default), else as numpy and
    whole-array OpenCV calls (``use_kernel=False``); both give the same boxes and the same
    panorama (to one grey level of rounding).

    A canvas pixel is covered (weight > 0) when its centre maps into the frame's
    bilinear support: inside the image or less than about 3/4 of a camera pixel outside
    its outer pixel centres; that outer band takes the edge pixels' colour with a small
    weight. So every pixel :func:`canvas_to_camera` calls valid is painted (no holes).
    Weights are in units of 1/255 of a frame centre's weight.

    Memory: the RGB sum ``H × W × 3`` and the weight ``H × W`` (float32), the uint8
    image, and scratch buffers no larger than the largest box seen (at most the canvas),
    independent of the number of frames.
    """

    #: Denominator floor of the normalisation (uncovered pixels: 0 / floor = black).
    _TINY = 1e-30
    #: Depth below which a canvas direction counts as behind the camera.
    _Z_MIN = 1e-6
    #: Camera coordinate of canvas pixels behind the camera (off any image).
    _OUTSIDE = -1.0e4

    def __init__(self, camera: PinholeCamera, width: int = 1920, height: int = 960,
                 camera_rotation: ArrayLike | None = None, feather: bool = True,
                 use_kernel: bool | None = None) -> None:
        _check_canvas(width, height)
        self.camera = camera
        self.width, self.height = int(width), int(height)
        self.camera_rotation = (np.array([1.0, 0.0, 0.0, 0.0]) if camera_rotation is None
                                else quat.normalize(np.asarray(camera_rotation, dtype=np.float64)))
        self._r_body_optical = body_optical_rotation(self.camera_rotation)
        self.feather = bool(feather)
        kernel = _kernel_module() if use_kernel in (None, True) else None
        if use_kernel and kernel is None:
            raise ProjectionError("use_kernel=True needs numba, which is not installed")
        self._kernel = kernel
        # np.full, not np.zeros: every page is touched now, so that no frame pays for
        # first-touch page faults and the cost of add() does not depend on the history.
        self._sum = np.full((self.height, self.width, 3), 0.0, np.float32)
        self._weight = np.full((self.height, self.width), 0.0, np.float32)
        self._image = np.full((self.height, self.width, 3), 0, np.uint8)
        trig = _trig(self.width, self.height)
        self._cos_phi, self._sin_phi = trig.cos_phi, trig.sin_phi
        self._basis = np.ascontiguousarray(np.stack([trig.cos_phi, trig.sin_phi], 1))
        self._cos_lam = trig.cos_lam.astype(np.float64)
        self._sin_lam = trig.sin_lam.astype(np.float64)
        # The source image: the frame in RGB, the feather weight in alpha, padded by a
        # one-pixel ring of replicated colour with alpha 0 (so that bilinear sampling
        # just outside the image keeps the edge colour while the weight fades to 0).
        if self.feather:
            xs = (np.arange(camera.width) + 0.5) * (2.0 / camera.width) - 1.0
            ys = (np.arange(camera.height) + 0.5) * (2.0 / camera.height) - 1.0
            wgt = np.outer(1.0 - np.abs(ys), 1.0 - np.abs(xs))
        else:
            wgt = np.ones((camera.height, camera.width))
        alpha = np.zeros((camera.height + 2, camera.width + 2), np.uint8)
        alpha[1:-1, 1:-1] = np.clip(np.rint(255.0 * wgt), 2, 255)
        self._alpha = alpha
        self._src = np.zeros((camera.height + 2, camera.width + 2, 4), np.uint8)
        self._src[..., 3] = alpha
        self._scratch: dict[str, NDArray] = {}
        self.frames_added = 0

    def warm_up(self) -> None:
        """Load (or compile) the numba kernels now, with one grey frame stitched into a
        small throwaway panorama of the same camera, so that the first real frame is not
        held up by it (a node calls this before it subscribes). This panorama is
        untouched."""
        if self._kernel is None:
            return
        scratch = Panorama(self.camera, 64, 32, self.camera_rotation, self.feather)
        frame = np.full((self.camera.height, self.camera.width, 3), 128, np.uint8)
        scratch.add(frame, np.array([1.0, 0.0, 0.0, 0.0]))

    def use_compiled_kernels(self) -> None:
        """From now on the numba loops (a panorama built with ``use_kernel=False`` while a
        child process compiled them: the stitcher node); the frames stitched so far stay.
        The two paths share every array, so nothing else changes."""
        kernel = _kernel_module()
        if kernel is None:
            raise ProjectionError("the numba kernels need numba, which is not installed")
        self._kernel = kernel

    # ------------------------------------------------------------------ state

    def reset(self) -> None:
        """Forget every frame."""
        self._sum.fill(0.0)
        self._weight.fill(0.0)
        self._image.fill(0)
        self.frames_added = 0

    @property
    def uses_kernel(self) -> bool:
        """Whether the numba loops are used (else OpenCV calls)."""
        return self._kernel is not None

    @property
    def image(self) -> NDArray[np.uint8]:
        """The normalised RGB panorama ``(H, W, 3)`` uint8 (read-only view; uncovered
        pixels are black)."""
        v = self._image.view()
        v.flags.writeable = False
        return v

    @property
    def weight(self) -> NDArray[np.float32]:
        """Accumulated blending weight per canvas pixel (read-only view; 0 = not covered)."""
        v = self._weight.view()
        v.flags.writeable = False
        return v

    @property
    def coverage(self) -> float:
        """Fraction of canvas pixels seen by at least one frame."""
        return float(cv2.countNonZero(self._weight)) / self._weight.size

    # ------------------------------------------------------------------ stitching

    def _buffer(self, name: str, shape: tuple[int, ...], dtype=np.float32) -> NDArray:
        """A scratch array of ``shape`` (reused; grows to the largest box seen)."""
        n = 1
        for k in shape:
            n *= k
        buf = self._scratch.get(name)
        if buf is None or buf.size < n:
            buf = self._scratch[name] = np.empty(n, dtype)
        return buf[:n].reshape(shape)

    def add(self, frame: NDArray, q: ArrayLike) -> int:
        """Blend an RGB frame ``(h, w, 3)`` uint8 taken at body→world orientation ``q``.

        Returns the number of canvas pixels the frame covered.
        """
        f = np.asarray(frame)
        cam = self.camera
        if f.shape != (cam.height, cam.width, 3):
            raise ProjectionError(
                f"frame must be {cam.width}x{cam.height} RGB, i.e. shape "
                f"({cam.height}, {cam.width}, 3), got shape {f.shape}")
        if f.dtype != np.uint8:
            raise ProjectionError(f"frame must be uint8, got {f.dtype}")
        r_wo = _quaternion_matrix(q) @ self._r_body_optical
        boxes = _footprint(cam, r_wo, self.width, self.height,
                           use_kernel=self._kernel is not None)
        src = self._src
        if self._kernel is not None:
            self._kernel.fill_source(np.ascontiguousarray(f), src)
        else:
            padded = cv2.copyMakeBorder(f, 1, 1, 1, 1, cv2.BORDER_REPLICATE)
            cv2.mixChannels([padded, self._alpha], [src], [0, 0, 1, 1, 2, 2, 3, 3])
        m = r_wo.T  # world → optical
        covered = 0
        for rows, cols in boxes:
            covered += self._add_box(src, m, rows, cols)
        self.frames_added += 1
        return covered

    def _add_box(self, src: NDArray, m: NDArray, rows: slice, cols: slice) -> int:
        cam = self.camera
        h, w = rows.stop - rows.start, cols.stop - cols.start
        if h <= 0 or w <= 0:
            return 0
        cl, sl = self._cos_lam[cols], self._sin_lam[cols]
        # Optical direction of canvas pixel (r, c): o = m @ (cp cl, cp sl, sp), so the
        # depth and the projected numerators are cp[r] * a[c] + sp[r] * k.
        az = m[2, 0] * cl + m[2, 1] * sl
        # (+1: the source image is padded by one pixel.)
        cx, cy = cam.cx + 1.0, cam.cy + 1.0
        ax = cam.fx * (m[0, 0] * cl + m[0, 1] * sl) + cx * az
        ay = cam.fy * (m[1, 0] * cl + m[1, 1] * sl) + cy * az
        kz = float(m[2, 2])
        kx = float(cam.fx * m[0, 2] + cx * kz)
        ky = float(cam.fy * m[1, 2] + cy * kz)
        map_x = self._buffer("x", (h, w))
        map_y = self._buffer("y", (h, w))
        kern = self._kernel
        if kern is not None:
            kern.camera_maps(self._cos_phi[rows], self._sin_phi[rows], az.astype(np.float32),
                             ax.astype(np.float32), ay.astype(np.float32), kz, kx, ky,
                             self._Z_MIN, map_x, map_y)
        else:
            self._maps_cv(rows, az, ax, ay, kz, kx, ky, map_x, map_y)
        sample = cv2.remap(src, map_x, map_y, cv2.INTER_LINEAR,
                           dst=self._buffer("s4", (h, w, 4), np.uint8),
                           borderMode=cv2.BORDER_CONSTANT, borderValue=(0, 0, 0, 0))
        if kern is not None:
            return int(kern.blend(sample, self._sum, self._weight, self._image,
                                  rows.start, cols.start))
        return self._blend_cv(sample, self._sum[rows, cols], self._weight[rows, cols],
                              self._image[rows, cols])

    def _maps_cv(self, rows, az, ax, ay, kz, kx, ky, map_x, map_y) -> None:
        """Step 2 with whole-array calls: three rank-2 products and two divisions."""
        basis = self._basis[rows]
        h, w = map_x.shape
        coef = np.empty((3, 2, w), np.float32)
        coef[0, 0], coef[0, 1] = az, kz
        coef[1, 0], coef[1, 1] = ax, kx
        coef[2, 0], coef[2, 1] = ay, ky
        z = np.matmul(basis, coef[0], out=self._buffer("z", (h, w)))
        np.matmul(basis, coef[1], out=map_x)
        np.matmul(basis, coef[2], out=map_y)
        # Depth lower bound per row (cos φ >= 0): any pixel behind the camera?
        behind = float((basis[:, 0] * az.min() + basis[:, 1] * kz).min()) <= self._Z_MIN
        if behind:
            mask = np.less_equal(z, np.float32(self._Z_MIN))
            np.copyto(z, np.float32(1.0), where=mask)
        cv2.divide(map_x, z, dst=map_x)
        cv2.divide(map_y, z, dst=map_y)
        if behind:
            np.copyto(map_x, np.float32(self._OUTSIDE), where=mask)
            np.copyto(map_y, np.float32(self._OUTSIDE), where=mask)

    def _blend_cv(self, sample, acc, wsum, image) -> int:
        """Step 4 with whole-array calls."""
        h, w = wsum.shape
        alpha = cv2.extractChannel(sample, 3, dst=self._buffer("a", (h, w), np.uint8))
        covered = cv2.countNonZero(alpha)
        if not covered:
            return 0
        rgb = cv2.cvtColor(sample, cv2.COLOR_RGBA2RGB, dst=self._buffer("c3", (h, w, 3), np.uint8))
        alpha3 = cv2.cvtColor(alpha, cv2.COLOR_GRAY2RGB, dst=self._buffer("a3", (h, w, 3), np.uint8))
        cv2.accumulateProduct(rgb, alpha3, acc)
        cv2.accumulate(alpha, wsum)
        den = cv2.max(wsum, self._TINY, dst=self._buffer("w", (h, w)))
        den3 = cv2.cvtColor(den, cv2.COLOR_GRAY2RGB, dst=self._buffer("w3", (h, w, 3)))
        cv2.divide(acc, den3, dst=image, dtype=cv2.CV_8U)
        return int(covered)


# --------------------------------------------------------------------------- orientation lookup

class LookupStatus(enum.Enum):
    """Result of :meth:`OrientationBuffer.lookup`."""

    OK = "ok"
    #: The stamp is newer than the latest estimate (or there is none yet): wait for more.
    NOT_YET = "not yet"
    #: The stamp is older than the oldest estimate still buffered: it will never resolve.
    TOO_OLD = "too old"


#: How far |q|² may be from 1 for an orientation to be accepted (tf2's tolerance).
UNIT_TOLERANCE = 0.01


class OrientationBuffer:
    """The latest ``capacity`` orientation estimates ``(stamp, q)``, looked up with slerp.
    ``q``: body→world, scalar first ``(w, x, y, z)``, unit within :data:`UNIT_TOLERANCE`
    (renormalised); anything else raises :class:`ProjectionError`.

    Stamps are seconds (float). Estimates normally arrive in order; an out-of-order one is
    inserted in place and a repeated stamp replaces the old estimate. A stamp more than
    ``reset_jump`` seconds older than the latest means the source restarted (a looping
    bag): the buffer is cleared first and :meth:`add` returns ``True``.
    """

    def __init__(self, capacity: int = 2000, reset_jump: float = 1.0) -> None:
        if int(capacity) < 2:
            raise ProjectionError(f"orientation buffer capacity must be >= 2, got {capacity}")
        if not reset_jump > 0:
            raise ProjectionError(f"reset_jump must be > 0 s, got {reset_jump}")
        self.capacity = int(capacity)
        self.reset_jump = float(reset_jump)
        self._t: list[float] = []
        self._q: list[NDArray[np.float64]] = []

    def __len__(self) -> int:
        return len(self._t)

    @property
    def oldest(self) -> float | None:
        return self._t[0] if self._t else None

    @property
    def latest(self) -> float | None:
        return self._t[-1] if self._t else None

    def clear(self) -> None:
        self._t.clear()
        self._q.clear()

    def add(self, stamp: float, q: ArrayLike) -> bool:
        """Store an estimate; returns ``True`` if the buffer was reset by a jump back."""
        t = float(stamp)
        qa = np.asarray(q, dtype=np.float64)
        if not math.isfinite(t):
            raise ProjectionError(f"orientation stamp must be finite, got {stamp}")
        if qa.shape != (4,) or not np.isfinite(qa).all():
            raise ProjectionError(f"orientation must be a finite (w, x, y, z), got {q!r}")
        # As tf2 does: a quaternion whose squared norm is off 1 by more than 0.01 is not an
        # orientation (a norm that overflows, zeros, a message left unset), not one to rescale.
        with np.errstate(over="ignore"):
            n2 = float(np.dot(qa, qa))
        if not abs(n2 - 1.0) <= UNIT_TOLERANCE:
            raise ProjectionError(
                f"orientation must be a unit quaternion (|q|² within {UNIT_TOLERANCE:g} of 1), "
                f"got (w, x, y, z) = {tuple(float(v) for v in qa)} with |q|² = {n2:.6g}")
        qa = qa / math.sqrt(n2)
        reset = False
        if self._t and t < self._t[-1] - self.reset_jump:
            self.clear()
            reset = True
        if not self._t or t > self._t[-1]:
            self._t.append(t)
            self._q.append(qa)
        else:
            i = bisect.bisect_left(self._t, t)
            if i < len(self._t) and self._t[i] == t:
                self._q[i] = qa
            else:
                self._t.insert(i, t)
                self._q.insert(i, qa)
        if len(self._t) > self.capacity:
            drop = len(self._t) - self.capacity
            del self._t[:drop]
            del self._q[:drop]
        return reset

    def lookup(self, stamp: float) -> tuple[LookupStatus, NDArray[np.float64] | None]:
        """``(OK, q)`` interpolated at ``stamp``, else ``(NOT_YET, None)`` or ``(TOO_OLD, None)``."""
        t = float(stamp)
        if not self._t or t > self._t[-1]:
            return LookupStatus.NOT_YET, None
        if t < self._t[0]:
            return LookupStatus.TOO_OLD, None
        i = bisect.bisect_left(self._t, t)
        if self._t[i] == t:
            return LookupStatus.OK, self._q[i].copy()
        t0, t1 = self._t[i - 1], self._t[i]
        return LookupStatus.OK, quat.slerp(self._q[i - 1], self._q[i], (t - t0) / (t1 - t0))
