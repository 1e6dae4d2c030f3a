"""The nodes' console scripts (``ros2 run ukf_orientation <node>``, ``.venv/bin/<node>``).

Importing rclpy, the messages, numpy and numba takes about a second. A Ctrl-C (or
SIGTERM) in that second used to end the process with a ``KeyboardInterrupt`` traceback
from somewhere inside an import. Here the import and the start of the node's ``main``
run under a handler that ends the process at once and quietly (exit 130 for SIGINT, 143
for SIGTERM), until ``main`` installs its own (``run_node``'s ``stop_signals``, every
node's): from then on a signal is recorded and the node ends in order, never with a
``KeyboardInterrupt`` raised wherever the interpreter happened to be.
"""
from __future__ import annotations

# Built-in and already loaded modules only, so that the handler below is in place within
# microseconds of the console script's start: importing `signal` takes milliseconds (its
# enums), and a Ctrl-C under load landed in it as a KeyboardInterrupt traceback. (Before
# the interpreter gets here, while it starts and reads its .pth files, a signal has
# Python's default effect.)
import _signal
import importlib
import os
import sys

__all__ = ["player", "ukf", "stitcher", "recorder"]


def _quiet(signum, frame):
    # Nothing has been done yet (no node, no file): leave at once. Raising here instead
    # would surface inside a C extension's initialisation as an ImportError traceback.
    os._exit(128 + signum)


def _main(module: str) -> int:
    for s in (_signal.SIGINT, _signal.SIGTERM):
        _signal.signal(s, _quiet)
    main = importlib.import_module(f"ukf_orientation.nodes.{module}").main
    return main()


def player() -> int:
    return _main("player_node")


def ukf() -> int:
    return _main("ukf_node")


def stitcher() -> int:
    return _main("stitcher_node")


def recorder() -> int:
    return _main("recorder_node")


if __name__ == "__main__":  # pragma: no cover
    sys.exit(globals()[sys.argv[1]]())
