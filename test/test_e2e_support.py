"""Support for the planner's end-to-end tests: fleet files, the process graph, a DDS probe.

Not a mock: the probe is an rclpy node that watches the real command topics, the
simulator's ground-truth latches and the planner's configuration, and talks to the real
/rhomorph/reconfigure action server.
"""
from __future__ import annotations

import math
import threading
import time
import zlib
from collections.abc import Iterable, Mapping, Sequence
from pathlib import Path
from typing import Any

import yaml
from rhomorph_planner.action_client import ThreadSafeActionClient
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy

from rhomorph_bringup import graph
from rhomorph_bringup.supervisor import ros_args
from ros_testing import WORKSPACE, ProcessGroup, RosTestNode, executable, wait_for

CONFIG_DIR = WORKSPACE / "src" / "rhomorph_bringup" / "config"
SERVO_SPEED = 13500.0   # fake servo ≈ 60°/s at 90°: keeps the suite short
PLANNER_SPEED = 1.0     # rad/s, below the servo limit


def write_fleet(path: Path, cells: Mapping[int, tuple[int, int]],
                orientations: Mapping[int, int] | None = None, name: str = "test") -> Path:
    """A fleet file at θ = 90° with every adjacent face latched and one gateway."""
    orientations = orientations or {}
    doc = {"fleet": {"name": name, "root": min(cells), "root_edge": 0},
           "modules": [{"id": m, "cell": list(c), "orientation": orientations.get(m, 0),
                        "theta_deg": 90} for m, c in sorted(cells.items())],
           "connections": "lattice",
           "gateways": [{"name": "gw0", "port": "/dev/null", "baud": 1000000,
                         "modules": sorted(cells)}]}
    path.write_text(yaml.safe_dump(doc, sort_keys=False))
    return path


def session_of(ports: Path) -> int:
    """The session token of the fake hardware that writes `ports` (one per ports file)."""
    return zlib.crc32(str(ports).encode()) or 1


def start_node(processes: ProcessGroup, node: graph.GraphNode, fleet: Path, name: str = "",
               ports: Path | None = None, state: Path | None = None,
               overrides: Mapping[str, Any] | None = None, session: int | None = None) -> None:
    """One node of the fake-hardware graph (rhomorph_bringup.graph), as process `name`; the
    session token (the HELLO the drivers accept) is the ports file's unless given."""
    if session is None:
        session = session_of(ports) if ports else 0
    params = graph.parameters(node, fleet, True, ports or "", state or "", overrides, session)
    processes.start(name or node.name, [executable(node.package, node.executable)] + ros_args(params))


def start_hardware(processes: ProcessGroup, fleet: Path, tmp: Path,
                   sim_params: Mapping[str, Any] | None = None, tag: str = "") -> None:
    """fake_hardware + fleet drivers for `fleet` (ports through a ports file).

    The processes are named fake_hardware<tag> and fleet<tag>."""
    ports = tmp / f"ports{tag}.json"
    start_node(processes, graph.FAKE_HARDWARE, fleet, f"fake_hardware{tag}", ports,
               overrides={"servo_speed_counts_s": SERVO_SPEED, **(sim_params or {})})
    wait_for(ports.exists, 30.0, what="the fake hardware's ports file")
    start_node(processes, graph.FLEET, fleet, f"fleet{tag}", ports)


def start_planner(processes: ProcessGroup, fleet: Path, state: Path | None = None,
                  name: str = "planner", **params: Any) -> None:
    """The planner under test (latches confirmed as on fake hardware unless `latch_source` says)."""
    start_node(processes, graph.PLANNER, fleet, name, state=state,
               overrides={"max_speed": PLANNER_SPEED, **params})


class Probe:
    """Counts commands, keeps the latest latches / configuration / θ, sends goals."""

    def __init__(self, ros: RosTestNode, modules: Iterable[int]) -> None:
        from rhomorph_msgs.action import Reconfigure
        from rhomorph_msgs.msg import FleetConfiguration, MagnetCommand, ServoCommand
        from sensor_msgs.msg import JointState

        self.ros = ros
        node = ros.node
        self._lock = threading.Lock()
        self.servo: list[tuple[int, float]] = []  # MODE_TARGET commands (module, θ target)
        self.holds: list[tuple[int, float]] = []  # MODE_HOLD commands (module, time.monotonic())
        self.magnet: list[tuple[int, tuple[int, ...]]] = []
        self.latches: frozenset[tuple[int, int, int, int]] | None = None
        self.latch_history: list[frozenset[tuple[int, int, int, int]]] = []  # every change, in order
        self.configuration: Any = None
        self.theta: dict[int, float] = {}
        self.joint_count: dict[int, int] = {}  # JointState messages seen per module
        cmd_qos = QoSProfile(depth=50, reliability=ReliabilityPolicy.RELIABLE)
        latched_qos = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE,
                                 durability=DurabilityPolicy.TRANSIENT_LOCAL)
        for m in modules:
            ns = f"/rhomorph/module_{m}"
            node.create_subscription(ServoCommand, f"{ns}/servo_command",
                                     lambda msg, m=m: self._add(self.holds, (m, time.monotonic()))
                                     if msg.mode == ServoCommand.MODE_HOLD
                                     else self._add(self.servo, (m, msg.target_theta)), cmd_qos)
            node.create_subscription(MagnetCommand, f"{ns}/magnet_command",
                                     lambda msg, m=m: self._add(self.magnet, (m, tuple(msg.edges))),
                                     cmd_qos)
            node.create_subscription(JointState, f"{ns}/joint_states",
                                     lambda msg, m=m: self._on_joint(m, msg.position[0]), 10)
        node.create_subscription(FleetConfiguration, "/rhomorph/ground_truth_latches",
                                 self._on_latches, latched_qos)
        from geometry_msgs.msg import PoseArray

        self.ground_truth: list[Any] = []  # the simulator's "camera" (module frames), newest last
        node.create_subscription(PoseArray, "/rhomorph/ground_truth",
                                 lambda msg: self._add(self.ground_truth, msg), 10)
        node.create_subscription(FleetConfiguration, "/rhomorph/configuration",
                                 lambda msg: setattr(self, "configuration", msg), latched_qos)
        self.client = ThreadSafeActionClient(node, Reconfigure, "/rhomorph/reconfigure")
        self.Reconfigure = Reconfigure

    def _add(self, bucket: list[Any], item: Any) -> None:
        with self._lock:
            bucket.append(item)

    def _on_joint(self, m: int, theta: float) -> None:
        self.theta[m] = theta
        with self._lock:
            self.joint_count[m] = self.joint_count.get(m, 0) + 1

    def wait_live(self, modules: Iterable[int], count: int = 5, timeout: float = 30.0) -> None:
        """Wait until each of `modules` has published `count` more JointStates from now on."""
        with self._lock:
            want = {m: self.joint_count.get(m, 0) + count for m in modules}

        def live() -> bool:
            with self._lock:
                return all(self.joint_count.get(m, 0) >= n for m, n in want.items())
        wait_for(live, timeout, what=f"telemetry from modules {sorted(want)}")

    def _on_latches(self, msg: Any) -> None:
        self.latches = frozenset((c.module_a, c.edge_a, c.module_b, c.edge_b)
                                 for c in msg.connections)
        with self._lock:
            self.latch_history.append(self.latches)

    def wait_latches(self, want: Iterable[tuple[int, int, int, int]], timeout: float = 30.0) -> None:
        """Wait until the simulator's latch sensor shows `want` (the fleet before a goal): the
        latch history starts there. The topic is transient-local with depth 1, so a
        subscription that matches the fake hardware only after a goal started (discovery under
        load) begins its history at that moment and misses what was released before
        (test_paper_b_mu_to_f once recorded its first latches after step 1's release)."""
        want = frozenset(want)
        wait_for(lambda: self.latches == want, timeout, what=f"the ground-truth latches {sorted(want)}")

    def latches_lost(self) -> set[tuple[int, int, int, int]]:
        """Every ground-truth latch that disappeared at some point (released or torn), from the
        first latches received on (see wait_latches)."""
        with self._lock:
            h = list(self.latch_history)
        return {c for a, b in zip(h, h[1:]) for c in a - b}

    def commands(self) -> int:
        """Servo (targets and holds) + magnet commands seen so far."""
        with self._lock:
            return len(self.servo) + len(self.holds) + len(self.magnet)

    def releases(self) -> list[tuple[int, int]]:
        """(module, edge) of every RELEASE seen."""
        with self._lock:
            return [(m, e) for m, edges in self.magnet for e, a in enumerate(edges) if a == 2]

    def wait_server(self, timeout: float = 30.0) -> None:
        """Wait for the action server and the planner's first configuration."""
        assert self.client.wait_for_server(timeout_sec=timeout), "no /rhomorph/reconfigure"
        # its services are up; feedback published before the feedback topic matched is lost
        # (a target goal's planning feedback follows the acceptance within milliseconds)
        wait_for(lambda: self.ros.node.count_publishers("/rhomorph/reconfigure/_action/feedback") >= 1,
                 timeout, what="the reconfigure action's feedback publisher")
        wait_for(lambda: self.configuration is not None, timeout, what="/rhomorph/configuration")

    def goal(self, pairs: Sequence[tuple[Sequence[int], Sequence[int]]], dry_run: bool = False,
             max_speed: float = 0.0) -> Any:
        """A Reconfigure goal from raw 4-tuples."""
        from rhomorph_planner.conversions import pairs_to_goal

        return pairs_to_goal(pairs, max_speed, dry_run, check=False)  # raw: the server judges

    def send(self, goal: Any, feedback: list[Any] | None = None) -> Any:
        """Send a goal, return its goal handle (accepted)."""
        fut = self.client.send_goal_async(
            goal, feedback_callback=(lambda m: feedback.append(m.feedback)) if feedback is not None
            else None)
        handle = wait_for(lambda: fut.result() if fut.done() else None, 15.0, what="goal response")
        assert handle.accepted
        return handle

    def result(self, handle: Any, timeout: float = 90.0) -> Any:
        """Block until the goal's result."""
        fut = handle.get_result_async()
        return wait_for(lambda: fut.result() if fut.done() else None, timeout,
                        what="the goal's result").result

    def run(self, pairs: Sequence[tuple[Sequence[int], Sequence[int]]], timeout: float = 90.0,
            **kw: Any) -> Any:
        """Send and wait."""
        return self.result(self.send(self.goal(pairs, **kw)), timeout)


def camera_centres_mm(msgs: Sequence[Any], ids: Sequence[int]) -> dict[int, Any]:
    """Module centres [mm] from the simulator's ground-truth frames (mean over `msgs`, which
    averages the camera noise); at θ = 90° a module's centre is a = 140 mm along its frame's y."""
    import numpy as np

    acc = {m: np.zeros(2) for m in ids}
    for msg in msgs:
        for m, pose in zip(sorted(ids), msg.poses):
            yaw = 2.0 * math.atan2(pose.orientation.z, pose.orientation.w)
            origin = np.array([pose.position.x, pose.position.y]) * 1000.0
            acc[m] += origin + 140.0 * np.array([-math.sin(yaw), math.cos(yaw)])
    return {m: v / len(msgs) for m, v in acc.items()}


def connections(msg: Any) -> set[tuple[int, int, int, int]]:
    """Connections of a FleetConfiguration as 4-tuples."""
    return {(c.module_a, c.edge_a, c.module_b, c.edge_b) for c in msg.connections}


def cells(msg: Any) -> dict[int, tuple[tuple[int, int], int]]:
    """id -> ((cell_x, cell_y), orientation) of a FleetConfiguration."""
    return {m.id: ((m.cell_x, m.cell_y), m.orientation) for m in msg.modules}


def thetas_deg(msg: Any) -> dict[int, float]:
    """id -> θ [deg] of a FleetConfiguration."""
    return {m.id: math.degrees(m.theta) for m in msg.modules}


def settle(seconds: float) -> None:
    """Give late DDS messages time to arrive before counting (not a timing assertion)."""
    time.sleep(seconds)


def set_sim_params(ros: RosTestNode, timeout: float = 15.0, **params: Any) -> None:
    """Set parameters of the running fake hardware (faults: dropout_modules, unplug_s, ...)
    through its real parameter service; asserts that it accepted them."""
    from rcl_interfaces.msg import Parameter, ParameterType, ParameterValue
    from rcl_interfaces.srv import SetParameters

    def value(v: Any) -> ParameterValue:
        if isinstance(v, bool):
            return ParameterValue(type=ParameterType.PARAMETER_BOOL, bool_value=v)
        if isinstance(v, int):
            return ParameterValue(type=ParameterType.PARAMETER_INTEGER, integer_value=v)
        if isinstance(v, float):
            return ParameterValue(type=ParameterType.PARAMETER_DOUBLE, double_value=v)
        if isinstance(v, (list, tuple)):
            return ParameterValue(type=ParameterType.PARAMETER_INTEGER_ARRAY,
                                  integer_array_value=[int(x) for x in v])
        raise TypeError(f"no parameter type for {v!r}")

    cli = ros.node.create_client(SetParameters, "/rhomorph/fake_hardware/set_parameters")
    try:
        assert cli.wait_for_service(timeout_sec=timeout), "no fake_hardware parameter service"
        fut = cli.call_async(SetParameters.Request(parameters=[
            Parameter(name=k, value=value(v)) for k, v in params.items()]))
        wait_for(fut.done, timeout, what=f"set {sorted(params)}")
        assert all(r.successful for r in fut.result().results), fut.result().results
    finally:
        ros.node.destroy_client(cli)
