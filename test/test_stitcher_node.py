"""The stitcher node over real DDS: a test node publishes synthetic frames (rendered from a
known texture) and orientations, and checks the panorama topic, the counters, ``~/save``
and the PNG written at shutdown. A fresh Context per test; no mocks.

Every test runs in a private namespace so that it cannot hear another test run's topics on
the same ROS_DOMAIN_ID.
"""
import math
from pathlib import Path
import os
import signal
import subprocess
import sys
import time

import cv2
import numpy as np
import pytest

rclpy = pytest.importorskip("rclpy")

from geometry_msgs.msg import QuaternionStamped  # noqa: E402
from rclpy.executors import SingleThreadedExecutor  # noqa: E402
from rclpy.parameter import Parameter  # noqa: E402
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy  # noqa: E402
from sensor_msgs.msg import Image  # noqa: E402
from std_srvs.srv import Trigger  # noqa: E402

from ukf_orientation.conversions.image import (  # noqa: E402
    ImageConversionError, image_to_rgb, rgb_to_image,
)
from ukf_orientation.conversions.stamp import seconds_to_stamp  # noqa: E402
from ukf_orientation.core import quaternion as quat  # noqa: E402
from ukf_orientation.core.panorama.projection import (  # noqa: E402
    PinholeCamera, pixel_to_direction, render_view,
)
from ukf_orientation.nodes._common import NodeError  # noqa: E402
from ukf_orientation.nodes.stitcher_node import StitcherNode  # noqa: E402

W, H = 360, 180
CAM = PinholeCamera.from_fov(320, 240, 60.0)


def texture():
    u, v = np.meshgrid(np.arange(W), np.arange(H))
    d = pixel_to_direction(u, v, W, H)
    ch = [128.0 + 90.0 * np.sin(8.0 * (d @ np.asarray(a)) + p)
          for a, p in (((1.0, 0.4, 0.3), 0.0), ((-0.3, 1.1, 0.5), 1.0), ((0.2, -0.5, 1.2), 2.0))]
    return np.clip(np.rint(np.stack(ch, -1)), 0, 255).astype(np.uint8)


TEX = texture()


def yaw_at(t):
    """The synthetic trajectory: yawing left at 90°/s from t = 1 s, 10° nose down."""
    return quat.from_euler([0.0, math.radians(10.0), math.radians(90.0) * (t - 1.0)])


def psnr(a, b, mask):
    mse = float(np.mean((a.astype(float) - b.astype(float))[mask] ** 2))
    return 99.0 if mse == 0 else 10 * math.log10(255.0 ** 2 / mse)


def frame_msg(t, rgb=None, encoding=None):
    rgb = render_view(TEX, CAM, yaw_at(t)) if rgb is None else rgb
    msg = rgb_to_image(rgb, seconds_to_stamp(t), "camera_optical")
    if encoding is not None:
        msg.encoding = encoding
    return msg


def orientation_msg(t, frame_id="map"):
    msg = QuaternionStamped()
    msg.header.stamp = seconds_to_stamp(t)
    msg.header.frame_id = frame_id
    w, x, y, z = yaw_at(t)
    msg.quaternion.x, msg.quaternion.y, msg.quaternion.z, msg.quaternion.w = x, y, z, w
    return msg


def spin_until(executor, cond, timeout=10.0, what="condition"):
    end = time.monotonic() + timeout
    while not cond():
        if time.monotonic() > end:
            raise AssertionError(f"timed out waiting for {what}")
        executor.spin_once(timeout_sec=0.02)


class Feeder:
    """The test's own node: publishers for the stitcher's inputs, a panorama subscriber and a
    ``~/save`` client, in the namespace ``ns``."""

    def __init__(self, context, ns, orientation_durability=DurabilityPolicy.VOLATILE):
        self.node = rclpy.create_node("feeder", namespace=ns, context=context)
        rel = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE)
        self.img = self.node.create_publisher(Image, "camera/image_raw", rel)
        self.ori = self.node.create_publisher(
            QuaternionStamped, "orientation",
            QoSProfile(depth=300, durability=orientation_durability))
        latched = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE,
                             durability=DurabilityPolicy.TRANSIENT_LOCAL)
        self.panoramas = []
        self.node.create_subscription(Image, "panorama", self.panoramas.append, latched)
        self.save = self.node.create_client(Trigger, "stitcher/save")


def make_stitcher(context, ns, tmp_path, **params):
    values = dict(canvas_width=W, canvas_height=H, output_path=str(tmp_path / "pano.png"),
                  publish_rate=20.0)
    values.update(params)
    return StitcherNode(context=context, namespace=ns,
                        parameter_overrides=[Parameter(k, value=v) for k, v in values.items()])


@pytest.fixture
def ns():
    return f"/t_stitcher_{os.getpid()}_{time.monotonic_ns() % 10**9}"


def test_stitcher_pairs_frames_with_orientations_and_publishes_the_panorama(
        ros_context, ns, tmp_path):
    # use_sim_time with no /clock: pairing uses stamps only, and the panorama is still
    # published (its timer is steady wall-clock time; a sim-time timer would never fire).
    stitcher = make_stitcher(ros_context, ns, tmp_path, max_pending=3, use_sim_time=True)
    # the ukf node's orientation QoS (TRANSIENT_LOCAL), which the stitcher asks for
    feeder = Feeder(ros_context, ns, DurabilityPolicy.TRANSIENT_LOCAL)
    ex = SingleThreadedExecutor(context=ros_context)
    ex.add_node(stitcher)
    ex.add_node(feeder.node)
    c = stitcher.counters
    try:
        spin_until(ex, lambda: feeder.img.get_subscription_count() and
                   feeder.ori.get_subscription_count() and feeder.save.service_is_ready(),
                   what="discovery")

        def send_frame(msg):
            n = c["frames_received"]
            feeder.img.publish(msg)
            spin_until(ex, lambda: c["frames_received"] == n + 1, what="a frame")

        # Frames before any orientation wait (stamps between the 100 Hz estimates).
        for t in (1.005, 1.105, 1.205):
            send_frame(frame_msg(t))
        assert c["frames_stitched"] == 0 and stitcher.pairing.pending == 3
        # A wrong size and unreadable messages are counted and skipped.
        send_frame(frame_msg(1.21, rgb=np.zeros((120, 160, 3), np.uint8)))
        send_frame(frame_msg(1.22, encoding="32FC1"))
        short = frame_msg(1.23)
        short.data = bytes(100)
        send_frame(short)
        assert c["frames_bad_size"] == 1 and c["frames_bad_message"] == 2
        # Orientations at 100 Hz from 1.00 s to 3.00 s: the waiting frames get stitched.
        stamps = [1.0 + 0.01 * i for i in range(201)]
        for i in range(0, len(stamps), 25):
            for t in stamps[i:i + 25]:
                feeder.ori.publish(orientation_msg(t))
            spin_until(ex, lambda: c["orientations_received"] == min(i + 25, len(stamps)),
                       what="orientations")
        assert c["frames_stitched"] == 3 and not stitcher.pairing.pending
        for k in range(3, 20):
            send_frame(frame_msg(1.005 + 0.1 * k))
        assert c["frames_stitched"] == 20
        # A too-old frame is dropped; an out-of-order one inside the buffer is stitched.
        send_frame(frame_msg(0.5))
        send_frame(frame_msg(1.555))
        assert c["frames_too_old"] == 1 and c["frames_stitched"] == 21
        # Frames past the last orientation wait however far the camera runs ahead (at
        # rate 0 a stamp-time limit dropped every frame); only memory bounds the queue
        # (max_pending = 3, the oldest dropped).
        for t in (10.0, 10.1, 10.2, 10.3):
            send_frame(frame_msg(t))
        assert c["frames_overflow"] == 1 and stitcher.pairing.pending == 3
        send_frame(frame_msg(40.0))
        assert c["frames_overflow"] == 2 and stitcher.pairing.pending == 3
        assert c["orientations_rejected"] == 0 and c["frames_stitched"] == 21
        # Non-finite, zero, overflowing and far-from-unit quaternions are rejected, not
        # stored ((0, 0, 1e300, 1e300) was stored as zeros).
        for bad in ((math.nan, 0.0, 0.0, 1.0), (0.0, 0.0, 0.0, 0.0), (0.0, 0.0, 1e300, 1e300),
                    (0.0, 0.0, 0.0, 2.0)):
            m = orientation_msg(3.5)
            m.quaternion.x, m.quaternion.y, m.quaternion.z, m.quaternion.w = bad
            n = c["orientations_received"]
            feeder.ori.publish(m)
            spin_until(ex, lambda: c["orientations_received"] == n + 1, what="an orientation")
        assert c["orientations_rejected"] == 4 and stitcher.orientations.latest == 3.0

        # The published panorama is the current one: rgb8, canvas size, world frame id.
        final = stitcher.panorama.image.copy()
        spin_until(ex, lambda: feeder.panoramas and np.array_equal(
            image_to_rgb(feeder.panoramas[-1]), final), what="the final panorama")
        msg = feeder.panoramas[-1]
        assert (msg.encoding, msg.width, msg.height, msg.step) == ("rgb8", W, H, 3 * W)
        assert msg.header.frame_id == "map"
        covered = stitcher.panorama.weight > 0
        assert 0.15 < covered.mean() < 0.6
        # The frames were rendered from TEX at the true orientations: the panorama matches
        # it (this fails if the message's x, y, z, w order were mixed up).
        assert psnr(final, TEX, covered) > 30.0
        assert c["panoramas_published"] >= 1

        # ~/save writes the PNG and says where.
        future = feeder.save.call_async(Trigger.Request())
        spin_until(ex, future.done, what="the save service")
        res = future.result()
        path = tmp_path / "pano.png"
        assert res.success, res.message
        assert str(path.resolve()) in res.message
        png = cv2.imread(str(path), cv2.IMREAD_COLOR)
        np.testing.assert_array_equal(png[..., ::-1], final)

        # At shutdown (destroy_node) the PNG is written again.
        path.unlink()
        stitcher.destroy_node()
        assert c["frames_pending_at_exit"] == 3
        np.testing.assert_array_equal(cv2.imread(str(path))[..., ::-1], final)
    finally:
        ex.shutdown()
        feeder.node.destroy_node()
        stitcher.destroy_node()


def test_every_nth_frame_and_bgr_input(ros_context, ns, tmp_path):
    stitcher = make_stitcher(ros_context, ns, tmp_path, every_nth_frame=3, publish_rate=0.0,
                             output_path="")
    feeder = Feeder(ros_context, ns)
    ex = SingleThreadedExecutor(context=ros_context)
    ex.add_node(stitcher)
    ex.add_node(feeder.node)
    c = stitcher.counters
    try:
        spin_until(ex, lambda: feeder.img.get_subscription_count() and
                   feeder.ori.get_subscription_count(), what="discovery")
        for t in (0.9, 2.1):
            feeder.ori.publish(orientation_msg(t))
        spin_until(ex, lambda: c["orientations_received"] == 2, what="orientations")
        for k in range(7):
            t = 1.0 + 0.1 * k
            rgb = render_view(TEX, CAM, yaw_at(t))
            feeder.img.publish(frame_msg(t, rgb=np.ascontiguousarray(rgb[..., ::-1]),
                                         encoding="bgr8"))
            spin_until(ex, lambda: c["frames_received"] == k + 1, what="a frame")
        assert (c["frames_stitched"], c["frames_skipped"]) == (3, 4)
        # slerp between the two far-apart estimates is exact for this one-axis motion.
        covered = stitcher.panorama.weight > 0
        assert psnr(stitcher.panorama.image, TEX, covered) > 30.0
        # Without an output path ~/save reports failure instead of writing.
        future = feeder.save.call_async(Trigger.Request())
        spin_until(ex, future.done, what="the save service")
        assert not future.result().success and "output_path" in future.result().message
        assert c["panoramas_published"] == 0  # publish_rate 0: never
        # Pairing parameters change at run time; the geometry is read-only.
        assert stitcher.set_parameters([Parameter("max_pending", value=5)])[0].successful
        assert stitcher.pairing.max_pending == 5
        # The feeder's orientation publisher is VOLATILE: the stitcher, which asked for
        # TRANSIENT_LOCAL, re-subscribed VOLATILE by itself (it heard the estimates).
        assert stitcher._orientation_sub.fell_back
        assert not stitcher.set_parameters([Parameter("canvas_width", value=720)])[0].successful
        assert not stitcher.set_parameters([Parameter("max_pending", value=0)])[0].successful
    finally:
        ex.shutdown()
        feeder.node.destroy_node()
        stitcher.destroy_node()


@pytest.mark.parametrize("camera_qos", ["reliable", "best_effort"])
def test_a_burst_of_frames_is_stitched_whole_or_counted_lost(ros_context, ns, tmp_path,
                                                            camera_qos):
    """200 frames published at once (a replay at rate 0). Reliable: the queue keeps them
    all (KEEP_LAST 10 kept 11 of 200 and said nothing). Best effort keeps the newest 10,
    and the others are counted lost from the gap in the publisher's sequence numbers."""
    stitcher = make_stitcher(ros_context, ns, tmp_path, publish_rate=0.0, output_path="",
                             camera_qos=camera_qos, max_pending=1000)
    feeder = Feeder(ros_context, ns)
    qos = QoSProfile(depth=1000, reliability=(ReliabilityPolicy.RELIABLE if camera_qos ==
                     "reliable" else ReliabilityPolicy.BEST_EFFORT))
    pub = feeder.node.create_publisher(Image, "camera/image_raw", qos)
    ex = SingleThreadedExecutor(context=ros_context)
    ex.add_node(stitcher)
    ex.add_node(feeder.node)
    c = stitcher.counters
    try:
        spin_until(ex, lambda: pub.get_subscription_count() and
                   feeder.ori.get_subscription_count() and
                   stitcher._camera_sub.get_publisher_count() == 2, what="discovery")
        feeder.node.destroy_publisher(feeder.img)     # one camera publisher: its own numbers
        spin_until(ex, lambda: stitcher._camera_sub.get_publisher_count() == 1,
                   what="one publisher")
        for t in (0.9, 3.0):
            feeder.ori.publish(orientation_msg(t))
        spin_until(ex, lambda: c["orientations_received"] == 2, what="orientations")
        small = np.zeros((240, 320, 3), np.uint8)
        pub.publish(frame_msg(1.0, rgb=small))
        spin_until(ex, lambda: c["frames_received"] == 1, what="the first frame")
        for k in range(200):                # no spinning in between: a burst
            pub.publish(frame_msg(1.0 + 0.01 * (k + 1), rgb=small))
        quiet = [c["frames_received"], time.monotonic()]

        def settled():
            if c["frames_received"] != quiet[0]:
                quiet[:] = [c["frames_received"], time.monotonic()]
            return time.monotonic() - quiet[1] > 1.0
        spin_until(ex, settled, timeout=60.0, what="the burst to settle")
        # Every frame up to the newest received is accounted for (a frame lost after the
        # newest one cannot be seen by anyone).
        assert c["frames_received"] + c["frames_lost"] == stitcher._last_camera_seq
        assert c["frames_stitched"] == c["frames_received"]
        if camera_qos == "reliable":
            assert c["frames_received"] == 201 and c["frames_lost"] == 0
        else:
            assert c["frames_lost"] > 0 and "frames_lost" in stitcher.summary()
    finally:
        ex.shutdown()
        feeder.node.destroy_node()
        stitcher.destroy_node()


def test_output_path_is_checked_at_start_and_when_set(ros_context, ns, tmp_path):
    """An output_path OpenCV cannot write (no extension, x.notanimage) ended in a cv2.error
    traceback at shutdown and a ~/save call that never returned; a missing folder was
    created anywhere (even at /)."""
    for bad, why in ((tmp_path / "pano_noext", r"name it \*\.png"),
                     (tmp_path / "x.notanimage", r"name it \*\.png"),
                     (tmp_path / "missing" / "p.png", "does not exist"),
                     (tmp_path / "adir.png", "is a folder")):
        (tmp_path / "adir.png").mkdir(exist_ok=True)
        with pytest.raises(NodeError, match=why):
            make_stitcher(ros_context, ns, tmp_path, output_path=str(bad))
    assert not (tmp_path / "missing").exists()
    stitcher = make_stitcher(ros_context, ns, tmp_path, publish_rate=0.0)
    feeder = Feeder(ros_context, ns)
    ex = SingleThreadedExecutor(context=ros_context)
    ex.add_node(stitcher)
    ex.add_node(feeder.node)
    try:
        r = stitcher.set_parameters([Parameter("output_path", value=str(tmp_path / "x.jpgg"))])
        assert not r[0].successful and "*.png" in r[0].reason
        r = stitcher.set_parameters([Parameter("output_path",
                                               value="/nonexistent_dir_ukf/x.png")])
        assert not r[0].successful and "does not exist" in r[0].reason
        assert not Path("/nonexistent_dir_ukf").exists()
        good = tmp_path / "sub"
        good.mkdir()
        assert stitcher.set_parameters([Parameter("output_path",
                                                  value=str(good / "p.png"))])[0].successful
        # The folder vanishes after it was set: ~/save answers with the reason.
        good.rmdir()
        spin_until(ex, feeder.save.service_is_ready, what="the save service")
        future = feeder.save.call_async(Trigger.Request())
        spin_until(ex, future.done, what="the save answer")
        assert not future.result().success and "does not exist" in future.result().message
        assert not good.exists()
    finally:
        ex.shutdown()
        feeder.node.destroy_node()
        stitcher.destroy_node()


def test_diagnostics_say_which_frames_were_dropped(ros_context, ns, tmp_path):
    from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus

    from ukf_orientation.core.filter.health import OK, WARN, stitcher_health

    assert stitcher_health({"frames_received": 0}, {})[0] == OK
    level, text = stitcher_health({"frames_received": 5, "frames_too_old": 2},
                                  {"frames_received": 1})
    assert level == WARN and "too_old 2" in text
    stitcher = make_stitcher(ros_context, ns, tmp_path, publish_rate=0.0, output_path="",
                             diagnostics_period=0.2)
    feeder = Feeder(ros_context, ns)
    got = []
    feeder.node.create_subscription(DiagnosticArray, "/diagnostics", got.append, 10)
    ex = SingleThreadedExecutor(context=ros_context)
    ex.add_node(stitcher)
    ex.add_node(feeder.node)
    try:
        spin_until(ex, lambda: feeder.img.get_subscription_count() and
                   feeder.ori.get_subscription_count(), what="discovery")
        for t in (2.0, 2.1):
            feeder.ori.publish(orientation_msg(t))
        spin_until(ex, lambda: stitcher.counters["orientations_received"] == 2,
                   what="orientations")
        feeder.img.publish(frame_msg(1.0, rgb=np.zeros((240, 320, 3), np.uint8)))  # too old
        spin_until(ex, lambda: stitcher.counters["frames_too_old"] == 1, what="a frame")

        def mine():
            return [s for m in got for s in m.status if s.name.startswith(ns)]
        spin_until(ex, lambda: any(s.level == DiagnosticStatus.WARN for s in mine()),
                   timeout=5.0, what="a WARN report")
        warn = [s for s in mine() if s.level == DiagnosticStatus.WARN][-1]
        assert "too_old 1" in warn.message
        assert {kv.key: kv.value for kv in warn.values}["frames_too_old"] == "1"
    finally:
        ex.shutdown()
        feeder.node.destroy_node()
        stitcher.destroy_node()


def test_bad_parameters_are_refused(ros_context, ns, tmp_path):
    with pytest.raises(NodeError, match="camera_rpy"):
        make_stitcher(ros_context, ns, tmp_path, camera_rpy=[0.0, 0.0])
    with pytest.raises(NodeError, match="camera_qos"):
        make_stitcher(ros_context, ns, tmp_path, camera_qos="fast")
    with pytest.raises(rclpy.exceptions.InvalidParameterValueException):
        make_stitcher(ros_context, ns, tmp_path, fov_deg=200.0)
    # Explicit intrinsics override the field of view.
    node = make_stitcher(ros_context, ns, tmp_path, fx=200.0, image_width=160,
                         image_height=120)
    try:
        assert (node.camera.fx, node.camera.fy, node.camera.cx, node.camera.cy) == \
            (200.0, 200.0, 79.5, 59.5)
    finally:
        node.destroy_node()


def test_image_conversions():
    rgb = np.arange(4 * 5 * 3, dtype=np.uint8).reshape(4, 5, 3)
    msg = rgb_to_image(rgb, seconds_to_stamp(3.25), "cam")
    assert (msg.encoding, msg.step, msg.width, msg.height, msg.is_bigendian) == ("rgb8", 15, 5, 4, 0)
    assert msg.header.stamp.sec == 3 and msg.header.stamp.nanosec == 250_000_000
    np.testing.assert_array_equal(image_to_rgb(msg), rgb)
    # bgr8 with padded rows (step 20 > 15)
    padded = np.zeros((4, 20), np.uint8)
    padded[:, :15] = rgb[..., ::-1].reshape(4, 15)
    m = Image(height=4, width=5, encoding="bgr8", step=20, data=padded.tobytes())
    np.testing.assert_array_equal(image_to_rgb(m), rgb)
    mono = Image(height=2, width=3, encoding="mono8", step=3, data=bytes(range(6)))
    np.testing.assert_array_equal(image_to_rgb(mono)[..., 1], np.arange(6).reshape(2, 3))
    for bad, match in ((Image(height=2, width=3, encoding="16UC1", step=6, data=bytes(12)),
                        "unsupported"),
                       (Image(height=2, width=3, encoding="rgb8", step=9, data=bytes(10)),
                        "needs"),
                       (Image(height=2, width=3, encoding="rgb8", step=8, data=bytes(18)),
                        "step"),
                       (Image(height=0, width=3, encoding="rgb8", step=9), "zero")):
        with pytest.raises(ImageConversionError, match=match):
            image_to_rgb(bad)
    with pytest.raises(ImageConversionError):
        rgb_to_image(np.zeros((4, 5), np.uint8))


def test_console_script_writes_the_png_and_exits_quietly_on_ctrl_c(ros_context, ns, tmp_path):
    """``python -m ukf_orientation.nodes.stitcher_node`` in its own process, over DDS."""
    out = tmp_path / "shutdown.png"
    proc = subprocess.Popen(
        [sys.executable, "-m", "ukf_orientation.nodes.stitcher_node", "--ros-args",
         "-r", f"__ns:={ns}", "-p", f"canvas_width:={W}", "-p", f"canvas_height:={H}",
         "-p", f"output_path:={out}", "-p", "publish_rate:=10.0"],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=os.environ.copy())
    feeder = Feeder(ros_context, ns)
    ex = SingleThreadedExecutor(context=ros_context)
    ex.add_node(feeder.node)
    try:
        spin_until(ex, lambda: feeder.img.get_subscription_count() and
                   feeder.ori.get_subscription_count() and
                   feeder.node.count_publishers(f"{ns}/panorama"), timeout=20.0,
                   what="the stitcher process")
        for t in (1.0, 1.5):
            feeder.ori.publish(orientation_msg(t))
        # (a frame that arrives before the estimates around it waits for them)
        feeder.img.publish(frame_msg(1.25))
        spin_until(ex, lambda: feeder.panoramas, timeout=10.0, what="a panorama")
        proc.send_signal(signal.SIGINT)
        stdout, stderr = proc.communicate(timeout=15)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.communicate()
        ex.shutdown()
        feeder.node.destroy_node()
    assert proc.returncode == 0, stderr
    assert "Traceback" not in stderr + stdout
    assert "stitched 1 of 1 frames" in stderr + stdout
    assert f"wrote {out.resolve()}" in stderr + stdout
    png = cv2.imread(str(out))
    assert png is not None and png.shape == (H, W, 3)
    np.testing.assert_array_equal(png[..., ::-1], image_to_rgb(feeder.panoramas[-1]))


def test_refine_registers_frames_and_publishes_the_orientations_used(ros_context, ns,
                                                                     tmp_path, sim_root):
    """refine: frames of the simulated set with their true orientations turned by a
    heading drift (0 → 4° over the run) come out on camera/orientation much closer to the
    truth (after the best global rotation: heading is unobservable) than they went in; the
    counters say how many frames were refined. Without refine the same topic carries the
    orientations as given (checked first, so that the test fails if refine did nothing)."""
    from conftest import SIM_SET
    from ukf_orientation.core.data.datasets import DataSet
    from ukf_orientation.core.panorama.registration import rms_angle_after_alignment

    ds = DataSet(sim_root, SIM_SET)
    cam, vic = ds.camera(), ds.vicon()
    idx = np.arange(0, len(cam), 2)
    idx = idx[(cam.ts[idx] > vic.ts[0] + 0.1) & (cam.ts[idx] < vic.ts[-1] - 0.1)]
    t_imu = np.arange(vic.ts[0], vic.ts[-1], 0.01)
    drift = np.radians(4.0) * (t_imu - t_imu[0]) / (t_imu[-1] - t_imu[0])
    q_imu = quat.multiply(quat.from_rotvec(np.stack([0 * drift, 0 * drift, drift], -1)),
                          quat.interpolate(vic.ts, vic.quats, t_imu))

    def run(refine: bool):
        stitcher = make_stitcher(ros_context, ns + ("/r" if refine else "/p"), tmp_path,
                                 canvas_width=1024, canvas_height=512, refine=refine,
                                 output_path="", publish_rate=0.0)
        feeder = Feeder(ros_context, ns + ("/r" if refine else "/p"),
                        DurabilityPolicy.TRANSIENT_LOCAL)
        got = []
        feeder.node.create_subscription(QuaternionStamped, "camera/orientation", got.append,
                                        QoSProfile(depth=1000,
                                                   reliability=ReliabilityPolicy.RELIABLE))
        ex = SingleThreadedExecutor(context=ros_context)
        ex.add_node(stitcher)
        ex.add_node(feeder.node)
        c = stitcher.counters
        try:
            spin_until(ex, lambda: feeder.img.get_subscription_count()
                       and feeder.ori.get_subscription_count()
                       and stitcher._camera_orientation_pub.get_subscription_count(),
                       what="discovery")
            for t, q in zip(t_imu, q_imu):
                m = QuaternionStamped()
                m.header.stamp = seconds_to_stamp(float(t))
                m.header.frame_id = "map"
                m.quaternion.w, m.quaternion.x, m.quaternion.y, m.quaternion.z = map(float, q)
                feeder.ori.publish(m)
                ex.spin_once(timeout_sec=0.0)
            spin_until(ex, lambda: c["orientations_received"] == len(t_imu),
                       what="orientations")
            for i in idx:
                n = c["frames_stitched"]
                feeder.img.publish(rgb_to_image(np.ascontiguousarray(cam.frames[i]),
                                                seconds_to_stamp(float(cam.ts[i])), "cam"))
                spin_until(ex, lambda: c["frames_stitched"] == n + 1, what="a frame")
            spin_until(ex, lambda: len(got) == idx.size, what="camera/orientation")
            stamps = np.array([m.header.stamp.sec + 1e-9 * m.header.stamp.nanosec for m in got])
            q_out = np.array([[m.quaternion.w, m.quaternion.x, m.quaternion.y, m.quaternion.z]
                              for m in got])
            assert {m.header.frame_id for m in got} == {"map"}
            return stamps, q_out, dict(c), stitcher.summary()
        finally:
            ex.shutdown()
            feeder.node.destroy_node()
            stitcher.destroy_node()

    stamps, q_plain, c_plain, _ = run(False)
    truth = quat.interpolate(vic.ts, vic.quats, stamps)
    err_in = rms_angle_after_alignment(q_plain, truth)[0]
    assert err_in > 0.8 and c_plain["registration_refined"] == 0
    np.testing.assert_allclose(np.abs((q_plain * quat.interpolate(t_imu, q_imu, stamps))
                                      .sum(1)), 1.0, atol=1e-9)
    stamps, q_ref, c_ref, summary = run(True)
    err_out = rms_angle_after_alignment(q_ref,
                                        quat.interpolate(vic.ts, vic.quats, stamps))[0]
    assert err_out < 0.25 * err_in, (err_in, err_out)
    assert c_ref["registration_refined"] > 0.8 * idx.size
    assert (c_ref["registration_refined"] + c_ref["registration_rejected"]
            + c_ref["registration_imu"]) == idx.size
    assert f"{c_ref['registration_refined']} refined" in summary
