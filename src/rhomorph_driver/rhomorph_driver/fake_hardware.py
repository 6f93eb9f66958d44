"""fake_hardware executable: simulated gateways + modules behind real ptys or TCP sockets.

    fake_hardware --ros-args -p fleet_file:=F.yaml -p ports_file:=/tmp/ports.json [-p transport:=tcp]

Writes {gateway name: port URL} to ports_file (pty slave path, or socket://127.0.0.1:P), then
runs the simulation in a thread; publishes /rhomorph/ground_truth (PoseArray, m, with camera
noise) and /rhomorph/ground_truth_latches (FleetConfiguration). Faults by parameters.
"""
from __future__ import annotations

import math
import os
import random
import select
import socket
import sys
import threading
import time
import tty
from typing import Any

import rclpy
from geometry_msgs.msg import Pose, PoseArray
from rcl_interfaces.msg import SetParametersResult
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from rhomorph_kinematics.configuration import load_fleet_file

from rhomorph_msgs.msg import Connection as ConnectionMsg
from rhomorph_msgs.msg import FleetConfiguration, ModuleState

from .errors import DriverError, SimulationError
from .fleet_config import load_driver_config, write_ports_file
from .params import SIM_PARAMS, declare
from .sim import PhysicsParams, RadioParams, SimGateway, SimModule, build_modules
from .world import World


class PtyEndpoint:
    """A pseudo-terminal: the gateway side holds the master; the PC opens the slave path like a USB port."""

    def __init__(self) -> None:
        self.fd = -1
        self.url = ""
        self.plugged = False
        self.dropped_tx = 0
        self.plug()

    def plug(self) -> None:
        """Create a new pty (possibly under a new name)."""
        master, slave = os.openpty()
        tty.setraw(slave)
        self.url = os.ttyname(slave)
        os.close(slave)
        os.set_blocking(master, False)
        self.fd = master
        self.plugged = True

    def unplug(self) -> None:
        """Close the master: the PC side sees the device vanish."""
        if self.fd >= 0:
            os.close(self.fd)
        self.fd = -1
        self.plugged = False

    def peer_open(self) -> bool:
        """True while the PC has the slave open (no POLLHUP on the master)."""
        if self.fd < 0:
            return False
        p = select.poll()
        p.register(self.fd, select.POLLHUP)
        return not any(ev & select.POLLHUP for _, ev in p.poll(0))

    def read(self) -> bytes:
        """Bytes from the PC (empty if none)."""
        try:
            return os.read(self.fd, 4096)
        except (BlockingIOError, OSError):
            return b""

    def write(self, data: bytes) -> None:
        """Bytes to the PC; what does not fit the pty buffer is dropped (counted)."""
        try:
            n = os.write(self.fd, data)
            self.dropped_tx += len(data) - n
        except (BlockingIOError, OSError):
            self.dropped_tx += len(data)

    def fileno(self) -> int:
        """For select()."""
        return self.fd


class TcpEndpoint:
    """A TCP server standing in for a USB port: one client at a time; a connection is an 'open'."""

    def __init__(self, port: int) -> None:
        self._srv = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
        self._srv.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        self._srv.bind(("127.0.0.1", port))
        self._srv.listen(1)
        self._srv.setblocking(False)
        self.url = f"socket://127.0.0.1:{self._srv.getsockname()[1]}"
        self._cli: socket.socket | None = None
        self.plugged = True
        self.dropped_tx = 0

    def plug(self) -> None:
        """Accept connections again."""
        self.plugged = True

    def unplug(self) -> None:
        """Drop the client; refuse new ones until plug()."""
        self._drop()
        self.plugged = False

    def _drop(self) -> None:
        if self._cli is not None:
            self._cli.close()
        self._cli = None

    def peer_open(self) -> bool:
        """Accept a pending client if plugged; True while one is connected."""
        try:
            cli, _ = self._srv.accept()
            if self.plugged and self._cli is None:
                cli.setblocking(False)
                cli.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
                self._cli = cli
            else:
                cli.close()
        except BlockingIOError:
            pass
        return self._cli is not None

    def read(self) -> bytes:
        """Bytes from the client; a closed connection counts as the port being closed."""
        if self._cli is None:
            return b""
        try:
            data = self._cli.recv(4096)
        except BlockingIOError:
            return b""
        except OSError:
            data = b""
        if not data:
            self._drop()
        return data

    def write(self, data: bytes) -> None:
        """Bytes to the client (dropped if it cannot take them)."""
        if self._cli is None:
            return
        try:
            self._cli.sendall(data)
        except (BlockingIOError, OSError):
            self.dropped_tx += len(data)

    def fileno(self) -> int:
        """For select()."""
        return self._cli.fileno() if self._cli is not None else self._srv.fileno()

    def close(self) -> None:
        """Close everything."""
        self._drop()
        self._srv.close()


class FakeHardware(Node):
    """The simulator node: owns the sim thread, the endpoints, the ground-truth publishers."""

    PHYSICS_DT = 0.004
    WORLD_DT = 0.05

    def __init__(self) -> None:
        super().__init__("fake_hardware", namespace="/rhomorph")
        self.p = declare(self, SIM_PARAMS)
        if not self.p["fleet_file"]:
            raise SimulationError("parameter fleet_file is required")
        config = load_fleet_file(self.p["fleet_file"])
        drv = load_driver_config(self.p["fleet_file"])
        self.config = config
        physics = PhysicsParams(servo_speed_counts_s=self.p["servo_speed_counts_s"],
                                servo_accel_counts_s2=self.p["servo_accel_counts_s2"],
                                slack_counts=self.p["slack_counts"], winch_radius_mm=self.p["winch_radius_mm"],
                                encoder_noise_counts=self.p["encoder_noise_counts"],
                                battery_capacity_ah=self.p["battery_capacity_ah"])
        self.modules: dict[int, SimModule] = build_modules(config.thetas(), drv.calibration, physics,
                                                           seed=int(self.p["seed"]))
        self.rng = random.Random(int(self.p["seed"]) + 7)
        self.gateways: dict[str, SimGateway] = {}
        self.endpoints: dict[str, PtyEndpoint | TcpEndpoint] = {}
        for k, gw in enumerate(drv.gateways):
            radio = RadioParams(packets_per_s=self.p["radio_packets_per_s"],
                                latency_s=self.p["radio_latency_ms"] / 1000.0,
                                telemetry_period_s=self.p["telemetry_period_ms"] / 1000.0,
                                baud=gw.baud, reset_delay_s=self.p["reset_delay_s"])
            self.gateways[gw.name] = SimGateway(gw.name, {m: self.modules[m] for m in gw.modules}, radio,
                                                random.Random(self.rng.randrange(2 ** 31)))
            if self.p["transport"] == "pty":
                self.endpoints[gw.name] = PtyEndpoint()
            elif self.p["transport"] == "tcp":
                port = int(self.p["tcp_port"])
                self.endpoints[gw.name] = TcpEndpoint(port + k if port else 0)
            else:
                raise SimulationError(f"transport must be pty or tcp, got {self.p['transport']!r}")
        self._apply_faults(self.p)
        self.world = World(config, capture_tol_mm=self.p["capture_tol_mm"], capture_tol_deg=self.p["capture_tol_deg"])
        self._lock = threading.RLock()
        self._stop = threading.Event()
        self._unplug_until = 0.0
        self._t0 = time.monotonic()
        self._write_ports()
        gt_qos = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.VOLATILE)
        latch_qos = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE,
                               durability=DurabilityPolicy.TRANSIENT_LOCAL)
        self._gt_pub = self.create_publisher(PoseArray, "/rhomorph/ground_truth", gt_qos)
        self._latch_pub = self.create_publisher(FleetConfiguration, "/rhomorph/ground_truth_latches", latch_qos)
        self._last_latches: frozenset[Any] | None = None
        self._last_latch_pub = 0.0
        self.create_timer(1.0 / self.p["ground_truth_rate_hz"], self._publish_truth)
        self.add_on_set_parameters_callback(self._on_params)
        self._thread = threading.Thread(target=self._run, name="fake-hardware-sim", daemon=True)
        self._thread.start()

    # ------------------------------------------------------------ parameters / faults
    def _apply_faults(self, prm: dict[str, Any]) -> None:
        for gw in self.gateways.values():
            r = gw.radio
            r.loss_rate = float(prm.get("loss_rate", r.loss_rate))
            r.corrupt_rate = float(prm.get("corrupt_rate", r.corrupt_rate))
            r.rx_corrupt_rate = float(prm.get("rx_corrupt_rate", r.rx_corrupt_rate))
            r.garbage_bytes_per_s = float(prm.get("garbage_bytes_per_s", r.garbage_bytes_per_s))
        if "dropout_modules" in prm:
            ids = [int(m) for m in prm["dropout_modules"] if int(m) != 0]
            unknown = [m for m in ids if m not in self.modules]
            if unknown:
                raise SimulationError(f"dropout_modules: unknown modules {unknown}")
            self._dropout = set(ids)
        if "dropout_after_s" in prm:
            self._dropout_after = float(prm["dropout_after_s"])

    def _on_params(self, params: list[Parameter]) -> SetParametersResult:
        changes = {p.name: p.value for p in params}
        try:
            with self._lock:
                self._apply_faults(changes)
                if changes.get("unplug_s", 0.0) > 0.0:
                    self._unplug_until = time.monotonic() + float(changes["unplug_s"])
                    for name, ep in self.endpoints.items():
                        ep.unplug()
                        self.gateways[name].close()
                    self.get_logger().warning(f"unplugged every gateway for {changes['unplug_s']:.1f} s")
        except SimulationError as err:
            return SetParametersResult(successful=False, reason=str(err))
        return SetParametersResult(successful=True)

    def _write_ports(self) -> None:
        ports = {name: ep.url for name, ep in self.endpoints.items()}
        for name, url in ports.items():
            self.get_logger().info(f"gateway {name}: {url}")
        if self.p["ports_file"]:
            write_ports_file(self.p["ports_file"], ports)

    # ------------------------------------------------------------ simulation thread
    def _run(self) -> None:
        last_phys = time.monotonic()
        last_world = last_phys
        try:
            while not self._stop.is_set():
                fds = [ep.fileno() for ep in self.endpoints.values() if ep.plugged and ep.fileno() >= 0]
                try:
                    select.select(fds, [], [], 0.001)
                except (OSError, ValueError):
                    time.sleep(0.001)
                wall = time.monotonic()
                now = wall - self._t0
                with self._lock:
                    if self._unplug_until and wall >= self._unplug_until:
                        self._unplug_until = 0.0
                        for ep in self.endpoints.values():
                            ep.plug()
                        self._write_ports()
                        self.set_parameters([Parameter("unplug_s", value=0.0)])
                    if self._dropout and now >= self._dropout_after:
                        for m in self._dropout:
                            if self.modules[m].online:
                                self.modules[m].online = False
                                self.get_logger().warning(f"module {m} dropped out (silent)")
                    for m, mod in self.modules.items():
                        if not mod.online and m not in self._dropout:
                            mod.online = True
                    for name, ep in self.endpoints.items():
                        gw = self.gateways[name]
                        is_open = ep.plugged and ep.peer_open()
                        if is_open and not gw.is_open:
                            gw.open(now)
                        elif not is_open and gw.is_open:
                            gw.close()
                        if gw.is_open:
                            data = ep.read()
                            if data:
                                gw.receive(data, now)
                    while wall - last_phys >= self.PHYSICS_DT:
                        last_phys += self.PHYSICS_DT
                        for mod in self.modules.values():
                            mod.step(self.PHYSICS_DT)
                    if wall - last_world >= self.WORLD_DT:
                        last_world = wall
                        events = self.world.step(now, {m: mod.theta for m, mod in self.modules.items()},
                                                 {m: mod.magnets for m, mod in self.modules.items()})
                        for e in events:
                            self.get_logger().info(f"{e.kind} {e.connection} {e.detail}")
                    for name, ep in self.endpoints.items():
                        gw = self.gateways[name]
                        gw.advance(now)
                        out = gw.transmit(now)
                        if out and gw.is_open:
                            ep.write(out)
        except Exception as err:  # keep the failure visible in the log, never hang silently
            self.get_logger().fatal(f"simulation thread died: {err!r}")
            raise

    # ------------------------------------------------------------ ground truth
    def _publish_truth(self) -> None:
        noise = self.p["camera_noise_mm"]
        with self._lock:
            frames = {m: f.copy() for m, f in self.world.frames.items()}
            conns = sorted(self.world.connections)
            thetas = {m: mod.theta for m, mod in self.modules.items()}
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
        key = frozenset(conns)
        wall = time.monotonic()
        if key != self._last_latches or wall - self._last_latch_pub > 1.0:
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

    def close(self) -> None:
        """Stop the sim thread and close the endpoints."""
        self._stop.set()
        self._thread.join(timeout=2.0)
        for ep in self.endpoints.values():
            ep.unplug()
            if isinstance(ep, TcpEndpoint):
                ep.close()


def main(args: list[str] | None = None) -> None:
    """Entry point of `fake_hardware`."""
    rclpy.init(args=args if args is not None else sys.argv)
    node: FakeHardware | None = None
    executor = SingleThreadedExecutor()
    try:
        node = FakeHardware()
        executor.add_node(node)
        executor.spin()
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except (DriverError, Exception) as err:
        rclpy.logging.get_logger("fake_hardware").fatal(f"{type(err).__name__}: {err}")
        sys.exit(1)
    finally:
        executor.shutdown(timeout_sec=2.0)
        if node is not None:
            node.close()
            node.destroy_node()
        rclpy.try_shutdown()
