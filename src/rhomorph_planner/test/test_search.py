"""Target-shape search: optima known by hand, completeness of the move generator against the
plain dry run over every candidate, and the distinct outcomes (no sequence, no legal move,
timeout, cancel)."""
from __future__ import annotations

import itertools

import pytest
from rhomorph_kinematics import lattice
from rhomorph_kinematics.configuration import Connection

from rhomorph_planner.algorithm import Pair, Planner, tree_parents
from rhomorph_planner.errors import ErrorCode, PlanningError
from rhomorph_planner.moves import MoveGenerator
from rhomorph_planner.search import (CANCELED, FOUND, NO_LEGAL_MOVE, NO_SEQUENCE, TIMEOUT,
                                     Search, cells_of, plan_to_target, reachable)
from rhomorph_planner.target import TargetError, TargetShape, load_target, parse_target

from planner_fleets import CONFIG_DIR, PAIR_A, demo, three


def _fleet(cells, orientations=None):
    return lattice.configuration_from_lattice(cells, orientations or {}, root=1)


def _every_legal_pair(config):
    """The reference: every free edge pair × every latched connection through the dry run."""
    planner = Planner()
    parents = tree_parents(planner.initialize_ktree(config))
    latched = {end for c in config.connections for end in c.ends()}
    free = [(m, e) for m in config.modules for e in range(4) if (m, e) not in latched]
    out = set()
    for (a, ea), (b, eb) in itertools.combinations(free, 2):
        if a == b:
            continue
        for d in config.connections:
            pair = Pair(Connection(a, ea, b, eb), d)
            try:
                planner.morphpivoting(0, config, parents, pair)
            except PlanningError:
                continue
            out.add(pair)
    return out


@pytest.mark.parametrize("cells", [
    {1: (0, 0), 2: (1, 0), 3: (2, 0), 4: (0, 1)},              # L
    {1: (0, 0), 2: (1, 0), 3: (2, 0), 4: (1, 1)},              # T
    {1: (0, 0), 2: (1, 0), 3: (2, 0), 4: (0, 1), 5: (2, 1)},   # U (a 5-loop closes)
    {1: (1, 0), 2: (0, 0), 3: (2, 0), 4: (0, 1)},              # L rooted in the middle
])
def test_generator_finds_exactly_the_moves_the_dry_run_accepts(cells) -> None:
    config = _fleet(cells)
    parents = tree_parents(Planner().initialize_ktree(config))
    gen = MoveGenerator()
    found = {pair for pair, _ in gen.moves(config, parents)}
    assert found == _every_legal_pair(config)
    assert found  # each of these fleets has moves
    assert gen.stats.candidates < gen.stats.edge_pairs * len(config.connections)


def test_three_module_target_is_the_papers_single_step() -> None:
    target = TargetShape(frozenset({(0, 0), (1, 0), (1, 1)}), 0)
    res = plan_to_target(three(), target)
    assert res.outcome == FOUND and res.proven_shortest and res.lower_bound == 1
    assert res.pairs == [PAIR_A]
    assert target.matches(cells_of(res.final))


def test_mu_to_f_from_the_shape_is_one_subtree_pivot_shorter_than_the_hand_plan() -> None:
    config, hand = demo("mu_seven.yaml", "mu_to_f_pairs.yaml")
    target = load_target(CONFIG_DIR / "mu_to_f_target.yaml")
    res = plan_to_target(config, target, deadline_s=120.0)
    assert res.outcome == FOUND and res.proven_shortest
    # the hand-made plan (docs/demos.md) takes 2 steps; the pair M6-M7 pivots as one group
    # about (3, 1) when M5.P0-M6.P2 is released and M5.P1-M7.P2 connected
    assert len(hand) == 2 and len(res.pairs) == 1 == res.lower_bound
    assert res.pairs == [Pair(Connection(5, 1, 7, 2), Connection(5, 0, 6, 2))]
    # re-proven by the plain dry run, and it ends in the F
    plan = Planner().plan(config, res.pairs)
    assert sorted(cells_of(plan.final).values()) == sorted(target.cells)
    assert res.code == ErrorCode.NONE and res.states_searched >= 2
    assert res.stats['candidates'] < 10  # the landing that forms the F is proven first


def test_already_there_is_zero_steps() -> None:
    res = plan_to_target(three(), TargetShape(frozenset({(0, 0), (1, 0), (0, 1)}), 0))
    assert res.outcome == FOUND and res.pairs == [] and res.proven_shortest


def test_unreachable_target_searches_the_whole_reachable_set() -> None:
    res = plan_to_target(three(), parse_target({"rows": "###"}))
    assert res.outcome == NO_SEQUENCE and res.code == ErrorCode.NO_SEQUENCE
    assert res.states_searched == 3 == reachable(three())[0]
    assert "all 3 reachable configurations" in res.message


def test_a_fleet_without_any_legal_move_says_so() -> None:
    line = _fleet({1: (0, 0), 2: (1, 0), 3: (2, 0)})
    res = plan_to_target(line, parse_target({"rows": "##\n#."}))
    assert res.outcome == NO_LEGAL_MOVE and res.code == ErrorCode.NO_LEGAL_MOVE
    assert "no legal move at all" in res.message


def test_deadline_ends_the_search_with_a_lower_bound() -> None:
    config, _ = demo("mu_seven.yaml", "mu_to_f_pairs.yaml")
    target = parse_target({"rows": "#######", "placement": "rigid"})   # never reached
    ticks = itertools.count()
    res = Search(config, target, deadline_s=5.0, clock=lambda: float(next(ticks))).run()
    assert res.outcome == TIMEOUT and res.code == ErrorCode.PLANNING_TIMEOUT
    assert res.lower_bound >= 1 and "within 5 s" in res.message


def test_cancel_and_progress_callbacks() -> None:
    config, _ = demo("mu_seven.yaml", "mu_to_f_pairs.yaml")
    target = parse_target({"rows": "#######", "placement": "rigid"})   # never reached
    seen = []
    res = Search(config, target, cancel=lambda: len(seen) >= 3,
                 progress=lambda n, d: seen.append((n, d)), progress_period_s=0.0).run()
    assert res.outcome == CANCELED and res.code == ErrorCode.CANCELED
    assert len(seen) == 3 and all(n >= 1 for n, _ in seen)


def test_invalid_targets_and_settings_are_refused_before_searching() -> None:
    with pytest.raises(TargetError, match="2 cells but the fleet has 3"):
        plan_to_target(three(), parse_target({"rows": "##"}))
    with pytest.raises(TargetError, match="deadline"):
        plan_to_target(three(), parse_target({"rows": "##\n#."}), deadline_s=0.0)
    # (a fleet folded off 90° is planned: test_search_differential.py)


def test_greedy_finds_a_valid_plan_on_a_small_fleet() -> None:
    config = _fleet({1: (0, 0), 2: (1, 0), 3: (2, 0), 4: (0, 1)})
    goal_cells = None
    for pair, step in MoveGenerator().moves(config, tree_parents(Planner().initialize_ktree(config))):
        goal_cells = frozenset(cells_of(step.after).values())
        break
    assert goal_cells is not None
    res = plan_to_target(config, TargetShape(goal_cells, 0), method="greedy")
    assert res.outcome == FOUND and len(res.pairs) >= 1 and res.method == "greedy"
    assert Planner().plan(config, res.pairs).final is not None


def test_ik_cache_changes_no_answer() -> None:
    config = _fleet({1: (0, 0), 2: (1, 0), 3: (2, 0), 4: (0, 1), 5: (2, 1)})
    cached, plain = MoveGenerator(), MoveGenerator(max_cache_entries=0)
    assert reachable(config, generator=cached) == reachable(config, generator=plain)
    assert cached.stats.ik_cached > 0 and cached.stats.ik_solved < plain.stats.ik_solved


def test_release_by_either_end_turns_no_legal_move_into_a_plan() -> None:
    """The widening: M3 would release at 45° (M_d < M_f); its mate M2 at 112.5° can."""
    from rhomorph_planner.algorithm import PlannerSettings

    config = _fleet({1: (0, 0), 2: (0, 1), 3: (0, 2), 4: (1, 0), 5: (1, 1)})
    goal = {1: (0, 0), 2: (0, 1), 3: (1, 2), 4: (1, 0), 5: (1, 1)}
    target = TargetShape(frozenset(goal.values()), 0)
    paper = plan_to_target(config, target)
    assert paper.outcome == NO_LEGAL_MOVE
    wide = PlannerSettings(release_either_end=True)
    res = plan_to_target(config, target, settings=wide)
    assert res.outcome == FOUND and res.proven_shortest and len(res.pairs) == 1
    step = res.plan.steps[0]
    assert step.child == 3 and step.releasing_module == 2
    assert reachable(config)[0] == 1
    assert reachable(config, generator=MoveGenerator(wide))[0] == 2


def test_loops_never_open_every_release_is_a_bridge() -> None:
    """The research finding (README): a move can only release a bridge (the morph back restores
    every θ, so any other released pair would still coincide and re-latch), so a latched loop
    never opens and the cycle count m − n + 1 never decreases along any move."""
    import networkx as nx

    def cycles(config) -> int:
        return len(config.connections) - len(config.modules) + 1

    mu, hand = demo("mu_seven.yaml", "mu_to_f_pairs.yaml")
    first = Planner().plan(mu, hand[:1])      # M4.P0-M7.P1 latched by itself: a 4-loop
    start = first.final
    assert cycles(start) == 1
    gen = MoveGenerator()
    seen, frontier, moves = set(), [(start, first.final_parents)], 0
    loop_releases = 0
    while frontier and len(seen) < 6:
        config, parents = frontier.pop()
        for pair, step in gen.moves(config, parents):
            moves += 1
            g = config.graph()
            bridges = {frozenset(b) for b in nx.bridges(nx.Graph(g))}
            assert frozenset((pair.disconnect.module_a, pair.disconnect.module_b)) in bridges
            assert cycles(step.after) >= cycles(config)
            # the plain dry run refuses the same connect with any release inside a loop
            for other in sorted(config.connections):
                if frozenset((other.module_a, other.module_b)) in bridges:
                    continue
                loop_releases += 1
                with pytest.raises(PlanningError):
                    Planner().morphpivoting(0, config, parents, Pair(pair.connect, other))
            key = (tuple(sorted(cells_of(step.after).items())), step.after.connections)
            if key not in seen:
                seen.add(key)
                frontier.append((step.after, step.parents))
    assert moves >= 6 and loop_releases >= 6
