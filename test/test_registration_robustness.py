"""Robustness of the per-frame image registration (issue 13): a repeated pattern, motion
blur, exposure changes, a camera that stops and starts, a gap in the frames.

Each case renders 320×240 frames (60° FOV) of a known motion from a texture, seeds the
registration with the truth plus an injected heading drift (the IMU alone) and checks
two things per frame: the registered orientation is never further from the truth than
the IMU's by more than ``NOISE_DEG``, and, where the images can tell, the drift comes
out. Canvas 1024×512 (0.35° per pixel), as ``test_registration``. No rclpy.
"""
import cv2
import numpy as np
import pytest

from ukf_orientation.core import quaternion as quat
from ukf_orientation.core.panorama.projection import Panorama, PinholeCamera
from ukf_orientation.core.panorama.registration import (
    IncrementalRegistration, Status, rms_angle_after_alignment,
)
from ukf_orientation.core.sim.simulate import (
    FrameRenderer, exposure_gains, exposure_orientations,
)
from ukf_orientation.core.sim.texture import procedural_texture

CANVAS = (1024, 512)
CAMERA = PinholeCamera.from_fov(320, 240, 60.0)
FPS = 15.0
#: How much worse than the IMU a registered frame may be (degrees): the registration's
#: own scatter on these scenes is 0.02-0.1°; a canvas pixel is 0.35°.
NOISE_DEG = 0.15


@pytest.fixture(scope="module")
def scene_texture():
    """The session set's world (``sim_root``'s texture.png is this image)."""
    return procedural_texture(1024, 512, seed=0)


def yaw(deg):
    deg = np.atleast_1d(np.asarray(deg, float))
    return quat.from_rotvec(np.stack([0 * deg, 0 * deg, np.radians(deg)], -1))


def pan(yaw_deg, pitch_deg=-5.0):
    """Body→world orientation as a function of time: heading ``yaw_deg(t)`` degrees,
    the camera 5° above the horizon (ZYX, REP 103: +pitch looks down)."""
    def orientation(t):
        t = np.asarray(t, float)
        return quat.from_euler(np.stack([0 * t, np.full(t.shape, np.radians(pitch_deg)),
                                         np.radians(yaw_deg(t))], -1))
    return orientation


def drifted(truth, total_deg):
    """The IMU alone: the truth with a heading drift growing linearly from 0 to
    ``total_deg`` degrees over the frames."""
    return quat.multiply(yaw(np.linspace(0.0, total_deg, len(truth))), truth)


def register(frames, imu):
    pano = Panorama(CAMERA, *CANVAS)
    reg = IncrementalRegistration(pano)
    used = np.array([reg.step(f, q).q for f, q in zip(frames, imu)])
    return reg, used


def check(used, imu, truth, case=""):
    """Per-frame errors (degrees) of the registered and the IMU orientations; asserts
    that no frame is worse than the IMU's by more than NOISE_DEG."""
    e_imu = np.degrees(quat.angle_between(imu, truth))
    e_reg = np.degrees(quat.angle_between(used, truth))
    worst = int(np.argmax(e_reg - e_imu))
    assert e_reg[worst] <= e_imu[worst] + NOISE_DEG, (
        case, worst, e_imu[worst], e_reg[worst], e_reg.max())
    return e_imu, e_reg


def rms(x):
    return float(np.sqrt(np.mean(np.square(x))))


# --------------------------------------------------------------------------- repeated pattern

PERIOD_PX = 15          # of a 2048-px-wide texture: 2.6°, less than the 3° step bound


def repeated_pattern(kind, scene=None, w=2048, h=1024, cell=3, seed=0):
    """A world made of one motif repeated every PERIOD_PX texture pixels: ``tiles``
    (repeated in both directions) or a ``fence`` (repeated in heading only, each column
    of cells random in elevation). ``scene``: mixed half and half with that texture."""
    rng = np.random.default_rng(seed)
    k = PERIOD_PX // cell
    if kind == "tiles":
        tile = np.kron(rng.uniform(size=(k, k)) > 0.5, np.ones((cell, cell)))
        img = np.tile(tile, (h // PERIOD_PX + 1, w // PERIOD_PX + 1))[:h, :w]
    else:
        col = np.kron(rng.uniform(size=(h // (2 * cell) + 1, k)) > 0.5,
                      np.ones((2 * cell, cell)))[:h]
        img = np.tile(col, (1, w // PERIOD_PX + 1))[:, :w]
    img = cv2.GaussianBlur((30.0 + 200.0 * img).astype(np.float32), (0, 0), 1.0)
    rgb = np.repeat(img[:, :, None], 3, 2)
    if scene is not None:
        rgb = 0.5 * rgb + 0.5 * cv2.resize(scene, (w, h), interpolation=cv2.INTER_LINEAR)
    return np.clip(rgb, 0, 255).astype(np.uint8)


@pytest.mark.parametrize("kind", ["tiles", "fence", "fence over the scene"])
def test_a_repeated_pattern_never_makes_it_worse(scene_texture, kind):
    """A motif repeated every 2.6° (within the 3° step bound, so the copy one period away
    is a tempting match that passes the inlier, step and photometric checks), a 20°/s
    pan, a 2° heading drift. Alone the pattern cannot tell a period apart: the result
    stays the IMU's (before the ambiguity check a fence made it up to 27° worse). Over a
    textured scene the drift is still removed."""
    tex = repeated_pattern(kind.split()[0], scene_texture if "scene" in kind else None)
    renderer = FrameRenderer(tex, CAMERA)
    ts = np.arange(50) / FPS
    truth = pan(lambda t: 20.0 * t)(ts)
    imu = drifted(truth, 2.0)
    reg, used = register([renderer.render(q) for q in truth], imu)
    e_imu, e_reg = check(used, imu, truth, kind)
    if "scene" in kind:
        assert rms(e_reg) < 0.1 * rms(e_imu), (rms(e_imu), rms(e_reg))
        assert reg.counts[Status.REFINED] >= 45


# --------------------------------------------------------------------------- motion blur

@pytest.mark.parametrize("blur", [0.03, 0.06])
def test_motion_blur_never_makes_it_worse_and_the_drift_comes_out(scene_texture, blur):
    """The camera swings ±30° in heading (up to 63°/s, the blur changing direction) with
    a 30 or 60 ms exposure (a smear of up to 10 or 20 pixels, rendered by the simulator
    along the motion; truth at mid-exposure), and a 3° heading drift."""
    renderer = FrameRenderer(scene_texture, CAMERA)
    motion = pan(lambda t: 30.0 * np.sin(2.0 * np.pi * t / 3.0))
    ts = np.arange(50) / FPS
    truth = motion(ts)
    frames = [renderer.render_exposed(s)
              for s in exposure_orientations(motion, ts, blur, CAMERA)]
    imu = drifted(truth, 3.0)
    reg, used = register(frames, imu)
    e_imu, e_reg = check(used, imu, truth, blur)
    before = rms_angle_after_alignment(imu, truth)[0]
    after = rms_angle_after_alignment(used, truth)[0]
    # 30 ms: as sharp frames (0.88 -> 0.05° after the best rotation); 60 ms, a smear as
    # long as the frame period allows: half the frames refined, the drift halved.
    assert after < (0.2 if blur < 0.05 else 0.75) * before, (before, after, reg.counts)
    assert rms(e_reg) < (0.1 if blur < 0.05 else 0.75) * rms(e_imu)


# --------------------------------------------------------------------------- exposure

@pytest.mark.parametrize("kind", ["auto-exposure", "steps"])
def test_exposure_changes_never_make_it_worse_and_the_drift_comes_out(scene_texture, kind):
    """The gain changes between frames: the simulator's auto-exposure model (±1 stop,
    held 0.5-2 s) or a harsher one, 0.5× and 2× alternating every 5 frames (a factor 4
    between neighbours, bright areas clipped); a 20°/s pan and a 3° heading drift."""
    renderer = FrameRenderer(scene_texture, CAMERA)
    ts = np.arange(50) / FPS
    truth = pan(lambda t: 20.0 * t)(ts)
    if kind == "steps":
        gains = np.where((np.arange(ts.size) // 5) % 2 == 1, 2.0, 0.5)
    else:
        gains = exposure_gains(ts, 1.0, np.random.default_rng(3))
    assert np.count_nonzero(np.diff(gains)) >= 2
    frames = [renderer.render_exposed(q[None], g) for q, g in zip(truth, gains)]
    imu = drifted(truth, 3.0)
    reg, used = register(frames, imu)
    e_imu, e_reg = check(used, imu, truth, kind)
    assert rms(e_reg) < 0.1 * rms(e_imu), (rms(e_imu), rms(e_reg), reg.counts)


# --------------------------------------------------------------------------- stop and start

def test_a_camera_that_stops_and_starts(scene_texture):
    """A pan (15 frames), the camera still for 2 s (30 identical frames) while the IMU's
    heading keeps drifting, then a pan again: the registration holds the view where it
    is during the stop and the drift comes out throughout."""
    renderer = FrameRenderer(scene_texture, CAMERA)
    heading = np.concatenate([np.linspace(0.0, 20.0, 15), np.full(30, 20.0),
                              np.linspace(20.0, 50.0, 20)[1:]])
    truth = pan(lambda h: h)(heading)
    frames = [renderer.render(q) for q in truth]
    assert np.array_equal(frames[15], frames[44])
    imu = drifted(truth, 3.0)
    reg, used = register(frames, imu)
    e_imu, e_reg = check(used, imu, truth)
    still = slice(15, 45)
    spread_imu = np.degrees(quat.angle_between(imu[still], imu[15])).max()
    spread_reg = np.degrees(quat.angle_between(used[still], used[15])).max()
    assert spread_imu > 1.3 and spread_reg < 0.05, (spread_imu, spread_reg)
    assert rms(e_reg) < 0.1 * rms(e_imu), (rms(e_imu), rms(e_reg))


@pytest.mark.parametrize("jump_deg", [0.0, 5.0])
def test_a_gap_in_the_frames_while_the_imu_keeps_turning(scene_texture, jump_deg):
    """No frame for 1 s while the camera turns 30° (15 frames missing), a 3° heading
    drift, and with ``jump_deg`` the IMU's motion over the gap off by 5° (more than the
    step bound: the first seed after the gap is rejected and the image motion since the
    last frame, a second and 30° ago, seeds it)."""
    renderer = FrameRenderer(scene_texture, CAMERA)
    t = np.arange(65) / FPS
    seen = np.ones(t.size, bool)
    seen[25:40] = False
    truth = pan(lambda tt: 30.0 * tt)(t[seen])
    frames = [renderer.render(q) for q in truth]
    extra = np.where(np.arange(truth.shape[0]) >= 25, jump_deg, 0.0)
    imu = quat.multiply(yaw(np.linspace(0.0, 3.0, t.size)[seen] + extra), truth)
    reg, used = register(frames, imu)
    e_imu, e_reg = check(used, imu, truth, jump_deg)
    assert e_reg[25:].max() < 0.15, e_reg[25:]                   # picked up after the gap
    assert rms(e_reg) < 0.1 * rms(e_imu), (rms(e_imu), rms(e_reg))
    assert reg.counts[Status.REFINED] == truth.shape[0] - 1


def test_back_after_a_gap_with_the_imu_off_the_panorama_is_searched(scene_texture):
    """A pan from 0° to 60°, no frame for 1 s while the camera swings back to 0°, then the
    pan again, with the IMU's motion over the gap 8° off. Neither seed registers (the IMU's
    is beyond the step bound, the last frame before the gap looks 60° away), so the
    panorama's view around the IMU's seed is searched (``search_deg``): the frames after
    the gap are as good as those before it (fails without the search)."""
    renderer = FrameRenderer(scene_texture, CAMERA)
    before = np.linspace(0.0, 60.0, 30)
    after = np.linspace(0.0, 20.0, 12)
    heading = np.concatenate([before, after])
    truth = pan(lambda h: h)(heading)
    frames = [renderer.render(q) for q in truth]
    n0 = before.size
    imu = quat.multiply(yaw(np.where(np.arange(heading.size) >= n0, 8.0, 0.0)), truth)
    reg, used = register(frames, imu)
    e_imu, e_reg = check(used, imu, truth, "back after a gap")
    assert reg.searched >= 1, reg.counts
    assert e_reg[n0:].max() < 0.15, e_reg[n0:]
    assert rms(e_reg[n0:]) < 0.05 * rms(e_imu[n0:]), (rms(e_imu[n0:]), rms(e_reg[n0:]))
