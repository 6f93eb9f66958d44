"""End to end on fake hardware: before it moves anything the planner hears every module the
goal involves (issue 17.6).

The fault: a goal sent right after bringup, before the planner's telemetry subscriptions
had heard the modules (DDS discovery takes seconds on a loaded machine), aborted
MODULE_SILENT "no telemetry from M1, M2, M3 for 1.5 s": the planner gave the first telemetry
only the silent timeout. Now it waits up to ready_timeout_s, and past it aborts NOT_READY
with zero commands.
"""
from __future__ import annotations

import re
import time
from pathlib import Path

import pytest

from ros_testing import ProcessGroup, RosTestNode, wait_for
from test_e2e_support import (CONFIG_DIR, Probe, connections, set_sim_params, start_hardware,
                              start_planner)

FLEET = CONFIG_DIR / "three_module.yaml"
A = [([2, 1, 3, 0], [1, 2, 3, 3])]
A_START = {(1, 1, 2, 2), (1, 2, 3, 3)}
A_FINAL = {(1, 1, 2, 2), (2, 1, 3, 0)}
SILENT_S = 1.5  # the planner's silent_timeout_s (its default)
READY_S = 8.0


@pytest.mark.slow
def test_a_goal_before_the_first_telemetry_waits_for_it_and_a_silent_module_is_not_ready(
        processes: ProcessGroup, ros_node: RosTestNode, tmp_path: Path) -> None:
    from rhomorph_msgs.action import Reconfigure

    # every module silent from the start: the planner hears nobody when the goal comes
    start_hardware(processes, FLEET, tmp_path, {"dropout_modules": "[1,2,3]"})
    start_planner(processes, FLEET, tmp_path / "state.yaml", ready_timeout_s=READY_S,
                  silent_timeout_s=SILENT_S)
    probe = Probe(ros_node, [1, 2, 3])
    probe.wait_server()
    feedback: list = []
    handle = probe.send(probe.goal(A), feedback)
    wait_for(lambda: any(f.phase == 0 for f in feedback), 20.0, what="the PLANNING feedback")
    # the telemetry comes later than the silent timeout (and well inside the readiness
    # deadline): this is the time of the scenario, not a wait for a condition
    time.sleep(SILENT_S + 1.0)
    assert probe.commands() == 0, "a command went out before any module was heard"
    set_sim_params(ros_node, dropout_modules=[0])
    result = probe.result(handle, 60.0)
    assert result.success, f"{result.error_code}: {result.error_msg}"
    assert connections(result.final_configuration) == A_FINAL
    wait_for(lambda: probe.latches == A_FINAL, 10.0, what="ground-truth latches of (a)")

    # a module that stays silent: NOT_READY after the readiness deadline, nothing sent
    from rhomorph_msgs.msg import ModuleTelemetry

    stale: list[bool] = []
    ros_node.node.create_subscription(
        ModuleTelemetry, "/rhomorph/module_2/telemetry",
        lambda msg: stale.append(bool(msg.fault_flags & ModuleTelemetry.FAULT_STALE)), 10)
    set_sim_params(ros_node, dropout_modules=[2])
    # the driver flags M2's telemetry stale once it stopped (what the planner reads as silent)
    wait_for(lambda: stale and stale[-1], 30.0, what="M2's telemetry flagged stale")
    t_stale = time.monotonic()
    # and silent for the planner too: no fresh θ for longer than its silent timeout
    wait_for(lambda: time.monotonic() - t_stale > SILENT_S and stale[-1], 10.0,
             what="M2 silent for the planner")
    before = probe.commands()
    back = [([1, 2, 3, 3], [2, 1, 3, 0])]
    t0 = time.monotonic()
    result = probe.run(back, timeout=60.0)
    assert result.error_code == Reconfigure.Result.ERROR_NOT_READY, result.error_msg
    assert result.error_msg.startswith("not ready: no telemetry from M2 yet"), result.error_msg
    elapsed = time.monotonic() - t0
    assert elapsed >= READY_S - 0.5
    # one readiness budget per goal: the fleet measurement's wait and the executor's add up to
    # ready_timeout_s, not twice it (it took 2 x READY_S + 0.4 s before; the slack is for load)
    assert elapsed < 2 * READY_S - 2.0, elapsed
    waited = re.search(r"\(waited ([0-9.]+) s\)", result.error_msg)
    assert waited and READY_S - 0.1 <= float(waited.group(1)) < READY_S + 2.0, result.error_msg
    assert result.steps_executed == 0
    assert connections(result.final_configuration) == A_FINAL
    from test_e2e_support import settle
    settle(0.5)
    assert probe.commands() == before, "NOT_READY sent commands"
    assert probe.latches == A_FINAL
