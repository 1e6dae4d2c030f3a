"""Filter health over long runs and the health guard (docs/reliability.md).

The hour-long soak is ``benchmarks/soak.py`` (not a test); here the same code runs for two
simulated minutes through ``OrientationUKF`` and for half a minute through player → ukf
node in one process, with health checks every 200 samples. The guard is tested by damaging
the state from outside: every kind of broken covariance gives a RESET (counted), the filter
re-initialises from that sample and the ukf node logs it.
"""
from __future__ import annotations

import importlib.util
import math

import numpy as np
import pytest
from rclpy.parameter import Parameter

from ros_helpers import ros  # noqa: F401 (a fixture)
from ukf_orientation.core.data.calibration import GRAVITY
from ukf_orientation.core.filter.ukf import OrientationUKF, StepResult, healthy, initial_attitude

_spec = importlib.util.spec_from_file_location(
    "soak", __import__("pathlib").Path(__file__).resolve().parents[1] / "benchmarks" / "soak.py")
soak = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(soak)

BACKENDS = [True, False]


def test_two_simulated_minutes_stay_healthy():
    r = soak.soak_core(minutes=2.0, check_every=200, marks=(1, 2))
    assert r["samples"] > 11_900
    assert r["health_checks"] >= r["samples"] // 200
    assert r["health_failures"] == 0 and r["resets"] == 0
    c = r["counters"]
    assert c["updates"] == r["samples"] - 1
    assert c["rejected_dt"] == c["rejected_nonfinite"] == c["gaps"] == 0
    assert r["min_eigenvalue"] > 0 and r["max_eigenvalue"] < 1.0
    assert r["max_unit_error"] < 1e-9
    assert set(r["rss_mb"]) == {"1", "2"}


def test_half_a_minute_through_player_and_ukf_node(tmp_path):
    r = soak.soak_nodes(minutes=0.5, check_every=200, marks=(), workdir=tmp_path, timeout=60)
    c = r["counters"]
    assert r["published_by_player"] == r["samples"] == c["received"] == c["published"]
    assert r["health_failures"] == 0 and r["resets"] == 0 and r["health_checks"] >= 14
    assert c["time_jump_resets"] == 0 and c["rejected_dt"] == 0


def test_healthy_checks_symmetry_definiteness_and_unit_quaternion():
    f = OrientationUKF()
    q, x, P = f.q.copy(), f.x.copy(), f.P.copy()
    assert healthy(q, x, P)
    bad = P.copy()
    bad[0, 5] = 1e-4                                    # asymmetric
    assert not healthy(q, x, bad)
    bad = P.copy()
    bad[0, 1] = bad[1, 0] = 1.0                         # positive diagonal, indefinite
    assert not healthy(q, x, bad) and healthy(q, x, bad, definite=False)
    assert not healthy(2 * q, x, P)
    x2 = x.copy()
    x2[4] = math.inf
    assert not healthy(q, x2, P)


def _damage(kind, f):
    P = f.P
    if kind == "nan":
        P[3, 4] = P[4, 3] = math.nan
    elif kind == "inf":
        P[0, 0] = math.inf
    elif kind == "negative variance":
        P[1, 1] = -1.0
    elif kind == "indefinite":
        P[0, 1] = P[1, 0] = 1.0
    elif kind == "huge":
        P[6, 6] = 1e12
    elif kind == "asymmetric":
        P[0, 5] += 1e-3
    elif kind == "zero":
        P[:] = 0.0
    elif kind == "quaternion nan":
        f.q[0] = math.nan
    elif kind == "state inf":
        f.x[2] = math.inf
    else:
        raise AssertionError(kind)


KINDS = ["nan", "inf", "negative variance", "indefinite", "huge", "asymmetric", "zero",
         "quaternion nan", "state inf"]


@pytest.mark.parametrize("use_kernel", BACKENDS)
@pytest.mark.parametrize("kind", KINDS)
def test_guard_resets_a_damaged_filter(use_kernel, kind):
    f = OrientationUKF(use_kernel=use_kernel)
    for i in range(30):
        f.update(100.0 + 0.01 * i, (0.0, 0.0, GRAVITY), (0.2, 0.0, 0.0))
    _damage(kind, f)
    a = np.array([1.0, -2.0, GRAVITY])
    with np.errstate(all="ignore"):
        res = f.update(100.30, a, (0.1, 0.0, 0.0))
    assert res is StepResult.RESET
    assert f.counters.resets == 1
    # Re-initialised from that sample: its gravity direction, zero yaw, the initial P
    # (that of a new filter started from the same sample).
    np.testing.assert_allclose(f.q, initial_attitude(a), atol=1e-12)
    fresh = OrientationUKF(use_kernel=use_kernel)
    fresh.update(100.30, a, (0.1, 0.0, 0.0))
    np.testing.assert_allclose(f.P, fresh.P, rtol=0, atol=1e-15)
    assert f.stamp == 100.30 and healthy(f.q, f.x, f.P)
    assert f.update(100.31, a, (0.0, 0.0, 0.0)) is StepResult.UPDATED
    assert healthy(f.q, f.x, f.P)


def test_ukf_node_logs_the_reset(ros, capfd):
    from ukf_orientation.conversions.imu import diagonal_covariance, imu_message
    from ukf_orientation.conversions.stamp import seconds_to_nanoseconds
    from ukf_orientation.nodes._common import qos_profile
    from ukf_orientation.nodes.ukf_node import UkfNode
    from sensor_msgs.msg import Imu
    from geometry_msgs.msg import QuaternionStamped

    cov = diagonal_covariance([1e-4] * 3)
    node = ros.add(UkfNode, parameter_overrides=[Parameter("warn_period", value=0.0)])
    src = ros.node("src")
    pub = src.create_publisher(Imu, "imu/data_raw", qos_profile(0))
    out = []
    src.create_subscription(QuaternionStamped, "orientation", out.append, qos_profile(0))
    assert ros.spin_until(lambda: pub.get_subscription_count() and
                          node._pub_orientation.get_subscription_count())

    def send(t):
        n = node.received
        pub.publish(imu_message(seconds_to_nanoseconds(t), "imu_link", (0.0, 0.0, GRAVITY),
                                (0.0, 0.0, 0.0), accel_cov=cov, gyro_cov=cov))
        assert ros.spin_until(lambda: node.received > n, 5.0)

    for i in range(5):
        send(1000.0 + 0.01 * i)
    node.ukf.P[2, 2] = math.nan
    send(1000.05)
    send(1000.06)
    assert ros.spin_until(lambda: len(out) == 7, 5.0)
    c = node.counters()
    assert c["resets"] == 1 and c["published"] == 7 and c["updates"] == 5
    assert all(np.isfinite([o.quaternion.w, o.quaternion.x]).all() for o in out)
    text = capfd.readouterr()
    lines = [ln for ln in (text.out + text.err).splitlines() if "unhealthy" in ln]
    assert len(lines) == 1 and "WARN" in lines[0] and "re-initialised" in lines[0], lines
