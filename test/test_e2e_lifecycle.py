"""End to end: the drivers are lifecycle nodes (rhomorph_driver/lifecycle.py).

A `driver` started with autostart:=false waits unconfigured; configure opens its port (the
fake gateway sees the port open) without publishing; activate starts telemetry; deactivate
stops it and refuses commands; activate resumes; cleanup closes the port. A port that cannot
be opened fails configure with the reason. The `fleet` (autostart, as every launch starts it)
is driven through `ros2 lifecycle` where the ros2 tools are built.
"""
from __future__ import annotations

import math
import threading
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest

from ros_testing import ProcessGroup, RosTestNode, executable, free_tcp_port, wait_for, wait_subscribed

DATA = Path(__file__).resolve().parent.parent / "src" / "rhomorph_driver" / "test" / "data"
L_FLEET = DATA / "l_three.yaml"


class Lifecycle:
    """The lifecycle services of one node, and the test node's view of the modules' telemetry."""

    def __init__(self, ros: RosTestNode, node_name: str, modules: tuple[int, ...]) -> None:
        from diagnostic_msgs.msg import DiagnosticArray
        from lifecycle_msgs.srv import ChangeState, GetState

        from rhomorph_msgs.msg import ModuleTelemetry, ServoCommand

        self.ros = ros
        self._lock = threading.Lock()
        self.tel: dict[int, int] = dict.fromkeys(modules, 0)
        self.sim: dict[str, dict[str, str]] = {}
        n = ros.node
        for m in modules:
            n.create_subscription(ModuleTelemetry, f"/rhomorph/module_{m}/telemetry",
                                  lambda msg, m=m: self._count(m), 50)
        n.create_subscription(DiagnosticArray, "/rhomorph/fake_hardware/status", self._on_sim, 10)
        self.servo = {m: n.create_publisher(ServoCommand, f"/rhomorph/module_{m}/servo_command", 10)
                      for m in modules}
        self._change = n.create_client(ChangeState, f"{node_name}/change_state")
        self._get = n.create_client(GetState, f"{node_name}/get_state")

    def _count(self, m: int) -> None:
        with self._lock:
            self.tel[m] += 1

    def _on_sim(self, msg: Any) -> None:
        with self._lock:
            for st in msg.status:
                self.sim[st.name] = {kv.key: kv.value for kv in st.values}

    def count(self, m: int) -> int:
        with self._lock:
            return self.tel[m]

    def sim_value(self, name: str, key: str) -> str | None:
        with self._lock:
            return self.sim.get(name, {}).get(key)

    def state(self) -> str:
        from lifecycle_msgs.srv import GetState

        wait_for(self._get.service_is_ready, 30.0, what="the get_state service")
        fut = self._get.call_async(GetState.Request())
        wait_for(fut.done, 10.0, what="get_state reply")
        return str(fut.result().current_state.label)

    def change(self, transition: str, timeout: float = 30.0) -> bool:
        from lifecycle_msgs.msg import Transition
        from lifecycle_msgs.srv import ChangeState

        wait_for(self._change.service_is_ready, 30.0, what="the change_state service")
        fut = self._change.call_async(ChangeState.Request(transition=Transition(label=transition)))
        wait_for(fut.done, timeout, what=f"{transition} reply")
        return bool(fut.result().success)

    def quiet(self, m: int, seconds: float) -> bool:
        """No telemetry of module m during `seconds` (after what was in flight arrived)."""
        time.sleep(0.3)
        n0 = self.count(m)
        time.sleep(seconds)
        return self.count(m) == n0

    def flowing(self, m: int, more: int = 10, timeout: float = 20.0) -> None:
        n0 = self.count(m)
        wait_for(lambda: self.count(m) >= n0 + more, timeout, what=f"{more} new telemetry messages of module {m}")


def _fake_hardware_tcp(processes: ProcessGroup, tmp: Path, port: int) -> None:
    ports = tmp / "ports.json"
    processes.start("fake_hardware", [executable("rhomorph_driver", "fake_hardware"), "--ros-args",
                                      "-p", f"fleet_file:={L_FLEET}", "-p", f"ports_file:={ports}",
                                      "-p", "transport:=tcp", "-p", f"tcp_port:={port}", "-p", "reset_delay_s:=0.2"])
    wait_for(ports.exists, 20.0, what="the ports file of fake_hardware")


@pytest.fixture
def managed_driver(processes: ProcessGroup, ros_node: RosTestNode, tmp_path: Path) -> Iterator[Lifecycle]:
    port = free_tcp_port()
    lc = Lifecycle(ros_node, "/rhomorph/module_2/driver", (2,))
    _fake_hardware_tcp(processes, tmp_path, port)
    processes.start("driver", [executable("rhomorph_driver", "driver"), "--ros-args", "-p", "module_id:=2",
                               "-p", f"port:=socket://127.0.0.1:{port}", "-p", "gateway_id:=gw0", "-p", "zero_offset_count:=1000",
                               "-p", "direction:=-1", "-p", "autostart:=false", "-p", "connect_timeout_s:=20.0"])
    yield lc


def test_driver_transitions_open_publish_stop_resume_and_close(managed_driver: Lifecycle,
                                                                processes: ProcessGroup) -> None:
    from rhomorph_msgs.msg import ServoCommand

    lc = managed_driver
    gw = "fake_hardware: gateway gw0"
    assert lc.state() == "unconfigured"
    wait_for(lambda: lc.sim_value(gw, "open") is not None, 20.0, what="the fake gateway's status")
    assert lc.sim_value(gw, "open") == "False"  # nothing opened the port yet
    assert lc.quiet(2, 1.0) and lc.count(2) == 0

    # configure opens the port (and waits for the HELLO: connect_timeout_s), publishes nothing
    assert lc.change("configure")
    assert lc.state() == "inactive"
    wait_for(lambda: lc.sim_value(gw, "open") == "True", 10.0, what="the fake gateway's port open")
    assert lc.quiet(2, 1.0) and lc.count(2) == 0

    # activate: telemetry, and commands move the module
    assert lc.change("activate")
    assert lc.state() == "active"
    lc.flowing(2)
    wait_subscribed([lc.servo[2]])
    lc.servo[2].publish(ServoCommand(target_theta=math.radians(100.0)))
    wait_for(lambda: float(lc.sim_value("fake_hardware: module 2", "theta") or "nan") > math.radians(99.0),
             30.0, what="module 2 moving to 100°")

    # deactivate: no telemetry, commands refused (the module does not move)
    assert lc.change("deactivate")
    assert lc.state() == "inactive"
    assert lc.quiet(2, 1.5), "telemetry went on after deactivate"
    applied = lc.sim_value("fake_hardware: module 2", "commands_applied")
    lc.servo[2].publish(ServoCommand(target_theta=math.radians(70.0)))
    wait_for(lambda: "driver inactive" in processes.log_text("driver"), 10.0, what="the refusal in the log")
    time.sleep(1.0)  # two status periods of the fake hardware
    assert lc.sim_value("fake_hardware: module 2", "commands_applied") == applied
    assert float(lc.sim_value("fake_hardware: module 2", "theta") or "nan") > math.radians(95.0)

    # activate again: telemetry resumes
    assert lc.change("activate")
    lc.flowing(2)

    # deactivate + cleanup close the port; the node stays, unconfigured
    assert lc.change("deactivate") and lc.change("cleanup")
    assert lc.state() == "unconfigured"
    wait_for(lambda: lc.sim_value(gw, "open") == "False", 10.0, what="the fake gateway's port closed")
    assert lc.quiet(2, 1.0)
    log = processes.log_text("driver")
    assert "Traceback" not in log, log[-3000:]


def test_configure_fails_with_the_reason_when_the_port_cannot_be_opened(
        processes: ProcessGroup, ros_node: RosTestNode, tmp_path: Path) -> None:
    port = str(tmp_path / "ttyNOPE0")
    lc = Lifecycle(ros_node, "/rhomorph/module_4/driver", (4,))
    processes.start("driver", [executable("rhomorph_driver", "driver"), "--ros-args", "-p", "module_id:=4",
                               "-p", f"port:={port}", "-p", "gateway_id:=gw0", "-p", "autostart:=false",
                               "-p", "connect_timeout_s:=1.5"])
    assert lc.state() == "unconfigured"
    assert not lc.change("configure")
    assert lc.state() == "unconfigured"  # nothing half-open left behind: configure can be tried again
    log = processes.log_text("driver")
    failed = [ln for ln in log.splitlines() if "configure failed" in ln]
    assert failed and "cannot open" in failed[0] and port in failed[0] and "[ERROR]" in failed[0], log[-3000:]
    assert not lc.change("activate")  # not a transition of an unconfigured node
    # with autostart (the default) the same failure ends the process with the reason
    fast = processes.start("driver_autostart", [executable("rhomorph_driver", "driver"), "--ros-args",
                                                "-p", "module_id:=5", "-p", f"port:={port}", "-p", "gateway_id:=gw0",
                                                "-p", "connect_timeout_s:=1.5"])
    assert fast.wait(timeout=60) == 1
    log = processes.log_text("driver_autostart")
    assert "not connected within 1.5 s" in log and "cannot open" in log and port in log, log[-3000:]


def test_fleet_deactivate_and_activate_through_ros2_lifecycle(ros2_tools: Any, processes: ProcessGroup,
                                                              ros_node: RosTestNode, tmp_path: Path) -> None:
    """The launch's fleet starts active by itself (autostart); `ros2 lifecycle set` stops and
    resumes every module's telemetry."""
    from ros2_cli import ros2

    lc = Lifecycle(ros_node, "/rhomorph/fleet", (1, 2, 3))
    ports = tmp_path / "ports.json"
    processes.start("fake_hardware", [executable("rhomorph_driver", "fake_hardware"), "--ros-args",
                                      "-p", f"fleet_file:={L_FLEET}", "-p", f"ports_file:={ports}"])
    wait_for(ports.exists, 20.0, what="the ports file of fake_hardware")
    processes.start("fleet", [executable("rhomorph_driver", "fleet"), "--ros-args",
                              "-p", f"fleet_file:={L_FLEET}", "-p", f"ports_file:={ports}"])
    for m in (1, 2, 3):
        lc.flowing(m, more=5, timeout=30.0)
    assert "active [3]" in ros2(["lifecycle", "get", "/rhomorph/fleet"]).stdout
    assert "Transitioning successful" in ros2(["lifecycle", "set", "/rhomorph/fleet", "deactivate"]).stdout
    assert "inactive [2]" in ros2(["lifecycle", "get", "/rhomorph/fleet"]).stdout
    assert all(lc.quiet(m, 1.0) for m in (1, 2, 3))
    assert "Transitioning successful" in ros2(["lifecycle", "set", "/rhomorph/fleet", "activate"]).stdout
    for m in (1, 2, 3):
        lc.flowing(m, more=5)
    # cleanup destroys the driver nodes with the links; configure makes them again
    assert "Transitioning successful" in ros2(["lifecycle", "set", "/rhomorph/fleet", "deactivate"]).stdout
    assert "Transitioning successful" in ros2(["lifecycle", "set", "/rhomorph/fleet", "cleanup"]).stdout
    assert "Transitioning successful" in ros2(["lifecycle", "set", "/rhomorph/fleet", "configure"]).stdout
    assert "Transitioning successful" in ros2(["lifecycle", "set", "/rhomorph/fleet", "activate"]).stdout
    for m in (1, 2, 3):
        lc.flowing(m, more=5, timeout=30.0)
    log = processes.log_text("fleet")
    assert "Traceback" not in log, log[-3000:]
