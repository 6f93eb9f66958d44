"""End to end on fake hardware: a planner starved of the CPU in the middle of a latched loop's
morph tears nothing (the fault found in the fourth session).

The fault: μ → F step 2 moves the latched loop M3-M4-M7-M5. The loop's modules must move θ
together; the reversing ones (M5, M7) take up their cable slack first while θ stands still.
The planner timed that with its own clock: M5-M7 were commanded at once, M3 and M4 0.128 s
and 0.151 s later. A planner process paused for 0.3 s at that moment (SIGSTOP here; a GC
pause, a busy desktop or a shared 2-core CI machine do the same) let M5 and M7 pull the loop
18-21 mm apart while M3 and M4 had not been told to move, and the simulator tore
M4.P0-M7.P1. On a quiet machine the largest loop residual was 2.9-4.1 mm.

The trigger is deterministic: the test's own subscription to M6's servo command stops the
planner when step 2's first command to M6 goes out (the first after step 1's morph back
sent it to 90°; M6's 135° until 2026-12-17, now its take-up step: it is commanded with the
morph's first commands) and continues it `pause_s` later.

Three more faults were found with it (2026-12-17): M6, outside the loop, was commanded its
target at once while the loop waited for its take-up, so a starved planner let it swing its
45° alone, off the path the dry run proved (now every moving module waits: M6 moves its
0.5° step and no more while the planner is stopped); a planner stopped longer than the
silent timeout (1.5 s) aborted MODULE_SILENT on its return although every module had kept
talking: it judged the telemetry it had not yet had the CPU to read; and one stopped longer
than the phase's deadline (~4 s here) aborted TIMEOUT on its return for the same reason.
"""
from __future__ import annotations

import math
import os
import signal
import threading
import time
from pathlib import Path
from typing import Any

import pytest
import yaml

from ros_testing import ProcessGroup, RosTestNode, wait_for
from test_e2e_support import CONFIG_DIR, Probe, start_hardware, start_planner

MU = CONFIG_DIR / "mu_seven.yaml"
B_START = {(1, 1, 2, 3), (2, 1, 3, 3), (3, 0, 5, 2), (3, 1, 4, 3), (5, 0, 6, 2), (6, 1, 7, 3)}
PAUSE_S = 0.3  # the found fault's; 0.15 s tore it once in two
LONG_PAUSE_S = 5.0  # longer than the silent timeout (1.5 s), the whole morph and its deadline (~4 s)
# M6 while the planner is stopped: its 0.5° take-up step (the driver's correction within its
# 0.5° tolerance and the encoder's counts on top); before, it swung its whole 45° in a long pause
M6_ALONE_LIMIT_DEG = 1.5
# the simulator tears a latched loop whose edges are pulled more than 15 mm apart
# (World.tear_tol_mm); a quiet machine stays near 3-4 mm, this starve pulled it 10.8 mm and more
# apart before the fix, 2.1-5.4 mm after
RESIDUAL_LIMIT_MM = 8.0


def _pairs(name: str) -> list[tuple[list[int], list[int]]]:
    doc = yaml.safe_load((CONFIG_DIR / name).read_text())
    return [(p["connect"], p["disconnect"]) for p in doc["pairs"]]


class _Starver:
    """SIGSTOPs `pid` from the DDS callback of step 2's first servo command to M6 (the first
    after one to 90°, step 1's morph back), SIGCONTs it `pause_s` later from its own thread;
    records M6's θ (`probe`'s joint_states) at both instants."""

    def __init__(self, ros: RosTestNode, pid: int, pause_s: float, probe: Probe) -> None:
        from rclpy.qos import QoSProfile, ReliabilityPolicy
        from rhomorph_msgs.msg import ServoCommand

        self.pid, self.pause_s, self.probe = pid, pause_s, probe
        self.stopped_at: float | None = None
        self.resumed_at: float | None = None
        self.state_while_stopped = ""
        self.m6_deg: tuple[float, float] | None = None  # M6's θ [°] at the SIGSTOP and at the SIGCONT
        self._m6_at_stop = math.nan
        self._back_at_90 = False
        self._go = threading.Event()
        self._thread = threading.Thread(target=self._resume, name="starver", daemon=True)
        self._thread.start()
        qos = QoSProfile(depth=50, reliability=ReliabilityPolicy.RELIABLE)
        ros.node.create_subscription(ServoCommand, "/rhomorph/module_6/servo_command", self._on, qos)

    def _on(self, msg: Any) -> None:
        if self.stopped_at is not None or msg.mode != 0:
            return
        if abs(math.degrees(msg.target_theta) - 90.0) < 0.05:
            self._back_at_90 = True  # step 1's morph back
            return
        if not self._back_at_90:
            return
        os.kill(self.pid, signal.SIGSTOP)
        self.stopped_at = time.monotonic()
        self._m6_at_stop = math.degrees(self.probe.theta.get(6, math.nan))
        self._go.set()

    def _resume(self) -> None:
        self._go.wait()
        assert self.stopped_at is not None
        time.sleep(max(0.0, self.stopped_at + self.pause_s - time.monotonic()))
        self.state_while_stopped = _proc_state(self.pid)
        self.m6_deg = self._m6_at_stop, math.degrees(self.probe.theta.get(6, math.nan))
        self.release()

    def release(self) -> None:
        """SIGCONT (idempotent; also at teardown, so a failed test never leaves it stopped)."""
        if self.resumed_at is None and self.stopped_at is not None:
            try:
                os.kill(self.pid, signal.SIGCONT)
            except ProcessLookupError:
                pass
            self.resumed_at = time.monotonic()


def _proc_state(pid: int) -> str:
    """The process state letter of /proc/<pid>/stat ('T': stopped)."""
    try:
        stat = Path(f"/proc/{pid}/stat").read_text()
    except OSError:
        return "?"
    return stat.rsplit(")", 1)[1].split()[0]


class _World:
    """The simulator's largest loop residual (/rhomorph/fake_hardware/status, 'world')."""

    def __init__(self, ros: RosTestNode) -> None:
        from diagnostic_msgs.msg import DiagnosticArray
        from rhomorph_common import topics

        self.max_residual_mm: float | None = None
        self.updates = 0
        ros.node.create_subscription(DiagnosticArray, topics.FAKE_HARDWARE_STATUS, self._on, 10)

    def _on(self, msg: Any) -> None:
        for st in msg.status:
            if st.hardware_id == "world":
                values = {kv.key: kv.value for kv in st.values}
                self.max_residual_mm = float(values["max_loop_residual_mm"])
                self.updates += 1


@pytest.mark.slow
@pytest.mark.parametrize("pause_s", [PAUSE_S, LONG_PAUSE_S])
def test_a_planner_starved_as_step_2s_loop_starts_to_morph_tears_nothing(
        processes: ProcessGroup, ros_node: RosTestNode, tmp_path: Path, pause_s: float) -> None:
    start_hardware(processes, MU, tmp_path)
    start_planner(processes, MU, tmp_path / "state.yaml")
    world = _World(ros_node)
    probe = Probe(ros_node, range(1, 8))
    starver = _Starver(ros_node, processes.popen("planner").pid, pause_s, probe)
    try:
        probe.wait_server()
        wait_for(lambda: len(probe.theta) == 7, 20.0, what="θ of every module")
        probe.wait_latches(B_START)
        result = probe.run(_pairs("mu_to_f_pairs.yaml"), timeout=120.0)
    finally:
        starver.release()
    # the pause happened, in step 2's morph, and the planner was stopped all along
    assert starver.stopped_at is not None, "step 2's first servo command to M6 was never seen"
    wait_for(lambda: starver.resumed_at is not None, 5.0, what="the SIGCONT")
    assert starver.state_while_stopped == "T", starver.state_while_stopped
    # the simulator's largest loop residual, from a status published after the goal ended
    seen = world.updates
    wait_for(lambda: world.updates >= seen + 2, 10.0, what="the fake hardware's status")
    residual = world.max_residual_mm
    print(f"planner stopped {pause_s:.1f} s: largest loop residual {residual} mm, M6 "
          f"{starver.m6_deg} deg at the stop / the continue")
    # M6, outside the loop, waited with it: its take-up step while the planner was stopped
    assert starver.m6_deg is not None
    moved = abs(starver.m6_deg[1] - starver.m6_deg[0])
    assert moved < M6_ALONE_LIMIT_DEG, starver.m6_deg
    assert result.success, (result.error_msg, residual, probe.latch_history)
    # no latch opened but the two the plan released: the loop M3-M4-M7-M5 held
    assert probe.latches_lost() == {(5, 0, 6, 2), (6, 1, 7, 3)}, (residual, probe.latch_history)
    assert residual is not None and residual < RESIDUAL_LIMIT_MM, residual
