"""End to end across processes: fake_hardware <-> pty / TCP <-> fleet / driver executables <-> DDS <-> test.

The θ checks use the simulator's TRUE θ (its status topic), not the driver's own reading.
"""
from __future__ import annotations

import json
import math
import threading
import time
from collections import defaultdict
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest
from builtin_interfaces.msg import Time
from diagnostic_msgs.msg import DiagnosticArray
from rcl_interfaces.msg import Parameter as ParameterMsg
from rcl_interfaces.msg import ParameterType, ParameterValue
from rcl_interfaces.srv import SetParameters

from rhomorph_msgs.msg import FleetConfiguration, MagnetCommand, ModuleTelemetry, ServoCommand
from ros_testing import ProcessGroup, RosTestNode, executable, free_tcp_port, wait_for, wait_subscribed

DATA = Path(__file__).parent / "data"
L_FLEET = DATA / "l_three.yaml"
D = math.radians
HALF_DEG = D(0.5)


class Rig:
    """fake_hardware + fleet processes, and the test node's view of their topics."""

    def __init__(self, processes: ProcessGroup, ros: RosTestNode, tmp: Path, fleet: Path = L_FLEET) -> None:
        self.proc = processes
        self.ros = ros
        self.tmp = tmp
        self.fleet = fleet
        self.ports = tmp / "ports.json"
        self._lock = threading.Lock()
        self.tel: dict[int, list[ModuleTelemetry]] = defaultdict(list)
        self.diag: dict[str, Any] = {}
        self.sim: dict[str, dict[str, str]] = {}
        self.latches: FleetConfiguration | None = None
        self.popen: dict[str, Any] = {}
        node = ros.node
        from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
        latch_qos = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE,
                               durability=DurabilityPolicy.TRANSIENT_LOCAL)
        for m in (1, 2, 3):
            node.create_subscription(ModuleTelemetry, f"/rhomorph/module_{m}/telemetry",
                                     lambda msg, m=m: self._add_tel(m, msg), 50)
        node.create_subscription(DiagnosticArray, "/diagnostics", self._on_diag, 50)
        node.create_subscription(DiagnosticArray, "/rhomorph/fake_hardware/status", self._on_sim, 10)
        node.create_subscription(FleetConfiguration, "/rhomorph/ground_truth_latches", self._on_latch, latch_qos)
        self.servo = {m: node.create_publisher(ServoCommand, f"/rhomorph/module_{m}/servo_command", 10)
                      for m in (1, 2, 3)}
        self.magnet = {m: node.create_publisher(MagnetCommand, f"/rhomorph/module_{m}/magnet_command", 10)
                       for m in (1, 2, 3)}
        self._params = node.create_client(SetParameters, "/rhomorph/fake_hardware/set_parameters")

    # ---------------------------------------------------------------- callbacks
    def _add_tel(self, m: int, msg: ModuleTelemetry) -> None:
        with self._lock:
            self.tel[m].append(msg)

    def _on_diag(self, msg: DiagnosticArray) -> None:
        with self._lock:
            for st in msg.status:
                self.diag[st.name] = (st.level, st.message, {kv.key: kv.value for kv in st.values})

    def _on_sim(self, msg: DiagnosticArray) -> None:
        with self._lock:
            for st in msg.status:
                self.sim[st.name] = {kv.key: kv.value for kv in st.values}

    def _on_latch(self, msg: FleetConfiguration) -> None:
        with self._lock:
            self.latches = msg

    # ---------------------------------------------------------------- processes
    def start(self, sim_args: dict[str, Any] | None = None, fleet: bool = True) -> None:
        args = {"fleet_file": str(self.fleet), "ports_file": str(self.ports), "reset_delay_s": 0.2}
        args.update(sim_args or {})
        self.popen["fake_hardware"] = self.proc.start("fake_hardware", [executable("rhomorph_driver", "fake_hardware"), "--ros-args",
                                          *[x for k, v in args.items() for x in ("-p", f"{k}:={v}")]])
        wait_for(self.ports.exists, 20.0, what="the ports file of fake_hardware")
        if fleet:
            self.popen["fleet"] = self.proc.start("fleet", [executable("rhomorph_driver", "fleet"), "--ros-args",
                                      "-p", f"fleet_file:={self.fleet}", "-p", f"ports_file:={self.ports}"])
        wait_for(self._params.service_is_ready, 20.0, what="fake_hardware parameter service")

    def wait_telemetry(self, modules: tuple[int, ...] = (1, 2, 3), count: int = 5, timeout: float = 20.0) -> None:
        try:
            wait_for(lambda: all(len(self.tel[m]) >= count for m in modules), timeout,
                     what=f"telemetry from modules {modules}")
        except TimeoutError as err:
            raise TimeoutError(f"{err} (got {[len(self.tel[m]) for m in modules]})") from None
        wait_subscribed([p for m in modules for p in (self.servo[m], self.magnet[m])], timeout=timeout)

    # ---------------------------------------------------------------- views
    def true_theta(self, m: int) -> float:
        with self._lock:
            s = self.sim.get(f"fake_hardware: module {m}")
        return float(s["theta"]) if s else math.nan

    def sim_module(self, m: int) -> dict[str, str]:
        with self._lock:
            return dict(self.sim.get(f"fake_hardware: module {m}", {}))

    def sim_gateway(self) -> dict[str, str]:
        with self._lock:
            return dict(self.sim.get("fake_hardware: gateway gw0", {}))

    def last_tel(self, m: int) -> ModuleTelemetry | None:
        with self._lock:
            return self.tel[m][-1] if self.tel[m] else None

    def diag_of(self, m: int) -> tuple[bytes, str, dict[str, str]] | None:
        with self._lock:
            return self.diag.get(f"rhomorph_driver: module_{m}")

    def latched(self) -> set[tuple[int, int, int, int]]:
        with self._lock:
            msg = self.latches
        return set() if msg is None else {(c.module_a, c.edge_a, c.module_b, c.edge_b) for c in msg.connections}

    # ---------------------------------------------------------------- actions
    def command(self, m: int, theta: float, max_speed: float = 0.0) -> None:
        self.servo[m].publish(ServoCommand(target_theta=theta, max_speed=max_speed))

    def magnets(self, m: int, edges: list[int]) -> None:
        self.magnet[m].publish(MagnetCommand(edges=edges))

    def set_sim(self, **values: Any) -> None:
        req = SetParameters.Request()
        for k, v in values.items():
            pv = ParameterValue()
            if isinstance(v, float):
                pv.type, pv.double_value = ParameterType.PARAMETER_DOUBLE, v
            elif isinstance(v, list):
                pv.type, pv.integer_array_value = ParameterType.PARAMETER_INTEGER_ARRAY, v
            else:
                raise TypeError(v)
            req.parameters.append(ParameterMsg(name=k, value=pv))
        fut = self._params.call_async(req)
        wait_for(fut.done, 5.0, what="set_parameters reply")
        assert all(r.successful for r in fut.result().results), fut.result()

    def wait_theta(self, m: int, target: float, timeout: float = 25.0) -> None:
        """Wait until the TRUE θ is within ±0.5° and the driver reports the target reached."""
        def ok() -> bool:
            t = self.last_tel(m)
            return (abs(self.true_theta(m) - target) <= HALF_DEG and t is not None
                    and abs(t.target_theta - target) < 1e-9 and t.target_reached)
        wait_for(ok, timeout, what=f"module {m} at {math.degrees(target):.1f}° "
                                   f"(true {math.degrees(self.true_theta(m)):.2f}°)")


@pytest.fixture
def rig(processes: ProcessGroup, ros_node: RosTestNode, tmp_path: Path) -> Iterator[Rig]:
    yield Rig(processes, ros_node, tmp_path)


def test_theta_commands_reach_the_target_forward_and_reverse(rig: Rig) -> None:
    rig.start()
    rig.wait_telemetry()
    # the simulator's latches (transient local) may arrive after the first telemetry on a busy
    # machine: an empty "before" would not be the fleet's (it failed so in a loaded suite)
    wait_for(lambda: rig.latches is not None, 20.0, what="the ground-truth latches")
    before = rig.latched()
    for m, fwd, rev in ((2, D(112.0), D(71.5)), (3, D(101.0), D(66.0))):
        rig.command(m, fwd)
        rig.wait_theta(m, fwd)
        rig.command(m, rev)
        rig.wait_theta(m, rev)
        # the settled θ holds: still within tolerance a moment later
        wait_for(lambda m=m: len(rig.tel[m]) > 0, 1.0)
        assert abs(rig.true_theta(m) - rev) <= HALF_DEG
    t = rig.last_tel(2)
    assert t is not None and abs(t.theta - D(71.5)) <= HALF_DEG and t.target_reached
    assert rig.latched() == before  # these moves bring no connector into contact


def test_ctrl_c_stops_the_fleet_cleanly_while_telemetry_flows(rig: Rig) -> None:
    """SIGINT shuts the context down while the links still deliver telemetry: the fleet exits 0
    and logs no traceback (it used to log 'publisher's context is invalid' for each message
    that arrived before the links stopped)."""
    rig.start()
    rig.wait_telemetry(count=20)
    fleet = rig.popen["fleet"]
    rig.proc.stop("fleet")
    log = rig.proc.log_text("fleet")
    assert fleet.returncode == 0, log[-2000:]
    assert "Traceback" not in log and "context is invalid" not in log, log[-2000:]


def test_magnet_commands_latch_and_release(rig: Rig) -> None:
    rig.start({"servo_speed_counts_s": 27000.0})  # a 120°/s servo: honest physics, shorter test
    rig.wait_telemetry()
    c13 = (1, 2, 3, 3)
    assert c13 not in rig.latched()
    for m, th in ((2, D(60)), (1, D(120)), (3, D(120))):
        rig.command(m, th)
    wait_for(lambda: c13 in rig.latched(), 30.0, what="module 1 P2 latching onto module 3 P3")
    rig.magnets(1, [MagnetCommand.KEEP, MagnetCommand.KEEP, MagnetCommand.RELEASE, MagnetCommand.KEEP])
    wait_for(lambda: c13 not in rig.latched(), 10.0, what="the single-sided release (θ1 = 120°: M_d > M_f)")
    wait_for(lambda: (t := rig.last_tel(1)) is not None and list(t.magnets) == [1, 1, 0, 1], 5.0,
             what="module 1 telemetry showing P2 released")
    assert (1, 1, 2, 3) in rig.latched() and (2, 2, 3, 0) in rig.latched()  # the rest holds
    rig.magnets(1, [MagnetCommand.HOLD] * 4)
    wait_for(lambda: (t := rig.last_tel(1)) is not None and list(t.magnets) == [1, 1, 1, 1], 5.0,
             what="module 1 holding again")


def test_commands_converge_with_20_percent_radio_loss(rig: Rig) -> None:
    rig.start({"loss_rate": 0.2})
    rig.wait_telemetry()
    rig.command(2, D(118.0))
    rig.wait_theta(2, D(118.0))
    rig.command(2, D(80.0))
    rig.wait_theta(2, D(80.0))
    rig.magnets(3, [MagnetCommand.KEEP, MagnetCommand.RELEASE, MagnetCommand.KEEP, MagnetCommand.KEEP])
    wait_for(lambda: (t := rig.last_tel(3)) is not None and t.magnets[1] == 0, 10.0, what="3.P1 released")
    t = rig.last_tel(2)
    assert t is not None and t.link.retries > 0 and 0.4 < t.link.quality < 0.9  # the loss was real


def test_random_bytes_on_the_line_never_crash_the_driver_nor_command(rig: Rig) -> None:
    rig.start({"garbage_bytes_per_s": 400.0, "corrupt_rate": 0.001})
    rig.wait_telemetry(count=50)
    n = len(rig.tel[1])
    wait_for(lambda: len(rig.tel[1]) > n + 100, 10.0, what="telemetry still flowing through the noise")
    assert all(p.poll() is None for p in rig.popen.values())  # nobody crashed
    wait_for(lambda: (d := rig.diag_of(1)) is not None and int(d[2]["corrupt_frames"]) > 0, 5.0,
             what="corrupt frames counted in diagnostics")
    wait_for(lambda: rig.sim_gateway().get("commands_received") is not None, 5.0)
    assert rig.sim_gateway()["commands_received"] == "0"
    assert all(rig.sim_module(m)["commands_applied"] == "0" for m in (1, 2, 3))


def test_unplugged_port_reconnects_and_telemetry_resumes(rig: Rig) -> None:
    rig.start()
    rig.wait_telemetry()
    # The freed pty number goes to the next process that opens a pty (on a shared machine, at
    # once): while unplugged the ports file must not name it, or the reconnecting fleet opens a
    # stranger's pty (seen once in a loaded run). Sample the file through the unplug.
    seen: list[str | None] = []
    stop = threading.Event()

    def sample() -> None:
        while not stop.is_set():
            try:
                url = json.loads(rig.ports.read_text()).get("gw0")
            except (OSError, ValueError):
                url = "<unreadable>"
            if not seen or seen[-1] != url:
                seen.append(url)
            time.sleep(0.005)
    sampler = threading.Thread(target=sample, daemon=True)
    sampler.start()
    try:
        rig.set_sim(unplug_s=1.5)
        wait_for(lambda: (d := rig.diag_of(2)) is not None and d[0] in (DiagnosticStatusLevels.ERROR,
                                                                         DiagnosticStatusLevels.STALE),
                 5.0, what="diagnostics reporting the lost link")
        wait_for(lambda: len(seen) >= 3, 10.0, what=f"the ports file through the unplug: {seen}")
    finally:
        stop.set()
        sampler.join(timeout=2.0)
    old, gone, new = seen[:3]
    assert old and gone is None and new and new != "<unreadable>", seen
    n = len(rig.tel[2])
    wait_for(lambda: len(rig.tel[2]) > n + 50 and not (rig.tel[2][-1].fault_flags & ModuleTelemetry.FAULT_STALE),
             20.0, what="fresh telemetry after the reconnect")
    rig.command(2, D(100.0))
    rig.wait_theta(2, D(100.0))
    wait_for(lambda: (d := rig.diag_of(2)) is not None and d[0] == DiagnosticStatusLevels.OK, 5.0,
             what="diagnostics OK again")


def test_diagnostics_error_while_unplugged_warn_on_a_low_battery(rig: Rig) -> None:
    """ERROR names the lost gateway; WARN names the low battery (each its own level)."""
    rig.start({"battery_capacity_ah": 0.0002})  # drains below 11.1 V within seconds
    rig.wait_telemetry()
    wait_for(lambda: (d := rig.diag_of(1)) is not None and d[0] == DiagnosticStatusLevels.WARN
             and "battery low" in d[1], 20.0, what="WARN: battery low")
    wait_for(lambda: (t := rig.last_tel(1)) is not None and t.fault_flags & ModuleTelemetry.FAULT_LOW_BATTERY
             and t.battery_voltage < 11.1, 5.0, what="the low-battery flag in the telemetry")
    rig.set_sim(unplug_s=4.0)
    wait_for(lambda: (d := rig.diag_of(1)) is not None and d[0] == DiagnosticStatusLevels.ERROR
             and "gw0 not connected" in d[1], 5.0, what="ERROR: gateway not connected")

def test_bad_commands_are_refused_and_nothing_is_sent(rig: Rig) -> None:
    rig.start()
    rig.wait_telemetry()
    rig.command(2, D(30.0))
    rig.command(2, D(140.0))
    rig.command(2, math.nan)
    rig.command(2, D(90.0), max_speed=-1.0)
    rig.magnets(2, [0, 0, 7, 0])
    wait_for(lambda: (d := rig.diag_of(2)) is not None and d[2]["refused_commands"] == "5", 10.0,
             what="5 refusals in diagnostics")
    diag = rig.diag_of(2)
    assert diag is not None
    level, message, values = diag
    assert level == DiagnosticStatusLevels.WARN and "refused" in message
    assert values["last_refusal"]  # (the two topics are served in parallel: either may come last)
    wait_for(lambda: rig.sim_gateway().get("commands_received") is not None, 5.0)
    assert rig.sim_gateway()["commands_received"] == "0"
    assert rig.sim_module(2)["commands_applied"] == "0"
    log = rig.proc.log_text("fleet")
    assert log.count("outside [45°, 135°]") == 2
    assert "is not a finite number" in log and "max_speed -1.0" in log
    assert "connector P2: unknown magnet action 7" in log


def test_dropout_module_goes_stale_others_stay_ok(rig: Rig) -> None:
    # module 3 goes silent once the drivers have heard it (a dropout timed from the simulator's
    # start came before a fleet that took longer than that to start on a loaded machine)
    rig.start()
    rig.wait_telemetry()
    rig.set_sim(dropout_modules=[3])
    wait_for(lambda: (d := rig.diag_of(3)) is not None and d[0] == DiagnosticStatusLevels.STALE, 15.0,
             what="module 3 STALE")
    wait_for(lambda: (t := rig.last_tel(3)) is not None and t.fault_flags & ModuleTelemetry.FAULT_STALE, 5.0,
             what="stale flag in module 3 telemetry")
    d1 = rig.diag_of(1)
    assert d1 is not None and d1[0] == DiagnosticStatusLevels.OK


def test_single_driver_executable_over_tcp(rig: Rig, processes: ProcessGroup) -> None:
    port = free_tcp_port()
    rig.start({"transport": "tcp", "tcp_port": port}, fleet=False)
    processes.start("driver", [executable("rhomorph_driver", "driver"), "--ros-args", "-p", "module_id:=2",
                               "-p", f"port:=socket://127.0.0.1:{port}", "-p", "gateway_id:=gw0", "-p", "zero_offset_count:=1000",
                               "-p", "direction:=-1"])
    rig.wait_telemetry(modules=(2,))
    rig.command(2, D(95.0))
    rig.wait_theta(2, D(95.0))


def test_a_fleet_behind_two_gateways_runs_one_link_each(processes: ProcessGroup, ros_node: RosTestNode,
                                                        tmp_path: Path) -> None:
    rig = Rig(processes, ros_node, tmp_path, fleet=DATA / "l_three_two_gw.yaml")
    rig.start()
    rig.wait_telemetry()
    wait_for(lambda: len([k for k in rig.sim if k.startswith("fake_hardware: gateway")]) == 2, 10.0,
             what="status of both simulated gateways")
    rig.command(1, D(110.0))
    rig.command(3, D(75.0))  # on the other gateway
    rig.wait_theta(1, D(110.0))
    rig.wait_theta(3, D(75.0))
    d1, d3 = rig.diag_of(1), rig.diag_of(3)
    assert d1 is not None and d3 is not None
    assert d1[2].get("gateway") == "gw0" and d3[2].get("gateway") == "gw1", (d1[2], d3[2])

def test_telemetry_fields_agree_with_the_simulated_module(rig: Rig) -> None:
    """raw count, calibrated θ, servo position, magnets and battery as the module has them."""
    from sensor_msgs.msg import JointState

    from rhomorph_driver.control import Calibration

    joints: list[JointState] = []
    rig.ros.node.create_subscription(JointState, "/rhomorph/module_2/joint_states", joints.append, 50)
    rig.start()
    rig.wait_telemetry()
    rig.magnets(2, [MagnetCommand.KEEP, MagnetCommand.RELEASE, MagnetCommand.KEEP, MagnetCommand.KEEP])
    wait_for(lambda: (t := rig.last_tel(2)) is not None and list(t.magnets) == [1, 0, 1, 1], 10.0,
             what="P1 of module 2 released in its telemetry")
    wait_for(lambda: rig.sim_module(2).get("magnets") == "1011", 10.0, what="the simulator's magnets")
    n0 = len(rig.tel[2])
    wait_for(lambda: len(rig.tel[2]) >= n0 + 10 and len(joints) >= 10, 10.0, what="fresh telemetry")
    sim = rig.sim_module(2)
    t = rig.last_tel(2)
    assert t is not None and t.module_id == 2 and t.header.frame_id == "module_2"
    cal = Calibration(zero_offset_count=1000, direction=-1)  # data/l_three.yaml, module 2
    assert t.theta == pytest.approx(cal.theta(t.raw_count), abs=1e-9)  # θ is the calibrated raw count
    assert abs(t.theta - float(sim["theta"])) < D(0.3)  # within AS5600 quantisation and noise
    assert abs(t.servo_position - float(sim["servo"])) <= 2.0
    assert t.battery_voltage == pytest.approx(float(sim["battery_v"]), abs=0.01)
    with rig._lock:
        seqs = [x.sequence for x in rig.tel[2][n0:]]
    assert seqs == sorted(seqs) and len(set(seqs)) == len(seqs)  # no duplicate, in order
    from rhomorph_driver.conversions import joint_name

    assert list(joints[-1].name) == [joint_name(2)] and len(joints[-1].position) == 1
    assert abs(joints[-1].position[0] - float(sim["theta"])) < D(0.3)

def test_use_sim_time_stamps_come_from_the_clock_topic(rig: Rig, processes: ProcessGroup) -> None:
    """With use_sim_time the fleet's JointState, telemetry and diagnostics carry /clock time."""
    from rosgraph_msgs.msg import Clock
    from sensor_msgs.msg import JointState

    node = rig.ros.node
    lock = threading.Lock()
    stamps: dict[str, list[float]] = defaultdict(list)

    def keep(kind: str, header: Any) -> None:
        with lock:
            stamps[kind].append(header.stamp.sec + header.stamp.nanosec * 1e-9)

    node.create_subscription(JointState, "/rhomorph/module_2/joint_states", lambda m: keep("joint", m.header), 50)
    node.create_subscription(DiagnosticArray, "/diagnostics",
                             lambda m: keep("diag", m.header) if any(
                                 s.name == "rhomorph_driver: module_2" for s in m.status) else None, 50)
    clock_pub = node.create_publisher(Clock, "/clock", 10)
    rig.start(fleet=False)
    rig.popen["fleet"] = processes.start("fleet", [
        executable("rhomorph_driver", "fleet"), "--ros-args", "-p", f"fleet_file:={rig.fleet}",
        "-p", f"ports_file:={rig.ports}", "-p", "use_sim_time:=true"])
    sim_t0 = 1000.0  # far from the wall clock (~1.8e9 s): a wall stamp cannot pass for it
    stop = threading.Event()

    def tick() -> None:
        t = sim_t0
        while not stop.is_set():
            sec, frac = divmod(t, 1.0)
            clock_pub.publish(Clock(clock=Time(sec=int(sec), nanosec=int(frac * 1e9))))
            t += 0.01
            stop.wait(0.01)

    ticker = threading.Thread(target=tick, daemon=True)
    ticker.start()
    try:
        def sim_stamped(kind: str) -> bool:
            with lock:
                return sum(1 for s in stamps[kind] if sim_t0 <= s < sim_t0 + 120.0) >= 5
        wait_for(lambda: sim_stamped("joint"), 30.0, what="JointState stamped with /clock time")
        wait_for(lambda: sim_stamped("diag"), 30.0, what="diagnostics stamped with /clock time")
        rig.wait_telemetry(modules=(2,), count=1)
        n_before = len(rig.tel[2])
        wait_for(lambda: len(rig.tel[2]) >= n_before + 5, 10.0, what="more telemetry from module 2")
        with rig._lock:
            tel = [t.header.stamp.sec + t.header.stamp.nanosec * 1e-9 for t in rig.tel[2][n_before:]]
        assert all(sim_t0 <= s < sim_t0 + 120.0 for s in tel), tel
        with lock:
            late = stamps["joint"][-5:]
        assert all(sim_t0 <= s < sim_t0 + 120.0 for s in late), late  # and it stays on sim time
    finally:
        stop.set()
        ticker.join(2.0)


class DiagnosticStatusLevels:
    """diagnostic_msgs/DiagnosticStatus levels as bytes."""

    OK = b"\x00"
    WARN = b"\x01"
    ERROR = b"\x02"
    STALE = b"\x03"


def test_mode_hold_stops_the_module_where_it_is_and_the_theta_loop_with_it(rig: Rig) -> None:
    """ServoCommand MODE_HOLD -> SERVO_HOLD: the module stops at the servo position it measures
    then (no target from the PC), and the driver's θ loop sends no correction afterwards."""
    rig.start()
    rig.wait_telemetry()
    rig.command(2, D(125.0), max_speed=0.25)
    wait_for(lambda: rig.true_theta(2) > D(100.0), 20.0, what="M2 on its way to 125°")
    rig.servo[2].publish(ServoCommand(mode=ServoCommand.MODE_HOLD))
    wait_for(lambda: (t := rig.last_tel(2)) is not None and math.isnan(t.target_theta), 10.0,
             what="the driver's θ loop stopped")
    n = len(rig.tel[2])
    wait_for(lambda: len(rig.tel[2]) > n + 25, 10.0, what="half a second of telemetry")
    held = rig.true_theta(2)
    assert held < D(120.0), math.degrees(held)  # it did not go on to its old target
    n = len(rig.tel[2])
    wait_for(lambda: len(rig.tel[2]) > n + 50, 10.0, what="a second of telemetry")
    assert abs(rig.true_theta(2) - held) <= HALF_DEG  # and it stays there
