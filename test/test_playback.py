"""The player's pacing decisions without ROS: core.data.playback (schedule cursor, due
stamps, acknowledgement window, following the consumers) and bags.playback (a bag's
topics, main topic and messages in turns)."""
from __future__ import annotations

import pytest
import yaml

from ukf_orientation.bags import BagWriter, jazzy_typestore, offered_qos, open_bag
from ukf_orientation.bags.playback import BagPlayback, published_name
from ukf_orientation.core.data.playback import (
    ACK_WINDOW, FOLLOW_STALL, FollowState, FrameWindow, ScheduleCursor, ack_window, due_ns,
)
from ukf_orientation.core.data.replay import CAMERA, IMU, VICON


def test_cursor_turn_ends_with_the_next_imu_event_and_the_rest_at_the_end():
    ns = [0, 0, 5, 10, 10, 20, 30]
    kind = [IMU, VICON, CAMERA, VICON, IMU, CAMERA, CAMERA]
    c = ScheduleCursor(ns, kind)
    assert c.total == 7 and c.first_ns == 0 and not c.at_end
    assert list(c.next_turn()) == [0]
    assert list(c.next_turn()) == [1, 2, 3, 4]
    assert list(c.next_turn()) == [5, 6]          # no IMU left: the rest
    assert c.at_end and list(c.next_turn()) == []
    c.rewind()
    assert c.position == 0 and list(c.next_turn()) == [0]


def test_cursor_due_takes_every_event_stamped_up_to_the_due_stamp():
    c = ScheduleCursor([0, 10, 10, 20, 30], [IMU] * 5)
    assert list(c.due(-1)) == []
    assert list(c.due(10)) == [0, 1, 2]
    assert list(c.due(10.5)) == []
    assert list(c.due(1e12)) == [3, 4] and c.at_end


def test_due_ns_scales_wall_time_by_the_replay_speed():
    assert due_ns(1_000, 0.5, 1.0) == 1_000 + 500_000_000
    assert due_ns(1_000, 0.5, 4.0) == 1_000 + 2_000_000_000
    assert due_ns(1_000, 3.0, 0.0) == 1_000


@pytest.mark.parametrize("depth, keep_all, window", [
    (10000, False, ACK_WINDOW), (100, False, 50), (1, False, 1), (3, False, 1),
    (0, False, ACK_WINDOW), (10, True, ACK_WINDOW)])
def test_ack_window_is_half_the_history_at_most_the_window(depth, keep_all, window):
    assert ack_window(depth, keep_all) == window


def test_follow_lead_counts_from_the_start_until_something_is_heard():
    f = FollowState(lead_ns=100, start_ns=1_000, now=0.0)
    assert not f.ahead_by_more_than(0)            # nothing sent yet
    assert f.caught_up()
    f.sent(1_150)
    assert f.lead() == 150 and f.ahead_by_more_than(100) and not f.ahead_by_more_than(150)
    assert not f.caught_up()
    f.heard(1_100, now=1.0)
    assert f.lead() == 50 and not f.ahead_by_more_than(100)
    f.heard(1_150, now=2.0)
    assert f.caught_up() and f.lead() == 0
    f.off = True
    f.sent(9_999)
    assert not f.ahead_by_more_than(0)            # given up: never ahead


def test_follow_stalls_only_while_waiting_without_progress():
    f = FollowState(lead_ns=0, start_ns=0, now=0.0)
    f.sent(500)
    f.heard(100, now=1.0)
    late = 1.0 + FOLLOW_STALL + 0.1
    assert not f.stalled(late, waiting=False)
    assert not f.stalled(1.0 + FOLLOW_STALL - 0.1, waiting=True)
    assert f.stalled(late, waiting=True)
    f.heard(100, now=late)                        # the same stamp again: no progress
    assert f.stalled(late, waiting=True)
    f.heard(200, now=late)                        # progress resets the clock
    assert not f.stalled(late + 1.0, waiting=True)
    f.heard(500, now=late + 10)
    assert not f.stalled(late + 100, waiting=True)    # caught up: nothing to wait for


def test_cursor_says_whether_the_next_turn_holds_a_frame():
    c = ScheduleCursor([0, 5, 10, 20, 30], [IMU, CAMERA, IMU, IMU, CAMERA])
    assert not c.turn_holds(CAMERA)               # [0]
    c.next_turn()
    assert c.turn_holds(CAMERA) and c.position == 1   # [5, 10]: looked at, not taken
    c.next_turn()
    assert not c.turn_holds(CAMERA)               # [20]
    c.next_turn()
    assert c.turn_holds(CAMERA)                   # [30]: the rest
    c.next_turn()
    assert not c.turn_holds(CAMERA)               # at the end


def test_frame_window_holds_the_frames_the_consumer_has_not_reached():
    w = FrameWindow(frames=3, now=0.0)
    assert not w.ahead() and w.caught_up()        # nothing sent
    for ns in (100, 200, 300):
        w.sent(ns, now=1.0)
    assert w.ahead() and w.unheard == 3 and not w.caught_up()
    w.heard(150, now=2.0)                         # the first frame stitched (a later stamp
    assert w.unheard == 2 and not w.ahead()       # passes it: skipped frames do not hold)
    assert w.ahead(2) and not w.ahead(3)
    w.heard(300, now=3.0)
    assert w.caught_up() and w.heard_ns == 300
    w.sent(400, now=4.0)
    w.heard(10_000, now=5.0)                      # newer than every frame sent: a stamp of
    assert w.unheard == 1 and w.heard_ns == 300   # another pass, ignored
    w.off = True
    for ns in (500, 600, 700):
        w.sent(ns, now=6.0)
    assert not w.ahead()                          # given up: never holds the replay


def test_frame_window_stalls_from_the_first_frame_not_reached():
    w = FrameWindow(frames=1, now=0.0)
    w.sent(100, now=50.0)                         # the clock starts with this frame
    assert not w.stalled(50.0 + FOLLOW_STALL - 0.1, waiting=True)
    assert not w.stalled(50.0 + FOLLOW_STALL + 0.1, waiting=False)
    assert w.stalled(50.0 + FOLLOW_STALL + 0.1, waiting=True)
    w.heard(100, now=60.0)
    assert not w.stalled(1000.0, waiting=True)    # caught up: nothing to wait for
    w.sent(200, now=70.0)
    w.rewind(now=80.0)                            # a loop: the pass's frames forgotten
    assert w.caught_up() and w.sent_ns is None and not w.stalled(1000.0, waiting=True)


def _string(text: str) -> bytes:
    ts = jazzy_typestore()
    msg = ts.types["std_msgs/msg/String"](data=text)
    return bytes(ts.serialize_cdr(msg, "std_msgs/msg/String"))


def _bag(path, with_clock=False):
    with BagWriter(path) as w:
        imu = w.add_topic("/imu/data_raw", "std_msgs/msg/String")
        other = w.add_topic("/other", "std_msgs/msg/String",
                            [offered_qos(reliability="best_effort",
                                         durability="transient_local")])
        for ns, conn, text in [(1, other, "a"), (2, imu, "i0"), (3, other, "b"),
                               (4, other, "c"), (5, imu, "i1"), (6, other, "d")]:
            w.write(conn, ns, _string(text))
        if with_clock:
            w.write(w.add_topic("/clock", "rosgraph_msgs/msg/Clock"), 7,
                    bytes(jazzy_typestore().serialize_cdr(
                        jazzy_typestore().types["rosgraph_msgs/msg/Clock"](
                            clock=jazzy_typestore().types["builtin_interfaces/msg/Time"](
                                sec=0, nanosec=7)), "rosgraph_msgs/msg/Clock")))
    return path


def test_bag_playback_topics_main_topic_and_turns(tmp_path):
    pb = BagPlayback(open_bag(_bag(tmp_path / "b")))
    try:
        assert pb.main == "/imu/data_raw" and pb.main_type == "std_msgs/msg/String"
        assert pb.total == 6 and not pb.has_clock
        by = {t.topic: t for t in pb.topics}
        assert by["/other"].name == "other" and by["/other"].best_effort
        assert by["/other"].transient_local and not by["/other"].image
        assert not by["/imu/data_raw"].best_effort
        turns = [[ns for _, ns, _ in pb.next_turn()] for _ in range(4)]
        assert turns == [[1, 2], [3, 4, 5], [6], []]
        assert pb.peek() is None and pb.error is None
        pb.rewind()
        assert [ns for _, ns, _ in pb.due(3)] == [1, 2, 3]
        assert pb.peek()[1] == 4                  # looked at, not taken
        assert [ns for _, ns, _ in pb.due(3.5)] == []
        assert [m[2] for m in pb.due(10)][-1] == _string("d")   # the stored bytes
    finally:
        pb.close()


def test_bag_playback_with_its_own_clock(tmp_path):
    pb = BagPlayback(open_bag(_bag(tmp_path / "b", with_clock=True)))
    try:
        assert pb.has_clock and published_name("/clock") == "/clock"
        assert published_name("/ns/imu") == "ns/imu"
    finally:
        pb.close()


def test_bag_playback_damaged_storage_returns_what_came_before_and_keeps_the_error(tmp_path):
    path = _bag(tmp_path / "b")
    meta_file = path / "metadata.yaml"
    meta = yaml.safe_load(meta_file.read_text())
    info = meta["rosbag2_bagfile_information"]
    for t in info["topics_with_message_count"]:
        if t["topic_metadata"]["name"] == "/other":
            t["message_count"] += 2           # metadata lists more than the storage holds
    info["message_count"] += 2
    meta_file.write_text(yaml.safe_dump(meta))
    pb = BagPlayback(open_bag(path))
    try:
        assert [ns for _, ns, _ in pb.due(100)] == [1, 2, 3, 4, 5, 6]
        assert pb.error is not None and "damaged" in str(pb.error)
        pb.rewind()
        assert pb.peek() is None                  # not after an error
    finally:
        pb.close()
