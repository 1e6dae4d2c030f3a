"""The camera as a measurement of the filter (core, no ROS): a registered rotation fused
at its own stamp, the gate, the panorama's frame and the camera-IMU rotation learnt, and
the filter unchanged without a camera."""
import math
from dataclasses import replace

import numpy as np
import pytest

from ukf_orientation.core import quaternion as quat
from ukf_orientation.core.filter.camera import CameraResult
from ukf_orientation.core.filter.delayed import DelayedFilter
from ukf_orientation.core.filter.params import CAMERA_PARAMETERS
from ukf_orientation.core.filter.ukf import OrientationUKF, estimate
from ukf_orientation.core.sim.motions import motion
from ukf_orientation.core.sim.sensors import filter_params_for, sample_imu, sensor

#: The panorama's frame in the world (tilted 0.62°, turned 28.6°): R_pw
Q_PW = quat.multiply(quat.from_rotvec([0.01, -0.004, 0.0]), quat.from_rotvec([0, 0, 0.5]))


@pytest.fixture(scope="module")
def recording():
    r = sample_imu(motion("slow", 40.0, seed=1), sensor("consumer", 100.0), seed=1)
    return r, filter_params_for(sensor("consumer"))


def _frames(r, every=7, noise_deg=0.05, mounting=None, seed=0):
    """(sample index, stamp, body→panorama rotation) of a 14 fps camera."""
    rng = np.random.default_rng(seed)
    d = quat.identity() if mounting is None else mounting
    out = []
    for i in range(5, len(r.ts), every):
        q = quat.multiply(quat.multiply(Q_PW, r.orientation[i]), d)
        q = quat.multiply(q, quat.from_rotvec(rng.normal(0.0, math.radians(noise_deg), 3)))
        out.append((i, float(r.ts[i]), q))
    return out


def _run(r, p, frames, delay=0, outlier=None, until=None):
    """The filter over the recording, each frame given ``delay`` samples after its stamp;
    ``outlier``: the index of a frame given turned by 10°. Orientations, covariances, the
    filter."""
    f = DelayedFilter(OrientationUKF(p))
    n = len(r.ts) if until is None else until
    out, cov = np.empty((n, 4)), np.empty((n, 3, 3))
    queue = [(i + delay, t, q, k) for k, (i, t, q) in enumerate(frames)]
    for i in range(n):
        f.update(r.ts[i], r.accel[i], r.gyro[i])
        while queue and queue[0][0] <= i:
            _, t, q, k = queue.pop(0)
            if k == outlier:
                q = quat.multiply(q, quat.from_rotvec([0.0, 0.0, math.radians(10.0)]))
            f.add_rotation(t, q)
        out[i] = f.ukf.q
        cov[i] = f.orientation_covariance()
    return out, cov, f


def _error_deg(q, truth):
    """RMS angle (deg) after the initial heading is removed."""
    c = quat.multiply(truth[0], quat.conjugate(q[0]))
    yaw = quat.to_euler(c)[2]
    q = quat.multiply(quat.from_euler([0.0, 0.0, yaw]), q)
    return math.degrees(float(np.sqrt(np.mean(quat.angle_between(q, truth) ** 2))))


def test_the_camera_holds_the_heading_the_imu_alone_loses(recording):
    r, p = recording
    q_imu = estimate(r.ts, r.accel, r.gyro, None, p)
    q_cam, cov, f = _run(r, p, _frames(r))
    imu, fused = _error_deg(q_imu, r.orientation), _error_deg(q_cam, r.orientation)
    assert fused < 0.6 * imu, (fused, imu)
    assert f.counters[CameraResult.USED.value] > 0.95 * len(_frames(r))
    # the covariance shrinks with the camera: the heading 1σ far below the IMU alone's
    f_imu = OrientationUKF(p)
    for i in range(len(r.ts)):
        f_imu.update(r.ts[i], r.accel[i], r.gyro[i])
    assert cov[-1][2, 2] < 0.1 * f_imu.orientation_covariance()[2, 2]


def test_a_late_rotation_moves_the_estimate_as_the_same_one_on_time(recording):
    """50 ms late (5 samples at 100 Hz): applied at its stamp and the samples since filtered
    again, the result is the on-time one."""
    r, p = recording
    frames = _frames(r)
    on_time, _, _ = _run(r, p, frames, delay=0, until=2000)
    late, _, f = _run(r, p, frames, delay=5, until=2000)
    # frames at samples 5 + 7k: sample i has heard the same frames in both runs when no
    # frame is stamped within the 5 samples before it
    i = np.arange(len(on_time))
    same = ((i - 5) % 7 >= 5) & (i > 12)
    assert np.abs(on_time[same] - late[same]).max() < 1e-12 and f.late > 0
    assert np.degrees(quat.angle_between(on_time[~same], late[~same])).max() > 1e-4
    # ... while ignoring the delay (applying at arrival) would not be the same
    arrival = [(i + 5, float(r.ts[i + 5]), q) for i, _, q in frames if i + 5 < len(r.ts)]
    wrong, _, _ = _run(r, p, arrival, delay=0, until=2000)
    assert np.degrees(quat.angle_between(on_time, wrong)).max() > 1e-3


def test_a_gated_outlier_changes_nothing_and_is_counted(recording):
    r, p = recording
    frames = _frames(r)[:200]
    clean, _, fc = _run(r, p, frames, until=1500)
    dirty, _, fd = _run(r, p, frames, outlier=150, until=1500)
    assert fd.counters.get(CameraResult.REJECTED.value, 0) == 1
    assert fc.counters.get(CameraResult.REJECTED.value, 0) == 0
    # everything but the tail after the outlier frame is the same, and the tail too
    # (the rejected frame left no trace but its missing pull)
    k = frames[150][0]
    assert np.abs(clean[:k] - dirty[:k]).max() == 0.0
    assert np.degrees(quat.angle_between(clean[k:], dirty[k:])).max() < 0.05


def test_a_frame_older_than_the_history_is_counted(recording):
    r, p = recording
    f = DelayedFilter(OrientationUKF(replace(p, camera_max_delay=0.2)))
    for i in range(300):
        f.update(r.ts[i], r.accel[i], r.gyro[i])
    assert f.add_rotation(float(r.ts[100]), r.orientation[100]) is CameraResult.TOO_OLD
    assert f.counters == {CameraResult.TOO_OLD.value: 1}
    # one stamped ahead of the IMU waits, and is used when the IMU gets there
    assert f.add_rotation(float(r.ts[305]), r.orientation[305]) is None and f.pending == 1
    for i in range(300, 310):
        f.update(r.ts[i], r.accel[i], r.gyro[i])
    assert f.pending == 0 and f.counters[CameraResult.ANCHORED.value] == 1
    # one on another clock (1000 s ahead) does not wait for ever: dropped and counted
    assert f.add_rotation(float(r.ts[309]) + 1000.0, r.orientation[309]) \
        is CameraResult.TOO_EARLY and f.pending == 0


def test_a_mounting_wrong_by_two_degrees_is_learnt_back(recording):
    """The stitcher's camera-IMU rotation off by 2°: the filter learns it from the
    rotations between frames and the fused estimate is near the one with the right one."""
    r, p = recording
    d = quat.from_rotvec(np.radians([1.2, -1.4, 0.6]))       # 2.0°
    _, _, f = _run(r, p, _frames(r, mounting=d))
    x = quat.from_matrix(f.fusion.mounting.x)
    residual = math.degrees(float(quat.angle_between(quat.multiply(d, x), quat.identity())))
    assert residual < 0.9, residual          # from 2.0°
    q_off, _, _ = _run(r, replace(p, camera_extrinsic_std=0.0), _frames(r, mounting=d))
    q_learnt, _, _ = _run(r, p, _frames(r, mounting=d))
    assert _error_deg(q_learnt, r.orientation) < _error_deg(q_off, r.orientation)


def test_no_camera_is_the_bare_filter_bit_for_bit(recording):
    r, p = recording
    q0 = estimate(r.ts[:1500], r.accel[:1500], r.gyro[:1500], None, p)
    q1, _, _ = _run(r, p, [], until=1500)
    assert np.array_equal(q0, q1)


def test_every_camera_parameter_has_an_effect(recording):
    r, p = recording
    frames = _frames(r, mounting=quat.from_rotvec(np.radians([1.0, -1.0, 0.5])))[:150]
    base, _, _ = _run(r, p, frames, delay=3, until=1100)
    for name in CAMERA_PARAMETERS:
        v = getattr(p, name)
        tries = {"camera_gate": 1.0, "camera_max_delay": 0.0, "camera_time_offset": 0.02,
                 "camera_extrinsic_std": 0.0}.get(name, v * 10.0)
        q, _, _ = _run(r, replace(p, **{name: tries}), frames, delay=3, until=1100)
        assert np.abs(q - base).max() > 1e-9, name


@pytest.fixture(scope="module")
def rendered(tmp_path_factory):
    """A simulated ESE650-like set (30 s) whose camera is mounted 1.9° off what the
    stitcher assumes and whose clock runs 30 ms late; the filter with the camera in the
    loop over it (images registered to the panorama, as `estimate DATA --set 1`)."""
    from ukf_orientation.commands._common import calibration_for
    from ukf_orientation.core.data.datasets import get_set
    from ukf_orientation.core.filter.profiles import profile_params
    from ukf_orientation.core.filter.ukf import params_for
    from ukf_orientation.core.fusion import estimate_with_camera
    from ukf_orientation.core.panorama.projection import PinholeCamera
    from ukf_orientation.core.sim.simulate import SimulationConfig, simulate, write_set
    from ukf_orientation.core.sim.texture import procedural_texture

    mount = tuple(np.radians([1.2, -1.4, 0.6]))
    cfg = SimulationConfig(duration=30.0, seed=3, rest=3.0, camera_mounting=mount,
                           camera_time_offset=0.03)
    root = tmp_path_factory.mktemp("rendered")
    write_set(root, 1, simulate(cfg, texture=procedural_texture(1024, 512, seed=0)))
    ds = get_set(root, 1)
    imu, cam = ds.imu(), ds.camera()
    cal = calibration_for(imu, None, "gyro")
    a, g, frozen = cal.apply(imu.counts)
    h, w = cam.frames.shape[1:3]
    res = estimate_with_camera(imu.ts, a, g, ~frozen, params_for(profile_params("ese650"), cal),
                               cam.ts, cam.frames, PinholeCamera.from_fov(w, h, 60.0),
                               covariance=True)
    return res, quat.from_euler(np.asarray(mount)), ds.vicon(), imu.ts


def test_the_simulated_cameras_mounting_and_clock_are_learnt(rendered):
    res, mount, vicon, ts = rendered
    fusion = res.filter.fusion
    residual = quat.angle_between(quat.multiply(mount, quat.from_matrix(fusion.mounting.x)),
                                  quat.identity())
    assert math.degrees(float(residual)) < 0.5        # from 1.94°
    # the clock: 30 ms, learnt to within a sample (the filter's own time base is about a
    # sample late: 4 ms on the same set with no offset)
    assert abs(fusion.time_offset - 0.03) < 0.01, fusion.time_offset
    assert res.counters.get(CameraResult.USED.value, 0) > 400
    from ukf_orientation.core.panorama.registration import rms_angle_after_alignment
    inside = (vicon.ts >= ts[0]) & (vicon.ts <= ts[-1])
    qe = quat.interpolate(ts, res.q, vicon.ts[inside])
    assert rms_angle_after_alignment(qe, vicon.quats[inside])[0] < 0.7


def test_the_published_covariance_with_the_camera_tells_the_truth(rendered):
    """NEES of the fused stream on the simulated ESE650-like set (camera mounted 1.9° off,
    its clock 30 ms late, the board calibrated level while resting tilted by 0.8°): within
    [0.5, 2] per axis on average. The panorama's up is learnt together with the
    accelerometer's body-fixed error, so the tilt the frames share is small (it was 0.53°
    with the accelerometer's up taken as it is, NEES/3 4.5) and the published covariance
    carries what is left of it."""
    from ukf_orientation.core.data.evaluation import align_heading, attitude_nees

    res, _, vicon, ts = rendered
    m = (ts >= vicon.ts[0]) & (ts <= vicon.ts[-1])
    truth = quat.interpolate(vicon.ts, vicon.quats, ts[m])
    nees = float(np.mean(attitude_nees(res.q[m], res.cov[m], truth))) / 3.0
    assert 0.5 <= nees <= 2.0, nees
    q = align_heading(res.q[m], truth, 100)
    e = quat.to_rotvec(quat.multiply(truth, quat.conjugate(q)))    # world axes
    shared_tilt = math.degrees(float(np.linalg.norm(e[:, 0:2].mean(axis=0))))
    assert shared_tilt < 0.4, shared_tilt


def test_a_camera_that_starts_late_and_stops_shrinks_then_grows_the_covariance(recording):
    """Frames only from 5 s to 20 s: the first one (late) anchors the panorama's frame,
    the heading σ falls with the camera and grows again once it stops, the published
    stream never jumps by more than the motion between two samples and a correction."""
    r, p = recording
    frames = [f for f in _frames(r) if 5.0 <= f[1] - r.ts[0] <= 20.0]
    q, cov, f = _run(r, p, frames)
    t = r.ts - r.ts[0]
    sd = lambda k: math.degrees(math.sqrt(cov[k][2, 2]))  # noqa: E731
    before, during = int(np.searchsorted(t, 4.9)), int(np.searchsorted(t, 19.9))
    after = len(t) - 1
    assert f.counters[CameraResult.ANCHORED.value] == 1
    assert sd(during) < 0.3 * sd(before) and sd(after) > 2.0 * sd(during), (
        sd(before), sd(during), sd(after))
    step = np.degrees(quat.angle_between(q[1:], q[:-1]))
    assert step.max() < 3.0


class _WithoutCameraRate(DelayedFilter):
    """The same filter, the gyro's outages bridged as without a camera (the rate decays)."""

    def _camera_rate(self, stamp):
        return None


def test_a_missing_gyro_is_bridged_with_the_cameras_rate(recording):
    """3 s of frozen gyro at about 100 °/s: between frames the filter carries the rate the
    last two frames show instead of letting it decay to 0, so the published stream keeps
    turning; the same run is bit for bit the same while the gyro is there."""
    from ukf_orientation.core.panorama.registration import rms_angle_after_alignment

    r, p = recording
    t = r.ts - r.ts[0]
    outage = (t >= 20.0) & (t < 23.0)

    def run(cls):
        f = cls(OrientationUKF(p))
        frames = _frames(r)
        out = np.empty((len(r.ts), 4))
        for i in range(len(r.ts)):
            f.update(r.ts[i], r.accel[i], r.gyro[i], not outage[i])
            while frames and frames[0][0] + 1 <= i:        # a sample late
                _, stamp, q = frames.pop(0)
                f.add_rotation(stamp, q)
            out[i] = f.ukf.q
        return out

    q_rate, q_decay = run(DelayedFilter), run(_WithoutCameraRate)
    before = t < 20.0
    assert np.array_equal(q_rate[before], q_decay[before])
    rms = lambda q: math.sqrt(float(np.mean(  # noqa: E731
        rms_angle_after_alignment(q, r.orientation)[2][outage] ** 2)))
    assert rms(q_rate) < 0.5 * rms(q_decay), (rms(q_rate), rms(q_decay))
