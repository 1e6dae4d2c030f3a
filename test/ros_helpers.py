"""Small helpers for the node tests (not a test module)."""
from __future__ import annotations

import argparse
import time

from ukf_orientation.nodes._common import spin_until  # noqa: F401 (re-exported)


def spin_for(executor, seconds: float) -> None:
    end = time.monotonic() + seconds
    while time.monotonic() < end:
        executor.spin_once(timeout_sec=0.01)


def run_parser() -> argparse.ArgumentParser:
    """A stand-alone ``ukf-orientation`` parser with only the ``run`` sub-command."""
    from ukf_orientation.commands import run

    parser = argparse.ArgumentParser(prog="ukf-orientation")
    sub = parser.add_subparsers(dest="command", required=True)
    run.add_parser(sub)
    return parser


def kill_leftovers(*procs) -> None:
    """In a test's ``finally``: kill every subprocess still running and reap it."""
    for p in procs:
        if p.poll() is None:
            p.kill()
            p.wait()


class LineReader:
    """A subprocess's text output (``stdout=PIPE``, text mode) read line by line in a
    thread, so that its pipe never fills; :meth:`wait_for` waits for a line."""

    def __init__(self, proc) -> None:
        import threading

        self.lines: list[str] = []
        self._cond = threading.Condition()
        self._done = False
        self._thread = threading.Thread(target=self._pump, args=(proc.stdout,), daemon=True)
        self._thread.start()

    def _pump(self, stream) -> None:
        for line in stream:
            with self._cond:
                self.lines.append(line)
                self._cond.notify_all()
        with self._cond:
            self._done = True
            self._cond.notify_all()

    def wait_for(self, pattern: str, timeout: float, accept=lambda m: True):
        """The first ``re.search(pattern, line)`` match (of a line so far or to come) that
        ``accept`` takes; None after ``timeout`` seconds or when the output ended."""
        import re

        regex = re.compile(pattern)
        end = time.monotonic() + timeout
        seen = 0
        with self._cond:
            while True:
                for line in self.lines[seen:]:
                    m = regex.search(line)
                    if m and accept(m):
                        return m
                seen = len(self.lines)
                left = end - time.monotonic()
                if self._done or left <= 0:
                    return None
                self._cond.wait(left)

    def text(self, timeout: float = 10.0) -> str:
        """Everything, once the output has ended (the process exited)."""
        self._thread.join(timeout)
        with self._cond:
            return "".join(self.lines)


class cpu_hog:
    """A context manager: ``n`` child processes that busy-loop (each bounded to
    ``seconds``, should the test never end) beside the code under test, killed and reaped
    when it exits. On the 2-core development machine one hog takes a whole core."""

    def __init__(self, n: int = 1, seconds: float = 600.0) -> None:
        self.n, self.seconds = n, seconds
        self.procs: list = []

    def __enter__(self):
        import subprocess
        import sys

        loop = ("import time\nend = time.monotonic() + %r\n"
                "while time.monotonic() < end:\n    pass\n" % self.seconds)
        self.procs = [subprocess.Popen([sys.executable, "-c", loop]) for _ in range(self.n)]
        return self

    def __exit__(self, *exc) -> None:
        kill_leftovers(*self.procs)


def catches(pid: int, signum: int) -> bool:
    """Whether process ``pid`` has a handler for ``signum`` installed (Linux
    ``/proc/PID/status`` SigCgt). Python installs none for SIGTERM, so for SIGTERM this
    says that the node's own code runs (its console script's first statement)."""
    try:
        with open(f"/proc/{pid}/status") as f:
            for line in f:
                if line.startswith("SigCgt:"):
                    return bool(int(line.split()[1], 16) >> (signum - 1) & 1)
    except OSError:
        pass
    return False


def children(pid: int) -> list[int]:
    """The child processes of ``pid`` (Linux ``/proc``)."""
    import glob

    out = []
    for f in glob.glob(f"/proc/{pid}/task/*/children"):
        try:
            out += [int(x) for x in open(f).read().split()]
        except OSError:
            pass
    return out


def alive(pid: int) -> bool:
    """Whether ``pid`` is a running (not zombie) process."""
    try:
        with open(f"/proc/{pid}/stat") as f:
            return f.read().rsplit(")", 1)[1].split()[0] != "Z"
    except OSError:
        return False


def stamp_s(stamp) -> float:
    return stamp.sec + stamp.nanosec / 1e9


import itertools  # noqa: E402
import os  # noqa: E402

import pytest  # noqa: E402

_NS = itertools.count()


def unique_namespace() -> str:
    return f"/t{next(_NS)}_{os.getpid()}"


class RosTest:
    """One test's ROS side: the fresh context, a unique namespace (so that nodes another
    test left behind in the same DDS domain can never match this test's topics), one
    executor, and every node it created, destroyed at the end."""

    def __init__(self, ctx):
        from rclpy.executors import SingleThreadedExecutor

        self.ctx = ctx
        self.ns = unique_namespace()
        self.executor = SingleThreadedExecutor(context=ctx)
        self.nodes = []

    def add(self, cls_or_node, *args, **kwargs):
        """Create ``cls(*args, context=ctx, namespace=ns, **kwargs)`` (or take a node) and
        add it to the executor."""
        if isinstance(cls_or_node, type):
            kwargs.setdefault("namespace", self.ns)
            node = cls_or_node(*args, context=self.ctx, **kwargs)
        else:
            node = cls_or_node
        self.nodes.append(node)
        self.executor.add_node(node)
        return node

    def node(self, name: str):
        import rclpy

        return self.add(rclpy.create_node(name, context=self.ctx, namespace=self.ns))

    def spin_until(self, condition, timeout: float = 10.0) -> bool:
        return spin_until(self.executor, condition, timeout)

    def close(self) -> None:
        for n in reversed(self.nodes):
            try:
                self.executor.remove_node(n)
                n.destroy_node()
            except Exception:  # noqa: BLE001 - best effort at teardown
                pass
        self.executor.shutdown()


@pytest.fixture
def ros(ros_context):
    r = RosTest(ros_context)
    yield r
    r.close()


def profile_overrides(name: str = "ese650", node: str = "ukf"):
    """The ``node`` section of sensor profile ``name`` as rclpy parameter overrides (what
    ``--params-file config/<name>.yaml`` gives the node)."""
    from rclpy.parameter import Parameter

    from ukf_orientation.core.filter.profiles import load_profile

    return [Parameter(k, value=v) for k, v in load_profile(name, node).items()]
