"""Child processes of a run: started in their own process group with a log each, always stopped
(SIGINT, then SIGKILL after a deadline), newest first (no rclpy).

The one process-group module of the workspace: the supervisor, the demo's recorder, the
experiments' scenarios and the tests all start their processes here. Executables are found
where `ros2 run` looks (<prefix>/lib/<package>/<name>).
"""
from __future__ import annotations

import functools
import os
import signal
import subprocess
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import IO, Any


class ProcessError(RuntimeError):
    """A process could not be started, died, or a wait for it ran out."""


def find_executable(package: str, name: str) -> str:
    """Path of an installed executable <prefix>/lib/<package>/<name>."""
    from ament_index_python.packages import PackageNotFoundError, get_package_prefix

    try:
        prefix = get_package_prefix(package)
    except PackageNotFoundError as err:
        raise ProcessError(f"package {package} is not installed (source install/setup.bash)") from err
    path = Path(prefix) / "lib" / package / name
    if not path.exists():
        raise ProcessError(f"{path} does not exist: run `make build`")
    return str(path)


def _die_with_parent(parent_pid: int) -> None:  # pragma: no cover - runs in the child before exec
    """Ask Linux to SIGTERM this child when its parent dies, even by SIGKILL.

    Each child runs in its own session (so a Ctrl-C reaches the parent, which stops them in
    order); without this, a parent killed outright would orphan them, and an orphaned planner
    or fake hardware keeps answering on the same ROS domain.
    """
    try:
        import ctypes

        libc = ctypes.CDLL(None, use_errno=True)
        pr_set_pdeathsig = 1
        libc.prctl(pr_set_pdeathsig, signal.SIGTERM, 0, 0, 0)
    except (OSError, AttributeError):
        return  # not Linux: the orderly stop still applies
    if os.getppid() != parent_pid:  # the parent died between fork and prctl
        os._exit(1)


def stop_process_group(popen: subprocess.Popen[Any], timeout: float, sig: int = signal.SIGINT) -> None:
    """Send `sig` to the process's group and wait; SIGKILL the group after `timeout` s."""
    if popen.poll() is not None:
        return
    try:
        os.killpg(popen.pid, sig)
        popen.wait(timeout=timeout)
    except (ProcessLookupError, subprocess.TimeoutExpired):
        try:
            os.killpg(popen.pid, signal.SIGKILL)
        except ProcessLookupError:
            pass
        popen.wait(timeout=5.0)


@dataclass
class _Proc:
    name: str
    popen: subprocess.Popen[bytes]
    log: IO[bytes] | None


class ProcessGroup:
    """Processes of one run, each in its own session, logging to <log_dir>/<name>.log.

    `echo`: output goes to this process's terminal instead. `die_with_parent`: the children
    get SIGTERM if this process dies (Linux). Use as a context manager, or call stop_all().
    """

    def __init__(self, log_dir: Path, echo: bool = False, die_with_parent: bool = False) -> None:
        self.log_dir = Path(log_dir)
        self.echo = echo
        self.die_with_parent = die_with_parent
        self._procs: list[_Proc] = []

    def __enter__(self) -> ProcessGroup:
        return self

    def __exit__(self, *exc: object) -> None:
        self.stop_all()

    @property
    def names(self) -> list[str]:
        """Names of the processes started and not stopped, in start order."""
        return [p.name for p in self._procs]

    def start(self, name: str, argv: Sequence[str], env: Mapping[str, str] | None = None,
              stdin: int | None = subprocess.DEVNULL) -> subprocess.Popen[bytes]:
        """Start `argv` in its own process group."""
        self.log_dir.mkdir(parents=True, exist_ok=True)
        full_env = dict(os.environ, PYTHONUNBUFFERED="1")
        if env:
            full_env.update(env)
        log = None if self.echo else open(self.log_dir / f"{name}.log", "wb")  # noqa: SIM115 - closed in stop()
        preexec = functools.partial(_die_with_parent, os.getpid()) if self.die_with_parent else None
        popen = subprocess.Popen(list(argv), stdout=log, stderr=subprocess.STDOUT if log else None,
                                 stdin=stdin, env=full_env, start_new_session=True, preexec_fn=preexec)
        self._procs.append(_Proc(name, popen, log))
        return popen

    def popen(self, name: str) -> subprocess.Popen[bytes]:
        """The running process `name`."""
        for p in self._procs:
            if p.name == name:
                return p.popen
        raise ProcessError(f"no process {name}")

    def log_text(self, name: str) -> str:
        """Everything process `name` printed so far ('' without a log)."""
        path = self.log_dir / f"{name}.log"
        return path.read_text(errors="replace") if path.exists() else ""

    def stop(self, name: str | None = None, sig: int = signal.SIGINT, timeout: float = 10.0) -> int | None:
        """Stop one process (or all, newest first): `sig` to its group, SIGKILL after `timeout` s.

        Returns the exit code of the named process (None when stopping all or none is named so)."""
        if name is None:
            self.stop_all(sig, timeout)
            return None
        code: int | None = None
        for p in [p for p in self._procs if p.name == name]:
            stop_process_group(p.popen, timeout, sig)
            if p.log is not None:
                p.log.close()
            self._procs.remove(p)
            code = p.popen.returncode
        return code

    def stop_all(self, sig: int = signal.SIGINT, timeout: float = 10.0) -> None:
        """Stop every process, newest first."""
        for p in reversed(list(self._procs)):
            self.stop(p.name, sig, timeout)

    def dead(self) -> list[tuple[str, int]]:
        """(name, exit code) of every process that has exited."""
        return [(p.name, p.popen.returncode) for p in self._procs if p.popen.poll() is not None]

    def check_alive(self) -> None:
        """Raise ProcessError naming every process that exited, with the end of its log."""
        gone = self.dead()
        if gone:
            tails = "".join(f"\n--- {n} log ends:\n{self.log_text(n)[-1500:]}" for n, _ in gone if not self.echo)
            reasons = "".join(f"\n{n}: {line}" for n, _ in gone
                              if (line := last_error_line(self.log_text(n))))
            raise ProcessError("process exited: " + ", ".join(f"{n} (code {c})" for n, c in gone)
                               + reasons + f"; logs in {self.log_dir}" + tails)

    def wait(self, predicate: Callable[[], Any], timeout: float, what: str, interval: float = 0.05) -> Any:
        """Poll `predicate` until truthy; ProcessError if a process dies or `timeout` s pass."""
        deadline = time.monotonic() + timeout
        while True:
            value = predicate()
            if value:
                return value
            self.check_alive()
            if time.monotonic() > deadline:
                raise ProcessError(f"timed out after {timeout:.0f} s waiting for {what}")
            time.sleep(interval)

    def dump_logs(self, chars: int = 4000) -> str:
        """The end of every log in the directory, for a failing test's report."""
        return "\n".join(f"----- {path.name} -----\n{path.read_text(errors='replace')[-chars:]}"
                         for path in sorted(self.log_dir.glob("*.log")))


_ERROR_MARKS = ("[FATAL]", "[ERROR]", "Error:", "Error ", "error:")


def last_error_line(log: str) -> str:
    """The last line of a log that states an error (a ROS FATAL/ERROR line, or a Python
    exception's last line), '' if none: what bringup prints when a child dies."""
    for line in reversed(log.splitlines()):
        text = line.strip()
        if text and any(mark in text for mark in _ERROR_MARKS):
            return text
    return ""
