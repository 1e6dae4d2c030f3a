"""The orientation UKF: synthetic truth, kernel = reference, stream robustness, real data."""
import math

import numpy as np
import pytest

from ukf_orientation.core import quaternion as quat
from ukf_orientation.core.calibration import GRAVITY, Calibration
from ukf_orientation.core.evaluation import evaluate
from ukf_orientation.core.ukf import OrientationUKF, StepResult, estimate, kernel_available
from ukf_orientation.core.ukf_params import FilterParamError, FilterParams

BACKENDS = [pytest.param(False, id="reference")]
if kernel_available():
    BACKENDS.append(pytest.param(True, id="kernel"))


def simulate(rate_fn, q0, seconds=10.0, dt=0.01, accel_noise=0.0, gyro_noise=0.0, seed=0):
    """Truth for a body turning with body rate ``rate_fn(t)``; no linear acceleration."""
    rng = np.random.default_rng(seed)
    n = int(round(seconds / dt))
    ts = np.arange(n) * dt
    q = np.asarray(q0, dtype=float)
    qs, acc, gyr = [], [], []
    for t in ts:
        w = np.asarray(rate_fn(t), dtype=float)
        qs.append(q)
        acc.append(quat.rotate_inverse(q, [0.0, 0.0, GRAVITY]) + rng.normal(0, accel_noise, 3))
        gyr.append(w + rng.normal(0, gyro_noise, 3))
        q = quat.normalize(quat.multiply(q, quat.from_rotvec(w * dt)))
    return ts, np.array(qs), np.array(acc), np.array(gyr)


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


@pytest.mark.parametrize("use_kernel", BACKENDS)
@pytest.mark.parametrize("axis", [(0, 0, 1), (1, 0, 0), (0, 1, 0), (1, 1, 1)])
def test_constant_spin(use_kernel, axis):
    w = 1.5 * np.asarray(axis, float) / np.linalg.norm(axis)
    ts, qs, acc, gyr = simulate(lambda t: w, quat.identity(), seconds=6.0)
    q = estimate(ts, acc, gyr, use_kernel=use_kernel)
    err = np.degrees(quat.angle_between(q, qs))
    assert err.max() < 1.0, err.max()


@pytest.mark.parametrize("use_kernel", BACKENDS)
def test_noisy_wobble_with_gyro_bias_and_scale_error(use_kernel):
    def rate(t):
        return np.array([1.2 * math.sin(2 * t), 0.9 * math.cos(1.3 * t), 0.6 * math.sin(0.7 * t)])

    ts, qs, acc, gyr = simulate(rate, quat.from_euler([0.2, -0.1, 0.0]), seconds=40.0,
                                accel_noise=0.05, gyro_noise=0.005, seed=3)
    bias = np.array([0.01, -0.008, 0.004])
    scale = np.array([0.05, -0.03, 0.02])
    q = estimate(ts, acc, (1 + scale) * gyr + bias, use_kernel=use_kernel)
    tilt = np.degrees(np.arccos(np.clip(np.sum(
        quat.rotate_inverse(q, [0, 0, 1.0]) * quat.rotate_inverse(qs, [0, 0, 1.0]), -1), -1, 1)))
    # After convergence the tilt error stays well under a degree.
    assert np.sqrt(np.mean(tilt[1000:] ** 2)) < 1.0
    # Without the filter, the same biased gyro drifts far.
    q_int = [qs[0]]
    for i in range(1, len(ts)):
        q_int.append(quat.normalize(quat.multiply(
            q_int[-1], quat.from_rotvec(((1 + scale) * gyr[i - 1] + bias) * 0.01))))
    drift = np.degrees(quat.angle_between(np.array(q_int), qs))
    assert drift[-1] > 10.0


def test_kernel_equals_reference_on_real_data(data_root):
    if not kernel_available():
        pytest.skip("numba not installed")
    from ukf_orientation.core.datasets import get_set

    imu = get_set(data_root, 4).imu()  # has the frozen-gyro fault
    cal = Calibration.from_rest(imu.counts, imu.ts)
    a, g, frozen = cal.apply(imu.counts)
    ts = imu.ts.copy()
    ts[1500] = ts[1499]          # a repeated stamp
    ts[2500:] += 0.7             # a gap
    sl = slice(0, 3000)
    q_k = estimate(ts[sl], a[sl], g[sl], ~frozen[sl], use_kernel=True)
    q_r = estimate(ts[sl], a[sl], g[sl], ~frozen[sl], use_kernel=False)
    assert np.abs(q_k - q_r).max() < 1e-9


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
    # Missing gyro values are ignored (NaN allowed when flagged invalid).
    assert f.update(60.01, up, [np.nan] * 3, gyro_valid=False) is StepResult.UPDATED
    c = f.counters
    assert (c.rejected_nonfinite, c.rejected_dt, c.gaps, c.gyro_missing) == (3, 2, 1, 1)
    assert c.updates == 3


@pytest.mark.parametrize("use_kernel", BACKENDS)
def test_gap_inflates_covariance_but_keeps_it_healthy(use_kernel):
    f = OrientationUKF(use_kernel=use_kernel)
    up = np.array([0.0, 0.0, GRAVITY])
    for i in range(200):
        f.update(i * 0.01, up, np.zeros(3))
    p_before = f.P.copy()
    f.update(2.0 + 30.0, up, np.zeros(3), gyro_valid=True)
    assert np.trace(f.P[3:6, 3:6]) >= np.trace(p_before[3:6, 3:6])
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


def test_orientation_covariance_is_world_frame_spd():
    f = OrientationUKF()
    q_true = quat.from_euler([0.3, 0.4, 0.0])
    a = quat.rotate_inverse(q_true, [0.0, 0.0, GRAVITY])
    for i in range(500):
        f.update(i * 0.01, a, np.zeros(3))
    C = f.orientation_covariance()
    assert C.shape == (3, 3)
    assert np.all(np.linalg.eigvalsh(C) > 0)
    # Heading (world z) is the least certain direction: capped, not collapsed.
    assert C[2, 2] == pytest.approx(max(np.diag(C)))
    assert math.sqrt(C[2, 2]) <= f.params.max_heading_std * 1.0001


def test_params_validate_ranges():
    with pytest.raises(FilterParamError, match="accel_noise"):
        FilterParams(accel_noise=-1.0)
    with pytest.raises(FilterParamError, match="max_dt"):
        FilterParams(max_dt=float("nan"))
    assert FilterParams().as_dict()["gyro_noise"] > 0


# ---- real data: accuracy regression (never timing) -------------------------------------
#: The best peer on these sets (same calibration): mean total 6.67°, tilt 1.97°.
PEER_TOTAL, PEER_TILT = 6.67, 1.97


def test_real_data_datasheet_accuracy_beats_peers(data_root):
    from ukf_orientation.core.datasets import find_sets

    totals, tilts = [], []
    for s in find_sets(data_root, with_vicon=True):
        imu, vic = s.imu(), s.vicon()
        cal = Calibration.from_rest(imu.counts, imu.ts)
        a, g, frozen = cal.apply(imu.counts)
        q = estimate(imu.ts, a, g, ~frozen)
        m, _ = evaluate(imu.ts, q, vic.ts, vic.quats)
        assert m.tilt < 3.0, (s.number, m)
        totals.append(m.total)
        tilts.append(m.tilt)
    assert len(totals) == 6
    assert np.mean(totals) < PEER_TOTAL - 0.5, totals
    assert np.mean(tilts) < PEER_TILT - 0.15, tilts


def test_mean_iterations_must_be_whole():
    with pytest.raises(FilterParamError, match="whole number"):
        FilterParams(mean_iterations=2.5)
    assert FilterParams(mean_iterations=3.0).mean_iterations == 3


def test_params_for_takes_scale_uncertainty_from_calibration(tmp_path):
    from ukf_orientation.core.ukf import params_for

    base = FilterParams()
    assert params_for(base, Calibration.datasheet()) is base
    cal = Calibration(gyro_scale_std=0.004, source="factory (test)")
    assert params_for(base, cal).initial_scale_std == 0.004
    cal.save(tmp_path / "c.yaml")
    assert Calibration.load(tmp_path / "c.yaml").gyro_scale_std == 0.004


def test_with_params_keeps_the_state():
    f = OrientationUKF()
    a = quat.rotate_inverse(quat.from_euler([0.2, 0.1, 0.0]), [0.0, 0.0, GRAVITY])
    for i in range(50):
        f.update(i * 0.01, a, np.array([0.0, 0.0, 0.3]))
    g = f.with_params(FilterParams(accel_noise=0.3))
    assert g.params.accel_noise == 0.3 and g.stamp == f.stamp
    np.testing.assert_array_equal(g.q, f.q)
    np.testing.assert_array_equal(g.P, f.P)
    assert g.update(0.5, a, np.zeros(3)) is StepResult.UPDATED   # continues, no re-init
