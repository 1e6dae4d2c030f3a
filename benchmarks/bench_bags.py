"""Bag benchmarks (prints figures; nothing here asserts on timing).

1. Conversion speed: set 1's IMU + Vicon plus a synthetic camera recording (``cam1.mat`` in
   the loaders' layout, H×W×3×K uint8 + 1×K stamps, 240×320 frames at 10 Hz, written into a
   temporary data root) converted to mcap and to sqlite3 with ``ukf-orientation convert``'s
   code; MB/s of bag bytes written, next to a plain file copy of the same bag file in the
   same folder (the disk-speed reference). Loading the .mat files is timed apart.
2. Replay: set 1 through player → ukf at rate 0 in one process (one executor), from the
   ``.mat`` files and from the same data converted to a bag, alternating, same run;
   IMU messages per second (every orientation received by a sink).
3. ``estimate BAG`` of a one-hour 100 Hz bag (360,000 ``sensor_msgs/Imu`` messages,
   simulated: 600 s of the ``slow`` motion on the ``calibrated`` sensor, tiled six times on
   a continuous 10 ms clock; written into a temporary folder under /tmp by this script):
   the whole ``ukf-orientation estimate BAG -o est.csv`` process (start-up, reading, the
   filter, the CSV; wall clock, numba's cache warm) against what rosbags alone needs to
   deserialise the same messages (``AnyReader`` + ``deserialize``, in this process, after
   its imports), alternating in the same run, as a ratio (issue 28's target: ≤ 1.0×).
   Beside it, in this process: the raw bytes alone (:meth:`BagReader.messages`), the
   bag's arrays (:func:`~ukf_orientation.bags.streams.read_bag`), the filter's batch path
   on them (:func:`~ukf_orientation.commands._common.estimate_stream`) and the CSV.
   No data root needed (``--sections estimate``).

Usage: ``.venv/bin/python benchmarks/bench_bags.py [DATA_ROOT] [--frames K] [--repeat R]
[--sections convert,replay,estimate]``.
DDS discovery stays on this machine (ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST).
"""
from __future__ import annotations

import argparse
import os
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
os.environ["ROS_STATIC_PEERS"] = ""
os.environ.setdefault("ROS_DOMAIN_ID", "65")

import numpy as np  # noqa: E402

from ukf_orientation.commands.convert import convert  # noqa: E402
from ukf_orientation.core.data.datasets import get_set  # noqa: E402
from ukf_orientation.core.data.replay import load_replay  # noqa: E402


def _camera_root(data_root: Path, root: Path, frames: int) -> Path:
    import scipy.io

    for sub, name in (("imu", "imuRaw1.mat"), ("vicon", "viconRot1.mat")):
        (root / sub).mkdir(parents=True)
        (root / sub / name).symlink_to(Path(data_root).resolve() / sub / name)
    (root / "cam").mkdir()
    ts = get_set(data_root, 1).imu().ts
    cam_ts = ts[0] + 1.0 + 0.1 * np.arange(frames)
    cam = np.random.default_rng(0).integers(0, 256, (240, 320, 3, frames), dtype=np.uint8)
    scipy.io.savemat(root / "cam" / "cam1.mat", {"cam": cam, "ts": cam_ts[None, :]})
    return root


def _bag_bytes(path: Path) -> int:
    return sum(f.stat().st_size for f in path.rglob("*") if f.is_file())


def bench_convert(data_root: Path, tmp: Path, frames: int) -> None:
    root = _camera_root(data_root, tmp / "data", frames)
    t0 = time.perf_counter()
    replay = load_replay(data_root=root, set=1)
    t_load = time.perf_counter() - t0
    n = replay.counts()
    print(f"convert: set 1 + {n[2]} synthetic 240x320 rgb8 frames, {n[0]} IMU, {n[1]} Vicon "
          f"(loading the .mat files: {t_load:.2f} s)")
    for storage in ("mcap", "sqlite3"):
        out = tmp / f"bag_{storage}"
        t0 = time.perf_counter()
        convert(replay, out, storage)
        t_conv = time.perf_counter() - t0
        _fsync(out.iterdir())
        t_conv_sync = time.perf_counter() - t0
        size = _bag_bytes(out)
        (f,) = [p for p in out.iterdir() if p.suffix in (".mcap", ".db3")]
        copy = tmp / "copy.bin"
        t0 = time.perf_counter()
        shutil.copyfile(f, copy)
        t_copy = time.perf_counter() - t0
        _fsync([copy])
        t_copy_sync = time.perf_counter() - t0
        copy.unlink()
        mb = size / 1e6
        print(f"  {storage:7s}: {mb:6.1f} MB: convert {mb / t_conv:5.0f} MB/s "
              f"(+fsync {mb / t_conv_sync:5.0f} MB/s); plain copy of the bag file "
              f"{mb / t_copy:5.0f} MB/s (+fsync {mb / t_copy_sync:5.0f} MB/s)")
        shutil.rmtree(out)


def _fsync(paths) -> None:
    for p in paths:
        fd = os.open(p, os.O_RDONLY)
        try:
            os.fsync(fd)
        finally:
            os.close(fd)


def _replay_once(params: dict, timeout: float = 120.0) -> tuple[int, float]:
    import rclpy
    import rclpy.context
    from geometry_msgs.msg import QuaternionStamped
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.parameter import Parameter

    from ukf_orientation.nodes._common import qos_profile
    from ukf_orientation.nodes.player_node import PlayerNode
    from ukf_orientation.nodes.ukf_node import UkfNode

    ctx = rclpy.context.Context()
    rclpy.init(context=ctx)
    ex = SingleThreadedExecutor(context=ctx)
    nodes = []
    try:
        got = [0]
        sink = rclpy.create_node("bench_sink", context=ctx)
        sub = sink.create_subscription(QuaternionStamped, "orientation",
                                       lambda m: got.__setitem__(0, got[0] + 1), qos_profile(0))
        ukf = UkfNode(context=ctx)
        nodes += [sink, ukf]
        for n in nodes:
            ex.add_node(n)
        end = time.monotonic() + 10
        while sub.get_publisher_count() == 0 and time.monotonic() < end:
            ex.spin_once(timeout_sec=0.05)
        player = PlayerNode(context=ctx, parameter_overrides=[
            Parameter(k, value=v) for k, v in dict(rate=0.0, **params).items()])
        nodes.append(player)
        ex.add_node(player)
        ex.spin_until_future_complete(player.finished, timeout_sec=timeout)
        n_imu = player.counts["imu/data_raw"]
        end = time.monotonic() + 10
        while got[0] < n_imu and time.monotonic() < end:
            ex.spin_once(timeout_sec=0.05)
        return got[0], player.wall_time
    finally:
        for n in reversed(nodes):
            n.destroy_node()
        ex.shutdown()
        rclpy.try_shutdown(context=ctx)


def bench_replay(data_root: Path, tmp: Path, repeat: int) -> None:
    bag = tmp / "set1"
    convert(load_replay(data_root=data_root, set=1), bag, "mcap")
    bag_imu = tmp / "set1_imu"
    convert(load_replay(data_root=data_root, set=1, ground_truth=False), bag_imu, "mcap")
    runs = {"mat (imu + vicon)": dict(data_root=str(data_root), set=1),
            "bag (imu + vicon)": dict(bag=str(bag)),
            "bag (imu only)": dict(bag=str(bag_imu))}
    res: dict[str, list[float]] = {k: [] for k in runs}
    for _ in range(repeat):
        for name, params in runs.items():
            n, wall = _replay_once(params)
            res[name].append(n / wall)
    print(f"replay at rate 0, player -> ukf -> sink in one process, set 1 ({n} IMU samples), "
          f"best of {repeat}:")
    for name, v in res.items():
        print(f"  {name:18s}: {max(v):7.0f} IMU msgs/s (runs: "
              + ", ".join(f"{x:.0f}" for x in v) + ")")
    print("  (the .mat player skips Vicon nobody subscribes to; the bag player publishes "
          "every stored message)")


_CLI = Path(sys.executable).with_name("ukf-orientation")
#: The hour bag's clock: 100 Hz from this stamp (ns) on.
_T0_NS = 1_700_000_000 * 10**9


def _hour_bag(path: Path, seconds: int = 3600, rate_hz: int = 100) -> int:
    """A bag of ``seconds * rate_hz`` Imu messages (see the module text); the count."""
    from ukf_orientation.bags import BagWriter, offered_qos
    from ukf_orientation.bags.streams import IMU_TYPE
    from ukf_orientation.conversions import cdr
    from ukf_orientation.core.sim.motions import motion
    from ukf_orientation.core.sim.sensors import sample_imu, sensor

    rec = sample_imu(motion("slow", 600.0, seed=1), sensor("calibrated", float(rate_hz)),
                     seed=1)
    n = seconds * rate_hz
    idx = np.arange(n) % (rec.ts.size - 1)
    ocov = [-1.0] + [0.0] * 8
    gcov = np.diag([1e-5] * 3).ravel().tolist()
    acov = np.diag([1e-3] * 3).ravel().tolist()
    step = 1_000_000_000 // rate_hz
    with BagWriter(path, "mcap") as w:
        conn = w.add_topic("/imu/data_raw", IMU_TYPE, [offered_qos(depth=1000)])
        for k, j in enumerate(idx.tolist()):
            ns = _T0_NS + k * step
            values = [0.0, 0.0, 0.0, 1.0, *ocov, *rec.gyro[j].tolist(), *gcov,
                      *rec.accel[j].tolist(), *acov]
            w.write(conn, ns + 200_000, cdr.imu(cdr.header(ns, "imu_link", 8), values))
    return n


def _rosbags_deserialize(bag: Path) -> tuple[int, float, float]:
    """(messages, wall s, CPU s): every message of ``bag`` deserialised by rosbags'
    AnyReader, in this process."""
    from rosbags.highlevel import AnyReader

    from ukf_orientation.bags import jazzy_typestore

    t0, c0 = time.perf_counter(), time.process_time()
    n = 0
    with AnyReader([bag], default_typestore=jazzy_typestore()) as reader:
        for conn, _, raw in reader.messages():
            reader.deserialize(raw, conn.msgtype)
            n += 1
    return n, time.perf_counter() - t0, time.process_time() - c0


def _estimate_process(bag: Path, csv: Path) -> tuple[float, float]:
    """(wall s, CPU s) of one ``ukf-orientation estimate BAG -o CSV --force`` process."""
    import resource

    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    t0 = time.perf_counter()
    subprocess.run([str(_CLI), "estimate", str(bag), "-o", str(csv), "--force"], check=True,
                   stdout=subprocess.DEVNULL)
    wall = time.perf_counter() - t0
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    return wall, (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)


def _estimate_parts(bag: Path, csv: Path) -> dict[str, float]:
    """Seconds of the parts of ``estimate BAG``, in this process (kernel warm)."""
    from ukf_orientation.bags import open_bag
    from ukf_orientation.bags.streams import read_streams
    from ukf_orientation.commands._common import estimate_stream
    from ukf_orientation.commands.estimate import write_csv
    from ukf_orientation.core.filter.params import FilterParams

    out = {}
    with open_bag(bag) as b:
        t0 = time.perf_counter()
        for _ in b.messages():
            pass
        out["raw bytes by rosbags' iterator"] = time.perf_counter() - t0
        t0 = time.perf_counter()
        b.read_topics(["/imu/data_raw"])
        out["raw bytes chunk by chunk (read_topics)"] = time.perf_counter() - t0
        t0 = time.perf_counter()
        s = read_streams(b, imu="/imu/data_raw").imu
        out["arrays (read + decode, read_streams)"] = time.perf_counter() - t0
    estimate_stream(s.relative_ts[:100], s.accel[:100], s.gyro[:100], s.gyro_valid[:100],
                    FilterParams())                       # the kernel loaded
    t0 = time.perf_counter()
    q, _, _ = estimate_stream(s.relative_ts, s.accel, s.gyro, s.gyro_valid, FilterParams(),
                              accel_valid=s.accel_valid, source="bench")
    out["filter (estimate_stream, kernel loaded)"] = time.perf_counter() - t0
    t0 = time.perf_counter()
    write_csv(csv, q_wxyz=q, ns=s.ns)
    out["CSV (write_csv)"] = time.perf_counter() - t0
    return out


def bench_estimate(tmp: Path, repeat: int) -> None:
    bag, csv, small = tmp / "hour", tmp / "est.csv", tmp / "second"
    t0 = time.perf_counter()
    n = _hour_bag(bag)
    _hour_bag(small, seconds=1)
    size = _bag_bytes(bag) / 1e6
    print(f"estimate BAG: one hour at 100 Hz, {n} sensor_msgs/Imu messages, mcap "
          f"{size:.0f} MB (written in {time.perf_counter() - t0:.1f} s); load average "
          f"{os.getloadavg()[0]:.1f} on {os.cpu_count()} cores")
    t_first = _estimate_process(bag, csv)[0]      # numba's cache filled if it was empty
    ours, theirs, fixed = [], [], []
    for _ in range(repeat):
        fixed.append(_estimate_process(small, csv))
        ours.append(_estimate_process(bag, csv))
        m, wall, cpu = _rosbags_deserialize(bag)
        assert m == n
        theirs.append((wall, cpu))
    ratios = [a[0] / b[0] for a, b in zip(ours, theirs)]
    cpu_ratios = [a[1] / b[1] for a, b in zip(ours, theirs)]

    def runs(v, k=0):
        return ", ".join(f"{x[k]:.2f}" for x in v)

    print(f"  estimate BAG process (start-up, read, filter, CSV): best {min(ours)[0]:.2f} s "
          f"wall (runs: {runs(ours)}; CPU {runs(ours, 1)}; the first run, numba's cache "
          f"warm-up: {t_first:.2f} s)")
    print(f"  rosbags AnyReader + deserialize only:                best "
          f"{min(theirs)[0]:.2f} s wall (runs: {runs(theirs)}; CPU {runs(theirs, 1)})")
    print(f"  ratio estimate / rosbags: best/best {min(ours)[0] / min(theirs)[0]:.2f}x, per "
          f"pair median {statistics.median(ratios):.2f}x (pairs: "
          f"{', '.join(f'{r:.2f}' for r in ratios)}); CPU per pair median "
          f"{statistics.median(cpu_ratios):.2f}x; target <= 1.0x")
    print(f"  start-up alone (estimate of a 100-message bag): best {min(fixed)[0]:.2f} s wall "
          f"(runs: {runs(fixed)})")
    parts = _estimate_parts(bag, csv)
    print("  parts, in this process: " + "; ".join(f"{k} {v:.2f} s" for k, v in parts.items()))


SECTIONS = ("convert", "replay", "estimate")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("data_root", nargs="?", type=Path,
                    default=Path(__file__).resolve().parents[1].parent / "shared" / "data"
                    / "ese650")
    ap.add_argument("--frames", type=int, default=400,
                    help="synthetic camera frames (default 400 = 92 MB)")
    ap.add_argument("--repeat", type=int, default=2)
    ap.add_argument("--sections", default=",".join(SECTIONS),
                    help=f"comma-separated, of {', '.join(SECTIONS)} (default all)")
    args = ap.parse_args()
    sections = args.sections.split(",")
    unknown = sorted(set(sections) - set(SECTIONS))
    if unknown:
        ap.error(f"unknown section(s) {', '.join(unknown)} (of {', '.join(SECTIONS)})")
    with tempfile.TemporaryDirectory(prefix="bench_bags_", dir="/tmp") as tmp:
        if "convert" in sections:
            bench_convert(args.data_root, Path(tmp), args.frames)
        if "replay" in sections:
            bench_replay(args.data_root, Path(tmp), args.repeat)
        if "estimate" in sections:
            bench_estimate(Path(tmp), args.repeat)


if __name__ == "__main__":
    main()
