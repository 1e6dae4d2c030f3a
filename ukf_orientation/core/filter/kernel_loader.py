"""The filter's numba kernel for a process that must answer at once (the ukf node).

Compiling :mod:`.kernel` takes 10–25 s on its first use after an install or a build (no
entry in numba's disk cache yet) and holds the GIL. :class:`KernelLoader` loads it from
the cache when it is there (a fraction of a second); otherwise it compiles it in a child
process (:class:`~ukf_orientation.core.jit_cache.BackgroundCompile`) while the caller
filters with the numpy reference (``OrientationUKF(use_kernel=False)``, about 1 ms per
sample, the same numbers to 1e-9), and :func:`switch_backend` then moves the running
filter onto the kernel with its whole state.

The magnetometer's compiled step (:mod:`.magnetometer`, called by
:meth:`OrientationUKF.update_mag`) is part of it: loaded from the cache or compiled by
the same child, never in the caller's process; the reference filter runs the magnetometer
step as plain Python meanwhile (:func:`.magnetometer.plain_python`).

The ``estimate`` command and the benchmarks use the kernel directly (compiled in their own
process on first use, as before).
"""
from __future__ import annotations

import numpy as np

from ..jit_cache import CachedKernels
from .params import FilterParams
from .ukf import OrientationUKF

from . import magnetometer as _mag

try:    # numba's import (half a second) when this module is imported, not in a constructor
    from . import kernel as _kernel
except ImportError:
    _kernel = None

__all__ = ["KernelLoader", "switch_backend", "compile_kernel"]

#: What the compiling child runs (:func:`compile_kernel`).
_TARGET = f"{__name__}:compile_kernel"


def _warm_up(params: FilterParams) -> None:
    """Every compiled function a streaming filter calls: the IMU step and the magnetometer
    step (:meth:`OrientationUKF.update_mag`, :mod:`.magnetometer`), on a throwaway filter."""
    f = OrientationUKF(params, use_kernel=True)
    f.warm_up()
    for k in range(3):
        f.update(0.01 * k, (0.0, 0.0, params.gravity), (0.0, 0.0, 0.0))
        f.update_mag(0.01 * k, (0.0, 2.0e-5, -4.0e-5))


def compile_kernel() -> list:
    """The child's work: every kernel function a streaming filter calls, compiled (and so
    cached); returns the kernel modules (the IMU step's and the magnetometer's)."""
    _warm_up(FilterParams())
    return _modules()


def _modules() -> list:
    return [_kernel, _mag]


class KernelLoader(CachedKernels):
    """The filter kernel made ready without compiling it in this process (see
    :class:`~ukf_orientation.core.jit_cache.CachedKernels` for :attr:`ready`,
    :attr:`compiling`, :meth:`poll`, :meth:`close`); ``params``: the filter's (their
    values do not matter to the compiled code). Without numba: never ready, :attr:`error`
    says so."""

    def __init__(self, params: FilterParams | None = None, *, compile: bool = True,
                 env: dict | None = None) -> None:
        self.params = params or FilterParams()
        if _kernel is None:
            self.ready, self.error, self._child = False, "numba is not installed", None
            return
        super().__init__(lambda: _warm_up(self.params), _modules(), _TARGET,
                         compile=compile, env=env)


def switch_backend(f: OrientationUKF, use_kernel: bool = True) -> OrientationUKF:
    """A filter on the other backend (``use_kernel``) that continues from ``f``'s state,
    as :meth:`OrientationUKF.with_params` continues it with other parameters: every public
    array of ``f`` (orientation, error state, covariance, carried quantities, flags) copied
    into the new filter's array of the same name, every other public attribute (the
    counters) carried over as it is. The array sizes are the ones both filters were built
    with (``params.N_STATE``, ``reference.MEM_SIZE``, ...); a mismatch raises ValueError."""
    new = OrientationUKF(f.params, use_kernel=use_kernel)
    for name, value in vars(f).items():
        if name.startswith("_") or name in ("params", "use_kernel"):
            continue
        if isinstance(value, np.ndarray):
            target = getattr(new, name, None)
            if (not isinstance(target, np.ndarray) or target.shape != value.shape
                    or target.dtype != value.dtype):
                raise ValueError(f"switch_backend: state array {name!r} does not match "
                                 f"between the backends")
            target[...] = value
        else:
            setattr(new, name, value)
    return new
