"""The ``stitcher`` node: camera frames + orientation estimates → an equirectangular panorama.

Topics (relative names, so namespaces and remapping apply):

* subscribes ``camera/image_raw`` (``sensor_msgs/Image``; rgb8, bgr8, rgba8, bgra8, mono8)
  and ``orientation`` (``geometry_msgs/QuaternionStamped``, body→world, message order
  ``x, y, z, w``);
* publishes ``panorama`` (``sensor_msgs/Image`` rgb8, reliable + transient local, depth 1:
  a late subscriber still gets the latest panorama) every ``1 / publish_rate`` seconds of
  wall-clock (steady) time when it changed;
* service ``~/save`` (``std_srvs/Trigger``): writes the panorama PNG to ``output_path``;
  the response message names the file. The same file is written when the node is
  destroyed (at shutdown) if at least one frame was stitched.

Each frame is paired with the orientation at its header stamp, slerp-interpolated between
the neighbouring estimates, by :class:`~ukf_orientation.core.panorama.frame_pairing.FramePairing`:
a frame newer than the latest estimate waits (however far the camera runs ahead, as at a
replay rate of 0) until the estimate after it arrives; only memory bounds the queue
(``max_pending``, the oldest dropped beyond). Frames older than the oldest buffered
estimate are dropped as too old. The ``orientation`` subscription is TRANSIENT_LOCAL (the
ukf node keeps its recent estimates for late joiners, so frames that arrive before this
node had matched the filter still find theirs), and falls back to VOLATILE by itself when
a publisher offers only that. Every drop is counted (:attr:`StitcherNode.counters`) and
warned about, throttled per kind. All geometry lives in
:mod:`ukf_orientation.core.panorama.projection`; see docs/nodes.md (section "The stitcher node") for
the frames and the pixel convention.
"""
from __future__ import annotations

import math
import os
import time
from pathlib import Path

import numpy as np
from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import PoseWithCovarianceStamped, QuaternionStamped
from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rcl_interfaces.msg import SetParametersResult
from sensor_msgs.msg import Image
from std_srvs.srv import Trigger

from ..conversions.camera import registration_message
from ..conversions.diagnostics import diagnostic_array, diagnostic_status
from ..conversions.image import ImageConversionError, image_to_rgb, rgb_to_image
from ..conversions.imu import quaternion_from_msg, quaternion_to_msg
from ..conversions.stamp import stamp_to_seconds
from ..core import quaternion as quat
from ..core.filter.health import stitcher_health
from ..core.panorama.frame_pairing import OVERFLOW, FramePairing
from ..core.panorama.kernel_loader import KernelLoader
from ..core.panorama.projection import Panorama, PinholeCamera, ProjectionError
from ..core.panorama.level import LevelView
from ..core.panorama.registration import IncrementalRegistration, Status, rotation_variance
from ._common import (FallbackSubscription, NodeError, create_input, create_output,
                      declare_table, run_node, warn_unknown_parameters)
from ._panorama_file import output_path_problem, write_panorama_png
from .parameter_tables import STITCHER_PARAMETERS

__all__ = ["StitcherNode", "main"]

#: Seconds between repeated warnings of one kind.
WARN_PERIOD = 5.0
#: A stamp this much older than the newest one seen means the source restarted (a loop).
RESET_JUMP = 1.0
#: Seconds after an orientation publisher is matched (with no estimate heard yet) before
#: the camera is subscribed: DDS matches the two ends of a connection one after the other.
CAMERA_SETTLE = 1.0

COUNTERS = (
    "frames_received",        # camera messages received
    "frames_lost",            # sent by the camera publisher, never received (sequence gaps)
    "frames_skipped",         # not every_nth_frame
    "frames_stitched",        # added to the panorama
    "frames_too_old",         # older than the oldest buffered orientation
    "frames_overflow",        # the pending queue was full (max_pending)
    "frames_bad_size",        # not image_width x image_height
    "frames_bad_message",     # unreadable Image (encoding, step, data size, stamp)
    "frames_pending_at_exit",  # still waiting when the node was destroyed
    "orientations_received",
    "orientations_rejected",  # non-finite or zero quaternion / stamp
    "orientation_resets",     # jump back in time: buffer cleared
    "panoramas_published",
    "panoramas_saved",
    "registrations_published",  # refine: registered frames out on camera/registration
    "map_rotations_received",   # camera/map: the panorama frame's rotation into the world
    "registration_refined",   # refine: the frame's orientation corrected from the image
    "registration_rejected",  # refine: a correction found but not trusted (IMU's kept)
    "registration_imu",       # refine: too little texture or overlap to register
)


#: frame_id of camera/registration: the panorama's own frame (composed in).
PANORAMA_FRAME = "panorama"

#: Most seconds the stitcher spends, once stopped, on the messages still queued.
DRAIN_LIMIT = 10.0


class StitcherNode(Node):
    """One node; ``**kwargs`` go to :class:`rclpy.node.Node` (context, parameter_overrides,
    cli_args, ...)."""

    def __init__(self, node_name: str = "stitcher", **kwargs) -> None:
        super().__init__(node_name, **kwargs)
        self.counters: dict[str, int] = {k: 0 for k in COUNTERS}
        p = declare_table(self, STITCHER_PARAMETERS)
        warn_unknown_parameters(self)     # a misspelt one would just not take effect
        self._kernels = None
        self._configure(p)
        # The numba loops from numba's disk cache; without one (the first start after an
        # install or a build) a child process compiles them (a few seconds, which held
        # this node up and kept it from stopping) while the panorama uses its OpenCV path,
        # and it switches once they are there (_check_kernels).
        self._kernels = KernelLoader()
        if self._kernels.ready:
            self.panorama.use_compiled_kernels()
        self._warned: dict[str, float] = {}     # warning kind -> steady time of the last
        self._last_stitched_stamp = None  # builtin_interfaces/Time of the latest stitched frame
        self._world_frame = "world"
        self._dirty = False
        self._destroyed = False
        self._create_endpoints(p["camera_qos"] == "reliable")
        self._create_timers(p)
        c = self.camera
        self._t_start = time.monotonic()
        self._kernel_timer = None
        if self._kernels.compiling:
            self._kernel_timer = self.create_timer(
                0.1, self._check_kernels, clock=Clock(clock_type=ClockType.STEADY_TIME))
        self.get_logger().info(
            f"stitching {c.width}x{c.height} frames (fx={c.fx:.1f} fy={c.fy:.1f} "
            f"cx={c.cx:.1f} cy={c.cy:.1f}, {c.horizontal_fov_deg:.1f}x"
            f"{c.vertical_fov_deg:.1f} deg) into a {self.panorama.width}x"
            f"{self.panorama.height} panorama; output {self.output_path or '(none)'}"
            + ("; OpenCV path while a child process compiles the numba loops (no compiled "
               "cache yet)" if self._kernels.compiling else ""))

    def _check_kernels(self) -> None:
        """Every 0.1 s while the numba loops compile: once they are ready the panorama
        uses them (the frames stitched so far stay); if they cannot be had, it keeps the
        OpenCV path."""
        state = self._kernels.poll()
        if state is None:
            return
        self._kernel_timer.cancel()
        self.destroy_timer(self._kernel_timer)
        self._kernel_timer = None
        if state:
            self.panorama.use_compiled_kernels()
            self.get_logger().info(
                f"numba loops ready {time.monotonic() - self._t_start:.1f} s after the start "
                f"(compiled in {self._kernels.compile_seconds:.1f} s by a child process): "
                f"switched from the OpenCV path after {self.counters['frames_stitched']} "
                f"frame(s)")
        else:
            self.get_logger().warning(f"numba loops not available ({self._kernels.error}): "
                                      f"staying on the OpenCV path")

    def _configure(self, p: dict) -> None:
        """Camera model, panorama and frame pairing from the parameters (NodeError for a
        value that cannot work); the run-time parameter callbacks."""
        try:
            if p["fx"] > 0.0:
                fy = p["fy"] if p["fy"] > 0.0 else p["fx"]
                cx = p["cx"] if p["cx"] != 0.0 else p["image_width"] / 2.0 - 0.5
                cy = p["cy"] if p["cy"] != 0.0 else p["image_height"] / 2.0 - 0.5
                self.camera = PinholeCamera(p["image_width"], p["image_height"],
                                            p["fx"], fy, cx, cy)
            else:
                self.camera = PinholeCamera.from_fov(p["image_width"], p["image_height"],
                                                     p["fov_deg"])
            rpy = self._vector(p["camera_rpy"], "camera_rpy")
            # The OpenCV path until the numba loops are loaded (__init__).
            self.panorama = Panorama(self.camera, p["canvas_width"], p["canvas_height"],
                                     camera_rotation=quat.from_euler(rpy),
                                     feather=p["feather"], use_kernel=False)
            self.pairing = FramePairing(p["orientation_buffer_size"], p["max_pending"],
                                        RESET_JUMP)
            self.registration = (IncrementalRegistration(self.panorama) if p["refine"]
                                 else None)
            self.level = LevelView(p["canvas_width"], p["canvas_height"])
        except ProjectionError as exc:
            raise NodeError(str(exc)) from None
        if p["camera_qos"] not in ("reliable", "best_effort"):
            raise NodeError(f"camera_qos must be 'reliable' or 'best_effort', got "
                            f"{p['camera_qos']!r}")
        self.every_nth = p["every_nth_frame"]
        self.overwrite = bool(p["overwrite"])
        problem = output_path_problem(p["output_path"], self.overwrite)
        if problem:
            raise NodeError(problem)
        self.output_path = p["output_path"]
        self.add_on_set_parameters_callback(self._validate_parameters)
        self.add_post_set_parameters_callback(self._on_parameters_set)

    def _create_endpoints(self, reliable: bool) -> None:
        """The panorama publisher, the orientation subscription, the camera subscription's
        QoS (subscribed later, :meth:`_subscribe_camera`) and the ``~/save`` service."""
        # RELIABLE: KEEP_ALL, so that a burst of frames (a replay at rate 0) waits in the
        # queue instead of overwriting itself (KEEP_LAST 10 kept 11 of 200); BEST_EFFORT
        # (a live camera driver) keeps the newest. Frames that never arrive either way are
        # counted from the gaps in the publisher's sequence numbers (frames_lost).
        camera_qos = (QoSProfile(history=HistoryPolicy.KEEP_ALL,
                                 reliability=ReliabilityPolicy.RELIABLE) if reliable else
                      QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=10,
                                 reliability=ReliabilityPolicy.BEST_EFFORT))
        self._last_camera_seq: int | None = None
        #: Publisher-side wall-clock stamp (ns) of the last frame received (drain).
        self._last_frame_sent_ns = 0
        self._reliable = reliable
        # KEEP_ALL: estimates are small and every one is needed to pair frames; a bounded
        # queue dropped most of them while a frame was being stitched (run --processes).
        # TRANSIENT_LOCAL: the estimates published before this subscription matched (the
        # ukf node keeps them) pair the frames that came in meanwhile.
        orientation_qos = QoSProfile(history=HistoryPolicy.KEEP_ALL,
                                     reliability=ReliabilityPolicy.RELIABLE,
                                     durability=DurabilityPolicy.TRANSIENT_LOCAL)
        panorama_qos = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1,
                                  reliability=ReliabilityPolicy.RELIABLE,
                                  durability=DurabilityPolicy.TRANSIENT_LOCAL)
        self._pub = create_output(self, Image, "panorama", panorama_qos)
        # The orientation each stitched frame was composed at (after registration with
        # refine): the camera's view of the body's orientation, for a consumer that fuses
        # it (visual-inertial heading) or records it.
        self._camera_orientation_pub = create_output(
            self, QuaternionStamped, "camera/orientation",
            QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=100,
                       reliability=ReliabilityPolicy.RELIABLE))
        # Each registered frame with its uncertainty: the ukf fuses it (a rotation
        # measurement in the panorama's frame); the level panorama's rotation comes back.
        self._registration_pub = create_output(
            self, PoseWithCovarianceStamped, "camera/registration",
            QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=100,
                       reliability=ReliabilityPolicy.RELIABLE))
        self._registration_msg = PoseWithCovarianceStamped()
        create_input(self, QuaternionStamped, "camera/map", self._on_map, panorama_qos)
        self._orientation_sub = FallbackSubscription(
            self, QuaternionStamped, "orientation", self._on_orientation, orientation_qos,
            fallback=QoSProfile(history=HistoryPolicy.KEEP_ALL,
                                reliability=ReliabilityPolicy.RELIABLE),
            what="a publisher offers VOLATILE durability and this node subscribed "
                 "TRANSIENT_LOCAL (to get the estimates published before it matched): "
                 "re-subscribing VOLATILE so that it is heard",
            offers_enough=lambda q: q.durability == DurabilityPolicy.TRANSIENT_LOCAL)
        # The camera is subscribed once an orientation publisher is matched: a publisher
        # that waits for this subscription (the player's wait_topics) then starts only when
        # the frames can find their estimates (at rate 0, frames that arrived before the
        # filter had matched this node overflowed the queue).
        self._camera_qos = camera_qos
        self._camera_sub = None
        self._matched_at: float | None = None
        self.create_service(Trigger, "~/save", self._on_save)

    def _create_timers(self, p: dict) -> None:
        """Steady-clock timers: the camera subscription's check, /diagnostics and the
        panorama's publishing."""
        self._camera_timer = self.create_timer(0.05, self._subscribe_camera,
                                               clock=Clock(clock_type=ClockType.STEADY_TIME))
        self._diag_pub = None
        if p["diagnostics_period"] > 0.0:
            self._diag_pub = create_output(self, DiagnosticArray, "/diagnostics", 10)
            self._diag_before = dict(self.counters)
            self.create_timer(p["diagnostics_period"], self._publish_diagnostics,
                              clock=Clock(clock_type=ClockType.STEADY_TIME))
        self._timer = None
        if p["publish_rate"] > 0.0:
            # Wall-clock (steady) pacing: a display output must not flood the topic when a
            # replay with use_sim_time runs many times faster than real time.
            self._timer = self.create_timer(1.0 / p["publish_rate"], self.publish_panorama,
                                            clock=Clock(clock_type=ClockType.STEADY_TIME))

    def _subscribe_camera(self) -> None:
        """Every 50 ms until done: subscribe the camera once an orientation publisher is
        matched *and* either an estimate has arrived (the publisher has matched this node
        too: its history came) or CAMERA_SETTLE seconds have passed (a filter that has
        published nothing yet, e.g. one waiting for the player)."""
        if self._orientation_sub.get_publisher_count() == 0:
            self._matched_at = None
            return
        if self._matched_at is None:
            self._matched_at = time.monotonic()
        if (not self.counters["orientations_received"]
                and time.monotonic() - self._matched_at < CAMERA_SETTLE):
            return
        self._camera_timer.cancel()
        self.destroy_timer(self._camera_timer)
        self._camera_sub = create_input(self, Image, "camera/image_raw", self._on_image,
                                        self._camera_qos)
        self.get_logger().info(f"{self._orientation_sub.topic_name} has a publisher: "
                               f"subscribed {self._camera_sub.topic_name}")

    # ------------------------------------------------------------------ parameters

    @staticmethod
    def _vector(value, name: str) -> np.ndarray:
        v = np.asarray(list(value), dtype=np.float64)
        if v.shape != (3,) or not np.isfinite(v).all():
            raise NodeError(f"{name} must be three finite numbers, got {list(value)}")
        return v

    def _validate_parameters(self, params) -> SetParametersResult:
        new = {prm.name: prm.value for prm in params}
        if "output_path" in new:       # (overwrite alone: ~/save checks it at the next write)
            problem = output_path_problem(new.get("output_path", self.output_path),
                                          bool(new.get("overwrite", self.overwrite)))
            if problem:
                return SetParametersResult(successful=False, reason=problem)
        return SetParametersResult(successful=True)

    def _on_parameters_set(self, params) -> None:
        for prm in params:
            if prm.name == "every_nth_frame":
                self.every_nth = prm.value
            elif prm.name == "max_pending":
                self.pairing.max_pending = prm.value
                self._dropped(self.pairing.trim())
            elif prm.name == "output_path":
                self.output_path = prm.value
            elif prm.name == "overwrite":
                self.overwrite = bool(prm.value)

    # ------------------------------------------------------------------ callbacks

    @property
    def orientations(self):
        """The estimates kept for lookup (:class:`~ukf_orientation.core.panorama.projection.OrientationBuffer`)."""
        return self.pairing.orientations

    def _warn(self, kind: str, text: str) -> None:
        """A warning, at most one per ``WARN_PERIOD`` per ``kind`` (rclpy's throttle is per
        call site, and this is one site for every kind)."""
        now = time.monotonic()
        if now - self._warned.get(kind, -math.inf) >= WARN_PERIOD:
            self._warned[kind] = now
            self.get_logger().warning(text)

    def _on_orientation(self, msg: QuaternionStamped) -> None:
        self.counters["orientations_received"] += 1
        try:
            o = msg.quaternion
            q = np.array([o.w, o.x, o.y, o.z])  # message order is x, y, z, w
            reset, paired, dropped = self.pairing.add_orientation(
                stamp_to_seconds(msg.header.stamp), q)
        except (ProjectionError, ValueError, TypeError) as exc:
            self.counters["orientations_rejected"] += 1
            self._warn("orientation", f"rejected an orientation: {exc} "
                       f"({self.counters['orientations_rejected']} so far)")
            return
        if msg.header.frame_id:
            self._world_frame = msg.header.frame_id
        if reset:
            self.counters["orientation_resets"] += 1
            self.get_logger().info("orientation stamps jumped back in time: lookup buffer reset")
        for item in paired:
            self._stitch(item.frame, item.q, item.tag)
        self._dropped(dropped)

    def _on_map(self, msg: QuaternionStamped) -> None:
        """``camera/map``: the panorama frame's rotation into the gravity-aligned world
        (panorama→world) the filter has learnt; the panorama is shown turned by it."""
        q = quaternion_from_msg(msg.quaternion)
        if not (np.isfinite(q).all() and float(q @ q) > 0.0):
            return
        self.counters["map_rotations_received"] += 1
        self.level.set_rotation(q)
        self._dirty = self._dirty or self.counters["frames_stitched"] > 0

    def _on_image(self, msg: Image, info: dict) -> None:
        self.counters["frames_received"] += 1
        sent = (info or {}).get("source_timestamp")
        if isinstance(sent, int):
            self._last_frame_sent_ns = sent
        self._count_lost_frames(info)
        if (self.counters["frames_received"] - 1) % self.every_nth:
            self.counters["frames_skipped"] += 1
            return
        try:
            stamp = stamp_to_seconds(msg.header.stamp)
            frame = image_to_rgb(msg)
        except (ImageConversionError, ValueError, TypeError) as exc:
            self.counters["frames_bad_message"] += 1
            self._warn("bad_message", f"skipped an unreadable camera message: {exc} "
                       f"({self.counters['frames_bad_message']} so far)")
            return
        c = self.camera
        if frame.shape[:2] != (c.height, c.width):
            self.counters["frames_bad_size"] += 1
            self._warn("bad_size", f"skipped a {frame.shape[1]}x{frame.shape[0]} frame: expected "
                       f"{c.width}x{c.height} (parameters image_width/image_height) "
                       f"({self.counters['frames_bad_size']} so far)")
            return
        if self.orientations.latest is None or stamp > self.orientations.latest:
            self._drain_orientations()
        paired, dropped = self.pairing.add_frame(stamp, frame, msg.header.stamp)
        if paired is not None:
            self._stitch(paired.frame, paired.q, paired.tag)
        self._dropped(dropped)

    def _drain_orientations(self, limit: int = 100000) -> None:
        """Take the estimates already queued before pairing a frame newer than the latest
        one. The executor takes one message per subscription per turn, so with both
        queues backed up (a replay at rate 0) frames ran ahead of their estimates by the
        ratio of the two rates (100 Hz IMU, 15 fps camera) and overflowed ``max_pending``."""
        sub = self._orientation_sub.sub
        try:
            with sub.handle:
                for _ in range(limit):
                    taken = sub.handle.take_message(sub.msg_type, sub.raw)
                    if taken is None:
                        return
                    self._on_orientation(taken[0])
        except Exception:  # noqa: BLE001 - shutting down: the executor takes them (or not)
            return

    # ------------------------------------------------------------------ pairing

    def _dropped(self, dropped) -> None:
        for d in dropped:
            if d.reason == OVERFLOW:
                self.counters["frames_overflow"] += 1
                latest = self.orientations.latest
                self._warn("overflow", f"dropped a frame stamped {d.stamp:.6f} waiting for "
                           f"its orientation: more than max_pending={self.pairing.max_pending} "
                           f"frames wait (latest orientation: "
                           f"{'none' if latest is None else f'{latest:.6f}'}; is the filter "
                           f"running?) ({self.counters['frames_overflow']} so far)")
            else:
                self.counters["frames_too_old"] += 1
                self._warn("too_old", f"dropped a frame stamped {d.stamp:.6f}: older than "
                           f"the oldest buffered orientation ({self.orientations.oldest:.6f}) "
                           f"({self.counters['frames_too_old']} so far)")

    def _stitch(self, frame: np.ndarray, q: np.ndarray, stamp) -> None:
        result = None
        try:
            if self.registration is not None:
                result = self.registration.step(frame, q)
                q = result.q
                self.counters[f"registration_{result.status}"] += 1
            else:
                self.panorama.add(frame, q)
        except ProjectionError as exc:  # not expected: sizes and q are checked before
            self.counters["frames_bad_message"] += 1
            self._warn("stitch", f"could not stitch a frame: {exc}")
            return
        self.counters["frames_stitched"] += 1
        msg = QuaternionStamped()
        msg.header.stamp = stamp
        msg.header.frame_id = self._world_frame
        quaternion_to_msg(q, msg.quaternion)
        self._camera_orientation_pub.publish(msg)
        if result is not None and result.status == Status.REFINED:
            self._registration_pub.publish(registration_message(
                stamp, PANORAMA_FRAME, q, rotation_variance(result, self.camera),
                self._registration_msg))
            self.counters["registrations_published"] += 1
        self._last_stitched_stamp = stamp
        self._dirty = True

    # ------------------------------------------------------------------ outputs

    @property
    def image(self):
        """The panorama as published and saved: the canvas, turned level by the rotation
        ``camera/map`` last gave (as composed before one came)."""
        return self.level.image(self.panorama.image)

    def publish_panorama(self) -> bool:
        """Publish the panorama if it changed since the last time; returns whether it did."""
        if not self._dirty:
            return False
        msg = rgb_to_image(self.image, self._last_stitched_stamp, self._world_frame)
        self._pub.publish(msg)
        self._dirty = False
        self.counters["panoramas_published"] += 1
        return True

    def save(self, path: str | os.PathLike | None = None) -> Path:
        """Write the panorama as a PNG (``output_path`` by default); returns the path."""
        target = write_panorama_png(path if path is not None else self.output_path,
                                    self.image, self.overwrite)
        self.counters["panoramas_saved"] += 1
        return target

    def _on_save(self, request, response):
        try:
            path = self.save()
        except (NodeError, OSError) as exc:
            response.success = False
            response.message = str(exc)
            return response
        response.success = True
        response.message = (f"wrote {path} ({self.panorama.width}x{self.panorama.height}, "
                            f"{self.counters['frames_stitched']} frames, "
                            f"{100.0 * self.panorama.coverage:.1f}% covered)")
        self.get_logger().info(response.message)
        return response

    def _publish_diagnostics(self) -> None:
        now = dict(self.counters)
        level, message = stitcher_health(now, self._diag_before)
        values = {**{k: str(v) for k, v in now.items()},
                  "coverage (%)": f"{100.0 * self.panorama.coverage:.1f}",
                  "frames waiting": str(self.pairing.pending)}
        self._diag_pub.publish(diagnostic_array(
            self.get_clock().now().to_msg(), [diagnostic_status(
                f"{self.get_fully_qualified_name()}: panorama", "", level, message, values)]))
        self._diag_before = now

    def _count_lost_frames(self, info: dict | None) -> None:
        """Frames the publisher sent that this node never got: the gaps in its publication
        sequence numbers. Counted while exactly one publisher is matched (the numbers of
        two publishers interleave); a number that goes back is a new publisher."""
        seq = (info or {}).get("publication_sequence_number")
        if (not isinstance(seq, int) or self._camera_sub is None
                or self._camera_sub.get_publisher_count() != 1):
            self._last_camera_seq = None
            return
        last, self._last_camera_seq = self._last_camera_seq, seq
        if last is not None and seq > last + 1:
            self.counters["frames_lost"] += seq - last - 1
            self._warn("lost", f"{seq - last - 1} camera frame(s) sent but never received "
                       f"({self.counters['frames_lost']} so far; camera_qos "
                       f"{'reliable: the publisher overwrote them' if self._reliable else 'best_effort'})")

    def summary(self) -> str:
        c = self.counters
        dropped = {k: v for k, v in c.items() if v and k.startswith("frames_")
                   and k not in ("frames_received", "frames_stitched")}
        return (f"stitched {c['frames_stitched']} of {c['frames_received']} frames "
                f"({100.0 * self.panorama.coverage:.1f}% of the panorama covered)"
                + (f"; registration: {c['registration_refined']} refined, "
                   f"{c['registration_rejected']} rejected, {c['registration_imu']} left to "
                   f"the IMU" if self.registration is not None else "")
                + (f"; not stitched: {dropped}" if dropped else ""))

    def drain(self, executor) -> None:
        """Stopped (SIGINT / SIGTERM): stitch the frames and orientations still queued
        (a replay at rate 0 can send them faster than registering takes), until a frame
        published after the stop arrives (the node has caught up with a live stream), two
        turns of the executor in a row take no message (the queue is empty) or
        :data:`DRAIN_LIMIT` seconds have passed. Frames still waiting for their
        orientation then count as pending at exit."""
        stopped_ns = time.time_ns()
        end = time.monotonic() + DRAIN_LIMIT
        idle = 0
        while idle < 2 and time.monotonic() < end and executor.context.ok():
            before = (self.counters["frames_received"], self.counters["orientations_received"])
            executor.spin_once(timeout_sec=0.05)
            if self._last_frame_sent_ns >= stopped_ns:
                break
            idle = idle + 1 if before == (self.counters["frames_received"],
                                          self.counters["orientations_received"]) else 0

    def destroy_node(self) -> None:
        """Write the PNG (if a frame was stitched and ``output_path`` is set), then destroy.

        The outcome is logged after the node is gone: after Ctrl-C the context is already
        shut down and a live node's logger would fail to publish to ``/rosout``."""
        note = None
        if self._kernels is not None:
            self._kernels.close()      # a child still compiling is killed
        if not self._destroyed:
            self._destroyed = True
            self.counters["frames_pending_at_exit"] += self.pairing.clear_pending()
            if self.output_path and self.counters["frames_stitched"]:
                try:
                    note = (self.get_logger().info, f"wrote {self.save()}")
                except (NodeError, OSError) as exc:
                    note = (self.get_logger().error, f"could not write the panorama: {exc}")
        super().destroy_node()
        if note is not None:
            note[0](note[1])


def main(args=None) -> int:
    """Console script ``stitcher`` / ``ros2 run ukf_orientation stitcher``."""
    return run_node(StitcherNode, args, name="stitcher")


if __name__ == "__main__":
    raise SystemExit(main())
