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
