"""One output policy for every command and node (issue 19, "data destroyed"): an output
is never an input, never another output of the same run, never replaced through a link;
nothing replaces a file the package did not write unless the user says so (``--force``,
the stitcher's ``overwrite``); every writer writes under a temporary name of its own.

Real files, the real command line in-process, real rclpy nodes on a fresh context.
"""
from __future__ import annotations

import hashlib
from pathlib import Path

import pytest


def digest(path: Path) -> str:
    return hashlib.md5(path.read_bytes()).hexdigest()


# ---- temporary names: one per writer -------------------------------------------------------

def test_two_writers_of_one_path_both_finish(tmp_path):
    """Every writer used the temporary name ``.NAME.partial.EXT``: the second writer's
    rename took the first one's file away and the first failed with "No such file or
    directory" (two stitchers on one output_path lost an 83-frame panorama). Each writer
    now has its own; both complete, the last rename wins, nothing is left behind."""
    from ukf_orientation.core.atomic import atomic_open, atomic_path

    target = tmp_path / "panorama.png"
    with atomic_path(target) as first:
        first.write_bytes(b"first writer, 83 frames")
        with atomic_open(target, "wb") as second:       # another writer, same target
            second.write(b"second writer")
        assert first.read_bytes() == b"first writer, 83 frames"   # untouched by the other
    assert target.read_bytes() == b"first writer, 83 frames"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["panorama.png"]
    # An error in one writer removes only its own temporary file.
    with pytest.raises(RuntimeError):
        with atomic_path(target) as tmp:
            tmp.write_bytes(b"half")
            with atomic_open(target, "wb") as other:
                other.write(b"whole")
            raise RuntimeError("the first writer fails")
    assert target.read_bytes() == b"whole"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["panorama.png"]


# ---- the command line: outputs of one run, inputs, links, files it did not write ----------

def run_cli(capsys, *argv):
    from ukf_orientation.cli import main as cli_main

    code = cli_main([str(a) for a in argv])
    out, err = capsys.readouterr()
    return code, out, err


@pytest.fixture
def root(sim_root, tmp_path) -> Path:
    """A copy of the simulated root (texture, camera, Vicon) that a broken check may
    destroy; never ../shared."""
    import shutil

    dst = tmp_path / "root"
    shutil.copytree(sim_root, dst)
    return dst


def refused(capsys, argv, *fragments, untouched=()):
    """The command stops with one line naming the problem, exit 2, and every file in
    ``untouched`` is as it was (or still absent)."""
    before = {p: (digest(p) if p.exists() else None) for p in untouched}
    code, out, err = run_cli(capsys, *argv)
    assert code == 2, (out, err)
    assert "Traceback" not in err and len(err.strip().splitlines()) == 1, err
    for f in fragments:
        assert f in err, err
    for p, d in before.items():
        assert (digest(p) if p.exists() else None) == d, p
    return err


STITCH = ["stitch", None, "--set", "1", "--vicon", "--every", "30", "--canvas", "256x128"]


def stitch_argv(root, *more):
    return [STITCH[0], root, *STITCH[2:], *more]


def test_stitch_outputs_never_clobber_each_other_or_inputs(root, tmp_path, capsys):
    """``--refined-orientations X.png -o X.png``: the CSV replaced the panorama and the
    summary still named the PNG; ``--refined-orientations Y_mask.png -o Y.png`` replaced
    the mask; ``--orientation Z_mask.png -o Z.png``: the mask overwrote the input CSV. The
    derived mask was never checked."""
    x = tmp_path / "X.png"
    refused(capsys, stitch_argv(root, "--refined-orientations", x, "-o", x),
            "is also the panorama PNG", untouched=[x])
    y, y_mask = tmp_path / "Y.png", tmp_path / "Y_mask.png"
    refused(capsys, stitch_argv(root, "--refined-orientations", y_mask, "-o", y),
            "is also the coverage mask", untouched=[y, y_mask])
    # An estimate CSV that happens to be called Z_mask.png is an input: never the mask.
    z_mask = tmp_path / "Z_mask.png"
    code, _, err = run_cli(capsys, "estimate", root / "imu" / "imuRaw1.mat", "-o",
                           tmp_path / "est.csv")
    assert code == 0, err
    z_mask.write_bytes((tmp_path / "est.csv").read_bytes())
    z = tmp_path / "Z.png"
    refused(capsys, ["stitch", root, "--set", "1", "--orientation", z_mask, "--every", "30",
                     "--canvas", "256x128", "-o", z], "is an input", untouched=[z_mask, z])
    # The same outputs under their own names are fine, and they can be written again.
    for _ in range(2):
        code, out, err = run_cli(capsys, *stitch_argv(
            root, "--refined-orientations", tmp_path / "used.csv", "-o", tmp_path / "ok.png"))
        assert code == 0, err
    assert (tmp_path / "ok_mask.png").is_file() and (tmp_path / "used.csv").is_file()


def test_pano_eval_never_writes_over_the_mask_it_reads(root, tmp_path, capsys):
    pano = tmp_path / "P.png"
    code, _, err = run_cli(capsys, *stitch_argv(root, "-o", pano))
    assert code == 0, err
    mask = tmp_path / "P_mask.png"
    refused(capsys, ["pano-eval", pano, root / "texture.png", "--json", mask],
            "is an input", untouched=[mask])
    refused(capsys, ["pano-eval", pano, root / "texture.png", "--mask", mask, "--json", mask],
            "is an input", untouched=[mask])


def test_no_command_replaces_a_file_it_did_not_write_without_force(root, tmp_path, capsys):
    """Nothing replaces a file the package did not write unless the user says so; what the
    package wrote (the same kind of output) is replaced as before."""
    imu = root / "imu" / "imuRaw1.mat"
    theirs = tmp_path / "theirs.csv"
    theirs.write_text("somebody's numbers\n1,2,3\n")
    refused(capsys, ["estimate", imu, "-o", theirs], "not written by ukf_orientation",
            "--force", untouched=[theirs])
    code, _, err = run_cli(capsys, "estimate", imu, "-o", theirs, "--force")
    assert code == 0, err
    assert theirs.read_text().startswith("stamp,qx,qy,qz,qw")
    code, _, err = run_cli(capsys, "estimate", imu, "-o", theirs)     # ours now: replaced
    assert code == 0, err
    # A PNG of someone else's (here: a copy of the simulator's texture) is not a panorama.
    other = tmp_path / "holiday.png"
    other.write_bytes((root / "texture.png").read_bytes())
    refused(capsys, stitch_argv(root, "-o", other), "not written by ukf_orientation",
            untouched=[other, tmp_path / "holiday_mask.png"])
    # JSON and calibration YAML alike.
    notes = tmp_path / "notes.json"
    notes.write_text('{"mine": 1}\n')
    refused(capsys, ["evaluate", root, "--json", notes], "not written by ukf_orientation",
            untouched=[notes])
    code, _, err = run_cli(capsys, "evaluate", root, "--json", tmp_path / "m.json")
    assert code == 0, err
    code, _, err = run_cli(capsys, "evaluate", root, "--json", tmp_path / "m.json")
    assert code == 0, err
    cal = tmp_path / "cal.yaml"
    cal.write_text("my: settings\n")
    refused(capsys, ["calibrate", root, "-o", cal], "not written by ukf_orientation",
            untouched=[cal])


def test_the_profile_is_an_input_of_every_command_that_reads_it(root, tmp_path, capsys):
    """Issue 28, item 1: ``--profile p.yaml -o p.yaml --force`` (or ``--json p.yaml``)
    replaced the profile the command had just read: ``--profile FILE`` was not counted as
    an input. Each command now refuses in one line and the profile is untouched."""
    import shutil

    from ukf_orientation.core.filter.profiles import find_profile

    prof = tmp_path / "p.yaml"
    shutil.copyfile(find_profile("ese650"), prof)
    imu = root / "imu" / "imuRaw1.mat"
    refused(capsys, ["estimate", imu, "--profile", prof, "-o", prof, "--force"],
            "is an input", untouched=[prof])
    refused(capsys, ["evaluate", root, "--profile", prof, "--json", prof, "--force"],
            "is an input", untouched=[prof])
    refused(capsys, ["stitch", root, "--set", "1", "--every", "30", "--canvas", "256x128",
                     "--profile", prof, "--refined-orientations", prof, "-o",
                     tmp_path / "pano.png", "--force"], "is an input", untouched=[prof])
    # Another spelling of the same file (a link to it) is the same input.
    link = tmp_path / "link.yaml"
    link.symlink_to(prof)
    refused(capsys, ["estimate", imu, "--profile", link, "-o", prof, "--force"],
            "is an input", untouched=[prof])
    # run: a profile sitting where the run writes orientation.csv.
    out = tmp_path / "out"
    out.mkdir()
    csv = out / "orientation.csv"
    shutil.copyfile(prof, csv)
    refused(capsys, ["run", root, "--set", "1", "--out", out, "--profile", csv, "--force"],
            "is an input", untouched=[csv])


def test_the_refusal_names_each_kind_of_output_in_english(root, tmp_path, capsys):
    """Issue 28, item 11: "was not written by ukf_orientation as a orientations" (and "as
    a metrics"): each kind is now said as a noun with its article."""
    from ukf_orientation.core.outputs import KINDS, output_problem

    theirs = tmp_path / "theirs.csv"
    theirs.write_text("somebody's numbers\n")
    err = refused(capsys, ["estimate", root / "imu" / "imuRaw1.mat", "-o", theirs],
                  untouched=[theirs])
    assert "as an orientation CSV;" in err, err
    for kind in KINDS:
        text = output_problem(theirs, "output", kind)
        phrase = text.split("written by ukf_orientation as ")[1].split(";")[0]
        article, noun = phrase.split(" ", 1)
        assert article == ("an" if noun[0] in "aeiouAEIOU" else "a"), text
        assert noun.split()[-1] in ("PNG", "CSV", "JSON", "YAML"), text


def test_no_output_is_replaced_through_a_symbolic_link(root, tmp_path, capsys):
    """A link at the output's path: writing would replace the link, and the file the user
    linked (here the simulator's texture) would silently stop being what it points to."""
    link = tmp_path / "pano.png"
    link.symlink_to(root / "texture.png")
    refused(capsys, stitch_argv(root, "-o", link, "--force"), "symbolic link",
            untouched=[root / "texture.png"])
    assert link.is_symlink()
    est = tmp_path / "est.csv"
    est.symlink_to(tmp_path / "elsewhere.csv")
    refused(capsys, ["estimate", root / "imu" / "imuRaw1.mat", "-o", est, "--force"],
            "symbolic link")
    assert est.is_symlink() and not (tmp_path / "elsewhere.csv").exists()


# ---- the stitcher node ----------------------------------------------------------------------

def stitcher(ctx, **params):
    from rclpy.parameter import Parameter

    from ukf_orientation.nodes.stitcher_node import StitcherNode

    values = dict(canvas_width=128, canvas_height=64, publish_rate=0.0, refine=False,
                  diagnostics_period=0.0)
    values.update(params)
    return StitcherNode(context=ctx, namespace=f"/t_out_{id(values)}",
                        parameter_overrides=[Parameter(k, value=v) for k, v in values.items()])


def test_the_stitcher_never_replaces_a_file_it_did_not_write(ros_context, root, tmp_path):
    """``ros2 param set /stitcher output_path <data root>/texture.png`` + ``~/save``
    replaced the simulator's texture, through a symbolic link too, while the stitch command
    refused the same path."""
    from rclpy.parameter import Parameter

    from ukf_orientation.nodes._common import NodeError

    texture = root / "texture.png"
    before = digest(texture)
    with pytest.raises(NodeError, match="overwrite"):
        stitcher(ros_context, output_path=str(texture))
    link = tmp_path / "link.png"
    link.symlink_to(texture)
    node = stitcher(ros_context, output_path=str(tmp_path / "pano.png"))
    try:
        for value in (texture, link):
            r = node.set_parameters([Parameter("output_path", value=str(value))])[0]
            assert not r.successful and ("overwrite" in r.reason or "link" in r.reason), r
        # overwrite: a file somebody else wrote may go, a link never does.
        r = node.set_parameters([Parameter("overwrite", value=True),
                                 Parameter("output_path", value=str(link))])
        assert not all(x.successful for x in r) and "symbolic link" in r[-1].reason, r
        assert node.output_path == str(tmp_path / "pano.png")
        # Its own panorama is replaced as often as it likes.
        assert node.save() and node.save()
        # A file put at output_path after it was set: ~/save says so, writes nothing.
        (tmp_path / "pano.png").write_bytes(b"a file of somebody else")
        node.set_parameters([Parameter("overwrite", value=False)])
        with pytest.raises(NodeError, match="overwrite"):
            node.save()
        assert (tmp_path / "pano.png").read_bytes() == b"a file of somebody else"
        r = node.set_parameters([Parameter("overwrite", value=True)])[0]
        assert r.successful and node.save()
        assert (tmp_path / "pano.png").read_bytes()[:4] == b"\x89PNG"
    finally:
        node.destroy_node()
    assert digest(texture) == before and link.is_symlink()


# ---- run: its files under the policy, the panorama logged under its final name -----------

def _camera_root(src: Path, root: Path, frames: int = 8) -> Path:
    """Set 1's IMU and Vicon of ``src`` (symlinked) with synthetic 320x240 frames."""
    import numpy as np
    import scipy.io

    from ukf_orientation.core.data.datasets import get_set

    for sub, name in (("imu", "imuRaw1.mat"), ("vicon", "viconRot1.mat")):
        (root / sub).mkdir(parents=True)
        (root / sub / name).symlink_to(src / sub / name)
    (root / "cam").mkdir()
    ts = get_set(src, 1).imu().ts
    cam = np.random.default_rng(0).integers(0, 256, (240, 320, 3, frames), dtype=np.uint8)
    scipy.io.savemat(root / "cam" / "cam1.mat",
                     {"cam": cam, "ts": ts[200 + 50 * np.arange(frames)][None, :]})
    return root


def test_run_keeps_foreign_files_and_logs_the_panorama_it_wrote(sim_sets_root, tmp_path,
                                                                monkeypatch, capfd):
    """``run`` replaced any orientation.csv / panorama.png in --out, and its stitcher logged
    "wrote …/.panorama.partial.png" (the name it had before run renamed it)."""
    import os

    from ukf_orientation.cli import main as cli_main
    from ukf_orientation.core.outputs import png_text

    pytest.importorskip("ukf_orientation.nodes.stitcher_node")
    monkeypatch.setenv("ROS_DOMAIN_ID", str(150 + os.getpid() % 80))   # as test_run
    root = _camera_root(sim_sets_root, tmp_path / "data")
    out = tmp_path / "out"
    out.mkdir()
    png = out / "panorama.png"
    png.write_bytes(b"somebody's picture")
    argv = ["run", str(root), "--set", "1", "--out", str(out), "--max-samples", "700",
            "--timeout", "60"]
    assert cli_main(argv) == 2
    err = capfd.readouterr().err
    assert "not written by ukf_orientation" in err and "--force" in err, err
    assert png.read_bytes() == b"somebody's picture"
    assert not (out / "orientation.csv").exists()
    assert cli_main(argv + ["--force"]) == 0
    text = "".join(capfd.readouterr())
    assert f"wrote {png.resolve()}" in text and "partial" not in text, text
    assert f"panorama: {png}" in text, text
    assert png_text(png).get("ukf_orientation") == "panorama"
    # Its own files are replaced by the next run without --force.
    assert cli_main(argv) == 0


def test_run_checks_orientation_csv_again_when_it_writes_it(sim_sets_root, tmp_path, capfd):
    """Issue 28, item 2: ``run --out DIR`` checked ``orientation.csv`` only at its start;
    a file that appeared there during the run was replaced when the run completed. It is
    now checked again at write time, as the panorama is: kept, the run fails in one line
    naming it, and the orientations stay in the recorder's partial file. A real run (real
    nodes in one process); the file is written as soon as the recorder's partial file
    exists (the run has started, the replay of 3 s at rate 1 has not ended)."""
    import threading
    import time

    from ukf_orientation.cli import main as cli_main

    out = tmp_path / "out"
    out.mkdir()
    csv = out / "orientation.csv"
    theirs = b"somebody's numbers, written during the run\n"
    stop = threading.Event()

    def put_file_there() -> None:
        while not stop.is_set():
            if any(out.glob(".orientation.*.partial.csv")):
                csv.write_bytes(theirs)
                return
            time.sleep(0.001)              # polling for the condition, not a fixed wait

    writer = threading.Thread(target=put_file_there, daemon=True)
    writer.start()
    try:
        code = cli_main(["run", str(sim_sets_root), "--set", "1", "--out", str(out),
                         "--max-samples", "300", "--rate", "1", "--timeout", "60"])
    finally:
        stop.set()
        writer.join(5.0)
    err = capfd.readouterr().err
    assert code == 1, err
    lines = [ln for ln in err.splitlines() if "error:" in ln]
    assert len(lines) == 1 and "orientation.csv not written" in lines[0], err
    assert "not written by ukf_orientation" in lines[0] and "Traceback" not in err, err
    assert csv.read_bytes() == theirs
    partial = list(out.glob(".orientation.*.partial.csv"))
    assert len(partial) == 1 and partial[0].name in lines[0], err
    assert len(partial[0].read_text().splitlines()) == 301      # header + every sample


# ---- memory: refused up front with the figure -------------------------------------------

def test_stitch_refuses_a_canvas_it_has_no_memory_for(sim_root, tmp_path):
    """``stitch --canvas 16384x8192 --refine`` under a memory limit ended in an
    ``_ArrayMemoryError`` (or OpenCV "Insufficient memory") traceback after loading
    everything; now the memory is estimated first and the canvas refused with the figure.
    A real address-space limit (RLIMIT_AS) on a real process."""
    import os
    import subprocess
    import sys

    out = tmp_path / "pano.png"
    code = ("import resource, sys\n"
            "resource.setrlimit(resource.RLIMIT_AS, (3_500_000_000, 3_500_000_000))\n"
            "from ukf_orientation.cli import main\n"
            f"sys.exit(main(['stitch', {str(sim_root)!r}, '--set', '1', '--vicon', "
            f"'--canvas', '16384x8192', '--refine', '-o', {str(out)!r}]))\n")
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                          timeout=300, env=dict(os.environ))
    assert proc.returncode == 2, proc.stderr[-2000:]
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in proc.stderr, proc.stderr[-2000:]
    assert "--canvas 16384x8192 with --refine needs about" in lines[0], lines
    assert "address-space limit (ulimit -v) of 3.5 GB" in lines[0] and "fits" in lines[0]
    assert not out.exists()


# ---- no "nan" in what a user reads -----------------------------------------------------------

def test_textureless_frames_say_no_features_not_nan(root, tmp_path, capsys):
    """Textureless frames: stitch --refine said "ray residual nan -> nan deg RMS" and
    pano-eval "rot-aligned nan nan rotation nan deg"; both now say there were no features.
    The simulated set with its camera frames replaced by flat grey ones (a real camN.mat)."""
    import cv2
    import numpy as np
    import scipy.io

    cam = root / "cam" / "cam1.mat"
    m = scipy.io.loadmat(cam)
    scipy.io.savemat(cam, {"cam": np.full_like(m["cam"], 128), "ts": m["ts"]})
    grey = tmp_path / "grey.png"
    cv2.imwrite(str(grey), np.full((256, 512, 3), 128, np.uint8))
    pano = tmp_path / "flat.png"
    code, out, err = run_cli(capsys, *stitch_argv(root, "--refine", "-o", pano))
    assert code == 0, err
    assert "ray residual: no features" in out and "nan" not in out, out
    code, out, err = run_cli(capsys, "pano-eval", pano, grey, "--json", tmp_path / "m.json")
    assert code == 0, err
    assert "rot-aligned  no features" in out and "nan" not in out, out
    assert "NaN" not in (tmp_path / "m.json").read_text()
