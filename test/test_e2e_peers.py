"""End to end, bug 14.2: no process ever talks to a device it was not given.

`fake_fleet.launch.py` wrote a shared default ports file (/tmp/rhomorph_fake_ports.json): a
fleet read another fake hardware's pty from it (another ROS domain) and commanded its modules;
once, under load, a fleet opened another session's reused /dev/pts/N. Now every launch has its
own ports file and session token, and the drivers prove the gateway from its HELLO (gateway
id, session, modules) before any command. Here two fake hardwares run at once in two ROS
domains, and a fleet is given the wrong one's ports (its ports file; a stale ports file whose
pty path now belongs to the other): it refuses with a clear ERROR and the wrong fake hardware
receives no command at all.

The wrong fake hardware runs on this session's domain, so the test reads its own counters
(/rhomorph/fake_hardware/status); the misdirected fleet and its own fake hardware run on a
second private domain.
"""
from __future__ import annotations

import fcntl
import json
import os
import random
import re
import signal
import threading
import time
from collections.abc import Iterator
from pathlib import Path
from typing import IO, TYPE_CHECKING

import pytest

from rhomorph_bringup import graph
from rhomorph_bringup.supervisor import ros_args
from ros_testing import ProcessGroup, RosTestNode, executable, wait_for
from test_e2e_support import CONFIG_DIR, start_node

if TYPE_CHECKING:
    from diagnostic_msgs.msg import DiagnosticArray

THREE = CONFIG_DIR / "three_module.yaml"
SESSION_A, SESSION_B = 0x0A0A0A0A, 0x0B0B0B0B


@pytest.fixture
def other_domain() -> Iterator[str]:
    """A second ROS domain, claimed with the same flock files as the session's (conftest.py)."""
    ids = [d for d in range(1, 102) if str(d) != os.environ.get("ROS_DOMAIN_ID")]
    random.SystemRandom().shuffle(ids)
    held: IO[str] | None = None
    for d in ids:
        f = open(f"/tmp/rhomorph-ros-domain-{d}.lock", "w")  # noqa: SIM115 - held for the test
        try:
            fcntl.flock(f, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            f.close()
            continue
        held = f
        try:
            yield str(d)
        finally:
            held.close()
        return
    pytest.fail("no free ROS_DOMAIN_ID for the second graph")


class HardwareStatus:
    """The counters of the fake hardware on this session's domain (its gateway gw0)."""

    def __init__(self, node: RosTestNode) -> None:
        from diagnostic_msgs.msg import DiagnosticArray
        from rhomorph_common import topics

        self._lock = threading.Lock()
        self.samples: list[dict[str, str]] = []
        node.node.create_subscription(DiagnosticArray, topics.FAKE_HARDWARE_STATUS, self._on, 10)

    def _on(self, msg: DiagnosticArray) -> None:
        for s in msg.status:
            if s.name == "fake_hardware: gateway gw0":
                with self._lock:
                    self.samples.append({kv.key: kv.value for kv in s.values})

    def since(self, n: int) -> list[dict[str, str]]:
        with self._lock:
            return list(self.samples[n:])

    def count(self) -> int:
        with self._lock:
            return len(self.samples)


def _commands(sample: dict[str, str]) -> int:
    """Every command the gateway got: SERVO_TARGET / SERVO_HOLD / MAGNET and TELEMETRY_RATE."""
    return int(sample["commands_received"]) + int(sample["rate_commands_received"])


def _refusals(processes: ProcessGroup, name: str, port: str = "") -> list[str]:
    """The fleet's refusal lines; with `port`, only those of that port (on a shared machine a
    freed pty can be reused by another session's process at once, and refused too)."""
    return [ln for ln in processes.log_text(name).splitlines()
            if "refusing the peer" in ln and (not port or f" on {port}:" in ln)]


def _connects(processes: ProcessGroup, name: str) -> int:
    return processes.log_text(name).count("connected on")


def _assert_untouched_while_refused(status: HardwareStatus, processes: ProcessGroup, fleet: str,
                                    port: str, connects_before: int = 0) -> None:
    """The fleet opened `port` and refused it, retrying with backoff; over the next 3 s of
    retries the fake hardware there never received a command."""
    wait_for(lambda: _refusals(processes, fleet, port), 60.0, what=f"{fleet} refusing the wrong gateway")
    line = _refusals(processes, fleet, port)[0]
    assert "[ERROR]" in line and port in line, line
    assert f"session {SESSION_B:#010x}, not the expected gateway id 'gw0', session {SESSION_A:#010x}" in line
    assert "no command written" in line
    n = status.count()
    t0 = time.monotonic()
    wait_for(lambda: time.monotonic() - t0 > 3.0 and len(status.since(n)) >= 5, 60.0,
             what="3 s of the wrong fake hardware's counters")
    samples = status.since(0)
    assert samples and all(_commands(s) == 0 for s in samples), samples[-1]
    # it was opened (a HELLO was sent for each retry), so the refusal is what kept it untouched
    assert _connects(processes, fleet) == connects_before
    assert len(_refusals(processes, fleet, port)) == 1, "logged once, not at every retry"


@pytest.mark.slow
def test_a_fleet_given_another_domains_ports_file_refuses_its_gateway_and_commands_nothing(
        processes: ProcessGroup, ros_node: RosTestNode, tmp_path: Path, other_domain: str) -> None:
    """The bug as it happened: two fake-hardware graphs at once, a fleet reading the other
    one's ports file (the shared default did exactly that)."""
    status = HardwareStatus(ros_node)
    ports_a, ports_b = tmp_path / "ports_a.json", tmp_path / "ports_b.json"
    # B: this session's domain; A: the second domain (its own fake hardware and the fleet)
    start_node(processes, graph.FAKE_HARDWARE, THREE, "fake_hardware_b", ports_b, session=SESSION_B)
    start_node(processes, graph.FAKE_HARDWARE, THREE, "fake_hardware_a", ports_a, session=SESSION_A)
    processes_env = {"ROS_DOMAIN_ID": other_domain}
    wait_for(lambda: ports_a.exists() and ports_b.exists(), 30.0, what="both ports files")
    wait_for(lambda: status.count() > 0, 30.0, what="the counters of fake hardware B")
    params = graph.parameters(graph.FLEET, THREE, True, ports_b, "", {}, SESSION_A)
    processes.start("fleet_a", [executable("rhomorph_driver", "fleet")] + ros_args(params), env=processes_env)
    port_b = json.loads(ports_b.read_text())["gw0"]
    _assert_untouched_while_refused(status, processes, "fleet_a", port_b)
    # the control: a fleet that does hold B's token is B's own, connects, and B counts its
    # commands (the zero above is a live counter, not a silent one)
    processes.stop("fleet_a")
    params = graph.parameters(graph.FLEET, THREE, True, ports_b, "", {}, SESSION_B)
    processes.start("fleet_b", [executable("rhomorph_driver", "fleet")] + ros_args(params), env=processes_env)
    wait_for(lambda: any(_commands(x) > 0 for x in status.since(0)), 60.0,
             what="fake hardware B counting the commands of its own fleet")
    assert _connects(processes, "fleet_b") == 1 and not _refusals(processes, "fleet_b")


@pytest.mark.slow
def test_a_stale_ports_file_naming_a_reused_pty_reaches_no_other_session(
        processes: ProcessGroup, ros_node: RosTestNode, tmp_path: Path, other_domain: str) -> None:
    """Fleet A runs on its fake hardware; that fake hardware dies by SIGKILL (no cleanup: its
    ports file stays), and its pty path is then another session's (as /dev/pts/N is reused):
    fleet A re-resolves the stale file on reconnect, finds B behind the path and refuses it."""
    status = HardwareStatus(ros_node)
    ports_a = tmp_path / "ports_a.json"
    env = {"ROS_DOMAIN_ID": other_domain}
    hw_a = processes.start("fake_hardware_a", [executable("rhomorph_driver", "fake_hardware")] + ros_args(
        graph.parameters(graph.FAKE_HARDWARE, THREE, True, ports_a, "", {}, SESSION_A)), env=env)
    wait_for(ports_a.exists, 30.0, what="fake hardware A's ports file")
    processes.start("fleet_a", [executable("rhomorph_driver", "fleet")] + ros_args(
        graph.parameters(graph.FLEET, THREE, True, ports_a, "", {}, SESSION_A)), env=env)
    wait_for(lambda: "connected on" in processes.log_text("fleet_a"), 60.0, what="fleet A on its own gateway")
    os.killpg(hw_a.pid, signal.SIGKILL)
    hw_a.wait(timeout=10)
    assert ports_a.exists(), "SIGKILL leaves the ports file behind (the case under test)"
    ports_b = tmp_path / "ports_b.json"
    start_node(processes, graph.FAKE_HARDWARE, THREE, "fake_hardware_b", ports_b, session=SESSION_B)
    wait_for(ports_b.exists, 30.0, what="fake hardware B's ports file")
    wait_for(lambda: status.count() > 0, 30.0, what="the counters of fake hardware B")
    port_b = json.loads(ports_b.read_text())["gw0"]
    ports_a.write_text(json.dumps({"gw0": port_b}))  # A's stale path now leads to B
    _assert_untouched_while_refused(status, processes, "fleet_a", port_b, connects_before=1)
    assert re.search(r"link lost", processes.log_text("fleet_a"))  # it did lose its own first
