"""Image registration of a rotation-only camera: per-frame alignment to the panorama
composed so far, and an offline rotation-only bundle adjustment over all frames.

Pure numpy + OpenCV (+ scipy.sparse for the global adjustment); nothing here imports rclpy.

Per frame (:class:`IncrementalRegistration`, or :func:`register_to_panorama` for one
frame and a given seed):

1. **Seed**: the IMU orientation with the correction carried from the last accepted frame,
   ``q_seed = c ⊗ q_imu`` where ``c = q_used ⊗ q_imu⁻¹`` of the previous frame (world
   frame). So the IMU's relative motion between frames is kept and only its drift is
   corrected.
2. **Render** the panorama (its RGB image and its blending weight) into the camera's view
   at the seed (:func:`render_panorama_view`, one :func:`cv2.remap`).
3. **Features**: ORB on the frame and on the rendered view (inside the covered area),
   Hamming matches with cross-check, kept only when the two pixels are within the step
   bound of each other.
4. **Rotation RANSAC** on bearing vectors: a rotation ``C`` (optical frame of the seed)
   with ``b_view = C b_frame`` (pure rotation, the calibrated pinhole model, equivalent
   to ``H = K C K⁻¹``); hypotheses from 2-point Kabsch fits, evaluated all at once, the
   best refitted on its inliers.
5. **Accept** only when confident: at least ``min_inliers`` inliers and ``min_inlier_ratio``
   of the matches, the step ``|C|`` at most ``max_step_deg``, no second rotation among
   the left-out matches with ``ambiguity_ratio`` of the inliers (a repeated pattern,
   whose copy one period away would pass every other check), and the photometric error
   (mean absolute grey difference to the panorama over the overlap) at the corrected
   orientation not above that at the seed. Otherwise the seed is used (the IMU with the
   carried correction): the result is never a registration that was not confident.
6. **Reseed from the images** when the IMU's seed is rejected: the rotation between the
   previous frame and this one gives a second seed, registered under the same checks
   except that the photometric bar is the larger of its own seed's error and the IMU
   seed's (no worse than the IMU); failing that, the panorama's view at the IMU's seed is
   searched with a wider step bound (``search_deg``) under stricter inlier counts.

The view of the panorama is rendered through a coarse map (every 4 image pixels,
enlarged bilinearly; within 0.03 canvas pixels of the exact map) away from the poles,
and per pixel near them.

Orientations are body→world, scalar first ``(w, x, y, z)``; the camera looks along body
+x (see :mod:`.projection`).

Offline (:func:`global_adjustment`): ORB features of every frame, matches between frames
whose optical axes are close (temporal neighbours and, for loop closure, non-consecutive
frames that look the same way), a rotation RANSAC per pair, then a rotation-only bundle
adjustment: the world rays of matched features must agree, ``R_i b_i = R_j b_j``, with a
weak factor keeping consecutive frames' corrections close (the IMU's relative motion)
and the mean correction fixed (gauge). Gauss-Newton with a sparse normal matrix and a
Huber weight, on left rotation-vector increments ``R_k ← exp(δ_k) R_k``.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field, replace

import cv2
import numpy as np
from numpy.typing import ArrayLike, NDArray

from .. import quaternion as quat
from .projection import Panorama, PinholeCamera, body_optical_rotation

__all__ = [
    "RegistrationConfig", "RegistrationResult", "Status", "IncrementalRegistration",
    "register_to_panorama", "render_panorama_view", "fit_rotation", "GlobalResult",
    "global_adjustment", "best_global_rotation", "rms_angle_after_alignment",
    "rotation_variance",
]


class Status:
    """What happened to a frame's orientation (strings, so they print and compare)."""

    #: The registration was confident: the corrected orientation is used.
    REFINED = "refined"
    #: Both images have features but the registration failed a check (matches, inliers,
    #: step from the seed, ambiguity, photometric error): the seed is used.
    REJECTED = "rejected"
    #: Nothing to register (empty canvas, too little overlap, too few features in the
    #: frame or the view, e.g. a textureless scene): the seed is used.
    IMU = "imu"


@dataclass(frozen=True)
class RegistrationConfig:
    """Thresholds of the per-frame registration (angles in degrees)."""

    #: Largest accepted correction step from the seed.
    max_step_deg: float = 3.0
    #: Fewest RANSAC inliers, and their least fraction of the matches, to accept.
    min_inliers: int = 20
    min_inlier_ratio: float = 0.25
    #: Inlier threshold, in camera pixels (converted to an angle with fx).
    inlier_px: float = 1.5
    #: ORB features per image.
    features: int = 250
    #: Least fraction of the view that must be covered by the panorama.
    min_overlap: float = 0.2
    #: RANSAC hypotheses.
    hypotheses: int = 64
    #: The corrected photometric error may exceed the seed's by this factor at most.
    #: (A correct sub-pixel step can leave the error as it was, within the noise; a wrong
    #: registration raises it far more.)
    photometric_tolerance: float = 1.03
    #: Random seed of RANSAC (deterministic results).
    seed: int = 0
    #: Reject as ambiguous when the matches the best rotation left out hold a second
    #: rotation, more than two inlier thresholds from it, with at least this fraction of
    #: its inliers: in a repeated pattern (a fence, tiles) the copy one period away
    #: explains the frame about as well and would pass every other check. (Measured: such
    #: a rival holds 0.4-0.5 of the inliers in a repeated pattern, at most 0.043 of them on
    #: the simulated and real sets.) None: no such test.
    ambiguity_ratio: float | None = 0.25
    #: When neither the IMU's seed nor the image motion since the previous frame
    #: registers (frames far apart while the IMU is off: a gap, a frozen gyro), search the
    #: panorama's view at the IMU's seed for a correction of up to this many degrees,
    #: under the stricter :attr:`search_inliers` and :attr:`search_inlier_ratio` and the
    #: photometric bar of the IMU's seed. 0: no search.
    search_deg: float = 20.0
    search_inliers: int = 40
    search_inlier_ratio: float = 0.5


@dataclass
class RegistrationResult:
    """One frame: the orientation to stitch with (``q``), the seed it came from, the
    status (:class:`Status`), the correction step from the seed (degrees), the inliers and
    matches, the photometric errors (mean absolute grey level over the overlap) at the
    seed and at the corrected orientation (NaN when not computed) and a reason."""

    q: NDArray[np.float64]
    q_seed: NDArray[np.float64]
    status: str
    step_deg: float = 0.0
    inliers: int = 0
    matches: int = 0
    error_seed: float = math.nan
    error_refined: float = math.nan
    reason: str = ""


#: Standard deviation (camera pixels) of a matched feature's position after RANSAC.
FEATURE_PX = 0.5


def rotation_variance(res: RegistrationResult, camera: PinholeCamera) -> float:
    """Variance per axis (rad²) of a refined frame's rotation: the inliers' position noise
    (:data:`FEATURE_PX`) as an angle, over their number (two coordinates each); NaN for a
    frame that was not refined."""
    if res.status != Status.REFINED or res.inliers <= 0:
        return math.nan
    return (FEATURE_PX / camera.fx) ** 2 / (0.5 * res.inliers)


# --------------------------------------------------------------------------- geometry

def _bearings(camera: PinholeCamera, pts: NDArray) -> NDArray[np.float64]:
    """Unit optical-frame rays ``(n, 3)`` of image points ``(n, 2)`` (x, y)."""
    b = np.empty((pts.shape[0], 3))
    b[:, 0] = (pts[:, 0] - camera.cx) / camera.fx
    b[:, 1] = (pts[:, 1] - camera.cy) / camera.fy
    b[:, 2] = 1.0
    b /= np.linalg.norm(b, axis=1, keepdims=True)
    return b


def _kabsch(src: NDArray, dst: NDArray) -> NDArray:
    """Rotation(s) ``R`` minimising ``Σ |dst − R src|²``; ``src``, ``dst`` ``([M,] n, 3)``."""
    h = np.matmul(np.swapaxes(dst, -1, -2), src)
    u, _, vt = np.linalg.svd(h)
    d = np.sign(np.linalg.det(u @ vt))
    u[..., :, 2] *= d[..., None]
    return u @ vt


def fit_rotation(src: NDArray, dst: NDArray, threshold_rad: float, hypotheses: int = 128,
                 rng: np.random.Generator | None = None,
                 ) -> tuple[NDArray[np.float64] | None, NDArray[np.bool_]]:
    """RANSAC rotation ``R`` with ``dst ≈ R src`` for unit vectors ``(n, 3)``: 2-point
    Kabsch hypotheses scored at once, the best refitted twice on its inliers (angle below
    ``threshold_rad``). Returns ``(R, inlier mask)``, ``(None, all False)`` for < 3 pairs."""
    n = src.shape[0]
    if n < 3:
        return None, np.zeros(n, bool)
    rng = rng or np.random.default_rng(0)
    i = rng.integers(0, n, size=(hypotheses, 2))
    i[:, 1] = (i[:, 0] + 1 + rng.integers(0, n - 1, size=hypotheses)) % n
    r = _kabsch(src[i], dst[i])                               # (M, 3, 3)
    cos_t = math.cos(threshold_rad)
    # dst · (R src) = src · (Rᵀ dst), evaluated for every hypothesis at once: (M, n).
    rt_dst = np.matmul(dst[None], r)                          # rows: (Rᵀ dst)ᵀ
    score = ((rt_dst * src[None]).sum(-1) > cos_t).sum(axis=1)
    best = r[int(np.argmax(score))]
    inl = (src @ best.T * dst).sum(1) > cos_t
    for _ in range(2):
        if inl.sum() < 3:
            break
        best = _kabsch(src[inl], dst[inl])
        inl = (src @ best.T * dst).sum(1) > cos_t
    return best, inl


def _skew(v: NDArray) -> NDArray:
    """Cross-product matrices ``[v]×`` ``(..., 3, 3)`` of vectors ``(..., 3)``."""
    s = np.zeros(v.shape[:-1] + (3, 3))
    s[..., 0, 1], s[..., 0, 2] = -v[..., 2], v[..., 1]
    s[..., 1, 0], s[..., 1, 2] = v[..., 2], -v[..., 0]
    s[..., 2, 0], s[..., 2, 1] = -v[..., 1], v[..., 0]
    return s


def _angle_deg(r: NDArray) -> float:
    return math.degrees(math.acos(max(-1.0, min(1.0, (np.trace(r) - 1.0) / 2.0))))


# --------------------------------------------------------------------------- rendering

class _ViewRays:
    """Unit optical rays ``(3, n)`` float32 of a camera's pixel centres, cached: every
    ``stride``-th row and column (``coarse=False``), or the coarse grid of
    :func:`_coarse_positions` (``coarse=True``)."""

    _cache: dict[tuple[PinholeCamera, int, bool], NDArray[np.float32]] = {}

    @classmethod
    def get(cls, camera: PinholeCamera, stride: int, coarse: bool = False,
            ) -> NDArray[np.float32]:
        key = (camera, stride, coarse)
        r = cls._cache.get(key)
        if r is None:
            if coarse:
                xs = _coarse_positions(camera.width, stride)
                ys = _coarse_positions(camera.height, stride)
                x, y = np.meshgrid(xs, ys)
                rays = np.stack([(x - camera.cx) / camera.fx, (y - camera.cy) / camera.fy,
                                 np.ones_like(x)], -1).reshape(-1, 3)
            else:
                rays = camera.rays()[::stride, ::stride].reshape(-1, 3)
            rays = rays / np.linalg.norm(rays, axis=1, keepdims=True)
            r = cls._cache[key] = np.ascontiguousarray(rays.T.astype(np.float32))
        return r


#: Spacing of the coarse map grid, in image pixels, and the most the world z of a ray on
#: it may reach (about 64° latitude) for the coarse map to be used: bilinear
#: interpolation of the map is then within 0.03 canvas pixels of the exact one (more
#: towards the poles, where the canvas stretches; there the map is computed per pixel).
_COARSE_STEP = 4
_COARSE_MAX_Z = 0.9


def _coarse_factor(stride: int) -> int:
    """The coarse grid's spacing in output pixels for a view rendered at ``stride``."""
    return max(2, _COARSE_STEP // stride)


def _coarse_positions(n_pixels: int, stride: int) -> NDArray[np.float64]:
    """Image coordinates of the coarse grid along one axis for an output of
    ``ceil(n_pixels / stride)`` samples (output ``i`` at image coordinate ``stride·i``):
    output positions ``k·j − k/2 − 1/2`` (``k`` = :func:`_coarse_factor`), so that a
    :func:`cv2.resize` by ``k`` cropped by ``k`` puts coarse sample ``j`` exactly where
    bilinear interpolation needs it (``dst x ↔ src (x + ½)/k − ½``)."""
    k = _coarse_factor(stride)
    n_out = (n_pixels + stride - 1) // stride
    count = (n_out + 2 * k) // k + 2
    return stride * (k * np.arange(count) - k / 2.0 - 0.5)


def _canvas_coordinates(d: NDArray[np.float32], width: int, height: int,
                        ) -> tuple[NDArray[np.float32], NDArray[np.float32]]:
    """Canvas ``(u, v)`` (float32, pixels; ``u`` not wrapped) of world rays ``(3, n)``."""
    lam = np.arctan2(d[1], d[0])
    phi = np.arcsin(np.clip(d[2], -1.0, 1.0))
    u = ((np.float32(np.pi) - lam) * np.float32(width / (2.0 * np.pi)) - np.float32(0.5))
    v = ((np.float32(np.pi / 2.0) - phi) * np.float32(height / np.pi) - np.float32(0.5))
    return u, v


def _view_map(panorama: Panorama, r_wo: NDArray, stride: int,
              ) -> tuple[NDArray[np.float32], NDArray[np.float32]]:
    """The canvas coordinates ``(u, v)`` of the view's output pixels, ``(h, w)`` float32
    each, for the optical→world rotation ``r_wo``. Away from the poles from a coarse grid
    (every :data:`_COARSE_STEP` image pixels, ``u`` unwrapped around the seam) enlarged
    bilinearly by :func:`cv2.resize`; near a pole, per pixel."""
    cam = panorama.camera
    w, h = panorama.width, panorama.height
    shape = ((cam.height + stride - 1) // stride, (cam.width + stride - 1) // stride)
    r = r_wo.astype(np.float32)
    dc = r @ _ViewRays.get(cam, stride, coarse=True)
    if float(np.abs(dc[2]).max()) <= _COARSE_MAX_Z:
        k = _coarse_factor(stride)
        gy = _coarse_positions(cam.height, stride).size
        uc, vc = _canvas_coordinates(dc, w, h)
        uc = uc.reshape(gy, -1)
        u0 = uc[gy // 2, uc.shape[1] // 2]
        uc = u0 + np.mod(uc - u0 + np.float32(w / 2.0), np.float32(w)) - np.float32(w / 2.0)
        size = (uc.shape[1] * k, gy * k)
        u = cv2.resize(uc, size, interpolation=cv2.INTER_LINEAR)[k:k + shape[0], k:k + shape[1]]
        v = cv2.resize(vc.reshape(gy, -1), size,
                       interpolation=cv2.INTER_LINEAR)[k:k + shape[0], k:k + shape[1]]
        return np.ascontiguousarray(u), np.clip(v, 0.0, h - 1.0)
    d = r @ _ViewRays.get(cam, stride)                         # (3, h·w) world
    u, v = _canvas_coordinates(d, w, h)
    np.clip(v, 0.0, h - 1.0, out=v)
    return u.reshape(shape), v.reshape(shape)


def render_panorama_view(panorama: Panorama, q: ArrayLike, stride: int = 1,
                         ) -> tuple[NDArray[np.uint8], NDArray[np.bool_]]:
    """The panorama seen by its camera at body→world ``q``: ``(grey view (H, W) uint8,
    covered mask (H, W))``; a pixel is covered when the canvas weight under it is > 0.
    Bilinear, wraps at the ±180° seam, clamps at the poles. ``stride`` > 1 renders only
    every ``stride``-th row and column (the same pixel centres as ``view[::s, ::s]``)."""
    r_wo = quat.to_matrix(quat.normalize(np.asarray(q, float))) @ panorama._r_body_optical
    u, v = _view_map(panorama, r_wo, stride)
    rgb = cv2.remap(panorama.image, u, v, cv2.INTER_LINEAR, borderMode=cv2.BORDER_WRAP)
    view = cv2.cvtColor(rgb, cv2.COLOR_RGB2GRAY)
    wt = cv2.remap(panorama.weight, u, v, cv2.INTER_NEAREST, borderMode=cv2.BORDER_WRAP)
    return view, wt > 0


# --------------------------------------------------------------------------- per frame

_ORB: dict[int, cv2.ORB] = {}


def _orb(n: int) -> cv2.ORB:
    o = _ORB.get(n)
    if o is None:
        # Few pyramid levels: a rotation-only camera does not change the scale of the
        # scene between views.
        o = _ORB[n] = cv2.ORB_create(nfeatures=n, scaleFactor=1.3, nlevels=1, edgeThreshold=15,
                                     patchSize=15, fastThreshold=20)
    return o


def _features(grey: NDArray, n: int, mask: NDArray | None = None):
    kp, des = _orb(n).detectAndCompute(grey, mask)
    if des is None or len(kp) == 0:
        return np.empty((0, 2)), None
    return np.array([k.pt for k in kp], np.float64), des


_MATCHER = cv2.BFMatcher(cv2.NORM_HAMMING, crossCheck=True)


def _match(des_a, des_b) -> tuple[NDArray[np.intp], NDArray[np.intp]]:
    if des_a is None or des_b is None or len(des_a) < 2 or len(des_b) < 2:
        return np.empty(0, np.intp), np.empty(0, np.intp)
    m = _MATCHER.match(des_a, des_b)
    if not m:
        return np.empty(0, np.intp), np.empty(0, np.intp)
    ia = np.fromiter((x.queryIdx for x in m), np.intp, len(m))
    ib = np.fromiter((x.trainIdx for x in m), np.intp, len(m))
    return ia, ib


def _guided_match(pts_a: NDArray, des_a, pts_b: NDArray, des_b, radius: float,
                  max_hamming: int = 64) -> tuple[NDArray[np.intp], NDArray[np.intp]]:
    """Mutual best Hamming matches between features ``a`` (positions already predicted
    into image ``b``) and ``b``, each only among the features within ``radius`` pixels."""
    empty = np.empty(0, np.intp), np.empty(0, np.intp)
    if des_a is None or des_b is None or len(pts_a) == 0 or len(pts_b) == 0:
        return empty
    a = pts_a.astype(np.float32)
    b = pts_b.astype(np.float32)
    dx = np.subtract.outer(a[:, 0], b[:, 0])
    dy = np.subtract.outer(a[:, 1], b[:, 1])
    dx *= dx
    dy *= dy
    dx += dy
    ca, cb = np.nonzero(dx <= np.float32(radius * radius))
    if ca.size == 0:
        return empty
    # Hamming distances of the candidate pairs, 64 bits at a time (ORB: 32-byte rows).
    words_a = np.ascontiguousarray(des_a).view(np.uint64)
    words_b = np.ascontiguousarray(des_b).view(np.uint64)
    ham = np.bitwise_count(words_a[ca] ^ words_b[cb]).sum(1, dtype=np.int32)
    keep = ham <= max_hamming
    ca, cb, ham = ca[keep], cb[keep], ham[keep]
    if ca.size == 0:
        return empty
    # Best b for each a, best a for each b (sort by distance, first occurrence wins).
    order = np.lexsort((ham, ca))
    first = np.ones(order.size, bool)
    first[1:] = ca[order][1:] != ca[order][:-1]
    best_ab = order[first]
    order = np.lexsort((ham, cb))
    first = np.ones(order.size, bool)
    first[1:] = cb[order][1:] != cb[order][:-1]
    best_ba = order[first]
    mutual = np.intersect1d(best_ab, best_ba, assume_unique=True)
    return ca[mutual], cb[mutual]


def _project(camera: PinholeCamera, b: NDArray) -> NDArray[np.float64]:
    """Image points ``(n, 2)`` of optical rays ``(n, 3)`` (behind the camera: far off)."""
    x, y, _ = camera.project(b)
    out = np.stack([x, y], 1)
    out[~(b[:, 2] > 1e-6)] = -1e6
    return out


def _to_grey(frame: NDArray) -> NDArray[np.uint8]:
    f = np.ascontiguousarray(frame)
    return f if f.ndim == 2 else cv2.cvtColor(f, cv2.COLOR_RGB2GRAY)


def _photometric(a: NDArray, b: NDArray, mask: NDArray) -> float:
    m = mask.astype(np.uint8)
    n = cv2.countNonZero(m)
    if n == 0:
        return math.inf
    return float(cv2.norm(a, b, cv2.NORM_L1, m)) / n


def register_to_panorama(panorama: Panorama, frame: NDArray, q_seed: ArrayLike,
                         config: RegistrationConfig = RegistrationConfig(),
                         rng: np.random.Generator | None = None, *,
                         grey: NDArray | None = None, frame_features=None,
                         q_reference: ArrayLike | None = None) -> RegistrationResult:
    """Align an RGB (or grey) frame to what ``panorama`` holds, starting at body→world
    ``q_seed``; the result's ``q`` is the corrected orientation when the registration is
    confident, else ``q_seed`` (see the module docstring). The panorama is not changed.
    ``grey``, ``frame_features``: the frame's grey image and its ORB features
    (:func:`_features` with ``config.features``) when the caller has them. ``q_reference``:
    the orientation the result must not be photometrically worse than when that is a
    lower bar than the seed (the IMU's when the seed came from the image motion: the
    photometric check then compares with the larger of the two errors)."""
    q_seed = quat.normalize(np.asarray(q_seed, dtype=np.float64))
    res = RegistrationResult(q=q_seed.copy(), q_seed=q_seed.copy(), status=Status.IMU)
    cam = panorama.camera
    if panorama.frames_added == 0:
        res.reason = "empty panorama"
        return res
    view, covered = render_panorama_view(panorama, q_seed)
    overlap = float(covered.mean())
    if overlap < config.min_overlap:
        res.reason = f"overlap {overlap:.2f} < {config.min_overlap:g}"
        return res
    grey = _to_grey(frame) if grey is None else grey
    inner = cv2.erode(covered.astype(np.uint8), np.ones((7, 7), np.uint8))
    pts_f, des_f = (_features(grey, config.features) if frame_features is None
                    else frame_features)
    pts_v, des_v = _features(view, config.features, inner)
    # Pure rotation by at most the step bound: a feature moves at most about
    # fx·tan(step) (more towards the edges of the image), so it is matched only with the
    # view's features that near.
    lim = 1.5 * cam.fx * math.tan(math.radians(config.max_step_deg)) + 3.0
    if len(pts_f) < config.min_inliers or len(pts_v) < config.min_inliers:
        res.reason = (f"too few features ({len(pts_f)} in the frame, {len(pts_v)} in the "
                      f"panorama's view)")
        return res
    ia, ib = _guided_match(pts_f, des_f, pts_v, des_v, lim)
    res.matches = int(ia.size)
    res.status = Status.REJECTED
    if ia.size < config.min_inliers:
        res.reason = f"{ia.size} matches < {config.min_inliers}"
        return res
    b_f = _bearings(cam, pts_f[ia])
    b_v = _bearings(cam, pts_v[ib])
    c, inl = fit_rotation(b_f, b_v, config.inlier_px / cam.fx, config.hypotheses,
                          rng or np.random.default_rng(config.seed))
    res.inliers = int(inl.sum())
    if c is None or res.inliers < config.min_inliers \
            or res.inliers < config.min_inlier_ratio * ia.size:
        res.reason = f"{res.inliers} inliers of {ia.size} matches"
        return res
    res.step_deg = _angle_deg(c)
    if res.step_deg > config.max_step_deg:
        res.reason = f"step {res.step_deg:.2f} deg > {config.max_step_deg:g}"
        return res
    rival = _rival_inliers(b_f[~inl], b_v[~inl], c, config, cam.fx)
    if config.ambiguity_ratio is not None and rival >= config.ambiguity_ratio * res.inliers:
        res.reason = (f"ambiguous: a second rotation holds {rival} of the matches against "
                      f"{res.inliers} (a repeated pattern?)")
        return res
    # R_wo(q) = R_wo(seed) C  →  R(q) = R(seed) R_bo C R_boᵀ
    r_bo = panorama._r_body_optical
    r_new = quat.to_matrix(q_seed) @ (r_bo @ c @ r_bo.T)
    q_new = quat.normalize(quat.from_matrix(r_new))
    if np.dot(q_new, q_seed) < 0:
        q_new = -q_new
    if _photometric_check(panorama, grey, view, covered, q_new, q_reference, config, res):
        res.q = q_new
        res.status = Status.REFINED
    return res


def _photometric_check(panorama: Panorama, grey: NDArray, view: NDArray, covered: NDArray,
                       q_new: NDArray, q_reference: ArrayLike | None,
                       config: RegistrationConfig, res: RegistrationResult) -> bool:
    """Whether the frame fits the panorama at ``q_new`` no worse than at the seed (whose
    view and covered area are given) or, when larger, at ``q_reference``: the mean
    absolute grey difference over the pixels covered in both views, on every other row
    and column (a quarter of the pixels). Fills in ``res``'s errors, and its reason when
    the check fails."""
    view2, covered2 = render_panorama_view(panorama, q_new, stride=2)
    both = covered[::2, ::2] & covered2
    g2 = np.ascontiguousarray(grey[::2, ::2])
    res.error_seed = _photometric(g2, np.ascontiguousarray(view[::2, ::2]), both)
    res.error_refined = _photometric(g2, view2, both)
    bar, where = res.error_seed, "the seed"
    if q_reference is not None:
        view3, covered3 = render_panorama_view(panorama, q_reference, stride=2)
        error_reference = _photometric(g2, view3, both & covered3)
        if error_reference > bar:
            bar, where = error_reference, "the IMU's orientation"
    if res.error_refined <= config.photometric_tolerance * bar + 1e-9:
        return True
    res.reason = f"photometric error {res.error_refined:.2f} > {bar:.2f} at {where}"
    return False


def _rival_inliers(src: NDArray, dst: NDArray, best: NDArray, config: RegistrationConfig,
                   fx: float) -> int:
    """Inliers of the best rotation RANSAC finds among the matches ``src → dst`` that
    ``best`` left out, counted only when that rotation is more than two inlier thresholds
    (in angle) from ``best``; 0 when there is none. Its own random stream (seeded by
    ``config.seed``), so the registration's RANSAC draws are the same with or without it."""
    if config.ambiguity_ratio is None or src.shape[0] < 3:
        return 0
    r, inl = fit_rotation(src, dst, config.inlier_px / fx, config.hypotheses,
                          np.random.default_rng(config.seed))
    if r is None or math.radians(_angle_deg(r @ best.T)) <= 2.0 * config.inlier_px / fx:
        return 0
    return int(inl.sum())


class IncrementalRegistration:
    """Registration of each new frame to the panorama composed so far, with the
    correction carried forward; the node's and ``stitch``'s per-frame entry point.

    ``step(frame, q_imu)`` registers the frame (seeded by ``correction ⊗ q_imu``), updates
    the carried correction when the result is refined, adds the frame to the panorama at
    the orientation used (unless ``add=False``) and returns the
    :class:`RegistrationResult`. ``counts`` tallies the statuses.
    """

    def __init__(self, panorama: Panorama, config: RegistrationConfig = RegistrationConfig()):
        self.panorama = panorama
        self.config = config
        self._rng = np.random.default_rng(config.seed)
        self.correction = np.array([1.0, 0.0, 0.0, 0.0])
        self.counts = {Status.REFINED: 0, Status.REJECTED: 0, Status.IMU: 0}
        #: Frames whose IMU seed was rejected but a seed from the image motion since the
        #: previous frame registered (see :meth:`step`).
        self.reseeded = 0
        #: Frames found by the search around the IMU's seed (``search_deg``) after both
        #: seeds were rejected (counted in ``reseeded`` too).
        self.searched = 0
        #: The previous frame's ORB features and the orientation it was stitched at.
        self._prev: tuple[tuple, NDArray] | None = None
        #: The checks of the search around the IMU's seed (None: no search).
        self._search = (replace(config, max_step_deg=config.search_deg,
                                min_inliers=max(config.min_inliers, config.search_inliers),
                                min_inlier_ratio=max(config.min_inlier_ratio,
                                                     config.search_inlier_ratio))
                        if config.search_deg > config.max_step_deg else None)

    def reset(self) -> None:
        """Forget the carried correction and the counts (the panorama is not touched)."""
        self.correction = np.array([1.0, 0.0, 0.0, 0.0])
        for k in self.counts:
            self.counts[k] = 0
        self.reseeded = self.searched = 0
        self._prev = None

    def seed(self, q_imu: ArrayLike) -> NDArray[np.float64]:
        """The seed of a frame at IMU orientation ``q_imu``: ``correction ⊗ q_imu``."""
        return quat.normalize(quat.multiply(self.correction, np.asarray(q_imu, float)))

    def step(self, frame: NDArray, q_imu: ArrayLike, add: bool = True) -> RegistrationResult:
        q_imu = quat.normalize(np.asarray(q_imu, dtype=np.float64))
        frame = np.ascontiguousarray(frame)
        grey = _to_grey(frame)
        feats = _features(grey, self.config.features)      # once, for every try below
        res = register_to_panorama(self.panorama, frame, self.seed(q_imu), self.config,
                                   self._rng, grey=grey, frame_features=feats)
        if res.status == Status.REJECTED:
            res = self._reseed(frame, grey, feats, res)
        self._prev = (feats, res.q)
        if res.status == Status.REFINED:
            self.correction = quat.normalize(quat.multiply(res.q, quat.conjugate(q_imu)))
        self.counts[res.status] += 1
        if add:
            self.panorama.add(frame, res.q)
        return res

    def _reseed(self, frame: NDArray, grey: NDArray, feats,
                rejected: RegistrationResult) -> RegistrationResult:
        """A frame whose IMU seed was rejected: the IMU's motion since the last frame may
        be wrong by more than the step bound (a saturated gyro, a clock offset in a fast
        turn). Seed again from the image motion between the previous frame and this one,
        else search around the IMU's seed (``search_deg``); either is registered to the
        panorama and held to the photometric error at the IMU's seed."""
        tries = []
        if self._prev is not None:
            q_vo = _image_motion_seed(self.panorama, self._prev[0], feats, self._prev[1],
                                      self.config, self._rng)
            if q_vo is not None:
                tries.append((q_vo, self.config,
                              "seeded by the image motion since the previous frame"))
        if self._search is not None:
            tries.append((rejected.q_seed, self._search,
                          f"found within {self.config.search_deg:g} deg of the IMU's seed"))
        for q_try, config, reason in tries:
            again = register_to_panorama(self.panorama, frame, q_try, config, self._rng,
                                         grey=grey, frame_features=feats,
                                         q_reference=rejected.q_seed)
            if again.status == Status.REFINED:
                again.q_seed = rejected.q_seed
                again.reason = reason
                self.reseeded += 1
                self.searched += config is self._search
                return again
        return rejected


def _image_motion_seed(panorama: Panorama, prev_features, features, q_prev: NDArray,
                       config: RegistrationConfig,
                       rng: np.random.Generator) -> NDArray[np.float64] | None:
    """Body→world orientation of a frame from the rotation between the previous frame
    (at ``q_prev``) and it, given both frames' ORB features (:func:`_features`):
    cross-checked Hamming matches (no search bound), rotation RANSAC; ``None`` unless at
    least twice ``min_inliers`` and half the matches are inliers."""
    cam = panorama.camera
    pts_p, des_p = prev_features
    pts_c, des_c = features
    ia, ib = _match(des_c, des_p)
    if ia.size < 2 * config.min_inliers:
        return None
    # Same world ray: R_p b_p = R_c b_c, so b_p = (R_pᵀ R_c) b_c.
    c, inl = fit_rotation(_bearings(cam, pts_c[ia]), _bearings(cam, pts_p[ib]),
                          config.inlier_px / cam.fx, config.hypotheses, rng)
    if c is None or inl.sum() < 2 * config.min_inliers or inl.sum() < 0.5 * ia.size:
        return None
    r_bo = panorama._r_body_optical
    r_c = quat.to_matrix(quat.normalize(q_prev)) @ r_bo @ c @ r_bo.T
    q = quat.normalize(quat.from_matrix(r_c))
    return q if np.dot(q, q_prev) >= 0 else -q


# --------------------------------------------------------------------------- global

@dataclass
class GlobalResult:
    """What :func:`global_adjustment` did: the adjusted orientations ``q`` ``(N, 4)``, the
    frame pairs matched and kept, the feature correspondences used, the iterations, the
    RMS ray residual before and after (degrees), the frames without any correspondence
    (left as given) and the time taken per stage (seconds)."""

    q: NDArray[np.float64]
    pairs_tried: int = 0
    pairs_used: int = 0
    correspondences: int = 0
    iterations: int = 0
    rms_before_deg: float = math.nan
    rms_after_deg: float = math.nan
    unconstrained: int = 0
    seconds: dict = field(default_factory=dict)
    cg_iterations: int = 0


def _candidate_pairs(axes: NDArray, max_angle_deg: float, temporal: tuple[int, ...],
                     loops_per_frame: int, min_gap: int) -> NDArray[np.intp]:
    n = axes.shape[0]
    cos_max = math.cos(math.radians(max_angle_deg))
    pairs = set()
    for k in temporal:
        i = np.arange(n - k)
        ok = (axes[i] * axes[i + k]).sum(1) > cos_max
        pairs.update(zip(i[ok].tolist(), (i[ok] + k).tolist()))
    if loops_per_frame > 0 and n > min_gap:
        # Non-consecutive frames looking the same way (loop closure): for each frame the
        # closest few more than min_gap frames away, in blocks to bound the memory.
        for s in range(0, n, 512):
            blk = axes[s:s + 512] @ axes.T                         # (b, n)
            idx = np.arange(s, min(s + 512, n))
            gap = np.abs(idx[:, None] - np.arange(n)[None, :]) <= min_gap
            blk[gap] = -2.0
            blk[np.arange(n)[None, :] < idx[:, None]] = -2.0       # each pair once (i < j)
            k = min(loops_per_frame, n - 1)
            top = np.argpartition(-blk, k - 1, axis=1)[:, :k]
            for r, js in zip(idx, top):
                for j in js:
                    if blk[r - s, j] > cos_max:
                        pairs.add((int(r), int(j)))
    if not pairs:
        return np.empty((0, 2), np.intp)
    return np.array(sorted(pairs), np.intp)


def global_adjustment(frames, q_init: ArrayLike, camera: PinholeCamera,
                      camera_rotation: ArrayLike | None = None, *,
                      temporal: tuple[int, ...] = (1, 3), loops_per_frame: int = 2,
                      min_gap: int = 15, max_pair_angle_deg: float | None = None,
                      features: int = 150, min_inliers: int = 12, inlier_px: float = 1.5,
                      search_deg: float = 3.0, per_pair: int = 80, imu_sigma_deg: float = 0.5,
                      iterations: int = 8, huber_px: float = 1.0,
                      seed: int = 0) -> GlobalResult:
    """Rotation-only bundle adjustment of body→world orientations ``q_init`` ``(N, 4)``
    of ``frames`` (a sequence of ``N`` RGB or grey images); see the module docstring.

    Pairs: frames ``k`` apart for ``k`` in ``temporal`` and ``loops_per_frame`` loop
    candidates per frame (more than ``min_gap`` frames apart), whose optical axes are
    less than ``max_pair_angle_deg`` apart (default half the horizontal field of view).
    A pair is used when its rotation RANSAC has ``min_inliers`` inliers; at most
    ``per_pair`` of them (spread evenly) enter the adjustment. Features are matched only
    within ``search_deg`` of where the initial orientations put them. Consecutive frames'
    corrections ``R_k R_init,kᵀ`` are tied with ``imu_sigma_deg`` (the IMU's relative
    motion is good to about that per frame); the mean correction is held at zero, so
    the adjustment keeps the average global orientation of ``q_init``.
    """
    import time

    t0 = time.perf_counter()
    q0 = quat.normalize(np.asarray(q_init, dtype=np.float64))
    n = q0.shape[0]
    r_bo = body_optical_rotation(camera_rotation)
    r_wo = quat.to_matrix(q0) @ r_bo                                  # (N, 3, 3)
    result = GlobalResult(q=q0.copy())
    if n < 2:
        return result
    if max_pair_angle_deg is None:
        max_pair_angle_deg = 0.5 * camera.horizontal_fov_deg
    pairs = _candidate_pairs(r_wo[:, :, 2], max_pair_angle_deg, temporal, loops_per_frame,
                             min_gap)
    result.pairs_tried = len(pairs)
    feats = _pair_features(frames, pairs, camera, features)
    t1 = time.perf_counter()
    c = _match_pairs(feats, pairs, r_wo, camera, min_inliers, inlier_px, search_deg,
                     per_pair, np.random.default_rng(seed))
    result.pairs_used = 0 if c is None else c.pi.size
    t2 = time.perf_counter()
    result.seconds = {"features": t1 - t0, "matching": t2 - t1}
    if c is None:
        result.unconstrained = n
        result.seconds["adjustment"] = 0.0
        return result
    result.correspondences = int(c.ii.size)
    seen = np.zeros(n, bool)
    seen[c.ii] = True
    seen[c.jj] = True
    result.unconstrained = int((~seen).sum())
    w_imu = (1.0 / camera.fx) / math.radians(imu_sigma_deg)   # in units of a ray residual
    result.rms_before_deg = c.rms_deg(r_wo)
    r_cur, result.iterations, result.cg_iterations = _gauss_newton(
        r_wo, c, w_imu, huber_px / camera.fx, iterations)
    result.rms_after_deg = c.rms_deg(r_cur)
    q_out = quat.normalize(quat.from_matrix(np.matmul(r_cur, r_bo.T)))
    flip = (q_out * q0).sum(1) < 0
    q_out[flip] *= -1
    result.q = q_out
    result.seconds["adjustment"] = time.perf_counter() - t2
    return result


def _pair_features(frames, pairs: NDArray, camera: PinholeCamera, features: int) -> dict:
    """ORB features of the frames that take part in a pair: frame → (bearings, pixel
    points, descriptors)."""
    need = np.unique(pairs) if len(pairs) else np.empty(0, np.intp)
    feats: dict[int, tuple[NDArray, object, object]] = {}
    for k in need.tolist():
        pts, des = _features(_to_grey(frames[k]), features)
        feats[k] = (_bearings(camera, pts) if len(pts) else np.empty((0, 3)), pts, des)
    return feats


@dataclass
class _Correspondences:
    """Bearing pairs ``b_i`` (frame ``ii``) ≈ ``b_j`` (frame ``jj``) in the frames'
    optical axes, grouped by frame pair: pair ``p`` holds frames ``(pi[p], pj[p])`` and
    starts at row ``starts[p]``."""

    b_i: NDArray
    b_j: NDArray
    ii: NDArray
    jj: NDArray
    pi: NDArray
    pj: NDArray
    starts: NDArray

    def rays(self, r_now: NDArray):
        """World rays of both sides and their difference (the residual)."""
        wi = np.matmul(r_now[self.ii], self.b_i[:, :, None])[:, :, 0]
        wj = np.matmul(r_now[self.jj], self.b_j[:, :, None])[:, :, 0]
        return wi, wj, wi - wj

    def rms_deg(self, r_now: NDArray) -> float:
        """RMS ray residual (degrees) at the optical→world rotations ``r_now``."""
        e = self.rays(r_now)[2]
        return math.degrees(math.sqrt(float((e * e).sum(1).mean())))

    def sum_by_pair(self, x: NDArray) -> NDArray:
        return np.add.reduceat(x, self.starts, axis=0)


def _match_pairs(feats: dict, pairs: NDArray, r_wo: NDArray, camera: PinholeCamera,
                 min_inliers: int, inlier_px: float, search_deg: float, per_pair: int,
                 rng) -> _Correspondences | None:
    """The inlier correspondences of every pair whose rotation RANSAC holds (at most
    ``per_pair`` each, spread evenly); None when no pair does."""
    thr = inlier_px / camera.fx
    radius = camera.fx * math.tan(math.radians(search_deg))
    bi_list, bj_list, ii_list, jj_list = [], [], [], []
    for i, j in pairs.tolist():
        (bi, pti, di), (bj, ptj, dj) = feats[i], feats[j]
        if di is None or dj is None:
            continue
        # In world coordinates R_wo,i b_i ≈ R_wo,j b_j: the features of i are predicted
        # into j with the initial relative rotation R_wo,jᵀ R_wo,i and matched near there.
        rel0 = r_wo[j].T @ r_wo[i]
        a, b = _guided_match(_project(camera, bi @ rel0.T), di, ptj, dj, radius)
        if a.size < min_inliers:
            continue
        src, dst = bi[a], bj[b]
        rel, inl = fit_rotation(src, dst, thr, 16, rng)
        if rel is None or inl.sum() < min_inliers:
            continue
        k_idx = np.flatnonzero(inl)
        if k_idx.size > per_pair:
            k_idx = k_idx[np.linspace(0, k_idx.size - 1, per_pair).astype(np.intp)]
        bi_list.append(src[k_idx])
        bj_list.append(dst[k_idx])
        ii_list.append(np.full(k_idx.size, i, np.intp))
        jj_list.append(np.full(k_idx.size, j, np.intp))
    if not bi_list:
        return None
    starts = np.concatenate([[0], np.cumsum([len(x) for x in ii_list])[:-1]]).astype(np.intp)
    return _Correspondences(
        b_i=np.concatenate(bi_list), b_j=np.concatenate(bj_list),
        ii=np.concatenate(ii_list), jj=np.concatenate(jj_list),
        pi=np.array([x[0] for x in ii_list], np.intp),
        pj=np.array([x[0] for x in jj_list], np.intp), starts=starts)


def _gauss_newton(r_wo: NDArray, c: _Correspondences, w_imu: float, huber: float,
                  iterations: int) -> tuple[NDArray, int, int]:
    """Gauss-Newton from the optical→world rotations ``r_wo``: returns the adjusted ones,
    the iterations and the conjugate-gradient steps taken."""
    n = r_wo.shape[0]
    r_cur = r_wo.copy()
    it = cg_total = 0
    for it in range(1, iterations + 1):
        A, rhs, blocks = _normal_system(r_cur, r_wo, c, w_imu, huber)
        delta, cg_its = _solve_spd(A, rhs, blocks)
        cg_total += cg_its
        delta = delta.reshape(n, 3)
        r_cur = np.matmul(quat.to_matrix(quat.from_rotvec(delta)), r_cur)
        if np.abs(delta).max() < 1e-6:    # 0.2 milli-degrees
            break
    return r_cur, it, cg_total


def _normal_system(r_cur: NDArray, r_wo: NDArray, c: _Correspondences, w_imu: float,
                   huber: float):
    """The Huber-weighted normal equations of one Gauss-Newton step in the rotation
    corrections δ (3N): the ray residuals, the IMU factor between consecutive frames and
    the gauge (mean correction held). Returns the operator, the right-hand side and the
    3×3 diagonal blocks (the preconditioner)."""
    import scipy.sparse as sp
    import scipy.sparse.linalg as spla

    n = r_wo.shape[0]
    pi, pj = c.pi, c.pj
    npair = pi.size
    # Block layout of the 3N×3N normal matrix: 3×3 blocks at (frame, frame).
    blk_r = np.arange(3)[:, None].repeat(3, 1).reshape(-1)
    blk_c = np.arange(3)[None, :].repeat(3, 0).reshape(-1)
    k_imu = np.arange(n - 1)
    wi, wj, e = c.rays(r_cur)
    norm = np.linalg.norm(e, axis=1)
    wgt = np.where(norm <= huber, 1.0, huber / np.maximum(norm, 1e-15))
    # e(δ) ≈ e − [wi]× δ_i + [wj]× δ_j  (d/dδ of exp(δ) R b is −[R b]×), so with
    # S(v) = [v]× (Sᵀ = −S): J_i = −S(wi), J_j = S(wj) and
    # J_iᵀJ_i = −S(wi)², J_iᵀJ_j = S(wi) S(wj), J_jᵀJ_j = −S(wj)²,
    # J_iᵀe = S(wi) e = wi × e, J_jᵀe = −wj × e.
    si, sj = _skew(wi), _skew(wj)
    wv = wgt[:, None, None]
    a_ii = c.sum_by_pair(-(si @ si) * wv)
    a_jj = c.sum_by_pair(-(sj @ sj) * wv)
    a_ij = c.sum_by_pair((si @ sj) * wv)
    g_i = c.sum_by_pair(np.cross(wi, e) * wgt[:, None])
    g_j = c.sum_by_pair(-np.cross(wj, e) * wgt[:, None])
    grad = np.stack([np.bincount(pi, g_i[:, k], n) + np.bincount(pj, g_j[:, k], n)
                     for k in range(3)], 1)
    rows = [3 * pi[:, None] + blk_r, 3 * pj[:, None] + blk_r,
            3 * pi[:, None] + blk_r, 3 * pj[:, None] + blk_r]
    cols = [3 * pi[:, None] + blk_c, 3 * pj[:, None] + blk_c,
            3 * pj[:, None] + blk_c, 3 * pi[:, None] + blk_c]
    vals = [a_ii.reshape(npair, 9), a_jj.reshape(npair, 9), a_ij.reshape(npair, 9),
            np.swapaxes(a_ij, 1, 2).reshape(npair, 9)]
    # IMU factor: r_k = log(c_{k+1} c_kᵀ) ≈ current + δ_{k+1} − δ_k, weight w_imu².
    corr = np.matmul(r_cur, np.swapaxes(r_wo, 1, 2))              # R_cur R_woᵀ
    rel = np.matmul(corr[1:], np.swapaxes(corr[:-1], 1, 2))
    r_imu = quat.to_rotvec(quat.from_matrix(rel))
    w2 = w_imu * w_imu
    diag = np.zeros((n, 3))
    diag[1:] += w2
    diag[:-1] += w2
    grad[1:] += w2 * r_imu
    grad[:-1] -= w2 * r_imu
    d3 = np.arange(3)
    rows += [3 * np.arange(n)[:, None] + d3, 3 * (k_imu + 1)[:, None] + d3,
             3 * k_imu[:, None] + d3]
    cols += [3 * np.arange(n)[:, None] + d3, 3 * k_imu[:, None] + d3,
             3 * (k_imu + 1)[:, None] + d3]
    vals += [diag + 1e-12, np.full((n - 1, 3), -w2), np.full((n - 1, 3), -w2)]
    a_sparse = sp.csr_matrix((np.concatenate([v.reshape(-1) for v in vals]),
                              (np.concatenate([r.reshape(-1) for r in rows]),
                               np.concatenate([k.reshape(-1) for k in cols]))),
                             shape=(3 * n, 3 * n)).tocsr()
    # Gauge: the mean correction stays where it is: residual w_g (mean rotvec + Σδ/N),
    # a rank-3 term Gᵀ G (dense: applied as such, never stored).
    mean_rv = quat.to_rotvec(quat.from_matrix(corr)).mean(0)
    w_g = 10.0
    cg2 = (w_g / n) ** 2
    rhs = -(grad.reshape(-1) + np.tile((w_g / n) * w_g * mean_rv, n))

    def matvec(x):
        x = np.asarray(x).reshape(-1)
        return a_sparse @ x + cg2 * np.tile(x.reshape(n, 3).sum(0), n)

    A = spla.LinearOperator((3 * n, 3 * n), matvec=matvec, dtype=np.float64)
    blocks = np.zeros((n, 3, 3))
    np.add.at(blocks, pi, a_ii)
    np.add.at(blocks, pj, a_jj)
    blocks[:, d3, d3] += diag + 1e-12 + cg2
    return A, rhs, blocks


def _solve_spd(a, b: NDArray, blocks: NDArray) -> tuple[NDArray, int]:
    """``a x = b`` for the symmetric positive definite normal matrix ``a`` whose 3×3
    diagonal blocks are ``blocks`` ``(N, 3, 3)``: conjugate gradients preconditioned by
    the inverses of those blocks (a direct sparse solve fills in badly once loop
    closures tie far-apart frames). Returns ``(x, iterations)``."""
    import scipy.sparse as sp
    import scipy.sparse.linalg as spla

    n = blocks.shape[0]
    inv = np.linalg.inv(blocks)
    rows = (3 * np.arange(n)[:, None, None] + np.arange(3)[None, :, None]).repeat(3, 2)
    cols = (3 * np.arange(n)[:, None, None] + np.arange(3)[None, None, :]).repeat(3, 1)
    m = sp.csr_matrix((inv.ravel(), (rows.ravel(), cols.ravel())), shape=(3 * n, 3 * n))
    count = [0]

    def cb(_):
        count[0] += 1

    x, _ = spla.cg(a, b, rtol=1e-10, atol=0.0, maxiter=20 * n, M=m, callback=cb)
    return x, count[0]


# --------------------------------------------------------------------------- evaluation

def best_global_rotation(q_est: ArrayLike, q_truth: ArrayLike) -> NDArray[np.float64]:
    """The world rotation ``G`` (scalar-first quaternion) that best maps ``q_est`` onto
    ``q_truth`` (``G ⊗ q_est ≈ q_truth``; chordal least squares,
    :func:`~ukf_orientation.core.quaternion.best_left_rotation`)."""
    return quat.best_left_rotation(np.asarray(q_est, float), np.asarray(q_truth, float))


def rms_angle_after_alignment(q_est: ArrayLike, q_truth: ArrayLike,
                              ) -> tuple[float, NDArray[np.float64], NDArray[np.float64]]:
    """``(RMS angle in degrees, G, per-frame angles in degrees)`` of ``G ⊗ q_est`` against
    ``q_truth`` with ``G`` from :func:`best_global_rotation`."""
    g = best_global_rotation(q_est, q_truth)
    aligned = quat.multiply(g, np.asarray(q_est, float))
    ang = np.degrees(quat.angle_between(aligned, np.asarray(q_truth, float)))
    return float(np.sqrt(np.mean(ang * ang))), g, ang
