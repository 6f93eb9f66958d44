"""Rounds on the simulated FleetIO (pure: simulated clock, first-order servos)."""
from __future__ import annotations

import math
from collections.abc import Sequence
from pathlib import Path

import pytest
import yaml

from rhomorph_kinematics.configuration import Configuration

from rhomorph_planner.algorithm import Planner
from rhomorph_planner.comb import Tooth, comb_fleet
from rhomorph_planner.errors import ErrorCode
from rhomorph_planner.executor import Executor
from rhomorph_planner.fleet_io import ExecutionSettings, Feedback, Magnet, Phase
from rhomorph_planner.round_executor import RoundExecutor, RoundFeedback
from rhomorph_planner.rounds import RoundsPlan, plan_rounds

from test_executor import SimFleet

SETTINGS = ExecutionSettings(max_speed=0.5, silent_timeout_s=0.2)


def _teeth_round() -> tuple[Configuration, list[Tooth], RoundsPlan]:
    config, teeth = comb_fleet(1)
    plan = plan_rounds(Planner(), config, [t.forward() for t in teeth])
    assert [r.step_indices for r in plan.rounds] == [(0, 1)]
    return config, teeth, plan


def _servo_log(fleet: SimFleet, after: float = -1.0, kind: str = "servo") -> list[tuple[float, int, float]]:
    return [(t, m, th) for t, k, m, th in fleet.log if k == kind and t > after and isinstance(th, float)]


def test_a_round_drives_both_groups_at_once_and_releases_after_every_latch() -> None:
    config, teeth, plan = _teeth_round()
    fleet = SimFleet(config.thetas())
    feedback: list[Feedback] = []
    result = RoundExecutor(fleet, SETTINGS).run_rounds(plan, on_feedback=feedback.append)
    assert result.success, result.message
    assert (result.steps_executed, result.steps_total) == (2, 2)
    assert (result.rounds_executed, result.rounds_total) == (1, 1)
    assert result.configuration.connections == plan.final.connections
    # both groups' modules commanded in the first instant
    first = {m for t, m, _ in _servo_log(fleet) if t < 0.02}
    assert first == {m for t in teeth for m in (t.g1, t.g2, t.g3)}
    # every latch (HOLD on both ends of both connects) before the first release
    magnets = [(m, e) for _, k, m, e in fleet.log if k == "magnet" and isinstance(e, tuple)]
    i_release = next(i for i, (_, e) in enumerate(magnets) if Magnet.RELEASE in e)
    holds = {m for m, e in magnets[:i_release] if Magnet.HOLD in e}
    assert holds == {m for t in teeth for m in (t.g2, t.g3)}
    assert sorted(fleet.releases()) == sorted((t.g3, 3) for t in teeth)
    # feedback names the round, its steps and each group's phase, in order
    rf = [f for f in feedback if isinstance(f, RoundFeedback) and f.round_steps]
    assert all(f.round == 0 and f.rounds_total == 1 and f.round_steps == (0, 1) for f in rf)
    seen: list[Phase] = []
    for f in rf:
        assert len(set(f.group_phases)) == 1 and len(f.group_phases) == 2
        if not seen or seen[-1] != f.group_phases[0]:
            seen.append(f.group_phases[0])
    assert seen == [Phase.MORPH, Phase.CONNECT, Phase.DISCONNECT, Phase.MORPH_BACK]
    assert feedback[-1].phase == Phase.DONE and feedback[-1].progress == 1.0


def test_a_round_takes_the_time_of_one_step() -> None:
    config, teeth, plan = _teeth_round()
    par = SimFleet(config.thetas())
    assert RoundExecutor(par, SETTINGS).run_rounds(plan).success
    seq = SimFleet(config.thetas())
    assert Executor(seq, SETTINGS).run(plan.sequential).success
    assert par.t < 0.6 * seq.t, (par.t, seq.t)


def test_a_fault_in_one_group_holds_every_module_of_every_group() -> None:
    config, teeth, plan = _teeth_round()
    fleet = SimFleet(config.thetas())
    fleet.silent_after[teeth[0].g3] = 0.3  # the upper tooth's G3 stops reporting mid-morph
    result = RoundExecutor(fleet, SETTINGS).run_rounds(plan)
    assert result.code == ErrorCode.MODULE_SILENT and f"M{teeth[0].g3}" in result.message
    assert result.rounds_executed == 0 and result.steps_executed == 0
    t_fault = max(t for t, _, _ in _servo_log(fleet)) - 1e-9
    held = {m: th for t, m, th in _servo_log(fleet, t_fault, "hold")}
    everyone = {m for t in teeth for m in (t.g1, t.g2, t.g3)}
    assert everyone <= set(held)  # the other tooth holds too
    for m in everyone - {teeth[0].g3}:  # held where measured, on the way to 120°
        assert math.radians(90) < held[m] < math.radians(120)
        assert abs(fleet.th[m] - held[m]) < 1e-9
    before = dict(fleet.th)
    fleet.sleep(1.0)  # nothing moves afterwards
    assert all(abs(fleet.th[m] - before[m]) < 1e-9 for m in everyone)
    assert fleet.releases() == []


def test_a_latch_of_one_group_that_never_confirms_releases_nothing_in_the_round() -> None:
    config, teeth, plan = _teeth_round()
    fleet = SimFleet(config.thetas())
    fleet.latches = frozenset(config.connections | {teeth[1].forward().connect})  # not teeth[0]'s
    result = RoundExecutor(fleet, SETTINGS).run_rounds(plan)
    assert result.code == ErrorCode.LATCH_NOT_CONFIRMED, result.message
    assert f"M{teeth[0].g2} P1 – M{teeth[0].g3} P0" in result.message
    assert fleet.releases() == []


def test_cancel_mid_round_holds_both_groups() -> None:
    config, teeth, plan = _teeth_round()
    fleet = SimFleet(config.thetas())
    result = RoundExecutor(fleet, SETTINGS).run_rounds(plan, cancel_requested=lambda: fleet.t > 0.3)
    assert result.code == ErrorCode.CANCELED
    held = {m for _, m, _ in _servo_log(fleet, 0.3, "hold")}
    assert held == {m for t in teeth for m in (t.g1, t.g2, t.g3)}
    assert fleet.releases() == []


def test_two_rounds_of_two_steps_each_end_where_the_steps_end() -> None:
    config, teeth = comb_fleet(1)
    up, down = teeth
    pairs = [up.forward(), up.reverse(), down.forward(), down.reverse()]
    plan = plan_rounds(Planner(), config, pairs)
    fleet = SimFleet(config.thetas())
    result = RoundExecutor(fleet, SETTINGS).run_rounds(plan)
    assert result.success, result.message
    assert (result.rounds_executed, result.steps_executed) == (2, 4)
    assert result.configuration.connections == config.connections
    assert [r for r, _ in result.round_timings] == [0, 1]


def test_a_sequential_rounds_plan_runs_like_the_executor() -> None:
    config, teeth = comb_fleet(1)
    plan = plan_rounds(Planner(), config, [t.forward() for t in teeth], sequential=True)
    fleet = SimFleet(config.thetas())
    feedback: list[Feedback] = []
    result = RoundExecutor(fleet, SETTINGS).run_rounds(plan, on_feedback=feedback.append)
    assert result.success and (result.rounds_executed, result.rounds_total) == (2, 2)
    rounds = [f.round for f in feedback if isinstance(f, RoundFeedback)]
    assert rounds[0] == 0 and rounds[-1] == 1 and sorted(set(rounds)) == [0, 1]
    assert all(len(f.group_phases) == 1 for f in feedback
               if isinstance(f, RoundFeedback) and f.round_steps)


def test_no_command_goes_out_before_every_driver_subscribed_to_its_commands() -> None:
    """A command published before DDS matched the driver's subscription is lost (the module
    never moves, the morph times out): readiness waits for every command topic."""
    config, teeth, plan = _teeth_round()

    class LateDrivers(SimFleet):
        def unmatched_commands(self, modules: Sequence[int]) -> list[int]:
            return [m for m in modules if self.t < 0.5 and m == teeth[1].g2]

    class NeverDrivers(SimFleet):
        def unmatched_commands(self, modules: Sequence[int]) -> list[int]:
            return [teeth[1].g2]

    fleet = LateDrivers(config.thetas())
    result = RoundExecutor(fleet, SETTINGS).run_rounds(plan)
    assert result.success, result.message
    assert min(t for t, _, _ in _servo_log(fleet)) >= 0.5
    never = NeverDrivers(config.thetas())
    result = RoundExecutor(never, ExecutionSettings(max_speed=0.5, silent_timeout_s=0.2,
                                                    ready_timeout_s=0.3)).run_rounds(plan)
    assert result.code == ErrorCode.NOT_READY and f"commands of M{teeth[1].g2}" in result.message
    assert _servo_log(never) == []


def _two_mu(tmp: Path) -> tuple[Configuration, RoundsPlan]:
    """Two μ of experiment (b), the second 4 cells above the first, joined by a stem of three
    modules (M15-M17 on M1): μ → F on both, each step of the one in a round with the other's."""
    from rhomorph_kinematics.configuration import Connection
    from rhomorph_planner.algorithm import Pair
    from rhomorph_planner.persistence import load_configuration

    cells = {1: (0, 2), 2: (1, 2), 3: (2, 2), 4: (3, 2), 5: (2, 1), 6: (2, 0), 7: (3, 0)}
    cells |= {m + 7: (x, y + 4) for m, (x, y) in list(cells.items())} | {15: (0, 3), 16: (0, 4), 17: (0, 5)}
    doc = {"fleet": {"name": "two_mu", "root": 1, "root_edge": 0},
           "modules": [{"id": m, "cell": list(c), "orientation": 0, "theta_deg": 90} for m, c in sorted(cells.items())],
           "connections": "lattice"}
    path = tmp / "two_mu.yaml"
    path.write_text(yaml.safe_dump(doc))
    config, _ = load_configuration(path)

    def pair(k: int, c: tuple[int, int, int, int], d: tuple[int, int, int, int]) -> Pair:
        return Pair(Connection(c[0] + k, c[1], c[2] + k, c[3]), Connection(d[0] + k, d[1], d[2] + k, d[3]))
    step1, step2 = ((5, 1, 7, 2), (6, 1, 7, 3)), ((6, 1, 7, 3), (5, 0, 6, 2))
    plan = plan_rounds(Planner(), config, [pair(0, *step1), pair(7, *step1), pair(0, *step2), pair(7, *step2)])
    assert [r.step_indices for r in plan.rounds] == [(0, 1), (2, 3)]
    return config, plan


@pytest.mark.parametrize("starve_s", [0.0, 0.3])
def test_a_starved_planner_never_lets_a_loop_of_a_round_run_ahead(tmp_path: Path, starve_s: float) -> None:
    """The round executor's morphs get test_executor's fix too: round 2 moves the latched loops
    M3-M4-M7-M5 and M10-M11-M14-M12 at once, with M6 and M13 outside them; the planner starved
    right after the round's first command to M6. Every moving module takes up its slack first
    (all in the first instant), the targets go out together once every take-up shows, and
    neither group's fractions of travel spread apart."""
    from test_executor import SlackFleet, _loop_spread, first_command_after_90

    config, plan = _two_mu(tmp_path)
    rnd = plan.rounds[1]
    targets = {m: t for g in rnd.groups for m, t in g.morph_targets.items()}
    fleet = SlackFleet(config.thetas(), slack_mm=23.0, starve_when=first_command_after_90(6),
                       starve_s=starve_s)
    result = RoundExecutor(fleet, ExecutionSettings(max_speed=1.0)).run_rounds(plan)
    assert result.success, result.message
    t2 = fleet.starved_at
    assert t2 is not None
    loops = [[3, 4, 5, 6, 7], [10, 11, 12, 13, 14]]  # each μ's loop and the module outside it
    start = {m: th for m, th in next(th for t, th in fleet.history if t >= t2).items()}
    for loop in loops:
        spread = _loop_spread(fleet, {m: th for m, th in start.items()}, targets, loop, t2)
        assert spread < 0.05, (loop, spread)
    connect = min(t for t, _, _ in fleet.magnet_log if t > t2)
    sent = [(t, m, th) for t, kind, m, th in fleet.log if kind == "servo" and t2 <= t < connect]
    loop_modules = {m for loop in loops for m in loop}
    take_ups = {(t, m) for t, m, th in sent if m in loop_modules and th != targets[m]}
    finals = {(t, m) for t, m, th in sent if m in loop_modules and th == targets[m]}
    # the take-ups in one go (those after M6's delayed by the starve that came in between)
    assert {m for _, m in take_ups} == loop_modules and max(t for t, _ in take_ups) <= t2 + starve_s + 0.011
    assert {m for _, m in finals} == loop_modules and len({t for t, _ in finals}) == 1
    assert min(t for t, _ in finals) >= t2 + starve_s
