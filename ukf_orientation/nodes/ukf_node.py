"""The ``ukf`` node: orientation from ``sensor_msgs/Imu`` with the core's quaternion UKF.

Subscribes ``imu/data_raw`` and, with ``use_mag`` (default), ``imu/mag``
(``sensor_msgs/MagneticField``, tesla, REP 145: used once messages arrive, fed by their
stamps at their own rate, :class:`~ukf_orientation.core.filter.mag_stream.MagStream`;
the heading is then absolute). For every accepted IMU input it publishes ``orientation``
(``geometry_msgs/QuaternionStamped``, body→world, frame_id ``fixed_frame``, axes
``world_frame`` enu/ned/nwu with ``yaw_offset`` and ``declination`` applied, see
:mod:`ukf_orientation.core.filter.world_frame`; always, RELIABLE and
TRANSIENT_LOCAL so that a late subscriber gets the recent estimates) and ``imu/data`` (the
input with ``orientation`` and its 3×3 covariance filled in; only while it has a
subscriber), both stamped with the input's stamp. dt comes from the stamps only, never
from a clock. A gyro whose ``angular_velocity_covariance[0]`` is -1 (an accelerometer whose
``linear_acceleration_covariance[0]`` is -1) is treated as missing in that message (see
:mod:`ukf_orientation.conversions.imu`). The defaults are the generic ones; a sensor
profile is a parameters file (``--ros-args --params-file config/ese650.yaml``). Topics,
QoS and parameters: docs/nodes.md.
"""
from __future__ import annotations

import time
from dataclasses import asdict

import numpy as np
import rclpy.node
from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import PoseWithCovarianceStamped, QuaternionStamped
from rcl_interfaces.msg import SetParametersResult
from rclpy.clock import Clock, ClockType
from rclpy.qos import DurabilityPolicy, ReliabilityPolicy
from sensor_msgs.msg import Imu, MagneticField
from std_srvs.srv import Trigger

from ..conversions.camera import parse_registration
from ..conversions.imu import parse_imu, quaternion_to_msg, set_orientation
from ..conversions.mag import parse_magnetic_field
from ..conversions.stamp import NS_PER_S
from ..conversions.diagnostics import diagnostic_array, diagnostic_status
from ..core.filter.health import filter_health
from ..core.filter.input_checks import MagUnitsCheck, UnitsCheck
from ..core.filter.camera import CameraResult
from ..core.filter.delayed import DelayedFilter
from ..core.filter.mag_stream import MAX_AHEAD, MagStream
from ..core.filter.world_frame import apply_rotation, output_rotation, world_axes
from ..core.filter.kernel_loader import KernelLoader, switch_backend
from ..core.filter.stamp_resets import StampResetPolicy
from ..core.filter.ukf import MagStepResult, OrientationUKF, StepResult
from ..core.filter.params import PARAMETER_SPECS, FilterParamError, FilterParams
from .parameter_tables import NODE_PARAMETERS
from ._common import (
    PUBLISHER_DEPTH, FallbackSubscription, NodeError, TypeWatch, create_input, create_output,
    declare_table, frame_id_problem, qos_profile, run_node, warn_unknown_parameters,
)

__all__ = ["UkfNode", "main", "NODE_PARAMETERS", "MADGWICK_IGNORED"]

_REJECTED = (StepResult.REJECTED_NONFINITE, StepResult.REJECTED_DT)

#: imu_filter_madgwick's parameters this node does not take → why (one warning each when
#: given; docs/nodes.md has the whole mapping).
MADGWICK_IGNORED = {
    "gain": "Madgwick's gradient gain has no counterpart: the UKF weighs each sensor by "
            "its noise density (gyro_noise_density, mag_heading_noise, ...)",
    "zeta": "Madgwick's gyro-drift gain: the UKF estimates the gyro bias as a state "
            "(gyro_bias_walk)",
    "orientation_stddev": "the published orientation covariance is the filter's own "
                          "(heading sigma from the magnetometer), not a constant",
    "publish_tf": "this node publishes no tf (orientation and imu/data only)",
    "reverse_tf": "this node publishes no tf",
    "constant_dt": "dt always comes from the stamps",
    "publish_debug_topics": "no debug topics; /diagnostics carries the filter's state",
    "stateless": "no stateless mode (the filter is the point)",
    "remove_gravity_vector": "imu/data keeps the input's linear_acceleration",
    "use_magnetic_field_msg": "imu/mag is always sensor_msgs/MagneticField",
}

_MAG_WARN = {MagStepResult.REJECTED_STAMP: "is not after the previous imu/mag sample "
                                           "(out of order): dropped",
             MagStepResult.STALE: "is more than mag_max_age from the last imu/data_raw "
                                  "stamp (or came before any): dropped",
             MagStepResult.REJECTED_NONFINITE: "is not finite: dropped"}


_CAMERA_WARN = {
    CameraResult.TOO_OLD: "is older than the filter's history (camera_max_delay): dropped",
    CameraResult.TOO_EARLY: "is more than 10 s after the last imu/data_raw stamp (a camera "
                            "on another clock? camera_time_offset): dropped",
    CameraResult.REJECTED_NONFINITE: "is not finite: dropped"}


class UkfNode(rclpy.node.Node):
    """Thin wrapper of :class:`~ukf_orientation.core.filter.ukf.OrientationUKF`."""

    def __init__(self, **kwargs):
        super().__init__("ukf", **kwargs)
        filter_table = {
            name: (int(default) if name == "mean_iterations" else float(default),
                   f"{text} [{unit}]", (lo, hi) if lo is not None else None)
            for name, (default, lo, hi, unit, text) in PARAMETER_SPECS.items()}
        self._filter_params = FilterParams(**declare_table(self, filter_table))
        node_values = declare_table(self, NODE_PARAMETERS)
        for name in ("fixed_frame", "world_frame"):
            value = node_values[name]
            problem = (None if name == "world_frame" and world_axes(value) is not None
                       else frame_id_problem(name, value))
            if problem:
                raise NodeError(f"ukf: {problem}")
        self._apply_calibration(str(node_values["calibration_file"]))
        self._fixed_frame = str(node_values["fixed_frame"])
        self._world_axes = "enu"
        self._set_world_frame(str(node_values["world_frame"]))
        self._yaw_offset = float(node_values["yaw_offset"])
        self._declination = float(node_values["declination"])
        self._mag_bias = [float(node_values[f"mag_bias_{a}"]) for a in "xyz"]
        self._mag_cal = None
        if str(node_values["mag_calibration_file"]):
            from ..core.data.mag_calibration import MagCalibration

            # MagCalibrationError: one line from run_node
            self._mag_cal = MagCalibration.load(str(node_values["mag_calibration_file"]))
        self._stamp_resets = StampResetPolicy(float(node_values["reset_on_time_jump"]),
                                              int(node_values["reset_after_rejected"]))
        self._warn_period = float(node_values["warn_period"])

        # The numba kernel from numba's disk cache; without one (the first start after an
        # install or a build) a child process compiles it (10-25 s) while this node filters
        # with the numpy reference, and the filter moves onto the kernel, state and all,
        # once it is there (_check_kernel). Never compiled here: that held the GIL, so the
        # node answered nothing and did not stop on Ctrl-C for as long.
        self._t_start = time.monotonic()
        self._kernel = KernelLoader(self._filter_params)
        self.ukf = OrientationUKF(self._filter_params, use_kernel=self._kernel.ready)
        #: samples filtered on the numpy reference before the kernel was ready
        self.reference_samples = 0
        self.received = 0
        self.published = 0
        self.time_jump_resets = 0
        self.rejected_stamp = 0
        #: imu/mag messages received, and those with an invalid header stamp
        self.mag_received = 0
        self.mag_rejected_header = 0
        self._mag_stream = MagStream()
        self._mag_units = MagUnitsCheck()
        #: the filter with its history for late camera rotations (use_camera), else None;
        #: ``_feed`` is what the IMU and magnetometer samples go to
        self.camera = DelayedFilter(self.ukf) if bool(node_values["use_camera"]) else None
        self._feed = self.camera if self.camera is not None else self.ukf
        self.registrations_received = 0

        depth = int(node_values["qos_depth"])
        sub_qos = qos_profile(depth, reliable=bool(node_values["reliable"]))
        pub_qos = qos_profile(PUBLISHER_DEPTH)
        self._orientation = QuaternionStamped()
        # TRANSIENT_LOCAL: a subscriber that matches late (a stitcher whose camera frames
        # arrived before it had matched this node) still gets the recent estimates. Every
        # accepted sample is published on it, listened to or not, to fill that history.
        orientation_qos = qos_profile(PUBLISHER_DEPTH)
        orientation_qos.durability = DurabilityPolicy.TRANSIENT_LOCAL
        self._pub_orientation = create_output(self, QuaternionStamped, "orientation",
                                              orientation_qos)
        self._pub_imu = create_output(self, Imu, "imu/data", pub_qos)
        self._sub = FallbackSubscription(
            self, Imu, "imu/data_raw", self._on_imu, sub_qos,
            fallback=qos_profile(depth, reliable=False), warn_period=self._warn_period,
            what="a publisher offers BEST_EFFORT (sensor-data QoS) and this node subscribed "
                 "RELIABLE: re-subscribing BEST_EFFORT so that it is heard (set "
                 "reliable:=false to start so)",
            offers_enough=lambda q: q.reliability == ReliabilityPolicy.RELIABLE)
        self._mag_sub = None
        if bool(node_values["use_mag"]):
            self._mag_sub = FallbackSubscription(
                self, MagneticField, "imu/mag", self._on_mag, sub_qos,
                fallback=qos_profile(depth, reliable=False), warn_period=self._warn_period,
                what="a publisher offers BEST_EFFORT (sensor-data QoS) and this node "
                     "subscribed RELIABLE: re-subscribing BEST_EFFORT so that it is heard",
                offers_enough=lambda q: q.reliability == ReliabilityPolicy.RELIABLE)
        self._camera_sub = self._pub_map = None
        if self.camera is not None:
            self._camera_sub = create_input(
                self, PoseWithCovarianceStamped, "camera/registration",
                self._on_registration, qos_profile(depth, reliable=True))
            map_qos = qos_profile(1)
            map_qos.durability = DurabilityPolicy.TRANSIENT_LOCAL
            self._pub_map = create_output(self, QuaternionStamped, "camera/map", map_qos)
            self._map_msg = QuaternionStamped()
        self.manual_resets = 0
        period = float(node_values["diagnostics_period"])
        self._diag_pub = None
        if period > 0:
            self._diag_pub = create_output(self, DiagnosticArray, "/diagnostics", 10)
            self._diag_before = self.counters()
            self._diag_t = time.monotonic()
            self.create_timer(period, self._publish_diagnostics,
                              clock=Clock(clock_type=ClockType.STEADY_TIME))
        watched = {self._sub.topic_name: "sensor_msgs/msg/Imu"}
        if self._mag_sub is not None:
            watched[self._mag_sub.topic_name] = "sensor_msgs/msg/MagneticField"
        self._type_watch = TypeWatch(self, watched)      # an imu/mag of another type
        self._units = UnitsCheck(gravity=self._filter_params.gravity, expect="this node")
        self._frame_id: str | None = None
        self.create_service(Trigger, "~/reset", self._on_reset)
        warn_unknown_parameters(self, MADGWICK_IGNORED)
        self.add_on_set_parameters_callback(self._validate_parameters)
        self.add_post_set_parameters_callback(self._apply_parameters)
        self._kernel_timer = None
        if self._kernel.compiling:
            backend = ("numpy reference backend while a child process compiles the numba "
                       "kernel (no compiled cache yet)")
            self._kernel_timer = self.create_timer(
                0.1, self._check_kernel, clock=Clock(clock_type=ClockType.STEADY_TIME))
        elif self.ukf.use_kernel:
            backend = "kernel backend"
        else:
            backend = f"numpy reference backend ({self._kernel.error})"
        mag = f" + {self._mag_sub.topic_name}" if self._mag_sub is not None else ""
        if self._camera_sub is not None:
            mag += f" + {self._camera_sub.topic_name}"
        self.get_logger().info(
            f"ukf: {self._sub.topic_name}{mag} -> {self._pub_orientation.topic_name} "
            f"(frame '{self._fixed_frame}', {self._world_axes.upper()}), "
            f"{self._pub_imu.topic_name}; {backend}")

    def _set_world_frame(self, value: str) -> None:
        """``world_frame``: the axes (enu/ned/nwu), or — its meaning before issue 20 — the
        frame_id, then taken as ``fixed_frame`` with a deprecation warning."""
        axes = world_axes(value)            # any case: world_frame:=NED is NED
        if axes is not None:
            self._world_axes = axes
            return
        self._fixed_frame = value
        self.get_logger().warning(
            f"world_frame '{value}' is a frame id: world_frame now names the axes of the "
            f"orientation (enu, ned or nwu, as imu_filter_madgwick) and the frame id is "
            f"fixed_frame; publishing in frame '{value}' with {self._world_axes.upper()} "
            f"axes (set fixed_frame:={value} instead: this use of world_frame is "
            f"deprecated)")

    def _check_kernel(self) -> None:
        """Every 0.1 s while the kernel compiles: once it is ready, the filter continues
        on it from its current state (:func:`~ukf_orientation.core.filter.kernel_loader.
        switch_backend`); if it cannot be had, the node stays on the reference."""
        state = self._kernel.poll()
        if state is None:
            return
        self._kernel_timer.cancel()
        self.destroy_timer(self._kernel_timer)
        self._kernel_timer = None
        if state:
            self._set_filter(switch_backend(self.ukf, use_kernel=True))
            self.get_logger().info(
                f"numba kernel ready {time.monotonic() - self._t_start:.1f} s after the "
                f"start (compiled in {self._kernel.compile_seconds:.1f} s by a child "
                f"process): switched from the numpy reference after "
                f"{self.reference_samples} sample(s), state kept")
        else:
            self.get_logger().warning(
                f"numba kernel not available ({self._kernel.error}): staying on the numpy "
                f"reference (about 1 ms per sample)")

    def _set_filter(self, ukf: OrientationUKF) -> None:
        """Continue on ``ukf`` (another backend, new parameters): the camera's history
        and the panorama's frame go on with it."""
        self.ukf = ukf
        if self.camera is not None:
            self.camera.replace_filter(ukf)
        self._feed = self.camera if self.camera is not None else ukf

    def _apply_calibration(self, path: str) -> None:
        """What a calibration file says about the filter (its ``gyro_scale_std``: see
        :func:`~ukf_orientation.core.filter.ukf.params_for`), set as the node's own parameters so
        that ``ros2 param get`` shows the values in use."""
        from rclpy.parameter import Parameter

        from ..core.data.calibration_files import load_named_calibration
        from ..core.filter.ukf import params_for

        cal = load_named_calibration(path)    # CalibrationError: one line from run_node
        if cal is None:                        # empty or 'datasheet'
            return
        adjusted = params_for(self._filter_params, cal)
        if adjusted == self._filter_params:
            return
        before = self._filter_params.as_dict()
        changed = [Parameter(k, value=v) for k, v in adjusted.as_dict().items()
                   if v != before[k]]
        self.set_parameters(changed)
        self._filter_params = adjusted
        self.get_logger().info(
            f"calibration {path}: " + ", ".join(f"{p.name}={p.value:g}" for p in changed))

    # ---- input --------------------------------------------------------------------------
    def _on_imu(self, msg: Imu) -> None:
        self.received += 1
        stamp = msg.header.stamp
        if stamp.sec < 0 or stamp.nanosec >= NS_PER_S:
            # Not a time (builtin_interfaces/Time: sec >= 0 here, nanosec < 1e9).
            self.rejected_stamp += 1
            self.get_logger().warning(
                f"rejected a sample with an invalid stamp (sec {stamp.sec}, nanosec "
                f"{stamp.nanosec}: nanosec must be < 1e9, sec >= 0; "
                f"{self.rejected_stamp} so far)", throttle_duration_sec=self._warn_period)
            return
        t, accel, gyro, gyro_valid, accel_valid = parse_imu(msg)
        if not self._units.done:
            for text in self._units.observe(accel, gyro, gyro_valid, accel_valid, t):
                self.get_logger().warning(f"{self._sub.topic_name}: {text}")
        if msg.header.frame_id != self._frame_id:
            if self._frame_id is not None:
                self.get_logger().warning(
                    f"{self._sub.topic_name}: frame_id changed from {self._frame_id!r} to "
                    f"{msg.header.frame_id!r}: are two sources publishing on one topic?",
                    throttle_duration_sec=self._warn_period)
            self._frame_id = msg.header.frame_id
        ukf = self.ukf
        last = ukf.stamp
        why = self._stamp_resets.check(t, last)
        if why is not None:
            self._time_jump_reset(why)
        result = self._feed.update(t, accel, gyro, gyro_valid, accel_valid)
        if not ukf.use_kernel:
            self.reference_samples += 1
        self._stamp_resets.record(result)
        if result in _REJECTED:
            self._warn_rejected(result, t, last)
            return
        if result is StepResult.GAP:
            self.get_logger().warning(
                f"gap of {t - last:.3f} s in imu/data_raw (> max_dt "
                f"{ukf.params.max_dt:g} s): covariance inflated ({ukf.counters.gaps} gaps)",
                throttle_duration_sec=self._warn_period)
        elif result is StepResult.RESET:
            self.get_logger().warning(
                "filter covariance became unhealthy: re-initialised from this sample",
                throttle_duration_sec=self._warn_period)
        if len(self._mag_stream):
            early = self._mag_stream.too_early
            for r in self._mag_stream.after_imu(self._feed):
                self._mag_result(r)
            if self._mag_stream.too_early != early:
                self._warn_too_early(None)
        # `orientation` always (its TRANSIENT_LOCAL history serves late subscribers);
        # imu/data only when someone listens (building it costs a message conversion).
        # In ENU without offsets the filter's quaternion as it is (bit for bit as before).
        turn = output_rotation(
            self._world_axes,
            self._yaw_offset - (self._declination if ukf.heading_absolute else 0.0))
        q, _ = apply_rotation(turn, ukf.q)
        out = self._orientation
        out.header.stamp = msg.header.stamp
        out.header.frame_id = self._fixed_frame
        quaternion_to_msg(q, out.quaternion)
        self._pub_orientation.publish(out)
        if self._pub_imu.get_subscription_count():
            _, cov = apply_rotation(turn, ukf.q, self._covariance())
            set_orientation(msg, q, cov)
            self._pub_imu.publish(msg)
        self.published += 1

    def _covariance(self) -> np.ndarray:
        """The orientation covariance to publish (rad², world axes): the filter's, with
        what the camera's panorama frame adds when it is in the loop."""
        if self.camera is not None:
            return self.camera.orientation_covariance()
        return self.ukf.orientation_covariance()

    def _on_mag(self, msg: MagneticField) -> None:
        """One imu/mag sample: hard iron (mag_bias_*) removed, fed by its stamp
        (:class:`~ukf_orientation.core.filter.mag_stream.MagStream`)."""
        self.mag_received += 1
        stamp = msg.header.stamp
        if stamp.sec < 0 or stamp.nanosec >= NS_PER_S:
            self.mag_rejected_header += 1
            self.get_logger().warning(
                f"rejected an imu/mag sample with an invalid stamp (sec {stamp.sec}, "
                f"nanosec {stamp.nanosec}; {self.mag_rejected_header} so far)",
                throttle_duration_sec=self._warn_period)
            return
        t, m = parse_magnetic_field(msg)
        b = self._mag_bias
        m = (m[0] - b[0], m[1] - b[1], m[2] - b[2])
        if self._mag_cal is not None:
            m = tuple(self._mag_cal.apply(m).tolist())
        if not self._mag_units.done:
            for text in self._mag_units.observe(m):
                self.get_logger().warning(f"{self._mag_sub.topic_name}: {text}")
        early = self._mag_stream.too_early
        result = self._mag_stream.offer(self._feed, t, m)
        if result is not None:
            self._mag_result(result)
        elif self._mag_stream.too_early != early:
            self._warn_too_early(t)

    def _warn_too_early(self, t: float | None) -> None:
        """Magnetometer samples stamped more than MAX_AHEAD s after the last IMU stamp
        were dropped (:class:`~ukf_orientation.core.filter.mag_stream.MagStream`)."""
        ahead = (f" stamped {t - self.ukf.stamp:.3f} s after the last imu/data_raw sample"
                 if t is not None and self.ukf.stamp is not None else "")
        self.get_logger().warning(
            f"an imu/mag sample{ahead} is more than {MAX_AHEAD:g} s ahead of imu/data_raw "
            f"(a magnetometer on another clock?): dropped ({self._mag_stream.too_early} "
            f"so far)", throttle_duration_sec=self._warn_period)

    def _on_registration(self, msg: PoseWithCovarianceStamped) -> None:
        """One frame the stitcher registered to its panorama: fused at its stamp
        (:class:`~ukf_orientation.core.filter.delayed.DelayedFilter`); the panorama's
        rotation into the world goes out on camera/map."""
        self.registrations_received += 1
        stamp = msg.header.stamp
        if stamp.sec < 0 or stamp.nanosec >= NS_PER_S:
            self.get_logger().warning("rejected a camera/registration with an invalid stamp",
                                      throttle_duration_sec=self._warn_period)
            return
        t, q_pb, var = parse_registration(msg)
        result = self.camera.add_rotation(t, q_pb, var)
        why = _CAMERA_WARN.get(result)
        if why is not None:
            self.get_logger().warning(
                f"a {self._camera_sub.topic_name} frame stamped {t:.3f} {why} "
                f"({self.camera.counters.get(result.value, 0)} so far)",
                throttle_duration_sec=self._warn_period)
        fusion = self.camera.fusion
        if fusion.frame.anchored:
            turn = output_rotation(
                self._world_axes,
                self._yaw_offset - (self._declination if self.ukf.heading_absolute else 0.0))
            q, _ = apply_rotation(turn, fusion.map_rotation())
            out = self._map_msg
            out.header.stamp = stamp
            out.header.frame_id = self._fixed_frame
            quaternion_to_msg(q, out.quaternion)
            self._pub_map.publish(out)

    def _mag_result(self, result: MagStepResult) -> None:
        why = _MAG_WARN.get(result)
        if why is not None:
            self.get_logger().warning(
                f"an imu/mag sample {why} ({self.ukf.mag_counters.get(result.value, 0)} so "
                f"far)", throttle_duration_sec=self._warn_period)

    def _on_reset(self, request, response):
        """``~/reset`` (std_srvs/Trigger): start over from the next sample (tilt from its
        accelerometer, heading 0), as robot_localization's and imu_tools' users expect."""
        self.manual_resets += 1
        self._stamp_resets.reset()
        self._feed.reset()
        self._mag_stream.clear()
        response.success = True
        response.message = (f"filter reset: re-initialised from the next imu/data_raw "
                            f"sample ({self.manual_resets} reset(s) asked for)")
        self.get_logger().info(response.message)
        return response

    def _time_jump_reset(self, why: str) -> None:
        self.time_jump_resets += 1
        self.get_logger().warning(f"{why}: filter reset ({self.time_jump_resets} so far)",
                                  throttle_duration_sec=self._warn_period)
        self._feed.reset()
        self._mag_stream.clear()

    def _warn_rejected(self, result: StepResult, t: float, last: float | None) -> None:
        c = self.ukf.counters
        if result is StepResult.REJECTED_NONFINITE:
            self.get_logger().warning(
                f"rejected a non-finite sample at stamp {t:.6f} "
                f"({c.rejected_nonfinite} so far)", throttle_duration_sec=self._warn_period)
        else:
            self.get_logger().warning(
                f"rejected a sample whose stamp {t:.6f} does not advance past {last:.6f} "
                f"({c.rejected_dt} so far)", throttle_duration_sec=self._warn_period)

    # ---- parameters at run time ---------------------------------------------------------
    def _validate_parameters(self, params) -> SetParametersResult:
        for p in params:
            if p.name == "fixed_frame" or (p.name == "world_frame"
                                           and world_axes(p.value) is None):
                problem = frame_id_problem(p.name, p.value)
                if problem:
                    return SetParametersResult(successful=False, reason=problem)
        changes = {p.name: p.value for p in params if p.name in PARAMETER_SPECS}
        if changes:
            try:
                FilterParams(**{**self._filter_params.as_dict(), **changes})
            except (FilterParamError, TypeError) as exc:
                return SetParametersResult(successful=False, reason=str(exc))
        return SetParametersResult(successful=True)

    def _apply_parameters(self, params) -> None:
        # Only what really changes (`ros2 param load` of the node's own dump sets every
        # parameter to the value it has).
        current = self._filter_params.as_dict()
        changes = {p.name: p.value for p in params
                   if p.name in PARAMETER_SPECS and p.value != current[p.name]}
        for p in params:
            if p.name == "world_frame":
                self._set_world_frame(str(p.value))
            elif p.name == "fixed_frame":
                self._fixed_frame = str(p.value)
            elif p.name == "yaw_offset":
                self._yaw_offset = float(p.value)
            elif p.name == "declination":
                self._declination = float(p.value)
            elif p.name.startswith("mag_bias_") and p.name[-1] in "xyz":
                self._mag_bias["xyz".index(p.name[-1])] = float(p.value)
            elif p.name == "reset_on_time_jump":
                self._stamp_resets.time_jump = float(p.value)
            elif p.name == "reset_after_rejected":
                self._stamp_resets.after_rejected = int(p.value)
            elif p.name == "warn_period":
                self._warn_period = self._sub.warn_period = float(p.value)
        if not changes:
            return
        self._filter_params = FilterParams(**{**self._filter_params.as_dict(), **changes})
        self._set_filter(self.ukf.with_params(self._filter_params))
        self.get_logger().info(
            "filter parameters changed (state kept): "
            + ", ".join(f"{k}={v}" for k, v in sorted(changes.items())))

    # ---- reporting ----------------------------------------------------------------------
    def _publish_diagnostics(self) -> None:
        now, t = self.counters(), time.monotonic()
        dt = max(t - self._diag_t, 1e-9)
        input_hz = (now["received"] - self._diag_before["received"]) / dt
        initialised = self.ukf.stamp is not None
        std = np.degrees(np.sqrt(np.maximum(np.diag(self._covariance()), 0.0))
                         ) if initialised else np.full(3, np.nan)
        level, message = filter_health(now, self._diag_before,
                                       tilt_std_deg=float(np.hypot(std[0], std[1]))
                                       if initialised else 0.0)
        bias = np.degrees(self.ukf.gyro_bias)
        values = {"input rate (Hz)": f"{input_hz:.1f}",
                  **{k: str(v) for k, v in now.items()},
                  "gyro bias x, y, z (deg/s)": ", ".join(f"{b:.3f}" for b in bias),
                  "attitude 1 sigma about world x, y, z (deg)": ", ".join(
                      f"{s:.2f}" for s in std),
                  "at rest": str(self.ukf.at_rest)}
        if self._mag_sub is not None:
            values.update({f"mag {k}": str(v) for k, v in self.mag_counters().items()})
            values["heading"] = ("absolute (magnetometer)" if self.ukf.heading_absolute
                                 else "relative (no magnetometer yet)")
        if self.camera is not None:
            values.update({f"camera {k}": str(v) for k, v in self.camera_counters().items()})
            fusion = self.camera.fusion
            if fusion.frame.anchored:
                values["camera map tilt (deg)"] = f"{np.degrees(fusion.map_tilt()):.3f}"
                values["camera mounting correction (deg)"] = (
                    f"{fusion.mounting.error_deg():.3f}")
        self._diag_pub.publish(diagnostic_array(
            self.get_clock().now().to_msg(), [diagnostic_status(
                f"{self.get_fully_qualified_name()}: orientation filter",
                self._frame_id or "", level, message, values)]))
        self._diag_before, self._diag_t = now, t

    def counters(self) -> dict[str, int]:
        d = asdict(self.ukf.counters)
        d.update(received=self.received, published=self.published,
                 time_jump_resets=self.time_jump_resets, rejected_stamp=self.rejected_stamp,
                 manual_resets=self.manual_resets)
        return d

    def mag_counters(self) -> dict[str, int]:
        """imu/mag samples: received, invalid header stamps, dropped from the queue, and
        what the filter did with the others (used, aligned, weakened, rejected, stale, ...:
        :class:`~ukf_orientation.core.filter.ukf.MagStepResult`)."""
        d = {"received": self.mag_received, "rejected_header": self.mag_rejected_header,
             "dropped": self._mag_stream.dropped, "too_early": self._mag_stream.too_early}
        d.update({r.value: self.ukf.mag_counters.get(r.value, 0) for r in MagStepResult})
        return d

    def camera_counters(self) -> dict[str, int]:
        """camera/registration messages: received, waiting for the IMU, and what the
        filter did with them (used, anchored, aligned, rejected, too_old, ...:
        :class:`~ukf_orientation.core.filter.camera.CameraResult`); ``late``: those
        applied at a stamp before the newest IMU sample."""
        d = {"received": self.registrations_received, "pending": self.camera.pending,
             "late": self.camera.late}
        d.update({r.value: self.camera.counters.get(r.value, 0) for r in CameraResult})
        return d

    def summary(self) -> str:
        text = "ukf summary: " + ", ".join(f"{k} {v}" for k, v in self.counters().items())
        if self.camera is not None and self.registrations_received:
            text += "; camera: " + ", ".join(f"{k} {v}" for k, v in
                                            self.camera_counters().items() if v)
        if self.mag_received:
            text += "; imu/mag: " + ", ".join(f"{k} {v}" for k, v in
                                             self.mag_counters().items() if v)
        return text

    def destroy_node(self) -> None:
        kernel = getattr(self, "_kernel", None)
        if kernel is not None:
            kernel.close()            # a child still compiling is killed
        super().destroy_node()


def main(args=None) -> int:
    return run_node(UkfNode, args, name="ukf")


if __name__ == "__main__":
    raise SystemExit(main())
