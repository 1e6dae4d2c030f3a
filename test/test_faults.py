"""Faults with real nodes and real DDS (docs/reliability.md).

* the ukf node (a process) killed and restarted mid-stream picks the stream up again: its
  outputs resume, and the new filter starts from the first sample it receives;
* the stitcher started before the others (so its first frames come before any
  orientation) waits and then stitches;
* a source that loops (the player with ``loop``, from ``.mat`` files and from a bag) resets
  the filter at every jump back instead of integrating a negative dt: each pass gives the
  same estimates as the first;
* the player SIGKILLed mid-run leaves the recorder's bag (another process, stopped
  afterwards with SIGINT) readable by rosbags, holding exactly what the recorder received.

Cross-process tests use a private ``ROS_DOMAIN_ID`` and ``ROS_AUTOMATIC_DISCOVERY_RANGE=
LOCALHOST``.
"""
from __future__ import annotations

import os
import re
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from geometry_msgs.msg import QuaternionStamped
from rclpy.parameter import Parameter
from sensor_msgs.msg import Imu

from ros_helpers import LineReader, catches, kill_leftovers, ros, stamp_s  # noqa: F401 (a fixture)
from ukf_orientation.core.data.calibration import Calibration
from ukf_orientation.core.data.datasets import get_set
from ukf_orientation.core.filter.ukf import OrientationUKF
from ukf_orientation.nodes._common import qos_profile
from ukf_orientation.nodes.player_node import PlayerNode
from ukf_orientation.nodes.stitcher_node import StitcherNode
from ukf_orientation.nodes.ukf_node import UkfNode

BIN = Path(sys.executable).parent
PRIVATE_DOMAIN = str(140 + os.getpid() % 40)


def _env():
    # PYTHONFAULTHANDLER: a crash in a child (e.g. in the middleware at teardown) prints
    # its Python stack into the output the assertion shows.
    return dict(os.environ, ROS_DOMAIN_ID=PRIVATE_DOMAIN, ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST",
                ROS_STATIC_PEERS="", PYTHONFAULTHANDLER="1")


def _need(*scripts):
    for s in scripts:
        if not os.access(BIN / s, os.X_OK):
            pytest.skip(f"console script {s} not installed (make .venv)")


def _quats(msgs):
    return np.array([[m.quaternion.w, m.quaternion.x, m.quaternion.y, m.quaternion.z]
                     for m in msgs])


@pytest.fixture(scope="module")
def sim_stream(sim_root):
    """The simulated set's IMU, calibrated as the player does it."""
    imu = get_set(sim_root, 1).imu()
    cal = Calibration.from_rest(imu.counts, imu.ts)
    accel, gyro, frozen = cal.apply(imu.counts)
    return imu.ts, accel, gyro, ~frozen


# ---- the ukf node restarted mid-stream ------------------------------------------------------
def test_ukf_process_restarted_mid_stream_picks_the_stream_up(sim_stream):
    """The feeder waits for its publisher to have *matched* each ukf process's
    subscription (the matched event's total count: the killed process stays matched until
    its lease runs out, and a new endpoint on the graph is not yet a match: samples sent
    before the writer has matched a VOLATILE reader are never sent to it), and subscribes
    `orientation` TRANSIENT_LOCAL: the ukf's writer may match this reader only after it
    has filtered the first samples (DDS matches the two ends of a connection one after the
    other), and those estimates then come from its history. It failed once with 399 of
    400 on a busy machine."""
    _need("ukf")
    import rclpy
    import rclpy.context
    from rclpy.event_handler import PublisherEventCallbacks, SubscriptionEventCallbacks
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.qos import DurabilityPolicy

    from ukf_orientation.conversions.imu import diagonal_covariance, imu_message
    from ukf_orientation.conversions.stamp import seconds_to_nanoseconds
    from ros_helpers import spin_until

    ts, accel, gyro, valid = sim_stream
    cov = diagonal_covariance([1e-4] * 3)
    ns = f"/restart_{os.getpid()}"
    env = _env()
    old_domain = os.environ["ROS_DOMAIN_ID"]
    os.environ["ROS_DOMAIN_ID"] = PRIVATE_DOMAIN
    ctx = rclpy.context.Context()
    rclpy.init(context=ctx)
    os.environ["ROS_DOMAIN_ID"] = old_domain
    node = rclpy.create_node("feeder", namespace=ns, context=ctx)
    ex = SingleThreadedExecutor(context=ctx)
    ex.add_node(node)
    matched = {"pub": 0, "sub": 0}       # matches ever made (a dead one is not undone)

    def count(key):
        return lambda status: matched.__setitem__(key, status.total_count)
    pub = node.create_publisher(Imu, "imu/data_raw", qos_profile(10000),
                                event_callbacks=PublisherEventCallbacks(matched=count("pub")))
    out: list[QuaternionStamped] = []
    latched = qos_profile(0)
    latched.durability = DurabilityPolicy.TRANSIENT_LOCAL
    sub = node.create_subscription(QuaternionStamped, "orientation", out.append, latched,
                                   event_callbacks=SubscriptionEventCallbacks(
                                       matched=count("sub")))

    def start_ukf():
        return subprocess.Popen([str(BIN / "ukf"), "--ros-args", "-r", f"__ns:={ns}"], env=env,
                                stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)

    def feed(i0, i1):
        for i in range(i0, i1):
            pub.publish(imu_message(seconds_to_nanoseconds(ts[i]), "imu_link", accel[i], gyro[i],
                                    accel_cov=cov, gyro_cov=cov, gyro_valid=bool(valid[i])))
            if i % 50 == 0:
                ex.spin_once(timeout_sec=0.0)

    procs = []
    errs = []
    try:
        procs.append(start_ukf())
        assert spin_until(ex, lambda: matched["pub"] >= 1 and matched["sub"] >= 1, 30.0), \
            "first ukf did not come up"
        feed(0, 400)
        assert spin_until(ex, lambda: len(out) == 400, 20.0), len(out)
        # Killed without a word: DDS keeps the dead endpoints matched until their lease
        # runs out, so the new process is recognised by a second match.
        procs[0].send_signal(signal.SIGKILL)
        procs[0].wait(10)
        feed(400, 500)                                   # nobody alive listens: lost
        procs.append(start_ukf())
        assert spin_until(ex, lambda: matched["pub"] >= 2 and matched["sub"] >= 2, 30.0), \
            "second ukf did not come up"
        feed(500, 900)
        assert spin_until(ex, lambda: len(out) == 800, 20.0), len(out)
    finally:
        for p in procs:
            if p.poll() is None:
                p.send_signal(signal.SIGINT)
        for p in procs:
            try:
                errs.append(p.communicate(timeout=10)[1])
            except subprocess.TimeoutExpired:
                p.kill()
        ex.shutdown()
        node.destroy_node()
        rclpy.try_shutdown(context=ctx)
    assert not any("Traceback" in e for e in errs), errs
    stamps = np.array([stamp_s(m.header.stamp) for m in out])
    np.testing.assert_array_equal(stamps, np.r_[ts[:400], ts[500:900]])
    # The new process's filter started from sample 500: it equals a fresh filter fed 500..899.
    ref = OrientationUKF()
    q_ref = []
    for i in range(500, 900):
        ref.update(ts[i], accel[i], gyro[i], bool(valid[i]))
        q_ref.append(ref.q.copy())
    np.testing.assert_allclose(_quats(out[400:]), np.array(q_ref), atol=1e-12)
    q = _quats(out)
    assert np.isfinite(q).all()


# ---- the stitcher started first ---------------------------------------------------------------
def test_stitcher_started_before_the_others_waits_then_works(ros, sim_root, tmp_path):
    stitcher = ros.add(StitcherNode, parameter_overrides=[
        Parameter("output_path", value=str(tmp_path / "pano.png")),
        Parameter("canvas_width", value=480), Parameter("canvas_height", value=240),
        Parameter("publish_rate", value=0.0)])
    end = time.monotonic() + 1.0
    while time.monotonic() < end:                  # alone for a second: nothing happens
        ros.executor.spin_once(timeout_sec=0.05)
    assert stitcher.counters["frames_received"] == 0
    ukf = ros.add(UkfNode)
    assert ros.spin_until(lambda: ukf._pub_orientation.get_subscription_count() == 1, 10.0)
    player = ros.add(PlayerNode, parameter_overrides=[
        Parameter("data_root", value=str(sim_root)), Parameter("rate", value=0.0),
        Parameter("ground_truth", value=False),
        Parameter("wait_topics", value=["camera/image_raw"])])
    c = stitcher.counters
    assert ros.spin_until(lambda: player.finished.done(), 60.0)
    sent = player.counts["camera/image_raw"]
    assert ros.spin_until(lambda: c["frames_received"] == sent and not stitcher.pairing.pending, 20.0)
    assert sent > 150
    # Every frame whose stamp lies within the estimates is stitched (a frame before the
    # first IMU sample can only be "too old").
    assert c["frames_stitched"] >= sent - 2
    assert c["frames_overflow"] == 0 and c["frames_bad_size"] == 0
    assert stitcher.panorama.coverage > 0.2
    assert ukf.counters()["published"] == player.counts["imu/data_raw"]


# ---- a source that loops ----------------------------------------------------------------------
LOOP_N = 150


@pytest.fixture(scope="module")
def sim_bag(sim_root, tmp_path_factory):
    from ukf_orientation.cli import main as cli_main

    out = tmp_path_factory.mktemp("loopbag") / "bag"
    assert cli_main(["convert", str(sim_root), "--set", "1", "-o", str(out), "--no-camera",
                     "--no-ground-truth", "--max-samples", str(LOOP_N)])== 0
    return out


@pytest.mark.parametrize("source", ["mat", "bag"])
def test_a_looping_source_resets_the_filter_each_pass(ros, sim_root, sim_bag, source):
    ukf = ros.add(UkfNode)
    sink = ros.node("sink")
    out: list[QuaternionStamped] = []
    sink.create_subscription(QuaternionStamped, "orientation", out.append, qos_profile(0))
    src = ([Parameter("bag", value=str(sim_bag))] if source == "bag" else
           [Parameter("data_root", value=str(sim_root)),
            Parameter("max_samples", value=LOOP_N)])
    player = ros.add(PlayerNode, parameter_overrides=src + [
        Parameter("rate", value=0.0), Parameter("loop", value=True)])
    assert ros.spin_until(lambda: len(out) >= 3 * LOOP_N + 10, 30.0), len(out)
    c = ukf.counters()
    passes = len(out) // LOOP_N
    assert player.loops >= 3
    # One reset at the start of every pass after the first, before its first sample.
    assert c["time_jump_resets"] == (c["received"] - 1) // LOOP_N >= 3
    assert c["rejected_dt"] == 0 and c["gaps"] == 0 and c["resets"] == 0
    stamps = np.array([stamp_s(m.header.stamp) for m in out[:passes * LOOP_N]])
    q = _quats(out[:passes * LOOP_N])
    first_s, first_q = stamps[:LOOP_N], q[:LOOP_N]
    assert np.all(np.diff(first_s) > 0)
    for k in range(1, passes):            # every pass: same stamps, same estimates
        np.testing.assert_array_equal(stamps[k * LOOP_N:(k + 1) * LOOP_N], first_s)
        np.testing.assert_allclose(q[k * LOOP_N:(k + 1) * LOOP_N], first_q, atol=1e-12)


# ---- the player killed mid-run; the recorder's bag ---------------------------------------------
def _recorder(out, env, *extra, **popen):
    """The recorder process on every topic of bags/sample, writing the bag ``out``."""
    return subprocess.Popen([str(BIN / "recorder"), "--ros-args", "-p",
                             "topics:=[imu/data_raw, ground_truth/orientation, camera/image_raw]",
                             "-p", "types:=[sensor_msgs/msg/Imu, "
                             "geometry_msgs/msg/QuaternionStamped, sensor_msgs/msg/Image]",
                             "-p", f"output:={out}", *extra], env=env, **popen)



def test_player_killed_mid_run_leaves_a_readable_bag(repo_root, tmp_path):
    _need("recorder", "player")
    from rosbags.rosbag2 import Reader

    bag = repo_root / "bags" / "sample"            # 10 s at rate 1: killed after ~2.5 s
    out = tmp_path / "rec"
    env = _env()
    # Every topic of the bag, so that the player (wait_for_subscribers 1: all of them)
    # starts once the recorder is matched and the bag holds the stream from its start.
    # Killed once the recorder has committed 100 IMU messages (its DEBUG line at a commit):
    # 4 s after the start, under load, came before the replay had begun (0 messages).
    rec = _recorder(out, env, "--log-level", "recorder:=debug", stdout=subprocess.PIPE,
                    stderr=subprocess.STDOUT, text=True)
    rec_log = LineReader(rec)
    player = subprocess.Popen([str(BIN / "player"), "--ros-args", "-p", f"bag:={bag}",
                               "-p", "rate:=1.0", "-p", "wait_for_subscribers:=1",
                               "-p", "wait_timeout:=120.0"],
                              env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        assert rec_log.wait_for(r"committed \d+ messages \(.*/imu/data_raw (\d+)", 120.0,
                                accept=lambda m: int(m.group(1)) >= 100), rec_log.text(0.1)
        player.send_signal(signal.SIGKILL)
        player.wait(10)
        rec.send_signal(signal.SIGINT)
        rec.wait(20)
        text = rec_log.text()
    finally:
        kill_leftovers(rec, player)
    assert player.returncode == -signal.SIGKILL
    assert rec.returncode == 0 and "Traceback" not in text, text
    said = int(re.search(r"recorder: (\d+) messages written", text).group(1))
    with Reader(out) as r:
        counts = {c.topic: c.msgcount for c in r.connections}
        n_read = sum(1 for _ in r.messages())
        imu = [bytes(d) for c, _, d in r.messages() if c.topic == "/imu/data_raw"]
    assert sum(counts.values()) == n_read == said
    assert 0 < len(imu) < 1000, text                  # stopped in the middle
    with Reader(bag) as r:
        sent = [bytes(d) for c, _, d in r.messages() if c.topic == "/imu/data_raw"]
    assert imu == sent[:len(imu)]                     # a contiguous first part, intact


# ---- the recorder itself killed; bag-reindex ---------------------------------------------------
@pytest.mark.parametrize("storage", ["mcap", "sqlite3"])
def test_recorder_killed_keeps_all_but_the_last_second_and_bag_reindex_recovers_it(
        repo_root, tmp_path, storage, capsys):
    """SIGKILL to the recorder: sqlite3 kept 0 messages (one open transaction), mcap had no
    metadata.yaml and no index. Now the recorder commits every second and ``bag-reindex``
    rebuilds the bag from what its storage holds (the command line in-process, as in
    test_bag_reindex: the processes here are the recorder, killed, and the player)."""
    from ukf_orientation.cli import main as cli_main

    _need("recorder", "player")
    from rosbags.rosbag2 import Reader

    bag = repo_root / "bags" / "sample"
    out = tmp_path / "rec"
    env = _env()
    # The recorder logs each commit at debug level: killed once 300 IMU messages (3 s of
    # the stream) are committed, whatever the load (it used to be killed 4 s after the
    # player had logged its start, which under load was before the replay began).
    rec = _recorder(out, env, "-p", f"storage:={storage}", "--log-level", "recorder:=debug",
                    stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    rec_log = LineReader(rec)
    player = subprocess.Popen([str(BIN / "player"), "--ros-args", "-p", f"bag:={bag}",
                               "-p", "rate:=1.0", "-p", "wait_for_subscribers:=1",
                               "-p", "wait_timeout:=120.0"],
                              env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        m = rec_log.wait_for(r"committed \d+ messages \(.*/imu/data_raw (\d+)", 120.0,
                             accept=lambda m: int(m.group(1)) >= 300)
        assert m, rec_log.text(0.1)
        committed = int(m.group(1))
        rec.send_signal(signal.SIGKILL)
        rec.wait(10)
    finally:
        kill_leftovers(rec, player)
    assert rec.returncode == -signal.SIGKILL
    assert not (out / "metadata.yaml").exists()
    capsys.readouterr()
    code = cli_main(["bag-reindex", str(out)])
    stdout, stderr = capsys.readouterr()
    assert code == 0, stderr
    assert "rebuilt" in stdout and "Traceback" not in stderr
    assert list(out.glob("*.orig"))                           # the damaged file is kept
    with Reader(out) as r:
        imu = [bytes(d) for c, _, d in r.messages() if c.topic == "/imu/data_raw"]
        topics = {c.topic: c.msgtype for c in r.connections}
    assert topics["/imu/data_raw"] == "sensor_msgs/msg/Imu"
    with Reader(bag) as r:
        sent = [bytes(d) for c, _, d in r.messages() if c.topic == "/imu/data_raw"]
    # Everything committed before the kill is back (the recorder commits every second:
    # what a SIGKILL takes is at most the last second), and nothing else.
    assert committed <= len(imu) < len(sent), (committed, len(imu))
    assert imu == sent[:len(imu)]
    # Running it again on the now readable bag changes nothing.
    assert cli_main(["bag-reindex", str(out)]) == 0
    assert "nothing to do" in capsys.readouterr().out


# ---- Ctrl-C at any moment ------------------------------------------------------------------
@pytest.mark.parametrize("node", ["ukf", "player", "stitcher"])
def test_ctrl_c_at_random_moments_ends_every_node_quietly(repo_root, node, tmp_path):
    """Ctrl-C at any moment: during the imports it ended in a KeyboardInterrupt traceback;
    while rclpy is mid-call, 2 of 6 tries under ros2 launch ended with one ("publisher's
    context is invalid", "failed to initialize wait set"); a KeyboardInterrupt raised in
    the middle of rclpy's own Python left a half-built Task whose ``__del__`` printed a
    traceback. Each node is interrupted ten times at random moments from its start, with
    traffic flowing."""
    _need("ukf", "player", "stitcher")
    import random

    rnd = random.Random(7)
    env = _env()
    bag = repo_root / "bags" / "sample"
    cmds = {
        "ukf": [str(BIN / "ukf")],
        "player": [str(BIN / "player"), "--ros-args", "-p", f"bag:={bag}", "-p", "rate:=0.0",
                   "-p", "loop:=true", "-p", "wait_for_subscribers:=0"],
        "stitcher": [str(BIN / "stitcher"), "--ros-args", "-p",
                     f"output_path:={tmp_path / 'p.png'}"],
    }
    # traffic for the node under test: a looping player feeding ukf / stitcher
    feeder = None
    if node != "player":
        feeder = subprocess.Popen(cmds["player"], env=env, stdout=subprocess.DEVNULL,
                                  stderr=subprocess.DEVNULL)
    try:
        for _ in range(10):
            p = subprocess.Popen(cmds[node], env=env, stdout=subprocess.PIPE,
                                 stderr=subprocess.STDOUT, text=True)
            # From the moment the node's own code runs (its console script's handler is
            # in place: before that, while the interpreter starts, a signal has Python's
            # default effect, and under load a fixed 50 ms often fell there).
            end = time.monotonic() + 60.0
            while not catches(p.pid, signal.SIGTERM) and p.poll() is None:
                assert time.monotonic() < end, "the node's code never started"
                time.sleep(0.002)
            time.sleep(rnd.uniform(0.0, 2.5))      # while importing, starting or running
            p.send_signal(signal.SIGINT)
            text, _ = p.communicate(timeout=30)
            assert "Traceback" not in text and "RCLError" not in text, text
            # a KeyboardInterrupt raised inside rclpy's Task.__init__ (CI, 1 in 30 tries)
            assert "Exception ignored" not in text, text
            assert p.returncode in (0, -signal.SIGINT, 130), (p.returncode, text)
    finally:
        if feeder is not None:
            feeder.kill()
            feeder.wait()


# ---- the pipeline as processes, started in any order ---------------------------------------
_ORDERS = [(("ukf", "stitcher", "player"), 0.0),     # the launch file's order, rate 0
           (("player", "stitcher", "ukf"), 0.0),
           (("stitcher", "player", "ukf"), 1.0)]
#: IMU samples replayed: at rate 0, 6 s of the set; at rate 1 (real time), 3 s: what that
#: order can lose is the first frames (before the stitcher has matched the ukf) and, as at
#: rate 0, the last ones (the consumers stopped as the player exits)
_SAMPLES = {0.0: 600, 1.0: 300}


@pytest.mark.parametrize("order,rate", _ORDERS,
                         ids=[f"{'-'.join(o)}-rate{r:g}" for o, r in _ORDERS])
def test_pipeline_processes_in_any_order_lose_nothing(sim_root, tmp_path, order, rate):
    """As `ros2 launch` runs the pipeline: three processes, and everything is stopped with
    SIGINT as soon as the player exits. At rate 0 the player sent 1,502 samples in under a
    second and exited, the launch then stopped the ukf after 1 sample and the stitcher had
    stitched 0 of ~200 frames (a stamp-time max_wait); started in another order the
    stitcher dropped the first 2-5 frames (their orientations were published before it had
    matched the ukf). Now the player follows the ukf's orientation and the stitcher's
    frames wait for theirs, which the ukf keeps for late subscribers."""
    _need("ukf", "player", "stitcher")
    env = _env()
    png = tmp_path / "pano.png"
    cmds = {
        "ukf": [str(BIN / "ukf")],
        "stitcher": [str(BIN / "stitcher"), "--ros-args", "-p", f"output_path:={png}",
                     "-p", "publish_rate:=0.0"],
        "player": [str(BIN / "player"), "--ros-args", "-p", f"data_root:={sim_root}",
                   "-p", f"rate:={rate!r}", "-p", "ground_truth:=false",
                   "-p", f"max_samples:={_SAMPLES[rate]}",
                   "-p", "wait_topics:=['camera/image_raw']"],
    }
    procs = {}
    try:
        for name in order:
            procs[name] = subprocess.Popen(cmds[name], env=env, stdout=subprocess.PIPE,
                                           stderr=subprocess.STDOUT, text=True)
            time.sleep(0.7)
        player_out, _ = procs["player"].communicate(timeout=90)
        assert procs["player"].returncode == 0, player_out
        out = {"player": player_out}
        for name in ("ukf", "stitcher"):          # launch's Shutdown: SIGINT at once
            procs[name].send_signal(signal.SIGINT)
        for name in ("ukf", "stitcher"):
            out[name], _ = procs[name].communicate(timeout=30)
    finally:
        kill_leftovers(*procs.values())
    text = "\n".join(out.values())
    assert "Traceback" not in text, text
    sent = re.search(r"player summary: imu/data_raw (\d+), camera/image_raw (\d+)",
                     out["player"])
    assert sent, out["player"]
    n_imu, n_cam = int(sent.group(1)), int(sent.group(2))
    assert n_imu == _SAMPLES[rate] and n_cam > n_imu // 12, out["player"]    # 15 fps
    ukf = re.search(r"received (\d+), published (\d+)", out["ukf"])
    assert ukf and int(ukf.group(1)) == n_imu and int(ukf.group(2)) == n_imu, out["ukf"]
    m = re.search(r"stitched (\d+) of (\d+) frames", out["stitcher"])
    assert m and int(m.group(2)) == n_cam, out["stitcher"]
    # every frame within the estimates (a frame stamped before the first IMU sample can
    # only be "too old")
    assert int(m.group(1)) >= n_cam - 1, out["stitcher"]
    assert "overflow" not in out["stitcher"] and "pending_at_exit" not in out["stitcher"]
    assert png.is_file()
