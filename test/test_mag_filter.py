"""The magnetometer in the filter (issue 20): absolute heading from the field, tilt
compensation, disturbance rejection and recovery, the hard-iron fit, the 6-axis filter
unchanged without a magnetometer, and the two implementations equal. Plain pytest, no ROS:
simulated sensors (``core/sim``) with known truth."""
from __future__ import annotations

import math
import os
import subprocess
import sys
import tarfile
import io
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from ukf_orientation.core import quaternion as quat
from ukf_orientation.core.data.evaluation import broad_errors
from ukf_orientation.core.filter import magnetometer as magm
from ukf_orientation.core.filter.params import MAG_PARAMETERS, FilterParams
from ukf_orientation.core.filter.ukf import (MagStepResult, OrientationUKF, estimate,
                                             kernel_available)
from ukf_orientation.core.sim.magnetometer import Disturbance, MagSpec, earth_field, sample_mag
from ukf_orientation.core.sim.motions import motion
from ukf_orientation.core.sim.sensors import sample_imu, sensor
from ukf_orientation.core.sim.simulate import Trajectory

ROOT = Path(__file__).resolve().parents[1]
needs_kernel = pytest.mark.skipif(not kernel_available(), reason="numba not installed")
GRAVITY = 9.80665


def _deg(x):
    return np.degrees(np.asarray(x))


def _heading_error(q_est, q_true):
    return _deg(broad_errors(q_est, q_true)[1])


def _recording(name="slow", duration=40.0, seed=1, spec=None, imu="calibrated", rest=3.0):
    traj = motion(name, duration, seed=seed, rest=rest)
    rec = sample_imu(traj, sensor(imu), seed=seed)
    ms = sample_mag(rec.ts, rec.orientation, spec or MagSpec(), seed=seed)
    return rec, ms


def _started_moving():
    """A consumer IMU in a vehicle already moving when the filter starts (no first rest),
    90 s, a clean field: where a wrong gyro bias about the vertical is learnt."""
    return _recording("drive", 90.0, seed=2, imu="consumer", rest=0.0)


def _tilt_swing(duration=40.0, yaw_deg=130.0):
    """Roll and pitch swings of ±35° / ±30° at a constant heading, then still."""
    yaw = math.radians(yaw_deg)

    def orientation(t):
        ramp = np.clip(t / 2.0, 0.0, 1.0)
        roll = math.radians(35.0) * ramp * np.sin(2 * np.pi * 0.4 * t)
        pitch = math.radians(30.0) * ramp * np.sin(2 * np.pi * 0.27 * t + 1.0)
        return quat.from_euler(np.stack([roll, pitch, np.full_like(t, yaw)], -1))
    return Trajectory(orientation, duration, description="tilt swings")


# ---------------------------------------------------------------- the field gives heading
@needs_kernel
def test_heading_converges_to_the_fields_heading_from_a_wrong_start():
    """The IMU alone starts at heading 0, far from the true one; once magnetometer samples
    arrive (from 5 s on) the heading is the field's (magnetic north along world +y)."""
    rec, ms = _recording("slow", 40.0, seed=3)
    late = ms.ts >= 5.0
    q = estimate(rec.ts, rec.accel, rec.gyro, mag=ms.mag[late], mag_ts=ms.ts[late])
    err = _heading_error(q, rec.orientation)
    before = rec.ts < 4.9
    assert np.median(err[before]) > 20.0, "the test needs a wrong start"
    after = rec.ts > 8.0
    assert np.sqrt(np.mean(err[after] ** 2)) < 2.0, np.sqrt(np.mean(err[after] ** 2))
    q6 = estimate(rec.ts, rec.accel, rec.gyro)
    assert np.median(_heading_error(q6, rec.orientation)[after]) > 20.0


def _still_stream(n=3000, rate=100.0, yaw_deg=70.0, tilt=(0.2, -0.1), seed=0):
    rng = np.random.default_rng(seed)
    ts = np.arange(n) / rate
    q_true = quat.from_euler([tilt[0], tilt[1], math.radians(yaw_deg)])
    a = quat.rotate_inverse(q_true, [0.0, 0.0, GRAVITY]) + rng.normal(0, 0.02, (n, 3))
    g = rng.normal(0, 0.002, (n, 3))
    m = quat.rotate_inverse(q_true, earth_field(50e-6, 60.0)) + rng.normal(0, 2e-7, (n, 3))
    return ts, a, g, m, q_true


def test_a_wrong_heading_is_pulled_back_smoothly_at_the_limited_rate():
    """A heading 40° off after the field was learnt (an external jolt of the state) comes
    back by Kalman updates, never faster than ``mag_max_heading_rate``: no jump."""
    ts, a, g, m, q_true = _still_stream()
    p = FilterParams()
    f = OrientationUKF(p)
    for i in range(300):
        f.update(ts[i], a[i], g[i])
        f.update_mag(ts[i], m[i])
    assert f.heading_absolute
    assert _heading_error(f.q[None], q_true[None])[0] < 1.0
    f.q[:] = quat.multiply(quat.from_euler([0.0, 0.0, math.radians(40.0)]), f.q)
    f.P[:3, :3] += 0.3 ** 2 * np.outer(*(2 * [quat.rotate_inverse(f.q, [0, 0, 1.0])]))
    errs = []
    for i in range(300, ts.size):
        f.update(ts[i], a[i], g[i])
        f.update_mag(ts[i], m[i])
        errs.append(_heading_error(f.q[None], q_true[None])[0])
    errs = np.array(errs)
    steps = np.abs(np.diff(errs))
    # the field's correction at most the limit; the gyro (its noise, and the vertical bias
    # the heading teaches) turns the estimate by a few thousandths of a degree on top
    assert steps.max() <= math.degrees(p.mag_max_heading_rate * 0.01) * 1.1
    assert errs[0] > 35.0 and errs[-1] < 1.0, (errs[0], errs[-1])


# ---------------------------------------------------------------- tilt compensation
@needs_kernel
def test_a_tilted_motion_does_not_bend_heading():
    """Roll and pitch swings of ±30–35° at a constant heading, dip 60°: the heading stays
    on the field's (a magnetometer read without tilt compensation would swing by tens of
    degrees here)."""
    traj = _tilt_swing(40.0)
    rec = sample_imu(traj, sensor("calibrated"), seed=2)
    ms = sample_mag(rec.ts, rec.orientation, MagSpec(dip_deg=60.0), seed=2)
    q = estimate(rec.ts, rec.accel, rec.gyro, mag=ms.mag)
    err = _heading_error(q, rec.orientation)
    use = rec.ts > 3.0
    assert err[use].max() < 2.0, err[use].max()
    # what the body-frame field alone says about heading over the swings
    naive = _deg(np.arctan2(ms.mag[:, 0], ms.mag[:, 1]))
    assert np.ptp(naive[use]) > 30.0


def test_the_magnetometer_update_does_not_change_the_inclination():
    """Each magnetometer update turns the attitude about the world vertical only, and
    leaves the tilt block of the covariance and every other state (the gyro bias too: the
    field teaches the heading, not the bias, unless a disagreement lasts) as they were (reference path: the same
    function as the kernel's)."""
    traj = _tilt_swing(8.0)
    rec = sample_imu(traj, sensor("consumer"), seed=4)
    spec = MagSpec(disturbances=(Disturbance(4.0, 5.0, (10e-6, 0.0, 0.0)),))
    ms = sample_mag(rec.ts, rec.orientation, spec, seed=4)
    f = OrientationUKF(use_kernel=False)
    checked = 0
    for i in range(len(rec.ts)):
        f.update(rec.ts[i], rec.accel[i], rec.gyro[i])
        q0, x0, P0 = f.q.copy(), f.x.copy(), f.P.copy()
        r = f.update_mag(ms.ts[i], ms.mag[i])
        if r in (MagStepResult.USED, MagStepResult.WEAKENED, MagStepResult.LEARNING):
            checked += 1
            up0 = quat.rotate_inverse(q0, [0, 0, 1.0])
            np.testing.assert_allclose(quat.rotate_inverse(f.q, [0, 0, 1.0]), up0, atol=1e-14)
            T = np.eye(3) - np.outer(up0, up0)
            np.testing.assert_allclose(T @ f.P[:3, :3] @ T, T @ P0[:3, :3] @ T, atol=1e-15)
            np.testing.assert_array_equal(f.x, x0)     # bias, scale, velocity, accel bias
    assert checked > 500


def test_with_a_magnetometer_the_velocity_model_does_not_turn_the_heading():
    """Once the field has set the heading, the 6-axis step's velocity pseudo-measurement
    (zero mean velocity: true for a hand-held body, not for a vehicle) corrects the tilt
    but never the heading (its gain along the world vertical is zero); its covariance
    update stays consistent (Joseph form: symmetric, positive definite). Without a
    magnetometer the same update turns the heading, as it always did."""
    from ukf_orientation.core.filter import reference as ref

    rec, ms = _recording("drive", 20.0, seed=2, imu="consumer", rest=0.0)
    f = OrientationUKF(use_kernel=False)
    assert not f.flags[ref.FLAG_FIELD_HEADING]
    turned = []
    for i in range(len(rec.ts)):
        f.update(rec.ts[i], rec.accel[i], rec.gyro[i])
        f.update_mag(ms.ts[i], ms.mag[i])
        if i % 50 or f.at_rest or i < 100:
            continue
        assert f.flags[ref.FLAG_FIELD_HEADING]
        u = quat.rotate_inverse(f.q, [0.0, 0.0, 1.0])
        for field_heading in (True, False):
            P = f.P.copy()
            dx = ref._updates(f.q, f.x, P, f.mem.copy(), 0.01, rec.accel[i], rec.gyro[i],
                              False, True, f.params, field_heading)
            if field_heading:
                assert abs(u @ dx[0:3]) < 1e-15, u @ dx[0:3]
                assert np.linalg.norm(dx[0:3]) > 0.0          # the tilt is still corrected
                np.testing.assert_array_equal(P, P.T)
                assert np.linalg.eigvalsh(P).min() > 0.0
            else:
                turned.append(abs(u @ dx[0:3]))
    assert len(turned) > 20 and max(turned) > 1e-5, max(turned)
    f.reset()
    assert not f.flags[ref.FLAG_FIELD_HEADING]        # a reset: the next field sets it again


@needs_kernel
def test_a_lasting_disagreement_teaches_the_gyro_bias_about_the_vertical():
    """A vehicle started while already moving (no first rest), a clean field: the 6-axis
    part learns a wrong gyro bias about the vertical from its first tilt error and the
    vehicle's accelerations, the carried heading runs off the field and the heading check
    weakens the field as if disturbed. Once the disagreement has lasted (its 10 s mean
    beyond the check's tolerance) the field teaches that bias, and the heading stays
    bounded instead of running away (before: 48–87° over the last 20 s)."""
    rec, ms = _started_moving()
    q = estimate(rec.ts, rec.accel, rec.gyro, mag=ms.mag)
    err = _heading_error(q, rec.orientation)
    assert err[rec.ts > 70.0].max() < 35.0, err[rec.ts > 70.0].max()
    assert np.sqrt(np.mean(err[rec.ts > 10.0] ** 2)) < 25.0


# ---------------------------------------------------------------- disturbances
@needs_kernel
def test_a_disturbance_step_is_rejected_and_the_heading_recovers():
    """Steel near the path from 20 to 30 s (25 µT east, a step: 45° off in azimuth, the
    norm +12 %, the dip −9°): rejected, the gyro carries the heading, its σ grows; after
    it (once the memory of the disturbance has faded) the heading σ shrinks again and the
    heading stays right."""
    spec = MagSpec(disturbances=(Disturbance(20.0, 30.0, (25e-6, 0.0, 0.0)),))
    rec, ms = _recording("slow", 50.0, seed=5, spec=spec)
    q, cov, counters = estimate(rec.ts, rec.accel, rec.gyro, mag=ms.mag, covariance=True,
                                return_counters=True)
    err = _heading_error(q, rec.orientation)
    sd = _deg(np.sqrt(cov[:, 2, 2]))
    dist = (rec.ts > 20.0) & (rec.ts < 30.0)
    assert counters.mag.get("rejected", 0) > 0.8 * dist.sum(), counters.mag
    assert err[dist].max() < 3.0, err[dist].max()
    i19, i29, i49 = (np.searchsorted(rec.ts, t) for t in (19.9, 29.9, 49.9))
    i21 = np.searchsorted(rec.ts, 21.0)
    assert sd[i29] > sd[i21] > sd[i19], (sd[i19], sd[i21], sd[i29])
    # it keeps growing while the disturbance memory still weakens the field, then shrinks
    peak = sd[(rec.ts > 29.0) & (rec.ts < 45.0)].max()
    assert sd[i49] < 0.95 * peak, (peak, sd[i49])
    assert err[rec.ts > 30.0].max() < 3.0
    # the same stream believed blindly (no rejection): the heading goes far off
    blind = FilterParams(mag_norm_tolerance=10.0, mag_dip_tolerance=1.6,
                         mag_innovation_tolerance=100.0)
    qb = estimate(rec.ts, rec.accel, rec.gyro, params=blind, mag=ms.mag)
    assert _heading_error(qb, rec.orientation)[dist].max() > 10.0


@needs_kernel
def test_a_field_turned_without_changing_its_norm_or_dip_is_rejected():
    """A disturbance that only turns the field about the vertical by 40° for 10 s (norm
    and dip exactly the Earth's): the heading the gyro carried disagrees with it, the
    samples are rejected and the heading stays right; without the check it follows."""
    rec, ms = _recording("slow", 45.0, seed=11)
    turned = (rec.ts > 20.0) & (rec.ts < 30.0)
    field = np.tile(earth_field(), (rec.ts.size, 1))
    field[turned] = quat.rotate(quat.from_euler([0.0, 0.0, math.radians(40.0)]), field[turned])
    rng = np.random.default_rng(11)
    mag = quat.rotate_inverse(rec.orientation, field) + rng.normal(0, 1e-7, field.shape)
    q, counters = estimate(rec.ts, rec.accel, rec.gyro, mag=mag, return_counters=True)
    err = _heading_error(q, rec.orientation)
    assert counters.mag.get("rejected", 0) > 0.5 * turned.sum(), counters.mag
    assert err[rec.ts > 5.0].max() < 3.0, err[rec.ts > 5.0].max()
    blind = FilterParams(mag_innovation_tolerance=100.0)
    qb = estimate(rec.ts, rec.accel, rec.gyro, params=blind, mag=mag)
    assert _heading_error(qb, rec.orientation)[turned].max() > 10.0


@needs_kernel
def test_the_reference_follows_a_lasting_change_of_the_norm():
    """The field's norm 9 % higher from 15 s on (another part of the room; beyond the
    tolerance, within the rejection): the reference norm follows the samples used, so
    after a while the field corrects the heading at full weight instead of weakened for
    as long as the IMU stays there."""
    rec, ms = _recording("slow", 120.0, seed=12)
    gyro = rec.gyro + np.radians([0.1, -0.1, 0.3])        # a gyro bias to correct
    mag = ms.mag * np.where(rec.ts > 15.0, 1.09, 1.0)[:, None]
    f = OrientationUKF()
    codes: dict[str, int] = {}
    for i in range(rec.ts.size):
        f.update(rec.ts[i], rec.accel[i], gyro[i])
        r = f.update_mag(ms.ts[i], mag[i])
        if rec.ts[i] > 60.0:
            codes[r.value] = codes.get(r.value, 0) + 1
    norm, _ = f.mag_reference
    assert abs(norm / (1.09 * np.linalg.norm(earth_field())) - 1.0) < 0.01, norm
    assert codes.get("used", 0) > 0.9 * sum(codes.values()), codes
    q = estimate(rec.ts, rec.accel, gyro, mag=mag)
    err = _heading_error(q, rec.orientation)
    assert np.sqrt(np.mean(err[rec.ts > 60.0] ** 2)) < 1.0


def test_the_field_learnt_anew_after_a_lasting_change():
    """A field that stays different (a new place) longer than ``mag_relearn_time`` is
    learnt anew: norm and dip of the new field."""
    ts, a, g, m, q_true = _still_stream(n=4000)
    p = FilterParams(mag_relearn_time=5.0)
    f = OrientationUKF(p)
    new = quat.rotate_inverse(q_true, earth_field(35e-6, 45.0))
    for i in range(ts.size):
        f.update(ts[i], a[i], g[i])
        f.update_mag(ts[i], m[i] if ts[i] < 10.0 else new + (m[i] - m[0]))
    norm, dip = f.mag_reference
    assert abs(norm - 35e-6) < 1e-6 and abs(math.degrees(dip) - 45.0) < 1.5, (norm, dip)


# ---------------------------------------------------------------- hard iron
@needs_kernel
def test_hard_iron_is_learnt_on_a_rotation():
    """A rotation over all axes observes the hard iron: the sphere fit finds it (soft iron
    1 % off identity), and the heading is right with it."""
    h = np.array([20e-6, -15e-6, 8e-6])
    soft = ((1.01, 0.004, 0.0), (0.004, 0.995, -0.003), (0.0, -0.003, 1.0))
    spec = MagSpec(hard_iron=tuple(h), soft_iron=soft)
    rec, ms = _recording("slow", 60.0, seed=6, spec=spec)
    f = OrientationUKF()
    for i in range(len(rec.ts)):
        f.update(rec.ts[i], rec.accel[i], rec.gyro[i])
        f.update_mag(ms.ts[i], ms.mag[i])
    assert np.linalg.norm(f.mag_bias - h) < 1.5e-6, f.mag_bias
    q = estimate(rec.ts, rec.accel, rec.gyro, mag=ms.mag)
    err = _heading_error(q, rec.orientation)
    assert np.sqrt(np.mean(err[rec.ts > 50.0] ** 2)) < 1.5


@needs_kernel
def test_an_offset_that_explains_little_of_the_misfit_is_not_used():
    """A calibrated sensor whose field is not a sphere: its norm varies by 2 % over time
    (the room) and by 2 % with the direction in the body along x (what an offset of ~0.9
    µT would explain). The sphere fits within its residual bound, but the offset halves
    nothing: it is not used (a spurious offset would turn the heading by up to ~3°); the
    same reading with a real 5 µT offset added is fitted."""
    rec, ms = _recording("slow", 80.0, seed=13)
    b = np.linalg.norm(ms.mag, axis=1, keepdims=True)
    mag = ms.mag * (1.0 + 0.02 * np.sin(0.7 * rec.ts)[:, None] + 0.02 * ms.mag[:, :1] / b)
    f = OrientationUKF()
    for i in range(rec.ts.size):
        f.update(rec.ts[i], rec.accel[i], rec.gyro[i])
        f.update_mag(ms.ts[i], mag[i])
    np.testing.assert_array_equal(f.mag_bias, 0.0)
    h = np.array([5e-6, -3e-6, 2e-6])
    f = OrientationUKF()
    for i in range(rec.ts.size):
        f.update(rec.ts[i], rec.accel[i], rec.gyro[i])
        f.update_mag(ms.ts[i], mag[i] + h)
    assert np.linalg.norm(f.mag_bias - h) < 2.5e-6, f.mag_bias   # the x-term shifts it


def test_hard_iron_is_not_fitted_where_it_is_unobservable():
    """Turning about the vertical only leaves the offset along it unobservable: the fit
    is not used (the estimate stays 0)."""
    n, rate = 6000, 100.0
    ts = np.arange(n) / rate
    yaw = 2.0 * np.sin(2 * np.pi * 0.05 * ts) + 0.3 * ts
    q = quat.from_euler(np.stack([0 * ts, 0 * ts, yaw], -1))
    a = quat.rotate_inverse(q, np.array([0.0, 0.0, GRAVITY]))
    w = np.zeros((n, 3))
    w[:, 2] = np.gradient(yaw, ts)
    m = quat.rotate_inverse(q, earth_field()) + np.array([20e-6, -15e-6, 8e-6])
    f = OrientationUKF(use_kernel=False) if not kernel_available() else OrientationUKF()
    for i in range(n):
        f.update(ts[i], a[i], w[i])
        f.update_mag(ts[i], m[i])
    np.testing.assert_array_equal(f.mag_bias, 0.0)


# ---------------------------------------------------------------- no magnetometer: 6-D
def _six_axis_arrays():
    rec, _ = _recording("tapping", 12.0, seed=7, imu="consumer")
    return rec.ts, rec.accel, rec.gyro


def test_no_magnetometer_samples_change_nothing():
    """Samples that cannot be used (NaN, or far from every IMU stamp) leave the output
    the 6-axis one, bit for bit, and a filter never given one is the 6-axis stream."""
    ts, a, g = _six_axis_arrays()
    q6 = estimate(ts, a, g)
    q_nan = estimate(ts, a, g, mag=np.full((ts.size, 3), np.nan))
    assert q6.tobytes() == q_nan.tobytes()
    q_far = estimate(ts, a, g, mag=np.ones((3, 3)) * 1e-5, mag_ts=np.array([-5.0, -4.0, -3.0]))
    assert q6.tobytes() == q_far.tobytes()


@needs_kernel
def test_no_magnetometer_is_byte_identical_to_mains_filter(tmp_path, request):
    """``estimate`` without a magnetometer gives the bytes the filter of the commit before
    the magnetometer (dc0b946, main when this branch was made) gives on the same arrays
    with the same parameters (its defaults).

    That commit's package is extracted into pytest's cache directory
    (``.pytest_cache/d/``; ``tmp_path`` without the cache plugin) with its numba cache
    beside it: the first run compiles its kernel (20-30 s), later runs load it, as the
    package's own kernel is loaded from its ``__pycache__``. Numba recompiles whenever the
    source, numba's version or the CPU differ, so what runs is always that commit's
    filter compiled here."""
    base = "dc0b946"
    try:
        blob = subprocess.run(["git", "-C", str(ROOT), "archive", base, "ukf_orientation"],
                              check=True, capture_output=True, timeout=60).stdout
    except (OSError, subprocess.SubprocessError):
        pytest.skip(f"commit {base} is not in this clone's history")
    cache = getattr(request.config, "cache", None)
    keep = cache.mkdir(f"old-filter-{base}") if cache is not None else tmp_path
    with tarfile.open(fileobj=io.BytesIO(blob)) as tar:
        # the same path every run (numba's cache is keyed by the source file's path)
        tar.extractall(keep / "old", filter="data")
    ts, a, g = _six_axis_arrays()
    np.savez(tmp_path / "in.npz", ts=ts, a=a, g=g)
    # dc0b946's defaults (gyro_bias_walk was 2e-5 then), given explicitly to both
    code = ("import numpy as np, sys; from ukf_orientation.core.filter.ukf import estimate; "
            "from ukf_orientation.core.filter.params import FilterParams; "
            "d = np.load(sys.argv[1]); q, c = estimate(d['ts'], d['a'], d['g'], "
            "params=FilterParams(gyro_bias_walk=2e-5), covariance=True); "
            "np.save(sys.argv[2], q); np.save(sys.argv[3], c)")
    env = dict(os.environ, PYTHONPATH=str(keep / "old"), NUMBA_CACHE_DIR=str(keep / "numba"))
    subprocess.run([sys.executable, "-c", code, str(tmp_path / "in.npz"),
                    str(tmp_path / "q.npy"), str(tmp_path / "c.npy")], check=True, env=env,
                   timeout=600)
    q, c = estimate(ts, a, g, params=FilterParams(gyro_bias_walk=2e-5), covariance=True)
    assert np.load(tmp_path / "q.npy").tobytes() == q.tobytes()
    assert np.load(tmp_path / "c.npy").tobytes() == c.tobytes()


# ---------------------------------------------------------------- two implementations
@needs_kernel
def test_kernel_equals_reference_on_the_magnetometer_path():
    """The compiled loop and the numpy reference with ``update_mag``: the same numbers to
    1e-9 with a magnetometer at its own rate (50 Hz, stamps between the IMU's), hard iron,
    a disturbance and a rejection; the heading σ too. (The magnetometer step itself is one
    function for both paths; what differs is the 6-axis step under it.)"""
    traj = motion("slow", 25.0, seed=8)
    rec = sample_imu(traj, sensor("consumer"), seed=8)
    spec = MagSpec(hard_iron=(5e-6, -3e-6, 2e-6), rate_hz=50.0,
                   disturbances=(Disturbance(12.0, 15.0, (0.0, 20e-6, 10e-6), ramp=0.5),))
    ms = sample_mag(rec.ts, rec.orientation, spec, seed=8)
    mts = ms.ts + 0.003
    p = FilterParams(mag_bias_time=20.0)
    qk, ck, nk = estimate(rec.ts, rec.accel, rec.gyro, params=p, mag=ms.mag, mag_ts=mts,
                          covariance=True, return_counters=True)
    qr, cr, nr = estimate(rec.ts, rec.accel, rec.gyro, params=p, mag=ms.mag, mag_ts=mts,
                          covariance=True, return_counters=True, use_kernel=False)
    assert np.abs(qk - qr).max() < 1e-9
    assert np.abs(ck - cr).max() < 1e-9 * np.abs(cr).max()
    assert nk.mag == nr.mag
    assert nk.mag.get("rejected", 0) > 0 and nk.mag.get("used", 0) > 0


@needs_kernel
def test_kernel_equals_reference_where_the_field_teaches_the_bias():
    """The same on the vehicle started while moving, where a lasting disagreement lets the
    field teach the gyro bias about the vertical (the vector state changes). The kernel
    alone runs the first 30 s; the reference takes its whole state there (switch_backend,
    as the ukf node does when its kernel becomes ready) and both run on through the
    disagreement's last 10 s and the teaching (its first 30 s were 60 % of this test's
    time; kernel = reference on the magnetometer path from the start is the test above)."""
    from ukf_orientation.core.filter.kernel_loader import switch_backend

    rec, ms = _started_moving()
    fk = OrientationUKF(use_kernel=True)
    i0 = int(np.searchsorted(rec.ts, 30.0))
    for i in range(i0):
        fk.update(rec.ts[i], rec.accel[i], rec.gyro[i])
        fk.update_mag(ms.ts[i], ms.mag[i])
    fr = switch_backend(fk, use_kernel=False)
    taught = 0
    for i in range(i0, np.searchsorted(rec.ts, 50.0)):      # the field teaches from ~44 s
        for f in (fk, fr):
            f.update(rec.ts[i], rec.accel[i], rec.gyro[i])
        x0 = fk.x.copy()
        assert fk.update_mag(ms.ts[i], ms.mag[i]) == fr.update_mag(ms.ts[i], ms.mag[i])
        taught += not np.array_equal(fk.x, x0)
        assert np.abs(fk.q - fr.q).max() < 1e-9 and np.abs(fk.x - fr.x).max() < 1e-9, i
    assert taught > 100


# ---------------------------------------------------------------- parameters
@needs_kernel
def test_every_magnetometer_parameter_has_an_effect():
    """No dead magnetometer tunable, on a stream with hard iron, a disturbance and a
    lasting change of the field."""
    spec = MagSpec(hard_iron=(20e-6, -15e-6, 8e-6),
                   disturbances=(Disturbance(25.0, 28.0, (20e-6, 0.0, 0.0)),
                                 Disturbance(34.0, 60.0, (0.0, 0.0, 8e-6))))
    rec, ms = _recording("slow", 60.0, seed=9, spec=spec)
    mts = ms.ts - 0.02                 # 20 ms before the IMU sample they are used at
    base = FilterParams(mag_relearn_time=10.0, mag_bias_time=20.0)
    q0 = estimate(rec.ts, rec.accel, rec.gyro, params=base, mag=ms.mag, mag_ts=mts)
    from ukf_orientation.core.filter.params import PARAMETER_SPECS

    for name in MAG_PARAMETERS:
        _, lo, hi, _, _ = PARAMETER_SPECS[name]
        v = getattr(base, name)
        tries = [min(hi, max(lo, t)) for t in (v * 3.0, v / 3.0, lo, 0.5 * (lo + hi))]
        if name == "max_mag_bias":
            tries = [5e-6]
        assert any(np.abs(estimate(rec.ts, rec.accel, rec.gyro,
                                   params=replace(base, **{name: t}), mag=ms.mag,
                                   mag_ts=mts)
                          - q0).max() > 1e-12 for t in tries if t != v), name


def test_the_simulated_magnetometer_is_deterministic_and_in_tesla():
    traj = motion("slow", 6.0, seed=1)
    rec = sample_imu(traj, sensor("consumer"), seed=1)
    spec = MagSpec(hard_iron=(1e-6, 0.0, 0.0),
                   disturbances=(Disturbance(2.0, 3.0, (0.0, 0.0, 30e-6), frame="body"),))
    a = sample_mag(rec.ts, rec.orientation, spec, seed=3)
    b = sample_mag(rec.ts, rec.orientation, spec, seed=3)
    c = sample_mag(rec.ts, rec.orientation, spec, seed=4)
    assert a.mag.tobytes() == b.mag.tobytes() and a.mag.tobytes() != c.mag.tobytes()
    quiet = ~a.disturbed
    norms = np.linalg.norm(a.mag[quiet] - spec.hard_iron, axis=1)
    assert np.all(np.abs(norms - 50e-6) < 2e-6)
    assert a.disturbed.sum() == int(((rec.ts >= 2.0) & (rec.ts < 3.0)).sum())
    b0 = earth_field(50e-6, 60.0, 10.0)
    assert math.isclose(math.degrees(math.atan2(b0[0], b0[1])), 10.0)
    assert math.isclose(math.degrees(math.atan2(-b0[2], math.hypot(b0[0], b0[1]))), 60.0)
