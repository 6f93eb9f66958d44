"""Driving the workspace through the real upstream ROS 2 tools: `ros2 launch/run/action/...`.

Where the tools come from (scripts/ros2_tools.sh): a sourced apt Jazzy's, or the ones built
from ../shared/ros2-tools into .venv/ros2-tools (scripts/env.sh puts them on PATH). The
tests that need them take the `ros2_tools` fixture (conftest.py): with the tools, they run;
with the archives but no build, they FAIL (a broken setup must not pass as a skip); with
neither, they are skipped and the session's summary says once which ones and why.

The session runs one ros2 daemon on its own domain (conftest.py: started with the first tool
test, stopped at the end, a stale one from a killed session stopped first), so `node list` and
`param set` ask its graph instead of discovering afresh in every call.
"""
from __future__ import annotations

import os
import re
import shutil
import signal
import subprocess
import time
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from ros_testing import WORKSPACE, wait_for


@dataclass(frozen=True)
class ToolsStatus:
    """Whether the `ros2` tools are usable here, and if not, why."""

    ros2: str | None          # path of the `ros2` executable, or None
    archives: str | None      # the folder of the ../shared/ros2-tools archives, if any
    reason: str               # why the tool tests cannot run (empty when they can)

    @property
    def usable(self) -> bool:
        return self.ros2 is not None and not self.reason


def _archives() -> str | None:
    """The archives folder, as scripts/ros2_tools_paths.sh finds it (one rule, in shell)."""
    if "RHOMORPH_ROS2_TOOLS_SRC" in os.environ:  # scripts/env.sh was sourced
        return os.environ["RHOMORPH_ROS2_TOOLS_SRC"] or None
    out = subprocess.run(["bash", "-c", f'_ws="{WORKSPACE}"; . "$_ws/scripts/ros2_tools_paths.sh"; '
                                        'echo "$RHOMORPH_ROS2_TOOLS_SRC"'],
                         capture_output=True, text=True, check=False)
    return out.stdout.strip() or None


def tools_status() -> ToolsStatus:
    """Find `ros2` and check that it can load launch and our packages."""
    ros2 = shutil.which("ros2")
    archives = _archives()
    if ros2 is None:
        if os.environ.get("RHOMORPH_ROS_MODE") == "system":
            why = "the sourced ROS 2 Jazzy has no `ros2` command (install ros-jazzy-ros-base)"
        elif archives:
            why = (f"the archives are at {archives} but the ros2 tools are not built "
                   f"({os.environ.get('RHOMORPH_ROS2_TOOLS_PREFIX', '.venv/ros2-tools/install')} "
                   "has no bin/ros2; run `make tools`, and run the tests through `make test` or "
                   "after `. scripts/env.sh`)")
        else:
            why = ("no `ros2` command: no ROS 2 Jazzy is sourced and no ../shared/ros2-tools "
                   "archives were found to build one from")
        return ToolsStatus(None, archives, why)
    return ToolsStatus(ros2, archives, "")


def ros2(args: Sequence[str], timeout: float = 60.0, check: bool = True,
         env: dict[str, str] | None = None) -> subprocess.CompletedProcess[str]:
    """Run `ros2 <args>` to completion; its output (stdout + stderr) in `.stdout`."""
    full_env = dict(os.environ, PYTHONUNBUFFERED="1", **(env or {}))
    proc = subprocess.run(["ros2", *args], stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                          text=True, timeout=timeout, env=full_env, check=False,
                          preexec_fn=_terminal_like)
    if check and proc.returncode != 0:
        raise AssertionError(f"`ros2 {' '.join(args)}` exited {proc.returncode}:\n{proc.stdout[-4000:]}")
    return proc


def _terminal_like() -> None:  # pragma: no cover - runs in the child before exec
    """SIGINT at its default, as in a terminal (a background job of a non-interactive shell
    inherits it ignored, and launch then never stops on Ctrl-C)."""
    signal.signal(signal.SIGINT, signal.SIG_DFL)


def node_names(timeout: float, want: Sequence[str]) -> list[str]:
    """`ros2 node list` (the session's daemon) until every pattern of `want` (a regex, matched
    in full) names a node (discovery is incremental: a first answer can miss some)."""
    seen: list[str] = []
    rxs = [re.compile(w) for w in want]

    def complete() -> bool:
        nonlocal seen
        out = ros2(["node", "list"], timeout=60.0).stdout
        seen = sorted(set(seen) | {ln.strip() for ln in out.splitlines() if ln.startswith("/")})
        return all(any(rx.fullmatch(n) for n in seen) for rx in rxs)
    try:
        wait_for(complete, timeout, interval=0.2, what=f"nodes {list(want)}")
    except TimeoutError as err:
        raise AssertionError(f"{err}; `ros2 node list` saw {seen}") from err
    return seen


def retry_ros2(args: Sequence[str], ok: str | Sequence[str], timeout: float = 30.0) -> str:
    """Run `ros2 <args>` until its output contains `ok` (or every string of it: a node found by
    a fresh CLI participant only once discovery reached it); return that output."""
    last = ""
    oks = [ok] if isinstance(ok, str) else list(ok)

    def done() -> bool:
        nonlocal last
        last = ros2(args, timeout=60.0, check=False).stdout
        return all(o in last for o in oks)
    try:
        wait_for(done, timeout, interval=0.3, what=f"`ros2 {' '.join(args)}` to say {ok!r}")
    except TimeoutError as err:
        raise AssertionError(f"{err}; last output:\n{last}") from err
    return last


def start_daemon() -> None:
    """`ros2 daemon start` for this session's domain (it inherits ROS_DOMAIN_ID and the
    localhost discovery range)."""
    ros2(["daemon", "start"], timeout=60.0)


def no_daemon_left() -> str:
    """`ros2 daemon status` for this session's domain (and stop one if it runs)."""
    out = ros2(["daemon", "status"], timeout=30.0, check=False).stdout
    if "is running" in out:
        ros2(["daemon", "stop"], timeout=30.0, check=False)
    return out


class Launch:
    """`ros2 launch <package> <file> args...` in its own session, as a terminal would run it."""

    def __init__(self, log_dir: Path, package: str, launch_file: str, args: dict[str, Any],
                 name: str = "launch") -> None:
        self.log_path = log_dir / f"{name}.log"
        self._log = open(self.log_path, "wb")  # noqa: SIM115 - closed in stop()
        argv = ["ros2", "launch", package, launch_file] + [f"{k}:={v}" for k, v in args.items()]
        self.proc = subprocess.Popen(argv, stdout=self._log, stderr=subprocess.STDOUT,
                                     stdin=subprocess.DEVNULL, start_new_session=True,
                                     env=dict(os.environ, PYTHONUNBUFFERED="1"),
                                     preexec_fn=_terminal_like)
        self.returncode: int | None = None
        self.native_stacks = ""  # see interrupt()

    def running_nodes(self) -> dict[str, int]:
        """Node name -> pid of the nodes launch started that have not ended (from its log)."""
        text = self.text()
        started = dict(re.findall(r"\[INFO\] \[([\w-]+)\]: process started with pid \[(\d+)\]", text))
        ended = set(re.findall(r"\[([\w-]+)\]: process has (?:finished cleanly|died)", text))
        return {name: int(pid) for name, pid in started.items() if name not in ended}

    def text(self) -> str:
        """Everything the launch and its nodes printed so far."""
        return self.log_path.read_text(errors="replace")

    def wait_log(self, pattern: str, timeout: float, count: int = 1) -> None:
        """Wait until `pattern` (a regex) appears `count` times in the output."""
        rx = re.compile(pattern)

        def seen() -> bool:
            if self.proc.poll() is not None:
                raise AssertionError(f"ros2 launch exited {self.proc.returncode} while waiting for "
                                     f"{pattern!r}:\n{self.text()[-4000:]}")
            return len(rx.findall(self.text())) >= count
        wait_for(seen, timeout, interval=0.1, what=f"{pattern!r} in the launch output")

    def interrupt(self, whole_group: bool, timeout: float = 30.0) -> int:
        """Ctrl-C: SIGINT to the whole process group (as a terminal delivers it) or to the launch
        process alone; wait for the exit and return its code (SIGKILL after `timeout` s).

        A node still alive NATIVE_STACKS_AFTER_S after the signal gets its native stacks taken
        (gdb, where installed) into `native_stacks`: a node that hangs in its DDS teardown shows
        only a C call in its own faulthandler dump (fake_hardware in Publisher.destroy once)."""
        if self.proc.poll() is None:
            if whole_group:
                os.killpg(self.proc.pid, signal.SIGINT)
            else:
                os.kill(self.proc.pid, signal.SIGINT)
            try:
                try:
                    self.proc.wait(timeout=min(timeout, NATIVE_STACKS_AFTER_S))
                except subprocess.TimeoutExpired:
                    self.native_stacks = native_stacks(self.running_nodes())
                    self.proc.wait(timeout=max(0.0, timeout - NATIVE_STACKS_AFTER_S))
            except subprocess.TimeoutExpired:
                self.kill()
                raise AssertionError(f"ros2 launch did not stop within {timeout:.0f} s of SIGINT:\n"
                                     f"{self.text()[-4000:]}") from None
        self.returncode = self.proc.returncode
        self._log.close()
        return self.returncode

    def kill(self) -> None:
        """Last resort at teardown: SIGKILL the group (nodes stay in it: launch does not setsid),
        and remove the launch's own ports directory, which a killed launch cannot (bug 14.2)."""
        if self.proc.poll() is None:
            try:
                os.killpg(self.proc.pid, signal.SIGKILL)
            except ProcessLookupError:
                pass
            self.proc.wait(timeout=10.0)
        self._log.close()
        m = re.search(r"gateway ports from (\S+)", self.text())
        if m and Path(m.group(1)).parent.name.startswith("rhomorph_launch_"):
            shutil.rmtree(Path(m.group(1)).parent, ignore_errors=True)


# The nodes' own faulthandler dump comes 4 s after the signal (rhomorph_common.shutdown
# STACKS_AFTER_S), launch's SIGTERM at 5 s, its SIGKILL at 15 s. A node alive at 6 s is hung (a
# healthy one ends within a second of its SIGTERM); gdb pauses it for ~5 s, before the SIGKILL.
NATIVE_STACKS_AFTER_S = 6.0


def native_stacks(pids: dict[str, int], timeout: float = 60.0) -> str:
    """Every thread's native stack of each process (gdb batch mode; empty without gdb)."""
    gdb = shutil.which("gdb")
    if gdb is None or not pids:
        return ""
    out = []
    for name, pid in sorted(pids.items()):
        try:
            r = subprocess.run([gdb, "-p", str(pid), "-batch", "-nx", "-ex", "thread apply all bt"],
                               capture_output=True, text=True, timeout=timeout, check=False)
            out.append(f"----- native stacks of {name} (pid {pid}) -----\n{r.stdout}{r.stderr[-2000:]}")
        except (subprocess.TimeoutExpired, OSError) as err:
            out.append(f"----- native stacks of {name} (pid {pid}): gdb failed: {err!r}")
    return "\n".join(out)


def unclean_stop_lines(text: str) -> list[str]:
    """Lines of a launch's output that say a stop was not clean: tracebacks, "process has
    died", KeyboardInterrupt, an abort."""
    bad = re.compile(r"Traceback|process has died|KeyboardInterrupt|terminate called|Aborted|"
                     r"Segmentation fault|RuntimeError")
    return [ln for ln in text.splitlines() if bad.search(ln)]


def launch_ports_file(text: str) -> Path:
    """The ports file a fake-hardware launch gave its fleet (the fleet logs it): in a temporary
    directory of that launch alone, never the old shared default (bug 14.2)."""
    m = re.search(r"gateway ports from (\S+)", text)
    assert m, text[-3000:]
    path = Path(m.group(1))
    assert path.parent.name.startswith("rhomorph_launch_") and "rhomorph_fake_ports" not in str(path), path
    return path


def assert_clean_stop(launch: Launch, whole_group: bool, nodes: int) -> None:
    """Ctrl-C (SIGINT to the group, as a terminal delivers it, or to the launch alone): exit 0,
    no traceback / "process has died", every one of `nodes` finished cleanly (bug 14.1), and
    the stop is not a lost link nor logged through a dead rosout (bug 14.6)."""
    rc = launch.interrupt(whole_group=whole_group)
    text = launch.text()
    stacks = interesting_frames(launch.native_stacks)
    assert rc == 0, text[-4000:] + stacks
    assert unclean_stop_lines(text) == [], "\n".join(unclean_stop_lines(text)) + text[-3000:] + stacks
    assert len(re.findall(r"process started with pid", text)) == nodes, text[-4000:]
    assert len(re.findall(r"process has finished cleanly", text)) == nodes, text[-4000:]
    stop = text[text.index("sending signal 'SIGINT'"):] if "sending signal 'SIGINT'" in text else text
    assert "link lost" not in stop and "Failed to publish log message to rosout" not in stop, stop[-4000:]


def interesting_frames(stacks: str, limit: int = 12000) -> str:
    """The native stacks without the frames of idle threads' waits that say nothing (the whole
    text goes to the failure message, so keep it short): each thread's first 14 frames."""
    if not stacks:
        return ""
    out: list[str] = []
    depth = 0
    for line in stacks.splitlines():
        if line.startswith(("Thread ", "-----")):
            depth = 0
            out.append(line)
        elif line.startswith("#"):
            depth += 1
            if depth <= 14:
                out.append(line[:220])
    return "\n" + "\n".join(out)[-limit:]


def launch_until_up(log_dir: Path, launch_file: str, args: dict[str, Any],
                    timeout: float = 60.0, name: str = "launch") -> Launch:
    """Start a launch of the fleet graph and wait until every gateway connected and the
    planner is ready (read from the nodes' own log lines)."""
    launch = Launch(log_dir, "rhomorph_bringup", launch_file, args, name=name)
    try:
        launch.wait_log(r"planner ready", timeout)
        launch.wait_log(r"gateway \S+: connected", timeout)
    except BaseException:
        launch.kill()
        raise
    return launch


def wait_quiet(seconds: float) -> None:
    """A pause that is not a timing assertion (lets late output arrive before reading logs)."""
    time.sleep(seconds)
