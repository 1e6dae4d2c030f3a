"""The panorama engine, the image metrics and the ``stitch`` / ``pano-eval`` commands.

Fast: a 120×90 camera (60° FOV, 2 px/deg) into a 720×360 canvas (2 px/deg) with a
structured texture band-limited for that resolution; the full 1920×960 canvas only for
the hole checks. Timing is not tested here (``benchmarks/bench_panorama.py``). No rclpy.
"""
import json
import math
import shutil
from pathlib import Path

import cv2
import numpy as np
import pytest

from ukf_orientation.cli import main
from ukf_orientation.core import quaternion as quat
from ukf_orientation.core.panorama.image_metrics import (
    ImageMetricsError, best_yaw_shift, compare_panorama, mask_from_black, psnr, ssim,
)
from ukf_orientation.core.panorama.projection import (
    Panorama, PinholeCamera, canvas_to_camera, footprint, optical_to_world, pixel_to_direction,
    render_view,
)

W, H = 720, 360
CAM = PinholeCamera.from_fov(120, 90, 60.0)
KERNEL = [pytest.param(None, id="numba"), pytest.param(False, id="opencv")]


def ypr(yaw_deg, pitch_deg=0.0, roll_deg=0.0):
    return quat.from_euler(np.radians([roll_deg, pitch_deg, yaw_deg]))


def structured_texture(width=W, height=H, seed=0):
    """A texture with structure at every scale the canvas resolves: plane waves on the
    sphere (wavelengths 8°–90°, random colours) and soft-edged discs (edges 1.5° = 3
    canvas pixels). A function of the 3-D direction, so seamless at ±180° and the poles."""
    rng = np.random.default_rng(seed)
    u, v = np.meshgrid(np.arange(width), np.arange(height))
    d = pixel_to_direction(u, v, width, height).astype(np.float32)
    img = np.full((height, width, 3), 128.0, np.float32)
    for k in np.geomspace(4.0, 45.0, 20):
        kv = rng.normal(size=3)
        kv *= k / np.linalg.norm(kv)
        amp = 27.0 * (4.0 / k) ** 0.3
        img += amp * np.sin(d @ kv.astype(np.float32) + rng.uniform(0, 2 * np.pi))[..., None] \
            * rng.normal(size=3).astype(np.float32)
    edge = math.radians(1.5)
    for _ in range(80):
        c = rng.normal(size=3)
        c /= np.linalg.norm(c)
        r = math.radians(rng.uniform(2.0, 10.0))
        cosang = d @ c.astype(np.float32)
        near = cosang > math.cos(r + edge)
        ang = np.arccos(np.clip(cosang[near], -1.0, 1.0))
        a = np.clip((r - ang) / edge + 0.5, 0.0, 1.0)
        a = (a * a * (3.0 - 2.0 * a))[:, None]
        img[near] = img[near] * (1.0 - a) + a * rng.uniform(0, 255, 3)
    return np.clip(np.rint(img), 0, 255).astype(np.uint8)


@pytest.fixture(scope="module")
def texture():
    return structured_texture()


SWEEP = [ypr(y + 3.0 * math.sin(y), p, 8.0 * math.cos(y)) for p in (-60, -30, 0, 30, 60)
         for y in range(0, 360, 15)]


def stitch(tex, qs, q_used=None, use_kernel=None, width=W, height=H, camera=CAM):
    pano = Panorama(camera, width, height, use_kernel=use_kernel)
    for i, q in enumerate(qs):
        pano.add(render_view(tex, camera, q), q if q_used is None else q_used[i])
    return pano


# ----------------------------------------------------------------- engine

@pytest.mark.parametrize("use_kernel", KERNEL)
def test_round_trip_with_true_orientations_meets_the_bounds(texture, use_kernel):
    pano = stitch(texture, SWEEP, use_kernel=use_kernel)
    covered = pano.weight > 0
    c = compare_panorama(pano.image, texture, covered)
    assert c.coverage > 0.85
    assert c.psnr >= 37.0 and c.ssim >= 0.98, c
    assert c.shift_columns == 0 and c.psnr_aligned == c.psnr
    # The bound has teeth: the camera tilted by 0.5° (one canvas pixel) against the
    # orientations used fails it, with or without the yaw alignment.
    tilt = quat.from_euler(np.radians([0.0, 0.5, 0.0]))
    off = stitch(texture, SWEEP, [quat.multiply(q, tilt) for q in SWEEP], use_kernel)
    c_off = compare_panorama(off.image, texture, off.weight > 0)
    assert c_off.psnr_aligned < 33.0 and c_off.ssim_aligned < c.ssim - 0.005, c_off


@pytest.mark.parametrize("delta, columns", [(30.0, 60), (-47.0, -94), (180.0, 360)])
def test_a_known_yaw_offset_shifts_the_panorama_and_pano_eval_recovers_it(texture, delta, columns):
    qs = SWEEP[::2]
    a = stitch(texture, qs)
    b = stitch(texture, qs, [quat.multiply(ypr(delta), q) for q in qs])
    # Yawing left by Δ moves the content Δ·W/360 columns towards smaller u.
    moved = np.roll(a.image, -columns, axis=1)
    cov_a = np.roll(a.weight > 0, -columns, axis=1)
    cov_b = b.weight > 0
    assert (cov_a != cov_b).mean() < 2e-3
    both = cov_a & cov_b
    diff = np.abs(moved.astype(int) - b.image.astype(int))[both]
    assert np.percentile(diff, 99.9) <= 2 and diff.mean() < 0.1
    c = compare_panorama(b.image, texture, cov_b)
    assert c.shift_columns % W == columns % W
    assert c.shift_deg == pytest.approx(delta)
    assert abs(c.shift_subpixel_columns - c.shift_columns) < 0.25
    assert c.psnr_aligned >= 37.0 and c.ssim_aligned >= 0.98
    assert c.psnr < 25.0


def test_subpixel_yaw_shift_is_estimated(texture):
    qs = SWEEP[::2]
    b = stitch(texture, qs, [quat.multiply(ypr(10.25), q) for q in qs])   # 20.5 columns
    c = compare_panorama(b.image, texture, b.weight > 0)
    assert c.shift_columns in (20, 21)
    assert c.shift_subpixel_deg == pytest.approx(10.25, abs=0.1)


FULL_W, FULL_H = 1920, 960
FULL_CAM = PinholeCamera.from_fov(320, 240, 60.0)
HOLE_CASES = [ypr(180), ypr(179.9, 10, 45), ypr(-180, -20, -30), ypr(0, -90), ypr(33, 90),
              ypr(120, -89.5, 40), ypr(-100, 88, -60), ypr(10, -75, 170), ypr(-75, 62, 90),
              ypr(200, -45, 15)]


@pytest.mark.parametrize("q", HOLE_CASES, ids=lambda q: "q=" + ",".join(f"{x:.2f}" for x in q))
def test_seam_and_poles_leave_no_holes_on_the_full_canvas(q):
    frame = np.full((240, 320, 3), 200, np.uint8)
    pano = Panorama(FULL_CAM, FULL_W, FULL_H)
    pano.add(frame, q)
    covered = pano.weight > 0
    valid = canvas_to_camera(FULL_CAM, q, FULL_W, FULL_H)[2]
    assert not (valid & ~covered).any(), f"{int((valid & ~covered).sum())} holes"
    assert (pano.image[covered] == 200).all()     # the edge band keeps the edge colour
    assert not pano.image[~covered].any()
    # Every box lies inside the canvas and the boxes do not overlap.
    seen = np.zeros((FULL_H, FULL_W), np.uint8)
    for rows, cols in footprint(FULL_CAM, q, FULL_W, FULL_H):
        seen[rows, cols] += 1
    assert seen.max() == 1
    for row, pole in ((0, (0, 0, 1.0)), (FULL_H - 1, (0, 0, -1.0))):
        x, y, inside = FULL_CAM.project(optical_to_world(q).T @ np.asarray(pole))
        if inside:
            assert covered[row].all(), "a pole in view leaves holes in its row"


@pytest.mark.parametrize("fov", [10.0, 120.0, 170.0])
def test_no_holes_with_narrow_and_wide_angle_cameras(fov):
    cam = PinholeCamera.from_fov(320, 240, fov)
    frame = np.full((240, 320, 3), 90, np.uint8)
    rng = np.random.default_rng(int(fov))
    for q in [quat.normalize(rng.normal(size=4)) for _ in range(6)] + [ypr(180, 85), ypr(0, -89)]:
        pano = Panorama(cam, W, H)
        pano.add(frame, q)
        valid = canvas_to_camera(cam, q, W, H)[2]
        assert valid.any()
        assert not (valid & ~(pano.weight > 0)).any()


def test_footprint_numba_and_numpy_give_the_same_boxes():
    from ukf_orientation.core.panorama.projection import _footprint

    rng = np.random.default_rng(6)
    qs = [quat.normalize(rng.normal(size=4)) for _ in range(150)] + HOLE_CASES
    for cam in (FULL_CAM, PinholeCamera.from_fov(320, 240, 150.0)):
        for width, height in ((FULL_W, FULL_H), (W, H), (361, 181)):
            for q in qs:
                r = optical_to_world(q)
                assert (_footprint(cam, r, width, height, use_kernel=True)
                        == _footprint(cam, r, width, height, use_kernel=False))


def test_numba_and_opencv_paths_agree(texture):
    rng = np.random.default_rng(3)
    qs = [quat.normalize(rng.normal(size=4)) for _ in range(25)]
    a = stitch(texture, qs, use_kernel=None)
    b = stitch(texture, qs, use_kernel=False)
    assert a.uses_kernel and not b.uses_kernel
    assert np.abs(a.weight - b.weight).max() <= 2.0
    assert ((a.weight > 0) != (b.weight > 0)).mean() < 1e-4
    both = (a.weight > 0) & (b.weight > 0)
    diff = np.abs(a.image.astype(int) - b.image.astype(int))[both]
    assert diff.max() <= 1 and diff.mean() < 0.05


def test_memory_is_bounded_by_the_canvas(texture):
    pano = Panorama(CAM, W, H)
    rng = np.random.default_rng(4)
    frame = render_view(texture, CAM, ypr(0))
    for _ in range(60):
        pano.add(frame, quat.normalize(rng.normal(size=4)))
    scratch = sum(b.nbytes for b in pano._scratch.values())
    planes = pano._sum.nbytes + pano._weight.nbytes + pano._image.nbytes
    assert scratch <= 2 * 4 * W * H + 3 * 4 * W * H  # maps + RGBA sample, at most the canvas
    assert planes == W * H * (12 + 4 + 3)


# ----------------------------------------------------------------- metrics

def test_metrics_basics(texture):
    m = np.ones((H, W), bool)
    assert psnr(texture, texture) == math.inf
    assert ssim(texture, texture, m) == pytest.approx(1.0, abs=1e-6)
    rng = np.random.default_rng(0)
    noisy = np.clip(texture + rng.normal(0, 5, texture.shape), 0, 255).astype(np.uint8)
    noisier = np.clip(texture + rng.normal(0, 15, texture.shape), 0, 255).astype(np.uint8)
    assert 33.0 < psnr(noisy, texture) < 35.0          # σ = 5 → about 34.2 dB
    assert 1.0 > ssim(noisy, texture) > ssim(noisier, texture) > 0.5
    assert ssim(noisy, texture) == pytest.approx(ssim(texture, noisy), abs=1e-6)
    # Only the masked pixels count: garbage outside the mask changes nothing.
    mask = np.zeros((H, W), bool)
    mask[60:300, 100:600] = True
    junk = noisy.copy()
    junk[~mask] = 0
    assert psnr(junk, texture, mask) == pytest.approx(psnr(noisy, texture, mask))
    assert ssim(junk, texture, mask) == pytest.approx(ssim(noisy, texture, mask), abs=1e-6)
    assert (mask_from_black(junk) == (junk.any(-1))).all()
    with pytest.raises(ImageMetricsError, match="empty"):
        psnr(noisy, texture, np.zeros((H, W), bool))
    with pytest.raises(ImageMetricsError, match="shape"):
        ssim(noisy[:10], texture)


@pytest.mark.parametrize("shift", [0, 1, -1, 17, -250, 359, -360])
def test_best_yaw_shift_finds_circular_column_shifts(texture, shift):
    mask = np.zeros((H, W), bool)
    mask[40:320, 50:500] = True
    pano = np.roll(np.where(mask[..., None], texture, 0), -shift, axis=1).astype(np.uint8)
    s, sub = best_yaw_shift(pano, texture, np.roll(mask, -shift, axis=1))
    assert s % W == shift % W and abs(sub - s) < 0.2


# ----------------------------------------------------------------- commands

def run_main(capsys, *argv):
    code = main([str(a) for a in argv])
    out, err = capsys.readouterr()
    return code, out, err


def assert_user_error(capsys, *argv, match):
    code, out, err = run_main(capsys, *argv)
    assert code == 2, (out, err)
    assert err.count("\n") == 1 and err.startswith("ukf-orientation: error: "), err
    assert match in err, err
    return err


@pytest.fixture(scope="module")
def stitched(sim_root, tmp_path_factory):
    """``stitch --vicon`` on the simulated set, small canvas."""
    from conftest import SIM_SET

    out = tmp_path_factory.mktemp("stitch") / "pano.png"
    assert main(["stitch", str(sim_root), "--set", str(SIM_SET), "--vicon",
                 "--canvas", "960x480", "-o", str(out)]) == 0
    return out


def test_stitch_vicon_writes_the_panorama_and_its_mask(stitched, sim_root):
    img = cv2.imread(str(stitched))
    mask = cv2.imread(str(stitched.with_name("pano_mask.png")), cv2.IMREAD_GRAYSCALE)
    assert img.shape == (480, 960, 3) and mask.shape == (480, 960)
    assert set(np.unique(mask)) <= {0, 255} and 0.2 < (mask > 0).mean() < 1.0
    assert not img[mask == 0].any()


def test_pano_eval_reports_psnr_ssim_coverage_and_shift(stitched, sim_root, tmp_path, capsys):
    js = tmp_path / "eval.json"
    code, out, err = run_main(capsys, "pano-eval", stitched, sim_root / "texture.png",
                              "--json", js)
    assert code == 0, err
    assert "pano_mask.png" in out and "yaw-aligned" in out and "INTER_AREA" in out
    r = json.loads(js.read_text())
    for k in ("psnr", "ssim", "psnr_aligned", "ssim_aligned", "coverage", "shift_deg",
              "shift_columns", "mask_source"):
        assert k in r
    assert r["shift_columns"] == 0 and r["psnr"] > 30.0 and r["ssim"] > 0.95
    assert r["coverage"] == pytest.approx(
        (cv2.imread(str(stitched.with_name("pano_mask.png")), 0) > 0).mean())
    code, out, _ = run_main(capsys, "pano-eval", stitched, sim_root / "texture.png", "--no-mask")
    assert code == 0 and "non-black pixels (--no-mask)" in out


def test_stitch_from_an_estimate_csv_and_from_the_filter(sim_root, tmp_path, capsys):
    from conftest import SIM_SET

    from ukf_orientation.commands.estimate import write_csv
    from ukf_orientation.core.data.datasets import load_vicon

    vic = load_vicon(sim_root / "vicon" / f"viconRot{SIM_SET}.mat")
    csv = tmp_path / "truth.csv"
    write_csv(csv, vic.ts, vic.quats)
    out = tmp_path / "from_csv.png"
    code, text, err = run_main(capsys, "stitch", sim_root, "--set", SIM_SET, "--orientation", csv,
                               "--canvas", "480x240", "--every", "3", "-o", out)
    assert code == 0, err
    assert "(--every 3: " in text
    ref = tmp_path / "from_vicon.png"
    assert main(["stitch", str(sim_root), "--set", str(SIM_SET), "--vicon", "--canvas",
                 "480x240", "--every", "3", "-o", str(ref)]) == 0
    a, b = cv2.imread(str(out)), cv2.imread(str(ref))
    assert np.abs(a.astype(int) - b.astype(int)).max() <= 1   # CSV rounding of q only
    # A CSV covering only part of the frames: the rest are skipped and counted.
    half = tmp_path / "half.csv"
    n = len(vic.ts) // 2
    write_csv(half, vic.ts[:n], vic.quats[:n])
    code, text, err = run_main(capsys, "stitch", sim_root, "--set", SIM_SET, "--orientation",
                               half, "--canvas", "480x240", "-o", tmp_path / "half.png")
    assert code == 0 and "outside the orientations' time span skipped" in text
    # Neither option: the filter runs on the set's IMU.
    code, text, err = run_main(capsys, "stitch", sim_root, "--set", SIM_SET, "--canvas",
                               "480x240", "--every", "4", "-o", tmp_path / "ukf.png")
    assert code == 0, err
    assert "the filter on imuRaw" in text and (tmp_path / "ukf_mask.png").is_file()


def test_stitch_and_pano_eval_user_errors_are_one_line(sim_root, stitched, tmp_path, capsys):
    from conftest import SIM_SET

    # A set without a camera file.
    bare = tmp_path / "bare"
    (bare / "imu").mkdir(parents=True)
    shutil.copy(sim_root / "imu" / f"imuRaw{SIM_SET}.mat", bare / "imu")
    assert_user_error(capsys, "stitch", bare, "--set", SIM_SET, "--vicon", "-o",
                      tmp_path / "p.png", match="no camera recording")
    assert_user_error(capsys, "stitch", sim_root, "--set", 99, "--vicon", "-o",
                      tmp_path / "p.png", match="cam99.mat")
    # Bad CSV header, non-numeric rows, CSV that covers no frame.
    bad = tmp_path / "bad.csv"
    bad.write_text("t,x,y,z,w\n0,0,0,0,1\n1,0,0,0,1\n")
    assert_user_error(capsys, "stitch", sim_root, "--set", SIM_SET, "--orientation", bad,
                      "-o", tmp_path / "p.png", match="expected the header")
    bad.write_text("stamp,qx,qy,qz,qw\n0,0,0,0,1\n1,0,zero,0,1\n")
    assert_user_error(capsys, "stitch", sim_root, "--set", SIM_SET, "--orientation", bad,
                      "-o", tmp_path / "p.png", match="not a numeric CSV")
    bad.write_text("stamp,qx,qy,qz,qw\n1.0,0,0,0,1\n2.0,0,0,0,1\n")
    assert_user_error(capsys, "stitch", sim_root, "--set", SIM_SET, "--orientation", bad,
                      "-o", tmp_path / "p.png", match="cover none of the")
    bad.write_text("stamp,qx,qy,qz,qw\n2.0,0,0,0,1\n1.0,0,0,0,1\n")
    assert_user_error(capsys, "stitch", sim_root, "--set", SIM_SET, "--orientation", bad,
                      "-o", tmp_path / "p.png", match="increase strictly")
    assert_user_error(capsys, "stitch", sim_root, "--set", SIM_SET, "--orientation",
                      tmp_path / "missing.csv", "-o", tmp_path / "p.png", match="no such")
    assert_user_error(capsys, "stitch", sim_root, "--set", SIM_SET, "--vicon", "--canvas",
                      "big", "-o", tmp_path / "p.png", match="WIDTHxHEIGHT")
    assert_user_error(capsys, "stitch", sim_root, "--set", SIM_SET, "--vicon", "-o",
                      tmp_path / "nodir" / "p.png", match="does not exist")
    assert not (tmp_path / "p.png").exists()
    # pano-eval: missing or unreadable images, a mask of another size.
    tex = sim_root / "texture.png"
    assert_user_error(capsys, "pano-eval", tmp_path / "none.png", tex, match="no such panorama")
    assert_user_error(capsys, "pano-eval", stitched, tmp_path / "none.png", match="no such texture")
    (tmp_path / "junk.png").write_bytes(b"not a png")
    assert_user_error(capsys, "pano-eval", stitched, tmp_path / "junk.png", match="cannot read")
    small = tmp_path / "small_mask.png"
    cv2.imwrite(str(small), np.zeros((10, 20), np.uint8))
    assert_user_error(capsys, "pano-eval", stitched, tex, "--mask", small, match="mask is 20x10")
    cv2.imwrite(str(small), np.zeros((480, 960), np.uint8))
    assert_user_error(capsys, "pano-eval", stitched, tex, "--mask", small, match="empty")
