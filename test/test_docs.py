"""The README matches the code: the parameter table and the two fresh-machine commands."""
import ast
from pathlib import Path

import pytest

from ukf_orientation.core.ukf_params import PARAMETER_SPECS, markdown_table

ROOT = Path(__file__).resolve().parents[1]


def test_filter_parameter_table_matches_code():
    text = (ROOT / "docs" / "filter.md").read_text()
    a, b = "<!-- BEGIN PARAMETER TABLE -->", "<!-- END PARAMETER TABLE -->"
    table = text[text.index(a) + len(a):text.index(b)].strip()
    assert table == markdown_table(), "regenerate the docs/filter.md table: markdown_table()"
    for name in PARAMETER_SPECS:
        assert f"`{name}`" in table


def test_kernel_reads_every_filter_parameter_by_name():
    """The packed vector's layout names FilterParams fields (and the derived values), and
    every named index constant of the kernel points at its own name."""
    pytest.importorskip("numba")
    from ukf_orientation.core import ukf_kernel as k
    from ukf_orientation.core.ukf_params import FilterParams

    derived = set(k._DERIVED)
    assert set(k.PARAM_LAYOUT) - derived == set(PARAMETER_SPECS)
    assert len(k.PARAM_LAYOUT) == len(set(k.PARAM_LAYOUT))
    p = FilterParams()
    vec = k.pack_params(p)
    for name, index in vars(k).items():
        if name.startswith("P_") and isinstance(index, int):
            field = k.PARAM_LAYOUT[index]
            if field not in derived:
                assert vec[index] == float(getattr(p, field)), (name, field)


def test_launch_file_gives_the_profile_to_player_and_ukf():
    """`launch` is not installed here: what can be checked without it."""
    src = (ROOT / "launch" / "pipeline.launch.py").read_text()
    tree = ast.parse(src)
    assert "'ese650.yaml'" in src and "profile_file" in src
    calls = [n for n in ast.walk(tree) if isinstance(n, ast.Call)
             and getattr(n.func, "id", "") == "Node"]
    execs = {}
    for c in calls:
        kw = {k.arg: k.value for k in c.keywords}
        execs[ast.literal_eval(kw["executable"])] = ast.unparse(kw["parameters"])
    assert "profile_file" in execs["player"] and "profile_file" in execs["ukf"]
    # the same calibration for both, as `run --calibration` and `estimate --calibration`
    assert "calibration_file" in execs["player"] and "calibration_file" in execs["ukf"]
    assert "rest_bias" in execs["player"]
    assert (ROOT / "config" / "ese650.yaml").is_file()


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


def _slug(heading: str) -> str:
    """GitHub's anchor of a markdown heading: lower case, punctuation dropped (letters,
    digits, spaces, '-' and '_' kept), spaces to '-'."""
    import re

    text = heading.strip().lower()
    text = re.sub(r"[^\w\- ]", "", text)
    return text.replace(" ", "-")


def _anchors(path: Path) -> set[str]:
    out, fenced = set(), False
    for line in path.read_text().splitlines():
        if line.startswith("```"):
            fenced = not fenced
        elif not fenced and line.startswith("#") and not line.startswith("#    "):
            out.add(_slug(line.lstrip("#")))
    return out


def test_every_link_of_the_readme_and_docs_resolves():
    """The manual moved from the README into docs/: every relative link names a file that
    exists and, with '#', a heading of it."""
    import re

    files = [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md"))]
    bad = []
    for f in files:
        for target in re.findall(r"\]\(([^)\s]+)\)", f.read_text()):
            if re.match(r"^[a-z]+://", target):
                continue
            name, _, anchor = target.partition("#")
            dest = (f.parent / name).resolve() if name else f
            if not dest.exists():
                bad.append(f"{f.name}: {target} (no such file)")
            elif anchor and dest.suffix == ".md" and anchor not in _anchors(dest):
                bad.append(f"{f.name}: {target} (no such heading)")
    assert not bad, bad


def test_the_readme_is_the_front_door():
    text = (ROOT / "README.md").read_text()
    assert len(text.splitlines()) <= 250
    for doc in ("nodes", "filter", "calibration", "panorama", "simulator", "bags",
                "reliability", "benchmarks"):
        assert f"(docs/{doc}.md)" in text, doc
