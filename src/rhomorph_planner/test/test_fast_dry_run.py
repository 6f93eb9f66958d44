"""The dry run's fast paths give the verdicts of straightforward reference implementations.

`Planner.morphpivoting` is the proof every plan rests on, so its speed-ups (the collision
check's one-pass separating axes, the loop-residual check batched over the samples, the
contacts and the lattice cells in plain floats for a few modules, the forward kinematics
memo, the candidate generator's bridges and chain signatures per module pair) must not
change a single verdict. `ReferencePlanner` below is the dry run written the plain way: the
path sampled one θ row at a time, every module pair through the per-pair `penetration_mm`,
every loop residual per sample, every pair of free edges compared one by one, the cells from
3x3 frames. Over a seeded corpus of random fleets, random walks, off-lattice states and every
free edge pair × latched connection, both must accept and refuse the same moves with the same
codes and messages, and end in the same states with the same θ.
"""
from __future__ import annotations

import itertools
import math
import random
from collections.abc import Callable, Iterator, Mapping
from typing import Any

import networkx as nx
import numpy as np
import pytest
from rhomorph_kinematics import collision, lattice
from rhomorph_kinematics.configuration import Configuration, Connection, ModuleSpec
from rhomorph_kinematics.constants import THETA_MAX, THETA_MIN
from rhomorph_kinematics.errors import KinematicsError
from rhomorph_kinematics.mechanics import cable_path
from rhomorph_kinematics.tree import KinematicTree

from rhomorph_planner.algorithm import (LATTICE_THETA, Pair, Planner, PlannerSettings, describe,
                                        loop_openings, tree_parents)
from rhomorph_planner.errors import ErrorCode, PlanningError
from rhomorph_planner.moves import MoveGenerator, _land, _land_fast, _pair, _subtree, chain_signature
from rhomorph_planner.search import state_key

from planner_fleets import bench_module


def reference_contacts(config: Configuration, tree: KinematicTree, thetas: Mapping[int, float],
                       tol_mm: float, tol_deg: float) -> list[Connection]:
    """Every pair of free edges of different modules, one by one (midpoints, antiparallel)."""
    poses = tree.forward(dict(thetas))
    latched = {end for c in config.connections for end in c.ends()}
    free = [(m, e) for m in poses.ids for e in range(4) if (m, e) not in latched]
    out = set()
    for (a, ea), (b, eb) in itertools.combinations(free, 2):
        if a == b:
            continue
        ma, da = poses.edge_midpoint_direction(a, ea)
        mb, db = poses.edge_midpoint_direction(b, eb)
        dot = -(math.cos(da) * math.cos(db) + math.sin(da) * math.sin(db))
        if float(np.sum((ma - mb) ** 2)) <= tol_mm ** 2 and dot >= math.cos(math.radians(tol_deg)) - 1e-12:
            out.add(Connection(a, ea, b, eb))
    return sorted(out)


def reference_morph_path(config: Configuration, start: Mapping[int, float], goal: Mapping[int, float],
                         tree: KinematicTree, samples: int, ignore: set[frozenset[int]],
                         tol_mm: float = 0.5, refine: int = 20) -> collision.Collision | None:
    """check_morph_path on the cable path, one sample at a time, every module pair through the
    per-pair penetration_mm."""
    a = np.array([start[m] for m in tree.order])
    b = np.array([goal[m] for m in tree.order])

    def hits(f: float) -> list[tuple[int, int, float]]:
        poses = tree.forward(cable_path(a, b, np.array([[f]]))[0])
        out = []
        for i, j in itertools.combinations(range(len(tree.order)), 2):
            ma, mb = sorted((tree.order[i], tree.order[j]))
            if frozenset((ma, mb)) in ignore:
                continue
            depth = collision.penetration_mm(poses.vertex_array[i], poses.vertex_array[j])
            if depth > tol_mm:
                out.append((ma, mb, depth))
        return sorted(out)

    first = next((k for k in range(samples + 1) if hits(k / samples)), None)
    if first is None:
        return None
    if first == 0:
        ma, mb, depth = hits(0.0)[0]
        return collision.Collision(ma, mb, 0.0, depth)
    lo, hi = (first - 1) / samples, first / samples
    for _ in range(refine):
        mid = 0.5 * (lo + hi)
        if hits(mid):
            hi = mid
        else:
            lo = mid
    ma, mb, depth = hits(hi)[0]
    return collision.Collision(ma, mb, hi, depth)


class ReferencePlanner(Planner):
    """The dry run with every fast path replaced by the plain implementation."""

    def _check_path(self, index: int, phase: str, config: Configuration, tree: KinematicTree,
                    start: Mapping[int, float], goal: Mapping[int, float],
                    allowed: Connection | None, capture: bool = False) -> None:
        where = f"step {index + 1}"
        s = self.settings
        hit = reference_morph_path(config, start, goal, tree, s.collision_samples,
                                   {frozenset((c.module_a, c.module_b)) for c in config.connections})
        if hit is not None:
            raise PlanningError(f"{where}: {phase}: M{hit.module_a} and M{hit.module_b} would "
                                f"collide at {100.0 * hit.fraction:.0f}% of the morph",
                                index, ErrorCode.COLLISION)
        n = s.collision_samples
        ids = sorted(start)
        path = cable_path(np.array([start[m] for m in ids]), np.array([goal[m] for m in ids]),
                          np.arange(1, n + 1)[:, None] / n)
        for k, row in enumerate(path if tree.cut_connections else (), start=1):
            poses = tree.forward(dict(zip(ids, row.tolist())))
            for res in tree.loop_residuals(poses):
                if res.position_mm > s.loop_tol_mm or res.angle_deg > s.loop_tol_deg:
                    raise PlanningError(
                        f"{where}: {phase}: the latched loop {res.connection.module_a}"
                        f"/{res.connection.module_b} torn ({res.position_mm:.1f} mm, "
                        f"{res.angle_deg:.1f}° at {100.0 * k / n:.0f}%)", index, ErrorCode.UNREACHABLE)
        if capture:
            return
        for c in reference_contacts(config, tree, goal, s.contact_tol_mm, s.contact_tol_deg):
            if allowed is not None and c == allowed:
                continue
            raise PlanningError(f"{where}: {phase}: free edges {describe(c)} would meet and latch "
                                "unplanned", index, ErrorCode.COLLISION)

    def _auto_latch(self, back_config: Configuration, tree_r: KinematicTree, disconnect: Connection,
                    ) -> tuple[tuple[Connection, ...], Configuration, KinematicTree]:
        auto = tuple(c for c in reference_contacts(back_config, tree_r, back_config.thetas(),
                                                   self.settings.contact_tol_mm,
                                                   self.settings.contact_tol_deg) if c != disconnect)
        for c in auto:
            back_config = back_config.connect(c)
        if auto:
            tree_r = self.rebuild(back_config, tree_parents(tree_r))
        return auto, back_config, tree_r

    def _with_cells(self, config: Configuration, tree: KinematicTree) -> Configuration:
        th = config.thetas()
        if any(abs(t - LATTICE_THETA) > self.settings.lattice_tol_rad for t in th.values()):
            return config
        poses = tree.forward(th)
        try:
            cells = lattice.cells_from_frames(poses.frames, poses.e0_edge, lattice.base_to_lattice(config))
        except KinematicsError:
            return config
        mods = {m: ModuleSpec(m, spec.theta, cells[m][0], cells[m][1]) for m, spec in config.modules.items()}
        return Configuration(mods, config.connections, config.root, config.root_edge,
                             name=config.name, base_frame=config.base_frame)


def _outcome(planner: Planner, config: Configuration, parents: Mapping[int, Connection | None],
             pair: Pair) -> tuple[object, ...]:
    """What a dry run decides: the error code and the kind of refusal, or the state it ends in."""
    try:
        step = planner.morphpivoting(0, config, parents, pair)
    except PlanningError as err:
        # the loop-tear message is worded differently above; the collision and IK ones are the same
        text = str(err) if "latched loop" not in str(err) else "torn"
        return ("refused", err.code, text)
    return ("accepted", state_key(step.after, step.parents), step.auto_latched, step.releasing_module,
            tuple(sorted((m, round(t, 9)) for m, t in step.morph_targets.items())),
            tuple(sorted((m, round(t, 9)) for m, t in step.after.thetas().items())))


def _corpus(seed: int, sizes: tuple[int, ...], fleets: int, pairs_per_state: int
            ) -> list[tuple[Configuration, dict[int, Connection | None], Pair]]:
    """Seeded (state, pair) cases: random polyominoes, random walks of legal moves, some states
    bent off the lattice (a cancelled morph leaves θ anywhere in range), and random free edge
    pairs × every latched connection (mostly refused) plus every candidate move (mostly accepted)."""
    bench = bench_module()
    rng = random.Random(seed)
    gen, planner = MoveGenerator(), Planner()
    out = []
    for n in sizes:
        for _ in range(fleets):
            config = bench.grow_fleet(n, rng)
            parents = tree_parents(planner.initialize_ktree(config))
            for _ in range(rng.randint(0, 3)):
                options = list(gen.moves(config, parents))
                if not options:
                    break
                _, step = rng.choice(options)
                config, parents = step.after, step.parents
            tree = planner._build(config, parents)
            out.extend((config, parents, pair) for pair in gen.candidates(config, tree))
            if rng.random() < 0.4:  # off the lattice: θ anywhere in range on a few modules
                bent = {m: rng.uniform(THETA_MIN + 0.05, THETA_MAX - 0.05)
                        for m in rng.sample(sorted(config.modules), min(2, n))}
                config = config.with_thetas(bent)
            latched = {e for c in config.connections for e in c.ends()}
            free = [(m, e) for m in config.modules for e in range(4) if (m, e) not in latched]
            combos = [(x, y) for x, y in itertools.combinations(free, 2) if x[0] != y[0]]
            rng.shuffle(combos)
            for (a, ea), (b, eb) in combos[:pairs_per_state]:
                for d in sorted(config.connections):
                    out.append((config, parents, Pair(Connection(a, ea, b, eb), d)))
    return out


@pytest.mark.parametrize("seed,settings", [(31, PlannerSettings()),
                                           (32, PlannerSettings(release_either_end=True))])
def test_dry_run_verdicts_equal_the_reference_implementation(seed: int, settings: PlannerSettings) -> None:
    fast, ref = Planner(settings), ReferencePlanner(settings)
    cases = _corpus(seed, (3, 4, 5, 6, 7), 3, 4)
    kinds: dict[object, int] = {}
    for config, parents, pair in cases:
        got, want = _outcome(fast, config, parents, pair), _outcome(ref, config, parents, pair)
        assert got == want, (pair, config)
        kind = got[1] if got[0] == "refused" else "accepted"
        kinds[kind] = kinds.get(kind, 0) + 1
    # the corpus exercises acceptance and the refusals the fast paths decide
    assert kinds.get("accepted", 0) >= 20, kinds
    assert kinds.get(ErrorCode.COLLISION, 0) >= 2, kinds
    assert len(kinds) >= 4, kinds


def test_morph_path_collisions_equal_the_per_sample_check() -> None:
    """check_morph_path (one vectorised pass) against the per-sample, per-pair reference, on
    random fleets bent to random θ: the same first collision, fraction and depth."""
    bench = bench_module()
    rng = random.Random(33)
    found = 0
    for _ in range(40):
        config = bench.grow_fleet(rng.randint(4, 9), rng)
        tree = KinematicTree.build(config)
        ids = sorted(config.modules)
        start = {m: rng.uniform(THETA_MIN, THETA_MAX) if rng.random() < 0.3 else config.modules[m].theta
                 for m in ids}
        goal = {m: rng.choice((THETA_MIN, THETA_MAX, rng.uniform(THETA_MIN, THETA_MAX)))
                if rng.random() < 0.8 else start[m] for m in ids}
        ignore = [(c.module_a, c.module_b) for c in config.connections if rng.random() < 0.5]
        got = collision.check_morph_path(config, start, goal, tree=tree, samples=24, path="cable",
                                         ignore=ignore)
        want = reference_morph_path(config, start, goal, tree, 24, {frozenset(p) for p in ignore})
        assert (got is None) == (want is None)
        if got is not None and want is not None:
            found += 1
            assert (got.module_a, got.module_b, got.fraction) == (want.module_a, want.module_b, want.fraction)
            assert got.depth_mm == pytest.approx(want.depth_mm, abs=1e-9)
    assert 8 <= found <= 32  # both verdicts occur


def test_loop_openings_equal_the_per_sample_residuals() -> None:
    """The batched loop-residual check gives tree.loop_residuals row by row."""
    rng = np.random.default_rng(34)
    # a 2 x 3 ring (one loop) and a 2 x 2 block (a loop through four modules) plus a tail
    for cells in ({1: (0, 0), 2: (1, 0), 3: (2, 0), 4: (2, 1), 5: (1, 1), 6: (0, 1)},
                  {1: (0, 0), 2: (1, 0), 3: (1, 1), 4: (0, 1), 5: (2, 1)}):
        config = lattice.configuration_from_lattice(cells, root=1)
        tree = KinematicTree.build(config)
        assert tree.cut_connections
        rows = rng.uniform(THETA_MIN, THETA_MAX, (40, len(tree.order)))
        pos, ang = loop_openings(tree, rows)
        for k, row in enumerate(rows):
            res = tree.loop_residuals(tree.forward(row))
            assert pos[k] == pytest.approx([r.position_mm for r in res], abs=1e-9)
            assert ang[k] == pytest.approx([r.angle_deg for r in res], abs=1e-9)


def reference_candidates(gen: MoveGenerator, config: Configuration, tree: KinematicTree) -> list[Pair]:
    """MoveGenerator.candidates written the plain way: networkx bridges, the chain signature
    from scratch for every edge pair."""
    latched = {end for c in config.connections for end in c.ends()}
    free = [(m, e) for m in sorted(config.modules) for e in range(4) if (m, e) not in latched]
    graph = nx.Graph()
    graph.add_nodes_from(config.modules)
    multi = set()
    for c in config.connections:
        if graph.has_edge(c.module_a, c.module_b):
            multi.add(frozenset((c.module_a, c.module_b)))
        graph.add_edge(c.module_a, c.module_b)
    bridges = {frozenset(b) for b in nx.bridges(graph)} - multi
    occupied = {s.cell: m for m, s in config.modules.items()}
    out = []
    for (a, ea), (b, eb) in itertools.combinations(free, 2):
        if a == b:
            continue
        path = tree.path(a, b)
        sig = chain_signature(tree, path, ea, eb)
        if not gen._could_meet(config, sig, a, ea, b, eb):
            continue
        mine = []
        for u, v in zip(path, path[1:]):
            if frozenset((u, v)) not in bridges:
                continue
            down = tree.parent_id.get(v) == u
            link = tree.parent[v] if down else tree.parent[u]
            assert link is not None
            far = _subtree(tree, v if down else u)
            landed = _land(config, far, a, ea, b, eb)
            if any(occupied.get(cell) not in (None, *far) for cell, _ in landed.values()):
                continue
            mine.append(Pair(Connection(a, ea, b, eb), link))
        if mine and not gen._can_close(sig):
            continue
        out.extend(mine)
    return out


def walked_states(rng: random.Random, sizes: tuple[int, int], steps: tuple[int, int],
                  new_generator: Callable[[], MoveGenerator]
                  ) -> Iterator[tuple[MoveGenerator, Configuration, Any]]:
    """16 grown fleets (sizes[0]..sizes[1] modules), each walked steps[0]..steps[1] random legal
    moves: (the fleet's generator, the state, its kinematic tree) before every move."""
    bench = bench_module()
    planner = Planner()
    for _ in range(16):
        config = bench.grow_fleet(rng.randint(*sizes), rng)
        parents = tree_parents(planner.initialize_ktree(config))
        gen = new_generator()
        for _ in range(rng.randint(*steps)):
            yield gen, config, planner._build(config, parents)
            options = list(gen.moves(config, parents))
            if not options:
                break
            _, step = rng.choice(options)
            config, parents = step.after, step.parents


def test_candidates_equal_the_reference_generator() -> None:
    shared = MoveGenerator()
    compared = 0
    for gen, config, tree in walked_states(random.Random(35), (3, 10), (0, 4), lambda: shared):
        assert gen.candidates(config, tree) == reference_candidates(gen, config, tree)
        compared += 1
    assert compared >= 16


def test_candidates_one_at_a_time_are_the_candidates() -> None:
    """`MoveGenerator.iter_candidates` (the lazy search's goal layer stops at the first
    target-forming move that proves) yields `candidates`' pairs in the same order, with their
    chain signatures and landing cells, with or without the closure proof and the landing test;
    and the lazy search's edge list gives the same edges however often and however far it is
    iterated."""
    from rhomorph_planner.search import _landed, _LazyEdges
    rng = random.Random(36)
    compared = 0
    for gen, config, tree in walked_states(rng, (3, 9), (1, 3), MoveGenerator):
        cells = {m: s.cell for m, s in config.modules.items()}
        for defer in (True, False):
            want = gen.candidates(config, tree, defer_closure=defer)
            got = list(gen.iter_candidates(config, tree, defer_closure=defer))
            assert [p for p, _, _ in got] == want
            for pair, sig, landed in got:
                assert _landed(cells, landed) == gen.predicted_cells(config, pair)
                assert sig == chain_signature(tree, tree.path(pair.connect.module_a,
                                                              pair.connect.module_b),
                                              pair.connect.edge_a, pair.connect.edge_b)
        some = set(rng.sample(sorted(set(cells.values())), 1))
        landing = (lambda cs: some <= set(cs.values()))  # noqa: E731
        assert [p for p, _, _ in gen.iter_candidates(config, tree, landing=landing)] == \
            gen.candidates(config, tree, landing=landing)
        every = gen.candidates(config, tree)
        lazy = _LazyEdges(iter(every))
        stop = rng.randint(0, len(every))
        assert [e for e, _ in zip(lazy, range(stop))] == every[:stop]
        assert list(lazy) == every and list(lazy) == every
        compared += 1
    assert compared >= 16


def test_fast_landing_is_land_for_every_edge_pair_and_far_side() -> None:
    """`_land_fast` (the generator's landing, cell sides looked up, quarter turns in one step)
    gives `_land`'s cells and orientations for every free edge pair × every subtree as the far
    side (either end in it), on walked states with modules of every orientation, and `_pair` is
    the Pair the constructor makes (equal, same hash and fields); the rotation and
    reach filter inlined in `iter_candidates` is covered by the reference generator test above."""
    rng = random.Random(37)
    compared = 0
    turns = set()
    for gen, config, tree in walked_states(rng, (3, 9), (0, 3), MoveGenerator):
        latched = {end for c in config.connections for end in c.ends()}
        free = [(m, e) for m in sorted(config.modules) for e in range(4) if (m, e) not in latched]
        sides = {(m, e): lattice.side_of(e, config.modules[m].orientation) for m, e in free}
        for (a, ea), (b, eb) in itertools.combinations(free, 2):
            if a == b:
                continue
            for top in tree.order[1:]:
                far = _subtree(tree, top)
                if (a in far) == (b in far):
                    continue
                want = _land(config, far, a, ea, b, eb)
                assert _land_fast(config, far, a, ea, b, eb, sides) == want
                turns.update(o for _, o in want.values())
                compared += 1
            c = Connection(a, ea, b, eb)
            d = rng.choice(sorted(config.connections))
            fast, full = _pair(c, d), Pair(c, d)
            assert fast == full and hash(fast) == hash(full) and fast.__dict__ == full.__dict__
    assert compared >= 500 and turns == {0, 1, 2, 3}


def test_morph_path_collisions_of_few_tested_pairs_equal_the_per_sample_check() -> None:
    """check_morph_path's path for at most two tested module pairs (every sample through the
    separating axes, no centre-distance filter: 3 modules with their two latched pairs ignored,
    the dry run's usual case) against the per-sample, per-pair reference: the same first
    collision, fraction and depth, on fleets of 2..6 modules with 0..3 pairs left to test."""
    bench = bench_module()
    rng = random.Random(37)
    found = few = 0
    for _ in range(320):
        n = rng.randint(2, 6)
        config = bench.grow_fleet(n, rng)
        tree = KinematicTree.build(config)
        ids = sorted(config.modules)
        start = {m: rng.uniform(THETA_MIN, THETA_MAX) if rng.random() < 0.3 else config.modules[m].theta
                 for m in ids}
        goal = {m: rng.choice((THETA_MIN, THETA_MAX, rng.uniform(THETA_MIN, THETA_MAX)))
                if rng.random() < 0.8 else start[m] for m in ids}
        every = list(itertools.combinations(ids, 2))
        latched = {(c.module_a, c.module_b) for c in config.connections}
        apart = [p for p in every if p not in latched]  # latched neighbours never overlap
        keep = rng.randint(0, 3)
        tested = set(rng.sample(apart, min(keep, len(apart))) if rng.random() < 0.8
                     else rng.sample(every, min(keep, len(every))))
        ignore = [p for p in every if p not in tested]
        few += len(tested) <= 2
        got = collision.check_morph_path(config, start, goal, tree=tree, samples=24, path="cable",
                                         ignore=ignore)
        want = reference_morph_path(config, start, goal, tree, 24, {frozenset(p) for p in ignore})
        assert (got is None) == (want is None)
        if got is not None and want is not None:
            found += 1
            assert (got.module_a, got.module_b, got.fraction) == (want.module_a, want.module_b, want.fraction)
            assert got.depth_mm == pytest.approx(want.depth_mm, abs=1e-9)
    assert few >= 200 and 14 <= found <= 200, (few, found)
