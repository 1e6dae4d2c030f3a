"""The player node: exact replay of a slice (of a simulated set, and of a real one when
../shared is there), camera frames, pacing, loop, errors."""
from __future__ import annotations

import time

import numpy as np
import pytest
from geometry_msgs.msg import QuaternionStamped
from rclpy.parameter import Parameter
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import Image, Imu

from ros_helpers import ros, stamp_s  # noqa: F401 (ros: a fixture)
from ukf_orientation.conversions.imu import quaternion_from_msg
from ukf_orientation.core.data.calibration import Calibration
from ukf_orientation.core.data.datasets import get_set
from ukf_orientation.nodes._common import qos_profile
from ukf_orientation.nodes.player_node import PlayerNode
from ukf_orientation.nodes.player_node import main as player_main


class Sink:
    """Records every topic the player publishes (in the test's namespace)."""

    def __init__(self, ros):
        self.node = ros.node("test_sink")
        self.msgs = {"imu": [], "gt": [], "clock": [], "cam": []}
        self.subs = []
        for kind, typ, topic in (("imu", Imu, "imu/data_raw"),
                                 ("gt", QuaternionStamped, "ground_truth/orientation"),
                                 ("clock", Clock, "/clock"), ("cam", Image, "camera/image_raw")):
            self.subs.append(self.node.create_subscription(typ, topic, self.msgs[kind].append,
                                                           qos_profile(0)))

    def has(self, counts: dict) -> bool:
        return all(len(self.msgs[k]) >= counts.get(t, 0) for k, t in (
            ("imu", "imu/data_raw"), ("gt", "ground_truth/orientation"),
            ("clock", "/clock"), ("cam", "camera/image_raw")))


def play(ros, timeout=30.0, **params):
    sink = Sink(ros)
    player = ros.add(PlayerNode, parameter_overrides=[
        Parameter(k, value=v) for k, v in params.items()])
    t0 = time.monotonic()
    ros.executor.spin_until_future_complete(player.finished, timeout_sec=timeout)
    wall = time.monotonic() - t0
    assert player.finished.done()
    assert ros.spin_until(lambda: sink.has(player.counts), 5.0)
    return player, sink, wall


def _set1(root):
    s = get_set(root, 1)
    imu = s.imu()
    cal = Calibration.from_rest(imu.counts, imu.ts)
    return s, imu, cal.apply(imu.counts), s.vicon()


@pytest.fixture(scope="module")
def set1(sim_sets_root):
    """Simulated set 1 (gyro frozen 9–11 s from its start, conftest.SIM_SETS_FAULT)."""
    return _set1(sim_sets_root)


@pytest.fixture(scope="module", params=["simulated", "real"])
def slice_root(request):
    """The simulated set 1, and the real set 1 (skipped without ../shared)."""
    root = request.getfixturevalue("sim_sets_root" if request.param == "simulated"
                                   else "data_root")
    return root, _set1(root)


def test_replays_a_slice_exactly(ros, slice_root):
    data_root, (s, imu, (accel, gyro, frozen), vicon) = slice_root
    player, sink, _ = play(ros, data_root=str(data_root), set=1, rate=0.0,
                           start=8.4, max_samples=300,
                           angular_velocity_covariance=[1e-4, 2e-4, 3e-4])
    idx = np.flatnonzero(imu.ts >= imu.ts[0] + 8.4)[:300]
    assert frozen[idx].sum() > 50                     # the slice holds frozen-gyro samples
    msgs = sink.msgs["imu"]
    assert len(msgs) == 300 == player.counts["imu/data_raw"]
    np.testing.assert_array_equal([stamp_s(m.header.stamp) for m in msgs], imu.ts[idx])
    got_a = np.array([[m.linear_acceleration.x, m.linear_acceleration.y,
                       m.linear_acceleration.z] for m in msgs])
    got_g = np.array([[m.angular_velocity.x, m.angular_velocity.y, m.angular_velocity.z]
                      for m in msgs])
    np.testing.assert_array_equal(got_a, accel[idx])
    np.testing.assert_array_equal(got_g, gyro[idx])     # frozen samples too: as recorded
    for m, fz in zip(msgs, frozen[idx]):
        assert m.header.frame_id == "imu_link"
        assert m.orientation_covariance[0] == -1.0
        cov = m.angular_velocity_covariance
        if fz:
            assert cov[0] == -1.0
        else:
            np.testing.assert_array_equal(cov.reshape(3, 3), np.diag([1e-4, 2e-4, 3e-4]))
    # Ground truth: every Vicon sample inside the slice, unchanged, in the Vicon frame.
    sel = (vicon.ts >= imu.ts[idx[0]]) & (vicon.ts <= imu.ts[idx[-1]])
    gt = sink.msgs["gt"]
    assert len(gt) == sel.sum() == player.counts["ground_truth/orientation"]
    np.testing.assert_array_equal([stamp_s(m.header.stamp) for m in gt], vicon.ts[sel])
    np.testing.assert_array_equal([quaternion_from_msg(m.quaternion) for m in gt],
                                  vicon.quats[sel])
    assert gt[0].header.frame_id == "vicon"
    # /clock: recording time, never going back, ending at the last stamp.
    clock = [stamp_s(m.clock) for m in sink.msgs["clock"]]
    assert np.all(np.diff(clock) > 0)
    assert clock[-1] == imu.ts[idx[-1]]
    assert "imu/data_raw 300" in player.summary()


def test_camera_frames_are_published_lazily_as_rgb8(ros, sim_sets_root, set1, tmp_path):
    import scipy.io

    s, imu, _, _ = set1
    rng = np.random.default_rng(0)
    frames = rng.integers(0, 256, (4, 6, 3, 5), dtype=np.uint8)      # H×W×3×K
    cam_ts = imu.ts[[10, 30, 50, 70, 400]]                              # the last one is past
    scipy.io.savemat(tmp_path / "cam1.mat", {"cam": frames, "ts": cam_ts[None, :]})
    player, sink, _ = play(ros, imu_file=str(s.imu_path),
                           cam_file=str(tmp_path / "cam1.mat"), rate=0.0, max_samples=100)
    cams = sink.msgs["cam"]
    assert len(cams) == 4 == player.counts["camera/image_raw"]
    for k, m in enumerate(cams):
        assert (m.height, m.width, m.encoding, m.step) == (4, 6, "rgb8", 18)
        assert m.header.frame_id == "camera_optical_frame"
        assert stamp_s(m.header.stamp) == cam_ts[k]
        np.testing.assert_array_equal(
            np.frombuffer(bytes(m.data), np.uint8).reshape(4, 6, 3), frames[..., k])
    assert sink.msgs["gt"] == []                           # no vicon_file given
    # One schedule, merged in time order across the streams (IMU first at equal stamps).
    assert np.all(np.diff(player.replay.ns) >= 0)
    assert sorted(set(player.replay.kind)) == [0, 2] and player.total == 104


def test_rate_paces_against_the_wall_clock(ros, sim_sets_root):
    _, _, wall1 = play(ros, data_root=str(sim_sets_root), set=1, rate=1.0, duration=0.6,
                       ground_truth=False)
    _, _, wall5 = play(ros, data_root=str(sim_sets_root), set=1, rate=5.0, duration=1.0,
                       ground_truth=False)
    assert 0.55 <= wall1 < 5.0, wall1
    assert 0.18 <= wall5 < 3.0, wall5


def test_loop_starts_again_with_the_same_stamps(ros, sim_sets_root):
    sink = Sink(ros)
    player = ros.add(PlayerNode, parameter_overrides=[
        Parameter("data_root", value=str(sim_sets_root)), Parameter("rate", value=0.0),
        Parameter("max_samples", value=20), Parameter("loop", value=True)])
    assert ros.spin_until(lambda: len(sink.msgs["imu"]) >= 50, 10.0)
    ts = [stamp_s(m.header.stamp) for m in sink.msgs["imu"][:50]]
    assert ts[20:40] == ts[:20] and ts[40:50] == ts[:10]
    assert player.loops >= 2 and not player.finished.done()


def test_wait_for_subscribers_times_out_and_starts(ros, sim_sets_root):
    player, sink, wall = play(ros, data_root=str(sim_sets_root), rate=0.0,
                              max_samples=10, wait_for_subscribers=3, wait_timeout=0.3)
    assert wall >= 0.3
    assert len(sink.msgs["imu"]) == 10


def test_at_rate_0_the_player_waits_for_its_consumers_as_long_as_they_start(
        ros, sim_sets_root, capfd):
    """At rate 0 it waited 10 s for a ukf that was still compiling its kernel (12-23 s)
    and replayed into nothing. Now wait_timeout's default (-1) is 600 s at rate 0 (10 s at
    a rate above 0), and it says whom it waits for and whom it starts with."""
    rate1 = ros.add(PlayerNode, parameter_overrides=[
        Parameter("data_root", value=str(sim_sets_root)), Parameter("rate", value=1.0),
        Parameter("max_samples", value=5)])
    assert rate1.wait_timeout == 10.0
    ros.executor.remove_node(rate1)
    ros.nodes.remove(rate1)
    rate1.destroy_node()
    player = ros.add(PlayerNode, parameter_overrides=[
        Parameter("data_root", value=str(sim_sets_root)), Parameter("rate", value=0.0),
        Parameter("max_samples", value=30), Parameter("ground_truth", value=False)])
    assert player.wait_timeout == 600.0
    end = time.monotonic() + 1.0
    while time.monotonic() < end:                  # no consumer yet: nothing is sent
        ros.executor.spin_once(timeout_sec=0.02)
    assert player.counts["imu/data_raw"] == 0
    topic = f"{ros.ns}/imu/data_raw"
    waiting = capfd.readouterr()
    assert (f"waiting for 1 subscriber(s) on {topic} (0 now) before replaying"
            in waiting.out + waiting.err), waiting
    late = ros.node("late_filter")                 # the consumer comes up
    got = []
    late.create_subscription(Imu, "imu/data_raw", got.append, qos_profile(0))
    ros.executor.spin_until_future_complete(player.finished, timeout_sec=30)
    assert ros.spin_until(lambda: len(got) == 30, 10.0)
    started = capfd.readouterr()
    text = started.out + started.err
    assert "starting the replay after" in text, text
    assert f"{topic} 1 subscriber(s) ({ros.ns}/late_filter)" in text, text


@pytest.mark.parametrize("params, expect", [
    ([], "data_root"),
    (["-p", "data_root:=/nonexistent/ese650"], "/nonexistent/ese650"),
    (["-p", "imu_file:=/nonexistent/imuRaw1.mat"], "no such file"),
    (["-p", "rate:=-1.0"], "rate"),
    (["-p", "imu_file:=/nonexistent.mat", "-p",
      "linear_acceleration_covariance:=[1.0, -2.0, 3.0]"], "variances"),
    (["-p", "data_root:=/nonexistent/ese650", "-p", "calibration_file:=no_such_board.yaml"],
     "no_such_board.yaml: no such calibration file"),
])
def test_bad_parameters_exit_1_with_one_error_line(capfd, params, expect):
    assert player_main(["player", "--ros-args", *params]) == 1
    out = capfd.readouterr()
    text = out.out + out.err
    assert expect in text and "Traceback" not in text
    assert len([line for line in text.splitlines() if "ERROR" in line]) == 1


def test_docs_list_every_parameter_of_both_nodes(repo_root):
    from ukf_orientation.core.filter.params import PARAMETER_SPECS
    from ukf_orientation.nodes.player_node import PLAYER_PARAMETERS
    from ukf_orientation.nodes.ukf_node import NODE_PARAMETERS

    text = (repo_root / "docs" / "nodes.md").read_text() + (
        repo_root / "docs" / "filter.md").read_text()
    for name in [*PLAYER_PARAMETERS, *PARAMETER_SPECS, *NODE_PARAMETERS]:
        assert f"| `{name}` |" in text, name


def test_calibration_file_is_used(ros, sim_sets_root, set1, tmp_path):
    from dataclasses import replace

    s, imu, _, _ = set1
    cal = replace(Calibration.datasheet(), gyro_bias=(370.0, 371.0, 372.0), source="test")
    cal.save(tmp_path / "cal.yaml")
    player, sink, _ = play(ros, data_root=str(sim_sets_root), rate=0.0, max_samples=50,
                           calibration_file=str(tmp_path / "cal.yaml"))
    # By default (rest_bias 'gyro', as the command line) the gyro bias is re-measured
    # over the initial rest period; the scales and the accelerometer bias are the file's.
    from ukf_orientation.core.data.calibration_fit import factory_then_rest

    expected = factory_then_rest(Calibration.load(tmp_path / "cal.yaml"), imu.counts, imu.ts)
    assert player.calibration == expected
    assert player.calibration.gyro_bias != (370.0, 371.0, 372.0)
    accel, gyro, _ = expected.apply(imu.counts[:50])
    got = np.array([[m.angular_velocity.x, m.angular_velocity.y, m.angular_velocity.z]
                    for m in sink.msgs["imu"]])
    np.testing.assert_array_equal(got, gyro)
    # rest_bias 'none': the file as it is
    player, sink, _ = play(ros, data_root=str(sim_sets_root), rate=0.0, max_samples=50,
                           calibration_file=str(tmp_path / "cal.yaml"), rest_bias="none")
    assert player.calibration.gyro_bias == (370.0, 371.0, 372.0)
    _, gyro, _ = Calibration.load(tmp_path / "cal.yaml").apply(imu.counts[:50])
    got = np.array([[m.angular_velocity.x, m.angular_velocity.y, m.angular_velocity.z]
                    for m in sink.msgs["imu"]])
    np.testing.assert_array_equal(got, gyro)


def test_calibration_file_by_name_and_datasheet(ros, sim_sets_root, set1, repo_root):
    """calibration_file as the ese650 profile gives it, a bare name found in the package's
    config folders (the board's file, the gyro bias re-measured at rest), and 'datasheet'
    (= empty: the datasheet scales with both rest biases)."""
    from ukf_orientation.core.data.calibration_fit import factory_then_rest

    s, imu, _, _ = set1
    player, sink, _ = play(ros, data_root=str(sim_sets_root), rate=0.0, max_samples=50,
                           calibration_file="ese650_calibration.yaml")
    board = factory_then_rest(Calibration.load(repo_root / "config" / "ese650_calibration.yaml"),
                              imu.counts, imu.ts)
    got_cal = player.calibration
    assert "from the package's ese650_calibration.yaml + rest gyro bias" in got_cal.source
    assert (got_cal.gyro_scale, got_cal.gyro_bias, got_cal.accel_scale, got_cal.accel_bias) \
        == (board.gyro_scale, board.gyro_bias, board.accel_scale, board.accel_bias)
    _, gyro, _ = board.apply(imu.counts[:50])
    got = np.array([[m.angular_velocity.x, m.angular_velocity.y, m.angular_velocity.z]
                    for m in sink.msgs["imu"]])
    np.testing.assert_array_equal(got, gyro)
    rest = Calibration.from_rest(imu.counts, imu.ts)
    for value in ("datasheet", ""):
        player, sink, _ = play(ros, data_root=str(sim_sets_root), rate=0.0, max_samples=50,
                               calibration_file=value)
        assert player.calibration == rest, value


def test_wait_topics_waits_for_the_camera_subscriber_too(ros, sim_sets_root, set1, tmp_path):
    import scipy.io

    s, imu, _, _ = set1
    frames = np.zeros((4, 6, 3, 3), dtype=np.uint8)
    scipy.io.savemat(tmp_path / "cam1.mat", {"cam": frames, "ts": imu.ts[[1, 2, 3]][None, :]})
    sink = ros.node("imu_only")
    got = []
    sink.create_subscription(Imu, "imu/data_raw", got.append, qos_profile(0))
    player = ros.add(PlayerNode, parameter_overrides=[
        Parameter("imu_file", value=str(s.imu_path)),
        Parameter("cam_file", value=str(tmp_path / "cam1.mat")),
        Parameter("rate", value=0.0), Parameter("max_samples", value=10),
        Parameter("wait_topics", value=["camera/image_raw"]),
        Parameter("wait_timeout", value=0.5)])
    t0 = time.monotonic()
    ros.executor.spin_until_future_complete(player.finished, timeout_sec=10)
    assert time.monotonic() - t0 >= 0.5            # nobody on the camera: waited it out
    assert ros.spin_until(lambda: len(got) == 10, 5.0)


def test_at_rate_1_the_player_waits_for_a_filter_started_later(ros, sim_sets_root):
    """Started in any order, nothing is lost at the start: at rate 1 the player started at
    once and a ukf started after it missed the first samples (0.6-1 % across processes)."""
    player = ros.add(PlayerNode, parameter_overrides=[
        Parameter("data_root", value=str(sim_sets_root)), Parameter("set", value=1),
        Parameter("rate", value=1.0), Parameter("max_samples", value=40),
        Parameter("ground_truth", value=False)])
    end = time.monotonic() + 1.0                  # the "filter" comes up a second later
    while time.monotonic() < end:
        ros.executor.spin_once(timeout_sec=0.02)
    sink = Sink(ros)
    ros.executor.spin_until_future_complete(player.finished, timeout_sec=30.0)
    assert player.finished.done()
    assert ros.spin_until(lambda: len(sink.msgs["imu"]) >= 40, 5.0), len(sink.msgs["imu"])
    assert player.counts["imu/data_raw"] == 40


def test_rate0_follows_the_consumers_output_and_ends_after_it(ros, sim_root):
    """follow_topic: at rate 0 the player never runs more than follow_lead (stamp time)
    ahead of the newest estimate heard on `orientation`, and finishes only once that
    estimate has reached its last sample (a launch that ends with the player then ends
    after the filter). A consumer here answers every IMU sample, but only after it was
    let go, so the player must park and wait."""

    consumer = ros.node("consumer")
    held: list = []
    leads: list = []
    pub = consumer.create_publisher(QuaternionStamped, "orientation", qos_profile(100))
    consumer.create_subscription(Imu, "imu/data_raw", lambda m: held.append(m.header.stamp),
                                 qos_profile(0))
    player = ros.add(PlayerNode, parameter_overrides=[
        Parameter("data_root", value=str(sim_root)), Parameter("rate", value=0.0),
        Parameter("camera", value=False), Parameter("ground_truth", value=False),
        Parameter("max_samples", value=400), Parameter("follow_lead", value=0.2)])
    assert ros.spin_until(lambda: pub.get_subscription_count() == 1, 10.0)
    answered = None
    end = time.monotonic() + 60.0
    while not player.finished.done() and time.monotonic() < end:
        ros.executor.spin_once(timeout_sec=0.01)
        if player.follow.sent_ns is not None and answered is not None:
            leads.append(player.follow.sent_ns - answered)
        draining = getattr(player, "_drain_start", None) is not None
        if len(held) >= 30 or (held and (player._parked or draining)):   # in batches
            for st in held:
                msg = QuaternionStamped()
                msg.header.stamp = st
                msg.quaternion.w = 1.0
                pub.publish(msg)
                answered = st.sec * 10**9 + st.nanosec
            held.clear()
    assert player.finished.done() and player.counts["imu/data_raw"] == 400
    assert player.follow_waits > 0                   # it did wait for the consumer
    # never more than follow_lead (0.2 s) + one batch of 30 samples ahead (100 Hz)
    assert max(leads) <= 0.2e9 + 0.31e9, max(leads) / 1e9
    assert player.follow.heard_ns == player.follow.sent_ns   # it ended after the last answer
    assert not player.follow.off                     # and never gave up following


def test_rate0_waits_for_the_stitchers_output_before_each_frame(ros, sim_root):
    """follow_camera_topic: at rate 0 the player never has more than follow_camera_frames
    frames out that the camera's consumer has not answered on `camera/orientation` (the
    stitcher's output, one per frame stitched), the IMU waiting with them, and finishes
    only once the last frame is answered. Without it a stitcher slower than the filter
    fell behind (run --processes under load: 407 of 900 frames stitched, 115 too old)."""
    consumer = ros.node("stitcher_like")
    held: list = []
    most = [0]
    pub = consumer.create_publisher(QuaternionStamped, "camera/orientation", qos_profile(100))
    consumer.create_subscription(Image, "camera/image_raw",
                                 lambda m: held.append(m.header.stamp), qos_profile(0))
    consumer.create_subscription(Imu, "imu/data_raw", lambda m: None, qos_profile(0))
    player = ros.add(PlayerNode, parameter_overrides=[
        Parameter("data_root", value=str(sim_root)), Parameter("rate", value=0.0),
        Parameter("ground_truth", value=False), Parameter("max_samples", value=400),
        Parameter("follow_camera_frames", value=4),
        Parameter("wait_topics", value=["camera/image_raw"])])
    assert ros.spin_until(lambda: pub.get_subscription_count() == 1, 10.0)
    end = time.monotonic() + 60.0
    while not player.finished.done() and time.monotonic() < end:
        ros.executor.spin_once(timeout_sec=0.01)
        most[0] = max(most[0], player.camera_follow.unheard)
        draining = getattr(player, "_drain_start", None) is not None
        if held and (player._parked or draining):       # answers only when waited for
            msg = QuaternionStamped()
            msg.header.stamp = held[-1]          # one answer passes every frame before it
            msg.quaternion.w = 1.0
            pub.publish(msg)
            held.clear()
    frames = player.counts["camera/image_raw"]
    assert player.finished.done() and player.counts["imu/data_raw"] == 400
    assert frames == 60                            # 4 s of a 15 fps camera
    assert player.follow_waits > 0 and most[0] == 4, most   # it did wait, 4 frames out
    assert player.camera_follow.caught_up()        # it ended after the last answer
    assert not player.camera_follow.off


def test_rate0_without_a_consumer_output_is_not_held_up(ros, sim_root):
    """No publisher on follow_topic (a recorder only): the replay runs as before."""
    player, sink, _ = play(ros, data_root=str(sim_root), rate=0.0, camera=False,
                           ground_truth=False, max_samples=300)
    assert player.counts["imu/data_raw"] == 300 and player.follow_waits == 0
