"""End to end on fake hardware: a safe stop after a link outage or a fleet restart never moves
anything to a stale θ, tears no latch, and the result and the state file are the truth
(issue 17.1).

The fault: μ → F, the link unplugged during step 2's morph. The planner aborted MODULE_SILENT
and sent 'holds' as θ targets read before the outage; the link replayed them after the
reconnect (18-30° of motion after the stop) and the simulator tore M6.P1–M7.P3 and
M4.P0–M7.P1, while the result and the state file still listed them. Now a hold is MODE_HOLD
(SERVO_HOLD: stop where you are), the link replays nothing queued for a link that went away,
and after a fault the planner re-reads θ and latches before it writes anything.
"""
from __future__ import annotations

import math
import signal
from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING, Any

import pytest
import yaml

from rhomorph_bringup import graph
from ros_testing import ProcessGroup, RosTestNode, wait_for

if TYPE_CHECKING:
    from rhomorph_msgs.action import Reconfigure
from test_e2e_support import (CONFIG_DIR, Probe, connections, set_sim_params, start_hardware,
                              start_node, start_planner, thetas_deg)

MU = CONFIG_DIR / "mu_seven.yaml"
THREE = CONFIG_DIR / "three_module.yaml"
DEMO_SERVO = 6750.0  # the demo's speeds (rhomorph_bringup.demo)
DEMO_PLANNER = 0.5


def _pairs(name: str) -> list[tuple[list[int], list[int]]]:
    doc = yaml.safe_load((CONFIG_DIR / name).read_text())
    return [(p["connect"], p["disconnect"]) for p in doc["pairs"]]


def _when(feedback: list[Reconfigure.Feedback], step: int, phase: int, module: int, past_deg: float,
          rising: bool = True) -> Callable[[], bool]:
    def pred() -> bool:
        for f in list(feedback):
            if f.step == step and f.phase == phase and module in f.module_ids:
                th = math.degrees(f.measured_theta[list(f.module_ids).index(module)])
                if (th > past_deg) if rising else (th < past_deg):
                    return True
        return False
    return pred


def _assert_truth(probe: Probe, result: Reconfigure.Result, state: Path, modules: range) -> None:
    """No latch opened that no step released; result = state file = ground truth, θ too."""
    released = set(probe.releases())
    torn = {c for c in probe.latches_lost()
            if (c[0], c[1]) not in released and (c[2], c[3]) not in released}
    assert not torn, f"latches opened that no step released: {sorted(torn)} ({probe.latch_history})"
    truth = probe.latches
    assert truth is not None
    assert connections(result.final_configuration) == truth, (result.error_msg, truth)
    saved = yaml.safe_load(state.read_text())
    assert {tuple(c) for c in saved["connections"]} == truth
    # θ in the result and the state file: what the modules measure now (they stand still)
    now = dict(probe.theta)
    res = thetas_deg(result.final_configuration)
    for m in modules:
        assert abs(res[m] - math.degrees(now[m])) < 1.5, (m, res[m], math.degrees(now[m]))
        entry = next(e for e in saved["modules"] if e["id"] == m)
        assert abs(entry["theta_deg"] - math.degrees(now[m])) < 1.5, (m, entry, math.degrees(now[m]))


def _still(probe: Probe, modules: range) -> None:
    """After the result nothing moves any more (a replayed stale target would)."""
    probe.wait_live(modules, count=10)
    held = dict(probe.theta)
    probe.wait_live(modules, count=60)  # more than a second at 50 Hz
    for m in modules:
        assert abs(math.degrees(probe.theta[m] - held[m])) < 1.0, f"M{m} kept moving after the stop"


@pytest.mark.slow
def test_an_outage_during_step_2s_morph_stops_where_the_modules_are_and_tears_nothing(
        processes: ProcessGroup, ros_node: RosTestNode, tmp_path: Path) -> None:
    from rhomorph_msgs.action import Reconfigure

    state = tmp_path / "state.yaml"
    start_hardware(processes, MU, tmp_path, {"servo_speed_counts_s": DEMO_SERVO})
    start_planner(processes, MU, state, max_speed=DEMO_PLANNER)
    probe = Probe(ros_node, range(1, 8))
    probe.wait_server()
    feedback: list = []
    handle = probe.send(probe.goal(_pairs("mu_to_f_pairs.yaml")), feedback)
    wait_for(_when(feedback, 1, 1, 6, 105.0), 120.0, what="step 2's morph with M6 past 105°")
    set_sim_params(ros_node, unplug_s=1.0)
    result = probe.result(handle, 120.0)
    # the outage may be bridged (success) or end the goal; either way the truth holds
    assert result.success or result.error_code in (
        Reconfigure.Result.ERROR_MODULE_SILENT, Reconfigure.Result.ERROR_TIMEOUT,
        Reconfigure.Result.ERROR_LATCH_NOT_CONFIRMED), result.error_msg
    _still(probe, range(1, 8))
    _assert_truth(probe, result, state, range(1, 8))
    if not result.success:
        assert all(not math.isnan(t) for _, t in probe.servo)  # targets only: holds are MODE_HOLD
        assert {m for m, _ in probe.holds} >= {6}  # the moving modules were told to stop


@pytest.mark.slow
@pytest.mark.parametrize("moment", ["morph", "morph back"])
def test_a_fleet_killed_and_restarted_mid_morph_tears_nothing_and_the_state_is_the_truth(
        processes: ProcessGroup, ros_node: RosTestNode, tmp_path: Path, moment: str) -> None:
    from rhomorph_msgs.action import Reconfigure

    state = tmp_path / "state.yaml"
    start_hardware(processes, THREE, tmp_path, {"servo_speed_counts_s": DEMO_SERVO})
    start_planner(processes, THREE, state, max_speed=DEMO_PLANNER)
    probe = Probe(ros_node, [1, 2, 3])
    probe.wait_server()
    feedback: list = []
    handle = probe.send(probe.goal(_pairs("three_module_pairs.yaml")), feedback)
    if moment == "morph":
        wait_for(_when(feedback, 0, 1, 2, 100.0), 60.0, what="the morph past 100°")
    else:
        wait_for(_when(feedback, 0, 4, 1, 110.0, rising=False), 60.0,
                 what="the morph back below 110°")
    processes.stop("fleet", sig=signal.SIGKILL, timeout=5.0)
    start_node(processes, graph.FLEET, THREE, "fleet_restarted", tmp_path / "ports.json")
    result = probe.result(handle, 90.0)
    assert result.success or result.error_code in (
        Reconfigure.Result.ERROR_MODULE_SILENT, Reconfigure.Result.ERROR_TIMEOUT,
        Reconfigure.Result.ERROR_SEPARATION_FAILED), result.error_msg
    _still(probe, range(1, 4))
    _assert_truth(probe, result, state, range(1, 4))


@pytest.mark.slow
def test_with_fk_latches_an_outage_mid_morph_re_reads_the_connections_from_fk(
        processes: ProcessGroup, ros_node: RosTestNode, tmp_path: Path) -> None:
    """latch_source fk (a real fleet, no latch sensor): after a fault the re-read took fresh θ
    but kept the model's connections. Paper (a) with the link unplugged for 3 s in the morph
    (M2 past 100°): the planner aborts MODULE_SILENT, its holds are lost with the link, the
    modules finish the morph on their last targets and M2.P1-M3.P0 latches. The connections
    judged from FK of the fresh θ must say so: result = state file = ground truth.

    The modules' radio-silence failsafe is off here (failsafe_s 0): with it, they hold 1 s into
    the silence, and whether M2.P1-M3.P0 had closed by then depended on the load (the failsafe
    has its own test below); this test is about a latch the model did not expect."""
    from rhomorph_msgs.action import Reconfigure

    state = tmp_path / "state.yaml"
    start_hardware(processes, THREE, tmp_path, {"servo_speed_counts_s": DEMO_SERVO, "failsafe_s": 0.0})
    start_planner(processes, THREE, state, max_speed=DEMO_PLANNER, latch_source="fk")
    probe = Probe(ros_node, [1, 2, 3])
    probe.wait_server()
    feedback: list = []
    handle = probe.send(probe.goal(_pairs("three_module_pairs.yaml")), feedback)
    wait_for(_when(feedback, 0, 1, 2, 100.0), 60.0, what="the morph past 100°")
    set_sim_params(ros_node, unplug_s=3.0)
    result = probe.result(handle, 120.0)
    assert result.error_code == Reconfigure.Result.ERROR_MODULE_SILENT, result.error_msg
    _still(probe, range(1, 4))
    wait_for(lambda: probe.latches is not None and (2, 1, 3, 0) in probe.latches, 10.0,
             what="the ground truth's new latch")
    assert "re-read from FK of the measured θ: latched but not in the model: M2.P1–M3.P0" \
        in result.error_msg, result.error_msg
    _assert_truth(probe, result, state, range(1, 4))


class _SimStatus:
    """The fake hardware's own counters (/rhomorph/fake_hardware/status), per module."""

    def __init__(self, ros: RosTestNode) -> None:
        from diagnostic_msgs.msg import DiagnosticArray
        from rhomorph_common import topics

        self.modules: dict[int, dict[str, str]] = {}
        ros.node.create_subscription(DiagnosticArray, topics.FAKE_HARDWARE_STATUS, self._on, 10)

    def _on(self, msg: Any) -> None:
        for st in msg.status:
            if st.name.startswith("fake_hardware: module "):
                self.modules[int(st.hardware_id)] = {kv.key: kv.value for kv in st.values}


@pytest.mark.slow
def test_an_outage_mid_morph_makes_every_module_fail_safe_where_it_is(
        processes: ProcessGroup, ros_node: RosTestNode, tmp_path: Path) -> None:
    """The modules' radio-silence failsafe (docs/protocol.md §6, on by default as in the
    firmware): paper (a) at a third of the demo's speed, the link unplugged for 3 s early in
    the morph. Every module hears nothing from then on, holds 1 s later where it is (≈ 9° on
    at 0.15 rad/s, the morph needs 30°), and stays there after the link is back: the morph
    does not finish, M2.P1–M3.P0 never latches, and the truth is what the result says."""
    from rhomorph_msgs.action import Reconfigure

    state = tmp_path / "state.yaml"
    sim = _SimStatus(ros_node)
    start_hardware(processes, THREE, tmp_path, {"servo_speed_counts_s": DEMO_SERVO / 2.0})
    start_planner(processes, THREE, state, max_speed=0.15)
    probe = Probe(ros_node, [1, 2, 3])
    probe.wait_server()
    probe.wait_live(range(1, 4))  # polled from now on (the modules failed safe before the port opened)
    wait_for(lambda: len(sim.modules) == 3, 10.0, what="the fake hardware's status")
    before = {m: int(sim.modules[m]["failsafes"]) for m in (1, 2, 3)}
    feedback: list = []
    handle = probe.send(probe.goal(_pairs("three_module_pairs.yaml")), feedback)
    wait_for(_when(feedback, 0, 1, 2, 93.0), 60.0, what="the morph past 93°")
    set_sim_params(ros_node, unplug_s=3.0)
    result = probe.result(handle, 120.0)
    assert result.error_code == Reconfigure.Result.ERROR_MODULE_SILENT, result.error_msg
    _still(probe, range(1, 4))
    wait_for(lambda: all(int(sim.modules[m]["failsafes"]) == before[m] + 1 for m in (1, 2, 3)), 10.0,
             what=f"one more failsafe of every module than {before}")
    held = thetas_deg(result.final_configuration)
    for m in (1, 2, 3):  # held on the way: 90° + at most the morph so far and 1 s more
        assert 92.0 < math.degrees(probe.theta[m]) < 114.0, (m, math.degrees(probe.theta[m]), held)
    assert probe.latches is not None and (2, 1, 3, 0) not in probe.latches
    _assert_truth(probe, result, state, range(1, 4))
