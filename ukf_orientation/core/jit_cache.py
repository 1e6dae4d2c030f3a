"""Numba kernels made ready without compiling them in the calling process.

numba compiles a ``cache=True`` function on its first call in a process that finds no
entry for it in its on-disk cache (``__pycache__`` beside the source file, or
``NUMBA_CACHE_DIR``; an entry is valid for one source file's contents and modification
time, so a fresh install, a ``colcon build`` or an edit starts without one). The filter
kernel takes 10–25 s to compile, holding the GIL: a node that compiles it in its own
process answers nothing and cannot stop for that long. So a node

* loads its kernels with :func:`load_cached`: it runs a warm-up with every compilation
  replaced by a load from the disk cache and says whether all of it came from there (a
  kernel not in the cache stops the warm-up; nothing is ever compiled);
* when they are not cached, serves with its numpy / OpenCV path and starts a
  :class:`BackgroundCompile`: a child process (``python -m ukf_orientation.core.jit_cache
  MODULE:FUNCTION``) that runs the warm-up for real, filling the cache, and exits; then it
  calls :func:`load_cached` again (a fraction of a second) and switches.

The child is killed when the node stops (``close``) and dies with it (Linux
``PR_SET_PDEATHSIG``); numba writes its cache files atomically, so a child killed half-way
leaves no broken entry.

This module reads numba's cache index through two private members (``Dispatcher._cache``
and its index file), for numba 0.68 as pinned; anything unexpected there counts as "not
cached", never as an error: the node then keeps its fallback path.
"""
from __future__ import annotations

import contextlib
import importlib
import os
import signal
import subprocess
import sys
import time
import warnings
from typing import Callable, Iterable, Iterator

__all__ = ["NotCached", "BackgroundCompile", "CachedKernels", "dispatchers", "load_cached"]


class NotCached(RuntimeError):
    """A kernel that a warm-up under :func:`load_cached` called is not in numba's disk
    cache (it would have been compiled)."""


def dispatchers(module) -> list:
    """The numba dispatchers (``@njit`` functions) defined in ``module``."""
    from numba.core.dispatcher import Dispatcher

    return [v for v in vars(module).values() if isinstance(v, Dispatcher)]


def _on_disk(dispatcher, sig) -> bool:
    """Whether numba's disk cache holds ``dispatcher`` compiled for the argument types
    ``sig`` (for this machine and this source file), with its data file present."""
    try:
        cache = dispatcher._cache
        dispatcher.targetctx.refresh()
        key = cache._index_key(sig, dispatcher.targetctx.codegen())
        index = cache._cache_file._load_index()
        name = index.get(key)
        return name is not None and os.path.isfile(cache._cache_file._data_path(name))
    except Exception:  # noqa: BLE001 - numba's internals moved, or no cache (NullCache)
        return False


@contextlib.contextmanager
def _cache_only(disps: list) -> Iterator[None]:
    """While the block runs, a call of one of ``disps`` with argument types it has not
    been compiled for loads them from the disk cache or raises :class:`NotCached`."""
    from numba.core import sigutils

    def guard(d):
        compile_ = d.compile

        def compile(sig):
            args, _ = sigutils.normalize_signature(sig)
            if tuple(args) not in d.overloads and not _on_disk(d, sig):
                raise NotCached(f"{d.py_func.__module__}.{d.py_func.__name__}{sig}")
            return compile_(sig)
        return compile

    for d in disps:
        d.compile = guard(d)          # an instance attribute shadows the method
    try:
        yield
    finally:
        for d in disps:
            d.__dict__.pop("compile", None)


def load_cached(warm_up: Callable[[], object], modules: Iterable) -> bool:
    """Run ``warm_up()`` (calls of the kernels of ``modules``) loading every kernel it
    calls from numba's disk cache, never compiling: True when it ran through (the kernels
    are ready in this process), False as soon as one is not cached."""
    disps = [d for m in modules for d in dispatchers(m)]
    with _cache_only(disps):
        try:
            warm_up()
        except NotCached:
            return False
    return True


def _die_with_parent() -> None:
    """In the child (``preexec_fn``): SIGKILL when the parent dies, even by SIGKILL."""
    try:
        import ctypes

        ctypes.CDLL("libc.so.6", use_errno=True).prctl(1, signal.SIGKILL)  # PR_SET_PDEATHSIG
    except (OSError, AttributeError):
        pass


class BackgroundCompile:
    """A child process that runs ``target`` (``"package.module:function"``; the function
    calls the kernels for real, so numba compiles them into its disk cache, and returns
    the kernel modules it used) and checks that everything it compiled is in the cache.

    :meth:`poll`: None while it runs, True once it succeeded, False when it failed
    (:attr:`error` says why, in one line). :attr:`seconds`: how long it ran.
    :meth:`close` kills it (a node that stops)."""

    def __init__(self, target: str, *, env: dict | None = None) -> None:
        self.target = target
        self.error: str | None = None
        self.seconds: float | None = None
        self._result: bool | None = None
        self._t0 = time.monotonic()
        self._proc = subprocess.Popen(
            [sys.executable, "-m", __name__, target], env=env, stdin=subprocess.DEVNULL,
            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True,
            preexec_fn=_die_with_parent if os.name == "posix" else None)

    @property
    def pid(self) -> int:
        return self._proc.pid

    def poll(self) -> bool | None:
        if self._result is not None or self._proc.poll() is None:
            return self._result
        err = self._proc.stderr.read().strip()
        self._proc.stderr.close()
        self.seconds = time.monotonic() - self._t0
        self._result = self._proc.returncode == 0
        if not self._result:
            last = err.splitlines()[-1] if err else ""
            self.error = last or f"the compiling process exited with code {self._proc.returncode}"
        return self._result

    def wait(self, timeout: float) -> bool | None:
        """:meth:`poll` after the child ended, or None after ``timeout`` seconds."""
        try:
            self._proc.wait(timeout)
        except subprocess.TimeoutExpired:
            return None
        return self.poll()

    def close(self) -> None:
        """Kill the child if it still runs (and reap it)."""
        if self._proc.poll() is None:
            self._proc.kill()
            self._proc.wait()
        if self._proc.stderr and not self._proc.stderr.closed:
            self._proc.stderr.close()


class CachedKernels:
    """Kernels made ready without compiling them in this process: loaded from numba's
    disk cache by ``warm_up`` (calls of the kernels of ``modules``, see
    :func:`load_cached`), else compiled by a :class:`BackgroundCompile` of ``target``.

    :attr:`ready`: the kernels are loaded here and may be used. Otherwise a child
    process compiles them (:attr:`compiling`); :meth:`poll` (call it now and then, e.g.
    from a timer) turns :attr:`ready` on once the child has finished and the kernels are
    loaded, and returns True then; False when they cannot be had (:attr:`error` says
    why: a failed compile, a cache that cannot be written); None while the child is still
    compiling. :meth:`close` kills the child. ``compile=False``: no child, just
    :attr:`ready` or not."""

    def __init__(self, warm_up: Callable[[], object], modules: Iterable, target: str, *,
                 compile: bool = True, env: dict | None = None) -> None:
        self._warm_up, self._modules = warm_up, list(modules)
        self.error: str | None = None
        self._child: BackgroundCompile | None = None
        self.ready = load_cached(warm_up, self._modules)
        if not self.ready and compile:
            self._child = BackgroundCompile(target, env=env)
        elif not self.ready:
            self.error = "not in numba's disk cache"

    @property
    def compiling(self) -> bool:
        """A child process is compiling the kernels."""
        return self._child is not None and self._child.poll() is None

    @property
    def compile_seconds(self) -> float | None:
        """How long the child took (None: no child, or still running)."""
        return None if self._child is None else self._child.seconds

    @property
    def child_pid(self) -> int | None:
        return None if self._child is None else self._child.pid

    def poll(self) -> bool | None:
        if self.ready:
            return True
        if self._child is None:
            return False
        done = self._child.poll()
        if done is None:
            return None
        if not done:
            self.error = self._child.error
            return False
        self.ready = load_cached(self._warm_up, self._modules)
        if not self.ready:
            self.error = ("what the child process compiled is not in numba's disk cache "
                          "here (another NUMBA_CACHE_DIR?)")
        return self.ready

    def close(self) -> None:
        if self._child is not None:
            self._child.close()


def _child(target: str) -> int:
    """The body of the child process: compile ``target``'s kernels; 0 when each is in the
    disk cache afterwards, else 1 with one line on stderr."""
    module, _, function = target.partition(":")
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        modules = list(getattr(importlib.import_module(module), function)())
    missing = [f"{d.py_func.__name__}" for m in modules for d in dispatchers(m)
               for sig in list(d.overloads) if not _on_disk(d, sig)]
    if missing:
        why = next((str(w.message).splitlines()[0] for w in caught
                    if "cache" in str(w.message).lower()), "")
        print(f"compiled, but numba could not cache {', '.join(sorted(set(missing)))}"
              + (f" ({why})" if why else " (is NUMBA_CACHE_DIR or the package's "
                 "__pycache__ writable?)"), file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    # Ctrl-C in the terminal reaches the whole process group: the node ends the child
    # itself, so the child takes the signal quietly.
    signal.signal(signal.SIGINT, lambda *_: os._exit(130))
    try:
        sys.exit(_child(sys.argv[1]))
    except Exception as exc:  # noqa: BLE001 - one line for the parent's warning
        print(f"{type(exc).__name__}: {' '.join(str(exc).split())}", file=sys.stderr)
        sys.exit(1)
