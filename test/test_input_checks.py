"""UnitsCheck (core, no ROS): g / mg accelerometers and deg/s gyros are noticed, SI ones
are not."""
import math

import numpy as np
import pytest

from ukf_orientation.core.filter.input_checks import UnitsCheck


def feed(check, accel, gyro, n=150):
    out = []
    for _ in range(n):
        out += check.observe(accel, gyro)
    return out


@pytest.mark.parametrize("scale,fragment", [(1 / 9.80665, "in g?"), (1000 / 9.80665, "in mg?")])
def test_an_accelerometer_in_g_or_mg_is_said_once(scale, fragment):
    out = feed(UnitsCheck(), np.array([0.1, -0.2, 9.80665]) * scale, (0.0, 0.0, 0.01))
    assert len(out) == 1 and fragment in out[0]


def test_a_gyro_in_degrees_is_said_once():
    spin = (0.0, 0.0, math.degrees(1.0) * 40)      # 40 rad/s written as deg/s
    out = feed(UnitsCheck(), (0.0, 0.0, 9.81), spin)
    assert len(out) == 1 and "deg/s" in out[0]


def test_si_units_are_quiet_and_the_check_ends():
    rng = np.random.default_rng(0)
    c = UnitsCheck(window=100)
    out = []
    for _ in range(300):
        out += c.observe(np.array([0.0, 0.0, 9.81]) + rng.normal(0, 2, 3),
                         rng.normal(0, 3, 3))           # shaking, up to ~10 rad/s
    assert out == [] and c.done


def slow_motion(duration=40.0, sensor_name="consumer", seed=1):
    """A hand-held tilting motion slow enough that its gyro, written in deg/s, stays under
    the 35 rad/s bound (peak about 22 °/s)."""
    from ukf_orientation.core import quaternion as quat
    from ukf_orientation.core.sim.sensors import sample_imu, sensor
    from ukf_orientation.core.sim.simulate import Trajectory

    def rpy(t):
        return np.stack([0.3 * np.sin(2 * np.pi * 0.15 * t),
                         0.25 * np.sin(2 * np.pi * 0.11 * t + 1.0),
                         0.4 * np.sin(2 * np.pi * 0.07 * t)], -1)

    return sample_imu(Trajectory(lambda t: quat.from_euler(rpy(t)), duration),
                      sensor(sensor_name, 100.0), seed=seed)


def test_a_gyro_in_deg_s_is_noticed_on_ordinary_motion():
    """The 35 rad/s bound alone missed deg/s on ordinary motion (peak 28.6): the gyro
    integrated against the accelerometer's tilt tells the unit from the data."""
    from ukf_orientation.core.filter.input_checks import MAX_PLAUSIBLE_RATE, check_stream

    rec = slow_motion()
    in_deg = np.degrees(rec.gyro)
    assert np.linalg.norm(in_deg, axis=1).max() < MAX_PLAUSIBLE_RATE
    out = check_stream(rec.ts, rec.accel, in_deg)
    assert len(out) == 1 and "deg/s" in out[0], out
    # Sample by sample, as the node feeds it: the same sentence, once.
    c, said = UnitsCheck(), []
    for t, a, g in zip(rec.ts, rec.accel, in_deg):
        said += c.observe(a, g, True, True, float(t))
    assert said == out and c.gyro_unit == "deg/s"
    assert check_stream(rec.ts, rec.accel, rec.gyro) == []
    out = check_stream(rec.ts, rec.accel / 9.80665, rec.gyro)
    assert len(out) == 1 and "in g?" in out[0], out


@pytest.mark.parametrize("name", ["slow", "fast", "translation", "tapping", "vibration",
                                  "rests", "drive"])
def test_si_gyros_are_never_taken_for_deg_s(name):
    """Every motion class of the simulator, in rad/s: quiet; the same in deg/s: said
    (with the 35 rad/s bound out of the way, the data alone)."""
    import ukf_orientation.core.filter.input_checks as ic
    from ukf_orientation.core.sim.motions import motion
    from ukf_orientation.core.sim.sensors import sample_imu, sensor

    rec = sample_imu(motion(name, 30.0, seed=1), sensor("consumer"), seed=1)
    assert ic.check_stream(rec.ts, rec.accel, rec.gyro) == []
    bound, ic.MAX_PLAUSIBLE_RATE = ic.MAX_PLAUSIBLE_RATE, 1e9
    try:
        out = ic.check_stream(rec.ts, rec.accel, np.degrees(rec.gyro))
    finally:
        ic.MAX_PLAUSIBLE_RATE = bound
    assert len(out) == 1 and "turns the gravity direction" in out[0], out
