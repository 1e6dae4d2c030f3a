"""``ukf-orientation convert``: a recorded set as a rosbag2 bag.

``ukf-orientation convert DATA_ROOT --set N -o BAG [--storage mcap|sqlite3]`` writes what
the ``player`` node publishes for that set, built by the same code
(:mod:`ukf_orientation.conversions.replay`): ``imu/data_raw`` (``sensor_msgs/msg/Imu``,
calibrated like the player with the ``ese650`` profile, as ``run`` and the launch file
start it: the board's ``config/ese650_calibration.yaml`` with the gyro bias re-measured
at rest, unless ``--calibration``; frozen-gyro samples with
angular_velocity_covariance[0] = -1),
``camera/image_raw`` (``sensor_msgs/msg/Image`` rgb8, one frame at a time) and
``ground_truth/orientation`` (``geometry_msgs/msg/QuaternionStamped``), with the player's
stamps, frames and covariances. The log time of each message is its stamp; each topic
carries the QoS the player offers; rosbag2 metadata version 9 (ROS 2 Jazzy). The messages
are the bytes the player publishes (CDR padding zero, so converting twice gives the same
bag).
"""
from __future__ import annotations

import argparse
import shutil
import time
from pathlib import Path

from ._common import REST_BIAS_MODES

__all__ = ["add_parser", "run", "convert", "player_qos"]


def add_parser(subparsers) -> argparse.ArgumentParser:
    p = subparsers.add_parser(
        "convert", help="write a recorded set as a rosbag2 bag (mcap or sqlite3)",
        description=__doc__.split("\n\n")[1], formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("data_root", type=Path, help="data root (imu/, vicon/, cam/ folders)")
    p.add_argument("--set", type=int, default=1, metavar="N", help="set number (default 1)")
    p.add_argument("-o", "--output", type=Path, required=True, metavar="BAG",
                   help="the bag to create (a folder; must not exist)")
    p.add_argument("--storage", choices=("mcap", "sqlite3"), default="mcap",
                   help="storage plugin (default mcap, as ROS 2 Jazzy)")
    p.add_argument("--calibration", type=Path, default=None, metavar="FILE|datasheet",
                   help="calibration YAML, like the player's calibration_file (default: the "
                        "ese650 profile's, the board's ese650_calibration.yaml; "
                        "'datasheet': datasheet scales with biases from the initial rest "
                        "period)")
    p.add_argument("--rest-bias", choices=REST_BIAS_MODES, default="gyro",
                   help="with a calibration file: biases re-measured over the initial rest "
                        "period, as in estimate (default gyro; 'none': the file as is)")
    p.add_argument("--start", type=float, default=0.0, metavar="S",
                   help="seconds of the recording to skip (default 0)")
    p.add_argument("--duration", type=float, default=0.0, metavar="S",
                   help="seconds to convert after --start (default 0: to the end)")
    p.add_argument("--max-samples", type=int, default=0, metavar="K",
                   help="at most K IMU samples (default 0: all)")
    p.add_argument("--no-camera", action="store_true", help="leave out the camera frames")
    p.add_argument("--no-ground-truth", action="store_true", help="leave out Vicon")
    p.add_argument("--progress", action=argparse.BooleanOptionalAction, default=None,
                   help="progress bar on stderr (default: when stderr is a terminal)")
    p.set_defaults(func=run)
    return p


def player_qos(depth: int):
    """The QoS the player offers on a topic (RELIABLE, VOLATILE, KEEP_LAST ``depth``)."""
    from ..bags import offered_qos

    return offered_qos(history="keep_last", depth=depth, reliability="reliable",
                       durability="volatile")


def convert(replay, output: Path, storage: str = "mcap", *, progress=None,
            messages=None) -> dict[str, int]:
    """Write ``replay`` (a :class:`~ukf_orientation.core.data.replay.Replay`) to a new bag;
    returns the message count per topic. A bag left unfinished by an error is removed."""
    from ..bags import BagWriter
    from ..conversions.replay import KIND_TOPIC, TOPICS, TYPES, ReplayMessages
    from ..nodes.player_node import PLAYER_PARAMETERS

    depth = int(PLAYER_PARAMETERS["qos_depth"][0])
    image_depth = int(PLAYER_PARAMETERS["image_qos_depth"][0])
    msgs = messages if messages is not None else ReplayMessages(replay)
    present = {k for k, n in replay.counts().items() if n > 0}
    existed = Path(output).exists()
    writer = None
    try:
        writer = BagWriter(output, storage)
        conns = {}
        for kind in sorted(present):
            key = KIND_TOPIC[kind]
            conns[kind] = writer.add_topic(
                "/" + TOPICS[key], TYPES[key],
                [player_qos(image_depth if key == "camera" else depth)])
        ns_list = replay.ns
        for i in range(replay.total):
            kind, data = msgs.event(i)
            writer.write(conns[kind], ns_list[i], data)
            if progress is not None:
                progress.update()
        writer.close()
    except BaseException:
        try:
            if writer is not None:
                writer.close()
        except Exception:  # noqa: BLE001 - the first error is the one to report
            pass
        if not existed:          # (BagWriter refuses an existing path: never someone else's)
            shutil.rmtree(output, ignore_errors=True)
        raise
    return dict(writer.counts)


def run(args: argparse.Namespace) -> int:
    from ..bags import BagError
    from ..core.data.replay import load_replay
    from ._common import CommandError, check_output
    from ._progress import Progress

    if args.max_samples < 0:
        raise CommandError(f"--max-samples must be >= 0, got {args.max_samples}")
    if args.start < 0 or args.duration < 0:
        raise CommandError("--start and --duration must be >= 0")
    if args.output.exists():
        raise BagError(f"{args.output}: exists already (a bag is never overwritten)")
    from ..core.filter.profiles import MAT_PROFILE
    from ._common import calibration_path

    # The player's calibration under the ese650 profile (run, the launch file), unless
    # --calibration: a file, a bare name of the package's config folders, or datasheet.
    cal_path = calibration_path(args, MAT_PROFILE)
    check_output(args.output, "bag", reads=[args.data_root, cal_path])
    replay = load_replay(data_root=args.data_root, set=args.set,
                         calibration_file=cal_path or "",
                         rest_bias=args.rest_bias,
                         camera=not args.no_camera, ground_truth=not args.no_ground_truth,
                         start=args.start, duration=args.duration,
                         max_samples=args.max_samples, who="convert")
    bar = Progress(replay.total, f"converting set {args.set}", enabled=args.progress)
    t0 = time.perf_counter()
    try:
        counts = convert(replay, args.output, args.storage, progress=bar)
    finally:
        bar.close()
    wall = time.perf_counter() - t0
    size = sum(f.stat().st_size for f in args.output.rglob("*") if f.is_file())
    print(f"wrote {args.output} ({args.storage}, {size / 1e6:.1f} MB in {wall:.1f} s): "
          + ", ".join(f"{k} {v}" for k, v in counts.items()))
    return 0
