"""Message ↔ numpy conversions: stamps (exact), quaternions (x, y, z, w order), Imu."""
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from ukf_orientation.conversions.imu import (
    NO_DATA, diagonal_covariance, imu_message, parse_imu, quaternion_from_msg,
    quaternion_stamped, quaternion_to_msg, set_orientation)
from ukf_orientation.conversions.stamp import (
    NS_PER_S, clock_message, nanoseconds_to_stamp, seconds_to_nanoseconds, seconds_to_stamp,
    stamp_to_nanoseconds, stamp_to_seconds)
from ukf_orientation.core import quaternion as quat


@given(st.integers(min_value=0, max_value=(2 ** 31 - 1) * NS_PER_S + NS_PER_S - 1))
def test_nanoseconds_round_trip_is_exact(ns):
    s = nanoseconds_to_stamp(ns)
    assert 0 <= s.nanosec < NS_PER_S
    assert stamp_to_nanoseconds(s) == ns


@settings(max_examples=500)
@given(st.floats(min_value=2.0 ** 25, max_value=2.0 ** 31 - 1, allow_nan=False))
def test_unix_time_seconds_round_trip_bit_for_bit(t):
    assert stamp_to_seconds(seconds_to_stamp(t)) == t


@given(st.floats(min_value=0.0, max_value=1e6, allow_nan=False))
def test_small_seconds_round_trip_within_half_a_nanosecond(t):
    assert abs(stamp_to_seconds(seconds_to_stamp(t)) - t) <= 0.5e-9 + 1e-16 * t


@pytest.mark.parametrize("source", ["simulated", "real"])
def test_recording_stamps_round_trip_exactly(request, source):
    """Set 1's stamps (simulated like the recordings' clock, and the real ones: skipped
    without ../shared) survive seconds -> Time -> seconds bit for bit."""
    from ukf_orientation.core.data.datasets import get_set

    root = request.getfixturevalue("sim_sets_root" if source == "simulated" else "data_root")
    ts = get_set(root, 1).imu().ts
    back = np.array([stamp_to_seconds(seconds_to_stamp(t)) for t in ts])
    np.testing.assert_array_equal(back, ts)
    # Differences (the filter's dt) are therefore identical too.
    np.testing.assert_array_equal(np.diff(back), np.diff(ts))


def test_stamp_edge_cases():
    s = seconds_to_stamp(1.9999999999)          # rounds up into the next second
    assert (s.sec, s.nanosec) == (2, 0)
    assert seconds_to_nanoseconds(0.5) == NS_PER_S // 2
    for bad in (float("nan"), float("inf")):
        with pytest.raises(ValueError):
            seconds_to_stamp(bad)
    with pytest.raises(ValueError):
        seconds_to_stamp(-1.0)
    with pytest.raises(ValueError):
        nanoseconds_to_stamp(2 ** 31 * NS_PER_S)
    c = clock_message(1_296_636_783_735_697_000)
    assert (c.clock.sec, c.clock.nanosec) == (1_296_636_783, 735_697_000)


def test_quaternion_message_order_is_xyzw():
    q = quat.normalize(np.array([0.9, 0.1, -0.2, 0.3]))     # (w, x, y, z)
    m = quaternion_to_msg(q)
    assert (m.x, m.y, m.z, m.w) == tuple(q[[1, 2, 3, 0]])
    np.testing.assert_array_equal(quaternion_from_msg(m), q)
    np.testing.assert_array_equal(quat.to_xyzw(q), [m.x, m.y, m.z, m.w])
    qs = quaternion_stamped(1_500_000_001, "odom", q)
    assert qs.header.frame_id == "odom"
    assert (qs.header.stamp.sec, qs.header.stamp.nanosec) == (1, 500_000_001)


def test_imu_round_trip_and_covariances():
    ns = seconds_to_nanoseconds(1296636783.735697)
    acc, gyr = [0.1, -0.2, 9.81], [0.01, 0.02, -0.03]
    m = imu_message(ns, "imu_link", acc, gyr, accel_cov=diagonal_covariance([1, 2, 3]),
                    gyro_cov=diagonal_covariance([4, 5, 6]))
    assert m.header.frame_id == "imu_link"
    assert m.orientation_covariance[0] == NO_DATA
    np.testing.assert_array_equal(m.linear_acceleration_covariance.reshape(3, 3),
                                  np.diag([1.0, 2, 3]))
    np.testing.assert_array_equal(m.angular_velocity_covariance.reshape(3, 3),
                                  np.diag([4.0, 5, 6]))
    s = parse_imu(m)
    assert s.stamp == 1296636783.735697
    assert s.accel == tuple(acc) and s.gyro == tuple(gyr) and s.gyro_valid


def test_frozen_gyro_is_marked_but_keeps_its_values():
    m = imu_message(0, "imu_link", [0, 0, 9.8], [0.15, 0.15, 0.2],
                    accel_cov=diagonal_covariance([1, 1, 1]),
                    gyro_cov=diagonal_covariance([1, 1, 1]), gyro_valid=False)
    assert m.angular_velocity_covariance[0] == -1.0
    s = parse_imu(m)
    assert not s.gyro_valid
    assert s.gyro == (0.15, 0.15, 0.2)


def test_set_orientation_is_row_major():
    m = imu_message(0, "imu_link", [0, 0, 9.8], [0, 0, 0],
                    accel_cov=np.zeros(9), gyro_cov=np.zeros(9))
    C = np.arange(9.0).reshape(3, 3)
    q = quat.from_euler([0.1, 0.2, 0.3])
    set_orientation(m, q, C)
    assert m.orientation_covariance[1] == C[0, 1] and m.orientation_covariance[3] == C[1, 0]
    np.testing.assert_array_equal(quaternion_from_msg(m.orientation), q)
    assert math.isclose(m.orientation.w, q[0])


# ---- direct CDR encoding (conversions/cdr.py) ------------------------------------------------
@pytest.mark.parametrize("frame_id", ["", "a", "imu_link", "camera_optical_frame", "xyz1234"])
def test_cdr_encoding_matches_rosbags_and_rclpy(frame_id):
    from rclpy.serialization import deserialize_message
    from sensor_msgs.msg import Image as RosImage
    from sensor_msgs.msg import Imu

    from ukf_orientation.bags import jazzy_typestore
    from ukf_orientation.conversions import cdr

    ts = jazzy_typestore()
    T = ts.types
    ns = 1_296_636_783_735_697_031
    hdr = T["std_msgs/msg/Header"](stamp=T["builtin_interfaces/msg/Time"](
        sec=ns // 10**9, nanosec=ns % 10**9), frame_id=frame_id)
    vals = np.arange(37, dtype=np.float64) * 0.37 - 3.0
    V, Q = T["geometry_msgs/msg/Vector3"], T["geometry_msgs/msg/Quaternion"]
    ref = T["sensor_msgs/msg/Imu"](
        header=hdr, orientation=Q(*vals[0:4]), orientation_covariance=vals[4:13],
        angular_velocity=V(*vals[13:16]), angular_velocity_covariance=vals[16:25],
        linear_acceleration=V(*vals[25:28]), linear_acceleration_covariance=vals[28:37])
    got = cdr.imu(cdr.header(ns, frame_id, 8), vals)
    assert got == ts.serialize_cdr(ref, "sensor_msgs/msg/Imu")
    m = deserialize_message(got, Imu)
    assert m.header.frame_id == frame_id and m.header.stamp.nanosec == ns % 10**9
    assert m.linear_acceleration_covariance[8] == vals[36]
    ref = T["geometry_msgs/msg/QuaternionStamped"](header=hdr, quaternion=Q(1.0, 2.0, 3.0, 4.0))
    assert (cdr.quaternion_stamped(cdr.header(ns, frame_id, 8), 1.0, 2.0, 3.0, 4.0)
            == ts.serialize_cdr(ref, "geometry_msgs/msg/QuaternionStamped"))
    frame = np.random.default_rng(1).integers(0, 256, (3, 5, 3), dtype=np.uint8)
    for enc in ("rgb8", "bgr8", "rgba"):
        ref = T["sensor_msgs/msg/Image"](header=hdr, height=3, width=5, encoding=enc,
                                         is_bigendian=0, step=15, data=frame.reshape(-1))
        got = cdr.image(ns, frame_id, frame, enc)
        assert got == ts.serialize_cdr(ref, "sensor_msgs/msg/Image"), enc
        m = deserialize_message(got, RosImage)
        assert bytes(m.data) == frame.tobytes() and m.encoding == enc and m.step == 15


def test_header_stamp_is_read_back_from_the_cdr_bytes():
    """The player reads a replayed Imu's stamp from its bytes (follow_topic with a bag):
    the reading side of ``cdr.header``, in both byte orders, and rclpy's own bytes."""
    import struct

    from rclpy.serialization import serialize_message
    from sensor_msgs.msg import Imu

    from ukf_orientation.conversions import cdr

    for ns in (0, 1, 1_300_000_007_048_976_123, 2**31 * 10**9 - 1):
        assert cdr.header_stamp_ns(cdr.header(ns, "imu_link", 8)) == ns
        sec, nsec = divmod(ns, 10**9)
        big = b"\x00\x00\x00\x00" + struct.pack(">iI", sec, nsec) + b"\x00" * 8
        assert cdr.header_stamp_ns(big) == ns
    msg = Imu()
    msg.header.stamp.sec, msg.header.stamp.nanosec = 12, 345
    assert cdr.header_stamp_ns(serialize_message(msg)) == 12 * 10**9 + 345
    assert cdr.header_stamp_ns(b"\x00\x01\x00\x00") is None
