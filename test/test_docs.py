"""The README matches the code: the parameter table and the two fresh-machine commands."""
import ast
from pathlib import Path

from ukf_orientation.core.ukf_params import PARAMETER_SPECS, markdown_table

ROOT = Path(__file__).resolve().parents[1]


def test_readme_parameter_table_matches_code():
    text = (ROOT / "README.md").read_text()
    a, b = "<!-- BEGIN PARAMETER TABLE -->", "<!-- END PARAMETER TABLE -->"
    table = text[text.index(a) + len(a):text.index(b)].strip()
    assert table == markdown_table(), "regenerate the README table from markdown_table()"
    for name in PARAMETER_SPECS:
        assert f"`{name}`" in table


def test_readme_starts_with_the_two_commands():
    head = "\n".join((ROOT / "README.md").read_text().splitlines()[:6])
    assert "make demo" in head and "make test" in head


def test_core_never_imports_rclpy():
    for path in (ROOT / "ukf_orientation" / "core").glob("*.py"):
        tree = ast.parse(path.read_text(), str(path))
        for node in ast.walk(tree):
            names = []
            if isinstance(node, ast.Import):
                names = [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom) and node.module:
                names = [node.module]
            for n in names:
                assert not n.split(".")[0] in {"rclpy", "rosidl_runtime_py", "sensor_msgs",
                                               "geometry_msgs", "std_msgs"}, (path, n)
