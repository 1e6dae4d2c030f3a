"""Shared pytest configuration for ukf_orientation.

Set at import time, before any test module can import rclpy:

* ``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST`` (hard rule: DDS discovery must
  never leave this machine), with no static peers;
* a test-private ``ROS_DOMAIN_ID`` so tests never talk to a demo running with
  the Makefile's domain. This always overrides whatever the caller set (but for
  ``UKF_TEST_ROS_DOMAIN_ID``).
"""

import os
from pathlib import Path

import pytest

os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
os.environ['ROS_STATIC_PEERS'] = ''
# UKF_TEST_ROS_DOMAIN_ID: a different domain per checkout when two suites run at once
TEST_ROS_DOMAIN_ID = os.environ.get('UKF_TEST_ROS_DOMAIN_ID', '61')
os.environ['ROS_DOMAIN_ID'] = TEST_ROS_DOMAIN_ID

REPO_ROOT = Path(__file__).resolve().parents[1]
DEFAULT_DATA_ROOT = REPO_ROOT.parent / 'shared' / 'data' / 'ese650'


@pytest.fixture(scope='session', autouse=True)
def compiled_kernels():
    """The filter's and the panorama's numba kernels compiled in the test process (or
    loaded from numba's disk cache, which the console scripts started by the tests then
    load too) before the first test. A node finds no compiled cache only on the first
    start after an install: it then filters on the numpy reference (equal to 1e-9) and
    stitches on the OpenCV path while a child process compiles, and the tests that
    compare a node with the core to 1e-12 would see that on a fresh clone.
    ``test_startup`` tests that first start with a private ``NUMBA_CACHE_DIR``."""
    try:
        from ukf_orientation.core.filter.ukf import OrientationUKF, kernel_available
        from ukf_orientation.core.panorama.projection import Panorama, PinholeCamera
    except ImportError:
        return
    if kernel_available():
        from ukf_orientation.core.filter.kernel_loader import compile_kernel

        OrientationUKF().warm_up()
        compile_kernel()          # the magnetometer's step too, as the ukf node loads it
        Panorama(PinholeCamera.from_fov(32, 24, 60.0), 64, 32).warm_up()


@pytest.fixture(scope='session')
def repo_root() -> Path:
    """Path of the repository root (the directory holding package.xml)."""
    return REPO_ROOT


@pytest.fixture(scope='session')
def data_root() -> Path:
    """Path of the ESE 650 IMU/Vicon data set.

    Defaults to ``../shared/data/ese650`` next to the repository; the
    environment variable ``UKF_DATA_ROOT`` overrides it. Skips the test when
    the directory is missing.
    """
    override = os.environ.get('UKF_DATA_ROOT')
    root = Path(override).expanduser() if override else DEFAULT_DATA_ROOT
    if not root.is_dir():
        source = 'UKF_DATA_ROOT' if override else 'default location'
        pytest.skip(f'ESE 650 data set not found at {root} ({source}); '
                    'set UKF_DATA_ROOT to its directory')
    return root


@pytest.fixture
def ros_context():
    """A fresh, initialised rclpy Context, shut down after the test.

    rclpy is imported lazily (here, not at module level) so that the core,
    non-ROS tests run even where rclpy is not installed.
    """
    import rclpy
    import rclpy.context

    ctx = rclpy.context.Context()
    rclpy.init(context=ctx)
    try:
        yield ctx
    finally:
        rclpy.try_shutdown(context=ctx)


#: What the ``sim_root`` fixture simulates (tests may rely on these numbers).
SIM_SET = 1
SIM_SEED = 7
SIM_DURATION = 12.0
SIM_TEXTURE_SIZE = (1024, 512)


@pytest.fixture(scope='session')
def sim_root(tmp_path_factory) -> Path:
    """A short simulated data set, written once per session: set ``SIM_SET`` (12 s: 3 s
    rest, then a yaw sweep) with IMU, Vicon and a 15 fps camera in the ESE650 layout, its
    1024×512 procedural texture as ``texture.png`` and the truth under ``truth/``
    (``ukf_orientation.core.sim.simulate``). No rclpy.
    """
    from ukf_orientation.core.sim.simulate import SimulationConfig, simulate, write_set
    from ukf_orientation.core.sim.texture import procedural_texture

    root = tmp_path_factory.mktemp('sim_root')
    texture = procedural_texture(*SIM_TEXTURE_SIZE, seed=0)
    sim = simulate(SimulationConfig(duration=SIM_DURATION, seed=SIM_SEED, rest=3.0),
                   texture=texture)
    write_set(root, SIM_SET, sim)
    return root


#: What the ``sim_sets_root`` fixture simulates: sets 1–6 (like the ESE650 recordings),
#: IMU + Vicon, ``SIM_SETS_DURATION`` s each, set ``n`` from seed ``SIM_SETS_SEED + n``,
#: set 4 with a random frozen-gyro fault (as the real set 4), set 1 with one at
#: ``SIM_SETS_FAULT`` (start, length; s from the start: the player's replay tests).
SIM_SETS = (1, 2, 3, 4, 5, 6)
SIM_SETS_SEED = 20
SIM_SETS_DURATION = 35.0
SIM_SETS_FAULT = (9.0, 2.0)


@pytest.fixture(scope='session')
def sim_sets_root(tmp_path_factory) -> Path:
    """Six simulated IMU + Vicon sets in the ESE650 layout (no camera), for the tests that
    need several sets with ground truth but not the real recordings (the command line's
    evaluate / calibrate / leave-one-out, the player's replay). Written once per session; ~2 s. No rclpy."""
    from ukf_orientation.core.sim.simulate import SimulationConfig, simulate, write_set

    root = tmp_path_factory.mktemp('sim_sets_root')
    for n in SIM_SETS:
        fault = dict(fault_start=SIM_SETS_FAULT[0], fault_length=SIM_SETS_FAULT[1]) if n == 1 \
            else dict(fault=(n == 4))
        write_set(root, n, simulate(SimulationConfig(
            duration=SIM_SETS_DURATION, seed=SIM_SETS_SEED + n, camera=False, **fault)))
    return root
