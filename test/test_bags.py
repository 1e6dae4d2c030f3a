"""Bags: convert (values, metadata, QoS; decoded by the independent mcap + mcap_ros2
readers), the player replaying bags (ours and bags written by rosbags' own Writer as
``ros2 bag record`` would), round trips through the ukf and the recorder, the recorder as a
process stopped by SIGTERM / SIGINT, and bad bags."""
from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import yaml
from geometry_msgs.msg import QuaternionStamped
from rclpy.parameter import Parameter

from ros_helpers import LineReader, kill_leftovers, ros, stamp_s  # noqa: F401 (fixture)
from ukf_orientation.bags import BagError, BagWriter, jazzy_typestore, offered_qos, open_bag
from ukf_orientation.cli import main as cli_main
from ukf_orientation.conversions.imu import quaternion_from_msg
from ukf_orientation.conversions.replay import ACCEL_VAR, GYRO_VAR
from ukf_orientation.core.data.replay import load_replay
from ukf_orientation.nodes._common import qos_profile
from ukf_orientation.nodes.player_node import PlayerNode
from ukf_orientation.nodes.player_node import main as player_main
from ukf_orientation.nodes.recorder_node import BagRecorder
from ukf_orientation.nodes.ukf_node import UkfNode

from test_player_node import Sink

PRIVATE_DOMAIN = str(100 + os.getpid() % 40)
START, N = 8.4, 400          # a slice of set 1 with frozen-gyro samples
#: What `convert` calibrates with by default: the player's calibration under the ese650
#: profile (the board's file), as `run` and the launch file start the player.
CONVERT_CALIBRATION = "ese650_calibration.yaml"


def _camera_root(src: Path, root: Path, frames: int = 6) -> Path:
    """Set 1 of ``src`` (IMU + Vicon linked) plus a synthetic camN.mat in the loaders' layout."""
    import scipy.io

    from ukf_orientation.core.data.datasets import get_set

    for sub, name in (("imu", "imuRaw1.mat"), ("vicon", "viconRot1.mat")):
        (root / sub).mkdir(parents=True)
        (root / sub / name).symlink_to(src / sub / name)
    (root / "cam").mkdir()
    ts = get_set(src, 1).imu().ts
    i0 = int(np.searchsorted(ts, ts[0] + START))
    cam = np.random.default_rng(0).integers(0, 256, (12, 16, 3, frames), dtype=np.uint8)
    scipy.io.savemat(root / "cam" / "cam1.mat",
                     {"cam": cam, "ts": ts[i0 + 3 + 37 * np.arange(frames)][None, :]})
    return root


@pytest.fixture(scope="module")
def camroot(sim_sets_root, tmp_path_factory):
    return _camera_root(sim_sets_root, tmp_path_factory.mktemp("cam") / "data")


@pytest.fixture(scope="module")
def slice_bag(camroot, tmp_path_factory):
    """``convert`` of the slice (with camera) as mcap, and the Replay it came from."""
    out = tmp_path_factory.mktemp("bags") / "slice"
    assert cli_main(["convert", str(camroot), "--set", "1", "-o", str(out), "--start",
                     str(START), "--max-samples", str(N)]) == 0
    return out, load_replay(data_root=camroot, set=1, start=START, max_samples=N,
                            calibration_file=CONVERT_CALIBRATION)


# ---- convert ------------------------------------------------------------------------------
def test_convert_metadata_topics_qos(slice_bag):
    bag, replay = slice_bag
    meta = yaml.safe_load((bag / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    assert meta["version"] == 9 and meta["storage_identifier"] == "mcap"
    topics = {t["topic_metadata"]["name"]: t for t in meta["topics_with_message_count"]}
    counts = replay.counts()
    assert {k: (v["topic_metadata"]["type"], v["message_count"]) for k, v in topics.items()} == {
        "/imu/data_raw": ("sensor_msgs/msg/Imu", counts[0]),
        "/ground_truth/orientation": ("geometry_msgs/msg/QuaternionStamped", counts[1]),
        "/camera/image_raw": ("sensor_msgs/msg/Image", counts[2])}
    assert counts[2] == 6 and counts[0] == N
    for name, depth in (("/imu/data_raw", 10000), ("/camera/image_raw", 100)):
        q = topics[name]["topic_metadata"]["offered_qos_profiles"]
        q = yaml.safe_load(q) if isinstance(q, str) else q
        assert q[0]["history"] == "keep_last" and q[0]["depth"] == depth
        assert q[0]["reliability"] == "reliable" and q[0]["durability"] == "volatile"
        assert q[0]["deadline"] == {"sec": 9223372036, "nsec": 854775807}
        assert topics[name]["topic_metadata"]["type_description_hash"].startswith("RIHS01_")
    assert meta["starting_time"]["nanoseconds_since_epoch"] == replay.ns[0]


def test_convert_decodes_with_mcap_ros2_to_the_players_values(slice_bag):
    """An independent reader (mcap + mcap_ros2, not rosbags, not rclpy) gets the values."""
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory

    bag, r = slice_bag
    (path,) = bag.glob("*.mcap")
    got = {"/imu/data_raw": [], "/ground_truth/orientation": [], "/camera/image_raw": []}
    with open(path, "rb") as f:
        for _, channel, message, msg in make_reader(
                f, decoder_factories=[DecoderFactory()]).iter_decoded_messages():
            got[channel.topic].append((message.log_time, msg))
    imu = got["/imu/data_raw"]
    assert [t for t, _ in imu] == [r.ns[i] for i in range(r.total) if r.kind[i] == 0]
    ts = [m.header.stamp.sec + m.header.stamp.nanosec / 1e9 for _, m in imu]
    np.testing.assert_array_equal(ts, r.imu_ts)
    np.testing.assert_array_equal([[m.linear_acceleration.x, m.linear_acceleration.y,
                                    m.linear_acceleration.z] for _, m in imu], r.accel)
    np.testing.assert_array_equal([[m.angular_velocity.x, m.angular_velocity.y,
                                    m.angular_velocity.z] for _, m in imu], r.gyro)
    frozen = np.array([m.angular_velocity_covariance[0] == -1.0 for _, m in imu])
    np.testing.assert_array_equal(frozen, ~r.gyro_valid)
    assert frozen.sum() > 50
    for _, m in imu:
        assert m.header.frame_id == "imu_link" and m.orientation_covariance[0] == -1.0
        if m.angular_velocity_covariance[0] != -1.0:
            np.testing.assert_array_equal(m.angular_velocity_covariance,
                                          np.diag([GYRO_VAR] * 3).ravel())
        np.testing.assert_array_equal(m.linear_acceleration_covariance,
                                      np.diag([ACCEL_VAR] * 3).ravel())
    gt = got["/ground_truth/orientation"]
    np.testing.assert_array_equal([[m.quaternion.w, m.quaternion.x, m.quaternion.y,
                                    m.quaternion.z] for _, m in gt], r.gt[1])
    assert gt[0][1].header.frame_id == "vicon"
    cams = got["/camera/image_raw"]
    assert len(cams) == 6
    for j, (t, m) in enumerate(cams):
        assert (m.encoding, m.height, m.width, m.step) == ("rgb8", 12, 16, 48)
        assert m.header.frame_id == "camera_optical_frame"
        np.testing.assert_array_equal(np.frombuffer(bytes(m.data), np.uint8).reshape(12, 16, 3),
                                      r.frame(j))


def test_convert_sqlite3_reads_back_the_same_bytes(slice_bag, tmp_path, camroot):
    bag, _ = slice_bag
    out = tmp_path / "sq"
    assert cli_main(["convert", str(camroot), "--set", "1", "-o", str(out), "--storage",
                     "sqlite3", "--start", str(START), "--max-samples", str(N)]) == 0
    assert list(out.glob("*.db3"))
    with open_bag(bag) as a, open_bag(out) as b:
        assert b.storage == "sqlite3"
        assert (sorted((t, n, bytes(d)) for t, n, d in a.messages())
                == sorted((t, n, bytes(d)) for t, n, d in b.messages()))   # padding zeroed


def test_convert_errors_are_one_line(sim_sets_root, tmp_path, capsys, slice_bag):
    for argv, expect in (
            ([str(sim_sets_root), "--set", "99", "-o", str(tmp_path / "x")], "sets available"),
            ([str(sim_sets_root), "-o", str(slice_bag[0])], "exists already"),
            ([str(sim_sets_root), "-o", str(tmp_path / "no" / "x")], "does not exist"),
            ([str(sim_sets_root), "-o", str(tmp_path / "y"), "--calibration",
              str(tmp_path / "c.yaml")], "no such calibration file")):
        assert cli_main(["convert", *argv]) == 2
        err = capsys.readouterr().err
        assert expect in err and len(err.strip().splitlines()) == 1, err
        assert "Traceback" not in err


# ---- the player replaying bags -------------------------------------------------------------
def _play(ros, timeout=30.0, sink=None, **params):
    sink = sink or Sink(ros)
    params.setdefault("wait_for_subscribers", 1)
    player = ros.add(PlayerNode, parameter_overrides=[
        Parameter(k, value=v) for k, v in params.items()])
    ros.executor.spin_until_future_complete(player.finished, timeout_sec=timeout)
    assert player.finished.done()
    assert ros.spin_until(lambda: sink.has(player.counts), 5.0)
    return player, sink


def test_player_replays_a_bag_like_the_mat_files(ros, slice_bag):
    bag, r = slice_bag
    player, sink = _play(ros, bag=str(bag), rate=0.0)
    assert player.counts["imu/data_raw"] == N and player.counts["camera/image_raw"] == 6
    imu = sink.msgs["imu"]
    np.testing.assert_array_equal([stamp_s(m.header.stamp) for m in imu], r.imu_ts)
    np.testing.assert_array_equal([[m.angular_velocity.x, m.angular_velocity.y,
                                    m.angular_velocity.z] for m in imu], r.gyro)
    np.testing.assert_array_equal([m.angular_velocity_covariance[0] == -1 for m in imu],
                                  ~r.gyro_valid)
    np.testing.assert_array_equal([quaternion_from_msg(m.quaternion) for m in sink.msgs["gt"]],
                                  r.gt[1])
    clock = [stamp_s(m.clock) for m in sink.msgs["clock"]]
    assert np.all(np.diff(clock) > 0) and clock[-1] == r.imu_ts[-1]   # log time = stamps
    assert "imu/data_raw 400" in player.summary()


def test_player_names_the_mat_parameters_a_bag_does_not_take(ros, slice_bag, capfd):
    """start / max_samples / camera ... shape a .mat replay; with 'bag' they are ignored,
    and one WARNING says so (the bag is still replayed whole)."""
    bag, _ = slice_bag
    capfd.readouterr()
    player, _ = _play(ros, bag=str(bag), rate=0.0, start=1.0, max_samples=10, camera=False)
    assert player.counts["imu/data_raw"] == N and player.counts["camera/image_raw"] == 6
    warned = [ln for ln in "".join(capfd.readouterr()).splitlines() if "do not apply" in ln]
    assert len(warned) == 1, warned
    named = warned[0].split("ignored: ")[1].split(" (")[0].split(", ")
    assert sorted(named) == ["camera", "max_samples", "start"], warned   # not rate, bag, ...


def test_player_bag_rate_and_loop(ros, slice_bag):
    bag, r = slice_bag
    t0 = time.monotonic()
    _play(ros, bag=str(bag), rate=2.0, wait_for_subscribers=0)
    wall = time.monotonic() - t0
    span = (r.ns[-1] - r.ns[0]) / 1e9 / 2.0
    # paced: never faster than twice the recording (how much slower a loaded machine
    # makes it is the node benchmark's business, not a test's)
    assert span * 0.9 <= wall, (wall, span)
    sink = Sink(ros)
    player = ros.add(PlayerNode, parameter_overrides=[
        Parameter("bag", value=str(bag)), Parameter("rate", value=0.0),
        Parameter("loop", value=True)])
    assert ros.spin_until(lambda: len(sink.msgs["imu"]) >= N + 20, 20.0)
    ts = [stamp_s(m.header.stamp) for m in sink.msgs["imu"]]
    assert ts[N:N + 20] == ts[:20] and player.loops >= 1


def _ros2_bag_record_like(tmp_path: Path, storage: str, r) -> Path:
    """A bag as ``ros2 bag record`` writes it: rosbags' Writer, Jazzy typestore messages
    serialised with rosbags' own CDR serialiser (no rclpy), absolute topic names."""
    from rosbags.rosbag2 import StoragePlugin, Writer

    ts = jazzy_typestore()
    Imu = ts.types["sensor_msgs/msg/Imu"]
    Header = ts.types["std_msgs/msg/Header"]
    Time = ts.types["builtin_interfaces/msg/Time"]
    Vector3 = ts.types["geometry_msgs/msg/Vector3"]
    Quaternion = ts.types["geometry_msgs/msg/Quaternion"]
    path = tmp_path / f"ros2bag_{storage}"
    plugin = StoragePlugin.MCAP if storage == "mcap" else StoragePlugin.SQLITE3
    cov = np.diag([GYRO_VAR] * 3).ravel()
    with Writer(path, version=9, storage_plugin=plugin) as w:
        conn = w.add_connection("/imu/data_raw", "sensor_msgs/msg/Imu", typestore=ts,
                                offered_qos_profiles=[offered_qos(depth=10)])
        for j in range(r.imu_ts.size):
            ns = int(round(r.imu_ts[j] * 1e9))
            gcov = cov if r.gyro_valid[j] else np.array([-1.0] + [0.0] * 8)
            msg = Imu(header=Header(stamp=Time(sec=ns // 10**9, nanosec=ns % 10**9),
                                    frame_id="imu_link"),
                      orientation=Quaternion(x=0.0, y=0.0, z=0.0, w=1.0),
                      orientation_covariance=np.array([-1.0] + [0.0] * 8),
                      angular_velocity=Vector3(*map(float, r.gyro[j])),
                      angular_velocity_covariance=gcov,
                      linear_acceleration=Vector3(*map(float, r.accel[j])),
                      linear_acceleration_covariance=np.diag([ACCEL_VAR] * 3).ravel())
            w.write(conn, ns + 1000, ts.serialize_cdr(msg, "sensor_msgs/msg/Imu"))
    return path


@pytest.mark.parametrize("storage", ["mcap", "sqlite3"])
def test_a_bag_written_by_rosbags_replays_through_the_player(ros, tmp_path, sim_sets_root, storage):
    r = load_replay(data_root=sim_sets_root, set=1, start=START, max_samples=200)
    bag = _ros2_bag_record_like(tmp_path, storage, r)
    player, sink = _play(ros, bag=str(bag), rate=0.0)
    imu = sink.msgs["imu"]
    assert len(imu) == 200 == player.counts["imu/data_raw"]
    np.testing.assert_array_equal([[m.linear_acceleration.x, m.linear_acceleration.y,
                                    m.linear_acceleration.z] for m in imu], r.accel)
    np.testing.assert_array_equal([m.angular_velocity_covariance[0] == -1 for m in imu],
                                  ~r.gyro_valid)
    # /clock is global (not in the test's namespace): another /clock publisher in the test
    # domain can interleave (one CI run received, last, a clock 10 s earlier in the set than
    # any this player sends). So: the player's last /clock is the last log time, and it
    # reached the sink.
    last = r.imu_ts[-1] + 1e-6
    assert player._last_clock / 1e9 == pytest.approx(last, abs=1e-9)
    assert any(stamp_s(m.clock) == pytest.approx(last, abs=1e-9) for m in sink.msgs["clock"])


# ---- round trips --------------------------------------------------------------------------
def _ukf_stream(ros, **player_params):
    got: list[QuaternionStamped] = []
    sink = ros.node("test_sink")
    sub = sink.create_subscription(QuaternionStamped, "orientation", got.append, qos_profile(0))
    ukf = ros.add(UkfNode)
    assert ros.spin_until(lambda: sub.get_publisher_count() > 0)
    player = ros.add(PlayerNode, parameter_overrides=[
        Parameter(k, value=v) for k, v in dict(rate=0.0, **player_params).items()])
    ros.executor.spin_until_future_complete(player.finished, timeout_sec=60)
    n = player.counts["imu/data_raw"]
    assert ros.spin_until(lambda: len(got) >= n, 10.0)
    for node in (player, ukf):
        ros.executor.remove_node(node)
    return (np.array([stamp_s(m.header.stamp) for m in got]),
            np.array([quaternion_from_msg(m.quaternion) for m in got]))


@pytest.fixture(params=["simulated", "real"])
def either_root(request):
    """Simulated set 1 (sim_sets_root), and the real set 1 (skipped without ../shared)."""
    return request.getfixturevalue("sim_sets_root" if request.param == "simulated"
                                   else "data_root")


def test_mat_to_bag_to_ukf_equals_mat_to_ukf(ros, either_root, tmp_path):
    data_root = either_root
    out = tmp_path / "rt"
    assert cli_main(["convert", str(data_root), "--set", "1", "-o", str(out),
                     "--max-samples", "1500"]) == 0
    t_mat, q_mat = _ukf_stream(ros, data_root=str(data_root), set=1, max_samples=1500,
                               calibration_file=CONVERT_CALIBRATION)
    t_bag, q_bag = _ukf_stream(ros, bag=str(out))
    assert len(t_mat) == len(t_bag) == 1500
    np.testing.assert_array_equal(t_mat, t_bag)
    assert np.abs(q_mat - q_bag).max() <= 1e-12


# rate 0 and a paced replay (the same timer code at any speed > 0; 4 rather than real
# time: the slice's 4 s in 1 s, the IMU at 400 Hz)
@pytest.mark.parametrize("rate", [0.0, 4.0])
def test_messages_in_equal_messages_recorded(ros, slice_bag, tmp_path, rate):
    bag, _ = slice_bag
    rec = ros.add(BagRecorder, parameter_overrides=[
        Parameter("topics", value=["imu/data_raw", "ground_truth/orientation",
                                   "camera/image_raw", "/clock"]),
        Parameter("types", value=["sensor_msgs/msg/Imu", "geometry_msgs/msg/QuaternionStamped",
                                  "sensor_msgs/msg/Image", "rosgraph_msgs/msg/Clock"]),
        Parameter("output", value=str(tmp_path / "rec"))])
    player = ros.add(PlayerNode, parameter_overrides=[
        Parameter("bag", value=str(bag)), Parameter("rate", value=rate),
        Parameter("wait_for_subscribers", value=1)])
    ros.executor.spin_until_future_complete(player.finished, timeout_sec=30)
    assert player.finished.done()
    with open_bag(bag) as b:
        sent = {t.name: t.count for t in b.topics}
    ns = rec.get_namespace()
    assert ros.spin_until(lambda: all(rec.counts[f"{ns}{t}"] >= n for t, n in sent.items()), 5)
    rec.close()
    with open_bag(tmp_path / "rec") as b:
        got = {t.name: t.count for t in b.topics}
        data = {t: [bytes(d) for _, _, d in b.messages([t])] for t in got}
    assert {k[len(ns):]: v for k, v in got.items() if not k.endswith("/clock")} == sent
    assert got["/clock"] == player.counts["/clock"] > 0
    with open_bag(bag) as b:          # the very bytes that were stored
        assert [bytes(d) for _, _, d in b.messages(["/imu/data_raw"])] == data[f"{ns}/imu/data_raw"]


@pytest.fixture(scope="module")
def imu_vicon_bag(sim_sets_root, tmp_path_factory):
    out = tmp_path_factory.mktemp("bags") / "imu_vicon"
    assert cli_main(["convert", str(sim_sets_root), "--set", "1", "-o", str(out), "--start",
                     str(START), "--max-samples", str(N)]) == 0
    return out, load_replay(data_root=sim_sets_root, set=1, start=START, max_samples=N,
                            calibration_file=CONVERT_CALIBRATION)


@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGINT])
def test_recorder_process_stopped_by_a_signal_leaves_a_complete_bag(imu_vicon_bag, tmp_path,
                                                                    sig):
    bin_dir = Path(sys.executable).parent
    if not os.access(bin_dir / "recorder", os.X_OK):
        pytest.skip("console script recorder not installed (make .venv)")
    bag, r = imu_vicon_bag
    env = dict(os.environ, ROS_DOMAIN_ID=PRIVATE_DOMAIN, ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST")
    out = tmp_path / "rec"
    rec = subprocess.Popen([str(bin_dir / "recorder"), "--ros-args", "-p",
                            "topics:=[imu/data_raw, ground_truth/orientation]", "-p",
                            f"output:={out}", "--log-level", "recorder:=debug"], env=env,
                           stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    log = LineReader(rec)
    total = N + r.counts()[1]
    try:
        player = subprocess.run([str(bin_dir / "player"), "--ros-args", "-p", f"bag:={bag}",
                                 "-p", "rate:=0.0", "-p", "wait_for_subscribers:=1",
                                 "-p", "wait_timeout:=30.0"],
                                env=env, capture_output=True, text=True, timeout=60)
        assert player.returncode == 0, player.stderr
        # the signal once the recorder has taken every message (its commit line), not
        # after a fixed time: what the signal must not lose is what it has received
        assert log.wait_for(r"committed (\d+) messages", 60.0,
                            accept=lambda m: int(m.group(1)) >= total), "".join(log.lines)
        rec.send_signal(sig)
        rec.wait(20)
        text = log.text()
    finally:
        if rec.poll() is None:
            rec.kill()
    assert rec.returncode == 0, text
    assert "Traceback" not in text
    with open_bag(out) as b:
        got = {t.name: t.count for t in b.topics}
    assert got == {"/imu/data_raw": N, "/ground_truth/orientation": r.counts()[1]}


# ---- bad bags -------------------------------------------------------------------------------
def _bad_bags(tmp_path: Path, good: Path) -> dict[str, tuple[Path, str]]:
    import shutil

    out = {}
    p = tmp_path / "nometa"
    shutil.copytree(good, p)
    (p / "metadata.yaml").unlink()
    out["missing metadata"] = (p, "no metadata.yaml")
    p = tmp_path / "truncated"
    shutil.copytree(good, p)
    (f,) = p.glob("*.mcap")
    f.write_bytes(f.read_bytes()[: f.stat().st_size // 2])
    out["truncated"] = (p, "truncated")
    p = tmp_path / "unknown_type"
    with BagWriter(p) as w:
        c = w.add_topic("/markers", "visualization_msgs/msg/Marker")
        w.write(c, 1, b"\x00\x01\x00\x00" + bytes(400))
    out["unknown type"] = (p, "visualization_msgs/msg/Marker is not installed")
    p = tmp_path / "empty"
    with BagWriter(p) as w:
        w.add_topic("/imu/data_raw", "sensor_msgs/msg/Imu")
    out["empty"] = (p, "no messages")
    p = tmp_path / "storage_empty"        # metadata lists 400+ messages, the storage none
    shutil.copytree(good, p)
    (f,) = p.glob("*.mcap")
    with BagWriter(tmp_path / "no_messages") as w:
        with open_bag(good) as g:
            for topic in g.topics:
                w.add_topic(topic.name, topic.msgtype)
    f.write_bytes(next((tmp_path / "no_messages").glob("*.mcap")).read_bytes())
    out["storage holds less than the metadata"] = (p, "metadata.yaml lists")
    p = tmp_path / "afile.mcap"
    p.write_bytes(b"not a bag")
    out["a file"] = (p, "not a bag")
    p = tmp_path / "adir"
    p.mkdir()
    out["an empty folder"] = (p, "no metadata.yaml")
    out["nowhere"] = (tmp_path / "nowhere", "no such bag")
    return out


def test_bad_bags_give_one_error_line(slice_bag, tmp_path, capfd):
    bad = _bad_bags(tmp_path, slice_bag[0])
    for what, (path, expect) in bad.items():
        try:
            with open_bag(path) as b:
                for _ in b.messages():
                    pass
        except BagError as exc:
            text = str(exc)
        else:
            text = ""
        if what == "truncated":
            assert text and "\n" not in text, text
        elif what != "unknown type":
            assert expect in text and "\n" not in text, (what, text)
        # The player: one logged error line, exit 1, no traceback.
        code = player_main(["player", "--ros-args", "-p", f"bag:={path}", "-p", "rate:=0.0",
                            "-p", "wait_for_subscribers:=0"])
        out = capfd.readouterr()
        text = out.out + out.err
        assert code == 1, (what, text)
        assert "Traceback" not in text, (what, text)
        errors = [line for line in text.splitlines() if "ERROR" in line]
        assert len(errors) == 1, (what, text)
        if what != "truncated":
            assert expect in errors[0], (what, errors[0])
        # The command line: one line, exit 2.
        assert cli_main(["bag-info", str(path)]) == 2 or what == "unknown type"
        err = capfd.readouterr().err
        if what != "unknown type":
            assert len(err.strip().splitlines()) == 1 and "Traceback" not in err, (what, err)


def test_a_fifo_as_storage_file_is_refused_not_waited_on(slice_bag, tmp_path):
    """bag-info (and the player) on a bag whose storage file is a FIFO blocked forever."""
    import shutil

    p = tmp_path / "fifo"
    shutil.copytree(slice_bag[0], p)
    (f,) = p.glob("*.mcap")
    f.unlink()
    os.mkfifo(f)
    exe = Path(sys.executable).parent / "ukf-orientation"
    cmd = [str(exe)] if exe.exists() else [sys.executable, "-m", "ukf_orientation.cli"]
    proc = subprocess.run([*cmd, "bag-info", str(p)], capture_output=True, text=True,
                          timeout=30, stdin=subprocess.DEVNULL)
    assert proc.returncode == 2 and "not a regular file" in proc.stderr, proc.stderr
    with pytest.raises(BagError, match="not a regular file"):
        open_bag(p)


def test_bag_info_notices_a_changed_byte_in_a_chunk(repo_root, tmp_path, capsys):
    """Chunks were written with CRC 0, so a bag with bytes changed inside a message read
    back as good. Now convert and the recorder write chunk CRCs and bag-info checks them."""
    import shutil

    good = tmp_path / "good"
    shutil.copytree(repo_root / "bags" / "sample", good)
    assert cli_main(["bag-info", str(good)]) == 0
    out = capsys.readouterr().out
    assert "storage checked (3 chunk CRCs)" in out and "without a CRC" not in out, out
    (f,) = good.glob("*.mcap")
    data = bytearray(f.read_bytes())
    at = data.find(b"imu_link", len(data) // 3)           # a frame id inside a message
    assert at > 0
    data[at] ^= 0x20                                        # 'i' -> 'I': still decodes
    f.write_bytes(bytes(data))
    assert cli_main(["bag-info", str(good)]) == 2
    err = capsys.readouterr().err
    assert "damaged" in err and ("CRC" in err or "checksum" in err), err
    assert "Traceback" not in err and len(err.strip().splitlines()) == 1, err


def test_player_refuses_bag_with_data_root(sim_sets_root, slice_bag, capfd):
    assert player_main(["player", "--ros-args", "-p", f"bag:={slice_bag[0]}", "-p",
                        f"data_root:={sim_sets_root}"]) == 1
    text = "".join(capfd.readouterr())
    assert "mutually exclusive" in text and "Traceback" not in text


def test_bag_info_command(slice_bag, capsys):
    assert cli_main(["bag-info", str(slice_bag[0])]) == 0
    out = capsys.readouterr().out
    assert "/imu/data_raw" in out and "sensor_msgs/msg/Imu" in out and "400" in out


def test_run_record_writes_the_pipeline_outputs(sim_sets_root, tmp_path, monkeypatch, capsys):
    from ros_helpers import run_parser

    monkeypatch.setenv("ROS_DOMAIN_ID", PRIVATE_DOMAIN)
    args = run_parser().parse_args(["run", str(sim_sets_root), "--set", "1", "--out",
                                    str(tmp_path / "out"), "--max-samples", "300",
                                    "--record", str(tmp_path / "rec")])
    assert args.func(args) == 0
    assert "recorded 600 messages" in capsys.readouterr().out
    with open_bag(tmp_path / "rec") as b:
        assert {t.name: (t.msgtype, t.count) for t in b.topics} == {
            "/orientation": ("geometry_msgs/msg/QuaternionStamped", 300),
            "/imu/data": ("sensor_msgs/msg/Imu", 300)}
    meta = yaml.safe_load((tmp_path / "rec" / "metadata.yaml").read_text())
    for t in meta["rosbag2_bagfile_information"]["topics_with_message_count"]:
        q = t["topic_metadata"]["offered_qos_profiles"]      # what the graph reports, as
        q = yaml.safe_load(q) if isinstance(q, str) else q   # ros2 bag record stores it
        # the ukf keeps its orientations for late subscribers (transient local)
        durability = "transient_local" if t["topic_metadata"]["name"] == "/orientation" \
            else "volatile"
        assert q[0]["reliability"] == "reliable" and q[0]["durability"] == durability
        assert q[0]["deadline"] == {"sec": 9223372036, "nsec": 854775807}
    rows = (tmp_path / "out" / "orientation.csv").read_text().splitlines()
    assert len(rows) == 301
    # The recorder's mcap decodes with the independent reader to what the CSV holds.
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory

    (path,) = (tmp_path / "rec").glob("*.mcap")
    with open(path, "rb") as f:
        q = [(m.header.stamp.sec + m.header.stamp.nanosec / 1e9, m.quaternion.x,
              m.quaternion.y, m.quaternion.z, m.quaternion.w)
             for _, ch, _, m in make_reader(f, decoder_factories=[DecoderFactory()])
             .iter_decoded_messages() if ch.topic == "/orientation"]
    csv = np.array([[float(v) for v in r.split(",")] for r in rows[1:]])
    assert len(q) == 300
    np.testing.assert_allclose(np.array(q), csv, rtol=0, atol=6e-7)
    assert cli_main(["run", str(sim_sets_root), "--out", str(tmp_path / "o2"),
                     "--record", str(tmp_path / "rec")]) == 2
    assert "exists already" in capsys.readouterr().err


def test_the_sample_bag_is_what_convert_makes_today(repo_root, tmp_path):
    """bags/sample is reproducible from the embedded default data: the simulated set that
    bags/make_sample.sh makes (else: `make sample-bag`)."""
    sample = repo_root / "bags" / "sample"
    with open_bag(sample) as b:
        assert {t.name: t.count for t in b.topics} == {"/imu/data_raw": 1000,
                                                       "/ground_truth/orientation": 999,
                                                       "/camera/image_raw": 10}
    script = (repo_root / "bags" / "make_sample.sh").read_text()
    assert "--seed 1 --duration 10 --fps 1 --texture-size 1024x512" in script
    data = tmp_path / "data"
    assert cli_main(["simulate", str(data), "--set", "1", "--seed", "1", "--duration", "10",
                     "--fps", "1", "--texture-size", "1024x512", "-q"]) == 0
    assert cli_main(["convert", str(data), "--set", "1", "-o", str(tmp_path / "sample")]) == 0
    # The IMU and ground-truth messages byte for byte; the rendered frames to one grey
    # level on a few pixels (a CPU with other float rounding in the renderer's bilinear
    # sampling changes 3-9 of the 76,800 pixels of a frame by one).
    from rosbags.highlevel import AnyReader

    def messages(path):
        with AnyReader([path]) as r:
            out = []
            for c, t, raw in r.messages():
                img = (np.asarray(r.deserialize(raw, c.msgtype).data, np.int16)
                       if c.topic == "/camera/image_raw" else None)
                out.append((c.topic, t, None if img is not None else bytes(raw), img))
            return out

    made, kept = messages(tmp_path / "sample"), messages(sample)
    assert [m[:3] for m in made] == [m[:3] for m in kept], "run `make sample-bag`"
    for (_, _, _, a), (_, _, _, b) in zip(made, kept):
        if a is not None:
            assert a.shape == b.shape and np.abs(a - b).max() <= 1, "run `make sample-bag`"
            assert np.count_nonzero(a != b) <= 0.001 * a.size, "run `make sample-bag`"


def test_recorder_stopped_mid_stream_writes_everything_it_received(repo_root, tmp_path):
    """SIGTERM while messages flow: the bag is finalised and holds exactly what the
    recorder says it received (which is a contiguous first part of the stream)."""
    import re

    bin_dir = Path(sys.executable).parent
    if not os.access(bin_dir / "recorder", os.X_OK):
        pytest.skip("console script recorder not installed (make .venv)")
    bag = repo_root / "bags" / "sample"    # 10 s at rate 1: stopped in the middle
    env = dict(os.environ, ROS_DOMAIN_ID=PRIVATE_DOMAIN, ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST")
    out = tmp_path / "rec"
    from ros_helpers import LineReader

    # Stopped once messages flow (its debug line at a commit says how many it has): it
    # used to be stopped 2.5 s after its start, which under load came before the recorder
    # had subscribed or the player had started.
    rec = subprocess.Popen([str(bin_dir / "recorder"), "--ros-args", "-p",
                            "topics:=[imu/data_raw, ground_truth/orientation, camera/image_raw]",
                            "-p", "types:=[sensor_msgs/msg/Imu, "
                            "geometry_msgs/msg/QuaternionStamped, sensor_msgs/msg/Image]",
                            "-p", f"output:={out}", "-p", "storage:=sqlite3",
                            "--log-level", "recorder:=debug"], env=env,
                           stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    rec_log = LineReader(rec)
    player = subprocess.Popen([str(bin_dir / "player"), "--ros-args", "-p", f"bag:={bag}",
                               "-p", "rate:=1.0", "-p", "wait_for_subscribers:=1",
                               "-p", "wait_timeout:=120.0"],
                              env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        assert rec_log.wait_for(r"committed \d+ messages \(.*/imu/data_raw (\d+)", 120.0,
                                accept=lambda m: int(m.group(1)) >= 100), rec_log.text(0.1)
        rec.send_signal(signal.SIGTERM)
        rec.wait(20)
        text = rec_log.text()
    finally:
        kill_leftovers(rec, player)
    assert rec.returncode == 0 and "Traceback" not in text, text
    said = int(re.search(r"recorder: (\d+) messages written", text).group(1))
    with open_bag(out) as b:
        assert sum(t.count for t in b.topics) == said
        data = [bytes(d) for _, _, d in b.messages(["/imu/data_raw"])]
    assert 0 < len(data) < 1000
    with open_bag(bag) as b:
        sent = [bytes(d) for _, _, d in b.messages(["/imu/data_raw"])]
    assert data == sent[:len(data)]


@pytest.mark.parametrize("params, expect", [
    ([], "set 'topics'"),
    (["-p", "topics:=[a, b]", "-p", "types:=[std_msgs/msg/String]"], "'types' has 1"),
    (["-p", "topics:=[a]", "-p", "types:=[std_msgs/msg/Nope]"], "not installed"),
    (["-p", "topics:=[a]", "-p", "storage:=zip"], "mcap or sqlite3"),
    (["-p", "topics:=[a]", "-p", "output:=/nonexistent/dir/bag"], "does not exist"),
])
def test_recorder_bad_parameters_exit_1_with_one_error_line(capfd, params, expect):
    from ukf_orientation.nodes.recorder_node import main as recorder_main

    assert recorder_main(["recorder", "--ros-args", *params]) == 1
    out = capfd.readouterr()
    text = out.out + out.err
    assert expect in text and "Traceback" not in text, text
    assert len([line for line in text.splitlines() if "ERROR" in line]) == 1


def test_docs_list_the_recorder_parameters(repo_root):
    from ukf_orientation.nodes.recorder_node import RECORDER_PARAMETERS

    text = (repo_root / "docs" / "bags.md").read_text()
    for name in RECORDER_PARAMETERS:
        assert f"| `{name}` |" in text, name


def test_run_record_panorama_in_one_process(sim_sets_root, tmp_path, monkeypatch, capsys):
    pytest.importorskip("ukf_orientation.nodes.stitcher_node")
    import scipy.io

    from ros_helpers import run_parser
    from ukf_orientation.core.data.datasets import get_set

    root = tmp_path / "data"
    for sub, name in (("imu", "imuRaw1.mat"), ("vicon", "viconRot1.mat")):
        (root / sub).mkdir(parents=True)
        (root / sub / name).symlink_to(sim_sets_root / sub / name)
    (root / "cam").mkdir()
    ts = get_set(sim_sets_root, 1).imu().ts
    cam = np.random.default_rng(0).integers(0, 256, (240, 320, 3, 5), dtype=np.uint8)
    scipy.io.savemat(root / "cam" / "cam1.mat",
                     {"cam": cam, "ts": ts[100 + 40 * np.arange(5)][None, :]})
    monkeypatch.setenv("ROS_DOMAIN_ID", PRIVATE_DOMAIN)
    args = run_parser().parse_args(["run", str(root), "--set", "1", "--out",
                                    str(tmp_path / "out"), "--max-samples", "400",
                                    "--record", str(tmp_path / "rec"), "--record-panorama"])
    assert args.func(args) == 0
    with open_bag(tmp_path / "rec") as b:
        counts = {t.name: t.count for t in b.topics}
        assert counts["/orientation"] == counts["/imu/data"] == 400
        assert counts["/panorama"] >= 1
        *_, (_, _, last) = b.messages(["/panorama"])
    img = jazzy_typestore().deserialize_cdr(bytes(last), "sensor_msgs/msg/Image")
    assert img.encoding == "rgb8" and img.width == 2 * img.height
