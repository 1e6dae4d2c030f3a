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
