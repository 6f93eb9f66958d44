"""Driver nodes: one ModuleDriver per module (namespace /rhomorph/module_N) on a shared GatewayLink.

Executables: `driver` (one module, its own link) and `fleet` (every module of a fleet file,
one link per gateway, all nodes in one process; see `_spin` for the threads).
"""
from __future__ import annotations

import gc
import math
import sys
import threading
import time
from collections.abc import Callable, Sequence

import rclpy
from builtin_interfaces.msg import Time
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from rclpy.event_handler import PublisherEventCallbacks, SubscriptionEventCallbacks
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import JointState

from rhomorph_msgs.msg import MagnetCommand, ModuleTelemetry, ServoCommand

from . import cdr
from . import conversions as cv
from . import protocol as p
from .command_thread import CommandThread, PeriodicThread, ThreadServedCallbackGroup
from .control import Calibration, ControllerConfig, ThetaController, validate_theta_target
from .errors import CommandRejectedError, DriverError, FleetConfigError
from .fleet_config import DriverFleetConfig, GatewayConfig, load_driver_config, read_ports_file
from .link import GatewayLink, LinkConfig
from .params import LINK_PARAMS, MODULE_PARAMS, declare

SENSOR_QOS = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.VOLATILE)
COMMAND_QOS = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.VOLATILE)

DIAG_CHUNK = 8  # module statuses per DiagnosticArray of a fleet process
OK, WARN, ERROR, STALE = DiagnosticStatus.OK, DiagnosticStatus.WARN, DiagnosticStatus.ERROR, DiagnosticStatus.STALE


def received_monotonic(info: object) -> float:
    """time.monotonic() at which the middleware received a message (rclpy message info).

    The command latency is counted from there, not from the callback's start, so the time a
    message waits in the process for the executor counts too. Falls back to "now" when the
    RMW gives no reception time.
    """
    now_mono, now_ns = time.monotonic(), time.time_ns()
    received = info.get("received_timestamp", 0) if isinstance(info, dict) else 0
    if not received or received > now_ns:
        return now_mono
    return now_mono - (now_ns - received) * 1e-9


_LAYOUT_VERDICTS: dict[tuple[int, int], bool] = {}


def _layout_agrees(module_id: int, js_pack: cdr.JointStatePacker, tel_pack: cdr.TelemetryPacker) -> bool:
    """cv.packers_agree, once per layout: the CDR layout depends only on the lengths of the
    frame id and the joint name (1.1 ms a check, 100 drivers in one fleet process)."""
    key = (len(f"module_{module_id}"), len(cv.joint_name(module_id)))
    if key not in _LAYOUT_VERDICTS:
        _LAYOUT_VERDICTS[key] = cv.packers_agree(module_id, js_pack, tel_pack)
    return _LAYOUT_VERDICTS[key]


class ModuleDriver(Node):
    """One module: θ / telemetry publisher, servo and magnet command subscriber, θ loop, diagnostics."""

    def __init__(self, link: GatewayLink, module_id: int | None = None,
                 parameter_overrides: Sequence[Parameter] = (), declare_link_params: bool = False,
                 context: rclpy.context.Context | None = None) -> None:
        ns = f"/rhomorph/module_{module_id}" if module_id is not None else None
        super().__init__("driver", namespace=ns, parameter_overrides=list(parameter_overrides), context=context)
        self.link_params = declare(self, LINK_PARAMS) if declare_link_params else {}
        prm = declare(self, MODULE_PARAMS)
        self.module_id = int(prm["module_id"])
        self.calibration = Calibration(int(prm["zero_offset_count"]), int(prm["direction"]),
                                       int(prm["counts_per_turn"]))
        self.controller = ThetaController(config=ControllerConfig(
            tolerance=math.radians(prm["tolerance_deg"]), aim=math.radians(min(0.2, 0.4 * prm["tolerance_deg"])),
            slack_counts=float(prm["slack_counts"]), timeout_s=float(prm["control_timeout_s"])))
        self._stale_timeout = float(prm["stale_timeout_s"])
        self._low_battery = float(prm["low_battery_v"])
        self._lock = threading.Lock()
        self._link = link
        self._tel: p.Telemetry | None = None
        self._theta = math.nan
        self._pending_target: tuple[float, float] | None = None
        self._speed = 0  # servo speed [counts/s] of the current target (0 = module default)
        self._last_seq: int | None = None
        self._tel_count = 0
        self._snap = (time.monotonic(), 0, 0, 0)
        self._brownout = False
        self.refusals = 0
        self.last_refusal = ""
        self.commands_failed = 0
        self._last_failure = ""
        self._pub_lock = threading.Lock()
        self.command_thread: CommandThread | None = None  # set by _spin
        self._js_msg = JointState()
        self._tel_msg = ModuleTelemetry()
        self._link_key: tuple[object, int] = (object(), -1)
        self._link_msg = cv.link_stats(None, 0)
        self._link_tuple = cv.link_tuple(self._link_msg)
        # both per-telemetry messages as pre-compiled CDR (see cdr.py), if the middleware's own
        # serialiser agrees; otherwise message objects
        frame = f"module_{self.module_id}"
        self._js_pack = cdr.JointStatePacker(frame, cv.joint_name(self.module_id))
        self._tel_pack = cdr.TelemetryPacker(frame)
        self._raw = _layout_agrees(self.module_id, self._js_pack, self._tel_pack)
        if not self._raw:
            self.get_logger().warning("the middleware serialises JointState / ModuleTelemetry differently "
                                      "from rhomorph_driver.cdr: publishing message objects (slower)")
        # No QoS-event handlers: each is a waitable the executor re-walks (in Python) on every
        # wake-up, ~1 ms per wake-up for a 20-module fleet. The peers' own handlers still
        # report incompatible QoS.
        pub_ev, sub_ev = (PublisherEventCallbacks(use_default_callbacks=False),
                          SubscriptionEventCallbacks(use_default_callbacks=False))
        self._joint_pub = self.create_publisher(JointState, "joint_states", SENSOR_QOS, event_callbacks=pub_ev)
        self._tel_pub = self.create_publisher(ModuleTelemetry, "telemetry", SENSOR_QOS, event_callbacks=pub_ev)
        self._diag_pub = self.create_publisher(DiagnosticArray, "/diagnostics", 10, event_callbacks=pub_ev)
        # served by a CommandThread (see command_thread.py), not by the executor
        group = ThreadServedCallbackGroup()
        self.command_subscriptions = [
            self.create_subscription(ServoCommand, "servo_command", self._on_servo, COMMAND_QOS,
                                     event_callbacks=sub_ev, callback_group=group),
            self.create_subscription(MagnetCommand, "magnet_command", self._on_magnet, COMMAND_QOS,
                                     event_callbacks=sub_ev, callback_group=group)]
        # published by a PeriodicThread (see _spin), not an executor timer
        self.diagnostics_period_s = float(prm["diagnostics_period_s"])
        self.get_logger().info(f"module {self.module_id} on gateway {link.name} "
                               f"(calibration zero {self.calibration.zero_offset_count}, "
                               f"direction {self.calibration.direction})")

    # ------------------------------------------------------------ commands
    def _refuse(self, why: str) -> None:
        with self._lock:
            self.refusals += 1
            self.last_refusal = why
        self.get_logger().error(f"module {self.module_id}: command refused: {why}")

    def _on_servo(self, msg: ServoCommand, info: object) -> None:
        t_in = received_monotonic(info)
        try:
            self.controller_validate(msg.target_theta, msg.max_speed)
        except CommandRejectedError as err:
            self._refuse(str(err))
            return
        with self._lock:
            if self._tel is None:
                self._pending_target = (msg.target_theta, msg.max_speed)
                self.get_logger().info(f"module {self.module_id}: θ target {math.degrees(msg.target_theta):.2f}° "
                                       "held until the first telemetry")
                return
            self._start_target(msg.target_theta, msg.max_speed, t_in)

    @staticmethod
    def controller_validate(target: float, max_speed: float) -> None:
        """Raise CommandRejectedError for a bad θ target [rad] / speed [rad/s]."""
        validate_theta_target(target, max_speed)

    def _start_target(self, target: float, max_speed: float, t_in: float) -> None:
        """Called with the lock held and telemetry known."""
        assert self._tel is not None
        servo = self.controller.start(target, self._theta, self._tel.servo_position, time.monotonic())
        self._speed = self.controller.speed_counts(max_speed, self._theta)
        self._link.send(self.module_id, p.ServoTarget(servo, self._speed), self._on_done, t_request=t_in)

    def _on_done(self, ok: bool, why: str) -> None:
        if not ok and not why.startswith("superseded"):
            with self._lock:
                self.commands_failed += 1
                self._last_failure = why
            self.get_logger().warning(f"module {self.module_id}: command failed: {why}")

    def _on_magnet(self, msg: MagnetCommand, info: object) -> None:
        t_in = received_monotonic(info)
        try:
            actions = cv.magnet_actions(msg)
        except CommandRejectedError as err:
            self._refuse(str(err))
            return
        if all(a == p.MagnetAction.KEEP for a in actions):
            self.get_logger().info(f"module {self.module_id}: magnet command keeps every connector: nothing sent")
            return
        self._link.send(self.module_id, p.MagnetCmd(actions), self._on_done, t_request=t_in, supersede=False)

    # ------------------------------------------------------------ telemetry
    def on_telemetry(self, tel: p.Telemetry, t_rx: float) -> None:
        """A new telemetry frame of this module (I/O thread): calibrate, close the θ loop, publish."""
        theta = self.calibration.theta(tel.raw_count)
        send: int | None = None
        with self._lock:
            if self._last_seq is not None and tel.sequence < self._last_seq and self._last_seq - tel.sequence < 2 ** 31:
                self._brownout = True
                self.get_logger().warning(f"module {self.module_id}: telemetry sequence went back "
                                          f"({self._last_seq} -> {tel.sequence}): module reset")
            self._last_seq = tel.sequence
            self._tel_count += 1
            self._tel = tel
            self._theta = theta
            if self._pending_target is not None:
                target, speed = self._pending_target
                self._pending_target = None
                self._start_target(target, speed, time.monotonic())
            else:
                send = self.controller.update(theta, tel.servo_position, tel.servo_target, t_rx)
            target = self.controller.target
            reached = self.controller.reached
            flags = tel.flags | (p.FLAG_BROWNOUT if self._brownout else 0)
            self._brownout = False
        if send is not None:
            self._link.send(self.module_id, p.ServoTarget(send, self._speed), self._on_done)
        try:
            self._publish(tel, theta, target, reached, flags)
        except Exception:
            if self.context.ok():
                raise
            # Ctrl-C: the context shut down while the link still delivers telemetry (the link
            # stops after the executor); there is nothing left to publish to

    def _publish(self, tel: p.Telemetry, theta: float, target: float, reached: bool, flags: int) -> None:
        with self._pub_lock:
            clock = self.get_clock()
            # a ROS clock without a sim-time override is the system clock: time_ns is ~40x
            # cheaper than Clock.now() (use_sim_time switches the override on)
            ns = clock.now().nanoseconds if clock.ros_time_is_active else time.time_ns()
            status = self._link.module_status.get(self.module_id)
            corrupt = self._link.corrupt_frames
            if status is not self._link_key[0] or corrupt != self._link_key[1]:
                self._link_key = (status, corrupt)
                self._link_msg = cv.link_stats(status, corrupt)
                self._link_tuple = cv.link_tuple(self._link_msg)
            if math.isfinite(self._link_msg.quality) and self._link_msg.quality < 0.5:
                flags |= ModuleTelemetry.FAULT_RADIO
            sec, nanosec = divmod(ns, 1_000_000_000)
            if self._raw:
                self._joint_pub.publish(self._js_pack.pack(sec, nanosec, theta))
                self._tel_pub.publish(self._tel_pack.pack(
                    sec, nanosec, self.module_id, tel.sequence, theta, tel.raw_count, tel.servo_position,
                    target, reached, tel.magnets, tel.battery_mv / 1000.0, self._link_tuple, flags))
                return
            stamp = Time(sec=sec, nanosec=nanosec)
            self._joint_pub.publish(cv.joint_state(self.module_id, theta, stamp, self._js_msg))
            self._tel_pub.publish(cv.telemetry_msg(self.module_id, tel, theta, tel.sequence, target, reached,
                                                   flags, self._link_msg, stamp, self._tel_msg))

    # ------------------------------------------------------------ diagnostics
    def publish_diagnostics(self) -> None:
        """Publish this module's DiagnosticArray (one status)."""
        arr = DiagnosticArray()
        arr.header.stamp = self.get_clock().now().to_msg()
        arr.status = [self.diagnostic_status()]
        self._diag_pub.publish(arr)

    def diagnostic_status(self) -> DiagnosticStatus:
        """This module's diagnostics; also republishes stale telemetry flagged FAULT_STALE."""
        age = self._link.seconds_since_telemetry(self.module_id)
        stale = age > self._stale_timeout
        with self._lock:
            tel, theta = self._tel, self._theta
            target, reached, failed = self.controller.target, self.controller.reached, self.controller.failed
            refusals, last_refusal = self.refusals, self.last_refusal
            cmd_failed, last_failure = self.commands_failed, self._last_failure
        if stale and tel is not None:
            # keep consumers informed: last values, flagged stale
            self._publish(tel, theta, target, reached, tel.flags | ModuleTelemetry.FAULT_STALE)
        values: dict[str, object] = {
            "theta_deg": f"{math.degrees(theta):.2f}" if math.isfinite(theta) else "nan",
            "target_deg": f"{math.degrees(target):.2f}" if math.isfinite(target) else "idle",
            "target_reached": reached, "telemetry_age_s": f"{age:.3f}", "gateway": self._link.name,
            "port": self._link.port, "link_connected": self._link.connected.is_set(),
            "refused_commands": refusals, "last_refusal": last_refusal,
            "failed_commands": cmd_failed, "last_failure": last_failure,
            "corrupt_frames": self._link.corrupt_frames,
            "command_thread": self.command_thread.scheduling if self.command_thread else "none",
        }
        if tel is not None:
            values.update(raw_count=tel.raw_count, servo_position=tel.servo_position,
                          battery_v=f"{tel.battery_mv / 1000:.2f}", fault_flags=tel.flags)
        status = self._link.module_status.get(self.module_id)
        quality = cv.link_stats(status, 0).quality
        values["radio_quality"] = f"{quality:.3f}"
        now = time.monotonic()
        st = self._link.stats
        snap = (now, self._tel_count, st.bytes_rx, st.bytes_tx)
        prev, self._snap = self._snap, snap
        dt = max(1e-6, now - prev[0])
        values["telemetry_hz"] = f"{(snap[1] - prev[1]) / dt:.2f}"
        values["link_rx_Bps"] = f"{(snap[2] - prev[2]) / dt:.0f}"
        values["link_tx_Bps"] = f"{(snap[3] - prev[3]) / dt:.0f}"
        gws = self._link.gateway_status
        values["radio_utilisation"] = f"{gws.radio_utilisation_permille / 1000:.3f}" if gws else "nan"
        n_lat, p50, p99, p99_direct = self._link.latency_summary()
        values["cmd_latency_n"] = n_lat
        values["cmd_deferred"] = self._link.stats.deferred_writes
        values["cmd_latency_direct_p99_ms"] = f"{p99_direct * 1e3:.3f}"
        values["cmd_latency_p50_ms"] = f"{p50 * 1e3:.3f}"
        values["cmd_latency_p99_ms"] = f"{p99 * 1e3:.3f}"
        values["cmd_latency_hist"] = " ".join(f"{b}:{c}" for b, c in sorted(self._link.latency_histogram().items()))
        if not self._link.connected.is_set():
            level, msg = ERROR, f"gateway {self._link.name} not connected: {self._link.last_error}"
        elif tel is None or stale:
            level, msg = STALE, f"no telemetry for {age:.2f} s"
        elif tel.flags & (p.FLAG_ENCODER | p.FLAG_SERVO_STALL):
            level, msg = ERROR, f"module fault flags 0x{tel.flags:x}"
        elif failed:
            level, msg = WARN, failed
        elif tel.battery_mv / 1000.0 < self._low_battery or tel.flags & p.FLAG_LOW_BATTERY:
            level, msg = WARN, f"battery low ({tel.battery_mv / 1000:.2f} V)"
        elif math.isfinite(quality) and quality < 0.5:
            level, msg = WARN, f"radio quality {quality:.2f}"
        elif refusals:
            level, msg = WARN, f"{refusals} command(s) refused; last: {last_refusal}"
        else:
            level, msg = OK, "ok"
        return cv.diagnostic_status(f"rhomorph_driver: module_{self.module_id}",
                                    f"module_{self.module_id}@{self._link.name}", level, msg, values)


# ---------------------------------------------------------------- process wiring

def _candidates(gw: GatewayConfig, ports_file: str, override: str) -> list[str] | object:
    """A callable giving the port candidates of a gateway, re-evaluated on every reconnect."""
    def resolve() -> list[str]:
        if override:
            return [c.strip() for c in override.split(",") if c.strip()]
        if ports_file:
            port = read_ports_file(ports_file).get(gw.name)
            if port:
                return [port]
        return [c.strip() for c in gw.port.split(",") if c.strip()]
    return resolve


def _link_config(params: dict[str, object], baud: int) -> LinkConfig:
    return LinkConfig(baud=baud, hello_timeout_s=float(params["hello_timeout_s"]),  # type: ignore[arg-type]
                      ack_timeout_s=float(params["ack_timeout_s"]),  # type: ignore[arg-type]
                      command_timeout_s=float(params["command_timeout_s"]),  # type: ignore[arg-type]
                      telemetry_period_ms=int(params["telemetry_period_ms"]))  # type: ignore[call-overload]


def _wait_ports_file(path: str, names: Sequence[str], timeout: float, node: Node) -> None:
    """Wait (deadline) until the ports file lists every gateway; warn and continue otherwise."""
    if not path:
        return
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        ports = read_ports_file(path)
        if all(n in ports for n in names):
            return
        time.sleep(0.05)
    node.get_logger().warning(f"ports file {path} does not list {list(names)} after {timeout:.1f} s; "
                              "the links keep retrying")


def _calibration_overrides(cal: Calibration, module_id: int) -> list[Parameter]:
    return [Parameter("module_id", value=module_id),
            Parameter("zero_offset_count", value=cal.zero_offset_count),
            Parameter("direction", value=cal.direction),
            Parameter("counts_per_turn", value=cal.counts_per_turn)]


class FleetProcess:
    """Every module of a fleet file: one GatewayLink per gateway and one ModuleDriver per module."""

    def __init__(self, context: rclpy.context.Context | None = None) -> None:
        self.manager = Node("fleet", namespace="/rhomorph", context=context)
        params = declare(self.manager, LINK_PARAMS)
        self.command_rt_priority = int(params["command_rt_priority"])  # type: ignore[call-overload]
        fleet_file = str(params["fleet_file"])
        if not fleet_file:
            raise FleetConfigError("parameter fleet_file is required")
        self.config: DriverFleetConfig = load_driver_config(fleet_file)
        ports_file = str(params["ports_file"])
        _wait_ports_file(ports_file, [g.name for g in self.config.gateways], float(params["ports_wait_s"]),  # type: ignore[arg-type]
                         self.manager)

        self.links: dict[str, GatewayLink] = {}
        self.drivers: dict[int, ModuleDriver] = {}
        wanted = [g.strip() for g in str(params["gateways"]).split(",") if g.strip()]
        known = [g.name for g in self.config.gateways]
        unknown = sorted(set(wanted) - set(known))
        if unknown:
            raise FleetConfigError(f"parameter gateways names unknown gateways {unknown} (fleet file has {known})")
        for gw in self.config.gateways:
            if wanted and gw.name not in wanted:
                continue
            link = GatewayLink(gw.name, _candidates(gw, ports_file, ""),  # type: ignore[arg-type]
                               _link_config(params, gw.baud), logger=self.manager.get_logger())
            self.links[gw.name] = link
            for mid in gw.modules:
                drv = ModuleDriver(link, mid, _calibration_overrides(self.config.calibration_of(mid), mid),
                                   context=context)
                self.drivers[mid] = drv
            link.add_telemetry_callback(self._route)
        self._diag_pub = self.manager.create_publisher(DiagnosticArray, "/diagnostics", 10)
        period = min((d.diagnostics_period_s for d in self.drivers.values()), default=0.5)
        # Every module once per period, DIAG_CHUNK modules per message spread over the period:
        # converting one array of 32 statuses held the GIL for milliseconds at a stretch, and a
        # command arriving meanwhile waited for it.
        ids = sorted(self.drivers)
        self._diag_chunks = [ids[k:k + DIAG_CHUNK] for k in range(0, len(ids), DIAG_CHUNK)] or [[]]
        self._diag_next = 0
        self.diagnostics_tick_s = period / len(self._diag_chunks)
        for link in self.links.values():
            link.start()

    def publish_diagnostics(self) -> None:
        """One DiagnosticArray with the statuses of the next chunk of modules (every diagnostics_tick_s)."""
        chunk = self._diag_chunks[self._diag_next]
        self._diag_next = (self._diag_next + 1) % len(self._diag_chunks)
        if not chunk:
            return
        arr = DiagnosticArray()
        arr.header.stamp = self.manager.get_clock().now().to_msg()
        arr.status = [self.drivers[m].diagnostic_status() for m in chunk]
        self._diag_pub.publish(arr)

    def _route(self, module: int, tel: p.Telemetry, t_rx: float) -> None:
        drv = self.drivers.get(module)
        if drv is not None:
            drv.on_telemetry(tel, t_rx)

    def nodes(self) -> list[Node]:
        """All nodes of this process."""
        return [self.manager, *self.drivers.values()]

    def close(self) -> None:
        """Stop the links and destroy the nodes."""
        for link in self.links.values():
            link.close()
        for n in self.nodes():
            n.destroy_node()


def _spin(nodes: Sequence[Node], drivers: Sequence[ModuleDriver], diagnostics: Callable[[], None],
          diagnostics_tick_s: float, rt_priority: int = 0) -> None:
    """Spin until shutdown: the drivers' commands on a CommandThread, `diagnostics()` every
    `diagnostics_tick_s` on a PeriodicThread, the rest (parameter services) on an executor,
    which therefore sleeps unless a service is called."""
    commands = CommandThread([s for d in drivers for s in d.command_subscriptions], nodes[0].context,
                             logger=nodes[0].get_logger(), rt_priority=rt_priority)
    periodic = PeriodicThread(diagnostics, diagnostics_tick_s, name="diagnostics", logger=nodes[0].get_logger(),
                              context=nodes[0].context)
    for d in drivers:
        d.command_thread = commands
    executor = SingleThreadedExecutor()
    for n in nodes:
        executor.add_node(n)
    # Everything allocated so far (modules, message classes, the middleware's Python side)
    # lives until exit: move it out of the collector's reach, so a full collection, which
    # walks every tracked object, does not stall a command for milliseconds.
    gc.collect()
    gc.freeze()
    commands.start()
    periodic.start()
    try:
        executor.spin()
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        periodic.stop()
        commands.stop()
        executor.shutdown(timeout_sec=2.0)


def main_fleet(args: list[str] | None = None) -> None:
    """`fleet --ros-args -p fleet_file:=F [-p ports_file:=P]`: every module of a fleet file in one process."""
    sys.setswitchinterval(0.0002)  # hand the GIL over sooner: lower command latency under telemetry load
    rclpy.init(args=args if args is not None else sys.argv)
    fleet: FleetProcess | None = None
    try:
        fleet = FleetProcess()
        _spin(fleet.nodes(), list(fleet.drivers.values()), fleet.publish_diagnostics, fleet.diagnostics_tick_s,
              fleet.command_rt_priority)
    except DriverError as err:
        rclpy.logging.get_logger("rhomorph_fleet").fatal(str(err))
        sys.exit(1)
    finally:
        if fleet is not None:
            fleet.close()
        rclpy.try_shutdown()


def main_driver(args: list[str] | None = None) -> None:
    """`driver --ros-args -p module_id:=N (-p port:=URL | -p fleet_file:=F)`: one module, its own link."""
    sys.setswitchinterval(0.0002)
    rclpy.init(args=args if args is not None else sys.argv)
    node: ModuleDriver | None = None
    link: GatewayLink | None = None
    try:
        probe = Node("driver_setup")
        lp = declare(probe, LINK_PARAMS)
        mid = int(probe.declare_parameter("module_id", 1).value)
        probe.destroy_node()
        overrides: list[Parameter] = []
        baud = int(lp["baud"])  # type: ignore[call-overload]
        if lp["fleet_file"]:
            cfg = load_driver_config(str(lp["fleet_file"]))
            gw = cfg.gateway_of(mid)
            baud = gw.baud
            overrides = _calibration_overrides(cfg.calibration_of(mid), mid)
        elif lp["port"]:
            gw = GatewayConfig("gw", str(lp["port"]), baud, (mid,))
        else:
            raise FleetConfigError("set parameter port or fleet_file")
        link = GatewayLink(gw.name, _candidates(gw, str(lp["ports_file"]), str(lp["port"])),  # type: ignore[arg-type]
                           _link_config(lp, baud), logger=rclpy.logging.get_logger("rhomorph_driver.link"))
        node = ModuleDriver(link, mid, overrides, declare_link_params=True)
        drv = node
        link.add_telemetry_callback(lambda m, t, r: drv.on_telemetry(t, r) if m == drv.module_id else None)
        link.start()
        _spin([node], [node], node.publish_diagnostics, node.diagnostics_period_s,
              int(lp["command_rt_priority"]))  # type: ignore[call-overload]
    except DriverError as err:
        rclpy.logging.get_logger("rhomorph_driver").fatal(str(err))
        sys.exit(1)
    finally:
        if link is not None:
            link.close()
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown()


if __name__ == "__main__":  # pragma: no cover
    main_fleet()
