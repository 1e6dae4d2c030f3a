"""The panorama's numba loops for a process that must answer at once (the stitcher node).

:class:`KernelLoader` loads :mod:`.kernel` from numba's disk cache when it is there;
otherwise a child process compiles it (a few seconds on the first start after an install
or a build; see :mod:`ukf_orientation.core.jit_cache`) while the panorama stitches with
its OpenCV path (``Panorama(..., use_kernel=False)``, the same panorama to one grey level),
and :meth:`~.projection.Panorama.use_compiled_kernels` then switches it over.
"""
from __future__ import annotations

import numpy as np

from ..jit_cache import CachedKernels
from .projection import Panorama, PinholeCamera

try:    # numba's import here, not in a constructor
    from . import kernel as _kernel
except ImportError:
    _kernel = None

__all__ = ["KernelLoader", "compile_kernels"]

_TARGET = f"{__name__}:compile_kernels"


def _warm_up() -> None:
    # The compiled code depends on the argument types only (never on sizes or values):
    # a small camera and canvas compile everything a real frame calls, pole or not.
    pano = Panorama(PinholeCamera.from_fov(32, 24, 60.0), 64, 32, use_kernel=True)
    frame = np.full((24, 32, 3), 128, np.uint8)
    for q in ([1.0, 0.0, 0.0, 0.0], [0.7071067811865476, 0.0, -0.7071067811865476, 0.0]):
        pano.add(frame, np.array(q))     # level, then looking at the zenith


def compile_kernels() -> list:
    """The child's work: every loop a panorama calls, compiled (and so cached)."""
    _warm_up()
    return [_kernel]


class KernelLoader(CachedKernels):
    """The panorama's kernels made ready without compiling them in this process (see
    :class:`~ukf_orientation.core.jit_cache.CachedKernels`). Without numba: never ready,
    :attr:`error` says so."""

    def __init__(self, *, compile: bool = True, env: dict | None = None) -> None:
        if _kernel is None:
            self.ready, self.error, self._child = False, "numba is not installed", None
            return
        super().__init__(_warm_up, [_kernel], _TARGET, compile=compile, env=env)
