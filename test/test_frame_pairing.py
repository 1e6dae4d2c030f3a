"""The stitcher's pairing policy (core, no ROS): frames wait for their orientation however
far the camera runs ahead; only memory bounds the queue."""
import numpy as np
import pytest

from ukf_orientation.core import quaternion as quat
from ukf_orientation.core.panorama.frame_pairing import OVERFLOW, TOO_OLD, FramePairing
from ukf_orientation.core.panorama.projection import ProjectionError


def q_at(t):
    return quat.from_euler([0.0, 0.0, 0.5 * t])


def test_frames_far_ahead_of_the_estimates_wait_and_are_paired_in_order():
    p = FramePairing(capacity=5000, max_pending=30)
    # 30 frames (2 s at 15 fps) arrive before any estimate: all wait, none dropped
    for k in range(30):
        paired, dropped = p.add_frame(1.0 + k / 15, f"frame{k}", tag=k)
        assert paired is None and dropped == []
    assert p.pending == 30
    got = []
    for i in range(0, 400):             # estimates at 100 Hz from 1.0 s: frames resolve
        t = 1.0 + 0.01 * i
        reset, paired, dropped = p.add_orientation(t, q_at(t))
        assert not reset and not dropped
        got += paired
    assert [g.tag for g in got] == list(range(30)) and p.pending == 0
    for g in got:                       # slerp between the neighbouring estimates
        assert float(quat.angle_between(q_at(g.stamp), g.q)) < 1e-9
    # a frame inside the estimates pairs at once; one before them is too old
    paired, dropped = p.add_frame(2.005, "late")
    assert paired is not None and paired.frame == "late" and not dropped
    paired, dropped = p.add_frame(0.5, "old")
    assert paired is None and [d.reason for d in dropped] == [TOO_OLD]


def test_only_memory_bounds_the_queue():
    p = FramePairing(capacity=100, max_pending=3)
    p.add_orientation(0.0, q_at(0.0))
    drops = []
    for k in range(5):
        drops += p.add_frame(10.0 + k, k)[1]
    assert [d.reason for d in drops] == [OVERFLOW, OVERFLOW] and p.pending == 3
    assert [d.stamp for d in drops] == [10.0, 11.0]          # the oldest first
    p.max_pending = 1
    assert [d.stamp for d in p.trim()] == [12.0, 13.0] and p.pending == 1
    assert p.clear_pending() == 1 and p.pending == 0


def test_a_jump_back_resets_the_estimates_and_old_waiting_frames_become_too_old():
    p = FramePairing(capacity=100, max_pending=10, reset_jump=1.0)
    for t in (100.0, 100.01):
        p.add_orientation(t, q_at(t))
    p.add_frame(101.0, "waits")
    reset, paired, dropped = p.add_orientation(5.0, q_at(5.0))      # a loop restarts
    assert reset and not paired and not dropped and p.pending == 1
    reset, paired, dropped = p.add_orientation(5.01, q_at(5.01))
    assert not reset and p.pending == 1       # 101 s is still ahead of the new stream


def test_bad_estimates_raise_and_change_nothing():
    p = FramePairing()
    p.add_frame(1.0, "f")
    with pytest.raises(ProjectionError):
        p.add_orientation(2.0, [0.0, 0.0, 0.0, 0.0])
    assert p.pending == 1 and len(p.orientations) == 0
