"""The ESE650 board's calibration as the default of its recordings (issue 29, item 1): the
file `make board-calibration` writes (config/ese650_calibration.yaml), the ``ese650``
profile that names it, the command line starting from it on a ``.mat`` recording,
``--calibration datasheet`` giving the old default byte for byte, a given file winning,
one line for a missing or bad board file, and in-sample marking that follows the
recording, not its name. The nodes' side: test_player_node.py and test_run.py. No rclpy."""
from __future__ import annotations

import json
import shutil
import sys
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from ukf_orientation.cli import main
from ukf_orientation.commands.estimate import write_csv
from ukf_orientation.core.data.calibration import Calibration
from ukf_orientation.core.data.calibration_files import (
    DATASHEET, find_calibration, load_named_calibration)
from ukf_orientation.core.data.calibration_fit import factory_then_rest
from ukf_orientation.core.data.datasets import get_set
from ukf_orientation.core.filter.params import FilterParams
from ukf_orientation.core.filter.profiles import (
    MAT_CALIBRATION, find_profile, profile_calibration, profile_params)
from ukf_orientation.core.filter.ukf import estimate, params_for

from test_cli import assert_one_line_error, run_main

ROOT = Path(__file__).resolve().parents[1]
BOARD = ROOT / "config" / MAT_CALIBRATION


def core_csv(path: Path, imu, cal: Calibration, params: FilterParams) -> bytes:
    """What `estimate` should write for ``imu`` with ``cal``, from the core alone."""
    a, g, frozen = cal.apply(imu.counts)
    write_csv(path, imu.ts, estimate(imu.ts, a, g, ~frozen, params_for(params, cal)))
    return path.read_bytes()


# ---- the file and the profile ----------------------------------------------------------
def test_the_board_calibration_is_what_calibrate_fits_on_sets_1_to_6(data_root, tmp_path,
                                                                     capsys):
    """config/ese650_calibration.yaml is `calibrate`'s fit on the public sets 1-6, made
    again here; its gyro scales are the board's -8.3 / -5.2 / +3.5 % off the datasheet,
    its header names the command and the recordings, fitted_on their fingerprints."""
    again = tmp_path / "board.yaml"
    code, out, err = run_main(capsys, "calibrate", data_root, "--sets", "1,2,3,4,5,6",
                              "-o", again)
    assert code == 0, err
    board = Calibration.load(BOARD)
    assert Calibration.load(again).to_dict() == board.to_dict()
    ratio = np.array(board.gyro_scale) / np.array(Calibration.datasheet().gyro_scale)
    np.testing.assert_allclose(ratio, [0.917, 0.948, 1.035], atol=0.002)
    assert board.gyro_scale_std == 0.005
    text = BOARD.read_text()
    assert text.startswith("# ukf_orientation IMU calibration")
    assert "# Written by: ukf-orientation calibrate " in text and "--sets 1,2,3,4,5,6" in text
    for n in range(1, 7):
        assert f"imu/imuRaw{n}.mat + vicon/viconRot{n}.mat" in text
    assert board.fitted_on == tuple((str(n), get_set(data_root, n).imu().fingerprint())
                                    for n in range(1, 7))


def test_the_ese650_profile_names_the_board_calibration_for_both_nodes():
    assert profile_calibration("ese650") == profile_calibration("ese650", "ukf") \
        == MAT_CALIBRATION
    assert profile_calibration("none") is None and profile_calibration(None) is None
    assert profile_calibration(ROOT / "config" / "ukf.yaml") is None
    # a bare name is found in the package's config folders; datasheet and "" mean no file
    assert find_calibration(MAT_CALIBRATION) == BOARD
    assert find_calibration(DATASHEET) is None and find_calibration("") is None
    cal = load_named_calibration(MAT_CALIBRATION)
    assert cal.source == "factory (sets 1, 2, 3, 4, 5, 6) from the package's " + MAT_CALIBRATION
    assert replace(cal, source="x") == replace(Calibration.load(BOARD), source="x")


def test_tune_profile_writes_the_profile_as_it_is(repo_root):
    """benchmarks/tune_profile.py --write gives config/ese650.yaml from its values: the
    board's calibration in both sections included."""
    sys.path.insert(0, str(repo_root / "benchmarks"))
    try:
        import tune_profile
    finally:
        sys.path.remove(str(repo_root / "benchmarks"))
    from ukf_orientation.core.filter.params import PARAMETER_SPECS
    from ukf_orientation.core.filter.profiles import load_profile

    best = {k: v for k, v in load_profile("ese650", "ukf").items() if k in PARAMETER_SPECS}
    assert tune_profile.profile_text(best) == find_profile("ese650").read_text()


# ---- the command line on a .mat recording ---------------------------------------------
def test_estimate_starts_from_the_board_and_datasheet_is_the_old_default(
        sim_sets_root, tmp_path, capsys, monkeypatch):
    imu_path = sim_sets_root / "imu" / "imuRaw1.mat"
    imu = get_set(sim_sets_root, 1).imu()
    outs = {}
    for label, extra in (("default", []), ("datasheet", ["--calibration", "datasheet"]),
                         ("none", ["--profile", "none"]),
                         ("file", ["--calibration", BOARD])):
        code, out, err = run_main(capsys, "estimate", imu_path, "-o", tmp_path / f"{label}.csv",
                                  *extra)
        assert code == 0, err
        outs[label] = ((tmp_path / f"{label}.csv").read_bytes(), out)
    # the default: the board's file, the gyro bias re-measured at rest, its gyro_scale_std
    assert "from the package's ese650_calibration.yaml + rest gyro bias" in outs["default"][1]
    board = factory_then_rest(Calibration.load(BOARD), imu.counts, imu.ts)
    assert outs["default"][0] == core_csv(tmp_path / "c1.csv", imu, board,
                                          profile_params("ese650"))
    assert outs["file"][0] == outs["default"][0]
    # --calibration datasheet: what the default was before (datasheet scales, both biases
    # from the rest, the profile's own gyro_scale_std), byte for byte
    rest = Calibration.from_rest(imu.counts, imu.ts)
    assert "calibration: datasheet + rest biases" in outs["datasheet"][1]
    assert outs["datasheet"][0] == core_csv(tmp_path / "c2.csv", imu, rest,
                                            profile_params("ese650"))
    assert outs["datasheet"][0] != outs["default"][0]
    # --profile none: the generic filter and the datasheet (a profile is what knows the board)
    assert outs["none"][0] == core_csv(tmp_path / "c3.csv", imu, rest, FilterParams())
    # the bare name works from anywhere (the package's config folders)
    monkeypatch.chdir(tmp_path)
    code, _, err = run_main(capsys, "estimate", imu_path, "-o", tmp_path / "bare.csv",
                            "--calibration", MAT_CALIBRATION)
    assert code == 0, err
    assert (tmp_path / "bare.csv").read_bytes() == outs["default"][0]


def test_a_calibration_given_wins_over_the_profiles(sim_sets_root, tmp_path, capsys):
    imu = get_set(sim_sets_root, 2).imu()
    base = Calibration.datasheet()
    mine = replace(base, gyro_scale=tuple(1.01 * s for s in base.gyro_scale),
                   gyro_scale_std=0.002, source="my bench calibration")
    mine.save(tmp_path / "mine.yaml")
    code, out, err = run_main(capsys, "estimate", sim_sets_root / "imu" / "imuRaw2.mat",
                              "--calibration", tmp_path / "mine.yaml", "-o", tmp_path / "e.csv")
    assert code == 0, err
    assert "calibration: my bench calibration + rest gyro bias" in out
    expected = factory_then_rest(Calibration.load(tmp_path / "mine.yaml"), imu.counts, imu.ts)
    assert (tmp_path / "e.csv").read_bytes() == core_csv(tmp_path / "c.csv", imu, expected,
                                                         profile_params("ese650"))


def _profile_naming(tmp_path: Path, calibration: str) -> Path:
    """A copy of the ese650 profile whose two sections name ``calibration``."""
    text = find_profile("ese650").read_text().replace(f"'{MAT_CALIBRATION}'", f"'{calibration}'")
    assert text.count(calibration) == 2
    path = tmp_path / "board_profile.yaml"
    path.write_text(text)
    return path


@pytest.mark.parametrize("problem", ["missing", "bad"])
def test_a_missing_or_bad_board_calibration_is_one_line(sim_sets_root, sim_root, tmp_path,
                                                        capsys, problem):
    if problem == "missing":
        name, fragment = "no_such_board.yaml", "no such calibration file"
    else:
        name, fragment = str(tmp_path / "bad_board.yaml"), "missing field(s)"
        (tmp_path / "bad_board.yaml").write_text("accel_bias: [1.0, 2.0]\n")
    profile = _profile_naming(tmp_path, name)
    imu_path = sim_sets_root / "imu" / "imuRaw1.mat"
    for argv in (["estimate", imu_path, "-o", tmp_path / "e.csv"],
                 ["evaluate", sim_sets_root, "--sets", "1"],
                 ["stitch", sim_root, "--set", "1", "-o", tmp_path / "p.png"],
                 ["run", sim_sets_root, "--set", "1", "--out", tmp_path / "run"]):
        code, _, err = run_main(capsys, *argv, "--profile", profile)
        assert_one_line_error(code, err, "board_profile.yaml", name.split("/")[-1], fragment,
                              "--calibration datasheet")
        assert not (tmp_path / "e.csv").exists() and not (tmp_path / "run").exists()
    # the datasheet path does not need the file
    code, _, err = run_main(capsys, "estimate", imu_path, "-o", tmp_path / "e.csv",
                            "--profile", profile, "--calibration", "datasheet")
    assert code == 0, err
    # nor does a --calibration of another name
    code, _, err = run_main(capsys, "estimate", imu_path, "-o", tmp_path / "e.csv",
                            "--calibration", "no_such_file.yaml")
    assert_one_line_error(code, err, "no_such_file.yaml", "no such calibration file",
                          "'datasheet'")


# ---- evaluate: in-sample where the calibration was fitted ------------------------------
def test_evaluate_marks_the_board_calibration_in_sample_on_the_public_sets(
        data_root, tmp_path, capsys):
    docs = {}
    for label, extra in (("default", []), ("loo", ["--leave-one-out"]),
                         ("datasheet", ["--calibration", "datasheet"])):
        code, out, err = run_main(capsys, "evaluate", data_root, "--sets", "3",
                                  "--json", tmp_path / f"{label}.json", *extra)
        assert code == 0, err
        docs[label] = (json.loads((tmp_path / f"{label}.json").read_text()), out, err)
    doc, out, err = docs["default"]
    rows = [ln.split()[0] for ln in out.splitlines() if ln.split()]
    assert "3*" in rows and "mean*" in rows and "3" not in rows
    assert doc["in_sample"] == [3] and doc["calibration_file"] == str(BOARD)
    assert "warning" in err and "in-sample" in err and "--leave-one-out" in err
    assert "(named by the ese650 profile) + rest gyro bias" in doc["calibration"]
    # held out: a calibration fitted on the other five, nothing marked
    doc, out, err = docs["loo"]
    assert doc["in_sample"] == [] and "*" not in out and "warning" not in err
    assert doc["set_calibrations"]["3"].startswith("factory (sets 1, 2, 4, 5, 6)")
    doc, out, _ = docs["datasheet"]
    assert doc["in_sample"] == [] and doc["calibration"] == "datasheet + rest biases"
    # set 3 (a full 360° yaw turn) with the board's scales (in-sample) against without
    assert docs["default"][0]["sets"]["3"]["total"] < doc["sets"]["3"]["total"]


def test_in_sample_follows_the_recording_not_its_name(sim_sets_root, tmp_path, capsys):
    """Fitted on simulated sets 3, 4, 5: their recordings are in-sample under any number,
    another recording numbered 3 is not; a file without fitted_on (written before it
    existed) falls back to the set numbers of its source."""
    cal = tmp_path / "fitted.yaml"
    assert main(["calibrate", str(sim_sets_root), "--sets", "3,4,5", "-o", str(cal)]) == 0
    root = tmp_path / "renamed"
    for sub in ("imu", "vicon"):
        (root / sub).mkdir(parents=True)
    for src, dst in ((3, 7), (6, 3)):             # set 3's recording is now set 7
        shutil.copy(sim_sets_root / "imu" / f"imuRaw{src}.mat", root / "imu" / f"imuRaw{dst}.mat")
        shutil.copy(sim_sets_root / "vicon" / f"viconRot{src}.mat",
                    root / "vicon" / f"viconRot{dst}.mat")
    capsys.readouterr()
    code, out, err = run_main(capsys, "evaluate", root, "--calibration", cal,
                              "--json", tmp_path / "m.json")
    assert code == 0, err
    rows = [ln.split()[0] for ln in out.splitlines() if ln.split()]
    assert "7*" in rows and "3" in rows and "3*" not in rows
    assert json.loads((tmp_path / "m.json").read_text())["in_sample"] == [7]
    old = Calibration.load(cal)
    replace(old, fitted_on=()).save(tmp_path / "old.yaml")
    code, out, err = run_main(capsys, "evaluate", root, "--calibration", tmp_path / "old.yaml",
                              "--json", tmp_path / "o.json")
    assert code == 0, err
    assert json.loads((tmp_path / "o.json").read_text())["in_sample"] == [3]

