"""Node benchmarks (prints figures; nothing here asserts on timing).

1. Throughput: set 1 replayed through player → ukf at rate 0 in ONE process (one
   SingleThreadedExecutor), against a bare rclpy relay of the same Imu messages in the
   same run (source timer publishes the prebuilt messages one per executor turn → relay
   node republishes → sink), both ending in a sink that counts the last topic.
2. Latency of the ukf node at 100 Hz: (a) inside the node, subscription callback entry →
   both outputs published; (b) end to end, source publish → sink receives ``orientation``
   (includes two DDS hops and the executor).

3. Start-up (``--sections startup``): the ``ukf`` console script started with no compiled
   numba cache (a fresh ``NUMBA_CACHE_DIR``, as after an install or a build) and again
   with the cache its first start filled: seconds from the start of the process to the
   first ``orientation`` (Imu fed at 100 Hz from the start), to the kernel being in use,
   and from SIGINT to the process's end; and the ``stitcher``'s seconds to its start line.

Usage: ``.venv/bin/python benchmarks/bench_nodes.py [DATA_ROOT] [--set N] [--repeat R]
[--sections throughput,latency,startup]`` (default: throughput,latency). DDS discovery
stays on this machine (ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST).
"""
from __future__ import annotations

import argparse
import os
import time
from pathlib import Path

os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
os.environ["ROS_STATIC_PEERS"] = ""
os.environ.setdefault("ROS_DOMAIN_ID", "64")

import numpy as np  # noqa: E402
import rclpy  # noqa: E402
import rclpy.context  # noqa: E402
import rclpy.node  # noqa: E402
from geometry_msgs.msg import QuaternionStamped  # noqa: E402
from rclpy.executors import SingleThreadedExecutor  # noqa: E402
from rclpy.parameter import Parameter  # noqa: E402
from rclpy.qos import QoSProfile, ReliabilityPolicy  # noqa: E402
from rosgraph_msgs.msg import Clock  # noqa: E402
from sensor_msgs.msg import Imu  # noqa: E402

from ukf_orientation.conversions.imu import diagonal_covariance, imu_message  # noqa: E402
from ukf_orientation.conversions.stamp import seconds_to_nanoseconds  # noqa: E402
from ukf_orientation.core.data.calibration import Calibration  # noqa: E402
from ukf_orientation.core.data.datasets import get_set  # noqa: E402
from ukf_orientation.nodes.player_node import PlayerNode  # noqa: E402
from ukf_orientation.nodes.ukf_node import UkfNode  # noqa: E402

QOS = QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE)


def _messages(data_root: Path, number: int) -> list[Imu]:
    imu = get_set(data_root, number).imu()
    cal = Calibration.from_rest(imu.counts, imu.ts)
    a, g, frozen = cal.apply(imu.counts)
    ac, gc = diagonal_covariance([0.01] * 3), diagonal_covariance([2.5e-5] * 3)
    return [imu_message(seconds_to_nanoseconds(t), "imu_link", a[i], g[i], accel_cov=ac,
                        gyro_cov=gc, gyro_valid=not frozen[i]) for i, t in enumerate(imu.ts)]


def _spin_until(ex, cond, timeout):
    end = time.monotonic() + timeout
    while not cond() and time.monotonic() < end:
        ex.spin_once(timeout_sec=0.05)


def _close(ctx, scope: dict) -> None:
    """Destroy the nodes and the executor of one measurement (so that no stale reader of
    this run stays matched in the next), then shut the context down."""
    for v in list(scope.values()):
        if isinstance(v, rclpy.node.Node):
            v.destroy_node()
    ex = scope.get("ex")
    if ex is not None:
        ex.shutdown()
    rclpy.try_shutdown(context=ctx)


def bench_relay(msgs: list[Imu]) -> float:
    """msgs/s of source → relay → sink (the relay republishes each Imu unchanged)."""
    ctx = rclpy.context.Context()
    rclpy.init(context=ctx)
    try:
        src = rclpy.create_node("bench_source", context=ctx)
        relay = rclpy.create_node("bench_relay", context=ctx)
        sink = rclpy.create_node("bench_sink", context=ctx)
        pub = src.create_publisher(Imu, "bench/in", QOS)
        out = relay.create_publisher(Imu, "bench/out", QOS)
        relay.create_subscription(Imu, "bench/in", out.publish, QOS)
        got = [0]
        sink.create_subscription(Imu, "bench/out", lambda m: got.__setitem__(0, got[0] + 1),
                                 QOS)
        ex = SingleThreadedExecutor(context=ctx)
        for n in (src, relay, sink):
            ex.add_node(n)
        _spin_until(ex, lambda: pub.get_subscription_count() and out.get_subscription_count(),
                    10)
        i = [0]

        def tick():
            if i[0] < len(msgs):
                pub.publish(msgs[i[0]])
                i[0] += 1

        t0 = time.perf_counter()
        src.create_timer(0.0, tick)
        _spin_until(ex, lambda: got[0] >= len(msgs), 120)
        dt = time.perf_counter() - t0
        assert got[0] == len(msgs), (got[0], len(msgs))
        return len(msgs) / dt
    finally:
        _close(ctx, locals())


def bench_pipeline(data_root: Path, number: int, listen_all: bool = False,
                   **extra) -> tuple[float, int, float]:
    """(IMU msgs/s, IMU messages, all player messages/s) of player → ukf → sink; with
    ``listen_all`` the sink also subscribes /clock and ground_truth/orientation (the
    player skips topics nobody listens to)."""
    ctx = rclpy.context.Context()
    rclpy.init(context=ctx)
    try:
        overrides = [Parameter("data_root", value=str(data_root)),
                     Parameter("set", value=number), Parameter("rate", value=0.0)]
        overrides += [Parameter(k, value=v) for k, v in extra.items()]
        player = PlayerNode(context=ctx, parameter_overrides=overrides)
        ukf = UkfNode(context=ctx)
        sink = rclpy.create_node("bench_sink", context=ctx)
        got = [0]
        sink.create_subscription(QuaternionStamped, "orientation",
                                 lambda m: got.__setitem__(0, got[0] + 1), QOS)
        if listen_all:
            sink.create_subscription(Clock, "/clock", lambda m: None, QOS)
            sink.create_subscription(QuaternionStamped, "ground_truth/orientation",
                                     lambda m: None, QOS)
        ex = SingleThreadedExecutor(context=ctx)
        for n in (player, ukf, sink):
            ex.add_node(n)
        _spin_until(ex, lambda: ukf._pub_orientation.get_subscription_count() > 0, 10)
        t0 = None
        n_imu = player.imu_ts.size

        def started():
            return player.counts["imu/data_raw"] > 0
        _spin_until(ex, started, 20)
        t0 = time.perf_counter()
        _spin_until(ex, lambda: got[0] >= n_imu, 120)
        dt = time.perf_counter() - t0
        assert got[0] == n_imu, (got[0], n_imu)
        return n_imu / dt, n_imu, sum(player.counts.values()) / dt
    finally:
        _close(ctx, locals())


def bench_latency(msgs: list[Imu], seconds: float = 10.0) -> tuple[np.ndarray, np.ndarray]:
    """ukf node at 100 Hz: (in-node µs, end-to-end µs) arrays."""
    ctx = rclpy.context.Context()
    rclpy.init(context=ctx)
    try:
        src = rclpy.create_node("bench_source", context=ctx)
        ukf = UkfNode(context=ctx)
        sink = rclpy.create_node("bench_sink", context=ctx)
        pub = src.create_publisher(Imu, "imu/data_raw", QOS)
        inner, e2e, sent = [], [], {}
        callback = ukf._sub.sub.callback      # the rclpy Subscription inside

        def timed(msg):
            t = time.perf_counter_ns()
            callback(msg)
            inner.append(time.perf_counter_ns() - t)
        ukf._sub.sub.callback = timed

        def received(m):
            t = time.perf_counter_ns()
            key = (m.header.stamp.sec, m.header.stamp.nanosec)
            if key in sent:
                e2e.append(t - sent.pop(key))
        sink.create_subscription(QuaternionStamped, "orientation", received, QOS)
        ex = SingleThreadedExecutor(context=ctx)
        for n in (src, ukf, sink):
            ex.add_node(n)
        _spin_until(ex, lambda: pub.get_subscription_count() > 0
                    and ukf._pub_orientation.get_subscription_count() > 0, 10)
        n = min(len(msgs), int(seconds * 100))
        i = [0]

        def tick():
            if i[0] < n:
                m = msgs[i[0]]
                sent[(m.header.stamp.sec, m.header.stamp.nanosec)] = time.perf_counter_ns()
                pub.publish(m)
                i[0] += 1
        src.create_timer(0.01, tick)
        _spin_until(ex, lambda: len(e2e) >= n, seconds + 10)
        skip = 10  # first samples: numba warm-up and DDS start
        return np.array(inner[skip:]) / 1e3, np.array(e2e[skip:]) / 1e3
    finally:
        _close(ctx, locals())


def _lines(proc) -> list:
    """``[(monotonic time, line), ...]`` of a child's output, filled by a thread."""
    import threading

    out: list = []

    def pump():
        for line in proc.stdout:
            out.append((time.monotonic(), line))
    threading.Thread(target=pump, daemon=True).start()
    return out


def _first(lines: list, text: str, t0: float) -> float | None:
    return next((t - t0 for t, line in list(lines) if text in line), None)


def bench_startup(cache: Path, run: int) -> dict:
    """One start of the ukf and of the stitcher console scripts with ``NUMBA_CACHE_DIR``
    ``cache``: seconds to the first orientation, to the kernel in use, SIGINT to exit;
    seconds to the stitcher's start line, and its numba loops in use."""
    import signal
    import subprocess
    import sys

    bin_dir = Path(sys.executable).parent
    env = dict(os.environ, NUMBA_CACHE_DIR=str(cache), PYTHONUNBUFFERED="1")
    ns = f"/startup_{os.getpid()}_{run}"
    ctx = rclpy.context.Context()
    rclpy.init(context=ctx)
    scope: dict = {}
    try:
        feeder = scope["feeder"] = rclpy.create_node("bench_feeder", namespace=ns, context=ctx)
        ex = scope["ex"] = SingleThreadedExecutor(context=ctx)
        ex.add_node(feeder)
        pub = feeder.create_publisher(Imu, "imu/data_raw", QOS)
        got: list = []
        feeder.create_subscription(QuaternionStamped, "orientation", got.append, QOS)
        cov = diagonal_covariance([1e-4] * 3)
        t0 = time.monotonic()
        proc = subprocess.Popen([str(bin_dir / "ukf"), "--ros-args", "-r", f"__ns:={ns}"],
                                env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                                text=True)
        lines = _lines(proc)
        first = ready = None
        i = 0
        while time.monotonic() - t0 < 300.0:
            pub.publish(imu_message(seconds_to_nanoseconds(100.0 + 0.01 * i), "imu_link",
                                    [0.0, 0.0, 9.81], [0.01, 0.0, 0.0], accel_cov=cov,
                                    gyro_cov=cov))
            i += 1
            ex.spin_once(timeout_sec=0.01)
            if first is None and got:
                first = time.monotonic() - t0
            if ready is None:
                ready = _first(lines, "numba kernel ready", t0)
                if ready is None and _first(lines, "; kernel backend", t0) is not None:
                    ready = first        # loaded from the cache: on the kernel from the start
            if first is not None and ready is not None:
                break
        t1 = time.monotonic()
        proc.send_signal(signal.SIGINT)
        proc.wait(60)
        stop = time.monotonic() - t1
        t0 = time.monotonic()
        st = subprocess.Popen([str(bin_dir / "stitcher"), "--ros-args", "-r",
                               f"__ns:={ns}_st", "-p", "output_path:=''"],
                              env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                              text=True)
        st_lines = _lines(st)
        st_up = st_ready = None
        while time.monotonic() - t0 < 120.0 and (st_up is None or st_ready is None):
            time.sleep(0.01)
            st_up = _first(st_lines, "stitching ", t0)
            st_ready = _first(st_lines, "numba loops ready", t0)
            if st_up is not None and st_ready is None and not any(
                    "OpenCV path while" in line for _, line in st_lines):
                st_ready = st_up
        if st.poll() is not None:
            raise SystemExit("the stitcher exited: " + "".join(x for _, x in st_lines))
        st.send_signal(signal.SIGINT)
        st.wait(60)
        return {"first": first, "ready": ready, "stop": stop, "stitcher": st_up,
                "stitcher_ready": st_ready}
    finally:
        _close(ctx, scope)


def startup(repeat: int) -> None:
    import tempfile

    print(f"start-up of the console scripts (ukf fed at 100 Hz from its start), {repeat} "
          f"run(s); cold: a fresh NUMBA_CACHE_DIR, warm: the one the cold start filled")

    def fmt(v):
        return "   -  " if v is None else f"{v:6.2f}"
    for r in range(repeat):
        with tempfile.TemporaryDirectory(prefix="bench_numba_") as cache:
            for kind in ("cold", "warm"):
                f = bench_startup(Path(cache), 2 * r + (kind == "warm"))
                print(f"  {kind}: ukf first orientation {fmt(f['first'])} s, kernel in use "
                      f"{fmt(f['ready'])} s, SIGINT -> exit {fmt(f['stop'])} s; stitcher up "
                      f"{fmt(f['stitcher'])} s, its numba loops in use "
                      f"{fmt(f['stitcher_ready'])} s")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("data_root", nargs="?", type=Path,
                    default=Path(__file__).resolve().parents[2] / "shared" / "data" / "ese650")
    ap.add_argument("--set", type=int, default=1)
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--latency-seconds", type=float, default=20.0)
    ap.add_argument("--sections", default="throughput,latency",
                    help="comma-separated: throughput, latency, startup")
    a = ap.parse_args()
    sections = {x.strip() for x in a.sections.split(",") if x.strip()}
    unknown = sections - {"throughput", "latency", "startup"}
    if unknown:
        ap.error(f"unknown section(s): {', '.join(sorted(unknown))}")
    if "startup" in sections:
        startup(a.repeat)
    if not sections & {"throughput", "latency"}:
        return
    msgs = _messages(a.data_root, a.set)
    # Warm up (numba JIT, type support imports).
    bench_pipeline(a.data_root, a.set, max_samples=300)
    if "throughput" in sections:
        throughput(a, msgs)
    if "latency" in sections:
        latency(a, msgs)


def throughput(a, msgs) -> None:
    print(f"set {a.set}: {len(msgs)} Imu messages, rate 0, one process, "
          f"SingleThreadedExecutor; best of {a.repeat}")
    relay, plain, full, full_all = [], [], [], []
    for _ in range(a.repeat):
        relay.append(bench_relay(msgs))
        plain.append(bench_pipeline(a.data_root, a.set)[0])
        r, _, r_all = bench_pipeline(a.data_root, a.set, listen_all=True)
        full.append(r)
        full_all.append(r_all)
    b = max(relay)
    print(f"  bare relay source→relay→sink:                 {b:7.0f} Imu msgs/s")
    print(f"  player→ukf→sink (defaults):                   {max(plain):7.0f} Imu msgs/s "
          f"= {max(plain) / b:.2f}× relay")
    print(f"  player→ukf→sink, /clock + ground truth heard: {max(full):7.0f} Imu msgs/s "
          f"= {max(full) / b:.2f}× relay  ({max(full_all):.0f} player msgs/s in all)")


def latency(a, msgs) -> None:
    inner, e2e = bench_latency(msgs, a.latency_seconds)
    print(f"ukf node latency at 100 Hz over {inner.size} samples:")
    print(f"  in node (callback entry → outputs published): p50 {np.percentile(inner, 50):6.1f}"
          f" µs  p99 {np.percentile(inner, 99):6.1f} µs  max {inner.max():6.1f} µs")
    print(f"  end to end (source publish → orientation received): p50 "
          f"{np.percentile(e2e, 50):6.1f} µs  p99 {np.percentile(e2e, 99):6.1f} µs  max "
          f"{e2e.max():6.1f} µs")


if __name__ == "__main__":
    main()
