"""The ukf node with the camera in the loop (issue 27): real rclpy nodes and DDS,
in-process executors, a fresh Context per test.

A body swinging about the vertical with a small tilt, IMU at 100 Hz; registered frames
(``camera/registration``: body→panorama, the panorama's frame turned and tilted against
the world) at 12.5 Hz, each sent 50 ms after its stamp, as a stitcher's come. The node's
stream equals the core's DelayedFilter fed the same messages in the same order (the node
only converts); frames the node never heard leave it the IMU's; ``use_camera:=false`` does
not subscribe; ``camera/map`` gives the panorama's rotation into the world.
"""
from __future__ import annotations

import math

import numpy as np
from geometry_msgs.msg import PoseWithCovarianceStamped, QuaternionStamped
from rclpy.parameter import Parameter
from sensor_msgs.msg import Imu

from ros_helpers import ros  # noqa: F401 (a fixture)
from ukf_orientation.conversions.camera import registration_message
from ukf_orientation.conversions.imu import (
    diagonal_covariance, imu_message, parse_imu, quaternion_from_msg,
)
from ukf_orientation.conversions.stamp import nanoseconds_to_stamp, seconds_to_nanoseconds
from ukf_orientation.core import quaternion as quat
from ukf_orientation.core.data.calibration import GRAVITY
from ukf_orientation.core.filter.delayed import DelayedFilter
from ukf_orientation.core.filter.ukf import OrientationUKF
from ukf_orientation.core.filter.world_frame import yaw_rotation
from ukf_orientation.nodes._common import qos_profile
from ukf_orientation.nodes.ukf_node import UkfNode

T0 = 1_700_000_000.0
COV = diagonal_covariance([1e-4] * 3)
Q_PW = quat.multiply(quat.from_rotvec([0.008, -0.004, 0.0]), yaw_rotation(0.6))
TILT = quat.from_euler([0.08, -0.05, 0.0])


def truth(t: float) -> np.ndarray:
    return quat.multiply(yaw_rotation(0.5 * math.sin(0.8 * (t - T0))), TILT)


def stream(seconds: float, *, gyro_bias=0.01, seed: int = 5):
    """Messages in the order they are sent: IMU at 100 Hz (a gyro bias about z that the
    IMU alone cannot see), a registration every 8th sample sent 5 samples later."""
    rng = np.random.default_rng(seed)
    out, late = [], []
    for i in range(int(round(seconds * 100))):
        t = T0 + 0.01 * i
        q = truth(t)
        rate = 0.4 * math.cos(0.8 * (t - T0))
        gyro = (quat.rotate_inverse(q, [0.0, 0.0, rate]) + [0.0, 0.0, gyro_bias]
                + rng.normal(0, 2e-3, 3))
        accel = quat.rotate_inverse(q, [0.0, 0.0, GRAVITY]) + rng.normal(0, 0.02, 3)
        out.append(imu_message(seconds_to_nanoseconds(t), "imu_link", accel, gyro,
                               accel_cov=COV, gyro_cov=COV))
        if i % 8 == 4:
            q_pb = quat.multiply(quat.multiply(Q_PW, q),
                                 quat.from_rotvec(rng.normal(0, 5e-4, 3)))
            late.append((i + 5, registration_message(
                nanoseconds_to_stamp(seconds_to_nanoseconds(t)), "panorama", q_pb, 1e-6)))
        while late and late[0][0] <= i:
            out.append(late.pop(0)[1])
    return out


def _feed(ros, node, msgs):
    src = ros.node("sensors")
    pub_imu = src.create_publisher(Imu, "imu/data_raw", qos_profile(0))
    pub_cam = src.create_publisher(PoseWithCovarianceStamped, "camera/registration",
                                   qos_profile(0))
    out, maps = [], []
    sub = src.create_subscription(QuaternionStamped, "orientation", out.append,
                                  qos_profile(0))
    src.create_subscription(QuaternionStamped, "camera/map", maps.append, qos_profile(1))
    assert ros.spin_until(lambda: sub.get_publisher_count() > 0
                          and pub_imu.get_subscription_count() > 0
                          and (node._camera_sub is None
                               or pub_cam.get_subscription_count() > 0))
    for m in msgs:
        if isinstance(m, Imu):
            before = node.received
            pub_imu.publish(m)
            assert ros.spin_until(lambda: node.received > before, 5.0)
        else:
            before = node.registrations_received
            pub_cam.publish(m)
            if node._camera_sub is not None:
                assert ros.spin_until(lambda: node.registrations_received > before, 5.0)
    assert ros.spin_until(lambda: len(out) >= node.published, 5.0)
    return np.array([quaternion_from_msg(o.quaternion) for o in out]), maps


def _core(msgs, params=None):
    """The core's DelayedFilter fed the same messages in the same order."""
    f = DelayedFilter(OrientationUKF(params))
    out = []
    for m in msgs:
        if isinstance(m, Imu):
            t, a, g, gv, av = parse_imu(m)
            f.update(t, a, g, gv, av)
            out.append(f.ukf.q.copy())
        else:
            s = m.header.stamp
            o = m.pose.pose.orientation
            f.add_rotation(s.sec + s.nanosec / 1e9, np.array([o.w, o.x, o.y, o.z]),
                           float(m.pose.covariance[21]))
    return np.array(out), f


def test_late_registrations_make_the_node_stream_the_cores_and_hold_the_heading(ros):
    node = ros.add(UkfNode)
    msgs = stream(8.0)
    q_node, maps = _feed(ros, node, msgs)
    q_core, f = _core(msgs)
    assert np.abs(q_node - q_core).max() < 1e-12
    c = node.camera_counters()
    n_frames = sum(not isinstance(m, Imu) for m in msgs)
    assert c["received"] == n_frames and c["anchored"] == 1, c
    assert c["used"] == n_frames - 1 and c["late"] == n_frames and c["too_old"] == 0, c
    # the gyro bias about z drifts the IMU alone's heading; the camera holds it
    q_imu, _ = _core([m for m in msgs if isinstance(m, Imu)])
    t = T0 + 0.01 * np.arange(len(q_node))
    err = lambda q: np.degrees(quat.angle_between(  # noqa: E731
        quat.multiply(quat.multiply(truth(T0), quat.conjugate(q[0])), q[-1]), truth(t[-1])))
    assert err(q_node) < 0.3 < err(q_imu), (err(q_node), err(q_imu))
    # camera/map: the panorama frame's rotation into the world, near R_wp = Q_PW⁻¹ (up to
    # the heading gauge, which the first frame fixed where the filter's heading was)
    assert maps and maps[-1].header.frame_id == "odom"
    r_wp = quaternion_from_msg(maps[-1].quaternion)
    up = quat.rotate(quat.multiply(r_wp, Q_PW), [0.0, 0.0, 1.0])
    assert math.degrees(math.acos(min(1.0, up[2]))) < 0.5


def test_use_camera_false_does_not_subscribe_and_is_the_imu_alone(ros):
    node = ros.add(UkfNode, parameter_overrides=[Parameter("use_camera", value=False)])
    msgs = stream(3.0)
    q_node, _ = _feed(ros, node, msgs)
    q_imu = OrientationUKF()
    ref = []
    for m in msgs:
        if isinstance(m, Imu):
            t, a, g, gv, av = parse_imu(m)
            q_imu.update(t, a, g, gv, av)
            ref.append(q_imu.q.copy())
    assert node._camera_sub is None and node.registrations_received == 0
    assert np.array_equal(q_node, np.array(ref))
