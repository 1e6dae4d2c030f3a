"""The compiled loop of :func:`~.ukf.estimate` with a magnetometer: the kernel's IMU step
(:func:`.kernel.update`) and the magnetometer step (:func:`.magnetometer.mag_update`)
interleaved by stamp, with no Python call per sample.

After IMU sample ``i`` every magnetometer sample stamped after the previous IMU sample's
stamp and at most ``ts[i]`` is used (in order), each turned into the body at ``ts[i]`` with
the last rate. Importing this module raises ImportError when numba is missing.

numba's disk cache checks only the source file of the cached function itself, while the
loop here has :mod:`.kernel`'s and :mod:`.magnetometer`'s code compiled into it: the
loop is therefore built as a closure over the digest of those sources (and this one),
which numba hashes into the cache entry's key, so an edit of either never runs a stale
loop.
"""
from __future__ import annotations

import hashlib
from pathlib import Path

import numba
import numpy as np

from . import kernel
from . import magnetometer as mag

__all__ = ["run_with_mag"]


def _sources_digest() -> str:
    here = Path(__file__).resolve().parent
    h = hashlib.sha256()
    for name in ("kernel.py", "magnetometer.py", "kernel_mag.py", "reference.py",
                 "params.py"):
        h.update((here / name).read_bytes())
    return h.hexdigest()


def _build(digest: str):
    """The loop, closed over ``digest`` (see the module text)."""
    @numba.njit(cache=True, nogil=True)
    def run_with_mag(q, x, P, mem, flags, magmem, ts, acc, gyr, gvalid, avalid, prm, gap_q,
                     mag_ts, mags, mprm, out, codes, mag_codes, cov, want_cov):
        """:func:`.kernel.run` with the magnetometer samples ``mags`` ``(M, 3)`` (T) at
        ``mag_ts`` ``(M,)`` (s, non-decreasing); ``mag_codes[j]`` the result code of sample
        ``j`` (:class:`.magnetometer.MagResult`; −1: after the last IMU sample, not used)."""
        a = np.empty(3)
        g = np.empty(3)
        mv = np.empty(3)
        rate = np.empty(3)
        j = 0
        nm = mag_ts.shape[0]
        for k in range(nm):
            mag_codes[k] = -1
        for i in range(ts.shape[0]):
            for k in range(3):
                a[k] = acc[i, k] if avalid[i] else 0.0
                g[k] = gyr[i, k] if gvalid[i] else 0.0
            c = kernel.update(q, x, P, mem, flags, ts[i], a, g, gvalid[i], avalid[i], prm, gap_q,
                              i == 0)
            codes[i] = c
            if c == kernel.INITIALIZED or c == kernel.RESET:
                mag.mag_on_reset(magmem)
            while j < nm and not (mag_ts[j] > ts[i]):
                for k in range(3):
                    mv[k] = mags[j, k]
                    rate[k] = mem[kernel.MEM_RATE + k]
                mag_codes[j] = mag.mag_update(q, x, P, mem, magmem, flags,
                                              mem[kernel.MEM_STAMP], rate, mag_ts[j], mv,
                                              kernel.MEM_HEADING_EXTRA, mprm)
                j += 1
            for k in range(4):
                out[i, k] = q[k]
            if want_cov:
                kernel._world_covariance(q, P, mem[kernel.MEM_HEADING_EXTRA], cov[i])
        if digest == "":               # never: makes the sources' digest part of the cache key
            out[0, 0] = 0.0
    return run_with_mag


run_with_mag = _build(_sources_digest())
