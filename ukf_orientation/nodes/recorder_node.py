"""Recorders: the ``recorder`` node (topics → a rosbag2 bag) and ``OrientationRecorder``
(the ``orientation`` topic → CSV, for ``ukf-orientation run``).

``recorder`` (:class:`BagRecorder`, ``ros2 run ukf_orientation recorder --ros-args -p
topics:="[orientation, imu/data]" -p output:=my_bag``) records every message it receives on
``topics`` into a bag (rosbags' Writer, mcap or sqlite3, metadata v9), as the serialized
bytes it receives (``raw=True`` subscriptions, never decoded), log time = receive time on
the node clock. Types come from ``types`` (same order as ``topics``; then it subscribes at
once, RELIABLE + VOLATILE + KEEP_ALL) or are discovered from the graph (subscribing as soon
as a publisher appears, RELIABLE / TRANSIENT_LOCAL when every publisher offers it, as
``ros2 bag record`` adapts). Each topic's offered QoS (its publishers' profiles) goes into
the metadata. On SIGINT (Ctrl-C) or SIGTERM it stops subscribing, takes what is still
queued, and closes the bag (``metadata.yaml`` written); nothing received is lost.

``OrientationRecorder``: columns ``stamp,qx,qy,qz,qw`` (stamp in seconds with nine decimals, exact,
quaternion ``%.9f``, ROS order, body→world), the same as the ``estimate`` command writes.
"""
from __future__ import annotations

import os
import signal
import sys
import time
from pathlib import Path

import rclpy
import rclpy.clock
import rclpy.logging
import rclpy.node
import rclpy.signals
from geometry_msgs.msg import QuaternionStamped
from rclpy.exceptions import ParameterException
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy

from ..conversions.stamp import stamp_to_nanoseconds
from ..core.atomic import partial_name
from ..core.timestamps import format_nanoseconds
from ..core.errors import UkfOrientationError
from ._common import NodeError, declare, parameter_error_text, qos_profile, run_node

__all__ = ["OrientationRecorder", "BagRecorder", "CSV_HEADER", "csv_row", "main",
           "RECORDER_PARAMETERS"]

CSV_HEADER = "stamp,qx,qy,qz,qw\n"


def csv_row(ns: int, x: float, y: float, z: float, w: float) -> str:
    """One CSV line (with newline) in the ``estimate`` format; ``ns``: the stamp in integer
    nanoseconds, written exactly."""
    return f"{format_nanoseconds(ns)},{x:.9f},{y:.9f},{z:.9f},{w:.9f}\n"


class OrientationRecorder(rclpy.node.Node):
    """Appends every received ``orientation`` message to ``path`` (written as it comes, so
    memory stays bounded); ``count`` messages so far; ``close()`` flushes the file."""

    def __init__(self, path: str | Path | None = None, **kwargs):
        super().__init__("orientation_recorder", **kwargs)
        path = declare(self, "path", str(path) if path is not None else "orientation.csv",
                       "CSV file to write", read_only=True)
        depth = declare(self, "qos_depth", 0, "history depth of the subscription (RELIABLE); "
                        "0: KEEP_ALL", lo=0, hi=100000, read_only=True)
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        # Written under a partial name; finish() gives it its name once the run is
        # complete, so an interrupted run never leaves a CSV that looks whole.
        self.partial_path = partial_name(self.path)
        self._file = self.partial_path.open("w", encoding="utf-8", newline="")
        self._file.write(CSV_HEADER)
        self.count = 0
        self.sub = self.create_subscription(
            QuaternionStamped, "orientation", self._on_orientation,
            qos_profile(int(depth)))

    def _on_orientation(self, msg: QuaternionStamped) -> None:
        q = msg.quaternion
        self._file.write(csv_row(stamp_to_nanoseconds(msg.header.stamp), q.x, q.y, q.z, q.w))
        self.count += 1

    def close(self) -> None:
        """Close the file, leaving it under its partial name (the run did not complete)."""
        if not self._file.closed:
            self._file.close()

    def finish(self) -> Path:
        """Close the file and give it its name: the recording is complete."""
        self.close()
        if self.partial_path.exists():
            os.replace(self.partial_path, self.path)
        return self.path

    def summary(self) -> str:
        return f"recorder: {self.count} orientations written to {self.path}"

    def destroy_node(self) -> None:
        self.close()
        super().destroy_node()


def main_csv(args=None) -> int:
    return run_node(OrientationRecorder, args, name="orientation_recorder")


#: name → (default, description). All read-only.
RECORDER_PARAMETERS = {
    "topics": ([""], "topics to record (relative names resolve in the node's namespace)"),
    "types": ([""], "their types (pkg/msg/Name, same order; empty: discover from the graph)"),
    "output": ("", "the bag to create (a folder that must not exist); empty: "
               "rosbag2_YYYY_MM_DD-HH_MM_SS"),
    "storage": ("mcap", "storage plugin: mcap or sqlite3"),
    "drain_time": (0.3, "when stopped: keep taking queued messages until none arrived for "
                   "this many seconds (at most 10 times as long)"),
}


#: Seconds between commits of the bag's storage (what a SIGKILL can lose at most).
FLUSH_PERIOD = 1.0

#: Ranges of the numeric parameters (refused at startup when outside).
_RANGES = {"drain_time": (0.0, 60.0)}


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
        p = {name: declare(self, name, default, text, read_only=True,
                           lo=_RANGES.get(name, (None, None))[0],
                           hi=_RANGES.get(name, (None, None))[1])
             for name, (default, text) in RECORDER_PARAMETERS.items()}
        self.params = p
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
        from .player_node import message_class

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
        self.subs[topic] = self.create_subscription(
            cls, topic, lambda data, t=topic: self._on_message(t, data), qos, raw=True)

    def _discover(self) -> None:
        from .player_node import message_class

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
                    raise NodeError(f"{typ} is not in the ROS 2 Jazzy typestore")
            except NodeError as exc:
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

    def _flush(self) -> None:
        if self.failed is None and not self.writer.closed:
            try:
                self.writer.flush()
            except UkfOrientationError as exc:
                self._fail(exc)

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


def main(args=None) -> int:
    """``recorder``: record until SIGINT / SIGTERM, then drain the queues and close the bag
    (exit 0); bad parameters: one logged error line, exit 1."""
    logger = rclpy.logging.get_logger("recorder")
    try:
        rclpy.init(args=args, signal_handler_options=rclpy.signals.SignalHandlerOptions.NO)
    except KeyboardInterrupt:    # Ctrl-C before this main's own handlers were installed
        return 130
    except Exception as exc:  # noqa: BLE001 - bad --ros-args
        print(f"[recorder] error: {parameter_error_text(exc)}", file=sys.stderr)
        return 2
    stop = []

    def on_signal(signum, frame):
        stop.append(signum)

    old = {s: signal.signal(s, on_signal) for s in (signal.SIGINT, signal.SIGTERM)}
    node = executor = None
    try:
        try:
            node = BagRecorder()
        except (UkfOrientationError, ParameterException) as exc:
            logger.error(parameter_error_text(exc))
            return 1
        executor = SingleThreadedExecutor()
        executor.add_node(node)
        while not stop and node.failed is None:
            executor.spin_once(timeout_sec=0.1)
        # Stopped: take whatever is still queued (a reliable publisher may still be
        # resending), until nothing has arrived for drain_time.
        drain = float(node.params["drain_time"])
        end = time.monotonic() + 10 * drain
        last, quiet_since = node.received, time.monotonic()
        while time.monotonic() < end and time.monotonic() - quiet_since < drain:
            executor.spin_once(timeout_sec=0.02)
            if node.received != last:
                last, quiet_since = node.received, time.monotonic()
        node.close()
        logger.info(node.summary())
        return 0 if node.failed is None else 1
    except ExternalShutdownException:
        return 0
    finally:
        # Teardown in order: the executor lets go of the node's entities, then the node
        # (and its DDS endpoints) goes, then the context.
        if executor is not None:
            executor.shutdown(timeout_sec=1.0)
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown()
        for s, h in old.items():
            signal.signal(s, h)


if __name__ == "__main__":  # noqa: E305
    raise SystemExit(main())
