"""End to end on fake hardware: parallel rounds on the 25-module comb behind three gateways.

Real processes over DDS (fake_hardware with three gateways on ptys, the fleet drivers, the
planner); the goal is comb_25_pairs.yaml: four forward pivots (one round of four), then
two of them back (a round of two, each depending on its forward pivot). The final cells
and latches are checked against the simulator's camera and latch sensor.
"""
from __future__ import annotations

from pathlib import Path

import pytest
import yaml
from rhomorph_kinematics.configuration import Connection, load_fleet_file

from ros_testing import ProcessGroup, RosTestNode, wait_for
from test_e2e_reconfigure import assert_camera_sees
from test_e2e_support import CONFIG_DIR, Probe, cells, connections, start_hardware, start_planner

FLEET = CONFIG_DIR / "comb_25.yaml"


def _goal_pairs() -> list[tuple[list[int], list[int]]]:
    doc = yaml.safe_load((CONFIG_DIR / "comb_25_pairs.yaml").read_text())
    return [(p["connect"], p["disconnect"]) for p in doc["pairs"]]


def _expected():  # type: ignore[no-untyped-def]
    """The model's rounds and final configuration (the planner's own dry run, in-process)."""
    from rhomorph_planner.algorithm import Pair, Planner
    from rhomorph_planner.persistence import load_configuration
    from rhomorph_planner.rounds import plan_rounds

    config, parents = load_configuration(FLEET)
    pairs = [Pair(Connection(*c), Connection(*d)) for c, d in _goal_pairs()]
    return plan_rounds(Planner(), config, pairs, parents)


@pytest.mark.slow
def test_comb_25_runs_two_parallel_rounds_and_ends_in_the_planned_cells(
        processes: ProcessGroup, ros_node: RosTestNode, tmp_path: Path) -> None:
    expected = _expected()
    assert [len(r.groups) for r in expected.rounds] == [4, 2]
    final = expected.final
    want_cells = {m: (s.cell, s.orientation) for m, s in final.modules.items()}
    want_conns = {tuple(c.as_list()) for c in final.connections}
    start_hardware(processes, FLEET, tmp_path)
    start_planner(processes, FLEET, tmp_path / "state.yaml")
    probe = Probe(ros_node, range(1, 26))
    probe.wait_server(60.0)
    wait_for(lambda: len(probe.theta) == 25, 60.0, what="θ of every module")
    probe.wait_latches(tuple(c.as_list()) for c in load_fleet_file(FLEET).connections)  # history from the start
    feedback: list = []
    result = probe.result(probe.send(probe.goal(_goal_pairs()), feedback), timeout=150.0)
    assert result.success, result.error_msg
    assert (result.steps_executed, result.steps_total) == (6, 6)
    assert (result.rounds_executed, result.rounds_total) == (2, 2)
    assert cells(result.final_configuration) == want_cells
    assert connections(result.final_configuration) == want_conns
    # the simulator agrees: its latch sensor and its camera
    wait_for(lambda: probe.latches == want_conns, 15.0, what="ground-truth latches of the comb")
    assert_camera_sees(probe, want_cells, want_conns)
    # exactly the six planned releases, and no other latch ever opened
    released = {tuple(p[1]) for p in _goal_pairs()}
    assert probe.latches_lost() == {tuple(Connection(*c).as_list()) for c in released}
    # feedback: the rounds, their steps, one phase per group
    wait_for(lambda: any(f.round == 1 and f.phase == 4 for f in feedback), 5.0,
             what="round 2's MORPH_BACK feedback")
    rounds = {f.round: tuple(f.round_steps) for f in feedback if len(f.round_steps)}
    assert rounds == {0: (0, 1, 2, 3), 1: (4, 5)}
    for f in feedback:
        if len(f.round_steps):
            assert f.rounds_total == 2 and len(f.group_phases) == len(f.round_steps)
            assert all(p == f.phase for p in f.group_phases)
