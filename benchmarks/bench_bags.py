"""Bag benchmarks (prints figures; nothing here asserts on timing).

1. Conversion speed: set 1's IMU + Vicon plus a synthetic camera recording (``cam1.mat`` in
   the loaders' layout, H×W×3×K uint8 + 1×K stamps, 240×320 frames at 10 Hz, written into a
   temporary data root) converted to mcap and to sqlite3 with ``ukf-orientation convert``'s
   code; MB/s of bag bytes written, next to a plain file copy of the same bag file in the
   same folder (the disk-speed reference). Loading the .mat files is timed apart.
2. Replay: set 1 through player → ukf at rate 0 in one process (one executor), from the
   ``.mat`` files and from the same data converted to a bag, alternating, same run;
   IMU messages per second (every orientation received by a sink).

Usage: ``.venv/bin/python benchmarks/bench_bags.py [DATA_ROOT] [--frames K] [--repeat R]``.
DDS discovery stays on this machine (ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST).
"""
from __future__ import annotations

import argparse
import os
import shutil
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


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("data_root", nargs="?", type=Path,
                    default=Path(__file__).resolve().parents[1].parent / "shared" / "data"
                    / "ese650")
    ap.add_argument("--frames", type=int, default=400,
                    help="synthetic camera frames (default 400 = 92 MB)")
    ap.add_argument("--repeat", type=int, default=2)
    args = ap.parse_args()
    with tempfile.TemporaryDirectory(prefix="bench_bags_") as tmp:
        bench_convert(args.data_root, Path(tmp), args.frames)
        bench_replay(args.data_root, Path(tmp), args.repeat)


if __name__ == "__main__":
    main()
