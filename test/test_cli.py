"""The ``ukf-orientation`` command line: in-process through ``main([...])`` and once as
the installed console script. No rclpy."""
import json
import math
import os
from pathlib import Path
import subprocess
import sys

import numpy as np
import pytest
import scipy.io

from ukf_orientation.cli import main
from ukf_orientation.core.data.calibration import Calibration

SHORT = 400          # samples of the short IMU file used for `estimate`


@pytest.fixture(scope="module")
def short_imu(sim_sets_root, tmp_path_factory):
    """The first SHORT samples of simulated set 3 (its rest) as a .mat file."""
    raw = scipy.io.loadmat(sim_sets_root / "imu" / "imuRaw3.mat")
    path = tmp_path_factory.mktemp("imu") / "imuShort.mat"
    scipy.io.savemat(path, {"vals": raw["vals"][:, :SHORT], "ts": raw["ts"][:, :SHORT]})
    return path, raw["ts"].ravel()[:SHORT]


@pytest.fixture(scope="module")
def factory_yaml(sim_sets_root, tmp_path_factory):
    """A factory calibration fitted on simulated sets 3, 4, 5 by the `calibrate` command."""
    path = tmp_path_factory.mktemp("cal") / "calib.yaml"
    assert main(["calibrate", str(sim_sets_root), "-o", str(path), "--sets", "3,4,5"]) == 0
    return path


def run_main(capsys, *argv):
    code = main([str(a) for a in argv])
    out, err = capsys.readouterr()
    return code, out, err


def assert_one_line_error(code, err, *fragments):
    assert code == 2, err
    lines = err.splitlines()
    assert len(lines) == 1, err
    assert lines[0].startswith("ukf-orientation: error: "), err
    assert "Traceback" not in err
    for f in fragments:
        assert f in lines[0], (f, err)


def read_csv(path):
    lines = Path(path).read_text().splitlines()
    return lines[0], np.loadtxt(path, delimiter=",", skiprows=1, ndmin=2)


# ---- help ----------------------------------------------------------------------------
def test_help_lists_subcommands(capsys):
    code, out, err = run_main(capsys, "--help")
    assert code == 0 and err == ""
    for name in ("estimate", "evaluate", "calibrate"):
        assert name in out
    code, out, _ = run_main(capsys, "estimate", "--help")
    assert code == 0 and "--rest-bias" in out and "--params" in out


# ---- estimate ------------------------------------------------------------------------
def test_estimate_writes_csv(capsys, short_imu, tmp_path):
    imu_path, ts = short_imu
    out_csv = tmp_path / "est.csv"
    # --calibration datasheet: the level check below is that policy's (both biases from the
    # rest, the accelerometer's assuming the body level there); the default, the board's
    # calibration, keeps its fitted accelerometer bias and shows the rest's true tilt.
    code, out, err = run_main(capsys, "estimate", imu_path, "--calibration", "datasheet",
                              "-o", out_csv)
    assert code == 0, err
    header, rows = read_csv(out_csv)
    assert header == "stamp,qx,qy,qz,qw"
    assert rows.shape == (SHORT, 5)
    np.testing.assert_allclose(rows[:, 0], ts, atol=1e-6)
    np.testing.assert_allclose(np.linalg.norm(rows[:, 1:], axis=1), 1.0, atol=1e-7)
    # formats: 9 decimals for the stamp (the nanosecond) and for the quaternion
    first = out_csv.read_text().splitlines()[1].split(",")
    assert all(len(f.split(".")[1]) == 9 for f in first)
    # At rest: rest biases make the mean reading level, so after the first second the
    # estimate stays within 0.4° of level (tilt from the x, y, z, w columns; the old
    # bound, qw > 0.999, allowed 5°).
    from ukf_orientation.core.data.evaluation import tilt_angle

    q = rows[:, [4, 1, 2, 3]]
    level = np.degrees(tilt_angle(q, np.tile([1.0, 0.0, 0.0, 0.0], (len(q), 1))))
    assert level[100:].max() < 0.4 and np.median(level) < 0.15, level
    assert "datasheet + rest biases" in out


def test_estimate_with_calibration_and_params(capsys, short_imu, factory_yaml, tmp_path):
    imu_path, _ = short_imu
    params = tmp_path / "filter.yaml"
    params.write_text("velocity_std: 0.2\nmean_iterations: 3\n")
    outs = {}
    for mode in ("gyro", "none"):
        out_csv = tmp_path / f"est_{mode}.csv"
        code, out, err = run_main(capsys, "estimate", imu_path, "--calibration", factory_yaml,
                                  "--params", params, "--rest-bias", mode, "-o", out_csv)
        assert code == 0, err
        assert "factory (sets 3, 4, 5)" in out
        assert ("rest gyro bias" in out) == (mode == "gyro")
        header, rows = read_csv(out_csv)
        assert header == "stamp,qx,qy,qz,qw" and rows.shape == (SHORT, 5)
        np.testing.assert_allclose(np.linalg.norm(rows[:, 1:], axis=1), 1.0, atol=1e-7)
        outs[mode] = rows
    assert not np.array_equal(outs["gyro"], outs["none"])


def test_csv_stamps_keep_nanoseconds(tmp_path):
    from ukf_orientation.commands.estimate import write_csv
    from ukf_orientation.core.timestamps import format_nanoseconds

    t0 = 1_700_000_000 * 10 ** 9
    ns = [t0 + k for k in range(5645)]                  # 1 ns apart: %.6f made 1 stamp
    q = np.tile([1.0, 0.0, 0.0, 0.0], (len(ns), 1))
    write_csv(tmp_path / "ns.csv", q_wxyz=q, ns=ns)
    stamps = [ln.split(",")[0] for ln in (tmp_path / "ns.csv").read_text().splitlines()[1:]]
    assert len(set(stamps)) == len(ns) and stamps[1] == "1700000000.000000001"
    assert [int(s.replace(".", "")) for s in stamps] == ns
    assert format_nanoseconds(-1_500_000_000) == "-1.500000000"
    # Float seconds are rounded to the nanosecond, not to the microsecond.
    write_csv(tmp_path / "f.csv", [12.000000004, 12.5], q[:2])
    assert (tmp_path / "f.csv").read_text().splitlines()[1].startswith("12.000000004,")


def test_estimate_params_file_reads_exponent_numbers(capsys, short_imu, tmp_path):
    # `1e-3` (no dot) is a float to users and to ROS 2; YAML 1.1 alone would say string.
    imu_path, _ = short_imu
    outs = []
    for i, text in enumerate(("gyro_noise_density: 1e-3\n", "gyro_noise_density: 0.001\n")):
        params = tmp_path / f"p{i}.yaml"
        params.write_text(text)
        code, _, err = run_main(capsys, "estimate", imu_path, "--params", params,
                                "-o", tmp_path / f"e{i}.csv")
        assert code == 0, err
        outs.append(read_csv(tmp_path / f"e{i}.csv")[1])
    np.testing.assert_array_equal(outs[0], outs[1])


def test_estimate_empty_params_file_means_defaults(capsys, short_imu, tmp_path):
    imu_path, _ = short_imu
    params = tmp_path / "empty.yaml"
    params.write_text("# nothing overridden\n")
    code, _, err = run_main(capsys, "estimate", imu_path, "--params", params,
                            "-o", tmp_path / "e.csv")
    assert code == 0, err


# ---- evaluate ------------------------------------------------------------------------
def test_evaluate_set3_json_and_plots(capsys, sim_sets_root, tmp_path):
    js, plots = tmp_path / "m.json", tmp_path / "plots"
    code, out, err = run_main(capsys, "evaluate", sim_sets_root, "--sets", "3",
                              "--json", js, "--plots", plots)
    assert code == 0, err
    lines = out.splitlines()
    table = [ln for ln in lines if ln.split() and ln.split()[0] in ("set", "3", "mean")]
    assert table[0].split() == ["set", "roll", "pitch", "yaw", "total", "tilt", "samples"]
    assert [ln.split()[0] for ln in table[1:]] == ["3", "mean"]
    doc = json.loads(js.read_text())
    assert set(doc) >= {"sets", "mean", "calibration"}
    assert list(doc["sets"]) == ["3"]
    m = doc["sets"]["3"]
    for k in ("roll", "pitch", "yaw", "total", "tilt"):
        assert math.isfinite(m[k]) and 0.0 <= m[k] < 30.0
    assert m["samples"] > 3000
    assert doc["mean"]["total"] == pytest.approx(m["total"])
    # the default: the ese650 profile's board calibration, fitted on the public sets 1-6,
    # not on this simulated set 3 (fingerprints differ): scored held out, no "*"
    assert doc["calibration"].startswith("factory (sets 1, 2, 3, 4, 5, 6) from the "
                                         "package's ese650_calibration.yaml")
    assert doc["in_sample"] == [] and "held out" in out and "3*" not in out
    # two decimals in the table, equal to the JSON
    row3 = table[1].split()
    assert row3[4] == f"{m['total']:.2f}"
    png = plots / "set3.png"
    assert png.is_file() and png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert png.stat().st_size > 10_000


def test_evaluate_factory_calibration_marks_in_sample(capsys, sim_sets_root, factory_yaml,
                                                      tmp_path):
    js = tmp_path / "f.json"
    code, out, err = run_main(capsys, "evaluate", sim_sets_root, "--sets", "3,6",
                              "--calibration", factory_yaml, "--json", js)
    assert code == 0, err
    assert "warning" in err and "in-sample" in err and "Traceback" not in err
    rows = {ln.split()[0]: ln for ln in out.splitlines() if ln.split()}
    assert "3*" in rows and "6" in rows and "6*" not in rows
    doc = json.loads(js.read_text())
    assert doc["in_sample"] == [3]
    assert doc["calibration"].startswith("factory (sets 3, 4, 5)")
    assert "rest gyro bias" in doc["set_calibrations"]["6"]


def test_evaluate_leave_one_out(capsys, sim_sets_root, tmp_path):
    js = tmp_path / "loo.json"
    code, out, err = run_main(capsys, "evaluate", sim_sets_root, "--sets", "6",
                              "--leave-one-out", "--json", js)
    assert code == 0, err
    doc = json.loads(js.read_text())
    assert doc["in_sample"] == []
    assert doc["set_calibrations"]["6"].startswith("factory (sets 1, 2, 3, 4, 5)")
    assert math.isfinite(doc["sets"]["6"]["total"])


# ---- calibrate -----------------------------------------------------------------------
def test_calibrate_writes_loadable_yaml(capsys, sim_sets_root, factory_yaml):
    cal = Calibration.load(factory_yaml)
    assert cal.source == "factory (sets 3, 4, 5)"
    ds = Calibration.datasheet()
    ratio = np.array(cal.gyro_scale) / np.array(ds.gyro_scale)
    assert (np.abs(ratio - 1) < 0.15).all()
    assert cal.accel_scale[0] < 0 and cal.accel_scale[1] < 0 and cal.accel_scale[2] > 0


def test_calibrate_prints_report(capsys, sim_sets_root, tmp_path):
    code, out, err = run_main(capsys, "calibrate", sim_sets_root, "-o", tmp_path / "c.yaml",
                              "--sets", "4")
    assert code == 0, err
    assert "resid" in out and "vs datasheet" in out and "vicon lag" in out


# ---- errors --------------------------------------------------------------------------
def test_error_missing_imu_file(capsys, tmp_path):
    code, _, err = run_main(capsys, "estimate", tmp_path / "absent.mat", "-o", tmp_path / "o.csv")
    assert_one_line_error(code, err, "absent.mat", "no such file")


def test_error_bad_mat_file(capsys, tmp_path):
    bad = tmp_path / "bad.mat"
    bad.write_text("not a mat file\n" * 10)
    code, _, err = run_main(capsys, "estimate", bad, "-o", tmp_path / "o.csv")
    assert_one_line_error(code, err, "bad.mat")


@pytest.mark.parametrize("text,fragment", [
    ("accel_bias: [1, 2\n", "not valid YAML"),
    ("- 1\n- 2\n", "mapping"),
    ("accel_bias: [1, 2, 3]\n", "missing field"),
])
def test_error_bad_calibration_yaml(capsys, short_imu, tmp_path, text, fragment):
    cal = tmp_path / "badcal.yaml"
    cal.write_text(text)
    code, _, err = run_main(capsys, "estimate", short_imu[0], "--calibration", cal,
                            "-o", tmp_path / "o.csv")
    assert_one_line_error(code, err, "badcal.yaml", fragment)
    assert not (tmp_path / "o.csv").exists()


def test_error_missing_calibration_file(capsys, sim_sets_root, tmp_path):
    code, _, err = run_main(capsys, "evaluate", sim_sets_root, "--calibration", tmp_path / "no.yaml")
    assert_one_line_error(code, err, "no.yaml")


@pytest.mark.parametrize("sets,fragment", [("99", "99"), ("11", "11"), ("3,42", "42")])
def test_error_unknown_set(capsys, sim_sets_root, sets, fragment):
    code, _, err = run_main(capsys, "evaluate", sim_sets_root, "--sets", sets)
    assert_one_line_error(code, err, fragment, "Vicon")
    code, _, err = run_main(capsys, "calibrate", sim_sets_root, "-o", "unused.yaml", "--sets", sets)
    assert_one_line_error(code, err, fragment)


@pytest.mark.parametrize("text,fragment", [
    ("velocity_std: 1000\n", "velocity_std"),
    ("gravity: 3\n", "gravity"),
    ("max_dt: -1\n", "max_dt"),
    ("velocity_std: fast\n", "velocity_std"),
    ("mean_iterations: 2.5\n", "mean_iterations"),
    ("unknown_knob: 1\n", "unknown_knob"),
    ("- 1\n", "mapping"),
    ("velocity_std: [1\n", "not valid YAML"),
])
def test_error_bad_params(capsys, short_imu, tmp_path, text, fragment):
    params = tmp_path / "params.yaml"
    params.write_text(text)
    code, _, err = run_main(capsys, "estimate", short_imu[0], "--params", params,
                            "-o", tmp_path / "o.csv")
    assert_one_line_error(code, err, "params.yaml", fragment)


@pytest.mark.parametrize("argv,fragment", [
    ([], "COMMAND"),
    (["frobnicate"], "invalid choice"),
    (["estimate"], "required"),
    (["estimate", "x.mat"], "-o"),
    (["evaluate", "root", "--sets", "one,two"], "--sets"),
    (["evaluate", "root", "--bogus"], "--bogus"),
    (["estimate", "x.mat", "-o", "o.csv", "--rest-bias", "maybe"], "--rest-bias"),
])
def test_error_bad_command_line(capsys, argv, fragment):
    code, out, err = run_main(capsys, *argv)
    assert_one_line_error(code, err, fragment)
    assert "usage:" not in err


def test_error_unwritable_output(capsys, short_imu, sim_sets_root, tmp_path):
    code, _, err = run_main(capsys, "estimate", short_imu[0], "-o", tmp_path / "no" / "o.csv")
    assert_one_line_error(code, err, "o.csv", "does not exist")
    code, _, err = run_main(capsys, "evaluate", sim_sets_root, "--sets", "3",
                            "--json", tmp_path / "no" / "m.json")
    assert_one_line_error(code, err, "m.json")


def test_error_leave_one_out_with_calibration(capsys, sim_sets_root, factory_yaml):
    code, _, err = run_main(capsys, "evaluate", sim_sets_root, "--leave-one-out",
                            "--calibration", factory_yaml)
    assert_one_line_error(code, err, "--leave-one-out")


def test_error_data_root_missing(capsys, tmp_path):
    code, _, err = run_main(capsys, "evaluate", tmp_path / "nowhere")
    assert_one_line_error(code, err, "nowhere")


# ---- the installed console script ----------------------------------------------------
def test_console_script(short_imu, tmp_path):
    exe = Path(sys.executable).parent / "ukf-orientation"
    if not exe.exists():
        pytest.skip(f"console script not installed next to {sys.executable}")
    env = dict(os.environ, ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST")
    out_csv = tmp_path / "script.csv"
    proc = subprocess.run([str(exe), "estimate", str(short_imu[0]), "-o", str(out_csv)],
                          capture_output=True, text=True, timeout=120, env=env)
    assert proc.returncode == 0, proc.stderr
    header, rows = read_csv(out_csv)
    assert header == "stamp,qx,qy,qz,qw" and rows.shape == (SHORT, 5)
    bad = subprocess.run([str(exe), "estimate", str(tmp_path / "absent.mat"), "-o",
                          str(tmp_path / "x.csv")],
                         capture_output=True, text=True, timeout=120, env=env)
    assert_one_line_error(bad.returncode, bad.stderr, "absent.mat")
    assert bad.stdout == ""


def test_cli_and_core_do_not_import_rclpy():
    code = ("import sys, contextlib, io\n"
            "from ukf_orientation.cli import main\n"
            "import ukf_orientation.core.data.calibration_fit\n"
            "with contextlib.redirect_stdout(io.StringIO()):\n"
            "    assert main(['--help']) == 0\n"
            "print(sorted(m for m in sys.modules if m.split('.')[0] == 'rclpy'))\n")
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                          timeout=120)
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.strip() == "[]"
