"""Comparing a panorama with the texture it was stitched from: PSNR, SSIM, coverage and
the best global yaw shift. Pure numpy + OpenCV (no scikit-image).

* **Covered area**: the boolean mask of canvas pixels a panorama painted (weight > 0,
  which ``ukf-orientation stitch`` writes as ``PANO_mask.png``), or, without a mask, the
  pixels that are not pure black ``(0, 0, 0)`` (:func:`mask_from_black`; a covered
  pixel can be black too, so this undercounts on dark textures).
* **PSNR** over the covered pixels, all three channels: ``10 log10(255² / MSE)``.
* **SSIM** after Wang, Bovik, Sheikh and Simoncelli (2004) on the **grey** (BT.601 luma)
  images: Gaussian window σ = 1.5 (:func:`cv2.GaussianBlur`, 11×11 taps), ``K1 = 0.01``,
  ``K2 = 0.03``, ``L = 255``. The local means, variances and covariance are computed
  over covered pixels only (normalised convolution: every blurred moment is divided by
  the blurred mask), so the black uncovered area does not drag the border down; the
  SSIM map is averaged over the covered pixels. The canvas wraps around in longitude
  (columns are padded circularly before blurring).
* **Yaw shift**: heading is unobservable from gravity, so a stitch from estimated
  orientations can be turned about the vertical as a whole. That is a circular shift of
  the columns; :func:`best_yaw_shift` finds the integer shift maximising the masked
  cross-correlation of the zero-mean grey images (one FFT per row), with a parabolic
  sub-pixel estimate of the peak.

Shift convention: ``shift`` columns means ``np.roll(panorama, shift, axis=1)`` matches
the texture best; ``shift_deg = shift · 360 / W`` wrapped to (−180°, 180°]. A panorama
stitched with every orientation yawed left (counter-clockwise about world z) by Δ
(``q' = yaw(Δ) ⊗ q``) has its content Δ·W/360 columns towards smaller ``u`` and gives
``shift_deg = +Δ``.
"""
from __future__ import annotations

import math
from dataclasses import asdict, dataclass

import cv2
import numpy as np
from numpy.typing import NDArray

from ..errors import UkfOrientationError

__all__ = [
    "ImageMetricsError", "PanoramaComparison", "to_grey", "mask_from_black", "psnr", "ssim",
    "best_yaw_shift", "compare_panorama", "resize_texture", "SSIM_SIGMA", "RotationAlignment",
    "rotate_panorama", "best_rotation",
]

#: Gaussian window of SSIM (pixels), as in Wang et al. 2004.
SSIM_SIGMA = 1.5
_K1, _K2, _L = 0.01, 0.03, 255.0


class ImageMetricsError(UkfOrientationError):
    """Images that cannot be compared (shapes, types, empty covered area)."""


def _check_pair(a: NDArray, b: NDArray) -> None:
    if a.shape != b.shape:
        raise ImageMetricsError(f"images differ in shape: {a.shape} vs {b.shape}")
    if a.ndim not in (2, 3) or (a.ndim == 3 and a.shape[2] != 3):
        raise ImageMetricsError(f"expected (H, W) grey or (H, W, 3) RGB images, got {a.shape}")


def _mask(mask: NDArray | None, shape: tuple[int, ...]) -> NDArray[np.bool_]:
    if mask is None:
        return np.ones(shape[:2], bool)
    m = np.asarray(mask).astype(bool)
    if m.shape != tuple(shape[:2]):
        raise ImageMetricsError(f"mask shape {m.shape} does not match the image {shape[:2]}")
    if not m.any():
        raise ImageMetricsError("the covered area is empty: nothing to compare")
    return m


def to_grey(img: NDArray) -> NDArray[np.float32]:
    """BT.601 luma of an RGB image as float32 (a grey image is returned as float32)."""
    a = np.asarray(img)
    if a.ndim == 2:
        return a.astype(np.float32)
    if a.ndim != 3 or a.shape[2] != 3:
        raise ImageMetricsError(f"expected an (H, W, 3) RGB image, got shape {a.shape}")
    f = a.astype(np.float32)
    return 0.299 * f[..., 0] + 0.587 * f[..., 1] + 0.114 * f[..., 2]


def mask_from_black(pano: NDArray) -> NDArray[np.bool_]:
    """Covered = not pure black (every channel 0)."""
    a = np.asarray(pano)
    return a.any(axis=-1) if a.ndim == 3 else a != 0


def psnr(a: NDArray, b: NDArray, mask: NDArray | None = None) -> float:
    """PSNR (dB, peak 255) over the masked pixels, all channels; ``inf`` if identical."""
    a, b = np.asarray(a), np.asarray(b)
    _check_pair(a, b)
    m = _mask(mask, a.shape)
    err = a[m].astype(np.float64) - b[m].astype(np.float64)
    mse = float(np.mean(err * err))
    return math.inf if mse == 0.0 else 10.0 * math.log10(_L * _L / mse)


def _blur_wrapped(x: NDArray, sigma: float, pad: int) -> NDArray:
    """Gaussian blur that wraps around in longitude (columns) and reflects at the poles."""
    padded = np.concatenate([x[:, -pad:], x, x[:, :pad]], axis=1)
    out = cv2.GaussianBlur(padded, (0, 0), sigma, borderType=cv2.BORDER_REFLECT)
    return out[:, pad:-pad]


def ssim(a: NDArray, b: NDArray, mask: NDArray | None = None, sigma: float = SSIM_SIGMA,
         wrap: bool = True) -> float:
    """Mean SSIM (Wang et al. 2004) of the grey images over the masked pixels; see the
    module docstring for the masked local statistics."""
    a, b = np.asarray(a), np.asarray(b)
    _check_pair(a, b)
    m = _mask(mask, a.shape)
    # float64: the variances are differences of blurred moments (E[x²] − μ²).
    x, y = to_grey(a).astype(np.float64), to_grey(b).astype(np.float64)
    w = m.astype(np.float64)
    pad = int(math.ceil(4 * sigma)) + 1
    if wrap and x.shape[1] > 2 * pad:
        blur = lambda z: _blur_wrapped(z, sigma, pad)  # noqa: E731
    else:
        blur = lambda z: cv2.GaussianBlur(z, (0, 0), sigma, borderType=cv2.BORDER_REFLECT)  # noqa: E731
    xw, yw = x * w, y * w
    norm = blur(w)
    ok = norm > 1e-6
    inv = np.where(ok, 1.0 / np.where(ok, norm, 1.0), 0.0)
    mx, my = blur(xw) * inv, blur(yw) * inv
    sxx = blur(xw * x) * inv - mx * mx
    syy = blur(yw * y) * inv - my * my
    sxy = blur(xw * y) * inv - mx * my
    c1, c2 = (_K1 * _L) ** 2, (_K2 * _L) ** 2
    num = (2.0 * mx * my + c1) * (2.0 * sxy + c2)
    den = (mx * mx + my * my + c1) * (np.maximum(sxx, 0) + np.maximum(syy, 0) + c2)
    smap = num / den
    return float(np.mean(smap[m], dtype=np.float64))


def best_yaw_shift(pano: NDArray, texture: NDArray,
                   mask: NDArray | None = None) -> tuple[int, float]:
    """``(shift, subpixel_shift)`` in columns such that ``np.roll(pano, shift, axis=1)``
    best matches ``texture`` over the (rolled) covered area: the peak of the circular
    cross-correlation of the zero-mean grey images, the panorama's uncovered pixels set to
    zero. ``subpixel_shift`` refines the peak with a parabola through its neighbours."""
    pano, texture = np.asarray(pano), np.asarray(texture)
    _check_pair(pano, texture)
    m = _mask(mask, pano.shape)
    p = to_grey(pano).astype(np.float64)
    t = to_grey(texture).astype(np.float64)
    p = np.where(m, p - p[m].mean(), 0.0)
    # The texture's mean over the area each shift would compare is nearly its global
    # mean for a panorama-sized mask; subtract it so bright regions do not dominate.
    t = t - t.mean()
    width = p.shape[1]
    # c[s] = sum_r sum_u p[r, u] t[r, u + s]  (roll p by s → compare p[u - s] with t[u])
    spec = np.conj(np.fft.rfft(p, axis=1)) * np.fft.rfft(t, axis=1)
    corr = np.fft.irfft(spec.sum(axis=0), n=width)
    k = int(np.argmax(corr))
    c_l, c_0, c_r = corr[(k - 1) % width], corr[k], corr[(k + 1) % width]
    den = c_l - 2.0 * c_0 + c_r
    frac = 0.5 * (c_l - c_r) / den if den < 0 else 0.0
    shift = k if k <= width // 2 else k - width
    return shift, shift + float(np.clip(frac, -0.5, 0.5))


@dataclass(frozen=True)
class PanoramaComparison:
    """What :func:`compare_panorama` measures. PSNR in dB, SSIM in [−1, 1], coverage the
    covered fraction of the canvas, shifts in columns and degrees (see the module)."""

    width: int
    height: int
    coverage: float
    psnr: float
    ssim: float
    psnr_aligned: float
    ssim_aligned: float
    shift_columns: int
    shift_subpixel_columns: float
    shift_deg: float
    shift_subpixel_deg: float
    mask_source: str

    def as_dict(self) -> dict:
        return _json_numbers(asdict(self))


def _json_numbers(d: dict) -> dict:
    """``d`` with non-finite floats as None (JSON has no inf: an identical image's PSNR is
    inf; no rotation found is NaN)."""
    for k, v in d.items():
        if isinstance(v, float) and not math.isfinite(v):
            d[k] = None
    return d


def _wrap_deg(d: float) -> float:
    d = (d + 180.0) % 360.0 - 180.0
    return 180.0 if d == -180.0 else d


def resize_texture(texture: NDArray, width: int, height: int) -> NDArray:
    """The texture at the panorama's size (:data:`cv2.INTER_AREA`; unchanged if equal)."""
    t = np.asarray(texture)
    if t.shape[:2] == (height, width):
        return t
    return cv2.resize(t, (width, height), interpolation=cv2.INTER_AREA)


def compare_panorama(pano: NDArray, texture: NDArray, mask: NDArray | None = None,
                     mask_source: str = "given") -> PanoramaComparison:
    """PSNR, SSIM and coverage of ``pano`` against ``texture`` over the covered area,
    without and with the best yaw shift. The texture is resized to the panorama
    (:data:`cv2.INTER_AREA`) first. Without ``mask``, pure-black pixels are uncovered."""
    pano = np.asarray(pano)
    if pano.ndim != 3 or pano.shape[2] != 3:
        raise ImageMetricsError(f"panorama must be (H, W, 3) RGB, got shape {pano.shape}")
    h, w = pano.shape[:2]
    tex = np.asarray(texture)
    if tex.ndim != 3 or tex.shape[2] != 3:
        raise ImageMetricsError(f"texture must be (H, W, 3) RGB, got shape {tex.shape}")
    tex = resize_texture(tex, w, h)
    if mask is None:
        m = mask_from_black(pano)
        mask_source = "non-black pixels"
    else:
        m = np.asarray(mask).astype(bool)
    m = _mask(m, pano.shape)
    shift, sub = best_yaw_shift(pano, tex, m)
    rolled, rolled_m = np.roll(pano, shift, axis=1), np.roll(m, shift, axis=1)
    return PanoramaComparison(
        width=w, height=h, coverage=float(m.mean()),
        psnr=psnr(pano, tex, m), ssim=ssim(pano, tex, m),
        psnr_aligned=psnr(rolled, tex, rolled_m), ssim_aligned=ssim(rolled, tex, rolled_m),
        shift_columns=int(shift), shift_subpixel_columns=float(sub),
        shift_deg=_wrap_deg(shift * 360.0 / w), shift_subpixel_deg=_wrap_deg(sub * 360.0 / w),
        mask_source=mask_source)


# --------------------------------------------------------------------------- 3-DoF alignment

@dataclass(frozen=True)
class RotationAlignment:
    """The best global rotation of a panorama onto its texture (:func:`best_rotation`):
    ``q`` (scalar first, world rotation taking the panorama's directions to the
    texture's), its angle (degrees), the feature matches and RANSAC inliers it rests on,
    and PSNR / SSIM of the panorama against the texture turned by it (NaN when no
    rotation was found)."""

    q: tuple[float, float, float, float]
    angle_deg: float
    matches: int
    inliers: int
    psnr: float
    ssim: float

    def as_dict(self) -> dict:
        d = asdict(self)
        d["q"] = list(self.q)
        return _json_numbers(d)


def rotate_panorama(pano: NDArray, q, mask: NDArray | None = None):
    """The panorama turned by the world rotation ``q`` (scalar first): output pixel with
    direction ``d`` takes the panorama at ``R(q)ᵀ d``. Returns ``(image, mask)`` (the mask
    turned with it, nearest neighbour; all covered without a mask)."""
    from .. import quaternion as quat
    from .projection import direction_to_pixel, pixel_to_direction

    a = np.asarray(pano)
    h, w = a.shape[:2]
    vv, uu = np.mgrid[0:h, 0:w]
    d = pixel_to_direction(uu, vv, w, h) @ quat.to_matrix(quat.normalize(np.asarray(q, float)))
    u, v = direction_to_pixel(d, w, h)
    u, v = u.astype(np.float32), np.clip(v, 0, h - 1).astype(np.float32)
    out = cv2.remap(np.ascontiguousarray(a), u, v, cv2.INTER_LINEAR, borderMode=cv2.BORDER_WRAP)
    m = np.ones((h, w), np.uint8) if mask is None else np.asarray(mask).astype(np.uint8)
    m = cv2.remap(m, u, v, cv2.INTER_NEAREST, borderMode=cv2.BORDER_WRAP) > 0
    return out, m


def best_rotation(pano: NDArray, texture: NDArray, mask: NDArray | None = None,
                  features: int = 4000) -> RotationAlignment:
    """The world rotation (3 degrees of freedom) that best maps a panorama onto its
    texture: ORB features of both canvases (the panorama's inside its covered area),
    mutual Hamming matches, a rotation RANSAC on their directions (2-point Kabsch,
    inliers within 2 canvas pixels) refitted on the inliers; then PSNR and SSIM of the
    panorama against the texture turned back by it (:func:`rotate_panorama` at up to
    twice the canvas resolution, then :data:`cv2.INTER_AREA` to the canvas)."""
    from .projection import pixel_to_direction
    from .registration import _match, fit_rotation

    pano = np.asarray(pano)
    h, w = pano.shape[:2]
    tex = resize_texture(np.asarray(texture), w, h)
    _check_pair(pano, tex)
    m = _mask(mask, pano.shape) if mask is not None else mask_from_black(pano)
    inner = cv2.erode(m.astype(np.uint8), np.ones((9, 9), np.uint8))
    orb = cv2.ORB_create(nfeatures=features, nlevels=3, scaleFactor=1.3, fastThreshold=10)
    grey = lambda x: np.clip(to_grey(x), 0, 255).astype(np.uint8)  # noqa: E731
    kp_p, des_p = orb.detectAndCompute(grey(pano), inner)
    kp_t, des_t = orb.detectAndCompute(grey(tex), None)
    nan = RotationAlignment((1.0, 0.0, 0.0, 0.0), math.nan, 0, 0, math.nan, math.nan)
    if des_p is None or des_t is None or len(kp_p) < 3 or len(kp_t) < 3:
        return nan
    ip, it = _match(des_p, des_t)            # mutual Hamming matches
    if ip.size < 3:
        return nan
    pp = np.array([kp_p[i].pt for i in ip])
    pt = np.array([kp_t[i].pt for i in it])
    src = pixel_to_direction(pp[:, 0], pp[:, 1], w, h)
    dst = pixel_to_direction(pt[:, 0], pt[:, 1], w, h)
    r, inl = fit_rotation(src, dst, 2.0 * 2.0 * math.pi / w, hypotheses=512,
                          rng=np.random.default_rng(0))
    if r is None or inl.sum() < 8:
        return RotationAlignment(nan.q, math.nan, int(ip.size), int(inl.sum()), math.nan,
                                 math.nan)
    from .. import quaternion as quat

    q = quat.from_matrix(r)
    # Compare with the texture turned the other way, sampled at up to twice the canvas
    # resolution and then area-averaged to it (turning the panorama instead would blur it
    # by a second bilinear resampling and cost it dB it does not owe).
    src = np.asarray(texture)
    sw, sh = min(src.shape[1], 2 * w), min(src.shape[0], 2 * h)
    turned, _ = rotate_panorama(resize_texture(src, sw, sh), quat.conjugate(q))
    tex_r = resize_texture(turned, w, h)
    angle = math.degrees(float(quat.angle_between(q, np.array([1.0, 0.0, 0.0, 0.0]))))
    return RotationAlignment(tuple(float(x) for x in q), angle, int(ip.size), int(inl.sum()),
                             psnr(pano, tex_r, m), ssim(pano, tex_r, m))
