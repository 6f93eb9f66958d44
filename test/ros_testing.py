"""Helpers shared by the workspace's tests: processes, deadlines, an rclpy test node.

Nothing here is a mock: processes are the real executables installed by colcon, and
the test node talks to them over real DDS on this session's own ROS_DOMAIN_ID.
"""
from __future__ import annotations

import os
import shutil
import signal
import socket
import subprocess
import sys
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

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


def free_tcp_port() -> int:
    """Return a TCP port on 127.0.0.1 that is free right now."""
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def executable(package: str, name: str) -> str:
    """Path of a colcon-installed executable (where `ros2 run package name` looks)."""
    path = INSTALL / package / "lib" / package / name
    if not path.exists():
        raise FileNotFoundError(f"{path} is not installed: run `make build`")
    return str(path)


class ProcessGroup:
    """Start processes for a test and always stop them (SIGINT, then SIGKILL)."""

    def __init__(self, log_dir: Path) -> None:
        self._log_dir = log_dir
        self._procs: list[tuple[str, subprocess.Popen[bytes], Any]] = []

    def start(self, name: str, argv: Sequence[str], env: dict[str, str] | None = None,
              stdin: int | None = subprocess.DEVNULL) -> subprocess.Popen[bytes]:
        """Start `argv` in its own process group, logging to <log_dir>/<name>.log."""
        log = open(self._log_dir / f"{name}.log", "wb")  # noqa: SIM115 - closed in stop()
        full_env = dict(os.environ)
        full_env["PYTHONUNBUFFERED"] = "1"
        if env:
            full_env.update(env)
        proc = subprocess.Popen(list(argv), stdout=log, stderr=subprocess.STDOUT, stdin=stdin,
                                env=full_env, start_new_session=True)
        self._procs.append((name, proc, log))
        return proc

    def log_text(self, name: str) -> str:
        """Everything process `name` printed so far."""
        return (self._log_dir / f"{name}.log").read_text(errors="replace")

    def stop(self, name: str | None = None, sig: int = signal.SIGINT, timeout: float = 10.0) -> None:
        """Stop one process (or all): `sig` to its group, SIGKILL after `timeout` s."""
        for pname, proc, log in list(self._procs):
            if name is not None and pname != name:
                continue
            from rhomorph_bringup.supervisor import stop_process_group

            stop_process_group(proc, timeout, sig)
            log.close()
            self._procs.remove((pname, proc, log))

    def stop_all(self) -> None:
        """Stop every process, newest first."""
        for pname, _, _ in reversed(list(self._procs)):
            self.stop(pname)

    def dump_logs(self) -> str:
        """All logs, for a failing test's report."""
        out = []
        for path in sorted(self._log_dir.glob("*.log")):
            out.append(f"----- {path.name} -----\n{path.read_text(errors='replace')[-4000:]}")
        return "\n".join(out)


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
