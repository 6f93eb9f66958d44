"""Issue 14.1: every node of the graph exits 0, without a traceback, on one SIGINT or on two.

A terminal's Ctrl-C under `ros2 launch` delivers SIGINT twice to every node (the terminal's,
to the whole process group, and the one launch forwards): the second one used to raise
KeyboardInterrupt inside the node's cleanup (exit -2). Here the signals go to the node
processes directly, as both senders would deliver them, at the moment that hurt most: the
second while the first is being handled.
"""
from __future__ import annotations

import os
import signal
import time
from pathlib import Path

import pytest

from rhomorph_bringup import graph
from test_e2e_support import CONFIG_DIR, Probe, start_hardware, start_node, start_planner
from ros_testing import ProcessGroup, RosTestNode, wait_for

FLEET = CONFIG_DIR / "three_module.yaml"
NAMES = ("fake_hardware", "fleet", "kinematics", "planner")


def _bring_up(processes: ProcessGroup, ros_node: RosTestNode, tmp: Path) -> None:
    start_hardware(processes, FLEET, tmp)
    start_node(processes, graph.KINEMATICS, FLEET)
    start_planner(processes, FLEET, tmp / "state.yaml")
    probe = Probe(ros_node, [1, 2, 3])
    probe.wait_server(60.0)
    wait_for(lambda: len(probe.theta) == 3, 30.0, what="θ from the drivers")
    # the kinematics node publishes its tree once it has θ: every node is past its start-up
    wait_for(lambda: "configuration from" in processes.log_text("kinematics"), 30.0,
             what="the kinematics node's configuration")


@pytest.mark.slow
@pytest.mark.parametrize("signals", [1, 2], ids=["one SIGINT", "two SIGINTs"])
def test_every_node_exits_zero_without_a_traceback(processes: ProcessGroup, ros_node: RosTestNode,
                                                    tmp_path: Path, signals: int) -> None:
    _bring_up(processes, ros_node, tmp_path)
    procs = {name: processes.popen(name) for name in NAMES}
    for _ in range(signals):  # to every node at once, as a terminal does
        for proc in procs.values():
            os.killpg(proc.pid, signal.SIGINT)
        time.sleep(0.005)
    codes = {}
    for name, proc in procs.items():
        try:
            codes[name] = proc.wait(timeout=30.0)
        except Exception:  # noqa: BLE001 - reported below, killed by the fixture
            codes[name] = None
    logs = {name: processes.log_text(name) for name in NAMES}
    assert codes == {name: 0 for name in NAMES}, (codes, logs)
    for name, text in logs.items():
        for bad in ("Traceback", "KeyboardInterrupt", "RuntimeError"):
            assert bad not in text, f"{name}: {bad} in its log:\n{text[-3000:]}"
