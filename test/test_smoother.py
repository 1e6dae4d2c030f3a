"""The offline smoother (core.filter.smoother) and ``estimate`` / ``evaluate --smooth``:
the last sample is the forward estimate, the smoothed estimate beats the forward one
where the forward one lags (a bias learnt late, a heading the field fixes only later),
6-D and 9-D, gaps, stamp resets and rejected samples, an honest covariance (NEES), and
without the flags the same bytes as the causal run. Simulated data only; no rclpy."""
from __future__ import annotations

import numpy as np
import pytest

from ukf_orientation.commands._common import estimate_stream
from ukf_orientation.core import quaternion as quat
from ukf_orientation.core.filter.smoother import fuse, smooth, used_samples
from ukf_orientation.core.filter.ukf import estimate
from ukf_orientation.core.sim.magnetometer import MagSpec, sample_mag
from ukf_orientation.core.sim.motions import motion
from ukf_orientation.core.sim.sensors import filter_params_for, sample_imu, sensor

from test_cli import run_main


def _run(name="slow", model="consumer", seconds=40.0, seed=1):
    rec = sample_imu(motion(name, seconds, seed=seed), sensor(model), seed=seed)
    return rec, filter_params_for(sensor(model))


def _errors(q, q_true):
    """World-axes rotation-vector errors (rad), q_true ≈ exp(e) ⊗ q."""
    return quat.to_rotvec(quat.multiply(q_true, quat.conjugate(q)))


def _tilt_deg(q, q_true):
    up, up_t = quat.rotate_inverse(q, [0, 0, 1]), quat.rotate_inverse(q_true, [0, 0, 1])
    return np.degrees(np.arccos(np.clip(np.sum(up * up_t, axis=1), -1.0, 1.0)))


def _rms(x):
    return float(np.sqrt(np.mean(np.square(x))))


@pytest.fixture(scope="module")
def run6():
    rec, p = _run()
    return rec, p, smooth(rec.ts, rec.accel, rec.gyro, None, p)


@pytest.fixture(scope="module")
def run9():
    rec, p = _run()
    ms = sample_mag(rec.ts, rec.orientation, MagSpec(rate_hz=50.0), seed=1)
    return rec, p, ms, smooth(rec.ts, rec.accel, rec.gyro, None, p, mag=ms.mag, mag_ts=ms.ts)


@pytest.mark.parametrize("which", ["run6", "run9"])
def test_last_sample_is_the_forward_estimate(request, which):
    res = request.getfixturevalue(which)[-1]
    rec = request.getfixturevalue(which)[0]
    assert np.array_equal(res.q[-1], res.q_forward[-1])
    assert np.array_equal(res.cov[-1], res.cov_forward[-1])
    # ... and nowhere else the forward one (the backward pass did something)
    assert np.abs(res.q[:-1] - res.q_forward[:-1]).max() > 1e-4
    # the forward pass is the causal filter, bit for bit
    extra = {} if which == "run6" else dict(mag=request.getfixturevalue(which)[2].mag,
                                           mag_ts=request.getfixturevalue(which)[2].ts)
    q, cov = estimate(rec.ts, rec.accel, rec.gyro, None, request.getfixturevalue(which)[1],
                      covariance=True, **extra)
    assert np.array_equal(q, res.q_forward) and np.array_equal(cov, res.cov_forward)


def test_6d_smoothed_beats_forward_where_the_bias_is_learnt_late(run6):
    rec, _, res = run6
    fwd, sm = _tilt_deg(res.q_forward, rec.orientation), _tilt_deg(res.q, rec.orientation)
    early = rec.ts < rec.ts[0] + 10.0             # the forward pass still learns the bias
    assert _rms(sm[early]) < 0.8 * _rms(fwd[early])
    assert _rms(sm) < 0.9 * _rms(fwd)


def test_9d_smoothed_beats_forward_where_the_field_fixes_the_heading_later():
    """A magnetometer that starts 15 s after the IMU: the forward pass's heading is its
    own zero until then, the backward pass's is north's all the way back, and the smoothed
    estimate takes it there; from the forward's first field sample on the heading is the
    forward's (only the tilt is smoothed)."""
    rec, p = _run()
    ms = sample_mag(rec.ts, rec.orientation, MagSpec(rate_hz=50.0), seed=1)
    late = ms.ts >= rec.ts[0] + 15.0
    res = smooth(rec.ts, rec.accel, rec.gyro, None, p, mag=ms.mag[late], mag_ts=ms.ts[late])
    fwd = np.degrees(np.linalg.norm(_errors(res.q_forward, rec.orientation), axis=1))
    sm = np.degrees(np.linalg.norm(_errors(res.q, rec.orientation), axis=1))
    before = rec.ts < rec.ts[0] + 14.0
    assert _rms(sm[before]) < 0.3 * _rms(fwd[before])
    assert _rms(sm) < 0.5 * _rms(fwd)
    # the heading north's along the smoothed stream (the forward's there is its start's,
    # tens of degrees off): a few degrees left, what the backward pass carries back
    assert abs(np.degrees(np.mean(_errors(res.q, rec.orientation)[before, 2]))) < 5.0
    assert abs(np.degrees(np.mean(_errors(res.q_forward, rec.orientation)[before, 2]))) > 10.0


def test_9d_smoothed_tilt_beats_forward_and_total_holds(run9):
    """The field from the start: the tilt smoothed, the heading the forward's (moved only
    by what the tilt tells of it, through the forward's own correlations)."""
    rec, _, _, res = run9
    fwd, sm = _tilt_deg(res.q_forward, rec.orientation), _tilt_deg(res.q, rec.orientation)
    assert _rms(sm) < 0.9 * _rms(fwd)
    tot = lambda q: np.degrees(np.linalg.norm(_errors(q, rec.orientation), axis=1))  # noqa: E731
    assert _rms(tot(res.q)) < 1.05 * _rms(tot(res.q_forward))


def test_smoothed_covariance_is_honest_on_simulated_runs():
    """NEES (per degree of freedom) of the smoothed stream, averaged over simulated runs:
    inclination (2 dof) in 6-D, all three axes in 9-D; within [0.5, 2], and smaller
    covariances than the forward pass's."""
    nees6, nees9, shrink = [], [], []
    for seed in (1, 2, 3):
        rec, p = _run("fast", "consumer", 30.0, seed)
        res = smooth(rec.ts, rec.accel, rec.gyro, None, p)
        e = _errors(res.q, rec.orientation)[:, :2]
        nees6.append(np.mean(np.einsum("mi,mij,mj->m", e, np.linalg.inv(res.cov[:, :2, :2]),
                                       e)) / 2)
        shrink.append(np.median(np.trace(res.cov[:, :2, :2], axis1=1, axis2=2)
                                / np.trace(res.cov_forward[:, :2, :2], axis1=1, axis2=2)))
        ms = sample_mag(rec.ts, rec.orientation, MagSpec(rate_hz=50.0), seed=seed)
        res = smooth(rec.ts, rec.accel, rec.gyro, None, p, mag=ms.mag, mag_ts=ms.ts)
        e = _errors(res.q, rec.orientation)
        nees9.append(np.mean(np.einsum("mi,mij,mj->m", e, np.linalg.inv(res.cov), e)) / 3)
    assert 0.5 <= np.mean(nees6) <= 2.0, nees6
    assert 0.5 <= np.mean(nees9) <= 2.0, nees9
    assert max(shrink) < 0.9, shrink


def test_fuse_is_the_kalman_combination():
    """Two estimates that differ by a small rotation about world x with covariances
    σ_f² = 1, σ_b² = 3 (axis x): the fused one is a quarter of the way, variance 3/4."""
    q_f = quat.identity((1,))
    q_b = quat.from_rotvec([[0.01, 0.0, 0.0]])
    C_f = np.diag([1.0, 1.0, 1.0])[None] * 1e-4
    C_b = np.diag([3.0, 1.0, 1.0])[None] * 1e-4
    q, C = fuse(q_f, C_f, q_b, C_b)
    assert np.allclose(quat.to_rotvec(q)[0], [0.0025, 0.0, 0.0], atol=1e-9)
    assert np.allclose(np.diag(C[0]), [0.75e-4, 0.5e-4, 0.5e-4])


def test_gap_stamp_reset_and_rejected_samples():
    """One stream with a 2 s gap, a repeated stamp (rejected) and a stamp reset (the
    stamps go back: a second recording): each part is smoothed on its own (its last
    sample the forward one's), a rejected sample repeats the one before it, and the
    smoothed estimate is no worse than the forward one on either part."""
    rec, p = _run("slow", "consumer", 30.0, 2)
    keep = (rec.ts < 12.0) | (rec.ts > 14.0)                    # the gap
    ts, accel, gyro, q_true = rec.ts[keep], rec.accel[keep], rec.gyro[keep], rec.orientation[keep]
    ts = ts.copy()
    ts[100] = ts[99]                                            # a repeated stamp
    rec2, _ = _run("slow", "consumer", 20.0, 3)
    n1 = ts.size
    ts = np.concatenate([ts, rec2.ts])                          # back to 0: a reset
    accel = np.concatenate([accel, rec2.accel])
    gyro = np.concatenate([gyro, rec2.gyro])
    q_true = np.concatenate([q_true, rec2.orientation])
    q_f, counters_f, resets_f = estimate_stream(ts, accel, gyro, None, p)
    q_s, counters, resets, cov = estimate_stream(ts, accel, gyro, None, p, smooth=True,
                                                 covariance=True)
    assert [i for i, _ in resets] == [n1] == [i for i, _ in resets_f]
    assert counters == counters_f and counters.gaps == 1 and counters.rejected_dt == 1
    assert np.array_equal(q_s[n1 - 1], q_f[n1 - 1]) and np.array_equal(q_s[-1], q_f[-1])
    assert np.array_equal(q_s[100], q_s[99])
    assert np.isfinite(q_s).all() and np.isfinite(cov).all()
    for part in (slice(0, n1), slice(n1, None)):
        assert _rms(_tilt_deg(q_s[part], q_true[part])) < _rms(_tilt_deg(q_f[part],
                                                                          q_true[part]))
    # the part after the gap is smoothed across it: not the forward estimate there
    after_gap = np.flatnonzero(ts[:n1] > 14.0)[:50]
    assert np.abs(q_s[after_gap] - q_f[after_gap]).max() > 1e-4


def test_frozen_gyro_samples_stay_missing():
    """Samples with the gyro marked missing (the ESE650's frozen gyro) are missing in the
    backward pass too: a run with 1 s of them smooths without trouble and stays better
    than the forward one."""
    rec, p = _run("slow", "consumer", 30.0, 4)
    gv = ~((rec.ts > 15.0) & (rec.ts < 16.0))
    res = smooth(rec.ts, rec.accel, rec.gyro, gv, p)
    assert res.counters.gyro_missing == int((~gv).sum())
    assert np.isfinite(res.q).all()
    assert _rms(_tilt_deg(res.q, rec.orientation)) < _rms(_tilt_deg(res.q_forward,
                                                                    rec.orientation))


def test_used_samples_is_what_the_filter_rejects():
    ts = np.array([0.0, 0.01, 0.01, 0.005, 0.02, np.nan, 0.03])
    a = np.tile([0.0, 0.0, 9.8], (7, 1))
    g = np.zeros((7, 3))
    g[4, 0] = np.nan                                          # non-finite, gyro valid
    ok = used_samples(ts, a, g, np.ones(7, bool), np.ones(7, bool))
    assert ok.tolist() == [True, True, False, False, False, False, True]
    # the filter agrees: the rejected ones repeat the previous estimate
    _, c = estimate(ts, a, g, return_counters=True)
    assert c.rejected_dt == 2 and c.rejected_nonfinite == 2


# ---- the command line ------------------------------------------------------------------
def test_estimate_without_smooth_is_the_causal_bytes(sim_root, tmp_path, capsys):
    """No --smooth: the causal CSV; --covariance adds nine columns and leaves the first
    five as they were; --smooth changes every row but the last."""
    mat = sim_root / "imu" / "imuRaw1.mat"
    plain, withcov, sm = tmp_path / "a.csv", tmp_path / "b.csv", tmp_path / "c.csv"
    assert run_main(capsys, "estimate", mat, "-o", plain)[0] == 0
    assert run_main(capsys, "estimate", mat, "-o", withcov, "--covariance")[0] == 0
    code, out, _ = run_main(capsys, "estimate", mat, "-o", sm, "--smooth", "--covariance")
    assert code == 0 and "smoothed" in out
    a = plain.read_text().splitlines()
    b = withcov.read_text().splitlines()
    c = sm.read_text().splitlines()
    assert a[0] == "stamp,qx,qy,qz,qw"
    assert b[0] == a[0] + ",cov_xx,cov_xy,cov_xz,cov_yx,cov_yy,cov_yz,cov_zx,cov_zy,cov_zz"
    assert [",".join(r.split(",")[:5]) for r in b[1:]] == a[1:]
    assert c[0] == b[0] and c[-1] == b[-1] and len(c) == len(b)
    assert sum(x != y for x, y in zip(c[1:-1], b[1:-1])) > 0.9 * (len(c) - 2)
    # the causal bytes are those of the core filter, written as before
    from ukf_orientation.commands.estimate import write_csv
    from ukf_orientation.commands._common import calibration_for, chosen_calibration, \
        load_params, run_filter
    from ukf_orientation.core.data.datasets import load_imu
    import argparse

    imu = load_imu(mat)
    ns = argparse.Namespace(calibration=None, rest_bias="gyro", profile=None, params=None)
    cal = calibration_for(imu, chosen_calibration(ns, "ese650"), "gyro")
    write_csv(tmp_path / "d.csv", imu.ts, run_filter(imu, cal, load_params(None, "ese650")))
    assert (tmp_path / "d.csv").read_bytes() == plain.read_bytes()


def test_evaluate_smooth_on_a_data_root(sim_sets_root, capsys):
    code, out, _ = run_main(capsys, "evaluate", sim_sets_root, "--sets", "2,3")
    code_s, out_s, _ = run_main(capsys, "evaluate", sim_sets_root, "--sets", "2,3",
                                "--smooth")
    assert code == 0 and code_s == 0
    assert "smoothed (forward and backward)" in out_s and "smoothed" not in out

    def tilt(text):
        line = [x for x in text.splitlines() if x.startswith("inclination RMSE")][0]
        return float(line.split(":")[-1].strip().rstrip("°"))
    assert tilt(out_s) < tilt(out)


def test_estimate_smooth_with_the_camera_in_the_loop(sim_root, tmp_path, capsys):
    """A set with camera frames: the forward pass fuses the camera, the backward one is
    the IMU alone; the last row is the causal camera run's, the tilt closer to Vicon."""
    from ukf_orientation.commands._orientation_csv import read_orientation_csv
    from ukf_orientation.core.data.datasets import get_set

    plain, sm = tmp_path / "a.csv", tmp_path / "b.csv"
    code, out, _ = run_main(capsys, "estimate", sim_root, "--set", "1", "-o", plain)
    assert code == 0 and "camera:" in out
    code, out, _ = run_main(capsys, "estimate", sim_root, "--set", "1", "--smooth",
                            "--covariance", "-o", sm)
    assert code == 0 and "camera:" in out and "smoothed" in out
    a, b = plain.read_text().splitlines(), sm.read_text().splitlines()
    assert ",".join(b[-1].split(",")[:5]) == a[-1] and len(a) == len(b)
    vicon = get_set(sim_root, 1).vicon()
    tilts = []
    for path in (plain, sm):
        ts, q = read_orientation_csv(path)
        q_true = quat.interpolate(vicon.ts, vicon.quats, ts)
        tilts.append(_rms(_tilt_deg(q, q_true)))
    assert tilts[1] < tilts[0], tilts


def test_a_covariance_csv_reads_as_the_orientations(sim_root, tmp_path, capsys):
    """The other commands read ``estimate --covariance``'s file by its first five
    columns: the same orientations as the plain file."""
    from ukf_orientation.commands._orientation_csv import read_orientation_csv

    mat = sim_root / "imu" / "imuRaw1.mat"
    assert run_main(capsys, "estimate", mat, "-o", tmp_path / "a.csv")[0] == 0
    assert run_main(capsys, "estimate", mat, "-o", tmp_path / "b.csv", "--covariance")[0] == 0
    ts_a, q_a = read_orientation_csv(tmp_path / "a.csv")
    ts_b, q_b = read_orientation_csv(tmp_path / "b.csv")
    assert np.array_equal(ts_a, ts_b) and np.array_equal(q_a, q_b)
    text = (tmp_path / "b.csv").read_text().splitlines()
    (tmp_path / "c.csv").write_text("\n".join([text[0]] + [r.rsplit(",", 1)[0]
                                                            for r in text[1:]]) + "\n")
    from ukf_orientation.commands._common import CommandError
    with pytest.raises(CommandError, match="rows of 14 numbers"):
        read_orientation_csv(tmp_path / "c.csv")


def test_estimate_bag_smooth_with_the_magnetometer(tmp_path, capsys):
    """A simulated bag with its magnetometer (9-D): ``estimate BAG --smooth`` is closer
    to the truth than the causal run (total error, no heading alignment), its last row
    is the causal one's, and ``evaluate BAG --smooth`` says it smoothed."""
    from test_bags_mag import write_sim_bag

    bag = tmp_path / "bag"
    rec, _ = write_sim_bag(bag, 30.0)
    plain, sm = tmp_path / "a.csv", tmp_path / "b.csv"
    assert run_main(capsys, "estimate", bag, "-o", plain)[0] == 0
    code, out, _ = run_main(capsys, "estimate", bag, "-o", sm, "--smooth")
    assert code == 0 and "smoothed" in out and "magnetometer" in out
    a, b = plain.read_text().splitlines(), sm.read_text().splitlines()
    assert a[-1] == b[-1] and a[1] != b[1]
    from ukf_orientation.commands._orientation_csv import read_orientation_csv

    _, q_a = read_orientation_csv(plain)
    _, q_b = read_orientation_csv(sm)
    err = [_rms(np.linalg.norm(_errors(q, rec.orientation), axis=1)) for q in (q_a, q_b)]
    assert err[1] < err[0], err
    code, out, _ = run_main(capsys, "evaluate", bag, "--smooth")
    assert code == 0 and "smoothed with the magnetometer" in out
    from test_cli import assert_one_line_error

    code, _, err = run_main(capsys, "evaluate", bag, "--estimate", sm, "--smooth")
    assert_one_line_error(code, err, "--smooth", "--estimate")


def test_stitch_smooth_seeds_the_panorama_with_the_smoothed_estimate(sim_root, tmp_path,
                                                                     capsys):
    """``stitch --smooth`` (the seed of ``--register`` / ``--refine`` too) runs the
    smoother; with ``--vicon`` it is refused in one line."""
    from test_cli import assert_one_line_error

    code, out, err = run_main(capsys, "stitch", sim_root, "--set", "1", "--smooth",
                              "-o", tmp_path / "p.png")
    assert code == 0, err
    assert "smoothed filter" in out + err
    code, _, err = run_main(capsys, "stitch", sim_root, "--set", "1", "--smooth", "--vicon",
                            "-o", tmp_path / "q.png")
    assert_one_line_error(code, err, "--smooth")
