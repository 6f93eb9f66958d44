"""The lazy-proof search (Search._lazy_bfs): breadth-first over the candidate moves with
predicted successor states, only the moves of a plan proven by the dry run.

It is only as good as two facts, both tested here against the plain dry run: the prediction
(`Planner.predict_lattice_step`, and the landing cells the goal test uses) is the state the dry
run ends in for every move it accepts, and the plans are as short as a plain breadth-first
search over the dry run finds. A move whose proof fails is dropped and the search goes on."""
from __future__ import annotations

import random
from pathlib import Path

from rhomorph_kinematics import lattice

from rhomorph_planner.algorithm import Planner, tree_parents
from rhomorph_planner.moves import MoveGenerator
from rhomorph_planner.search import (FOUND, NO_LEGAL_MOVE, NO_SEQUENCE, Search, cells_of,
                                     plan_to_target, state_key)
from rhomorph_planner.target import TargetShape

from planner_fleets import bench_module

ROOT = Path(__file__).resolve().parents[3]


def test_prediction_is_the_dry_runs_state_for_every_accepted_move() -> None:
    bench = bench_module()
    rng = random.Random(21)
    gen, planner = MoveGenerator(), Planner()
    checked = 0
    for _ in range(14):
        config = bench.grow_fleet(rng.randint(3, 8), rng)
        states = [(config, tree_parents(planner.initialize_ktree(config)))]
        for c, parents in states[:3]:
            tree = gen.planner._build(c, parents)
            landing = {pair: gen.predicted_cells(c, pair) for pair in gen.candidates(c, tree)}
            for pair, step in gen.moves(c, parents):
                predicted = planner.predict_lattice_step(c, parents, pair)
                assert predicted is not None, pair
                assert state_key(*predicted) == state_key(step.after, step.parents), pair
                assert landing[pair] == cells_of(step.after), pair
                states.append((step.after, step.parents))
                checked += 1
    assert checked > 40


def _cases(count: int, rng: random.Random, sizes: tuple[int, ...]):
    bench = bench_module()
    gen = MoveGenerator()
    out = []
    while len(out) < count:
        config = bench.grow_fleet(rng.choice(sizes), rng)
        walk = bench.random_walk(config, rng.randint(1, 3), rng, gen)
        if walk is None:
            continue
        placement = rng.choice((0, 1, 2))  # exact, translate, rigid
        target = TargetShape(frozenset(cells_of(walk[0]).values()), placement)
        if not target.matches(cells_of(config)):
            out.append((config, target))
    return out


def test_lazy_plans_are_as_short_as_the_plain_breadth_first_search() -> None:
    bench = bench_module()
    rng = random.Random(4)
    lengths = []
    for config, target in _cases(10, rng, (3, 4, 5)):
        res = plan_to_target(config, target, method="bfs")
        ref_len, *_ = bench.plain_bfs(config, target, 120.0)
        assert ref_len is not None
        assert res.outcome == FOUND and res.proven_shortest
        assert len(res.pairs) == ref_len == res.lower_bound
        plan = Planner().plan(config, res.pairs)  # the plain dry run proves it again
        assert target.matches(cells_of(plan.final))
        assert [s.pair for s in res.plan.steps] == res.pairs
        lengths.append(ref_len)
    assert max(lengths) >= 2  # not only one-step plans


def test_lazy_and_eager_search_agree_on_larger_fleets() -> None:
    rng = random.Random(8)
    multi = 0
    for config, target in _cases(6, rng, (6, 7)):
        lazy = plan_to_target(config, target, method="bfs")
        eager = Search(config, target, method="bfs", lazy=False).run()
        assert lazy.outcome == eager.outcome == FOUND
        assert len(lazy.pairs) == len(eager.pairs)
        assert target.matches(cells_of(Planner().plan(config, lazy.pairs).final))
        # the lazy search ran the dry run on far fewer moves
        assert lazy.stats["candidates"] <= eager.stats["candidates"]
        multi += len(lazy.pairs) > 1
    assert multi >= 1


def test_a_move_whose_proof_fails_is_dropped_and_the_search_goes_on() -> None:
    # seeded cases in which the dry run refuses a move of the first candidate plan (the
    # lattice conditions are necessary, not sufficient: collisions on the path, torque, loops)
    cases = _cases(6, random.Random(1), (3, 4, 5, 6)) + _cases(3, random.Random(2), (3, 4, 5, 6))
    refused = 0
    for config, target in cases:
        res = plan_to_target(config, target, method="bfs")
        if res.stats["proofs_refused"] == 0:
            continue
        refused += 1
        eager = Search(config, target, method="bfs", lazy=False).run()
        assert res.outcome == eager.outcome == FOUND
        assert len(res.pairs) == len(eager.pairs)
        Planner().plan(config, res.pairs)
    assert refused >= 2, "no seeded case made the dry run refuse a move of a candidate plan"


def test_a_refused_only_move_ends_in_the_exact_answer() -> None:
    # P5, the torque case: the lattice conditions let its one candidate through, the dry run
    # refuses it (M_d < M_f at 45°); the lazy search drops it, finds no other path and hands
    # over to the eager search, which says there is no legal move at all
    config = lattice.configuration_from_lattice(
        {1: (0, 0), 2: (0, 1), 3: (0, 2), 4: (1, 0), 5: (1, 1)}, {}, root=1)
    goal = {1: (0, 0), 2: (0, 1), 3: (1, 2), 4: (1, 0), 5: (1, 1)}
    res = plan_to_target(config, TargetShape(frozenset(goal.values()), 0))
    assert res.outcome == NO_LEGAL_MOVE
    assert res.stats["proofs_refused"] >= 1


def test_an_unreachable_target_is_still_searched_to_the_end() -> None:
    # the L4's 8 reachable states hold no straight line (loops never open, README): no path
    # in the superset either, and the eager search counts what the dry run reaches
    config = lattice.configuration_from_lattice(
        {1: (0, 0), 2: (1, 0), 3: (2, 0), 4: (0, 1)}, {}, root=1)
    line = TargetShape(frozenset({(0, 0), (1, 0), (2, 0), (3, 0)}), 1)
    res = plan_to_target(config, line)
    eager = Search(config, line, method="bfs", lazy=False).run()
    assert res.outcome == eager.outcome == NO_SEQUENCE
    assert res.states_searched == eager.states_searched == 8
    assert "all 8 reachable configurations" in res.message


def test_a_superset_that_outgrows_the_cap_hands_over_to_the_eager_search() -> None:
    # μ reaches 18 states; the superset towards an unreachable line holds thousands (moves the
    # dry run would refuse spawn more): past LAZY_MAX_STATES the eager search decides, so
    # "no sequence exists" stays an answer within the deadline instead of a timeout
    from rhomorph_planner.persistence import load_configuration
    from rhomorph_planner.search import LAZY_MAX_STATES

    config, _ = load_configuration(ROOT / "src" / "rhomorph_bringup" / "config" / "mu_seven.yaml")
    line = TargetShape(frozenset((x, 0) for x in range(7)), 1)
    res = Search(config, line, method="bfs", deadline_s=120.0).run()
    assert res.outcome == NO_SEQUENCE and res.states_searched == 18
    # N counts search states (a configuration with its tree), and says how many configurations
    assert "all 18 reachable configurations" in res.message
    assert "14 distinct configurations" in res.message
    assert LAZY_MAX_STATES < res.stats["predicted"] < 4 * LAZY_MAX_STATES
    # with a cap of 40 superset states the hand-over comes sooner, with the same answer
    small = Search(config, line, method="bfs", deadline_s=120.0, lazy_max_states=40).run()
    assert (small.outcome, small.states_searched) == (NO_SEQUENCE, 18)
    assert small.stats["predicted"] < res.stats["predicted"]
