"""Kernels made ready without compiling them in the caller's process
(:mod:`ukf_orientation.core.jit_cache`, :mod:`ukf_orientation.core.filter.kernel_loader`,
:mod:`ukf_orientation.core.panorama.kernel_loader`), and the switch of a running filter or
panorama from its numpy / OpenCV path onto the kernel. No rclpy.

The cache mechanics run on a tiny numba module written into ``tmp_path`` (compiled in a
fraction of a second, its cache beside it, never the user's); the nodes' first start with
no compiled cache is ``test_startup``.
"""
from __future__ import annotations

import importlib
import os
import sys
import time

import numpy as np
import pytest

numba = pytest.importorskip("numba")

from ukf_orientation.core import quaternion as quat  # noqa: E402
from ukf_orientation.core.filter import reference as ref  # noqa: E402
from ukf_orientation.core.filter.kernel_loader import KernelLoader, switch_backend  # noqa: E402
from ukf_orientation.core.filter.ukf import OrientationUKF  # noqa: E402
from ukf_orientation.core.jit_cache import BackgroundCompile, CachedKernels, load_cached  # noqa: E402

TINY = '''
import time
import numba

@numba.njit(cache={cache})
def add(a, b):
    return a + b

def compile():
    import {name}
    add(1.0, 2.0)
    return [{name}]

def sleep():
    time.sleep(60)
    return []
'''


@pytest.fixture
def tiny(tmp_path, monkeypatch):
    """``make(cache=True)``: a fresh module with one ``@njit`` function, importable here
    and by a child process (``env``)."""
    made = []

    def make(cache: bool = True):
        name = f"tiny_kernel_{os.getpid()}_{len(made)}"
        (tmp_path / f"{name}.py").write_text(TINY.format(cache=cache, name=name))
        monkeypatch.syspath_prepend(str(tmp_path))
        importlib.invalidate_caches()
        mod = importlib.import_module(name)
        made.append(name)
        env = dict(os.environ, PYTHONPATH=os.pathsep.join(
            [str(tmp_path), *filter(None, [os.environ.get("PYTHONPATH")])]))
        return mod, env

    yield make
    for name in made:
        sys.modules.pop(name, None)


def test_load_cached_never_compiles_and_loads_what_a_child_compiled(tiny):
    mod, env = tiny()
    warm = lambda: mod.add(1.0, 2.0)                        # noqa: E731
    assert not load_cached(warm, [mod])
    assert mod.add.signatures == []                         # nothing was compiled here
    child = BackgroundCompile(f"{mod.__name__}:compile", env=env)
    assert child.wait(120.0) is True, child.error
    assert child.seconds is not None and child.seconds > 0
    assert load_cached(warm, [mod])
    assert sum(mod.add.stats.cache_hits.values()) == 1      # loaded from the disk cache,
    assert sum(mod.add.stats.cache_misses.values()) == 0    # not compiled
    assert mod.add(2.0, 3.0) == 5.0
    # already there: nothing to load
    assert load_cached(warm, [mod])


def test_cached_kernels_compile_in_a_child_then_are_ready(tiny):
    mod, env = tiny()
    k = CachedKernels(lambda: mod.add(1.0, 2.0), [mod], f"{mod.__name__}:compile", env=env)
    assert not k.ready and k.compiling and k.child_pid
    end = time.monotonic() + 120.0
    while k.poll() is None:
        assert time.monotonic() < end
        time.sleep(0.05)
    assert k.ready and k.poll() is True and not k.compiling and k.error is None
    assert sum(mod.add.stats.cache_misses.values()) == 0
    # compile=False: only what the cache holds, no child
    mod2, _ = tiny()
    k2 = CachedKernels(lambda: mod2.add(1.0, 2.0), [mod2], "unused:target", compile=False)
    assert not k2.ready and not k2.compiling and k2.poll() is False and k2.error


def test_a_kernel_that_cannot_be_cached_is_a_one_line_error_not_a_compile_here(tiny):
    mod, env = tiny(cache=False)
    k = CachedKernels(lambda: mod.add(1.0, 2.0), [mod], f"{mod.__name__}:compile", env=env)
    end = time.monotonic() + 120.0
    while k.poll() is None:
        assert time.monotonic() < end
        time.sleep(0.05)
    assert k.poll() is False and not k.ready
    assert "could not cache add" in k.error and "\n" not in k.error
    assert mod.add.signatures == []


def test_a_child_that_fails_or_is_closed(tiny, tmp_path):
    mod, env = tiny()
    bad = BackgroundCompile("no_such_module_anywhere:compile", env=env)
    assert bad.wait(60.0) is False
    assert "ModuleNotFoundError" in bad.error and "\n" not in bad.error
    slow = BackgroundCompile(f"{mod.__name__}:sleep", env=env)
    assert slow.poll() is None
    t0 = time.monotonic()
    slow.close()                                       # a node that stops
    assert time.monotonic() - t0 < 5.0
    assert slow._proc.returncode is not None


def test_the_filter_kernel_loader_in_a_process_that_has_the_kernel():
    k = KernelLoader()                                 # compiled by the session fixture
    assert k.ready and not k.compiling and k.poll() is True and k.error is None
    k.close()


def test_the_magnetometer_step_is_loaded_with_the_kernel_and_never_compiled_by_the_reference(
        tmp_path):
    """The loader's warm-up and its child cover the magnetometer's compiled step too, and
    a filter on the reference (what the node runs while the child compiles) runs it as
    plain Python: in a process with an empty numba cache, the loader is not ready and a
    reference filter fed magnetometer samples compiles nothing."""
    import subprocess

    from ukf_orientation.core.filter import kernel_loader, magnetometer

    assert magnetometer in kernel_loader._modules()
    f = OrientationUKF(use_kernel=False)
    assert not isinstance(f._mag_update, numba.core.dispatcher.Dispatcher)
    code = (
        "from ukf_orientation.core.filter.kernel_loader import KernelLoader\n"
        "from ukf_orientation.core.filter import magnetometer as m\n"
        "from ukf_orientation.core.filter.ukf import OrientationUKF\n"
        "from ukf_orientation.core.jit_cache import dispatchers\n"
        "k = KernelLoader(compile=False)\n"
        "f = OrientationUKF(use_kernel=False)\n"
        "for i in range(50):\n"
        "    f.update(0.01 * i, (0.0, 0.0, 9.8), (0.0, 0.0, 0.1))\n"
        "    r = f.update_mag(0.01 * i + 0.003, (0.0, 2e-5, -4e-5))\n"
        "print(k.ready, sum(len(d.overloads) for d in dispatchers(m)), f.heading_absolute)\n")
    env = dict(os.environ, NUMBA_CACHE_DIR=str(tmp_path / "empty"))
    out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True,
                         text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    assert out.stdout.split() == ["False", "0", "True"], out.stdout


def _stream(n: int, seed: int = 3):
    rng = np.random.default_rng(seed)
    ts = np.cumsum(rng.uniform(0.008, 0.012, n))
    ts[n // 2:] += 0.5                                   # a gap longer than max_dt
    t = ts - ts[0]
    gyro = np.stack([0.6 * np.sin(1.3 * t), 0.4 * np.cos(0.7 * t), 0.9 * np.sin(0.3 * t)], 1)
    gyro += rng.normal(0, 0.01, (n, 3))
    accel = np.array([0.3, -0.2, 9.78]) + rng.normal(0, 0.05, (n, 3))
    gyro_valid = np.ones(n, bool)
    gyro_valid[50:60] = False                            # a frozen gyro
    return ts, accel, gyro, gyro_valid


@pytest.mark.parametrize("start_on_kernel", [False, True], ids=["to-kernel", "to-reference"])
def test_switch_backend_mid_stream_continues_as_if_nothing_happened(start_on_kernel):
    """The node's switch-over: a filter on one backend, moved onto the other after 150
    samples, gives the numbers of one backend all along (to 1e-9), with every state array
    equal at the switch and the counters carried on."""
    ts, accel, gyro, gv = _stream(400)
    whole = OrientationUKF(use_kernel=True)
    expected = []
    for i in range(len(ts)):
        whole.update(ts[i], accel[i], gyro[i], bool(gv[i]))
        expected.append(whole.q.copy())
    f = OrientationUKF(use_kernel=start_on_kernel)
    got = []
    for i in range(len(ts)):
        if i == 150:
            new = switch_backend(f, use_kernel=not start_on_kernel)
            assert new.use_kernel is (not start_on_kernel)
            for name, value in vars(f).items():
                if not name.startswith("_") and isinstance(value, np.ndarray):
                    np.testing.assert_array_equal(getattr(new, name), value, err_msg=name)
                    assert getattr(new, name) is not value            # copied, not shared
            public = lambda o: {k for k in vars(o) if not k.startswith("_")}  # noqa: E731
            assert public(new) == public(f)
            assert new.counters is f.counters and new.stamp == f.stamp
            f = new
        f.update(ts[i], accel[i], gyro[i], bool(gv[i]))
        got.append(f.q.copy())
    assert np.abs(np.array(got) - np.array(expected)).max() < 1e-9
    assert f.counters == whole.counters
    assert f.counters.gaps == 1 and f.counters.gyro_missing == 10


def test_switch_backend_takes_the_array_sizes_from_the_filter_it_copies(monkeypatch):
    """Robust to the state layout changing (the filter model is being extended): the sizes
    come from the filters themselves (reference.MEM_SIZE, ...), never from this code."""
    monkeypatch.setattr(ref, "MEM_SIZE", ref.MEM_SIZE + 3)
    monkeypatch.setattr(ref, "FLAG_SIZE", ref.FLAG_SIZE + 1)
    f = OrientationUKF(use_kernel=False)
    ts, accel, gyro, gv = _stream(20)
    for i in range(20):
        f.update(ts[i], accel[i], gyro[i], bool(gv[i]))
    f.mem[-1] = 42.0
    new = switch_backend(f, use_kernel=True)
    assert new.mem.shape == (ref.MEM_SIZE,) and new.mem[-1] == 42.0
    np.testing.assert_array_equal(new.flags, f.flags)
    # a filter whose arrays do not match the new one's is refused, not cut
    f.mem = np.zeros(ref.MEM_SIZE + 1)
    with pytest.raises(ValueError, match="mem"):
        switch_backend(f)


def test_a_panorama_switched_onto_the_kernels_equals_one_on_them_all_along():
    """The stitcher's switch-over: frames stitched on the OpenCV path, then on the numba
    loops, give the panorama of the loops all along (to one grey level)."""
    from ukf_orientation.core.panorama.projection import Panorama, PinholeCamera

    cam = PinholeCamera.from_fov(80, 60, 60.0)
    rng = np.random.default_rng(5)
    frames = [rng.integers(0, 256, (60, 80, 3), dtype=np.uint8) for _ in range(12)]
    qs = [quat.from_euler([0.1 * i, 0.12 * i - 0.6, 0.5 * i]) for i in range(12)]
    kern = Panorama(cam, 240, 120)
    assert kern.uses_kernel
    mixed = Panorama(cam, 240, 120, use_kernel=False)
    for i, (fr, q) in enumerate(zip(frames, qs)):
        if i == 5:
            mixed.use_compiled_kernels()
            assert mixed.uses_kernel
        kern.add(fr, q)
        mixed.add(fr, q)
    diff = np.abs(kern.image.astype(int) - mixed.image.astype(int))
    assert diff.max() <= 1
    assert mixed.frames_added == 12
    np.testing.assert_allclose(mixed.weight, kern.weight, rtol=1e-5, atol=1e-3)


def test_the_panorama_kernel_loader_in_a_process_that_has_the_kernels():
    from ukf_orientation.core.panorama.kernel_loader import KernelLoader as PanoramaLoader

    k = PanoramaLoader()
    assert k.ready and k.poll() is True
    k.close()
