"""Interoperation: the real `fleet` driver talks to the gateway FIRMWARE (a host build of the
same C core, firmware/host/gateway_host, on a pty named in the fleet file), whose radio reaches
the MODULE FIRMWARE cores (ctypes, firmware/host/radio_bridge.py) on the simulator's physics.
Two independent implementations of docs/protocol.md (the Python link, the C gateway and
module) against each other: connect (HELLO), telemetry at the requested rate, a servo command
closing the θ loop, magnets, radio silence (failsafe), and the paper's 3-module
reconfiguration with the planner confirming latches from FK (there is no ground truth);
SERVO_HOLD, too."""
from __future__ import annotations

import json
import math
import sys
import threading
import time
from collections import defaultdict
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest
import yaml

from ros_testing import WORKSPACE, ProcessGroup, RosTestNode, executable, wait_for, wait_subscribed
from test_e2e_support import CONFIG_DIR, Probe, cells, connections, start_planner

sys.path.insert(0, str(WORKSPACE / "firmware" / "host"))
import radio_bridge  # noqa: E402
import rmcore  # noqa: E402

D = math.radians


class FirmwareRig:
    """radio bridge (in this process) + gateway_host (a process) + a fleet file naming its pty."""

    def __init__(self, processes: ProcessGroup, tmp: Path, fleet: Path) -> None:
        rmcore.build_host()
        self.bridge = radio_bridge.RadioBridge(radio_bridge.sims_from_fleet(fleet)).start()
        doc = yaml.safe_load(fleet.read_text())
        ids = sorted(int(m["id"]) for m in doc["modules"])
        ports = tmp / "gw_ports.json"
        self.gateway = processes.start("gateway_host", [
            str(rmcore.GATEWAY_HOST), "--modules", ",".join(map(str, ids)),
            "--radio", f"127.0.0.1:{self.bridge.port}", "--ports-file", str(ports), "--name", "gw0"])
        wait_for(ports.exists, 20.0, what="the gateway's pty")
        pty = json.loads(ports.read_text())["gw0"]
        doc["gateways"] = [{"name": "gw0", "port": pty, "baud": 1000000, "modules": ids}]
        self.fleet = tmp / "fleet_firmware.yaml"
        self.fleet.write_text(yaml.safe_dump(doc, sort_keys=False))

    def sim(self, m: int) -> Any:
        return self.bridge.modules[m].sim

    def fw(self, m: int) -> rmcore.Module:
        return self.bridge.modules[m].fw

    def close(self) -> None:
        self.bridge.close()


@pytest.fixture
def rig_factory(processes: ProcessGroup, tmp_path: Path) -> Iterator[Any]:
    rigs: list[FirmwareRig] = []

    def make(fleet: Path) -> FirmwareRig:
        rigs.append(FirmwareRig(processes, tmp_path, fleet))
        return rigs[-1]
    yield make
    processes.stop_all()
    for r in rigs:
        r.close()


def test_fleet_driver_over_the_firmware_gateway(rig_factory: Any, processes: ProcessGroup,
                                                ros_node: RosTestNode) -> None:
    from rhomorph_msgs.msg import MagnetCommand, ModuleTelemetry, ServoCommand
    from sensor_msgs.msg import JointState

    rig = rig_factory(CONFIG_DIR / "three_module.yaml")
    processes.start("fleet", [executable("rhomorph_driver", "fleet"), "--ros-args",
                              "-p", f"fleet_file:={rig.fleet}", "-p", "telemetry_period_ms:=40"])
    lock = threading.Lock()
    tel: dict[int, list[Any]] = defaultdict(list)
    theta: dict[int, float] = {}
    node = ros_node.node
    for m in (1, 2, 3):
        node.create_subscription(ModuleTelemetry, f"/rhomorph/module_{m}/telemetry",
                                 lambda msg, m=m: (lock.acquire(), tel[m].append(msg), lock.release()), 50)
        node.create_subscription(JointState, f"/rhomorph/module_{m}/joint_states",
                                 lambda msg, m=m: theta.__setitem__(m, msg.position[0]), 10)
    servo = node.create_publisher(ServoCommand, "/rhomorph/module_2/servo_command", 10)
    magnet = node.create_publisher(MagnetCommand, "/rhomorph/module_3/magnet_command", 10)

    def last(m: int) -> Any:
        with lock:
            return tel[m][-1] if tel[m] else None

    # connect: HELLO from the firmware, then telemetry of every module
    wait_for(lambda: all(last(m) is not None for m in (1, 2, 3)), 30.0, what="telemetry of modules 1-3")
    wait_subscribed([servo, magnet])
    assert "firmware RMGW1.1" in processes.log_text("fleet")
    assert "reset, HELLO sent" in processes.log_text("gateway_host")
    # the sequence numbers come from the module firmware; the θ from its AS5600 counts
    t1 = last(1)
    assert t1.sequence > 0 and abs(t1.theta - D(90)) < D(1.0) and list(t1.magnets) == [1, 1, 1, 1]
    # telemetry at the requested rate: 40 ms -> 25 polls/s per module, never more
    wait_for(lambda: rig.bridge.polls_per_s(1, 2.0) > 10, 10.0, what="polling at the fleet's rate")
    time.sleep(2.0)  # the windows below start after the fleet's TELEMETRY_RATE took effect
    # On a loaded machine the host-built gateway is starved now and then, so a single 2 s window
    # can fall short: every window must stay at or below the rate, and each module must reach it.
    reached: set[int] = set()
    t_end = time.monotonic() + 20.0
    while reached != {1, 2, 3} and time.monotonic() < t_end:
        for m in (1, 2, 3):
            rate = rig.bridge.polls_per_s(m, 2.0)
            assert rate <= 26.0, (m, rate)
            if rate >= 20.0:
                reached.add(m)
        time.sleep(0.5)
    assert reached == {1, 2, 3}, f"modules polled at ≥ 20/s within 20 s: {sorted(reached)}"
    # a servo command: the driver closes the θ loop on the firmware's telemetry
    servo.publish(ServoCommand(mode=ServoCommand.MODE_TARGET, target_theta=D(105.0), max_speed=0.0))
    wait_for(lambda: abs(theta.get(2, 0.0) - D(105.0)) < D(0.5) and last(2).target_reached, 30.0,
             what="module 2 at 105°")
    assert abs(rig.sim(2).theta - D(105.0)) < D(1.0), math.degrees(rig.sim(2).theta)
    assert rig.fw(2).applied >= 1 and rig.fw(2).duplicates == 0
    assert abs(rig.sim(1).theta - D(90.0)) < D(0.5)             # nobody else moved
    # SERVO_HOLD ("stop where you are") through the driver, the C gateway and the C module
    applied = rig.fw(2).applied
    servo.publish(ServoCommand(mode=ServoCommand.MODE_TARGET, target_theta=D(130.0), max_speed=0.3))
    wait_for(lambda: rig.sim(2).theta > D(110.0), 30.0, what="module 2 moving towards 130°")
    servo.publish(ServoCommand(mode=ServoCommand.MODE_HOLD))
    wait_for(lambda: rig.fw(2).applied >= applied + 2 and rig.sim(2).servo_vel == 0.0, 10.0,
             what="module 2 holding")
    stopped = rig.sim(2).theta
    assert abs(rig.fw(2).servo_target - rig.sim(2).servo) < 200 and stopped < D(128.0)
    time.sleep(0.5)
    assert abs(rig.sim(2).theta - stopped) < D(0.2), "a held module does not move"
    # magnets: RELEASE energises P1's coil on module 3, HOLD switches it off again
    magnet.publish(MagnetCommand(edges=[0, 2, 0, 0]))
    wait_for(lambda: list(last(3).magnets) == [1, 0, 1, 1], 10.0, what="P1 of module 3 released")
    assert rig.fw(3).coils == 0b0010 and rig.sim(3).magnets == [True, False, True, True]
    magnet.publish(MagnetCommand(edges=[0, 1, 0, 0]))
    wait_for(lambda: list(last(3).magnets) == [1, 1, 1, 1], 10.0, what="P1 of module 3 holding")
    assert rig.fw(3).coils == 0
    # radio silence: module 3's firmware holds and lets every magnet hold; back online it
    # reports the fault and nothing has moved
    magnet.publish(MagnetCommand(edges=[2, 0, 0, 0]))
    wait_for(lambda: rig.fw(3).coils == 0b0001, 10.0, what="P0 of module 3 released")
    servo3 = node.create_publisher(ServoCommand, "/rhomorph/module_3/servo_command", 10)
    wait_subscribed([servo3])
    servo3.publish(ServoCommand(mode=ServoCommand.MODE_TARGET, target_theta=D(130.0), max_speed=0.3))
    wait_for(lambda: rig.sim(3).theta > D(92.0), 20.0, what="module 3 moving")
    rig.bridge.modules[3].online = False
    wait_for(lambda: rig.fw(3).failsafe, 5.0, what="the module 3 firmware's failsafe")
    held = rig.fw(3).servo_target
    assert rig.fw(3).coils == 0 and rig.sim(3).magnets == [True] * 4
    wait_for(lambda: last(3).fault_flags & ModuleTelemetry.FAULT_STALE, 5.0, what="module 3 stale")
    theta_held = rig.sim(3).theta
    time.sleep(0.5)
    assert rig.fw(3).servo_target == held and rig.fw(3).coils == 0
    assert abs(rig.sim(3).theta - theta_held) < D(0.3) and theta_held < D(129.0)
    rig.bridge.modules[3].online = True
    wait_for(lambda: last(3).fault_flags & ModuleTelemetry.FAULT_RADIO and not last(3).fault_flags
             & ModuleTelemetry.FAULT_STALE, 10.0, what="module 3 back, reporting its radio fault")
    assert rig.fw(3).applied >= 3 and rig.fw(2).last_command_seq > 0


@pytest.mark.slow
def test_three_module_reconfiguration_through_the_firmware(rig_factory: Any, processes: ProcessGroup,
                                                           ros_node: RosTestNode, tmp_path: Path) -> None:
    rig = rig_factory(CONFIG_DIR / "three_module.yaml")
    processes.start("fleet", [executable("rhomorph_driver", "fleet"), "--ros-args",
                              "-p", f"fleet_file:={rig.fleet}"])
    start_planner(processes, rig.fleet, tmp_path / "state.yaml", latch_source="fk")
    probe = Probe(ros_node, [1, 2, 3])
    probe.wait_server(60.0)
    wait_for(lambda: len(probe.theta) == 3, 30.0, what="θ of every module")
    # the planner accepts a goal before its telemetry subscriptions matched (readiness is
    # issue 17): wait until the graph shows them, and for telemetry flowing after that
    wait_for(lambda: all(ros_node.node.count_subscribers(f"/rhomorph/module_{m}/telemetry") >= 1
                         for m in (1, 2, 3)), 30.0, what="the planner's telemetry subscriptions")
    probe.wait_live([1, 2, 3], count=25)
    doc = yaml.safe_load((CONFIG_DIR / "three_module_pairs.yaml").read_text())
    result = probe.run([(q["connect"], q["disconnect"]) for q in doc["pairs"]], timeout=120.0)
    assert result.success, result.error_msg
    assert connections(result.final_configuration) == {(1, 1, 2, 2), (2, 1, 3, 0)}
    assert cells(result.final_configuration) == {1: ((0, 0), 0), 2: ((1, 0), 1), 3: ((1, 1), 0)}
    assert probe.releases() == [(3, 3)]
    # the modules' firmware did it: the morph reached 120° and came back to 90°
    for m in (1, 2, 3):
        assert abs(rig.sim(m).theta - D(90.0)) < D(1.5), (m, math.degrees(rig.sim(m).theta))
        assert rig.fw(m).applied >= 2
    assert rig.fw(3).coils == 0, "M3's P3 holds again after the pivot"
