"""The ukf node with a magnetometer (issue 20): real rclpy nodes and DDS, in-process
executors, a fresh Context per test.

A body swinging about the vertical (±0.5 rad) with a small tilt, IMU at 100 Hz, magnetometer at
25 Hz on its own stamps (the Earth's field of the simulator, ENU, magnetic north +y): the
heading converges to the field's from a wrong start through a BEST_EFFORT ``imu/mag``;
``imu/mag`` going silent lets the heading σ grow while everything goes on; ``use_mag:=false``
is the 6-axis node; ``world_frame:=ned`` is the documented rotation of the ENU output;
``yaw_offset`` and ``declination`` turn the heading; a field in µT is said once.
"""
from __future__ import annotations

import math

import numpy as np
import pytest
from geometry_msgs.msg import QuaternionStamped
from rclpy.parameter import Parameter
from rclpy.qos import ReliabilityPolicy, qos_profile_sensor_data
from sensor_msgs.msg import Imu, MagneticField

from ros_helpers import ros, spin_until  # noqa: F401 (ros: a fixture)
from ukf_orientation.conversions.imu import diagonal_covariance, imu_message, quaternion_from_msg
from ukf_orientation.conversions.mag import magnetic_field_message
from ukf_orientation.conversions.stamp import seconds_to_nanoseconds
from ukf_orientation.core import quaternion as quat
from ukf_orientation.core.data.calibration import GRAVITY
from ukf_orientation.core.filter.ukf import OrientationUKF
from ukf_orientation.core.filter.world_frame import world_rotation, yaw_rotation
from ukf_orientation.core.sim.magnetometer import earth_field
from ukf_orientation.nodes._common import qos_profile
from ukf_orientation.nodes.ukf_node import UkfNode

T0 = 1_700_000_000.0
COV = diagonal_covariance([1e-4] * 3)
FIELD = earth_field(50e-6, 60.0)             # T, ENU, magnetic north along +y
PSI0 = 1.0                                    # rad: the true heading at the start
SWING, OMEGA = 0.5, 0.8                       # heading PSI0 + SWING sin(OMEGA t): rad, rad/s
TILT = quat.from_euler([0.08, -0.05, 0.0])


def truth(t: float) -> np.ndarray:
    return quat.multiply(yaw_rotation(PSI0 + SWING * math.sin(OMEGA * (t - T0))), TILT)


def yaw_rate(t: float) -> float:
    return SWING * OMEGA * math.cos(OMEGA * (t - T0))


def stream(seconds: float, *, mag_from: float = 0.0, mag_until: float | None = None,
           mag_scale: float = 1.0, seed: int = 3):
    """The messages in stamp order: IMU at 100 Hz, magnetometer at 25 Hz (offset by 3 ms)
    between ``mag_from`` and ``mag_until`` seconds."""
    rng = np.random.default_rng(seed)
    out = []
    for i in range(int(round(seconds * 100))):
        t = T0 + 0.01 * i
        q = truth(t)
        gyro = quat.rotate_inverse(q, [0.0, 0.0, yaw_rate(t)]) + rng.normal(0, 2e-3, 3)
        accel = quat.rotate_inverse(q, [0.0, 0.0, GRAVITY]) + rng.normal(0, 0.02, 3)
        out.append(imu_message(seconds_to_nanoseconds(t), "imu_link", accel, gyro,
                               accel_cov=COV, gyro_cov=COV))
        tm = t + 0.003
        if i % 4 == 0 and tm - T0 >= mag_from and (mag_until is None or tm - T0 < mag_until):
            m = (quat.rotate_inverse(truth(tm), FIELD) + rng.normal(0, 2e-7, 3)) * mag_scale
            out.append(magnetic_field_message(seconds_to_nanoseconds(tm), "imu_link", m))
    return out


class MagHarness:
    """ukf nodes (one or more, each with its own output topics) fed by one IMU publisher
    and one magnetometer publisher (``mag_qos``), each message processed by every node
    before the next is sent."""

    def __init__(self, ros, nodes: dict[str, UkfNode], mag_qos=None):
        self.ros, self.nodes = ros, nodes
        self.src = ros.node("sensors")
        self.pub_imu = self.src.create_publisher(Imu, "imu/data_raw", qos_profile(0))
        self.pub_mag = self.src.create_publisher(MagneticField, "imu/mag",
                                                 mag_qos or qos_profile(0))
        self.out: dict[str, list[QuaternionStamped]] = {k: [] for k in nodes}
        self.imu_out: dict[str, list[Imu]] = {k: [] for k in nodes}
        subs = []
        for key in nodes:
            prefix = "" if key == "ukf" else key + "/"
            subs.append(self.src.create_subscription(
                QuaternionStamped, prefix + "orientation", self.out[key].append,
                qos_profile(0)))
            subs.append(self.src.create_subscription(
                Imu, prefix + "imu/data", self.imu_out[key].append, qos_profile(0)))
        with_mag = [n for n in nodes.values() if n._mag_sub is not None]
        assert ros.spin_until(lambda: all(s.get_publisher_count() > 0 for s in subs)
                              and self.pub_imu.get_subscription_count() >= len(nodes)
                              and self.pub_mag.get_subscription_count() >= len(with_mag)
                              and all(n._mag_sub.get_publisher_count() > 0 for n in with_mag))

    def feed(self, msgs) -> None:
        for m in msgs:
            if isinstance(m, Imu):
                before = [n.received for n in self.nodes.values()]
                self.pub_imu.publish(m)
                assert self.ros.spin_until(lambda: all(
                    n.received > b for n, b in zip(self.nodes.values(), before)), 5.0)
            else:
                listening = [n for n in self.nodes.values() if n._mag_sub is not None]
                before = [n.mag_received for n in listening]
                self.pub_mag.publish(m)
                if listening:
                    assert self.ros.spin_until(lambda: all(
                        n.mag_received > b for n, b in zip(listening, before)), 5.0)
        n_imu = sum(isinstance(m, Imu) for m in msgs)
        assert self.ros.spin_until(lambda: all(
            len(self.out[k]) >= self.nodes[k].published and len(self.imu_out[k])
            >= self.nodes[k].published for k in self.nodes), 5.0), n_imu

    def last(self, key="ukf"):
        o = self.imu_out[key][-1]
        return quaternion_from_msg(o.orientation), o.orientation_covariance.reshape(3, 3)


def heading_error(q, t) -> float:
    """Angle (rad) between the estimate ``q`` and the truth at ``t``."""
    return float(quat.angle_between(q, truth(t)))


def test_a_best_effort_magnetometer_at_its_own_rate_gives_the_field_heading(ros):
    node = ros.add(UkfNode)
    h = MagHarness(ros, {"ukf": node}, mag_qos=qos_profile_sensor_data)
    msgs = stream(4.0)
    h.feed(msgs)
    assert node._mag_sub.qos_profile.reliability == ReliabilityPolicy.BEST_EFFORT
    c = node.mag_counters()
    assert c["received"] == 100 and c["aligned"] == 1, c
    assert c["used"] + c["learning"] + c["weakened"] >= 90, c
    assert c["rejected"] == c["stale"] == c["rejected_stamp"] == 0, c
    q, cov = h.last()
    t_last = T0 + 3.99
    # From heading 0 (1 rad off) to the field's heading; tilt and heading together:
    assert math.degrees(heading_error(q, t_last)) < 1.5
    assert math.degrees(math.sqrt(cov[2, 2])) < 6.0
    assert node.ukf.heading_absolute
    assert len(h.out["ukf"]) == node.published == 400


def test_late_early_out_of_order_and_too_old_samples_are_counted_not_fatal(ros, capfd):
    node = ros.add(UkfNode)
    h = MagHarness(ros, {"ukf": node})
    msgs = stream(1.0)
    h.feed(msgs)
    m = [x for x in msgs if isinstance(x, MagneticField)]
    late = m[-3]                       # older than the last magnetometer sample
    h.feed([late])
    old = magnetic_field_message(seconds_to_nanoseconds(T0 + 0.5), "imu_link", FIELD)
    bad = magnetic_field_message(0, "imu_link", FIELD)
    bad.header.stamp.nanosec = 2_000_000_000
    h.feed([old, bad])
    c = node.mag_counters()
    assert c["rejected_stamp"] == 2 and c["rejected_header"] == 1, c
    # A sample whose IMU comes later waits for it (early), then is used by stamp.
    nxt = stream(1.2)[len(msgs):]
    early = [x for x in nxt if isinstance(x, MagneticField)]
    imus = [x for x in nxt if isinstance(x, Imu)]
    h.feed(early + imus)
    c = node.mag_counters()
    assert c["received"] == 25 + 3 + len(early) and c["dropped"] == 0, c
    assert sum(c[k] for k in ("used", "learning", "weakened")) >= 24 + len(early) - 1, c
    text = "".join(capfd.readouterr())
    assert "out of order" in text and "Traceback" not in text


def test_a_sample_stamped_far_in_the_future_is_dropped_warned_and_counted(ros, capfd):
    """Issue 28, item 6: an imu/mag message stamped 1000 s in the future waited in the
    queue for ever, silently, and every sample after it queued behind it: the heading was
    no longer corrected. It is dropped on arrival (more than MAX_AHEAD = 10 s after the
    last IMU stamp), with one warning, counted as ``too_early`` in /diagnostics and in the
    summary; the samples after it are used as before. Also one that came before any IMU
    sample (checked at the first one)."""
    from diagnostic_msgs.msg import DiagnosticArray

    node = ros.add(UkfNode, parameter_overrides=[Parameter("diagnostics_period", value=0.1),
                                                 Parameter("warn_period", value=0.0)])
    diags = []
    ros.node("diag_listener").create_subscription(DiagnosticArray, "/diagnostics",
                                                  diags.append, 10)
    h = MagHarness(ros, {"ukf": node})
    future = magnetic_field_message(seconds_to_nanoseconds(T0 + 1000.0), "imu_link", FIELD)
    h.feed([future])                                   # before any IMU sample
    msgs = stream(1.0)
    h.feed(msgs)
    c = node.mag_counters()
    assert c["too_early"] == 1 and len(node._mag_stream) == 0, c
    used = c["used"] + c["learning"] + c["aligned"]
    h.feed([magnetic_field_message(seconds_to_nanoseconds(T0 + 1001.0), "imu_link", FIELD)])
    more = stream(2.0)[len(msgs):]
    h.feed(more)
    c = node.mag_counters()
    assert c["too_early"] == 2 and len(node._mag_stream) == 0, c
    n_more = sum(isinstance(m, MagneticField) for m in more)
    assert c["used"] + c["learning"] + c["aligned"] + c["weakened"] >= used + n_more - 1, c
    text = "".join(capfd.readouterr())
    warned = [ln for ln in text.splitlines() if "more than 10 s ahead" in ln]
    assert len(warned) == 2 and "stamped 1000" in warned[1] and "Traceback" not in text, text
    assert "too_early 2" in node.summary()

    def reported() -> bool:
        return any(v.key == "mag too_early" and v.value == "2"
                   for d in diags for st in d.status for v in st.values)

    assert ros.spin_until(reported, 10.0), diags[-1:] or "no /diagnostics"


def test_a_silent_magnetometer_lets_the_heading_sigma_grow_and_nothing_else(ros, capfd):
    node = ros.add(UkfNode)
    h = MagHarness(ros, {"ukf": node})
    h.feed(stream(3.0))
    _, cov = h.last()
    sigma_stop = math.sqrt(cov[2, 2])
    h.feed(stream(9.0, mag_until=3.0)[len(stream(3.0)):])      # 6 s of IMU only
    q, cov = h.last()
    sigma_end = math.sqrt(cov[2, 2])
    assert node.published == 900 and len(h.out["ukf"]) == 900
    assert sigma_end > 1.2 * sigma_stop, (math.degrees(sigma_stop), math.degrees(sigma_end))
    assert math.degrees(heading_error(q, T0 + 8.99)) < 3.0       # the gyro carried it
    text = "".join(capfd.readouterr())
    assert "ERROR" not in text and "Traceback" not in text


@pytest.mark.parametrize("case", ["use_mag false, with imu/mag", "default, no imu/mag"])
def test_without_a_magnetometer_the_output_is_the_six_axis_filter_bit_for_bit(ros, case):
    mag_off = case.startswith("use_mag false")
    node = ros.add(UkfNode, parameter_overrides=[Parameter("use_mag", value=not mag_off)])
    h = MagHarness(ros, {"ukf": node})
    msgs = stream(2.0) if mag_off else [m for m in stream(2.0) if isinstance(m, Imu)]
    h.feed(msgs)
    assert (node._mag_sub is None) == mag_off and node.mag_received == 0
    ref = OrientationUKF()
    imus = [m for m in msgs if isinstance(m, Imu)]
    for m, o, full in zip(imus, h.out["ukf"], h.imu_out["ukf"]):
        a, g = m.linear_acceleration, m.angular_velocity
        ref.update(m.header.stamp.sec + m.header.stamp.nanosec / 1e9, (a.x, a.y, a.z),
                   (g.x, g.y, g.z))
        np.testing.assert_array_equal(quaternion_from_msg(o.quaternion), ref.q)
        assert o.header.frame_id == "odom"
    np.testing.assert_array_equal(full.orientation_covariance.reshape(3, 3),
                                  ref.orientation_covariance())


def test_ned_frame_and_heading_offsets_are_the_documented_rotations(ros, capfd):
    ros_args = {
        "ned": ["-p", "world_frame:=ned"],
        "off": ["-p", "yaw_offset:=0.3", "-p", "declination:=0.1",
                "-p", "fixed_frame:=map"]}
    nodes = {"ukf": ros.add(UkfNode)}
    for key, extra in ros_args.items():
        nodes[key] = ros.add(UkfNode, cli_args=[
            "--ros-args", "-r", f"__node:=ukf_{key}", "-r", f"orientation:={key}/orientation",
            "-r", f"imu/data:={key}/imu/data", *extra])
    h = MagHarness(ros, nodes)
    msgs = stream(3.0, mag_from=0.5)
    n0 = next(i for i, m in enumerate(msgs) if isinstance(m, MagneticField))
    h.feed(msgs[:n0])
    # No magnetometer yet: the heading is relative, declination is not applied.
    q_enu, _ = h.last()
    np.testing.assert_allclose(h.last("off")[0], quat.multiply(yaw_rotation(0.3), q_enu),
                               atol=1e-12)
    h.feed(msgs[n0:])
    q_enu, c_enu = h.last()
    q_ned, c_ned = h.last("ned")
    q_off, c_off = h.last("off")
    W = world_rotation("ned")
    np.testing.assert_allclose(W, [0.0, math.sqrt(0.5), math.sqrt(0.5), 0.0])
    np.testing.assert_allclose(q_ned, quat.multiply(W, q_enu), atol=1e-12)
    w, x, y, z = q_enu
    np.testing.assert_allclose(q_ned, math.sqrt(0.5) * np.array([-(x + y), w + z, w - z, y - x]),
                               atol=1e-12)
    # NED swaps the horizontal axes of the covariance and keeps the vertical's variance.
    M = quat.to_matrix(W)
    np.testing.assert_allclose(c_ned, M @ c_enu @ M.T, atol=1e-18)
    assert c_ned[0, 0] == pytest.approx(c_enu[1, 1]) and c_ned[2, 2] == pytest.approx(c_enu[2, 2])
    # The known rotation: the body turned towards magnetic north and levelled is, in
    # NED, a half turn about north (its y points west, its z up).
    level_north = yaw_rotation(math.pi / 2)
    np.testing.assert_allclose(abs(quat.multiply(W, level_north)), [0, 1, 0, 0], atol=1e-15)
    # yaw_offset - declination about the ENU vertical, once the heading is absolute.
    np.testing.assert_allclose(q_off, quat.multiply(yaw_rotation(0.3 - 0.1), q_enu),
                               atol=1e-12)
    np.testing.assert_allclose(c_off[2, 2], c_enu[2, 2], rtol=1e-12)
    assert h.out["off"][-1].header.frame_id == "map"
    assert h.out["ned"][-1].header.frame_id == "odom"
    yaw_enu, yaw_off = quat.to_euler(q_enu)[2], quat.to_euler(q_off)[2]
    assert math.remainder(yaw_off - yaw_enu - 0.2, 2 * math.pi) == pytest.approx(0, abs=0.01)
    assert math.degrees(heading_error(q_enu, T0 + 2.99)) < 1.5
    assert "deprecated" not in "".join(capfd.readouterr())


def test_a_magnetometer_publisher_of_another_type_is_said_once(ros, capfd):
    """Issue 28, item 11, the node's side: a publisher on imu/mag of another type (a
    driver's Vector3Stamped) delivered nothing and the node ran 6-axis without a word.
    One warning names the topic, the publisher's type and the node's."""
    from geometry_msgs.msg import Vector3Stamped

    import rclpy
    import rclpy.context

    node = ros.add(UkfNode)
    # Another participant (a driver's process): one participant cannot hold two types
    # on one topic.
    ctx = rclpy.context.Context()
    rclpy.init(context=ctx)
    try:
        src = rclpy.create_node("vector_driver", context=ctx, namespace=ros.ns)
        src.create_publisher(Vector3Stamped, "imu/mag", 10)
        topic = node._mag_sub.topic_name
        pair = (topic, "geometry_msgs/msg/Vector3Stamped")
        assert ros.spin_until(lambda: pair in node._type_watch.warned, 10.0)
        node._type_watch.check()                  # said once, however often it looks
        src.destroy_node()
    finally:
        rclpy.try_shutdown(context=ctx)
    text = "".join(capfd.readouterr())
    lines = [ln for ln in text.splitlines() if "offers geometry_msgs/msg/Vector3Stamped" in ln]
    assert len(lines) == 1 and topic in lines[0], text
    assert "sensor_msgs/msg/MagneticField" in lines[0] and "not received" in lines[0], text


def test_world_frame_is_read_in_any_case(ros, capfd):
    """Issue 28, item 10: ``world_frame:=NED`` (upper case, as imu_filter_madgwick's users
    write it) was taken as a frame id: ENU axes in frame 'NED', with a deprecation warning.
    Any case names the axes: NED from the start, ``Nwu`` set at run time."""
    nodes = {"ukf": ros.add(UkfNode), "up": ros.add(UkfNode, cli_args=[
        "--ros-args", "-r", "__node:=ukf_up", "-r", "orientation:=up/orientation",
        "-r", "imu/data:=up/imu/data", "-p", "world_frame:=NED"])}
    h = MagHarness(ros, nodes)
    msgs = stream(1.0)
    h.feed(msgs[:50])
    np.testing.assert_allclose(h.last("up")[0], quat.multiply(world_rotation("ned"),
                                                              h.last()[0]), atol=1e-12)
    assert h.out["up"][-1].header.frame_id == "odom"
    assert nodes["up"].set_parameters([Parameter("world_frame", value="Nwu")])[0].successful
    h.feed(msgs[50:])
    np.testing.assert_allclose(h.last("up")[0], quat.multiply(world_rotation("nwu"),
                                                              h.last()[0]), atol=1e-12)
    assert h.out["up"][-1].header.frame_id == "odom"
    assert "deprecated" not in "".join(capfd.readouterr())


def test_world_frame_as_a_frame_id_still_works_with_a_deprecation_warning(ros, capfd):
    node = ros.add(UkfNode, parameter_overrides=[Parameter("world_frame", value="map")])
    h = MagHarness(ros, {"ukf": node})
    h.feed([m for m in stream(0.1) if isinstance(m, Imu)])
    assert h.out["ukf"][-1].header.frame_id == "map"
    text = "".join(capfd.readouterr())
    assert "deprecated" in text and "fixed_frame" in text


def test_a_field_in_microtesla_and_madgwick_only_parameters_are_said_once(ros, capfd):
    node = ros.add(UkfNode, cli_args=["--ros-args", "-p", "gain:=0.1", "-p",
                                      "publish_tf:=false", "-p", "mag_bias_x:=1.0e-6"])
    h = MagHarness(ros, {"ukf": node})
    h.feed(stream(1.0, mag_scale=1e6))
    text = "".join(capfd.readouterr())
    assert text.count("is it in µT?") == 1, text
    # It names the magnetometer's topic (issue 28, item 7: the node already did).
    line = next(ln for ln in text.splitlines() if "is it in µT?" in ln)
    assert "/imu/mag:" in line and "data_raw" not in line, line
    assert "ignoring parameter gain:" in text and "ignoring parameter publish_tf:" in text
    assert "does not have" not in text
    assert node.ukf.heading_absolute             # the heading still comes from the field
