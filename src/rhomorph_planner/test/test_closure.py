"""The chain-closure proof before the morph IK (closure.py): its chain model against the
kinematic tree's FK, its symmetries, its rejections against an independent optimiser, and the
move generator with it against the generator without it (same accepted moves) on random
fleets and on the benchmark's fleets."""
from __future__ import annotations

import itertools
import math
import random
from pathlib import Path
from types import ModuleType

import numpy as np
import pytest
from rhomorph_kinematics.configuration import Configuration, Connection
from rhomorph_kinematics.constants import THETA_MAX, THETA_MIN

from rhomorph_planner.algorithm import Planner, edge_alignment, tree_parents
from rhomorph_planner.errors import PlanningError
from rhomorph_planner import closure
from rhomorph_planner.closure import (can_close, canonical, chain_pose, chain_pose_array,
                                      chain_residual)
from rhomorph_planner.moves import MoveGenerator, chain_signature

from planner_fleets import bench_module, three

ROOT = Path(__file__).resolve().parents[3]
TOL_MM, TOL_DEG = 6.0, 4.0  # PlannerSettings' contact tolerances


def _random_chains(rng: random.Random, fleets: int, per_fleet: int
                   ) -> list[tuple[Configuration, list[int], Connection]]:
    bench = bench_module()
    out = []
    for _ in range(fleets):
        config = bench.grow_fleet(rng.randint(3, 9), rng)
        tree = Planner().initialize_ktree(config)
        latched = {e for c in config.connections for e in c.ends()}
        free = [(m, e) for m in config.modules for e in range(4) if (m, e) not in latched]
        for _ in range(per_fleet):
            (a, ea), (b, eb) = rng.sample(free, 2)
            if a != b:
                out.append((config, tree.path(a, b), Connection(a, ea, b, eb)))
    return out


def test_chain_model_is_the_kinematic_trees_geometry() -> None:
    rng = random.Random(12)
    checked = 0
    for config, path, con in _random_chains(rng, 25, 8):
        tree = Planner().initialize_ktree(config)
        a, b = con.module_a, con.module_b
        sig = chain_signature(tree, path, con.edge_a if path[0] == a else con.edge_b,
                              con.edge_b if path[-1] == b else con.edge_a)
        thetas = dict(config.thetas())
        for m in path:
            thetas[m] = rng.uniform(THETA_MIN, THETA_MAX)
        got = chain_residual(sig, [thetas[m] for m in path])
        want = edge_alignment(tree, thetas, con)
        assert got == pytest.approx(want, abs=1e-6)
        batch = np.array([[thetas[m] for m in path]] * 2)
        u, z = chain_pose_array(sig, batch)
        su, sz = chain_pose(sig, [thetas[m] for m in path])
        assert abs(u[1] - su) < 1e-12 and abs(z[1] - sz) < 1e-9
        checked += 1
    assert checked > 150


def test_closed_form_of_a_canonical_chain_is_the_chain_model() -> None:
    # can_close evaluates canonical chains (every entry edge 0) by closure._canonical_pose_array;
    # it must be chain_pose_array's pose for every exit-edge sequence, at random θ in the box
    rng = np.random.default_rng(5)
    for k in range(1, 6):
        for outs in itertools.product(range(4), repeat=k):
            sig = tuple((0, o) for o in outs)
            th = rng.uniform(THETA_MIN, THETA_MAX, (7, k))
            u, z = chain_pose_array(sig, th)
            fu, fz = closure._canonical_pose_array(outs, th)
            assert np.max(np.abs(fu - u)) < 1e-12 and np.max(np.abs(fz - z)) < 1e-9, sig


def test_the_shipped_table_is_can_close_of_every_short_chain() -> None:
    # closure.TABLE_CLOSABLE answers for every canonical chain of 2..TABLE_MAX_LEN modules at
    # the default tolerances: recomputed here, chain by chain, by the proof itself
    shapes = {canonical(tuple((0, o) for o in outs))
              for k in range(2, closure.TABLE_MAX_LEN + 1)
              for outs in itertools.product(range(4), repeat=k)}
    closable = {"".join(str(o) for _, o in sig) for sig in shapes
                if can_close(sig, *closure.TABLE_TOL)}
    assert closable == closure.TABLE_CLOSABLE
    assert len(shapes) == 2790 and len(closable) == 401
    assert closure.table_answer(tuple((0, 1) for _ in range(3)), *closure.TABLE_TOL) is True
    assert closure.table_answer(((0, 1), (0, 2)), *closure.TABLE_TOL) is False
    assert closure.table_answer(((0, 1), (0, 2)), 5.0, 4.0) is None  # other tolerances: proven
    assert closure.table_answer(tuple((0, 1) for _ in range(7)), *closure.TABLE_TOL) is None


def test_canonical_signature_is_the_same_chain() -> None:
    rng = random.Random(3)
    for _ in range(150):
        k = rng.randint(2, 5)
        sig = tuple((i, (i + rng.randint(1, 3)) % 4) for i in (rng.randrange(4) for _ in range(k)))
        th = [rng.uniform(THETA_MIN, THETA_MAX) for _ in range(k)]
        # renumbered from the entry edge: θ -> π − θ where the entry edge is odd
        relabelled = tuple((0, (o - i) % 4) for i, o in sig)
        th_r = [t if i % 2 == 0 else math.pi - t for t, (i, _) in zip(th, sig)]
        assert chain_residual(relabelled, th_r) == pytest.approx(chain_residual(sig, th), abs=1e-6)
        # read from the far end
        backward = tuple((o, i) for i, o in reversed(sig))
        assert chain_residual(backward, th[::-1]) == pytest.approx(chain_residual(sig, th), abs=1e-6)
        assert can_close(canonical(sig), TOL_MM, TOL_DEG) == can_close(sig, TOL_MM, TOL_DEG)


def _best_closure(sig: tuple[tuple[int, int], ...], starts: int, rng: random.Random) -> float:
    """An independent search for a closing θ: Gauss-Newton (steps ≤ 0.2 rad, backtracking),
    projected on the box, from
    the corners and from random starts, on the residual (x, y [mm] / tol, deviation / tol);
    returns the smallest merit max(mm / tol_mm, deg / tol_deg) found (≤ 1: it closes)."""
    k = len(sig)

    def resid(x: np.ndarray) -> np.ndarray:
        u, z = chain_pose(sig, list(x))
        dev = (math.pi - math.atan2(u.imag, u.real) + math.pi) % (2 * math.pi) - math.pi
        return np.array([z.real / TOL_MM, z.imag / TOL_MM, math.degrees(dev) / TOL_DEG])

    def merit(x: np.ndarray) -> float:
        mm, deg = chain_residual(sig, list(x))
        return max(mm / TOL_MM, deg / TOL_DEG)

    corners = [np.array(c) for c in itertools.product((THETA_MIN, THETA_MAX), repeat=k)] if k <= 4 else []
    points = corners + [np.array([rng.uniform(THETA_MIN, THETA_MAX) for _ in range(k)])
                        for _ in range(starts)]
    best = math.inf
    for x in points:
        x = x.astype(float)
        for _ in range(60):
            r = resid(x)
            jac = np.empty((3, k))
            for i in range(k):
                d = np.zeros(k)
                d[i] = 1e-6
                jac[:, i] = (resid(x + d) - r) / 1e-6
            step = np.linalg.lstsq(jac, -r, rcond=None)[0]
            step *= min(1.0, 0.2 / max(float(np.linalg.norm(step)), 1e-12))  # a trust region
            cost = float(r @ r)
            for scale in (1.0, 0.5, 0.25, 0.1, 0.03):  # backtracking on the squared residual
                x_new = np.clip(x + scale * step, THETA_MIN, THETA_MAX)
                r_new = resid(x_new)
                if float(r_new @ r_new) < cost:
                    break
            else:
                break
            x = x_new
            best = min(best, merit(x))
        best = min(best, merit(x))
    return best


def test_every_rejected_chain_resists_an_independent_optimiser() -> None:
    rng = random.Random(5)
    rejected = accepted = 0
    seen = set()
    for config, path, con in _random_chains(rng, 14, 10):
        tree = Planner().initialize_ktree(config)
        sig = canonical(chain_signature(tree, path, con.edge_a if path[0] == con.module_a else con.edge_b,
                                        con.edge_b if path[-1] == con.module_b else con.edge_a))
        if sig in seen or len(sig) > 6:
            continue
        seen.add(sig)
        if can_close(sig, TOL_MM, TOL_DEG):
            accepted += 1
            continue
        rejected += 1
        assert _best_closure(sig, 12, rng) > 1.0, f"{sig}: a closing θ exists"
    assert rejected > 15 and accepted >= 1


def test_a_chain_that_closes_is_never_rejected() -> None:
    # paper (a): M2 and M3 close a 3-module loop at (135°, 45°, ...): the dry run accepts it
    config = three()
    tree = Planner().initialize_ktree(config)
    path = tree.path(2, 3)
    sig = chain_signature(tree, path, 1, 0)
    assert can_close(sig, TOL_MM, TOL_DEG)
    # the optimiser the rejections are checked with does find this closure
    assert _best_closure(sig, 12, random.Random(1)) <= 1.0
    # and a tolerance of zero width on an unreachable gap is refused
    assert not can_close(((0, 2), (0, 2)), TOL_MM, TOL_DEG)  # two straight modules, a 180° turn


def _states(bench: ModuleType, n: int, rng: random.Random, count: int
            ) -> list[tuple[Configuration, dict[int, Connection | None]]]:
    """Start fleets of the benchmark and the states along their random walks."""
    gen = MoveGenerator()
    out = []
    while len(out) < count:
        config = bench.grow_fleet(n, rng)
        parents = tree_parents(Planner().initialize_ktree(config))
        out.append((config, parents))
        moves = [s for _, s in gen.moves(config, parents)]
        if moves:
            step = rng.choice(moves)
            out.append((step.after, dict(step.parents)))
    return out


def _closure_rejections_the_dry_run_refuses(config: Configuration,
                                            parents: dict[int, Connection | None]) -> int:
    """Every pair the closure proof removes from the candidates is refused by the plain dry run
    (so the generator accepts exactly the same moves with and without it); their count."""
    tree = Planner().initialize_ktree(config, parents)
    with_filter = MoveGenerator()
    without = MoveGenerator(closure_filter=False)
    kept = set(with_filter.candidates(config, tree))
    every = without.candidates(config, tree)
    assert kept <= set(every)
    removed = [pair for pair in every if pair not in kept]
    for pair in removed:
        # the dry run with its IK behind the neighbourhood cache (one IK per connect; the cache
        # changes no answer: test_search.test_ik_cache_changes_no_answer)
        with pytest.raises(PlanningError):
            without.planner.morphpivoting(0, config, parents, pair)
    return len(removed)


@pytest.mark.parametrize("n", [3, 4, 5, 6, 7, 8, 9])
def test_closure_filter_removes_only_pairs_the_dry_run_refuses(n: int) -> None:
    bench = bench_module()
    rng = random.Random(1000 + n)
    removed = sum(_closure_rejections_the_dry_run_refuses(c, p)
                  for c, p in _states(bench, n, rng, 3))
    assert removed > 0  # the filter did cut candidates on these fleets


@pytest.mark.slow
def test_closure_filter_changes_no_move_on_the_benchmarks_own_fleets() -> None:
    """The fleets bench_shape_planner draws with its default seed (n = 3..9, 3 per n): the
    same moves with and without the closure proof (checked in full on the smaller ones)."""
    bench = bench_module()
    rng = random.Random(1)
    fleets = removed = 0
    for n in range(3, 10):
        for _, config, _ in bench.small_cases(n, 3, rng):
            parents = tree_parents(Planner().initialize_ktree(config))
            removed += _closure_rejections_the_dry_run_refuses(config, parents)
            if n <= 4:
                a = {pair for pair, _ in MoveGenerator().moves(config, parents)}
                b = {pair for pair, _ in MoveGenerator(closure_filter=False).moves(config, parents)}
                assert a == b, f"n={n}: the closure proof changed the accepted moves"
            fleets += 1
    assert fleets >= 21 and removed > 100


def test_memo_answers_a_renumbered_chain_from_the_first_proof(monkeypatch: pytest.MonkeyPatch) -> None:
    sig = ((1, 2), (1, 2), (3, 0))            # paper (a)'s loop
    renumbered = ((0, 1), (3, 0), (0, 1))     # the same shape, other edge numbers
    monkeypatch.setattr(closure, "USE_TABLE", False)  # the table would answer both
    closure.MEMO.clear()
    first = closure.can_close_memo(sig, TOL_MM, TOL_DEG)
    again = closure.can_close_memo(renumbered, TOL_MM, TOL_DEG)
    assert first == (True, False) and again == (True, True)
    assert closure.can_close_memo(sig, TOL_MM, TOL_DEG + 1.0)[1] is False  # tolerances are keyed


def test_the_table_answers_without_a_proof() -> None:
    closure.MEMO.clear()
    assert closure.can_close_memo(((1, 2), (1, 2), (3, 0)), TOL_MM, TOL_DEG) == (True, True)
    assert not closure.MEMO  # nothing proven, nothing memoised
