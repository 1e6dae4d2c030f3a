"""Units that cannot be right are said everywhere, by the one detector in the core
(``core/filter/input_checks``): ``estimate`` and ``evaluate`` on a bag whose accelerometer
is in g or whose gyro is in deg/s said nothing (98.7° of yaw error), and the ukf node's
35 rad/s bound missed deg/s on ordinary motion. Real bags (a simulated slow hand-held
motion written as ``sensor_msgs/Imu`` with its truth as ``QuaternionStamped``), the command
line in-process, player → ukf over DDS on a fresh context."""
from __future__ import annotations

import numpy as np
import pytest
from rclpy.parameter import Parameter

from ros_helpers import ros  # noqa: F401 (a fixture)
from test_input_checks import slow_motion
from ukf_orientation.cli import main as cli_main

T0 = 1_700_000_000 * 10**9


def write_bag(path, rec, gyro_scale=1.0, accel_scale=1.0):
    from ukf_orientation.bags import BagWriter
    from ukf_orientation.conversions import cdr

    w = BagWriter(path, "mcap")
    ci = w.add_topic("/imu/data_raw", "sensor_msgs/msg/Imu")
    ct = w.add_topic("/mocap", "geometry_msgs/msg/QuaternionStamped")
    for t, a, g, q in zip(rec.ts, rec.accel * accel_scale, rec.gyro * gyro_scale,
                          rec.orientation):
        ns = T0 + int(round(t * 1e9))
        values = [0.0, 0.0, 0.0, 1.0, -1.0] + [0.0] * 8 + list(g) + [0.0] * 9 + list(a) \
            + [0.0] * 9
        w.write(ci, ns, cdr.imu(cdr.header(ns, "imu_link", 8), values))
        w.write(ct, ns, cdr.quaternion_stamped(cdr.header(ns, "world", 8), q[1], q[2], q[3],
                                               q[0]))
    w.close()
    return path


@pytest.fixture(scope="module")
def bags(tmp_path_factory):
    d = tmp_path_factory.mktemp("units")
    rec = slow_motion(duration=30.0)
    return {"si": write_bag(d / "si", rec),
            "deg": write_bag(d / "deg", rec, gyro_scale=180.0 / np.pi),
            "g": write_bag(d / "g", rec, accel_scale=1.0 / 9.80665)}


@pytest.mark.parametrize("kind, fragment", [("deg", "is it in deg/s?"), ("g", "is it in g?")])
def test_estimate_and_evaluate_say_so(bags, tmp_path, capsys, kind, fragment):
    for argv in (["estimate", bags[kind], "-o", tmp_path / "e.csv"],
                 ["evaluate", bags[kind]]):
        assert cli_main([str(a) for a in argv]) == 0
        out, err = capsys.readouterr()
        warnings = [ln for ln in err.splitlines() if "warning" in ln]
        assert len(warnings) == 1 and fragment in warnings[0], (argv[0], err)
        assert bags[kind].name in warnings[0] and "/imu/data_raw" in warnings[0]
    for argv in (["estimate", bags["si"], "-o", tmp_path / "s.csv"], ["evaluate", bags["si"]]):
        assert cli_main([str(a) for a in argv]) == 0
        assert "warning" not in capsys.readouterr().err


def test_the_node_says_deg_s_on_ordinary_motion(ros, bags, capfd):
    """Player → ukf node: the gyro's peak, written in deg/s, is under 35, and the node
    says it anyway (from the data), once."""
    from ukf_orientation.nodes.player_node import PlayerNode
    from ukf_orientation.nodes.ukf_node import UkfNode

    ukf = ros.add(UkfNode)
    player = ros.add(PlayerNode, parameter_overrides=[
        Parameter("bag", value=str(bags["deg"])), Parameter("rate", value=0.0)])
    ros.executor.spin_until_future_complete(player.finished, timeout_sec=60)
    assert player.finished.done()
    n = player.counts["imu/data_raw"]
    assert ros.spin_until(lambda: ukf.received >= n, 20.0)
    text = "".join(capfd.readouterr())
    assert text.count("is it in deg/s?") == 1, text
    assert "REP 145 and this node expect rad/s" in text
