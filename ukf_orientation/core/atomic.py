"""Files that appear complete or not at all.

:func:`atomic_path` gives a temporary name beside the target (same folder, so the final
``os.replace`` is atomic; same extension, so encoders that pick the format by extension —
OpenCV's ``imwrite`` — still do); the target is replaced only when the block finishes. An
error or an interruption (Ctrl-C, SIGTERM through the command line's handler) removes the
temporary file and leaves the target as it was: never a cut CSV, a half PNG or a JSON
without its end. ``OSError`` (a full disk) comes out naming the target, not the temporary.

The temporary name is unique to each writer (``DIR/.NAME.XXXXXXXX.partial.EXT``, created
exclusively): two writers of one target — two stitchers with one ``output_path``, two
commands at once — each write their own file and each rename a complete one (the last
rename wins); with one shared name the second writer's file went away under the first
one's ``os.replace`` ("No such file or directory") and that output was lost.
"""
from __future__ import annotations

import contextlib
import os
import secrets
from pathlib import Path
from typing import Iterator

__all__ = ["atomic_path", "atomic_open", "atomic_write_bytes", "partial_path"]


def partial_path(path: str | os.PathLike) -> Path:
    """Create and return a new, empty ``DIR/.NAME.XXXXXXXX.partial.EXT`` beside
    ``DIR/NAME.EXT``: hidden, visibly unfinished, and this writer's alone (``O_EXCL``; the
    permissions are those of any new file, the umask applied)."""
    p = Path(path)
    for _ in range(100):
        tmp = p.with_name(f".{p.stem}.{secrets.token_hex(4)}.partial{p.suffix}")
        try:
            fd = os.open(tmp, os.O_CREAT | os.O_EXCL | os.O_WRONLY, 0o666)
        except FileExistsError:
            continue
        os.close(fd)
        return tmp
    raise FileExistsError(f"{p}: no free temporary name beside it")  # pragma: no cover


@contextlib.contextmanager
def atomic_path(path: str | os.PathLike) -> Iterator[Path]:
    """Yield a temporary path (this writer's own) to write; on success it replaces
    ``path``."""
    target = Path(path)
    tmp = None
    try:
        tmp = partial_path(target)
        yield tmp
        os.replace(tmp, target)
    except OSError as exc:
        if tmp is not None:
            _unlink(tmp)
        raise OSError(exc.errno, exc.strerror or str(exc), str(target)) from None
    except BaseException:
        if tmp is not None:
            _unlink(tmp)
        raise


@contextlib.contextmanager
def atomic_open(path: str | os.PathLike, mode: str = "w", **kwargs):
    """``open`` on a temporary name that replaces ``path`` when the block finishes."""
    with atomic_path(path) as tmp:
        with open(tmp, mode, **kwargs) as fh:
            yield fh
            fh.flush()


def atomic_write_bytes(path: str | os.PathLike, data: bytes) -> None:
    """``path`` holds ``data`` whole, or is left as it was."""
    with atomic_open(path, "wb") as fh:
        fh.write(data)


def _unlink(p: Path) -> None:
    try:
        p.unlink()
    except FileNotFoundError:
        pass
