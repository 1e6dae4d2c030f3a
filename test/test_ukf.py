"""The orientation UKF: synthetic truth, the quaternion mean, kernel = reference, stream
robustness, bias and scale against simulated truth, rate independence, covariance honesty,
peers and baselines computed here (simulated and real data)."""
import math
from dataclasses import replace

import numpy as np
import pytest

from ukf_orientation.core import quaternion as quat
from ukf_orientation.core.data.calibration import GRAVITY, Calibration
from ukf_orientation.core.data.evaluation import attitude_nees, evaluate, tilt_angle
from ukf_orientation.core.sim.motions import motion
from ukf_orientation.core.sim.sensors import (SENSORS, filter_params_for, gyro_bias_drift,
                                              sample_imu, sensor)
from ukf_orientation.core.filter.ukf import OrientationUKF, StepResult, estimate, kernel_available
from ukf_orientation.core.filter.params import FilterParamError, FilterParams

BACKENDS = [pytest.param(False, id="reference")]
if kernel_available():
    BACKENDS.append(pytest.param(True, id="kernel"))
needs_kernel = pytest.mark.skipif(not kernel_available(), reason="numba not installed")


def simulate(rate_fn, q0, seconds=10.0, dt=0.01, accel_noise=0.0, gyro_noise=0.0, seed=0,
             point=False):
    """Truth for a body turning with body rate ``rate_fn(t)``; no linear acceleration.
    Sample k covers the step that ends at it: the gyro reads its (constant) rate, the
    accelerometer the mean specific force over the step (``point``: its value at the
    stamp)."""
    rng = np.random.default_rng(seed)
    n = int(round(seconds / dt))
    ts = np.arange(n) * dt
    q = np.asarray(q0, dtype=float)
    sub = (np.arange(16) + 0.5) / 16
    qs, acc, gyr = [], [], []
    for t in ts:
        w = np.asarray(rate_fn(t), dtype=float)
        if t > 0:
            q_prev = q
            q = quat.normalize(quat.multiply(q, quat.from_rotvec(w * dt)))
            if point:
                f = quat.rotate_inverse(q, [0.0, 0.0, GRAVITY])
            else:
                qq = quat.multiply(q_prev, quat.from_rotvec(np.outer(sub, w * dt)))
                f = quat.rotate_inverse(qq, [0.0, 0.0, GRAVITY]).mean(axis=0)
        else:
            f = quat.rotate_inverse(q, [0.0, 0.0, GRAVITY])
        qs.append(q)
        acc.append(f + rng.normal(0, accel_noise, 3))
        gyr.append(w + rng.normal(0, gyro_noise, 3))
    return ts, np.array(qs), np.array(acc), np.array(gyr)


def incl_rms(q, q_true):
    return float(np.degrees(np.sqrt(np.mean(tilt_angle(q, q_true) ** 2))))


@pytest.mark.parametrize("use_kernel", BACKENDS)
@pytest.mark.parametrize("rpy_deg", [(0, 0, 0), (30, 0, 0), (0, -45, 0), (20, 35, 0), (170, 10, 0)])
def test_static_tilt_is_recovered(use_kernel, rpy_deg):
    q_true = quat.from_euler(np.radians(rpy_deg))
    f = OrientationUKF(use_kernel=use_kernel)
    a = quat.rotate_inverse(q_true, [0.0, 0.0, GRAVITY])
    for i in range(300):
        f.update(i * 0.01, a, np.zeros(3))
    # Heading is unobservable; the filter starts at zero yaw, so compare in full.
    assert math.degrees(quat.angle_between(f.q, q_true)) < 0.05
    assert abs(float(f.q @ f.q) - 1.0) < 1e-9
    assert f.at_rest                                     # 3 s still: the detector says so


@pytest.mark.parametrize("use_kernel", BACKENDS)
@pytest.mark.parametrize("axis", [(0, 0, 1), (1, 0, 0), (0, 1, 0), (1, 1, 1)])
def test_constant_spin(use_kernel, axis):
    w = 1.5 * np.asarray(axis, float) / np.linalg.norm(axis)
    ts, qs, acc, gyr = simulate(lambda t: w, quat.identity(), seconds=6.0)
    # A gyro known to be unbiased: the integration itself (coning, mean) is exact.
    q = estimate(ts, acc, gyr, None, FilterParams(initial_gyro_bias_std=1e-4), use_kernel=use_kernel)
    err = np.degrees(quat.angle_between(q, qs))
    assert err.max() < 0.05, err.max()
    # At the defaults (a bias of up to ~2 °/s possible) the transform's second-order mean
    # shift in a fast spin costs a little, and stays small.
    err = np.degrees(quat.angle_between(estimate(ts, acc, gyr, use_kernel=use_kernel), qs))
    assert err.max() < 0.3, err.max()


@pytest.mark.parametrize("use_kernel", BACKENDS)
def test_point_samples_need_accel_timing_one(use_kernel):
    """A sensor that samples the accelerometer at the stamp: with ``accel_timing`` 1 a
    fast spin about a horizontal axis is exact; treated as an averaging sensor the
    half-sample shift reads as a tilt."""
    w = np.array([2.0, 0.0, 0.0])
    ts, qs, acc, gyr = simulate(lambda t: w, quat.identity(), seconds=6.0, point=True)
    err_point = np.degrees(quat.angle_between(
        estimate(ts, acc, gyr, params=FilterParams(accel_timing=1.0), use_kernel=use_kernel), qs))
    err_mean = np.degrees(quat.angle_between(
        estimate(ts, acc, gyr, use_kernel=use_kernel), qs))
    assert err_point.max() < 0.05 < err_mean.max()


@pytest.mark.parametrize("use_kernel", BACKENDS)
def test_noisy_wobble_with_gyro_bias_and_scale_error(use_kernel):
    def rate(t):
        return np.array([1.2 * math.sin(2 * t), 0.9 * math.cos(1.3 * t), 0.6 * math.sin(0.7 * t)])

    ts, qs, acc, gyr = simulate(rate, quat.from_euler([0.2, -0.1, 0.0]), seconds=40.0,
                                accel_noise=0.05, gyro_noise=0.005, seed=3)
    bias = np.array([0.01, -0.008, 0.004])
    scale = np.array([0.03, -0.02, 0.015])          # gyro = ω / (1 − s) + b
    q = estimate(ts, acc, gyr / (1 - scale) + bias,
                 params=FilterParams(gyro_scale_std=0.03), use_kernel=use_kernel)
    tilt = np.degrees(tilt_angle(q, qs))
    # After convergence the tilt error stays well under a degree.
    assert np.sqrt(np.mean(tilt[1000:] ** 2)) < 1.0
    # Without the filter, the same biased gyro drifts far.
    q_int = [qs[0]]
    for i in range(1, len(ts)):
        q_int.append(quat.normalize(quat.multiply(
            q_int[-1], quat.from_rotvec((gyr[i] / (1 - scale) + bias) * 0.01))))
    drift = np.degrees(quat.angle_between(np.array(q_int), qs))
    assert drift[-1] > 10.0


def test_quaternion_mean_is_the_intrinsic_mean():
    """Kraft's iterative mean (reference.quaternion_mean; the kernel is held equal to the
    reference below) of a wide, lopsided spread of attitudes: the rotation vectors from
    the mean to the points average to zero — which the normalised arithmetic mean of the
    quaternions misses by ~1° here — and flipping the sign of some points changes nothing."""
    from ukf_orientation.core.filter import reference as ref

    rng = np.random.default_rng(3)
    center = quat.from_euler([0.4, -0.3, 1.0])
    offsets = rng.normal(0.0, 0.5, (18, 3)) + [0.3, 0.0, 0.0] * (np.arange(18) % 3 == 0)[:, None]
    qs = quat.multiply(center, quat.from_rotvec(offsets))

    def residual(m):
        return float(np.linalg.norm(quat.to_rotvec(quat.multiply(quat.conjugate(m), qs))
                                    .mean(axis=0)))

    exact = ref.quaternion_mean(qs, center, 50)
    assert residual(exact) < 1e-9
    assert residual(ref.quaternion_mean(qs, center, FilterParams().mean_iterations)) < 1e-5
    plain = quat.normalize(qs.mean(axis=0))
    assert residual(plain) > 1e-2 and math.degrees(quat.angle_between(plain, exact)) > 0.5
    flipped = qs * np.where(np.arange(18) % 2, -1.0, 1.0)[:, None]
    assert quat.angle_between(ref.quaternion_mean(flipped, center, 50), exact) < 1e-9


# ---- the kernel is the reference ---------------------------------------------------------
def _stream(kind: str, seed: int = 0):
    """Synthetic streams that exercise every branch: rest, fast rotation with translation,
    a gap, a missing gyro, a missing accelerometer, repeated and non-finite samples."""
    rng = np.random.default_rng(seed)
    name = {"rest": "rests", "fast": "fast", "translation": "translation"}.get(kind, "slow")
    r = sample_imu(motion(name, 12.0, seed=seed), sensor("consumer", 100.0), seed=seed)
    ts, a, g = r.ts.copy(), r.accel.copy(), r.gyro.copy()
    gv = np.ones(len(ts), bool)
    av = np.ones(len(ts), bool)
    if kind == "gaps":
        ts[600:] += 0.7                       # a gap longer than max_dt
        ts[300] = ts[299]                     # a repeated stamp
        a[400] = np.nan                       # a non-finite sample
    if kind == "missing":
        gv[500:650] = False                   # the gyro frozen for 1.5 s
        g[500:650] = 0.15
        av[800:820] = False                   # accelerometer missing
    if kind == "no-gyro":
        gv[400:] = False                      # the gyro gone for good, its values NaN
        g[400:] = np.nan
        gv[200:203] = False                   # ... and a few single samples before
        g[200:203] = np.nan
        av[600:610] = False                   # both missing for a while
        a[600:610] = np.nan
    del rng
    return ts, a, g, gv, av


@needs_kernel
@pytest.mark.parametrize("kind", ["rest", "fast", "translation", "gaps", "missing", "no-gyro"])
@pytest.mark.parametrize("gravity", [0.0, 0.02], ids=["velocity", "with-gravity-update"])
def test_kernel_equals_reference_on_synthetic_streams(kind, gravity):
    """The first 9 s of each stream (the last event is at 8.2 s): the numpy reference's
    every branch and line that its whole 12 s run (coverage.py, branch mode) reaches, at
    three quarters of the reference's time, this file's largest share."""
    ts, a, g, gv, av = (x[:900] for x in _stream(kind))
    p = FilterParams(gravity_direction_noise=gravity)
    q_k, c_k, n_k = estimate(ts, a, g, gv, p, accel_valid=av, use_kernel=True,
                             covariance=True, return_counters=True)
    q_r, c_r, n_r = estimate(ts, a, g, gv, p, accel_valid=av, use_kernel=False,
                             covariance=True, return_counters=True)
    assert np.abs(q_k - q_r).max() < 1e-9
    assert np.abs(c_k - c_r).max() < 1e-12
    assert n_k == n_r


@needs_kernel
def test_kernel_equals_reference_on_real_data(data_root):
    from ukf_orientation.core.data.datasets import get_set
    from ukf_orientation.core.filter.profiles import profile_params

    imu = get_set(data_root, 4).imu()  # has the frozen-gyro fault
    cal = Calibration.from_rest(imu.counts, imu.ts)
    a, g, frozen = cal.apply(imu.counts)
    p = profile_params("ese650")
    sl = slice(0, 2000)
    q_k = estimate(imu.ts[sl], a[sl], g[sl], ~frozen[sl], p, use_kernel=True)
    q_r = estimate(imu.ts[sl], a[sl], g[sl], ~frozen[sl], p, use_kernel=False)
    assert np.abs(q_k - q_r).max() < 1e-9


def _damage(f, kind):
    """Damage the state of ``f`` from outside, as a bad bit or a bug elsewhere might."""
    if kind == "nan":
        f.P[4, 4] = np.nan
    elif kind == "inf-state":
        f.x[1] = np.inf
    elif kind == "asymmetric":
        f.P[2, 9] += 1e-3
    elif kind == "negative":
        f.P[11, 11] = -1.0
    elif kind == "indefinite-attitude":      # symmetric, positive diagonal, not definite
        c = 3.0 * math.sqrt(f.P[0, 0] * f.P[1, 1])
        f.P[0, 1] = f.P[1, 0] = c
    elif kind == "indefinite-velocity":      # the same outside the prediction's sub-state
        c = 3.0 * math.sqrt(f.P[9, 9] * f.P[13, 13])
        f.P[9, 13] = f.P[13, 9] = c
    elif kind == "huge":
        f.P[7, 7] = 1e7
    else:
        raise ValueError(kind)


DAMAGES = ["nan", "inf-state", "asymmetric", "negative", "indefinite-attitude",
           "indefinite-velocity", "huge"]


@needs_kernel
def test_kernel_equals_reference_through_damaged_states():
    """The same stream through both back-ends, sample by sample, with the state damaged
    from outside every 150 samples (each kind of damage the health guard knows): the same
    results, resets, states and covariances throughout."""
    ts, a, g, gv, av = _stream("fast", seed=1)
    fk, fr = OrientationUKF(use_kernel=True), OrientationUKF(use_kernel=False)
    damage_at = {150 * (k + 1): kind for k, kind in enumerate(DAMAGES)}
    resets = 0
    for i in range(len(ts)):
        if i in damage_at:
            for f in (fk, fr):
                _damage(f, damage_at[i])
        rk = fk.update(ts[i], a[i], g[i], gv[i], av[i])
        rr = fr.update(ts[i], a[i], g[i], gv[i], av[i])
        assert rk is rr, (i, rk, rr)
        resets += rk is StepResult.RESET
        assert np.abs(fk.q - fr.q).max() < 1e-9, i
        assert np.abs(fk.P - fr.P).max() < 1e-12, i
        assert np.abs(fk.x - fr.x).max() < 1e-9, i
    assert resets == len(DAMAGES) and fk.counters == fr.counters


@pytest.mark.parametrize("use_kernel", BACKENDS)
def test_a_damaged_state_resets_instead_of_publishing(use_kernel):
    f = OrientationUKF(use_kernel=use_kernel)
    up = np.array([0.0, 0.0, GRAVITY])
    for i in range(20):
        f.update(i * 0.01, up, np.zeros(3))
    for damage in ("nan", "asymmetric", "negative"):
        if damage == "nan":
            f.P[4, 4] = np.nan
        elif damage == "asymmetric":
            f.P[2, 9] += 1e-3
        else:
            f.P[11, 11] = -1.0
        assert f.update(f.stamp + 0.01, up, np.zeros(3)) is StepResult.RESET, damage
        assert np.isfinite(f.P).all() and np.all(np.linalg.eigvalsh(f.P) > 0)
    assert f.counters.resets == 3


# ---- the stream ------------------------------------------------------------------------
@pytest.mark.parametrize("use_kernel", BACKENDS)
def test_stream_rejects_bad_samples_and_counts_them(use_kernel):
    f = OrientationUKF(use_kernel=use_kernel)
    up = np.array([0.0, 0.0, GRAVITY])
    assert f.update(0.0, up, np.zeros(3)) is StepResult.INITIALIZED
    assert f.update(0.01, up, np.zeros(3)) is StepResult.UPDATED
    q_before = f.q.copy()
    assert f.update(0.02, [np.nan, 0, 9.8], np.zeros(3)) is StepResult.REJECTED_NONFINITE
    assert f.update(0.02, up, [0, np.inf, 0]) is StepResult.REJECTED_NONFINITE
    assert f.update(float("nan"), up, np.zeros(3)) is StepResult.REJECTED_NONFINITE
    assert f.update(0.01, up, np.zeros(3)) is StepResult.REJECTED_DT     # repeated
    assert f.update(0.005, up, np.zeros(3)) is StepResult.REJECTED_DT    # backwards
    np.testing.assert_array_equal(f.q, q_before)
    assert f.update(60.0, up, np.zeros(3)) is StepResult.GAP             # a minute later
    # Missing values are ignored (NaN allowed when flagged invalid).
    assert f.update(60.01, up, [np.nan] * 3, gyro_valid=False) is StepResult.UPDATED
    assert f.update(60.02, [np.nan] * 3, np.zeros(3), accel_valid=False) is StepResult.UPDATED
    c = f.counters
    assert (c.rejected_nonfinite, c.rejected_dt, c.gaps, c.gyro_missing, c.accel_missing) == \
        (3, 2, 1, 1, 1)
    assert c.updates == 4


@pytest.mark.parametrize("use_kernel", BACKENDS)
def test_gap_inflates_covariance_but_keeps_it_healthy(use_kernel):
    f = OrientationUKF(use_kernel=use_kernel)
    up = np.array([0.0, 0.0, GRAVITY])
    for i in range(200):
        f.update(i * 0.01, up, np.zeros(3))
    p_before = f.P.copy()
    f.update(2.0 + 30.0, up, np.zeros(3), gyro_valid=True)
    assert f.P[2, 2] > p_before[2, 2]                     # attitude uncertain after a gap
    assert np.all(np.linalg.eigvalsh(f.P) > 0)
    np.testing.assert_allclose(f.P, f.P.T, atol=1e-15)


@pytest.mark.parametrize("use_kernel", BACKENDS)
def test_frozen_gyro_is_not_integrated(use_kernel):
    """A gyro stuck at a fake rate must not turn the estimate while flagged missing."""
    f = OrientationUKF(use_kernel=use_kernel)
    up = np.array([0.0, 0.0, GRAVITY])
    for i in range(100):
        f.update(i * 0.01, up, np.zeros(3))
    q0 = f.q.copy()
    fake = np.array([0.15, 0.15, 0.2])  # what a frozen gyro reads (≈ 9–12 °/s)
    for i in range(100, 300):
        f.update(i * 0.01, up, fake, gyro_valid=False)
    assert math.degrees(quat.angle_between(f.q, q0)) < 0.5
    f2 = OrientationUKF(use_kernel=use_kernel)
    for i in range(300):
        f2.update(i * 0.01, up, fake if i >= 100 else np.zeros(3))
    assert math.degrees(quat.angle_between(f2.q, q0)) > 5.0


def test_orientation_covariance_is_world_frame_and_heading_grows_while_unobservable():
    f = OrientationUKF(FilterParams(rest_min_time=0.0))      # no rest: bias stays unknown
    q_true = quat.from_euler([0.3, 0.4, 0.0])
    a = quat.rotate_inverse(q_true, [0.0, 0.0, GRAVITY])
    sd = []
    for i in range(1000):
        f.update(i * 0.01, a, np.zeros(3))
        if i % 100 == 99:
            sd.append(math.sqrt(f.orientation_covariance()[2, 2]))
    C = f.orientation_covariance()
    assert np.all(np.linalg.eigvalsh(C) > 0)
    assert C[2, 2] == pytest.approx(max(np.diag(C)))         # heading: the least certain
    assert all(b > a_ for a_, b in zip(sd, sd[1:]))          # ... and it keeps growing
    # beyond the internal cap of the sigma-point spread: what is published stays honest
    assert sd[-1] > f.params.max_heading_std * 0.99 or sd[-1] > 5 * sd[0]


# ---- bias, scale and covariance against simulated truth -------------------------------
@needs_kernel
@pytest.mark.parametrize("bias_dps", [1.0, -1.0])
def test_gyro_bias_converges_at_the_first_rest_and_at_later_ones(bias_dps):
    spec = replace(sensor("calibrated", 100.0), gyro_bias_std=0.0, gyro_bias_walk=0.0)
    r = sample_imu(motion("rests", 40.0, seed=4), spec, seed=4)
    true_bias = np.radians([bias_dps, -0.7 * bias_dps, 0.5 * bias_dps])
    f = OrientationUKF()
    est, rest = [], []
    for i in range(len(r)):
        f.update(r.ts[i], r.accel[i], r.gyro[i] + true_bias)
        est.append(f.gyro_bias)
        rest.append(f.at_rest)
    est, rest = np.array(est), np.array(rest)
    err = np.degrees(np.linalg.norm(est - true_bias, axis=1))
    first = np.argmax(r.ts > r.ts[0] + 3.0)          # the initial rest is 3 s
    assert err[first] < 0.05, err[first]             # within seconds of the start
    assert rest[first:].sum() > 100                  # a later rest is detected too
    assert np.median(err[first:]) < 0.1


@needs_kernel
def test_a_gyro_bias_that_drifts_after_the_start_is_followed():
    """A consumer gyro whose bias moves by 1 °/s over a minute after the first 30 s (a
    MEMS part warming up; no sensor model of the simulator drifts like this): the tilt
    stays within ~2° at the defaults (the bias walk of 2e-5 that was the default until
    this test: 4.3° RMS and 8.4° at worst here; 5.2 / 11.6 with the velocity spread of
    that time too, ``velocity_persistent_max`` 1000)."""
    r = sample_imu(motion("rests", 90.0, seed=1, rest=3.0), sensor("consumer"), seed=1)
    gyro = r.gyro + gyro_bias_drift(r.ts, 1.0, start=30.0, ramp=60.0)
    err = np.degrees(tilt_angle(estimate(r.ts, r.accel, gyro), r.orientation))[r.ts >= 30.0]
    assert np.sqrt(np.mean(err ** 2)) < 2.0, np.sqrt(np.mean(err ** 2))
    assert err.max() < 4.0, err.max()


@needs_kernel
def test_scale_error_is_learned_in_fast_rotation_and_bounded():
    spec = replace(sensor("calibrated", 286.0), gyro_scale_offset=(0.04, -0.03, 0.02),
                   gyro_scale_std=0.0)
    r = sample_imu(motion("fast", 60.0, seed=2), spec, seed=2)
    p = FilterParams(gyro_scale_std=0.05)
    f = OrientationUKF(p)
    for i in range(len(r)):
        f.update(r.ts[i], r.accel[i], r.gyro[i])
    s_true = 1.0 - 1.0 / (1.0 + r.gyro_scale)          # gyro = (1 + s_sim) ω
    assert np.abs(f.gyro_scale_error - s_true).max() < 0.01, (f.gyro_scale_error, s_true)
    # A stream that tries to push the scale far: it stays within its bound.
    g = OrientationUKF(FilterParams(gyro_scale_std=0.05, max_gyro_scale_error=0.08))
    for i in range(len(r)):
        g.update(r.ts[i], r.accel[i], 1.5 * r.gyro[i])
    assert np.abs(g.gyro_scale_error).max() <= 0.08 + 1e-12


@needs_kernel
def test_covariance_is_honest_when_the_parameters_describe_the_sensor():
    """Normalised estimation error squared of the attitude, averaged over motions."""
    spec = sensor("consumer", 100.0)
    nees = []
    for name in ("slow", "rests", "vibration"):
        r = sample_imu(motion(name, 30.0, seed=5), spec, seed=5)
        q, C = estimate(r.ts, r.accel, r.gyro, None, filter_params_for(spec), covariance=True)
        # attitude_nees is what benchmarks/bench_sim.py reports (heading aligned at t = 0)
        nees.append(attitude_nees(q, C, r.orientation)[r.ts > 1.0].mean() / 3)
    # NEES / 3 of an honest covariance has mean 1 (χ² with 3 DoF over 3). The samples of
    # one run are strongly correlated (the error changes over seconds, not samples), so
    # the band for the mean of three 30 s runs is wide: a factor of 2 either way. A
    # covariance 10× too large (or too small) in variance falls outside it.
    assert 0.5 <= np.mean(nees) <= 2.0, nees


@needs_kernel
def test_same_accuracy_at_50_100_286_and_1000_hz():
    """Continuous-time tuning: the same defaults on the same motion at four rates."""
    tr = motion("slow", 30.0, seed=3)
    errs = []
    for rate in (50.0, 100.0, 286.0, 1000.0):
        r = sample_imu(tr, sensor("calibrated", rate), seed=3)
        errs.append(incl_rms(estimate(r.ts, r.accel, r.gyro), r.orientation))
    assert max(errs) <= 1.1 * min(errs), errs


@needs_kernel
@pytest.mark.parametrize("model", sorted(SENSORS))
def test_no_divergence_on_any_motion(model):
    from ukf_orientation.core.sim.motions import MOTIONS
    from ukf_orientation.core.filter.profiles import profile_params

    p = profile_params("ese650") if model == "ese650" else FilterParams()
    for name in MOTIONS:
        r = sample_imu(motion(name, 20.0, seed=1), sensor(model), seed=1)
        assert incl_rms(estimate(r.ts, r.accel, r.gyro, None, p), r.orientation) < 10.0, name


@needs_kernel
@pytest.mark.parametrize("model", ["consumer", "calibrated"])
def test_beats_vqf_and_gyro_integration_on_simulated_imus(model, repo_root):
    """The peer comparison of benchmarks/bench_sim.py in small, computed here: every motion
    class, 20 s, seed 4 (held out from the defaults' tuning), 100 Hz. VQF runs through the
    benchmark's own adapter at its best of three ``tauAcc`` on these very runs (which
    favours it); plain gyro integration is the floor any filter must clear."""
    pytest.importorskip("vqf")
    import sys

    sys.path.insert(0, str(repo_root / "benchmarks"))
    try:
        import peers
    finally:
        sys.path.remove(str(repo_root / "benchmarks"))
    from ukf_orientation.core.filter.ukf import initial_attitude
    from ukf_orientation.core.sim.motions import MOTIONS

    ours, gyro, vqf = [], [], {tau: [] for tau in (1.0, 3.0, 8.0)}
    for name in MOTIONS:
        r = sample_imu(motion(name, 20.0, seed=4), sensor(model, 100.0), seed=4)
        q0 = initial_attitude(r.accel[0])
        ours.append(incl_rms(estimate(r.ts, r.accel, r.gyro), r.orientation))
        gyro.append(incl_rms(peers.run_gyro(r.ts, r.accel, r.gyro, q0), r.orientation))
        for tau, errs in vqf.items():
            errs.append(incl_rms(peers.run_vqf(r.ts, r.accel, r.gyro, q0, tauAcc=tau),
                                 r.orientation))
    best_vqf = min(np.mean(v) for v in vqf.values())
    assert np.mean(ours) < best_vqf < np.mean(gyro), (np.mean(ours), best_vqf, np.mean(gyro))


# ---- parameters ------------------------------------------------------------------------
def test_params_validate_ranges():
    with pytest.raises(FilterParamError, match="velocity_std"):
        FilterParams(velocity_std=-1.0)
    with pytest.raises(FilterParamError, match="max_dt"):
        FilterParams(max_dt=float("nan"))
    with pytest.raises(FilterParamError, match="max_gyro_scale_error"):
        FilterParams(gyro_scale_std=0.2, max_gyro_scale_error=0.1)
    assert FilterParams().as_dict()["gyro_noise_density"] > 0


def test_mean_iterations_must_be_whole():
    with pytest.raises(FilterParamError, match="whole number"):
        FilterParams(mean_iterations=2.5)
    assert FilterParams(mean_iterations=3.0).mean_iterations == 3


def test_params_for_takes_scale_uncertainty_from_calibration(tmp_path):
    from ukf_orientation.core.filter.ukf import params_for

    base = FilterParams()
    assert params_for(base, Calibration.datasheet()) is base
    cal = Calibration(gyro_scale_std=0.004, source="factory (test)")
    assert params_for(base, cal).gyro_scale_std == 0.004
    cal.save(tmp_path / "c.yaml")
    assert Calibration.load(tmp_path / "c.yaml").gyro_scale_std == 0.004


def test_with_params_keeps_the_state():
    f = OrientationUKF()
    a = quat.rotate_inverse(quat.from_euler([0.2, 0.1, 0.0]), [0.0, 0.0, GRAVITY])
    for i in range(50):
        f.update(i * 0.01, a, np.array([0.0, 0.0, 0.3]))
    g = f.with_params(FilterParams(velocity_std=0.2))
    assert g.params.velocity_std == 0.2 and g.stamp == f.stamp
    np.testing.assert_array_equal(g.q, f.q)
    np.testing.assert_array_equal(g.P, f.P)
    assert g.update(0.5, a, np.zeros(3)) is StepResult.UPDATED   # continues, no re-init


# ---- real data: accuracy regression (never timing) -------------------------------------
def test_real_data_datasheet_accuracy_beats_vqf(data_root):
    """Sets 1–6, datasheet calibration, the ESE650 profile; VQF (tuned on nothing, its
    defaults) runs here on the same data as the yardstick."""
    vqf = pytest.importorskip("vqf")
    from ukf_orientation.core.data.datasets import find_sets
    from ukf_orientation.core.filter.profiles import profile_params
    from ukf_orientation.core.filter.ukf import initial_attitude  # noqa: F401 (same start)

    p = profile_params("ese650")
    ours, peer = [], []
    for s in find_sets(data_root, with_vicon=True):
        imu, vic = s.imu(), s.vicon()
        cal = Calibration.from_rest(imu.counts, imu.ts)
        a, g, frozen = cal.apply(imu.counts)
        m, _ = evaluate(imu.ts, estimate(imu.ts, a, g, ~frozen, p), vic.ts, vic.quats)
        assert m.tilt < 3.5, (s.number, m)
        ours.append((m.total, m.tilt))
        gp = np.where(frozen[:, None], 0.0, g)
        v = vqf.VQF(float(np.median(np.diff(imu.ts))))
        qv = v.updateBatch(np.ascontiguousarray(gp), np.ascontiguousarray(a))["quat6D"]
        mv, _ = evaluate(imu.ts, qv, vic.ts, vic.quats)
        peer.append((mv.total, mv.tilt))
    ours, peer = np.array(ours), np.array(peer)
    assert len(ours) == 6
    assert ours[:, 0].mean() < peer[:, 0].mean() and ours[:, 1].mean() < peer[:, 1].mean(), \
        (ours.mean(axis=0), peer.mean(axis=0))


@needs_kernel
def test_every_parameter_has_an_effect():
    """No dead tunable: changing any one parameter (within its range) changes the output
    on a stream that exercises every path — rest, motion, a gap, a missing gyro, the
    direct gravity update for the parameters that only act there."""
    from ukf_orientation.core.filter.params import PARAMETER_SPECS

    ts, a, g, gv, av = _stream("missing")
    ts = ts.copy()
    ts[700:] += 0.5                                          # a gap beyond max_dt
    base = FilterParams(gravity_direction_noise=0.02)
    q0 = estimate(ts, a, g, gv, base, accel_valid=av)
    # still attitude, sliding back and forth (0.8 m/s²): only the accelerometer test of
    # the rest detector can tell this from rest
    tt = np.arange(1000) * 0.01
    q_s = quat.from_euler([0.1, -0.2, 0.0])
    lin = np.stack([0.8 * np.sin(2 * np.pi * 0.5 * tt), 0 * tt, 0 * tt], -1) * (tt > 3)[:, None]
    a_s = quat.rotate_inverse(q_s, lin + [0.0, 0.0, GRAVITY])
    a_v = quat.rotate_inverse(q_s, 2.5 * lin + [0.0, 0.0, GRAVITY])

    def changes(name, p):
        if name == "rest_accel_threshold":
            return np.abs(estimate(tt, a_s, np.zeros((1000, 3)), None, p)
                          - estimate(tt, a_s, np.zeros((1000, 3)), None, base)).max() > 1e-12
        if name in ("velocity_adapt_time", "velocity_persistent_max"):
            # sliding at 0.6 m/s: above the floor, and its running mean off zero
            return np.abs(estimate(tt, a_v, np.zeros((1000, 3)), None, p)
                          - estimate(tt, a_v, np.zeros((1000, 3)), None, base)).max() > 1e-12
        if name == "max_gyro_scale_error":              # fast, a gyro 10 % off: it binds
            tf, af, gf, _, _ = _stream("fast")
            return np.abs(estimate(tf, af, 1.1 * gf, None, p)
                          - estimate(tf, af, 1.1 * gf, None, base)).max() > 1e-12
        return np.abs(estimate(ts, a, g, gv, p, accel_valid=av) - q0).max() > 1e-12

    from ukf_orientation.core.filter.params import CAMERA_PARAMETERS, MAG_PARAMETERS

    for name, (default, lo, hi, _, _) in PARAMETER_SPECS.items():
        # act on magnetometer samples / camera rotations only: test_mag_filter.py,
        # test_camera_fusion.py
        if name in MAG_PARAMETERS or name in CAMERA_PARAMETERS:
            continue
        v = getattr(base, name)
        if name == "mean_iterations":
            tries = [1]
        elif name == "max_gyro_scale_error":
            tries = [base.gyro_scale_std]                # far below the 10 % error: it binds
        else:
            tries = [min(hi, max(lo, x)) for x in (v * 3.0, v / 3.0, 0.1 * (hi - lo) + lo,
                                                   10.0 * lo)]
        assert any(changes(name, replace(base, **{name: t})) for t in tries if t != v), name


def test_warm_up_leaves_the_filter_untouched():
    """The node calls warm_up() before it subscribes (the kernel's first call took seconds
    while other processes started, and a launch stopped the node after 1 sample)."""
    from ukf_orientation.core.filter.ukf import OrientationUKF

    a = OrientationUKF()
    a.warm_up()
    b = OrientationUKF()
    for f in (a, b):
        for k in range(50):
            f.update(0.01 * k, (0.1, 0.2, 9.8), (0.01, -0.02, 0.3))
    np.testing.assert_array_equal(a.q, b.q)
    np.testing.assert_array_equal(a.P, b.P)
    assert a.counters == b.counters
