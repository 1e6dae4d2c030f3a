"""The ``ukf-orientation`` command line.

Only wiring lives here: each subcommand is a small module in
:mod:`ukf_orientation.commands` exposing ``add_parser(subparsers)`` and ``run(args)``
(listed in :data:`ukf_orientation.commands.COMMANDS`).

Every user error — any :class:`~ukf_orientation.core.errors.UkfOrientationError`, a bad
command line, a file that cannot be written — ends the program with one line
``ukf-orientation: error: <message>`` on stderr and exit code 2, never a traceback.
"""
from __future__ import annotations

import argparse
import importlib
import sys
from typing import NoReturn, Sequence

from . import __version__
from .core.errors import UkfOrientationError

PROG = "ukf-orientation"
EXIT_USAGE = 2


class _UsageError(Exception):
    """Raised by :class:`_Parser` instead of printing usage and exiting."""


class _Exit(Exception):
    """Raised by :class:`_Parser` for ``--help``/``--version`` instead of ``sys.exit``."""

    def __init__(self, status: int):
        super().__init__(status)
        self.status = status


class _Parser(argparse.ArgumentParser):
    """An ArgumentParser that raises instead of exiting, so :func:`main` owns the output
    and the exit code (and can be called in-process). Subparsers inherit the class."""

    def error(self, message: str) -> NoReturn:
        raise _UsageError(message)

    def exit(self, status: int = 0, message: str | None = None) -> NoReturn:
        if message:
            sys.stderr.write(message)
        raise _Exit(status)


def build_parser() -> argparse.ArgumentParser:
    from .commands import COMMANDS

    parser = _Parser(
        prog=PROG,
        description="Quaternion UKF orientation estimation for ESE650-style IMU recordings.")
    parser.add_argument("--version", action="version", version=f"%(prog)s {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)
    for name in COMMANDS:
        module = importlib.import_module(f".commands.{name}", __package__)
        p = module.add_parser(sub)
        p.set_defaults(_run=module.run)
    return parser


def _fail(message: str) -> int:
    # One line, whatever the message contains.
    text = " ".join(str(message).split()) or "unknown error"
    sys.stderr.write(f"{PROG}: error: {text}\n")
    sys.stderr.flush()
    return EXIT_USAGE


_OUT_OF_MEMORY = ("out of memory (the job does not fit in what this process may take; make "
                  "it smaller, e.g. stitch --canvas)")


def _sigterm(signum, frame) -> None:
    raise KeyboardInterrupt      # SIGTERM cleans up like Ctrl-C (partial outputs removed)


def main(argv: Sequence[str] | None = None) -> int:
    """Run the command line ``argv`` (default ``sys.argv[1:]``); returns the exit code."""
    import signal
    import threading

    old = None
    if threading.current_thread() is threading.main_thread():
        old = signal.signal(signal.SIGTERM, _sigterm)
    try:
        return _main(argv)
    finally:
        if old is not None:
            signal.signal(signal.SIGTERM, old)


def _main(argv: Sequence[str] | None) -> int:
    try:
        args = build_parser().parse_args(None if argv is None else list(argv))
        return int(args._run(args) or 0)
    except _Exit as exc:
        return exc.status
    except _UsageError as exc:
        return _fail(str(exc))
    except UkfOrientationError as exc:
        return _fail(str(exc))
    except OSError as exc:
        where = f"{exc.filename}: " if getattr(exc, "filename", None) else ""
        return _fail(f"{where}{exc.strerror or exc}")
    except MemoryError:        # what an estimate up front (stitch's canvas) did not foresee
        return _fail(_OUT_OF_MEMORY)
    except Exception as exc:   # noqa: BLE001 - OpenCV's own out-of-memory error, else raise
        if type(exc).__module__ == "cv2" and "Insufficient memory" in str(exc):
            return _fail(_OUT_OF_MEMORY)
        raise
    except KeyboardInterrupt:
        sys.stderr.write(f"{PROG}: interrupted\n")
        return 130


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
