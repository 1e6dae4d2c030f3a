"""The ``ukf`` node: orientation from ``sensor_msgs/Imu`` with the core's quaternion UKF.

Subscribes ``imu/data_raw``; for every accepted input publishes ``orientation``
(``geometry_msgs/QuaternionStamped``, body→world in ``world_frame``; always, RELIABLE and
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
from geometry_msgs.msg import QuaternionStamped
from rcl_interfaces.msg import SetParametersResult
from rclpy.clock import Clock, ClockType
from rclpy.qos import DurabilityPolicy, ReliabilityPolicy
from sensor_msgs.msg import Imu
from std_srvs.srv import Trigger

from ..conversions.imu import parse_imu, quaternion_to_msg, set_orientation
from ..conversions.stamp import NS_PER_S
from ..conversions.diagnostics import diagnostic_array, diagnostic_status
from ..core.filter.health import filter_health
from ..core.filter.input_checks import UnitsCheck
from ..core.filter.kernel_loader import KernelLoader, switch_backend
from ..core.filter.stamp_resets import AFTER_REJECTED, TIME_JUMP, StampResetPolicy
from ..core.filter.ukf import OrientationUKF, StepResult
from ..core.filter.params import PARAMETER_SPECS, FilterParamError, FilterParams
from ._common import (
    PUBLISHER_DEPTH, FallbackSubscription, NodeError, declare_table, frame_id_problem,
    qos_profile, run_node, warn_unknown_parameters,
)

__all__ = ["UkfNode", "main", "NODE_PARAMETERS"]

#: The node's own parameters (besides every FilterParams field):
#: name → (default, description, (lo, hi) or None, read_only).
NODE_PARAMETERS = {
    "world_frame": ("odom", "frame_id of the published orientation: the fixed world frame, z "
                    "up (REP 103); heading is relative (no magnetometer), hence 'odom' "
                    "(REP 105) by default", None, False),
    "reliable": (True, "subscribe imu/data_raw with RELIABLE QoS (keeps a rate-0 replay "
                 "lossless); a BEST_EFFORT publisher (the sensor-data QoS of most IMU "
                 "drivers) is noticed and the node re-subscribes BEST_EFFORT by itself; "
                 "false: BEST_EFFORT from the start", None, True),
    "qos_depth": (0, "history depth of the imu/data_raw subscription; 0: KEEP_ALL (a lagging "
                  "filter queues instead of dropping: lossless at rate 0, also across "
                  "processes); the publishers keep the last 10000", (0, 100000), True),
    "calibration_file": ("", "the calibration YAML the IMU's samples were calibrated with "
                         "(the player's calibration_file): a gyro_scale_std stated there "
                         "sets gyro_scale_std (and raises max_gyro_scale_error to it), as "
                         "`ukf-orientation estimate --calibration` does; empty: none",
                         None, True),
    "reset_on_time_jump": (TIME_JUMP, "reset the filter when a stamp goes back by more than this "
                           "many seconds (a bag that loops); smaller steps back are rejected",
                           (0.0, 1.0e9), False),
    "reset_after_rejected": (AFTER_REJECTED, "reset the filter after this many consecutive samples "
                             "whose stamps do not advance (e.g. a bag shorter than "
                             "reset_on_time_jump that loops); 0: never", (0, 1000000), False),
    "warn_period": (5.0, "minimum seconds between two warnings of the same kind (throttle)",
                    (0.0, 3600.0), False),
    "diagnostics_period": (1.0, "seconds (steady clock) between two /diagnostics reports "
                           "(input rate, counters, gyro bias, attitude 1σ, a level with a "
                           "sentence); 0: none", (0.0, 3600.0), True),
}

_REJECTED = (StepResult.REJECTED_NONFINITE, StepResult.REJECTED_DT)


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
        problem = frame_id_problem("world_frame", node_values["world_frame"])
        if problem:
            raise NodeError(f"ukf: {problem}")
        self._apply_calibration(str(node_values["calibration_file"]))
        self._world_frame = str(node_values["world_frame"])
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

        depth = int(node_values["qos_depth"])
        sub_qos = qos_profile(depth, reliable=bool(node_values["reliable"]))
        pub_qos = qos_profile(PUBLISHER_DEPTH)
        self._orientation = QuaternionStamped()
        # TRANSIENT_LOCAL: a subscriber that matches late (a stitcher whose camera frames
        # arrived before it had matched this node) still gets the recent estimates. Every
        # accepted sample is published on it, listened to or not, to fill that history.
        orientation_qos = qos_profile(PUBLISHER_DEPTH)
        orientation_qos.durability = DurabilityPolicy.TRANSIENT_LOCAL
        self._pub_orientation = self.create_publisher(QuaternionStamped, "orientation",
                                                      orientation_qos)
        self._pub_imu = self.create_publisher(Imu, "imu/data", pub_qos)
        self._sub = FallbackSubscription(
            self, Imu, "imu/data_raw", self._on_imu, sub_qos,
            fallback=qos_profile(depth, reliable=False), warn_period=self._warn_period,
            what="a publisher offers BEST_EFFORT (sensor-data QoS) and this node subscribed "
                 "RELIABLE: re-subscribing BEST_EFFORT so that it is heard (set "
                 "reliable:=false to start so)",
            offers_enough=lambda q: q.reliability == ReliabilityPolicy.RELIABLE)
        self.manual_resets = 0
        period = float(node_values["diagnostics_period"])
        self._diag_pub = None
        if period > 0:
            self._diag_pub = self.create_publisher(DiagnosticArray, "/diagnostics", 10)
            self._diag_before = self.counters()
            self._diag_t = time.monotonic()
            self.create_timer(period, self._publish_diagnostics,
                              clock=Clock(clock_type=ClockType.STEADY_TIME))
        self._units = UnitsCheck(gravity=self._filter_params.gravity, expect="this node")
        self._frame_id: str | None = None
        self.create_service(Trigger, "~/reset", self._on_reset)
        warn_unknown_parameters(self)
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
        self.get_logger().info(
            f"ukf: {self._sub.topic_name} -> {self._pub_orientation.topic_name} "
            f"(frame '{self._world_frame}'), {self._pub_imu.topic_name}; {backend}")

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
            self.ukf = switch_backend(self.ukf, use_kernel=True)
            self.get_logger().info(
                f"numba kernel ready {time.monotonic() - self._t_start:.1f} s after the "
                f"start (compiled in {self._kernel.compile_seconds:.1f} s by a child "
                f"process): switched from the numpy reference after "
                f"{self.reference_samples} sample(s), state kept")
        else:
            self.get_logger().warning(
                f"numba kernel not available ({self._kernel.error}): staying on the numpy "
                f"reference (about 1 ms per sample)")

    def _apply_calibration(self, path: str) -> None:
        """What a calibration file says about the filter (its ``gyro_scale_std``: see
        :func:`~ukf_orientation.core.filter.ukf.params_for`), set as the node's own parameters so
        that ``ros2 param get`` shows the values in use."""
        if not path:
            return
        from rclpy.parameter import Parameter

        from ..core.data.calibration import Calibration
        from ..core.filter.ukf import params_for

        cal = Calibration.load(path)          # CalibrationError: one line from run_node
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
        result = ukf.update(t, accel, gyro, gyro_valid, accel_valid)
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
        # `orientation` always (its TRANSIENT_LOCAL history serves late subscribers);
        # imu/data only when someone listens (building it costs a message conversion).
        q = ukf.q
        out = self._orientation
        out.header.stamp = msg.header.stamp
        out.header.frame_id = self._world_frame
        quaternion_to_msg(q, out.quaternion)
        self._pub_orientation.publish(out)
        if self._pub_imu.get_subscription_count():
            set_orientation(msg, q, ukf.orientation_covariance())
            self._pub_imu.publish(msg)
        self.published += 1

    def _on_reset(self, request, response):
        """``~/reset`` (std_srvs/Trigger): start over from the next sample (tilt from its
        accelerometer, heading 0), as robot_localization's and imu_tools' users expect."""
        self.manual_resets += 1
        self._stamp_resets.reset()
        self.ukf.reset()
        response.success = True
        response.message = (f"filter reset: re-initialised from the next imu/data_raw "
                            f"sample ({self.manual_resets} reset(s) asked for)")
        self.get_logger().info(response.message)
        return response

    def _time_jump_reset(self, why: str) -> None:
        self.time_jump_resets += 1
        self.get_logger().warning(f"{why}: filter reset ({self.time_jump_resets} so far)",
                                  throttle_duration_sec=self._warn_period)
        self.ukf.reset()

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
            if p.name == "world_frame":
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
                self._world_frame = str(p.value)
            elif p.name == "reset_on_time_jump":
                self._stamp_resets.time_jump = float(p.value)
            elif p.name == "reset_after_rejected":
                self._stamp_resets.after_rejected = int(p.value)
            elif p.name == "warn_period":
                self._warn_period = self._sub.warn_period = float(p.value)
        if not changes:
            return
        self._filter_params = FilterParams(**{**self._filter_params.as_dict(), **changes})
        self.ukf = self.ukf.with_params(self._filter_params)
        self.get_logger().info(
            "filter parameters changed (state kept): "
            + ", ".join(f"{k}={v}" for k, v in sorted(changes.items())))

    # ---- reporting ----------------------------------------------------------------------
    def _publish_diagnostics(self) -> None:
        now, t = self.counters(), time.monotonic()
        dt = max(t - self._diag_t, 1e-9)
        input_hz = (now["received"] - self._diag_before["received"]) / dt
        initialised = self.ukf.stamp is not None
        std = np.degrees(np.sqrt(np.maximum(np.diag(self.ukf.orientation_covariance()), 0.0))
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

    def summary(self) -> str:
        return "ukf summary: " + ", ".join(f"{k} {v}" for k, v in self.counters().items())

    def destroy_node(self) -> None:
        kernel = getattr(self, "_kernel", None)
        if kernel is not None:
            kernel.close()            # a child still compiling is killed
        super().destroy_node()


def main(args=None) -> int:
    return run_node(UkfNode, args, name="ukf")


if __name__ == "__main__":
    raise SystemExit(main())
