"""The simulated world: procedural_texture (seamless, deterministic, structured) and
load_texture (user images). No rclpy."""
import warnings

import cv2
import numpy as np
import pytest

from ukf_orientation.core.sim.texture import (
    TextureError, TextureWarning, load_texture, procedural_texture, save_texture,
)

W, H = 1024, 512


@pytest.fixture(scope="module")
def tex():
    return procedural_texture(W, H, seed=0)


def psnr(a, b):
    mse = np.mean((a.astype(float) - b.astype(float)) ** 2)
    return 10 * np.log10(255.0 ** 2 / mse)


def test_shape_dtype_and_determinism(tex):
    assert tex.shape == (H, W, 3) and tex.dtype == np.uint8
    assert np.array_equal(tex, procedural_texture(W, H, seed=0))
    other = procedural_texture(W, H, seed=1)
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
def test_poles_are_continuous(seed):
    t = procedural_texture(W, H, seed=seed).astype(float)
    steepest = np.abs(np.diff(t, axis=0)).max()
    for row in (0, H - 1):
        # The pole row is a ring one vertical step across: it can vary no more than one
        # step of the texture's steepest edge.
        assert np.ptp(t[row], axis=0).max() <= steepest + 1
        # Pixels across the pole are neighbours: their differences look like vertical ones.
        across = np.abs(t[row] - np.roll(t[row], W // 2, axis=0))
        assert across.max() <= steepest + 1


def test_smooth_world_is_constant_along_the_pole_rows():
    t = procedural_texture(W, H, seed=3, features=0, edge_deg=6.0).astype(float)
    equator = t[H // 2].std(axis=0).mean()
    assert equator > 10
    for row in (0, H - 1):
        assert t[row].std(axis=0).max() < 0.05 * equator, row


def test_same_world_at_every_size():
    big = procedural_texture(2048, 1024, seed=5, edge_deg=1.2)
    small = procedural_texture(512, 256, seed=5, edge_deg=1.2)
    down = cv2.resize(big, (512, 256), interpolation=cv2.INTER_AREA)
    assert psnr(down, small) > 24
    assert psnr(down, procedural_texture(512, 256, seed=6, edge_deg=1.2)) < 15


def test_one_pixel_misalignment_shows(tex):
    t = procedural_texture(2048, 1024, seed=0)
    assert psnr(t, np.roll(t, 1, axis=1)) < 30
    assert psnr(t, np.roll(t, 1, axis=0)) < 30


@pytest.mark.parametrize("size", [(10, 5), (0, 0), (100.5, 50), (20000, 10000)])
def test_bad_sizes(size):
    with pytest.raises(TextureError):
        procedural_texture(*size)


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
