"""The nodes' console scripts (``ros2 run ukf_orientation <node>``, ``.venv/bin/<node>``).

Importing rclpy, the messages, numpy and numba takes about a second. A Ctrl-C (or
SIGTERM) in that second used to end the process with a ``KeyboardInterrupt`` traceback
from somewhere inside an import. Here the import runs under a handler that ends the
process quietly (exit 130 for SIGINT, 143 for SIGTERM); then the default handlers are
back and the node's ``main`` (``rclpy.init``'s handlers, ``run_node``) takes over; a
``KeyboardInterrupt`` that still gets out of it (a Ctrl-C inside ``rclpy.init``, before
its handlers are in place) ends the process quietly too.
"""
from __future__ import annotations

import importlib
import os
import signal
import sys

__all__ = ["player", "ukf", "stitcher", "recorder"]


def _quiet(signum, frame):
    # Nothing has been done yet (no node, no file): leave at once. Raising here instead
    # would surface inside a C extension's initialisation as an ImportError traceback.
    os._exit(128 + signum)


def _main(module: str) -> int:
    old = {s: signal.signal(s, _quiet) for s in (signal.SIGINT, signal.SIGTERM)}
    try:
        main = importlib.import_module(f"ukf_orientation.nodes.{module}").main
    finally:
        for s, h in old.items():
            signal.signal(s, h)
    try:
        return main()
    except KeyboardInterrupt:      # one that got past main's own handling: still quiet
        return 130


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
