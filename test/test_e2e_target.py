"""End to end on fake hardware: target-shape goals (the planner finds the pairs).

Real processes over DDS (fake_hardware on a pty, the fleet drivers, the planner). The target
cells are checked against the simulator's camera (/rhomorph/ground_truth), not against the
planner's record; rejected targets are checked to send no servo or magnet command at all.
"""
from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
from ros_testing import ProcessGroup, RosTestNode, wait_for
from test_e2e_support import (
    CONFIG_DIR,
    Probe,
    camera_centres_mm,
    cells,
    settle,
    start_hardware,
    start_planner,
    write_fleet,
)

PLANNING, MORPH = 0, 1


def _target_goal(rows_or_cells, placement: str = "exact", **kw):
    from rhomorph_planner.conversions import target_to_goal
    from rhomorph_planner.target import parse_target

    key = "rows" if isinstance(rows_or_cells, str) else "cells"
    return target_to_goal(parse_target({key: rows_or_cells, "placement": placement}), **kw)


def _raw_goal(cells, placement: int = 0):
    """A goal built field by field (the client's own helpers refuse malformed shapes)."""
    from rhomorph_msgs.action import Reconfigure

    goal = Reconfigure.Goal()
    goal.target_shape.cells_x = [c[0] for c in cells]
    goal.target_shape.cells_y = [c[1] for c in cells]
    goal.target_shape.placement = placement
    return goal


def _file_goal(name: str, **kw):
    from rhomorph_planner.conversions import target_to_goal
    from rhomorph_planner.target import load_target

    return target_to_goal(load_target(CONFIG_DIR / name), **kw)


def _assert_camera_in(probe: Probe, want: dict[int, tuple[int, int]], root_cell) -> None:
    """Every module's centre, as the camera sees it, within 5 mm of its cell's centre."""
    from rhomorph_kinematics import lattice

    n = len(probe.ground_truth)
    wait_for(lambda: len(probe.ground_truth) >= n + 10, 10.0, what="ten camera frames")
    seen = camera_centres_mm(probe.ground_truth[-10:], sorted(want))
    # the base frame is the root's E0 frame; the root is M1 at orientation 0, E0 = P0 (south)
    ref = lattice.configuration_from_lattice({1: root_cell}, root=1)
    base = lattice.base_to_lattice(ref)
    for m, cell in want.items():
        p = base @ np.array([seen[m][0], seen[m][1], 1.0])
        centre = ((cell[0] + 0.5) * 280.0, (cell[1] + 0.5) * 280.0)
        assert math.hypot(p[0] - centre[0], p[1] - centre[1]) < 5.0, (m, p[:2], centre)


@pytest.mark.slow
def test_target_goal_mu_to_f_dry_run_then_execution(processes: ProcessGroup, ros_node: RosTestNode,
                                                    tmp_path: Path) -> None:
    fleet = CONFIG_DIR / "mu_seven.yaml"
    start_hardware(processes, fleet, tmp_path)
    start_planner(processes, fleet, tmp_path / "state.yaml")
    probe = Probe(ros_node, range(1, 8))
    probe.wait_server()
    probe.wait_live(range(1, 8))
    before = probe.commands()
    # a dry run returns the plan and the planned configuration; nothing moves
    dry = probe.result(probe.send(_file_goal("mu_to_f_target.yaml", dry_run=True)), 120.0)
    assert dry.success, dry.error_msg
    assert dry.proven_shortest and dry.lower_bound == 1 and dry.states_searched >= 2
    assert [((p.connect.module_a, p.connect.edge_a, p.connect.module_b, p.connect.edge_b),
             (p.disconnect.module_a, p.disconnect.edge_a, p.disconnect.module_b, p.disconnect.edge_b))
            for p in dry.planned_pairs] == [((5, 1, 7, 2), (5, 0, 6, 2))]
    f_cells = {(0, 2), (1, 2), (2, 2), (3, 2), (2, 1), (3, 1), (3, 0)}
    planned = cells(dry.planned_configuration)
    assert {c for c, _ in planned.values()} == f_cells
    assert dry.steps_executed == 0 and dry.planning_time_s > 0.0
    settle(0.5)
    assert probe.commands() == before
    # executed: planning feedback first, then the Algorithm 1 executor's phases
    feedback: list = []
    res = probe.result(probe.send(_file_goal("mu_to_f_target.yaml"), feedback), 120.0)
    assert res.success, res.error_msg
    assert res.steps_executed == 1 and res.proven_shortest and len(res.planned_pairs) == 1
    assert feedback[0].phase == PLANNING
    assert any(f.phase == PLANNING and f.states_searched > 0 for f in feedback)
    assert any(f.phase == MORPH for f in feedback)
    assert {c for c, _ in cells(res.final_configuration).values()} == f_cells
    assert sorted(probe.releases()) == [(6, 2)]   # the child M6 releases its own P2
    _assert_camera_in(probe, {m: c for m, (c, _) in planned.items()}, (0, 2))


@pytest.mark.slow
def test_bad_and_unreachable_targets_abort_with_their_codes_and_move_nothing(
        processes: ProcessGroup, ros_node: RosTestNode, tmp_path: Path) -> None:
    from rhomorph_msgs.action import Reconfigure

    R = Reconfigure.Result
    fleet = CONFIG_DIR / "three_module.yaml"
    start_hardware(processes, fleet, tmp_path)
    start_planner(processes, fleet, tmp_path / "state.yaml")
    probe = Probe(ros_node, [1, 2, 3])
    probe.wait_server()
    probe.wait_live([1, 2, 3])
    before = probe.commands()
    both = _target_goal("##\n.#")
    both.pairs = probe.goal([([2, 1, 3, 0], [1, 2, 3, 3])]).pairs
    cases = [
        (_target_goal("###", "translate"), R.ERROR_NO_SEQUENCE, "all 3 reachable configurations"),
        (_target_goal("##"), R.ERROR_INVALID_TARGET, "2 cells but the fleet has 3"),
        (_raw_goal([[0, 0], [5, 5], [0, 1]]), R.ERROR_INVALID_TARGET, "not connected"),
        (_raw_goal([[0, 0], [0, 0], [1, 0]]), R.ERROR_INVALID_TARGET, "more than once"),
        (_raw_goal([[0, 0], [1, 0], [0, 1]], placement=7), R.ERROR_INVALID_TARGET, "placement"),
        (_target_goal([[1, 0], [2, 0], [1, 1]]), R.ERROR_INVALID_TARGET, "root M1's cell"),
        (_target_goal(".#\n##", "translate", deadline_s=1e-6), R.ERROR_PLANNING_TIMEOUT,
         "within 1e-06 s"),
        (_target_goal(".#\n##", "translate", deadline_s=1e9), R.ERROR_INVALID_GOAL,
         "planning_deadline_s"),
        (both, R.ERROR_INVALID_GOAL, "both pairs and a target_shape"),
    ]
    for goal, code, words in cases:
        res = probe.result(probe.send(goal), 60.0)
        assert not res.success and res.error_code == code, (code, res.error_code, res.error_msg)
        assert words in res.error_msg, (words, res.error_msg)
        assert res.steps_executed == 0
    settle(0.5)
    assert probe.commands() == before, (probe.servo, probe.magnet)
    # the positive control on the same graph: the reachable L is planned and executed
    res = probe.result(probe.send(_file_goal("three_module_target.yaml")), 90.0)
    assert res.success, res.error_msg
    assert probe.commands() > before


@pytest.mark.slow
def test_cancel_during_planning_and_during_execution(processes: ProcessGroup,
                                                     ros_node: RosTestNode, tmp_path: Path) -> None:
    from action_msgs.msg import GoalStatus

    from rhomorph_msgs.action import Reconfigure

    fleet = CONFIG_DIR / "mu_seven.yaml"
    start_hardware(processes, fleet, tmp_path)
    start_planner(processes, fleet, tmp_path / "state.yaml")
    probe = Probe(ros_node, range(1, 8))
    probe.wait_server()
    probe.wait_live(range(1, 8))
    before = probe.commands()
    # a straight line of 7 is not reachable: the search would run through every state
    feedback: list = []
    handle = probe.send(_target_goal("#######", "rigid", deadline_s=300.0), feedback)
    wait_for(lambda: any(f.phase == PLANNING and f.states_searched > 0 for f in feedback), 60.0,
             what="planning feedback")
    handle.cancel_goal_async()
    fut = handle.get_result_async()
    res = wait_for(lambda: fut.result() if fut.done() else None, 30.0, what="result")
    assert res.status == GoalStatus.STATUS_CANCELED
    assert res.result.error_code == Reconfigure.Result.ERROR_CANCELED
    assert "canceled after" in res.result.error_msg
    settle(0.5)
    assert probe.commands() == before
    # during execution: the executor's safe stop, no release after the cancel
    feedback = []
    handle = probe.send(_file_goal("mu_to_f_target.yaml"), feedback)
    wait_for(lambda: any(f.phase == MORPH for f in feedback), 60.0, what="the morph")
    handle.cancel_goal_async()
    fut = handle.get_result_async()
    res = wait_for(lambda: fut.result() if fut.done() else None, 60.0, what="result")
    assert res.result.error_code == Reconfigure.Result.ERROR_CANCELED, res.result.error_msg
    assert res.status == GoalStatus.STATUS_CANCELED
    assert res.result.steps_executed == 0 and len(res.result.planned_pairs) == 1
    assert probe.releases() == []


@pytest.mark.slow
def test_widening_release_by_the_mate_executes(processes: ProcessGroup, ros_node: RosTestNode,
                                               tmp_path: Path) -> None:
    """release_either_end: the child M3 would release at 45° (M_d < M_f); its mate M2 at
    112.5° de-energises its magnet instead, and the simulator lets it pull free."""
    start = {1: (0, 0), 2: (0, 1), 3: (0, 2), 4: (1, 0), 5: (1, 1)}
    goal_cells = [[0, 0], [0, 1], [1, 2], [1, 0], [1, 1]]
    fleet = write_fleet(tmp_path / "fleet.yaml", start)
    start_hardware(processes, fleet, tmp_path)
    start_planner(processes, fleet, tmp_path / "state.yaml", release_either_end=True)
    probe = Probe(ros_node, range(1, 6))
    probe.wait_server()
    probe.wait_live(range(1, 6))
    res = probe.result(probe.send(_target_goal(goal_cells)), 90.0)
    assert res.success, res.error_msg
    assert probe.releases() == [(2, 2)]          # M2's own P2, not the child M3's P0
    final = cells(res.final_configuration)
    assert final[3][0] == (1, 2)
    _assert_camera_in(probe, {m: c for m, (c, _) in final.items()}, (0, 0))
