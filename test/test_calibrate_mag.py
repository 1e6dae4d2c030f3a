"""``ukf-orientation calibrate-mag BAG``: hard and soft iron recovered from a simulated
bag (rosbags-written, the simulator's magnetometer with known iron), the calibration
making the field's norm constant, taken by ``estimate --mag-calibration`` and the ukf
node's ``mag_calibration_file``; a rotation about one axis refused in one line."""
from __future__ import annotations

import numpy as np
import pytest
from rclpy.parameter import Parameter

from ros_helpers import ros  # noqa: F401 (a fixture)
from test_bags_mag import write_sim_bag
from ukf_orientation.cli import main as cli_main
from ukf_orientation.core import quaternion as quat
from ukf_orientation.core.data.mag_calibration import (
    MagCalibration, MagCalibrationError, fit_mag_calibration)
from ukf_orientation.core.sim.magnetometer import MagSpec, sample_mag
from ukf_orientation.nodes.ukf_node import UkfNode

HARD = (20e-6, -10e-6, 5e-6)                              # T
SOFT = ((1.1, 0.05, 0.0), (0.05, 0.95, 0.03), (0.0, 0.03, 1.02))


@pytest.fixture(scope="module")
def iron_bag(tmp_path_factory):
    root = tmp_path_factory.mktemp("iron")
    rec, ms = write_sim_bag(root / "iron", mag_spec=MagSpec(hard_iron=HARD, soft_iron=SOFT,
                                                             rate_hz=50.0))
    return root / "iron", rec, ms


def test_hard_and_soft_iron_are_recovered_and_the_norm_made_constant(iron_bag, tmp_path,
                                                                      capsys):
    bag, _, ms = iron_bag
    out = tmp_path / "mag.yaml"
    assert cli_main(["calibrate-mag", str(bag), "-o", str(out)]) == 0
    text = capsys.readouterr().out
    assert "wrote" in text and "field norm" in text
    cal = MagCalibration.load(out)
    np.testing.assert_allclose(cal.bias, HARD, atol=0.3e-6)          # 0.3 µT
    A = np.array(SOFT)
    # S = det(A)^(1/3) A⁻¹ for a symmetric soft iron (the module text)
    np.testing.assert_allclose(np.array(cal.soft_iron) @ A / np.linalg.det(A) ** (1 / 3),
                               np.eye(3), atol=5e-3)
    raw = np.linalg.norm(ms.mag, axis=1)
    fixed = np.linalg.norm(cal.apply(ms.mag), axis=1)
    assert raw.std() / raw.mean() > 0.1                               # far from a sphere
    assert fixed.std() / fixed.mean() < 0.01                          # the noise's scale
    # written by us: replaced without --force; a foreign file is not
    assert cli_main(["calibrate-mag", str(bag), "-o", str(out)]) == 0
    foreign = tmp_path / "mine.yaml"
    foreign.write_text("x: 1\n")
    assert cli_main(["calibrate-mag", str(bag), "-o", str(foreign)]) != 0
    assert "--force" in capsys.readouterr().err


def test_estimate_and_the_node_take_the_calibration(iron_bag, tmp_path, capsys, ros):
    bag, rec, ms = iron_bag
    cal_file = tmp_path / "mag.yaml"
    assert cli_main(["calibrate-mag", str(bag), "-o", str(cal_file)]) == 0
    from ukf_orientation.commands.evaluate import read_estimate_csv
    from ukf_orientation.core.data.evaluation import broad_errors

    errs = {}
    for name, extra in (("raw", []), ("cal", ["--mag-calibration", str(cal_file)])):
        csv = tmp_path / f"{name}.csv"
        assert cli_main(["estimate", str(bag), "-o", str(csv), *extra]) == 0
        _, q = read_estimate_csv(csv)
        h = broad_errors(q, rec.orientation)[1][rec.ts > 5.0]
        errs[name] = float(np.degrees(np.sqrt(np.mean(h ** 2))))
    capsys.readouterr()
    assert errs["cal"] < 2.5 and errs["cal"] < errs["raw"], errs
    node = ros.add(UkfNode, parameter_overrides=[
        Parameter("mag_calibration_file", value=str(cal_file))])
    expected = MagCalibration.load(cal_file).apply(ms.mag[0])
    np.testing.assert_allclose(node._mag_cal.apply(ms.mag[0]), expected)


def test_a_field_in_microtesla_is_refused_at_fit_time(tmp_path_factory, capfd):
    """Issue 28, item 5: a bag whose driver writes the field in µT (ignoring REP 145):
    calibrate-mag exited 0 with no units warning and wrote a calibration that every reader
    then refused (mag_bias above 0.01 T). It is refused at fit time in one line naming the
    topic and the unit, as the ukf node warns about the same readings; nothing written."""
    bag = tmp_path_factory.mktemp("microtesla") / "ut"
    write_sim_bag(bag, mag_spec=MagSpec(hard_iron=HARD, soft_iron=SOFT, rate_hz=50.0),
                  mag_scale=1e6)
    out = bag.parent / "mag.yaml"
    code = cli_main(["calibrate-mag", str(bag), "-o", str(out)])
    err = capfd.readouterr().err
    assert code == 2 and len(err.strip().splitlines()) == 1 and "Traceback" not in err, err
    assert "/imu/mag" in err and "is it in µT?" in err and "tesla (REP 145)" in err, err
    assert not out.exists()


def test_a_turn_about_one_axis_is_refused_in_one_line(tmp_path, capfd):
    t = np.linspace(0.0, 20.0, 1000)
    q = quat.from_euler(np.stack([0 * t + 0.1, 0 * t, t], 1))
    m = sample_mag(t, q, MagSpec(hard_iron=HARD), seed=1).mag
    with pytest.raises(MagCalibrationError, match="does not cover enough directions"):
        fit_mag_calibration(m)
    # the same through the command: a bag whose magnetometer only turned about z
    from test_bags_mag import T0_NS  # noqa: F401
    from rosbags.rosbag2 import StoragePlugin, Writer

    from ukf_orientation.bags import jazzy_typestore, offered_qos

    ts = jazzy_typestore()
    T = ts.types
    bag = tmp_path / "yaw_only"
    with Writer(bag, version=9, storage_plugin=StoragePlugin.MCAP) as w:
        c = w.add_connection("/imu/mag", "sensor_msgs/msg/MagneticField", typestore=ts,
                             offered_qos_profiles=[offered_qos(depth=10)])
        for j in range(t.size):
            ns = T0_NS + int(t[j] * 1e9)
            msg = T["sensor_msgs/msg/MagneticField"](
                header=T["std_msgs/msg/Header"](stamp=T["builtin_interfaces/msg/Time"](
                    sec=ns // 10**9, nanosec=ns % 10**9), frame_id="imu_link"),
                magnetic_field=T["geometry_msgs/msg/Vector3"](*map(float, m[j])),
                magnetic_field_covariance=np.zeros(9))
            w.write(c, ns, ts.serialize_cdr(msg, "sensor_msgs/msg/MagneticField"))
    code = cli_main(["calibrate-mag", str(bag), "-o", str(tmp_path / "m.yaml")])
    err = capfd.readouterr().err
    assert code != 0 and "does not cover enough directions" in err, err
    assert len(err.strip().splitlines()) == 1 and "Traceback" not in err
    assert not (tmp_path / "m.yaml").exists()


def test_a_bad_calibration_file_stops_the_node_in_one_line(tmp_path, capfd):
    from ukf_orientation.nodes.ukf_node import main as ukf_main

    bad = tmp_path / "bad.yaml"
    bad.write_text("mag_bias: [1, 2]\n")
    assert ukf_main(["ukf", "--ros-args", "-p", f"mag_calibration_file:={bad}"]) == 1
    text = "".join(capfd.readouterr())
    assert "'mag_bias' must be 3 numbers" in text and "Traceback" not in text
