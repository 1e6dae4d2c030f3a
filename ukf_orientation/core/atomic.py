"""Files that appear complete or not at all.

:func:`atomic_path` gives a temporary name beside the target (same folder, so the final
``os.replace`` is atomic; same extension, so encoders that pick the format by extension —
OpenCV's ``imwrite`` — still do); the target is replaced only when the block finishes. An
error or an interruption (Ctrl-C, SIGTERM through the command line's handler) removes the
temporary file and leaves the target as it was: never a cut CSV, a half PNG or a JSON
without its end. ``OSError`` (a full disk) comes out naming the target, not the temporary.
"""
from __future__ import annotations

import contextlib
import os
from pathlib import Path
from typing import Iterator

__all__ = ["atomic_path", "atomic_open", "partial_name"]


def partial_name(path: str | os.PathLike) -> Path:
    """``DIR/.NAME.partial.EXT`` for ``DIR/NAME.EXT``: hidden, visibly unfinished."""
    p = Path(path)
    return p.with_name(f".{p.stem}.partial{p.suffix}")


@contextlib.contextmanager
def atomic_path(path: str | os.PathLike) -> Iterator[Path]:
    """Yield a temporary path to write; on success it replaces ``path``."""
    target = Path(path)
    tmp = partial_name(target)
    try:
        yield tmp
        os.replace(tmp, target)
    except OSError as exc:
        _unlink(tmp)
        raise OSError(exc.errno, exc.strerror or str(exc), str(target)) from None
    except BaseException:
        _unlink(tmp)
        raise


@contextlib.contextmanager
def atomic_open(path: str | os.PathLike, mode: str = "w", **kwargs):
    """``open`` on a temporary name that replaces ``path`` when the block finishes."""
    with atomic_path(path) as tmp:
        with open(tmp, mode, **kwargs) as fh:
            yield fh
            fh.flush()


def _unlink(p: Path) -> None:
    try:
        p.unlink()
    except FileNotFoundError:
        pass
