"""End to end on fake hardware: the paper's (a) and (b) succeed with exactly the planned result.

Real processes over DDS: fake_hardware (pty serial), the fleet drivers, the kinematics node
and the planner; the test sends the goal and checks the simulator's own latches.
"""
from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
import yaml

from ros_testing import ProcessGroup, RosTestNode, executable, wait_for
from test_e2e_support import (CONFIG_DIR, Probe, camera_centres_mm, cells, connections,
                              start_hardware, start_planner, thetas_deg)

A_FINAL = {(1, 1, 2, 2), (2, 1, 3, 0)}
A_CELLS = {1: ((0, 0), 0), 2: ((1, 0), 1), 3: ((1, 1), 0)}
B_FINAL = {(1, 1, 2, 3), (2, 1, 3, 3), (3, 0, 5, 2), (3, 1, 4, 3), (4, 0, 7, 1), (5, 1, 7, 2),
           (6, 1, 7, 3)}
B_START = {(1, 1, 2, 3), (2, 1, 3, 3), (3, 0, 5, 2), (3, 1, 4, 3), (5, 0, 6, 2), (6, 1, 7, 3)}
B_CELLS = {1: ((0, 2), 0), 2: ((1, 2), 0), 3: ((2, 2), 0), 4: ((3, 2), 0), 5: ((2, 1), 0),
           6: ((3, 0), 1), 7: ((3, 1), 1)}


def _pairs(name: str) -> list[tuple[list[int], list[int]]]:
    doc = yaml.safe_load((CONFIG_DIR / name).read_text())
    return [(p["connect"], p["disconnect"]) for p in doc["pairs"]]


@pytest.mark.slow
def test_paper_a_three_module_morphpivoting(processes: ProcessGroup, ros_node: RosTestNode,
                                             tmp_path: Path) -> None:
    fleet = CONFIG_DIR / "three_module.yaml"
    state = tmp_path / "state.yaml"
    start_hardware(processes, fleet, tmp_path)
    processes.start("kinematics", [executable("rhomorph_kinematics", "kinematics"), "--ros-args",
                                   "-p", f"fleet_file:={fleet}"])
    start_planner(processes, fleet, state)
    probe = Probe(ros_node, [1, 2, 3])
    probe.wait_server()
    wait_for(lambda: len(probe.theta) == 3, 20.0, what="θ of every module")
    feedback: list = []
    result = probe.result(probe.send(probe.goal(_pairs("three_module_pairs.yaml")), feedback))
    assert result.success, result.error_msg
    assert (result.steps_executed, result.steps_total) == (1, 1)
    assert connections(result.final_configuration) == A_FINAL
    assert cells(result.final_configuration) == A_CELLS
    # the simulator agrees: exactly these two latches
    wait_for(lambda: probe.latches == A_FINAL, 10.0, what="ground-truth latches of (a)")
    assert_camera_sees(probe, A_CELLS, A_FINAL)
    # the morph was the paper's: every module driven to 120°, then back to 90°
    targets = sorted({round(math.degrees(t)) for _, t in probe.servo})
    assert targets == [90, 120]
    assert probe.releases() == [(3, 3)]  # M3 releases its own P3 (single-sided)
    # feedback per phase, in order. The final DONE feedback may be lost: rclpy's ActionClient
    # drops feedback that it takes after the goal's result (it deletes the goal's feedback
    # callback then), and the two travel on separate topics; the result is what says "done".
    wait_for(lambda: any(f.phase == 4 for f in feedback), 5.0, what="the MORPH_BACK feedback")
    phases = [f.phase for f in feedback]
    assert phases[0] == 0
    assert phases.index(1) < phases.index(2) < phases.index(3) < phases.index(4)
    assert 5 not in phases or phases.index(5) == len(phases) - 1
    # persisted atomically, and published transient_local for late joiners
    saved = yaml.safe_load(state.read_text())
    assert sorted(tuple(c) for c in saved["connections"]) == sorted(A_FINAL)
    wait_for(lambda: connections(probe.configuration) == A_FINAL, 10.0, what="/rhomorph/configuration")
    assert all(abs(t - 90.0) < 1.5 for t in thetas_deg(probe.configuration).values())


@pytest.mark.slow
def test_paper_b_mu_to_f(processes: ProcessGroup, ros_node: RosTestNode, tmp_path: Path) -> None:
    fleet = CONFIG_DIR / "mu_seven.yaml"
    start_hardware(processes, fleet, tmp_path)
    start_planner(processes, fleet, tmp_path / "state.yaml")
    probe = Probe(ros_node, range(1, 8))
    probe.wait_server()
    wait_for(lambda: len(probe.theta) == 7, 20.0, what="θ of every module")
    probe.wait_latches(B_START)  # the latch history below starts from the μ
    result = probe.run(_pairs("mu_to_f_pairs.yaml"), timeout=120.0)
    assert result.success, result.error_msg
    assert result.steps_executed == 2
    assert connections(result.final_configuration) == B_FINAL
    assert cells(result.final_configuration) == B_CELLS
    wait_for(lambda: probe.latches == B_FINAL, 10.0, what="ground-truth latches of the F")
    assert sorted(probe.releases()) == [(6, 2), (7, 3)]
    # no latch opened but the two released ones: the loop M3-M4-M7-M5 stayed closed through
    # step 2's morphs (the simulator tears a loop pulled more than 15 mm apart)
    assert probe.latches_lost() == {(5, 0, 6, 2), (6, 1, 7, 3)}, probe.latch_history
    assert_camera_sees(probe, B_CELLS, B_FINAL)


def assert_camera_sees(probe: Probe, want_cells: dict, want_connections: set) -> None:
    """The lattice cells as the simulator's camera sees the modules, not as the plan says:
    every module's centre within 5 mm of its cell's centre (FK of the expected configuration)."""
    from rhomorph_kinematics import lattice
    from rhomorph_kinematics.configuration import Connection
    from rhomorph_kinematics.tree import KinematicTree

    expected = lattice.configuration_from_lattice(
        {m: c for m, (c, _) in want_cells.items()}, {m: o for m, (_, o) in want_cells.items()},
        connections=[Connection(*c) for c in sorted(want_connections)], root=1)
    want = KinematicTree.build(expected).forward(expected.thetas()).centers
    n = len(probe.ground_truth)
    wait_for(lambda: len(probe.ground_truth) >= n + 10, 10.0, what="ten camera frames")
    seen = camera_centres_mm(probe.ground_truth[-10:], sorted(want_cells))
    for m in sorted(want_cells):
        assert float(np.hypot(*(seen[m] - want[m]))) < 5.0, (m, seen[m], want[m])


@pytest.mark.slow
def test_paper_a_with_latches_confirmed_from_fk(processes: ProcessGroup, ros_node: RosTestNode,
                                                tmp_path: Path) -> None:
    """As on real hardware (fleet.launch.py): no ground-truth latch source, FK of measured θ only."""
    fleet = CONFIG_DIR / "three_module.yaml"
    start_hardware(processes, fleet, tmp_path)
    start_planner(processes, fleet, tmp_path / "state.yaml", latch_source="fk")
    probe = Probe(ros_node, [1, 2, 3])
    probe.wait_server()
    wait_for(lambda: len(probe.theta) == 3, 20.0, what="θ of every module")
    result = probe.result(probe.send(probe.goal(_pairs("three_module_pairs.yaml")), []))
    assert result.success, result.error_msg
    assert connections(result.final_configuration) == A_FINAL
    assert cells(result.final_configuration) == A_CELLS
    # what the planner believes is what the (simulated) magnets did
    wait_for(lambda: probe.latches == A_FINAL, 10.0, what="ground-truth latches of (a)")
    assert probe.releases() == [(3, 3)]
