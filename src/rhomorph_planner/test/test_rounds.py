"""Parallel rounds: the scheduler (pure) and the proof of a round as one motion."""
from __future__ import annotations

import math
from collections.abc import Iterable

import numpy as np
import pytest
from rhomorph_kinematics.configuration import Connection

from rhomorph_planner.algorithm import Pair, Planner
from rhomorph_planner.comb import comb_fleet, gateways, size_for
from rhomorph_planner.errors import PlanningError
from rhomorph_planner.rounds import (Footprint, RoundFailure, RoundsPlan, conflict, plan_rounds,
                                     prove_round, same_configuration, schedule, step_footprint)

from planner_fleets import CONFIG_DIR, demo

CLEAR = 15.0


def _square(x: float, y: float, size: float = 100.0) -> np.ndarray:
    return np.array([[[x, y], [x + size, y], [x + size, y + size], [x, y + size]]], dtype=float)


def _fp(index: int, moving: Iterable[int] = (), ends: Iterable[int] = (),
        edges: Iterable[tuple[int, int]] = (), at: tuple[float, float] | None = None) -> Footprint:
    outlines = _square(*at) if at is not None else np.zeros((0, 4, 2))
    return Footprint(index, frozenset(moving), frozenset(ends), frozenset(edges), outlines)


def _rounds(rp: RoundsPlan) -> list[tuple[int, ...]]:
    return [r.step_indices for r in rp.rounds]


# ------------------------------------------------------------------ the scheduler on footprints
def test_schedule_merges_independent_steps_into_one_round() -> None:
    fps = [_fp(0, {1, 2}, {1, 2}, {(1, 0)}, (0, 0)), _fp(1, {3, 4}, {3, 4}, {(3, 0)}, (500, 0)),
           _fp(2, {5}, {5, 6}, {(5, 1)}, (1000, 0))]
    assert schedule(fps, CLEAR) == [[0, 1, 2]]


def test_schedule_keeps_a_step_after_the_one_it_depends_on() -> None:
    # step 1 moves a module step 0 moved; step 2 connects an edge step 0 released; step 3 is
    # free and joins the first round although it comes after them
    fps = [_fp(0, {1, 2}, {1, 2}, {(2, 1)}, (0, 0)), _fp(1, {2}, {2, 7}, {(7, 0)}, (0, 0)),
           _fp(2, {8}, {8, 6}, {(2, 1), (8, 3)}, (2000, 0)), _fp(3, {9}, {9}, {(9, 0)}, (4000, 0))]
    assert schedule(fps, CLEAR) == [[0, 3], [1, 2]]
    assert conflict(fps[0], fps[1], CLEAR) == "module M2"
    assert conflict(fps[0], fps[2], CLEAR) == "edge M2 P1"
    # a module one step moves is an end of the other's pair: dependent too
    fps[2] = _fp(2, {8}, {8, 2}, {(8, 3)}, (2000, 0))
    assert conflict(fps[0], fps[2], CLEAR) == "module M2"
    assert schedule(fps, CLEAR) == [[0, 3], [1], [2]]


def test_schedule_splits_steps_whose_swept_areas_meet() -> None:
    # disjoint modules and edges, but the second sweeps within 10 mm of the first
    fps = [_fp(0, {1}, {1}, {(1, 0)}, (0, 0)), _fp(1, {2}, {2}, {(2, 0)}, (110, 0))]
    assert conflict(fps[0], fps[1], CLEAR) == "swept area"
    assert schedule(fps, CLEAR) == [[0], [1]]
    assert schedule(fps, 5.0) == [[0, 1]]  # 10 mm apart is clear of a 5 mm clearance


def test_a_chain_of_dependencies_is_one_step_per_round() -> None:
    fps = [_fp(i, {i, i + 1}, {i, i + 1}, (), (0, 0)) for i in range(4)]
    assert schedule(fps, CLEAR) == [[0], [1], [2], [3]]


# ------------------------------------------------------------------ footprints from real steps
def test_a_tooths_footprint_is_its_three_modules_and_its_edges() -> None:
    config, teeth = comb_fleet(2)
    plan = Planner().plan(config, [t.forward() for t in teeth])
    fp = step_footprint(Planner(), plan.steps[0])
    t = teeth[0]
    assert fp.moving == {t.g1, t.g2, t.g3}  # the stem and the spine do not move
    assert fp.edges == {(t.g2, 1), (t.g3, 0), (t.g1, 2), (t.g3, 3)}
    assert len(fp.outlines) > 0


def test_mu_to_f_step_2_depends_on_step_1() -> None:
    # step 2 connects the edge step 1 released and moves the modules step 1 moved: running
    # them together (or step 2 first) would be wrong
    config, pairs = demo("mu_seven.yaml", "mu_to_f_pairs.yaml")
    plan = Planner().plan(config, pairs)
    a, b = (step_footprint(Planner(), s) for s in plan.steps)
    assert conflict(a, b, CLEAR) is not None
    rp = plan_rounds(Planner(), config, pairs)
    assert _rounds(rp) == [(0,), (1,)]
    assert same_configuration(rp.final, plan.final)


# ------------------------------------------------------------------ rounds proven as one motion
def test_independent_teeth_run_in_one_round_and_end_where_the_steps_end() -> None:
    config, teeth = comb_fleet(2)
    pairs = [t.forward() for t in teeth]
    rp = plan_rounds(Planner(), config, pairs)
    assert _rounds(rp) == [(0, 1, 2, 3)] and rp.fallbacks == ()
    (rnd,) = rp.rounds
    assert same_configuration(rnd.after, rp.sequential.final)
    assert {g.index: sorted(g.morph_targets) for g in rnd.groups} == {
        i: sorted((t.g1, t.g2, t.g3)) for i, t in enumerate(teeth)}
    assert all(abs(math.degrees(th) - 120.0) < 1e-6 for th in rnd.morph_targets.values())
    assert [(g.releasing_module, g.releasing_edge) for g in rnd.groups] == [(t.g3, 3) for t in teeth]
    # every connect latched together, then every release: connected at every instant
    assert rnd.connected.connections == config.connections | {p.connect for p in pairs}
    assert rnd.released.is_connected()
    for t in teeth:  # G3 pivoted onto G2: its cell is G2's cell one up
        g2_cell, g2_start = rnd.after.modules[t.g2].cell, config.modules[t.g2].cell
        assert g2_cell is not None and g2_start is not None
        assert rnd.after.modules[t.g3].cell == (g2_cell[0], g2_cell[1] + (1 if g2_start[1] > 0 else -1))


def test_interleaved_user_order_is_regrouped_but_keeps_each_tooth_in_order() -> None:
    config, teeth = comb_fleet(1)
    up, down = teeth
    pairs = [up.forward(), up.reverse(), down.forward(), down.reverse()]
    rp = plan_rounds(Planner(), config, pairs)
    assert _rounds(rp) == [(0, 2), (1, 3)]
    assert same_configuration(rp.final, rp.sequential.final)
    assert same_configuration(rp.final, config)  # forward then back: where it started


def test_sequential_goal_is_one_step_per_round() -> None:
    config, teeth = comb_fleet(1)
    rp = plan_rounds(Planner(), config, [t.forward() for t in teeth], sequential=True)
    assert _rounds(rp) == [(0,), (1,)]


def test_a_round_with_a_shared_module_is_refused_as_a_whole() -> None:
    config, teeth = comb_fleet(1)
    up = teeth[0]
    planner = Planner()
    tree = planner.initialize_ktree(config)
    with pytest.raises(RoundFailure):
        prove_round(planner, 0, config, {m: tree.parent[m] for m in tree.order},
                    [(0, up.forward()), (1, up.reverse())])


def test_a_round_that_fails_as_a_whole_falls_back_to_smaller_rounds(monkeypatch: pytest.MonkeyPatch) -> None:
    """A schedule that put a dependent step into the round (as if the scheduler had missed
    it): the proof of the whole round fails, the halves are proven, nothing unproven runs."""
    import rhomorph_planner.rounds as rounds

    config, teeth = comb_fleet(1)
    up, down = teeth
    pairs = [up.forward(), up.reverse(), down.forward()]
    monkeypatch.setattr(rounds, "schedule", lambda fps, clear: [[0, 1, 2]])
    rp = plan_rounds(Planner(), config, pairs)
    assert _rounds(rp) == [(0,), (1, 2)]
    assert rp.fallbacks and "steps 1, 2, 3" in rp.fallbacks[0]
    assert same_configuration(rp.final, rp.sequential.final)


def test_a_step_that_fails_where_it_was_moved_falls_back_to_the_steps_in_order(
        monkeypatch: pytest.MonkeyPatch) -> None:
    import rhomorph_planner.rounds as rounds

    config, teeth = comb_fleet(1)
    up = teeth[0]
    pairs = [up.forward(), up.reverse()]
    # a schedule that runs the reverse first: it cannot work there
    monkeypatch.setattr(rounds, "schedule", lambda fps, clear: [[1], [0]])
    rp = plan_rounds(Planner(), config, pairs)
    assert _rounds(rp) == [(0,), (1,)] and "one step per round" in rp.fallbacks[-1]


def test_infeasible_goal_is_rejected_as_in_order() -> None:
    config, teeth = comb_fleet(1)
    with pytest.raises(PlanningError):
        plan_rounds(Planner(), config, [teeth[0].forward(), teeth[0].forward()])


# ------------------------------------------------------------------ the comb fleets in config/
@pytest.mark.parametrize("n", [25, 50])
def test_comb_fleet_files_schedule_in_two_rounds(n: int) -> None:
    from rhomorph_planner.goalfile import load_goal
    from rhomorph_planner.persistence import load_configuration

    config, _ = load_configuration(CONFIG_DIR / f"comb_{n}.yaml")
    goal = load_goal(CONFIG_DIR / f"comb_{n}_pairs.yaml")
    pairs = [Pair(Connection(*a), Connection(*b)) for a, b in goal.pairs]
    assert len(config.modules) == n
    periods, extra = size_for(n)
    generated, teeth = comb_fleet(periods, extra)
    assert same_configuration(config, generated)
    rp = plan_rounds(Planner(), config, pairs)
    assert _rounds(rp) == [tuple(range(len(teeth))), tuple(range(len(teeth), len(pairs)))]
    assert same_configuration(rp.final, rp.sequential.final)


def test_gateways_serve_every_module_once_at_most_twelve_each() -> None:
    gws = gateways(list(range(1, 101)))
    assert len(gws) == 9 and max(len(g["modules"]) for g in gws) <= 12
    assert sorted(m for g in gws for m in g["modules"]) == list(range(1, 101))


def test_a_sequence_planned_by_the_target_search_is_scheduled_too() -> None:
    """h12's search plans the pairs (any ordered pair list will do): both teeth of a comb
    to their forward cells is two independent steps, one round."""
    from rhomorph_planner.search import FOUND, plan_to_target
    from rhomorph_planner.target import EXACT, TargetShape

    config, teeth = comb_fleet(1)
    goal = Planner().plan(config, [t.forward() for t in teeth]).final
    cells = frozenset(s.cell for s in goal.modules.values() if s.cell is not None)
    assert len(cells) == len(goal.modules)
    res = plan_to_target(config, TargetShape(cells, EXACT), deadline_s=120.0)
    assert res.outcome == FOUND and len(res.pairs) == 2, res.message
    rp = plan_rounds(Planner(), config, res.pairs)
    assert _rounds(rp) == [(0, 1)]
    assert {m: s.cell for m, s in rp.final.modules.items()} == {
        m: s.cell for m, s in goal.modules.items()}
