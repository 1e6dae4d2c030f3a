"""``ukf-orientation run``: the whole pipeline on one recorded set.

``ukf-orientation run DATA_ROOT --set N [--rate R] --out DIR [--processes]`` starts the
``player``, ``ukf`` (and, when the set has camera frames and the stitcher is installed,
``stitcher``) nodes and records the ``orientation`` topic into ``DIR/orientation.csv``
(columns ``stamp,qx,qy,qz,qw``, as ``estimate`` writes them); the stitcher writes
``DIR/panorama.png``. It exits when the player has replayed the set and every estimate is
recorded.

By default everything runs in this process on one ``SingleThreadedExecutor`` (at rate 0
the player then alternates with the filter and nothing queues up). ``--processes`` starts
the console scripts as separate processes that talk over DDS (discovery limited to this
machine); only the recorder stays in this process.

Every camera frame the player published must be stitched (at rate 0 the player waits for
the stitcher as for the filter); a run that lost frames says how many and exits 1 unless
``--allow-frame-loss``.

``--record BAG`` also records the pipeline's outputs (``orientation``, ``imu/data``, and
with ``--record-panorama`` the stitcher's ``panorama``) into a rosbag2 bag with the
``recorder`` node (in this process).
"""
from __future__ import annotations

import argparse
import os
import re
import signal
import subprocess
import sys
import time
from pathlib import Path

from ._common import REST_BIAS_MODES

__all__ = ["add_parser", "run"]


def add_parser(subparsers) -> argparse.ArgumentParser:
    p = subparsers.add_parser(
        "run", help="replay a set through the ROS 2 nodes and record the orientation",
        description=__doc__.split("\n\n")[1], formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("data_root", type=Path, help="data root (imu/, vicon/, cam/ folders)")
    p.add_argument("--set", type=int, default=1, metavar="N", help="set number (default 1)")
    p.add_argument("--rate", type=float, default=0.0, metavar="R",
                   help="replay speed: 1 real time, 0 as fast as the nodes take it (default)")
    p.add_argument("--out", type=Path, required=True, metavar="DIR",
                   help="output folder for orientation.csv (and panorama.png)")
    p.add_argument("--no-camera", action="store_true",
                   help="the ukf does not fuse the stitcher's registrations (use_camera "
                        "false): the IMU alone, the panorama still stitched")
    p.add_argument("--processes", action="store_true",
                   help="run the nodes as separate processes over DDS instead of one executor")
    p.add_argument("--max-samples", type=int, default=0, metavar="K",
                   help="replay only the first K IMU samples (default: all)")
    p.add_argument("--profile", default=None, metavar="NAME|FILE",
                   help="sensor profile (a ROS 2 parameters file) given to the nodes before "
                        "--params-file; default 'ese650' (the data root holds ESE650 .mat "
                        "recordings); 'none' for the generic defaults")
    p.add_argument("--calibration", type=Path, default=None, metavar="FILE|datasheet",
                   help="calibration YAML for the player (calibration_file) and the ukf node "
                        "(its gyro_scale_std), as in estimate; default: the one the profile "
                        "names (the ese650 profile's: the board's ese650_calibration.yaml); "
                        "'datasheet': datasheet scales with biases from the initial rest "
                        "period (also what --profile none gives)")
    p.add_argument("--rest-bias", choices=REST_BIAS_MODES, default=None,
                   help="with a calibration file (the profile's or --calibration): biases "
                        "re-measured over the initial rest period (the player's rest_bias), "
                        "as in estimate (default: the player's, gyro)")
    p.add_argument("--params-file", type=Path, default=None, metavar="YAML",
                   help="ROS 2 parameters file for the nodes (e.g. config/ukf.yaml)")
    p.add_argument("--timeout", type=float, default=3600.0, metavar="S",
                   help="give up after S seconds (default 3600)")
    p.add_argument("--record", type=Path, default=None, metavar="BAG",
                   help="also record orientation and imu/data into this new rosbag2 bag")
    p.add_argument("--record-panorama", action="store_true",
                   help="with --record: record the stitcher's panorama topic too")
    p.add_argument("--record-storage", choices=("mcap", "sqlite3"), default="mcap",
                   help="storage of the --record bag (default mcap)")
    p.add_argument("--allow-frame-loss", action="store_true",
                   help="exit 0 even when camera frames the player published were not "
                        "stitched (the loss is still reported); without it such a run "
                        "fails, saying how many")
    from ._common import add_force_arg

    add_force_arg(p)
    p.set_defaults(func=run)
    return p


def _error(text: str) -> int:
    print(f"ukf-orientation run: error: {text}", file=sys.stderr)
    return 1


def run(args: argparse.Namespace) -> int:
    from ..core.data.datasets import get_set
    from ._common import CommandError

    # A user's mistake raises CommandError (one line, exit 2, like every subcommand);
    # a failure while running returns 1 through _error.
    if not (0.0 <= args.rate <= 1000.0):     # also NaN
        raise CommandError(f"--rate must be in [0, 1000], got {args.rate:g}")
    if not (args.timeout > 0.0):
        raise CommandError(f"--timeout must be > 0 s, got {args.timeout:g}")
    if args.max_samples < 0:
        raise CommandError(f"--max-samples must be >= 0, got {args.max_samples}")
    if args.params_file is not None and not args.params_file.is_file():
        raise CommandError(f"{args.params_file}: no such parameters file")
    args.params_files = _params_files(args)
    args.calibration_read = _check_calibration(args)
    if args.record_panorama and args.record is None:
        raise CommandError("--record-panorama needs --record BAG")
    if args.record is not None and args.record.exists():
        raise CommandError(f"{args.record}: exists already (a bag is never overwritten)")
    dataset = get_set(args.data_root, args.set)
    # (width, height) of the set's frames, or None: the stitcher expects that size (its
    # default, 320x240, would count and skip every frame of another size).
    with_camera = (_camera_size(dataset.cam_path)
                   if dataset.has_camera and _stitcher_class() is not None else None)
    _check_outputs(args, with_camera)
    try:
        args.out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise CommandError(
            f"{args.out}: cannot create the output folder ({exc.strerror})") from None
    os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"   # hard rule, also for children
    # The kernels compiled here first, as `estimate` does (once after an install, from
    # numba's disk cache after that), so that the ukf node filters on the kernel from the
    # first sample and the CSV equals `estimate`'s bit for bit: on its own the node would
    # start on the numpy reference (equal to 1e-9) while a child process compiles them.
    _warm_kernels(with_camera is not None)
    if args.processes:
        n_imu = len(dataset.imu().ts)
        if args.max_samples:
            n_imu = min(n_imu, args.max_samples)
        return _run_processes(args, dataset.root.resolve(), with_camera, n_imu)
    return _run_in_process(args, dataset.root.resolve(), with_camera)


def _outputs(args, with_camera) -> list:
    """What the run writes: ``orientation.csv``, ``panorama.png`` (with a camera), the
    ``--record`` bag."""
    from ._common import output

    return [output(args.out / "orientation.csv", "orientation CSV", "orientations"),
            output(_panorama_png(args.out), "panorama PNG", "panorama") if with_camera
            else None,
            output(args.record, "bag", None)]


def _check_outputs(args, with_camera) -> None:
    """The output policy for the run's files before any node starts (the folder ``--out``
    may not exist yet: then only the inputs are checked)."""
    from ..core.outputs import refuse_inputs
    from ._common import check_outputs

    reads = [args.data_root, args.calibration_read, *args.params_files]   # the profile too
    outputs = [o for o in _outputs(args, with_camera) if o is not None]
    if args.out.exists() and not args.out.is_dir():
        from ._common import CommandError

        raise CommandError(f"{args.out}: is a file, expected a folder for the outputs")
    if args.out.is_dir():
        check_outputs(args, outputs, reads)
    else:
        for o in outputs:
            refuse_inputs(o.path, o.what, [Path(r) for r in reads if r is not None])


def _panorama_png(out: Path) -> Path:
    return out / "panorama.png"


def _file_id(path: Path):
    """``(inode, mtime ns)`` of ``path``, or None: whether a file there was written since."""
    try:
        st = path.stat()
    except OSError:
        return None
    return (st.st_ino, st.st_mtime_ns)


def _warm_kernels(camera: bool) -> None:
    """The filter's (and with ``camera`` the panorama's) numba kernels, compiled in this
    process or loaded from numba's disk cache, which the node processes then load."""
    from ..core.filter.ukf import OrientationUKF

    OrientationUKF().warm_up()
    if camera:
        from ..core.panorama.projection import Panorama, PinholeCamera

        Panorama(PinholeCamera.from_fov(32, 24, 60.0), 64, 32).warm_up()


def _check_calibration(args) -> Path | None:
    """The calibration the nodes will read, checked before any node starts (a missing or
    bad file: one line): ``--calibration`` (a file, a bare name of the package's config
    folders, or ``datasheet``), which then goes to both nodes as an absolute path or
    ``datasheet`` (``args.calibration``), else the ones the profile names (its player's
    and its ukf node's ``calibration_file``). Returns the player's file (None: the
    datasheet), an input of the run."""
    from ..core.data.calibration import CalibrationError
    from ..core.data.calibration_files import DATASHEET, load_named_calibration
    from ..core.filter.profiles import MAT_PROFILE, profile_calibration
    from ._common import calibration_path, chosen_calibration

    profile = args.profile if args.profile is not None else MAT_PROFILE
    chosen_calibration(args, profile)
    path = calibration_path(args, profile)
    if args.calibration is not None:
        args.calibration = path.resolve() if path is not None else DATASHEET
        return path
    name = profile_calibration(profile, "ukf")
    try:
        load_named_calibration(name)
    except CalibrationError as exc:
        raise CalibrationError(f"the {profile} profile's ukf calibration_file {name!r}: "
                               f"{exc}") from None
    return path


def _params_files(args) -> list[Path]:
    """The profile (checked: it must load as filter parameters), then ``--params-file``."""
    from ..core.filter.profiles import MAT_PROFILE, NO_PROFILE, find_profile, profile_params

    name = args.profile if args.profile is not None else MAT_PROFILE
    files = []
    if name != NO_PROFILE:
        path = find_profile(name)
        profile_params(path)
        check_parameters_file(path)
        files.append(path)
    if args.params_file is not None:
        check_parameters_file(args.params_file)
        files.append(args.params_file)
    return files


def check_parameters_file(path: Path) -> None:
    """A ROS 2 parameters file that rcl would refuse with a traceback — not YAML, not
    ``node: {ros__parameters: {...}}`` — or that holds a value a node of the run would
    refuse (the type rcl declares, the range; the ukf node's, the player's and the
    recorders' parameters, :func:`~ukf_orientation.core.parameter_files.check_section`)
    fails here with one line naming the file, the section and the key."""
    from dataclasses import fields

    import yaml

    from ..core.filter.params import FilterParamError, FilterParams
    from ..core.parameter_files import ParameterFileError, check_section
    from ..core.yaml_numbers import safe_load
    from ._common import CommandError

    try:
        data = safe_load(path.read_text())
    except (OSError, UnicodeDecodeError, yaml.YAMLError) as exc:
        first = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
        raise CommandError(f"{path}: not a readable YAML parameters file ({first})") from None
    if not isinstance(data, dict) or not data:
        raise CommandError(f"{path}: a parameters file is a mapping 'NODE: ros__parameters: "
                           f"{{...}}'")
    for node, section in data.items():
        params = section.get("ros__parameters") if isinstance(section, dict) else None
        if not isinstance(params, dict):
            raise CommandError(f"{path}: section {node!r} must hold 'ros__parameters:' with a "
                               f"mapping of parameters")
        for table in _parameter_tables(str(node).lstrip("/")):
            try:
                check_section(path, str(node), params, table)
            except ParameterFileError as exc:
                raise CommandError(str(exc)) from None
        if str(node).lstrip("/") in ("ukf", "**"):
            known = {f.name for f in fields(FilterParams)}
            try:
                FilterParams(**{k: v for k, v in params.items() if k in known})
            except (FilterParamError, TypeError) as exc:
                raise CommandError(f"{path}: {node}: {exc}") from None


def _parameter_tables(node: str) -> list[dict]:
    """The parameter tables (name → (default, description, range, ...)) of the run's
    node called ``node`` (``**``: every one of them)."""
    from ..core.filter.params import PARAMETER_SPECS
    from ..nodes.orientation_recorder_node import ORIENTATION_RECORDER_PARAMETERS
    from ..nodes.parameter_tables import NODE_PARAMETERS, PLAYER_PARAMETERS, STITCHER_PARAMETERS
    from ..nodes.recorder_node import RECORDER_PARAMETERS

    ukf = dict(NODE_PARAMETERS)
    ukf.update({k: (d, text, (lo, hi)) for k, (d, lo, hi, _, text) in PARAMETER_SPECS.items()})
    tables = {"ukf": ukf, "player": PLAYER_PARAMETERS, "recorder": RECORDER_PARAMETERS,
              "orientation_recorder": ORIENTATION_RECORDER_PARAMETERS,
              "stitcher": STITCHER_PARAMETERS}
    return list(tables.values()) if node == "**" else (
        [tables[node]] if node in tables else [])


def _camera_size(path: Path) -> tuple[int, int]:
    """``(width, height)`` of the frames in ``camN.mat`` (``cam`` H×W×3×K), read from the
    file's directory without loading the frames; a malformed file is the loader's error."""
    import scipy.io

    from ..core.data.datasets import load_camera

    try:
        shapes = {name: shape for name, shape, _ in scipy.io.whosmat(str(path))}
    except Exception:  # noqa: BLE001 - let the loader say what is wrong
        shapes = {}
    shape = shapes.get("cam")
    if shape is None or len(shape) not in (3, 4):
        frames = load_camera(path).frames          # raises DatasetError with the reason
        return int(frames.shape[2]), int(frames.shape[1])
    return int(shape[1]), int(shape[0])


def _stitcher_class():
    try:
        from ..nodes.stitcher_node import StitcherNode
    except ImportError:
        return None
    return StitcherNode


def _ukf_parameters(args) -> dict:
    cal = getattr(args, "calibration", None)
    p = {"calibration_file": str(cal)} if cal is not None else {}
    if getattr(args, "no_camera", False):
        p["use_camera"] = False
    return p


def _player_parameters(args, root: Path, with_camera: tuple[int, int] | None = None) -> dict:
    p = {"data_root": str(root), "set": int(args.set), "rate": float(args.rate),
         "max_samples": int(args.max_samples), "wait_for_subscribers": 1}
    if getattr(args, "calibration", None) is not None:
        p["calibration_file"] = str(args.calibration)
    if getattr(args, "rest_bias", None) is not None:
        p["rest_bias"] = args.rest_bias
    if with_camera:      # the stitcher must hear the first frames too
        p["wait_topics"] = ["camera/image_raw"]
    return p


_RECORD_TYPES = {"orientation": "geometry_msgs/msg/QuaternionStamped",
                 "imu/data": "sensor_msgs/msg/Imu", "panorama": "sensor_msgs/msg/Image",
                 "camera/orientation": "geometry_msgs/msg/QuaternionStamped",
                 "camera/registration": "geometry_msgs/msg/PoseWithCovarianceStamped",
                 "camera/map": "geometry_msgs/msg/QuaternionStamped"}

#: What ``--record`` adds with a camera: the stitcher's orientations (the camera alone)
#: and its registrations (what the filter fuses).
_CAMERA_TOPICS = ["camera/orientation", "camera/registration"]


def _bag_recorder(args, ctx, with_camera=None):
    """The ``recorder`` node for ``--record`` (None without it)."""
    if args.record is None:
        return None
    from rclpy.parameter import Parameter

    from ..nodes.recorder_node import BagRecorder

    topics = (["orientation", "imu/data"] + (_CAMERA_TOPICS if with_camera else [])
              + (["panorama"] if args.record_panorama else []))
    return BagRecorder(context=ctx, parameter_overrides=[
        Parameter("topics", value=topics),
        Parameter("types", value=[_RECORD_TYPES[t] for t in topics]),
        Parameter("output", value=str(args.record)),
        Parameter("storage", value=args.record_storage)])


def _bag_done(bag, n: int) -> bool:
    return bag is None or (bag.counts["/orientation"] >= n and bag.counts["/imu/data"] >= n)


def _report(out: Path, recorder, with_camera: tuple[int, int] | None, bag=None,
            frames: str | None = None, png_before=None) -> None:
    """The run's summary; ``frames``: the stitcher's account of the camera frames
    (``stitched X of Y frames ...; not stitched: {...}``), when known; ``png_before``:
    :func:`_file_id` of ``panorama.png`` before the run (a file left by an earlier run is
    not this run's panorama). The frames lost are :func:`_frames_lost`'s."""
    print(f"wrote {recorder.count} orientations to {recorder.path}")
    if bag is not None:
        print(f"recorded {bag.received} messages into {bag.path} ("
              + ", ".join(f"{t} {n}" for t, n in bag.counts.items()) + ")")
    png = _panorama_png(out)
    if with_camera:
        now = _file_id(png)
        text = (f"panorama: {png}" if now is not None and now != png_before
                else "no panorama written")
        print(text + (f" ({frames})" if frames else ""))


def _finish_csv(args, recorder) -> str | None:
    """``orientation.csv`` gets its name, the output policy checked again at write time
    (a file that appeared there during the run is kept, the recording left under its
    partial name); what went wrong, if anything."""
    problem = recorder.finish(force=bool(args.force))
    if problem is None:
        return None
    return (f"orientation.csv not written: {problem} (the {recorder.count} orientations "
            f"are in {recorder.partial_path})")


def _frames_lost(args, published: int | None, counters: dict | None) -> int:
    """After :func:`_report`: the frames the player published against those stitched
    (:class:`~._frames.FrameAccount`), one line; 0, or 1 (an error line saying how many
    were lost, or that they could not be counted) unless ``--allow-frame-loss`` (a
    warning line then)."""
    from ._frames import FrameAccount

    if published is None or counters is None:
        problem = ("could not count the camera frames: no summary line from the "
                   + ("player" if published is None else "stitcher"))
    else:
        account = FrameAccount(published, counters)
        print(account.line())
        if not account.lost:
            return 0
        problem = account.loss()
    if args.allow_frame_loss:
        print(f"ukf-orientation run: warning: {problem} (accepted: --allow-frame-loss)",
              file=sys.stderr)
        return 0
    return _error(f"{problem} (--allow-frame-loss accepts that)")


def _name_panorama(stitcher, png: Path) -> str | None:
    """The run completed: the in-process stitcher gets ``output_path`` (it had none, so
    that an interrupted run leaves no panorama that looks finished) and writes it when
    destroyed, logging that name. What went wrong, if anything."""
    from rclpy.parameter import Parameter

    result = stitcher.set_parameters([Parameter("output_path", value=str(png.resolve()))])[0]
    return None if result.successful else result.reason


# ---- one process, one executor -----------------------------------------------------------
def _consumer_nodes(args, ctx, with_camera: tuple[int, int] | None, nodes: list):
    """The recorder, ukf, optional bag recorder and (with a camera) stitcher on ``ctx``,
    each appended to ``nodes`` as it is made (so that a failure destroys those made)."""
    from rclpy.parameter import Parameter

    from ..nodes.orientation_recorder_node import OrientationRecorder
    from ..nodes.ukf_node import UkfNode

    recorder = OrientationRecorder(args.out / "orientation.csv", context=ctx)
    nodes.append(recorder)
    ukf = UkfNode(context=ctx, parameter_overrides=[
        Parameter(k, value=v) for k, v in _ukf_parameters(args).items()])
    nodes.append(ukf)
    bag = _bag_recorder(args, ctx, with_camera)
    if bag is not None:
        nodes.append(bag)
    stitcher = None
    if with_camera:
        # No output_path until the run has completed (_name_panorama).
        stitcher = _stitcher_class()(context=ctx, parameter_overrides=[
            Parameter("output_path", value=""),
            Parameter("overwrite", value=bool(args.force)),
            Parameter("image_width", value=with_camera[0]),
            Parameter("image_height", value=with_camera[1])])
        nodes.append(stitcher)
    return recorder, ukf, bag, stitcher


def _drain_in_process(args, executor, n_imu: int, recorder, ukf, bag, stitcher,
                      deadline: float) -> bool:
    """After the player: until every sample's estimate is recorded (False if not in
    time); the last frames stitched, and with a recorded panorama the final one."""
    from ..nodes._common import spin_until

    ok = spin_until(
        executor, lambda: ukf.received >= n_imu and recorder.count >= ukf.published
        and _bag_done(bag, ukf.published),
        max(1.0, min(30.0, deadline - time.monotonic())))
    for _ in range(10):      # let the last frames reach the stitcher
        executor.spin_once(timeout_sec=0.01)
    if bag is not None and args.record_panorama and stitcher is not None:
        n_pan = bag.counts["/panorama"]
        if stitcher.publish_panorama():      # the final one, whatever publish_rate says
            spin_until(executor, lambda: bag.counts["/panorama"] > n_pan, 5.0)
    return ok


def _run_in_process(args, root: Path, with_camera: tuple[int, int] | None) -> int:
    import rclpy
    import rclpy.context
    from rclpy.exceptions import ParameterException
    from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
    from rclpy.parameter import Parameter

    from ..core.errors import UkfOrientationError
    from ..nodes._common import spin_until as _spin_until
    from ..nodes.player_node import PlayerNode
    from ._common import CommandError

    ros_args = ["--ros-args"] + [a for f in args.params_files for a in ("--params-file", str(f))]
    ctx = rclpy.context.Context()
    try:
        rclpy.init(args=["ukf-orientation", *ros_args], context=ctx)
    except Exception as exc:  # noqa: BLE001 - rcl refused the parameters files (RCLError)
        from ..nodes._common import parameter_error_text

        raise CommandError(parameter_error_text(exc)) from None
    nodes = []
    executor = SingleThreadedExecutor(context=ctx)
    deadline = time.monotonic() + args.timeout
    try:
        recorder, ukf, bag, stitcher = _consumer_nodes(args, ctx, with_camera, nodes)
        for n in nodes:
            executor.add_node(n)
        if not _spin_until(executor, lambda: recorder.sub.get_publisher_count() > 0
                           and (bag is None or bag.matched()), 10.0):
            return _error("the recorder did not match the ukf node's publisher")
        player = PlayerNode(context=ctx, parameter_overrides=[
            Parameter(k, value=v) for k, v in _player_parameters(args, root, with_camera).items()])
        nodes.append(player)
        executor.add_node(player)
        executor.spin_until_future_complete(player.finished, max(0.0, deadline - time.monotonic()))
        if not player.finished.done():
            return _error(f"timed out after {args.timeout:g} s")
        n_imu = player.counts["imu/data_raw"]
        ok = _drain_in_process(args, executor, n_imu, recorder, ukf, bag, stitcher, deadline)
        for n in nodes:
            n.get_logger().info(n.summary())
        if not ok:
            return _error(f"only {recorder.count} of {n_imu} orientations arrived (what "
                          f"arrived is in {recorder.partial_path})")
        problem = _finish_csv(args, recorder)
        if problem:
            return _error(problem)
        png_before = _file_id(_panorama_png(args.out))
        problem = _name_panorama(stitcher, _panorama_png(args.out)) if stitcher else None
        while nodes:                # the stitcher writes its PNG when destroyed
            nodes.pop().destroy_node()
        if bag is not None:
            bag.close()
        if problem:
            return _error(f"the panorama was not written: {problem}")
        _report(args.out, recorder, with_camera, bag,
                stitcher.summary() if with_camera else None, png_before)
        if not with_camera:
            return 0
        return _frames_lost(args, player.counts.get("camera/image_raw", 0),
                            stitcher.counters)
    except (UkfOrientationError, ParameterException) as exc:   # a bad file or parameter
        raise CommandError(" ".join(str(exc).split())) from None
    except (KeyboardInterrupt, ExternalShutdownException):
        return 130
    finally:
        for n in reversed(nodes):
            n.destroy_node()        # the stitcher writes its PNG here
        executor.shutdown()
        rclpy.try_shutdown(context=ctx)


# ---- separate processes over DDS -------------------------------------------------------
_MODULES = {"player": "player_node", "ukf": "ukf_node", "stitcher": "stitcher_node"}


def _command(name: str) -> list[str]:
    """The console script next to this interpreter (a venv's bin/), else ``python -m``."""
    script = Path(sys.executable).parent / name
    if script.is_file() and os.access(script, os.X_OK):
        return [str(script)]
    return [sys.executable, "-m", f"ukf_orientation.nodes.{_MODULES[name]}"]


def _ros_args(params: dict, params_files: list[Path]) -> list[str]:
    out = ["--ros-args"]
    for f in params_files:
        out += ["--params-file", str(f)]
    for k, v in params.items():
        if isinstance(v, str):
            v = "'" + v.replace("'", "''") + "'"     # a YAML string, whatever it looks like
        elif isinstance(v, bool):
            v = "true" if v else "false"
        out += ["-p", f"{k}:={v!r}" if isinstance(v, float) else f"{k}:={v}"]
    return out


#: The stitcher's summary line (stitcher_node.StitcherNode.summary).
_STITCHED = re.compile(r"(stitched \d+ of \d+ frames.*)$")
#: The player's summary line (player_node.PlayerNode.summary).
_PLAYED = re.compile(r"(player summary: .*)$")


def _forward(stream, pattern: "re.Pattern", name: str) -> dict:
    """Copy a child's stderr to ours line by line (a thread) and keep the last line
    matching ``pattern`` (``result["line"]``: its first group)."""
    import threading

    result: dict = {}

    def pump() -> None:
        for line in stream:
            sys.stderr.write(line)
            m = pattern.search(line.rstrip("\n"))
            if m:
                result["line"] = m.group(1)
        stream.close()

    result["thread"] = threading.Thread(target=pump, daemon=True, name=f"{name}-stderr")
    result["thread"].start()
    return result


class _Terminated(Exception):
    """SIGTERM arrived (see :func:`_terminate`)."""


def _terminate(signum, frame) -> None:
    raise _Terminated()


def _die_with_parent() -> None:
    """In a node process (``preexec_fn``): get SIGTERM when ``run`` dies, even by SIGKILL
    (Linux ``prctl(PR_SET_PDEATHSIG)``; elsewhere nothing)."""
    try:
        import ctypes

        ctypes.CDLL("libc.so.6", use_errno=True).prctl(1, signal.SIGTERM)   # PR_SET_PDEATHSIG
    except (OSError, AttributeError):
        pass


def _stop(proc: subprocess.Popen, timeout: float = 10.0) -> int:
    if proc.poll() is None:
        proc.send_signal(signal.SIGINT)
        try:
            proc.wait(timeout)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()
    return proc.returncode


class _ProcessRun:
    """The node processes of one ``run --processes`` and this process's recorders (the
    orientation CSV, the optional bag) on their own context, in the order the run takes:
    consumers up, player, drain, stop, check."""

    def __init__(self, args, root: Path, with_camera: tuple[int, int] | None, ctx,
                 executor, recorder, bag):
        from ..nodes._common import use_packaged_dds_profile

        self.args, self.root, self.with_camera = args, root, with_camera
        self.ctx, self.executor, self.recorder, self.bag = ctx, executor, recorder, bag
        self.procs: dict[str, subprocess.Popen] = {}
        self.stitched: dict = {}
        self.played: dict = {}
        # (the summary lines counted, the player's and the stitcher's, are read on stderr)
        self.env = dict(os.environ, ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST",
                        PYTHONUNBUFFERED="1", RCUTILS_LOGGING_USE_STDOUT="0")
        use_packaged_dds_profile(self.env)   # the player's rate-0 pacing: prompt acks

    def spin_until(self, condition, timeout: float) -> bool:
        from ..nodes._common import spin_until

        return spin_until(self.executor, condition, timeout)

    def start_consumers(self) -> None:
        """The ukf (and, with a camera, the stitcher) processes."""
        args = self.args
        self.procs["ukf"] = subprocess.Popen(
            _command("ukf") + _ros_args(_ukf_parameters(args), args.params_files),
            env=self.env, preexec_fn=_die_with_parent)
        if self.with_camera:
            # No output_path until the run has completed (name_panorama): an interrupted
            # run leaves no panorama that looks finished.
            stitcher = {"output_path": "", "overwrite": bool(args.force),
                        "image_width": self.with_camera[0],
                        "image_height": self.with_camera[1]}
            self.procs["stitcher"] = proc = subprocess.Popen(
                _command("stitcher") + _ros_args(stitcher, args.params_files), env=self.env,
                preexec_fn=_die_with_parent, stderr=subprocess.PIPE, text=True)
            self.stitched = _forward(proc.stderr, _STITCHED, "stitcher")

    def wait_ready(self) -> str | None:
        """Until the consumers subscribe and publish to the recorders; else what failed."""
        rec, bag, cam = self.recorder, self.bag, self.with_camera

        def ready() -> bool:
            return (rec.sub.get_publisher_count() > 0 and (bag is None or bag.matched())
                    and rec.count_subscribers("/imu/data_raw") > 0
                    and (not cam or rec.count_subscribers("/camera/image_raw") > 0))
        if not self.spin_until(lambda: ready() or any(p.poll() is not None
                                                      for p in self.procs.values()), 60.0):
            return "the ukf/stitcher processes did not come up within 60 s"
        for name, p in self.procs.items():
            if p.poll() is not None:
                return f"the {name} process exited early (code {p.returncode})"
        return None

    def play(self, deadline: float) -> str | None:
        """The player process, to its end; else what failed."""
        args = self.args
        self.procs["player"] = player = subprocess.Popen(
            _command("player") + _ros_args(_player_parameters(args, self.root, self.with_camera),
                                           args.params_files),
            env=self.env, preexec_fn=_die_with_parent, stderr=subprocess.PIPE, text=True)
        self.played = _forward(player.stderr, _PLAYED, "player")
        if not self.spin_until(lambda: player.poll() is not None,
                               max(0.0, deadline - time.monotonic())):
            return f"timed out after {args.timeout:g} s"
        if player.returncode != 0:
            return f"the player exited with code {player.returncode}"
        return None

    def drain(self) -> None:
        """The player waited for its messages to be acknowledged; the filter drains its
        queue: done once no estimate has arrived for a second."""
        rec, bag = self.recorder, self.bag
        last = [-1, time.monotonic()]

        def seen() -> int:
            return rec.count + (0 if bag is None else bag.received)

        def quiet() -> bool:
            if seen() != last[0]:
                last[:] = [seen(), time.monotonic()]
            return time.monotonic() - last[1] > 1.0
        self.spin_until(quiet, 60.0)
        if bag is not None and self.args.record_panorama and self.with_camera:
            # The stitcher process publishes a changed panorama once a second (its
            # publish_rate): wait for the one after the last frame.
            end = time.monotonic() + 1.5
            self.spin_until(lambda: time.monotonic() > end, 3.0)

    def name_panorama(self, n_imu: int) -> str | None:
        """Every estimate came back: tell the stitcher process where the panorama goes
        (its ``output_path``, through its parameter service), so that it writes
        ``panorama.png`` when stopped and logs that name. What went wrong, if anything."""
        if "stitcher" not in self.procs or self.recorder.count != n_imu:
            return None
        from rcl_interfaces.srv import SetParameters
        from rclpy.parameter import Parameter

        client = self.recorder.create_client(SetParameters, "/stitcher/set_parameters")
        try:
            if not self.spin_until(client.service_is_ready, 10.0):
                return "the stitcher's parameter service did not answer within 10 s"
            request = SetParameters.Request(parameters=[Parameter(
                "output_path", value=str(_panorama_png(self.args.out).resolve())
            ).to_parameter_msg()])
            future = client.call_async(request)
            self.executor.spin_until_future_complete(future, timeout_sec=10.0)
            if not future.done() or future.result() is None:
                return "the stitcher did not take its output_path within 10 s"
            result = future.result().results[0]
            return None if result.successful else result.reason
        finally:
            self.recorder.destroy_client(client)

    def stop(self, n_imu: int) -> str | None:
        """Stop the consumers, close the recorders; what went wrong, if anything (a node
        that failed, an orientation missing for any of the ``n_imu`` samples sent)."""
        rec, bag = self.recorder, self.bag
        rec.get_logger().info(rec.summary())
        rec.close()
        codes = {name: _stop(p) for name, p in self.procs.items() if name != "player"}
        if bag is not None:
            for _ in range(20):         # the panorama the stitcher publishes when stopped
                self.executor.spin_once(timeout_sec=0.01)
            bag.close()
        bad = {k: c for k, c in codes.items() if c not in (0, -signal.SIGINT)}
        if bad:
            return f"node process(es) failed: {bad}"
        if rec.count != n_imu:
            return (f"recorded {rec.count} orientations for the {n_imu} IMU samples "
                    f"sent: {n_imu - rec.count} lost between the processes "
                    f"(what arrived is in {rec.partial_path})")
        return None


def _run_processes(args, root: Path, with_camera: tuple[int, int] | None, n_imu: int) -> int:
    """The nodes as processes; ``n_imu``: the IMU samples the player will send (every one
    of them must come back as an orientation, or the run fails saying how many did not)."""
    import rclpy
    import rclpy.context
    from rclpy.executors import SingleThreadedExecutor

    from ..nodes.orientation_recorder_node import OrientationRecorder

    ctx = rclpy.context.Context()
    rclpy.init(args=["ukf-orientation"], context=ctx)
    # SIGTERM ends the run like Ctrl-C: through the finally below, which stops the node
    # processes (Python's default would exit at once and leave them running).
    old_term = signal.signal(signal.SIGTERM, _terminate)
    executor = SingleThreadedExecutor(context=ctx)
    recorder = OrientationRecorder(args.out / "orientation.csv", context=ctx)
    executor.add_node(recorder)
    try:
        bag = _bag_recorder(args, ctx, with_camera)
    except Exception:
        recorder.destroy_node()
        rclpy.try_shutdown(context=ctx)
        signal.signal(signal.SIGTERM, old_term)
        raise
    if bag is not None:
        executor.add_node(bag)
    run = _ProcessRun(args, root, with_camera, ctx, executor, recorder, bag)
    deadline = time.monotonic() + args.timeout
    try:
        run.start_consumers()
        problem = run.wait_ready() or run.play(deadline)
        png_before = _file_id(_panorama_png(args.out))
        if problem is None:
            run.drain()
            named = run.name_panorama(n_imu)
            problem = run.stop(n_imu)
            if problem is None and named is not None:
                problem = f"the panorama was not written: {named}"
        if problem is None:
            problem = _finish_csv(args, recorder)
        if problem is not None:
            return _error(problem)
        for forwarded in (run.played, run.stitched):
            if "thread" in forwarded:
                forwarded["thread"].join(5.0)   # the summary line, logged as it ended
        _report(args.out, recorder, with_camera, bag, run.stitched.get("line"), png_before)
        if not with_camera:
            return 0
        from ._frames import published_frames, stitcher_counters

        return _frames_lost(args, published_frames(run.played.get("line")),
                            stitcher_counters(run.stitched.get("line")))
    except KeyboardInterrupt:
        return 130
    except _Terminated:
        return 128 + signal.SIGTERM
    finally:
        for p in run.procs.values():
            _stop(p)
        recorder.destroy_node()
        if bag is not None:
            bag.destroy_node()
        executor.shutdown()
        rclpy.try_shutdown(context=ctx)
        signal.signal(signal.SIGTERM, old_term)
