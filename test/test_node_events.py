"""The nodes' QoS event handlers: every handler is a waitable the executor adds to its wait
set on each turn, so the nodes keep only the ones that can say something (docs/nodes.md,
node benchmark): none on their publishers, the incompatible-QoS one on each subscription.
A publisher whose QoS a subscription cannot hear is still warned about."""
from __future__ import annotations

from geometry_msgs.msg import QuaternionStamped
from rclpy.event_handler import EventHandler
from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy
from rclpy.parameter import Parameter
from rclpy.qos import qos_profile_sensor_data

from ros_helpers import ros  # noqa: F401 (a fixture)
from ukf_orientation.nodes._common import create_input, qos_profile
from ukf_orientation.nodes.player_node import PlayerNode
from ukf_orientation.nodes.stitcher_node import StitcherNode
from ukf_orientation.nodes.ukf_node import UkfNode

_PUB = _rclpy.rcl_publisher_event_type_t
_SUB = _rclpy.rcl_subscription_event_type_t


def _handlers(node) -> list:
    return [w.event_type for w in node.waitables if isinstance(w, EventHandler)]


def test_the_nodes_publishers_carry_no_event_handlers(ros, sim_root, tmp_path):
    nodes = [
        ros.add(UkfNode),
        ros.add(PlayerNode, parameter_overrides=[
            Parameter("data_root", value=str(sim_root)), Parameter("set", value=1)]),
        ros.add(StitcherNode, parameter_overrides=[
            Parameter("output_path", value=str(tmp_path / "pano.png"))]),
    ]
    for node in nodes:
        kinds = _handlers(node)
        publishers = [k for k in kinds if isinstance(k, _PUB)]
        # rclpy's own /parameter_events publisher keeps its two; ours add none
        assert len(publishers) == 2, (node.get_name(), kinds)
        subscriptions = [k for k in kinds if isinstance(k, _SUB)]
        # (the player subscribes nothing in its executor: it polls its followers)
        assert len(subscriptions) == len(list(node.subscriptions)), (node.get_name(), kinds)
        assert all(k == _SUB.RCL_SUBSCRIPTION_REQUESTED_INCOMPATIBLE_QOS
                   for k in subscriptions), (node.get_name(), kinds)
        assert len(list(node.publishers)) > 2


def test_a_publisher_a_subscription_cannot_hear_is_warned_about(ros, capfd):
    """create_input's default handler: rclpy's own warning, in the node's log."""
    listener = ros.node("listener")
    create_input(listener, QuaternionStamped, "pose", lambda _m: None, qos_profile(10))
    talker = ros.node("talker")
    talker.create_publisher(QuaternionStamped, "pose", qos_profile_sensor_data)
    seen = []

    def warned() -> bool:
        seen.append("".join(capfd.readouterr()))
        return "offering incompatible QoS" in "".join(seen)

    assert ros.spin_until(warned, 20.0)
    text = "".join(seen)
    assert "/pose" in text and "RELIABILITY" in text
