"""The consumers' outputs the ``player`` node follows: the filter's (``follow_topic``, the
ukf node's ``orientation``) and the camera's consumer's (``follow_camera_topic``, the
stitcher's ``camera/orientation``). The decisions are
:class:`~ukf_orientation.core.data.playback.FollowState` and
:class:`~ukf_orientation.core.data.playback.FrameWindow` (no ROS); this module only takes
the newest stamp from each topic.

The subscriptions live on a hidden helper node that no executor spins: the newest message
(KEEP_LAST 1) is taken only when the replay might be too far ahead, at the end and every
0.5 s. A callback for every estimate cost the one-process pipeline a fifth of its
throughput.
"""
from __future__ import annotations

import time
from typing import Callable

import rclpy
from geometry_msgs.msg import QuaternionStamped

from ..core.data.playback import FOLLOW_STALL, FollowState, FrameWindow
from ..core.timestamps import NS_PER_S
from ._common import qos_profile

__all__ = ["Followers", "CAMERA_END_QUIET"]

#: At the end: seconds without a new stamp from the camera's consumer after which the
#: frames it has not answered count as skipped or dropped by it (every_nth_frame), not as
#: still on their way (whatever is still queued, a consumer stopped then drains itself).
CAMERA_END_QUIET = 1.0


class Followers:
    """What the replay follows: :attr:`imu` (a :class:`FollowState`, None when
    ``imu_topic`` is empty) and :attr:`camera` (a :class:`FrameWindow`, None when
    ``camera_topic`` is empty). Each is followed only while its topic has a publisher and
    until it stalls (then ``off``)."""

    def __init__(self, node, imu_topic: str, lead_ns: int, camera_topic: str,
                 frames: int) -> None:
        now = time.monotonic()
        self.imu = FollowState(lead_ns, now=now) if imu_topic else None
        self.camera = FrameWindow(frames, now) if camera_topic else None
        self._node = rclpy.create_node(
            f"_{node.get_name()}_follow", context=node.context,
            namespace=node.get_namespace(), enable_rosout=False,
            start_parameter_services=False)
        self._subs = {}
        self._filter_done_at: float | None = None     # (done: the camera's quiet time)
        for what, topic in (("imu", imu_topic), ("camera", camera_topic)):
            if topic:
                self._subs[what] = self._node.create_subscription(
                    QuaternionStamped, topic, lambda _msg: None, qos_profile(1))

    def topic_name(self, what: str) -> str:
        return self._subs[what].topic_name

    def _state(self, what: str):
        return self.imu if what == "imu" else self.camera

    def following(self, what: str) -> bool:
        state = self._state(what)
        return (state is not None and not state.off
                and self._subs[what].get_publisher_count() > 0)

    def poll(self, what: str) -> None:
        """Take the newest stamp on ``what``'s topic, if one came since the last take."""
        sub = self._subs.get(what)
        if sub is None:
            return
        with sub.handle:
            taken = sub.handle.take_message(sub.msg_type, sub.raw)
        if taken is not None:
            st = taken[0].header.stamp
            self._state(what).heard(st.sec * NS_PER_S + st.nanosec, time.monotonic())

    def holds(self, lead_ns: int, frames: int | None,
              frame_next: Callable[[], bool]) -> bool:
        """Whether the replay must wait before its next turn: the filter's output more
        than ``lead_ns`` behind, or ``frames`` frames (None: the window) sent that the
        camera's consumer has not reached and the next turn holds a frame
        (``frame_next()``). What was heard already is used first; a take only when it
        might be too far ahead."""
        f, c = self.imu, self.camera
        if f is not None and f.ahead_by_more_than(lead_ns):
            self.poll("imu")
            if f.ahead_by_more_than(lead_ns) and self.following("imu"):
                return True
        if c is not None and c.ahead(frames) and frame_next():
            self.poll("camera")
            return c.ahead(frames) and self.following("camera")
        return False

    def check(self, waiting: bool) -> list[str]:
        """Every 0.5 s: give up following an output that made no progress for
        FOLLOW_STALL s while the replay waits for it; one warning per output given up."""
        warnings = []
        now = time.monotonic()
        for what in self._subs:
            self.poll(what)
            state = self._state(what)
            if self.following(what) and state.stalled(now, waiting):
                heard = ("nothing" if state.heard_ns is None
                         else f"stamp {state.heard_ns / NS_PER_S:.6f}")
                left = (f", {state.unheard} frame(s) not reached" if what == "camera"
                        else "")
                warnings.append(
                    f"{self.topic_name(what)}: no progress for {FOLLOW_STALL:g} s (heard "
                    f"{heard}, sent {state.sent_ns / NS_PER_S:.6f}{left}): not followed "
                    f"any more")
                state.off = True
        return warnings

    def done(self) -> bool:
        """At the end: every output followed has reached the last message sent (the
        camera's: or it has been quiet for :data:`CAMERA_END_QUIET` s, counted from the
        filter's catching up too: before that the stitcher may wait for estimates)."""
        for what in self._subs:         # the filter's first
            state = self._state(what)
            if not self.following(what) or state.sent_ns is None:
                continue
            self.poll(what)
            if not state.caught_up():
                if what == "camera":
                    now = time.monotonic()
                    if self._filter_done_at is None:
                        self._filter_done_at = now
                    if (state.stalled(now, True, CAMERA_END_QUIET)
                            and now - self._filter_done_at > CAMERA_END_QUIET):
                        continue
                return False
        return True

    def destroy(self) -> None:
        self._node.destroy_node()
