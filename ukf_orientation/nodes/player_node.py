"""The ``player`` node: replays an ESE 650 recording as ROS 2 messages.

Publishes, merged in time order and stamped with the recording's own ``ts``:

* ``imu/data_raw`` (``sensor_msgs/Imu``): calibrated, SI, body frame; no orientation
  (``orientation_covariance[0] = -1``); samples where the gyro is frozen (the known fault,
  see :mod:`ukf_orientation.core.data.calibration`) keep their recorded values but carry
  ``angular_velocity_covariance[0] = -1`` ("no angular-velocity data"), which the ``ukf``
  node treats as gyro missing;
* ``camera/image_raw`` (``sensor_msgs/Image``, rgb8), one frame at a time from the loaded
  camera array (never all frames as messages);
* ``ground_truth/orientation`` (``geometry_msgs/QuaternionStamped``) when Vicon exists;
* ``/clock`` (``rosgraph_msgs/Clock``) with the recording time, before each newer stamp, so
  that other nodes can run with ``use_sim_time``.

``imu/data_raw`` is always published; the other three only while they have a matched
subscriber (a frame nobody wants is not even copied). The summary counts what was sent.

Pacing uses the steady wall clock (never ROS time, so ``use_sim_time`` on the player itself
changes nothing). ``rate`` 0 publishes one message per executor turn after its subscribers
are matched: in one process with one executor that alternates with the subscribers'
callbacks, so nothing queues up. Across processes a faster player runs ahead: the
subscriber's RELIABLE KEEP_ALL queue (the ukf node's default) takes up to 5000 unread
samples (Fast DDS's default resource limit), and what it refuses beyond that stays in the
player's KEEP_LAST history (``qos_depth``, 10000) and is sent again, so nothing is lost
unless a consumer falls behind by more than both together. At rate 0 the replay also waits
for what its consumers make of it (:mod:`._follow`): the filter's ``orientation``
(``follow_topic``) and the stitcher's ``camera/orientation`` (``follow_camera_topic``).

The messages are built once, as serialized bytes, by
:class:`~ukf_orientation.conversions.replay.ReplayMessages` (the same code
``ukf-orientation convert`` stores in a bag) and published as such.

With ``bag`` set (instead of ``data_root`` / ``imu_file``) it replays a rosbag2 bag (mcap
or sqlite3, e.g. from ``ukf-orientation convert`` or the ``recorder`` node) with the same
``rate``, ``loop`` and ``/clock`` behaviour: every topic of the bag is published with the
type its metadata names, as the stored serialized bytes (never decoded), read one message
at a time; topic names are made relative to the player's namespace (the leading ``/``
dropped, except ``/clock``); ``/clock`` follows the bag's log time (unless the bag holds a
``/clock`` topic, which is then replayed like any other). At rate 0 one message of the
bag's main topic (``imu/data_raw`` if it has one, else its busiest topic) is published per
executor turn, with the messages before it. A bad bag ends the node with one error line
(exit 1). Parameters: docs/nodes.md; bags: docs/bags.md.
"""
from __future__ import annotations

import time

import numpy as np
import rclpy.node
from geometry_msgs.msg import QuaternionStamped
from rclpy.clock import Clock, ClockType
from rclpy.duration import Duration
from rclpy.qos import DurabilityPolicy, HistoryPolicy, ReliabilityPolicy
from rclpy.task import Future
from rosgraph_msgs.msg import Clock as ClockMsg
from sensor_msgs.msg import Image, Imu

from ..conversions.cdr import header_stamp_ns
from ..conversions.imu import diagonal_covariance
from ..conversions.msgtypes import MessageTypeError, message_class
from ..conversions.replay import KIND_TOPIC, TOPICS, ReplayMessages
from ..conversions.stamp import NS_PER_S, nanoseconds_to_stamp
from ..core.data.playback import ScheduleCursor, ack_window, due_ns
from ..core.data.replay import CAMERA as _CAMERA
from ..core.data.replay import IMU as _IMU
from ..core.data.replay import VICON as _VICON
from ..core.data.replay import load_replay
from ._common import (
    NodeError, create_output, declare_table, frame_id_problem, given_parameters, qos_profile,
    run_node, use_packaged_dds_profile, warn_unknown_parameters,
)
from ._follow import Followers
from .parameter_tables import MAT_ONLY_PARAMETERS, PLAYER_PARAMETERS

__all__ = ["PlayerNode", "main", "PLAYER_PARAMETERS", "TOPICS"]

#: wait_timeout -1: seconds the player waits for its subscribers at rate 0 (a consumer it
#: paces to may take long to start: without a compiled kernel the ukf node took 12-23 s,
#: and the player had started into nothing after 10 s) and at a rate above 0.
RATE0_WAIT_TIMEOUT = 600.0
WAIT_TIMEOUT = 10.0
#: Seconds between two "waiting for subscribers" lines.
WAIT_LOG_PERIOD = 10.0

_PERIOD = 0.002               # timer period (s) when replaying at a speed > 0


class PlayerNode(rclpy.node.Node):
    """Replays one recording or bag; ``finished`` completes when it is done (never with
    loop). What to publish next comes from :class:`~ukf_orientation.core.data.playback.
    ScheduleCursor` (a recording, messages from :class:`~ukf_orientation.conversions.replay.
    ReplayMessages`) or :class:`~ukf_orientation.bags.playback.BagPlayback` (a bag)."""

    def __init__(self, **kwargs):
        super().__init__("player", **kwargs)
        p = self.params = declare_table(self, PLAYER_PARAMETERS, read_only=True)
        warn_unknown_parameters(self)     # a misspelt one would just not take effect
        self.finished = Future()
        self.exit_code = 0
        #: replay speed (the ``rate`` parameter, as ``ros2 bag play --rate``); 0: as fast
        #: as the subscribers take it
        self.speed = float(p["rate"])
        self.loops = 0
        self._last_clock = -1
        self._clock_msg = ClockMsg()
        self._steady = Clock(clock_type=ClockType.STEADY_TIME)
        self._pub_clock = None
        self.playback = self.cursor = None
        self._warnings: list[str] = []
        if p["bag"]:
            self._setup_bag(p)
        else:
            self._setup_mat(p)
        if p["publish_clock"] and self._pub_clock is None:
            self._pub_clock = create_output(self, ClockMsg, TOPICS["clock"],
                                            qos_profile(int(p["qos_depth"])))
            self.counts.setdefault(TOPICS["clock"], 0)

        wait = int(p["wait_for_subscribers"])
        self._wait_for = 1 if wait < 0 else wait
        timeout = float(p["wait_timeout"])
        #: seconds the player waits for its subscribers at most (wait_timeout; -1 resolved)
        self.wait_timeout = (timeout if timeout >= 0.0
                             else RATE0_WAIT_TIMEOUT if self.speed == 0 else WAIT_TIMEOUT)
        self._wait_logged = None        # steady time of the last "waiting for" line
        self._extra_wait = [t.strip("/") for t in p["wait_topics"] if t.strip("/")]
        self._t_created = time.monotonic()
        self._unacked: dict = {}
        #: speed 0: turns spent waiting for acknowledgements (see _acked_enough)
        self.ack_waits = 0
        self._timer = self.create_timer(0.01, self._wait_tick, clock=self._steady)
        self._setup_follow(p)
        self.get_logger().info(self._describe())
        for w in self._warnings:
            self.get_logger().warning(f"player: {self.source}: {w}")

    # ---- following the consumers' output ------------------------------------------------
    def _setup_follow(self, p: dict) -> None:
        """``follow_topic`` and ``follow_camera_topic``: :attr:`follow` (the filter's
        output, a :class:`~ukf_orientation.core.data.playback.FollowState`) and
        :attr:`camera_follow` (the stitcher's, a :class:`~ukf_orientation.core.data.
        playback.FrameWindow`), each None when not followed (:mod:`._follow`)."""
        self._followers = self.follow = self.camera_follow = None
        self._parked = False
        self._park_timer = None
        #: speed 0: times the replay waited for the consumers (follow_topic and the camera's)
        self.follow_waits = 0
        imu = str(p["follow_topic"]).strip()
        if self.playback is not None and self.playback.main_type != "sensor_msgs/msg/Imu":
            imu = ""                # stamps are read from the replayed Imu headers
        cam = (str(p["follow_camera_topic"]).strip()
               if self.playback is None and self._pub_cam is not None else "")
        if not (imu or cam):
            return
        f = self._followers = Followers(self, imu, int(float(p["follow_lead"]) * NS_PER_S),
                                        cam, int(p["follow_camera_frames"]))
        self.follow, self.camera_follow = f.imu, f.camera
        self._follow_timer = self.create_timer(0.5, self._follow_check, clock=self._steady)

    def _too_far_ahead(self, lead_ns: int, frames: int | None = None) -> bool:
        f = self._followers
        return f is not None and f.holds(lead_ns, frames, self._frame_next)

    def _frame_next(self) -> bool:
        return self.cursor is not None and self.cursor.turn_holds(_CAMERA)

    def _park(self) -> None:
        """Speed 0: stop the fast tick until the consumers catch up (polled every 2 ms)."""
        self._parked = True
        self.follow_waits += 1
        self._timer.cancel()
        self._park_timer = self.create_timer(0.002, self._park_tick, clock=self._steady)

    def _park_tick(self) -> None:
        c = self.camera_follow
        if not self._too_far_ahead(self.follow.lead_ns // 2 if self.follow else 0,
                                   c.frames // 2 + 1 if c else None):
            self._unpark()          # caught up, or the consumer's publisher went away

    def _unpark(self) -> None:
        self._parked = False
        self._park_timer.cancel()
        self.destroy_timer(self._park_timer)
        self._park_timer = None
        if not self.finished.done():
            self._timer.reset()

    def _follow_check(self) -> None:
        """Every 0.5 s: give up following an output that made no progress for
        FOLLOW_STALL s while the replay waits for it."""
        waiting = self._parked or getattr(self, "_drain_start", None) is not None
        warnings = self._followers.check(waiting)
        for w in warnings:
            self.get_logger().warning(w)
        if warnings and self._parked:
            self._unpark()

    def _follow_done(self) -> bool:
        """At the end: the consumers' outputs have reached the last IMU sample and the
        last camera frame sent."""
        return self._followers is None or self._followers.done()

    # ---- .mat recordings ----------------------------------------------------------------
    def _setup_mat(self, p: dict) -> None:
        gyro_cov = self._covariance(p, "angular_velocity_covariance")
        accel_cov = self._covariance(p, "linear_acceleration_covariance")
        for name in ("imu_frame", "camera_frame", "ground_truth_frame"):
            problem = frame_id_problem(name, p[name])
            if problem:
                raise NodeError(f"player: {problem}")
        r = self.replay = load_replay(
            data_root=p["data_root"], set=int(p["set"]), imu_file=p["imu_file"],
            cam_file=p["cam_file"], vicon_file=p["vicon_file"], camera=bool(p["camera"]),
            ground_truth=bool(p["ground_truth"]), calibration_file=p["calibration_file"],
            rest_bias=str(p["rest_bias"]),
            start=float(p["start"]), duration=float(p["duration"]),
            max_samples=int(p["max_samples"]), who="player")
        self.calibration = r.calibration
        self.source = r.source
        self.imu_ts, self.gyro_valid = r.imu_ts, r.gyro_valid
        self._warnings = r.warnings
        self.total = r.total
        self.cursor = ScheduleCursor(r.ns, r.kind)
        self._messages = ReplayMessages(
            r, imu_frame=p["imu_frame"], camera_frame=p["camera_frame"],
            ground_truth_frame=p["ground_truth_frame"], gyro_cov=gyro_cov,
            accel_cov=accel_cov)
        qos = qos_profile(int(p["qos_depth"]))
        self._pub_imu = create_output(self, Imu, TOPICS["imu"], qos)
        self._pub_cam = self._pub_gt = None
        if r.cam is not None:
            self._pub_cam = create_output(
                self, Image, TOPICS["camera"], qos_profile(int(p["image_qos_depth"])))
        if r.gt is not None:
            self._pub_gt = create_output(self, QuaternionStamped, TOPICS["ground_truth"],
                                         qos)
        #: event kind → its publisher
        self._kind_pub = {_IMU: self._pub_imu, _VICON: self._pub_gt, _CAMERA: self._pub_cam}
        self.counts = {TOPICS[k]: 0 for k in ("imu", "camera", "ground_truth", "clock")}
        self._main_pub = self._pub_imu

    @staticmethod
    def _covariance(p: dict, name: str) -> np.ndarray:
        v = p[name]
        try:
            d = np.asarray(v, dtype=np.float64).reshape(-1)
        except (TypeError, ValueError):
            d = np.zeros(0)
        if d.size != 3 or not np.isfinite(d).all() or (d < 0).any():
            raise NodeError(f"player: '{name}' must be 3 variances >= 0 (body x, y, z), got "
                            f"{list(v) if not isinstance(v, str) else v!r}")
        return diagonal_covariance(d)

    # ---- bags ---------------------------------------------------------------------------
    def _setup_bag(self, p: dict) -> None:
        from ..bags import open_bag
        from ..bags.playback import BagPlayback

        others = [k for k in ("data_root", "imu_file") if p[k]]
        if others:
            raise NodeError(f"player: 'bag' and {' and '.join(repr(k) for k in others)} "
                            f"are mutually exclusive: give one source")
        given = given_parameters(self)
        unused = [k for k in MAT_ONLY_PARAMETERS if k in given]
        if unused:         # a bag is replayed whole, as recorded: say what is not taken
            self.get_logger().warning(
                f"player: with 'bag' these parameters do not apply and are ignored: "
                f"{', '.join(unused)} (the bag is replayed whole, its messages as recorded)")
        bag = open_bag(p["bag"])
        self.playback = pb = BagPlayback(bag)
        self.source = str(bag.path)
        self.calibration = None
        self.total = pb.total
        self._pubs = {}
        self.counts = {}
        try:
            for t in pb.topics:
                qos = qos_profile(int(p["image_qos_depth"] if t.image else p["qos_depth"]))
                # keep what the recording's publisher offered where it matters
                if t.best_effort:
                    qos.reliability = ReliabilityPolicy.BEST_EFFORT
                if t.transient_local:
                    qos.durability = DurabilityPolicy.TRANSIENT_LOCAL
                self._pubs[t.topic] = create_output(self, message_class(t.msgtype),
                                                    t.name, qos)
                self.counts[t.name] = 0
        except MessageTypeError as exc:
            pb.close()
            raise NodeError(f"player: {bag.path}: {exc}") from None
        # the bag's own /clock is replayed as it is; else /clock follows the log times
        self._bag_clock = not pb.has_clock
        self._main_pub = self._pubs[pb.main]
        self._names = {t.topic: t.name for t in pb.topics}

    def _bag_failed(self) -> bool:
        """A bag damaged in the middle: one error line, exit 1. True if it failed."""
        exc = self.playback.error
        if exc is None:
            return False
        if not self.finished.done():
            self.get_logger().error(f"player: {exc}")
            self.exit_code = 1
            try:
                self._timer.cancel()
            except Exception:  # noqa: BLE001 - the timer may already be destroyed
                pass
            self.finished.set_result(False)
        return True

    def _describe(self) -> str:
        pace = "as fast as subscribers take it" if self.speed == 0 else f"rate {self.speed:g}"
        loop = ", loop" if self.params["loop"] else ""
        if self.playback is not None:
            bag = self.playback.bag
            topics = ", ".join(f"{t.name} {t.count}" for t in bag.topics)
            return (f"player: bag {self.source} ({bag.storage}): {self.total} messages "
                    f"({topics}); {pace}{loop}")
        r = self.replay
        n_gt = 0 if r.gt is None else r.gt[0].size
        n_cam = 0 if r.cam is None else r.cam[0].size
        return (f"player: {self.source}: {self.imu_ts.size} IMU samples "
                f"({int((~self.gyro_valid).sum())} frozen-gyro), {n_gt} Vicon, {n_cam} camera "
                f"frames; {pace}{loop}; calibration: {self.calibration.source}")

    # ---- playback -----------------------------------------------------------------------
    def _waiting_on(self) -> list:
        """The publishers that must have ``wait_for`` subscribers before playing: the main
        one; in a bag, with an explicit ``wait_for_subscribers`` > 0, every topic's but
        /clock's."""
        if self.playback is not None and int(self.params["wait_for_subscribers"]) > 0:
            pubs = [p for t, p in self._pubs.items() if t != TOPICS["clock"]]
        else:
            pubs = [self._main_pub]
        for p in self._all_publishers():
            if any(p.topic_name.endswith("/" + t) for t in self._extra_wait) and p not in pubs:
                pubs.append(p)
        return pubs

    def _wait_tick(self) -> None:
        pubs = self._waiting_on()
        have = min(p.get_subscription_count() for p in pubs)
        now = time.monotonic()
        waited = now - self._t_created
        if have < self._wait_for:
            if waited < self.wait_timeout:
                if self._wait_logged is None or now - self._wait_logged >= WAIT_LOG_PERIOD:
                    self._wait_logged = now
                    again = "still " if waited >= WAIT_LOG_PERIOD else ""
                    self.get_logger().info(
                        f"player: {again}waiting for {self._wait_for} subscriber(s) on "
                        + ", ".join(f"{p.topic_name} ({p.get_subscription_count()} now)"
                                    for p in pubs)
                        + f" before replaying ({waited:.0f} s so far, at most "
                          f"{self.wait_timeout:g} s: wait_timeout)")
                return
            self.get_logger().warning(
                f"only {have} of {self._wait_for} subscriber(s) on "
                f"{', '.join(p.topic_name for p in pubs)} "
                f"after {self.wait_timeout:g} s: starting anyway")
        self.get_logger().info(f"player: starting the replay after {waited:.1f} s"
                               + (": " + ", ".join(self._subscribers(p) for p in pubs)
                                  if self._wait_for else " (not waiting for subscribers)"))
        self._timer.cancel()
        self.destroy_timer(self._timer)
        self._start_wall = time.monotonic()
        self._t_play = time.monotonic()
        if self.playback is not None:
            if not self._restart_bag():
                return
            fast, paced = self._tick_fast_bag, self._tick_paced_bag
        else:
            self._set_start(self.cursor.first_ns)
            fast, paced = self._tick_fast, self._tick_paced
        if self.speed == 0:
            self._timer = self.create_timer(0.0, fast, clock=self._steady)
        else:
            self._timer = self.create_timer(_PERIOD, paced, clock=self._steady)

    def _subscribers(self, pub) -> str:
        """``topic n subscriber(s) (/node, ...)``: who is there."""
        try:
            infos = self.get_subscriptions_info_by_topic(pub.topic_name)
        except Exception:  # noqa: BLE001 - the graph query failed: the count only
            infos = []
        names = sorted({f"{i.node_namespace.rstrip('/')}/{i.node_name}" for i in infos
                        if not i.node_name.startswith("_")})
        return (f"{pub.topic_name} {pub.get_subscription_count()} subscriber(s)"
                + (f" ({', '.join(names)})" if names else ""))

    def _set_start(self, ns: int) -> None:
        self._start_ns = ns
        if self.follow is not None:
            self.follow.start_ns = ns

    def _restart_bag(self) -> bool:
        """The bag from its first message; False if it cannot be read."""
        first = self.playback.peek()
        if first is None:
            self._bag_failed()
            return False
        self._set_start(first[1])
        return True

    def _acked_enough(self) -> bool:
        """Speed 0 across processes: a publisher may run at most half its history depth
        ahead of what its slowest reliable subscriber has acknowledged, so that it never
        overwrites a message not yet delivered (KEEP_LAST). False: wait (the executor
        serves the other nodes meanwhile); the tick comes again."""
        for pub in self._all_publishers():
            sent = self._unacked.get(pub, 0)
            q = pub.qos_profile
            if sent and sent >= ack_window(q.depth, q.history == HistoryPolicy.KEEP_ALL):
                if not pub.wait_for_all_acked(Duration(nanoseconds=1_000_000)):
                    self.ack_waits += 1
                    return False
                self._unacked[pub] = 0
        return True

    def _due(self) -> float:
        return due_ns(self._start_ns, time.monotonic() - self._start_wall, self.speed)

    def _tick_fast(self) -> None:
        """Speed 0: one IMU sample per executor turn, with the other events before it."""
        if self.cursor.at_end:
            self._end_of_data()
            return
        if not self._acked_enough():
            return
        if self._too_far_ahead(self.follow.lead_ns if self.follow else 0):
            self._park()
            return
        self._publish_events(self.cursor.next_turn())

    def _tick_paced(self) -> None:
        events = self.cursor.due(self._due())
        if events:
            self._publish_events(events)
        if self.cursor.at_end:
            self._end_of_data()

    def _publish_clock(self, ns: int) -> None:
        """One /clock at ``ns`` if it is newer than the last one and someone listens."""
        clock = self._pub_clock
        if clock is not None and ns > self._last_clock and clock.get_subscription_count():
            nanoseconds_to_stamp(ns, self._clock_msg.clock)
            clock.publish(self._clock_msg)
            self._last_clock = ns
            self.counts[TOPICS["clock"]] += 1

    def _publish_events(self, events: range) -> None:
        """Publish schedule events ``events``, preceded by one /clock at the newest stamp."""
        self._publish_clock(self.cursor.ns[events[-1]])
        kinds, ns, follow, cam = (self.cursor.kind, self.cursor.ns, self.follow,
                                  self.camera_follow)
        for i in events:
            kind = kinds[i]
            pub = self._kind_pub[kind]
            if kind != _IMU and not pub.get_subscription_count():
                continue    # nobody listens: skip the conversion, do not even copy a frame
            pub.publish(self._messages.event(i)[1])
            if kind == _IMU and follow is not None:
                follow.sent(ns[i])
            elif kind == _CAMERA and cam is not None:
                cam.sent(ns[i], time.monotonic())
            self.counts[TOPICS[KIND_TOPIC[kind]]] += 1
            self._unacked[pub] = self._unacked.get(pub, 0) + 1

    def _tick_fast_bag(self) -> None:
        """Speed 0: up to and including the next message of the main topic, per turn."""
        if not self._acked_enough():
            return
        if self._too_far_ahead(self.follow.lead_ns if self.follow else 0):
            self._park()
            return
        self._publish_bag(self.playback.next_turn())

    def _tick_paced_bag(self) -> None:
        self._publish_bag(self.playback.due(self._due()))

    def _publish_bag(self, batch) -> None:
        if batch:
            if self._bag_clock:
                self._publish_clock(max(ns for _, ns, _ in batch))
            main, follow = self.playback.main, self.follow
            for topic, _, data in batch:
                pub = self._pubs[topic]
                pub.publish(bytes(data))     # the stored CDR bytes, as they are
                if topic == main and follow is not None:
                    follow.sent(header_stamp_ns(data))
                self.counts[self._names[topic]] += 1
                self._unacked[pub] = self._unacked.get(pub, 0) + 1
        # (a damaged storage ends the reads: the error is reported instead of an end)
        if self.playback.peek() is None and not self._bag_failed() \
                and not self.finished.done():
            self._end_of_data()

    def _end_of_data(self) -> None:
        if self.params["loop"]:
            self.loops += 1
            self._last_clock = -1
            self._start_wall = time.monotonic()
            if self.playback is not None:
                self.playback.rewind()
                if not self._restart_bag():
                    return
            else:
                self.cursor.rewind()
                if self.camera_follow is not None:
                    self.camera_follow.rewind(time.monotonic())
            self.get_logger().info(f"end of recording: looping (loop {self.loops})")
            return
        self._timer.cancel()
        self.destroy_timer(self._timer)
        self.wall_time = time.monotonic() - self._t_play
        # Finish once every reliable subscriber has acknowledged everything (a consumer in
        # another process may still be working through its queue), polling so that the
        # executor keeps serving other nodes meanwhile.
        self._drain_start = time.monotonic()
        self._timer = self.create_timer(0.02, self._drain_tick, clock=self._steady)

    def _drain_tick(self) -> None:
        done = self._wait_for_acks(Duration(nanoseconds=1_000_000)) and self._follow_done()
        if not done and time.monotonic() - self._drain_start < self.params["drain_timeout"]:
            return
        if not done:
            self.get_logger().warning(
                f"not every subscriber acknowledged the last messages (or the output on "
                f"follow_topic did not reach the last sample) within "
                f"{self.params['drain_timeout']:g} s")
        self._timer.cancel()
        if not self.finished.done():
            self.finished.set_result(True)

    def _all_publishers(self) -> list:
        if self.playback is not None:
            pubs = list(self._pubs.values())
        else:
            pubs = [self._pub_imu, self._pub_gt, self._pub_cam]
        return [p for p in [*pubs, self._pub_clock] if p is not None]

    def _wait_for_acks(self, timeout: Duration) -> bool:
        ok = True
        for pub in self._all_publishers():
            ok = pub.wait_for_all_acked(timeout) and ok
        return ok

    def summary(self) -> str:
        n = sum(self.counts.values())
        wall = getattr(self, "wall_time", None)
        tail = f" in {wall:.2f} s ({n / wall:.0f} msgs/s)" if wall else ""
        return ("player summary: " + ", ".join(f"{k} {v}" for k, v in self.counts.items())
                + f", loops {self.loops}" + tail)

    def destroy_node(self) -> None:
        if self.playback is not None:
            self.playback.close()
        if getattr(self, "_followers", None) is not None:
            self._followers.destroy()
            self._followers = None
        super().destroy_node()


def main(args=None) -> int:
    use_packaged_dds_profile()       # fast acknowledgements for the rate-0 pacing
    return run_node(PlayerNode, args, name="player")


if __name__ == "__main__":
    raise SystemExit(main())
