"""The ``player`` node: replays an ESE 650 recording as ROS 2 messages.

Publishes, merged in time order and stamped with the recording's own ``ts``:

* ``imu/data_raw`` (``sensor_msgs/Imu``): calibrated, SI, body frame; no orientation
  (``orientation_covariance[0] = -1``); samples where the gyro is frozen (the known fault,
  see :mod:`ukf_orientation.core.calibration`) keep their recorded values but carry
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
unless a consumer falls behind by more than both together.
Parameters: ``docs/nodes.md``.
"""
from __future__ import annotations

import array
import time
from pathlib import Path

import numpy as np
import rclpy.node
from geometry_msgs.msg import QuaternionStamped
from rclpy.clock import Clock, ClockType
from rclpy.duration import Duration
from rclpy.task import Future
from rosgraph_msgs.msg import Clock as ClockMsg
from sensor_msgs.msg import Image, Imu

from ..conversions.imu import NO_DATA, diagonal_covariance, quaternion_to_msg
from ..conversions.stamp import NS_PER_S, nanoseconds_to_stamp, seconds_to_nanoseconds
from ..core.calibration import Calibration
from ..core.datasets import get_set, load_camera, load_imu, load_vicon
from ._common import NodeError, declare, qos_profile, run_node

__all__ = ["PlayerNode", "main", "PLAYER_PARAMETERS", "TOPICS"]

TOPICS = {"imu": "imu/data_raw", "camera": "camera/image_raw",
          "ground_truth": "ground_truth/orientation", "clock": "/clock"}

_GYRO_VAR = 0.005 ** 2        # the filter's default gyro_noise, (rad/s)²
_ACCEL_VAR = 0.1 ** 2         # about one ADC count, (m/s²)²

#: name → (default, description, (lo, hi) or None). All read-only once the node runs.
PLAYER_PARAMETERS = {
    "data_root": ("", "data root holding imu/imuRawN.mat, vicon/viconRotN.mat, cam/camN.mat "
                  "(used with 'set' when imu_file is empty)", None),
    "set": (1, "number N of the data set under data_root", (0, 1000000)),
    "imu_file": ("", "explicit imuRawN.mat (overrides data_root/set)", None),
    "cam_file": ("", "explicit camN.mat (with imu_file; empty: no camera)", None),
    "vicon_file": ("", "explicit viconRotN.mat (with imu_file; empty: no ground truth)", None),
    "camera": (True, "publish camera frames when the set has them", None),
    "ground_truth": (True, "publish Vicon orientations when the set has them", None),
    "calibration_file": ("", "calibration YAML (ukf_orientation.core.calibration); empty: "
                         "datasheet scales with biases from the initial rest period", None),
    "rate": (1.0, "replay speed: 1.0 real time, 5.0 five times faster, 0 as fast as the "
             "subscribers take it (one message per executor turn, after they are matched)",
             (0.0, 1000.0)),
    "loop": (False, "start again from the beginning at the end (stamps jump back)", None),
    "start": (0.0, "seconds of the recording to skip at the beginning", (0.0, 1.0e6)),
    "duration": (0.0, "seconds of the recording to replay after 'start' (0: to the end)",
                 (0.0, 1.0e6)),
    "max_samples": (0, "replay at most this many IMU samples (0: all); the other streams "
                    "stop at the last IMU stamp", (0, 100000000)),
    "imu_frame": ("imu_link", "frame_id of imu/data_raw (the body frame: x forward, y left, "
                  "z up)", None),
    "camera_frame": ("camera_optical_frame", "frame_id of camera/image_raw; an optical "
                     "frame (x right, y down, z forward) as sensor_msgs/Image requires; the "
                     "camera looks along body x", None),
    "ground_truth_frame": ("vicon", "frame_id of ground_truth/orientation: the Vicon world "
                           "frame (z up; heading differs from the ukf's world_frame)", None),
    "angular_velocity_covariance": ([_GYRO_VAR] * 3, "diagonal of the gyro covariance, "
                                    "(rad/s)², body x, y, z", None),
    "linear_acceleration_covariance": ([_ACCEL_VAR] * 3, "diagonal of the accelerometer "
                                       "covariance, (m/s²)², body x, y, z", None),
    "publish_clock": (True, "publish /clock from the recording time", None),
    "qos_depth": (10000, "KEEP_LAST depth of imu/data_raw, ground_truth/orientation and "
                  "/clock (all RELIABLE): how far a subscriber may fall behind at rate 0, beyond "
                  "its own queue, without losing a message", (1, 1000000)),
    "drain_timeout": (60.0, "at the end, wait up to this many seconds for every reliable "
                      "subscriber to acknowledge the last messages before finishing",
                      (0.0, 3600.0)),
    "image_qos_depth": (100, "KEEP_LAST depth of camera/image_raw (RELIABLE)", (1, 1000)),
    "wait_for_subscribers": (-1, "wait until imu/data_raw has this many matched subscribers "
                             "before starting; -1: 1 when rate is 0, else 0", (-1, 1000)),
    "wait_timeout": (10.0, "give up waiting for subscribers after this many seconds and "
                     "start anyway (with a warning)", (0.0, 3600.0)),
}

_IMU, _VICON, _CAM = 0, 1, 2
_PERIOD = 0.002               # timer period (s) when rate > 0


def _ns_array(ts: np.ndarray) -> np.ndarray:
    return np.array([seconds_to_nanoseconds(t) for t in ts], dtype=np.int64)


class PlayerNode(rclpy.node.Node):
    """Replays one recording; ``finished`` completes when it is done (never with loop)."""

    def __init__(self, **kwargs):
        super().__init__("player", **kwargs)
        p = {name: declare(self, name, default, text, lo=rng[0] if rng else None,
                           hi=rng[1] if rng else None, read_only=True)
             for name, (default, text, rng) in PLAYER_PARAMETERS.items()}
        self.params = p
        self.finished = Future()
        self.exit_code = 0
        self._load(p)

        qos = qos_profile(int(p["qos_depth"]))
        self._pub_imu = self.create_publisher(Imu, TOPICS["imu"], qos)
        self._pub_cam = self._pub_gt = self._pub_clock = None
        if self._cam is not None:
            self._pub_cam = self.create_publisher(
                Image, TOPICS["camera"],
                qos_profile(int(p["image_qos_depth"])))
        if self._gt is not None:
            self._pub_gt = self.create_publisher(QuaternionStamped, TOPICS["ground_truth"], qos)
        if p["publish_clock"]:
            self._pub_clock = self.create_publisher(ClockMsg, TOPICS["clock"], qos)

        self.rate = float(p["rate"])
        self.loops = 0
        self.counts = {TOPICS[k]: 0 for k in ("imu", "camera", "ground_truth", "clock")}
        self._i = 0
        self._last_clock = -1
        self._imu_msg = Imu()
        self._imu_msg.header.frame_id = str(p["imu_frame"])
        self._imu_msg.orientation_covariance[0] = NO_DATA
        self._imu_msg.linear_acceleration_covariance = self._accel_cov.copy()
        self._gyro_valid_state = None
        self._gt_msg = QuaternionStamped()
        self._gt_msg.header.frame_id = str(p["ground_truth_frame"])
        self._clock_msg = ClockMsg()
        self._steady = Clock(clock_type=ClockType.STEADY_TIME)

        wait = int(p["wait_for_subscribers"])
        self._wait_for = (1 if self.rate == 0 else 0) if wait < 0 else wait
        self._wait_timeout = float(p["wait_timeout"])
        self._t_created = time.monotonic()
        self._timer = self.create_timer(0.01, self._wait_tick, clock=self._steady)
        self.get_logger().info(self._describe())

    # ---- loading ------------------------------------------------------------------------
    def _load(self, p: dict) -> None:
        self._gyro_cov = self._covariance(p, "angular_velocity_covariance")
        self._accel_cov = self._covariance(p, "linear_acceleration_covariance")
        if p["imu_file"]:
            imu_path = Path(p["imu_file"])
            cam_path = Path(p["cam_file"]) if p["cam_file"] else None
            vicon_path = Path(p["vicon_file"]) if p["vicon_file"] else None
        elif p["data_root"]:
            s = get_set(p["data_root"], int(p["set"]))
            imu_path = s.imu_path
            cam_path = s.cam_path if s.has_camera else None
            vicon_path = s.vicon_path if s.has_vicon else None
        else:
            raise NodeError("player: set 'data_root' (and 'set'), or 'imu_file'")
        if not p["camera"]:
            cam_path = None
        if not p["ground_truth"]:
            vicon_path = None
        imu = load_imu(imu_path)
        if p["calibration_file"]:
            cal = Calibration.load(p["calibration_file"])
        else:
            cal = Calibration.from_rest(imu.counts, imu.ts)
        self.calibration = cal
        accel, gyro, frozen = cal.apply(imu.counts)
        self.source = str(imu_path)

        t0 = imu.ts[0] + float(p["start"])
        keep = imu.ts >= t0
        if p["duration"] > 0:
            keep &= imu.ts <= t0 + float(p["duration"])
        idx = np.flatnonzero(keep)
        if p["max_samples"] > 0:
            idx = idx[: int(p["max_samples"])]
        if idx.size == 0:
            raise NodeError(f"player: no IMU samples left in {imu_path} after start="
                            f"{p['start']:g} s, duration={p['duration']:g} s")
        t_lo, t_hi = imu.ts[idx[0]], imu.ts[idx[-1]]
        self.imu_ts = imu.ts[idx]
        self.accel = np.ascontiguousarray(accel[idx])
        self.gyro = np.ascontiguousarray(gyro[idx])
        self.gyro_valid = ~frozen[idx]
        streams = [(self.imu_ts, _IMU)]

        self._gt = None
        if vicon_path is not None:
            vic = load_vicon(vicon_path)
            sel = (vic.ts >= t_lo) & (vic.ts <= t_hi)
            self._gt = (vic.ts[sel], vic.quats[sel])
            streams.append((self._gt[0], _VICON))
        self._cam = None
        if cam_path is not None:
            cam = load_camera(cam_path)
            sel = np.flatnonzero((cam.ts >= t_lo) & (cam.ts <= t_hi))
            self._cam = (cam.ts[sel], cam.frames, sel)   # frames stay one (K,H,W,3) view
            streams.append((self._cam[0], _CAM))

        ns = np.concatenate([_ns_array(t) for t, _ in streams])
        kind = np.concatenate([np.full(t.size, k, dtype=np.int8) for t, k in streams])
        index = np.concatenate([np.arange(t.size) for t, _ in streams])
        order = np.lexsort((kind, ns))
        self._ns = ns[order].tolist()
        self._kind = kind[order].tolist()
        self._index = index[order].tolist()
        self.total = len(self._ns)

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

    def _describe(self) -> str:
        n_gt = 0 if self._gt is None else self._gt[0].size
        n_cam = 0 if self._cam is None else self._cam[0].size
        pace = "as fast as subscribers take it" if self.rate == 0 else f"rate {self.rate:g}"
        return (f"player: {self.source}: {self.imu_ts.size} IMU samples "
                f"({int((~self.gyro_valid).sum())} frozen-gyro), {n_gt} Vicon, {n_cam} camera "
                f"frames; {pace}{', loop' if self.params['loop'] else ''}; calibration: "
                f"{self.calibration.source}")

    # ---- playback -----------------------------------------------------------------------
    def _wait_tick(self) -> None:
        have = self._pub_imu.get_subscription_count()
        waited = time.monotonic() - self._t_created
        if have < self._wait_for:
            if waited < self._wait_timeout:
                return
            self.get_logger().warning(
                f"only {have} of {self._wait_for} subscriber(s) on {self._pub_imu.topic_name} "
                f"after {self._wait_timeout:g} s: starting anyway")
        self._timer.cancel()
        self.destroy_timer(self._timer)
        self._start_wall = time.monotonic()
        self._start_ns = self._ns[0]
        self._t_play = time.monotonic()
        if self.rate == 0:
            self._timer = self.create_timer(0.0, self._tick_fast, clock=self._steady)
        else:
            self._timer = self.create_timer(_PERIOD, self._tick_paced, clock=self._steady)

    def _tick_fast(self) -> None:
        """rate 0: one IMU sample per executor turn, with the other events before it."""
        if self._i >= self.total:
            self._end_of_data()
            return
        j = self._i
        kind = self._kind
        while j < self.total and kind[j] != _IMU:
            j += 1
        self._publish_range(self._i, min(j + 1, self.total))

    def _tick_paced(self) -> None:
        elapsed_ns = (time.monotonic() - self._start_wall) * self.rate * NS_PER_S
        due = self._start_ns + elapsed_ns
        ns = self._ns
        j = self._i
        while j < self.total and ns[j] <= due:
            j += 1
        if j > self._i:
            self._publish_range(self._i, j)
        if self._i >= self.total:
            self._end_of_data()

    def _publish_range(self, i: int, j: int) -> None:
        """Publish events ``i .. j-1``, preceded by one /clock at the newest stamp."""
        ns = self._ns[j - 1]
        clock = self._pub_clock
        if clock is not None and ns > self._last_clock and clock.get_subscription_count():
            nanoseconds_to_stamp(ns, self._clock_msg.clock)
            self._pub_clock.publish(self._clock_msg)
            self._last_clock = ns
            self.counts[TOPICS["clock"]] += 1
        for k in range(i, j):
            self._publish(k)
        self._i = j

    def _publish(self, i: int) -> None:
        ns = self._ns[i]
        kind = self._kind[i]
        j = self._index[i]
        if kind == _IMU:
            m = self._imu_msg
            nanoseconds_to_stamp(ns, m.header.stamp)
            a = m.linear_acceleration
            acc = self.accel[j]
            a.x, a.y, a.z = float(acc[0]), float(acc[1]), float(acc[2])
            g = m.angular_velocity
            gyr = self.gyro[j]
            g.x, g.y, g.z = float(gyr[0]), float(gyr[1]), float(gyr[2])
            valid = bool(self.gyro_valid[j])
            if valid is not self._gyro_valid_state:
                cov = self._gyro_cov.copy()
                if not valid:
                    cov[:] = 0.0
                    cov[0] = NO_DATA
                m.angular_velocity_covariance = cov
                self._gyro_valid_state = valid
            self._pub_imu.publish(m)
            self.counts[TOPICS["imu"]] += 1
        elif kind == _VICON:
            if not self._pub_gt.get_subscription_count():
                return                  # nobody listens: skip the conversion (not counted)
            m = self._gt_msg
            nanoseconds_to_stamp(ns, m.header.stamp)
            quaternion_to_msg(self._gt[1][j], m.quaternion)
            self._pub_gt.publish(m)
            self.counts[TOPICS["ground_truth"]] += 1
        else:
            if not self._pub_cam.get_subscription_count():
                return                  # do not even copy the frame
            _, frames, sel = self._cam
            self._pub_cam.publish(self._image(ns, frames[sel[j]]))
            self.counts[TOPICS["camera"]] += 1

    def _image(self, ns: int, frame: np.ndarray) -> Image:
        """One rgb8 ``Image`` from an (H, W, 3) uint8 view (copied once, into the message)."""
        h, w, _ = frame.shape
        m = Image()
        nanoseconds_to_stamp(ns, m.header.stamp)
        m.header.frame_id = str(self.params["camera_frame"])
        m.height, m.width = int(h), int(w)
        m.encoding = "rgb8"
        m.is_bigendian = 0
        m.step = 3 * int(w)
        buf = array.array("B")
        buf.frombytes(np.ascontiguousarray(frame).tobytes())
        m.data = buf
        return m

    def _end_of_data(self) -> None:
        if self.params["loop"]:
            self.loops += 1
            self._i = 0
            self._last_clock = -1
            self._start_wall = time.monotonic()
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
        done = self._wait_for_acks(Duration(nanoseconds=1_000_000))
        if not done and time.monotonic() - self._drain_start < self.params["drain_timeout"]:
            return
        if not done:
            self.get_logger().warning(
                f"not every subscriber acknowledged the last messages within "
                f"{self.params['drain_timeout']:g} s")
        self._timer.cancel()
        if not self.finished.done():
            self.finished.set_result(True)

    def _wait_for_acks(self, timeout: Duration) -> bool:
        ok = True
        for pub in (self._pub_imu, self._pub_gt, self._pub_cam, self._pub_clock):
            if pub is not None:
                ok = pub.wait_for_all_acked(timeout) and ok
        return ok

    def summary(self) -> str:
        n = sum(self.counts.values())
        wall = getattr(self, "wall_time", None)
        tail = f" in {wall:.2f} s ({n / wall:.0f} msgs/s)" if wall else ""
        return ("player summary: " + ", ".join(f"{k} {v}" for k, v in self.counts.items())
                + f", loops {self.loops}" + tail)


def main(args=None) -> int:
    return run_node(PlayerNode, args, name="player")


if __name__ == "__main__":
    raise SystemExit(main())
