#!/usr/bin/env python3
"""Write ``config/ukf.yaml`` (every parameter of the ukf node at its default) from
``PARAMETER_SPECS`` and ``NODE_PARAMETERS``; a test keeps the two equal.

    .venv/bin/python benchmarks/write_defaults.py
"""
from __future__ import annotations

from pathlib import Path

from ukf_orientation.core.filter.profiles import parameters_file_text
from ukf_orientation.core.filter.params import PARAMETER_SPECS
from ukf_orientation.nodes.ukf_node import NODE_PARAMETERS

HEADER = """Defaults of the `ukf` node (a ROS 2 parameters file): the generic defaults of
ukf_orientation.core.filter.params.PARAMETER_SPECS and the node's own parameters, written by
benchmarks/write_defaults.py (a test keeps them equal). Meanings: docs/filter.md and the
README (ROS 2 nodes); sensor profiles: config/ese650.yaml.
Use: ukf --ros-args --params-file config/ukf.yaml"""


def main() -> int:
    values, comments = {}, {}
    for name, (default, lo, hi, unit, _) in PARAMETER_SPECS.items():
        values[name] = int(default) if name == "mean_iterations" else float(default)
        comments[name] = f"{unit}, [{lo:g}, {hi:g}]"
    for name, (default, _, rng, _) in NODE_PARAMETERS.items():
        values[name] = default
        if rng:
            comments[name] = f"[{rng[0]:g}, {rng[1]:g}]"
    path = Path(__file__).resolve().parents[1] / "config" / "ukf.yaml"
    path.write_text(parameters_file_text({"ukf": values}, HEADER, comments))
    print(f"wrote {path}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
