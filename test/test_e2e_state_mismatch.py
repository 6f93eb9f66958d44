"""End to end (issue 14.3): a persisted configuration the measured fleet no longer has.

The default state file survives relaunches while the fake hardware restarts from the fleet
file: the planner resumed a configuration the hardware no longer had (the next dry run failed
with "edge P1 of M5 is already latched", a real goal would have moved the fleet as if it were
in that configuration). Now the planner compares the persisted topology with the measured
fleet before it plans a goal (the latch source, or FK of fresh θ with latch_source fk) and
aborts with ERROR_STATE_MISMATCH naming the connections, sending nothing; at start it says so
at WARN. `discard_state:=true` starts from the fleet file again.
"""
from __future__ import annotations

import math
from pathlib import Path

import yaml

from ros_testing import ProcessGroup, RosTestNode, wait_for
from test_e2e_support import (CONFIG_DIR, Probe, connections, settle, start_hardware,
                              start_planner)

THREE = CONFIG_DIR / "three_module.yaml"
A = [([2, 1, 3, 0], [1, 2, 3, 3])]
A_START = {(1, 1, 2, 2), (1, 2, 3, 3)}
A_FINAL = {(1, 1, 2, 2), (2, 1, 3, 0)}


def _restart_hardware(processes: ProcessGroup, tmp_path: Path) -> None:
    processes.stop("fleet")
    processes.stop("fake_hardware")
    (tmp_path / "ports.json").unlink(missing_ok=True)
    start_hardware(processes, THREE, tmp_path)


def test_a_relaunched_fake_fleet_is_not_resumed_from_a_stale_state(
        processes: ProcessGroup, ros_node: RosTestNode, tmp_path: Path) -> None:
    """The relaunch of issue 14.3 (latch source: the fake hardware's, as fake_fleet.launch.py
    sets it): paper (a) done and persisted, then the whole graph relaunched with the same state
    file while the fake hardware starts again from the fleet file."""
    from rhomorph_msgs.action import Reconfigure

    state = tmp_path / "state.yaml"
    start_hardware(processes, THREE, tmp_path)
    start_planner(processes, THREE, state)
    probe = Probe(ros_node, [1, 2, 3])
    probe.wait_server()
    first = probe.run(A)
    assert first.success, first.error_msg
    assert {tuple(c) for c in yaml.safe_load(state.read_text())["connections"]} == A_FINAL
    processes.stop("planner")
    _restart_hardware(processes, tmp_path)
    wait_for(lambda: probe.latches == frozenset(A_START), 30.0, what="the restarted hardware's latches")
    probe.configuration = None
    start_planner(processes, THREE, state, name="planner_relaunched")
    probe.wait_server()
    wait_for(lambda: "does not match" in processes.log_text("planner_relaunched"), 30.0,
             what="the planner's WARN at start")
    log = processes.log_text("planner_relaunched")
    assert "WARN" in log and "state file" in log and "latched but not in the model: M1.P2–M3.P3" in log, log
    before = probe.commands()
    for dry in (True, False):
        res = probe.run(A, dry_run=dry, timeout=60.0) if dry else probe.run(A_BACK_OF_START, timeout=60.0)
        assert res.error_code == Reconfigure.Result.ERROR_STATE_MISMATCH, (dry, res.error_msg)
        assert "latched but not in the model: M1.P2–M3.P3" in res.error_msg, res.error_msg
        assert "in the model but not latched: M2.P1–M3.P0" in res.error_msg, res.error_msg
        assert "nothing moved" in res.error_msg and "discard_state" in res.error_msg
    settle(0.5)
    assert probe.commands() == before
    assert {tuple(c) for c in yaml.safe_load(state.read_text())["connections"]} == A_FINAL  # untouched
    # what the user does: discard the persisted state; the planner starts from the fleet file
    processes.stop("planner_relaunched")
    probe.configuration = None
    start_planner(processes, THREE, state, name="planner_fresh", discard_state=True)
    probe.wait_server()                               # the new server, before a goal is sent
    wait_for(lambda: "matches the configuration from fleet file" in processes.log_text("planner_fresh"),
             30.0, what="the fresh planner's check at start")
    assert {tuple(c) for c in yaml.safe_load(state.read_text())["connections"]} == A_START
    again = probe.run(A)
    assert again.success, again.error_msg
    assert connections(again.final_configuration) == A_FINAL == set(probe.latches or ())


# the inverse of A from A_FINAL: what the stale state would have planned next (it is infeasible
# on the real fleet, which is back in A_START)
A_BACK_OF_START = [([1, 2, 3, 3], [2, 1, 3, 0])]


def test_fk_sees_a_persisted_loop_that_the_restarted_fleet_does_not_close(
        processes: ProcessGroup, ros_node: RosTestNode, tmp_path: Path) -> None:
    """latch_source fk (a real fleet): the planner persisted paper (a)'s closed loop at θ 120°
    (a goal stopped after its connect); the modules restarted from the fleet file stand at 90°.
    FK of the persisted tree at the fresh θ pulls the loop apart: one of its connections is
    not there. (Two lattice shapes at 90° look alike to FK: that case needs a latch sensor.)"""
    from rhomorph_kinematics.configuration import Connection
    from rhomorph_planner.algorithm import Pair, Planner
    from rhomorph_planner.persistence import load_configuration, save_configuration

    from rhomorph_msgs.action import Reconfigure

    config, parents = load_configuration(THREE)
    step = Planner().plan(config, [Pair(Connection(*A[0][0]), Connection(*A[0][1]))]).steps[0]
    state = tmp_path / "state.yaml"
    save_configuration(state, step.connected, parents)   # what the planner persists at the connect
    start_hardware(processes, THREE, tmp_path)
    start_planner(processes, THREE, state, latch_source="fk")
    probe = Probe(ros_node, [1, 2, 3])
    probe.wait_server()
    wait_for(lambda: "does not match" in processes.log_text("planner"), 30.0, what="the WARN at start")
    assert "FK of the measured θ" in processes.log_text("planner")
    before = probe.commands()
    res = probe.run([([1, 2, 3, 3], [2, 1, 3, 0])], timeout=60.0)
    assert res.error_code == Reconfigure.Result.ERROR_STATE_MISMATCH, res.error_msg
    assert "in the model but not latched: M" in res.error_msg and "nothing moved" in res.error_msg
    settle(0.5)
    assert probe.commands() == before
    saved = yaml.safe_load(state.read_text())
    assert {tuple(c) for c in saved["connections"]} == {tuple(c.as_list()) for c in step.connected.connections}
    assert abs(next(m["theta_deg"] for m in saved["modules"] if m["id"] == 2)
               - math.degrees(step.morph_targets[2])) < 1e-6   # untouched
