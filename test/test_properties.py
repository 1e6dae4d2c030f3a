"""Property-based tests (hypothesis): random shapes, dtypes, values and stamp sequences never
crash the loaders, the calibration or the message handlers (docs/reliability.md).

* loaders: whatever ``scipy.io.savemat`` writes, ``load_imu`` / ``load_vicon`` /
  ``load_camera`` raise ``DatasetError`` or return data that meets their contract;
* calibration: random mappings (and their YAML) give a ``Calibration`` with finite fields or
  a one-line ``CalibrationError``; random text never raises anything else;
* handlers: the ukf node's ``_on_imu`` with random field values and stamp sequences never
  raises; every sample is either counted as rejected or gives a finite unit quaternion (and
  a finite symmetric covariance); the image conversion and the stitcher's ``_on_image`` with
  random messages raise only ``ImageConversionError`` / count the frame.

Every test runs derandomised (fixed seeds: the same examples on every run) with 60
generated examples (the ukf handler: 50 sequences of up to 40 samples), plus a few explicit
ones, no deadline; each counts its two outcomes (the documented error / valid result, for
the handlers rejected / published and dropped / kept) and fails unless both occurred.
"""
from __future__ import annotations

import math
import tempfile
from pathlib import Path

import numpy as np
import pytest
import scipy.io
import yaml
from hypothesis import HealthCheck, example, given, settings
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp

from ukf_orientation.core.data import datasets as ds
from ukf_orientation.core.data.calibration import Calibration, CalibrationError
from ukf_orientation.core.data.datasets import DatasetError

SETTINGS = settings(max_examples=60, deadline=None, derandomize=True,
                    suppress_health_check=[HealthCheck.too_slow,
                                           HealthCheck.function_scoped_fixture,
                                           HealthCheck.data_too_large])

DTYPES = st.sampled_from([np.uint8, np.uint16, np.int16, np.int32, np.float32, np.float64])


def _array(shape, dtype=DTYPES, finite=False):
    return dtype.flatmap(lambda dt: hnp.arrays(
        dt, shape, elements=(hnp.from_dtype(np.dtype(dt), allow_nan=not finite,
                                            allow_infinity=not finite)
                             if np.dtype(dt).kind == "f" else None)))


def _stamps(n):
    """Stamp sequences: steady, with repeats, going back, jumping by minutes, NaN."""
    steps = st.lists(st.sampled_from([0.01, 0.0096, 0.0, -0.02, 180.0, math.nan, 1e-9]),
                     min_size=max(n - 1, 0), max_size=max(n - 1, 0))
    return st.tuples(st.floats(0.0, 2e9), steps).map(
        lambda a: (a[0] + np.concatenate([[0.0], np.cumsum(a[1])]))[:n][None, :])


def _shape(max_dims=4, max_side=7):
    return hnp.array_shapes(min_dims=0, max_dims=max_dims, min_side=0, max_side=max_side)


@st.composite
def mat_contents(draw, kind):
    """What a file of ``kind`` might hold: right or wrong shapes, dtypes, values, stamps."""
    n = draw(st.integers(0, 9))
    good_shape = {"imu": (6, n), "vicon": (3, 3, n), "camera": (4, 3, 3, n)}[kind]
    key = {"imu": "vals", "vicon": "rots", "camera": "cam"}[kind]
    shape = draw(st.one_of(st.just(good_shape), _shape()))
    if kind == "imu":
        data = draw(st.one_of(
            _array(shape),
            _array(shape, st.just(np.float64), finite=True).map(lambda a: np.clip(a, 0, 1023))))
    elif kind == "vicon":
        angles = draw(hnp.arrays(np.float64, (3,), elements=st.floats(-4, 4)))
        from ukf_orientation.core import quaternion as quat

        r = quat.to_matrix(quat.from_euler(angles))
        data = draw(st.one_of(_array(shape),
                              st.just(np.repeat(r[:, :, None], n, axis=2))))
    else:
        data = draw(st.one_of(_array(shape), _array(shape, st.just(np.uint8))))
    m = draw(st.one_of(st.just(n), st.integers(0, 10)))
    ts = draw(st.one_of(_stamps(m), _array(_shape(3, 4))))
    out = {key: data, "ts": ts}
    drop = draw(st.sampled_from([None, key, "ts"]))
    if drop:
        del out[drop]
    return out


def _valid_contents(kind, n):
    """A well-formed file of ``kind`` with ``n`` samples."""
    from ukf_orientation.core import quaternion as quat

    ts = 1.3e9 + 0.01 * np.arange(n)[None, :]
    if kind == "imu":
        return {"vals": np.full((6, n), 500.0), "ts": ts}
    if kind == "vicon":
        r = quat.to_matrix(quat.from_euler([0.1, -0.2, 0.3]))
        return {"rots": np.repeat(r[:, :, None], n, axis=2), "ts": ts}
    return {"cam": np.zeros((4, 3, 3, n), np.uint8), "ts": ts}


def _check_imu(rec):
    assert rec.counts.ndim == 2 and rec.counts.shape[1] == 6 and rec.counts.dtype == np.float64
    assert len(rec) == rec.counts.shape[0] > 0
    assert np.isfinite(rec.counts).all() and rec.counts.min() >= 0 and rec.counts.max() <= 1023


def _check_vicon(rec):
    assert rec.rots.shape == (len(rec), 3, 3) and rec.quats.shape == (len(rec), 4)
    assert np.isfinite(rec.rots).all()
    np.testing.assert_allclose(np.linalg.norm(rec.quats, axis=1), 1.0, atol=1e-6)


def _check_camera(rec):
    assert rec.frames.dtype == np.uint8 and rec.frames.ndim == 4 and rec.frames.shape[3] == 3
    assert rec.frames.shape[0] == len(rec) > 0


CHECKS = {"imu": (ds.load_imu, _check_imu), "vicon": (ds.load_vicon, _check_vicon),
          "camera": (ds.load_camera, _check_camera)}


@pytest.mark.parametrize("kind", sorted(CHECKS))
def test_loaders_raise_dataset_error_or_return_valid_data(kind):
    load, check = CHECKS[kind]
    outcomes = {"DatasetError": 0, "loaded": 0}

    # A valid file is a rare draw for some kinds (right shape, good values and stamps,
    # nothing dropped), and which draws come up depends on the process's history: three
    # valid files always run as explicit examples, so both branches are always exercised.
    valid = [_valid_contents(kind, n) for n in (1, 2, 5)]

    @SETTINGS
    @example(contents=valid[0])
    @example(contents=valid[1])
    @example(contents=valid[2])
    @given(contents=mat_contents(kind))
    def run(contents):
        with tempfile.TemporaryDirectory() as d:
            path = Path(d) / f"{kind}.mat"
            scipy.io.savemat(path, contents)
            try:
                rec = load(path)
            except DatasetError as exc:
                assert path.name in str(exc) and "\n" not in str(exc)
                outcomes["DatasetError"] += 1
                return
        outcomes["loaded"] += 1
        check(rec)
        assert rec.ts.dtype == np.float64 and np.isfinite(rec.ts).all()
        assert np.all(np.diff(rec.ts) > 0)

    run()
    assert min(outcomes.values()) >= 3, outcomes     # both branches were exercised


def test_loaders_on_random_or_cut_bytes():
    outcomes = {"DatasetError": 0, "loaded": 0}

    # keep=10_000 with no data: the whole good file, which load_imu reads.
    @SETTINGS
    @example(data=b"", keep=10_000)
    @given(data=st.binary(min_size=0, max_size=600), keep=st.integers(0, 400))
    def run(data, keep):
        with tempfile.TemporaryDirectory() as d:
            good = Path(d) / "good.mat"
            scipy.io.savemat(good, {"vals": np.full((6, 5), 500, np.uint16),
                                    "ts": np.arange(5.0)[None, :]})
            for name, blob in (("random.mat", data), ("cut.mat", good.read_bytes()[:keep]),
                               ("spliced.mat", good.read_bytes()[:keep] + data)):
                path = Path(d) / name
                path.write_bytes(blob)
                for load in (ds.load_imu, ds.load_vicon, ds.load_camera):
                    try:
                        load(path)
                    except DatasetError as exc:
                        assert name in str(exc)
                        outcomes["DatasetError"] += 1
                    else:
                        outcomes["loaded"] += 1

    run()
    assert min(outcomes.values()) >= 1, outcomes     # both branches were exercised


# ---- calibration ------------------------------------------------------------------------------
FIELDS = ["accel_bias", "accel_scale", "gyro_bias", "gyro_scale", "gyro_freeze",
          "gyro_freeze_tolerance", "gyro_scale_std", "source"]
SCALAR = st.one_of(st.none(), st.booleans(), st.integers(-10**6, 10**6),
                   st.floats(allow_nan=True, allow_infinity=True), st.text(max_size=5))
VALUE = st.one_of(SCALAR, st.lists(SCALAR, max_size=4),
                  st.lists(st.floats(-2000, 2000), min_size=3, max_size=3),
                  st.lists(st.lists(st.integers(0, 5), max_size=2), max_size=3),
                  st.dictionaries(st.text(max_size=3), SCALAR, max_size=2))
MAPPING = st.dictionaries(st.one_of(st.sampled_from(FIELDS), st.text(max_size=6)), VALUE,
                          max_size=9)


def _check_calibration(cal):
    assert isinstance(cal, Calibration)
    for name in ("accel_bias", "accel_scale", "gyro_bias", "gyro_scale", "gyro_freeze"):
        v = getattr(cal, name)
        assert isinstance(v, tuple) and len(v) == 3 and all(
            isinstance(x, float) and math.isfinite(x) for x in v)
    a, g, f = cal.apply(np.full((4, 6), 500.0))
    assert np.isfinite(a).all() and np.isfinite(g).all() and f.dtype == bool


GOOD = {"accel_bias": [511, 501, 503], "accel_scale": [-0.094, -0.094, 0.094],
        "gyro_bias": [373.6, 375.4, 369.6], "gyro_scale": [0.0169, 0.0169, 0.0169]}
CHANGED = st.dictionaries(st.sampled_from(FIELDS), VALUE, max_size=3).map(
    lambda c: {**GOOD, **c})


def test_calibration_from_random_mappings():
    outcomes = {"CalibrationError": 0, "Calibration": 0}

    @SETTINGS
    @example(d=GOOD)
    @example(d={**GOOD, "gyro_bias": "x"})
    @given(d=st.one_of(MAPPING, VALUE, CHANGED, st.just(GOOD)))
    def run(d):
        try:
            cal = Calibration.from_dict(d, where="random.yaml")
        except CalibrationError as exc:
            assert "random.yaml" in str(exc) and "\n" not in str(exc)
            outcomes["CalibrationError"] += 1
            return
        outcomes["Calibration"] += 1
        _check_calibration(cal)

    run()
    assert min(outcomes.values()) >= 2, outcomes     # both branches were exercised


def test_calibration_yaml_files():
    outcomes = {"CalibrationError": 0, "Calibration": 0}

    @SETTINGS
    @example(changes={}, text="[")
    @given(changes=st.dictionaries(st.sampled_from(FIELDS), VALUE, max_size=3),
           text=st.text(max_size=80))
    def run(changes, text):
        with tempfile.TemporaryDirectory() as d:
            for name, body in (("changed.yaml", yaml.safe_dump({**GOOD, **changes})),
                               ("text.yaml", text)):
                path = Path(d) / name
                path.write_text(body)
                try:
                    cal = Calibration.load(path)
                except CalibrationError as exc:
                    assert name in str(exc) and "\n" not in str(exc)
                    outcomes["CalibrationError"] += 1
                    continue
                outcomes["Calibration"] += 1
                _check_calibration(cal)

    run()
    assert min(outcomes.values()) >= 1, outcomes     # both branches were exercised


# ---- the ukf node's handler ---------------------------------------------------------------------
FLOAT = st.one_of(st.floats(allow_nan=True, allow_infinity=True),
                  st.floats(-50.0, 50.0), st.sampled_from([0.0, 9.80665, -9.80665, 1e300]))
SAMPLE = st.tuples(
    st.sampled_from([0.0, 0.0096, 0.01, 0.01, 0.01, -0.005, -3.0, 0.2, 240.0]),  # stamp step
    st.tuples(FLOAT, FLOAT, FLOAT), st.tuples(FLOAT, FLOAT, FLOAT),
    st.booleans())


@pytest.fixture(scope="module")
def module_context():
    import rclpy
    import rclpy.context

    ctx = rclpy.context.Context()
    rclpy.init(context=ctx)
    yield ctx
    rclpy.try_shutdown(context=ctx)


def test_ukf_handler_never_raises_and_outputs_are_unit_or_rejected(module_context):
    from ukf_orientation.conversions.imu import diagonal_covariance, imu_message
    from ukf_orientation.conversions.stamp import seconds_to_nanoseconds
    from ukf_orientation.nodes.ukf_node import UkfNode

    cov = diagonal_covariance([1e-4] * 3)
    outcomes = {"rejected": 0, "published": 0}

    @settings(max_examples=50, deadline=None, derandomize=True,
              suppress_health_check=[HealthCheck.too_slow])
    @given(t0=st.floats(0.0, 2.0e9), samples=st.lists(SAMPLE, min_size=1, max_size=40))
    def run(t0, samples):
        node = UkfNode(context=module_context)
        try:
            t = t0
            for step, accel, gyro, valid in samples:
                t = max(0.0, t + step)
                msg = imu_message(seconds_to_nanoseconds(t), "imu_link", accel, gyro,
                                  accel_cov=cov, gyro_cov=cov, gyro_valid=valid)
                before = node.counters()
                node._on_imu(msg)
                after = node.counters()
                assert after["received"] == before["received"] + 1
                rejected = (after["rejected_nonfinite"] + after["rejected_dt"]
                            - before["rejected_nonfinite"] - before["rejected_dt"])
                published = after["published"] - before["published"]
                assert rejected + published == 1
                outcomes["rejected" if rejected else "published"] += 1
                if published:
                    q = node.ukf.q
                    assert np.isfinite(q).all() and abs(float(q @ q) - 1.0) < 1e-9
                    c = node.ukf.orientation_covariance()
                    assert np.isfinite(c).all() and np.allclose(c, c.T, atol=1e-12)
                    assert all(map(math.isfinite, accel)) and (
                        not valid or all(map(math.isfinite, gyro)))
        finally:
            node.destroy_node()

    run()
    assert min(outcomes.values()) >= 20, outcomes     # both branches were exercised


def test_stamp_conversion_exact_or_value_error():
    from ukf_orientation.conversions.stamp import (
        seconds_to_stamp, stamp_to_nanoseconds, stamp_to_seconds, seconds_to_nanoseconds)

    outcomes = {"ValueError": 0, "converted": 0}

    @SETTINGS
    @example(t=math.nan)
    @example(t=1.3e9 + 0.25)
    @given(t=st.one_of(st.floats(allow_nan=True, allow_infinity=True), st.floats(0, 2.1e9)))
    def run(t):
        try:
            s = seconds_to_stamp(t)
        except ValueError:
            assert not math.isfinite(t) or t < 0 or t >= 2 ** 31
            outcomes["ValueError"] += 1
            return
        outcomes["converted"] += 1
        assert stamp_to_nanoseconds(s) == seconds_to_nanoseconds(t)
        assert abs(stamp_to_seconds(s) - t) <= max(5e-10, abs(t) * 2.3e-16)

    run()
    assert min(outcomes.values()) >= 2, outcomes     # both branches were exercised


ENCODINGS = st.sampled_from(["rgb8", "bgr8", "rgba8", "bgra8", "mono8", "rgb16", "32FC1", "",
                             "RGB8"])


@st.composite
def image_messages(draw):
    from sensor_msgs.msg import Image

    m = Image()
    m.width = draw(st.integers(0, 12))
    m.height = draw(st.integers(0, 12))
    m.encoding = draw(ENCODINGS)
    m.step = draw(st.one_of(st.integers(0, 60), st.just(3 * m.width), st.just(4 * m.width)))
    size = draw(st.one_of(st.integers(0, 800), st.just(m.step * m.height)))
    m.data = bytes(draw(st.binary(min_size=size, max_size=size)))
    m.header.stamp.sec = draw(st.integers(0, 2 ** 31 - 1))
    m.header.stamp.nanosec = draw(st.integers(0, 999_999_999))
    return m


def _valid_image(width=4, height=3, encoding="rgb8"):
    from sensor_msgs.msg import Image

    m = Image()
    m.width, m.height, m.encoding, m.step = width, height, encoding, 3 * width
    m.data = bytes(range(3 * width * height))
    return m


def test_image_conversion_raises_only_its_own_error():
    from ukf_orientation.conversions.image import ImageConversionError, image_to_rgb

    outcomes = {"ImageConversionError": 0, "converted": 0}

    @SETTINGS
    @example(msg=_valid_image())
    @example(msg=_valid_image(encoding="bgr8"))
    @given(msg=image_messages())
    def run(msg):
        try:
            rgb = image_to_rgb(msg)
        except ImageConversionError as exc:
            assert "\n" not in str(exc)
            outcomes["ImageConversionError"] += 1
            return
        outcomes["converted"] += 1
        assert rgb.shape == (msg.height, msg.width, 3) and rgb.dtype == np.uint8

    run()
    assert min(outcomes.values()) >= 2, outcomes     # both branches were exercised


def test_stitcher_handler_counts_every_random_frame(module_context, tmp_path):
    from rclpy.parameter import Parameter

    from ukf_orientation.nodes.stitcher_node import StitcherNode

    node = StitcherNode(context=module_context, parameter_overrides=[
        Parameter("output_path", value=""), Parameter("image_width", value=4),
        Parameter("image_height", value=3), Parameter("canvas_width", value=32),
        Parameter("canvas_height", value=16), Parameter("publish_rate", value=0.0)])
    seen = []
    outcomes = {"dropped": 0, "kept": 0}

    def dropped():
        return sum(v for k, v in node.counters.items() if k.startswith("frames_")
                   and k not in ("frames_received", "frames_pending_at_exit"))

    @SETTINGS
    @example(msg=_valid_image())
    @example(msg=_valid_image(encoding="bgr8"))
    @given(msg=image_messages())
    def run(msg):
        before = dropped()
        node._on_image(msg, {})
        seen.append(1)
        assert node.counters["frames_received"] == len(seen)
        assert dropped() + node.pairing.pending == len(seen)
        outcomes["dropped" if dropped() > before else "kept"] += 1

    try:
        run()
    finally:
        node.destroy_node()
    assert min(outcomes.values()) >= 2, outcomes     # both branches were exercised
