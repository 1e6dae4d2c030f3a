"""Loaders of ukf_orientation.core.data.datasets: real recordings and a matrix of bad inputs.

Every bad input must raise DatasetError (never another exception type) with a message
that names the file and says what is wrong.
"""
import re

import numpy as np
import pytest
import scipy.io

from ukf_orientation.core.data import datasets as ds
from ukf_orientation.core.data.datasets import DatasetError
from ukf_orientation.core.errors import UkfOrientationError


# ---- real data -----------------------------------------------------------------------
def test_set1_imu_and_vicon(data_root):
    imu = ds.load_imu(data_root / "imu" / "imuRaw1.mat")
    assert len(imu) == 5645
    assert imu.counts.shape == (5645, 6)
    assert imu.counts.dtype == np.float64
    assert (np.diff(imu.ts) > 0).all()
    assert 0.009 < np.median(np.diff(imu.ts)) < 0.0105            # ~100 Hz
    assert imu.counts.min() >= 0 and imu.counts.max() <= ds.ADC_MAX
    raw = scipy.io.loadmat(data_root / "vicon" / "viconRot1.mat")
    v = ds.load_vicon(data_root / "vicon" / "viconRot1.mat")
    assert len(v) == raw["rots"].shape[2] == raw["ts"].size == 5561
    assert v.dropped == 0
    assert v.rots.shape == (5561, 3, 3) and v.quats.shape == (5561, 4)
    np.testing.assert_allclose(np.linalg.norm(v.quats, axis=1), 1.0, atol=1e-12)


def test_set6_vicon_drops_nan_frames(data_root):
    path = data_root / "vicon" / "viconRot6.mat"
    raw = scipy.io.loadmat(path)
    nan_frames = int((~np.isfinite(raw["rots"])).any(axis=(0, 1)).sum())
    assert nan_frames > 100                                       # ~130 per the data notes
    v = ds.load_vicon(path)
    assert v.dropped == nan_frames
    assert len(v) == raw["rots"].shape[2] - nan_frames
    assert np.isfinite(v.rots).all() and np.isfinite(v.quats).all()
    assert (np.diff(v.ts) > 0).all()


def test_find_sets_and_get_set(data_root):
    numbers = [s.number for s in ds.find_sets(data_root)]
    assert numbers == sorted(numbers) and {1, 2, 3, 4, 5, 6, 11, 12, 13} <= set(numbers)
    with_vicon = [s.number for s in ds.find_sets(data_root, with_vicon=True)]
    assert {1, 2, 3, 4, 5, 6} <= set(with_vicon) and 11 not in with_vicon
    assert ds.get_set(data_root, 3).imu_path.name == "imuRaw3.mat"
    with pytest.raises(DatasetError, match=r"imuRaw99\.mat.*no such file"):
        ds.get_set(data_root, 99)


def test_find_sets_and_get_set_on_a_simulated_root(sim_sets_root, tmp_path):
    """The same on the simulated sets 1-6 plus an IMU-only set 11 (as the real 11-13)."""
    import shutil

    root = tmp_path / "root"
    shutil.copytree(sim_sets_root, root)
    shutil.copy(root / "imu" / "imuRaw3.mat", root / "imu" / "imuRaw11.mat")
    assert [s.number for s in ds.find_sets(root)] == [1, 2, 3, 4, 5, 6, 11]
    assert [s.number for s in ds.find_sets(root, with_vicon=True)] == [1, 2, 3, 4, 5, 6]
    assert ds.get_set(root, 3).imu_path.name == "imuRaw3.mat"
    assert not ds.get_set(root, 11).has_vicon
    with pytest.raises(DatasetError, match=r"imuRaw99\.mat.*no such file"):
        ds.get_set(root, 99)


def test_find_sets_bad_roots(tmp_path):
    with pytest.raises(DatasetError, match="no such data directory"):
        ds.find_sets(tmp_path / "nope")
    with pytest.raises(DatasetError, match="no 'imu' folder"):
        ds.find_sets(tmp_path)
    (tmp_path / "imu").mkdir()
    with pytest.raises(DatasetError, match="no data sets"):
        ds.find_sets(tmp_path)


def test_find_sets_refuses_a_set_number_with_a_leading_zero(tmp_path, capsys):
    from scipy.io import savemat

    from ukf_orientation.cli import main

    (tmp_path / "imu").mkdir()
    savemat(tmp_path / "imu" / "imuRaw1.mat", good_imu())
    savemat(tmp_path / "imu" / "imuRaw01.mat", good_imu())
    with pytest.raises(DatasetError, match=r"imuRaw01.mat: set 1 twice.*imuRaw1.mat"):
        ds.find_sets(tmp_path)
    # Through the command line: one line, exit 2 (it scored set 1 twice before).
    assert main(["evaluate", str(tmp_path)]) == 2
    err = capsys.readouterr().err
    assert "set 1 twice" in err and "Traceback" not in err and err.count("\n") == 1
    (tmp_path / "imu" / "imuRaw1.mat").unlink()
    with pytest.raises(DatasetError, match=r"imuRaw01.mat: .*leading zeros.*rename it imuRaw1.mat"):
        ds.find_sets(tmp_path)
    (tmp_path / "imu" / "imuRaw01.mat").rename(tmp_path / "imu" / "imuRaw1.mat")
    (tmp_path / "vicon").mkdir()
    (tmp_path / "vicon" / "viconRot001.mat").write_bytes(b"")
    with pytest.raises(DatasetError, match=r"viconRot001.mat: .*rename it viconRot1.mat"):
        ds.find_sets(tmp_path)


# ---- helpers for the bad-input matrix ------------------------------------------------
N = 50


def good_imu():
    ts = 1000.0 + 0.01 * np.arange(N)
    vals = np.full((6, N), 500, dtype=np.uint16)
    return {"vals": vals, "ts": ts[None, :]}


def good_vicon(m=N):
    rots = np.repeat(np.eye(3)[:, :, None], m, axis=2)
    return {"rots": rots, "ts": (1000.0 + 0.01 * np.arange(m))[None, :]}


def good_cam(k=3):
    return {"cam": np.zeros((4, 5, 3, k), dtype=np.uint8),
            "ts": (1000.0 + 0.1 * np.arange(k))[None, :]}


def write_mat(tmp_path, name, data):
    path = tmp_path / name
    scipy.io.savemat(path, data)
    return path


def assert_dataset_error(loader, path, *fragments):
    """loader(path) raises DatasetError naming the file and containing every fragment
    (regular expressions, case-insensitive)."""
    try:
        loader(path)
    except DatasetError as exc:
        msg = str(exc)
        assert isinstance(exc, UkfOrientationError)
    except Exception as exc:  # noqa: BLE001 - any other type is the failure under test
        pytest.fail(f"{loader.__name__}({path.name}) raised {type(exc).__name__} "
                    f"instead of DatasetError: {exc}")
    else:
        pytest.fail(f"{loader.__name__}({path.name}) did not raise")
    assert path.name in msg, f"message does not name the file: {msg}"
    assert "\n" not in msg, f"message is not one line: {msg!r}"
    for frag in fragments:
        assert re.search(frag, msg, re.IGNORECASE), f"{frag!r} not in message: {msg}"


LOADERS = {"imu": ds.load_imu, "vicon": ds.load_vicon, "camera": ds.load_camera}


# ---- file-level problems (all three loaders) -----------------------------------------
@pytest.mark.parametrize("kind", sorted(LOADERS))
def test_missing_file(tmp_path, kind):
    assert_dataset_error(LOADERS[kind], tmp_path / "absent.mat", "no such file")


@pytest.mark.parametrize("kind", sorted(LOADERS))
def test_empty_file(tmp_path, kind):
    path = tmp_path / "empty.mat"
    path.write_bytes(b"")
    assert_dataset_error(LOADERS[kind], path, "empty")


@pytest.mark.parametrize("kind", sorted(LOADERS))
def test_directory_instead_of_file(tmp_path, kind):
    path = tmp_path / "adir.mat"
    path.mkdir()
    assert_dataset_error(LOADERS[kind], path, "directory")


@pytest.mark.parametrize("kind", sorted(LOADERS))
def test_text_file_that_is_not_mat(tmp_path, kind):
    path = tmp_path / "notes.mat"
    path.write_text("time,ax,ay,az\n0.0,1,2,3\n" * 20)
    assert_dataset_error(LOADERS[kind], path, "not a readable MATLAB")


@pytest.mark.parametrize("kind", sorted(LOADERS))
def test_random_binary_file(tmp_path, kind):
    path = tmp_path / "noise.mat"
    path.write_bytes(np.random.default_rng(1).integers(0, 256, 4096, dtype=np.uint8).tobytes())
    assert_dataset_error(LOADERS[kind], path, "not a readable MATLAB")


@pytest.mark.parametrize("name,loader", [("imu/imuRaw1.mat", ds.load_imu),
                                         ("vicon/viconRot1.mat", ds.load_vicon)])
@pytest.mark.parametrize("fraction", [0.5, 0.1])
@pytest.mark.parametrize("source", ["simulated", "real"])
def test_truncated_file(request, tmp_path, name, loader, fraction, source):
    """A cut simulated file (what `simulate` writes), and a cut real one (MATLAB's own
    writer; skipped without ../shared)."""
    root = request.getfixturevalue("sim_sets_root" if source == "simulated" else "data_root")
    data = (root / name).read_bytes()
    path = tmp_path / ("cut_" + name.split("/")[1])
    path.write_bytes(data[: int(len(data) * fraction)])
    assert_dataset_error(loader, path, "not a readable MATLAB|truncated")


def test_truncated_header_only(tmp_path):
    path = write_mat(tmp_path, "whole.mat", good_imu())
    cut = tmp_path / "header.mat"
    cut.write_bytes(path.read_bytes()[:100])
    assert_dataset_error(ds.load_imu, cut, "not a readable MATLAB|truncated")


def test_hdf5_file_is_reported(tmp_path):
    # MATLAB v7.3 files are HDF5; the signature is enough for scipy to refuse it.
    path = tmp_path / "v73.mat"
    header = b"MATLAB 7.3 MAT-file, Platform: GLNXA64".ljust(116, b" ") + b"\0" * 8
    path.write_bytes(header + b"\x00\x02IM" + b"\x89HDF\r\n\x1a\n" + b"\0" * 512)
    assert_dataset_error(ds.load_imu, path, "v7.3|HDF5|not a readable")


# ---- missing variables ---------------------------------------------------------------
@pytest.mark.parametrize("kind,data,missing", [
    ("imu", {"ts": good_imu()["ts"]}, "vals"),
    ("imu", {"vals": good_imu()["vals"]}, "ts"),
    ("imu", {"data": good_imu()["vals"], "time": good_imu()["ts"]}, "vals"),
    ("vicon", {"ts": good_vicon()["ts"]}, "rots"),
    ("vicon", {"rots": good_vicon()["rots"]}, "ts"),
    ("camera", {"ts": good_cam()["ts"]}, "cam"),
])
def test_missing_variables(tmp_path, kind, data, missing):
    path = write_mat(tmp_path, f"{kind}_no_{missing}.mat", data)
    assert_dataset_error(LOADERS[kind], path, "missing variable", f"'{missing}'")


def test_missing_variable_lists_what_the_file_has(tmp_path):
    path = write_mat(tmp_path, "renamed.mat", {"data": good_imu()["vals"],
                                               "time": good_imu()["ts"]})
    assert_dataset_error(ds.load_imu, path, "missing variable", "data", "time")


# ---- IMU vals ------------------------------------------------------------------------
@pytest.mark.parametrize("shape", [(5, N), (N, 6), (7, N), (6, N, 2)])
def test_imu_vals_wrong_shape(tmp_path, shape):
    d = good_imu()
    d["vals"] = np.full(shape, 500, dtype=np.uint16)
    path = write_mat(tmp_path, "shape.mat", d)
    assert_dataset_error(ds.load_imu, path, "'vals'", r"6×N", re.escape(str(shape)))


@pytest.mark.parametrize("label,vals", [
    ("strings", np.array(["abcdef"] * 6)),
    ("cell", np.array([np.zeros(3), "x", 1.0, np.ones(2), "z", "y"], dtype=object)),
    ("struct", {"a": np.zeros((6, N))}),
    ("complex", np.full((6, N), 500 + 1j)),
])
def test_imu_vals_wrong_dtype(tmp_path, label, vals):
    d = good_imu()
    d["vals"] = vals
    path = write_mat(tmp_path, f"dtype_{label}.mat", d)
    assert_dataset_error(ds.load_imu, path, "'vals'", "numeric")


@pytest.mark.parametrize("bad", [np.nan, np.inf, -np.inf])
def test_imu_vals_non_finite(tmp_path, bad):
    d = good_imu()
    vals = d["vals"].astype(np.float64)
    vals[2, 17] = bad
    d["vals"] = vals
    path = write_mat(tmp_path, "nonfinite.mat", d)
    assert_dataset_error(ds.load_imu, path, "'vals'", "non-finite", "sample 17")


@pytest.mark.parametrize("bad", [-1.0, 1024.0, 65535.0, 0.5e6])
def test_imu_vals_out_of_adc_range(tmp_path, bad):
    d = good_imu()
    vals = d["vals"].astype(np.float64)
    vals[0, 3] = bad
    d["vals"] = vals
    path = write_mat(tmp_path, "range.mat", d)
    assert_dataset_error(ds.load_imu, path, "'vals'", r"\[0, 1023\]")


def test_imu_vals_edge_values_are_accepted(tmp_path):
    d = good_imu()
    d["vals"][0, 0] = 0
    d["vals"][1, 0] = 1023
    imu = ds.load_imu(write_mat(tmp_path, "edges.mat", d))
    assert imu.counts[0, 0] == 0 and imu.counts[0, 1] == 1023


@pytest.mark.parametrize("key,value", [
    ("vals", np.zeros((6, 0), dtype=np.uint16)),
    ("vals", np.zeros((0, 0))),
    ("ts", np.zeros((1, 0))),
])
def test_imu_empty_arrays(tmp_path, key, value):
    d = good_imu()
    d[key] = value
    path = write_mat(tmp_path, f"empty_{key}.mat", d)
    assert_dataset_error(ds.load_imu, path, f"'{key}'", "empty")


# ---- stamps --------------------------------------------------------------------------
@pytest.mark.parametrize("n_ts", [N - 1, N + 5, 1])
def test_imu_ts_length_mismatch(tmp_path, n_ts):
    d = good_imu()
    d["ts"] = (1000.0 + 0.01 * np.arange(n_ts))[None, :]
    path = write_mat(tmp_path, "tslen.mat", d)
    assert_dataset_error(ds.load_imu, path, "'ts'", f"{n_ts} stamps", f"{N} samples")


def test_imu_ts_wrong_shape(tmp_path):
    d = good_imu()
    d["ts"] = d["ts"].reshape(2, N // 2)
    path = write_mat(tmp_path, "ts2d.mat", d)
    assert_dataset_error(ds.load_imu, path, "'ts'", "1×N")


@pytest.mark.parametrize("how,word", [("repeat", "repeats"), ("back", "goes back")])
def test_imu_ts_not_increasing(tmp_path, how, word):
    d = good_imu()
    ts = d["ts"].copy()
    ts[0, 10] = ts[0, 9] if how == "repeat" else ts[0, 9] - 0.5
    d["ts"] = ts
    path = write_mat(tmp_path, f"ts_{how}.mat", d)
    assert_dataset_error(ds.load_imu, path, "'ts'", "increase strictly", word, "index 10")


def test_imu_ts_non_finite(tmp_path):
    d = good_imu()
    d["ts"] = d["ts"].copy()
    d["ts"][0, 4] = np.nan
    path = write_mat(tmp_path, "ts_nan.mat", d)
    assert_dataset_error(ds.load_imu, path, "'ts'", "non-finite")


def test_imu_ts_strings(tmp_path):
    d = good_imu()
    d["ts"] = np.array(["yesterday"])
    path = write_mat(tmp_path, "ts_str.mat", d)
    assert_dataset_error(ds.load_imu, path, "'ts'", "numeric")


# ---- Vicon ---------------------------------------------------------------------------
def test_vicon_good_synthetic(tmp_path):
    v = ds.load_vicon(write_mat(tmp_path, "ok.mat", good_vicon()))
    assert len(v) == N and v.dropped == 0
    np.testing.assert_allclose(v.quats, np.tile([1.0, 0, 0, 0], (N, 1)))


@pytest.mark.parametrize("label,frame", [
    ("scaled", 2.0 * np.eye(3)),
    ("reflection", np.diag([1.0, 1.0, -1.0])),
    ("sheared", np.array([[1.0, 0.3, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]])),
    ("zeros", np.zeros((3, 3))),
])
def test_vicon_non_rotation_matrices(tmp_path, label, frame):
    d = good_vicon()
    d["rots"] = d["rots"].copy()
    d["rots"][:, :, 7] = frame
    path = write_mat(tmp_path, f"rot_{label}.mat", d)
    assert_dataset_error(ds.load_vicon, path, "'rots'", "frame 7", "not a rotation matrix")


@pytest.mark.parametrize("shape", [(3, 4, N), (9, N), (3, 3, 3, N)])
def test_vicon_rots_wrong_shape(tmp_path, shape):
    d = good_vicon()
    d["rots"] = np.zeros(shape)
    path = write_mat(tmp_path, "rshape.mat", d)
    assert_dataset_error(ds.load_vicon, path, "'rots'", r"3×3×M")


def test_vicon_rots_wrong_dtype(tmp_path):
    d = good_vicon()
    d["rots"] = np.array(["not", "a", "rotation"])
    path = write_mat(tmp_path, "rstr.mat", d)
    assert_dataset_error(ds.load_vicon, path, "'rots'", "numeric")


def test_vicon_empty(tmp_path):
    d = good_vicon()
    d["rots"] = np.zeros((3, 3, 0))
    d["ts"] = np.zeros((1, 0))
    path = write_mat(tmp_path, "vempty.mat", d)
    assert_dataset_error(ds.load_vicon, path, "'rots'", "empty")


def test_vicon_all_nan(tmp_path):
    d = good_vicon()
    d["rots"] = np.full((3, 3, N), np.nan)
    path = write_mat(tmp_path, "vnan.mat", d)
    assert_dataset_error(ds.load_vicon, path, "non-finite")


def test_vicon_nan_frames_are_dropped(tmp_path):
    d = good_vicon()
    d["rots"] = d["rots"].copy()
    d["rots"][:, :, [3, 4, 20]] = np.nan
    v = ds.load_vicon(write_mat(tmp_path, "vsome.mat", d))
    assert len(v) == N - 3 and v.dropped == 3


def test_vicon_ts_length_mismatch(tmp_path):
    d = good_vicon()
    d["ts"] = d["ts"][:, :-2]
    path = write_mat(tmp_path, "vts.mat", d)
    assert_dataset_error(ds.load_vicon, path, "'ts'", f"{N - 2} stamps", f"{N} frames")


def test_vicon_ts_wrong_shape(tmp_path):
    d = good_vicon()
    d["ts"] = d["ts"].reshape(2, N // 2)
    path = write_mat(tmp_path, "vts2d.mat", d)
    assert_dataset_error(ds.load_vicon, path, "'ts'", "1×N")


@pytest.mark.parametrize("how,word", [("repeat", "repeats"), ("back", "goes back")])
def test_vicon_ts_not_increasing(tmp_path, how, word):
    d = good_vicon()
    ts = d["ts"].copy()
    ts[0, 30] = ts[0, 29] if how == "repeat" else ts[0, 29] - 1.0
    d["ts"] = ts
    path = write_mat(tmp_path, f"vts_{how}.mat", d)
    assert_dataset_error(ds.load_vicon, path, "'ts'", "increase strictly", word)


# ---- camera --------------------------------------------------------------------------
def test_camera_good_synthetic(tmp_path):
    cam = ds.load_camera(write_mat(tmp_path, "cam_ok.mat", good_cam(4)))
    assert len(cam) == 4 and cam.frames.shape == (4, 4, 5, 3)
    assert cam.frames.dtype == np.uint8


@pytest.mark.parametrize("channels", [1, 4])
def test_camera_wrong_channel_count(tmp_path, channels):
    d = good_cam()
    d["cam"] = np.zeros((4, 5, channels, 3), dtype=np.uint8)
    path = write_mat(tmp_path, f"cam_{channels}ch.mat", d)
    assert_dataset_error(ds.load_camera, path, "'cam'", r"H×W×3×K")


def test_camera_grayscale_2d(tmp_path):
    d = good_cam()
    d["cam"] = np.zeros((4, 5), dtype=np.uint8)
    d["ts"] = np.array([[1.0]])
    path = write_mat(tmp_path, "cam_gray.mat", d)
    assert_dataset_error(ds.load_camera, path, "'cam'", r"H×W×3×K")


@pytest.mark.parametrize("label,cam", [
    ("float", np.zeros((4, 5, 3, 3))),
    ("uint16", np.zeros((4, 5, 3, 3), dtype=np.uint16)),
    ("strings", np.array(["frame"])),
])
def test_camera_not_uint8(tmp_path, label, cam):
    d = good_cam()
    d["cam"] = cam
    path = write_mat(tmp_path, f"cam_{label}.mat", d)
    assert_dataset_error(ds.load_camera, path, "'cam'", "uint8")


def test_camera_empty(tmp_path):
    d = good_cam()
    d["cam"] = np.zeros((4, 5, 3, 0), dtype=np.uint8)
    d["ts"] = np.zeros((1, 0))
    path = write_mat(tmp_path, "cam_empty.mat", d)
    assert_dataset_error(ds.load_camera, path, "'cam'", "empty")


def test_camera_ts_mismatch(tmp_path):
    d = good_cam(3)
    d["ts"] = d["ts"][:, :2]
    path = write_mat(tmp_path, "cam_ts.mat", d)
    assert_dataset_error(ds.load_camera, path, "'ts'", "2 stamps", "3 samples")
