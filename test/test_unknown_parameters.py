"""A parameter a node does not have is named in one WARNING (docs/nodes.md), by every
node: ``run --params-file`` with an unknown key in the player's section made the ukf warn
about its own and the player say nothing; the stitcher and the recorders said nothing
either. The run command in-process (its nodes on one fresh context), on a private domain;
the other nodes on the test's own context."""
from __future__ import annotations

import os

import pytest
from rclpy.parameter import Parameter

from ros_helpers import ros  # noqa: F401 (a fixture)
from ukf_orientation.cli import main as cli_main
from ukf_orientation.nodes.orientation_recorder_node import OrientationRecorder
from ukf_orientation.nodes.recorder_node import BagRecorder
from ukf_orientation.nodes.stitcher_node import StitcherNode


def test_run_params_file_names_unknown_keys_of_every_node(sim_sets_root, tmp_path,
                                                          monkeypatch, capfd):
    monkeypatch.setenv("ROS_DOMAIN_ID", str(150 + os.getpid() % 80))      # as test_run
    params = tmp_path / "params.yaml"
    params.write_text("player:\n  ros__parameters:\n    rate_multiplier: 2.0\n"
                      "ukf:\n  ros__parameters:\n    velocity_stdd: 0.2\n")
    code = cli_main(["run", str(sim_sets_root), "--set", "1", "--out", str(tmp_path / "out"),
                     "--max-samples", "300", "--params-file", str(params), "--timeout", "60"])
    text = "".join(capfd.readouterr())
    assert code == 0, text
    warned = [ln for ln in text.splitlines() if "does not have" in ln]
    assert any("[player]" in ln and "rate_multiplier" in ln for ln in warned), text
    assert any("[ukf]" in ln and "velocity_stdd" in ln for ln in warned), text
    assert len(warned) == 2, warned


@pytest.mark.parametrize("node", ["stitcher", "recorder", "orientation_recorder"])
def test_the_other_nodes_name_an_unknown_parameter(ros, tmp_path, capfd, node):
    known = {"stitcher": (StitcherNode, [Parameter("output_path", value=""),
                                          Parameter("publish_rate", value=0.0)]),
             "recorder": (BagRecorder, [Parameter("topics", value=["orientation"]),
                                        Parameter("output", value=str(tmp_path / "rec"))]),
             "orientation_recorder": (OrientationRecorder,
                                      [Parameter("path", value=str(tmp_path / "o.csv"))])}
    cls, given = known[node]
    capfd.readouterr()
    n = ros.add(cls, parameter_overrides=given + [Parameter("output_pathh", value="x")])
    text = "".join(capfd.readouterr())
    warned = [ln for ln in text.splitlines() if "does not have" in ln]
    assert len(warned) == 1, text
    named = warned[0].split("does not have: ")[1].split(" (")[0].split(", ")
    assert named == ["output_pathh"], warned          # the declared ones are not named
    if hasattr(n, "close"):
        n.close()
