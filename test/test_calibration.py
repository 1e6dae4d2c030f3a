"""Calibration (datasheet, rest biases, YAML, frozen gyro) and the factory fit against
Vicon (ukf_orientation.core.data.calibration_fit). No rclpy."""
import math
from dataclasses import replace

import numpy as np
import pytest

from ukf_orientation.core.data import calibration as calmod
from ukf_orientation.core.data import datasets as ds
from ukf_orientation.core.data.calibration import GRAVITY, Calibration, CalibrationError
from ukf_orientation.core.data.calibration_fit import (
    dejitter_stamps, factory_sets, factory_then_rest, fit_calibration, fit_calibration_report,
)
from ukf_orientation.core.data.evaluation import evaluate
from ukf_orientation.core.filter.ukf import estimate, kernel_available

VICON_SETS = (1, 2, 3, 4, 5, 6)
ALL_SETS = (1, 2, 3, 4, 5, 6, 11, 12, 13)


@pytest.fixture(scope="module")
def recordings(data_root):
    """{N: (ImuRecording, ViconRecording)} of the Vicon sets, loaded once."""
    return {n: (ds.get_set(data_root, n).imu(), ds.get_set(data_root, n).vicon())
            for n in VICON_SETS}


@pytest.fixture(scope="module")
def fitted(recordings):
    return fit_calibration_report([recordings[n] for n in VICON_SETS])


# ---- datasheet -----------------------------------------------------------------------
def test_datasheet_numbers():
    cal = Calibration.datasheet()
    assert cal.source == "datasheet"
    accel_count = 3300.0 / 1023.0 / 330.0 * GRAVITY          # m/s² per count
    gyro_count = math.radians(3300.0 / 1023.0 / 3.33)          # rad/s per count
    np.testing.assert_allclose(cal.accel_scale, [-accel_count, -accel_count, accel_count],
                               rtol=1e-12)
    np.testing.assert_allclose(cal.gyro_scale, [gyro_count] * 3, rtol=1e-12)
    # the documented figures: 102.3 counts per g, 0.9687 °/s per count
    assert GRAVITY / accel_count == pytest.approx(102.3, abs=0.05)
    assert math.degrees(gyro_count) == pytest.approx(0.9687, abs=1e-4)
    assert calmod.GYRO_ROWS == (4, 5, 3) and calmod.ACCEL_ROWS == (0, 1, 2)


def test_apply_maps_rows_to_body_axes():
    cal = Calibration.datasheet()
    counts = np.zeros((1, 6))
    counts[0, calmod.ACCEL_ROWS] = cal.accel_bias
    counts[0, calmod.GYRO_ROWS] = cal.gyro_bias
    counts[0, 4] += 10.0                                   # raw row 4 is wx
    accel, gyro, frozen = cal.apply(counts)
    np.testing.assert_allclose(accel, 0.0, atol=1e-12)
    np.testing.assert_allclose(gyro[0], [10.0 * cal.gyro_scale[0], 0.0, 0.0], atol=1e-12)
    assert frozen.shape == (1,) and not frozen[0]


def test_calibration_rejects_bad_values():
    with pytest.raises(CalibrationError, match="accel_scale"):
        Calibration(accel_scale=(0.0, 1.0, 1.0))
    with pytest.raises(CalibrationError, match="gyro_bias"):
        Calibration(gyro_bias=(1.0, 2.0))
    with pytest.raises(CalibrationError, match="gyro_freeze_tolerance"):
        Calibration(gyro_freeze_tolerance=-1.0)
    with pytest.raises(CalibrationError, match="finite"):
        Calibration(gyro_scale=(1.0, float("nan"), 1.0))
    ok = Calibration()
    # Out of range: a scale in the wrong units, a bias that is no 10-bit count.
    with pytest.raises(CalibrationError, match="gyro_scale.*datasheet sensitivity"):
        Calibration(gyro_scale=(1.0e5, ok.gyro_scale[1], ok.gyro_scale[2]))
    with pytest.raises(CalibrationError, match="gyro_scale.*wrong units"):
        Calibration(gyro_scale=tuple(v * 57.3 for v in ok.gyro_scale))       # deg for rad
    with pytest.raises(CalibrationError, match="accel_scale"):
        Calibration(accel_scale=tuple(v / 9.81 for v in ok.accel_scale))     # g for m/s²
    with pytest.raises(CalibrationError, match="gyro_bias.*counts"):
        Calibration(gyro_bias=(373.6, 375.4, 3696.0))
    with pytest.raises(CalibrationError, match="accel_bias.*counts"):
        Calibration(accel_bias=(-1000.0, 501.0, 503.0))
    # Fitted scales (0.92-1.04x the datasheet) and signs stay accepted.
    Calibration(gyro_scale=tuple(v * f for v, f in zip(ok.gyro_scale, (0.918, -0.948, 1.035))))


def test_yaml_numbers_without_a_dot_are_numbers(tmp_path):
    # YAML 1.1 reads 1e-3 as a string; users (and ROS 2's parser) mean a number.
    path = tmp_path / "exp.yaml"
    path.write_text(GOOD + "gyro_scale_std: 5e-3\n")
    assert Calibration.load(path).gyro_scale_std == 0.005
    path.write_text(GOOD.replace("[0.0169, 0.0169, 0.0169]", "[169e-4, 1.69E-2, 169E-4]"))
    assert Calibration.load(path).gyro_scale == (0.0169, 0.0169, 0.0169)
    path.write_text(GOOD + "gyro_scale_std: '5e-3'\n")      # quoted: still a string
    with pytest.raises(CalibrationError, match="gyro_scale_std"):
        Calibration.load(path)


# ---- rest period ---------------------------------------------------------------------
@pytest.mark.parametrize("number", ALL_SETS)
def test_rest_detection_on_real_sets(data_root, number):
    imu = ds.get_set(data_root, number).imu()
    rest = calmod.detect_rest(imu.counts, imu.ts)
    seconds = imu.ts[rest - 1] - imu.ts[0]
    assert 2.0 <= seconds <= 8.0, seconds
    cal = Calibration.from_rest(imu.counts, imu.ts)
    assert "rest biases" in cal.source
    accel, gyro, _ = cal.apply(imu.counts[:rest])
    np.testing.assert_allclose(accel.mean(axis=0), [0.0, 0.0, GRAVITY], atol=1e-9)
    np.testing.assert_allclose(gyro.mean(axis=0), 0.0, atol=1e-9)
    # really at rest: the samples scatter little around those means
    assert np.percentile(np.abs(gyro), 99) < math.radians(3.0)
    assert np.abs(gyro).max() < math.radians(10.0)
    dev = np.abs(np.linalg.norm(accel, axis=1) - GRAVITY)
    assert np.percentile(dev, 99) < 0.03 * GRAVITY and dev.max() < 0.2 * GRAVITY
    # the gyro bias matches the documented one (±1 count)
    np.testing.assert_allclose(cal.gyro_bias, [373.6, 375.4, 369.6], atol=1.0)


def test_from_rest_keeps_base_scales(data_root):
    imu = ds.get_set(data_root, 3).imu()
    base = Calibration(accel_scale=(-0.09, -0.095, 0.096), gyro_scale=(0.015, 0.016, 0.0175),
                       source="factory (sets 1, 2)")
    cal = Calibration.from_rest(imu.counts, imu.ts, base=base)
    assert cal.accel_scale == base.accel_scale and cal.gyro_scale == base.gyro_scale
    assert cal.gyro_freeze == base.gyro_freeze
    assert cal.source.startswith("factory (sets 1, 2) + rest biases")
    # ...but it replaces the accelerometer bias too (level assumption): factory_then_rest
    # keeps the base's accelerometer bias and takes only the gyro bias
    assert cal.accel_bias != base.accel_bias
    ftr = factory_then_rest(base, imu.counts, imu.ts)
    assert ftr.accel_bias == base.accel_bias and ftr.gyro_bias == cal.gyro_bias
    assert ftr.accel_scale == base.accel_scale and ftr.gyro_scale == base.gyro_scale
    assert ftr.source.startswith("factory (sets 1, 2) + rest gyro bias")
    assert factory_sets(ftr) == ["1", "2"]
    assert factory_then_rest(base, imu.counts, imu.ts, accel=True) == cal


def test_from_rest_without_rest_period_keeps_typical_biases():
    rng = np.random.default_rng(3)
    ts = np.arange(300) * 0.01
    counts = 500 + rng.uniform(-100, 100, size=(300, 6))      # moving from the start
    cal = Calibration.from_rest(counts, ts)
    assert "no rest period" in cal.source
    assert cal.gyro_bias == Calibration().gyro_bias
    assert factory_then_rest(Calibration(source="x"), counts, ts).gyro_bias \
        == Calibration().gyro_bias


# ---- YAML ----------------------------------------------------------------------------
def test_yaml_round_trip(tmp_path):
    cal = Calibration(accel_bias=(511.1, 500.25, 502.0), accel_scale=(-0.0937, -0.0944, 0.0948),
                      gyro_bias=(373.4, 375.3, 369.6), gyro_scale=(0.0155, 0.0160, 0.0175),
                      gyro_freeze=(382.5, 383.5, 382.5), gyro_freeze_tolerance=2.0,
                      source="factory (sets 1, 2, 3)")
    path = tmp_path / "calib.yaml"
    cal.save(path)
    assert Calibration.load(path) == cal
    # a datasheet calibration comes back named after its file
    Calibration.datasheet().save(tmp_path / "ds.yaml")
    back = Calibration.load(tmp_path / "ds.yaml")
    assert back.source == "ds.yaml"
    assert back.to_dict() | {"source": "datasheet"} == Calibration.datasheet().to_dict()


GOOD = ("accel_bias: [511, 501, 503]\naccel_scale: [-0.094, -0.094, 0.094]\n"
        "gyro_bias: [373.6, 375.4, 369.6]\ngyro_scale: [0.0169, 0.0169, 0.0169]\n")


def test_yaml_minimal_file_loads(tmp_path):
    path = tmp_path / "min.yaml"
    path.write_text(GOOD)
    cal = Calibration.load(path)
    assert cal.gyro_bias == (373.6, 375.4, 369.6) and cal.source == "min.yaml"


@pytest.mark.parametrize("label,text,fragment", [
    ("missing_field", GOOD.replace("gyro_scale: [0.0169, 0.0169, 0.0169]\n", ""),
     "missing field.*gyro_scale"),
    ("non_numeric", GOOD.replace("[511, 501, 503]", "[a, b, c]"), "accel_bias"),
    ("non_numeric_scalar", GOOD + "gyro_freeze_tolerance: wide\n", "gyro_freeze_tolerance"),
    ("wrong_length", GOOD.replace("[373.6, 375.4, 369.6]", "[373.6, 375.4]"), "gyro_bias.*3"),
    ("nested_list", GOOD.replace("[511, 501, 503]", "[[511], 501, 503]"), "accel_bias"),
    ("unknown_field", GOOD + "temperature: 20\n", "unknown field.*temperature"),
    ("non_string_key", GOOD + "1: 2\n", "unknown field"),
    ("not_a_mapping", "- 1\n- 2\n", "mapping"),
    ("scalar", "42\n", "mapping"),
    ("empty", "", "mapping"),
    ("not_yaml", "accel_bias: [1, 2\n  gyro: {", "not valid YAML"),
    ("zero_scale", GOOD.replace("[-0.094, -0.094, 0.094]", "[0, -0.094, 0.094]"), "non-zero"),
    ("nan", GOOD.replace("[511, 501, 503]", "[.nan, 501, 503]"), "finite"),
    ("bool_tolerance", GOOD + "gyro_freeze_tolerance: true\n", "gyro_freeze_tolerance"),
    ("source_not_string", GOOD + "source: 12\n", "source"),
])
def test_yaml_bad_files(tmp_path, label, text, fragment):
    path = tmp_path / f"{label}.yaml"
    path.write_text(text)
    with pytest.raises(CalibrationError, match=fragment) as info:
        Calibration.load(path)
    assert path.name in str(info.value)
    assert "\n" not in str(info.value)


def test_yaml_binary_and_missing_files(tmp_path):
    path = tmp_path / "binary.yaml"
    path.write_bytes(b"\xff\xfe\x00\x81" * 10)
    with pytest.raises(CalibrationError, match="binary.yaml"):
        Calibration.load(path)
    with pytest.raises(CalibrationError, match="absent.yaml.*no such"):
        Calibration.load(tmp_path / "absent.yaml")


# ---- frozen gyro ---------------------------------------------------------------------
def runs(mask):
    d = np.diff(np.r_[0, mask.astype(int), 0])
    return list(zip(np.flatnonzero(d == 1), np.flatnonzero(d == -1)))


def test_frozen_gyro_set4_one_run_of_2_to_3_s(data_root):
    imu = ds.get_set(data_root, 4).imu()
    frozen = Calibration().frozen_samples(imu.counts)
    found = runs(frozen)
    assert len(found) == 1, found
    a, b = found[0]
    assert 2.0 <= imu.ts[b - 1] - imu.ts[a] <= 3.0
    # it is a fault while moving: Vicon shows rotation during the run
    assert a > calmod.detect_rest(imu.counts, imu.ts)


def test_frozen_gyro_none_in_set3(data_root):
    imu = ds.get_set(data_root, 3).imu()
    assert not Calibration().frozen_samples(imu.counts).any()


# ---- factory fit ---------------------------------------------------------------------
def test_dejitter_stamps_keeps_steady_rate_and_gaps():
    rng = np.random.default_rng(5)
    k = np.arange(400)
    true = 10.0 + 0.01 * k
    jittered = true + rng.uniform(0, 0.004, k.size)
    jittered[200:] += 0.5                                     # a gap of half a second
    out = dejitter_stamps(np.sort(jittered))
    assert (np.diff(out) > 0).all()
    inner = np.r_[10:190, 210:390]
    d = np.diff(out)[inner]
    assert np.abs(d - 0.01).max() < 0.0015
    assert np.diff(out)[199] > 0.4


def test_fit_calibration_on_sets_1_to_6(fitted):
    cal = fitted.calibration
    dsheet = Calibration.datasheet()
    assert cal.source == "factory (sets 1, 2, 3, 4, 5, 6)"
    assert factory_sets(cal) == [str(n) for n in VICON_SETS]
    g = np.array(cal.gyro_scale) / np.array(dsheet.gyro_scale)
    a = np.array(cal.accel_scale) / np.array(dsheet.accel_scale)
    assert (np.abs(g - 1.0) < 0.15).all(), g               # same sign, within 15 %
    assert (np.abs(a - 1.0) < 0.10).all(), a               # same sign, within 10 %
    assert cal.accel_scale[0] < 0 and cal.accel_scale[1] < 0 and cal.accel_scale[2] > 0
    assert all(s > 0 for s in cal.gyro_scale)
    # the documented sensitivity errors: about -9 %, -6 %, +3 % on x, y, z
    np.testing.assert_allclose(g, [0.91, 0.94, 1.03], atol=0.025)
    np.testing.assert_allclose(cal.gyro_bias, [373.6, 375.4, 369.6], atol=0.6)
    # the fit explains the gyro better than the datasheet scales do
    assert all(f < d for f, d in zip(fitted.gyro_residual_rms,
                                     fitted.gyro_residual_rms_datasheet))
    assert max(fitted.gyro_residual_rms) < math.radians(6.0)
    assert max(fitted.accel_residual_rms) < 0.3                 # m/s²
    # Vicon lags the IMU ~25 ms in sets 1-2, a few ms in the others
    lag = {s.label: s.time_offset for s in fitted.sets}
    assert 0.015 < lag["1"] < 0.035 and 0.015 < lag["2"] < 0.035
    assert all(-0.005 < lag[str(n)] < 0.015 for n in (3, 4, 5, 6))


def test_fit_calibration_recovers_the_simulated_truth(sim_sets_root, tmp_path):
    """The factory fit on a simulated set against the simulator's own calibration
    (truth/calibN.yaml): the same IMU model with its sensitivity errors (-8..-9 %,
    -5 %, +3 % on the gyro), so the fit must find them, not the datasheet. A second set
    with Vicon 25 ms late: the fit finds the lag."""
    from ukf_orientation.core.sim.simulate import SimulationConfig, simulate, write_set

    dsheet = Calibration.datasheet()
    for n in (1, 2, 3):
        truth = Calibration.load(sim_sets_root / "truth" / f"calib{n}.yaml")
        s = ds.get_set(sim_sets_root, n)
        fit = fit_calibration_report([(s.imu(), s.vicon())])
        cal = fit.calibration
        off = np.array(truth.gyro_scale) / np.array(dsheet.gyro_scale) - 1.0
        assert (np.abs(off) > 0.02).all()                      # the truth is not the datasheet
        np.testing.assert_allclose(np.array(cal.gyro_scale) / truth.gyro_scale, 1.0, atol=0.005)
        np.testing.assert_allclose(cal.gyro_bias, truth.gyro_bias, atol=0.15)    # counts
        np.testing.assert_allclose(np.array(cal.accel_scale) / truth.accel_scale, 1.0, atol=0.03)
        assert abs(fit.sets[0].time_offset) < 0.003
    write_set(tmp_path, 1, simulate(SimulationConfig(duration=20.0, seed=9, camera=False,
                                                     vicon_lag=0.025)))
    s = ds.get_set(tmp_path, 1)
    lag = fit_calibration_report([(s.imu(), s.vicon())]).sets[0].time_offset
    assert lag == pytest.approx(0.025, abs=0.004), lag


def test_fit_needs_vicon_sets():
    with pytest.raises(CalibrationError):
        fit_calibration([])


def _score(recordings, calibration_for, seconds):
    totals, tilts = [], []
    for n in VICON_SETS:
        imu, vicon = recordings[n]
        if seconds is not None:
            k = int(np.searchsorted(imu.ts, imu.ts[0] + seconds))
            imu = ds.ImuRecording(imu.path, imu.ts[:k], imu.counts[:k])
        cal = calibration_for(n, imu)
        accel, gyro, frozen = cal.apply(imu.counts)
        q = estimate(imu.ts, accel, gyro, ~frozen)
        m, _ = evaluate(imu.ts, q, vicon.ts, vicon.quats)
        totals.append(m.total)
        tilts.append(m.tilt)
    return float(np.mean(totals)), float(np.mean(tilts))


def test_factory_calibration_improves_evaluation(recordings, fitted):
    """A real regression, not a timing test: the fitted calibration (with the gyro bias
    re-measured at rest, the CLI default) beats datasheet + rest biases on the mean
    geodesic error over sets 1-6, both in-sample and leave-one-out."""
    # Whole sets with the numba kernel; the first 15 s of each with the numpy fallback.
    seconds = None if kernel_available() else 15.0
    base_total, base_tilt = _score(
        recordings, lambda n, imu: Calibration.from_rest(imu.counts, imu.ts), seconds)
    fac_total, fac_tilt = _score(
        recordings, lambda n, imu: factory_then_rest(fitted.calibration, imu.counts, imu.ts),
        seconds)
    loo = {n: fit_calibration([recordings[m] for m in VICON_SETS if m != n])
           for n in VICON_SETS}
    loo_total, loo_tilt = _score(
        recordings, lambda n, imu: factory_then_rest(loo[n], imu.counts, imu.ts), seconds)
    assert fac_total < base_total - 0.25, (fac_total, base_total)
    assert loo_total < base_total - 0.25, (loo_total, base_total)
    assert fac_tilt <= base_tilt + 0.05 and loo_tilt <= base_tilt + 0.05


def test_rest_bias_modes_are_one_list():
    """The command line writes the modes out (it does not import numpy to parse); the core
    policy is the one that applies them."""
    from ukf_orientation.commands._common import REST_BIAS_MODES as cli_modes
    from ukf_orientation.core.data.calibration_fit import REST_BIAS_MODES, calibration_for

    assert cli_modes == REST_BIAS_MODES
    with pytest.raises(CalibrationError, match="rest_bias must be one of"):
        calibration_for(None, np.zeros((6, 10)), np.arange(10) * 0.01, "sometimes")


def test_the_fit_names_the_recordings_it_was_fitted_on(sim_sets_root):
    """fitted_on: each set's label and its recording's fingerprint (of its stamps and
    counts), which a copy under another name keeps and another recording does not share."""
    sets = [ds.get_set(sim_sets_root, n) for n in (3, 4)]
    cal = fit_calibration([(s.imu(), s.vicon()) for s in sets])
    assert cal.source == "factory (sets 3, 4)"
    assert cal.fitted_on == tuple((str(s.number), s.imu().fingerprint()) for s in sets)
    other = ds.get_set(sim_sets_root, 5).imu()
    assert cal.fitted_on_recording(other.fingerprint()) is None
    assert cal.fitted_on_recording(sets[1].imu().fingerprint()) == "4"
    imu = sets[0].imu()
    assert ds.ImuRecording(path=imu.path.with_name("elsewhere.mat"), ts=imu.ts,
                           counts=imu.counts).fingerprint() == imu.fingerprint()
    changed = imu.counts.copy()
    changed[100, 3] += 1.0
    assert ds.ImuRecording(path=imu.path, ts=imu.ts, counts=changed).fingerprint() \
        != imu.fingerprint()


def test_fitted_on_round_trips_and_is_checked(tmp_path):
    cal = replace(Calibration.datasheet(), source="factory (sets 1, 2)",
                  fitted_on={"1": "00aa", 2: "11bb"})
    assert cal.fitted_on == (("1", "00aa"), ("2", "11bb"))
    assert cal.fitted_on_recording("11bb") == "2" and cal.fitted_on_recording("ff") is None
    cal.save(tmp_path / "c.yaml")
    assert Calibration.load(tmp_path / "c.yaml") == cal
    # a calibration without it writes none (the datasheet's file as before)
    assert "fitted_on" not in Calibration.datasheet().to_dict()
    for bad in ({"1": 3}, "abc", {"1": ""}, [("1",)]):
        with pytest.raises(CalibrationError, match="fitted_on"):
            replace(Calibration.datasheet(), fitted_on=bad)
    (tmp_path / "bad.yaml").write_text(
        (tmp_path / "c.yaml").read_text().replace("'2': 11bb", "'2': [1, 2]"))
    with pytest.raises(CalibrationError, match="bad.yaml.*fitted_on"):
        Calibration.load(tmp_path / "bad.yaml")
