"""`planner`: the /rhomorph/reconfigure action server (Algorithm 1 on the fleet).

Thin node: parameters, topics and the action; the dry run is algorithm.Planner, the
motion is executor.Executor over a FleetIO implemented here with the per-module topics.
Every goal is accepted, proven on the model, and aborted with its ERROR_* code before
anything moves when the model says no (a ROS goal rejection cannot carry a reason).
"""
from __future__ import annotations

import dataclasses

import math
import threading
import time
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import rclpy
from rclpy._rclpy_pybind11 import RCLError
from rclpy.action import ActionServer, CancelResponse, GoalResponse
from rclpy.action.server import ServerGoalHandle
from rclpy.callback_groups import MutuallyExclusiveCallbackGroup, ReentrantCallbackGroup
from rclpy.executors import MultiThreadedExecutor
from rclpy.node import Node
from rclpy.exceptions import InvalidParameterTypeException, InvalidParameterValueException
from rhomorph_common import topics
from rhomorph_common.params import ParamSpec, declare
from rhomorph_common.qos import COMMAND_QOS, LATCHED_QOS, SENSOR_QOS
from rhomorph_common.shutdown import exit_if_teardown_hangs, node_main

from rhomorph_common.threads import CommandThread, ThreadServedCallbackGroup
from rhomorph_kinematics.configuration import Configuration, Connection, load_slack_counts
from rhomorph_kinematics.errors import KinematicsError
from rhomorph_kinematics.mechanics import CableModel
from rhomorph_msgs import msg as rm
from rhomorph_msgs.action import Reconfigure

from . import conversions
from .algorithm import Planner, PlannerSettings
from .errors import ErrorCode, PlannerError, PlanningError
from .fleet_io import ExecutionSettings, Feedback, FkOnly, LatchConfirmation, LatchTopic, Magnet, ThetaReading
from .round_executor import RoundExecutor
from .rounds import describe_rounds, plan_rounds
from .search import CANCELED, FOUND, Search, SearchResult
from .target import TargetShape
from .measure import MeasuredConfiguration, compare_reported, measure_configuration
from .persistence import load_configuration, save_configuration


# a servo target the module's telemetry does not show after this long is published again [s]
SERVO_RESEND_S = 0.25
# the executor's own readiness wait never drops below this, so a goal whose fleet measurement
# used the whole budget still sees a telemetry period or two before NOT_READY
READY_FLOOR_S = 0.5
# a goal is refused for a mismatch between the model and the measured fleet only if it lasts
# this long (a latch report or θ of the last goal's final motion may still be in flight) [s]
STATE_SETTLE_S = 1.0

PARAMS: tuple[ParamSpec, ...] = (
    # read at start (read-only): a goal's own limits come with the goal
    ParamSpec("fleet_file", "", "fleet configuration YAML the planner starts from (required)"),
    ParamSpec("state_file", "", "where the current configuration is persisted atomically; if it "
              "exists at start the planner resumes from it ('' = no persistence)"),
    ParamSpec("discard_state", False, "ignore an existing state_file at start: begin from "
              "fleet_file and overwrite it (after ERROR_STATE_MISMATCH, when the fleet was "
              "restarted or rearranged)"),
    ParamSpec("max_speed", 0.5, "default θ speed limit of a morph [rad/s]", 0.01, 5.0),
    ParamSpec("max_speed_limit", 2.0, "largest max_speed a goal may ask for [rad/s]", 0.01, 10.0),
    ParamSpec("theta_tol_deg", 0.5, "θ convergence tolerance [deg]", 0.01, 10.0),
    ParamSpec("deadline_factor", 1.5, "morph deadline = factor × planned duration + margin", 1.0, 10.0),
    ParamSpec("deadline_margin_s", 2.0, "extra time allowed for a morph [s]", 0.1, 60.0),
    ParamSpec("silent_timeout_s", 1.5, "a module without θ for this long is silent [s]", 0.05, 10.0),
    ParamSpec("ready_timeout_s", 15.0, "before any motion, wait this long for fresh telemetry of "
              "every module the goal involves (and the latch source), else "
              "ERROR_NOT_READY [s]", 0.1, 300.0),
    ParamSpec("reread_timeout_s", 10.0, "after a fault or cancel: wait this long for fresh telemetry "
              "of every module, standing still, before the result and the state file are written "
              "from it [s]", 0.1, 120.0),
    ParamSpec("align_tol_mm", 5.0, "edge midpoint distance accepted for a connection [mm]", 0.1, 50.0),
    ParamSpec("align_tol_deg", 3.0, "edge angle accepted for a connection [deg]", 0.1, 20.0),
    ParamSpec("separation_mm", 15.0, "released edges must be this far apart after morph back [mm]",
              0.5, 100.0),
    ParamSpec("latch_timeout_s", 2.0, "deadline for a latch / separation confirmation [s]", 0.1, 30.0),
    ParamSpec("magnet_switch_s", 0.05, "wait after a release for modules that report no magnet "
              "states [s]", 0.0, 5.0),
    ParamSpec("magnet_settle_s", 0.005, "wait after a module reports a release (field decay) [s]",
              0.0, 5.0),
    ParamSpec("latch_source", "fk", "latch confirmation beyond FK of the measured θ: 'fk' (nothing "
              "more: a real fleet) or 'ground_truth' (also /rhomorph/ground_truth_latches "
              "of the fake hardware)"),
    ParamSpec("collision_samples", 24, "samples per morph in the dry-run collision check", 2, 1000),
    ParamSpec("planning_deadline_s", 30.0, "target-shape search budget when a goal gives 0 [s]",
              0.1, 3600.0),
    ParamSpec("planning_deadline_max_s", 600.0, "largest planning_deadline_s a goal may ask for [s]",
              0.1, 3600.0),
    ParamSpec("release_either_end", False, "let either end of a release de-energise its magnet "
              "(the mate when the child is below the torque floor); off = the paper's release by the child"),
    ParamSpec("publish_period_s", 1.0, "period of re-publishing /rhomorph/configuration [s]",
              0.05, 60.0),
)


class ParameterError(ValueError):
    """A parameter value outside its declared range or meaning."""


class PlannerNode(Node):
    """Action server /rhomorph/reconfigure; owns, publishes and persists the configuration."""

    def __init__(self) -> None:
        super().__init__("planner", namespace=topics.NAMESPACE)
        self._p = self._declare_parameters()
        self._lock = threading.Lock()
        self._busy = False
        self._thetas: dict[int, ThetaReading] = {}
        # servo targets not yet shown in the module's telemetry: module -> (command, last sent [s])
        self._unacked_servo: dict[int, tuple[rm.ServoCommand, float]] = {}
        self._magnets: dict[int, tuple[bool, ...]] = {}
        self._news = threading.Event()  # set by every fresh telemetry / latch message
        self._saved = False  # the current configuration is in the state file
        self._sequence: dict[int, int] = {}
        self._latched: frozenset[Connection] | None = None
        self._t_start = time.monotonic()
        self._unheard: set[int] | None = None  # modules not heard yet (None until configured)
        fleet_file = str(self._p["fleet_file"])
        state_file = str(self._p["state_file"])
        self._state_file = Path(state_file) if state_file else None
        discard = bool(self._p["discard_state"]) and self._state_file is not None \
            and self._state_file.exists()
        if discard and not fleet_file:
            raise ParameterError("discard_state needs a fleet_file to start from")
        if self._state_file is not None and self._state_file.exists() and not discard:
            self._origin = f"state file {self._state_file}"
            self._config, self._parents = load_configuration(self._state_file)
            if fleet_file:
                # a state file left by another fleet (a shared default path) must not be resumed
                fleet = set(load_configuration(fleet_file)[0].modules)
                if set(self._config.modules) != fleet:
                    raise ParameterError(
                        f"state_file {self._state_file} holds modules {sorted(self._config.modules)}, "
                        f"fleet_file {fleet_file} has {sorted(fleet)}: it is another fleet's state; "
                        "point state_file elsewhere or remove it")
            self.get_logger().info(f"resumed the configuration from {self._state_file}")
        else:
            if not fleet_file:
                raise ParameterError("parameter fleet_file is required")
            self._origin = f"fleet file {fleet_file}"
            self._config, self._parents = load_configuration(fleet_file)
            self.get_logger().info(f"configuration from fleet file {fleet_file}"
                                   + (f" (discard_state: {self._state_file} overwritten)" if discard else ""))
        self._planner = Planner(PlannerSettings(
            collision_samples=int(self._p["collision_samples"]),
            separation_mm=float(self._p["separation_mm"]),
            release_either_end=bool(self._p["release_either_end"])))
        self._tree_parents()
        if self._state_file is not None and (discard or not self._state_file.exists()):
            save_configuration(self._state_file, self._config, self._parents)  # from now on
        self._fleet_checked = False  # the startup comparison with the measured fleet was logged
        slack_file = fleet_file or state_file
        try:
            slack_counts = load_slack_counts(slack_file)
        except KinematicsError as err:
            raise ParameterError(f"fleet_file: {err}") from err
        self._exec_settings = ExecutionSettings(
            max_speed=float(self._p["max_speed"]),
            theta_tol=math.radians(float(self._p["theta_tol_deg"])),
            # the fleet file's slack per module, the one the drivers' θ loops take up too
            module_slack_mm={m: c * CableModel().mm_per_count for m, c in slack_counts.items()},
            deadline_factor=float(self._p["deadline_factor"]),
            deadline_margin_s=float(self._p["deadline_margin_s"]),
            silent_timeout_s=float(self._p["silent_timeout_s"]),
            ready_timeout_s=float(self._p["ready_timeout_s"]),
            reread_timeout_s=float(self._p["reread_timeout_s"]),
            align_tol_mm=float(self._p["align_tol_mm"]),
            align_tol_deg=float(self._p["align_tol_deg"]),
            separation_mm=float(self._p["separation_mm"]),
            latch_timeout_s=float(self._p["latch_timeout_s"]),
            magnet_switch_s=float(self._p["magnet_switch_s"]),
            magnet_settle_s=float(self._p["magnet_settle_s"]))

        self._wind_dir: dict[int, int] = {}
        self._unheard = set(self._config.modules)
        sensors = MutuallyExclusiveCallbackGroup()
        # telemetry (every module at 50 Hz) on its own static wait set: through the executor
        # each message cost a Python wait-set rebuild that fought the dry run for the GIL
        # (the dry run of (b) took 0.1-1.9 s instead of 0.1 s; see rhomorph_common.threads)
        streams = ThreadServedCallbackGroup()
        self.stream_subscriptions = []
        self._action_group = ReentrantCallbackGroup()
        self._servo_pubs: dict[int, Any] = {}
        self._magnet_pubs: dict[int, Any] = {}
        for m in self._config.modules:
            self._servo_pubs[m] = self.create_publisher(rm.ServoCommand, topics.module_topic(m, topics.SERVO_COMMAND),
                                                        COMMAND_QOS)
            self._magnet_pubs[m] = self.create_publisher(rm.MagnetCommand, topics.module_topic(m, topics.MAGNET_COMMAND),
                                                         COMMAND_QOS)
            self.stream_subscriptions.append(self.create_subscription(
                rm.ModuleTelemetry, topics.module_topic(m, topics.TELEMETRY), lambda msg, m=m: self._on_telemetry(m, msg),
                SENSOR_QOS, callback_group=streams))
        self._latch_confirmation: LatchConfirmation = FkOnly()
        if self._p["latch_source"] == "ground_truth":
            self._latch_confirmation = LatchTopic(self.latched)
            self.stream_subscriptions.append(self.create_subscription(
                rm.FleetConfiguration, topics.GROUND_TRUTH_LATCHES, self._on_latches,
                SENSOR_QOS, callback_group=streams))
        self._config_pub = self.create_publisher(rm.FleetConfiguration, topics.CONFIGURATION,
                                                 LATCHED_QOS)
        self._publish_configuration()
        self.create_timer(float(self._p["publish_period_s"]), self._publish_configuration,
                          callback_group=sensors)
        self._server = ActionServer(
            self, Reconfigure, topics.RECONFIGURE, execute_callback=self.execute_callback,
            goal_callback=self.goal_callback, cancel_callback=self.cancel_callback,
            callback_group=self._action_group)
        self.get_logger().info(
            f"planner ready: {len(self._config.modules)} modules, "
            f"{len(self._config.connections)} connections, root M{self._config.root}")

    # ---------------------------------------------------------------- parameters
    def _declare_parameters(self) -> dict[str, Any]:
        try:
            values = declare(self, PARAMS)
        except (InvalidParameterValueException, InvalidParameterTypeException) as err:
            raise ParameterError(f"invalid parameter: {err}") from err
        if values["latch_source"] not in ("ground_truth", "fk"):
            raise ParameterError(f"parameter latch_source = {values['latch_source']!r} is not "
                                 "'ground_truth' or 'fk'")
        if values["max_speed"] > values["max_speed_limit"]:
            raise ParameterError("parameter max_speed exceeds max_speed_limit")
        if values["planning_deadline_s"] > values["planning_deadline_max_s"]:
            raise ParameterError("parameter planning_deadline_s exceeds planning_deadline_max_s")
        return values

    # ---------------------------------------------------------------- topics
    def _on_telemetry(self, module: int, msg: rm.ModuleTelemetry) -> None:
        """θ from the module's telemetry; only a new, non-stale frame counts as a sign of life
        (the driver re-publishes the last values flagged FAULT_STALE when a module is silent)."""
        theta = float(msg.theta)
        if not math.isfinite(theta):
            return
        with self._lock:
            prev = self._thetas.get(module)
            fresh = not (msg.fault_flags & rm.ModuleTelemetry.FAULT_STALE) and (
                prev is None or self._sequence.get(module) != msg.sequence)
            if fresh and self._unheard and module in self._unheard:
                self._unheard.discard(module)
                if not self._unheard:
                    self.get_logger().info(f"hearing every module's telemetry "
                                           f"{time.monotonic() - self._t_start:.2f} s after start")
            resend = self._servo_resend_due(module, msg) if fresh else None
            if fresh:
                self._sequence[module] = msg.sequence
                self._thetas[module] = ThetaReading(theta, time.monotonic())
                self._magnets[module] = tuple(int(v) == rm.ModuleTelemetry.MAGNET_HOLDING
                                              for v in msg.magnets)
                self._news.set()
            elif prev is not None:
                self._thetas[module] = ThetaReading(theta, prev.stamp)
        if resend is not None:
            self._publish_servo(module, resend)

    def _servo_resend_due(self, module: int, msg: rm.ModuleTelemetry) -> rm.ServoCommand | None:
        """The servo target to publish again, if the module's telemetry still does not show it.

        A reliable publisher can count a subscription as matched before that subscription has
        matched the publisher; a sample written in between is dropped and only comes back with
        the writer's next heartbeat (seconds under load). The target is absolute and still the
        latest one (a hold or a newer target replaces it), so publishing it again is safe.
        Called with the lock held.
        """
        pending = self._unacked_servo.get(module)
        if pending is None:
            return None
        cmd, sent = pending
        if abs(float(msg.target_theta) - cmd.target_theta) < 1e-6:
            del self._unacked_servo[module]
            return None
        now = time.monotonic()
        if now - sent < SERVO_RESEND_S:
            return None
        self._unacked_servo[module] = (cmd, now)
        self.get_logger().warn(f"M{module}: servo target {math.degrees(cmd.target_theta):.1f}° not in "
                               f"its telemetry after {now - sent:.2f} s: published again")
        return cmd

    def _on_latches(self, msg: rm.FleetConfiguration) -> None:
        latched = conversions.connections_from_msg(msg)
        with self._lock:
            self._latched = latched
        self._news.set()

    def _tree_parents(self) -> None:
        tree = self._planner.initialize_ktree(self._config, self._parents)
        self._parents = {m: tree.parent[m] for m in tree.order}

    def _set_configuration(self, config: Configuration,
                           parents: Mapping[int, Connection | None]) -> None:
        with self._lock:
            unchanged = config == self._config and dict(parents) == self._parents
            self._config = config
            self._parents = dict(parents)
        if unchanged and self._saved:
            return  # the executor's last step already saved and published exactly this
        if self._state_file is not None:
            try:
                save_configuration(self._state_file, config, parents)
                self._saved = True
            except PlannerError as err:
                self._saved = False
                self.get_logger().error(str(err))
        self._publish_configuration()

    def _check_fleet_once(self) -> None:
        """At start, once every module has been heard (and the latch source): say whether the
        measured fleet matches the configuration the planner starts from (issue 14.3)."""
        if self._fleet_checked or self._busy:
            return
        with self._lock:
            config, parents = self._config, dict(self._parents)
        measured = self._measure_fleet(config, parents, 0.0)
        if measured is None:
            return
        self._fleet_checked = True
        if measured.agrees:
            self.get_logger().info(f"the measured fleet matches the configuration from {self._origin}")
        else:
            self.get_logger().warning(self._mismatch_message(measured, "goals are refused with "
                                                             "ERROR_STATE_MISMATCH"))

    def _mismatch_message(self, measured: MeasuredConfiguration, what: str) -> str:
        return (f"the measured fleet does not match the configuration from {self._origin} "
                f"({'the latch source' if self._latch_confirmation.reported() is not None else 'FK of the measured θ'}): "
                f"{measured.describe()}; {what}. If the fleet was restarted or rearranged, restart "
                "the planner with discard_state:=true (start from fleet_file) or fix the state file")

    def _measure_fleet(self, config: Configuration, parents: Mapping[int, Connection | None],
                       wait_s: float) -> MeasuredConfiguration | None:
        """The fleet as measured now: fresh θ of every module (within silent_timeout_s) and the
        latch source, waiting up to `wait_s` for them; None if they are not all there."""
        deadline = time.monotonic() + wait_s
        fresh_s = float(self._p["silent_timeout_s"])
        while True:
            now = time.monotonic()
            with self._lock:
                readings = {m: r for m, r in self._thetas.items() if now - r.stamp <= fresh_s}
                magnets = {m: v for m, v in self._magnets.items() if m in config.modules}
            if set(config.modules) <= set(readings) and self._latch_confirmation.ready():
                break
            if now >= deadline:
                return None
            time.sleep(0.05)
        thetas = {m: readings[m].theta for m in config.modules}
        reported = self._latch_confirmation.reported()
        try:
            if reported is not None:
                return compare_reported(config, reported)
            ps = self._planner.settings
            return measure_configuration(config, thetas, prefer=parents, magnets=magnets,
                                         apart_mm=self._exec_settings.separation_mm,
                                         meet_mm=ps.contact_tol_mm, meet_deg=ps.contact_tol_deg)
        except KinematicsError as err:
            self.get_logger().warning(f"cannot judge the measured fleet: {err}")
            return None

    def _publish_configuration(self) -> None:
        self._check_fleet_once()
        with self._lock:
            config = self._config
        try:
            self._config_pub.publish(conversions.configuration_to_msg(
                config, self.get_clock().now().to_msg()))
        except RCLError:
            pass  # shutting down

    # ---------------------------------------------------------------- FleetIO
    def now(self) -> float:
        """Monotonic time [s]."""
        return time.monotonic()

    def sleep(self, seconds: float) -> None:
        """Sleep in the action thread (subscriptions run on other executor threads)."""
        time.sleep(max(0.0, seconds))

    def wait_update(self, seconds: float) -> None:
        """Wait for the next telemetry or latch message, at most `seconds`: the executor sees
        an arrival as it comes in, not at its next poll."""
        self._news.wait(max(0.0, seconds))
        self._news.clear()

    def unmatched_commands(self, modules: Sequence[int]) -> list[int]:
        """Modules whose servo or magnet command publisher has no matched subscription yet
        (a command published now would be lost); the executor waits for none before moving."""
        return [m for m in modules if self._servo_pubs[m].get_subscription_count() == 0
                or self._magnet_pubs[m].get_subscription_count() == 0]

    def send_servo(self, module: int, target_theta: float, max_speed: float) -> None:
        """Publish a ServoCommand (θ target [rad], speed limit [rad/s])."""
        msg = rm.ServoCommand(target_theta=float(target_theta), max_speed=float(max_speed))
        with self._lock:
            self._unacked_servo[module] = (msg, time.monotonic())
        self._publish_servo(module, msg)

    def _publish_servo(self, module: int, msg: rm.ServoCommand) -> None:
        msg.header.stamp = self.get_clock().now().to_msg()
        try:
            self._servo_pubs[module].publish(msg)
        except RCLError:
            pass  # context gone (shutdown): nothing can be sent any more

    def send_hold(self, module: int) -> None:
        """Publish a ServoCommand MODE_HOLD ("stop where you are"; no target)."""
        msg = rm.ServoCommand(mode=rm.ServoCommand.MODE_HOLD)
        with self._lock:
            self._unacked_servo.pop(module, None)  # a hold ends any target: never re-send it
        msg.header.stamp = self.get_clock().now().to_msg()
        try:
            self._servo_pubs[module].publish(msg)
        except RCLError:
            pass

    def send_magnets(self, module: int, edges: Sequence[Magnet]) -> None:
        """Publish a MagnetCommand (KEEP/HOLD/RELEASE per physical edge)."""
        msg = conversions.magnet_msg(edges)
        msg.header.stamp = self.get_clock().now().to_msg()
        try:
            self._magnet_pubs[module].publish(msg)
        except RCLError:
            pass

    def theta(self, module: int) -> ThetaReading | None:
        """Latest measured θ of a module."""
        with self._lock:
            return self._thetas.get(module)

    def latched(self) -> frozenset[Connection] | None:
        """Latches seen by the simulator (None with latch_source 'fk' or before any message)."""
        with self._lock:
            return self._latched

    def magnets(self, module: int) -> tuple[bool, ...] | None:
        """Holding state of P0..P3 in the module's latest fresh telemetry."""
        with self._lock:
            return self._magnets.get(module)

    # ---------------------------------------------------------------- action
    def goal_callback(self, goal: Reconfigure.Goal) -> GoalResponse:
        """Accept every goal: the verdict comes as a result code (rejections carry no reason)."""
        return GoalResponse.ACCEPT

    def cancel_callback(self, goal_handle: ServerGoalHandle) -> CancelResponse:
        """Always accept a cancel; the executor stops safely at its next check."""
        return CancelResponse.ACCEPT

    def _result(self, code: ErrorCode, msg: str, executed: int, total: int,
                config: Configuration, rounds_executed: int = 0,
                rounds_total: int = 0) -> Reconfigure.Result:
        return Reconfigure.Result(success=code == ErrorCode.NONE, error_code=int(code),
                                  error_msg=msg, steps_executed=executed, steps_total=total,
                                  rounds_executed=rounds_executed, rounds_total=rounds_total,
                                  final_configuration=conversions.configuration_to_msg(
                                      config, self.get_clock().now().to_msg()))

    def execute_callback(self, goal_handle: ServerGoalHandle) -> Reconfigure.Result:
        """Dry-run the whole goal, then execute it (or abort with the code, nothing sent)."""
        with self._lock:
            busy, self._busy = self._busy, True
            config, parents = self._config, dict(self._parents)
        if busy:
            goal_handle.abort()
            return self._result(ErrorCode.BUSY, "another reconfiguration goal is running", 0,
                                len(goal_handle.request.pairs), config)
        try:
            return self._execute(goal_handle, config, parents)
        except Exception as err:  # noqa: BLE001 - the goal must end with a result
            self.get_logger().error(f"internal error: {err!r}")
            try:
                goal_handle.abort()
            except RCLError:
                pass  # shutting down: no result can be delivered
            return self._result(ErrorCode.INTERNAL, f"internal error: {err}", 0,
                                len(goal_handle.request.pairs), config)
        finally:
            with self._lock:
                self._busy = False

    def _execute(self, goal_handle: ServerGoalHandle, config: Configuration,
                 parents: dict[int, Connection | None]) -> Reconfigure.Result:
        goal = goal_handle.request
        total = len(goal.pairs)
        fb = Reconfigure.Feedback(phase=Reconfigure.Feedback.PHASE_PLANNING, steps_total=total)
        goal_handle.publish_feedback(fb)
        t0 = time.perf_counter()
        found: SearchResult | None = None
        try:
            if goal.max_speed > float(self._p["max_speed_limit"]):
                raise PlanningError(f"max_speed {goal.max_speed} rad/s exceeds the limit "
                                    f"{self._p['max_speed_limit']} rad/s", None,
                                    ErrorCode.INVALID_GOAL)
            # the persisted topology against the measured fleet, before anything is planned
            # (a dry run judges what is measured now, a real goal waits for it; issue 14.3)
            ready_t0 = time.monotonic()
            measured = self._measure_fleet(config, parents, 0.0 if goal.dry_run
                                           else self._exec_settings.ready_timeout_s)
            ready_waited = time.monotonic() - ready_t0
            settle = time.monotonic() + STATE_SETTLE_S
            while measured is not None and not measured.agrees and time.monotonic() < settle:
                time.sleep(0.1)  # a latch report or θ in flight from the last goal: look again
                measured = self._measure_fleet(config, parents, 0.0) or measured
            if measured is not None and not measured.agrees:
                self._fleet_checked = True
                raise PlanningError(self._mismatch_message(measured, "nothing moved"), None,
                                    ErrorCode.STATE_MISMATCH)
            target = conversions.target_from_goal(goal, float(self._p["planning_deadline_s"]),
                                                  float(self._p["planning_deadline_max_s"]))
            if target is not None:
                found = self._search(goal_handle, config, parents, *target)
                if found.outcome != FOUND:
                    return self._search_failed(goal_handle, found, config)
                pairs = found.pairs
                total = len(pairs)
                if not pairs:
                    goal_handle.succeed()
                    return self._with_plan(self._result(ErrorCode.NONE, found.message, 0, 0,
                                                        config), found, None, config)
            else:
                pairs = conversions.pairs_from_goal(goal, config.modules)
            plan = plan_rounds(self._planner, config, pairs, parents, sequential=goal.sequential)
        except PlanningError as err:
            self.get_logger().warning(f"goal rejected by the dry run ({err.code.name}): "
                                      f"{err.message}")
            goal_handle.abort()
            return self._result(err.code, err.message, 0, total, config)
        plan_ms = 1e3 * (time.perf_counter() - t0)
        n_rounds = len(plan.rounds)
        self.get_logger().info(f"dry run: {total} steps feasible in {n_rounds} rounds "
                               f"({plan_ms:.1f} ms); rounds: {describe_rounds(plan)}")
        for note in plan.fallbacks:
            self.get_logger().info(f"rounds split: {note}")
        if goal.dry_run:
            goal_handle.succeed()
            head = f"{found.message}; " if found is not None else ""
            return self._with_plan(self._result(
                ErrorCode.NONE, f"dry run: {head}{total} steps feasible on the model "
                f"in {n_rounds} rounds ({plan_ms:.1f} ms); nothing moved", 0,
                total, config, rounds_total=n_rounds), found, plan, config)

        def on_feedback(f: Feedback) -> None:
            try:
                goal_handle.publish_feedback(conversions.feedback_to_msg(f))
            except RCLError:
                pass  # shutting down: the executor stops at its next check

        def stop_requested() -> bool:
            # a cancel, or the node shutting down (SIGINT) mid-goal: stop safely either way
            return bool(goal_handle.is_cancel_requested) or not self.context.ok()

        # One readiness budget per goal: what the fleet measurement above already waited for a
        # silent module counts (else NOT_READY came after twice ready_timeout_s)
        budget = self._exec_settings.ready_timeout_s
        settings = dataclasses.replace(self._exec_settings, ready_waited_s=min(ready_waited, budget),
                                       ready_timeout_s=max(READY_FLOOR_S, budget - ready_waited))
        result = RoundExecutor(self, settings, self._planner, self._wind_dir,
                               self._latch_confirmation).run_rounds(
            plan, max_speed=goal.max_speed, on_feedback=on_feedback,
            cancel_requested=stop_requested, on_configuration=self._set_configuration)
        self._set_configuration(result.configuration, result.parents)
        if result.round_timings:
            self.get_logger().info("round times: " + ", ".join(
                f"{r + 1}: {dt:.3f}s" for r, dt in result.round_timings))
        if result.timings:
            self.get_logger().info("phase times: " + ", ".join(
                f"{i + 1}:{what} {dt:.3f}s" for i, what, dt in result.timings))
        def final(res: Reconfigure.Result) -> Reconfigure.Result:
            return self._with_plan(res, found, plan, config)

        if not self.context.ok():
            return final(self._result(result.code, result.message, result.steps_executed,
                                      result.steps_total, result.configuration,
                                      result.rounds_executed, result.rounds_total))
        if result.success:
            goal_handle.succeed()
            self.get_logger().info(result.message)
        elif result.code == ErrorCode.CANCELED and goal_handle.is_cancel_requested:
            goal_handle.canceled()
            self.get_logger().warning(result.message)
        else:
            goal_handle.abort()
            self.get_logger().error(f"{result.code.name}: {result.message}")
        return final(self._result(result.code, result.message, result.steps_executed,
                                  result.steps_total, result.configuration,
                                  result.rounds_executed, result.rounds_total))

    # ---------------------------------------------------------------- target shapes
    def _search(self, goal_handle: ServerGoalHandle, config: Configuration,
                parents: dict[int, Connection | None], target: TargetShape,
                deadline_s: float) -> SearchResult:
        """Plan a target-shape goal (PHASE_PLANNING feedback; a cancel ends the search)."""
        target.check_fleet(config)

        def progress(states: int, depth: int) -> None:
            try:
                goal_handle.publish_feedback(conversions.search_feedback(states, depth))
            except RCLError:
                pass

        self.get_logger().info(f"planning a target of {len(target.cells)} cells "
                               f"(deadline {deadline_s:g} s)")
        found = Search(config, target, parents=parents, deadline_s=deadline_s,
                       settings=self._planner.settings, progress=progress,
                       cancel=lambda: bool(goal_handle.is_cancel_requested)
                       or not self.context.ok()).run()
        progress(found.states_searched, found.best_depth if found.outcome != FOUND
                 else len(found.pairs))
        self.get_logger().info(f"target search: {found.message}")
        return found

    def _search_failed(self, goal_handle: ServerGoalHandle, found: SearchResult,
                       config: Configuration) -> Reconfigure.Result:
        """End a goal whose search found nothing (or was canceled); nothing moved."""
        res = self._with_plan(self._result(found.code, found.message, 0, 0, config), found,
                              None, config)
        if found.outcome == CANCELED and goal_handle.is_cancel_requested:
            goal_handle.canceled()
        else:
            self.get_logger().warning(f"{found.code.name}: {found.message}")
            goal_handle.abort()
        return res

    def _with_plan(self, res: Reconfigure.Result, found: SearchResult | None, plan: Any,
                   config: Configuration) -> Reconfigure.Result:
        """Add the planned pairs / configuration and the search figures to a result."""
        if plan is not None:
            res.planned_pairs = [conversions.pair_to_msg(st.pair) for st in plan.sequential.steps]
            res.planned_configuration = conversions.configuration_to_msg(
                plan.final, self.get_clock().now().to_msg())
        elif found is not None and found.outcome == FOUND:
            res.planned_configuration = conversions.configuration_to_msg(
                config, self.get_clock().now().to_msg())
        if found is not None:
            res.proven_shortest = bool(found.proven_shortest)
            res.lower_bound = int(found.lower_bound)
            res.states_searched = int(found.states_searched)
            res.planning_time_s = float(found.planning_time_s)
        return res


def main(args: list[str] | None = None) -> None:
    """Run the planner until SIGINT."""
    executor: MultiThreadedExecutor | None = None
    node: PlannerNode | None = None
    with node_main(args):
        try:
            node = PlannerNode()
            executor = MultiThreadedExecutor(num_threads=6)
            executor.add_node(node)
            streams = CommandThread(node.stream_subscriptions, node.context, name="telemetry",
                                    logger=node.get_logger())
            streams.start()
            try:
                executor.spin()
            finally:
                streams.stop()
        except (ParameterError, PlannerError) as err:
            if node is not None:
                node.get_logger().fatal(str(err))
            else:
                rclpy.logging.get_logger("rhomorph_planner").fatal(str(err))
            raise SystemExit(2) from err
        finally:
            if executor is not None:
                executor.shutdown()
            if node is not None:
                exit_if_teardown_hangs()  # the state is saved by now
                node.destroy_node()


if __name__ == "__main__":
    main()
