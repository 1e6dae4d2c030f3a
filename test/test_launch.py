"""``launch/pipeline.launch.py`` under ROS 2's ``launch`` (issue 19).

Skipped where ``launch`` / ``launch_ros`` are not importable (the venv has no ros2cli and
no launch: the registry has no wheels of them); there ``test_startup`` tests what made the
first launch after a build lose the pipeline, through the console scripts, and
``test_docs`` what can be read from the launch file itself.

The package is found the way ``ros2 launch`` finds it, through an ament prefix: a small
one made here (the index marker, ``share/ukf_orientation`` with ``config/`` and
``launch/``, ``lib/ukf_orientation/`` with the console scripts), so no colcon build.
"""
from __future__ import annotations

import os
import re
import subprocess
import sys
from pathlib import Path

import pytest

# (`import launch` alone finds this repository's launch/ folder as a namespace package)
try:
    from launch import LaunchService  # noqa: F401
    import launch_ros  # noqa: F401
except ImportError as exc:
    pytest.skip(f"ROS 2 launch is not installed ({exc})", allow_module_level=True)

ROOT = Path(__file__).resolve().parents[1]
BIN = Path(sys.executable).parent
PRIVATE_DOMAIN = str(220 + os.getpid() % 30)
NODES = ("player", "ukf", "stitcher", "recorder", "ukf-orientation")

RUN = """
import sys
from launch import LaunchService
from launch.actions import IncludeLaunchDescription
from launch.launch_description_sources import PythonLaunchDescriptionSource

ls = LaunchService(argv=sys.argv[2:], noninteractive=True)
ls.include_launch_description(IncludeLaunchDescription(
    PythonLaunchDescriptionSource(sys.argv[1]),
    launch_arguments=[tuple(a.split(':=', 1)) for a in sys.argv[2:]]))
sys.exit(ls.run())
"""


@pytest.fixture(scope="module")
def prefix(tmp_path_factory) -> Path:
    p = tmp_path_factory.mktemp("ament_prefix")
    index = p / "share" / "ament_index" / "resource_index" / "packages"
    index.mkdir(parents=True)
    (index / "ukf_orientation").write_text("")
    share = p / "share" / "ukf_orientation"
    share.mkdir(parents=True)
    for d in ("config", "launch"):
        (share / d).symlink_to(ROOT / d)
    (share / "package.xml").symlink_to(ROOT / "package.xml")
    lib = p / "lib" / "ukf_orientation"
    lib.mkdir(parents=True)
    for name in NODES:
        if not os.access(BIN / name, os.X_OK):
            pytest.skip(f"console script {name} not installed (make .venv)")
        (lib / name).symlink_to(BIN / name)
    return p


def _launch(prefix: Path, tmp_path: Path, *args: str, timeout: float = 300.0):
    env = dict(os.environ, AMENT_PREFIX_PATH=str(prefix), ROS_DOMAIN_ID=PRIVATE_DOMAIN,
               ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST", ROS_STATIC_PEERS="",
               # the first launch after a build: nothing compiled yet
               NUMBA_CACHE_DIR=str(tmp_path / "numba"), PYTHONUNBUFFERED="1")
    return subprocess.run([sys.executable, "-c", RUN,
                           str(prefix / "share" / "ukf_orientation" / "launch"
                               / "pipeline.launch.py"), *args],
                          env=env, capture_output=True, text=True, timeout=timeout)


def test_first_launch_after_a_build_at_rate_0_runs_the_whole_pipeline(prefix, sim_root,
                                                                     tmp_path):
    """No compiled cache, rate 0, an `out` folder that does not exist: the ukf took 12 s
    to start, the player started into nothing after 10 s (0 orientations, 0 frames
    stitched), and the stitcher exited at start on the missing folder."""
    out = tmp_path / "not" / "there" / "yet"
    proc = _launch(prefix, tmp_path, f"data_root:={sim_root}", "rate:=0.0", f"out:={out}")
    text = proc.stdout + proc.stderr
    assert "Traceback" not in text and "starting anyway" not in text, text
    sent = re.search(r"player summary: imu/data_raw (\d+), camera/image_raw (\d+)", text)
    assert sent, text
    n_imu, n_cam = int(sent.group(1)), int(sent.group(2))
    assert n_imu > 1000 and n_cam > 150, text
    ukf = re.search(r"received (\d+), published (\d+)", text)
    assert ukf and int(ukf.group(1)) == int(ukf.group(2)) == n_imu, text
    m = re.search(r"stitched (\d+) of (\d+) frames", text)
    assert m and int(m.group(2)) == n_cam and int(m.group(1)) >= n_cam - 1, text
    assert (out / "panorama.png").is_file()


def test_a_node_that_dies_at_start_ends_the_launch_with_one_line(prefix, sim_root,
                                                                tmp_path):
    """A ukf that cannot start (a bad parameter) stopped only itself: the player waited
    and replayed into nothing. Now the launch ends, saying which node and why."""
    profile = tmp_path / "bad.yaml"
    profile.write_text("ukf:\n  ros__parameters:\n    world_frame: ''\n")
    proc = _launch(prefix, tmp_path, f"data_root:={sim_root}", "rate:=0.0",
                   f"out:={tmp_path / 'out'}", f"profile_file:={profile}", timeout=120.0)
    text = proc.stdout + proc.stderr
    assert "Traceback" not in text, text
    lines = [x for x in text.splitlines() if "pipeline stopped: ukf exited with code 1" in x]
    assert len(lines) == 1, text
    assert "'world_frame' must not be empty" in text, text
    assert "player summary" not in text or "imu/data_raw 0" in text, text
