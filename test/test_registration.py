"""Image registration of the rotation-only camera (``core/panorama/registration.py``), the
stitch options that use it and pano-eval's 3-DoF alignment.

On the session's small simulated set (``sim_root``: 12 s, 320×240 camera, 1024×512
texture) every other frame, stitched into a 1024×512 canvas; the orientations are the
set's truth with a heading drift injected. No timing here (docs/panorama.md has the
figures). No rclpy.
"""
import json

import cv2
import numpy as np
import pytest

from conftest import SIM_SET
from ukf_orientation.cli import main
from ukf_orientation.core import quaternion as quat
from ukf_orientation.core.data.datasets import DataSet
from ukf_orientation.core.panorama.image_metrics import (
    best_rotation, compare_panorama, rotate_panorama,
)
from ukf_orientation.core.panorama.projection import Panorama, PinholeCamera
from ukf_orientation.core.panorama.registration import (
    IncrementalRegistration, RegistrationConfig, Status, best_global_rotation, fit_rotation,
    global_adjustment, register_to_panorama, rms_angle_after_alignment,
)

CANVAS = (1024, 512)
DRIFT_DEG = 4.0


def yaw(deg):
    deg = np.atleast_1d(np.asarray(deg, float))
    return quat.from_rotvec(np.stack([0 * deg, 0 * deg, np.radians(deg)], -1))


@pytest.fixture(scope="module")
def scene(sim_root):
    """Frames (every other one), their true orientations, the same with a heading drift
    (0 → DRIFT_DEG, linear in time), the camera and the texture."""
    ds = DataSet(sim_root, SIM_SET)
    cam, vic = ds.camera(), ds.vicon()
    idx = np.arange(0, len(cam), 2)
    idx = idx[(cam.ts[idx] >= vic.ts[0]) & (cam.ts[idx] <= vic.ts[-1])]
    ts = cam.ts[idx]
    truth = quat.interpolate(vic.ts, vic.quats, ts)
    drift = DRIFT_DEG * (ts - ts[0]) / (ts[-1] - ts[0])
    drifted = quat.multiply(yaw(drift), truth)
    frames = [np.ascontiguousarray(cam.frames[i]) for i in idx]
    h, w = frames[0].shape[:2]
    texture = cv2.cvtColor(cv2.imread(str(sim_root / "texture.png")), cv2.COLOR_BGR2RGB)
    return dict(frames=frames, ts=ts, truth=truth, drifted=drifted,
                camera=PinholeCamera.from_fov(w, h, 60.0), texture=texture)


def stitch(scene, qs):
    pano = Panorama(scene["camera"], *CANVAS)
    for f, q in zip(scene["frames"], qs):
        pano.add(f, q)
    return pano


def yaw_psnr(pano, scene):
    """PSNR after the best global yaw shift of the panorama onto the texture."""
    return compare_panorama(pano.image, scene["texture"], pano.weight > 0).psnr_aligned


@pytest.fixture(scope="module")
def incremental(scene):
    pano = Panorama(scene["camera"], *CANVAS)
    reg = IncrementalRegistration(pano)
    results = [reg.step(f, q) for f, q in zip(scene["frames"], scene["drifted"])]
    return pano, reg, results


def test_registration_removes_an_injected_heading_drift(scene, incremental):
    pano, reg, results = incremental
    q_used = np.array([r.q for r in results])
    before, _, _ = rms_angle_after_alignment(scene["drifted"], scene["truth"])
    after, _, ang = rms_angle_after_alignment(q_used, scene["truth"])
    assert before > 1.0                      # the injected drift, after the best rotation
    assert after < 0.2 * before and after < 0.3, (before, after)
    assert reg.counts[Status.REFINED] >= 0.8 * len(results)
    assert results[0].status == Status.IMU   # the first frame: nothing to register to
    # Every frame used its seed or a confident correction within the step bound.
    for r in results:
        assert r.status == Status.REFINED or np.allclose(r.q, r.q_seed)
        assert r.step_deg <= RegistrationConfig().max_step_deg + 1e-9 or r.status != Status.REFINED
    # The panorama is sharper (yaw-aligned PSNR; the injected error is a heading drift).
    p_before = yaw_psnr(stitch(scene, scene["drifted"]), scene)
    p_after = yaw_psnr(pano, scene)
    assert p_after > p_before + 3.0, (p_before, p_after)


def test_a_jump_of_the_imu_beyond_the_step_bound_is_carried_by_the_image_motion(scene):
    """The IMU's heading jumps by 10° (a saturated gyro in a fast turn) and stays off:
    its seeds are rejected, the image motion since the previous frame seeds again."""
    n = len(scene["frames"])
    jump = np.where(np.arange(n) >= n // 2, 10.0, 0.0)
    imu = quat.multiply(yaw(jump), scene["drifted"])
    pano = Panorama(scene["camera"], *CANVAS)
    reg = IncrementalRegistration(pano)
    used = np.array([reg.step(f, q).q for f, q in zip(scene["frames"], imu)])
    assert reg.reseeded >= 1 and reg.counts[Status.REJECTED] == 0
    before, _, _ = rms_angle_after_alignment(imu, scene["truth"])
    after, _, _ = rms_angle_after_alignment(used, scene["truth"])
    assert before > 4.0 and after < 0.3, (before, after)


def test_global_adjustment_removes_the_drift_and_keeps_the_mean(scene):
    g = global_adjustment(scene["frames"], scene["drifted"], scene["camera"])
    before, _, _ = rms_angle_after_alignment(scene["drifted"], scene["truth"])
    after, _, _ = rms_angle_after_alignment(g.q, scene["truth"])
    assert g.pairs_used > len(scene["frames"]) and g.unconstrained == 0
    assert after < 0.2 * before and after < 0.3, (before, after)
    assert g.rms_after_deg < g.rms_before_deg
    # Gauge: the mean correction stays (global orientation of the input kept).
    corr = quat.multiply(g.q, quat.conjugate(scene["drifted"]))
    assert np.degrees(np.linalg.norm(quat.to_rotvec(corr).mean(0))) < 0.05


def test_a_uniform_texture_leaves_the_imu_orientations_untouched(scene):
    rng = np.random.default_rng(1)
    frames = [np.clip(128 + rng.normal(0, 2, f.shape), 0, 255).astype(np.uint8)
              for f in scene["frames"][:40]]
    qs = scene["drifted"][:40]
    pano = Panorama(scene["camera"], *CANVAS)
    reg = IncrementalRegistration(pano)
    used = np.array([reg.step(f, q).q for f, q in zip(frames, qs)])
    assert reg.counts[Status.REFINED] == 0
    assert np.allclose(used, qs, rtol=0, atol=1e-12)
    g = global_adjustment(frames, qs, scene["camera"])
    assert g.pairs_used == 0 and np.allclose(g.q, quat.normalize(qs))


def test_a_seed_beyond_the_step_bound_is_rejected(scene):
    n = 60
    pano = stitch(dict(scene, frames=scene["frames"][:n]), scene["truth"][:n])
    frame, truth = scene["frames"][n], scene["truth"][n]
    cfg = RegistrationConfig()
    bad = quat.multiply(yaw(2.0 * cfg.max_step_deg)[0], truth)
    r = register_to_panorama(pano, frame, bad, cfg)
    assert r.status == Status.REJECTED and np.array_equal(r.q, r.q_seed), r
    # The same seed within a wider bound is corrected: the bound is what rejected it.
    wide = RegistrationConfig(max_step_deg=4.0 * cfg.max_step_deg)
    r = register_to_panorama(pano, frame, bad, wide)
    assert r.status == Status.REFINED, r
    assert np.degrees(quat.angle_between(r.q, truth)) < 0.15
    # A small seed error is corrected under the default bound.
    r = register_to_panorama(pano, frame, quat.multiply(yaw(1.5)[0], truth), cfg)
    assert r.status == Status.REFINED and np.degrees(quat.angle_between(r.q, truth)) < 0.15


def test_rotation_fit_and_best_global_rotation():
    rng = np.random.default_rng(0)
    r_true = quat.to_matrix(quat.from_rotvec([0.02, -0.01, 0.05]))
    src = rng.normal(size=(200, 3))
    src /= np.linalg.norm(src, axis=1, keepdims=True)
    dst = src @ r_true.T
    dst[:60] = rng.normal(size=(60, 3))      # 30 % outliers
    dst /= np.linalg.norm(dst, axis=1, keepdims=True)
    r, inl = fit_rotation(src, dst, 1e-3)
    assert np.allclose(r, r_true, atol=1e-9) and inl[60:].all() and inl[:60].sum() < 3
    truth = quat.normalize(rng.normal(size=(50, 4)))
    g = quat.from_rotvec([0.3, -0.2, 1.0])
    est = quat.multiply(quat.conjugate(g), truth)
    assert np.allclose(best_global_rotation(est, truth), quat.canonical(g), atol=1e-9)
    assert rms_angle_after_alignment(est, truth)[0] < 1e-4


def test_pano_eval_best_rotation_recovers_a_known_rotation(scene):
    tex = cv2.resize(scene["texture"], CANVAS, interpolation=cv2.INTER_AREA)
    q = quat.from_rotvec(np.radians([2.0, -3.0, 10.0]))
    turned, mask = rotate_panorama(tex, quat.conjugate(q))
    a = best_rotation(turned, tex, mask)
    assert np.degrees(quat.angle_between(np.array(a.q), q)) < 0.1
    assert a.psnr > compare_panorama(turned, tex, mask).psnr_aligned + 5.0


def test_stitch_refine_writes_the_orientations_and_pano_eval_scores_them(
        sim_root, scene, tmp_path, capsys):
    from ukf_orientation.commands.estimate import write_csv

    ds = DataSet(sim_root, SIM_SET)
    vic = ds.vicon()
    drift = DRIFT_DEG * (vic.ts - vic.ts[0]) / (vic.ts[-1] - vic.ts[0])
    csv = tmp_path / "drifted.csv"
    write_csv(csv, vic.ts, quat.multiply(yaw(drift), vic.quats))
    out, used = tmp_path / "pano.png", tmp_path / "used.csv"
    assert main(["stitch", str(sim_root), "--set", str(SIM_SET), "--orientation", str(csv),
                 "--every", "4", "--canvas", "1024x512", "--refine",
                 "--refined-orientations", str(used), "-o", str(out)]) == 0
    text = capsys.readouterr().out
    assert "frames refined" in text and "left to the IMU" in text and "global adjustment" in text
    rows = np.loadtxt(used, delimiter=",", skiprows=1)
    assert used.read_text().splitlines()[0] == "stamp,qx,qy,qz,qw"
    n = int(text.split(" frames stitched")[0].split(", ")[-1].split(" of ")[0])
    assert rows.shape == (n, 5)
    js = tmp_path / "eval.json"
    assert main(["pano-eval", str(out), str(sim_root / "texture.png"), "--orientations",
                 str(used), "--truth", str(ds.vicon_path), "--json", str(js)]) == 0
    text = capsys.readouterr().out
    assert "rot-aligned" in text and "RMS" in text
    r = json.loads(js.read_text())
    assert r["orientation_error"]["rms_deg"] < 0.3 and r["orientation_error"]["compared"] == n
    assert r["rotation_aligned"]["psnr"] > 25.0
    assert r["rotation_aligned"]["psnr"] > r["psnr_aligned"] - 0.5


@pytest.mark.parametrize("case", ["seam", "pole"])
def test_across_the_seam_and_at_a_pole_registration_never_makes_it_worse(scene, case):
    """Frames rendered from the texture while the camera pans across the ±180° seam of
    the canvas, or looks 75° up so that the pole is in view (issue 13, robustness), with a
    3° heading drift injected: the registration runs without error and brings the
    per-frame error down, never up."""
    from ukf_orientation.core.panorama.projection import render_view

    n = 50
    if case == "seam":
        yaw_deg = np.linspace(150.0, 210.0, n)
        pitch = np.full(n, np.radians(-5.0))
    else:
        yaw_deg = np.linspace(0.0, 60.0, n)
        pitch = np.full(n, np.radians(-75.0))        # nose up (ZYX, REP 103: +pitch down)
    truth = quat.from_euler(np.stack([np.zeros(n), pitch, np.radians(yaw_deg)], -1))
    frames = [render_view(scene["texture"], scene["camera"], q) for q in truth]
    drifted = quat.multiply(yaw(np.linspace(0.0, 3.0, n)), truth)
    pano = Panorama(scene["camera"], *CANVAS)
    reg = IncrementalRegistration(pano)
    used = np.array([reg.step(f, q).q for f, q in zip(frames, drifted)])
    before, _, _ = rms_angle_after_alignment(drifted, truth)
    after, _, _ = rms_angle_after_alignment(used, truth)
    assert before > 0.5
    assert after < 0.5 * before, (case, before, after, reg.counts)


def test_a_seed_from_the_image_motion_is_held_to_the_imus_photometric_error(scene):
    """``q_reference`` (the IMU's seed, passed by the reseed path): a registration from an
    exact seed is accepted when it is no worse than the IMU, even under a photometric
    bar its own seed would fail; without the reference the same bar rejects it."""
    n = 60
    pano = stitch(dict(scene, frames=scene["frames"][:n]), scene["truth"][:n])
    frame, truth = scene["frames"][n], scene["truth"][n]
    exact = quat.multiply(yaw(0.05)[0], truth)
    imu = quat.multiply(yaw(6.0)[0], truth)
    strict = RegistrationConfig(photometric_tolerance=0.5)
    alone = register_to_panorama(pano, frame, exact, strict)
    assert alone.status == Status.REJECTED and "photometric" in alone.reason, alone
    held = register_to_panorama(pano, frame, exact, strict, q_reference=imu)
    assert held.status == Status.REFINED, held
    assert np.degrees(quat.angle_between(held.q, truth)) < 0.1
    # A reference better than the seed does not lower the bar.
    worse = register_to_panorama(pano, frame, exact, strict, q_reference=truth)
    assert worse.status == Status.REJECTED


def test_the_incremental_reseed_passes_the_imus_seed_as_the_photometric_reference(scene):
    """Under a photometric bar no registration passes against its own seed, the IMU's
    10° jump is still caught: the image-motion reseed is held to the error at the IMU's
    (jumped) seed, and the correction it finds carries the frames after it (fails if the
    reseed path does not pass the IMU's seed)."""
    n = len(scene["frames"])
    imu = quat.multiply(yaw(np.where(np.arange(n) >= n // 2, 10.0, 0.0)), scene["drifted"])
    pano = Panorama(scene["camera"], *CANVAS)
    reg = IncrementalRegistration(pano, RegistrationConfig(photometric_tolerance=0.5))
    results = [reg.step(f, q) for f, q in zip(scene["frames"], imu)]
    jump = results[n // 2]
    assert jump.status == Status.REFINED and "image motion" in jump.reason, jump
    err = np.degrees(quat.angle_between(np.array([r.q for r in results]), scene["truth"]))
    # After the jump no frame is off by the IMU's 10° (only by the uncorrected drift).
    assert err[n // 2:].max() < 3.0, err[n // 2:].max()


def test_a_wrong_seed_does_not_bias_the_registration(scene):
    """The filter's orientation is only the registration's starting guess (why fusing
    the registration is not the filter hearing itself, docs/filter.md#camera): seeds wrong
    by 1-2° about any axis converge to the rotation the true seed gives (within 5 % of the
    seed's error: the view rendered at the seed and its features differ a little), and
    the registered rotation is the image's, near the truth, whatever the seed."""
    pano = stitch(scene, scene["truth"][:20])
    k = 24
    frame, truth = scene["frames"][k], scene["truth"][k]
    ref = register_to_panorama(pano, frame, truth)
    assert ref.status == Status.REFINED
    for axis in ([1.0, 0, 0], [0, 1.0, 0], [0, 0, 1.0], [0.6, -0.6, 0.5]):
        for deg in (1.0, 2.0):
            off = quat.from_rotvec(np.radians(deg) * np.asarray(axis) / np.linalg.norm(axis))
            res = register_to_panorama(pano, frame, quat.multiply(truth, off))
            assert res.status == Status.REFINED, (axis, deg, res.reason)
            assert np.degrees(quat.angle_between(res.q, ref.q)) < 0.05 * deg, (axis, deg)
            assert np.degrees(quat.angle_between(res.q, truth)) < 0.1
