"""Helpers shared by the workspace's tests: processes, deadlines, an rclpy test node.

Nothing here is a mock: processes are the real executables installed by colcon, and
the test node talks to them over real DDS on this session's own ROS_DOMAIN_ID.
"""
from __future__ import annotations

import shutil
import socket
import sys
import time
from collections.abc import Callable, Iterable
from pathlib import Path
from typing import Any

from rhomorph_bringup.processes import ProcessGroup

__all__ = ["INSTALL", "WORKSPACE", "ProcessGroup", "RosTestNode", "executable", "free_tcp_port", "have",
           "python", "wait_for", "wait_subscribed"]

WORKSPACE = Path(__file__).resolve().parent.parent
INSTALL = WORKSPACE / "install"


def wait_for(predicate: Callable[[], Any], timeout: float, interval: float = 0.02,
             what: str = "condition") -> Any:
    """Poll `predicate` until it returns a truthy value; raise TimeoutError after `timeout` s."""
    deadline = time.monotonic() + timeout
    while True:
        value = predicate()
        if value:
            return value
        if time.monotonic() > deadline:
            raise TimeoutError(f"timed out after {timeout:.1f} s waiting for {what}")
        time.sleep(interval)


def wait_subscribed(publishers: Iterable[Any], count: int = 1, timeout: float = 20.0) -> None:
    """Wait until every publisher has matched `count` subscriptions.

    Telemetry arriving from a driver says this node matched the driver's publisher, not that a
    command publisher matched the driver's subscription; a volatile sample published before
    that is lost (a CI run lost a scenario's first command so)."""
    pubs = list(publishers)
    wait_for(lambda: all(p.get_subscription_count() >= count for p in pubs), timeout,
             what=f"{count} subscription(s) on "
                  f"{[p.topic_name for p in pubs if p.get_subscription_count() < count]}")


def free_tcp_port() -> int:
    """Return a TCP port on 127.0.0.1 that is free right now."""
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def executable(package: str, name: str) -> str:
    """Path of a colcon-installed executable (where `ros2 run package name` looks)."""
    from rhomorph_bringup.processes import find_executable

    return find_executable(package, name)


class RosTestNode:
    """An rclpy node in a private context, spun by one executor in a background thread."""

    def __init__(self, name: str = "rhomorph_test_client") -> None:
        from rhomorph_common.background import BackgroundNode

        self._bg = BackgroundNode(name, signal_handlers=True, thread_name="ros-test-node")
        self.context, self.node, self.executor = self._bg.context, self._bg.node, self._bg.executor

    def close(self) -> None:
        """Stop spinning and shut the executor down before the context (avoids an abort at exit)."""
        self._bg.close()


def python() -> str:
    """The interpreter running the tests (the venv's)."""
    return sys.executable


def have(cmd: str) -> bool:
    """Whether `cmd` is on PATH."""
    return shutil.which(cmd) is not None
