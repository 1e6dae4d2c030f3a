"""The simulated world: an equirectangular RGB texture, procedural or from a user's image.

Canvas convention (the same as :mod:`.projection` and the panorama): the centre of pixel
``(u, v)`` (column, row) of a ``W × H`` texture is the world direction
``(cos φ cos λ, cos φ sin λ, sin φ)`` with ``λ = π − 2π (u + 0.5) / W`` and
``φ = π/2 − π (v + 0.5) / H`` (world z up; the top row looks up).

:func:`procedural_texture` evaluates the world as a function of that 3-D unit direction,
so it has no seam at ±180° and no singularity at the poles by construction, and the same
world comes out at any size (only sampled more or less finely). It is made of

* colour **regions**: a smooth random field on the sphere (a sum of random 3-D plane waves
  in several octaves) cut into bands of palette colours with soft edges;
* a smooth **brightness** and **tint** modulation and a fine **grain** (shorter plane
  waves, periods down to about 1.5°);
* sharp **features** independent of latitude and longitude: discs and rings of random
  radius and colour at random places on the sphere.

Every edge has the same angular width, ``edge_deg`` (default: 0.45°, and never less than
1.5 texture pixels, so a small texture is anti-aliased instead of jagged): sharp enough
that a misalignment of one 1920-wide canvas pixel (0.19°) costs PSNR, smooth enough that
a camera of 5.3 pixels per degree (320 px over 60°) samples it without aliasing.

:func:`load_texture` reads a user's image instead (anything OpenCV reads).
"""
from __future__ import annotations

import math
import warnings
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from ..errors import UkfOrientationError

__all__ = ["TextureError", "TextureWarning", "procedural_texture", "load_texture",
           "save_texture", "texture_directions", "DEFAULT_SIZE"]

#: Default procedural texture size (width, height).
DEFAULT_SIZE = (4096, 2048)
#: Largest texture side accepted (memory: a 16384×8192 RGB texture is 400 MB).
MAX_SIDE = 16384


class TextureError(UkfOrientationError):
    """A texture cannot be made or read (bad size, unreadable image)."""


class TextureWarning(UserWarning):
    """A user's texture was adapted (resized to 2:1, converted to RGB)."""


def _check_size(width: int, height: int) -> tuple[int, int]:
    try:
        w, h = int(width), int(height)
    except (TypeError, ValueError):
        raise TextureError(f"texture size must be whole pixels, got {width!r}x{height!r}") from None
    if w != width or h != height or w < 16 or h < 8 or w > MAX_SIDE or h > MAX_SIDE:
        raise TextureError(
            f"texture size must be whole pixels, width in [16, {MAX_SIDE}] and height in "
            f"[8, {MAX_SIDE}], got {width}x{height}")
    return w, h


# --------------------------------------------------------------------------- geometry

def _angles(width: int, height: int) -> tuple[NDArray, NDArray]:
    """Longitude of every column and latitude of every row (pixel centres), float64."""
    lam = np.pi - 2.0 * np.pi * (np.arange(width) + 0.5) / width
    phi = np.pi / 2.0 - np.pi * (np.arange(height) + 0.5) / height
    return lam, phi


def texture_directions(width: int, height: int, dtype=np.float64) -> NDArray:
    """World unit direction of every pixel centre, ``(H, W, 3)``."""
    lam, phi = _angles(width, height)
    d = np.empty((height, width, 3), dtype)
    c = np.cos(phi)[:, None]
    d[..., 0] = c * np.cos(lam)[None, :]
    d[..., 1] = c * np.sin(lam)[None, :]
    d[..., 2] = np.sin(phi)[:, None]
    return d


# --------------------------------------------------------------------------- smooth fields

class _Waves:
    """A random smooth field on the sphere: ``Σ a_j cos(k_j · d + ϕ_j)``, unit variance."""

    def __init__(self, rng: np.random.Generator, wavenumbers: list[float], per_octave: int,
                 slope: float = 1.0) -> None:
        ks, amps = [], []
        for k in wavenumbers:
            dirs = rng.normal(size=(per_octave, 3))
            dirs /= np.linalg.norm(dirs, axis=1, keepdims=True)
            mag = k * rng.uniform(0.8, 1.25, size=per_octave)
            ks.append(dirs * mag[:, None])
            amps.append(np.full(per_octave, k ** -slope))
        self.k = np.concatenate(ks)
        a = np.concatenate(amps)
        self.a = a / math.sqrt(0.5 * float(np.sum(a * a)))
        self.phase = rng.uniform(0.0, 2.0 * np.pi, size=self.a.size)

    def evaluate(self, d: NDArray, gradient: bool = False) -> tuple[NDArray, NDArray | None]:
        """Field at directions ``d [..., 3]`` and, optionally, the magnitude of its gradient
        along the sphere (per radian)."""
        f = np.zeros(d.shape[:-1], np.float32)
        g = np.zeros(d.shape, np.float32) if gradient else None
        for k, a, ph in zip(self.k, self.a, self.phase):
            arg = d @ k.astype(np.float32) + np.float32(ph)
            f += np.float32(a) * np.cos(arg)
            if gradient:
                g -= (np.float32(a) * np.sin(arg))[..., None] * k.astype(np.float32)
        if not gradient:
            return f, None
        radial = np.sum(g * d, axis=-1, keepdims=True)
        gt = np.linalg.norm(g - radial * d, axis=-1)
        return f, gt


def _grid_directions(width: int, height: int, pad: int) -> NDArray[np.float32]:
    """Directions of a ``width × height`` grid padded by ``pad`` pixels on every side,
    continued across the ±180° seam (wrap) and across the poles (reflection with half a
    turn of longitude), so that interpolating inside it is seamless."""
    d = texture_directions(width, height, np.float32)
    d = np.concatenate([d[:, -pad:], d, d[:, :pad]], axis=1)
    top = np.roll(d[:pad][::-1], width // 2, axis=1)
    bottom = np.roll(d[-pad:][::-1], width // 2, axis=1)
    if width % 2:
        # Half a turn is not a whole number of columns: evaluate the true directions.
        lam, phi = _angles(width, height)
        lam_p = np.concatenate([lam[-pad:] + 2 * np.pi, lam, lam[:pad] - 2 * np.pi])
        phi_t = np.pi / 2.0 + (np.arange(pad, 0, -1) - 0.5) * np.pi / height
        phi_b = -np.pi / 2.0 - (np.arange(1, pad + 1) - 0.5) * np.pi / height

        def ring(ph):
            c = np.cos(ph)[:, None]
            return np.stack(np.broadcast_arrays(c * np.cos(lam_p), c * np.sin(lam_p),
                                                np.sin(ph)[:, None]), -1).astype(np.float32)
        top, bottom = ring(phi_t), ring(phi_b)
    return np.concatenate([top, d, bottom], axis=0)


def _upsample(grid: NDArray[np.float32], pad: int, width: int, height: int,
              rows: slice) -> NDArray[np.float32]:
    """Bicubic interpolation of a padded low-resolution grid (see :func:`_grid_directions`)
    at the pixel centres of rows ``rows`` of a ``width × height`` texture."""
    import cv2

    gh = grid.shape[0] - 2 * pad
    gw = grid.shape[1] - 2 * pad
    u = ((np.arange(width) + 0.5) * (gw / width) - 0.5 + pad).astype(np.float32)
    r = np.arange(height)[rows]
    v = ((r + 0.5) * (gh / height) - 0.5 + pad).astype(np.float32)
    map_x = np.broadcast_to(u[None, :], (v.size, width))
    map_y = np.broadcast_to(v[:, None], (v.size, width))
    return cv2.remap(grid, np.ascontiguousarray(map_x), np.ascontiguousarray(map_y),
                     cv2.INTER_CUBIC, borderMode=cv2.BORDER_REPLICATE)


def _smoothstep(x: NDArray) -> NDArray:
    """0 below −½, 1 above +½, C¹ in between (an edge of unit width centred on 0)."""
    t = np.clip(x + np.float32(0.5), 0.0, 1.0)
    return t * t * (np.float32(3.0) - np.float32(2.0) * t)


def _palette(rng: np.random.Generator, n: int) -> NDArray[np.float32]:
    """``n`` distinct RGB colours (0..255): spread hues, varied saturation and value."""
    import colorsys

    hues = (np.arange(n) / n + rng.uniform()) % 1.0
    rng.shuffle(hues)
    sat = rng.uniform(0.35, 0.9, n)
    val = rng.uniform(0.35, 0.95, n)
    return np.array([colorsys.hsv_to_rgb(h, s, v) for h, s, v in zip(hues, sat, val)],
                    np.float32) * 255.0


# --------------------------------------------------------------------------- the texture

def procedural_texture(width: int = DEFAULT_SIZE[0], height: int = DEFAULT_SIZE[1],
                       seed: int = 0, *, edge_deg: float | None = None,
                       features: int = 2400) -> NDArray[np.uint8]:
    """A seamless procedural world, ``(height, width, 3)`` uint8 RGB (see the module text).

    ``seed`` picks the world (numpy ``Generator``); ``edge_deg`` the angular width of every
    edge (default ``max(0.45°, 1.5 pixels)``); ``features`` the number of discs and rings.
    The same ``seed`` gives the same world at every size.
    """
    width, height = _check_size(width, height)
    px_deg = 360.0 / width
    edge = math.radians(max(0.45, 1.5 * px_deg) if edge_deg is None else float(edge_deg))
    if not (math.isfinite(edge) and edge > 0):
        raise TextureError(f"edge_deg must be > 0, got {edge_deg!r}")
    rng = np.random.default_rng(seed)

    # Smooth fields (periods >= ~8°) on a coarse grid, the grain (periods down to ~1.5°) on
    # a finer one; both interpolated bicubically. Wavenumber k: period 2π/k radians.
    regions = _Waves(rng, [2.5, 5.0, 10.0, 20.0], 6, slope=1.2)
    shade = _Waves(rng, [3.0, 7.0, 15.0], 5)
    tint = _Waves(rng, [3.0, 8.0], 5)
    grain = _Waves(rng, [120.0, 170.0, 240.0], 4, slope=0.5)
    n_colours = 9
    palette = _palette(rng, n_colours)
    tint_colour = rng.normal(size=3).astype(np.float32)
    tint_colour *= 30.0 / np.linalg.norm(tint_colour)
    feat = _features(rng, features)

    pad = 3
    coarse_w = min(width, 512)
    coarse_h = max(4, int(round(coarse_w * height / width)))
    dc = _grid_directions(coarse_w, coarse_h, pad)
    f_reg, g_reg = regions.evaluate(dc, gradient=True)
    coarse = np.stack([f_reg, g_reg, shade.evaluate(dc)[0], tint.evaluate(dc)[0]], -1)
    fine_w = min(width, 2048)
    fine_h = max(4, int(round(fine_w * height / width)))
    fine = grain.evaluate(_grid_directions(fine_w, fine_h, pad))[0]
    del dc

    levels = np.float32(1.6)      # region bands per unit of the field's standard deviation
    out = np.empty((height, width, 3), np.uint8)
    img = np.empty((height, width, 3), np.float32)
    step = max(1, (1 << 21) // width)           # ~2 M pixels per block
    for r0 in range(0, height, step):
        rows = slice(r0, min(height, r0 + step))
        c = _upsample(coarse, pad, width, height, rows)
        s = c[..., 0] * levels
        grad = np.maximum(np.abs(c[..., 1]) * levels, np.float32(1e-3))
        m = np.round(s)
        alpha = _smoothstep((s - m) / (grad * np.float32(edge)))
        idx = m.astype(np.int64)
        lo = palette[(idx - 1) % n_colours]
        hi = palette[idx % n_colours]
        colour = lo + (hi - lo) * alpha[..., None]
        colour *= (np.float32(0.8) + np.float32(0.2) * np.clip(c[..., 2], -2, 2))[..., None]
        colour += c[..., 3:4] * tint_colour
        colour += (np.float32(9.0) * _upsample(fine, pad, width, height, rows))[..., None]
        img[rows] = colour
    _draw_features(img, feat, edge)
    np.clip(img, 0.0, 255.0, out=img)
    np.rint(img, out=img)
    out[...] = img
    return out


def _features(rng: np.random.Generator, n: int) -> dict[str, NDArray]:
    """Random discs and rings: centre (unit vector), radius, ring width (0: disc), colour."""
    centre = rng.normal(size=(n, 3))
    centre /= np.linalg.norm(centre, axis=1, keepdims=True)
    ring = rng.uniform(size=n) < 0.35
    radius = np.radians(np.exp(rng.uniform(np.log(0.7), np.log(4.0), n)))
    width = np.where(ring, np.radians(rng.uniform(0.5, 1.2, n)), 0.0)
    radius = np.where(ring, radius + width, radius)
    # Colours: mostly dark or light so the features stand out of the regions.
    base = rng.uniform(0.0, 1.0, (n, 3)) * 90.0
    light = rng.uniform(size=n) < 0.5
    colour = np.where(light[:, None], 255.0 - base, base).astype(np.float32)
    return {"centre": centre, "radius": radius, "width": width, "colour": colour}


def _draw_features(img: NDArray[np.float32], feat: dict[str, NDArray], edge: float) -> None:
    """Paint the discs and rings into ``img`` (in order, later ones on top), each only
    inside its bounding box on the canvas (split at the seam, full width at a pole)."""
    height, width = img.shape[:2]
    lam, phi = _angles(width, height)
    cos_l, sin_l = np.cos(lam), np.sin(lam)
    cos_p, sin_p = np.cos(phi), np.sin(phi)
    f_edge = np.float32(1.0 / edge)
    for c, r, w, col in zip(feat["centre"], feat["radius"], feat["width"], feat["colour"]):
        reach = r + edge                       # farthest angle any paint reaches
        phi_c = math.asin(max(-1.0, min(1.0, c[2])))
        lam_c = math.atan2(c[1], c[0])
        p_hi, p_lo = phi_c + reach, phi_c - reach
        v0 = max(0, int(math.floor((np.pi / 2 - p_hi) * height / np.pi - 0.5)) - 1)
        v1 = min(height - 1, int(math.ceil((np.pi / 2 - p_lo) * height / np.pi - 0.5)) + 1)
        if p_hi >= np.pi / 2 or p_lo <= -np.pi / 2:
            cols = np.arange(width)
        else:
            dl = math.asin(min(1.0, math.sin(reach) / max(1e-12, math.cos(max(abs(p_hi), abs(p_lo))))))
            u_c = (np.pi - lam_c) * width / (2 * np.pi) - 0.5
            half = dl * width / (2 * np.pi)
            c0, c1 = int(math.floor(u_c - half)) - 1, int(math.ceil(u_c + half)) + 1
            cols = np.arange(c0, c1 + 1) % width if c1 - c0 + 1 < width else np.arange(width)
        rows = slice(v0, v1 + 1)
        horiz = cos_l[cols] * c[0] + sin_l[cols] * c[1]
        dot = cos_p[rows, None] * horiz[None, :] + sin_p[rows, None] * c[2]
        dist = np.arccos(np.clip(dot, -1.0, 1.0)).astype(np.float32)
        if w > 0:
            alpha = _smoothstep((np.float32(w / 2) - np.abs(dist - np.float32(r - w / 2))) * f_edge)
        else:
            alpha = _smoothstep((np.float32(r) - dist) * f_edge)
        if not alpha.any():
            continue
        block = img[rows][:, cols]
        block += (col - block) * alpha[..., None]
        img[rows, cols] = block


# --------------------------------------------------------------------------- user images

def load_texture(path: str | Path) -> NDArray[np.uint8]:
    """A user's equirectangular image as ``(H, W, 3)`` uint8 RGB.

    Any image OpenCV reads (PNG, JPEG, TIFF, ...; 8 or 16 bit; grey, RGB or RGBA). An image
    that is not 2:1 is resized to ``W × W/2`` with a :class:`TextureWarning`.
    """
    import cv2

    path = Path(path)
    if not path.is_file():
        raise TextureError(f"{path}: no such image file")
    img = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
    if img is None or img.size == 0:
        raise TextureError(f"{path}: not an image OpenCV can read")
    if img.dtype == np.uint16:
        img = ((img.astype(np.float32) + 128.0) / 257.0).clip(0, 255).astype(np.uint8)
    elif img.dtype != np.uint8:
        if not np.issubdtype(img.dtype, np.floating):
            raise TextureError(f"{path}: unsupported pixel type {img.dtype} (use 8 or 16 bit)")
        img = np.clip(np.nan_to_num(img) * 255.0, 0, 255).astype(np.uint8)
    if img.ndim == 2:
        img = cv2.cvtColor(img, cv2.COLOR_GRAY2RGB)
    elif img.shape[2] == 4:
        img = cv2.cvtColor(img, cv2.COLOR_BGRA2RGB)
    elif img.shape[2] == 3:
        img = cv2.cvtColor(img, cv2.COLOR_BGR2RGB)
    else:
        raise TextureError(f"{path}: expected a grey, RGB or RGBA image, got {img.shape[2]} channels")
    h, w = img.shape[:2]
    if w != 2 * h:
        nw = max(16, min(MAX_SIDE, w))
        nw -= nw % 2
        warnings.warn(f"{path}: {w}x{h} is not 2:1 (equirectangular); resized to "
                      f"{nw}x{nw // 2}", TextureWarning, stacklevel=2)
        interp = cv2.INTER_AREA if nw // 2 < h else cv2.INTER_CUBIC
        img = cv2.resize(img, (nw, nw // 2), interpolation=interp)
    _check_size(img.shape[1], img.shape[0])
    return np.ascontiguousarray(img)


def save_texture(path: str | Path, texture: NDArray[np.uint8]) -> None:
    """Write an RGB texture as PNG (full resolution, lossless)."""
    import cv2

    path = Path(path)
    if not cv2.imwrite(str(path), np.ascontiguousarray(texture[..., ::-1]),
                       [cv2.IMWRITE_PNG_COMPRESSION, 3]):
        raise TextureError(f"{path}: cannot write the texture image")
