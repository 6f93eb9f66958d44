"""Algorithm 1 dry run on the model: the paper's two experiments and every rejection reason."""
from __future__ import annotations

import math

import pytest
from rhomorph_kinematics import lattice
from rhomorph_kinematics.configuration import Connection

from rhomorph_planner.algorithm import Pair, Planner, PlannerSettings
from rhomorph_planner.errors import ErrorCode, PlanningError

from planner_fleets import PAIR_A, demo, three, with_theta_deg


def _reject(config, pairs) -> PlanningError:
    with pytest.raises(PlanningError) as info:
        Planner().plan(config, pairs)
    return info.value


def test_three_module_morphpivoting_matches_the_paper() -> None:
    plan = Planner().plan(three(), [PAIR_A])
    (step,) = plan.steps
    assert {m: round(math.degrees(t), 3) for m, t in step.morph_targets.items()} == {
        1: 120.0, 2: 120.0, 3: 120.0}
    assert step.child == 3 and step.new_parent == 2          # DetermineChild / AssignNewParent
    assert step.parents[3] == Connection(2, 1, 3, 0)
    assert step.e0_before[3] == 3 and step.e0_after[3] == 0  # UpdateInform: E0 redefined
    assert step.releasing_module == 3 and step.releasing_edge == 3
    assert plan.final.connections == frozenset({Connection(1, 1, 2, 2), Connection(2, 1, 3, 0)})
    cells = {m: (s.cell, s.orientation) for m, s in plan.final.modules.items()}
    assert cells == {1: ((0, 0), 0), 2: ((1, 0), 1), 3: ((1, 1), 0)}
    assert all(abs(t - math.pi / 2) < 1e-9 for t in plan.final.thetas().values())


def test_sigma_is_remapped_when_e0_moves_to_an_odd_offset() -> None:
    plan = Planner().plan(three(), [PAIR_A])
    step = plan.steps[0]
    # E0 of M3 moves from P3 to P0 (offset 1): σ' = π − σ at the release instant (θ = 120°)
    assert step.sigma_before[3] == pytest.approx(math.pi - math.radians(120.0))
    assert step.sigma_after[3] == pytest.approx(math.radians(120.0))


def test_mu_to_f_plan_ends_in_the_f_with_the_auto_latched_loop() -> None:
    config, pairs = demo("mu_seven.yaml", "mu_to_f_pairs.yaml")
    plan = Planner().plan(config, pairs)
    assert plan.steps[0].auto_latched == (Connection(4, 0, 7, 1),)
    assert plan.steps[1].auto_latched == ()
    final = plan.final
    assert {m: s.cell for m, s in final.modules.items()} == {
        1: (0, 2), 2: (1, 2), 3: (2, 2), 4: (3, 2), 5: (2, 1), 6: (3, 0), 7: (3, 1)}
    assert final.connections == lattice.lattice_connections(final.modules)
    # every instant connected: after each connect and after each release
    for step in plan.steps:
        assert step.connected.is_connected() and step.released.is_connected()


def test_assign_new_parent_skips_a_neighbour_whose_path_runs_through_the_child() -> None:
    # 2x2 block 1 (0,0), 2 (1,0), 3 (1,1), 4 (0,1): BFS tree 1->2, 1->4, 2->3, cut 3-4
    config = lattice.configuration_from_lattice({1: (0, 0), 2: (1, 0), 3: (1, 1), 4: (0, 1)},
                                                root=1)
    planner = Planner()
    tree = planner.initialize_ktree(config)
    c12 = tree.parent[2]
    c14 = tree.parent[4]
    assert tree.parent[3].other(3) == 2
    # child 2: its only other neighbour 3 hangs below it (Path = [1, 2, 3] contains 2): refused
    assert planner.assign_new_parent(tree, config.disconnect(c12), 2, c12) == (None, None)
    # RebuildConns then re-hangs the subtree: 2 is reached through 4 and 3
    rebuilt = planner.rebuild(config.disconnect(c12), {2: None, 3: None})
    assert planner.tree_path(rebuilt, 2) == [1, 4, 3, 2]
    # child 4: neighbour 3 (Path = [1, 2, 3]) qualifies
    near, conn = planner.assign_new_parent(tree, config.disconnect(c14), 4, c14)
    assert near == 3 and conn in config.connections and 4 in (conn.module_a, conn.module_b)


def test_empty_goal_is_invalid() -> None:
    assert _reject(three(), []).code == ErrorCode.INVALID_GOAL


def test_unknown_module_is_named() -> None:
    err = _reject(three(), [Pair(Connection(2, 1, 9, 0), PAIR_A.disconnect)])
    assert err.code == ErrorCode.UNKNOWN_MODULE and "M9" in err.message and err.step == 0


def test_disconnect_that_is_not_latched_is_an_unknown_edge() -> None:
    err = _reject(three(), [Pair(PAIR_A.connect, Connection(2, 0, 3, 2))])
    assert err.code == ErrorCode.UNKNOWN_EDGE and "not a latched connection" in err.message


def test_connect_on_a_latched_edge_is_an_unknown_edge() -> None:
    err = _reject(three(), [Pair(Connection(1, 1, 3, 0), PAIR_A.disconnect)])
    assert err.code == ErrorCode.UNKNOWN_EDGE and "already latched" in err.message


def test_release_of_a_bridge_would_split() -> None:
    config = lattice.configuration_from_lattice({1: (0, 0), 2: (1, 0), 3: (0, 1), 4: (2, 0)},
                                                {2: 1, 3: 1}, root=1)
    err = _reject(config, [Pair(PAIR_A.connect, Connection(2, 0, 4, 3))])
    assert err.code == ErrorCode.WOULD_SPLIT and "M2 P0 – M4 P3" in err.message


def test_a_closure_that_needs_flat_modules_is_unreachable_not_out_of_range() -> None:
    """θ = 0° is no module's θ: the edges cannot meet (issue 17.7: it was THETA_OUT_OF_RANGE
    with 'module 1 would need θ = 0.0°'); a θ a module could have stays a range limit
    (rhomorph_kinematics test_ik_fast)."""
    config = lattice.configuration_from_lattice({1: (0, 0), 2: (0, 1)}, root=1)
    err = _reject(config, [Pair(Connection(1, 1, 2, 3), Connection(1, 2, 2, 0))])
    assert err.code == ErrorCode.UNREACHABLE and "cannot meet at any θ" in err.message


def test_edges_that_cannot_meet_are_unreachable() -> None:
    config = lattice.configuration_from_lattice({1: (0, 0), 2: (1, 0), 3: (2, 0)}, root=1)
    err = _reject(config, [Pair(Connection(1, 2, 3, 2), Connection(1, 1, 2, 3))])
    assert err.code == ErrorCode.UNREACHABLE and "M1 P2 – M3 P2" in err.message


def test_release_below_the_torque_threshold_is_refused() -> None:
    # M3 (orientation 0) has π − θ at the shared corner: opening that corner closes θ to 45°,
    # where M_d(45°) ≈ 48 kg·cm < M_f ≈ 54 kg·cm
    config = lattice.configuration_from_lattice({1: (0, 0), 2: (1, 0), 3: (0, 1)}, {2: 1}, root=1)
    config = with_theta_deg(config, m3=60.0)
    pair = Pair(Connection(2, 1, 3, 1), Connection(1, 2, 3, 0))
    with pytest.raises(PlanningError) as info:
        Planner(PlannerSettings(release_either_end=False)).plan(config, [pair])
    assert info.value.code == ErrorCode.TORQUE_INSUFFICIENT and "by M3" in info.value.message


def test_the_mate_releases_when_the_child_is_below_the_torque_threshold() -> None:
    """Widening: the hermaphroditic connector lets either end de-energise its magnet; the
    child M3 at 45° cannot pull free, its mate M1 can (M_d at its own θ > M_f)."""
    from rhomorph_kinematics import mechanics

    config = lattice.configuration_from_lattice({1: (0, 0), 2: (1, 0), 3: (0, 1)}, {2: 1}, root=1)
    config = with_theta_deg(config, m3=60.0)
    pair = Pair(Connection(2, 1, 3, 1), Connection(1, 2, 3, 0))
    step = Planner(PlannerSettings(release_either_end=True)).plan(config, [pair]).steps[0]
    assert step.child == 3 and step.releasing_module == 1 and step.releasing_edge == 2
    assert not mechanics.release_allowed(step.morph_targets.get(3, config.modules[3].theta))
    assert mechanics.release_allowed(step.morph_targets.get(1, config.modules[1].theta))


def test_later_infeasible_step_rejects_the_whole_goal() -> None:
    err = _reject(three(), [PAIR_A, PAIR_A])  # step 2 repeats a connect that is now latched
    assert err.code == ErrorCode.UNKNOWN_EDGE and err.step == 1 and "step 2" in err.message


def test_a_morph_that_sweeps_a_module_through_another_collides() -> None:
    config = lattice.configuration_from_lattice(
        {1: (0, 0), 2: (0, 1), 3: (0, 2), 4: (1, 0), 5: (1, 2)}, root=1)
    err = _reject(config, [Pair(Connection(4, 1, 5, 0), Connection(1, 1, 4, 3))])
    assert err.code == ErrorCode.COLLISION and "M4 and M5" in err.message


def test_the_torque_check_uses_the_releasing_child_at_its_morphed_theta() -> None:
    config = lattice.configuration_from_lattice(
        {1: (0, 0), 2: (0, 1), 3: (0, 2), 4: (1, 0), 5: (1, 1)}, root=1)
    err = _reject(config, [Pair(Connection(3, 1, 5, 2), Connection(2, 2, 3, 0))])
    assert err.code == ErrorCode.TORQUE_INSUFFICIENT and "by M3 at θ = 45.0°" in err.message


def test_the_dry_run_checks_the_cable_path_the_servos_drive() -> None:
    """μ → F step 2: on the straight θ path the loop M3-M4-M7-M5 stays closed; on the cable
    path (constant-speed winches) it opens 2.7 mm. A loop tolerance below that rejects it."""
    from rhomorph_planner.algorithm import PlannerSettings

    config, pairs = demo("mu_seven.yaml", "mu_to_f_pairs.yaml")
    assert len(Planner().plan(config, pairs).steps) == 2  # the default 4 mm allows 2.7 mm
    with pytest.raises(PlanningError) as err:
        Planner(PlannerSettings(loop_tol_mm=2.0)).plan(config, pairs)
    assert err.value.code == ErrorCode.UNREACHABLE
    assert "step 2" in str(err.value) and "M4 P0 – M7 P1" in str(err.value) and "torn open" in str(err.value)


def test_after_a_cancelled_morph_the_morph_back_returns_to_the_lattice_theta() -> None:
    """Bug 14.7: a cancelled morph leaves the modules holding where they were (here 105°, on
    their lattice cells); the next goal's morph back went to that held θ, not to the lattice θ,
    so the fleet never came back onto the lattice."""
    held = with_theta_deg(three(), m1=105.0, m2=105.0, m3=105.0)
    (step,) = Planner().plan(held, [PAIR_A]).steps
    assert {m: round(math.degrees(t), 6) for m, t in step.back_targets.items()} == {1: 90.0, 2: 90.0, 3: 90.0}
