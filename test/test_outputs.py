"""No command writes over what it reads (issue: nothing lost, nothing overwritten).

Each case points a command's output at one of its own inputs — the recording, the bag, the
texture, the estimate — and checks that it stops with one line (exit 2) before writing,
leaving the input byte for byte as it was; and that ``simulate`` never replaces a set that
is already there unless it is a simulated one and ``--force`` says so. Everything runs on
a private copy of the session's simulated set (``sim_root``), never on ``../shared``.
"""
from __future__ import annotations

import hashlib
import shutil
from pathlib import Path

import pytest

from conftest import SIM_SET
from ros_helpers import kill_leftovers
from ukf_orientation.cli import main as cli_main


def run_cli(capsys, *argv):
    code = cli_main([str(a) for a in argv])
    out, err = capsys.readouterr()
    return code, out, err


def digest(path: Path) -> str:
    return hashlib.md5(path.read_bytes()).hexdigest()


@pytest.fixture
def root(sim_root, tmp_path) -> Path:
    """A copy of the simulated root that a broken protection may destroy."""
    dst = tmp_path / "root"
    shutil.copytree(sim_root, dst)
    return dst


def assert_refused(capsys, argv, victim: Path, *fragments):
    existed = victim.exists()
    before = digest(victim) if existed else None
    code, _, err = run_cli(capsys, *argv)
    assert code == 2, err
    assert "Traceback" not in err and len(err.strip().splitlines()) == 1, err
    for f in fragments:
        assert f in err, err
    assert victim.exists() == existed
    if existed:
        assert digest(victim) == before


def test_estimate_refuses_to_write_over_its_input(root, capsys):
    imu = root / "imu" / f"imuRaw{SIM_SET}.mat"
    assert_refused(capsys, ["estimate", imu, "-o", imu], imu, "is an input")
    # the same file through another spelling of its path
    other = root / "imu" / ".." / "imu" / imu.name
    assert_refused(capsys, ["estimate", imu, "-o", other], imu, "is an input")


def test_calibrate_evaluate_stitch_refuse_paths_inside_the_data_root(root, capsys):
    imu2 = root / "imu" / "imuRaw2.mat"                       # would pose as set 2
    assert_refused(capsys, ["calibrate", root, "-o", imu2], imu2, "pose as a recording")
    vicon = root / "vicon" / f"viconRot{SIM_SET}.mat"
    assert_refused(capsys, ["evaluate", root, "--json", vicon], vicon, "data root")
    texture = root / "texture.png"
    assert_refused(capsys, ["stitch", root, "--set", SIM_SET, "--vicon", "-o", texture],
                   texture, "data root")
    # Beside the recordings, an output is fine.
    code, _, err = run_cli(capsys, "evaluate", root, "--json", root / "metrics.json")
    assert code == 0, err


def test_estimate_refuses_a_path_inside_the_bag_it_reads(root, tmp_path, capsys):
    bag = tmp_path / "bag"
    code, _, err = run_cli(capsys, "convert", root, "--set", SIM_SET, "-o", bag,
                           "--no-camera", "--duration", "2")
    assert code == 0, err
    target = bag / "metadata.yaml"
    assert_refused(capsys, ["estimate", bag, "-o", target], target, "inside the bag")
    est = tmp_path / "est.csv"
    code, _, err = run_cli(capsys, "estimate", bag, "-o", est)
    assert code == 0, err
    # evaluate --estimate est.csv --json est.csv would replace the estimate it scores
    assert_refused(capsys, ["evaluate", bag, "--estimate", est, "--json", est], est,
                   "is an input")


def test_simulate_never_replaces_a_recorded_set_and_a_simulated_one_only_with_force(
        root, capsys):
    imu = root / "imu" / f"imuRaw{SIM_SET}.mat"
    argv = ["simulate", root, "--set", SIM_SET, "--duration", "3", "--rest", "1", "--no-camera",
            "-q"]
    assert_refused(capsys, argv, imu, "--force")
    code, _, err = run_cli(capsys, *argv, "--force")          # simulated: may be replaced
    assert code == 0, err
    # Without the simulator's truth file the set counts as recorded: never replaced.
    (root / "truth" / f"sim{SIM_SET}.json").unlink()
    replaced = digest(imu)
    assert_refused(capsys, [*argv, "--force"], imu, "never replaced")
    assert digest(imu) == replaced


def test_a_full_disk_leaves_no_cut_file_and_names_the_file(root, tmp_path):
    """A write that fails half-way (here: a file-size limit, as a full disk would) left a
    CSV with a cut last row and an error without the file name. Now the output appears
    whole or not at all, and the one error line names it."""
    import os
    import subprocess
    import sys

    imu = root / "imu" / f"imuRaw{SIM_SET}.mat"
    out = tmp_path / "est.csv"
    code = ("import resource, signal, sys\n"
            "signal.signal(signal.SIGXFSZ, signal.SIG_IGN)\n"
            "resource.setrlimit(resource.RLIMIT_FSIZE, (20000, 20000))\n"
            "from ukf_orientation.cli import main\n"
            f"sys.exit(main(['estimate', {str(imu)!r}, '-o', {str(out)!r}]))\n")
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                          timeout=120, env=dict(os.environ))
    assert proc.returncode == 2, proc.stderr
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and str(out) in lines[0] and "Traceback" not in proc.stderr, lines
    assert not out.exists()
    assert not list(tmp_path.glob(".*partial*"))
    # Without the limit the same command writes the whole file.
    code = code.replace("resource.setrlimit(resource.RLIMIT_FSIZE, (20000, 20000))\n", "")
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                          timeout=120)
    assert proc.returncode == 0 and out.stat().st_size > 20000, proc.stderr


def _imu_file(path: Path, vals) -> Path:
    from scipy.io import savemat

    import numpy as np

    vals = np.asarray(vals, dtype=np.uint16)
    path.parent.mkdir(parents=True, exist_ok=True)
    savemat(path, {"vals": vals, "ts": (1000.0 + 0.01 * np.arange(vals.shape[1]))[None, :]})
    return path


@pytest.mark.parametrize("label,value,fragment", [
    ("saturated", 1023, "saturated or disconnected"),
    ("zeros", 0, "saturated or disconnected"),
    ("dead", 512, "dead or disconnected"),
])
def test_a_saturated_or_dead_sensor_is_said_not_estimated_silently(tmp_path, capsys, label,
                                                                   value, fragment):
    import numpy as np

    imu = _imu_file(tmp_path / "imu" / "imuRaw1.mat", np.full((6, 500), value))
    code, _, err = run_cli(capsys, "estimate", imu, "-o", tmp_path / "e.csv")
    assert code == 0
    assert "warning" in err and fragment in err and "imuRaw1.mat" in err, err
    lines = err.splitlines()
    assert sum(fragment in ln for ln in lines) == 6, err   # one line per channel
    # (with the board's calibration a dead accelerometer at mid-scale reads 0.15 g, not
    # the 1 g a bias re-levelled at rest made of it: the units check says so, one line)
    assert len(lines) <= 7 and all(ln.startswith("ukf-orientation: warning: ") for ln in lines)


def test_a_gyro_flagged_frozen_everywhere_is_said(root, tmp_path, capsys):
    """A wrong gyro_freeze_tolerance flagged every sample as frozen: 96° of error and a
    summary that never said the gyro was ignored."""
    import yaml

    from ukf_orientation.core.data.calibration import Calibration

    imu = root / "imu" / f"imuRaw{SIM_SET}.mat"
    cal = tmp_path / "cal.yaml"
    Calibration().save(cal)
    d = yaml.safe_load(cal.read_text())
    d["gyro_freeze_tolerance"] = 1000.0
    cal.write_text(yaml.safe_dump(d))
    code, out, err = run_cli(capsys, "estimate", imu, "--calibration", cal, "-o",
                             tmp_path / "e.csv")
    assert code == 0
    assert "frozen-gyro signature in 100% of the samples" in err, err
    assert "gyro treated as missing (frozen) in" in out, out
    # A normal recording says nothing of the kind.
    code, out, err = run_cli(capsys, "estimate", imu, "-o", tmp_path / "f.csv")
    assert code == 0 and "warning" not in err and "treated as missing" not in out, (out, err)


def test_the_player_says_so_too(tmp_path, capfd):
    import numpy as np

    from ukf_orientation.nodes.player_node import main as player_main

    imu = _imu_file(tmp_path / "imu" / "imuRaw1.mat", np.full((6, 300), 1023))
    code = player_main(["player", "--ros-args", "-p", f"imu_file:={imu}", "-p", "rate:=0.0",
                        "-p", "wait_for_subscribers:=0"])
    text = "".join(capfd.readouterr())
    assert code == 0 and "Traceback" not in text
    assert text.count("saturated or disconnected") == 6, text


@pytest.mark.parametrize("storage", ["sqlite3", "mcap"])
def test_convert_on_a_full_disk_is_one_line_and_leaves_no_bag(root, tmp_path, storage):
    """convert --storage sqlite3 on a full disk ended in a sqlite3.OperationalError
    traceback."""
    import os
    import subprocess
    import sys

    bag = tmp_path / "bag"
    code = ("import resource, signal, sys\n"
            "signal.signal(signal.SIGXFSZ, signal.SIG_IGN)\n"
            "resource.setrlimit(resource.RLIMIT_FSIZE, (300000, 300000))\n"
            "from ukf_orientation.cli import main\n"
            f"sys.exit(main(['convert', {str(root)!r}, '--set', '{SIM_SET}', '-o', "
            f"{str(bag)!r}, '--storage', '{storage}', '--no-progress']))\n")
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                          timeout=120, env=dict(os.environ))
    assert proc.returncode == 2, proc.stderr
    assert "Traceback" not in proc.stderr and len(proc.stderr.strip().splitlines()) == 1, \
        proc.stderr
    assert str(bag) in proc.stderr
    assert not bag.exists()


def test_sigterm_during_convert_leaves_no_bag(root, tmp_path):
    """SIGTERM while convert wrote left a bag without metadata.yaml behind; now SIGTERM
    cleans up like Ctrl-C."""
    import os
    import signal
    import subprocess
    import sys
    import time

    bag = tmp_path / "bag"
    proc = subprocess.Popen([sys.executable, "-m", "ukf_orientation.cli", "convert", str(root),
                             "--set", str(SIM_SET), "-o", str(bag), "--no-progress"],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            env=dict(os.environ))
    try:
        end = time.monotonic() + 60.0
        while not bag.exists() and proc.poll() is None and time.monotonic() < end:
            time.sleep(0.005)
        assert proc.poll() is None, "convert finished before it could be interrupted"
        proc.send_signal(signal.SIGTERM)
        _, err = proc.communicate(timeout=60)
    finally:
        kill_leftovers(proc)
    assert proc.returncode == 130 and "Traceback" not in err, err
    assert not bag.exists()
