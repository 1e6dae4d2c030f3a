"""The ``recorder`` node: topics → a rosbag2 bag.

``ros2 run ukf_orientation recorder --ros-args -p topics:="[orientation, imu/data]" -p
output:=my_bag`` records every message it receives on ``topics`` into a bag (rosbags'
Writer, mcap or sqlite3, metadata v9), as the serialized bytes it receives (``raw=True``
subscriptions, never decoded), log time = receive time on the node clock. Types come from
``types`` (same order as ``topics``; then it subscribes at once, RELIABLE + VOLATILE +
KEEP_ALL) or are discovered from the graph (subscribing as soon as a publisher appears,
RELIABLE / TRANSIENT_LOCAL when every publisher offers it, as ``ros2 bag record`` adapts).
Each topic's offered QoS (its publishers' profiles) goes into the metadata. On SIGINT
(Ctrl-C) or SIGTERM it stops subscribing, takes what is still queued, and closes the bag
(``metadata.yaml`` written); nothing received is lost.

(The ``orientation`` → CSV recorder of ``ukf-orientation run`` is
:mod:`.orientation_recorder_node`.)
"""
from __future__ import annotations

import time

import rclpy.clock
import rclpy.node
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy

from ..conversions.msgtypes import MessageTypeError, message_class
from ..core.errors import UkfOrientationError
from ._common import (NodeError, create_input, declare_table, qos_profile, run_node,
                      warn_unknown_parameters)

__all__ = ["BagRecorder", "main", "RECORDER_PARAMETERS"]

#: name → (default, description, (lo, hi) or None). All read-only; a number outside its
#: range is refused at startup.
RECORDER_PARAMETERS = {
    "topics": ([""], "topics to record (relative names resolve in the node's namespace)",
               None),
    "types": ([""], "their types (pkg/msg/Name, same order; empty: discover from the graph)",
              None),
    "output": ("", "the bag to create (a folder that must not exist); empty: "
               "rosbag2_YYYY_MM_DD-HH_MM_SS", None),
    "storage": ("mcap", "storage plugin: mcap or sqlite3", None),
    "drain_time": (0.3, "when stopped: keep taking queued messages until none arrived for "
                   "this many seconds (at most 10 times as long)", (0.0, 60.0)),
}


#: Seconds between commits of the bag's storage (what a SIGKILL can lose at most).
FLUSH_PERIOD = 1.0

def _recordable(msgtype: str) -> bool:
    from ..bags import jazzy_typestore

    return msgtype in jazzy_typestore().fielddefs


def _rosbags_qos(profile):
    """rclpy ``QoSProfile`` (as the graph reports a publisher's) → rosbags ``Qos``."""
    from ..bags import offered_qos

    def t(d):
        return divmod(int(d.nanoseconds), 1_000_000_000)

    def name(policy, default):
        n = getattr(policy, "name", str(policy)).lower()
        return n if n else default

    return offered_qos(history=name(profile.history, "unknown"), depth=int(profile.depth),
                       reliability=name(profile.reliability, "unknown"),
                       durability=name(profile.durability, "unknown"),
                       liveliness=name(profile.liveliness, "unknown"),
                       deadline=t(profile.deadline), lifespan=t(profile.lifespan),
                       lease=t(profile.liveliness_lease_duration),
                       avoid_ros_namespace_conventions=profile.avoid_ros_namespace_conventions)


class BagRecorder(rclpy.node.Node):
    """Records ``topics`` into a bag (see the module docstring). ``counts``: messages
    written per topic; ``close()`` finalises the bag (also done by ``destroy_node``)."""

    def __init__(self, **kwargs):
        super().__init__("recorder", **kwargs)
        p = self.params = declare_table(self, RECORDER_PARAMETERS, read_only=True)
        warn_unknown_parameters(self)
        topics = [t for t in p["topics"] if t]
        if not topics:
            raise NodeError("recorder: set 'topics' (e.g. -p topics:=\"[orientation, imu/data]\")")
        types = [t for t in p["types"]]
        if types == [""]:
            types = []
        if types and len(types) != len(topics):
            raise NodeError(f"recorder: 'types' has {len(types)} entries for "
                            f"{len(topics)} topics (give one per topic, or none)")
        if p["storage"] not in ("mcap", "sqlite3"):
            raise NodeError(f"recorder: 'storage' must be mcap or sqlite3, got {p['storage']!r}")
        from ..bags import BagError, BagWriter

        self._topics = []
        for t in topics:
            try:
                self._topics.append(self.resolve_topic_name(t))
            except Exception as exc:  # noqa: BLE001 - rclpy raises RCLError
                why = str(exc).split(", at ")[0]
                raise NodeError(f"recorder: {t!r} is not a valid topic name ({why})") from None
        classes = {}
        for topic, typ in zip(self._topics, types):
            if typ:
                classes[topic] = (typ, message_class(typ))
                if not _recordable(typ):
                    raise NodeError(f"recorder: cannot record {topic}: {typ} is not in the "
                                    f"ROS 2 Jazzy typestore (no message definition to store)")
        output = p["output"] or time.strftime("rosbag2_%Y_%m_%d-%H_%M_%S")
        try:
            self.writer = BagWriter(output, p["storage"])
        except BagError as exc:
            raise NodeError(f"recorder: {exc}") from None
        self.path = self.writer.path
        self.counts = {t: 0 for t in self._topics}
        self.received = 0
        self._conns: dict[str, object] = {}
        self._types: dict[str, str] = {}
        self.subs: dict[str, object] = {}
        for topic, (typ, cls) in classes.items():
            self._subscribe(topic, typ, cls, qos_profile(0))
        # What is written survives a SIGKILL up to the last second (bag-reindex recovers it).
        self.failed: BaseException | None = None
        self._flush_timer = self.create_timer(
            FLUSH_PERIOD, self._flush,
            clock=rclpy.clock.Clock(clock_type=rclpy.clock.ClockType.STEADY_TIME))
        self._timer = None
        if len(self.subs) < len(self._topics):
            self._timer = self.create_timer(0.1, self._discover)
        self.get_logger().info(f"recorder: recording {', '.join(self._topics)} into "
                               f"{self.path} ({p['storage']})")

    def _subscribe(self, topic: str, typ: str, cls, qos: QoSProfile) -> None:
        self._types[topic] = typ
        self.subs[topic] = create_input(
            self, cls, topic, lambda data, t=topic: self._on_message(t, data), qos, raw=True)

    def _discover(self) -> None:
        graph = dict(self.get_topic_names_and_types())
        for topic in self._topics:
            if topic in self.subs or not graph.get(topic):
                continue
            pubs = self.get_publishers_info_by_topic(topic)
            if not pubs:
                continue
            typ = graph[topic][0]
            try:
                cls = message_class(typ)
                if not _recordable(typ):
                    raise MessageTypeError(f"{typ} is not in the ROS 2 Jazzy typestore")
            except MessageTypeError as exc:
                self.get_logger().error(f"recorder: cannot record {topic}: {exc}")
                self.subs[topic] = None
                continue
            qos = qos_profile(0)
            if not all(i.qos_profile.reliability == ReliabilityPolicy.RELIABLE for i in pubs):
                qos.reliability = ReliabilityPolicy.BEST_EFFORT
            if all(i.qos_profile.durability == DurabilityPolicy.TRANSIENT_LOCAL for i in pubs):
                qos.durability = DurabilityPolicy.TRANSIENT_LOCAL
            self._subscribe(topic, typ, cls, qos)
        if len(self.subs) == len(self._topics):
            self._timer.cancel()

    def _on_message(self, topic: str, data: bytes) -> None:
        if self.writer.closed or self.failed is not None:
            return
        conn = self._conns.get(topic)
        if conn is None:       # the first message: its publishers are known by now
            try:
                qos = [_rosbags_qos(i.qos_profile)
                       for i in self.get_publishers_info_by_topic(topic)]
            except Exception:  # noqa: BLE001 - the offered QoS is informative only
                qos = []
            conn = self._conns[topic] = self.writer.add_topic(topic, self._types[topic], qos)
        try:
            self.writer.write(conn, self.get_clock().now().nanoseconds, data)
        except UkfOrientationError as exc:      # the disk is full: stop, say so, exit 1
            self._fail(exc)
            return
        self.counts[topic] += 1
        self.received += 1

    def _fail(self, exc: BaseException) -> None:
        if self.failed is None:
            self.failed = exc
            self.get_logger().error(f"recorder: {exc}; stopped recording "
                                    f"({self.received} messages written)")

    @property
    def exit_code(self) -> int:
        """0, or 1 once writing failed."""
        return 0 if self.failed is None else 1

    def _flush(self) -> None:
        if self.failed is None and not self.writer.closed:
            try:
                self.writer.flush()
            except UkfOrientationError as exc:
                self._fail(exc)
                return
            # What a SIGKILL from now on cannot take (--log-level recorder:=debug).
            self.get_logger().debug(
                f"recorder: committed {self.received} messages ("
                + ", ".join(f"{t} {n}" for t, n in self.counts.items()) + ")")

    def matched(self) -> bool:
        """Every topic subscribed and matched with at least one publisher."""
        return (len(self.subs) == len(self._topics)
                and all(s is None or s.get_publisher_count() > 0 for s in self.subs.values()))

    def close(self) -> None:
        if not self.writer.closed:
            try:
                self.writer.close()
            except UkfOrientationError as exc:
                self._fail(exc)

    def summary(self) -> str:
        return (f"recorder: {self.received} messages written to {self.path} ("
                + ", ".join(f"{t} {n}" for t, n in self.counts.items()) + ")")

    def destroy_node(self) -> None:
        self.close()
        super().destroy_node()


    def drain(self, executor) -> None:
        """Stopped (SIGINT / SIGTERM): take whatever is still queued (a reliable publisher
        may still be resending), until nothing has arrived for ``drain_time`` (at most ten
        times as long); then close the bag."""
        drain = float(self.params["drain_time"])
        end = time.monotonic() + 10 * drain
        last, quiet_since = self.received, time.monotonic()
        while time.monotonic() < end and time.monotonic() - quiet_since < drain:
            executor.spin_once(timeout_sec=0.02)
            if self.received != last:
                last, quiet_since = self.received, time.monotonic()
        self.close()


def main(args=None) -> int:
    """``recorder``: record until SIGINT / SIGTERM, then drain the queues and close the bag
    (exit 0; 1 when writing failed); bad parameters: one logged error line, exit 1."""
    return run_node(BagRecorder, args, name="recorder")


if __name__ == "__main__":
    raise SystemExit(main())
