"""The simulator (core/sim/simulate.py and `ukf-orientation simulate`): the raw IMU is the
inverse of the foundation's calibration, the files load with the foundation's loaders,
stamps, fault, camera and determinism. No rclpy."""
import json
from dataclasses import replace

import cv2
import numpy as np
import pytest
import scipy.io

from conftest import SIM_DURATION, SIM_SEED, SIM_SET, SIM_TEXTURE_SIZE
from ukf_orientation.cli import main
from ukf_orientation.core.data import datasets
from ukf_orientation.core import quaternion as quat
from ukf_orientation.core.data.calibration import Calibration
from ukf_orientation.core.data.evaluation import evaluate
from ukf_orientation.core.panorama.projection import PinholeCamera, render_view
from ukf_orientation.core.sim.simulate import (
    DEFAULT_T0, FREEZE_COUNTS, SimulationConfig, SimulationError, from_vicon,
    simulate,
)
from ukf_orientation.core.sim.texture import WORLDS, load_texture, procedural_texture
from ukf_orientation.core.filter.ukf import estimate

FAULT = (15.0, 2.0)          # start (s from the start), length


@pytest.fixture(scope="module")
def sim():
    """30 s, IMU + Vicon only, a gyro freeze at 15–17 s."""
    return simulate(SimulationConfig(duration=30.0, seed=3, fault_start=FAULT[0],
                                     fault_length=FAULT[1], camera=False))


@pytest.fixture(scope="module")
def level_sim():
    """20 s resting exactly level at the start (for the 'level at rest' calibration)."""
    return simulate(SimulationConfig(duration=20.0, seed=4, rest_tilt_deg=0.0, camera=False))


def rms(x, axis=0):
    return np.sqrt(np.mean(np.square(x), axis=axis))


def counts_noise(model):
    """Per-sample error of a calibrated reading in counts: white noise + quantisation."""
    return (np.sqrt(model.gyro_noise ** 2 + 1 / 12), np.sqrt(model.accel_noise ** 2 + 1 / 12))


# ---- the IMU is the inverse of Calibration -------------------------------------------
def test_true_calibration_returns_the_simulated_rates_and_gravity(sim):
    accel, gyro, frozen = sim.calibration.apply(sim.counts)
    ok = ~frozen
    g_noise, a_noise = counts_noise(sim.model)
    gscale = np.abs(sim.model.gyro_scale)
    ascale = np.abs(sim.model.accel_scale)
    err_g = (gyro - sim.body_rate)[ok] / gscale                 # in counts
    err_a = (accel - sim.specific_force) / ascale
    # within noise (+ a little for the bias random walk over 30 s)
    assert (rms(err_g) < 1.15 * g_noise).all(), rms(err_g)
    assert (np.abs(err_g.mean(axis=0)) < 0.2).all(), err_g.mean(axis=0)
    assert (rms(err_a) < 1.2 * a_noise).all(), rms(err_a)
    assert (np.abs(err_a.mean(axis=0)) < 0.15).all(), err_a.mean(axis=0)
    # at rest it reads +g along the body's up direction (the rest is slightly tilted)
    rest = (sim.imu_ts - sim.imu_ts[0]) < 2.5
    up = quat.rotate_inverse(sim.orientation[rest], [0.0, 0.0, 1.0])
    a = accel[rest].mean(axis=0)
    assert abs(np.linalg.norm(a) - 9.80665) < 0.02
    assert np.degrees(np.arccos(np.dot(a / np.linalg.norm(a), up.mean(axis=0)))) < 0.1
    # the rows are in file order with the real signs: accelerometer x, y reversed
    assert sim.model.accel_scale[0] < 0 and sim.model.accel_scale[1] < 0
    assert sim.model.accel_scale[2] > 0 and (sim.model.gyro_scale > 0).all()


def test_rest_calibration_with_datasheet_scales(sim, level_sim):
    g_noise, a_noise = counts_noise(sim.model)
    for s in (sim, level_sim):
        cal = Calibration.from_rest(s.counts, s.imu_ts)
        # the rest period is found and the gyro bias measured within noise
        assert "rest biases" in cal.source
        assert np.allclose(cal.gyro_bias, s.gyro_bias[0], atol=0.15)
        ok = ~cal.frozen_samples(s.counts)
        factor = np.asarray(s.model.gyro_scale_factor)
        # datasheet scales: the rates come out 1/factor too large or small ...
        gyro = cal.gyro(s.counts)[ok]
        rate = s.body_rate[ok]
        moving = np.abs(rate) > 0.3
        for i in range(3):
            slope = np.sum(gyro[moving[:, i], i] * rate[moving[:, i], i]) / np.sum(
                rate[moving[:, i], i] ** 2)
            assert abs(slope * factor[i] - 1.0) < 0.01, (i, slope, factor[i])
        # ... and, with the scale error taken out, equal the simulated rates within noise
        err = (gyro * factor - rate) / np.abs(s.model.gyro_scale)
        assert (rms(err) < 1.2 * g_noise).all(), rms(err)
    # Level at rest: the accelerometer bias is the true one (x, y) and gravity comes out
    # right within the accelerometer's scale errors (1-2 %).
    cal = Calibration.from_rest(level_sim.counts, level_sim.imu_ts)
    assert np.allclose(cal.accel_bias[:2], level_sim.accel_bias[0, :2], atol=0.1)
    a = cal.accel(level_sim.counts)
    f = level_sim.specific_force
    cos = np.sum(a * f, axis=1) / np.linalg.norm(a, axis=1) / np.linalg.norm(f, axis=1)
    assert np.median(np.degrees(np.arccos(np.clip(cos, -1, 1)))) < 1.0
    assert np.median(np.abs(np.linalg.norm(a, axis=1) / np.linalg.norm(f, axis=1) - 1)) < 0.03


def test_raw_counts_are_quantised_10_bit(sim):
    assert sim.vals.dtype == np.uint16 and sim.vals.shape == (6, sim.imu_ts.size)
    assert sim.vals.max() <= 1023
    # typical real levels: accelerometer ~500-610, gyro biases 369-376 counts
    cal = Calibration.datasheet()
    assert np.allclose(sim.model.gyro_bias, cal.gyro_bias, atol=2)


def test_stamps_like_the_real_recordings(sim):
    ts = sim.imu_ts
    dt = np.diff(ts)
    assert ts[0] == DEFAULT_T0 + 3
    assert (dt > 0).all()
    assert 0.0095 < np.median(dt) < 0.00975
    assert 0.0099 < dt.mean() < 0.0101                      # ~100 Hz
    assert 0.35 < np.mean(dt > 0.010) < 0.55               # two alternating step lengths
    assert dt.std() > 4e-4
    assert ts[-1] - ts[0] == pytest.approx(30.0, abs=0.02)


def test_frozen_gyro_where_requested(sim):
    t = sim.imu_ts - sim.imu_ts[0]
    inside = (t >= FAULT[0]) & (t < FAULT[0] + FAULT[1])
    assert sim.fault == pytest.approx((sim.imu_ts[0] + FAULT[0], sim.imu_ts[0] + sum(FAULT)))
    frozen = Calibration.datasheet().frozen_samples(sim.counts)
    assert frozen[inside].all()
    assert frozen[~inside].sum() <= 3
    gyro_counts = sim.counts[inside][:, [4, 5, 3]]          # wx, wy, wz
    assert (np.abs(gyro_counts - np.asarray(FREEZE_COUNTS)) <= 1.0).all()
    # ... while the body moves
    assert np.linalg.norm(sim.body_rate[inside], axis=1).mean() > 0.3


def test_random_fault_lies_in_the_motion():
    s = simulate(SimulationConfig(duration=20.0, seed=9, fault=True, camera=False))
    t0 = s.imu_ts[0]
    start, end = s.fault[0] - t0, s.fault[1] - t0
    assert s.config.rest < start and end < 20.0 and 1.0 <= end - start <= 3.0
    frozen = Calibration.datasheet().frozen_samples(s.counts)
    assert frozen.sum() == pytest.approx((end - start) * 100, rel=0.1)
    with pytest.raises(SimulationError, match="within the motion"):
        simulate(SimulationConfig(duration=6.0, seed=1, fault_start=1.0, camera=False))


def test_builtin_motion():
    s = simulate(SimulationConfig(duration=60.0, seed=2, camera=False))
    t = s.imu_ts - s.imu_ts[0]
    speed = np.linalg.norm(s.body_rate, axis=1)
    assert speed[t < s.config.rest - 0.05].max() < 1e-6          # still at rest
    assert 2.0 < speed.max() < 6.0                                # a few rad/s at most
    forward = quat.rotate(s.orientation, [1.0, 0.0, 0.0])
    elevation = np.degrees(np.arcsin(forward[:, 2]))
    assert elevation.max() > 50 and elevation.min() < -50         # sweeps at several pitches
    heading = np.unwrap(np.arctan2(forward[:, 1], forward[:, 0]))
    assert np.ptp(heading) > np.radians(300)                      # full yaw sweeps
    # a hand-held rig: the specific force departs from g, but not much
    dev = np.abs(np.linalg.norm(s.specific_force, axis=1) / 9.80665 - 1)
    assert 0.005 < np.percentile(dev, 95) < 0.1


def test_deterministic_with_seed():
    tex = procedural_texture(256, 128, seed=0)
    cfg = SimulationConfig(duration=6.0, seed=11, rest=2.0, fps=5.0)
    a, b = simulate(cfg, texture=tex), simulate(cfg, texture=tex)
    for name in ("imu_ts", "vals", "vicon_ts", "vicon_rots", "cam_ts", "cam"):
        assert np.array_equal(getattr(a, name), getattr(b, name)), name
    no_cam = simulate(replace(cfg, camera=False))
    assert np.array_equal(a.vals, no_cam.vals)        # the camera does not change the IMU
    other = simulate(replace(cfg, seed=12), texture=tex)
    assert not np.array_equal(a.vals, other.vals[:, :a.vals.shape[1]])


def test_camera_frames_are_render_view():
    tex = procedural_texture(512, 256, seed=2)
    s = simulate(SimulationConfig(duration=8.0, seed=5, rest=2.0, fps=15.0), texture=tex)
    camera = PinholeCamera.from_fov(320, 240, 60.0)
    k = s.cam.shape[3]
    assert s.cam.shape == (240, 320, 3, k) and 100 < k < 125
    for i in (0, k // 2, k - 1):
        assert np.array_equal(s.cam[:, :, :, i], render_view(tex, camera, s.cam_orientation[i]))
    # own clock: ~15 fps, not on the IMU stamps
    dt = np.diff(s.cam_ts)
    assert np.median(dt) == pytest.approx(1 / 15, rel=0.01)
    assert dt.std() > 1e-4
    nearest = np.abs(s.imu_ts[np.clip(np.searchsorted(s.imu_ts, s.cam_ts), 0, len(s.imu_ts) - 1)]
                     - s.cam_ts)
    assert (nearest > 1e-6).all()


def gradient_energy(frame):
    """Mean squared Sobel gradient of the frame's grey image (grey levels² per pixel)."""
    g = cv2.cvtColor(np.ascontiguousarray(frame), cv2.COLOR_RGB2GRAY).astype(np.float32)
    return float(np.mean(cv2.Sobel(g, cv2.CV_32F, 1, 0) ** 2 + cv2.Sobel(g, cv2.CV_32F, 0, 1) ** 2))


@pytest.fixture(scope="module")
def exposure_sims():
    """The same 8-s set (5 fps) plain, with a 40-ms exposure (motion blur) and with
    exposure changes within ±1 stop."""
    tex = procedural_texture(512, 256, seed=2)
    cfg = SimulationConfig(duration=8.0, seed=6, rest=2.0, fps=5.0)
    return (simulate(cfg, texture=tex), simulate(replace(cfg, blur=0.04), texture=tex),
            simulate(replace(cfg, exposure_stops=1.0), texture=tex))


def test_motion_blur_blurs_during_motion_and_not_at_rest(exposure_sims):
    plain, blurred, _ = exposure_sims
    # Blur changes only the frames: the IMU, the stamps and the (mid-exposure) truth stay.
    for name in ("vals", "imu_ts", "vicon_rots", "cam_ts", "cam_orientation"):
        assert np.array_equal(getattr(plain, name), getattr(blurred, name)), name
    rate = np.linalg.norm(plain.trajectory.body_rate(plain.cam_ts - plain.imu_ts[0]), axis=1)
    ratio = np.array([gradient_energy(blurred.cam[..., i]) / gradient_energy(plain.cam[..., i])
                      for i in range(plain.cam.shape[3])])
    rest = rate == 0.0
    assert rest.sum() >= 5 and (ratio[rest] == 1.0).all()          # at rest: the same frame
    assert np.array_equal(blurred.cam[..., rest], plain.cam[..., rest])
    fast = rate > 0.5                                               # rad/s: ≥ 1.1° in 40 ms
    assert fast.sum() >= 5 and (ratio[fast] < 0.8).all(), ratio[fast]
    assert ratio[fast].mean() < 0.6
    # A blurred frame is close to the sharp one in brightness (the same scene, averaged).
    i = int(np.flatnonzero(fast)[0])
    assert abs(blurred.cam[..., i].mean() - plain.cam[..., i].mean()) < 2.0
    assert blurred.summary()["camera"]["exposure_time_s"] == 0.04
    assert "exposure_time_s" not in plain.summary()["camera"]
    assert "blur" not in plain.summary()["config"]                  # off: the file as before


def test_exposure_changes_show_in_the_mean_brightness(exposure_sims):
    plain, _, exposed = exposure_sims
    for name in ("vals", "cam_ts", "cam_orientation"):
        assert np.array_equal(getattr(plain, name), getattr(exposed, name)), name
    g = exposed.cam_gain
    assert np.array_equal(plain.cam_gain, np.ones_like(g))
    assert (g >= 0.5).all() and (g <= 2.0).all() and g.min() < 0.9 and g.max() > 1.1
    steps = np.flatnonzero(np.diff(g))
    assert 2 <= steps.size <= exposed.cam_ts.size // 2               # held 0.5-2 s at 5 fps
    mean_plain = plain.cam.reshape(-1, plain.cam.shape[3]).mean(0)
    mean_exposed = exposed.cam.reshape(-1, exposed.cam.shape[3]).mean(0)
    dark = g <= 1.0                                  # no clipping: the mean scales by the gain
    assert np.allclose(mean_exposed[dark], g[dark] * mean_plain[dark], rtol=0.01)
    bright = g > 1.2                                 # clipped at 255: less than the gain
    assert (mean_exposed[bright] > mean_plain[bright] * 1.1).all()
    assert (mean_exposed[bright] <= g[bright] * mean_plain[bright] + 0.5).all()
    info = exposed.summary()["camera"]
    assert info["exposure_stops"] == 1.0 and info["gain_steps"] == steps.size
    # Deterministic per seed, and another seed draws other gains.
    cfg = exposed.config
    again = simulate(replace(cfg, duration=4.0), texture=exposed.texture)
    assert np.array_equal(again.cam_gain, g[:again.cam_gain.size])
    other = simulate(replace(cfg, duration=4.0, seed=7), texture=exposed.texture)
    assert not np.array_equal(other.cam_gain, again.cam_gain)


def test_exposure_helpers():
    from ukf_orientation.core.sim.simulate import (
        MAX_BLUR_SAMPLES, FrameRenderer, exposure_gains, exposure_orientations,
    )

    tex = procedural_texture(256, 128, seed=1)
    r = FrameRenderer(tex)
    q = quat.from_rotvec(np.array([[0.0, 0.1, 0.4]]))
    assert np.array_equal(r.render_exposed(q), r.render(q[0]))      # one render, gain 1
    dark = r.render_exposed(q, 0.5)
    assert np.abs(dark.astype(int) - np.rint(r.render(q[0]) * 0.5)).max() <= 1
    # Samples: centred on the stamp, spaced by < 1 pixel, 1 at rest, capped.
    def spin(t):                                        # yaw at 2 rad/s after t = 1 s
        return quat.from_rotvec(np.stack([0 * t, 0 * t, 2.0 * np.clip(t - 1.0, 0, None)], -1))
    ts = np.array([0.5, 2.0, 3.0])
    s = exposure_orientations(spin, ts, 0.02, r.camera)
    assert s[0].shape == (1, 4) and np.array_equal(s[0][0], spin(ts[:1])[0])
    n = s[1].shape[0]
    assert n == int(np.ceil(1.5 * r.camera.fx * 0.04))
    step = np.degrees(quat.angle_between(s[1][:-1], s[1][1:]))
    assert np.allclose(step, np.degrees(0.04 / n))
    assert np.radians(step.max()) * r.camera.fx <= 1.0 / 1.5 + 1e-9          # pixels apart
    assert np.degrees(quat.angle_between(s[1].mean(0, keepdims=True) / np.linalg.norm(
        s[1].mean(0)), spin(ts[1:2]))) < 1e-6                        # centred on the stamp
    assert exposure_orientations(spin, ts, 0.2, r.camera)[2].shape[0] == MAX_BLUR_SAMPLES
    assert all(x.shape == (1, 4) for x in exposure_orientations(spin, ts, 0.0, r.camera))
    rng = np.random.default_rng(0)
    g = exposure_gains(np.arange(0, 30, 1 / 15), 0.5, rng)
    assert g.min() >= 2 ** -0.5 and g.max() <= 2 ** 0.5
    holds = np.diff(np.flatnonzero(np.diff(g))) / 15
    assert holds.min() >= 0.5 - 0.07 and holds.max() <= 2.0 + 0.07
    assert np.array_equal(exposure_gains(np.arange(5.0), 0.0, rng), np.ones(5))


@pytest.mark.parametrize("kwargs, fragment", [
    (dict(blur=-0.01), "blur"), (dict(blur=0.1), "frame period"),
    (dict(blur=float("nan")), "blur"), (dict(exposure_stops=3.5), "stops"),
    (dict(exposure_stops=-1.0), "stops"),
])
def test_bad_exposure_options(kwargs, fragment, tmp_path):
    with pytest.raises(SimulationError, match=fragment):
        SimulationConfig(fps=15.0, **kwargs)
    from ukf_orientation.core.sim.simulate import camera_for_recording

    with pytest.raises(SimulationError, match=fragment):
        camera_for_recording(tmp_path / "viconRot1.mat", procedural_texture(64, 32), fps=15.0,
                             **kwargs)


# ---- the files ----------------------------------------------------------------------
def test_sim_root_files_load(sim_root):
    s = datasets.get_set(sim_root, SIM_SET)
    assert s.has_vicon and s.has_camera
    imu, vicon, cam = s.imu(), s.vicon(), s.camera()
    raw = scipy.io.loadmat(s.imu_path)
    assert raw["vals"].dtype == np.uint16 and raw["vals"].shape == (6, len(imu))
    assert raw["ts"].shape == (1, len(imu))
    assert imu.ts[0] == DEFAULT_T0 + SIM_SEED
    assert imu.ts[-1] - imu.ts[0] == pytest.approx(SIM_DURATION, abs=0.02)
    assert vicon.dropped == 0 and vicon.ts[0] < imu.ts[0] and vicon.ts[-1] > imu.ts[-1]
    assert cam.frames.shape[1:] == (240, 320, 3)
    assert len(cam) == pytest.approx(SIM_DURATION * 15, abs=2)
    assert imu.ts[0] <= cam.ts[0] and cam.ts[-1] <= imu.ts[-1]
    tex = load_texture(sim_root / "texture.png")
    assert tex.shape == (SIM_TEXTURE_SIZE[1], SIM_TEXTURE_SIZE[0], 3)
    assert np.array_equal(tex, procedural_texture(*SIM_TEXTURE_SIZE, seed=0))
    true = Calibration.load(sim_root / "truth" / f"calib{SIM_SET}.yaml")
    assert true.source == "simulator truth"
    assert datasets.find_sets(sim_root, with_vicon=True)[0].number == SIM_SET
    # The frames are what the camera sees at the Vicon orientation of their stamps.
    camera = PinholeCamera.from_fov(320, 240, 60.0)
    q = quat.interpolate(vicon.ts, vicon.quats, cam.ts)
    for i in (5, len(cam) // 2, len(cam) - 1):
        diff = np.abs(render_view(tex, camera, q[i]).astype(float) - cam.frames[i])
        assert diff.mean() < 1.0, (i, diff.mean())


def score(s, method="ukf"):
    """Metrics of an estimate on a simulated set, calibrated as `evaluate` does: the UKF
    with the ESE650 profile, or a baseline computed here — ``gyro``: plain integration of
    the calibrated gyro from the first sample's tilt (zero rate while frozen), ``accel``:
    the accelerometer's tilt of each sample alone (zero heading)."""
    from ukf_orientation.core.filter.profiles import profile_params
    from ukf_orientation.core.filter.ukf import initial_attitude

    cal = Calibration.from_rest(s.counts, s.imu_ts)
    accel, gyro, frozen = cal.apply(s.counts)
    if method == "ukf":
        q = estimate(s.imu_ts, accel, gyro, ~frozen, profile_params("ese650"))
    elif method == "gyro":
        q = [initial_attitude(accel[0])]
        dt = np.diff(s.imu_ts)
        for i in range(1, len(s.imu_ts)):
            w = np.zeros(3) if frozen[i] else gyro[i]
            q.append(quat.normalize(quat.multiply(q[-1], quat.from_rotvec(w * dt[i - 1]))))
        q = np.array(q)
    else:
        q = np.array([initial_attitude(a) for a in accel])
    return evaluate(s.imu_ts, q, s.vicon_ts, quat.from_matrix(s.vicon_rots))[0]


def test_filter_on_a_simulated_set(level_sim):
    """The filter's tilt is at most half that of either sensor alone (plain gyro
    integration drifts, the accelerometer alone reads every acceleration as tilt), both
    computed here on the same set; its heading stays within 10° RMS."""
    m = score(level_sim)
    baseline = min(score(level_sim, "gyro").tilt, score(level_sim, "accel").tilt)
    assert m.tilt < 0.5 * baseline and m.tilt < 1.2 and m.total < 10.0, (m, baseline)
    # A random freeze is placed where the body turns by <= 15 degrees (as in the real
    # recordings): the filter keeps its tilt and most of its heading.
    s = simulate(SimulationConfig(duration=60.0, seed=3, fault=True, camera=False))
    inside = (s.imu_ts >= s.fault[0]) & (s.imu_ts < s.fault[1])
    turn = quat.angle_between(s.orientation[inside][0], s.orientation[inside][-1])
    assert np.degrees(turn) <= 15 and np.linalg.norm(s.body_rate[inside], axis=1).mean() > 0.25
    m = score(s)
    baseline = min(score(s, "gyro").tilt, score(s, "accel").tilt)
    assert m.tilt < 0.5 * baseline and m.tilt < 1.2 and m.total < 10.0, (m, baseline)

def test_filter_keeps_tilt_through_a_freeze_over_a_fast_sweep(sim):
    # The fixture's freeze (15-17 s) hides a fast yaw sweep: heading is lost there (it is
    # unobservable without the gyro), the tilt is not.
    m = score(sim)
    assert m.tilt < 2.0, m


def test_following_a_recorded_track(data_root):
    path = data_root / "vicon" / "viconRot3.mat"
    real = datasets.load_vicon(path)
    traj = from_vicon(path)
    s = simulate(SimulationConfig(duration=traj.duration, seed=1, camera=False), trajectory=traj)
    assert s.imu_ts[0] == real.ts[0]
    q_real = quat.interpolate(real.ts, real.quats, s.vicon_ts.clip(real.ts[0], real.ts[-1]))
    err = np.degrees(quat.angle_between(quat.from_matrix(s.vicon_rots), q_real))
    assert np.median(err) < 0.5 and np.percentile(err, 99) < 3.0
    accel, gyro, frozen = s.calibration.apply(s.counts)
    assert frozen.sum() <= 3           # no fault; motion may cross the freeze value briefly
    assert (rms(gyro - s.body_rate) < 1.2 * counts_noise(s.model)[0] * s.model.gyro_scale).all()
    assert traj.rest > 2.0 and np.linalg.norm(s.body_rate, axis=1).max() > 2.0


# ---- the command --------------------------------------------------------------------
def run_main(capsys, *argv):
    code = main([str(a) for a in argv])
    out, err = capsys.readouterr()
    return code, out, err


def test_cli_writes_the_layout(capsys, tmp_path):
    root = tmp_path / "sim"
    code, out, err = run_main(capsys, "simulate", root, "--set", 2, "--seed", 5, "--duration", 6,
                              "--rest", 2, "--texture-size", "256x128", "--fps", 4, "--fault-at", 3)
    assert code == 0, err
    assert "camera: rendering" in out and "gyro frozen from 3.00 s" in out
    for rel in ("imu/imuRaw2.mat", "vicon/viconRot2.mat", "cam/cam2.mat", "texture.png",
                "truth/sim2.json", "truth/calib2.yaml"):
        assert (root / rel).is_file(), rel
        assert f"wrote {root / rel}" in out
    s = datasets.get_set(root, 2)
    assert len(s.camera()) == pytest.approx(24, abs=1)
    assert load_texture(root / "texture.png").shape == (128, 256, 3)
    assert s.imu().ts[0] == DEFAULT_T0 + 5
    # a second set into the same root reuses its world; evaluate scores both
    code, out, err = run_main(capsys, "simulate", root, "--set", 3, "--duration", 6, "--rest", 2,
                              "--no-camera", "-q")
    assert code == 0, err
    assert not (root / "cam" / "cam3.mat").exists()
    code, out, err = run_main(capsys, "evaluate", root)
    assert code == 0, err
    assert "     2 " in out and "     3 " in out


def test_cli_world(capsys, tmp_path):
    """``--world`` picks the procedural world (the horizon by default; the circles world,
    the default before, by name), and a root keeps the world it has."""
    from ukf_orientation.commands.simulate import WORLDS as CLI_WORLDS

    assert CLI_WORLDS == WORLDS                # named there without importing numpy
    args = ("--duration", 5, "--rest", 2, "--texture-size", "64x32", "--fps", 1)
    code, out, err = run_main(capsys, "simulate", tmp_path / "a", *args)
    assert code == 0, err
    assert "procedural horizon world 64x32, seed 0" in out
    assert np.array_equal(load_texture(tmp_path / "a" / "texture.png"),
                          procedural_texture(64, 32, 0, world="horizon"))
    code, out, err = run_main(capsys, "simulate", tmp_path / "b", *args, "--world", "circles",
                              "--texture-seed", 3)
    assert code == 0, err
    assert "procedural circles world 64x32, seed 3" in out
    assert np.array_equal(load_texture(tmp_path / "b" / "texture.png"),
                          procedural_texture(64, 32, 3, world="circles"))
    # the horizon root refuses the circles world before any work
    code, _, err = run_main(capsys, "simulate", tmp_path / "a", "--set", 2, *args,
                            "--world", "circles")
    assert code == 2 and "different texture" in err
    assert not (tmp_path / "a" / "imu" / "imuRaw2.mat").exists()


@pytest.mark.parametrize("argv, fragment", [
    (["--camera-only"], "--from-vicon"),
    (["--world", "moon"], "--world"),
    (["--world", "circles", "--texture", "missing.png"], "--world"),
    (["--no-camera", "--world", "circles"], "--no-camera"),
    (["--texture-size", "10x5"], "--texture-size"),
    (["--texture-size", "big"], "WIDTHxHEIGHT"),
    (["--fps", "0"], "--fps"),
    (["--duration", "-3"], "--duration"),
    (["--duration", "0.5"], "--duration"),
    (["--set", "-1"], "--set"),
    (["--texture", "missing.png"], "no such image"),
    (["--from-vicon", "missing.mat"], "no such Vicon file"),
    (["--no-camera", "--texture-size", "64x32"], "--no-camera"),
    (["--duration", "5", "--fault-at", "1"], "within the motion"),
    (["--duration", "3", "--rest", "4", "--no-camera"], "must exceed the rest"),
    (["--fault-length", "100", "--fault"], "fault_length"),
    (["--blur", "-0.01"], "--blur"),
    (["--blur", "0.1"], "1/fps"),                       # longer than the frame period
    (["--blur", "nan"], "--blur"),
    (["--exposure", "4"], "--exposure"),
    (["--exposure", "-1"], "--exposure"),
    (["--no-camera", "--blur", "0.01"], "--no-camera"),
])
def test_cli_bad_arguments(capsys, tmp_path, argv, fragment):
    code, out, err = run_main(capsys, "simulate", tmp_path / "root", *argv)
    assert code == 2, (out, err)
    lines = err.splitlines()
    assert len(lines) == 1 and lines[0].startswith("ukf-orientation: error: "), err
    assert fragment in lines[0], err
    assert not (tmp_path / "root" / "imu").exists()


def test_cli_blur_and_exposure(capsys, tmp_path):
    root = tmp_path / "sim"
    code, out, err = run_main(capsys, "simulate", root, "--duration", 5, "--rest", 2,
                              "--texture-size", "256x128", "--fps", 4, "--blur", 0.03,
                              "--exposure", 0.5)
    assert code == 0, err
    assert "motion blur 30 ms, exposure changes within ±0.5 stops" in out
    info = json.loads((root / "truth" / "sim1.json").read_text())
    assert info["config"]["blur"] == 0.03 and info["config"]["exposure_stops"] == 0.5
    lo, hi = info["camera"]["gain_range"]
    assert 2 ** -0.5 <= lo <= hi <= 2 ** 0.5 and info["camera"]["exposure_time_s"] == 0.03


def test_cli_bad_files(capsys, tmp_path):
    bad = tmp_path / "bad.png"
    bad.write_text("not an image")
    code, _, err = run_main(capsys, "simulate", tmp_path / "a", "--texture", bad)
    assert code == 2 and "not an image" in err
    code, _, err = run_main(capsys, "simulate", bad, "--duration", 5)
    assert code == 2 and "not a folder" in err
    bad_vicon = tmp_path / "viconRot1.mat"
    scipy.io.savemat(bad_vicon, {"rots": np.zeros((2, 2))})
    code, _, err = run_main(capsys, "simulate", tmp_path / "b", "--from-vicon", bad_vicon)
    assert code == 2 and "viconRot1.mat" in err and len(err.splitlines()) == 1
    # a root holding another world refuses a different texture before any work
    root = tmp_path / "c"
    assert run_main(capsys, "simulate", root, "--duration", 5, "--rest", 2, "-q",
                    "--texture-size", "64x32", "--fps", 1)[0] == 0
    code, _, err = run_main(capsys, "simulate", root, "--set", 2, "--duration", 5, "--rest", 2,
                            "--texture-size", "128x64")
    assert code == 2 and "different texture" in err
    assert not (root / "imu" / "imuRaw2.mat").exists()


def test_cli_camera_only_for_a_real_set(capsys, tmp_path, data_root):
    root = tmp_path / "ese650-cam"
    vicon = data_root / "vicon" / "viconRot3.mat"
    code, out, err = run_main(capsys, "simulate", root, "--camera-only", "--from-vicon", vicon,
                              "--texture-size", "256x128", "--fps", 2)
    assert code == 0, err
    s = datasets.get_set(root, 3)
    imu, cam = s.imu(), s.camera()
    assert (root / "imu" / "imuRaw3.mat").read_bytes() == (data_root / "imu" / "imuRaw3.mat").read_bytes()
    assert (root / "vicon" / "viconRot3.mat").read_bytes() == vicon.read_bytes()
    assert imu.ts[0] <= cam.ts[0] < imu.ts[0] + 0.5 + 0.5 and cam.ts[-1] <= imu.ts[-1]
    assert len(cam) == pytest.approx(2 * (imu.ts[-1] - imu.ts[0]), abs=3)
    # never into a recording's own data root
    src = tmp_path / "copy"
    for sub in ("imu", "vicon"):
        (src / sub).mkdir(parents=True)
    (src / "vicon" / "viconRot3.mat").write_bytes(vicon.read_bytes())
    code, _, err = run_main(capsys, "simulate", src, "--camera-only", "--from-vicon",
                            src / "vicon" / "viconRot3.mat", "--texture-size", "64x32")
    assert code == 2 and "own data root" in err
    assert not (src / "cam").exists()
    for argv in (["--no-camera"], ["--fault"], ["--duration", "5"]):
        code, _, err = run_main(capsys, "simulate", tmp_path / "x", "--camera-only",
                                "--from-vicon", vicon, *argv)
        assert code == 2 and len(err.splitlines()) == 1, err


def test_cli_following_a_real_track(capsys, tmp_path, data_root):
    root = tmp_path / "follow"
    code, out, err = run_main(capsys, "simulate", root, "--from-vicon",
                              data_root / "vicon" / "viconRot6.mat", "--duration", 12,
                              "--no-camera", "--fault-at", 8, "--fault-length", 1.5)
    assert code == 0, err
    assert "following viconRot6.mat" in out
    imu = datasets.load_imu(root / "imu" / "imuRaw6.mat")          # set number from the name
    real = datasets.load_vicon(data_root / "vicon" / "viconRot6.mat")
    assert imu.ts[0] == real.ts[0] and imu.ts[-1] - imu.ts[0] == pytest.approx(12, abs=0.02)
    frozen = Calibration.datasheet().frozen_samples(imu.counts)
    assert frozen.sum() == pytest.approx(150, abs=5)
    assert not (root / "cam").exists() and not (root / "texture.png").exists()
