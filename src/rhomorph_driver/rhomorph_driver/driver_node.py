"""The driver node: one ModuleDriver per module (namespace /rhomorph/module_N) on a shared GatewayLink.

Its process: fleet_process (every module of a fleet file, the threads); its diagnostics
levels: diagnostics; the executables: main.
"""
from __future__ import annotations

import math
import threading
import time
from collections.abc import Sequence

import rclpy
from builtin_interfaces.msg import Time
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from rclpy.event_handler import PublisherEventCallbacks, SubscriptionEventCallbacks
from rclpy.node import Node
from rclpy.parameter import Parameter
from rhomorph_common import topics
from rhomorph_common.params import declare
from rhomorph_common.qos import COMMAND_QOS, SENSOR_QOS
from rhomorph_common.threads import CommandThread, ThreadServedCallbackGroup, received_monotonic
from sensor_msgs.msg import JointState

from rhomorph_msgs.msg import MagnetCommand, ModuleTelemetry, ServoCommand

from . import cdr
from . import conversions as cv
from . import protocol as p
from .control import Calibration, ControllerConfig, ThetaController, validate_theta_target
from .diagnostics import module_level
from .errors import CommandRejectedError
from .link import CommandOutcome, GatewayLink
from .params import LINK_PARAMS, MODULE_PARAMS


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

    def __init__(self, link: GatewayLink | None, module_id: int | None = None,
                 parameter_overrides: Sequence[Parameter] = (), declare_link_params: bool = False,
                 context: rclpy.context.Context | None = None, active: bool = True) -> None:
        """`link` None: no link yet (a lifecycle driver attaches its own on configure); the
        driver is `active` (publishes, takes commands) only with a link."""
        ns = topics.module_namespace(module_id) if module_id is not None else None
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
        self._active = active and link is not None
        self._tel: p.Telemetry | None = None
        self._theta = math.nan
        self._pending_target: tuple[float, float] | None = None
        self._loop_epoch = -1  # the link's epoch when the θ loop's target was set
        self._speed = 0  # servo speed [counts/s] of the current target (0 = module default)
        self._last_seq: int | None = None
        self._tel_count = 0
        self._snap = (time.monotonic(), 0, 0, 0)
        self._brownout = False
        self.refusals = 0
        self.last_refusal = ""
        self.commands_failed = 0
        self._last_failure = ""
        # Guards the two above, and nothing else is taken while it is held. A command's outcome
        # (_on_done) can arrive in the thread that sent it, inside link.send, while that thread
        # holds self._lock (a θ target while the link is down fails at once), or from the link's
        # thread while it holds the link's lock: with self._lock there, the command thread
        # deadlocked, and Ctrl-C then hung in set_active(False).
        self._failure_lock = threading.Lock()
        self._pub_lock = threading.Lock()
        self.command_thread: CommandThread | None = None  # set by fleet_process.spin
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
        self._joint_pub = self.create_publisher(JointState, topics.JOINT_STATES, SENSOR_QOS, event_callbacks=pub_ev)
        self._tel_pub = self.create_publisher(ModuleTelemetry, topics.TELEMETRY, SENSOR_QOS, event_callbacks=pub_ev)
        self._diag_pub = self.create_publisher(DiagnosticArray, topics.DIAGNOSTICS, 10, event_callbacks=pub_ev)
        # served by a CommandThread (see rhomorph_common.threads), not by the executor
        group = ThreadServedCallbackGroup()
        self.command_subscriptions = [
            self.create_subscription(ServoCommand, topics.SERVO_COMMAND, self._on_servo, COMMAND_QOS,
                                     event_callbacks=sub_ev, callback_group=group),
            self.create_subscription(MagnetCommand, topics.MAGNET_COMMAND, self._on_magnet, COMMAND_QOS,
                                     event_callbacks=sub_ev, callback_group=group)]
        # published by a PeriodicThread (see fleet_process.spin), not an executor timer
        self.diagnostics_period_s = float(prm["diagnostics_period_s"])
        self.get_logger().info(f"module {self.module_id}"
                               + (f" on gateway {link.name}" if link is not None else "")
                               + f" (calibration zero {self.calibration.zero_offset_count}, "
                               f"direction {self.calibration.direction})")

    # ------------------------------------------------------------ lifecycle
    @property
    def link(self) -> GatewayLink:
        """The link this driver talks through (RuntimeError before one is attached)."""
        if self._link is None:
            raise RuntimeError(f"module {self.module_id}: no link attached (driver not configured)")
        return self._link

    def attach(self, link: GatewayLink) -> None:
        """Talk through `link` from now on (inactive until set_active(True))."""
        with self._lock:
            self._link = link

    def detach(self) -> None:
        """Forget the link (after set_active(False)); what it reported is kept for nobody."""
        with self._lock:
            self._active = False
            self._link = None
            self._tel = None
            self._theta = math.nan
            self._pending_target = None
            self._last_seq = None

    @property
    def active(self) -> bool:
        """Publishing telemetry and taking commands."""
        return self._active

    def set_active(self, active: bool) -> None:
        """Activate (publish telemetry, take commands) or deactivate: an inactive driver
        publishes nothing and refuses commands, and its θ loop stops with the module held
        where it is (SERVO_HOLD; no correction follows), so that nothing moves unsupervised."""
        with self._lock:
            if active and self._link is None:
                raise RuntimeError(f"module {self.module_id}: cannot activate without a link")
            # (not at exit: a context that shut down (Ctrl-C) carries no more commands)
            was_moving = self._active and not active and self.controller.active and self.context.ok()
            if not active:
                self.controller.stop()
                self._pending_target = None
            self._active = active
        with self._pub_lock:
            pass  # a publication under way when deactivated has finished; none starts from now on
        if was_moving:
            self.link.send(self.module_id, p.ServoHold(), self._on_done)

    # ------------------------------------------------------------ commands
    def _refuse(self, why: str) -> None:
        with self._lock:
            self.refusals += 1
            self.last_refusal = why
        self.get_logger().error(f"module {self.module_id}: command refused: {why}")

    def _refuse_inactive(self) -> bool:
        if self._active:
            return False
        self._refuse("driver inactive (lifecycle state not active): command not sent")
        return True

    def _on_servo(self, msg: ServoCommand, info: object) -> None:
        t_in = received_monotonic(info)
        if self._refuse_inactive():
            return
        if msg.mode == ServoCommand.MODE_HOLD:
            self.hold(t_in)
            return
        if msg.mode != ServoCommand.MODE_TARGET:
            self._refuse(f"servo command mode {msg.mode} is not MODE_TARGET (0) or MODE_HOLD (1)")
            return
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

    def hold(self, t_in: float | None = None) -> None:
        """MODE_HOLD, "stop where you are": the θ loop stops (no correction follows) and the
        module gets SERVO_HOLD, which holds the servo where the module measures it. No target
        is computed here, so a hold delivered late (after an outage) never moves to a stale θ;
        it waits for a lost link, unlike a target (see GatewayLink.is_safe)."""
        with self._lock:
            self.controller.stop()
            self._pending_target = None
        self.link.send(self.module_id, p.ServoHold(), self._on_done, t_request=t_in)

    @staticmethod
    def controller_validate(target: float, max_speed: float) -> None:
        """Raise CommandRejectedError for a bad θ target [rad] / speed [rad/s]."""
        validate_theta_target(target, max_speed)

    def _start_target(self, target: float, max_speed: float, t_in: float) -> None:
        """Called with the lock held and telemetry known."""
        assert self._tel is not None
        link = self.link
        servo = self.controller.start(target, self._theta, self._tel.servo_position, time.monotonic())
        self._loop_epoch = link.epoch
        self._speed = self.controller.speed_counts(max_speed, self._theta)
        link.send(self.module_id, p.ServoTarget(servo, self._speed), self._on_done, t_request=t_in)

    def _on_done(self, outcome: CommandOutcome, why: str) -> None:
        if outcome not in (CommandOutcome.ACKNOWLEDGED, CommandOutcome.SUPERSEDED):
            with self._failure_lock:  # not self._lock: see __init__
                self.commands_failed += 1
                self._last_failure = why
            self.get_logger().warning(f"module {self.module_id}: command failed: {why}")

    def _on_magnet(self, msg: MagnetCommand, info: object) -> None:
        t_in = received_monotonic(info)
        if self._refuse_inactive():
            return
        try:
            actions = cv.magnet_actions(msg)
        except CommandRejectedError as err:
            self._refuse(str(err))
            return
        if all(a == p.MagnetAction.KEEP for a in actions):
            self.get_logger().info(f"module {self.module_id}: magnet command keeps every connector: nothing sent")
            return
        self.link.send(self.module_id, p.MagnetCmd(actions), self._on_done, t_request=t_in, supersede=False)

    # ------------------------------------------------------------ telemetry
    def on_telemetry(self, tel: p.Telemetry, t_rx: float) -> None:
        """A new telemetry frame of this module (I/O thread): calibrate, close the θ loop, publish."""
        theta = self.calibration.theta(tel.raw_count)
        send: int | None = None
        link = self._link
        if link is None:
            return
        with self._lock:
            if self._last_seq is not None and tel.sequence < self._last_seq and self._last_seq - tel.sequence < 2 ** 31:
                self._brownout = True
                self.controller.forget_slack()
                self.get_logger().warning(f"module {self.module_id}: telemetry sequence went back "
                                          f"({self._last_seq} -> {tel.sequence}): module reset")
            self._last_seq = tel.sequence
            self.controller.track(tel.servo_position)  # the slack, also while no target is tracked
            self._tel_count += 1
            self._tel = tel
            self._theta = theta
            if not self._active:
                return  # inactive: the state is kept fresh for the activation, nothing is published
            if self._pending_target is not None:
                target, speed = self._pending_target
                self._pending_target = None
                self._start_target(target, speed, time.monotonic())
            elif self.controller.active and self._loop_epoch != link.epoch:
                # the link was lost (or the gateway reset) since this target was set: its
                # commands were dropped, not replayed; no correction from a stale target either
                self.controller.stop()
                self.get_logger().warning(f"module {self.module_id}: θ loop stopped: the link was "
                                          "lost since its target was set")
            else:
                send = self.controller.update(theta, tel.servo_position, tel.servo_target, t_rx)
            target = self.controller.target
            reached = self.controller.reached
            flags = cv.fault_flags(tel.flags | (p.FLAG_BROWNOUT if self._brownout else 0))
            self._brownout = False
        if send is not None:
            link.send(self.module_id, p.ServoTarget(send, self._speed), self._on_done)
        try:
            self._publish(tel, theta, target, reached, flags)
        except Exception:
            if self.context.ok():
                raise
            # Ctrl-C: the context shut down while the link was delivering this telemetry (the
            # link stops on the same shutdown); there is nothing left to publish to

    def _publish(self, tel: p.Telemetry, theta: float, target: float, reached: bool, flags: int) -> None:
        with self._pub_lock:
            link = self._link
            if not self._active or link is None:
                return
            clock = self.get_clock()
            # a ROS clock without a sim-time override is the system clock: time_ns is ~40x
            # cheaper than Clock.now() (use_sim_time switches the override on)
            ns = clock.now().nanoseconds if clock.ros_time_is_active else time.time_ns()
            status = link.module_status.get(self.module_id)
            corrupt = link.corrupt_frames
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
        link = self.link
        age = link.seconds_since_telemetry(self.module_id)
        stale = age > self._stale_timeout
        with self._lock:
            tel, theta = self._tel, self._theta
            target, reached, failed = self.controller.target, self.controller.reached, self.controller.failed
            refusals, last_refusal = self.refusals, self.last_refusal
        with self._failure_lock:
            cmd_failed, last_failure = self.commands_failed, self._last_failure
        if stale and tel is not None:
            # keep consumers informed: last values, flagged stale
            self._publish(tel, theta, target, reached, cv.fault_flags(tel.flags) | ModuleTelemetry.FAULT_STALE)
        values: dict[str, object] = {
            "theta_deg": f"{math.degrees(theta):.2f}" if math.isfinite(theta) else "nan",
            "target_deg": f"{math.degrees(target):.2f}" if math.isfinite(target) else "idle",
            "target_reached": reached, "telemetry_age_s": f"{age:.3f}", "gateway": link.name,
            "port": link.port, "link_connected": link.connected.is_set(),
            "refused_commands": refusals, "last_refusal": last_refusal,
            "failed_commands": cmd_failed, "last_failure": last_failure,
            "corrupt_frames": link.corrupt_frames,
            "command_thread": self.command_thread.scheduling if self.command_thread else "none",
        }
        if tel is not None:
            values.update(raw_count=tel.raw_count, servo_position=tel.servo_position,
                          battery_v=f"{tel.battery_mv / 1000:.2f}", fault_flags=tel.flags)
        status = link.module_status.get(self.module_id)
        quality = cv.link_stats(status, 0).quality
        values["radio_quality"] = f"{quality:.3f}"
        now = time.monotonic()
        st = link.stats
        snap = (now, self._tel_count, st.bytes_rx, st.bytes_tx)
        prev, self._snap = self._snap, snap
        dt = max(1e-6, now - prev[0])
        values["telemetry_hz"] = f"{(snap[1] - prev[1]) / dt:.2f}"
        values["link_rx_Bps"] = f"{(snap[2] - prev[2]) / dt:.0f}"
        values["link_tx_Bps"] = f"{(snap[3] - prev[3]) / dt:.0f}"
        gws = link.gateway_status
        values["radio_utilisation"] = f"{gws.radio_utilisation_permille / 1000:.3f}" if gws else "nan"
        n_lat, p50, p99, p99_direct = link.latency_summary()
        values["cmd_latency_n"] = n_lat
        values["cmd_deferred"] = link.stats.deferred_writes
        values["cmd_latency_direct_p99_ms"] = f"{p99_direct * 1e3:.3f}"
        values["cmd_latency_p50_ms"] = f"{p50 * 1e3:.3f}"
        values["cmd_latency_p99_ms"] = f"{p99 * 1e3:.3f}"
        values["cmd_latency_hist"] = " ".join(f"{b}:{c}" for b, c in sorted(link.latency_histogram().items()))
        level, msg = module_level(
            connected=link.connected.is_set(), gateway=link.name, last_error=link.last_error,
            tel=tel, stale=stale, age_s=age, failed=failed, low_battery_v=self._low_battery, quality=quality,
            refusals=refusals, last_refusal=last_refusal)
        return cv.diagnostic_status(f"rhomorph_driver: module_{self.module_id}",
                                    f"module_{self.module_id}@{link.name}", level, msg, values)
