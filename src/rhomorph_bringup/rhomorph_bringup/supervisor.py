"""Process supervisor of the fleet graph on fake hardware (no rclpy).

Starts the graph of rhomorph_bringup.graph (fake_hardware, the fleet drivers, the kinematics
node and the planner) as separate processes from one fleet file, each in its own process
group with its own log (rhomorph_bringup.processes); if one dies the others are stopped;
stop() sends SIGINT in reverse start order, then SIGKILL after a deadline. Each start has
its own ports file (a fresh directory in the work directory, removed at stop) and its own session token,
so a graph never talks to another graph's fake hardware (issue 14.2).
"""
from __future__ import annotations

import json
import os
import shutil
import signal
import sys
import tempfile
import time
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import IO, Any

from rhomorph_driver.peer import new_session

from . import graph
from .processes import ProcessError, ProcessGroup, find_executable, stop_process_group

# A process could not be started, died, or the graph did not come up in time.
SupervisorError = ProcessError
__all__ = ["GraphSpec", "Supervisor", "SupervisorError", "claim_private_domain", "find_executable",
           "ros_args", "stop_process_group"]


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


class Supervisor:
    """Start the graph of `spec` on fake hardware, watch it, stop it (always: use as a context manager)."""

    def __init__(self, spec: GraphSpec, echo: bool = False) -> None:
        self.spec = spec
        self.echo = echo
        self.group = ProcessGroup(spec.workdir, echo=echo, die_with_parent=True)
        self._ports_dir: Path | None = None
        self.ports_file = Path()  # set by start(): this start's own file
        self.session = new_session()

    def __enter__(self) -> Supervisor:
        self.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self.stop()

    @property
    def names(self) -> list[str]:
        """The running processes, in start order."""
        return self.group.names

    def _overrides(self, node: graph.GraphNode) -> dict[str, Any]:
        s = self.spec
        return {graph.FAKE_HARDWARE: s.sim_params, graph.FLEET: s.fleet_params,
                graph.PLANNER: s.planner_params}.get(node, {})

    def start_node(self, node: graph.GraphNode) -> Any:
        """Start one node of the graph with its parameters."""
        s = self.spec
        params = graph.parameters(node, str(s.fleet_file), True, str(self.ports_file),
                                  str(s.state_file) if s.state_file is not None else "", self._overrides(node),
                                  self.session)
        return self.group.start(node.name, [find_executable(node.package, node.executable)] + ros_args(params))

    def start(self) -> None:
        """Start the graph in its order; the drivers once the fake hardware wrote its ports file."""
        s = self.spec
        s.workdir.mkdir(parents=True, exist_ok=True)
        if self._ports_dir is None:
            self._ports_dir = Path(tempfile.mkdtemp(prefix="ports_", dir=s.workdir))
            self.ports_file = self._ports_dir / "ports.json"
        for node in graph.nodes(use_fake_hardware=True, kinematics=s.kinematics, planner=s.planner):
            self.start_node(node)
            if node is graph.FAKE_HARDWARE:
                self.group.wait(self.ports_file.exists, 20.0, "the fake hardware's ports file")

    def start_planner(self) -> Any:
        """(Re)start the planner process."""
        return self.start_node(graph.PLANNER)

    def stop_process(self, name: str, timeout: float = 10.0) -> None:
        """SIGINT to one process group, SIGKILL after `timeout` s."""
        if name in self.group.names:
            self.group.stop(name, timeout=timeout)

    def stop(self, timeout: float = 10.0) -> None:
        """Stop every process, newest first; remove this start's ports directory."""
        self.group.stop_all(timeout=timeout)
        if self._ports_dir is not None:
            shutil.rmtree(self._ports_dir, ignore_errors=True)
            self._ports_dir = None

    # ------------------------------------------------------------ watching
    def dead(self) -> list[tuple[str, int]]:
        """(name, exit code) of every process that has exited."""
        return self.group.dead()

    def check_alive(self) -> None:
        """Raise SupervisorError naming any process that exited."""
        self.group.check_alive()

    def log_tail(self, name: str, chars: int = 3000) -> str:
        """The end of one process's log."""
        return self.group.log_text(name)[-chars:]


def check_fleet_file(path: Path) -> str:
    """The one-line message the nodes would give for a bad fleet file (file, entry, field),
    '' if it is valid: checked once, up front, before any process starts (they used to die one
    by one with only 'process exited: fake_hardware (code 1)')."""
    from rhomorph_driver.errors import DriverError
    from rhomorph_driver.fleet_config import load_driver_config
    from rhomorph_kinematics.configuration import load_fleet_file
    from rhomorph_kinematics.errors import KinematicsError

    try:
        load_fleet_file(path)  # structure, θ range, cells, overlap from the geometry
        load_driver_config(path)  # gateways, calibration
    except (KinematicsError, DriverError) as err:
        return " ".join(str(err).split())  # one line
    return ""


def main(argv: list[str] | None = None) -> int:
    """`bringup --fleet F [--state-file S] [--workdir D] [--servo-speed C] [--no-kinematics]`."""
    import argparse

    ap = argparse.ArgumentParser(prog="bringup", description="Bring up the fleet graph on fake "
                                 "hardware (fake_hardware, fleet drivers, kinematics, planner); "
                                 "Ctrl-C stops everything.")
    ap.add_argument("--fleet", required=True, type=Path, help="fleet configuration YAML")
    ap.add_argument("--state-file", type=Path, default=None,
                    help="planner's persisted configuration (resumed if it exists)")
    ap.add_argument("--workdir", type=Path, default=None,
                    help="the processes' logs (default: a new temporary directory per run)")
    ap.add_argument("--servo-speed", type=float, default=None,
                    help="fake hardware servo speed limit [counts/s] (13500 ≈ 60°/s of θ)")
    ap.add_argument("--planner-speed", type=float, default=None,
                    help="planner default θ speed [rad/s]")
    ap.add_argument("--no-kinematics", action="store_true", help="do not start the kinematics node")
    ap.add_argument("--echo", action="store_true", help="show the processes' output here")
    args = ap.parse_args(argv)
    problem = check_fleet_file(args.fleet)
    if problem:
        print(f"bringup: {problem}", file=sys.stderr)  # nothing started
        return 2
    workdir = args.workdir or Path(tempfile.mkdtemp(prefix="rhomorph_bringup_"))
    spec = GraphSpec(fleet_file=args.fleet.resolve(), workdir=workdir,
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
        print(f"bringup: {', '.join(sup.names)} running "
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
