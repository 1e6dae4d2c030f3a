"""Whether a bag's storage file is being written right now.

A bag whose recorder is still running looks like one whose recorder was killed: no
``metadata.yaml`` yet, an mcap file without its summary. Rebuilding it then (``bag-reindex``
renaming the live file) let the recorder write on into the renamed file and, at its end,
write a ``metadata.yaml`` for messages the rebuilt file did not hold. Two checks tell the
cases apart:

* **the writers' lock**: every writer of this package (:class:`~ukf_orientation.bags.BagWriter`:
  ``convert``, the ``recorder`` node, ``bag-reindex`` itself) holds an exclusive
  ``flock`` on its storage file from the moment it is created until the bag is closed; the
  kernel drops it when the process dies, whatever killed it (:func:`lock_exclusive`,
  :func:`locked_by_a_writer`);
* **open for writing**: any process on this machine (``ros2 bag record``, a rosbags
  ``Writer``) that has the file open write-only or read-write, from ``/proc/PID/fd``
  (Linux; processes of other users that cannot be inspected are not seen)
  (:func:`processes_writing`).
"""
from __future__ import annotations

import fcntl
import os
from pathlib import Path

__all__ = ["lock_exclusive", "locked_by_a_writer", "processes_writing", "unlock"]


def lock_exclusive(path: str | os.PathLike) -> int | None:
    """Take the writers' lock on ``path``: a file descriptor to :func:`unlock` later, or
    None when another open file holds it already."""
    fd = os.open(path, os.O_RDONLY)
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except BlockingIOError:
        os.close(fd)
        return None
    return fd


def unlock(fd: int | None) -> None:
    if fd is not None:
        try:
            fcntl.flock(fd, fcntl.LOCK_UN)
        finally:
            os.close(fd)


def locked_by_a_writer(path: str | os.PathLike) -> bool:
    """Whether a writer holds its lock on ``path`` now."""
    fd = os.open(path, os.O_RDONLY)
    try:
        fcntl.flock(fd, fcntl.LOCK_SH | fcntl.LOCK_NB)
    except BlockingIOError:
        return True
    finally:
        os.close(fd)
    return False


def processes_writing(path: str | os.PathLike) -> list[tuple[int, str]]:
    """``(pid, command line)`` of every process (this one included) that has ``path`` open
    for writing; empty where ``/proc`` cannot tell."""
    try:
        st = os.stat(path)
    except OSError:
        return []
    want = (st.st_dev, st.st_ino)
    out = []
    try:
        pids = [p for p in os.listdir("/proc") if p.isdigit()]
    except OSError:
        return []
    for pid in pids:
        fd_dir = f"/proc/{pid}/fd"
        try:
            fds = os.listdir(fd_dir)
        except OSError:                 # gone, or another user's
            continue
        for fd in fds:
            try:
                s = os.stat(f"{fd_dir}/{fd}")
                if (s.st_dev, s.st_ino) != want:
                    continue
                with open(f"/proc/{pid}/fdinfo/{fd}") as fh:
                    flags = next((int(line.split()[1], 8) for line in fh
                                  if line.startswith("flags:")), 0)
            except (OSError, ValueError):
                continue
            if flags & 0o3 in (os.O_WRONLY, os.O_RDWR):
                out.append((int(pid), _cmdline(pid)))
                break
    return out


def _cmdline(pid: str) -> str:
    try:
        with open(f"/proc/{pid}/cmdline", "rb") as fh:
            parts = fh.read().split(b"\0")
    except OSError:
        return "?"
    text = " ".join(p.decode("utf-8", "replace") for p in parts if p)
    return text if len(text) <= 80 else text[:77] + "..."
