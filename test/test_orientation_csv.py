"""One reader for every orientation CSV a command takes (``evaluate BAG --estimate``,
``stitch --orientation``, ``pano-eval --orientations/--truth``): what one refuses, all
refuse, in one line, with no numpy warning before it (issue 19: ``evaluate BAG --estimate``
with all-zero quaternions printed a numpy warning and a table of ``nan``, exit 0, where
``stitch`` and ``pano-eval`` refused the file; a header-only CSV printed a numpy
UserWarning before the error). Real files, the command line in-process."""
from __future__ import annotations

import warnings

import pytest

from ukf_orientation.cli import main as cli_main


@pytest.fixture(scope="module")
def bag(sim_sets_root, tmp_path_factory):
    out = tmp_path_factory.mktemp("csv") / "bag"
    assert cli_main(["convert", str(sim_sets_root), "--set", "1", "-o", str(out),
                     "--no-camera", "--duration", "5"]) == 0
    return out


def run_quietly(capsys, *argv):
    """The command's exit code, output and error, and every Python warning it raised."""
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        code = cli_main([str(a) for a in argv])
    out, err = capsys.readouterr()
    return code, out, err, [str(w.message) for w in caught]


@pytest.fixture(scope="module")
def zeroed(bag, tmp_path_factory):
    """The bag's own estimate (its stamps overlap the ground truth) with every quaternion
    written as 0,0,0,0."""
    d = tmp_path_factory.mktemp("zeroed")
    assert cli_main(["estimate", str(bag), "-o", str(d / "est.csv")]) == 0
    lines = (d / "est.csv").read_text().splitlines()
    return "".join(ln.split(",")[0] + ",0,0,0,0\n" for ln in lines[1:])


@pytest.mark.parametrize("body, fragment", [
    ("zeroed", "zero quaternion"),
    ("", "holds no orientations"),
    ("\n\n", "holds no orientations"),
], ids=["all-zero quaternions", "header only", "blank lines"])
def test_every_command_refuses_the_same_bad_csv(bag, zeroed, sim_root, tmp_path, capsys,
                                                body, fragment):
    csv = tmp_path / "bad.csv"
    csv.write_text("stamp,qx,qy,qz,qw\n" + (zeroed if body == "zeroed" else body))
    commands = [["evaluate", bag, "--estimate", csv],
                ["stitch", sim_root, "--set", "1", "--orientation", csv, "-o",
                 tmp_path / "p.png"],
                ["pano-eval", sim_root / "texture.png", sim_root / "texture.png",
                 "--orientations", csv, "--truth", csv]]
    for argv in commands:
        code, out, err, caught = run_quietly(capsys, *argv)
        assert code == 2, (argv[0], out, err)
        assert fragment in err and str(csv) in err and len(err.strip().splitlines()) == 1, err
        assert "nan" not in out and not caught, (argv[0], out, caught)


def test_evaluate_names_a_bag_in_full(bag, tmp_path, capsys):
    """The table's first column cut a bag's name to its last 6 characters ("onmono",
    "ckjump": two bags that could not be told apart)."""
    import shutil

    names = ["imu_recorded_on_the_bench_in_mono", "imu_recorded_on_the_bench_timejump"]
    for name in names:
        shutil.copytree(bag, tmp_path / name)
        code, out, err, _ = run_quietly(capsys, "evaluate", tmp_path / name)
        assert code == 0, err
        lines = out.splitlines()
        head = next(i for i, ln in enumerate(lines) if "roll" in ln.split())
        assert lines[head].split()[0] == "bag" and lines[head + 1].split()[0] == name, out
        # the columns stay aligned under their headings
        assert lines[head].index("samples") + len("samples") == len(lines[head + 1].rstrip())


def test_evaluate_and_pano_eval_say_which_side_they_count(sim_root, tmp_path, capsys):
    """Issue 28, item 11: the same estimate against the same Vicon file was "5998
    compared" in ``pano-eval --orientations --truth`` and "5999" samples in ``evaluate``,
    with nothing to say why: evaluate scores at the truth's stamps (the estimate
    interpolated), pano-eval at the orientations' (the truth interpolated; its orientations
    are usually one per camera frame). Each now says which side it counts; the numbers are
    those counts, computed here from the files."""
    import json

    import numpy as np

    from ukf_orientation.commands.evaluate import read_estimate_csv
    from ukf_orientation.core.data.datasets import load_vicon

    est, js = tmp_path / "est.csv", tmp_path / "m.json"
    vicon = sim_root / "vicon" / "viconRot1.mat"
    assert cli_main(["estimate", str(sim_root / "imu" / "imuRaw1.mat"), "-o", str(est)]) == 0
    code, out, err, _ = run_quietly(capsys, "evaluate", sim_root, "--json", js)
    assert code == 0, err
    assert "samples: the ground-truth samples scored (those stamped within the estimate's" \
           in out, out
    code, pano_out, err, _ = run_quietly(capsys, "pano-eval", sim_root / "texture.png",
                                         sim_root / "texture.png", "--orientations", est,
                                         "--truth", vicon)
    assert code == 0, err
    ts, _ = read_estimate_csv(est)
    vt = load_vicon(vicon).ts
    truth_n = int(((vt >= ts[0]) & (vt <= ts[-1])).sum())
    est_n = int(((ts >= vt[0]) & (ts <= vt[-1])).sum())
    assert json.loads(js.read_text())["sets"]["1"]["samples"] == truth_n
    assert (f"{est_n} of its orientations compared (those stamped within the truth's span"
            in pano_out), pano_out
    assert truth_n != est_n              # two counts of one pair of files, each named
