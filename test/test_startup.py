"""The first start after an install or a build: no compiled numba cache (issue 19).

The ukf node compiled its kernel in its constructor (23 s on an idle machine, 12 s and more
under ``ros2 launch``), holding the GIL: it subscribed nothing and did not stop on Ctrl-C
for that long, and a player at rate 0 gave up waiting and replayed into nothing. Now it
serves with the numpy reference while a child process compiles, and switches over with its
state; Ctrl-C ends it (and the child) at once. The stitcher does the same with its OpenCV
path (its loops compile in a few seconds).

Each test gives the console scripts a private, empty ``NUMBA_CACHE_DIR`` (``tmp_path``):
"no compiled cache" without touching the user's. No timing figure is asserted (those are in
``benchmarks/bench_nodes.py --sections startup``), only what happens while the compile
runs, and a generous bound for Ctrl-C (5 s; the compile takes 10-40 s).
"""
from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from geometry_msgs.msg import QuaternionStamped
from sensor_msgs.msg import Imu

from ros_helpers import LineReader, alive, children, kill_leftovers, spin_until
from ukf_orientation.core.filter.ukf import OrientationUKF
from ukf_orientation.nodes._common import qos_profile

pytest.importorskip("numba")

BIN = Path(sys.executable).parent
PRIVATE_DOMAIN = str(180 + os.getpid() % 40)
#: Ctrl-C to exit, at most (the requirement is 1 s on an idle machine; the suite runs
#: other processes on the same two cores).
STOP_BOUND = 5.0


def _env(cache: Path) -> dict:
    return dict(os.environ, ROS_DOMAIN_ID=PRIVATE_DOMAIN,
                ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST", ROS_STATIC_PEERS="",
                NUMBA_CACHE_DIR=str(cache), PYTHONFAULTHANDLER="1", PYTHONUNBUFFERED="1")


def _need(*scripts):
    for s in scripts:
        if not os.access(BIN / s, os.X_OK):
            pytest.skip(f"console script {s} not installed (make .venv)")


def _stream(n: int):
    """A synthetic 100 Hz stream (rotating, noisy, a frozen-gyro stretch)."""
    rng = np.random.default_rng(11)
    ts = 1000.0 + 0.01 * np.arange(n)
    t = ts - ts[0]
    gyro = np.stack([0.5 * np.sin(0.9 * t), 0.3 * np.cos(0.4 * t), 0.8 * np.sin(0.2 * t)], 1)
    gyro += rng.normal(0, 0.01, (n, 3))
    accel = np.array([0.2, -0.3, 9.79]) + rng.normal(0, 0.05, (n, 3))
    valid = np.ones(n, bool)
    valid[300:320] = False
    return ts, accel, gyro, valid


class Feeder:
    """This process's side: Imu out on ``ns/imu/data_raw``, ``ns/orientation`` in, on the
    private domain."""

    def __init__(self, ns: str):
        import rclpy
        import rclpy.context
        from rclpy.executors import SingleThreadedExecutor

        from ukf_orientation.conversions.imu import diagonal_covariance

        old = os.environ["ROS_DOMAIN_ID"]
        os.environ["ROS_DOMAIN_ID"] = PRIVATE_DOMAIN
        self.ctx = rclpy.context.Context()
        rclpy.init(context=self.ctx)
        os.environ["ROS_DOMAIN_ID"] = old
        self.node = rclpy.create_node("feeder", namespace=ns, context=self.ctx)
        self.ex = SingleThreadedExecutor(context=self.ctx)
        self.ex.add_node(self.node)
        self.pub = self.node.create_publisher(Imu, "imu/data_raw", qos_profile(10000))
        self.out: list[QuaternionStamped] = []
        self.sub = self.node.create_subscription(QuaternionStamped, "orientation",
                                                 self.out.append, qos_profile(0))
        self.cov = diagonal_covariance([1e-4] * 3)

    def send(self, ts, accel, gyro, valid, i: int) -> None:
        from ukf_orientation.conversions.imu import imu_message
        from ukf_orientation.conversions.stamp import seconds_to_nanoseconds

        self.pub.publish(imu_message(seconds_to_nanoseconds(ts[i]), "imu_link", accel[i],
                                     gyro[i], accel_cov=self.cov, gyro_cov=self.cov,
                                     gyro_valid=bool(valid[i])))

    def until(self, condition, timeout: float) -> bool:
        return spin_until(self.ex, condition, timeout)

    def close(self) -> None:
        import rclpy

        self.ex.shutdown()
        self.node.destroy_node()
        rclpy.try_shutdown(context=self.ctx)


@pytest.fixture
def feeder():
    f = Feeder(f"/startup_{os.getpid()}")
    yield f
    f.close()


def _start(name: str, cache: Path, *ros_args: str):
    proc = subprocess.Popen([str(BIN / name), "--ros-args", *ros_args], env=_env(cache),
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    return proc, LineReader(proc)


def _compile_child(proc, log, timeout: float = 60.0) -> int:
    """The pid of the child process compiling the kernels (it exists once the node has
    logged its start)."""
    end = time.monotonic() + timeout
    while time.monotonic() < end and proc.poll() is None:
        kids = children(proc.pid)
        if kids:
            return kids[0]
        time.sleep(0.01)
    pytest.fail("no child process compiles the kernels:\n" + log.text(0.1))


def _stop(proc, log) -> tuple[float, str]:
    t0 = time.monotonic()
    proc.send_signal(signal.SIGINT)
    try:
        proc.wait(30)
    finally:
        kill_leftovers(proc)
    return time.monotonic() - t0, log.text()


def test_ukf_answers_its_first_sample_while_its_kernel_compiles_and_ctrl_c_ends_it(
        feeder, tmp_path):
    """No compiled cache: the node is up and filtering while the compile runs (it used to
    compile before subscribing), and Ctrl-C then ends it at once and the compiling child
    with it (it used to wait for the compile)."""
    _need("ukf")
    ts, accel, gyro, valid = _stream(100)
    proc, log = _start("ukf", tmp_path / "numba", "-r", f"__ns:={feeder.node.get_namespace()}")
    try:
        assert feeder.until(lambda: feeder.pub.get_subscription_count() == 1
                            or proc.poll() is not None, 120.0), log.text(0.1)
        child = _compile_child(proc, log)
        for i in range(100):
            feeder.send(ts, accel, gyro, valid, i)
            assert feeder.until(lambda: len(feeder.out) == i + 1, 30.0), (i, log.text(0.1))
            assert alive(child), "the compile finished first: no test of serving meanwhile"
        # what the node said: the reference while compiling
        assert log.wait_for(r"numpy reference backend while a child process compiles", 1.0)
        seconds, text = _stop(proc, log)
    finally:
        kill_leftovers(proc)
    assert proc.returncode == 0, text
    assert seconds < STOP_BOUND, (seconds, text)
    assert not alive(child), "the compiling child outlived the node"
    assert "Traceback" not in text and "numba kernel ready" not in text, text
    assert "ukf summary: " in text and "received 100, published 100" in text, text
    # the reference path's numbers are the kernel's (to 1e-9)
    ref = OrientationUKF(use_kernel=True)
    q = []
    for i in range(100):
        ref.update(ts[i], accel[i], gyro[i], bool(valid[i]))
        q.append(ref.q.copy())
    got = np.array([[m.quaternion.w, m.quaternion.x, m.quaternion.y, m.quaternion.z]
                    for m in feeder.out])
    assert np.abs(got - np.array(q)).max() < 1e-9


def test_ukf_moves_onto_the_compiled_kernel_with_its_state_and_starts_on_it_next_time(
        feeder, tmp_path):
    """The switch-over mid-stream: every sample answered, before and after, with the
    kernel's numbers (to 1e-9); the child filled the cache, so the next start loads it
    and compiles nothing."""
    _need("ukf")
    cache = tmp_path / "numba"
    n = 60000                                    # 10 min of stream: more than a compile
    ts, accel, gyro, valid = _stream(n)
    proc, log = _start("ukf", cache, "-r", f"__ns:={feeder.node.get_namespace()}")
    sent = 0
    try:
        assert feeder.until(lambda: feeder.pub.get_subscription_count() == 1
                            or proc.poll() is not None, 120.0), log.text(0.1)
        end = time.monotonic() + 300.0
        ready = None
        while ready is None or sent < ready + 200:
            assert time.monotonic() < end and sent < n, "the kernel never became ready"
            feeder.send(ts, accel, gyro, valid, sent)
            sent += 1
            assert feeder.until(lambda: len(feeder.out) == sent, 30.0), log.text(0.1)
            time.sleep(0.005)
            if ready is None and log.wait_for(r"numba kernel ready", 0.0):
                ready = sent
        m = log.wait_for(r"switched from the numpy reference after (\d+) sample", 1.0)
        assert m and 0 < int(m.group(1)) <= ready, log.text(0.1)
        seconds, text = _stop(proc, log)
    finally:
        kill_leftovers(proc)
    assert proc.returncode == 0 and "Traceback" not in text, text
    assert f"received {sent}, published {sent}" in text, text
    whole = OrientationUKF(use_kernel=True)
    q = np.empty((sent, 4))
    for i in range(sent):
        whole.update(ts[i], accel[i], gyro[i], bool(valid[i]))
        q[i] = whole.q
    got = np.array([[m.quaternion.w, m.quaternion.x, m.quaternion.y, m.quaternion.z]
                    for m in feeder.out])
    assert np.abs(got - q).max() < 1e-9
    # Started again: from the cache the child filled, no compile.
    proc, log = _start("ukf", cache, "-r", f"__ns:={feeder.node.get_namespace()}_again")
    try:
        assert log.wait_for(r"ukf: .*; kernel backend", 120.0), log.text(0.1)
        assert not children(proc.pid)
        seconds, text = _stop(proc, log)
    finally:
        kill_leftovers(proc)
    assert proc.returncode == 0 and "Traceback" not in text, text


def test_stitcher_starts_on_opencv_while_its_loops_compile_then_switches(tmp_path):
    """The stitcher: up at once (its numba loops compiled in its constructor, a few
    seconds); Ctrl-C while they compile ends it and the child; left running, it switches
    onto them."""
    _need("stitcher")
    cache = tmp_path / "numba"
    args = ["-p", f"output_path:={tmp_path / 'p.png'}", "-r",
            f"__ns:=/startup_st_{os.getpid()}"]
    proc, log = _start("stitcher", cache, *args)
    try:
        assert log.wait_for(r"OpenCV path while a child process compiles the numba loops",
                            120.0), log.text(0.1)
        child = _compile_child(proc, log)
        assert alive(child)
        seconds, text = _stop(proc, log)
    finally:
        kill_leftovers(proc)
    assert proc.returncode == 0 and "Traceback" not in text, text
    assert seconds < STOP_BOUND, (seconds, text)
    assert not alive(child)
    proc, log = _start("stitcher", cache, *args)
    try:
        assert log.wait_for(r"numba loops ready .* switched from the OpenCV path", 180.0), \
            log.text(0.1)
        seconds, text = _stop(proc, log)
    finally:
        kill_leftovers(proc)
    assert proc.returncode == 0 and "Traceback" not in text, text
