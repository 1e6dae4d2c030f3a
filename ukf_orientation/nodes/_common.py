"""Helpers shared by the nodes: declaring parameters with descriptors, the console-script
``main`` pattern (init → node → spin → clean up, quiet on Ctrl-C / external shutdown, one
logged error line and exit code 1 for bad parameters or files)."""
from __future__ import annotations

import contextlib
import signal
import sys
import threading
import time
from pathlib import Path
from typing import Callable, Iterator

import rclpy
import rclpy.logging
from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor
from rclpy.exceptions import ParameterException
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.event_handler import PublisherEventCallbacks, SubscriptionEventCallbacks
from rclpy.node import Node
from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy

from ..core.errors import UkfOrientationError

__all__ = ["declare", "declare_table", "descriptor", "run_node", "NodeError",
           "parameter_error_text", "qos_profile", "create_input", "create_output",
           "PUBLISHER_DEPTH", "given_parameters", "warn_unknown_parameters"]


class NodeError(UkfOrientationError):
    """A node cannot start with the parameters it was given."""


def descriptor(name: str, default, description: str, *, lo=None, hi=None,
               read_only: bool = False, constraints: str = "") -> ParameterDescriptor:
    """The descriptor of one parameter: its description, and a range for numbers."""
    d = ParameterDescriptor(description=description, read_only=read_only,
                            additional_constraints=constraints)
    if lo is not None:
        if isinstance(default, bool):
            raise TypeError(name)
        if isinstance(default, int):
            d.integer_range = [IntegerRange(from_value=int(lo), to_value=int(hi), step=1)]
        else:
            d.floating_point_range = [FloatingPointRange(from_value=float(lo),
                                                         to_value=float(hi), step=0.0)]
    return d


def _value(value, default):
    if value is None and isinstance(default, (list, tuple)):
        # `-p name:=[]` gives a parameter without a type (rclpy cannot tell an empty
        # array's type) and the value None: it means an empty list here, which the node
        # then checks like any other length.
        return []
    return value


def declare(node: Node, name: str, default, description: str, *, lo=None, hi=None,
            read_only: bool = False, constraints: str = ""):
    """Declare one parameter with a description (and a range for numbers); returns its
    value."""
    d = descriptor(name, default, description, lo=lo, hi=hi, read_only=read_only,
                   constraints=constraints)
    return _value(node.declare_parameter(name, default, d).value, default)


def declare_table(node: Node, table: dict, *, read_only: bool = False) -> dict:
    """Declare a node's parameters from its table in one ``declare_parameters`` call (the
    ros2/examples idiom), each with its description and range; returns name → value.

    ``table``: name → ``(default, description, (lo, hi) or None[, read_only[,
    constraints]])``; the fourth field, when given, overrides ``read_only``; the fifth is
    the descriptor's ``additional_constraints`` text."""
    specs = []
    for name, (default, text, rng, *more) in table.items():
        lo, hi = rng if rng else (None, None)
        ro = more[0] if more else read_only
        constraints = more[1] if len(more) > 1 else ""
        specs.append((name, default, descriptor(name, default, text, lo=lo, hi=hi,
                                                read_only=ro, constraints=constraints)))
    params = node.declare_parameters("", specs)
    return {name: _value(prm.value, default)
            for (name, default, _), prm in zip(specs, params)}


def given_parameters(node: Node) -> dict:
    """The parameters given to ``node`` at its start (``-p``, a parameters file, the
    ``parameter_overrides`` argument), by name, declared or not."""
    return getattr(node, "_parameter_overrides", {}) or {}


def warn_unknown_parameters(node: Node, foreign: dict[str, str] | None = None) -> list[str]:
    """Log one WARNING naming the parameters given to ``node`` (``-p``, a parameters file)
    that it never declared — rclpy ignores them silently, so a misspelt or renamed one
    would otherwise just not take effect. Returns their names.

    ``foreign``: parameters of another package's node that this one stands in for (name →
    why it is not taken); each given one is named in one WARNING with its reason instead."""
    given = given_parameters(node)
    foreign = foreign or {}
    for name in sorted(n for n in given if n in foreign and not node.has_parameter(n)):
        node.get_logger().warning(f"ignoring parameter {name}: {foreign[name]}")
    unknown = sorted(n for n in given if n != "use_sim_time" and n not in foreign
                     and not node.has_parameter(n))
    if unknown:
        node.get_logger().warning(
            f"ignoring parameter(s) this node does not have: {', '.join(unknown)} "
            f"(`ros2 param list` shows its parameters)")
    return unknown


#: KEEP_LAST depth of every publisher of these nodes.
PUBLISHER_DEPTH = 10000


def qos_profile(depth: int, reliable: bool = True) -> QoSProfile:
    """VOLATILE QoS, RELIABLE (or BEST_EFFORT); ``depth`` 0 means KEEP_ALL.

    Subscriptions use KEEP_ALL by default: a reader whose callback lags queues what it has
    not taken yet instead of overwriting the oldest sample (KEEP_LAST). Publishers use
    KEEP_LAST (:data:`PUBLISHER_DEPTH`, deep: what a KEEP_ALL reader refuses while its
    queue is full is sent again from there) so that a reader that stops acknowledging can
    never block them, as a KEEP_ALL writer would."""
    if depth <= 0:
        history = dict(history=HistoryPolicy.KEEP_ALL)
    else:
        history = dict(history=HistoryPolicy.KEEP_LAST, depth=int(depth))
    return QoSProfile(**history, reliability=(ReliabilityPolicy.RELIABLE if reliable
                                             else ReliabilityPolicy.BEST_EFFORT))


def create_output(node: Node, msg_type, topic: str, qos: QoSProfile | int):
    """``node.create_publisher`` without the two QoS event handlers rclpy gives every
    publisher by default (a warning for an *incompatible QoS* request, one for an
    *incompatible type*). Each handler is a waitable that a ``SingleThreadedExecutor``
    adds to its wait set on every turn: without them the rate-0 pipeline carries about a
    quarter more messages a second (0.70 → 0.83× a bare relay; docs/nodes.md, node
    benchmark). Nothing is lost by it: an
    incompatible QoS is reported on the subscriber's side too, where rclpy's and rclcpp's
    default handlers warn the user whose subscription hears nothing, and the
    incompatible-type event never fires on this middleware (a type mismatch simply does
    not match; :class:`TypeWatch` looks at the graph for the ukf's inputs)."""
    return node.create_publisher(msg_type, topic, qos, event_callbacks=_NO_PUBLISHER_EVENTS)


def create_input(node: Node, msg_type, topic: str, callback, qos: QoSProfile | int, *,
                 incompatible_qos: Callable | None = None, raw: bool = False):
    """``node.create_subscription`` with one QoS event handler: ``incompatible_qos`` (a
    publisher that offers less than ``qos`` asks), by default rclpy's warning, the same
    words. Not the *incompatible type* handler rclpy adds by default: that event never
    fires on this middleware (see :func:`create_output`), and every handler costs each
    executor turn."""
    made = []
    if incompatible_qos is None:
        incompatible_qos = _warn_incompatible_qos(node, made)
    sub = node.create_subscription(
        msg_type, topic, callback, qos, raw=raw,
        event_callbacks=SubscriptionEventCallbacks(incompatible_qos=incompatible_qos,
                                                   use_default_callbacks=False))
    made.append(sub)
    return sub


def _warn_incompatible_qos(node: Node, made: list) -> Callable:
    """rclpy's default incompatible-QoS warning, naming the resolved topic
    (``made[0]``: the subscription, once created)."""
    from rclpy.qos import qos_policy_name_from_kind

    def warn(event) -> None:
        node.get_logger().warning(
            f"New publisher discovered on topic '{made[0].topic_name}', offering "
            f"incompatible QoS. No messages will be received from it. Last incompatible "
            f"policy: {qos_policy_name_from_kind(event.last_policy_kind)}")
    return warn


#: the publisher event callbacks of :func:`create_output` (none: no event handlers)
_NO_PUBLISHER_EVENTS = PublisherEventCallbacks(use_default_callbacks=False)


class FallbackSubscription:
    """A subscription that gives up a QoS requirement once, by itself, when a publisher
    offers less (an *incompatible QoS* event): with ``qos`` RELIABLE a BEST_EFFORT
    publisher (an IMU driver's sensor-data QoS), with ``qos`` TRANSIENT_LOCAL a VOLATILE
    one, would never be heard. It then re-subscribes with ``fallback`` (which hears both
    kinds), outside the event callback, and logs ``what`` as one warning; a publisher that
    is incompatible with the fallback too is warned about (throttled), naming the policy.
    ``offers_enough(qos)``: whether a publisher's offered QoS satisfies ``qos``; when a
    publisher already on the graph does not, the subscription starts with ``fallback``
    (so that the publisher's side never sees an incompatible request either).

    ``sub``: the current :class:`rclpy.subscription.Subscription`."""

    def __init__(self, node: Node, msg_type, topic: str, callback, qos: QoSProfile, *,
                 fallback: QoSProfile, what: str, offers_enough=None,
                 warn_period: float = 5.0, raw: bool = False) -> None:
        self._node, self._type, self._topic, self._callback = node, msg_type, topic, callback
        self._fallback, self._what, self._raw = fallback, what, raw
        self.warn_period = warn_period
        self._swap = None
        self.fell_back = False
        if offers_enough is not None:
            try:
                infos = node.get_publishers_info_by_topic(node.resolve_topic_name(topic))
            except Exception:  # noqa: BLE001 - graph query failed: decide by the event
                infos = []
            if any(not offers_enough(i.qos_profile) for i in infos):
                self.fell_back = True
                qos = fallback
        self.sub = self._create(qos)

    def _create(self, qos: QoSProfile):
        return create_input(self._node, self._type, self._topic, self._callback, qos,
                            incompatible_qos=self._incompatible, raw=self._raw)

    @property
    def topic_name(self) -> str:
        return self.sub.topic_name

    @property
    def qos_profile(self) -> QoSProfile:
        return self.sub.qos_profile

    def get_publisher_count(self) -> int:
        return self.sub.get_publisher_count()

    def _incompatible(self, status) -> None:
        if self.fell_back or self._swap is not None:
            if self.fell_back:
                self._node.get_logger().warning(
                    f"{self.sub.topic_name}: a publisher's QoS is incompatible with this "
                    f"subscription (policy {status.last_policy_kind}); its messages are not "
                    f"received", throttle_duration_sec=self.warn_period)
            return
        self._node.get_logger().warning(f"{self.sub.topic_name}: {self._what}")
        self._swap = self._node.create_timer(0.0, self._resubscribe)

    def _resubscribe(self) -> None:
        self._swap.cancel()
        self._node.destroy_timer(self._swap)
        self._swap = None
        old = self.sub
        self.sub = self._create(self._fallback)
        self.fell_back = True
        self._node.destroy_subscription(old)


class TypeWatch:
    """Says once, per topic and type, when a publisher on one of a node's input topics
    offers another message type than the node subscribes (e.g. an ``imu/mag``
    ``geometry_msgs/msg/Vector3Stamped``): DDS then delivers nothing and the node would
    run on without a word. The graph is looked at every ``period`` seconds (steady
    clock). ``warned``: the ``(topic, type)`` pairs said."""

    def __init__(self, node: Node, topics: dict[str, str], period: float = 1.0) -> None:
        from rclpy.clock import Clock, ClockType

        self._node, self._topics = node, dict(topics)
        self.warned: set[tuple[str, str]] = set()
        self._timer = node.create_timer(period, self.check,
                                        clock=Clock(clock_type=ClockType.STEADY_TIME))

    def check(self) -> None:
        for topic, expected in self._topics.items():
            try:
                infos = self._node.get_publishers_info_by_topic(topic)
            except Exception:  # noqa: BLE001 - the graph query failed: next time
                continue
            for info in infos:
                if info.topic_type != expected and (topic, info.topic_type) not in self.warned:
                    self.warned.add((topic, info.topic_type))
                    self._node.get_logger().warning(
                        f"{topic}: a publisher ({info.node_name}) offers {info.topic_type}; "
                        f"this node takes {expected}: its messages are not received")


def parameter_error_text(exc: BaseException) -> str:
    """One line for a parameter exception (rclpy's messages can span lines)."""
    text = " ".join(str(exc).split()) or type(exc).__name__
    if "of type 'INTEGER', expecting type 'DOUBLE'" in text:
        text += " (write a decimal point, e.g. 1.0)"
    return text


def _source_file(exc: BaseException, args) -> str:
    """`` (in FILE)`` naming the ``--params-file`` that sets the parameter rcl refused
    (its message names the parameter, not the file); empty when none does (``-p``)."""
    import re

    match = re.search(r"parameter '([^']+)'", str(exc))
    argv = list(sys.argv if args is None else args)
    files = [argv[i + 1] for i, a in enumerate(argv[:-1]) if a == "--params-file"]
    if match is None or not files:
        return ""
    from ..core.yaml_numbers import safe_load

    for f in files:
        try:
            data = safe_load(Path(f).read_text())
        except Exception:  # noqa: BLE001 - rcl read it; a file we cannot is not the one
            continue
        sections = data.values() if isinstance(data, dict) else ()
        if any(isinstance(s, dict) and isinstance(s.get("ros__parameters"), dict)
               and match.group(1) in s["ros__parameters"] for s in sections):
            return f" (in {f})"
    return ""


def frame_id_problem(name: str, value) -> str | None:
    """Why ``value`` cannot be the frame id parameter ``name`` (None: it can): empty or
    blank (a message with an empty frame_id cannot be placed in tf), or containing
    whitespace."""
    text = str(value)
    if not text.strip():
        return f"'{name}' must not be empty: give the frame id (e.g. odom, imu_link)"
    if any(c.isspace() for c in text):
        return f"'{name}' {text!r}: a frame id has no spaces"
    return None


#: Environment variables with which Fast DDS loads an XML profiles file.
DDS_PROFILE_VARIABLES = ("FASTDDS_DEFAULT_PROFILES_FILE", "FASTRTPS_DEFAULT_PROFILES_FILE")


def use_packaged_dds_profile(env=None) -> str | None:
    """Point Fast DDS at ``config/fastdds.xml`` (writer heartbeats every 20 ms instead of
    3 s: what a rate-0 replay paced by acknowledgements needs) unless the user set a
    profiles file already. ``env``: the environment to set it in (default ``os.environ``,
    before ``rclpy.init``; or a child process's). Returns the file used, or None."""
    import os

    from ..core.filter.profiles import profile_dirs

    env = os.environ if env is None else env
    if any(env.get(v) for v in DDS_PROFILE_VARIABLES):
        return None
    for d in profile_dirs():
        f = d / "fastdds.xml"
        if f.is_file():
            env["FASTRTPS_DEFAULT_PROFILES_FILE"] = str(f)
            return str(f)
    return None


@contextlib.contextmanager
def stop_signals() -> Iterator[list[int]]:
    """SIGINT / SIGTERM recorded, never raised, while the block runs; yields the list the
    signal numbers are appended to. Outside the main thread (where Python cannot install
    handlers) the block runs with the handlers as they are.

    A ``KeyboardInterrupt`` raised at whatever bytecode the main thread happens to be on
    can land inside rclpy's own Python, and so can rclpy's own signal handler shutting the
    context down from outside: an object half-built in its ``__init__`` (a ``Task``, an
    ``Executor`` whose guard condition met the dead context) then prints "Exception
    ignored in ... __del__ ... Traceback" when it is collected. So :func:`run_node` lets
    rclpy install no handler at all, and these record the signal for its spin loop."""
    stop: list[int] = []
    if threading.current_thread() is not threading.main_thread():
        yield stop
        return

    def on_signal(signum, frame):
        stop.append(signum)

    old = {s: signal.signal(s, on_signal) for s in (signal.SIGINT, signal.SIGTERM)}
    try:
        yield stop
    finally:
        for s, h in old.items():
            signal.signal(s, h)


#: How often (s) an idle node's spin loop looks whether a signal has asked it to stop.
STOP_POLL = 0.1


def run_node(factory: Callable[[], Node], args=None, *, name: str) -> int:
    """The body of a node's ``main`` (init → node → spin → clean up): returns the process
    exit code.

    The node may define ``finished`` (an ``rclpy.task.Future``: spin until it completes),
    ``failed`` (spin until it is not None), ``drain(executor)`` (run once the spinning
    ends: the recorder takes what is still queued), ``exit_code`` (int) and ``summary()``
    (logged at the end).

    Ctrl-C and SIGTERM end it quietly whenever they arrive: rclpy installs no signal
    handler (``SignalHandlerOptions.NO``), :func:`stop_signals` records the signal, and
    the spin loop, which wakes at least every :data:`STOP_POLL` seconds, ends; then the
    executor, the node and the context are shut down in that order, by this code and
    nothing else (exit 0; 128 + the signal number when it came before the node was
    made)."""
    with stop_signals() as stop:
        return _run_node(factory, args, name, stop)


def _spin(executor, node: Node, stop: list[int]) -> None:
    finished = getattr(node, "finished", None)
    while (not stop and getattr(node, "failed", None) is None
           and (finished is None or not finished.done()) and executor.context.ok()):
        executor.spin_once(timeout_sec=STOP_POLL)
    drain = getattr(node, "drain", None)
    if drain is not None:
        drain(executor)


def _run_node(factory: Callable[[], Node], args, name: str, stop: list[int]) -> int:
    from rclpy.signals import SignalHandlerOptions

    logger = rclpy.logging.get_logger(name)
    try:
        rclpy.init(args=args, signal_handler_options=SignalHandlerOptions.NO)
    except Exception as exc:  # bad --ros-args: rclpy raises RCLError
        print(f"[{name}] error: {parameter_error_text(exc)}", file=sys.stderr)
        return 2
    if stop:    # the signal came while rclpy started
        rclpy.try_shutdown()
        return 128 + stop[0]
    node = executor = None
    code = 0
    try:
        try:
            node = factory()
        except (UkfOrientationError, ParameterException) as exc:
            logger.error(parameter_error_text(exc) + _source_file(exc, args))
            return 1
        # The node's own logger name (a remapped node, a namespace: "ns.ukf_left"), without
        # /rosout: the summary is logged after the node is gone.
        logger = rclpy.logging.get_logger(node.get_logger().name)
        executor = SingleThreadedExecutor()
        executor.add_node(node)
        _spin(executor, node, stop)
        code = int(getattr(node, "exit_code", 0))
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except Exception:  # noqa: BLE001
        # Another owner of the context shut it down while rclpy was mid-call (a wait set,
        # a publisher's subscription count, an acknowledgement wait): that is the shutdown
        # asked for, not an error. Anything else is a bug and goes on.
        if rclpy.ok():
            raise
    finally:
        if node is not None:
            summary = getattr(node, "summary", None)
            text = summary() if summary is not None else None
            try:
                # In order: the executor lets go of the node's entities, then the node
                # (and its DDS endpoints) goes, then the context.
                if executor is not None:
                    executor.shutdown(timeout_sec=1.0)
                node.destroy_node()
            except Exception:  # noqa: BLE001 - the same shutdown race, at teardown
                if rclpy.ok():
                    raise
            if text:  # after destroy_node: the context may be gone, so not via /rosout
                logger.info(text)
        rclpy.try_shutdown()
    return code


def spin_until(executor, condition: Callable[[], bool], timeout: float = 10.0,
               step: float = 0.02) -> bool:
    """Spin ``executor`` until ``condition()`` is true; False after ``timeout`` seconds
    (wall clock)."""
    end = time.monotonic() + timeout
    while not condition():
        if time.monotonic() > end:
            return False
        executor.spin_once(timeout_sec=step)
    return True
