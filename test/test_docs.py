"""The README matches the code: the parameter table and the two fresh-machine commands."""
import ast
from pathlib import Path

import pytest

from ukf_orientation.core.filter.params import PARAMETER_SPECS, markdown_table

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
    from ukf_orientation.core.filter import kernel as k
    from ukf_orientation.core.filter.params import CAMERA_PARAMETERS, FilterParams

    derived = set(k._DERIVED)
    # The camera's parameters are read by core.filter.camera (numpy) from FilterParams.
    assert set(k.PARAM_LAYOUT) - derived == set(PARAMETER_SPECS) - set(CAMERA_PARAMETERS)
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


def test_launch_file_creates_out_and_ends_when_a_node_dies():
    """`launch` is not installed here (test_launch runs it where it is): the launch file
    makes its `out` folder before the nodes start, and every node's exit is handled (a
    consumer that dies ends the launch with one line instead of leaving half a
    pipeline)."""
    src = (ROOT / "launch" / "pipeline.launch.py").read_text()
    tree = ast.parse(src)
    funcs = {n.name: n for n in tree.body if isinstance(n, ast.FunctionDef)}
    assert "os.makedirs(" in ast.unparse(funcs["_make_out_folder"])
    desc = ast.unparse(funcs["generate_launch_description"])
    # the folder is made before any node is started
    assert "OpaqueFunction(function=_make_out_folder), ukf, stitcher, *players" in desc
    for target, who in (("p", "player"), ("ukf", "ukf"), ("stitcher", "stitcher")):
        assert f"OnProcessExit(target_action={target}, on_exit=_on_exit('{who}'))" in \
            " ".join(desc.split()), who
    handler = ast.unparse(funcs["_on_exit"])
    assert "context.is_shutdown" in handler and "LogInfo" in handler and "Shutdown" in handler


def test_readme_starts_with_the_two_commands():
    head = "\n".join((ROOT / "README.md").read_text().splitlines()[:6])
    assert "make demo" in head and "make test" in head


ROS_PACKAGES = {"rclpy", "rosidl_runtime_py", "sensor_msgs", "geometry_msgs", "std_msgs"}
# The core's domains and which others each may import (the shared basics at core/ top —
# quaternion, errors, atomic files, YAML numbers, timestamps — are open to all).
DOMAIN_IMPORTS = {"filter": set(), "data": set(), "panorama": set(),
                  "sim": {"data", "panorama", "filter"}, "fusion": {"filter", "panorama"}}


def _imports(path: Path, text: str | None = None) -> list[str]:
    """Absolute module names imported by ``path`` (its ``text``; relative imports
    resolved)."""
    package = ".".join(path.relative_to(ROOT).with_suffix("").parts[:-1])
    tree = ast.parse(path.read_text() if text is None else text, str(path))
    out = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            out += [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            base = package.split(".")
            if node.level:
                base = base[:len(base) - node.level + 1]
                mod = ".".join(base + ([node.module] if node.module else []))
            else:
                mod = node.module
            if node.module is None or node.level:
                # `from . import x`: x may be a module
                out += [f"{mod}.{a.name}" for a in node.names]
            out.append(mod)
    return out


def test_core_never_imports_rclpy_and_its_domains_keep_their_arrows():
    core = ROOT / "ukf_orientation" / "core"
    paths = sorted(core.rglob("*.py"))
    assert {p.parent.name for p in paths} >= set(DOMAIN_IMPORTS) | {"core"}
    for path in paths:
        domain = path.parent.name if path.parent != core else None
        for name in _imports(path):
            top = name.split(".")[0]
            assert top not in ROS_PACKAGES, (path, name)
            if top != "ukf_orientation":
                continue
            parts = name.split(".")
            # the core imports nothing of the package outside it
            assert parts[1:2] == ["core"], (path, name)
            other = parts[2] if len(parts) > 2 else None
            if domain and other in DOMAIN_IMPORTS and other != domain:
                assert other in DOMAIN_IMPORTS[domain], (path, f"{domain} imports {other}")


def test_import_check_sees_a_forbidden_arrow():
    """The check above can fail: a filter module importing the simulator is caught."""
    core = ROOT / "ukf_orientation" / "core"
    text = "from ..sim.texture import load_texture\nfrom .. import quaternion\n"
    fake = core / "filter" / "_fake_for_test.py"
    names = _imports(fake, text)
    assert "ukf_orientation.core.sim.texture" in names
    assert "ukf_orientation.core.quaternion" in names
    assert "sim" not in DOMAIN_IMPORTS["filter"]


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


def test_every_modules_all_names_what_it_defines():
    """``__all__`` is the module's public list: each name in it exists (a moved function
    left its name behind once)."""
    import importlib
    import pkgutil

    import ukf_orientation

    missing = []
    for info in pkgutil.walk_packages(ukf_orientation.__path__, "ukf_orientation."):
        mod = importlib.import_module(info.name)
        missing += [f"{info.name}.{n}" for n in getattr(mod, "__all__", [])
                    if not hasattr(mod, n)]
    assert not missing, missing
