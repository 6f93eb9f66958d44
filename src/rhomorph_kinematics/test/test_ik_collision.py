"""Morph IK (paper's 3-module experiment first), unreachable reasons, collision along θ paths."""
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from numpy.testing import assert_allclose

from rhomorph_kinematics.collision import (check_morph_path, penetration_mm, penetrations_mm,
                                           require_collision_free)
from rhomorph_kinematics.configuration import Connection
from rhomorph_kinematics.constants import THETA_MAX, THETA_MIN
from rhomorph_kinematics.contacts import find_contacts
from rhomorph_kinematics.errors import (
    CollisionError,
    EdgeAlreadyLatchedError,
    ThetaOutOfRangeError,
    UnknownModuleError,
    UnreachableError,
)
from rhomorph_kinematics.ik import CANNOT_MEET, CONFLICTING_LOOP, NO_MOBILITY, OVERLAP, RANGE_LIMITS, solve_morph
from rhomorph_kinematics.lattice import cells_from_poses, configuration_from_lattice
from rhomorph_kinematics.mechanics import check_release
from rhomorph_kinematics.tree import KinematicTree, connection_residual

D = math.radians


def paper_l():
    """M1 at the corner, M2 east, M3 north; orientations make θ the angle at the shared vertex."""
    return configuration_from_lattice({1: (0, 0), 2: (1, 0), 3: (0, 1)}, {1: 0, 2: 1, 3: 1}, root=1)


M23 = Connection(2, 1, 3, 0)  # M2's north face (P1 at o=1) to M3's east face (P0 at o=1)
M13 = Connection(1, 2, 3, 3)


def test_paper_three_module_experiment():
    c = paper_l()
    assert c.connections == frozenset({Connection(1, 1, 2, 2), M13})
    sol = solve_morph(c, M23)
    for m in (1, 2, 3):
        assert math.degrees(sol.thetas[m]) == pytest.approx(120.0, abs=1e-5)
    assert set(sol.moved) == {1, 2, 3}
    assert sol.residual_mm < 0.1 and sol.residual_deg < 0.05
    # the solved pose really brings the faces together, and the path there is free
    c120 = c.with_thetas(sol.thetas)
    poses = KinematicTree.build(c120).forward()
    r = connection_residual(poses, M23)
    assert r.position_mm < 1e-6 and r.angle_deg < 1e-6
    assert find_contacts(c120, poses, tol_mm=0.1, tol_deg=0.05) == [M23]
    assert check_morph_path(c, c.thetas(), sol.thetas) is None
    # connect M2–M3, release M1–M3 (single-sided release allowed at 120°), back to 90°
    closed = c120.connect(M23)
    t_closed = KinematicTree.build(closed)
    assert len(t_closed.cut_connections) == 1
    (lr,) = t_closed.loop_residuals(t_closed.forward())
    assert lr.position_mm < 1e-6
    check_release(3, sol.thetas[3])
    released = closed.disconnect(M13)
    back = released.with_thetas({m: D(90) for m in (1, 2, 3)})
    cells = cells_from_poses(back, KinematicTree.build(back).forward())
    assert cells[1] == ((0, 0), 0) and cells[2] == ((1, 0), 1)
    assert cells[3] == ((1, 1), 0)  # M3 pivoted about the shared vertex onto M2's north face


def test_other_l_orientation_needs_unequal_angles():
    # orientation 0 everywhere: θ1 (M1's NE corner) = θ2 + θ3 (π − θ at M2's NW, M3's SE)
    c = configuration_from_lattice({1: (0, 0), 2: (1, 0), 3: (0, 1)}, root=1)
    sol = solve_morph(c, Connection(2, 2, 3, 1))
    deg = {m: math.degrees(v) for m, v in sol.thetas.items()}
    assert deg[1] == pytest.approx(120, abs=1e-5)
    assert deg[2] == pytest.approx(60, abs=1e-5) and deg[3] == pytest.approx(60, abs=1e-5)


def test_solution_is_closest_to_current():
    c = paper_l().with_thetas({1: D(100), 2: D(90), 3: D(95)})
    sol = solve_morph(c, M23)
    th = np.array([sol.thetas[m] for m in (1, 2, 3)])
    # closest point of {Σθ = 360°} to (100, 90, 95): equal shifts of (360 − 285)/3 = 25°
    assert_allclose(np.degrees(th), [125, 115, 120], atol=1e-5)
    assert np.all((th >= THETA_MIN) & (th <= THETA_MAX))


def test_solution_at_range_limit_is_clamped_and_still_closes():
    # M1 starts at 130: the unconstrained closest would put it at 150°, so it stops at 135°
    c = paper_l().with_thetas({1: D(130), 2: D(70), 3: D(70)})
    sol = solve_morph(c, M23)
    deg = {m: math.degrees(v) for m, v in sol.thetas.items()}
    assert deg[1] == pytest.approx(135, abs=1e-6)
    assert deg[2] == pytest.approx(112.5, abs=1e-4) and deg[3] == pytest.approx(112.5, abs=1e-4)
    assert sol.residual_mm < 0.1


def test_unreachable_range_limits():
    c = configuration_from_lattice({1: (0, 0), 2: (1, 0), 3: (0, 1)}, root=1).with_thetas({2: D(70), 3: D(70)})
    with pytest.raises(UnreachableError, match=r"module 1 would need θ = 140\.0°") as info:
        solve_morph(c, Connection(2, 2, 3, 1), movable=[1])
    assert info.value.reason == RANGE_LIMITS


def two_blocks():
    """2x2 block M0..M3 (latched loop) + M4 east of M3 and M5 east of M2; M4–M5 open, θ4 = 80°."""
    full = configuration_from_lattice({0: (0, 0), 1: (0, 1), 2: (1, 1), 3: (1, 0), 4: (2, 0), 5: (2, 1)}, root=0)
    m45 = next(c for c in full.connections if {c.module_a, c.module_b} == {4, 5})
    return full.disconnect(m45).with_thetas({4: D(80)}), m45


def test_unreachable_conflicting_loop():
    c, m45 = two_blocks()
    # around the vertex shared by M2, M3, M4, M5: θ3 − θ2 = θ4 − θ5 = −10°, but the latched
    # block loop (θ0 + θ2 = θ1 + θ3) with M0, M1 held forces θ2 = θ3
    with pytest.raises(UnreachableError, match="conflicting loop") as info:
        solve_morph(c, m45, movable=[2, 3])
    assert info.value.reason == CONFLICTING_LOOP
    assert "M0.P" in str(info.value) or "M1.P" in str(info.value)


def test_other_loops_stay_closed():
    c, m45 = two_blocks()
    sol = solve_morph(c, m45)
    c2 = c.with_thetas(sol.thetas)
    tree = KinematicTree.build(c2)
    poses = tree.forward()
    for lr in tree.loop_residuals(poses):
        assert lr.position_mm < 0.1 and lr.angle_deg < 0.05, lr
    r = connection_residual(poses, m45)
    assert r.position_mm < 0.1 and r.angle_deg < 0.05


def test_unreachable_cannot_meet_and_no_mobility():
    c = configuration_from_lattice({1: (0, 0), 2: (1, 0)}, root=1)
    with pytest.raises(UnreachableError) as info:
        solve_morph(c, Connection(1, 2, 2, 2))  # would need θ1 − θ2 = 180°
    assert info.value.reason == CANNOT_MEET and "M1.P2–M2.P2" in str(info.value)
    with pytest.raises(UnreachableError) as info:
        solve_morph(paper_l(), M23, movable=[])
    assert info.value.reason == NO_MOBILITY


def test_ik_bad_input():
    c = paper_l()
    with pytest.raises(EdgeAlreadyLatchedError, match="module 1 edge 1"):
        solve_morph(c, Connection(1, 1, 3, 1))
    with pytest.raises(UnknownModuleError, match="module 9"):
        solve_morph(c, Connection(2, 1, 9, 0))
    with pytest.raises(ThetaOutOfRangeError, match="module 2"):
        solve_morph(c, M23, thetas={2: D(20)})
    with pytest.raises(UnknownModuleError, match="module 7"):
        solve_morph(c, M23, movable=[7])


def test_penetration_of_shared_edge_and_vertex_is_zero():
    sq = np.array([[0, 0], [1, 0], [1, 1], [0, 1]], float)
    assert penetration_mm(sq, sq + [1, 0]) == pytest.approx(0.0)  # shared edge
    assert penetration_mm(sq, sq + [1, 1]) == pytest.approx(0.0)  # touching vertex
    assert penetration_mm(sq, sq + [0.75, 0]) == pytest.approx(0.25)


def test_vectorised_penetration_equals_the_pairwise_one():
    """The dry run's batched separating-axis test gives the per-pair depth on random rhombi
    (overlapping, touching-free and apart), to rounding."""
    rng = np.random.default_rng(7)

    def rhombus(c: np.ndarray, th: float, yaw: float) -> np.ndarray:
        a = 140.0
        v = np.array([[0, 0], [a, 0], [a + a * math.cos(th), a * math.sin(th)],
                      [a * math.cos(th), a * math.sin(th)]])
        r = np.array([[math.cos(yaw), -math.sin(yaw)], [math.sin(yaw), math.cos(yaw)]])
        return v @ r.T + c

    p = np.array([rhombus(rng.uniform(-150, 150, 2), rng.uniform(THETA_MIN, THETA_MAX),
                          rng.uniform(0, 2 * math.pi)) for _ in range(500)])
    q = np.array([rhombus(rng.uniform(-150, 150, 2), rng.uniform(THETA_MIN, THETA_MAX),
                          rng.uniform(0, 2 * math.pi)) for _ in range(500)])
    batched = penetrations_mm(p, q)
    pairwise = np.array([penetration_mm(a, b) for a, b in zip(p, q)])
    assert 0.2 < (pairwise > 0).mean() < 0.8  # both overlapping and separated pairs
    assert_allclose(batched, pairwise, atol=1e-9)


def test_collision_first_pair_and_fraction():
    c = paper_l()
    # beyond 120° the vertex angles sum past 360°: M2 and M3 overlap from 2/3 of the 90→135 path on
    hit = check_morph_path(c, c.thetas(), {m: D(135) for m in c.modules}, samples=20, tol_mm=0.5)
    assert (hit.module_a, hit.module_b) == (2, 3)
    assert hit.fraction == pytest.approx(2 / 3, abs=0.01) and hit.fraction > 2 / 3
    with pytest.raises(CollisionError, match="modules 2 and 3"):
        require_collision_free(c, c.thetas(), {m: D(135) for m in c.modules})
    assert check_morph_path(c, c.thetas(), {m: D(120) for m in c.modules}) is None
    with pytest.raises(ThetaOutOfRangeError, match="module 2"):
        check_morph_path(c, c.thetas(), {2: D(150)})
    with pytest.raises(UnknownModuleError, match="module 8"):
        check_morph_path(c, c.thetas(), {8: D(90)})


def test_collision_at_start():
    c = paper_l().with_thetas({m: D(130) for m in (1, 2, 3)})
    hit = check_morph_path(c, c.thetas(), c.thetas())
    assert hit is not None and hit.fraction == 0.0 and hit.depth_mm > 10


def closest_on_plane(theta0_deg, total=360.0, lo=45.0, hi=135.0):
    """Analytic closest point of {Σθ = total} ∩ box to θ0: θ = clip(θ0 + λ), λ by bisection."""
    a, b = -200.0, 200.0
    for _ in range(200):
        lam = 0.5 * (a + b)
        if np.clip(np.array(theta0_deg) + lam, lo, hi).sum() < total:
            a = lam
        else:
            b = lam
    return np.clip(np.array(theta0_deg) + 0.5 * (a + b), lo, hi)


@settings(max_examples=40, deadline=None)
@given(st.lists(st.floats(60.0, 130.0), min_size=3, max_size=3))
def test_ik_matches_analytic_closest_point(start_deg):
    c = paper_l().with_thetas({m: D(v) for m, v in zip((1, 2, 3), start_deg)})
    sol = solve_morph(c, M23)
    got = np.degrees([sol.thetas[m] for m in (1, 2, 3)])
    assert_allclose(got, closest_on_plane(start_deg), atol=1e-4)
    assert sol.residual_mm < 0.1 and sol.residual_deg < 0.05


def vertex_ring(n, start_deg):
    from rhomorph_kinematics.configuration import Configuration, ModuleSpec
    mods = {i: ModuleSpec(i, D(start_deg)) for i in range(1, n + 1)}
    chain = frozenset(Connection(i, 1, i + 1, 2) for i in range(1, n))
    return Configuration(mods, chain, 1)


def test_overlapping_closure_is_refused():
    # 6 modules from 100°: the closest closure is 6 x 120° = 720°, twice around the vertex
    c = vertex_ring(6, 100.0)
    sol = solve_morph(c, Connection(6, 1, 1, 2), allow_overlap=True)
    assert_allclose(np.degrees([sol.thetas[m] for m in range(1, 7)]), 120.0, atol=1e-4)
    with pytest.raises(UnreachableError, match="modules .* into each other") as info:
        solve_morph(c, Connection(6, 1, 1, 2))
    assert info.value.reason == OVERLAP
    # from 70° the once-around closure (60°) is closest and is accepted
    sol = solve_morph(vertex_ring(6, 70.0), Connection(6, 1, 1, 2))
    assert_allclose(np.degrees([sol.thetas[m] for m in range(1, 7)]), 60.0, atol=1e-4)


def test_overlap_the_morph_does_not_change_is_not_held_against_it():
    from rhomorph_kinematics.collision import overlapping_pairs
    from rhomorph_kinematics.configuration import Configuration, ModuleSpec
    base = paper_l()
    mods = dict(base.modules)
    for i in (9, 10, 11, 12):
        mods[i] = ModuleSpec(i, D(135))
    # a 4-module fan hanging off M2, curled 4 x 135° = 540° around one vertex: it overlaps itself
    fan = {Connection(2, 0, 9, 0), Connection(9, 1, 10, 2), Connection(10, 1, 11, 2), Connection(11, 1, 12, 2)}
    c = Configuration(mods, base.connections | fan, 1)
    before = overlapping_pairs(KinematicTree.build(c).forward())
    assert {(a, b) for a, b, _ in before} == {(9, 11), (9, 12), (10, 12)}
    sol = solve_morph(c, M23)  # the fan moves rigidly with M2: not the morph's overlap
    assert sol.moved == (1, 2, 3)
    assert_allclose(np.degrees([sol.thetas[m] for m in (1, 2, 3)]), 120.0, atol=1e-4)


@pytest.mark.parametrize("n", [4, 5, 6])
def test_vertex_ring_closes_at_equal_angles(n):
    """n modules chained around one θ-vertex close when nθ = 360°; from 360°/n + 10° it is the closest."""
    from rhomorph_kinematics.configuration import Configuration, ModuleSpec
    mods = {i: ModuleSpec(i, D(360.0 / n + 10.0)) for i in range(1, n + 1)}
    chain = frozenset(Connection(i, 1, i + 1, 2) for i in range(1, n))
    c = Configuration(mods, chain, 1)
    sol = solve_morph(c, Connection(n, 1, 1, 2))
    assert_allclose(np.degrees([sol.thetas[m] for m in range(1, n + 1)]), 360.0 / n, atol=1e-4)
    closed = c.with_thetas(sol.thetas).connect(Connection(n, 1, 1, 2))
    tree = KinematicTree.build(closed)
    (lr,) = tree.loop_residuals(tree.forward())
    assert lr.position_mm < 1e-6 and lr.angle_deg < 1e-6


def test_shared_edges_and_vertex_contacts_are_not_collisions():
    block = configuration_from_lattice({0: (0, 0), 1: (0, 1), 2: (1, 1), 3: (1, 0)}, root=0)
    from rhomorph_kinematics.collision import overlapping_pairs
    # neighbours share edges, M0/M2 and M1/M3 touch only at the centre vertex
    assert overlapping_pairs(KinematicTree.build(block).forward(), tol_mm=1e-6) == []
    # closing the block's loop consistently (θ0 + θ2 = θ1 + θ3) stays collision-free all the way
    target = {0: D(100), 1: D(110), 2: D(120), 3: D(110)}
    assert check_morph_path(block, block.thetas(), target, tol_mm=0.5) is None


@settings(max_examples=40, deadline=None)
@given(st.lists(st.one_of(st.none(), st.floats(45.0, 135.0)), min_size=5, max_size=5),
       st.sampled_from(["theta", "cable"]), st.booleans())
def test_first_colliding_sample_is_the_sample_by_sample_verdict(goal_deg, path, curled):
    """Only pairs with a moving module are tested past sample 0: the same first sample as testing
    every pair at every sample (a static overlap counts at sample 0; static pairs never change)."""
    from rhomorph_kinematics.collision import _first_colliding_sample, overlapping_pairs
    from rhomorph_kinematics.configuration import Configuration, ModuleSpec
    from rhomorph_kinematics.mechanics import cable_path
    base = paper_l()
    mods = dict(base.modules)
    for i in (9, 10, 11, 12):  # a fan hanging off M2; curled 4 x 135° it overlaps itself
        mods[i] = ModuleSpec(i, D(135 if curled else 90))
    fan = {Connection(2, 0, 9, 0), Connection(9, 1, 10, 2), Connection(10, 1, 11, 2), Connection(11, 1, 12, 2)}
    c = Configuration(mods, base.connections | fan, 1)
    tree = KinematicTree.build(c)
    moving = (1, 2, 3, 9, 10)  # None: keeps its θ (M11, M12 always: they move only with others)
    a = np.array([c.modules[m].theta for m in tree.order])
    b = a.copy()
    for m, deg in zip(moving, goal_deg):
        if deg is not None:
            b[tree.order.index(m)] = D(deg)

    def at(f):
        return cable_path(a, b, f) if path == "cable" else a + np.asarray(f) * (b - a)

    samples = 12
    first = _first_colliding_sample(tree, at, samples, 0.5)
    every = [k for k in range(samples + 1)
             if overlapping_pairs(tree.forward(at(np.array([[k / samples]]))[0]), 0.5)]
    assert first == (every[0] if every else None)
