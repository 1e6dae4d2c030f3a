"""The ukf node's stamp policy (``reset_on_time_jump``, ``reset_after_rejected``) offline:
``estimate`` and ``evaluate`` on a bag whose IMU stamps jump back start a fresh filter
where the node does, say so, and give what the node gives (issue 19: ``evaluate BAG``
dropped 5 s after a backward jump without a word, yaw RMS 25.8°, where ``estimate`` said
"1000 sample(s) rejected"). A real bag (the simulator's set through ``convert``, its IMU
messages replayed with a jump as a driver whose clock went back would record them), the
command line in-process, player → ukf over DDS on a fresh context."""
from __future__ import annotations

import numpy as np
import pytest

from ros_helpers import ros, stamp_s  # noqa: F401 (ros: a fixture)
from ukf_orientation.cli import main as cli_main

SET = 2
JUMP_AT, BACK_TO = 20.0, 15.0          # s from the start: stamps 0..20, then 15..35 again


def run_cli(capsys, *argv):
    code = cli_main([str(a) for a in argv])
    out, err = capsys.readouterr()
    return code, out, err


@pytest.fixture(scope="module")
def bags(sim_sets_root, tmp_path_factory):
    """``(clean, jumped)``: the set as ``convert`` writes it, and the same messages with the
    IMU's header stamps going back by 5 s once (log time = arrival order)."""
    from ukf_orientation.bags import BagWriter, open_bag

    d = tmp_path_factory.mktemp("jump")
    clean = d / "clean"
    assert cli_main(["convert", str(sim_sets_root), "--set", str(SET), "-o", str(clean),
                     "--no-camera"]) == 0
    with open_bag(clean) as b:
        msgs = {t.name: [(ns, bytes(data)) for _, ns, data in b.messages([t.name])]
                for t in b.topics}
        types = {t.name: t.msgtype for t in b.topics}
    imu = msgs["/imu/data_raw"]
    t0 = imu[0][0]
    first = [m for m in imu if m[0] - t0 <= JUMP_AT * 1e9]
    again = [m for m in imu if m[0] - t0 >= BACK_TO * 1e9]
    jumped = d / "jumped"
    w = BagWriter(jumped, "mcap")
    ci = w.add_topic("/imu/data_raw", types["/imu/data_raw"])
    cg = w.add_topic("/ground_truth/orientation", types["/ground_truth/orientation"])
    arrival = t0
    for _, data in first + again:                 # received in this order, 10 ms apart
        w.write(ci, arrival, data)
        arrival += 10_000_000
    for ns, data in msgs["/ground_truth/orientation"]:
        w.write(cg, ns, data)
    w.close()
    return clean, jumped, len(first) + len(again)


def rms(out: str, column: str = "yaw") -> float:
    """One RMS column of evaluate's table (its one row)."""
    lines = out.splitlines()
    head = next(i for i, ln in enumerate(lines)
                if ln.split()[:2] in (["set", "roll"], ["bag", "roll"]))
    names = lines[head].split()
    return float(lines[head + 1].split()[names.index(column)])


def test_estimate_and_evaluate_start_over_where_the_node_would(bags, tmp_path, capsys):
    clean, jumped, n = bags
    code, out, err = run_cli(capsys, "evaluate", clean)
    assert code == 0, err
    reference, reference_tilt = rms(out), rms(out, "tilt")
    code, out, err = run_cli(capsys, "evaluate", jumped)
    assert code == 0, err
    # It says what happened, and scores the two parts on their own.
    assert "time jumped back by 4.99" in out and "reset_on_time_jump 1 s" in out, out
    assert "scored in 2 parts" in out, out
    # As good as the clean bag (before: tilt 13.8 deg where the clean bag gives 2.2).
    assert rms(out) < max(2.0 * reference, reference + 1.0), (reference, out)
    assert rms(out, "tilt") < reference_tilt + 1.0, (reference_tilt, out)
    jumped_yaw = rms(out)
    code, out, err = run_cli(capsys, "estimate", jumped, "-o", tmp_path / "est.csv")
    assert code == 0, err
    assert "1 reset(s) where the stamps went back" in out and "rejected" not in out, out
    rows = np.loadtxt(tmp_path / "est.csv", delimiter=",", skiprows=1)
    assert len(rows) == n
    # The estimate scored as a file says the same (its stamps jump where the filter reset).
    code, out2, err = run_cli(capsys, "evaluate", jumped, "--estimate", tmp_path / "est.csv")
    assert code == 0, err
    assert "scored in 2 parts" in out2 and abs(rms(out2) - jumped_yaw) < 0.01, out2
    # Without the policy (reset_on_time_jump larger than the jump) the filter rejects the
    # 5 s that do not advance, and says so in both commands.
    code, out, err = run_cli(capsys, "evaluate", jumped, "--reset-on-time-jump", "10")
    assert code == 0, err
    assert "sample(s) rejected: stamps that did not advance" in out, out
    assert "row(s) whose stamps did not advance left out" in out, out


def test_the_node_and_estimate_agree_on_the_jump(ros, bags, tmp_path, capsys):
    """Player → ukf node over DDS on the jumped bag: one time-jump reset, and the same
    orientations as ``estimate`` offline."""
    from geometry_msgs.msg import QuaternionStamped
    from rclpy.parameter import Parameter

    from ukf_orientation.conversions.imu import quaternion_from_msg
    from ukf_orientation.nodes._common import qos_profile
    from ukf_orientation.nodes.player_node import PlayerNode
    from ukf_orientation.nodes.ukf_node import UkfNode

    _, jumped, n = bags
    code, _, err = run_cli(capsys, "estimate", jumped, "-o", tmp_path / "est.csv")
    assert code == 0, err
    offline = np.loadtxt(tmp_path / "est.csv", delimiter=",", skiprows=1)
    got: list = []
    sink = ros.node("sink")
    sub = sink.create_subscription(QuaternionStamped, "orientation", got.append, qos_profile(0))
    ukf = ros.add(UkfNode)
    assert ros.spin_until(lambda: sub.get_publisher_count() > 0)
    player = ros.add(PlayerNode, parameter_overrides=[
        Parameter("bag", value=str(jumped)), Parameter("rate", value=0.0)])
    ros.executor.spin_until_future_complete(player.finished, timeout_sec=60)
    assert player.finished.done()
    assert ros.spin_until(lambda: len(got) >= n, 20.0), (len(got), n)
    assert ukf.time_jump_resets == 1 and ukf.ukf.counters.rejected_dt == 0
    stamps = np.array([stamp_s(m.header.stamp) for m in got])
    q = np.array([quaternion_from_msg(m.quaternion) for m in got])          # w, x, y, z
    np.testing.assert_allclose(stamps, offline[:, 0], atol=1e-9)
    assert np.abs(q[:, [1, 2, 3, 0]] - offline[:, 1:]).max() < 1e-6
