"""Sensor profiles (ROS 2 parameters files) and the filter on any IMU: `estimate BAG`,
`evaluate BAG` with a QuaternionStamped or PoseStamped ground truth."""
from __future__ import annotations

import numpy as np
import pytest

from ukf_orientation.bags import BagError, jazzy_typestore, offered_qos
from ukf_orientation.bags.streams import read_imu, read_orientations
from ukf_orientation.cli import main as cli_main
from ukf_orientation.core import quaternion as quat
from ukf_orientation.core.sim.motions import motion
from ukf_orientation.core.filter.profiles import (
    MAT_PROFILE, ProfileError, available_profiles, find_profile, load_profile, profile_params)
from ukf_orientation.core.sim.sensors import sample_imu, sensor
from ukf_orientation.core.filter.ukf import estimate
from ukf_orientation.core.filter.params import FilterParams


# ---- profiles ------------------------------------------------------------------------
def test_the_ese650_profile_is_found_and_differs_from_the_defaults():
    assert MAT_PROFILE in available_profiles()
    path = find_profile("ese650")
    assert path.name == "ese650.yaml"
    p = profile_params("ese650")
    assert p != FilterParams() and p.gravity_direction_noise > 0
    assert profile_params(None) == FilterParams() == profile_params("none")
    # the player's section: the board's per-sample covariances
    player = load_profile("ese650", "player")
    assert len(player["angular_velocity_covariance"]) == 3


def test_bad_profiles_are_one_line_errors(tmp_path):
    with pytest.raises(ProfileError, match="unknown profile 'nope'.*ese650"):
        find_profile("nope")
    with pytest.raises(ProfileError, match="no such profile file"):
        find_profile(tmp_path / "missing.yaml")
    bad = tmp_path / "bad.yaml"
    bad.write_text("ukf:\n  ros__parameters:\n    velocity_std: -3.0\n")
    with pytest.raises(ProfileError, match="bad.yaml.*velocity_std"):
        profile_params(bad)
    flat = tmp_path / "flat.yaml"
    flat.write_text("velocity_std: 0.2\n")
    with pytest.raises(ProfileError, match="not a profile"):
        profile_params(flat)


def test_estimate_mat_applies_the_ese650_profile_by_default(sim_sets_root, tmp_path, capsys):
    imu = sim_sets_root / "imu" / "imuRaw1.mat"        # a simulated ESE650 board's raw file
    outs = {}
    for label, extra in (("default", []), ("ese650", ["--profile", "ese650"]),
                         ("none", ["--profile", "none"])):
        out = tmp_path / f"{label}.csv"
        assert cli_main(["estimate", str(imu), "-o", str(out), *extra]) == 0
        outs[label] = np.loadtxt(out, delimiter=",", skiprows=1)
    capsys.readouterr()
    np.testing.assert_array_equal(outs["default"], outs["ese650"])
    assert np.abs(outs["default"][:, 1:] - outs["none"][:, 1:]).max() > 1e-3


# ---- bags of sensor_msgs/Imu ---------------------------------------------------------
def _imu_bag(path, r, *, storage="mcap", truth="QuaternionStamped", accel_missing=()):
    """A bag as a ROS driver + a motion-capture system would record it: Imu in SI with
    header stamps, and the ground truth on its own topic."""
    from rosbags.rosbag2 import StoragePlugin, Writer

    ts = jazzy_typestore()
    T = ts.types
    plugin = StoragePlugin.MCAP if storage == "mcap" else StoragePlugin.SQLITE3
    t0 = 1_700_000_000 * 10 ** 9
    with Writer(path, version=9, storage_plugin=plugin) as w:
        ci = w.add_connection("/sensors/imu", "sensor_msgs/msg/Imu", typestore=ts,
                              offered_qos_profiles=[offered_qos(depth=10)])
        tname = f"geometry_msgs/msg/{truth}"
        cg = w.add_connection("/mocap/body", tname, typestore=ts,
                              offered_qos_profiles=[offered_qos(depth=10)])
        for j in range(len(r)):
            ns = t0 + int(round(r.ts[j] * 1e9))
            stamp = T["builtin_interfaces/msg/Time"](sec=ns // 10 ** 9, nanosec=ns % 10 ** 9)
            hdr = T["std_msgs/msg/Header"](stamp=stamp, frame_id="imu")
            acov = np.zeros(9)
            if j in accel_missing:
                acov[0] = -1.0
            msg = T["sensor_msgs/msg/Imu"](
                header=hdr, orientation=T["geometry_msgs/msg/Quaternion"](0.0, 0.0, 0.0, 1.0),
                orientation_covariance=np.array([-1.0] + [0.0] * 8),
                angular_velocity=T["geometry_msgs/msg/Vector3"](*map(float, r.gyro[j])),
                angular_velocity_covariance=np.zeros(9),
                linear_acceleration=T["geometry_msgs/msg/Vector3"](*map(float, r.accel[j])),
                linear_acceleration_covariance=acov)
            w.write(ci, ns, ts.serialize_cdr(msg, "sensor_msgs/msg/Imu"))
            if j % 3 == 0:
                qw, qx, qy, qz = map(float, r.orientation[j])
                q = T["geometry_msgs/msg/Quaternion"](qx, qy, qz, qw)
                hdr = T["std_msgs/msg/Header"](stamp=stamp, frame_id="mocap")
                if truth == "QuaternionStamped":
                    g = T[tname](header=hdr, quaternion=q)
                else:
                    g = T[tname](header=hdr, pose=T["geometry_msgs/msg/Pose"](
                        position=T["geometry_msgs/msg/Point"](0.0, 0.0, 0.0), orientation=q))
                w.write(cg, ns, ts.serialize_cdr(g, tname))
    return t0


@pytest.fixture(scope="module")
def sim_recording():
    return sample_imu(motion("rests", 15.0, seed=3), sensor("calibrated", 200.0), seed=3)


@pytest.mark.parametrize("storage", ["mcap", "sqlite3"])
def test_estimate_bag_equals_the_core_on_the_same_data(sim_recording, tmp_path, storage, capsys):
    r = sim_recording
    bag = tmp_path / "drive"
    t0 = _imu_bag(bag, r, storage=storage)
    out = tmp_path / "est.csv"
    assert cli_main(["estimate", str(bag), "-o", str(out)]) == 0
    text = capsys.readouterr().out
    assert f"{len(r)} orientations" in text and "/sensors/imu" in text
    rows = np.loadtxt(out, delimiter=",", skiprows=1)
    assert (out.read_text().splitlines()[0] == "stamp,qx,qy,qz,qw") and len(rows) == len(r)
    ns = t0 + np.round(r.ts * 1e9).astype(np.int64)
    # The stamps are the header stamps to the nanosecond (written as sec.nnnnnnnnn).
    written = [line.split(",")[0] for line in out.read_text().splitlines()[1:]]
    assert [int(s.replace(".", "")) for s in written] == ns.tolist()
    q = estimate((ns - ns[0]) / 1e9, r.accel, r.gyro)      # generic defaults for a bag
    assert np.abs(rows[:, 1:] - quat.to_xyzw(q)).max() < 2e-9


def test_imu_stream_honours_the_covariance_markers(sim_recording, tmp_path):
    bag = tmp_path / "marks"
    _imu_bag(bag, sim_recording, accel_missing=range(100, 150))
    s = read_imu(bag)
    assert s.topic == "/sensors/imu" and s.frame_id == "imu"
    assert (~s.accel_valid).sum() == 50 and s.gyro_valid.all()
    q, c = estimate(s.ts, s.accel, s.gyro, s.gyro_valid, accel_valid=s.accel_valid,
                    return_counters=True)
    assert c.accel_missing == 50


def test_bag_topic_errors_name_what_there_is(sim_recording, tmp_path, capsys):
    bag = tmp_path / "t"
    _imu_bag(bag, sim_recording)
    out = tmp_path / "e.csv"
    assert cli_main(["estimate", str(bag), "--topic", "/mocap/body", "-o", str(out)]) == 2
    err = capsys.readouterr().err
    assert "QuaternionStamped, not sensor_msgs/msg/Imu" in err and len(err.splitlines()) == 1
    assert cli_main(["estimate", str(bag), "--topic", "/nope", "-o", str(out)]) == 2
    assert "/sensors/imu" in capsys.readouterr().err
    assert cli_main(["estimate", str(bag), "--calibration", str(bag), "-o", str(out)]) == 2
    assert "raw .mat" in capsys.readouterr().err
    with pytest.raises(BagError, match="no ground-truth orientation topic"):
        read_orientations(_no_truth_bag(tmp_path, sim_recording))


def _no_truth_bag(tmp_path, r):
    from rosbags.rosbag2 import Writer

    ts = jazzy_typestore()
    path = tmp_path / "imu_only"
    with Writer(path, version=9) as w:
        c = w.add_connection("/imu", "sensor_msgs/msg/Imu", typestore=ts)
        msg = ts.types["sensor_msgs/msg/Imu"](
            header=ts.types["std_msgs/msg/Header"](
                stamp=ts.types["builtin_interfaces/msg/Time"](sec=1, nanosec=0), frame_id="i"),
            orientation=ts.types["geometry_msgs/msg/Quaternion"](0.0, 0.0, 0.0, 1.0),
            orientation_covariance=np.zeros(9),
            angular_velocity=ts.types["geometry_msgs/msg/Vector3"](0.0, 0.0, 0.0),
            angular_velocity_covariance=np.zeros(9),
            linear_acceleration=ts.types["geometry_msgs/msg/Vector3"](0.0, 0.0, 9.8),
            linear_acceleration_covariance=np.zeros(9))
        w.write(c, 10 ** 9, ts.serialize_cdr(msg, "sensor_msgs/msg/Imu"))
    return path


@pytest.mark.parametrize("truth", ["QuaternionStamped", "PoseStamped"])
def test_evaluate_bag_scores_the_filter_and_an_estimate_alike(sim_recording, tmp_path, truth,
                                                              capsys):
    import json

    bag = tmp_path / "gt"
    _imu_bag(bag, sim_recording, truth=truth)
    assert cli_main(["evaluate", str(bag), "--json", str(tmp_path / "a.json")]) == 0
    out = capsys.readouterr().out
    assert "ground truth: /mocap/body" in out and "tilt" in out
    a = json.loads((tmp_path / "a.json").read_text())["metrics"]
    assert a["tilt"] < 0.5 and a["samples"] > 900
    est = tmp_path / "est.csv"
    assert cli_main(["estimate", str(bag), "-o", str(est)]) == 0
    assert cli_main(["evaluate", str(bag), "--estimate", str(est),
                     "--json", str(tmp_path / "b.json")]) == 0
    b = json.loads((tmp_path / "b.json").read_text())["metrics"]
    for k in ("total", "tilt", "roll", "pitch"):
        assert b[k] == pytest.approx(a[k], abs=1e-4), k


def test_evaluate_bag_refuses_data_root_options(sim_recording, tmp_path, capsys):
    bag = tmp_path / "gt"
    _imu_bag(bag, sim_recording)
    assert cli_main(["evaluate", str(bag), "--leave-one-out"]) == 2
    assert "apply to a data root" in capsys.readouterr().err
