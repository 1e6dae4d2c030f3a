"""The ukf node with real rclpy nodes and DDS, in-process executors, a fresh Context each.

Covers: outputs per input (orientation + imu/data with covariance), stamps, the frozen-gyro
convention, time robustness (NaN, repeated stamp, gap, a jump back resets), parameters
(``--ros-args -p``, ``--params-file``, remapping, validated changes at run time) and the
console script's error path.
"""
from __future__ import annotations

import math
import time

import numpy as np
import pytest
import rclpy
import rclpy.context
from geometry_msgs.msg import QuaternionStamped
from rclpy.parameter import Parameter
from sensor_msgs.msg import Imu

from ros_helpers import (  # noqa: F401 (ros: a fixture)
    RosTest, ros, spin_until, stamp_s, unique_namespace)
from ukf_orientation.conversions.imu import diagonal_covariance, imu_message, quaternion_from_msg
from ukf_orientation.conversions.stamp import seconds_to_nanoseconds
from ukf_orientation.core import quaternion as quat
from ukf_orientation.core.data.calibration import GRAVITY
from ukf_orientation.core.filter.ukf import OrientationUKF
from ukf_orientation.core.filter.params import PARAMETER_SPECS
from ukf_orientation.nodes._common import qos_profile
from ukf_orientation.nodes.ukf_node import NODE_PARAMETERS, UkfNode
from ukf_orientation.nodes.ukf_node import main as ukf_main

T0 = 1_700_000_000.0
COV = diagonal_covariance([1e-4] * 3)
UP = np.array([0.0, 0.0, GRAVITY])


def imu(t, accel=UP, gyro=(0.0, 0.0, 0.0), valid=True):
    return imu_message(seconds_to_nanoseconds(t), "imu_link", accel, gyro, accel_cov=COV,
                       gyro_cov=COV, gyro_valid=valid)


class Harness:
    """A ukf node plus a source on ``imu/data_raw`` and sinks on its outputs."""

    def __init__(self, ros, ukf: UkfNode, in_topic="imu/data_raw", out_prefix=""):
        self.ukf = ukf
        self.node = ros.node("test_harness")
        self.pub = self.node.create_publisher(Imu, in_topic, qos_profile(0))
        self.orientation: list[QuaternionStamped] = []
        self.imu_out: list[Imu] = []
        s1 = self.node.create_subscription(QuaternionStamped, out_prefix + "orientation",
                                           self.orientation.append, qos_profile(0))
        s2 = self.node.create_subscription(Imu, out_prefix + "imu/data", self.imu_out.append,
                                           qos_profile(0))
        self.ex = ros.executor
        assert spin_until(self.ex, lambda: self.pub.get_subscription_count() > 0
                          and s1.get_publisher_count() > 0 and s2.get_publisher_count() > 0
                          and ukf._pub_imu.get_subscription_count() > 0
                          and ukf._pub_orientation.get_subscription_count() > 0)

    def feed(self, msgs, expect_out=None):
        """Publish ``msgs`` one by one, each processed before the next is sent."""
        for m in msgs:
            n = self.ukf.received
            self.pub.publish(m)
            assert spin_until(self.ex, lambda: self.ukf.received > n, 5.0)
        if expect_out is not None:
            assert spin_until(self.ex, lambda: len(self.orientation) >= expect_out
                              and len(self.imu_out) >= expect_out, 5.0)


def test_outputs_match_the_core_and_carry_the_input_stamp(ros):
    h = Harness(ros, ros.add(UkfNode))
    q_true = quat.from_euler([0.3, -0.2, 0.0])
    a = quat.rotate_inverse(q_true, UP)
    rng = np.random.default_rng(1)
    ts = T0 + np.cumsum(rng.uniform(0.008, 0.012, 60))
    gyro = rng.normal(0, 0.01, (60, 3))
    valid = np.ones(60, dtype=bool)
    valid[20:30] = False                                  # frozen gyro: covariance[0] = -1
    h.feed([imu(t, a, g, v) for t, g, v in zip(ts, gyro, valid)], expect_out=60)
    ref = OrientationUKF()
    for i, t in enumerate(ts):
        ref.update(t, a, gyro[i], bool(valid[i]))
        o = h.orientation[i]
        assert stamp_s(o.header.stamp) == t
        assert o.header.frame_id == "odom"
        assert np.abs(quaternion_from_msg(o.quaternion) - ref.q).max() < 1e-12
    assert h.ukf.ukf.counters.gyro_missing == 10
    last = h.imu_out[-1]
    assert last.header.frame_id == "imu_link"
    assert stamp_s(last.header.stamp) == ts[-1]
    np.testing.assert_allclose(last.orientation_covariance.reshape(3, 3),
                               ref.orientation_covariance(), atol=1e-15)
    assert np.all(np.linalg.eigvalsh(last.orientation_covariance.reshape(3, 3)) > 0)
    np.testing.assert_array_equal(quaternion_from_msg(last.orientation), ref.q)
    assert last.angular_velocity_covariance[0] == COV[0]   # the input's, passed through


def test_time_robustness_nan_repeat_gap_and_jump_back(ros):
    node = ros.add(UkfNode, parameter_overrides=[Parameter("reset_on_time_jump", value=0.5)])
    h = Harness(ros, node)
    h.feed([imu(T0 + 0.01 * i) for i in range(10)], expect_out=10)
    q_before = node.ukf.q.copy()
    h.feed([imu(T0 + 0.10, accel=[math.nan, 0.0, 9.8])])          # non-finite
    h.feed([imu(T0 + 0.09)])                                       # repeated stamp
    h.feed([imu(T0 + 0.05)])                                       # small step back: rejected
    c = node.counters()
    assert (c["rejected_nonfinite"], c["rejected_dt"], c["received"], c["published"]) == \
        (1, 2, 13, 10)
    np.testing.assert_array_equal(node.ukf.q, q_before)
    h.feed([imu(T0 + 3.0)], expect_out=11)                         # a 2.9 s gap
    assert node.counters()["gaps"] == 1
    # A bag that loops: back by 3 s > reset_on_time_jump → reset, then initialise again.
    h.feed([imu(T0), imu(T0 + 0.01)], expect_out=13)
    c = node.counters()
    assert c["time_jump_resets"] == 1 and c["rejected_dt"] == 2
    assert [stamp_s(o.header.stamp) for o in h.orientation[-2:]] == [T0, T0 + 0.01]
    assert len(h.orientation) == c["published"] == 13


def test_invalid_stamps_are_rejected_and_time_jumps_logged_throttled(ros, capfd):
    node = ros.add(UkfNode)
    h = Harness(ros, node)
    h.feed([imu(T0), imu(T0 + 0.01)], expect_out=2)
    bad_ns, bad_sec = imu(T0 + 0.02), imu(T0 + 0.03)
    bad_ns.header.stamp.nanosec = 1_500_000_000       # not < 1e9
    bad_sec.header.stamp.sec = -5
    q = node.ukf.q.copy()
    h.feed([bad_ns, bad_sec])
    c = node.counters()
    assert (c["rejected_stamp"], c["published"], c["updates"]) == (2, 2, 1)
    np.testing.assert_array_equal(node.ukf.q, q)
    # Stamps alternating 10 s back and forth: every jump back resets, the log says so once
    # per warn_period (5 s), not 100 times.
    h.feed([imu(T0 + 10.0 * (k % 2) + 0.001 * k) for k in range(200)], expect_out=201)
    assert node.counters()["time_jump_resets"] >= 99
    err = capfd.readouterr().err
    assert 1 <= err.count("time jumped back") <= 3, err.count("time jumped back")
    assert err.count("invalid stamp") == 1


def test_a_short_loop_resets_after_consecutive_rejections(ros):
    node = ros.add(UkfNode, parameter_overrides=[Parameter("reset_after_rejected", value=5)])
    h = Harness(ros, node)
    loop = [imu(T0 + 0.01 * i) for i in range(8)]       # 0.08 s: far below 1 s
    h.feed(loop + loop, expect_out=8 + 3)
    c = node.counters()
    assert c["rejected_dt"] == 5 and c["time_jump_resets"] == 1
    assert [stamp_s(o.header.stamp) for o in h.orientation[-3:]] == [
        T0 + 0.05, T0 + 0.06, T0 + 0.07]


def test_ros_args_params_file_and_remapping(ros_context, repo_root):
    rclpy.try_shutdown(context=ros_context)
    # A node-scoped "-p ukf:..." and the file's "ukf:" key address the node /ukf, so this
    # node lives in the root namespace; the remapped topics are unique to this test.
    ns = unique_namespace()
    ctx = rclpy.context.Context()
    rclpy.init(context=ctx, args=[
        "test", "--ros-args", "--params-file", str(repo_root / "config" / "ukf.yaml"),
        "-p", "ukf:gyro_noise_density:=0.02", "-p", "ukf:world_frame:=map",
        "-r", f"imu/data_raw:={ns}/sensors/imu", "-r", f"orientation:={ns}/est/orientation",
        "-r", f"imu/data:={ns}/est/imu/data"])
    ros = RosTest(ctx)
    ros.ns = ns
    try:
        node = ros.add(UkfNode, namespace="")
        assert node.get_parameter("gyro_noise_density").value == 0.02             # -p wins over file
        assert node.ukf.params.gyro_noise_density == 0.02
        assert node.get_parameter("velocity_std").value == PARAMETER_SPECS["velocity_std"][0]
        assert node._sub.topic_name == ns + "/sensors/imu"
        assert node._pub_orientation.topic_name == ns + "/est/orientation"
        h = Harness(ros, node, in_topic="sensors/imu", out_prefix="est/")
        h.feed([imu(T0), imu(T0 + 0.01)], expect_out=2)
        assert h.orientation[0].header.frame_id == "map"
    finally:
        ros.close()
        rclpy.try_shutdown(context=ctx)


def test_node_cli_args_and_yaml_matches_declared_defaults(ros, repo_root):
    import yaml

    node = ros.add(UkfNode, cli_args=["--ros-args", "-p", "max_dt:=0.2"])
    assert node.ukf.params.max_dt == 0.2
    defaults = yaml.safe_load((repo_root / "config" / "ukf.yaml").read_text())
    values = defaults["ukf"]["ros__parameters"]
    expected = {k: v[0] for k, v in PARAMETER_SPECS.items()}
    expected.update({k: v[0] for k, v in NODE_PARAMETERS.items()})
    assert values == pytest.approx(expected)
    # Every parameter is described and numbers carry a range.
    for name in expected:
        d = node.describe_parameter(name)
        assert d.description, name
        if not isinstance(expected[name], (str, bool)):
            assert d.floating_point_range or d.integer_range, name


def test_run_time_changes_are_validated_and_keep_the_state(ros):
    node = ros.add(UkfNode)
    h = Harness(ros, node)
    h.feed([imu(T0 + 0.01 * i) for i in range(20)], expect_out=20)
    q, P = node.ukf.q.copy(), node.ukf.P.copy()
    r = node.set_parameters([Parameter("velocity_std", value=0.2),
                             Parameter("world_frame", value="map")])
    assert all(x.successful for x in r)
    assert node.ukf.params.velocity_std == 0.2
    np.testing.assert_array_equal(node.ukf.q, q)
    np.testing.assert_array_equal(node.ukf.P, P)
    assert node.ukf.stamp == T0 + 0.19
    for bad in (Parameter("velocity_std", value=-1.0),          # out of its range
                Parameter("mean_iterations", value=2.5),       # wrong type
                Parameter("qos_depth", value=10)):             # read-only
        (res,) = node.set_parameters([bad])
        assert not res.successful, bad.name
    assert node.ukf.params.velocity_std == 0.2
    h.feed([imu(T0 + 0.2)], expect_out=21)
    assert h.orientation[-1].header.frame_id == "map"
    assert node.counters()["updates"] == 20                   # counters carried over


def test_console_script_rejects_bad_parameters_in_one_line(capfd):
    code = ukf_main(["ukf", "--ros-args", "-p", "gyro_noise_density:=-1.0"])
    assert code == 1
    err = capfd.readouterr()
    text = err.out + err.err
    assert "gyro_noise_density" in text and "Traceback" not in text


def test_unknown_parameters_are_named_in_a_warning(ros, capfd):
    """rclpy ignores a parameter nobody declared; the node says so (an old config file with
    renamed filter parameters would otherwise silently keep the defaults)."""
    node = ros.add(UkfNode, cli_args=["--ros-args", "-p", "accel_noise:=0.1",
                                      "-p", "velocity_std:=0.2"])
    assert node.ukf.params.velocity_std == 0.2
    text = "".join(capfd.readouterr())
    assert "ignoring parameter(s) this node does not have: accel_noise" in text


@pytest.mark.parametrize("reliability", ["best_effort", "reliable"])
def test_an_imu_driver_with_sensor_data_qos_is_heard(ros, reliability):
    """Most IMU drivers publish BEST_EFFORT (sensor-data QoS); against the RELIABLE default
    they got "incompatible QoS" and nothing happened. The node now re-subscribes
    BEST_EFFORT by itself and says so; a RELIABLE publisher keeps the RELIABLE
    subscription."""
    from rclpy.qos import ReliabilityPolicy, qos_profile_sensor_data

    node = ros.add(UkfNode)
    src = ros.node("imu_driver")
    qos = qos_profile_sensor_data if reliability == "best_effort" else qos_profile(0)
    pub = src.create_publisher(Imu, "imu/data_raw", qos)
    out = []
    sink = ros.node("sink")
    sink.create_subscription(QuaternionStamped, "orientation", out.append, qos_profile(0))
    assert spin_until(ros.executor, lambda: node._pub_orientation.get_subscription_count() > 0)
    assert spin_until(ros.executor, lambda: pub.get_subscription_count() > 0, 10.0)
    for i in range(50):
        pub.publish(imu(T0 + 0.01 * i))
        ros.executor.spin_once(timeout_sec=0.01)
    assert spin_until(ros.executor, lambda: node.received >= 40, 10.0), node.received
    expected = (ReliabilityPolicy.BEST_EFFORT if reliability == "best_effort"
                else ReliabilityPolicy.RELIABLE)
    assert node._sub.qos_profile.reliability == expected
    assert len(out) > 0


def test_empty_frame_ids_are_refused_and_unchanged_values_not_logged(ros, capfd):
    """`ros2 param set /ukf world_frame ""` was accepted (orientations went out with an
    empty frame_id); `ros2 param load` of the node's own dump logged "filter parameters
    changed" 18 times."""
    node = ros.add(UkfNode)
    r = node.set_parameters([Parameter("world_frame", value="")])
    assert not r[0].successful and "must not be empty" in r[0].reason
    r = node.set_parameters([Parameter("world_frame", value="my frame")])
    assert not r[0].successful and "no spaces" in r[0].reason
    assert node._fixed_frame == "odom"
    capfd.readouterr()
    same = [Parameter(k, value=node.get_parameter(k).value) for k in PARAMETER_SPECS]
    assert all(x.successful for x in node.set_parameters(same))
    assert "filter parameters changed" not in "".join(capfd.readouterr())
    r = node.set_parameters([Parameter("velocity_std", value=0.25)])
    assert r[0].successful
    assert "changed (state kept): velocity_std=0.25" in "".join(capfd.readouterr())
    # At start: one error line, exit 1 (the node and the player).
    assert ukf_main(["ukf", "--ros-args", "-p", "world_frame:=''"]) == 1
    from ukf_orientation.nodes.player_node import main as player_main

    assert player_main(["player", "--ros-args", "-p", "imu_frame:=' '"]) == 1
    text = "".join(capfd.readouterr())
    assert "world_frame" in text and "imu_frame" in text and "Traceback" not in text


def test_reset_service_starts_over_from_the_next_sample(ros):
    from std_srvs.srv import Trigger

    node = ros.add(UkfNode)
    h = Harness(ros, node)
    tilted = np.array([0.0, GRAVITY * math.sin(0.3), GRAVITY * math.cos(0.3)])
    h.feed([imu(T0 + 0.01 * i) for i in range(20)], expect_out=20)
    client = h.node.create_client(Trigger, "ukf/reset")
    assert spin_until(ros.executor, client.service_is_ready)
    future = client.call_async(Trigger.Request())
    assert spin_until(ros.executor, future.done)
    assert future.result().success and "reset" in future.result().message
    h.feed([imu(T0 + 0.2, accel=tilted)], expect_out=21)
    # Initialised from that sample alone: its tilt (0.3 rad about x), not the level history.
    q = quaternion_from_msg(h.orientation[-1].quaternion)
    roll = math.atan2(2 * (q[0] * q[1] + q[2] * q[3]), 1 - 2 * (q[1] ** 2 + q[2] ** 2))
    assert abs(abs(roll) - 0.3) < 1e-6, roll
    assert node.counters()["manual_resets"] == 1


def test_units_and_frame_id_changes_are_said_once(ros, capfd):
    node = ros.add(UkfNode)
    h = Harness(ros, node)
    in_g = UP / GRAVITY
    h.feed([imu(T0 + 0.01 * i, accel=in_g) for i in range(120)], expect_out=120)
    m = imu(T0 + 1.21)
    m.header.frame_id = "other_imu"
    h.feed([m, imu(T0 + 1.22)], expect_out=122)
    text = "".join(capfd.readouterr())
    assert text.count("is it in g?") == 1, text
    assert text.count("frame_id changed") == 1, text      # throttled: the change back too


def test_diagnostics_report_rate_counters_and_levels(ros):
    from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus

    from ukf_orientation.core.filter.health import ERROR, OK, WARN, filter_health

    # the level policy (pure)
    base = {"received": 100, "resets": 0, "rejected_dt": 0, "gaps": 0}
    assert filter_health(base, base, tilt_std_deg=1.0)[0] == ERROR          # stopped
    assert filter_health({**base, "received": 200}, base, tilt_std_deg=1.0) == (OK, "running")
    assert filter_health({**base, "received": 200, "rejected_dt": 3}, base,
                         tilt_std_deg=1.0)[0] == WARN
    assert filter_health({**base, "received": 200, "resets": 1}, base,
                         tilt_std_deg=1.0)[0] == ERROR
    # the node: /diagnostics at diagnostics_period
    node = ros.add(UkfNode, parameter_overrides=[Parameter("diagnostics_period", value=0.2)])
    got = []
    sub_node = ros.node("diag_sink")
    sub_node.create_subscription(DiagnosticArray, "/diagnostics", got.append, 10)
    h = Harness(ros, node)
    for k in range(3):
        h.feed([imu(T0 + 0.01 * (10 * k + i)) for i in range(10)])
        end = time.monotonic() + 0.25
        while time.monotonic() < end:
            ros.executor.spin_once(timeout_sec=0.02)
    assert spin_until(ros.executor, lambda: len(got) >= 2, 5.0)
    ours = [s for m in got for s in m.status if s.name.endswith("orientation filter")]
    assert ours and ours[-1].hardware_id == "imu_link"
    keys = {kv.key: kv.value for kv in ours[-1].values}
    assert int(keys["received"]) > 0 and "gyro bias x, y, z (deg/s)" in keys
    assert "attitude 1 sigma about world x, y, z (deg)" in keys
    assert {s.level for s in ours} <= {DiagnosticStatus.OK, DiagnosticStatus.WARN,
                                       DiagnosticStatus.ERROR}
