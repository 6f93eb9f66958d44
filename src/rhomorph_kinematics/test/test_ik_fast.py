"""The morph IK against the previous round's solver (ik_baseline) and against its own parts.

The exact residual model (_Model) is checked against the tree's FK residual (_Problem) and
finite differences; the vertex-loop closed form against the numeric solver and the baseline;
unreachable morphs must raise the same UnreachableError reasons as the baseline.
"""
import math
import random

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from numpy.testing import assert_allclose

from rhomorph_kinematics import ik
from rhomorph_kinematics.configuration import Configuration, Connection, ModuleSpec
from rhomorph_kinematics.constants import THETA_MAX, THETA_MIN
from rhomorph_kinematics.errors import UnreachableError
from rhomorph_kinematics.ik import CANNOT_MEET, RANGE_LIMITS, solve_morph
from rhomorph_kinematics.ik_baseline import solve_morph_baseline
from rhomorph_kinematics.lattice import configuration_from_lattice
from rhomorph_kinematics.tree import KinematicTree

D = math.radians


def paper_l(orient=(0, 1, 1)):
    """The paper's L: M1 at the corner, M2 east, M3 north."""
    return configuration_from_lattice({1: (0, 0), 2: (1, 0), 3: (0, 1)}, dict(zip((1, 2, 3), orient)), root=1)


M23 = Connection(2, 1, 3, 0)


def vertex_ring(n, degs):
    """n modules chained around one shared θ-vertex, open between M_n and M1."""
    mods = {i: ModuleSpec(i, D(degs[i - 1])) for i in range(1, n + 1)}
    return Configuration(mods, frozenset(Connection(i, 1, i + 1, 2) for i in range(1, n)), 1), Connection(n, 1, 1, 2)


def lattice_ring(cols, th1_deg=100.0):
    """2 x cols lattice cells as a closed snake minus one face (bench_kinematics' 10-module loop)."""
    cells = {}
    for x in range(cols):
        cells[x] = (x, 0)
        cells[2 * cols - 1 - x] = (x, 1)
    full = configuration_from_lattice(cells, root=0)
    ids = sorted(cells)

    def face(a, b):
        return next(c for c in full.connections if {c.module_a, c.module_b} == {a, b})

    snake = Configuration(full.modules, frozenset(face(a, b) for a, b in zip(ids, ids[1:])), 0)
    return snake.with_thetas({1: D(th1_deg)}), face(ids[-1], ids[0])


def two_blocks():
    """2x2 block M0..M3 (a latched loop) + M4, M5 east; M4–M5 open, θ4 = 80°."""
    full = configuration_from_lattice({0: (0, 0), 1: (0, 1), 2: (1, 1), 3: (1, 0), 4: (2, 0), 5: (2, 1)}, root=0)
    m45 = next(c for c in full.connections if {c.module_a, c.module_b} == {4, 5})
    return full.disconnect(m45).with_thetas({4: D(80)}), m45


def numeric_only(config, connect, movable=None):
    """The numeric (SQP) solver alone, without the closed form: θ of every module (BFS order)."""
    tree, current, constraints, var_list = ik._prepare(config, connect, None, None, movable)
    theta0 = np.array([current[m] for m in tree.order])
    problem = ik._Problem(tree, constraints, var_list)
    model = ik._Model(tree, constraints, var_list, theta0)
    x0 = theta0[problem.var_idx]
    th = theta0.copy()
    th[problem.var_idx] = ik._fast_solve(model, x0, x0, True, 60)
    return tree, problem, th


def distance(sol, config):
    now = config.thetas()
    return math.sqrt(sum((sol.thetas[m] - now[m]) ** 2 for m in now))


# -- the exact model -----------------------------------------------------------------------------
@pytest.mark.parametrize("case", ["l", "l000", "ring5", "lattice10", "blocks"])
def test_model_equals_the_fk_residual_and_its_derivatives(case):
    config, connect = {"l": (paper_l(), M23), "l000": (paper_l((0, 0, 0)), Connection(2, 2, 3, 1)),
                       "ring5": vertex_ring(5, [80] * 5), "lattice10": lattice_ring(5),
                       "blocks": two_blocks()}[case]
    tree, current, constraints, var_list = ik._prepare(config, connect, None, None, None)
    theta0 = np.array([current[m] for m in tree.order])
    problem = ik._Problem(tree, constraints, var_list)
    model = ik._Model(tree, constraints, var_list, theta0)
    rng = np.random.default_rng(len(case))
    for _ in range(10):
        x = rng.uniform(0.5, 2.6, len(var_list))  # also outside the range: the model is exact anywhere
        th = theta0.copy()
        th[problem.var_idx] = x
        r, e = model.residual(x)
        assert_allclose(r, problem.residual(th), atol=1e-9)
        jac, h = model.jacobian(e), 1e-6
        lam = rng.normal(size=model.m)
        hess = model.hessian(e, lam)
        for j in range(len(x)):
            xp, xm = x.copy(), x.copy()
            xp[j] += h
            xm[j] -= h
            rp, ep = model.residual(xp)
            rm, em = model.residual(xm)
            assert_allclose(jac[:, j], (rp - rm) / (2 * h), atol=1e-5)
            assert_allclose(hess[:, j], lam @ (model.jacobian(ep) - model.jacobian(em)) / (2 * h), atol=1e-5)


# -- the closed form -------------------------------------------------------------------------------
def test_fan_vertex_is_found_only_for_loops_about_one_vertex():
    c = paper_l()
    assert ik._fan(KinematicTree.build(c), M23) is not None
    ring, closing = vertex_ring(6, [70] * 6)
    assert ik._fan(KinematicTree.build(ring), closing) is not None
    lat, face = lattice_ring(3)
    assert ik._fan(KinematicTree.build(lat), face) is None  # 6 modules around a 2x3 block
    blocks, m45 = two_blocks()
    assert ik._fan(KinematicTree.build(blocks), m45) is not None  # M2, M3, M4, M5 about one vertex


@settings(max_examples=60, deadline=None)
@given(st.lists(st.floats(50.0, 130.0), min_size=3, max_size=3), st.sampled_from([(0, 1, 1), (0, 0, 0)]))
def test_closed_form_equals_the_numeric_solver_and_the_baseline(start_deg, orient):
    connect = M23 if orient == (0, 1, 1) else Connection(2, 2, 3, 1)
    c = paper_l(orient).with_thetas({m: D(v) for m, v in zip((1, 2, 3), start_deg)})
    try:
        ref = solve_morph_baseline(c, connect)
    except UnreachableError as err:
        if sum(start_deg if orient == (0, 1, 1) else [start_deg[0], 180 - start_deg[1], 180 - start_deg[2]]) < 180:
            # the angles at the vertex sum to < 180°: the baseline's wrapped direction error
            # pointed at 0 turns (θ = 0°) and gave up; one turn (360°) is reachable
            sol = solve_morph(c, connect)
            assert sol.residual_mm < 1e-6 and sol.residual_deg < 1e-6
            assert all(THETA_MIN <= v <= THETA_MAX for v in sol.thetas.values())
            return
        with pytest.raises(UnreachableError) as info:
            solve_morph(c, connect)
        assert info.value.reason == err.reason
        return
    sol = solve_morph(c, connect)  # closed form
    tree, problem, th = numeric_only(c, connect)
    for m in (1, 2, 3):
        assert sol.thetas[m] == pytest.approx(th[tree.index_of(m)], abs=1e-7)
        assert sol.thetas[m] == pytest.approx(ref.thetas[m], abs=1e-6)
        assert THETA_MIN <= sol.thetas[m] <= THETA_MAX
    assert sol.moved == ref.moved
    assert sol.residual_mm < 1e-6 and sol.residual_deg < 1e-6  # exact: Σ interior angles = 360°


@settings(max_examples=40, deadline=None)
@given(st.integers(3, 6), st.data())
def test_vertex_ring_closed_form_with_movable_subsets(n, data):
    degs = data.draw(st.lists(st.floats(50.0, 130.0), min_size=n, max_size=n))
    movable = data.draw(st.sets(st.integers(1, n), min_size=1))
    c, closing = vertex_ring(n, degs)
    kw = {"movable": movable, "allow_overlap": True}
    try:
        ref = solve_morph_baseline(c, closing, **kw)
    except UnreachableError as err:
        if sum(degs) < 180:  # the baseline aimed at 0 turns (θ = 0°); one turn may be reachable
            try:
                sol = solve_morph(c, closing, **kw)
            except UnreachableError as mine:
                assert mine.reason == err.reason
                return
            assert sol.residual_mm < 1e-6 and set(sol.moved) <= movable
            assert sum(math.degrees(v) for v in sol.thetas.values()) == pytest.approx(360.0, abs=1e-6)
            return
        with pytest.raises(UnreachableError) as info:
            solve_morph(c, closing, **kw)
        assert info.value.reason == err.reason
        return
    sol = solve_morph(c, closing, **kw)
    assert set(sol.moved) <= movable
    assert_allclose([sol.thetas[m] for m in c.modules], [ref.thetas[m] for m in c.modules], atol=1e-6)
    assert sol.residual_mm < 0.1 and sol.residual_deg < 0.05


def test_closed_form_unreachable_is_range_limits_with_the_module():
    c = paper_l((0, 0, 0)).with_thetas({2: D(70), 3: D(70)})
    with pytest.raises(UnreachableError, match=r"module 1 would need θ = 140\.0°") as info:
        solve_morph(c, Connection(2, 2, 3, 1), movable=[1])
    assert info.value.reason == RANGE_LIMITS
    # the three modules need 3 x 135° > 360° ... from 45° each, with M1 alone: 270° short
    ring, closing = vertex_ring(3, [45, 45, 45])
    with pytest.raises(UnreachableError) as info:
        solve_morph(ring, closing, movable=[1])
    # 270° is no rhombus's θ: the edges cannot meet at all, UNREACHABLE (issue 17.7), not a
    # range limit
    assert info.value.reason == CANNOT_MEET and "module 1 would need θ = 270.0°" in str(info.value)


def test_two_modules_that_would_fold_flat_cannot_meet():
    c = configuration_from_lattice({1: (0, 0), 2: (1, 0)}, root=1)
    with pytest.raises(UnreachableError) as info:
        solve_morph(c, Connection(1, 2, 2, 2))
    assert info.value.reason == CANNOT_MEET


# -- the numeric solver ------------------------------------------------------------------------------
def test_lattice_ring_is_at_least_as_close_as_the_baseline():
    """From a lattice loop (a singular point of the closure set) the SQP solver switches branch
    and gets closer than the baseline's first-order descent, with the residual at rounding."""
    config, face = lattice_ring(5)
    sol, ref = solve_morph(config, face), solve_morph_baseline(config, face)
    assert distance(sol, config) <= distance(ref, config) + 1e-9
    assert distance(sol, config) == pytest.approx(0.110379, abs=1e-5)
    assert sol.residual_mm < 1e-9 and sol.residual_deg < 1e-9
    tree = KinematicTree.build(config.with_thetas(sol.thetas).connect(face))
    (lr,) = tree.loop_residuals(tree.forward())
    assert lr.position_mm < 1e-6 and lr.angle_deg < 1e-6


@pytest.mark.parametrize("th1", [95.0, 100.0, 110.0])
def test_warm_start_gives_the_same_answer(th1):
    config, face = lattice_ring(4, th1)
    cold = solve_morph(config, face)
    warm = solve_morph(config, face, initial=cold.thetas)
    assert distance(warm, config) == pytest.approx(distance(cold, config), abs=1e-7)
    near = solve_morph(config, face, initial={m: v + 0.01 for m, v in cold.thetas.items()})
    assert distance(near, config) == pytest.approx(distance(cold, config), abs=1e-6)


def test_blocks_loop_stays_closed_and_matches_the_baseline():
    config, m45 = two_blocks()
    sol, ref = solve_morph(config, m45), solve_morph_baseline(config, m45)
    assert_allclose([sol.thetas[m] for m in range(6)], [ref.thetas[m] for m in range(6)], atol=1e-6)
    tree = KinematicTree.build(config.with_thetas(sol.thetas))
    for lr in tree.loop_residuals(tree.forward()):
        assert lr.position_mm < 1e-6 and lr.angle_deg < 1e-6


def random_case(rng, n):
    """A random polyomino of n cells (random orientations), a random spanning tree plus some
    latched loops, random θ, and a random pair of free edges at most two cells apart to connect."""
    cells, occ = {0: (0, 0)}, {(0, 0)}
    while len(cells) < n:
        x, y = rng.choice(sorted(occ))
        dx, dy = rng.choice([(1, 0), (-1, 0), (0, 1), (0, -1)])
        if (x + dx, y + dy) not in occ:
            occ.add((x + dx, y + dy))
            cells[len(cells)] = (x + dx, y + dy)
    full = configuration_from_lattice(cells, {i: rng.randrange(2) for i in cells}, root=0)
    conns = sorted(full.connections)
    rng.shuffle(conns)
    comp = {m: m for m in cells}

    def find(m):
        while comp[m] != m:
            m = comp[m]
        return m

    keep = []
    for c in conns:
        a, b = find(c.module_a), find(c.module_b)
        if a != b:
            comp[a] = b
            keep.append(c)
        elif rng.random() < 0.3:
            keep.append(c)
    cfg = Configuration(full.modules, frozenset(keep), 0)
    free = [(m, e) for m in cells for e in range(4) if cfg.connection_at(m, e) is None]
    pairs = [(p, q) for p in free for q in free if p[0] < q[0]
             and abs(cells[p[0]][0] - cells[q[0]][0]) + abs(cells[p[0]][1] - cells[q[0]][1]) <= 2]
    if not pairs:
        return None
    (ma, ea), (mb, eb) = rng.choice(pairs)
    th = {m: D(rng.choice([90.0, 90.0, rng.uniform(60.0, 120.0)])) for m in cells}
    return cfg.with_thetas(th), Connection(ma, ea, mb, eb)


def outcome(fn, config, connect):
    try:
        return fn(config, connect)
    except UnreachableError as err:
        return err.reason


def test_random_lattice_morphs_agree_with_the_baseline():
    """200 seeded random morphs on lattice fleets of 2..7 modules: every success of either
    solver is a success of both with the same θ (or, where the closest point is not unique, one
    at least as close); failures are UnreachableError for both, with the same reason except
    where the unbounded closure degenerates (θ at 0° or 180°, the baseline's choice there
    depended on the sign of a rounding error)."""
    rng = random.Random(12)
    same_reason = failures = successes = 0
    for _ in range(200):
        case = random_case(rng, rng.randint(2, 7))
        if case is None:
            continue
        config, connect = case
        new, old = outcome(solve_morph, config, connect), outcome(solve_morph_baseline, config, connect)
        if isinstance(old, str) or isinstance(new, str):
            assert isinstance(old, str) and isinstance(new, str), (connect, new, old)
            failures += 1
            same_reason += new == old
            continue
        successes += 1
        assert new.residual_mm < 0.1 and new.residual_deg < 0.05
        dth = max(abs(new.thetas[m] - old.thetas[m]) for m in config.modules)
        assert dth < 1e-5 or distance(new, config) <= distance(old, config) + 1e-7, connect
    assert successes >= 5 and failures >= 50
    assert same_reason >= 0.9 * failures, (same_reason, failures)


def test_bad_warm_start_is_rejected():
    from rhomorph_kinematics.errors import ThetaOutOfRangeError, UnknownModuleError
    config, face = lattice_ring(3)
    with pytest.raises(UnknownModuleError, match="module 42"):
        solve_morph(config, face, initial={42: D(90)})
    with pytest.raises(ThetaOutOfRangeError, match="module 1"):
        solve_morph(config, face, initial={1: D(150)})
