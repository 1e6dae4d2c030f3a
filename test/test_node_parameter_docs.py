"""docs/nodes.md's parameter tables say what the nodes declare: every parameter of the
ukf node (its node parameters) and of the stitcher, with the declared default. Real
nodes on a fresh context."""
import math
import re
from pathlib import Path

import pytest

DOC = Path(__file__).resolve().parents[1] / "docs" / "nodes.md"


#: rclpy's own parameters (every node has them).
RCLPY = {"use_sim_time", "start_type_description_service"}


def doc_table(heading: str, after: str | None = None) -> dict[str, str]:
    """``{parameter: default cell}`` of the first table after ``heading`` (the first
    ``heading`` after the line ``after``)."""
    lines = DOC.read_text().splitlines()
    start = lines.index(heading, lines.index(after) if after else 0)
    rows, seen = {}, False
    for line in lines[start + 1:]:
        if line.startswith("|"):
            seen = True
            m = re.match(r"\|\s*`([a-z_]+)`\s*\|[^|]*\|\s*([^|]*?)\s*\|", line)
            if m:
                rows[m.group(1)] = m.group(2)
        elif seen:
            break
    return rows


def same(cell: str, value) -> bool:
    text = cell.strip().strip("`").strip("'")
    if isinstance(value, bool):
        return text == ("true" if value else "false")
    if isinstance(value, (int, float)):
        return math.isclose(float(text), float(value), rel_tol=1e-9, abs_tol=0.0)
    if isinstance(value, str):
        return text == value
    items = [x.strip() for x in text.strip("[]").split(",")]
    return len(items) == len(value) and all(same(a, b) for a, b in zip(items, value))


@pytest.mark.parametrize("node, heading, after", [
    ("ukf", "#### ukf: node parameters", None),
    ("stitcher", "### Parameters", "## The `stitcher` node")])
def test_the_parameter_tables_give_the_declared_defaults(ros_context, node, heading, after):
    from ukf_orientation.core.filter.params import PARAMETER_SPECS
    from ukf_orientation.nodes.stitcher_node import StitcherNode
    from ukf_orientation.nodes.ukf_node import UkfNode

    table = doc_table(heading, after)
    n = (StitcherNode if node == "stitcher" else UkfNode)(context=ros_context)
    try:
        declared = {name: p.value for name, p in n._parameters.items() if name not in RCLPY}
        if node == "ukf":      # the filter's own table is generated and tested elsewhere
            declared = {k: v for k, v in declared.items() if k not in PARAMETER_SPECS}
        assert set(table) == set(declared), set(table) ^ set(declared)
        wrong = {k: (table[k], declared[k]) for k in table if not same(table[k], declared[k])}
        assert not wrong, wrong
    finally:
        n.destroy_node()
