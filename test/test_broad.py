"""The BROAD loader (ukf_orientation.core.data.broad).

Small synthetic trials are written to tmp_path; the real trials are loaded from
``../shared/data/broad`` (``UKF_BROAD_ROOT`` overrides it) when they are there. Every bad
input must raise BroadError with a message that names the file and what is wrong.
"""
import os
from pathlib import Path

import numpy as np
import pytest

from ukf_orientation.core import quaternion as quat
from ukf_orientation.core.data import broad
from ukf_orientation.core.data.broad import BroadError
from ukf_orientation.core.errors import UkfOrientationError

FS = 285.714


def _arrays(n=200, seed=0):
    rng = np.random.default_rng(seed)
    q = quat.normalize(rng.normal(size=(n, 4))).astype(np.float32)
    q[:5] = np.nan                                   # truth lost at the start
    movement = np.zeros(n, dtype=bool)
    movement[50:120] = True
    movement[140:180] = True
    return {
        "imu_gyr": rng.normal(0.0, 0.1, (n, 3)).astype(np.float32),
        "imu_acc": (rng.normal(0.0, 0.1, (n, 3)) + [0.0, 0.0, 9.81]).astype(np.float32),
        "imu_mag": rng.normal(0.0, 30.0, (n, 3)).astype(np.float32),
        "opt_quat": q,
        "opt_pos": rng.normal(0.0, 0.2, (n, 3)).astype(np.float32),
        "movement": movement,
        "fs": np.float64(FS),
        "info": np.array("Trial: a synthetic one"),
    }


def _write(folder: Path, name: str, **changes) -> Path:
    arrays = _arrays()
    for k, v in changes.items():
        if v is None:
            arrays.pop(k)
        else:
            arrays[k] = v
    folder.mkdir(parents=True, exist_ok=True)
    path = folder / name
    np.savez(path, **arrays)
    return path


# ---- loader: round trip ----------------------------------------------------------------------
def test_a_trial_round_trips_into_the_cores_conventions(tmp_path):
    arrays = _arrays()
    path = _write(tmp_path, "05_undisturbed_slow_rotation_with_breaks_B.npz")
    t = broad.load_trial(path)
    assert (t.number, t.name) == (5, "undisturbed_slow_rotation_with_breaks_B")
    assert t.label == "05_undisturbed_slow_rotation_with_breaks_B"
    assert t.motion_class == "slow rotation with breaks" and not t.disturbed
    assert len(t) == 200 and t.fs == FS
    np.testing.assert_allclose(t.ts, np.arange(200) / FS)
    for got, key in ((t.gyro, "imu_gyr"), (t.accel, "imu_acc"), (t.mag, "imu_mag"),
                     (t.pos, "opt_pos")):
        assert got.dtype == np.float64
        np.testing.assert_array_equal(got, arrays[key].astype(np.float64))
    assert np.isnan(t.quat[:5]).all() and not t.truth_valid[:5].any()
    assert t.truth_valid[5:].all()
    np.testing.assert_allclose(np.linalg.norm(t.quat[5:], axis=1), 1.0, atol=1e-12)
    np.testing.assert_allclose(t.quat[5:], arrays["opt_quat"][5:], atol=1e-6)
    np.testing.assert_array_equal(t.movement, arrays["movement"])
    assert t.scored.sum() == 110
    assert t.rest_phases() == [(0, 50), (120, 140), (180, 200)]
    assert t.first_rest() == slice(0, 50)
    assert "synthetic" in t.info


@pytest.mark.parametrize("name, cls, disturbed", [
    ("undisturbed_slow_rotation_C", "slow rotation", False),
    ("undisturbed_fast_rotation_B", "fast rotation", False),
    ("undisturbed_slow_translation_A", "slow translation", False),
    ("undisturbed_fast_translation_with_breaks_B", "fast translation with breaks", False),
    ("disturbed_tapping_A", "tapping", True),
    ("disturbed_stationary_magnet_C", "stationary magnet", True),
    ("disturbed_attached_magnet_1cm", "attached magnet", True),
    ("disturbed_attached_magnet_5cm", "attached magnet", True),
])
def test_the_motion_class_comes_from_the_name(tmp_path, name, cls, disturbed):
    assert broad.motion_class(name) == cls and cls in broad.KNOWN_MOTION_CLASSES
    t = broad.load_trial(_write(tmp_path, f"07_{name}.npz"))
    assert t.motion_class == cls and t.disturbed is disturbed


def test_a_folder_lists_its_trials_by_number_and_ignores_other_files(tmp_path):
    for name in ("12_undisturbed_slow_translation_C.npz", "03_undisturbed_slow_rotation_C.npz",
                 "24_disturbed_tapping_A.npz"):
        _write(tmp_path, name)
    (tmp_path / "README.md").write_text("notes")
    (tmp_path / "MD5SUMS").write_text("")
    assert [p.name[:2] for p in broad.trial_paths(tmp_path)] == ["03", "12", "24"]
    assert [t.number for t in broad.load_trials(tmp_path)] == [3, 12, 24]


# ---- loader: bad input -----------------------------------------------------------------------
def test_folder_errors_say_what_to_do(tmp_path):
    with pytest.raises(BroadError, match=r"nowhere: no such folder; give the folder"):
        broad.trial_paths(tmp_path / "nowhere")
    (tmp_path / "empty").mkdir()
    with pytest.raises(BroadError, match=r"no BROAD trial files NN_name\.npz"):
        broad.trial_paths(tmp_path / "empty")
    _write(tmp_path / "odd", "trial.npz")
    with pytest.raises(BroadError, match=r"found trial\.npz: name them NN_name\.npz"):
        broad.trial_paths(tmp_path / "odd")
    _write(tmp_path / "twice", "03_a.npz")
    _write(tmp_path / "twice", "3_b.npz")
    with pytest.raises(BroadError, match=r"trial 3 twice"):
        broad.trial_paths(tmp_path / "twice")
    f = _write(tmp_path, "03_x.npz")
    with pytest.raises(BroadError, match=r"not a folder"):
        broad.trial_paths(f)
    assert issubclass(BroadError, UkfOrientationError)


def _bad(tmp_path, name="03_undisturbed_slow_rotation_C.npz", **changes):
    path = _write(tmp_path, name, **changes)
    with pytest.raises(BroadError) as info:
        broad.load_trial(path)
    msg = str(info.value)
    assert str(path) in msg and "\n" not in msg
    return msg


def test_file_errors_name_the_file_and_the_problem(tmp_path):
    with pytest.raises(BroadError, match=r"03_gone\.npz: no such file"):
        broad.load_trial(tmp_path / "03_gone.npz")
    empty = tmp_path / "04_empty.npz"
    empty.write_bytes(b"")
    with pytest.raises(BroadError, match=r"the file is empty"):
        broad.load_trial(empty)
    junk = tmp_path / "05_junk.npz"
    junk.write_bytes(b"this is not a zip archive at all" * 10)
    with pytest.raises(BroadError, match=r"not a readable \.npz file"):
        broad.load_trial(junk)
    good = _write(tmp_path, "06_cut.npz")
    cut = tmp_path / "07_cut.npz"
    cut.write_bytes(good.read_bytes()[:4000])
    with pytest.raises(BroadError, match=r"07_cut\.npz"):
        broad.load_trial(cut)
    bare = tmp_path / "08_bare.npz"
    with open(bare, "wb") as fh:
        np.save(fh, np.zeros(3))
    with pytest.raises(BroadError, match=r"one bare array"):
        broad.load_trial(bare)
    with pytest.raises(BroadError, match=r"named NN_name\.npz"):
        broad.load_trial(_write(tmp_path, "slow_rotation.npz"))
    (tmp_path / "09_dir.npz").mkdir()
    with pytest.raises(BroadError, match=r"is a folder"):
        broad.load_trial(tmp_path / "09_dir.npz")


def test_wrong_arrays_and_shapes_are_refused(tmp_path):
    assert "missing array(s) 'opt_quat' (found:" in _bad(tmp_path, opt_quat=None)
    assert "'imu_acc' must be N×3 (N = 200 samples), got shape (200, 2)" in _bad(
        tmp_path, imu_acc=np.zeros((200, 2), np.float32))
    assert "'opt_quat' must be N×4 (N = 200 samples), got shape (199, 4)" in _bad(
        tmp_path, opt_quat=np.tile([1.0, 0, 0, 0], (199, 1)))
    assert "'movement' must be N (N = 200 samples)" in _bad(
        tmp_path, movement=np.ones((200, 1), bool))
    assert "'fs' must be one number" in _bad(tmp_path, fs=np.array([100.0, 200.0]))
    assert "'fs' must be a positive sampling rate" in _bad(tmp_path, fs=np.float64(0.0))
    g = _arrays()["imu_gyr"].copy()
    g[17, 1] = np.nan
    assert "'imu_gyr' has 1 non-finite sample(s), first at 17" in _bad(tmp_path, imu_gyr=g)
    q = _arrays()["opt_quat"].copy()
    q[30] *= 2.0
    assert "'opt_quat' row 30 is not a unit quaternion" in _bad(tmp_path, opt_quat=q)
    assert "'movement' must be booleans" in _bad(tmp_path, movement=np.full(200, 0.5))
    assert "'imu_gyr' must be numeric" in _bad(tmp_path, imu_gyr=np.full((200, 3), "a"))
    assert "at least 2 samples" in _bad(
        tmp_path, **{k: v[:1] for k, v in _arrays().items() if k not in ("fs", "info")})


def test_a_movement_mask_of_zeros_and_ones_is_accepted(tmp_path):
    m = _arrays()["movement"].astype(np.int8)
    t = broad.load_trial(_write(tmp_path, "03_x.npz", movement=m))
    assert t.movement.dtype == np.bool_ and t.movement.sum() == m.sum()


# ---- the real trials -------------------------------------------------------------------------
def _broad_root() -> Path:
    override = os.environ.get("UKF_BROAD_ROOT")
    root = (Path(override).expanduser() if override
            else Path(__file__).resolve().parents[1].parent / "shared" / "data" / "broad")
    if not root.is_dir():
        pytest.skip(f"BROAD trials not found at {root} "
                    f"({'UKF_BROAD_ROOT' if override else 'default location'}); set "
                    f"UKF_BROAD_ROOT to the folder of NN_name.npz files")
    return root


def test_the_twelve_real_trials_load():
    trials = broad.load_trials(_broad_root())
    assert [t.number for t in trials] == [3, 5, 7, 10, 12, 15, 18, 24, 30, 32, 34, 36]
    classes = {t.number: t.motion_class for t in trials}
    assert classes[5] == "slow rotation with breaks" and classes[24] == "tapping"
    assert classes[32] == classes[34] == classes[36] == "attached magnet"
    for t in trials:
        assert abs(t.fs - 285.714) < 0.01 and 45000 < len(t) < 60000
        assert t.scored.sum() > 0.5 * t.movement.sum() > 0
        rest = t.first_rest()
        assert 25.0 < t.ts[rest.stop] < 50.0                  # 26-48 s rest first
        up = np.linalg.norm(t.accel[rest].mean(axis=0))
        assert 9.7 < up < 9.95
