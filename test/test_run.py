"""The pipeline end to end: nodes = core on a simulated set (and on the real set 1 when
../shared is there), use_sim_time, ``run`` in one process
and as separate processes (console scripts over DDS on a private domain)."""
from __future__ import annotations

import os
import re
import sys
from pathlib import Path

import numpy as np
import pytest
from geometry_msgs.msg import QuaternionStamped
from rclpy.parameter import Parameter

from ros_helpers import (  # noqa: F401 (ros: a fixture)
    cpu_hog, kill_leftovers, profile_overrides, ros, run_parser, stamp_s,
)

from ukf_orientation.cli import main as cli_main
from ukf_orientation.conversions.imu import quaternion_from_msg
from ukf_orientation.core import quaternion as quat
from ukf_orientation.core.data.calibration import Calibration
from ukf_orientation.core.data.datasets import get_set
from ukf_orientation.core.filter.profiles import profile_params
from ukf_orientation.core.timestamps import format_nanoseconds, seconds_to_nanoseconds
from ukf_orientation.core.data.calibration_fit import factory_then_rest
from ukf_orientation.core.filter.ukf import estimate, params_for
from ukf_orientation.nodes._common import qos_profile
from ukf_orientation.nodes.player_node import PlayerNode
from ukf_orientation.nodes.ukf_node import UkfNode

#: A private DDS domain for the run tests (the run command's nodes live in the root
#: namespace), varied by process so that two test runs on this machine cannot meet.
PRIVATE_DOMAIN = str(150 + os.getpid() % 80)


#: The board's calibration, which the ese650 profile names for the player and the ukf node.
BOARD = Path(__file__).resolve().parents[1] / "config" / "ese650_calibration.yaml"


def _board(imu) -> Calibration:
    """The player's calibration of ``imu`` under the ese650 profile: the board's file with
    the gyro bias re-measured over the rest (rest_bias gyro)."""
    return factory_then_rest(Calibration.load(BOARD), imu.counts, imu.ts)


def _core_estimate(root):
    """What the core's ``estimate`` gives on set 1 with the calibration and mask the
    player gives it under the ese650 profile (the board's calibration) and the filter
    parameters the ukf node has from the same profile (its gyro_scale_std the file's)."""
    imu = get_set(root, 1).imu()
    cal = _board(imu)
    a, g, frozen = cal.apply(imu.counts)
    return imu.ts, estimate(imu.ts, a, g, ~frozen, params_for(profile_params("ese650"), cal))


@pytest.fixture(scope="module")
def core_estimate(sim_sets_root):
    """``_core_estimate`` of simulated set 1 (its gyro frozen for 2 s)."""
    return _core_estimate(sim_sets_root)


@pytest.fixture(params=["simulated", "real"])
def stream_root(request):
    """Simulated set 1, and the real set 1 (skipped without ../shared)."""
    root = request.getfixturevalue("sim_sets_root" if request.param == "simulated"
                                   else "data_root")
    return root, _core_estimate(root)


def test_node_stream_equals_core_estimate_and_loses_nothing(ros, stream_root):
    data_root, (ts, q_ref) = stream_root
    got: list[QuaternionStamped] = []
    sink = ros.node("test_sink")
    sub = sink.create_subscription(QuaternionStamped, "orientation", got.append, qos_profile(0))
    ukf = ros.add(UkfNode, parameter_overrides=profile_overrides())   # what `run` gives it
    assert ros.spin_until(lambda: sub.get_publisher_count() > 0)
    player = ros.add(PlayerNode, parameter_overrides=profile_overrides(node="player") + [
        Parameter("data_root", value=str(data_root)), Parameter("set", value=1),
        Parameter("rate", value=0.0)])
    ros.executor.spin_until_future_complete(player.finished, timeout_sec=60)
    assert player.finished.done()
    assert ros.spin_until(lambda: len(got) >= len(ts), 10.0)
    assert len(got) == len(ts) == player.counts["imu/data_raw"] == ukf.received
    np.testing.assert_array_equal([stamp_s(m.header.stamp) for m in got], ts)
    q = np.array([quaternion_from_msg(m.quaternion) for m in got])
    assert np.abs(q - q_ref).max() < 1e-9
    assert ukf.counters()["gyro_missing"] > 0          # the frozen mask reached the filter


def test_use_sim_time_follows_the_players_clock(ros, sim_sets_root, core_estimate):
    ts, _ = core_estimate
    ukf = ros.add(UkfNode, parameter_overrides=[Parameter("use_sim_time", value=True)])
    # The player itself also runs on sim time here: its pacing uses the steady clock.
    player = ros.add(PlayerNode, parameter_overrides=[
        Parameter("data_root", value=str(sim_sets_root)), Parameter("rate", value=0.0),
        Parameter("max_samples", value=200), Parameter("use_sim_time", value=True),
        Parameter("ground_truth", value=False)])
    assert ukf.get_clock().now().nanoseconds == 0          # no /clock yet
    ros.executor.spin_until_future_complete(player.finished, timeout_sec=30)
    assert player.finished.done()
    last_ns = int(round(ts[199] * 1e9))
    assert ros.spin_until(lambda: ukf.received == 200, 5.0)
    assert ros.spin_until(lambda: abs(ukf.get_clock().now().nanoseconds - last_ns) < 1000, 5.0)
    assert ukf.get_clock().ros_time_is_active


def _read_csv(path: Path) -> np.ndarray:
    lines = path.read_text().splitlines()
    assert lines[0] == "stamp,qx,qy,qz,qw"
    return np.array([[float(v) for v in line.split(",")] for line in lines[1:]])


def _check_csv(path: Path, core_estimate, n: int) -> None:
    ts, q_ref = core_estimate
    rows = _read_csv(path)
    assert rows.shape == (n, 5)
    np.testing.assert_allclose(rows[:, 0], ts[:n], rtol=0, atol=5e-7)
    q_xyzw = q_ref[:n][:, [1, 2, 3, 0]]
    assert np.abs(rows[:, 1:] - q_xyzw).max() <= 5.01e-10                  # %.9f rounding
    # The stamp exactly as the player sent it (the float rounded to the nanosecond).
    assert path.read_text().splitlines()[1].split(",")[0] == format_nanoseconds(
        seconds_to_nanoseconds(ts[0]))


def test_run_command_in_one_process(sim_sets_root, core_estimate, tmp_path, monkeypatch, capsys,
                                   repo_root):
    monkeypatch.setenv("ROS_DOMAIN_ID", PRIVATE_DOMAIN)
    args = run_parser().parse_args(["run", str(sim_sets_root), "--set", "1", "--out",
                                    str(tmp_path / "out"), "--max-samples", "1500"])
    assert args.func(args) == 0                      # the ESE650 profile, as `estimate`
    _check_csv(tmp_path / "out" / "orientation.csv", core_estimate, 1500)
    assert "wrote 1500 orientations" in capsys.readouterr().out
    # A parameters file given after the profile wins: config/ukf.yaml holds every generic
    # default, so the result is the generic filter's.
    args = run_parser().parse_args(["run", str(sim_sets_root), "--set", "1", "--out",
                                    str(tmp_path / "out2"), "--max-samples", "1500",
                                    "--params-file", str(repo_root / "config" / "ukf.yaml")])
    assert args.func(args) == 0
    # (ukf.yaml names no calibration for the ukf node: calibration_file '' there overrides
    # the profile's, so the generic gyro_scale_std; the player keeps the profile's board
    # calibration, ukf.yaml having no player section)
    imu = get_set(sim_sets_root, 1).imu()
    a, g, frozen = _board(imu).apply(imu.counts)
    _check_csv(tmp_path / "out2" / "orientation.csv", (imu.ts, estimate(imu.ts, a, g, ~frozen)),
               1500)


def test_run_with_the_datasheet_calibration_is_the_old_default(sim_sets_root, tmp_path,
                                                              monkeypatch):
    """`run --calibration datasheet`: both nodes get calibration_file 'datasheet' — the
    player's datasheet scales with both rest biases, the ukf node's gyro_scale_std the
    profile's — the stream the default gave before the board's calibration."""
    monkeypatch.setenv("ROS_DOMAIN_ID", PRIVATE_DOMAIN)
    args = run_parser().parse_args(["run", str(sim_sets_root), "--set", "1", "--out",
                                    str(tmp_path / "out"), "--max-samples", "1500",
                                    "--calibration", "datasheet"])
    assert args.func(args) == 0
    imu = get_set(sim_sets_root, 1).imu()
    a, g, frozen = Calibration.from_rest(imu.counts, imu.ts).apply(imu.counts)
    _check_csv(tmp_path / "out" / "orientation.csv",
               (imu.ts, estimate(imu.ts, a, g, ~frozen, profile_params("ese650"))), 1500)


def test_run_command_errors_are_one_line(sim_sets_root, tmp_path, capsys):
    for argv, expect in ((["run", str(tmp_path / "nowhere"), "--out", str(tmp_path)],
                          "no such data directory"),
                         (["run", str(sim_sets_root), "--set", "99", "--out", str(tmp_path)],
                          "sets available"),
                         (["run", str(sim_sets_root), "--rate", "-2", "--out", str(tmp_path)],
                          "--rate")):
        assert cli_main(argv) == 2
        err = capsys.readouterr().err
        assert expect in err and len(err.strip().splitlines()) == 1, err
        assert err.startswith("ukf-orientation: error:"), err


def _camera_set(src: Path, root: Path, frames: int = 20) -> Path:
    """A data root with set 1's IMU and Vicon of ``src`` (symlinked) and synthetic 320×240 frames."""
    import scipy.io

    for sub, name in (("imu", "imuRaw1.mat"), ("vicon", "viconRot1.mat")):
        (root / sub).mkdir(parents=True)
        (root / sub / name).symlink_to(src / sub / name)
    (root / "cam").mkdir()
    ts = get_set(src, 1).imu().ts
    rng = np.random.default_rng(0)
    cam = rng.integers(0, 256, (240, 320, 3, frames), dtype=np.uint8)
    scipy.io.savemat(root / "cam" / "cam1.mat",
                     {"cam": cam, "ts": ts[200 + 50 * np.arange(frames)][None, :]})
    return root


def test_run_processes_with_camera_writes_the_panorama(sim_sets_root, core_estimate, tmp_path,
                                                       monkeypatch, capfd):
    pytest.importorskip("ukf_orientation.nodes.stitcher_node")
    root = _camera_set(sim_sets_root, tmp_path / "data")
    monkeypatch.setenv("ROS_DOMAIN_ID", PRIVATE_DOMAIN)
    args = run_parser().parse_args(["run", str(root), "--set", "1", "--out",
                                    str(tmp_path / "out"), "--max-samples", "1500",
                                    "--processes", "--timeout", "60"])
    assert args.func(args) == 0
    _check_csv(tmp_path / "out" / "orientation.csv", core_estimate, 1500)
    png = tmp_path / "out" / "panorama.png"
    assert png.is_file() and png.stat().st_size > 0
    text = "".join(capfd.readouterr())
    # logged by the player process
    assert "player summary: imu/data_raw 1500, camera/image_raw 20" in text, text
    assert "Traceback" not in text
    # run's own summary accounts for the frames (the stitcher runs in another process)
    assert "(stitched 20 of 20 frames" in text, text
    # The stitcher process logs the file under its final name (it said .panorama.partial.png)
    assert f"wrote {png.resolve()}" in text and "partial" not in text, text


def test_run_processes_rate0_is_lossless_on_a_long_recording(sim_root, tmp_path, monkeypatch,
                                                             capfd):
    """A recording longer than the buffers between the processes, at rate 0: the player ran
    ahead of the filter, its KEEP_LAST history overwrote what the ukf had not taken yet, and
    run said nothing (a 9.4 min set gave 36,651 of 56,450). Now the player waits for
    acknowledgements and run checks that every sample came back.

    What is lost without the pacing is what lies beyond the ukf's KEEP_ALL queue (5000
    samples, Fast DDS's default) plus the player's history (``qos_depth``): with its
    default 10000 that took 30,000 samples (half of them beyond the buffers; 9,142 were
    lost with the pacing taken out of the player). The player's history here is 1000
    (its acknowledgement window 500, the same code): 12,000 samples are as far beyond
    the buffers (half of them; 2,135-3,485 lost in three runs without the pacing) in
    40 % of the samples."""
    import scipy.io

    bin_dir = Path(sys.executable).parent
    for name in ("player", "ukf"):
        if not os.access(bin_dir / name, os.X_OK):
            pytest.skip(f"console script {bin_dir / name} not installed (make .venv)")
    src = get_set(sim_root, 1).imu()
    k = 10
    span = src.ts[-1] - src.ts[0] + np.median(np.diff(src.ts))
    ts = np.concatenate([src.ts + i * span for i in range(k)])
    counts = np.tile(src.counts, (k, 1))
    (tmp_path / "long" / "imu").mkdir(parents=True)
    scipy.io.savemat(tmp_path / "long" / "imu" / "imuRaw1.mat",
                     {"vals": counts.T.astype(np.uint16), "ts": ts[None, :]})
    (tmp_path / "p.yaml").write_text("player:\n  ros__parameters:\n    qos_depth: 1000\n")
    monkeypatch.setenv("ROS_DOMAIN_ID", PRIVATE_DOMAIN)
    out = tmp_path / "out"
    args = run_parser().parse_args(["run", str(tmp_path / "long"), "--set", "1", "--out",
                                    str(out), "--processes", "--timeout", "900",
                                    "--params-file", str(tmp_path / "p.yaml")])
    # (--timeout: a bound for a hang, not a speed: 30,000 samples took 54 s on a quiet
    # machine, and 120 s were not enough for 27,678 of them with both cores busy)
    assert args.func(args) == 0
    rows = np.loadtxt(out / "orientation.csv", delimiter=",", skiprows=1)
    assert len(rows) == len(ts) == 12000
    assert (np.diff(rows[:, 0]) > 0).all()
    # player and ukf as console scripts, no camera: the core's numbers
    _check_csv(out / "orientation.csv", _core_estimate(tmp_path / "long"), 12000)
    text = "".join(capfd.readouterr())
    assert "player summary: imu/data_raw 12000, camera/image_raw 0" in text, text
    assert "gap of" not in text and "Traceback" not in text


def _loaded_run(sim_root, tmp_path, params: str, *extra: str) -> int:
    """``run --processes`` at rate 0 on the first 6 s of the 12 s camera set (90 frames)
    beside a CPU hog, the stitcher keeping 1 s of estimates (its default is 20 s: the lag
    that made the 60 s demo's frames too old, on a set ten times shorter) and ``params``
    (more YAML); its exit code. (The whole set's 180 frames took 5 s more to stitch;
    without the camera's pacing 52-67 of these 90 were lost in six runs, 83-97 of the
    180: the test below.)"""
    (tmp_path / "p.yaml").write_text(
        "stitcher:\n  ros__parameters:\n    orientation_buffer_size: 100\n" + params)
    args = run_parser().parse_args(["run", str(sim_root), "--set", "1", "--out",
                                    str(tmp_path / "out"), "--processes", "--timeout", "300",
                                    "--max-samples", "600",
                                    "--params-file", str(tmp_path / "p.yaml"), *extra])
    with cpu_hog():
        code = args.func(args)
    return code


def test_run_processes_beside_a_cpu_hog_stitches_every_frame(sim_root, tmp_path, monkeypatch,
                                                             capfd):
    """Issue 28: the README's `run --processes` on a busy machine stitched 407-741 of the
    900 frames published (frames too old, frames still queued when the stitcher was
    stopped) and exited 0; the player now paces the camera on the stitcher's
    `camera/orientation` as it paces the IMU on the ukf's `orientation`."""
    pytest.importorskip("ukf_orientation.nodes.stitcher_node")
    monkeypatch.setenv("ROS_DOMAIN_ID", PRIVATE_DOMAIN)
    code = _loaded_run(sim_root, tmp_path, "")
    text = "".join(capfd.readouterr())
    assert code == 0, text
    assert "camera/image_raw 90" in text, text                  # the player's summary
    assert "(stitched 90 of 90 frames" in text, text           # the stitcher's
    assert "frames: 90 published, 90 stitched, 0 lost" in text, text
    assert "Traceback" not in text


def test_run_that_loses_frames_says_how_many_and_fails(sim_root, tmp_path, monkeypatch, capfd):
    """Frames lost (here: the camera not paced, follow_camera_topic off, so the stitcher
    falls more than its 1 s of estimates behind the filter) are counted against the frames
    published, in one line, and the run exits 1 unless --allow-frame-loss: then the same
    line is a warning and the exit 0 (what run decides from the summary lines of this very
    run, with that option; a second loaded run, which only repeated the replay, was
    the test of it)."""

    from ukf_orientation.commands._frames import published_frames, stitcher_counters
    from ukf_orientation.commands.run import _PLAYED, _STITCHED, _frames_lost

    pytest.importorskip("ukf_orientation.nodes.stitcher_node")
    monkeypatch.setenv("ROS_DOMAIN_ID", PRIVATE_DOMAIN)
    code = _loaded_run(sim_root, tmp_path,
                       "player:\n  ros__parameters:\n    follow_camera_topic: ''\n")
    out, err = capfd.readouterr()
    m = re.search(r"frames: 90 published, (\d+) stitched, (\d+) lost", out)
    assert m and int(m.group(2)) > 0 and int(m.group(1)) + int(m.group(2)) == 90, out + err
    loss = (r"ukf-orientation run: (error|warning): lost (\d+) of the 90 camera frames the "
            r"player published \(\d+ [a-z ]+[,)]")
    line = re.search(loss, err)
    assert line and line.group(2) == m.group(2), err
    assert (code, line.group(1)) == (1, "error"), err
    assert (tmp_path / "out" / "panorama.png").is_file()      # what was stitched is kept
    assert "Traceback" not in out + err
    # --allow-frame-loss, on this run's own summary lines (run reads them from the player's
    # and the stitcher's stderr, which it forwards into its own)
    played = [p.group(1) for p in map(_PLAYED.search, err.splitlines()) if p]
    stitched = [p.group(1) for p in map(_STITCHED.search, err.splitlines()) if p]
    allowed = run_parser().parse_args(["run", str(sim_root), "--out", str(tmp_path / "out"),
                                       "--allow-frame-loss"])
    assert _frames_lost(allowed, published_frames(played[-1]),
                        stitcher_counters(stitched[-1])) == 0
    out, err = capfd.readouterr()
    assert m.group(0) in out, out
    line = re.search(loss, err)
    assert line and line.group(1) == "warning" and line.group(2) == m.group(2), err
    assert "(accepted: --allow-frame-loss)" in err, err


def test_frame_account_of_the_summary_lines():
    """What `run --processes` reads from the player's and the stitcher's summary lines;
    frames skipped on purpose (every_nth_frame) are not lost, all others are."""
    from ukf_orientation.commands._frames import (
        FrameAccount, published_frames, stitcher_counters,
    )

    assert published_frames("[player]: player summary: imu/data_raw 5998, camera/image_raw "
                            "900, ground_truth/orientation 0, /clock 0, loops 0") == 900
    assert published_frames("player summary: imu/data_raw 10, loops 0") is None
    line = ("stitched 407 of 522 frames (71.0% of the panorama covered); registration: 396 "
            "refined, 10 rejected, 1 left to the IMU; not stitched: {'frames_too_old': 115}")
    a = FrameAccount(900, stitcher_counters(line))
    assert a.lost == 493 and a.line() == "frames: 900 published, 407 stitched, 493 lost"
    assert a.loss().startswith("lost 493 of the 900 camera frames the player published "
                               "(115 too old for the buffered estimates, 378 never "
                               "received by the stitcher)"), a.loss()
    skip = FrameAccount(10, stitcher_counters(
        "stitched 5 of 10 frames (3.0% of the panorama covered); not stitched: "
        "{'frames_skipped': 5}"))
    assert skip.lost == 0 and "5 skipped (every_nth_frame)" in skip.line()
    assert stitcher_counters("no summary here") is None


def test_sigterm_to_run_processes_stops_the_node_processes(sim_root, tmp_path):
    """SIGTERM to ``run --processes`` left the ukf and stitcher processes running forever."""
    import signal
    import subprocess
    import time

    from ros_helpers import LineReader, alive

    exe = Path(sys.executable).parent / "ukf-orientation"
    if not os.access(exe, os.X_OK):
        pytest.skip("console script ukf-orientation not installed (make .venv)")
    env = dict(os.environ, ROS_DOMAIN_ID=PRIVATE_DOMAIN, ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST")
    proc = subprocess.Popen([str(exe), "run", str(sim_root), "--set", "1", "--out",
                             str(tmp_path / "out"), "--processes", "--rate", "0.5"], env=env,
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    log = LineReader(proc)
    children: list[int] = []
    try:
        # Mid-run: the player (started once the ukf and the stitcher subscribe) has begun
        # its replay, 24 s long at rate 0.5 (it used to be a fixed 2 s after the three
        # processes existed).
        assert log.wait_for(r"player: starting the replay", 60.0), log.text(0.1)
        out = subprocess.run(["pgrep", "-P", str(proc.pid)], capture_output=True, text=True)
        children = [int(x) for x in out.stdout.split()]
        assert len(children) >= 3, children               # ukf, stitcher, player
        proc.send_signal(signal.SIGTERM)
        proc.wait(60)
        text = log.text()
    finally:
        kill_leftovers(proc)
    assert proc.returncode == 128 + signal.SIGTERM, text
    assert "Traceback" not in text, text
    # An interrupted run leaves no orientation.csv that looks complete.
    assert not (tmp_path / "out" / "orientation.csv").exists()
    assert list((tmp_path / "out").glob(".orientation.*.partial.csv"))
    assert not (tmp_path / "out" / "panorama.png").exists()
    # Gone once run has ended (polled: a process left running is still there after 10 s).
    end = time.monotonic() + 10.0
    while any(alive(pid) for pid in children) and time.monotonic() < end:
        time.sleep(0.02)
    left = [pid for pid in children if alive(pid)]
    for pid in left:                                       # do not leave them to the next test
        os.kill(pid, signal.SIGKILL)
    assert not left, f"node processes still running after run ended: {left}"


# ---- the calibrated pipeline -------------------------------------------------------------
def _factory_calibration(path: Path) -> Path:
    """A calibration as `calibrate` writes one: scales 1 % off the datasheet, biases a few
    counts off, a stated gyro_scale_std (0.2 %) far below the ESE650 profile's."""
    from dataclasses import replace

    base = Calibration.datasheet()
    cal = replace(base, gyro_scale=tuple(1.01 * s for s in base.gyro_scale),
                  accel_scale=tuple(0.99 * s for s in base.accel_scale),
                  gyro_bias=tuple(b + 3.0 for b in base.gyro_bias),
                  accel_bias=tuple(b - 2.0 for b in base.accel_bias),
                  gyro_scale_std=0.002, source="test factory calibration")
    cal.save(path)
    return path


@pytest.fixture(scope="module")
def calibrated_estimates(sim_root, tmp_path_factory):
    """A data root with the camera set's IMU and Vicon files (symlinked; no camera: the
    claim is about the IMU stream, and stitching its 180 frames cost a run most of its
    time), the factory calibration, and what `estimate --calibration` writes with it on
    that IMU: as the CLI does by default, and with the file's biases as they are
    (``--rest-bias none``). Made once for both runs below (they only read them)."""
    d = tmp_path_factory.mktemp("calibrated")
    root = d / "data"
    for sub, name in (("imu", "imuRaw1.mat"), ("vicon", "viconRot1.mat")):
        (root / sub).mkdir(parents=True)
        (root / sub / name).symlink_to(sim_root / sub / name)
    cal = _factory_calibration(d / "factory.yaml")
    imu_mat = get_set(root, 1).imu_path
    ref, as_is = d / "estimate.csv", d / "as_is.csv"
    assert cli_main(["estimate", str(imu_mat), "--calibration", str(cal), "-o", str(ref)]) == 0
    assert cli_main(["estimate", str(imu_mat), "--calibration", str(cal), "--rest-bias",
                     "none", "-o", str(as_is)]) == 0
    return root, cal, ref, as_is


@pytest.mark.parametrize("processes", [False, True], ids=["one-process", "processes"])
def test_calibrated_run_equals_estimate_byte_for_byte(tmp_path, monkeypatch, capfd, processes,
                                                     calibrated_estimates):
    """A factory calibration through player → ukf gave 5.13 / 1.52 where `estimate` gave
    4.37 / 1.50: the node never applied gyro_scale_std, the player used the file's gyro
    bias as it was, `run` had no --calibration. Now `run --calibration` (one process and
    across processes) writes exactly the bytes `estimate --calibration` writes."""
    if processes and not os.access(Path(sys.executable).parent / "ukf", os.X_OK):
        pytest.skip("console scripts not installed (make .venv)")
    root, cal, ref, as_is = calibrated_estimates
    # The two policies the nodes must share matter here: the file as is, or the file's
    # gyro_scale_std left out, gives other numbers.
    assert as_is.read_bytes() != ref.read_bytes()
    monkeypatch.setenv("ROS_DOMAIN_ID", PRIVATE_DOMAIN)
    out = tmp_path / "run"
    # --no-camera: the ukf must not fuse registrations (with a camera it would: the camera
    # in the loop, test_camera_in_the_loop_run_is_estimate_of_the_set below). The data
    # root has no camera, so that is checked where run decides it: the ukf it starts
    # (here or as a process) does not subscribe camera/registration; that such a ukf is
    # the IMU alone bit for bit with registrations sent to it is test_ukf_node_camera's.
    args = run_parser().parse_args(["run", str(root), "--set", "1", "--out", str(out),
                                    "--calibration", str(cal), "--timeout", "120",
                                    "--no-camera"]
                                   + (["--processes"] if processes else []))
    assert args.func(args) == 0
    assert (out / "orientation.csv").read_bytes() == ref.read_bytes()
    text = "".join(capfd.readouterr())
    inputs = re.search(r"\bukf: (/\S+(?: \+ /\S+)*) -> ", text)      # the ukf's start line
    assert inputs and "/imu/data_raw" in inputs.group(1), text
    assert "camera/registration" not in inputs.group(1), inputs.group(0)


@pytest.fixture(scope="module")
def set_estimates(sim_root, tmp_path_factory):
    """`estimate DATA --set 1` of the camera set with the camera in the loop (its default)
    and with ``--no-camera`` (the IMU alone); made once for both runs below, which only
    read them."""
    d = tmp_path_factory.mktemp("set_estimates")
    fused, alone = d / "fused.csv", d / "alone.csv"
    assert cli_main(["estimate", str(sim_root), "--set", "1", "-o", str(fused)]) == 0
    assert cli_main(["estimate", str(sim_root), "--set", "1", "--no-camera",
                     "-o", str(alone)]) == 0
    return fused, alone


@pytest.mark.parametrize("processes", [False, True], ids=["one-process", "processes"])
def test_camera_in_the_loop_run_is_estimate_of_the_set(sim_root, tmp_path, monkeypatch,
                                                     processes, set_estimates):
    """By default the ukf fuses the stitcher's registrations (one process and across
    processes): the run's stream is `estimate DATA --set 1`'s (the same code: the core's
    DelayedFilter and IncrementalRegistration), to what the registrations' arrival order
    changes (a frame fused a few samples later is the same update, but the samples published
    in between had not heard it), and not the IMU alone's; every registration reached
    the filter and none was too old."""
    if processes and not os.access(Path(sys.executable).parent / "ukf", os.X_OK):
        pytest.skip("console scripts not installed (make .venv)")
    fused, alone = set_estimates
    monkeypatch.setenv("ROS_DOMAIN_ID", PRIVATE_DOMAIN)
    out = tmp_path / "run"
    args = run_parser().parse_args(["run", str(sim_root), "--set", "1", "--out", str(out),
                                    "--timeout", "120", "--record", str(tmp_path / "bag")]
                                   + (["--processes"] if processes else []))
    assert args.func(args) == 0
    q_run, q_fused, q_alone = (_read_csv(p)[:, 1:] for p in (out / "orientation.csv",
                                                                fused, alone))
    d_fused = np.degrees(quat.angle_between(quat.from_xyzw(q_run), quat.from_xyzw(q_fused)))
    d_alone = np.degrees(quat.angle_between(quat.from_xyzw(q_run), quat.from_xyzw(q_alone)))
    rms = lambda d: float(np.sqrt(np.mean(d * d)))  # noqa: E731
    if not processes:
        # one executor: a registration arrives a few samples after its frame
        assert np.median(d_fused) < 1e-6 and np.percentile(d_fused, 90) < 0.05, d_fused.max()
        assert d_fused.max() < 0.5 and rms(d_alone) > 5 * rms(d_fused), (rms(d_alone),
                                                                         rms(d_fused))
    else:
        # across processes at rate 0 the replay runs up to follow_camera_frames (10) frames
        # ahead of the stitcher: what is published before a frame's registration arrives
        # has not heard it (the stream is causal), so the two differ more, but the run's
        # is still the fused one, not the IMU alone's
        assert rms(d_alone) > 2 * rms(d_fused), (rms(d_alone), rms(d_fused))
    from rosbags.highlevel import AnyReader

    with AnyReader([tmp_path / "bag"]) as reader:
        counts = {c.topic: c.msgcount for c in reader.connections}
    assert counts["/camera/registration"] > 0.9 * counts["/camera/orientation"] > 0


def test_ukf_node_takes_gyro_scale_std_from_the_calibration_file(ros, tmp_path):
    cal = _factory_calibration(tmp_path / "factory.yaml")
    node = ros.add(UkfNode, parameter_overrides=[Parameter("calibration_file", value=str(cal))])
    assert node.get_parameter("gyro_scale_std").value == pytest.approx(0.002)
    assert node.ukf.params.gyro_scale_std == pytest.approx(0.002)


def test_ukf_node_finds_the_boards_calibration_by_name(ros):
    """calibration_file as the ese650 profile gives it: a bare name of the package's config
    folders (the board's gyro_scale_std 0.005); 'datasheet': none, the profile's 0.08."""
    node = ros.add(UkfNode, parameter_overrides=profile_overrides())
    assert node.get_parameter("calibration_file").value == "ese650_calibration.yaml"
    assert node.ukf.params.gyro_scale_std == pytest.approx(0.005)
    node = ros.add(UkfNode, parameter_overrides=profile_overrides() + [
        Parameter("calibration_file", value="datasheet")])
    assert node.ukf.params.gyro_scale_std == profile_params("ese650").gyro_scale_std == 0.08
