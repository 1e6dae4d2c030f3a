"""The simulated world: an equirectangular RGB texture, procedural or from a user's image.

Canvas convention (the same as :mod:`.projection` and the panorama): the centre of pixel
``(u, v)`` (column, row) of a ``W × H`` texture is the world direction
``(cos φ cos λ, cos φ sin λ, sin φ)`` with ``λ = π − 2π (u + 0.5) / W`` and
``φ = π/2 − π (v + 0.5) / H`` (world z up; the top row looks up).

:func:`procedural_texture` evaluates a world as a function of that 3-D unit direction,
so it has no seam at ±180° and no singularity at the poles by construction, and the same
world comes out at any size (only sampled more or less finely). Two worlds
(:data:`WORLDS`):

``"horizon"`` (the default, :data:`DEFAULT_WORLD`): a landscape whose up is plain to the
eye, so that a tilted or misregistered panorama shows at a glance:

* a **sky** above elevation 0: a gradient from the horizon's colour to the zenith's,
  clouds (a smooth random field in five octaves, periods 4.5–72°, cut into bands of
  growing opacity), small puffs all over it (a finer field, periods 2–4.5°, thresholded:
  blobs of 1–2°, white on the clear sky, grey on the dense clouds) and a faint grain;
* a **ground** below: fields (a random field in five octaves cut into bands of the
  ground's palette), shade, a grain, a haze towards the horizon, and
  :data:`HORIZON_STONES` stones and bushes (discs of radius 0.25–1.6°, at least 1° below
  the horizon);
* low distant **hills** just above the horizon (a seamless profile over longitude, up
  to a few degrees, partly sunk below it);
* :data:`HORIZON_STRUCTURES` upright **structures** standing on the horizon, grouped in
  a few towns: buildings (2–14° wide, 2.5–24° tall) with windows (lit, dark or
  reflecting, at random) and a roof, some with a spire; striped towers (15–40° tall)
  with a mast; poles (4–14°), most with a crossbar. Their vertical edges are columns of
  the canvas, their bases on the horizon row.

The sky and the ground cycle through a few palettes with the seed (seed 0: a clear day
over a meadow); every colour is jittered per seed.

``"circles"`` (the default before the horizon world; every texture it made before is
made again, byte for byte):

* colour **regions**: a smooth random field on the sphere (a sum of random 3-D plane waves
  in several octaves) cut into bands of palette colours with soft edges;
* a smooth **brightness** and **tint** modulation and a fine **grain** (shorter plane
  waves, periods down to about 1.5°);
* sharp **features** independent of latitude and longitude: discs and rings of random
  radius and colour at random places on the sphere.

In both, every edge has the same angular width, ``edge_deg`` (default: 0.45°, and never
less than 1.5 texture pixels, so a small texture is anti-aliased instead of jagged): sharp
enough that a misalignment of one 1920-wide canvas pixel (0.19°) costs PSNR, smooth enough
that a camera of 5.3 pixels per degree (320 px over 60°) samples it without aliasing.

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
           "save_texture", "texture_directions", "DEFAULT_SIZE", "WORLDS", "DEFAULT_WORLD",
           "HORIZON_STONES", "HORIZON_STRUCTURES"]

#: Default procedural texture size (width, height).
DEFAULT_SIZE = (4096, 2048)
#: The procedural worlds, by name, and the default one.
WORLDS = ("horizon", "circles")
DEFAULT_WORLD = "horizon"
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
                       seed: int = 0, *, world: str = DEFAULT_WORLD,
                       edge_deg: float | None = None, features: int | None = None,
                       structures: int | None = None) -> NDArray[np.uint8]:
    """A seamless procedural world, ``(height, width, 3)`` uint8 RGB (see the module text).

    ``world``: ``"horizon"`` (the default: sky, ground, structures on the horizon) or
    ``"circles"`` (colour regions strewn with discs and rings, the default before).
    ``seed`` picks the world (numpy ``Generator``); ``edge_deg`` the angular width of every
    edge (default ``max(0.45°, 1.5 pixels)``); ``features`` the number of discs and rings
    (circles, default 2400) or of stones on the ground (horizon, default
    :data:`HORIZON_STONES`; 0 also leaves out the sky's puffs and the grain: a smooth
    world); ``structures`` the number of upright structures standing on the horizon
    (horizon only, default :data:`HORIZON_STRUCTURES`). The same ``seed`` gives the same
    world at every size.
    """
    width, height = _check_size(width, height)
    if world not in WORLDS:
        raise TextureError(f"world must be one of {', '.join(WORLDS)}, got {world!r}")
    px_deg = 360.0 / width
    edge = math.radians(max(0.45, 1.5 * px_deg) if edge_deg is None else float(edge_deg))
    if not (math.isfinite(edge) and edge > 0):
        raise TextureError(f"edge_deg must be > 0, got {edge_deg!r}")
    for name, value in (("features", features), ("structures", structures)):
        if value is not None and (int(value) != value or value < 0):
            raise TextureError(f"{name} must be a whole number >= 0, got {value!r}")
    if world == "horizon":
        return _horizon_world(width, height, seed, edge,
                              HORIZON_STONES if features is None else int(features),
                              HORIZON_STRUCTURES if structures is None else int(structures))
    if structures:
        raise TextureError("structures: only the horizon world has them")
    return _circles_world(width, height, seed, edge, 2400 if features is None else int(features))


def _circles_world(width: int, height: int, seed: int, edge: float,
                   features: int) -> NDArray[np.uint8]:
    """The circles world (see the module text): regions, shade, grain, discs and rings."""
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


def _cap_box(c, reach: float, width: int, height: int) -> tuple[int, int, int, int]:
    """The canvas box ``(v0, v1, c0, c1)`` (inclusive rows and columns, one pixel of
    margin) of a spherical cap of angular radius ``reach`` (rad) about the unit vector
    ``c``. The columns may run past the seam (``c0 < 0`` or ``c1 >= width``: take them
    modulo ``width``); a cap that reaches a pole or spans the whole width is
    ``0 .. width - 1``."""
    phi_c = math.asin(max(-1.0, min(1.0, c[2])))
    lam_c = math.atan2(c[1], c[0])
    p_hi, p_lo = phi_c + reach, phi_c - reach
    v0 = max(0, int(math.floor((np.pi / 2 - p_hi) * height / np.pi - 0.5)) - 1)
    v1 = min(height - 1, int(math.ceil((np.pi / 2 - p_lo) * height / np.pi - 0.5)) + 1)
    if p_hi >= np.pi / 2 or p_lo <= -np.pi / 2:
        return v0, v1, 0, width - 1
    dl = math.asin(min(1.0, math.sin(reach) / max(1e-12, math.cos(max(abs(p_hi),
                                                                       abs(p_lo))))))
    u_c = (np.pi - lam_c) * width / (2 * np.pi) - 0.5
    half = dl * width / (2 * np.pi)
    c0, c1 = int(math.floor(u_c - half)) - 1, int(math.ceil(u_c + half)) + 1
    if c1 - c0 + 1 >= width:
        return v0, v1, 0, width - 1
    return v0, v1, c0, c1


def _draw_features(img: NDArray[np.float32], feat: dict[str, NDArray], edge: float) -> None:
    """Paint the discs and rings into ``img`` (in order, later ones on top), each only
    inside its bounding box on the canvas (split at the seam, full width at a pole)."""
    height, width = img.shape[:2]
    lam, phi = _angles(width, height)
    cos_l, sin_l = np.cos(lam), np.sin(lam)
    cos_p, sin_p = np.cos(phi), np.sin(phi)
    f_edge = np.float32(1.0 / edge)
    for c, r, w, col in zip(feat["centre"], feat["radius"], feat["width"], feat["colour"]):
        v0, v1, c0, c1 = _cap_box(c, r + edge, width, height)
        cols = np.arange(c0, c1 + 1) % width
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


# --------------------------------------------------------------------------- the horizon world

#: Defaults of the horizon world: stones on the ground, structures on the horizon.
HORIZON_STONES = 3000
HORIZON_STRUCTURES = 90

#: Skies (zenith, horizon) and grounds (field colours) the horizon world picks from, RGB.
_SKIES = (
    ((38, 86, 168), (160, 190, 226)),      # clear day
    ((58, 90, 160), (214, 186, 150)),      # late afternoon
    ((76, 112, 170), (176, 188, 206)),     # hazy
    ((48, 58, 124), (220, 146, 96)),       # evening
)
_GROUNDS = (
    ((86, 124, 52), (128, 154, 62), (60, 92, 42), (152, 130, 74), (178, 162, 96),
     (108, 82, 50), (138, 150, 82)),                                      # meadow
    ((156, 112, 54), (116, 78, 42), (80, 98, 46), (186, 152, 86), (134, 60, 38),
     (96, 70, 48), (168, 134, 72)),                                       # autumn
    ((196, 168, 120), (168, 134, 92), (142, 102, 70), (214, 192, 148), (118, 96, 74),
     (182, 120, 80), (156, 150, 128)),                                    # arid
)
#: Facade and window colours of the buildings.
_FACADES = ((150, 150, 146), (152, 72, 52), (202, 182, 142), (52, 70, 92), (226, 224, 216),
            (64, 118, 120), (118, 104, 96), (180, 120, 90))
_WINDOWS = ((238, 214, 132), (30, 38, 56), (124, 154, 194), (204, 202, 190), (70, 80, 96))
_STRIPES = (((196, 40, 36), (236, 234, 228)), ((30, 30, 34), (230, 190, 40)),
            ((222, 222, 218), (60, 72, 90)))


def _jitter(rng: np.random.Generator, colours, spread: float = 0.08) -> NDArray[np.float32]:
    c = np.asarray(colours, np.float32)
    return np.clip(c * rng.uniform(1 - spread, 1 + spread, c.shape), 0, 255).astype(np.float32)


def _bands(field: NDArray, grad: NDArray, levels: float, edge: float):
    """A field cut into bands, ``levels`` per unit: the band below and above every pixel
    and the blend between them (an edge of angular width ``edge`` wherever it crosses a
    band boundary; ``grad``: the field's gradient magnitude per radian)."""
    s = field * np.float32(levels)
    g = np.maximum(np.abs(grad) * np.float32(levels), np.float32(1e-3))
    m = np.round(s)
    alpha = _smoothstep((s - m) / (g * np.float32(edge)))
    idx = m.astype(np.int64)
    return idx - 1, idx, alpha


class _Ridge:
    """A seamless profile over longitude: ``Σ a_j cos(j λ + ϕ_j)``, unit variance, and its
    derivative."""

    def __init__(self, rng: np.random.Generator, harmonics: int, slope: float) -> None:
        j = np.arange(1, harmonics + 1, dtype=np.float64)
        a = j ** -slope * rng.uniform(0.5, 1.0, harmonics)
        self.j, self.a = j, a / math.sqrt(0.5 * float(np.sum(a * a)))
        self.phase = rng.uniform(0, 2 * np.pi, harmonics)

    def evaluate(self, lam: NDArray) -> tuple[NDArray, NDArray]:
        arg = lam[:, None] * self.j[None, :] + self.phase[None, :]
        return np.cos(arg) @ self.a, -(np.sin(arg) @ (self.a * self.j))


def _horizon_world(width: int, height: int, seed: int, edge: float, stones: int,
                   structures: int) -> NDArray[np.uint8]:
    """The horizon world (see the module text): sky with clouds, ground with fields and
    stones, distant hills and upright structures standing on the horizon."""
    # One stream per part: fewer stones or structures leave the rest of the world as it is.
    r_sky, r_ground, r_grain, r_stones, r_struct = (
        np.random.default_rng(s) for s in np.random.SeedSequence(seed).spawn(5))

    # The sky and the ground cycle through their kinds with the seed (seed 0: a clear
    # day over a meadow), every colour jittered.
    zenith, horizon = _jitter(r_sky, _SKIES[seed % len(_SKIES)], 0.06)
    clouds = _Waves(r_sky, [5.0, 10.0, 20.0, 40.0, 80.0], 6, slope=0.8)
    cloud_shade = _Waves(r_sky, [4.0, 9.0, 20.0], 4)
    cloud_levels = 2.2
    # Opacity of each cloud band (band m of the field): clear up to m0, solid 3.5 bands on.
    m0 = r_sky.uniform(-2.2, -1.2)
    cloud_rgb = _jitter(r_sky, (248, 248, 250), 0.02)
    hills = _Ridge(r_sky, 48, 1.1)
    hill_height, hill_base = math.radians(r_sky.uniform(1.8, 2.8)), r_sky.uniform(0.1, 0.5)

    ground_palette = _jitter(r_ground, _GROUNDS[seed % len(_GROUNDS)])
    mean = ground_palette.mean(axis=0)
    ground_palette = np.clip(mean + 1.6 * (ground_palette - mean), 0, 255)    # more contrast
    fields = _Waves(r_ground, [3.0, 6.0, 12.0, 24.0, 48.0], 6, slope=1.0)
    ground_shade = _Waves(r_ground, [4.0, 9.0, 20.0], 5)
    ground_levels = 2.4
    hill_rgb = 0.55 * horizon + 0.45 * 0.6 * ground_palette.mean(axis=0)

    grain = _Waves(r_grain, [100.0, 140.0, 190.0], 4, slope=0.5)
    # Small puffs all over the sky (periods 2.1-4.5°: blobs of about 1-2°, the corners a
    # registration needs; a sky of smooth clouds alone leaves it nothing to hold on to at
    # 50-60° up), denser where a smooth field says so.
    puffs = _Waves(r_sky, [80.0, 120.0, 170.0], 4, slope=0.5)
    puff_density = _Waves(r_sky, [6.0, 12.0], 4)
    puff_shadow = _jitter(r_sky, (112, 120, 142), 0.04)

    pad = 3
    coarse_w = min(width, 512)
    coarse_h = max(4, int(round(coarse_w * height / width)))
    dc = _grid_directions(coarse_w, coarse_h, pad)
    f_cl, g_cl = clouds.evaluate(dc, gradient=True)
    f_fi, g_fi = fields.evaluate(dc, gradient=True)
    # Grids of 3 channels (cv2.remap takes at most 4).
    coarse = (np.stack([f_cl, g_cl, cloud_shade.evaluate(dc)[0]], -1),
              np.stack([f_fi, g_fi, ground_shade.evaluate(dc)[0]], -1),
              np.stack([puff_density.evaluate(dc)[0]] * 3, -1))
    fine_w = min(width, 1024)                         # periods >= 1.9°: >= 5 samples
    fine_h = max(4, int(round(fine_w * height / width)))
    df = _grid_directions(fine_w, fine_h, pad)
    fine = np.zeros(df.shape, np.float32)             # grain, puffs, their gradient
    upper = df.shape[0] // 2 + pad + 2                # the puffs only above the horizon
    if stones:
        fine[..., 0] = grain.evaluate(df)[0]
        fine[:upper, :, 1], fine[:upper, :, 2] = puffs.evaluate(df[:upper], gradient=True)
    else:                                             # features=0: a smooth world
        fine[..., 1] = -1e3
    del dc, df

    lam, phi = _angles(width, height)
    ridge, dridge = hills.evaluate(lam)
    hill_top = (hill_height * (ridge - hill_base)).astype(np.float32)      # may dip below 0
    hill_slope = (hill_height * dridge).astype(np.float32)
    top_hill = float(hill_top.max()) + edge
    # Sky side (a = 1) above the horizon, ground (a = 0) below, blended over the strip
    # between: the sky side of the strip stays in ``img`` (structures are painted on it),
    # the ground side waits in ``strip_ground`` until everything else is drawn.
    a_row = _smoothstep((phi / edge).astype(np.float32))
    strip = np.flatnonzero((a_row > 0) & (a_row < 1))
    strip_ground = np.empty((strip.size, width, 3), np.float32)
    floor_row = int(np.flatnonzero(a_row > 0)[-1])     # the last row with a sky side

    def sky(cl, fi, pd, f, g, ph):
        t = np.sqrt(np.clip(np.sin(ph), 0.0, 1.0))[:, None, None]
        base = horizon + (zenith - horizon) * t
        lo, hi, alpha = _bands(cl[..., 0], cl[..., 1], cloud_levels, edge)
        op_lo = np.clip((lo - m0) / 3.5, 0.0, 1.0).astype(np.float32)
        op_hi = np.clip((hi - m0) / 3.5, 0.0, 1.0).astype(np.float32)
        op = (op_lo + (op_hi - op_lo) * alpha)[..., None]
        cloud = cloud_rgb * (np.float32(0.86) + np.float32(0.07)
                             * np.clip(cl[..., 2], -2, 2))[..., None]
        cloud += (puff_shadow - cloud) * (np.float32(0.35) * (1 - t))   # greyer far away
        out = base + (cloud - base) * op
        pa = _smoothstep((f[..., 1] - (np.float32(0.55) - np.float32(0.5) * pd[..., 0]))
                         / (np.maximum(np.abs(f[..., 2]), np.float32(1e-3)) * np.float32(edge)))
        # White puffs where the sky under them is dark, grey ones where it is pale (dense
        # clouds, the sky near the horizon): always in contrast.
        lum = out @ np.array([0.299, 0.587, 0.114], np.float32)
        puff = cloud_rgb + (puff_shadow - cloud_rgb) * _smoothstep((lum - 160) / 25)[..., None]
        out += (puff - out) * pa[..., None]
        out += np.float32(7.0) * g
        low = ph < top_hill                               # the rows the hills reach
        if low.any():
            k = int(np.argmax(low))                       # rows are ordered: top first
            cos_p = np.cos(ph[k:])[:, None]
            width_h = np.float32(edge) * np.sqrt(1 + (hill_slope[None, :] / cos_p) ** 2)
            hm = _smoothstep((hill_top[None, :] - ph[k:, None]) / width_h)[..., None]
            hill = hill_rgb * (np.float32(0.92) + np.float32(0.08)
                               * np.clip(fi[k:, :, 2], -2, 2))[..., None] + np.float32(6.0) * g[k:]
            out[k:] += (hill - out[k:]) * hm
        return out

    def ground(fi, g, ph):
        lo, hi, alpha = _bands(fi[..., 0], fi[..., 1], ground_levels, edge)
        k = len(ground_palette)
        p_lo, p_hi = ground_palette[lo % k], ground_palette[hi % k]
        out = p_lo + (p_hi - p_lo) * alpha[..., None]
        out *= (np.float32(0.85) + np.float32(0.15) * np.clip(fi[..., 2], -2, 2))[..., None]
        out += np.float32(14.0) * g
        # Haze towards the horizon: the far ground fades into the horizon's colour.
        haze = np.float32(0.2) * np.exp(np.minimum(ph, 0) / np.float32(math.radians(6)))
        out += (horizon - out) * haze[:, None, None]
        return out

    img = np.empty((height, width, 3), np.float32)
    step = max(1, (1 << 21) // width)           # ~2 M pixels per block
    for r0 in range(0, height, step):
        r1 = min(height, r0 + step)
        rows = slice(r0, r1)
        ph = phi[rows].astype(np.float32)
        a = a_row[rows]
        cl, fi, pd = (_upsample(grid, pad, width, height, rows) for grid in coarse)
        f = _upsample(fine, pad, width, height, rows)
        g = f[..., 0:1]
        n_sky = int(np.count_nonzero(a > 0))            # rows are ordered: sky first
        n_ground = int(np.count_nonzero(a < 1))
        if n_sky:
            img[r0:r0 + n_sky] = sky(cl[:n_sky], fi[:n_sky], pd[:n_sky], f[:n_sky], g[:n_sky],
                                     ph[:n_sky])
        if n_ground:
            k0 = ph.size - n_ground
            out = ground(fi[k0:], g[k0:], ph[k0:])
            rs = np.arange(r0 + k0, r1)
            in_strip = a_row[rs] > 0
            img[rs[~in_strip]] = out[~in_strip]
            strip_ground[np.searchsorted(strip, rs[in_strip])] = out[in_strip]
        del cl, fi, pd, f, g

    _draw_discs(img, _stones(r_stones, stones, ground_palette, edge), edge)
    for s in _structures(r_struct, structures):
        _draw_structure(img, s, edge, floor_row)
    if strip.size:
        a = a_row[strip][:, None, None]
        img[strip] = strip_ground + (img[strip] - strip_ground) * a
    np.clip(img, 0.0, 255.0, out=img)
    np.rint(img, out=img)
    return img.astype(np.uint8)


def _draw_discs(img: NDArray[np.float32], feat: dict[str, NDArray], edge: float) -> None:
    """Paint small discs (``feat`` as :func:`_features` gives them, rings left out) into
    ``img`` in order, later ones on top: :func:`_draw_features` in float32, the angle
    from the centre taken as the chord ``2 sin(d/2)`` (short of ``d`` by ``d³/24``:
    under 0.001° within 3°), each inside its bounding box (a view of ``img`` unless it
    crosses the seam or reaches a pole)."""
    height, width = img.shape[:2]
    lam, phi = _angles(width, height)
    cos_l, sin_l = np.cos(lam).astype(np.float32), np.sin(lam).astype(np.float32)
    cos_p, sin_p = np.cos(phi).astype(np.float32), np.sin(phi).astype(np.float32)
    f_edge = np.float32(1.0 / edge)
    for c, r, col in zip(feat["centre"], feat["radius"], feat["colour"]):
        v0, v1, c0, c1 = _cap_box(c, r + edge, width, height)
        rows = slice(v0, v1 + 1)
        cols = slice(c0, c1 + 1) if 0 <= c0 and c1 < width else np.arange(c0, c1 + 1) % width
        cx, cy, cz = (np.float32(x) for x in c)
        horiz = cos_l[cols] * cx + sin_l[cols] * cy
        dot = cos_p[rows, None] * horiz[None, :] + sin_p[rows, None] * cz
        chord = np.sqrt(np.maximum(np.float32(2) - np.float32(2) * dot, np.float32(0)))
        alpha = _smoothstep((np.float32(r) - chord) * f_edge)
        if isinstance(cols, slice):
            block = img[rows, cols]                       # a view: painted in place
            block += (col - block) * alpha[..., None]
        else:
            block = img[rows][:, cols]
            block += (col - block) * alpha[..., None]
            img[rows, cols] = block


def _stones(rng: np.random.Generator, n: int, palette: NDArray[np.float32],
            edge: float) -> dict[str, NDArray]:
    """Stones and bushes on the ground: discs (in the format of :func:`_features`) whose
    every point is at least 1° below the horizon."""
    radius = np.radians(np.exp(rng.uniform(np.log(0.25), np.log(1.6), n)))
    z_max = -np.sin(radius + edge + np.radians(1.0))
    z = rng.uniform(-1.0, 1.0, n) * (1 + z_max) * 0.5 + (z_max - 1) * 0.5
    lam = rng.uniform(-np.pi, np.pi, n)
    c = np.sqrt(1 - z * z)
    centre = np.stack([c * np.cos(lam), c * np.sin(lam), z], -1)
    # Bushes and dark stones (the field's colour, darker), grey stones, pale sand.
    base = palette[rng.integers(len(palette), size=n)]
    kind = rng.uniform(size=n)[:, None]
    grey = rng.uniform(185, 245, (n, 1)) * np.array([1.0, 0.98, 0.94])
    colour = np.where(kind < 0.55, base * rng.uniform(0.1, 0.35, (n, 1)),
                      np.where(kind < 0.85, grey, 0.3 * base + 0.7 * np.array([238.0, 228.0, 200.0])))
    return {"centre": centre, "radius": radius, "width": np.zeros(n),
            "colour": colour.astype(np.float32)}


def _structures(rng: np.random.Generator, n: int) -> list[dict]:
    """Upright structures standing on the horizon: buildings with windows, striped towers,
    poles. Angles in radians; ``lam`` the centre's longitude, ``half`` the half width,
    ``top`` the elevation of the top. Drawn in the order given (big ones first)."""
    towns = rng.uniform(-np.pi, np.pi, 4)
    out = []
    for _ in range(n):
        kind = rng.choice(["building", "tower", "pole"], p=[0.56, 0.12, 0.32])
        if rng.uniform() < 0.65:
            lam = towns[rng.integers(4)] + rng.normal(0, math.radians(14))
        else:
            lam = rng.uniform(-np.pi, np.pi)
        s = {"kind": kind, "lam": float(lam)}
        if kind == "building":
            half = math.radians(math.exp(rng.uniform(math.log(1.0), math.log(7.0))))
            top = math.radians(math.exp(rng.uniform(math.log(2.5), math.log(24.0))))
            pitch_x = math.radians(rng.uniform(1.1, 2.0))
            pitch_y = math.radians(rng.uniform(1.1, 2.0))
            nx = max(1, int((2 * half - math.radians(0.8)) / pitch_x))
            ny = max(0, int((top - math.radians(1.4)) / pitch_y))
            lit = rng.uniform(0.1, 0.7)
            states = np.where(rng.uniform(size=(ny, nx)) < lit, 0,
                              rng.integers(1, len(_WINDOWS), size=(ny, nx)))
            # Irregular windows (a regular grid is a repeated pattern a registration can
            # confuse): every column and floor shifted a little, every window its own
            # size, some bricked up (size 0).
            size = np.stack([rng.uniform(0.35, 0.75, (ny, nx)), rng.uniform(0.4, 0.75, (ny, nx))], -1)
            size[rng.uniform(size=(ny, nx)) < 0.12] = 0.0
            s.update(half=half, top=top, facade=_jitter(rng, _FACADES[rng.integers(len(_FACADES))]),
                     pitch=(pitch_x, pitch_y), size=size.astype(np.float32),
                     shift=(rng.uniform(-0.12, 0.12, nx).astype(np.float32),
                            rng.uniform(-0.1, 0.1, ny).astype(np.float32)),
                     windows=np.asarray(_WINDOWS, np.float32)[states]
                     * rng.uniform(0.85, 1.1, (ny, nx, 1)).astype(np.float32),
                     roof=math.radians(rng.uniform(0.4, 1.0)),
                     spire=(math.radians(rng.uniform(0.35, 0.6)), math.radians(rng.uniform(2, 6)))
                     if rng.uniform() < 0.25 else None)
        elif kind == "tower":
            half = math.radians(rng.uniform(0.5, 1.4))
            top = math.radians(rng.uniform(15.0, 40.0))
            bounds = np.cumsum(np.radians(rng.uniform(0.9, 3.5, 40)))
            pair = _STRIPES[rng.integers(len(_STRIPES))]
            s.update(half=half, top=top, stripes=bounds[bounds < top - math.radians(0.5)],
                     colours=_jitter(rng, pair, 0.05))
        else:
            half = math.radians(rng.uniform(0.28, 0.45))
            top = math.radians(rng.uniform(4.0, 14.0))
            s.update(half=half, top=top, colour=_jitter(rng, (54, 46, 40), 0.3),
                     bar=math.radians(rng.uniform(1.0, 2.2)) if rng.uniform() < 0.6 else None)
        out.append(s)
    out.sort(key=lambda s: -s["half"] * s["top"])
    return out


def _rect_box(img: NDArray, lam_c: float, half: float, top: float, edge: float,
              floor_row: int):
    """Rows and columns of the canvas around a structure of half width ``half`` at
    longitude ``lam_c``, from row ``floor_row`` (the last one with a sky side: the horizon
    strip) up to elevation ``top``; and per row / column: the elevation, the horizontal
    angle from the centre (λ, wrapped) and cos φ."""
    height, width = img.shape[:2]
    v0 = max(0, int(math.floor((np.pi / 2 - (top + edge)) * height / np.pi - 0.5)) - 1)
    reach = half + 2 * edge / math.cos(min(1.5, top + edge))
    u_c = (np.pi - lam_c) * width / (2 * np.pi) - 0.5
    c0 = int(math.floor(u_c - reach * width / (2 * np.pi))) - 1
    c1 = int(math.ceil(u_c + reach * width / (2 * np.pi))) + 1
    cols = np.arange(c0, c1 + 1) % width if c1 - c0 + 1 < width else np.arange(width)
    rows = np.arange(v0, min(floor_row, height - 1) + 1)
    lam, phi = _angles(width, height)
    dl = (lam[cols] - lam_c + np.pi) % (2 * np.pi) - np.pi
    ph = phi[rows]
    return rows, cols, ph.astype(np.float32), dl.astype(np.float32), np.cos(ph).astype(np.float32)


def _paint(img: NDArray, rows, cols, alpha: NDArray, colour) -> None:
    block = img[rows[:, None], cols[None, :]]
    block += (np.asarray(colour, np.float32) - block) * alpha[..., None]
    img[rows[:, None], cols[None, :]] = block


def _draw_structure(img: NDArray[np.float32], s: dict, edge: float, floor_row: int) -> None:
    """Paint one structure (see :func:`_structures`), opaque, standing on the horizon."""
    top = s["top"] + {"building": s["spire"][1] if s.get("spire") else 0.0,
                      "tower": math.radians(3.0)}.get(s["kind"], 0.0)
    rows, cols, ph, dl, cos_p = _rect_box(img, s["lam"], max(s["half"], s.get("bar") or 0.0),
                                         top, edge, floor_row)
    fe = np.float32(1.0 / edge)
    x = np.abs(dl)[None, :] * cos_p[:, None]            # horizontal angle from the axis

    def rect(half, y0, y1):
        """Alpha of an upright rectangle: |x| < half (scaled with cos φ), y0 < φ < y1."""
        h = np.float32(half) * cos_p[:, None]
        ax = _smoothstep((h - x) * fe)
        ay = _smoothstep((np.float32(y1) - ph) * fe)
        if y0 is not None:
            ay = ay * _smoothstep((ph - np.float32(y0)) * fe)
        return ax * ay[:, None]

    body = rect(s["half"], None, s["top"])
    if s["kind"] == "building":
        block = img[rows[:, None], cols[None, :]]
        facade = s["facade"]
        colour = np.broadcast_to(facade, block.shape).copy()
        win = s["windows"]
        ny, nx = win.shape[:2]
        if ny:
            px, py = s["pitch"]
            # Window cells: nx columns centred on the axis, ny rows from 0.7° up.
            u = np.broadcast_to((dl[None, :] + np.float32(nx * px / 2)) / np.float32(px), x.shape)
            v = ((ph - np.float32(math.radians(0.7))) / np.float32(py))[:, None]
            i = np.floor(u).astype(np.int64)
            j = np.broadcast_to(np.floor(v).astype(np.int64), x.shape)
            fu, fv = u - i, np.broadcast_to(v, x.shape) - j
            inside = (i >= 0) & (i < nx) & (j >= 0) & (j < ny)
            ic, jc = np.clip(i, 0, nx - 1), np.clip(j, 0, ny - 1)
            size = s["size"][jc, ic]
            sx, sy = s["shift"]
            dx = (size[..., 0] / 2 - np.abs(fu - np.float32(0.5) - sx[ic])) * np.float32(px) * cos_p[:, None]
            dy = (size[..., 1] / 2 - np.abs(fv - np.float32(0.5) - sy[jc])) * np.float32(py)
            wa = _smoothstep(dx * fe) * _smoothstep(dy * fe) * inside
            wc = win[jc, ic]
            colour += (wc - colour) * wa[..., None]
        roof = rect(s["half"] + math.radians(0.15), s["top"] - s["roof"], s["top"])
        colour += (facade * np.float32(0.6) - colour) * roof[..., None]
        block += (colour - block) * body[..., None]
        img[rows[:, None], cols[None, :]] = block
        if s["spire"] is not None:
            w, h = s["spire"]
            _paint(img, rows, cols, rect(w / 2, s["top"] - edge, s["top"] + h),
                   facade * np.float32(0.5))
    elif s["kind"] == "tower":
        c0, c1 = s["colours"]
        block = img[rows[:, None], cols[None, :]]
        # Stripes: colour c0, then every boundary switches to the other colour.
        t = np.zeros(ph.shape, np.float32)
        sign = 1.0
        for b in s["stripes"]:
            t += np.float32(sign) * _smoothstep((ph - np.float32(b)) * fe)
            sign = -sign
        colour = c0 + (c1 - c0) * t[:, None, None]
        block += (colour - block) * body[..., None]
        img[rows[:, None], cols[None, :]] = block
        _paint(img, rows, cols, rect(s["half"] * 0.35, s["top"] - edge, s["top"] + math.radians(3)),
               c0 * np.float32(0.5))
    else:
        _paint(img, rows, cols, body, s["colour"])
        if s["bar"] is not None:
            _paint(img, rows, cols, rect(s["bar"], s["top"] - math.radians(1.2),
                                         s["top"] - math.radians(0.7)), s["colour"])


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
