"""The registration's view of the panorama (``core/panorama/registration._view_map``):
the coarse map (every 4 image pixels, enlarged bilinearly) against the exact per-pixel
directions, across the ±180° seam, at every elevation, at strides 1–3. No rclpy."""
import numpy as np
import pytest

from ukf_orientation.core import quaternion as quat
from ukf_orientation.core.panorama import registration as reg
from ukf_orientation.core.panorama.projection import Panorama, PinholeCamera


@pytest.fixture(scope="module")
def pano():
    return Panorama(PinholeCamera.from_fov(320, 240, 60.0), 1920, 960)


def exact_map(pano, r_wo, stride):
    """Canvas (u, v) of every ``stride``-th pixel centre, straight from the pinhole model
    and the canvas convention of docs/panorama.md (no coarse grid)."""
    cam = pano.camera
    ys, xs = np.mgrid[0:cam.height:stride, 0:cam.width:stride].astype(np.float64)
    rays = np.stack([(xs - cam.cx) / cam.fx, (ys - cam.cy) / cam.fy, np.ones_like(xs)], -1)
    d = rays @ r_wo.T
    d /= np.linalg.norm(d, axis=-1, keepdims=True)
    lam = np.arctan2(d[..., 1], d[..., 0])
    phi = np.arcsin(np.clip(d[..., 2], -1, 1))
    u = (np.pi - lam) * pano.width / (2 * np.pi) - 0.5
    v = (np.pi / 2 - phi) * pano.height / np.pi - 0.5
    return u, np.clip(v, 0, pano.height - 1)


@pytest.mark.parametrize("stride", [1, 2, 3])
def test_the_view_map_is_within_a_tenth_of_a_pixel_everywhere(pano, stride):
    worst = 0.0
    for pitch in (0, 20, 35, 45, 60, 75, 89):
        for heading in (0.0, 90.0, 179.5, -179.0):
            q = quat.from_euler(np.radians([7.0, -pitch, heading]))
            r_wo = quat.to_matrix(q) @ pano._r_body_optical
            u, v = reg._view_map(pano, r_wo, stride)
            ue, ve = exact_map(pano, r_wo, stride)
            assert u.shape == ue.shape and v.shape == ve.shape
            du = np.abs(np.mod(u - ue + pano.width / 2, pano.width) - pano.width / 2)
            worst = max(worst, float(du.max()), float(np.abs(v - ve).max()))
    assert worst < 0.05, worst


def test_the_coarse_map_is_the_one_used_away_from_the_poles(pano, monkeypatch):
    """The level view goes through the coarse grid (fewer directions computed), a view
    with the pole in it through the exact path."""
    sizes = []
    real = reg._canvas_coordinates

    def spy(d, w, h):
        sizes.append(d.shape[1])
        return real(d, w, h)

    monkeypatch.setattr(reg, "_canvas_coordinates", spy)
    level = quat.to_matrix(quat.from_euler(np.radians([0.0, 0.0, 30.0]))) @ pano._r_body_optical
    reg._view_map(pano, level, 1)
    assert sizes == [sizes[0]] and sizes[0] < 320 * 240 / 10
    sizes.clear()
    pole = quat.to_matrix(quat.from_euler(np.radians([0.0, -85.0, 30.0]))) @ pano._r_body_optical
    reg._view_map(pano, pole, 1)
    assert sizes == [320 * 240]
