"""A parameter a node does not have is named in one WARNING (docs/nodes.md), for the
player as for the ukf node: ``run --params-file`` with an unknown key in the player's
section made the ukf warn about its own and the player say nothing. The run command
in-process (its nodes on one fresh context), on a private domain."""
from __future__ import annotations

import os

from ukf_orientation.cli import main as cli_main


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
