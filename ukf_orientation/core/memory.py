"""How much memory this process may still take, so that a job too big for it is refused
with the figures up front instead of ending in a ``MemoryError`` traceback half-way.

:func:`available` is the smallest of what applies here: the address-space and data-size
limits (``ulimit -v`` / ``-d``, ``RLIMIT_AS`` / ``RLIMIT_DATA``) minus what the process
maps already, the cgroup's ``memory.max`` minus its ``memory.current`` (a container's
limit), and the system's ``MemAvailable``. Linux only; elsewhere (or where nothing can be
read) it knows nothing and returns None.
"""
from __future__ import annotations

import resource
from typing import NamedTuple

__all__ = ["Available", "available", "gigabytes"]


class Available(NamedTuple):
    """``bytes`` that may still be taken, and which limit says so (a phrase)."""

    bytes: int
    limit: str


def gigabytes(n: float) -> str:
    return f"{n / 1e9:.1f} GB"


def _status_kb(key: str) -> int | None:
    try:
        with open("/proc/self/status") as fh:
            for line in fh:
                if line.startswith(key + ":"):
                    return int(line.split()[1]) * 1024
    except (OSError, ValueError, IndexError):
        return None
    return None


def _read_int(path: str) -> int | None:
    try:
        with open(path) as fh:
            text = fh.read().strip()
    except OSError:
        return None
    return int(text) if text.isdigit() else None


def _cgroup_dir() -> str | None:
    try:
        with open("/proc/self/cgroup") as fh:
            for line in fh:
                parts = line.strip().split(":", 2)
                if len(parts) == 3 and parts[0] == "0":       # cgroup v2
                    return "/sys/fs/cgroup" + parts[2].rstrip("/")
    except OSError:
        return None
    return None


def available() -> Available | None:
    """The tightest of the limits that apply (see the module docstring), or None."""
    found: list[Available] = []
    for rlimit, key, what in ((resource.RLIMIT_AS, "VmSize", "address-space limit "
                                                             "(ulimit -v)"),
                              (resource.RLIMIT_DATA, "VmData", "data-size limit (ulimit -d)")):
        soft = resource.getrlimit(rlimit)[0]
        used = _status_kb(key)
        if soft != resource.RLIM_INFINITY and used is not None:
            found.append(Available(max(0, soft - used),
                                   f"the {what} of {gigabytes(soft)}, {gigabytes(used)} of it "
                                   f"in use"))
    d = _cgroup_dir()
    if d is not None:
        limit, used = _read_int(d + "/memory.max"), _read_int(d + "/memory.current")
        if limit is not None and used is not None:
            found.append(Available(max(0, limit - used),
                                   f"the cgroup's memory.max of {gigabytes(limit)}, "
                                   f"{gigabytes(used)} of it in use"))
    try:
        with open("/proc/meminfo") as fh:
            for line in fh:
                if line.startswith("MemAvailable:"):
                    n = int(line.split()[1]) * 1024
                    found.append(Available(n, f"the system's available memory"))
                    break
    except (OSError, ValueError, IndexError):
        pass
    return min(found, key=lambda a: a.bytes) if found else None
