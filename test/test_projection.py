"""Panorama geometry: the pixel convention, the pinhole camera, render → stitch round trips,
the ±180° seam and the poles, and the orientation buffer. No rclpy."""
import math

import numpy as np
import pytest

from ukf_orientation.core import quaternion as quat
from ukf_orientation.core.errors import UkfOrientationError
from ukf_orientation.core.panorama.projection import (
    LookupStatus, OrientationBuffer, Panorama, PinholeCamera, ProjectionError, canvas_to_camera,
    direction_to_pixel, footprint, optical_to_world, pixel_to_direction, render_view,
)

W, H = 360, 180  # small canvas: 1 degree per pixel
CAM = PinholeCamera.from_fov(320, 240, 60.0)


def smooth_texture(width=W, height=H):
    """An RGB texture that is a smooth function of the world direction (so it is
    continuous across the seam and at the poles), with a wavelength of ~45° so that an
    orientation error of a few degrees is visible (see the test below)."""
    u, v = np.meshgrid(np.arange(width), np.arange(height))
    d = pixel_to_direction(u, v, width, height)
    chans = []
    for a, p in (((1.0, 0.4, 0.3), 0.0), ((-0.3, 1.1, 0.5), 1.0), ((0.2, -0.5, 1.2), 2.0)):
        chans.append(128.0 + 90.0 * np.sin(8.0 * (d @ np.asarray(a)) + p))
    return np.clip(np.rint(np.stack(chans, -1)), 0, 255).astype(np.uint8)


def psnr(a, b, mask):
    err = (a.astype(float) - b.astype(float))[mask]
    mse = float(np.mean(err ** 2))
    return 99.0 if mse == 0 else 10.0 * math.log10(255.0 ** 2 / mse)


def ypr(yaw_deg, pitch_deg=0.0, roll_deg=0.0):
    return quat.from_euler(np.radians([roll_deg, pitch_deg, yaw_deg]))


def expected_coverage(qs, camera_rotation=None):
    m = np.zeros((H, W), bool)
    for q in qs:
        m |= canvas_to_camera(CAM, q, W, H, camera_rotation=camera_rotation)[2]
    return m


def support(qs, camera_rotation=None):
    """Canvas pixels whose centre maps into a frame's bilinear support: less than one
    camera pixel outside its outer pixel centres."""
    u, v = np.meshgrid(np.arange(W), np.arange(H))
    d = pixel_to_direction(u, v, W, H)
    m = np.zeros((H, W), bool)
    for q in qs:
        o = d @ optical_to_world(q, camera_rotation)    # world → optical, per pixel
        x, y, _ = CAM.project(o)
        m |= (o[..., 2] > 0) & (x > -1) & (x < CAM.width) & (y > -1) & (y < CAM.height)
    return m


def assert_covers(covered, qs, camera_rotation=None):
    """The panorama paints every canvas pixel whose centre maps inside the image (no
    holes), and nothing outside the frames' bilinear support (the weight fades to zero
    within one camera pixel outside the outer pixel centres)."""
    expected = expected_coverage(qs, camera_rotation)
    assert not (expected & ~covered).any(), f"{int((expected & ~covered).sum())} holes"
    stray = covered & ~support(qs, camera_rotation)
    assert not stray.any(), f"{int(stray.sum())} pixels painted outside the frames"


# ----------------------------------------------------------------- conventions

def test_pixel_direction_convention_at_exact_pixels():
    # Pixel (0, 0): just west of the seam going down from λ = π, just below the zenith.
    lam, phi = math.pi - math.pi / W, math.pi / 2 - math.pi / (2 * H)
    np.testing.assert_allclose(
        pixel_to_direction(0, 0, W, H),
        [math.cos(phi) * math.cos(lam), math.cos(phi) * math.sin(lam), math.sin(phi)], atol=1e-12)
    # Pixel edges/centres of the canonical directions (u, v are continuous coordinates).
    cases = {
        (W / 2 - 0.5, H / 2 - 0.5): (1, 0, 0),    # canvas centre: world +x
        (W / 4 - 0.5, H / 2 - 0.5): (0, 1, 0),    # a quarter across: world +y (left)
        (3 * W / 4 - 0.5, H / 2 - 0.5): (0, -1, 0),
        (-0.5, H / 2 - 0.5): (-1, 0, 0),          # the seam: world -x
        (W / 2 - 0.5, -0.5): (0, 0, 1),           # top edge: zenith
        (W / 2 - 0.5, H - 0.5): (0, 0, -1),       # bottom edge: nadir
    }
    for (u, v), d in cases.items():
        np.testing.assert_allclose(pixel_to_direction(u, v, W, H), d, atol=1e-12, err_msg=str((u, v)))
    # Pixel u = W/2 (a centre) is half a pixel east of +x: λ = -π/W.
    np.testing.assert_allclose(pixel_to_direction(W / 2, H / 2 - 0.5, W, H),
                               [math.cos(math.pi / W), -math.sin(math.pi / W), 0], atol=1e-12)
    # Round trip over every pixel centre.
    u, v = np.meshgrid(np.arange(W), np.arange(H))
    uu, vv = direction_to_pixel(pixel_to_direction(u, v, W, H), W, H)
    np.testing.assert_allclose(uu, u, atol=1e-9)
    np.testing.assert_allclose(vv, v, atol=1e-9)


def test_camera_frames_and_pinhole_intrinsics():
    assert CAM.fx == pytest.approx(160.0 / math.tan(math.radians(30.0)))
    assert (CAM.cx, CAM.cy) == (159.5, 119.5)
    assert CAM.horizontal_fov_deg == pytest.approx(60.0)
    r = optical_to_world(quat.identity())
    np.testing.assert_allclose(r @ [0, 0, 1], [1, 0, 0], atol=1e-12)   # optical z = body x
    np.testing.assert_allclose(r @ [1, 0, 0], [0, -1, 0], atol=1e-12)  # optical x = -body y
    np.testing.assert_allclose(r @ [0, 1, 0], [0, 0, -1], atol=1e-12)  # optical y = -body z
    # A camera yawed 90° left on the body looks along world +y at identity orientation.
    r = optical_to_world(quat.identity(), camera_rotation=ypr(90))
    np.testing.assert_allclose(r @ [0, 0, 1], [0, 1, 0], atol=1e-12)
    # Body yawed 90° left: the same.
    np.testing.assert_allclose(optical_to_world(ypr(90)) @ [0, 0, 1], [0, 1, 0], atol=1e-12)


def test_canvas_to_camera_is_the_perspective_projection():
    # Canvas pixel (159, 89): λ = 20.5°, φ = 0.5°. A pinhole maps it to
    # x = cx - fx tan λ, y = cy - fy tan φ / cos λ (not 20.5 * pixels-per-degree).
    rows, cols = slice(89, 90), slice(159, 160)
    mx, my, valid = canvas_to_camera(CAM, quat.identity(), W, H, rows, cols)
    lam, phi = math.radians(20.5), math.radians(0.5)
    assert valid.all()
    assert mx[0, 0] == pytest.approx(CAM.cx - CAM.fx * math.tan(lam), abs=1e-3)
    assert my[0, 0] == pytest.approx(CAM.cy - CAM.fy * math.tan(phi) / math.cos(lam), abs=1e-3)
    equal_angle = CAM.cx - 20.5 * 320 / 60.0
    assert abs(mx[0, 0] - equal_angle) > 5.0
    # Behind the camera: invalid.
    assert not canvas_to_camera(CAM, ypr(180), W, H, rows, cols)[2].any()


# ----------------------------------------------------------------- render → stitch

SWEEP = [ypr(y, p) for p in (-30, 0, 30) for y in range(0, 360, 30)]


@pytest.mark.parametrize("camera_rotation", [None, ypr(10, -5, 3)], ids=["aligned", "rotated"])
def test_stitching_rendered_views_reproduces_the_texture(camera_rotation):
    tex = smooth_texture()
    pano = Panorama(CAM, W, H, camera_rotation=camera_rotation)
    for q in SWEEP:
        pano.add(render_view(tex, CAM, q, camera_rotation), q)
    covered = pano.weight > 0
    assert_covers(covered, SWEEP, camera_rotation)
    assert covered.mean() > 0.5
    assert not pano.image[~covered].any()            # uncovered pixels stay black
    assert psnr(pano.image, tex, covered) > 30.0
    assert pano.frames_added == len(SWEEP)
    # The check has teeth: the same frames stitched 3° off in yaw fail it.
    off = Panorama(CAM, W, H, camera_rotation=camera_rotation)
    for q in SWEEP:
        off.add(render_view(tex, CAM, q, camera_rotation), quat.multiply(ypr(3), q))
    assert psnr(off.image, tex, off.weight > 0) < 30.0


def test_a_yaw_offset_shifts_the_panorama_by_whole_columns():
    tex = smooth_texture()
    qs = [ypr(y, p) for y, p in ((0, 0), (40, 10), (80, -10), (-60, 20))]
    frames = [render_view(tex, CAM, q) for q in qs]
    shift = 30  # degrees = columns on a 360-wide canvas
    a, b = Panorama(CAM, W, H), Panorama(CAM, W, H)
    for f, q in zip(frames, qs):
        a.add(f, q)
        b.add(f, quat.multiply(ypr(shift), q))  # the whole trajectory yawed by +30° (left)
    # Yawing left raises λ, i.e. moves the content towards smaller u (and across the seam).
    moved = np.roll(a.image, -shift, axis=1)
    cov_a = np.roll(a.weight > 0, -shift, axis=1)
    cov_b = b.weight > 0
    assert (cov_a != cov_b).mean() < 1e-3
    both = cov_a & cov_b
    diff = np.abs(moved.astype(int) - b.image.astype(int))[both]
    assert diff.max() <= 2 and diff.mean() < 0.1


@pytest.mark.parametrize("q, where", [
    (ypr(180), "seam"), (ypr(175, 20, 30), "seam"), (ypr(0, -90), "zenith"),
    (ypr(37, 90), "nadir"), (ypr(120, -75, 40), "zenith"), (ypr(-100, 80, -60), "nadir"),
])
def test_seam_and_poles_leave_no_holes(q, where):
    tex = smooth_texture()
    pano = Panorama(CAM, W, H)
    pano.add(render_view(tex, CAM, q), q)
    covered = pano.weight > 0
    # Every canvas pixel the camera sees is painted: the footprint boxes miss nothing.
    assert_covers(covered, [q])
    boxes = footprint(CAM, q, W, H)
    cols = sorted((c.start, c.stop) for _, c in boxes)
    if where == "seam":
        assert covered[:, 0].any() and covered[:, -1].any()
        assert cols[0][0] == 0 and cols[-1][1] == W   # boxes at both borders
    if where in ("zenith", "nadir"):
        row = 0 if where == "zenith" else H - 1
        assert covered[row].all(), f"the {where} row has holes"
        # The boxes tile the full width, each reaching the pole row.
        assert cols[0][0] == 0 and cols[-1][1] == W
        assert all(a[1] == b[0] for a, b in zip(cols, cols[1:]))
        assert all((r.start == 0) if where == "zenith" else (r.stop == H) for r, _ in boxes)
    assert psnr(pano.image, tex, covered) > 30.0


def test_memory_is_independent_of_the_frame_count():
    tex = smooth_texture()
    pano = Panorama(CAM, W, H)
    sizes = []
    for i in range(40):
        q = ypr(9 * i, 20 * math.sin(i))
        pano.add(render_view(tex, CAM, q), q)
        sizes.append(sum(a.nbytes for a in vars(pano).values() if isinstance(a, np.ndarray)))
    assert len(set(sizes)) == 1
    assert pano.frames_added == 40
    pano.reset()
    assert pano.coverage == 0.0 and pano.frames_added == 0


def test_bad_inputs_raise_projection_errors():
    assert issubclass(ProjectionError, UkfOrientationError)
    pano = Panorama(CAM, W, H)
    with pytest.raises(ProjectionError, match="shape"):
        pano.add(np.zeros((100, 100, 3), np.uint8), quat.identity())
    with pytest.raises(ProjectionError, match="uint8"):
        pano.add(np.zeros((240, 320, 3), np.float32), quat.identity())
    with pytest.raises(ProjectionError, match="orientation"):
        pano.add(np.zeros((240, 320, 3), np.uint8), [np.nan, 0, 0, 0])
    with pytest.raises(ProjectionError, match="field of view"):
        PinholeCamera.from_fov(320, 240, 190.0)
    with pytest.raises(ProjectionError, match="focal"):
        PinholeCamera(320, 240, 0.0, 100.0, 160.0, 120.0)
    with pytest.raises(ProjectionError, match="canvas"):
        Panorama(CAM, 3, 1)


# ----------------------------------------------------------------- orientation buffer

def test_orientation_buffer_interpolates_and_reports_not_yet_and_too_old():
    buf = OrientationBuffer(capacity=5)
    assert buf.lookup(0.0) == (LookupStatus.NOT_YET, None)
    q0, q1 = ypr(0), ypr(90)
    buf.add(1.0, q0)
    buf.add(2.0, q1)
    status, q = buf.lookup(1.25)
    assert status is LookupStatus.OK
    assert math.degrees(quat.angle_between(q, ypr(22.5))) < 1e-9
    assert buf.lookup(2.0)[0] is LookupStatus.OK
    assert buf.lookup(2.0001)[0] is LookupStatus.NOT_YET
    assert buf.lookup(0.9)[0] is LookupStatus.TOO_OLD
    # Out-of-order insert and replacement of a repeated stamp.
    buf.add(1.5, ypr(10))
    assert math.degrees(quat.angle_between(buf.lookup(1.5)[1], ypr(10))) < 1e-9
    buf.add(1.5, ypr(20))
    assert len(buf) == 3
    # Capacity: the oldest estimates go.
    for t in (3.0, 4.0, 5.0):
        buf.add(t, q1)
    assert len(buf) == 5 and buf.oldest == 1.5 and buf.latest == 5.0
    assert buf.lookup(1.2)[0] is LookupStatus.TOO_OLD
    # A jump back in time (a looping source) resets the buffer.
    assert buf.add(0.1, q0) is True
    assert len(buf) == 1 and buf.latest == 0.1
    with pytest.raises(ProjectionError):
        buf.add(1.0, [0, 0, 0, 0])
    for bad in ([0, 0, 1e300, 1e300], [2.0, 0, 0, 0], [0.9, 0, 0, 0]):   # |q|² 0.81
        with pytest.raises(ProjectionError, match="unit quaternion"):
            buf.add(1.0, bad)
    assert len(buf) == 1
    buf.add(0.2, [1.004, 0, 0, 0])              # within tf2's tolerance: renormalised
    assert np.array_equal(buf.lookup(0.2)[1], [1.0, 0, 0, 0])
    with pytest.raises(ProjectionError):
        buf.add(float("nan"), q0)
