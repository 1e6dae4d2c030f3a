"""The parts of the filter's model that real IMUs asked for (issue 18), each on synthetic
data built to show its effect, each compared with the same filter without that part (so
the test fails if the part stops working):

* the rate-proportional attitude noise (``gyro_rate_noise``): a gyro whose axes are 0.5 %
  out of square, turned fast — the filter that knows its error grows with the rate is more
  accurate and its covariance stays honest; without it the covariance claims too much;
* the velocity spread that follows the body's speed (``velocity_adapt_time``): a vehicle
  cruising at metres per second is not read as a tilt;
* ...but not the velocity a tilt error builds (``velocity_persistent_max``): a filter
  started in a vehicle that is already moving (its first tilt 13–24° off) recovers
  instead of letting the widened spread hold the error;
* the gyro-scale state without a random walk: where the scale cannot be observed (a
  level body turning about the vertical only) it keeps its prior — neither a variance
  that grows nor an estimate that moves — in the generic defaults and in the ESE650
  profile.
"""
from __future__ import annotations

import numpy as np
import pytest

from ukf_orientation.core import quaternion as quat
from ukf_orientation.core.data.evaluation import tilt_angle
from ukf_orientation.core.filter.params import FilterParams
from ukf_orientation.core.filter.profiles import profile_params
from ukf_orientation.core.filter.ukf import OrientationUKF, estimate
from ukf_orientation.core.sim.motions import motion
from ukf_orientation.core.sim.sensors import sample_imu, sensor

SEEDS = (1, 2, 3)


def _tilt_rms(q, q_true) -> float:
    return float(np.degrees(np.sqrt(np.mean(tilt_angle(q, q_true) ** 2))))


def _inclination_nees(q, cov, q_true) -> np.ndarray:
    """NEES / 2 of the inclination (the world x, y part of the error rotation vector
    against the x, y block of the published covariance), per sample."""
    e = quat.to_rotvec(quat.multiply(q_true, quat.conjugate(q)))[:, :2]
    return np.einsum("ni,nij,nj->n", e, np.linalg.inv(cov[:, :2, :2]), e) / 2.0


def test_rate_proportional_noise_keeps_a_misaligned_gyro_honest():
    tilt = {True: [], False: []}
    nees = {True: [], False: []}
    for seed in SEEDS:
        rec = sample_imu(motion("fast", 30.0, seed=seed), sensor("calibrated"), seed=seed)
        rng = np.random.default_rng(seed)
        misaligned = np.eye(3) + rng.normal(0.0, 0.005, (3, 3)) * (1.0 - np.eye(3))
        gyro = rec.gyro @ misaligned.T
        for on in (True, False):
            params = FilterParams() if on else FilterParams(gyro_rate_noise=0.0)
            q, cov = estimate(rec.ts, rec.accel, gyro, params=params, covariance=True)
            tilt[on].append(_tilt_rms(q, rec.orientation))
            nees[on].append(float(_inclination_nees(q, cov, rec.orientation)[
                len(q) // 4:].mean()))
    assert np.mean(tilt[True]) < 0.93 * np.mean(tilt[False]), tilt
    assert max(nees[True]) < 1.5, nees
    assert max(nees[False]) > 2.0, nees       # what the part is for


def test_velocity_spread_follows_a_cruising_vehicle():
    err = {True: [], False: []}
    for seed in SEEDS:
        rec = sample_imu(motion("drive", 40.0, seed=seed), sensor("calibrated"), seed=seed)
        for on in (True, False):
            params = FilterParams() if on else FilterParams(velocity_adapt_time=0.0)
            err[on].append(_tilt_rms(estimate(rec.ts, rec.accel, rec.gyro, params=params),
                                     rec.orientation))
    assert np.mean(err[True]) < 0.9 * np.mean(err[False]), err


def test_a_filter_started_in_a_moving_vehicle_recovers_its_tilt():
    """The first accelerometer sample of a vehicle pulling away sets a tilt 13–24° off;
    the velocity that error builds holds its direction. Counted in full in the spread
    (``velocity_persistent_max`` 1000: the adaptation before it), it loosens the
    constraint that would correct the error, and the tilt ran away to 40°."""
    err = {True: [], False: []}
    for name in ("consumer", "calibrated"):
        for seed in SEEDS:
            rec = sample_imu(motion("drive", 60.0, seed=seed, rest=0.0), sensor(name),
                             seed=seed)
            late = rec.ts >= 30.0
            for on in (True, False):
                params = FilterParams() if on else FilterParams(velocity_persistent_max=1e3)
                q = estimate(rec.ts, rec.accel, rec.gyro, params=params)
                err[on].append(_tilt_rms(q[late], rec.orientation[late]))
    assert max(err[True]) < 6.0, err
    assert np.mean(err[True]) < 3.0, err
    assert np.mean(err[True]) < 0.3 * np.mean(err[False]), err


def _yaw_only(duration: float = 60.0, rate_hz: float = 100.0, scale_error: float = 0.02):
    """A level body turning about the vertical (±120 °/s, 0.2 Hz) with a gyro whose z axis
    reads ``scale_error`` too much: the z scale cannot be observed (gravity never moves in
    the body)."""
    ts = np.arange(0.0, duration, 1.0 / rate_hz)
    wz = np.radians(120.0) * np.sin(2.0 * np.pi * 0.2 * ts)
    gyro = np.zeros((ts.size, 3))
    gyro[:, 2] = (1.0 + scale_error) * wz
    accel = np.tile([0.0, 0.0, 9.80665], (ts.size, 1))
    return ts, accel, gyro


@pytest.mark.parametrize("profile", [None, "ese650"])
def test_gyro_scale_holds_its_prior_where_it_cannot_be_observed(profile):
    params = profile_params(profile) if profile else FilterParams()
    f = OrientationUKF(params)
    ts, accel, gyro = _yaw_only()
    for t, a, g in zip(ts, accel, gyro):
        f.update(t, a, g)
    prior = params.gyro_scale_std ** 2
    # the z scale: no information, so neither the variance nor the estimate moves
    assert f.P[8, 8] <= prior * (1.0 + 1e-9)
    assert f.P[8, 8] >= 0.98 * prior
    assert abs(f.gyro_scale_error[2]) < 0.05 * params.gyro_scale_std


def test_the_boards_scales_hold_the_heading_over_the_simulated_boards_sweeps(tmp_path):
    """Issue 29: the simulated ESE650-like board (its gyro scales −8.2 / −5.2 / +3.5 % off
    the datasheet's, as the real board's) doing the recordings' yaw sweeps at several
    elevations for 150 s, estimated with the `ese650` profile as `estimate` does: from the
    board's calibration (config/ese650_calibration.yaml, fitted on the real sets 1–6) the
    error is that of the simulation's own true calibration (what is left is the gyro
    bias's, which no scale removes); from the datasheet's it is half again larger, the
    heading growing sweep after sweep."""
    from ukf_orientation.commands._common import calibration_for
    from ukf_orientation.core.data.calibration import Calibration
    from ukf_orientation.core.data.calibration_files import load_named_calibration
    from ukf_orientation.core.data.datasets import get_set
    from ukf_orientation.core.data.evaluation import evaluate
    from ukf_orientation.core.filter.ukf import params_for
    from ukf_orientation.core.sim.simulate import SimulationConfig, simulate, write_set

    write_set(tmp_path, 5, simulate(SimulationConfig(duration=150.0, seed=5, camera=False)))
    ds = get_set(tmp_path, 5)
    imu, vicon = ds.imu(), ds.vicon()
    cals = {"true": Calibration.load(tmp_path / "truth" / "calib5.yaml"),
            "board": load_named_calibration("ese650_calibration.yaml"), "datasheet": None}
    total = {}
    for name, base in cals.items():
        cal = (calibration_for(imu, base, "gyro") if base is not None
               else Calibration.from_rest(imu.counts, imu.ts))
        a, g, frozen = cal.apply(imu.counts)
        q = estimate(imu.ts, a, g, ~frozen, params_for(profile_params("ese650"), cal))
        total[name] = evaluate(imu.ts, q, vicon.ts, vicon.quats)[0].total
    assert total["board"] <= 1.1 * total["true"], total
    assert total["datasheet"] >= 1.5 * total["board"], total
