"""Motion replayed from a recorded track (core/sim/track.py): a track sampled from a known
analytic trajectory comes back with its rate and specific force, through sample_imu's fine
grid; gaps, the mounting rotation and the time shift; every bad input is a TrackError that
says what to fix. No rclpy."""
from dataclasses import replace

import numpy as np
import pytest

from ukf_orientation.core import quaternion as quat
from ukf_orientation.core.sim.motions import min_jerk
from ukf_orientation.core.sim.sensors import SensorSpec, sample_imu
from ukf_orientation.core.sim.simulate import Trajectory
from ukf_orientation.core.sim.track import TrackError, trajectory_from_track

FS = 285.714                       # BROAD's OptiTrack rate
DURATION = 20.0
REST = 2.0

#: A noiseless IMU that reports the interval-mean rate and specific force exactly.
IDEAL = SensorSpec("ideal", "no errors", FS, 0.0, 0.0, 0.0, 0.0, 100.0, 0.0,
                   0.0, 0.0, 0.0, 0.0, 1000.0, 0.0, lever_arm=(0.0, 0.0, 0.0), jitter=0.0)


def _fade(t):
    """0 at rest (the first REST seconds and the last 1.5 s), 1 in the motion."""
    t = np.asarray(t)
    return (min_jerk((t - REST) / 1.5) * (1.0 - min_jerk((t - DURATION + 3.0) / 1.5)))[..., None]


def _rpy(t):
    t = np.asarray(t, dtype=np.float64)
    w = 2.0 * np.pi * t
    return np.array([0.2, -0.1, 1.0]) + _fade(t) * np.stack(
        [0.6 * np.sin(0.5 * w), 0.4 * np.sin(0.8 * w + 1.0), 2.0 * np.sin(0.3 * w)], -1)


def _pos(t):
    t = np.asarray(t, dtype=np.float64)
    w = 2.0 * np.pi * t
    return _fade(t) * np.stack([0.3 * np.sin(0.9 * w), 0.2 * np.cos(0.7 * w) - 0.2,
                                0.1 * np.sin(1.1 * w)], -1)


#: The analytic truth: up to 2.2 rad/s and 9 m/s² (0.3–1.1 Hz), at rest for the first 2 s
#: and the last 1.5 s (as a real trial).
ANALYTIC = Trajectory(lambda t: quat.from_euler(_rpy(t)), DURATION, position=_pos, rest=REST)


def _track(noise_deg: float = 0.0, noise_m: float = 0.0, seed: int = 0):
    ts = np.arange(int(DURATION * FS) + 1) / FS
    q, p = ANALYTIC.orientation(ts), ANALYTIC.position(ts)
    rng = np.random.default_rng(seed)
    if noise_deg:
        q = quat.multiply(q, quat.from_rotvec(rng.normal(0, np.radians(noise_deg), (ts.size, 3))))
    if noise_m:
        p = p + rng.normal(0.0, noise_m, p.shape)
    return ts, q, p


def _errors(traj, truth=ANALYTIC, spec=IDEAL):
    """Rate (rad/s) and specific-force (m/s²) errors per sample of ``sample_imu`` on the
    replay against the same on the analytic trajectory, and the truth's own values."""
    a, b = sample_imu(traj, spec, seed=1), sample_imu(truth, spec, seed=1)
    n = min(len(a), len(b))
    return (np.linalg.norm(a.rate_true[:n] - b.rate_true[:n], axis=1),
            np.linalg.norm(a.force_true[:n] - b.force_true[:n], axis=1), b, n)


def test_a_sampled_analytic_track_comes_back_with_its_rate_and_specific_force():
    ts, q, p = _track()
    traj = trajectory_from_track(ts, q, p)
    assert traj.duration == pytest.approx(DURATION, abs=1.0 / FS)
    de_w, de_f, truth, _ = _errors(traj)
    w = np.linalg.norm(truth.rate_true, axis=1)
    # the default smoothing (4 ms, 12 ms) costs < 0.1 % of a 1 Hz rate and ~0.3 % of its
    # acceleration; the splines' own errors are far below that (1e-7 rad/s, 1e-3 m/s²)
    assert w.max() > 2.0 and np.sqrt(np.mean(de_w ** 2)) < 2e-3 * np.sqrt(np.mean(w ** 2))
    assert de_w.max() < 0.002, de_w.max()                            # rad/s
    assert de_f.max() < 0.06 and np.sqrt(np.mean(de_f ** 2)) < 0.02, de_f.max()   # m/s²
    # the orientation itself, at the track's own samples
    assert np.degrees(quat.angle_between(traj.orientation(ts - ts[0]), q)).max() < 0.01
    assert np.abs(traj.position(ts - ts[0]) - p).max() < 1.5e-3           # m


def test_the_rate_has_no_kink_at_the_track_samples():
    """On sample_imu's 4 kHz grid the rate changes smoothly (an interpolation that is not
    C² — slerp between the samples — makes it jump at every one)."""
    ts, q, p = _track()
    traj = trajectory_from_track(ts, q, p)
    t = np.arange(4.0, 6.0, 1.0 / 4000.0)
    w = traj.body_rate(t, h=1e-5)
    w_true = ANALYTIC.body_rate(t, h=1e-5)
    jump = np.linalg.norm(np.diff(w, axis=0), axis=1).max()
    jump_true = np.linalg.norm(np.diff(w_true, axis=0), axis=1).max()
    assert jump < 2.0 * jump_true + 1e-4, (jump, jump_true)


def test_smoothing_keeps_a_noisy_track_close_to_its_motion():
    """Tracker noise (0.02° and 0.2 mm per sample, white) differentiated twice is metres
    per second squared; the default smoothing brings it down by more than 20×."""
    ts, q, p = _track(noise_deg=0.02, noise_m=2e-4)
    de_w, de_f, _, _ = _errors(trajectory_from_track(ts, q, p))
    raw_w, raw_f, _, _ = _errors(trajectory_from_track(ts, q, p, orientation_smoothing=0.0,
                                                       position_smoothing=0.0))
    rms = lambda x: float(np.sqrt(np.mean(x * x)))  # noqa: E731
    assert rms(de_f) < 0.05 * rms(raw_f) and rms(de_f) < 1.0, (rms(de_f), rms(raw_f))
    assert rms(de_w) < 0.5 * rms(raw_w) and rms(de_w) < np.radians(3.0), (rms(de_w), rms(raw_w))


def test_gaps_are_bridged_the_initial_rest_kept_and_a_long_gap_cuts_the_replay():
    ts, q, p = _track()
    q, p = q.copy(), p.copy()
    q[:int(1.5 * FS)] = np.nan                     # no truth for the first 1.5 s of the rest
    p[:int(1.0 * FS)] = np.nan
    gap = slice(int(8.0 * FS), int(8.1 * FS))     # 0.1 s lost in the middle of the motion
    q[gap] = np.nan
    p[gap] = np.nan
    traj = trajectory_from_track(ts, q, p)
    assert traj.duration == pytest.approx(DURATION, abs=1.0 / FS)
    # the rest is kept: the first valid sample held, so the start is the analytic rest
    q0 = traj.orientation(np.linspace(0.0, 1.5, 50))
    assert np.degrees(quat.angle_between(q0, ANALYTIC.orientation(0.0))).max() < 0.01
    assert traj.rest == pytest.approx(REST, abs=0.35)
    de_w, de_f, truth, n = _errors(traj)
    t = truth.ts[:n]
    away = (t < 7.9) | (t > 8.2)
    assert de_w[away].max() < 0.002 and de_f[away].max() < 0.06
    # across the gap: bridged by a cubic through the valid samples, no kink
    assert np.isfinite(de_w).all() and de_w.max() < 0.02 and de_f.max() < 0.5
    # positions lost for good 2 s before the end: held at the last valid one (not run
    # away along the spline's last piece)
    p_end = p.copy()
    p_end[int(18.0 * FS):] = np.nan
    held = trajectory_from_track(ts, q, p_end).position(np.linspace(18.1, DURATION, 20))
    assert np.abs(held - p[int(18.0 * FS) - 1]).max() < 1e-4
    # a gap longer than max_gap: the replay ends before it, and says so
    q[int(12.0 * FS):int(13.0 * FS)] = np.nan
    cut = trajectory_from_track(ts, q, p)
    assert cut.duration == pytest.approx(12.0, abs=2.0 / FS)
    assert "cut at" in cut.description
    assert trajectory_from_track(ts, q, p, max_gap=1.5).duration == pytest.approx(
        DURATION, abs=1.0 / FS)


def test_mounting_and_time_shift():
    ts, q, p = _track()
    m = quat.from_rotvec(np.radians([0.3, -0.2, 0.1]))
    base = trajectory_from_track(ts, q, p)
    mounted = trajectory_from_track(ts, q, p, mounting=m)
    t = np.linspace(3.0, 15.0, 400)
    # the IMU is turned in the body: its orientation is q ⊗ m, its rate mᶜ ω m
    assert quat.angle_between(mounted.orientation(t),
                              quat.multiply(base.orientation(t), m)).max() < 1e-7
    assert np.allclose(mounted.body_rate(t), quat.rotate_inverse(m, base.body_rate(t)),
                       atol=1e-9)
    shifted = trajectory_from_track(ts, q, p, time_shift=-0.00234)
    assert np.degrees(quat.angle_between(shifted.orientation(t),
                                         base.orientation(t - 0.00234))).max() < 1e-5
    assert np.allclose(shifted.position(t), base.position(t - 0.00234), atol=1e-12)
    # a replay through the sensor model sees the turned rate
    rec = sample_imu(mounted, replace(IDEAL, rate_hz=100.0), seed=0)
    ref = sample_imu(base, replace(IDEAL, rate_hz=100.0), seed=0)
    assert np.allclose(rec.rate_true, quat.rotate_inverse(m, ref.rate_true), atol=1e-6)


def test_a_track_without_positions_only_turns():
    ts, q, _ = _track()
    traj = trajectory_from_track(ts, q)
    assert np.all(traj.position(np.linspace(0, DURATION, 7)) == 0.0)


@pytest.mark.parametrize("change, match", [
    (lambda ts, q, p: (ts[:, None], q, p), "ts must be a 1-D array"),
    (lambda ts, q, p: (ts, q[:, :3], p), r"quats must be \(N, 4\)"),
    (lambda ts, q, p: (ts, q[:-1], p), r"quats must be \(N, 4\) .* N = "),
    (lambda ts, q, p: (ts, q, p[:, :2]), r"positions must be \(N, 3\)"),
    (lambda ts, q, p: (ts, q * np.where(np.arange(len(ts)) == 50, 1.1, 1.0)[:, None], p),
     "quats row 50 is not a unit quaternion"),
    (lambda ts, q, p: (ts[:100], q[:100], p[:100]), "lasts 0.347 s; a replay needs at least 1 s"),
    (lambda ts, q, p: (ts[::-1], q, p), "ts must increase strictly"),
    (lambda ts, q, p: (np.where(np.arange(len(ts)) == 9, ts[8], ts), q, p),
     "stamp 9 .* does not come after stamp 8"),
    (lambda ts, q, p: (ts, np.full_like(q, np.nan), p), "only 0 of .* orientation samples"),
    (lambda ts, q, p: (ts, q, np.full_like(p, np.nan)), "pass positions=None"),
])
def test_bad_input_says_what_to_fix(change, match):
    ts, q, p = change(*_track())
    with pytest.raises(TrackError, match=match):
        trajectory_from_track(ts, q, p)


@pytest.mark.parametrize("kwargs, match", [
    ({"orientation_smoothing": -0.01}, "orientation_smoothing must be a number of seconds"),
    ({"position_smoothing": float("nan")}, "position_smoothing must be"),
    ({"max_gap": -1.0}, "max_gap must be"),
    ({"mounting": [1.0, 0.1, 0.0, 0.0]}, "mounting must be one unit"),
    ({"mounting": [1.0, 0.0, 0.0]}, "mounting must be one unit"),
    ({"time_shift": 2.0}, "time_shift must be"),
    ({"rest": -1.0}, "rest must be"),
])
def test_bad_options_say_what_to_fix(kwargs, match):
    ts, q, p = _track()
    with pytest.raises(TrackError, match=match):
        trajectory_from_track(ts, q, p, **kwargs)


def test_a_long_gap_at_the_start_of_the_motion_leaves_too_little():
    ts, q, p = _track()
    q = q.copy()
    q[int(0.5 * FS):int(5.0 * FS)] = np.nan
    q[:int(0.5 * FS) - 5] = np.nan
    with pytest.raises(TrackError, match="raise max_gap to bridge it"):
        trajectory_from_track(ts, q, p)
