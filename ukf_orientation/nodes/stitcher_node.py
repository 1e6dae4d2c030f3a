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
the neighbouring estimates (:class:`~ukf_orientation.core.projection.OrientationBuffer`).
A frame newer than the latest estimate waits in a bounded queue (``max_pending``) until
the estimate after it arrives; it is dropped once a frame ``max_wait`` seconds newer (stamp
time, never the wall clock) has arrived. Frames older than the oldest buffered estimate
are dropped as too old. Every drop is counted (:attr:`StitcherNode.counters`) and warned
about, throttled. All geometry lives in :mod:`ukf_orientation.core.projection`; see
the README (section "The stitcher node") for the frames and the pixel convention.
"""
from __future__ import annotations

import os
from collections import deque
from pathlib import Path

import cv2
import numpy as np
from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import QuaternionStamped
from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rcl_interfaces.msg import SetParametersResult
from sensor_msgs.msg import Image
from std_srvs.srv import Trigger

from ..conversions.diagnostics import diagnostic_array, diagnostic_status
from ..conversions.image import ImageConversionError, image_to_rgb, rgb_to_image
from ..conversions.stamp import stamp_to_seconds
from ..core import quaternion as quat
from ..core.health import stitcher_health
from ..core.projection import (
    LookupStatus, OrientationBuffer, Panorama, PinholeCamera, ProjectionError,
)
from ._common import NodeError, declare, run_node

__all__ = ["StitcherNode", "main"]

#: Seconds between repeated warnings of one kind.
WARN_PERIOD = 5.0
#: A stamp this much older than the newest one seen means the source restarted (a loop).
RESET_JUMP = 1.0

COUNTERS = (
    "frames_received",        # camera messages received
    "frames_lost",            # sent by the camera publisher, never received (sequence gaps)
    "frames_skipped",         # not every_nth_frame
    "frames_stitched",        # added to the panorama
    "frames_too_old",         # older than the oldest buffered orientation
    "frames_timed_out",       # waited max_wait (stamp time) without an orientation after them
    "frames_overflow",        # the pending queue was full (max_pending)
    "frames_bad_size",        # not image_width x image_height
    "frames_bad_message",     # unreadable Image (encoding, step, data size, stamp)
    "frames_pending_at_exit",  # still waiting when the node was destroyed
    "orientations_received",
    "orientations_rejected",  # non-finite or zero quaternion / stamp
    "orientation_resets",     # jump back in time: buffer cleared
    "panoramas_published",
    "panoramas_saved",
)


def output_path_problem(value) -> str | None:
    """Why ``value`` cannot be the panorama's ``output_path`` (None: it can). Empty means
    "no file"; otherwise a ``.png`` path whose folder exists (never created here, as the
    command line's ``-o``: a typo must not make folders anywhere)."""
    text = str(value)
    if not text:
        return None
    path = Path(text).expanduser()
    if path.suffix.lower() != ".png":
        return f"output_path {text!r}: the panorama is written as PNG; name it *.png"
    if path.is_dir():
        return f"output_path {text!r} is a folder; give a file name ending in .png"
    parent = path.parent if str(path.parent) else Path(".")
    if not parent.is_dir():
        return f"output_path {text!r}: folder {parent} does not exist"
    return None


class StitcherNode(Node):
    """One node; ``**kwargs`` go to :class:`rclpy.node.Node` (context, parameter_overrides,
    cli_args, ...)."""

    def __init__(self, node_name: str = "stitcher", **kwargs) -> None:
        super().__init__(node_name, **kwargs)
        self.counters: dict[str, int] = {k: 0 for k in COUNTERS}
        p = self._declare_parameters()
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
            self._vector(p["camera_offset"], "camera_offset")
            self.panorama = Panorama(self.camera, p["canvas_width"], p["canvas_height"],
                                     camera_rotation=quat.from_euler(rpy),
                                     feather=p["feather"])
            self.orientations = OrientationBuffer(p["orientation_buffer_size"], RESET_JUMP)
        except ProjectionError as exc:
            raise NodeError(str(exc)) from None
        if p["camera_qos"] not in ("reliable", "best_effort"):
            raise NodeError(f"camera_qos must be 'reliable' or 'best_effort', got "
                            f"{p['camera_qos']!r}")
        self.every_nth = p["every_nth_frame"]
        self.max_wait = p["max_wait"]
        self.max_pending = p["max_pending"]
        problem = output_path_problem(p["output_path"])
        if problem:
            raise NodeError(problem)
        self.output_path = p["output_path"]
        self.add_on_set_parameters_callback(self._validate_parameters)
        self.add_post_set_parameters_callback(self._on_parameters_set)

        # (stamp seconds, RGB frame, header stamp) of frames waiting for their orientation
        self._pending: deque[tuple[float, np.ndarray, object]] = deque()
        self._newest_frame_stamp: float | None = None
        self._last_stitched_stamp = None  # builtin_interfaces/Time of the latest stitched frame
        self._world_frame = "world"
        self._dirty = False
        self._destroyed = False

        # RELIABLE: KEEP_ALL, so that a burst of frames (a replay at rate 0) waits in the
        # queue instead of overwriting itself (KEEP_LAST 10 kept 11 of 200); BEST_EFFORT
        # (a live camera driver) keeps the newest. Frames that never arrive either way are
        # counted from the gaps in the publisher's sequence numbers (frames_lost).
        reliable = p["camera_qos"] == "reliable"
        camera_qos = (QoSProfile(history=HistoryPolicy.KEEP_ALL,
                                 reliability=ReliabilityPolicy.RELIABLE) if reliable else
                      QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=10,
                                 reliability=ReliabilityPolicy.BEST_EFFORT))
        self._last_camera_seq: int | None = None
        self._reliable = reliable
        # KEEP_ALL: estimates are small and every one is needed to pair frames; a bounded
        # queue dropped most of them while a frame was being stitched (run --processes).
        orientation_qos = QoSProfile(history=HistoryPolicy.KEEP_ALL,
                                     reliability=ReliabilityPolicy.RELIABLE)
        panorama_qos = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1,
                                  reliability=ReliabilityPolicy.RELIABLE,
                                  durability=DurabilityPolicy.TRANSIENT_LOCAL)
        self._pub = self.create_publisher(Image, "panorama", panorama_qos)
        self.create_subscription(QuaternionStamped, "orientation", self._on_orientation,
                                 orientation_qos)
        self._camera_sub = self.create_subscription(Image, "camera/image_raw", self._on_image,
                                                    camera_qos)
        self.create_service(Trigger, "~/save", self._on_save)
        self._diag_pub = None
        if p["diagnostics_period"] > 0.0:
            self._diag_pub = self.create_publisher(DiagnosticArray, "/diagnostics", 10)
            self._diag_before = dict(self.counters)
            self.create_timer(p["diagnostics_period"], self._publish_diagnostics,
                              clock=Clock(clock_type=ClockType.STEADY_TIME))
        self._timer = None
        if p["publish_rate"] > 0.0:
            # Wall-clock (steady) pacing: a display output must not flood the topic when a
            # replay with use_sim_time runs many times faster than real time.
            self._timer = self.create_timer(1.0 / p["publish_rate"], self.publish_panorama,
                                            clock=Clock(clock_type=ClockType.STEADY_TIME))
        c = self.camera
        self.get_logger().info(
            f"stitching {c.width}x{c.height} frames (fx={c.fx:.1f} fy={c.fy:.1f} "
            f"cx={c.cx:.1f} cy={c.cy:.1f}, {c.horizontal_fov_deg:.1f}x"
            f"{c.vertical_fov_deg:.1f} deg) into a {self.panorama.width}x"
            f"{self.panorama.height} panorama; output {self.output_path or '(none)'}")

    # ------------------------------------------------------------------ parameters

    def _declare_parameters(self) -> dict:
        n = self
        return {
            "canvas_width": declare(n, "canvas_width", 1920, "Panorama width (pixels, 360 deg "
                                    "of longitude).", lo=8, hi=16384, read_only=True),
            "canvas_height": declare(n, "canvas_height", 960, "Panorama height (pixels, 180 "
                                     "deg of latitude; 2:1 is square pixels).", lo=4,
                                     hi=8192, read_only=True),
            "image_width": declare(n, "image_width", 320, "Expected camera image width "
                                   "(pixels); other sizes are counted and skipped.", lo=2,
                                   hi=16384, read_only=True),
            "image_height": declare(n, "image_height", 240, "Expected camera image height "
                                    "(pixels).", lo=2, hi=16384, read_only=True),
            "fov_deg": declare(n, "fov_deg", 60.0, "Horizontal field of view (deg) of the "
                               "pinhole camera; used when fx is 0.", lo=1.0, hi=170.0,
                               read_only=True),
            "fx": declare(n, "fx", 0.0, "Focal length x (pixels); 0 = from fov_deg.", lo=0.0,
                          hi=1e6, read_only=True),
            "fy": declare(n, "fy", 0.0, "Focal length y (pixels); 0 = fx.", lo=0.0, hi=1e6,
                          read_only=True),
            "cx": declare(n, "cx", 0.0, "Principal point x (pixels, pixel centres at "
                          "integers); 0 = image_width/2 - 0.5.", lo=-1e5, hi=1e5,
                          read_only=True),
            "cy": declare(n, "cy", 0.0, "Principal point y (pixels); 0 = image_height/2 - "
                          "0.5.", lo=-1e5, hi=1e5, read_only=True),
            "camera_rpy": declare(n, "camera_rpy", [0.0, 0.0, 0.0], "Camera-to-body "
                                  "rotation as roll, pitch, yaw (rad, ZYX) of the camera "
                                  "link (x forward) in the body frame; 0 = camera looks "
                                  "along body x.", read_only=True,
                                  constraints="three finite numbers"),
            "camera_offset": declare(n, "camera_offset", [0.0, 0.0, 0.1], "Camera position "
                                     "in the body frame (m). Ignored: for a distant scene "
                                     "the parallax is far below a pixel.", read_only=True,
                                     constraints="three finite numbers"),
            "camera_qos": declare(n, "camera_qos", "reliable", "Reliability of the camera "
                                  "subscription: reliable or best_effort (for sensor-data "
                                  "publishers).", read_only=True,
                                  constraints="reliable | best_effort"),
            "feather": declare(n, "feather", True, "Centre-weighted blending (else a plain "
                               "mean of the frames).", read_only=True),
            "every_nth_frame": declare(n, "every_nth_frame", 1, "Stitch every Nth received "
                                       "frame (1 = all).", lo=1, hi=10000),
            "output_path": declare(n, "output_path", "panorama.png", "PNG written by ~/save "
                                   "and at shutdown; empty = none."),
            "publish_rate": declare(n, "publish_rate", 1.0, "Rate (Hz of wall-clock time, "
                                    "even with use_sim_time) of publishing the panorama "
                                    "when it changed; 0 = never.",
                                    lo=0.0, hi=100.0, read_only=True),
            "max_wait": declare(n, "max_wait", 0.5, "How long (s of stamp time) a frame "
                                "waits for the orientation estimate after its stamp.",
                                lo=0.0, hi=3600.0),
            "max_pending": declare(n, "max_pending", 30, "Most frames waiting for their "
                                   "orientation; the oldest is dropped beyond.", lo=1,
                                   hi=10000),
            "diagnostics_period": declare(n, "diagnostics_period", 1.0, "Seconds (steady "
                                          "clock) between two /diagnostics reports (the "
                                          "counters, coverage, frames dropped since the "
                                          "last one as WARN); 0: none.", lo=0.0, hi=3600.0,
                                          read_only=True),
            "orientation_buffer_size": declare(n, "orientation_buffer_size", 2000,
                                               "Orientation estimates kept for lookup "
                                               "(20 s at 100 Hz).", lo=2, hi=10_000_000,
                                               read_only=True),
        }

    @staticmethod
    def _vector(value, name: str) -> np.ndarray:
        v = np.asarray(list(value), dtype=np.float64)
        if v.shape != (3,) or not np.isfinite(v).all():
            raise NodeError(f"{name} must be three finite numbers, got {list(value)}")
        return v

    def _validate_parameters(self, params) -> SetParametersResult:
        for prm in params:
            if prm.name == "output_path":
                problem = output_path_problem(prm.value)
                if problem:
                    return SetParametersResult(successful=False, reason=problem)
        return SetParametersResult(successful=True)

    def _on_parameters_set(self, params) -> None:
        for prm in params:
            if prm.name == "every_nth_frame":
                self.every_nth = prm.value
            elif prm.name == "max_wait":
                self.max_wait = prm.value
            elif prm.name == "max_pending":
                self.max_pending = prm.value
                self._expire_pending()
            elif prm.name == "output_path":
                self.output_path = prm.value

    # ------------------------------------------------------------------ callbacks

    def _warn(self, text: str) -> None:
        self.get_logger().warning(text, throttle_duration_sec=WARN_PERIOD)

    def _on_orientation(self, msg: QuaternionStamped) -> None:
        self.counters["orientations_received"] += 1
        try:
            o = msg.quaternion
            q = np.array([o.w, o.x, o.y, o.z])  # message order is x, y, z, w
            reset = self.orientations.add(stamp_to_seconds(msg.header.stamp), q)
        except (ProjectionError, ValueError, TypeError) as exc:
            self.counters["orientations_rejected"] += 1
            self._warn(f"rejected an orientation: {exc} "
                       f"({self.counters['orientations_rejected']} so far)")
            return
        if msg.header.frame_id:
            self._world_frame = msg.header.frame_id
        if reset:
            self.counters["orientation_resets"] += 1
            self.get_logger().info("orientation stamps jumped back in time: lookup buffer reset")
        self._resolve_pending()

    def _on_image(self, msg: Image, info: dict) -> None:
        self.counters["frames_received"] += 1
        self._count_lost_frames(info)
        if (self.counters["frames_received"] - 1) % self.every_nth:
            self.counters["frames_skipped"] += 1
            return
        try:
            stamp = stamp_to_seconds(msg.header.stamp)
            frame = image_to_rgb(msg)
        except (ImageConversionError, ValueError, TypeError) as exc:
            self.counters["frames_bad_message"] += 1
            self._warn(f"skipped an unreadable camera message: {exc} "
                       f"({self.counters['frames_bad_message']} so far)")
            return
        c = self.camera
        if frame.shape[:2] != (c.height, c.width):
            self.counters["frames_bad_size"] += 1
            self._warn(f"skipped a {frame.shape[1]}x{frame.shape[0]} frame: expected "
                       f"{c.width}x{c.height} (parameters image_width/image_height) "
                       f"({self.counters['frames_bad_size']} so far)")
            return
        if (self._newest_frame_stamp is None or stamp > self._newest_frame_stamp
                or stamp < self._newest_frame_stamp - RESET_JUMP):
            self._newest_frame_stamp = stamp
        status, q = self.orientations.lookup(stamp)
        if status is LookupStatus.OK:
            self._stitch(frame, q, msg.header.stamp)
        elif status is LookupStatus.TOO_OLD:
            self._drop_too_old(stamp)
        else:
            self._pending.append((stamp, frame, msg.header.stamp))
            self._expire_pending()

    # ------------------------------------------------------------------ pairing

    def _drop_too_old(self, stamp: float) -> None:
        self.counters["frames_too_old"] += 1
        self._warn(f"dropped a frame stamped {stamp:.6f}: older than the oldest buffered "
                   f"orientation ({self.orientations.oldest:.6f}) "
                   f"({self.counters['frames_too_old']} so far)")

    def _resolve_pending(self) -> None:
        if not self._pending:
            return
        keep: deque = deque()
        for item in self._pending:
            status, q = self.orientations.lookup(item[0])
            if status is LookupStatus.OK:
                self._stitch(item[1], q, item[2])
            elif status is LookupStatus.TOO_OLD:
                self._drop_too_old(item[0])
            else:
                keep.append(item)
        self._pending = keep

    def _expire_pending(self) -> None:
        """Drop the frames that waited ``max_wait`` (stamp time), then the oldest beyond
        ``max_pending``."""
        newest = self._newest_frame_stamp
        if newest is not None and self._pending:
            keep: deque = deque()
            for item in self._pending:
                if newest - item[0] > self.max_wait:
                    self.counters["frames_timed_out"] += 1
                    latest = self.orientations.latest
                    self._warn(f"dropped a frame stamped {item[0]:.6f}: no orientation after "
                               f"it within max_wait={self.max_wait} s (latest orientation: "
                               f"{'none' if latest is None else f'{latest:.6f}'}) "
                               f"({self.counters['frames_timed_out']} so far)")
                else:
                    keep.append(item)
            self._pending = keep
        while len(self._pending) > self.max_pending:
            self._pending.popleft()
            self.counters["frames_overflow"] += 1
            self._warn(f"dropped a frame waiting for its orientation: more than max_pending="
                       f"{self.max_pending} frames pending "
                       f"({self.counters['frames_overflow']} so far)")

    def _stitch(self, frame: np.ndarray, q: np.ndarray, stamp) -> None:
        try:
            self.panorama.add(frame, q)
        except ProjectionError as exc:  # not expected: sizes and q are checked before
            self.counters["frames_bad_message"] += 1
            self._warn(f"could not stitch a frame: {exc}")
            return
        self.counters["frames_stitched"] += 1
        self._last_stitched_stamp = stamp
        self._dirty = True

    # ------------------------------------------------------------------ outputs

    def publish_panorama(self) -> bool:
        """Publish the panorama if it changed since the last time; returns whether it did."""
        if not self._dirty:
            return False
        msg = rgb_to_image(self.panorama.image, self._last_stitched_stamp, self._world_frame)
        self._pub.publish(msg)
        self._dirty = False
        self.counters["panoramas_published"] += 1
        return True

    def save(self, path: str | os.PathLike | None = None) -> Path:
        """Write the panorama as a PNG (``output_path`` by default); returns the path."""
        text = str(path if path is not None else self.output_path)
        if not text:
            raise NodeError("output_path is empty: no file to write")
        problem = output_path_problem(text)
        if problem:                       # e.g. its folder was removed since it was set
            raise NodeError(problem)
        target = Path(text).expanduser()
        bgr = cv2.cvtColor(np.ascontiguousarray(self.panorama.image), cv2.COLOR_RGB2BGR)
        from ..core.atomic import atomic_path

        with atomic_path(target) as tmp:      # a PNG appears whole or not at all
            try:
                ok = cv2.imwrite(str(tmp), bgr)
            except cv2.error as exc:
                raise NodeError(f"{target}: OpenCV could not write the PNG "
                                f"({str(exc).strip().splitlines()[-1]})") from None
            if not ok:
                raise NodeError(f"{target}: OpenCV could not write the PNG")
        self.counters["panoramas_saved"] += 1
        return target.resolve()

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
                  "frames waiting": str(len(self._pending))}
        self._diag_pub.publish(diagnostic_array(
            self.get_clock().now().to_msg(), [diagnostic_status(
                f"{self.get_fully_qualified_name()}: panorama", "", level, message, values)]))
        self._diag_before = now

    def _count_lost_frames(self, info: dict | None) -> None:
        """Frames the publisher sent that this node never got: the gaps in its publication
        sequence numbers. Counted while exactly one publisher is matched (the numbers of
        two publishers interleave); a number that goes back is a new publisher."""
        seq = (info or {}).get("publication_sequence_number")
        if not isinstance(seq, int) or self._camera_sub.get_publisher_count() != 1:
            self._last_camera_seq = None
            return
        last, self._last_camera_seq = self._last_camera_seq, seq
        if last is not None and seq > last + 1:
            self.counters["frames_lost"] += seq - last - 1
            self._warn(f"{seq - last - 1} camera frame(s) sent but never received "
                       f"({self.counters['frames_lost']} so far; camera_qos "
                       f"{'reliable: the publisher overwrote them' if self._reliable else 'best_effort'})")

    def summary(self) -> str:
        c = self.counters
        dropped = {k: v for k, v in c.items() if v and k.startswith("frames_")
                   and k not in ("frames_received", "frames_stitched")}
        return (f"stitched {c['frames_stitched']} of {c['frames_received']} frames "
                f"({100.0 * self.panorama.coverage:.1f}% of the panorama covered)"
                + (f"; not stitched: {dropped}" if dropped else ""))

    def destroy_node(self) -> None:
        """Write the PNG (if a frame was stitched and ``output_path`` is set), then destroy.

        The outcome is logged after the node is gone: after Ctrl-C the context is already
        shut down and a live node's logger would fail to publish to ``/rosout``."""
        note = None
        if not self._destroyed:
            self._destroyed = True
            self.counters["frames_pending_at_exit"] += len(self._pending)
            self._pending.clear()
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
