"""The simulated world: procedural_texture (seamless, deterministic, structured; the
horizon world, the default, and the circles world) and load_texture (user images). No
rclpy."""
import warnings

import cv2
import numpy as np
import pytest

from ukf_orientation.core import quaternion as quat
from ukf_orientation.core.panorama.projection import PinholeCamera, render_view
from ukf_orientation.core.panorama.registration import RegistrationConfig, _features, _to_grey
from ukf_orientation.core.sim.texture import (
    DEFAULT_WORLD, WORLDS, TextureError, TextureWarning, load_texture, procedural_texture,
    save_texture,
)

W, H = 1024, 512


@pytest.fixture(scope="module", params=WORLDS)
def world(request):
    return request.param


@pytest.fixture(scope="module")
def tex(world):
    return procedural_texture(W, H, seed=0, world=world)


def psnr(a, b):
    mse = np.mean((a.astype(float) - b.astype(float)) ** 2)
    return 10 * np.log10(255.0 ** 2 / mse)


def test_shape_dtype_and_determinism(tex, world):
    assert tex.shape == (H, W, 3) and tex.dtype == np.uint8
    assert np.array_equal(tex, procedural_texture(W, H, seed=0, world=world))
    other = procedural_texture(W, H, seed=1, world=world)
    assert psnr(tex, other) < 15            # another seed is another world
    # Uses the whole range, all channels, many colours.
    assert tex.min() < 20 and tex.max() > 235
    assert len(np.unique(tex.reshape(-1, 3) // 32, axis=0)) > 100


def test_no_seam_at_180_degrees(tex):
    t = tex.astype(float)
    seam = np.abs(t[:, 0] - t[:, -1])
    neighbours = np.abs(np.diff(t, axis=1))
    assert seam.mean() < 1.5 * neighbours.mean()
    assert seam.max() <= neighbours.max()
    # Rolling the texture by half a turn moves the seam to the middle: still no step.
    rolled = np.roll(t, W // 2, axis=1)
    mid = np.abs(rolled[:, W // 2 - 1] - rolled[:, W // 2])
    assert mid.mean() < 1.5 * neighbours.mean()


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_poles_are_continuous(seed, world):
    t = procedural_texture(W, H, seed=seed, world=world).astype(float)
    steepest = np.abs(np.diff(t, axis=0)).max()
    for row in (0, H - 1):
        # The pole row is a ring one vertical step across: it can vary no more than one
        # step of the texture's steepest edge.
        assert np.ptp(t[row], axis=0).max() <= steepest + 1
        # Pixels across the pole are neighbours: their differences look like vertical ones.
        across = np.abs(t[row] - np.roll(t[row], W // 2, axis=0))
        assert across.max() <= steepest + 1


def test_smooth_world_is_constant_along_the_pole_rows(world):
    # (The horizon world's hills once reached the poles here: 17 grey levels along row 0.)
    t = procedural_texture(W, H, seed=3, world=world, features=0, edge_deg=6.0).astype(float)
    equator = t[H // 2].std(axis=0).mean()
    assert equator > 10
    for row in (0, H - 1):
        assert t[row].std(axis=0).max() < 0.05 * equator, row


def test_same_world_at_every_size(world):
    big = procedural_texture(2048, 1024, seed=5, world=world, edge_deg=1.2)
    small = procedural_texture(512, 256, seed=5, world=world, edge_deg=1.2)
    down = cv2.resize(big, (512, 256), interpolation=cv2.INTER_AREA)
    assert psnr(down, small) > 24
    assert psnr(down, procedural_texture(512, 256, seed=6, world=world, edge_deg=1.2)) < 15


def test_one_pixel_misalignment_shows(world):
    t = procedural_texture(2048, 1024, seed=0, world=world)
    assert psnr(t, np.roll(t, 1, axis=1)) < 30
    assert psnr(t, np.roll(t, 1, axis=0)) < 30


@pytest.mark.parametrize("size", [(10, 5), (0, 0), (100.5, 50), (20000, 10000)])
def test_bad_sizes(size):
    with pytest.raises(TextureError):
        procedural_texture(*size)


@pytest.mark.parametrize("kwargs, fragment", [
    (dict(world="moon"), "world must be one of horizon, circles"),
    (dict(features=-1), "features"),
    (dict(structures=2.5), "structures"),
    (dict(world="circles", structures=3), "only the horizon world"),
    (dict(edge_deg=0.0), "edge_deg"),
])
def test_bad_arguments(kwargs, fragment):
    with pytest.raises(TextureError, match=fragment):
        procedural_texture(64, 32, **kwargs)


# ---- the horizon world -------------------------------------------------------------
def elevation_of_rows(height):
    return 90.0 - 180.0 * (np.arange(height) + 0.5) / height


def test_the_default_world_is_the_horizon_and_the_circles_world_is_kept():
    assert DEFAULT_WORLD == "horizon" and set(WORLDS) == {"horizon", "circles"}
    assert np.array_equal(procedural_texture(256, 128), procedural_texture(256, 128, world="horizon"))
    assert psnr(procedural_texture(256, 128), procedural_texture(256, 128, world="circles")) < 15


@pytest.mark.parametrize("seed", [0, 1, 2, 3])        # every sky kind, every ground kind
def test_the_horizon_world_has_a_level_horizon_at_elevation_zero(seed):
    """Sky above, ground below, told apart by their colour, and between them the
    strongest horizontal edge of the world, on the row of elevation 0: a panorama turned
    by a tilt or shifted in elevation moves it."""
    t = procedural_texture(W, H, seed=seed).astype(float)
    el = elevation_of_rows(H)
    sky, ground = t[el > 5].mean(axis=(0, 1)), t[el < -5].mean(axis=(0, 1))
    luma = np.array([0.299, 0.587, 0.114])
    assert sky @ luma > ground @ luma + 30                 # the sky is the brighter half
    assert sky[2] - sky[0] > ground[2] - ground[0] + 40    # and the bluer one
    # Mean change from each row to the next, over the whole width, away from the poles.
    step = np.abs(np.diff(t, axis=0)).mean(axis=(1, 2))
    step[np.abs(el[:-1]) > 75] = 0
    horizon = H // 2 - 1                                   # rows H/2 - 1 and H/2: ±0.18°
    assert np.argmax(step) == horizon
    assert step[horizon] > 1.5 * np.delete(step, horizon).max()
    # Tilted by 2° (the rows shifted by a sine of the longitude) the horizon row is no
    # longer level: its edge spreads over several rows.
    shift = np.rint(np.sin(np.linspace(0, 2 * np.pi, W, endpoint=False)) * 2.0 / (180 / H))
    tilted = np.stack([np.roll(t[:, u], int(shift[u]), axis=0) for u in range(W)], 1)
    step_t = np.abs(np.diff(tilted, axis=0)).mean(axis=(1, 2))
    assert step_t[horizon] < 0.5 * step[horizon]


@pytest.mark.parametrize("seed", [0, 2])
def test_the_structures_stand_on_the_horizon(seed):
    """The world without its structures is the same world (each part draws from its own
    stream) but for the structures, and every structure is upright on the horizon: each
    connected piece of what they change reaches down to the horizon's rows, none floats;
    they are of several sizes."""
    t = procedural_texture(W, H, seed=seed).astype(int)
    bare = procedural_texture(W, H, seed=seed, structures=0).astype(int)
    el = elevation_of_rows(H)
    diff = np.abs(t - bare).max(axis=-1)
    assert not diff[el < -0.5].any()                     # the ground is untouched
    assert not diff[el > 50].any()                       # nothing flies
    mask = (diff > 8).astype(np.uint8)
    assert mask[np.argmin(np.abs(el - 1.0))].mean() > 0.3     # 1° up: 30 % of the columns
    assert mask[np.argmin(np.abs(el - 10.0))].mean() > 0.15
    assert mask[np.argmin(np.abs(el - 30.0))].mean() > 0.005  # a few towers reach 30°
    # Label the pieces with the seam moved into a gap (labels do not wrap around).
    mask = np.roll(mask, -int(np.flatnonzero(~mask.any(axis=0))[0]), axis=1)
    n, _, stats, _ = cv2.connectedComponentsWithStats(mask, connectivity=8)
    stats = stats[1:]
    assert n - 1 >= 10
    lowest = stats[:, cv2.CC_STAT_TOP] + stats[:, cv2.CC_STAT_HEIGHT] - 1
    assert (lowest >= H // 2 - 1).all(), lowest               # each stands on the horizon
    tall = stats[:, cv2.CC_STAT_HEIGHT] * 180 / H
    wide = stats[:, cv2.CC_STAT_WIDTH] * 360 / W
    assert tall.max() > 25 and tall.min() < 10, tall
    assert wide.max() > 10 and wide.min() < 3, wide


def views(n):
    """Camera orientations looking along ``n`` directions spread evenly over the sphere
    (a Fibonacci lattice), and their elevations (degrees)."""
    i = np.arange(n) + 0.5
    el = np.arcsin(1 - 2 * i / n)
    az = np.pi * (1 + 5 ** 0.5) * i
    return quat.from_euler(np.stack([np.zeros(n), -el, az], -1)), np.degrees(el)


@pytest.mark.parametrize("world, kwargs, textured", [
    ("horizon", {}, True),
    ("circles", {}, True),
    ("horizon", {"features": 0}, False),   # the smooth world: the test can fail
])
def test_every_view_has_the_features_a_registration_needs(world, kwargs, textured):
    """Texture everywhere, the sky and the ground near the poles included: each of 60
    views spread over the sphere (320x240, 60°, as the simulated camera, from a texture
    of about its resolution) holds the registration's full budget of ORB features, and
    every 11° tile of the texture (within ±75°) has gradient energy."""
    tex = procedural_texture(2048, 1024, seed=0, world=world, **kwargs)
    cam = PinholeCamera.from_fov(320, 240, 60.0)
    budget = RegistrationConfig().features
    qs, els = views(60)
    counts = np.array([len(_features(_to_grey(render_view(tex, cam, q)), budget)[0]) for q in qs])
    grey = cv2.cvtColor(tex, cv2.COLOR_RGB2GRAY).astype(np.float32)
    grad = np.hypot(cv2.Sobel(grey, cv2.CV_32F, 1, 0), cv2.Sobel(grey, cv2.CV_32F, 0, 1)) / 8
    band = grad[64:-64]                                  # 64 rows = 11.25°: within ±78.75°
    tiles = band.reshape(band.shape[0] // 64, 64, 2048 // 64, 64).mean(axis=(1, 3))
    if textured:
        assert counts.min() == budget, (counts.min(), els[counts.argmin()])
        assert tiles.min() > 2.0, tiles.min()
    else:
        assert counts.min() < 20 and tiles.min() < 1.0, (counts.min(), tiles.min())


# ---- user images ---------------------------------------------------------------------
def test_save_and_load_round_trip(tmp_path, tex):
    path = tmp_path / "t.png"
    save_texture(path, tex)
    assert np.array_equal(load_texture(path), tex)


def test_load_converts_and_resizes(tmp_path):
    rgb = np.zeros((100, 300, 3), np.uint8)
    rgb[..., 0] = 200                                  # red
    cv2.imwrite(str(tmp_path / "wide.png"), rgb[..., ::-1])
    with pytest.warns(TextureWarning, match="not 2:1"):
        out = load_texture(tmp_path / "wide.png")
    assert out.shape == (150, 300, 3)
    assert (out[..., 0] == 200).all() and (out[..., 1:] == 0).all()    # RGB order kept
    grey = np.full((64, 128), 77, np.uint8)
    cv2.imwrite(str(tmp_path / "grey.png"), grey)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        g = load_texture(tmp_path / "grey.png")
    assert g.shape == (64, 128, 3) and (g == 77).all()
    deep = np.full((64, 128, 3), 65535, np.uint16)
    cv2.imwrite(str(tmp_path / "deep.png"), deep)
    assert (load_texture(tmp_path / "deep.png") == 255).all()
    rgba = np.zeros((64, 128, 4), np.uint8)
    rgba[..., 2] = 9                                   # BGRA: red = 9
    cv2.imwrite(str(tmp_path / "alpha.png"), rgba)
    assert (load_texture(tmp_path / "alpha.png")[..., 0] == 9).all()


def test_load_errors(tmp_path):
    with pytest.raises(TextureError, match="no such image"):
        load_texture(tmp_path / "missing.png")
    bad = tmp_path / "bad.png"
    bad.write_bytes(b"not an image at all")
    with pytest.raises(TextureError, match="not an image"):
        load_texture(bad)
    with pytest.raises(TextureError, match="no such image"):
        load_texture(tmp_path)
