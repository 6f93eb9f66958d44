"""Execution of a proven Plan on a fleet through a small FleetIO interface (no rclpy).

The executor is a sequential state machine over the phases of every step (MORPH ->
CONNECT -> DISCONNECT -> MORPH_BACK). It closes the loop on measured θ with deadlines,
confirms a connection from FK of the measured θ (and the latch source, when there is one)
before it releases anything, and checks the separation after a release. Any fault or a
cancel ends in a safe stop: every moving module is told to hold its measured θ and no
magnet is ever released afterwards (a release not yet separated is set back to HOLD).
Times in s (FleetIO.now clock), angles in rad. The fleet interface and the value types are
in fleet_io, the morph timing in timing.
"""
from __future__ import annotations

import math
from collections.abc import Callable, Mapping, Sequence

from rhomorph_kinematics import errors as kerr
from rhomorph_kinematics import mechanics
from rhomorph_kinematics.configuration import Configuration, Connection
from rhomorph_kinematics.constants import THETA_MAX, THETA_MIN
from rhomorph_kinematics.tree import KinematicTree

from .algorithm import Plan, Planner, StepPlan, describe, edge_alignment
from .errors import ErrorCode, ExecutionError
from .fleet_io import (ExecutionResult, ExecutionSettings, Feedback, FleetIO, LatchConfirmation, LatchTopic, Magnet,
                       Phase, ThetaReading)
from .measure import compare_reported, measure_configuration
from .timing import loop_modules, loop_speeds, morph_schedule, slack_taken_up, slack_to_take_up_mm


# weights of the phases in the progress bar (sum 1)
_W = {Phase.MORPH: 0.4, Phase.CONNECT: 0.1, Phase.DISCONNECT: 0.1, Phase.MORPH_BACK: 0.4}
_BEFORE = {Phase.MORPH: 0.0, Phase.CONNECT: 0.4, Phase.DISCONNECT: 0.5, Phase.MORPH_BACK: 0.6}


class Executor:
    """Drive a Plan on the fleet; `run` returns an ExecutionResult and never raises."""

    def __init__(self, io: FleetIO, settings: ExecutionSettings | None = None,
                 planner: Planner | None = None, wind_dir: dict[int, int] | None = None,
                 latches: LatchConfirmation | None = None) -> None:
        """`latches`: what confirms a latch beyond FK (FkOnly on a real fleet); by default the
        io's own latch reading, not required for readiness."""
        self.io = io
        self.latches: LatchConfirmation = latches or LatchTopic(io.latched, required=False)
        # last commanded winding direction per module (+1 wind, -1 unwind): the caller keeps
        # it across goals, so the slack estimate follows the modules
        self.wind_dir = wind_dir if wind_dir is not None else {}
        self.settings = settings or ExecutionSettings()
        self.planner = planner or Planner()
        self._released: list[tuple[int, int]] = []
        self._moving: set[int] = set()
        self._last_feedback = -math.inf
        self._commanded = False  # a servo or magnet command went out in this run
        self.reread_note = ""  # why the configuration after a stop is not fully re-read
        self._last_tick: float | None = None  # see _tick
        self._awake_since = -math.inf
        self._stalled_s = 0.0

    # ---------------------------------------------------------------- entry point
    def _begin(self, initial: Configuration, parents: Mapping[int, Connection | None],
               max_speed: float | None,
               on_feedback: Callable[[Feedback], None] | None,
               cancel_requested: Callable[[], bool] | None,
               on_configuration: Callable[[Configuration, Mapping[int, Connection | None]], None]
               | None) -> float:
        """Reset the per-goal state (both `run` and the round executor's `run_rounds`); the speed."""
        self._feedback_cb = on_feedback or (lambda fb: None)
        self._cancel = cancel_requested or (lambda: False)
        self._on_config = on_configuration or (lambda c, p: None)
        self._released = []
        self._moving = set()
        self._commanded = False
        self.reread_note = ""
        self._last_tick = None
        self._awake_since = -math.inf
        self._stalled_s = 0.0
        self._timings: list[tuple[int, str, float]] = []
        self._t_mark = self.io.now()
        self._current = initial
        self._parents: Mapping[int, Connection | None] = parents
        return max_speed if max_speed and max_speed > 0 else self.settings.max_speed

    def run(self, plan: Plan, max_speed: float | None = None,
            on_feedback: Callable[[Feedback], None] | None = None,
            cancel_requested: Callable[[], bool] | None = None,
            on_configuration: Callable[[Configuration, Mapping[int, Connection | None]], None]
            | None = None) -> ExecutionResult:
        """Execute every step; faults and cancel end in a safe stop with their code."""
        speed = self._begin(plan.initial, plan.initial_parents, max_speed, on_feedback,
                            cancel_requested, on_configuration)
        total = len(plan.steps)
        done = 0
        try:
            self._await_ready(plan)
            for step in plan.steps:
                self._run_step(step, total, speed)
                done += 1
        except ExecutionError as err:
            self._safe_stop()
            config = self._measured_config()
            return ExecutionResult(False, err.code, err.message + self.reread_note, done, total,
                                   config, self._parents, self._timings)
        except (kerr.KinematicsError, ValueError, KeyError) as err:  # a bug, still stop safely
            self._safe_stop()
            config = self._measured_config()
            return ExecutionResult(False, ErrorCode.INTERNAL, f"step {done + 1}: {err}"
                                   + self.reread_note, done, total, config, self._parents)
        self._emit(Feedback(total - 1 if total else 0, total, Phase.DONE, None, None,
                            progress=1.0), force=True)
        return ExecutionResult(True, ErrorCode.NONE, f"{total} morphpivoting steps done", done,
                               total, self._current, self._parents, self._timings)

    # ---------------------------------------------------------------- one step
    def _run_step(self, step: StepPlan, total: int, speed: float) -> None:
        s = self.settings
        i = step.index
        where = f"step {i + 1}"
        con, dis = step.pair.connect, step.pair.disconnect
        self._check_cancel(i, Phase.MORPH)
        self._await_alive(i, sorted(_involved(step)))

        # Morph (all moving modules synchronised).
        self._mark(i, "start")
        self._morph(step, total, Phase.MORPH, step.morph_targets, speed)
        self._mark(i, "morph")

        # Connect: FK of the measured θ must show the edges aligned, then confirm the latch.
        self._check_cancel(i, Phase.CONNECT)
        self._emit(self._fb(step, total, Phase.CONNECT, {}, 0.0), force=True)
        tree = KinematicTree.build(self._current, self._prefer(self._current))
        measured = self._measured_thetas()
        err_mm, err_deg = edge_alignment(tree, measured, con)
        if err_mm > s.align_tol_mm or err_deg > s.align_tol_deg:
            raise ExecutionError(f"{where}: measured θ put {describe(con)} {err_mm:.1f} mm / "
                                 f"{err_deg:.1f}° apart; not declaring the connection", i,
                                 ErrorCode.LATCH_NOT_CONFIRMED)
        for m in (con.module_a, con.module_b):
            self._magnet(m, con.edge_of(m), Magnet.HOLD)
        self._wait_latch(i, con, present=True, what=f"latch of {describe(con)}")
        self._current = self._current.with_thetas(measured).connect(con)
        self._publish()
        self._mark(i, "connect")

        # Disconnect: only now, and only if the torque condition holds at the measured θ.
        self._check_cancel(i, Phase.DISCONNECT)
        self._emit(self._fb(step, total, Phase.DISCONNECT, {}, 0.0), force=True)
        rel, rel_edge = step.releasing_module, step.releasing_edge
        theta_rel = measured[rel]
        try:
            mechanics.check_release(rel, theta_rel)
        except kerr.TorqueInsufficientError as err:
            raise ExecutionError(f"{where}: release of {describe(dis)}: {err}", i,
                                 ErrorCode.TORQUE_INSUFFICIENT) from err
        self._released.append((rel, rel_edge))
        self._magnet(rel, rel_edge, Magnet.RELEASE)
        self._wait_released(i, rel, rel_edge)
        self._mark(i, "disconnect")

        # Morph back; then the released edges must have separated.
        self._morph(step, total, Phase.MORPH_BACK, step.back_targets, speed)
        self._mark(i, "morph back")
        measured = self._measured_thetas()
        tree_r = KinematicTree.build(step.released, self._prefer_from(step.parents, step.released))
        gap, _ = edge_alignment(tree_r, measured, dis)
        if gap < s.separation_mm:
            raise ExecutionError(f"{where}: after the release {describe(dis)} are only "
                                 f"{gap:.1f} mm apart (need {s.separation_mm:.1f} mm)", i,
                                 ErrorCode.SEPARATION_FAILED)
        self._wait_latch(i, dis, present=False, what=f"separation of {describe(dis)}")
        self._wait_connections(i, step.after.connections)
        self._magnet(rel, rel_edge, Magnet.HOLD)  # back to normally-on, edges are apart
        self._released.remove((rel, rel_edge))
        self._current = step.after.with_thetas(
            {m: measured[m] for m in step.after.modules})
        self._current = _keep_cells(self._current, step.after)
        self._parents = dict(step.parents)
        self._publish()
        self._mark(i, "confirm")

    # ---------------------------------------------------------------- phases
    def _morph(self, step: StepPlan, total: int, phase: Phase, targets: Mapping[int, float],
               speed: float) -> None:
        i = step.index
        if not targets:
            return
        self._check_cancel(i, phase)  # a cancel that came in between phases: nothing starts
        # the latched loops while it moves: after a release, the released connection is open
        latched = step.released if phase == Phase.MORPH_BACK else self._current
        self._drive(i, phase, [targets], loop_modules(latched), speed, lambda m: (f"step {i + 1}", i),
                    lambda t, frac, measured: self._fb(step, total, phase, t, frac, measured))
        self._moving = set()

    def _drive(self, index: int, phase: Phase, groups: Sequence[Mapping[int, float]],
               loops: set[int], speed: float, where: Callable[[int], tuple[str, int]],
               feedback: Callable[[Mapping[int, float], float, Mapping[int, float] | None], Feedback]
               ) -> None:
        """Drive every group's targets (each group on its own synchronised schedule,
        timing.morph_schedule) until every module is within theta_tol, or raise.

        The moving modules of a group with a moving latched loop get their take-up commands
        first and their targets only when telemetry shows every take-up done
        (timing.slack_taken_up), all of them in one go (the loops of every group together): no
        PC-timed delay between them, so a planner starved of the CPU only delays the morph as
        a whole. `where(m)`:
        the text and step index that name module m in an error; `index`: the step of cancels.
        """
        s = self.settings
        targets = {m: th for t in groups for m, th in t.items()}
        start = {m: self._read(where(m)[1], m).theta for m in targets}
        speeds: dict[int, float] = {}
        take_up: dict[int, float] = {}
        gated: list[tuple[dict[int, float], float]] = []  # per group: the loop's targets that wait, its time
        duration = 0.0
        for t in groups:
            if not t:
                continue
            g_start = {m: start[m] for m in t}
            slack = slack_to_take_up_mm(self.wind_dir, g_start, t, s.slack_mm_of(t))
            sched = morph_schedule(g_start, t, speed, slack, loops)
            speeds.update(sched.speeds)
            take_up.update(sched.take_up)
            # a module whose whole move is its take-up is not commanded again
            gated.append(({m: t[m] for m, th in sched.take_up.items() if th != t[m]}, sched.loop_duration))
            duration = max(duration, sched.duration)
        for m in targets:
            self.wind_dir[m] = 1 if targets[m] > start[m] else -1
        self._moving |= set(targets)
        t0 = self.io.now()
        self._commanded = True
        for m in sorted(take_up):
            self.io.send_servo(m, take_up[m], speed)
        for m in sorted(speeds):
            self.io.send_servo(m, targets[m], speeds[m])
        waiting = bool(take_up)  # the loop's targets wait for the take-up
        deadline = self._run_now() + duration * s.deadline_factor + s.deadline_margin_s
        while True:
            measured = {m: self._read(where(m)[1], m).theta for m in targets}
            if waiting and all(slack_taken_up(start[m], measured[m], th, s.theta_tol)
                               for m, th in take_up.items()):
                waiting = False
                for g, g_time in gated:
                    if not g:
                        continue
                    g_speeds, g_duration = loop_speeds({m: measured[m] for m in g}, g, speed, g_time)
                    for m in sorted(g):
                        self.io.send_servo(m, g[m], g_speeds[m])
                    deadline = max(deadline, self._run_now() + g_duration * s.deadline_factor
                                   + s.deadline_margin_s)
            if not waiting and all(abs(measured[m] - targets[m]) <= s.theta_tol for m in targets):
                break
            self._check_cancel(index, phase)
            for t in groups:
                if t:
                    self._check_alive(where(next(iter(t)))[1], sorted(t))
            if self._run_now() > deadline:
                late = [m for m in sorted(targets) if abs(measured[m] - targets[m]) > s.theta_tol]
                text, idx = where(late[0] if late else min(targets))
                what = ", ".join(f"M{m} at {math.degrees(measured[m]):.1f}° (target "
                                 f"{math.degrees(targets[m]):.1f}°)" for m in late)
                if waiting:
                    what += "; cable slack take-up not confirmed for " + ", ".join(
                        f"M{m}" for m in sorted(take_up)
                        if not slack_taken_up(start[m], measured[m], take_up[m], s.theta_tol))
                raise ExecutionError(f"{text}: {phase.name.lower()}: {what} after "
                                     f"{self.io.now() - t0:.1f} s", idx, ErrorCode.TIMEOUT)
            frac = min(1.0, (self.io.now() - t0) / duration) if duration > 0 else 1.0
            self._emit(feedback(targets, frac, measured))
            self._wait(s.poll_s)
        self._current = self._current.with_thetas(self._measured_thetas())
        self._emit(feedback(targets, 1.0, {m: self._read(where(m)[1], m).theta for m in targets}),
                   force=True)

    def _wait_latch(self, index: int, c: Connection, present: bool, what: str) -> None:
        """Wait for the latch confirmation to show `c` latched (present) or gone."""
        s = self.settings
        deadline = self._run_now() + s.latch_timeout_s
        while True:
            if self.latches.shows(c, present):
                return
            self._check_cancel(index, Phase.CONNECT if present else Phase.MORPH_BACK)
            if self._run_now() > deadline:
                code = ErrorCode.LATCH_NOT_CONFIRMED if present else ErrorCode.SEPARATION_FAILED
                raise ExecutionError(f"step {index + 1}: {what} not confirmed within "
                                     f"{s.latch_timeout_s:.1f} s", index, code)
            self._wait(s.poll_s)

    def _wait_released(self, index: int, module: int, edge: int) -> None:
        """Wait for the module's telemetry to report connector `edge` released, then
        `magnet_settle_s`; a module that reports no magnet states: `magnet_switch_s`.

        The report comes with the first telemetry after the command (within one telemetry
        period, 20 ms at 50 Hz): a confirmation, and sooner than a fixed wait long enough for
        every case.
        """
        s = self.settings
        if self.io.magnets(module) is None:
            self._sleep(s.magnet_switch_s)
            return
        deadline = self._run_now() + s.latch_timeout_s
        while True:
            state = self.io.magnets(module)
            if state is not None and not state[edge]:
                self._sleep(s.magnet_settle_s)
                return
            self._check_cancel(index, Phase.DISCONNECT)
            self._check_alive(index, [module])
            if self._run_now() > deadline:
                raise ExecutionError(f"step {index + 1}: M{module} did not report connector P{edge} "
                                     f"released within {s.latch_timeout_s:.1f} s", index,
                                     ErrorCode.SEPARATION_FAILED)
            self._wait(s.poll_s)

    def _wait_connections(self, index: int, expected: frozenset[Connection]) -> None:
        """Wait until the latch source shows exactly the planned connections (auto-latches too)."""
        s = self.settings
        deadline = self._run_now() + s.latch_timeout_s
        while True:
            diff = self.latches.mismatch(expected)
            if diff is None:
                return
            if self._run_now() > deadline:
                missing = ", ".join(describe(c) for c in sorted(diff[0])) or "none"
                extra = ", ".join(describe(c) for c in sorted(diff[1])) or "none"
                raise ExecutionError(f"step {index + 1}: latched connections differ from the plan "
                                     f"(missing: {missing}; unexpected: {extra})", index,
                                     ErrorCode.LATCH_NOT_CONFIRMED)
            self._check_cancel(index, Phase.MORPH_BACK)
            self._wait(s.poll_s)

    # ---------------------------------------------------------------- safety
    def _safe_stop(self) -> None:
        """Every moving module stops where it is (MODE_HOLD: the module holds the θ it measures
        when the hold arrives, never a target from θ read before a fault, which an outage made
        stale: replayed after the reconnect it tore latches); released-but-not-separated
        connectors back to HOLD."""
        for m in sorted(self._moving):
            self.io.send_hold(m)
        for m, e in self._released:
            self._magnet(m, e, Magnet.HOLD)
        self._moving = set()

    def _check_cancel(self, index: int, phase: Phase) -> None:
        if self._cancel():
            raise ExecutionError(f"step {index + 1}: canceled during {phase.name.lower()}; every "
                                 "module holds its θ, no magnet released", index,
                                 ErrorCode.CANCELED)

    def _await_ready(self, plan: Plan) -> None:
        """Before the first command: every module the plan involves has sent fresh telemetry
        (and the latch source its first message, when one is required), within
        `ready_timeout_s`; else NOT_READY and nothing was sent. Never start a motion that
        cannot be watched."""
        s = self.settings
        modules = sorted(set().union(*(_involved(step) for step in plan.steps)))
        t0 = self.io.now()
        while True:
            now = self.io.now()
            self._tick(0.0)
            missing = [m for m in modules if self._silent(self.io.theta(m), now)]
            no_latches = not self.latches.ready()
            # a command published before the driver's subscription is matched is lost: the
            # module would not move (seen on a loaded machine with 25 modules, where DDS
            # matches the 50 command topics seconds after the telemetry ones)
            unmatched_of = getattr(self.io, "unmatched_commands", None)
            unmatched = unmatched_of(modules) if unmatched_of is not None else []
            if not missing and not no_latches and not unmatched:
                return
            if now - t0 > s.ready_timeout_s:
                what = []
                if missing:
                    what.append("no telemetry from " + ", ".join(f"M{m}" for m in missing) + " yet")
                if no_latches:
                    what.append("no message from the latch source yet")
                if unmatched:
                    what.append("no driver subscribed to the commands of "
                                + ", ".join(f"M{m}" for m in unmatched) + " yet")
                raise ExecutionError(f"not ready: {'; '.join(what)} (waited "
                                     f"{s.ready_waited_s + now - t0:.1f} s); nothing moved", 0,
                                     ErrorCode.NOT_READY)
            self._check_cancel(0, Phase.MORPH)
            self._wait(s.poll_s)

    def _await_fresh(self) -> None:
        """After a stop: wait up to `reread_timeout_s` for telemetry of every module that arrived
        after the stop, with every module still (θ within theta_tol) for `still_s`: θ read
        before a fault (an outage, a restarted fleet) is not the configuration. Past the
        deadline, `reread_note` names the modules not re-read."""
        s = self.settings
        t_stop = self.io.now()
        modules = sorted(self._current.modules)
        first: dict[int, ThetaReading] = {}  # start of each module's current still interval
        while True:
            now = self.io.now()
            waiting = []
            for m in modules:
                r = self.io.theta(m)
                if r is None or r.stamp <= t_stop:
                    waiting.append(m)
                    continue
                f = first.get(m)
                if f is None or abs(r.theta - f.theta) > s.theta_tol:
                    first[m] = f = r
                if r.stamp - f.stamp < s.still_s:
                    waiting.append(m)
            if not waiting:
                return
            if now - t_stop > s.reread_timeout_s:
                self.reread_note = ("; configuration not re-read for " + ", ".join(
                    f"M{m}" for m in waiting) + f" within {s.reread_timeout_s:.1f} s "
                    "(their last θ kept)")
                return
            self._wait(s.poll_s)

    def _await_alive(self, index: int, modules: Sequence[int]) -> None:
        """Before a step: give the modules one silent timeout to show a fresh reading (a goal
        right after the planner started may precede its first telemetry)."""
        deadline = self._run_now() + self.settings.silent_timeout_s
        while True:
            try:
                self._check_alive(index, modules)
                return
            except ExecutionError:
                if self._run_now() > deadline:
                    raise
            self._check_cancel(index, Phase.MORPH)
            self._wait(self.settings.poll_s)

    def _check_alive(self, index: int, modules: Sequence[int]) -> None:
        self._tick(0.0)
        now = self.io.now()
        silent = [m for m in modules if self._silent(self.io.theta(m), now)]
        if silent:
            raise ExecutionError(f"step {index + 1}: no telemetry from "
                                 + ", ".join(f"M{m}" for m in silent)
                                 + f" for {self.settings.silent_timeout_s:.1f} s", index,
                                 ErrorCode.MODULE_SILENT)

    # ------------------------------------------------------ the planner's own stalls
    def _wait(self, seconds: float) -> None:
        """io.wait_update, noting a stall of the planner itself (`_tick`)."""
        self.io.wait_update(seconds)
        self._tick(seconds)

    def _sleep(self, seconds: float) -> None:
        self.io.sleep(seconds)
        self._tick(seconds)

    def _tick(self, asked: float) -> None:
        """The executor is running now; if it was not for more than half a silent timeout
        beyond what it asked to wait (`asked`) since the last tick, the planner itself was
        stalled (SIGSTOP, swapped out, starved on a loaded machine): it counts silence from now
        (`_silent`) and leaves the stall out of its deadlines (`_run_now`). Called after every
        wait, in every liveness check and with every deadline."""
        now = self.io.now()
        last, self._last_tick = self._last_tick, now
        if last is not None and now - last > asked + 0.5 * self.settings.silent_timeout_s:
            self._awake_since = now
            self._stalled_s += now - last - asked

    def _run_now(self) -> float:
        """The clock of the executor's deadlines: io.now() less the planner's own stalls.

        A deadline is how long the modules may take; a stalled planner that comes back to
        readings it has not yet read (its subscriptions stalled with it) would otherwise find
        every deadline that the stall outlasted expired (stopped 5 s during μ → F step 2's
        take-up: a TIMEOUT, with every module where the plan wanted it). A module that is
        really stuck is found late by the stall's length, not never."""
        self._tick(0.0)
        return self.io.now() - self._stalled_s

    def _silent(self, r: ThetaReading | None, now: float) -> bool:
        """No reading, or no fresh one for `silent_timeout_s` of the planner's own running time.

        A stalled planner process stops its subscriptions too: the telemetry that came in
        meanwhile is still queued when the executor runs again, and judged by its receive
        stamps every module looked silent (a planner stopped 2.5 s in μ → F step 2 aborted
        MODULE_SILENT although every module had kept talking). After a stall a module is
        silent only if it shows nothing fresh for a whole timeout from the planner's return;
        a module that is really silent is then found one timeout later, not never."""
        return r is None or now - max(r.stamp, self._awake_since) > self.settings.silent_timeout_s

    def _read(self, index: int, module: int) -> ThetaReading:
        r = self.io.theta(module)
        if r is None:
            raise ExecutionError(f"step {index + 1}: no telemetry from M{module}", index,
                                 ErrorCode.MODULE_SILENT)
        return r

    # ---------------------------------------------------------------- helpers
    def _mark(self, index: int, what: str) -> None:
        """Record the time spent since the previous mark (phase timings for logs and bench)."""
        now = self.io.now()
        if what != "start":
            self._timings.append((index, what, now - self._t_mark))
        self._t_mark = now

    def _magnet(self, module: int, edge: int, action: Magnet) -> None:
        edges = [Magnet.KEEP] * 4
        edges[edge] = action
        self._commanded = True
        self.io.send_magnets(module, edges)

    def _measured_thetas(self) -> dict[int, float]:
        """Measured θ of every module, the model's θ where nothing was measured."""
        out = self._current.thetas()
        for m in out:
            r = self.io.theta(m)
            if r is not None:
                out[m] = min(THETA_MAX, max(THETA_MIN, r.theta))  # encoder noise at the limits
        return out

    def _measured_config(self) -> Configuration:
        """After a stop: the real configuration, re-read (see `_await_fresh`): measured θ, and
        the connections from the latch source when there is one, else judged from FK of the
        fresh θ and the reported magnets (`measure.measure_configuration`: a loop pulled apart
        is torn, coincident powered edges are latched). Nothing sent yet: the model's."""
        if not self._commanded:
            return self._current
        self._await_fresh()
        latched = self.latches.reported()
        try:
            if latched is not None:
                config = compare_reported(self._current.with_thetas(self._measured_thetas()),
                                          latched).config
            else:
                ps = self.planner.settings
                magnets = {m: tuple(v) for m in self._current.modules
                           if (v := self.io.magnets(m)) is not None}
                measured = measure_configuration(
                    self._current, self._measured_thetas(), prefer=self._parents, magnets=magnets,
                    apart_mm=self.settings.separation_mm, meet_mm=ps.contact_tol_mm,
                    meet_deg=ps.contact_tol_deg)
                if not measured.agrees:
                    self.reread_note += f"; re-read from FK of the measured θ: {measured.describe()}"
                config = measured.config
        except kerr.KinematicsError:
            try:
                config = self._current.with_thetas(self._measured_thetas())
            except kerr.KinematicsError:
                config = self._current
        self._parents = {m: c for m, c in self._parents.items() if c is None or c in config.connections}
        return config

    def _prefer(self, config: Configuration) -> dict[int, Connection]:
        return self._prefer_from(self._parents, config)

    @staticmethod
    def _prefer_from(parents: Mapping[int, Connection | None],
                     config: Configuration) -> dict[int, Connection]:
        return {m: c for m, c in parents.items() if c is not None and c in config.connections
                and m != config.root}

    def _publish(self) -> None:
        self._on_config(self._current, self._parents)

    def _fb(self, step: StepPlan, total: int, phase: Phase, targets: Mapping[int, float],
            frac: float, measured: Mapping[int, float] | None = None) -> Feedback:
        ids = tuple(sorted(targets))
        meas = measured or {}
        progress = (step.index + _BEFORE[phase] + _W[phase] * frac) / max(total, 1)
        return Feedback(step.index, total, phase, step.pair.connect, step.pair.disconnect, ids,
                        tuple(targets[m] for m in ids),
                        tuple(meas.get(m, math.nan) for m in ids), min(1.0, progress))

    def _emit(self, fb: Feedback, force: bool = False) -> None:
        now = self.io.now()
        if force or now - self._last_feedback >= self.settings.feedback_period_s:
            self._last_feedback = now
            self._feedback_cb(fb)


def _involved(step: StepPlan) -> set[int]:
    """The modules a step moves or switches: its morphing modules and the pairs' ends."""
    con, dis = step.pair.connect, step.pair.disconnect
    return set(step.morph_targets) | {con.module_a, con.module_b, dis.module_a, dis.module_b}


def _keep_cells(measured: Configuration, planned: Configuration) -> Configuration:
    """The measured configuration with the planned lattice cells (θ may differ by tolerance)."""
    from rhomorph_kinematics.configuration import ModuleSpec

    mods = {m: ModuleSpec(m, spec.theta, planned.modules[m].cell, planned.modules[m].orientation)
            for m, spec in measured.modules.items()}
    return Configuration(mods, measured.connections, measured.root, measured.root_edge,
                         name=measured.name, base_frame=measured.base_frame)
