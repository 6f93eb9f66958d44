"""Executor state machine on a simulated FleetIO (pure: simulated clock, first-order servos)."""
from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from typing import Any

import pytest
from rhomorph_kinematics.configuration import Connection

from rhomorph_planner.algorithm import Plan, Planner
from rhomorph_planner.errors import ErrorCode
from rhomorph_planner.executor import Executor
from rhomorph_planner.fleet_io import ExecutionResult, ExecutionSettings, FkOnly, LatchTopic, Magnet, ThetaReading
from rhomorph_planner.timing import physical_minimum_s, synchronised_speeds

from planner_fleets import PAIR_A, demo, three


class SimFleet:
    """θ moves toward the target at the commanded speed; time advances only in sleep()."""

    def __init__(self, thetas: dict[int, float], dt: float = 0.01) -> None:
        self.t = 0.0
        self.dt = dt
        self.th = dict(thetas)
        self.target = dict(thetas)
        self.speed = {m: 0.0 for m in thetas}
        self.log: list[tuple[float, str, int, object]] = []  # every command, in order
        self.theta_log: list[tuple[float, str, int, float]] = []  # (t, "servo" | "hold", module, θ)
        self.magnet_log: list[tuple[float, int, tuple[Magnet, ...]]] = []  # (t, module, edges)
        self.silent_after: dict[int, float] = {}
        self.stuck: set[int] = set()
        self.latches: frozenset[Connection] | None = None
        self.stamp = {m: 0.0 for m in thetas}
        self.magnet_report_delay_s: float | None = None  # telemetry reports a switch this late
        self.magnet_stuck: dict[int, set[int]] = {}  # connectors that never switch

    def now(self) -> float:
        return self.t

    def add_latch(self, connection: Connection) -> None:
        """The latch sensor sees `connection` from now on."""
        self.latches = (self.latches or frozenset()) | {connection}

    def sleep(self, seconds: float) -> None:
        end = self.t + max(seconds, 1e-6)
        while self.t < end:
            self.t += self.dt
            for m in self.th:
                if m not in self.stuck:
                    d = self.target[m] - self.th[m]
                    step = self.speed[m] * self.dt
                    self.th[m] += max(-step, min(step, d))
                if self.t < self.silent_after.get(m, math.inf):
                    self.stamp[m] = self.t

    def wait_update(self, seconds: float) -> None:
        self.sleep(seconds)  # telemetry "arrives" every tick: no earlier wake-up to model

    def send_servo(self, module: int, target_theta: float, max_speed: float) -> None:
        assert max_speed > 0
        self.target[module], self.speed[module] = target_theta, max_speed
        self.log.append((self.t, "servo", module, target_theta))
        self.theta_log.append((self.t, "servo", module, target_theta))

    def send_hold(self, module: int) -> None:
        self.target[module] = self.th[module]  # stops where it is
        self.log.append((self.t, "hold", module, self.th[module]))
        self.theta_log.append((self.t, "hold", module, self.th[module]))

    def send_magnets(self, module: int, edges: Sequence[Magnet]) -> None:
        self.log.append((self.t, "magnet", module, tuple(edges)))
        self.magnet_log.append((self.t, module, tuple(edges)))

    def theta(self, module: int) -> ThetaReading | None:
        return ThetaReading(self.th[module], self.stamp[module])

    def latched(self) -> frozenset[Connection] | None:
        return self.latches

    def magnets(self, module: int) -> tuple[bool, ...] | None:
        if self.magnet_report_delay_s is None:
            return None  # modules that report no magnet states: the planner waits magnet_switch_s
        state = [True] * 4
        for t, m, edges in self.magnet_log:
            if m == module and self.t >= t + self.magnet_report_delay_s:
                for k, e in enumerate(edges):
                    if e != Magnet.KEEP and k not in self.magnet_stuck.get(module, ()):
                        state[k] = e == Magnet.HOLD
        return tuple(state)

    def releases(self) -> list[tuple[int, int]]:
        return [(m, e.index(Magnet.RELEASE)) for _, m, e in self.magnet_log if Magnet.RELEASE in e]

    def first_release_t(self) -> float:
        """When the first RELEASE was sent (StopIteration if none was)."""
        return next(t for t, _, e in self.magnet_log if Magnet.RELEASE in e)

    def last_magnets(self, module: int) -> tuple[Magnet, ...]:
        """The last magnet command sent to `module`."""
        return [e for _, m, e in self.magnet_log if m == module][-1]


def _run(fleet: SimFleet, plan: Plan, **kw: Any) -> ExecutionResult:
    return Executor(fleet, ExecutionSettings(max_speed=0.5, silent_timeout_s=0.2)).run(plan, **kw)


def test_synchronised_speeds_make_every_module_arrive_together() -> None:
    from rhomorph_kinematics.mechanics import cable_length_mm

    start = {1: math.radians(90), 2: math.radians(90), 3: math.radians(120)}
    target = {1: math.radians(135), 2: math.radians(67.5), 3: math.radians(90)}
    speeds, duration = synchronised_speeds(start, target, 0.5)
    # a constant-speed servo (θ speed read at the start θ) winds |ΔL| in exactly `duration`
    times = {}
    for m in start:
        cable_speed = speeds[m] * 280.0 * math.sin(start[m] / 2.0)
        times[m] = abs(cable_length_mm(target[m]) - cable_length_mm(start[m])) / cable_speed
    assert all(t == pytest.approx(duration) for t in times.values())
    assert max(speeds.values()) == pytest.approx(speeds[1]) and speeds[1] == pytest.approx(
        0.5 * math.sin(math.pi / 4) / math.sin(math.pi / 4))  # the longest winds at the limit


def test_three_module_plan_runs_and_releases_only_after_the_latch() -> None:
    plan = Planner().plan(three(), [PAIR_A])
    fleet = SimFleet(three().thetas())
    fleet.latches = frozenset(three().connections)
    feedback = []

    def confirm_latch_when_aligned() -> bool:  # the "sensor": the new latch appears at 120°
        if all(abs(fleet.th[m] - math.radians(120)) < 0.01 for m in (1, 2, 3)):
            fleet.add_latch(PAIR_A.connect)
        if fleet.releases():
            fleet.latches = frozenset(plan.final.connections)
        return False

    result = _run(fleet, plan, on_feedback=feedback.append, cancel_requested=confirm_latch_when_aligned)
    assert result.success, result.message
    assert result.configuration.connections == plan.final.connections
    assert fleet.releases() == [(3, 3)]  # single-sided: the child's own magnet on P3
    kinds = [(m, e) for _, m, e in fleet.magnet_log]
    i_release = next(i for i, (_, e) in enumerate(kinds) if Magnet.RELEASE in e)
    i_holds = [i for i, (m, e) in enumerate(kinds) if Magnet.HOLD in e and m in (2, 3)]
    assert len(i_holds) >= 2 and sorted(i_holds)[1] < i_release  # both new connectors first
    phases = [f.phase.name for f in feedback]
    assert phases.index("CONNECT") < phases.index("DISCONNECT") < phases.index("MORPH_BACK")
    assert feedback[-1].phase.name == "DONE" and feedback[-1].progress == 1.0
    # synchronised: all three modules reach 120° in the same 10 ms tick
    # two phases of |ΔL| = 4a(cos 45° − cos 60°) at 0.5 rad/s × 2a sin 45° of cable per second
    phase = 560.0 * (math.cos(math.pi / 4) - 0.5) / (0.5 * 280.0 * math.sin(math.pi / 4))
    assert physical_minimum_s(plan, 0.5, 0.05) == pytest.approx(2 * phase + 0.1)


def _three_with_latch_sensor(plan: Plan) -> tuple[SimFleet, Callable[[], bool]]:
    fleet = SimFleet(three().thetas())
    fleet.latches = frozenset(three().connections)

    def sensor() -> bool:  # the new latch appears at 120°, the old one goes with the release
        if all(abs(fleet.th[m] - math.radians(120)) < 0.01 for m in (1, 2, 3)):
            fleet.add_latch(PAIR_A.connect)
        if fleet.releases() and fleet.magnets(3) != (True,) * 4:
            fleet.latches = frozenset(plan.final.connections)
        return False
    return fleet, sensor


def test_the_morph_back_starts_once_the_module_reports_the_release() -> None:
    """Not after a fixed wait: 20 ms after the command the telemetry shows P3 released, the
    morph back starts magnet_settle_s later (the blind magnet_switch_s is only a fallback)."""
    plan = Planner().plan(three(), [PAIR_A])
    fleet, sensor = _three_with_latch_sensor(plan)
    fleet.magnet_report_delay_s = 0.02
    settings = ExecutionSettings(max_speed=0.5, silent_timeout_s=0.2, magnet_switch_s=0.5,
                                 magnet_settle_s=0.005, poll_s=0.001)
    fleet.dt = 0.001
    result = Executor(fleet, settings).run(plan, cancel_requested=sensor)
    assert result.success, result.message
    t_release = fleet.first_release_t()
    t_back = min(t for t, k, m, _ in fleet.log if k == "servo" and t > t_release)
    assert 0.02 + 0.005 <= t_back - t_release < 0.04, t_back - t_release
    assert dict((ph, d) for _, ph, d in result.timings)["disconnect"] < 0.04


def test_a_release_the_module_never_reports_stops_safely() -> None:
    plan = Planner().plan(three(), [PAIR_A])
    fleet, sensor = _three_with_latch_sensor(plan)
    fleet.magnet_report_delay_s = 0.02
    fleet.magnet_stuck = {3: {3}}  # M3's P3 keeps holding whatever it is told
    settings = ExecutionSettings(max_speed=0.5, silent_timeout_s=0.2, latch_timeout_s=0.3)
    result = Executor(fleet, settings).run(plan, cancel_requested=sensor)
    assert result.code == ErrorCode.SEPARATION_FAILED and "M3" in result.message, result.message
    t_release = fleet.first_release_t()
    assert not [1 for t, k, _, _ in fleet.log if k == "servo" and t > t_release]  # no morph back
    last_m3 = [e for _, k, m, e in fleet.log if k == "magnet" and m == 3][-1]
    assert last_m3[3] == Magnet.HOLD  # the safe stop sets the connector back to holding


def test_cancel_mid_morph_holds_theta_and_releases_nothing() -> None:
    plan = Planner().plan(three(), [PAIR_A])
    fleet = SimFleet(three().thetas())
    result = _run(fleet, plan, cancel_requested=lambda: fleet.t > 0.3)
    assert result.code == ErrorCode.CANCELED and not result.success
    assert fleet.releases() == []
    holds = [(m, th) for t, k, m, th in fleet.theta_log if k == "hold" and t > 0.3]
    assert sorted(m for m, _ in holds) == [1, 2, 3]
    assert not [1 for t, k, *_ in fleet.log if k == "servo" and t >= min(t for t, k, *_ in fleet.log if k == "hold")]
    for m, th in holds:  # each module stopped where it was, between 90° and 120°
        assert math.radians(90) < th < math.radians(120)
    assert result.configuration.connections == three().connections


def test_a_module_going_silent_stops_with_its_code() -> None:
    plan = Planner().plan(three(), [PAIR_A])
    fleet = SimFleet(three().thetas())
    fleet.silent_after[2] = 0.25
    result = _run(fleet, plan)
    assert result.code == ErrorCode.MODULE_SILENT and "M2" in result.message
    assert fleet.releases() == []


class StallFleet(SimFleet):
    """The planner process stalls (a SIGSTOP, a swapped-out or starved PC) right after its
    first command to `module`: its clock jumps `stall_s` while the modules go on, and their
    telemetry of that time is not read yet when it runs again (its subscriptions were stopped
    too): θ and stamps read as before the stall until the planner's next wait."""

    def __init__(self, thetas: dict[int, float], module: int, stall_s: float) -> None:
        super().__init__(thetas)
        self.stall_module, self.stall_s = module, stall_s
        self.stalled_at: float | None = None
        self._unread: dict[int, ThetaReading] | None = None  # what the planner still reads

    def send_servo(self, module: int, target_theta: float, max_speed: float) -> None:
        super().send_servo(module, target_theta, max_speed)
        if self.stalled_at is None and module == self.stall_module:
            self.stalled_at = self.t
            self._unread = {m: ThetaReading(self.th[m], self.stamp[m]) for m in self.th}
            self.sleep(self.stall_s)

    def wait_update(self, seconds: float) -> None:
        self._unread = None  # the backlog is read
        super().wait_update(seconds)

    def theta(self, module: int) -> ThetaReading | None:
        if self._unread is not None:
            return self._unread[module]
        return super().theta(module)


def test_a_planner_stalled_longer_than_the_silent_timeout_goes_on_when_the_modules_talk() -> None:
    """Found with test_e2e_starve (2.5 s): the executor judged silence by the receive stamps of
    telemetry it had not had the CPU to read, and aborted MODULE_SILENT although every module
    had kept talking. Now silence counts over the planner's own running time."""
    plan = Planner().plan(three(), [PAIR_A])
    fleet = StallFleet(three().thetas(), module=1, stall_s=1.0)  # 5 silent timeouts
    result = _run(fleet, plan)
    assert fleet.stalled_at is not None
    assert result.success, result.message


def test_a_planner_stalled_longer_than_a_deadline_finds_it_not_expired() -> None:
    """A stall longer than the morph's deadline (its 1.5 × duration + 2 s): on its return the
    planner read θ of before the stall and found the deadline passed (TIMEOUT, while every
    module had arrived). The deadlines now leave the planner's own stalls out."""
    plan = Planner().plan(three(), [PAIR_A])
    fleet = StallFleet(three().thetas(), module=1, stall_s=5.0)
    result = _run(fleet, plan)
    assert fleet.stalled_at is not None
    assert result.success, result.message


def test_a_module_stuck_across_a_planner_stall_still_times_out() -> None:
    """The deadline that leaves the stall out still fires for a module that does not arrive:
    M3 stuck from the start, TIMEOUT naming it, the stall's 5 s later than without it."""
    plan = Planner().plan(three(), [PAIR_A])
    times = []
    for stall in (0.0, 5.0):
        fleet = StallFleet(three().thetas(), module=1, stall_s=stall)
        fleet.stuck.add(3)
        result = _run(fleet, plan)
        assert result.code == ErrorCode.TIMEOUT and "M3" in result.message, result.message
        times.append(min(t for t, kind, _, _ in fleet.log if kind == "hold"))
    assert times[1] - times[0] == pytest.approx(5.0, abs=0.05), times


def test_a_module_silent_after_a_planner_stall_is_still_found() -> None:
    """The stall grants no module more than one silent timeout from the planner's return: M2,
    silent from the stall on, stops the run with MODULE_SILENT within about a timeout."""
    plan = Planner().plan(three(), [PAIR_A])
    fleet = StallFleet(three().thetas(), module=1, stall_s=1.0)
    original = fleet.send_servo

    def silence_m2_from_the_stall(module: int, target_theta: float, max_speed: float) -> None:
        if fleet.stalled_at is None and module == 1:
            fleet.silent_after[2] = fleet.t
        original(module, target_theta, max_speed)
    fleet.send_servo = silence_m2_from_the_stall  # type: ignore[method-assign]
    result = _run(fleet, plan)
    assert result.code == ErrorCode.MODULE_SILENT and "M2" in result.message, result.message
    assert fleet.stalled_at is not None
    back = fleet.stalled_at + fleet.stall_s
    held = min(t for t, kind, _, _ in fleet.log if kind == "hold")  # the safe stop
    assert back + 0.2 <= held <= back + 0.2 + 0.05, (held, back)  # one timeout (0.2 s) after
    assert fleet.releases() == []


def test_a_latch_that_never_confirms_stops_before_any_release() -> None:
    plan = Planner().plan(three(), [PAIR_A])
    fleet = SimFleet(three().thetas())
    fleet.latches = frozenset(three().connections)  # the sensor never sees the new latch
    result = _run(fleet, plan)
    assert result.code == ErrorCode.LATCH_NOT_CONFIRMED and "M2 P1 – M3 P0" in result.message
    assert fleet.releases() == []
    assert result.steps_executed == 0



def test_fk_only_confirmation_ignores_a_latch_sensor_and_needs_none() -> None:
    """A real fleet (FkOnly): the aligned edges measured by FK are the confirmation; the same
    sensor that stopped the run above is not consulted, and none is waited for."""
    plan = Planner().plan(three(), [PAIR_A])
    fleet = SimFleet(three().thetas())
    fleet.latches = frozenset(three().connections)  # a sensor that never sees the new latch
    result = Executor(fleet, ExecutionSettings(max_speed=0.5, silent_timeout_s=0.2),
                      latches=FkOnly()).run(plan)
    assert result.success, result.message
    assert fleet.releases()
    assert result.configuration.connections == plan.final.connections

def test_a_stuck_module_times_out() -> None:
    plan = Planner().plan(three(), [PAIR_A])
    fleet = SimFleet(three().thetas())
    fleet.stuck.add(1)
    result = Executor(fleet, ExecutionSettings(max_speed=0.5, deadline_margin_s=0.5)).run(plan)
    assert result.code == ErrorCode.TIMEOUT and "M1" in result.message
    assert fleet.releases() == []


def test_mu_to_f_runs_on_the_simulated_fleet_with_fk_confirmation() -> None:
    config, pairs = demo("mu_seven.yaml", "mu_to_f_pairs.yaml")
    plan = Planner().plan(config, pairs)
    fleet = SimFleet(config.thetas())
    result = _run(fleet, plan)
    assert result.success, result.message
    assert result.steps_executed == 2
    assert result.configuration.connections == plan.final.connections
    assert sorted(fleet.releases()) == [(6, 2), (7, 3)]


def test_synchronised_speeds_count_the_slack_a_module_takes_up() -> None:
    from rhomorph_kinematics.mechanics import cable_length_mm

    from rhomorph_planner.timing import slack_to_take_up_mm

    start = {1: math.radians(90), 2: math.radians(100), 3: math.radians(100)}
    target = {1: math.radians(120), 2: math.radians(95), 3: math.radians(105)}
    # M1 winds again (no slack), M2 reverses (the whole slack), M3 has never moved (half)
    slack = slack_to_take_up_mm({1: 1, 2: 1}, start, target, 23.0)
    assert slack == {1: 0.0, 2: 23.0, 3: 11.5}
    speeds, duration = synchronised_speeds(start, target, 0.5, slack)
    for m in start:  # servo travel including the slack, at each module's constant speed
        cable_speed = speeds[m] * 280.0 * math.sin(start[m] / 2.0)
        travel = abs(cable_length_mm(target[m]) - cable_length_mm(start[m])) + slack[m]
        assert travel / cable_speed == pytest.approx(duration)
    # without the slack M2 would be given the speed of a 5° move and arrive late
    plain, plain_duration = synchronised_speeds(start, target, 0.5)
    assert plain_duration == pytest.approx(duration)  # M1 (no slack) is the longest either way
    assert speeds[2] > 2.0 * plain[2]


def test_loop_modules_are_the_ends_of_connections_on_a_cycle() -> None:
    from rhomorph_planner.timing import loop_modules

    assert loop_modules(three()) == set()  # an L: a tree
    assert loop_modules(three().connect(PAIR_A.connect)) == {1, 2, 3}  # the closed triangle
    config, pairs = demo("mu_seven.yaml", "mu_to_f_pairs.yaml")
    plan = Planner().plan(config, pairs)
    assert loop_modules(plan.steps[0].before) == set()  # the μ has no loop
    assert loop_modules(plan.steps[1].before) == {3, 4, 5, 7}  # step 1 closed M3-M4-M7-M5


def _step2() -> tuple[Any, dict[int, float], dict[int, float], dict[int, float]]:
    """μ → F step 2: the step, its start θ, its targets, and the slack each module takes up
    (M5, M6, M7 wound the other way in step 1's morph back; M3 and M4 never moved)."""
    from rhomorph_planner.timing import slack_to_take_up_mm

    config, pairs = demo("mu_seven.yaml", "mu_to_f_pairs.yaml")
    step = Planner().plan(config, pairs).steps[1]
    targets = dict(step.morph_targets)
    start = {m: step.before.thetas()[m] for m in targets}
    last = {m: (1 if start[m] > targets[m] else -1) for m in (5, 6, 7)}
    return step, start, targets, slack_to_take_up_mm(last, start, targets, 23.0)


def test_a_loop_morph_gives_every_moving_module_a_take_up_step_first() -> None:
    """μ → F step 2: every moving module, of the loop M3-M4-M7-M5 and M6 outside it, is first
    commanded a 0.5° step toward its target (no delay between them); none is commanded its
    target at the start; the expected duration covers the take-up and the longest travel (M6's
    45° after its slack, as the plain synchronised schedule has it)."""
    from rhomorph_planner.timing import TAKE_UP_STEP_RAD, loop_modules, morph_schedule

    step, start, targets, slack = _step2()
    assert slack[5] == slack[6] == slack[7] == 23.0 and slack[3] == slack[4] == 11.5
    assert loop_modules(step.before) >= {3, 4, 5, 7} and 6 not in loop_modules(step.before)
    sched = morph_schedule(start, targets, 0.5, slack, loop_modules(step.before))
    assert sorted(sched.take_up) == [3, 4, 5, 6, 7]
    for m, th in sched.take_up.items():
        assert th - start[m] == pytest.approx(math.copysign(TAKE_UP_STEP_RAD, targets[m] - start[m]))
    assert sched.speeds == {}
    _, plain_duration = synchronised_speeds(start, targets, 0.5, slack)
    assert sched.duration == pytest.approx(plain_duration)  # M6's 45° with its slack is the longest
    assert 0.0 < sched.loop_duration < sched.duration
    # without a loop (or with one module of it moving) nothing waits
    assert morph_schedule(start, targets, 0.5, slack, set()).take_up == {}
    assert morph_schedule(start, targets, 0.5, slack, {5, 1, 2}).take_up == {}
    # a module that stays is commanded its own θ at the start, not gated
    still = {**targets, 1: math.pi / 2}
    sched = morph_schedule({**start, 1: math.pi / 2}, still, 0.5, {**slack, 1: 0.0},
                           loop_modules(step.before))
    assert 1 not in sched.take_up and 1 in sched.speeds


def test_a_loop_module_whose_whole_move_is_smaller_than_the_step_takes_it_up_at_once() -> None:
    from rhomorph_planner.timing import morph_schedule, slack_taken_up

    start = {1: math.radians(90), 2: math.radians(90)}
    targets = {1: math.radians(110), 2: math.radians(90.2)}  # M2: 0.2°, under half theta_tol
    sched = morph_schedule(start, targets, 0.5, {1: 0.0, 2: 23.0}, {1, 2})
    assert sched.take_up[2] == targets[2] and sched.take_up[1] == pytest.approx(math.radians(90.5))
    tol = math.radians(0.5)
    # θ half the step on: the cable is taut; at the start or backwards: not yet
    assert slack_taken_up(start[1], math.radians(90.3), sched.take_up[1], tol)
    assert not slack_taken_up(start[1], math.radians(90.2), sched.take_up[1], tol)  # noise, not taut
    assert not slack_taken_up(start[1], math.radians(90.0), sched.take_up[1], tol)
    assert not slack_taken_up(start[1], math.radians(89.0), sched.take_up[1], tol)
    assert slack_taken_up(math.radians(100), math.radians(99.7), math.radians(99.5), tol)
    assert not slack_taken_up(math.radians(100), math.radians(100.1), math.radians(99.5), tol)
    assert slack_taken_up(start[2], start[2], sched.take_up[2], tol)  # 0.2°: not told from noise


class SlackFleet(SimFleet):
    """Modules as the drivers and the fake hardware make them: the cable L(θ) winds at a
    constant speed (the θ speed limit at the θ of the command), after a reversal the servo
    first runs `slack_mm` of cable travel with θ still (half of it when it never moved).
    `starve_when(module, θ target)`: right after the first command it accepts, the planner
    gets no CPU for `starve_s` while the modules go on (a SIGSTOP: its clock jumps);
    `starved_at`: when. `history`: (t, θ of every module) per tick."""

    def __init__(self, thetas: dict[int, float], slack_mm: float, starve_s: float = 0.0,
                 starve_when: Callable[[int, float], bool] | None = None) -> None:
        super().__init__(thetas)
        self.slack_mm, self.starve_s = slack_mm, starve_s
        self.starve_when = starve_when
        self.starved_at: float | None = None
        self.last_dir = {m: 0 for m in thetas}
        self.slack_left = {m: 0.0 for m in thetas}
        self.cable_speed = {m: 0.0 for m in thetas}
        self.history: list[tuple[float, dict[int, float]]] = []

    def sleep(self, seconds: float) -> None:
        from rhomorph_kinematics.mechanics import cable_length_mm

        end = self.t + max(seconds, 1e-6)
        while self.t < end:
            self.t += self.dt
            for m in self.th:
                self.stamp[m] = self.t
                if m in self.stuck:
                    continue
                run = self.cable_speed[m] * self.dt
                if self.slack_left[m] > 0.0:  # the servo winds through the slack, θ stands still
                    used = min(run, self.slack_left[m])
                    self.slack_left[m] -= used
                    run -= used
                length, goal = cable_length_mm(self.th[m]), cable_length_mm(self.target[m])
                length += max(-run, min(run, goal - length))
                self.th[m] = 2.0 * math.acos(max(-1.0, min(1.0, length / (4.0 * 140.0))))
            self.history.append((self.t, dict(self.th)))

    def send_servo(self, module: int, target_theta: float, max_speed: float) -> None:
        d = 1 if target_theta > self.th[module] else -1
        if d != self.last_dir[module]:
            self.slack_left[module] = self.slack_mm * (0.5 if self.last_dir[module] == 0 else 1.0)
        self.last_dir[module] = d
        self.cable_speed[module] = max_speed * 2.0 * 140.0 * math.sin(self.th[module] / 2.0)
        super().send_servo(module, target_theta, max_speed)
        if self.starved_at is None and self.starve_when is not None and self.starve_when(module, target_theta):
            self.starved_at = self.t
            self.sleep(self.starve_s)

    def send_hold(self, module: int) -> None:
        super().send_hold(module)
        self.slack_left[module] = 0.0


def _loop_spread(fleet: SlackFleet, start: dict[int, float], targets: dict[int, float], loop: list[int],
                 t_from: float) -> float:
    """Largest difference between the loop modules' fractions of their cable travel, from t_from
    until they arrive."""
    from rhomorph_kinematics.mechanics import cable_length_mm

    spread = 0.0
    for t, th in fleet.history:
        if t >= t_from:
            frac = [(cable_length_mm(th[m]) - cable_length_mm(start[m]))
                    / (cable_length_mm(targets[m]) - cable_length_mm(start[m])) for m in loop]
            if min(frac) > 0.999:
                break
            spread = max(spread, max(frac) - min(frac))
    return spread


def first_command_after_90(module: int) -> Callable[[int, float], bool]:
    """SlackFleet.starve_when: `module`'s first command after one to 90° (in μ → F: M6's first
    command of step 2, after step 1's morph back brought it to 90°)."""
    back = False

    def when(m: int, target: float) -> bool:
        nonlocal back
        if m != module:
            return False
        if abs(target - math.pi / 2.0) < 1e-9:
            back = True
            return False
        return back
    return when


@pytest.mark.parametrize("starve_s", [0.0, 0.3, 1.0])
def test_a_starved_planner_never_lets_a_module_of_a_loop_morph_run_ahead(starve_s: float) -> None:
    """The fault of test_e2e_starve, pure: μ → F on modules with slack, the planner starved
    right after step 2's first command to M6. Before 2026-12-17 M5 and M7 were commanded at
    once and M3, M4 0.128 / 0.151 s later by the PC's clock: starved 0.3 s, M5 and M7 ran 35 %
    of their travel ahead (the loop tore). Then the loop modules took up their slack on a
    0.5° step and got their targets in one go once every θ showed it, but M6, outside the loop
    (the module that makes step 2's connection), still got its target at once: it ran ahead
    of the loop by the take-up's time, and by the whole starve when starved (the dry run
    proved one path for the whole morph, every module at one fraction). Now every moving
    module takes up its slack and starts with the others: however long the planner is
    starved, the morph's fractions of travel stay together."""
    step, start, targets, _ = _step2()
    config, pairs = demo("mu_seven.yaml", "mu_to_f_pairs.yaml")
    plan = Planner().plan(config, pairs)
    fleet = SlackFleet(config.thetas(), slack_mm=23.0, starve_when=first_command_after_90(6),
                       starve_s=starve_s)
    result = Executor(fleet, ExecutionSettings(max_speed=1.0)).run(plan)
    assert result.success, result.message
    t2 = fleet.starved_at
    assert t2 is not None
    movers = [3, 4, 5, 6, 7]  # the loop M3-M4-M7-M5 and M6
    assert sorted(m for m in targets if targets[m] != start[m]) == movers
    # ≤ 0.5° of 22.5° (45° for M6) before the morph starts, then synchronised from one instant
    # (0.35 before the first fix for the loop; M6 0.1 ahead unstarved, most of its travel
    # ahead starved, before the second)
    spread = _loop_spread(fleet, start, targets, movers, t2)
    assert spread < 0.05, spread
    connect = min(t for t, _, _ in fleet.magnet_log if t > t2)  # step 2's morph ends
    step2 = [(t, m, th) for t, kind, m, th in fleet.log if kind == "servo" and m in movers
             and t2 <= t < connect]
    take_ups = [x for x in step2 if x[2] != targets[x[1]]]
    finals = [x for x in step2 if x[2] == targets[x[1]]]
    # the take-ups in one go (M7's after M6's, delayed by the starve that came in between)
    assert sorted(m for _, m, _ in take_ups) == movers
    assert max(t for t, *_ in take_ups) <= t2 + starve_s + 0.011
    assert sorted(m for _, m, _ in finals) == movers and len({t for t, *_ in finals}) == 1
    # the targets went out only once every θ had moved (the slack taken up)
    t_final = finals[0][0]
    th_then = next(th for t, th in fleet.history if t >= t_final)
    assert all(abs(th_then[m] - start[m]) >= math.radians(0.24) for m in movers), th_then
    assert t_final >= t2 + starve_s


def test_cancel_after_the_release_starts_no_morph_back_and_holds_the_connector() -> None:
    """Cancel in DISCONNECT: the release is set back to HOLD, no module starts to move."""
    plan = Planner().plan(three(), [PAIR_A])
    fleet = SimFleet(three().thetas())
    result = _run(fleet, plan, cancel_requested=lambda: bool(fleet.releases()))
    assert result.code == ErrorCode.CANCELED, result.message
    t_release = fleet.first_release_t()
    assert not [1 for t, k, _, _ in fleet.log if k == "servo" and t >= t_release]
    assert fleet.releases() == [(3, 3)]  # only the one before the cancel
    last_m3 = [e for _, k, m, e in fleet.log if k == "magnet" and m == 3][-1]
    assert last_m3[3] == Magnet.HOLD
    # the real configuration: the new latch and the old one (its release was taken back)
    assert set(result.configuration.connections) == set(three().connections) | {PAIR_A.connect}


def test_cancel_mid_morph_back_holds_theta_and_the_released_connector() -> None:
    plan = Planner().plan(three(), [PAIR_A])
    fleet = SimFleet(three().thetas())
    marks: list[float] = []

    def cancel() -> bool:
        if fleet.releases() and not marks:
            marks.append(fleet.t)
        return bool(marks) and fleet.t > marks[0] + 0.2  # 0.2 s into the morph back
    result = _run(fleet, plan, cancel_requested=cancel)
    assert result.code == ErrorCode.CANCELED and "morph_back" in result.message.replace(" ", "_"), result.message
    t_cancel = marks[0] + 0.2
    holds = [(m, th) for t, k, m, th in fleet.theta_log if k == "hold" and t > t_cancel]
    assert sorted(m for m, _ in holds) == [1, 2, 3]
    for m, th in holds:  # held where measured: on the way back from 120° to 90°
        assert math.radians(90) < th < math.radians(120)
    assert fleet.releases() == [(3, 3)]
    assert [e for _, k, m, e in fleet.log if k == "magnet" and m == 3][-1][3] == Magnet.HOLD


def test_edges_still_together_after_the_morph_back_fail_the_separation_check() -> None:
    """FK of the measured θ after the morph back must show the released edges apart."""
    import dataclasses

    plan = Planner().plan(three(), [PAIR_A])
    step = plan.steps[0]
    stay = dataclasses.replace(step, back_targets=dict(step.morph_targets))  # no morph back
    fleet = SimFleet(three().thetas())
    result = _run(fleet, dataclasses.replace(plan, steps=[stay]))
    assert result.code == ErrorCode.SEPARATION_FAILED, result.message
    assert "M1" in result.message and "M3" in result.message and "apart" in result.message
    assert [e for _, k, m, e in fleet.log if k == "magnet" and m == 3][-1][3] == Magnet.HOLD


class LateFleet(SimFleet):
    """Modules whose first telemetry reaches the planner only at `first_at` [s] (DDS discovery)."""

    def __init__(self, thetas: dict[int, float], first_at: dict[int, float]) -> None:
        super().__init__(thetas)
        self.first_at = first_at

    def theta(self, module: int) -> ThetaReading | None:
        if self.t < self.first_at.get(module, 0.0):
            return None
        return super().theta(module)


def test_a_goal_before_the_first_telemetry_waits_for_it_beyond_the_silent_timeout() -> None:
    plan = Planner().plan(three(), [PAIR_A])
    fleet = LateFleet(three().thetas(), {1: 0.5, 2: 1.2, 3: 0.9})  # silent_timeout_s is 0.2 here
    result = _run(fleet, plan)
    assert result.success, result.message
    assert min(t for t, *_ in fleet.log) >= 1.2  # nothing was sent before M2 was heard


def test_a_module_never_heard_aborts_not_ready_and_sends_nothing() -> None:
    plan = Planner().plan(three(), [PAIR_A])
    fleet = LateFleet(three().thetas(), {2: math.inf, 3: math.inf})
    result = Executor(fleet, ExecutionSettings(max_speed=0.5, silent_timeout_s=0.2,
                                               ready_timeout_s=1.0)).run(plan)
    assert result.code == ErrorCode.NOT_READY and result.steps_executed == 0
    assert result.message.startswith("not ready: no telemetry from M2, M3 yet"), result.message
    assert fleet.log == []  # zero commands
    assert result.configuration.connections == three().connections


def test_a_required_latch_source_that_never_spoke_aborts_not_ready() -> None:
    plan = Planner().plan(three(), [PAIR_A])
    fleet = SimFleet(three().thetas())  # latches None: the source has not published yet
    result = Executor(fleet, ExecutionSettings(max_speed=0.5, ready_timeout_s=0.5),
                      latches=LatchTopic(fleet.latched)).run(plan)
    assert result.code == ErrorCode.NOT_READY and "latch source" in result.message
    assert fleet.log == []


class OutageFleet(SimFleet):
    """A link outage from `t0` to `t1`: no telemetry, commands lost (nothing replayed after);
    the modules go on towards their last targets, as real ones do."""

    def __init__(self, thetas: dict[int, float], t0: float, t1: float) -> None:
        super().__init__(thetas)
        self.t0, self.t1 = t0, t1

    def _down(self) -> bool:
        return self.t0 <= self.t < self.t1

    def sleep(self, seconds: float) -> None:
        end = self.t + max(seconds, 1e-6)
        while self.t < end:
            super().sleep(self.dt)
            if self._down():
                for m in self.stamp:
                    self.stamp[m] = min(self.stamp[m], self.t0)

    def send_servo(self, module: int, target_theta: float, max_speed: float) -> None:
        if not self._down():
            super().send_servo(module, target_theta, max_speed)

    def send_hold(self, module: int) -> None:
        if not self._down():
            super().send_hold(module)

    def send_magnets(self, module: int, edges: Sequence[Magnet]) -> None:
        if not self._down():
            super().send_magnets(module, edges)


def test_after_an_outage_fk_only_re_reads_the_connections_from_fresh_theta() -> None:
    """Issue 17 (rest): with latch_source fk the re-read after a fault took fresh θ but the
    model's connections. An outage mid-morph: the modules finish the morph on their last
    targets and M2.P1-M3.P0 closes (latches); the result must say so."""
    plan = Planner().plan(three(), [PAIR_A])
    fleet = OutageFleet(three().thetas(), t0=0.2, t1=4.0)
    fleet.magnet_report_delay_s = 0.0
    result = Executor(fleet, ExecutionSettings(max_speed=0.5, silent_timeout_s=0.2),
                      latches=FkOnly()).run(plan)
    assert result.code == ErrorCode.MODULE_SILENT, result.message
    assert all(abs(fleet.th[m] - plan.steps[0].morph_targets[m]) < 1e-6 for m in (1, 2, 3))
    assert result.configuration.connections == three().connections | {PAIR_A.connect}
    assert "latched but not in the model: M2.P1–M3.P0" in result.message
    assert fleet.releases() == []
    # θ in the result: the fresh ones
    assert result.configuration.modules[2].theta == pytest.approx(fleet.th[2])


def test_a_loop_module_whose_take_up_never_shows_stops_the_loop_before_any_target() -> None:
    """M4's θ never moves (a jammed cable): the morph's targets are never sent; past the
    deadline the morph stops with TIMEOUT naming the take-up, every moving module is told to
    hold where it is (MODE_HOLD, no target), and nothing moved beyond its step (M6 outside
    the loop included)."""
    _, _, targets, _ = _step2()
    config, pairs = demo("mu_seven.yaml", "mu_to_f_pairs.yaml")
    plan = Planner().plan(config, pairs)
    fleet = SlackFleet(config.thetas(), slack_mm=23.0)
    original = fleet.send_servo
    step2_starts = first_command_after_90(6)
    jammed_at: list[float] = []

    def jam_m4_in_step_2(module: int, target_theta: float, max_speed: float) -> None:
        original(module, target_theta, max_speed)
        if not jammed_at and step2_starts(module, target_theta):
            fleet.stuck.add(4)
            jammed_at.append(fleet.t)
    fleet.send_servo = jam_m4_in_step_2  # type: ignore[method-assign]
    result = Executor(fleet, ExecutionSettings(max_speed=1.0)).run(plan)
    assert result.code == ErrorCode.TIMEOUT and result.steps_executed == 1, result.message
    assert "cable slack take-up not confirmed for M4" in result.message, result.message
    t2 = jammed_at[0]  # step 2's first command to M6
    after = [(kind, m, th) for t, kind, m, th in fleet.log if t >= t2 and kind in ("servo", "hold")]
    assert not [x for x in after if x[0] == "servo" and x[2] == targets[x[1]]]
    assert {m for kind, m, _ in after if kind == "hold"} == {3, 4, 5, 6, 7}
    at_t2 = next(th for t, th in fleet.history if t >= t2)
    for m in (3, 5, 6, 7):  # each moved its 0.5° step and no more
        assert abs(fleet.th[m] - at_t2[m]) <= math.radians(0.51), (m, math.degrees(fleet.th[m] - at_t2[m]))
