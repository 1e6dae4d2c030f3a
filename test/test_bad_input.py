"""The bad-input matrix (docs/reliability.md): what the other test files do not cover.

Files: every problem is one line naming the file and the problem (``DatasetError`` /
``CalibrationError``; the CLI prints it with exit code 2). Command-line numbers out of range:
exit code 2 and one line naming the option (CLI) or one logged ERROR line naming the
parameter and a non-zero exit (nodes). Streams: a counted, throttled warning and a skipped
sample, never an exception and never a non-finite output. Stamps that jump by minutes are
legal in a file (a pause in the recording): the filter integrates the gap as ``max_dt``,
inflates its covariance and counts a GAP.

Already elsewhere (not repeated here): test_datasets.py (missing file, empty / directory /
text / random / truncated / HDF5 files, missing variables, vals shapes, dtypes, NaN, ADC
range, empty arrays, ts length / shape / repeats / backwards / NaN / strings, Vicon matrix
checks and NaN frames, camera channels / dtype / empty / ts length), test_calibration.py
(YAML matrix), test_cli.py (params files, bad command lines), test_ukf.py and
test_ukf_node.py (NaN, repeated, backwards, gap, jump back), test_stitcher_node.py (frame
size, encoding, short data, NaN / zero quaternions), test_player_node.py and test_bags.py
(node parameters, bad bags).
"""
from __future__ import annotations

import math
import re

import numpy as np
import pytest
import scipy.io
from rclpy.parameter import Parameter

from ros_helpers import ros  # noqa: F401 (a fixture)
from ukf_orientation.cli import main as cli_main
from ukf_orientation.core.data import datasets as ds
from ukf_orientation.core.data.calibration import GRAVITY, Calibration, CalibrationError

from test_datasets import N, assert_dataset_error, good_cam, good_imu, good_vicon, write_mat

LOADERS = {"imu": ds.load_imu, "vicon": ds.load_vicon, "camera": ds.load_camera}
GOOD = {"imu": good_imu, "vicon": good_vicon, "camera": good_cam}


def run_cli(capsys, *argv):
    code = cli_main([str(a) for a in argv])
    out, err = capsys.readouterr()
    return code, out, err


def assert_cli_error(code, err, *fragments):
    assert code == 2, err
    lines = err.splitlines()
    assert len(lines) == 1 and lines[0].startswith("ukf-orientation: error: "), err
    assert "Traceback" not in err
    for f in fragments:
        assert f in lines[0], (f, err)


# ==== .mat files ==========================================================================
@pytest.mark.parametrize("kind,renamed,missing", [
    ("imu", {"vals": "Vals"}, "vals"),
    ("imu", {"ts": "t"}, "ts"),
    ("vicon", {"rots": "rot"}, "rots"),
    ("vicon", {"ts": "stamps"}, "ts"),
    ("camera", {"cam": "frames"}, "cam"),
    ("camera", {"ts": "time"}, "ts"),
])
def test_renamed_variable(tmp_path, kind, renamed, missing):
    d = {renamed.get(k, k): v for k, v in GOOD[kind]().items()}
    path = write_mat(tmp_path, f"{kind}_renamed.mat", d)
    # The message says which variable is missing and lists the file's own names.
    assert_dataset_error(LOADERS[kind], path, "missing variable", f"'{missing}'",
                         re.escape(renamed[missing]))


@pytest.mark.parametrize("kind", sorted(LOADERS))
def test_stamps_rounded_to_whole_seconds(tmp_path, kind):
    # e.g. saved as int32: a 100 Hz stream then repeats its stamps.
    d = GOOD[kind]()
    d["ts"] = np.floor(d["ts"]).astype(np.int32)
    path = write_mat(tmp_path, f"{kind}_int_ts.mat", d)
    assert_dataset_error(LOADERS[kind], path, "'ts'", "increase strictly", "repeats")


@pytest.mark.parametrize("dtype", [np.int8, np.int16, np.float32])
def test_imu_vals_signed_or_single(tmp_path, dtype):
    d = good_imu()
    vals = d["vals"].astype(dtype)
    vals[3, 4] = -5
    d["vals"] = vals
    path = write_mat(tmp_path, f"vals_{np.dtype(dtype).name}.mat", d)
    assert_dataset_error(ds.load_imu, path, "'vals'", r"\[0, 1023\]")


@pytest.mark.parametrize("kind", sorted(LOADERS))
@pytest.mark.parametrize("fraction", [0.3, 0.9])
def test_truncated_synthetic_file(tmp_path, kind, fraction):
    d = GOOD[kind]()
    if kind == "camera":
        d = {"cam": np.random.default_rng(0).integers(0, 256, (24, 32, 3, 6), dtype=np.uint8),
             "ts": (1000.0 + 0.1 * np.arange(6))[None, :]}
    whole = write_mat(tmp_path, f"{kind}_whole.mat", d)
    cut = tmp_path / f"{kind}_cut.mat"
    cut.write_bytes(whole.read_bytes()[: int(whole.stat().st_size * fraction)])
    assert_dataset_error(LOADERS[kind], cut, "not a readable MATLAB|truncated")


@pytest.mark.parametrize("kind", sorted(LOADERS))
def test_a_png_named_mat(tmp_path, kind):
    import cv2

    path = tmp_path / f"{kind}_photo.mat"
    ok, buf = cv2.imencode(".png", np.zeros((8, 8, 3), np.uint8))
    path.write_bytes(buf.tobytes())
    assert_dataset_error(LOADERS[kind], path, "not a readable MATLAB")


@pytest.mark.parametrize("bad", [np.inf, -np.inf])
def test_vicon_inf_frames_are_dropped_and_counted(tmp_path, bad):
    d = good_vicon()
    d["rots"] = d["rots"].copy()
    d["rots"][1, 2, [5, 6]] = bad
    v = ds.load_vicon(write_mat(tmp_path, "vinf.mat", d))
    assert len(v) == N - 2 and v.dropped == 2 and np.isfinite(v.quats).all()


def test_vicon_nan_stamps_drop_their_frames(tmp_path):
    d = good_vicon()
    d["ts"] = d["ts"].copy()
    d["ts"][0, [0, 9]] = np.nan
    v = ds.load_vicon(write_mat(tmp_path, "vts_nan.mat", d))
    assert len(v) == N - 2 and v.dropped == 2 and np.isfinite(v.ts).all()


@pytest.mark.parametrize("how,fragment", [("repeat", "repeats"), ("back", "goes back"),
                                          ("nan", "non-finite"), ("inf", "non-finite")])
def test_camera_stamps(tmp_path, how, fragment):
    d = good_cam(5)
    ts = d["ts"].copy()
    ts[0, 3] = {"repeat": ts[0, 2], "back": ts[0, 2] - 1.0, "nan": np.nan, "inf": np.inf}[how]
    d["ts"] = ts
    path = write_mat(tmp_path, f"cam_ts_{how}.mat", d)
    assert_dataset_error(ds.load_camera, path, "'ts'", fragment)


@pytest.mark.parametrize("shape", [(4, 5, 3, 2, 2), (4, 5, 6, 2)])
def test_camera_other_layouts(tmp_path, shape):
    d = good_cam(2)
    d["cam"] = np.zeros(shape, np.uint8)
    path = write_mat(tmp_path, "cam_layout.mat", d)
    assert_dataset_error(ds.load_camera, path, "'cam'", r"H×W×3×K")


def test_camera_frames_of_any_size_load(tmp_path):
    # The loader takes any H×W (the stitch command reads the size from the file; the
    # stitcher node counts and skips frames of another size than its parameters).
    d = good_cam(2)
    d["cam"] = np.zeros((3, 7, 3, 2), np.uint8)
    assert ds.load_camera(write_mat(tmp_path, "cam_small.mat", d)).frames.shape == (2, 3, 7, 3)


@pytest.mark.parametrize("kind", sorted(LOADERS))
def test_stamps_that_jump_by_minutes_are_legal(tmp_path, kind):
    d = GOOD[kind]()
    ts = d["ts"].copy()
    step = float(ts[0, 1] - ts[0, 0])
    ts[0, ts.shape[1] // 2:] += 300.0
    d["ts"] = ts
    rec = LOADERS[kind](write_mat(tmp_path, f"{kind}_pause.mat", d))
    assert np.diff(rec.ts).max() == pytest.approx(300.0 + step, abs=1e-6)
    assert len(rec) == ts.shape[1]


# ---- a pause of minutes, end to end ------------------------------------------------------
@pytest.fixture(scope="module")
def paused_imu(sim_root, tmp_path_factory):
    """The simulated set's IMU with a 3-minute pause after 6 s."""
    raw = scipy.io.loadmat(sim_root / "imu" / "imuRaw1.mat")
    ts = raw["ts"].astype(np.float64).copy()
    k = int(np.searchsorted(ts[0], ts[0, 0] + 6.0))
    ts[0, k:] += 180.0
    root = tmp_path_factory.mktemp("paused")
    (root / "imu").mkdir()
    path = root / "imu" / "imuRaw1.mat"
    scipy.io.savemat(path, {"vals": raw["vals"], "ts": ts})
    return path, ts.ravel(), k


def test_pause_of_minutes_through_estimate(capsys, paused_imu, tmp_path):
    path, ts, _ = paused_imu
    code, out, err = run_cli(capsys, "estimate", path, "-o", tmp_path / "e.csv")
    assert code == 0, err
    assert "1 gap(s) longer than max_dt 0.1 s" in out
    rows = np.loadtxt(tmp_path / "e.csv", delimiter=",", skiprows=1)
    assert rows.shape == (ts.size, 5) and np.isfinite(rows).all()
    np.testing.assert_allclose(np.linalg.norm(rows[:, 1:], axis=1), 1.0, atol=1e-8)
    np.testing.assert_allclose(rows[:, 0], ts, atol=5e-7)


def test_pause_of_minutes_through_player_and_ukf(ros, paused_imu):
    from geometry_msgs.msg import QuaternionStamped

    from ukf_orientation.nodes._common import qos_profile
    from ukf_orientation.nodes.player_node import PlayerNode
    from ukf_orientation.nodes.ukf_node import UkfNode

    path, ts, k = paused_imu
    ukf = ros.add(UkfNode)
    sink = ros.node("sink")
    out = []
    sink.create_subscription(QuaternionStamped, "orientation", out.append, qos_profile(0))
    player = ros.add(PlayerNode, parameter_overrides=[
        Parameter("imu_file", value=str(path)), Parameter("rate", value=0.0)])
    assert ros.spin_until(lambda: player.finished.done() and len(out) == ts.size, 60.0)
    c = ukf.counters()
    assert c["gaps"] == 1 and c["published"] == c["received"] == ts.size
    assert c["resets"] == c["rejected_dt"] == c["time_jump_resets"] == 0
    q = np.array([[o.quaternion.w, o.quaternion.x, o.quaternion.y, o.quaternion.z]
                  for o in out])
    assert np.isfinite(q).all()
    np.testing.assert_allclose(np.linalg.norm(q, axis=1), 1.0, atol=1e-9)


# ==== calibration YAML ======================================================================
CAL = ("accel_bias: [511, 501, 503]\naccel_scale: [-0.094, -0.094, 0.094]\n"
       "gyro_bias: [373.6, 375.4, 369.6]\ngyro_scale: [0.0169, 0.0169, 0.0169]\n")


@pytest.mark.parametrize("label,text,fragment", [
    ("quoted_numbers", CAL.replace("[511, 501, 503]", "['511', '501', '503']"), "accel_bias"),
    ("booleans", CAL.replace("[373.6, 375.4, 369.6]", "[true, 375.4, 369.6]"), "gyro_bias"),
    ("null_vector", CAL.replace("[0.0169, 0.0169, 0.0169]", "null"), "gyro_scale"),
    ("mapping_vector", CAL.replace("[-0.094, -0.094, 0.094]", "{x: 1, y: 2, z: 3}"),
     "accel_scale"),
    ("scale_std_text", CAL + "gyro_scale_std: small\n", "gyro_scale_std"),
    ("scale_std_range", CAL + "gyro_scale_std: 5\n", "gyro_scale_std"),
    ("infinite", CAL.replace("[511, 501, 503]", "[.inf, 501, 503]"), "finite"),
    ("freeze_text", CAL + "gyro_freeze: [a, b, c]\n", "gyro_freeze"),
    ("only_one_field", "gyro_bias: [373.6, 375.4, 369.6]\n", "missing field"),
])
def test_calibration_yaml(tmp_path, capsys, label, text, fragment):
    path = tmp_path / f"{label}.yaml"
    path.write_text(text)
    with pytest.raises(CalibrationError, match=fragment) as info:
        Calibration.load(path)
    assert path.name in str(info.value) and "\n" not in str(info.value)
    # The same file on the command line: one line, exit code 2.
    imu = write_mat(tmp_path, "imu.mat", good_imu())
    code, _, err = run_cli(capsys, "estimate", imu, "--calibration", path, "-o",
                           tmp_path / "o.csv")
    assert_cli_error(code, err, path.name, fragment)


MAG_CAL = ("# ukf_orientation magnetometer calibration\nmag_bias: [1.0e-06, 0.0, 0.0]\n"
           "mag_soft_iron: [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]]\n"
           "field_norm: 5.0e-05\nresidual: 0.004\ncoverage: 0.2\nsamples: 1500\n"
           "source: bag /imu/mag\n")


@pytest.fixture(scope="module")
def small_mag_bag(tmp_path_factory):
    """A 6 s simulated bag with an Imu and a MagneticField topic (rosbags' Writer)."""
    from test_bags_mag import write_sim_bag

    bag = tmp_path_factory.mktemp("magcal") / "bag"
    write_sim_bag(bag, seconds=6.0)
    return bag


@pytest.mark.parametrize("key,value,expected", [
    ("field_norm", "~", "a number > 0"),               # a TypeError traceback (issue 28)
    ("samples", "many", "a whole number"),             # a ValueError traceback (issue 28)
    ("samples", "2.5", "a whole number"),
    ("residual", "[0.1]", "a number >= 0"),
    ("coverage", "0.9", "[0, 1/3]"),
    ("source", "[1, 2]", "a string"),
    ("mag_bias", "~", "3 numbers"),
    ("mag_bias", "['1e-6', 0, 0]", "3 numbers"),
    ("mag_soft_iron", "[[1, 0], [0, 1]]", "3x3"),
    ("mag_bais", "[0.0, 0.0, 0.0]", "unknown key"),
])
def test_magnetometer_calibration_yaml_every_key(tmp_path, capfd, small_mag_bag, key, value,
                                                 expected):
    """Every key of a magnetometer calibration: one line naming the file, the key and
    what was expected, from ``estimate`` (exit 2) and from the ukf node (exit 1)."""
    from ukf_orientation.nodes.ukf_node import main as ukf_main

    lines = [ln for ln in MAG_CAL.splitlines() if not ln.startswith(f"{key}:")]
    path = tmp_path / "mag.yaml"
    path.write_text("\n".join(lines + [f"{key}: {value}"]) + "\n")
    code = cli_main(["estimate", str(small_mag_bag), "--mag-calibration", str(path), "-o",
                     str(tmp_path / "o.csv")])
    err = capfd.readouterr().err
    assert_cli_error(code, err, str(path), key, expected)
    assert not (tmp_path / "o.csv").exists()
    assert ukf_main(["ukf", "--ros-args", "-p", f"mag_calibration_file:={path}"]) == 1
    text = "".join(capfd.readouterr())
    errors = [ln for ln in text.splitlines() if "ERROR" in ln or "error" in ln]
    assert "Traceback" not in text and len(errors) == 1, text
    assert str(path) in errors[0] and key in errors[0] and expected in errors[0], text


@pytest.mark.parametrize("key,value,expected", [
    ("reset_on_time_jump", "many", "a number in [0, 1e9]"),      # named no file
    ("reset_after_rejected", "~", "a whole number"),
    ("velocity_std", "~", "must be a number in"),
    ("mean_iterations", "many", "must be a number in"),
])
def test_a_profile_names_its_file_and_key(tmp_path, capsys, sim_root, key, value, expected):
    """Every key of a profile a command reads: the file, the key, what was expected."""
    profile = tmp_path / "prof.yaml"
    profile.write_text(f"ukf:\n  ros__parameters:\n    {key}: {value}\n")
    code, _, err = run_cli(capsys, "estimate", sim_root / "imu" / "imuRaw1.mat", "--profile",
                           profile, "-o", tmp_path / "o.csv")
    assert_cli_error(code, err, str(profile), f"'{key}'", expected)


@pytest.mark.parametrize("section,key,value,expected", [
    ("ukf", "reset_on_time_jump", "many", "a floating-point number"),  # rcl: no file named
    ("ukf", "world_frame", "5", "a string"),
    ("ukf", "velocity_std", "1", "a floating-point number"),         # rcl refuses an int
    ("ukf", "use_mag", "'yes'", "true or false"),
    ("player", "angular_velocity_covariance", "~", "a list of floating-point numbers"),
    ("player", "rate", "-1.0", "in [0, 1000]"),
    ("/**", "qos_depth", "x", "a whole number"),
    ("stitcher", "canvas_width", "4", "in [8, 16384]"),       # was not checked before the run
    ("stitcher", "refine", "'no'", "true or false"),
])
def test_run_names_the_parameters_file_section_and_key(capsys, tmp_path, sim_root, section,
                                                       key, value, expected):
    """A parameters file given to ``run`` (``--params-file``, ``--profile``) whose value a
    node would refuse: one line naming the file, the section, the key and the type or range,
    before any node starts (rcl named neither the file nor the range)."""
    for option in ("--params-file", "--profile"):
        bad = tmp_path / f"p{option.strip('-')}.yaml"
        bad.write_text(f"{section}:\n  ros__parameters:\n    {key}: {value}\n"
                       + ("ukf:\n  ros__parameters: {}\n" if section != "ukf" else ""))
        code, _, err = run_cli(capsys, "run", sim_root, "--out", tmp_path / "r", option, bad)
        assert_cli_error(code, err, str(bad), section, f"'{key}'", expected)
        assert not (tmp_path / "r" / "orientation.csv").exists()


def test_the_ukf_node_names_the_parameters_file_rcl_refused(tmp_path, capfd):
    """A parameters file given to the node itself (``--ros-args --params-file``) whose
    value rcl refuses: rcl's message names the parameter and the type, not the file; the
    node's one ERROR line now names the file too."""
    from ukf_orientation.nodes.ukf_node import main as ukf_main

    bad = tmp_path / "ukf_params.yaml"
    bad.write_text("ukf:\n  ros__parameters:\n    world_frame: 5\n")
    assert ukf_main(["ukf", "--ros-args", "--params-file", str(bad)]) == 1
    text = "".join(capfd.readouterr())
    errors = [ln for ln in text.splitlines() if "ERROR" in ln]
    assert len(errors) == 1 and "Traceback" not in text, text
    assert "world_frame" in errors[0] and f"(in {bad})" in errors[0], text


def test_calibration_numpy_vectors_still_accepted():
    cal = Calibration(gyro_bias=np.array([370.0, 371.0, 372.0]),
                      accel_bias=(np.float64(500.0), np.int64(501), 502))
    assert cal.gyro_bias == (370.0, 371.0, 372.0) and cal.accel_bias == (500.0, 501.0, 502.0)


# ==== command-line numbers out of range =====================================================
@pytest.mark.parametrize("argv,fragment", [
    (["simulate", "{tmp}/s", "--fps", "0"], "--fps"),
    (["simulate", "{tmp}/s", "--fps", "nan"], "--fps"),
    (["simulate", "{tmp}/s", "--duration", "0.5"], "--duration"),
    (["simulate", "{tmp}/s", "--duration", "inf"], "--duration"),
    (["simulate", "{tmp}/s", "--rest", "-1"], "rest"),
    (["simulate", "{tmp}/s", "--fault-length", "100"], "fault_length"),
    (["simulate", "{tmp}/s", "--fault-at", "-5"], "fault"),
    (["simulate", "{tmp}/s", "--set", "-1"], "--set"),
    (["simulate", "{tmp}/s", "--seed", "-1"], "--seed"),
    (["simulate", "{tmp}/s", "--texture-size", "3x1"], "--texture-size"),
    (["stitch", "{sim}", "--set", "1", "-o", "{tmp}/p.png", "--every", "0"], "--every"),
    (["stitch", "{sim}", "--set", "1", "-o", "{tmp}/p.png", "--canvas", "2x2"], "--canvas"),
    (["stitch", "{sim}", "--set", "1", "-o", "{tmp}/p.png", "--vicon", "--fov", "0"], "--fov"),
    (["stitch", "{sim}", "--set", "1", "-o", "{tmp}/p.png", "--vicon", "--fov", "500"], "--fov"),
    (["stitch", "{sim}", "--set", "1", "-o", "{tmp}/p.png", "--vicon", "--fov", "nan"], "--fov"),
    (["evaluate", "{sim}", "--sets", "-1"], "--sets"),
    (["convert", "{sim}", "--set", "1", "-o", "{tmp}/b", "--duration", "-1"], "duration"),
    (["convert", "{sim}", "--set", "1", "-o", "{tmp}/b", "--max-samples", "-3"], "max"),
    (["run", "{sim}", "--out", "{tmp}/r", "--rate", "-1"], "--rate"),
    (["run", "{sim}", "--out", "{tmp}/r", "--rate", "nan"], "--rate"),
    (["run", "{sim}", "--out", "{tmp}/r", "--max-samples", "-1"], "--max-samples"),
    (["run", "{sim}", "--out", "{tmp}/r", "--timeout", "-1"], "--timeout"),
    (["run", "{sim}", "--out", "{tmp}/r", "--set", "99"], "99"),
])
def test_cli_numbers_out_of_range(capsys, tmp_path, sim_root, argv, fragment):
    argv = [a.format(tmp=tmp_path, sim=sim_root) for a in argv]
    code, _, err = run_cli(capsys, *argv)
    assert_cli_error(code, err, fragment)


@pytest.mark.parametrize("text,fragment", [
    ("ukf:\n  ros__parameters: {a: [1, 2\n", "not a readable YAML"),      # rcl: RCLError
    ("- 1\n- 2\n", "mapping"),
    ("ukf:\n  max_dt: 0.05\n", "ros__parameters"),
    ("ukf:\n  ros__parameters:\n    max_dt: 'x'\n", "max_dt"),          # was accepted
    ("/**:\n  ros__parameters:\n    max_dt: 100.0\n", "max_dt"),
])
def test_run_params_file_is_checked_before_the_nodes_start(capsys, tmp_path, sim_root, text,
                                                           fragment):
    bad = tmp_path / "p.yaml"
    bad.write_text(text)
    code, _, err = run_cli(capsys, "run", sim_root, "--out", tmp_path / "r", "--params-file", bad)
    assert_cli_error(code, err, fragment, "p.yaml")
    assert not (tmp_path / "r" / "orientation.csv").exists()


# ==== node parameters out of range, and bad files given to a node (--ros-args -p) ============
def _node_main(name):
    if name == "ukf":
        from ukf_orientation.nodes.ukf_node import main
    elif name == "player":
        from ukf_orientation.nodes.player_node import main
    elif name == "stitcher":
        from ukf_orientation.nodes.stitcher_node import main
    else:
        from ukf_orientation.nodes.recorder_node import main
    return main


@pytest.mark.parametrize("node,params,fragment", [
    ("ukf", ["max_dt:=100.0"], "max_dt"),
    ("ukf", ["mean_iterations:=0"], "mean_iterations"),
    ("ukf", ["gravity:=1.0"], "gravity"),
    ("ukf", ["velocity_std:=fast"], "velocity_std"),
    ("ukf", ["qos_depth:=-1"], "qos_depth"),
    ("ukf", ["reset_on_time_jump:=-1.0"], "reset_on_time_jump"),
    ("ukf", ["warn_period:=1"], "warn_period"),
    ("player", ["imu_file:={imu}", "start:=-1.0"], "start"),
    ("player", ["imu_file:={imu}", "qos_depth:=0"], "qos_depth"),
    ("player", ["imu_file:={imu}", "rate:=5000.0"], "rate"),
    ("player", ["imu_file:={imu}", "start:=100000.0"], "no IMU samples left"),
    ("player", ["imu_file:={imu}", "angular_velocity_covariance:=[1.0, nan, 1.0]"],
     "angular_velocity_covariance"),
    ("player", ["imu_file:={notmat}"], "notmat.mat: not a readable MATLAB"),
    ("player", ["imu_file:={imu}", "calibration_file:={badcal}"], "badcal.yaml"),
    ("player", ["imu_file:={imu}", "vicon_file:={notmat}"], "notmat.mat"),
    ("stitcher", ["canvas_width:=2"], "canvas_width"),
    ("stitcher", ["fov_deg:=500.0"], "fov_deg"),
    ("stitcher", ["camera_qos:=sometimes"], "camera_qos"),
    ("stitcher", ["camera_rpy:=[1.0, 2.0]"], "camera_rpy"),
    ("stitcher", ["max_pending:=0"], "max_pending"),
    ("recorder", ["topics:=[a]", "output:={tmp}/bag", "drain_time:=-1.0"], "drain_time"),
    ("recorder", ["topics:=[a]", "output:={tmp}/bag", "drain_time:=1000.0"], "drain_time"),
    # `-p name:=[]` reached the nodes as None (a traceback); an invalid topic name as RCLError
    ("recorder", ["topics:=[]", "output:={tmp}/bag"], "set 'topics'"),
    ("recorder", ["topics:=[a, b]", "types:=[]", "output:={tmp}/bag", "storage:=zip"],
     "storage"),
    ("recorder", ["topics:=[bad topic!]", "output:={tmp}/bag"], "not a valid topic name"),
    ("player", ["imu_file:={imu}", "angular_velocity_covariance:=[]"],
     "angular_velocity_covariance"),
    ("player", ["imu_file:={imu}", "wait_topics:=[]", "rate:=5000.0"], "rate"),
    ("stitcher", ["camera_rpy:=[]"], "camera_rpy"),
])
def test_node_parameters_out_of_range(capfd, sim_root, tmp_path, node, params, fragment):
    imu = sim_root / "imu" / "imuRaw1.mat"
    notmat = tmp_path / "notmat.mat"
    notmat.write_text("stamp,ax\n0,1\n" * 40)
    badcal = tmp_path / "badcal.yaml"
    badcal.write_text(CAL.replace("[511, 501, 503]", "[a, b, c]"))
    args = [node, "--ros-args"]
    for p in params:
        args += ["-p", p.format(imu=imu, tmp=tmp_path, notmat=notmat, badcal=badcal)]
    code = _node_main(node)(args)
    out = capfd.readouterr()
    text = out.out + out.err
    assert code != 0, text
    assert "Traceback" not in text, text
    errors = [ln for ln in text.splitlines() if "ERROR" in ln or "error:" in ln]
    assert len(errors) == 1 and fragment in errors[0], text


# ==== streams: the message handlers =========================================================
def _imu_msg(t, accel=(0.0, 0.0, GRAVITY), gyro=(0.0, 0.0, 0.0)):
    from ukf_orientation.conversions.imu import diagonal_covariance, imu_message
    from ukf_orientation.conversions.stamp import seconds_to_nanoseconds

    cov = diagonal_covariance([1e-4] * 3)
    return imu_message(seconds_to_nanoseconds(t), "imu_link", accel, gyro, accel_cov=cov,
                       gyro_cov=cov)


@pytest.mark.parametrize("label,accel,gyro,counter", [
    ("accel nan", (math.nan, 0.0, 9.8), (0.0, 0.0, 0.0), "rejected_nonfinite"),
    ("accel inf", (0.0, math.inf, 9.8), (0.0, 0.0, 0.0), "rejected_nonfinite"),
    ("gyro -inf", (0.0, 0.0, 9.8), (0.0, 0.0, -math.inf), "rejected_nonfinite"),
    ("gyro nan", (0.0, 0.0, 9.8), (math.nan, 0.0, 0.0), "rejected_nonfinite"),
    ("repeated stamp", None, None, "rejected_dt"),
    ("stamp 0.3 s back", None, None, "rejected_dt"),
])
def test_ukf_handler_counts_skips_and_throttles(ros_context, capfd, label, accel, gyro, counter):
    from ukf_orientation.nodes.ukf_node import UkfNode

    node = UkfNode(context=ros_context)
    try:
        for i in range(10):
            node._on_imu(_imu_msg(100.0 + 0.01 * i))
        q0 = node.ukf.q.copy()
        for i in range(25):           # 25 bad samples, each skipped; one warning (throttled)
            if accel is not None:
                node._on_imu(_imu_msg(100.1 + 0.01 * i, accel, gyro))
            elif label == "repeated stamp":
                node._on_imu(_imu_msg(100.09))
            else:
                node._on_imu(_imu_msg(99.79))
        c = node.counters()
        assert c[counter] == 25 and c["published"] == 10 and c["received"] == 35
        np.testing.assert_array_equal(node.ukf.q, q0)
        node._on_imu(_imu_msg(100.5))
        assert node.counters()["published"] == 11 and np.isfinite(node.ukf.q).all()
    finally:
        node.destroy_node()
    text = capfd.readouterr()
    warnings = [ln for ln in (text.out + text.err).splitlines() if "rejected" in ln]
    assert len(warnings) == 1 and "WARN" in warnings[0], warnings


def _image(w, h, encoding="rgb8", channels=3, step=None, data=None):
    from sensor_msgs.msg import Image

    m = Image()
    m.header.stamp.sec = 100
    m.width, m.height, m.encoding = w, h, encoding
    m.step = step if step is not None else w * channels
    m.data = data if data is not None else bytes(h * w * channels)
    return m


@pytest.mark.parametrize("label,msg,counter", [
    ("smaller frame", lambda: _image(160, 120), "frames_bad_size"),
    ("larger frame", lambda: _image(640, 480), "frames_bad_size"),
    ("four channels as rgb8", lambda: _image(320, 240, channels=4, step=320 * 3,
                                             data=bytes(320 * 240 * 4)), "frames_bad_message"),
    ("one channel as rgb8", lambda: _image(320, 240, "rgb8", channels=1), "frames_bad_message"),
    ("16-bit", lambda: _image(320, 240, "rgb16", channels=6), "frames_bad_message"),
    ("zero size", lambda: _image(0, 0), "frames_bad_message"),
])
def test_stitcher_handler_counts_skips_and_throttles(ros_context, capfd, tmp_path, label, msg,
                                                     counter):
    from ukf_orientation.nodes.stitcher_node import StitcherNode

    node = StitcherNode(context=ros_context, parameter_overrides=[
        Parameter("output_path", value=str(tmp_path / "p.png")),
        Parameter("canvas_width", value=64), Parameter("canvas_height", value=32)])
    try:
        for _ in range(20):
            node._on_image(msg(), {})
        c = node.counters
        assert c[counter] == 20 and c["frames_received"] == 20 and c["frames_stitched"] == 0
        assert not node.pairing.pending
    finally:
        node.destroy_node()
    assert not (tmp_path / "p.png").exists()
    text = capfd.readouterr()
    warnings = [ln for ln in (text.out + text.err).splitlines() if "skipped" in ln]
    assert len(warnings) == 1 and "WARN" in warnings[0], warnings


# ---- a camera of another size through `run` and `stitch` ---------------------------------------
def test_camera_of_another_size_through_run_and_stitch(sim_root, tmp_path, monkeypatch, capsys):
    import cv2

    root = tmp_path / "data"
    for sub, name in (("imu", "imuRaw1.mat"), ("vicon", "viconRot1.mat")):
        (root / sub).mkdir(parents=True)
        (root / sub / name).symlink_to(sim_root / sub / name)
    cam = ds.load_camera(sim_root / "cam" / "cam1.mat")
    small = np.stack([cv2.resize(np.ascontiguousarray(f), (160, 120),
                                 interpolation=cv2.INTER_AREA) for f in cam.frames], axis=-1)
    (root / "cam").mkdir()
    scipy.io.savemat(root / "cam" / "cam1.mat", {"cam": small, "ts": cam.ts[None, :]})
    monkeypatch.setenv("ROS_DOMAIN_ID", str(180 + __import__("os").getpid() % 40))
    code, out, err = run_cli(capsys, "run", root, "--set", "1", "--out", tmp_path / "out",
                             "--max-samples", "600")
    assert code == 0, err
    # The stitcher was told the file's frame size: frames are stitched, not skipped.
    assert "panorama:" in out and (tmp_path / "out" / "panorama.png").is_file(), out
    code, out, err = run_cli(capsys, "stitch", root, "--set", "1", "--vicon", "-o",
                             tmp_path / "p.png", "--canvas", "480x240")
    assert code == 0 and (tmp_path / "p.png").is_file(), err
