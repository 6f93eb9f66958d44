"""fake_hardware executable: simulated gateways + modules behind real ptys or TCP sockets.

    fake_hardware --ros-args -p fleet_file:=F.yaml -p ports_file:=DIR/ports.json -p session:=N [-p transport:=tcp]

Writes {gateway name: port URL} to ports_file (pty slave path, or socket://127.0.0.1:P; removed
at exit), each gateway announcing its fleet-file id and the session token in HELLO, then
runs the simulation (SimRunner) in a thread; publishes /rhomorph/ground_truth (PoseArray, m,
with camera noise), /rhomorph/ground_truth_latches (FleetConfiguration) and its own counters
on /rhomorph/fake_hardware/status. Faults are parameters, several settable at run time.
"""
from __future__ import annotations

import math
import random
import sys
import time
from typing import Any

import rclpy
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from geometry_msgs.msg import Pose, PoseArray
from rcl_interfaces.msg import SetParametersResult
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rclpy.parameter import Parameter
from rhomorph_common import topics
from rhomorph_common.params import declare
from rhomorph_common.qos import LATCHED_QOS, SENSOR_QOS
from rhomorph_common.shutdown import exit_if_teardown_hangs, node_main
from rhomorph_kinematics.configuration import load_fleet_file
from rhomorph_kinematics.errors import KinematicsError

from rhomorph_msgs.msg import Connection as ConnectionMsg
from rhomorph_msgs.msg import FleetConfiguration, ModuleState

from ..errors import DriverError, SimulationError
from ..fleet_config import load_driver_config
from .params import SIM_PARAMS
from .sim import PhysicsParams, RadioParams, SimGateway, build_modules
from .sim_runner import SimRunner
from .world import World


class FakeHardware(Node):
    """The simulator node: parameters -> SimRunner; ground truth and status publishers."""

    def __init__(self) -> None:
        super().__init__("fake_hardware", namespace=topics.NAMESPACE)
        self.p = declare(self, SIM_PARAMS)
        if not self.p["fleet_file"]:
            raise SimulationError("parameter fleet_file is required")
        self.config = load_fleet_file(self.p["fleet_file"])
        drv = load_driver_config(self.p["fleet_file"])
        physics = PhysicsParams(servo_speed_counts_s=self.p["servo_speed_counts_s"],
                                servo_accel_counts_s2=self.p["servo_accel_counts_s2"],
                                slack_counts=self.p["slack_counts"], winch_radius_mm=self.p["winch_radius_mm"],
                                encoder_noise_counts=self.p["encoder_noise_counts"],
                                battery_capacity_ah=self.p["battery_capacity_ah"])
        modules = build_modules(self.config.thetas(), drv.calibration, physics, seed=int(self.p["seed"]),
                                failsafe_s=float(self.p["failsafe_s"]))
        self.rng = random.Random(int(self.p["seed"]) + 7)
        gateways: dict[str, SimGateway] = {}
        for gw in drv.gateways:
            radio = RadioParams(packets_per_s=self.p["radio_packets_per_s"],
                                latency_s=self.p["radio_latency_ms"] / 1000.0,
                                telemetry_period_s=self.p["telemetry_period_ms"] / 1000.0,
                                baud=gw.baud, reset_delay_s=self.p["reset_delay_s"])
            gateways[gw.name] = SimGateway(gw.name, {m: modules[m] for m in gw.modules}, radio,
                                           random.Random(self.rng.randrange(2 ** 31)),
                                           gateway_id=gw.expected_id, session=int(self.p["session"]))
        world = World(self.config, capture_tol_mm=self.p["capture_tol_mm"], capture_tol_deg=self.p["capture_tol_deg"])
        # latch changes are published at once (a guard condition wakes the executor from the
        # sim thread), not at the next ground-truth tick: the planner waits for them
        self._latch_wake = self.create_guard_condition(self._publish_latches)
        self.sim = SimRunner(modules, gateways, world, str(self.p["transport"]), int(self.p["tcp_port"]),
                             str(self.p["ports_file"]), on_event=lambda s: self.get_logger().info(s),
                             on_latch_change=self._latch_wake.trigger)
        self._apply_faults(self.p)
        qos, latch_qos = SENSOR_QOS, LATCHED_QOS
        self._gt_pub = self.create_publisher(PoseArray, topics.GROUND_TRUTH, qos)
        self._latch_pub = self.create_publisher(FleetConfiguration, topics.GROUND_TRUTH_LATCHES, latch_qos)
        self._status_pub = self.create_publisher(DiagnosticArray, topics.FAKE_HARDWARE_STATUS, qos)
        self._last_latches: frozenset[Any] | None = None
        self._last_latch_pub = 0.0
        self.create_timer(1.0 / self.p["ground_truth_rate_hz"], self._publish_truth)
        self.create_timer(0.2, self._publish_status)
        self.add_on_set_parameters_callback(self._on_params)
        self.sim.start()

    # ------------------------------------------------------------ parameters / faults
    def _apply_faults(self, prm: dict[str, Any]) -> None:
        with self.sim.lock:
            for gw in self.sim.gateways.values():
                r = gw.radio
                r.loss_rate = float(prm.get("loss_rate", r.loss_rate))
                r.corrupt_rate = float(prm.get("corrupt_rate", r.corrupt_rate))
                r.rx_corrupt_rate = float(prm.get("rx_corrupt_rate", r.rx_corrupt_rate))
                r.garbage_bytes_per_s = float(prm.get("garbage_bytes_per_s", r.garbage_bytes_per_s))
            if "dropout_modules" in prm:
                ids = [int(m) for m in prm["dropout_modules"] if int(m) != 0]
                unknown = [m for m in ids if m not in self.sim.modules]
                if unknown:
                    raise SimulationError(f"dropout_modules: unknown modules {unknown}")
                self.sim.dropout = set(ids)
            if "dropout_after_s" in prm:
                self.sim.dropout_after_s = float(prm["dropout_after_s"])

    def _on_params(self, params: list[Parameter]) -> SetParametersResult:
        changes = {p.name: p.value for p in params}
        try:
            self._apply_faults(changes)
        except SimulationError as err:
            return SetParametersResult(successful=False, reason=str(err))
        if changes.get("unplug_s", 0.0) > 0.0:
            self.sim.unplug(float(changes["unplug_s"]))
            self.get_logger().warning(f"unplugged every gateway for {changes['unplug_s']:.1f} s")
        return SetParametersResult(successful=True)

    # ------------------------------------------------------------ publishers
    def _publish_truth(self) -> None:
        noise = self.p["camera_noise_mm"]
        sim = self.sim
        with sim.lock:
            assert sim.world is not None
            frames = {m: f.copy() for m, f in sim.world.frames.items()}
        stamp = self.get_clock().now().to_msg()
        arr = PoseArray()
        arr.header.stamp = stamp
        arr.header.frame_id = self.config.base_frame
        for mid in sorted(frames):
            f = frames[mid]
            pose = Pose()
            pose.position.x = (f[0, 2] + self.rng.gauss(0.0, noise)) / 1000.0
            pose.position.y = (f[1, 2] + self.rng.gauss(0.0, noise)) / 1000.0
            yaw = math.atan2(f[1, 0], f[0, 0])
            pose.orientation.z = math.sin(yaw / 2.0)
            pose.orientation.w = math.cos(yaw / 2.0)
            arr.poses.append(pose)
        self._gt_pub.publish(arr)
        self._publish_latches()

    def _publish_latches(self) -> None:
        """The simulator's latched connections: on change and at least once a second."""
        sim = self.sim
        with sim.lock:
            assert sim.world is not None
            conns = sorted(sim.world.connections)
            thetas = {m: mod.theta for m, mod in sim.modules.items()}
        stamp = self.get_clock().now().to_msg()
        key = frozenset(conns)
        wall = time.monotonic()
        if key == self._last_latches and wall - self._last_latch_pub < 1.0:
            return
        self._last_latches = key
        self._last_latch_pub = wall
        msg = FleetConfiguration()
        msg.header.stamp = stamp
        msg.header.frame_id = self.config.base_frame
        msg.root_module = self.config.root
        msg.root_edge = self.config.root_edge
        for mid in sorted(thetas):
            spec = self.config.modules[mid]
            st = ModuleState(id=mid, orientation=spec.orientation, theta=float(thetas[mid]))
            if spec.cell is not None:
                st.cell_x, st.cell_y = spec.cell
            msg.modules.append(st)
        msg.connections = [ConnectionMsg(module_a=c.module_a, edge_a=c.edge_a, module_b=c.module_b,
                                         edge_b=c.edge_b) for c in conns]
        self._latch_pub.publish(msg)

    def _publish_status(self) -> None:
        """Simulator counters (for tests and people): per gateway and per module."""
        arr = DiagnosticArray()
        arr.header.stamp = self.get_clock().now().to_msg()
        sim = self.sim
        with sim.lock:  # a snapshot of plain values: the messages are built without the sim's lock
            now = sim.now()
            gws = [(name, {"port": sim.endpoints[name].url, "open": gw.is_open, "ready": gw.ready,
                           "commands_received": gw.commands_received, "queue_overflows": gw.queue_overflows,
                           "rate_commands_received": gw.rate_commands_received, "pings_received": gw.pings_received,
                           "gateway_id": gw.gateway_id, "session": gw.session,
                           "rx_bytes": gw.rx_bytes, "tx_bytes": gw.tx_bytes,
                           "rx_frames_dropped": gw.rx_dropped, "radio_utilisation": f"{gw.utilisation(now):.3f}"})
                   for name, gw in sim.gateways.items()]
            world = {"max_loop_residual_mm": f"{sim.world.max_loop_residual_mm:.2f}"} if sim.world else {}
            mods = [(mid, mod.theta, mod.servo, mod.servo_target, mod.commands_applied, mod.duplicates,
                     mod.online, tuple(mod.magnets), mod.battery_v, mod.failsafes) for mid, mod in sim.modules.items()]
        for name, vals in gws:
            arr.status.append(DiagnosticStatus(name=f"fake_hardware: gateway {name}", hardware_id=name,
                                               values=[KeyValue(key=k, value=str(v)) for k, v in vals.items()]))
        if world:
            arr.status.append(DiagnosticStatus(name="fake_hardware: world", hardware_id="world",
                                               values=[KeyValue(key=k, value=v) for k, v in world.items()]))
        for mid, theta, servo, target, applied, dups, online, magnets, battery, failsafes in mods:
            mvals = {"theta": repr(theta), "servo": f"{servo:.1f}", "servo_target": f"{target:.1f}",
                     "commands_applied": applied, "duplicates": dups, "online": online,
                     "magnets": "".join("1" if m else "0" for m in magnets), "battery_v": f"{battery:.3f}",
                     "failsafes": failsafes}
            arr.status.append(DiagnosticStatus(name=f"fake_hardware: module {mid}", hardware_id=str(mid),
                                               values=[KeyValue(key=k, value=str(v)) for k, v in mvals.items()]))
        self._status_pub.publish(arr)

    def close(self) -> None:
        """Stop the simulation."""
        self.sim.close()


def main(args: list[str] | None = None) -> None:
    """Entry point of `fake_hardware`."""
    node: FakeHardware | None = None
    code = 0
    with node_main(args):
        executor = SingleThreadedExecutor()
        try:
            node = FakeHardware()
            executor.add_node(node)
            executor.spin()
        except (DriverError, KinematicsError) as err:
            rclpy.logging.get_logger("fake_hardware").fatal(f"{type(err).__name__}: {err}")
            code = 1
        finally:
            executor.shutdown(timeout_sec=2.0)
            if node is not None:
                node.close()  # the simulation is stopped, the ports file gone: only DDS is left
                exit_if_teardown_hangs(code)
                node.destroy_node()
    sys.exit(code)
