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

from . import quaternion as quat
from .errors import UkfOrientationError

__all__ = [
    "ProjectionError", "PinholeCamera", "OPTICAL_TO_CAMERA", "pixel_to_direction",
    "direction_to_pixel", "optical_to_world", "canvas_to_camera", "footprint", "render_view",
    "feather_weight", "Panorama", "OrientationBuffer", "LookupStatus",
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
              camera_rotation: ArrayLike | None = None, samples_per_edge: int = 32,
              margin: int = 2) -> list[tuple[slice, slice]]:
    """Canvas boxes ``[(rows, cols), ...]`` (at most two) that contain every canvas pixel
    the camera sees at body→world ``q``.

    The outline of the image (its four edges, sampled) is projected to the canvas; its
    bounding box in latitude and longitude holds the whole footprint because neither
    coordinate has an extremum inside a region that does not contain a pole. A footprint
    that crosses the ±180° seam is split into a box at each border; when a pole is in view
    the box spans the full width, from that pole to the outline's farthest latitude.
    """
    _check_canvas(width, height)
    r_wo = optical_to_world(q, camera_rotation)
    n = max(int(samples_per_edge), 4)
    w, h = camera.width, camera.height
    t = np.linspace(0.0, 1.0, n, endpoint=False)
    xs = np.concatenate([-0.5 + t * w, np.full(n, w - 0.5), w - 0.5 - t * w, np.full(n, -0.5)])
    ys = np.concatenate([np.full(n, -0.5), -0.5 + t * h, np.full(n, h - 0.5), h - 0.5 - t * h])
    rays = np.stack([(xs - camera.cx) / camera.fx, (ys - camera.cy) / camera.fy, np.ones_like(xs)], -1)
    d = rays @ r_wo.T
    d /= np.linalg.norm(d, axis=-1, keepdims=True)
    u, v = direction_to_pixel(d, width, height)
    # Poles in view? (their optical-frame direction projects inside the image)
    _, _, pole_in = camera.project(np.stack([r_wo.T @ [0, 0, 1.0], r_wo.T @ [0, 0, -1.0]]))
    # Longitude arc: unwrap the outline's longitudes (closed loop, dense enough that
    # neighbouring samples are far less than 180° apart).
    raw = np.arctan2(d[:, 1], d[:, 0])
    closed = np.unwrap(np.r_[raw, raw[0]])
    lam = closed[:-1]
    # A loop around a pole winds by ±2π; the pole inside is on the optical axis' side.
    encircles = abs(closed[-1] - closed[0]) > np.pi
    axis_up = r_wo[2, 2] > 0
    north = bool(pole_in[0]) or (encircles and axis_up)
    south = bool(pole_in[1]) or (encircles and not axis_up)
    v_lo = math.floor(v.min()) - margin
    v_hi = math.ceil(v.max()) + margin
    if north:
        v_lo = 0
    if south:
        v_hi = height - 1
    rows = slice(max(v_lo, 0), min(v_hi, height - 1) + 1)
    if north or south:
        return [(rows, slice(0, width))]
    # Columns: u decreases with λ; λ range → u range on the unwrapped (continuous) axis.
    u_cont = (np.pi - lam) * width / (2.0 * np.pi) - 0.5
    c_lo = math.floor(u_cont.min()) - margin
    c_hi = math.ceil(u_cont.max()) + margin
    if c_hi - c_lo + 1 >= width:
        return [(rows, slice(0, width))]
    c_lo_w = c_lo % width
    c_hi_w = c_lo_w + (c_hi - c_lo)
    if c_hi_w < width:
        return [(rows, slice(c_lo_w, c_hi_w + 1))]
    return [(rows, slice(c_lo_w, width)), (rows, slice(0, c_hi_w - width + 1))]


def feather_weight(map_x: NDArray, map_y: NDArray, valid: NDArray, camera: PinholeCamera,
                   floor: float = 1e-3) -> NDArray[np.float32]:
    """Centre-weighted blending weight: a tent ``(1 − |x̂|)(1 − |ŷ|)`` over the image
    (``x̂, ŷ`` in [−1, 1] edge to edge), at least ``floor`` inside, zero outside."""
    hx = np.float32(2.0 / camera.width)
    hy = np.float32(2.0 / camera.height)
    wx = np.float32(1.0) - np.abs((map_x + np.float32(0.5)) * hx - np.float32(1.0))
    wy = np.float32(1.0) - np.abs((map_y + np.float32(0.5)) * hy - np.float32(1.0))
    wgt = np.maximum(wx * wy, np.float32(floor))
    wgt[~valid] = 0.0
    return wgt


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

    Each :meth:`add` inverse-maps only the canvas pixels inside the frame's footprint
    (:func:`footprint`) with :func:`cv2.remap` and blends them into running sums (a
    feathered weighted mean), so :attr:`image` is always the normalised panorama. Memory
    is three ``H × W`` float32 planes plus the weight and the uint8 image, independent of
    the number of frames.
    """

    def __init__(self, camera: PinholeCamera, width: int = 1920, height: int = 960,
                 camera_rotation: ArrayLike | None = None, feather: bool = True) -> None:
        _check_canvas(width, height)
        self.camera = camera
        self.width, self.height = int(width), int(height)
        self.camera_rotation = (np.array([1.0, 0.0, 0.0, 0.0]) if camera_rotation is None
                                else quat.normalize(np.asarray(camera_rotation, dtype=np.float64)))
        _rotation_matrix(self.camera_rotation)
        self.feather = bool(feather)
        self._sum = np.zeros((self.height, self.width, 3), np.float32)
        self._weight = np.zeros((self.height, self.width), np.float32)
        self._image = np.zeros((self.height, self.width, 3), np.uint8)
        self.frames_added = 0

    def reset(self) -> None:
        """Forget every frame."""
        self._sum.fill(0.0)
        self._weight.fill(0.0)
        self._image.fill(0)
        self.frames_added = 0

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
        return float(np.count_nonzero(self._weight)) / self._weight.size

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
        covered = 0
        for rows, cols in footprint(cam, q, self.width, self.height, self.camera_rotation):
            map_x, map_y, valid = canvas_to_camera(cam, q, self.width, self.height, rows, cols,
                                                   self.camera_rotation)
            if not valid.any():
                continue
            sample = cv2.remap(f, map_x, map_y, cv2.INTER_LINEAR,
                               borderMode=cv2.BORDER_REPLICATE)
            if self.feather:
                wgt = feather_weight(map_x, map_y, valid, cam)
            else:
                wgt = valid.astype(np.float32)
            s = self._sum[rows, cols]
            wsum = self._weight[rows, cols]
            s += sample.astype(np.float32) * wgt[..., None]
            wsum += wgt
            seen = wsum > 0
            out = np.zeros_like(s)
            np.divide(s, wsum[..., None], out=out, where=seen[..., None])
            np.add(out, 0.5, out=out)
            self._image[rows, cols] = np.clip(out, 0, 255).astype(np.uint8)
            covered += int(np.count_nonzero(valid))
        self.frames_added += 1
        return covered


# --------------------------------------------------------------------------- orientation lookup

class LookupStatus(enum.Enum):
    """Result of :meth:`OrientationBuffer.lookup`."""

    OK = "ok"
    #: The stamp is newer than the latest estimate (or there is none yet): wait for more.
    NOT_YET = "not yet"
    #: The stamp is older than the oldest estimate still buffered: it will never resolve.
    TOO_OLD = "too old"


class OrientationBuffer:
    """The latest ``capacity`` orientation estimates ``(stamp, q)``, looked up with slerp.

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
        if qa.shape != (4,) or not np.isfinite(qa).all() or not np.linalg.norm(qa) > 1e-6:
            raise ProjectionError(f"orientation must be a finite non-zero (w, x, y, z), got {q!r}")
        qa = quat.normalize(qa)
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
