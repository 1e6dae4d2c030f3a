"""A bag with a magnetometer (issue 20, offline): ``estimate`` and ``evaluate`` use its
``sensor_msgs/msg/MagneticField`` topic (``--mag-topic``, ``--no-mag``), ``evaluate``
scores it without heading alignment and says so, and the player replays it on
``imu/mag``. The bags are written by rosbags' own Writer (as ``ros2 bag record`` writes
them) from the simulator: a calibrated IMU on a slow hand-held motion, its magnetometer
at 50 Hz on its own stamps, the true orientation (ENU, magnetic north +y)."""
from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from rclpy.parameter import Parameter
from sensor_msgs.msg import MagneticField

from ros_helpers import ros  # noqa: F401 (a fixture)
from ukf_orientation.bags import jazzy_typestore, offered_qos
from ukf_orientation.cli import main as cli_main
from ukf_orientation.commands.evaluate import read_estimate_csv
from ukf_orientation.core.data.evaluation import broad_errors
from ukf_orientation.core.filter.world_frame import yaw_rotation
from ukf_orientation.core import quaternion as quat
from ukf_orientation.core.sim.magnetometer import MagSpec, sample_mag
from ukf_orientation.core.sim.motions import motion
from ukf_orientation.core.sim.sensors import sample_imu, sensor
from ukf_orientation.nodes._common import qos_profile
from ukf_orientation.nodes.player_node import PlayerNode
from test_player_node import Sink

T0_NS = 1_700_000_000 * 10**9


def write_sim_bag(path: Path, seconds: float = 30.0, *, with_mag: bool = True,
                  seed: int = 5, mag_spec: MagSpec | None = None, mag_scale: float = 1.0,
                  mag_topics: tuple[str, ...] = ("/imu/mag",),
                  mag_type: str = "sensor_msgs/msg/MagneticField"):
    """The simulated bag (see the module text); returns the recording and the
    magnetometer samples. ``mag_scale``: the field written times this (1e6: a driver
    that writes µT, ignoring REP 145); ``mag_topics``: the MagneticField topics, each
    with the same samples; ``mag_type``: their type (``geometry_msgs/msg/Vector3Stamped``:
    a driver that publishes the field as a plain vector)."""
    from rosbags.rosbag2 import StoragePlugin, Writer

    rec = sample_imu(motion("slow", seconds, seed=seed), sensor("calibrated"), seed=seed)
    # The motion turned about the vertical by 1.7 rad (the body's readings do not change):
    # a start far from heading 0, which a 6-axis filter keeps.
    rec.orientation = quat.multiply(yaw_rotation(1.7), rec.orientation)
    ms = sample_mag(rec.ts, rec.orientation, mag_spec or MagSpec(rate_hz=50.0), seed=seed)
    ts = jazzy_typestore()
    T = ts.types
    Header, Time = T["std_msgs/msg/Header"], T["builtin_interfaces/msg/Time"]
    V3, Q = T["geometry_msgs/msg/Vector3"], T["geometry_msgs/msg/Quaternion"]

    def header(ns):
        return Header(stamp=Time(sec=ns // 10**9, nanosec=ns % 10**9), frame_id="imu_link")

    cov = np.diag([1e-4] * 3).ravel()
    msgs = []
    for j in range(rec.ts.size):
        ns = T0_NS + int(round(rec.ts[j] * 1e9))
        msgs.append((ns, "imu", T["sensor_msgs/msg/Imu"](
            header=header(ns), orientation=Q(x=0.0, y=0.0, z=0.0, w=1.0),
            orientation_covariance=np.array([-1.0] + [0.0] * 8),
            angular_velocity=V3(*map(float, rec.gyro[j])), angular_velocity_covariance=cov,
            linear_acceleration=V3(*map(float, rec.accel[j])),
            linear_acceleration_covariance=cov)))
        q = rec.orientation[j]
        msgs.append((ns, "gt", T["geometry_msgs/msg/QuaternionStamped"](
            header=Header(stamp=Time(sec=ns // 10**9, nanosec=ns % 10**9), frame_id="enu"),
            quaternion=Q(x=float(q[1]), y=float(q[2]), z=float(q[3]), w=float(q[0])))))
    if with_mag:
        for j in range(ms.ts.size):
            ns = T0_NS + int(round(ms.ts[j] * 1e9)) + 3_000_000        # 3 ms after
            v = V3(*map(float, ms.mag[j] * mag_scale))
            msgs.append((ns, "mag", T["sensor_msgs/msg/MagneticField"](
                header=header(ns), magnetic_field=v, magnetic_field_covariance=np.zeros(9))
                if mag_type.endswith("MagneticField") else T[mag_type](header=header(ns),
                                                                       vector=v)))
    msgs.sort(key=lambda m: m[0])
    types = {"imu": ("/imu/data_raw", "sensor_msgs/msg/Imu"),
             "gt": ("/ground_truth/orientation", "geometry_msgs/msg/QuaternionStamped")}
    for i, name in enumerate(mag_topics if with_mag else ()):
        types[f"mag{i}"] = (name, mag_type)
    with Writer(path, version=9, storage_plugin=StoragePlugin.MCAP) as w:
        conns = {k: w.add_connection(name, typ, typestore=ts,
                                     offered_qos_profiles=[offered_qos(depth=10)])
                 for k, (name, typ) in types.items()}
        for ns, kind, m in msgs:
            for k in ([kind] if kind != "mag" else [c for c in conns if c.startswith("mag")]):
                w.write(conns[k], ns + 1000, ts.serialize_cdr(m, types[k][1]))
    return rec, ms


@pytest.fixture(scope="module")
def mag_bags(tmp_path_factory):
    root = tmp_path_factory.mktemp("magbags")
    rec, ms = write_sim_bag(root / "with_mag")
    write_sim_bag(root / "without_mag", with_mag=False)
    return root / "with_mag", root / "without_mag", rec, ms


def _heading_rms_deg(q, q_true) -> float:
    h = broad_errors(q, q_true)[1]
    return float(np.degrees(np.sqrt(np.mean(h[200:] ** 2))))


def test_estimate_uses_the_bags_magnetometer_and_no_mag_is_the_six_axis_csv(
        mag_bags, tmp_path, capsys):
    with_mag, without_mag, rec, _ = mag_bags
    outs = {}
    for name, bag, extra in (("mag", with_mag, []), ("no-mag", with_mag, ["--no-mag"]),
                             ("6d", without_mag, [])):
        outs[name] = tmp_path / f"{name}.csv"
        assert cli_main(["estimate", str(bag), "-o", str(outs[name]), *extra]) == 0
        text = capsys.readouterr().out
        assert ("+ /imu/mag" in text and "heading absolute" in text) == (name == "mag"), text
    assert outs["no-mag"].read_bytes() == outs["6d"].read_bytes()
    _, q_mag = read_estimate_csv(outs["mag"])
    _, q_6d = read_estimate_csv(outs["6d"])
    # Without alignment: the magnetometer's heading is the truth's (ENU, magnetic north
    # +y); the 6-axis one starts at 0 and is far off.
    assert _heading_rms_deg(q_mag, rec.orientation) < 3.0
    assert _heading_rms_deg(q_6d, rec.orientation) > 20.0


def test_evaluate_scores_a_magnetometer_run_without_heading_alignment(mag_bags, tmp_path,
                                                                      capsys):
    with_mag, _, _, _ = mag_bags
    js = tmp_path / "m.json"
    assert cli_main(["evaluate", str(with_mag), "--json", str(js)]) == 0
    text = capsys.readouterr().out
    assert "WITHOUT heading alignment" in text and "heading RMSE (no alignment)" in text
    doc = json.loads(js.read_text())
    assert doc["magnetometer"] == "/imu/mag" and doc["heading_aligned"] is False
    assert doc["metrics"]["heading"] < 3.0 and doc["metrics"]["total"] < 3.5
    assert cli_main(["evaluate", str(with_mag), "--no-mag"]) == 0
    text = capsys.readouterr().out
    assert "WITHOUT heading alignment" not in text and "heading RMSE" not in text


def test_evaluate_scores_an_estimate_with_an_absolute_heading(mag_bags, tmp_path, capfd):
    """`estimate` with the magnetometer, then `evaluate --estimate --absolute-heading`:
    the same figures as evaluate running the filter itself (no heading alignment); the
    flag without --estimate is a one-line error."""
    with_mag, _, _, _ = mag_bags
    est, js_est, js_run = (tmp_path / n for n in ("mag.csv", "est.json", "run.json"))
    assert cli_main(["estimate", str(with_mag), "-o", str(est)]) == 0
    assert cli_main(["evaluate", str(with_mag), "--json", str(js_run)]) == 0
    capfd.readouterr()
    assert cli_main(["evaluate", str(with_mag), "--estimate", str(est), "--absolute-heading",
                     "--json", str(js_est)]) == 0
    text = capfd.readouterr().out
    assert "WITHOUT heading alignment" in text and "heading RMSE (no alignment)" in text
    doc, run = json.loads(js_est.read_text()), json.loads(js_run.read_text())
    assert doc["heading_aligned"] is False
    for k in ("heading", "total", "tilt"):
        assert doc["metrics"][k] == pytest.approx(run["metrics"][k], abs=1e-6), k
    assert cli_main(["evaluate", str(with_mag), "--estimate", str(est)]) == 0
    assert "heading RMSE" not in capfd.readouterr().out           # aligned by default
    capfd.readouterr()
    assert cli_main(["evaluate", str(with_mag), "--absolute-heading"]) == 2
    err = capfd.readouterr().err
    assert "applies to --estimate" in err and len(err.strip().splitlines()) == 1, err


def _looped(src: Path, dst: Path, passes: int = 2) -> None:
    """``src``'s messages written ``passes`` times one after the other (log times going
    on, header stamps the same each pass: a bag that loops, whose stamps go back)."""
    from ukf_orientation.bags import BagWriter, open_bag

    with open_bag(src) as b:
        msgs = [(topic, ns, bytes(data)) for topic, ns, data in b.messages()]
        types = {t.name: t.msgtype for t in b.topics}
    span = msgs[-1][1] - msgs[0][1] + 10_000_000
    w = BagWriter(dst, "mcap")
    conns = {name: w.add_topic(name, typ) for name, typ in types.items()}
    for k in range(passes):
        for topic, ns, data in msgs:
            w.write(conns[topic], ns + k * span, data)
    w.close()


def test_magnetometer_counts_add_up_across_a_stamp_reset(tmp_path, capsys):
    """Issue 28, item 9: across a stamp reset each part of the offline filter took every
    magnetometer sample stamped within its IMU stamps, so a bag that loops counted its
    samples twice ("1105 of 1000"; another case 720: samples in no part were not counted).
    Each sample now belongs to one part, as the node receives it (the bag's log times):
    the counts add up to the bag's samples, and the second pass is the estimate of that
    pass alone, byte for byte."""
    one, two = tmp_path / "one", tmp_path / "two"
    _, ms = write_sim_bag(one, seconds=8.0)
    _looped(one, two)
    assert cli_main(["estimate", str(one), "-o", str(tmp_path / "one.csv")]) == 0
    out_one = capsys.readouterr().out
    assert cli_main(["estimate", str(two), "-o", str(tmp_path / "two.csv")]) == 0
    out_two = capsys.readouterr().out
    assert "1 reset(s)" in out_two, out_two

    def counted(text: str) -> int:
        return int(text.split("magnetometer: ")[1].split(" sample(s)")[0])

    assert counted(out_one) == ms.ts.size, out_one
    assert counted(out_two) == 2 * ms.ts.size, out_two
    rows_one = (tmp_path / "one.csv").read_text().splitlines()
    rows_two = (tmp_path / "two.csv").read_text().splitlines()
    n = len(rows_one) - 1
    assert rows_two[1 + n:] == rows_one[1:]                 # the second pass: a fresh filter


def test_two_magnetometers_are_not_paired_silently(tmp_path, capfd):
    """Issue 28, item 11: a bag with two MagneticField topics was paired with the first
    one without a word. ``estimate`` and ``calibrate-mag`` now ask for ``--mag-topic`` in
    one line naming both; with it, the topic given is used."""
    bag = tmp_path / "two"
    write_sim_bag(bag, seconds=6.0, mag_topics=("/imu/mag", "/mag2"))
    for argv in (["estimate", str(bag), "-o", str(tmp_path / "e.csv")],
                 ["calibrate-mag", str(bag), "-o", str(tmp_path / "m.yaml")]):
        assert cli_main(argv) == 2
        err = capfd.readouterr().err
        assert len(err.strip().splitlines()) == 1 and "Traceback" not in err, err
        assert "/imu/mag, /mag2" in err and "--mag-topic" in err, err
    assert not (tmp_path / "e.csv").exists() and not (tmp_path / "m.yaml").exists()
    assert cli_main(["estimate", str(bag), "--mag-topic", "/mag2", "-o",
                     str(tmp_path / "e.csv")]) == 0
    assert "+ /mag2" in capfd.readouterr().out


def test_a_magnetometer_topic_of_another_type_is_said(tmp_path, capfd):
    """Issue 28, item 11: an ``/imu/mag`` of another type (a Vector3Stamped) gave a 6-axis
    run without a word. One warning names the topic and its type; the CSV is the 6-axis
    one; ``--no-mag`` says so and is quiet."""
    bag, plain = tmp_path / "vec", tmp_path / "plain"
    write_sim_bag(bag, seconds=6.0, mag_type="geometry_msgs/msg/Vector3Stamped")
    write_sim_bag(plain, seconds=6.0, with_mag=False)
    assert cli_main(["estimate", str(bag), "-o", str(tmp_path / "v.csv")]) == 0
    warnings = [ln for ln in capfd.readouterr().err.splitlines() if "warning" in ln]
    assert len(warnings) == 1, warnings
    assert "/imu/mag is geometry_msgs/msg/Vector3Stamped" in warnings[0], warnings
    assert "6-axis" in warnings[0], warnings
    assert cli_main(["estimate", str(plain), "-o", str(tmp_path / "p.csv")]) == 0
    assert (tmp_path / "v.csv").read_bytes() == (tmp_path / "p.csv").read_bytes()
    capfd.readouterr()
    assert cli_main(["estimate", str(bag), "--no-mag", "-o", str(tmp_path / "n.csv")]) == 0
    assert "warning" not in capfd.readouterr().err


def test_the_units_warning_names_the_magnetometer_topic(tmp_path, capfd):
    """Issue 28, item 7: ``estimate`` on a bag whose field is in µT said "BAG
    /imu/data_raw: the magnetic field's norm is 50 T …": the IMU's topic, not the
    magnetometer's. One warning naming the magnetometer's topic."""
    bag = tmp_path / "ut"
    write_sim_bag(bag, seconds=6.0, mag_scale=1e6)
    assert cli_main(["estimate", str(bag), "-o", str(tmp_path / "e.csv")]) == 0
    warnings = [ln for ln in capfd.readouterr().err.splitlines() if "warning" in ln]
    assert len(warnings) == 1 and "is it in µT?" in warnings[0], warnings
    assert "ut /imu/mag:" in warnings[0] and "/imu/data_raw" not in warnings[0], warnings


@pytest.mark.parametrize("options", [
    ["--mag-calibration", "{cal}"], ["--no-mag"], ["--mag-topic", "/imu/mag"],
    ["--topic", "/imu/data_raw"], ["--params", "{params}"], ["--rest-bias", "all"],
    ["--no-mag", "--mag-calibration", "{cal}"]])
def test_evaluate_estimate_refuses_the_options_of_the_filter(mag_bags, tmp_path, capfd,
                                                             options):
    """Issue 28, item 8: ``evaluate BAG --estimate CSV`` ignored ``--mag-calibration`` and
    ``--no-mag`` silently (the filter does not run): every option that only acts on the
    filter is refused in one line naming it; the profile and stamp options still apply."""
    with_mag, _, _, _ = mag_bags
    est = tmp_path / "est.csv"
    assert cli_main(["estimate", str(with_mag), "-o", str(est)]) == 0
    cal = tmp_path / "mag.yaml"
    cal.write_text("mag_bias: [0.0, 0.0, 0.0]\n")
    params = tmp_path / "params.yaml"
    params.write_text("velocity_std: 0.3\n")
    capfd.readouterr()
    argv = [o.format(cal=cal, params=params) for o in options]
    code = cli_main(["evaluate", str(with_mag), "--estimate", str(est), *argv])
    err = capfd.readouterr().err
    assert code == 2 and len(err.strip().splitlines()) == 1 and "Traceback" not in err, err
    assert "not to --estimate" in err, err
    for opt in (o for o in options if o.startswith("--")):
        assert opt in err, (opt, err)
    # What does apply to an estimate: the stamp policy and the profile.
    assert cli_main(["evaluate", str(with_mag), "--estimate", str(est), "--profile", "none",
                     "--reset-on-time-jump", "2"]) == 0


@pytest.mark.parametrize("args, expect", [
    (["--mag-topic", "/nope"], "no topic /nope"),
    (["--mag-topic", "/imu/data_raw"], "not sensor_msgs/msg/MagneticField"),
    (["--mag-topic", "/imu/mag", "--no-mag"], "exclude each other")])
def test_magnetometer_options_errors_are_one_line(mag_bags, tmp_path, capfd, args, expect):
    with_mag, _, _, _ = mag_bags
    code = cli_main(["estimate", str(with_mag), "-o", str(tmp_path / "x.csv"), *args])
    err = capfd.readouterr().err
    assert code != 0 and expect in err and "Traceback" not in err, err
    assert len(err.strip().splitlines()) == 1, err


def test_the_player_replays_the_magnetometer_on_imu_mag(ros, tmp_path):
    # A 6 s bag of its own (the module's is 30 s, for the heading's convergence; what is
    # replayed does not depend on the length)
    with_mag = tmp_path / "with_mag"
    rec, ms = write_sim_bag(with_mag, seconds=6.0)
    n_imu, n_mag = rec.ts.size, ms.ts.size
    sink = Sink(ros)
    got: list[MagneticField] = []
    sink.node.create_subscription(MagneticField, "imu/mag", got.append, qos_profile(0))
    player = ros.add(PlayerNode, parameter_overrides=[
        Parameter("bag", value=str(with_mag)), Parameter("rate", value=0.0),
        Parameter("wait_for_subscribers", value=1)])
    ros.executor.spin_until_future_complete(player.finished, timeout_sec=120.0)
    assert player.finished.done()
    assert ros.spin_until(lambda: len(got) >= n_mag, 10.0), (len(got), n_mag)
    np.testing.assert_array_equal(
        [[m.magnetic_field.x, m.magnetic_field.y, m.magnetic_field.z] for m in got],
        ms.mag[:n_mag])
    assert got[0].header.frame_id == "imu_link"
    assert player.counts["imu/mag"] == n_mag and player.counts["imu/data_raw"] == n_imu


def test_only_topics_named_like_a_magnetometer_are_taken_for_one():
    """``/camera/image_raw`` has "mag" in it ("image") and drew the warning on every bag
    with a camera; words starting with "mag" are what names a magnetometer."""
    from ukf_orientation.bags.streams import named_like_magnetometer

    for name in ("/imu/mag", "/mag", "/imu/mag_raw", "/imu/magnetic_field", "/imuMag",
                 "/sensors/mag0", "/imu/Magnetometer/"):
        assert named_like_magnetometer(name), name
    for name in ("/camera/image_raw", "/image", "/imu/data_raw", "/camera/imageMag_x/raw",
                 "/imag", "/omega"):
        assert not named_like_magnetometer(name), name
