"""The SI sensor models (core/sim/sensors.py) beyond what the filter tests use: the local
gravity of a simulated place and the BROAD-like ``aktos`` model. No rclpy."""
from dataclasses import replace

import numpy as np
import pytest

from ukf_orientation.core import quaternion as quat
from ukf_orientation.core.data.broad import BERLIN_GRAVITY
from ukf_orientation.core.data.calibration import GRAVITY
from ukf_orientation.core.sim.sensors import SENSORS, SensorError, sample_imu, sensor
from ukf_orientation.core.sim.simulate import Trajectory

#: Level and still for 30 s.
STILL = Trajectory(lambda t: quat.identity(np.shape(t)), 30.0)


def _ideal(spec):
    return replace(spec, gyro_noise_density=0.0, gyro_bias_std=0.0, gyro_bias_walk=0.0,
                   gyro_resolution=0.0, accel_noise_density=0.0, accel_bias_std=0.0,
                   accel_bias_walk=0.0, accel_resolution=0.0, accel_scale_std=0.0,
                   gyro_bias_instability=0.0, accel_bias_instability=0.0,
                   gyro_misalignment_std=0.0, accel_misalignment_std=0.0)


def test_sample_imu_reads_the_local_gravity_at_rest():
    spec = _ideal(sensor("aktos"))
    assert np.allclose(sample_imu(STILL, spec).accel, [0.0, 0.0, GRAVITY], atol=1e-9)
    berlin = sample_imu(STILL, spec, gravity=BERLIN_GRAVITY)
    assert np.allclose(berlin.accel, [0.0, 0.0, BERLIN_GRAVITY], atol=1e-9)
    assert np.allclose(berlin.force_true, [0.0, 0.0, BERLIN_GRAVITY], atol=1e-9)
    for bad in (0.0, -9.8, float("nan")):
        with pytest.raises(SensorError, match="gravity must be > 0"):
            sample_imu(STILL, spec, gravity=bad)


def test_aktos_is_broad_like():
    """BROAD's myon aktos-t: 285.714 Hz evenly spaced, its output steps, white noise near
    its Allan deviation at rest (real_vs_sim: gyro ~1e-4 rad/s/√Hz, accelerometer
    2.5–4.1e-3 m/s²/√Hz), ±16 g."""
    spec = sensor("aktos")
    assert "aktos" in SENSORS and spec.rate_hz == pytest.approx(285.714)
    rec = sample_imu(STILL, spec, seed=3)
    assert np.allclose(np.diff(rec.ts), 1.0 / 285.714, rtol=0, atol=1e-12)
    for x, step in ((rec.gyro, np.radians(2000.0) / 32768), (rec.accel, 0.4e-3 * GRAVITY)):
        k = x / step                                   # whole numbers of output steps
        assert np.abs(k - np.round(k)).max() < 1e-6
        assert np.diff(np.unique(x[:, 0])).min() == pytest.approx(step, rel=1e-6)
    # per-sample spread of the white noise over 0.1 s (the bias hardly moves there)
    d = rec.gyro.reshape(-1, 3)[: 285 * 28]
    g_sd = np.std(np.diff(d, axis=0), axis=0) / np.sqrt(2.0)
    assert np.allclose(g_sd, 1.0e-4 * np.sqrt(285.714), rtol=0.15)
    a_sd = np.std(np.diff(rec.accel, axis=0), axis=0) / np.sqrt(2.0)
    assert np.all((a_sd > 2.4e-3 * np.sqrt(285.714)) & (a_sd < 4.3e-3 * np.sqrt(285.714)))
    assert spec.accel_range == pytest.approx(16 * GRAVITY)
