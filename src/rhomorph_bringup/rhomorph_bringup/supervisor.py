"""Process supervisor of the fleet graph on fake hardware (no rclpy).

Starts fake_hardware, the fleet drivers, the kinematics node and the planner as separate
processes from one fleet file, each in its own process group with its own log; if one
dies the others are stopped; stop() sends SIGINT in reverse start order, then SIGKILL
after a deadline. Executables are found where `ros2 run` looks (<prefix>/lib/<pkg>/<name>).
"""
from __future__ import annotations

import functools
import json
import os
import signal
import subprocess
import sys
import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import IO, Any


def _die_with_parent(parent_pid: int) -> None:  # pragma: no cover - runs in the child before exec
    """Ask Linux to SIGTERM this child when the supervisor dies, even by SIGKILL.

    Each child runs in its own session (so a Ctrl-C reaches the supervisor, which stops them
    in order); without this, a supervisor killed outright would orphan them, and an orphaned
    planner or fake hardware keeps answering on the same ROS domain.
    """
    try:
        import ctypes

        libc = ctypes.CDLL(None, use_errno=True)
        pr_set_pdeathsig = 1
        libc.prctl(pr_set_pdeathsig, signal.SIGTERM, 0, 0, 0)
    except (OSError, AttributeError):
        return  # not Linux: the orderly stop() still applies
    if os.getppid() != parent_pid:  # the supervisor died between fork and prctl
        os._exit(1)


class SupervisorError(RuntimeError):
    """A process could not be started, died, or the graph did not come up in time."""


_domain_lock: IO[str] | None = None


def claim_private_domain() -> int:
    """Set ROS_DOMAIN_ID to a domain no other session on this machine holds (same flock files
    as the test harness) unless RHOMORPH_KEEP_DOMAIN is set; returns the domain id."""
    global _domain_lock
    import fcntl
    import random

    if os.environ.get("RHOMORPH_KEEP_DOMAIN"):
        return int(os.environ.get("ROS_DOMAIN_ID", "0"))
    ids = list(range(1, 102))
    random.SystemRandom().shuffle(ids)
    for domain in ids:
        f = open(f"/tmp/rhomorph-ros-domain-{domain}.lock", "w")  # noqa: SIM115 - held for life
        try:
            fcntl.flock(f, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            f.close()
            continue
        _domain_lock = f
        os.environ["ROS_DOMAIN_ID"] = str(domain)
        os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
        return domain
    raise SupervisorError("no free ROS_DOMAIN_ID in 1..101 on this machine")


def find_executable(package: str, name: str) -> str:
    """Path of an installed executable <prefix>/lib/<package>/<name>."""
    from ament_index_python.packages import PackageNotFoundError, get_package_prefix

    try:
        prefix = get_package_prefix(package)
    except PackageNotFoundError as err:
        raise SupervisorError(f"package {package} is not installed (source install/setup.bash)") from err
    path = Path(prefix) / "lib" / package / name
    if not path.exists():
        raise SupervisorError(f"{path} does not exist: run `make build`")
    return str(path)


def ros_args(params: Mapping[str, Any]) -> list[str]:
    """['--ros-args', '-p', 'k:=v', ...] for a parameter mapping (lists as YAML)."""
    out = ["--ros-args"]
    for k, v in params.items():
        if isinstance(v, bool):
            text = "true" if v else "false"
        elif isinstance(v, (list, tuple)):
            text = json.dumps(list(v))
        else:
            text = str(v)
        out += ["-p", f"{k}:={text}"]
    return out


@dataclass
class GraphSpec:
    """What to start: the fleet file, a work directory, and per-process parameter overrides."""

    fleet_file: Path
    workdir: Path
    state_file: Path | None = None
    sim_params: dict[str, Any] = field(default_factory=dict)
    fleet_params: dict[str, Any] = field(default_factory=dict)
    planner_params: dict[str, Any] = field(default_factory=dict)
    kinematics: bool = True
    planner: bool = True


@dataclass
class _Proc:
    name: str
    popen: subprocess.Popen[bytes]
    log: IO[bytes] | None


class Supervisor:
    """Start the graph of `spec`, watch it, stop it (always: use as a context manager)."""

    def __init__(self, spec: GraphSpec, echo: bool = False) -> None:
        self.spec = spec
        self.echo = echo
        self.procs: list[_Proc] = []
        self.ports_file = spec.workdir / "ports.json"

    def __enter__(self) -> Supervisor:
        self.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self.stop()

    # ------------------------------------------------------------ start / stop
    def start_process(self, name: str, argv: Sequence[str]) -> subprocess.Popen[bytes]:
        """Start one process in its own group; output to <workdir>/<name>.log (or inherited)."""
        env = dict(os.environ, PYTHONUNBUFFERED="1")
        log = None if self.echo else open(self.spec.workdir / f"{name}.log", "wb")  # noqa: SIM115
        popen = subprocess.Popen(list(argv), stdout=log, stderr=subprocess.STDOUT if log else None,
                                 stdin=subprocess.DEVNULL, env=env, start_new_session=True,
                                 preexec_fn=functools.partial(_die_with_parent, os.getpid()))
        self.procs.append(_Proc(name, popen, log))
        return popen

    def start(self) -> None:
        """Start fake_hardware, wait for its ports file, then drivers, kinematics and planner."""
        s = self.spec
        s.workdir.mkdir(parents=True, exist_ok=True)
        self.ports_file.unlink(missing_ok=True)
        fleet = str(s.fleet_file)
        self.start_process("fake_hardware", [find_executable("rhomorph_driver", "fake_hardware")]
                           + ros_args({"fleet_file": fleet, "ports_file": str(self.ports_file),
                                       **s.sim_params}))
        self._wait(lambda: self.ports_file.exists(), 20.0, "the fake hardware's ports file")
        self.start_process("fleet", [find_executable("rhomorph_driver", "fleet")]
                           + ros_args({"fleet_file": fleet, "ports_file": str(self.ports_file),
                                       **s.fleet_params}))
        if s.kinematics:
            self.start_process("kinematics", [find_executable("rhomorph_kinematics", "kinematics")]
                               + ros_args({"fleet_file": fleet}))
        if s.planner:
            self.start_planner()

    def start_planner(self) -> subprocess.Popen[bytes]:
        """(Re)start the planner process."""
        s = self.spec
        params: dict[str, Any] = {"fleet_file": str(s.fleet_file)}
        if s.state_file is not None:
            params["state_file"] = str(s.state_file)
        params.update(s.planner_params)
        return self.start_process("planner", [find_executable("rhomorph_planner", "planner")]
                                  + ros_args(params))

    def stop_process(self, name: str, timeout: float = 10.0) -> None:
        """SIGINT to one process group, SIGKILL after `timeout` s."""
        for p in [p for p in self.procs if p.name == name]:
            stop_process_group(p.popen, timeout)
            if p.log is not None:
                p.log.close()
            self.procs.remove(p)

    def stop(self, timeout: float = 10.0) -> None:
        """Stop every process, newest first."""
        for p in reversed(list(self.procs)):
            self.stop_process(p.name, timeout)

    # ------------------------------------------------------------ watching
    def dead(self) -> list[tuple[str, int]]:
        """(name, exit code) of every process that has exited."""
        return [(p.name, p.popen.returncode) for p in self.procs if p.popen.poll() is not None]

    def check_alive(self) -> None:
        """Raise SupervisorError naming any process that exited."""
        gone = self.dead()
        if gone:
            raise SupervisorError("process exited: " + ", ".join(f"{n} (code {c})" for n, c in gone)
                                  + f"; logs in {self.spec.workdir}")

    def _wait(self, pred: Any, timeout: float, what: str) -> None:
        deadline = time.monotonic() + timeout
        while not pred():
            self.check_alive()
            if time.monotonic() > deadline:
                raise SupervisorError(f"timed out after {timeout:.0f} s waiting for {what}")
            time.sleep(0.05)

    def log_tail(self, name: str, chars: int = 3000) -> str:
        """The end of one process's log."""
        path = self.spec.workdir / f"{name}.log"
        return path.read_text(errors="replace")[-chars:] if path.exists() else ""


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


def main(argv: list[str] | None = None) -> int:
    """`bringup --fleet F [--state-file S] [--workdir D] [--servo-speed C] [--no-kinematics]`."""
    import argparse

    ap = argparse.ArgumentParser(prog="bringup", description="Bring up the fleet graph on fake "
                                 "hardware (fake_hardware, fleet drivers, kinematics, planner); "
                                 "Ctrl-C stops everything.")
    ap.add_argument("--fleet", required=True, type=Path, help="fleet configuration YAML")
    ap.add_argument("--state-file", type=Path, default=None,
                    help="planner's persisted configuration (resumed if it exists)")
    ap.add_argument("--workdir", type=Path, default=Path("/tmp/rhomorph_bringup"),
                    help="logs and the ports file")
    ap.add_argument("--servo-speed", type=float, default=None,
                    help="fake hardware servo speed limit [counts/s] (13500 ≈ 60°/s of θ)")
    ap.add_argument("--planner-speed", type=float, default=None,
                    help="planner default θ speed [rad/s]")
    ap.add_argument("--no-kinematics", action="store_true", help="do not start the kinematics node")
    ap.add_argument("--echo", action="store_true", help="show the processes' output here")
    args = ap.parse_args(argv)
    spec = GraphSpec(fleet_file=args.fleet.resolve(), workdir=args.workdir,
                     state_file=args.state_file, kinematics=not args.no_kinematics)
    if args.servo_speed is not None:
        spec.sim_params["servo_speed_counts_s"] = float(args.servo_speed)
    if args.planner_speed is not None:
        spec.planner_params["max_speed"] = float(args.planner_speed)
    sup = Supervisor(spec, echo=args.echo)
    stopping = False

    def on_term(signum: int, frame: object) -> None:
        raise KeyboardInterrupt

    signal.signal(signal.SIGTERM, on_term)
    try:
        sup.start()
        print(f"bringup: {', '.join(p.name for p in sup.procs)} running "
              f"(logs in {spec.workdir}); Ctrl-C stops everything", flush=True)
        while True:
            sup.check_alive()
            time.sleep(0.2)
    except KeyboardInterrupt:
        stopping = True
        print("\nbringup: stopping", flush=True)
        return 0
    except SupervisorError as err:
        print(f"bringup: {err}", file=sys.stderr)
        return 1
    finally:
        sup.stop()
        if stopping:
            print("bringup: all processes stopped", flush=True)


if __name__ == "__main__":
    sys.exit(main())
