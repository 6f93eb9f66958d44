"""End to end on fake hardware: cancel mid-morph, busy, a module going silent, a latch that
never confirms; every case stops safely (no magnet released) with its own code."""
from __future__ import annotations

import math
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import TYPE_CHECKING, Any

import pytest

from ros_testing import ProcessGroup, RosTestNode, wait_for

if TYPE_CHECKING:
    from rhomorph_msgs.action import Reconfigure
from test_e2e_support import (CONFIG_DIR, Probe, connections, settle, start_hardware,
                              start_planner)

FLEET = CONFIG_DIR / "three_module.yaml"
A = [([2, 1, 3, 0], [1, 2, 3, 3])]
A_START = {(1, 1, 2, 2), (1, 2, 3, 3)}


def _graph(processes: ProcessGroup, ros_node: RosTestNode, tmp: Path, sim: Mapping[str, Any] | None = None,
           **planner: Any) -> Probe:
    start_hardware(processes, FLEET, tmp, sim)
    start_planner(processes, FLEET, tmp / "state.yaml", **planner)
    probe = Probe(ros_node, [1, 2, 3])
    probe.wait_server()
    wait_for(lambda: len(probe.theta) == 3 and probe.latches is not None, 20.0,
             what="θ and latches")
    return probe


def _morphing(feedback: list[Reconfigure.Feedback], above_deg: float) -> Callable[[], bool]:
    def pred() -> bool:
        return any(f.phase == 1 and len(f.measured_theta) and
                   min(math.degrees(t) for t in f.measured_theta) > above_deg for f in feedback)
    return pred


@pytest.mark.slow
def test_cancel_mid_morph_holds_every_theta_and_releases_nothing(
        processes: ProcessGroup, ros_node: RosTestNode, tmp_path: Path) -> None:
    from rhomorph_msgs.action import Reconfigure

    probe = _graph(processes, ros_node, tmp_path)
    feedback: list = []
    handle = probe.send(probe.goal(A, max_speed=0.15), feedback)  # slow: ~3.5 s of morph
    wait_for(_morphing(feedback, 97.0), 20.0, what="the morph under way")
    # a second goal while this one runs is refused with BUSY, and nothing of it moves
    busy = probe.run(A, timeout=20.0)
    assert busy.error_code == Reconfigure.Result.ERROR_BUSY and not busy.success
    n_servo = len(probe.servo)
    handle.cancel_goal_async()
    result = probe.result(handle, 30.0)
    assert result.error_code == Reconfigure.Result.ERROR_CANCELED, result.error_msg
    assert result.steps_executed == 0
    assert connections(result.final_configuration) == A_START
    # the safe stop: one MODE_HOLD per moving module ("stop where you are", no target)
    assert sorted(m for m, _ in probe.holds) == [1, 2, 3]
    assert len(probe.servo) == n_servo or all(92.0 < math.degrees(t) < 121.0
                                               for _, t in probe.servo[n_servo:])
    for m in (1, 2, 3):  # they stopped on the way (between 90° and 120°)
        assert 92.0 < math.degrees(probe.theta[m]) < 118.0
    held = dict(probe.theta)
    settle(1.0)
    for m in (1, 2, 3):
        assert abs(math.degrees(probe.theta[m] - held[m])) < 1.5, "module kept moving"
    assert probe.releases() == []
    assert probe.latches == A_START


@pytest.mark.slow
def test_a_module_going_silent_mid_plan_stops_safely(
        processes: ProcessGroup, ros_node: RosTestNode, tmp_path: Path) -> None:
    from rcl_interfaces.msg import Parameter, ParameterType, ParameterValue
    from rcl_interfaces.srv import SetParameters
    from rhomorph_msgs.action import Reconfigure

    probe = _graph(processes, ros_node, tmp_path)
    feedback: list = []
    handle = probe.send(probe.goal(A, max_speed=0.15), feedback)
    wait_for(_morphing(feedback, 95.0), 20.0, what="the morph under way")
    cli = ros_node.node.create_client(SetParameters, "/rhomorph/fake_hardware/set_parameters")
    assert cli.wait_for_service(timeout_sec=10.0)
    req = SetParameters.Request(parameters=[Parameter(
        name="dropout_modules", value=ParameterValue(type=ParameterType.PARAMETER_INTEGER_ARRAY,
                                                     integer_array_value=[2]))])
    fut = cli.call_async(req)
    wait_for(fut.done, 10.0, what="set dropout_modules")
    assert all(r.successful for r in fut.result().results)
    result = probe.result(handle, 30.0)
    assert result.error_code == Reconfigure.Result.ERROR_MODULE_SILENT, result.error_msg
    assert "M2" in result.error_msg
    assert probe.releases() == []
    # a silent module still finishes its last command: the new edge pair may have latched by
    # itself, but nothing was released and the result says what is latched
    reported = connections(result.final_configuration)
    assert A_START <= reported <= A_START | {(2, 1, 3, 0)}
    assert probe.latches is not None and A_START <= probe.latches


@pytest.mark.slow
def test_a_latch_that_does_not_confirm_stops_before_the_release(
        processes: ProcessGroup, ros_node: RosTestNode, tmp_path: Path) -> None:
    from rhomorph_msgs.action import Reconfigure

    # a planner that cannot confirm the alignment from the measured θ (tolerance far below
    # the encoder's resolution) must not declare the connection, and so never release
    probe = _graph(processes, ros_node, tmp_path, align_tol_mm=0.1, align_tol_deg=0.1)
    result = probe.run(A, timeout=60.0)
    assert result.error_code == Reconfigure.Result.ERROR_LATCH_NOT_CONFIRMED, result.error_msg
    assert "M2 P1 – M3 P0" in result.error_msg and "not declaring" in result.error_msg
    assert probe.releases() == []
    # the result reports the real latches (the magnets may have captured on their own)
    wait_for(lambda: probe.latches is not None and A_START <= probe.latches, 5.0, what="latches")
    reported = connections(result.final_configuration)
    assert A_START <= reported <= probe.latches  # a capture may still happen after the stop
