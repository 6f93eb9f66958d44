"""Issue 14.1: every node of the graph exits 0, without a traceback, on one SIGINT or on two.

A terminal's Ctrl-C under `ros2 launch` delivers SIGINT twice to every node (the terminal's,
to the whole process group, and the one launch forwards): the second one used to raise
KeyboardInterrupt inside the node's cleanup (exit -2). Here the signals go to the node
processes directly, as both senders would deliver them, at the moment that hurt most: the
second while the first is being handled.

Issue 15: the lifecycle `fleet` (and the single `driver`) hung for good on one SIGINT, now and
then, when rclpy's signal thread lost a race: it wakes the executors (their SIGINT guard
condition) *before* it shuts the contexts down, so an executor that wakes at once sees a live
context and waits again; a driver's executor serves only services, and nothing woke it a second
time. `test_a_node_exits_when_its_main_thread_wins_the_signal_race` makes the node's main
thread win that race every time (all its threads on one CPU, the main thread SCHED_FIFO).
"""
from __future__ import annotations

import os
import shutil
import signal
import subprocess
import time
from pathlib import Path

import pytest

from rhomorph_bringup import graph
from test_e2e_support import CONFIG_DIR, Probe, session_of, start_hardware, start_node, start_planner
from ros_testing import ProcessGroup, RosTestNode, executable, wait_for

FLEET = CONFIG_DIR / "three_module.yaml"
NAMES = ("fake_hardware", "fleet", "kinematics", "planner")


def _stacks(pid: int) -> str:
    """Every thread's stack of a process that did not exit (py-spy, when it is on PATH), for
    the failure report: a hang is diagnosed from where each thread waits."""
    spy = shutil.which("py-spy")
    if spy is None:
        return "(no py-spy on PATH: no stacks)"
    res = subprocess.run([spy, "dump", "--native", "--pid", str(pid)], capture_output=True, text=True,
                         timeout=60)
    return res.stdout + res.stderr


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
            print(f"----- {name} (pid {proc.pid}) did not exit; its threads:\n{_stacks(proc.pid)}")
    logs = {name: processes.log_text(name) for name in NAMES}
    assert codes == {name: 0 for name in NAMES}, (codes, logs)
    for name, text in logs.items():
        for bad in ("Traceback", "KeyboardInterrupt", "RuntimeError"):
            assert bad not in text, f"{name}: {bad} in its log:\n{text[-3000:]}"


def _win_the_signal_race(pid: int) -> str:
    """Every thread of `pid` on one CPU and its main thread SCHED_FIFO: when a signal thread
    wakes the main thread, the main thread runs first and the signal thread only once the main
    thread waits again (the order in which rclpy's own signal handling hung). Without the
    privilege for SCHED_FIFO the threads are only pinned (the race is then merely likely); the
    returned note says which."""
    cpu = min(os.sched_getaffinity(pid))
    for tid in os.listdir(f"/proc/{pid}/task"):
        os.sched_setaffinity(int(tid), {cpu})
    try:
        os.sched_setscheduler(pid, os.SCHED_FIFO, os.sched_param(10))  # the main thread only
    except PermissionError:
        return f"threads on CPU {cpu}, SCHED_FIFO refused"
    return f"threads on CPU {cpu}, main thread SCHED_FIFO"


def _start_alone(processes: ProcessGroup, name: str, tmp: Path) -> None:
    """`name` running on fake hardware and past its start-up (fake_hardware beside it)."""
    ports = tmp / "ports.json"
    if name in ("fake_hardware", "driver"):
        start_node(processes, graph.FAKE_HARDWARE, FLEET, "fake_hardware", ports)
        wait_for(ports.exists, 30.0, what="the fake hardware's ports file")
        if name == "fake_hardware":
            return
    else:
        start_hardware(processes, FLEET, tmp)
    if name == "fleet":
        done = "connected on"
    elif name == "driver":  # the single-module executable: module 2 of the fake gateway
        processes.start("driver", [executable("rhomorph_driver", "driver"), "--ros-args",
                                   "-p", "module_id:=2", "-p", f"fleet_file:={FLEET}", "-p", f"ports_file:={ports}",
                                   "-p", f"session:={session_of(ports)}"])
        done = "connected on"
    elif name == "kinematics":
        start_node(processes, graph.KINEMATICS, FLEET)
        done = "configuration from"
    else:
        start_planner(processes, FLEET, tmp / "state.yaml")
        done = "planner ready"
    processes.wait(lambda: done in processes.log_text(name), 60.0, what=f"{name}: {done!r} in its log")


@pytest.mark.slow
@pytest.mark.parametrize("name", ["fleet", "driver", "fake_hardware", "kinematics", "planner"])
def test_a_node_exits_when_its_main_thread_wins_the_signal_race(processes: ProcessGroup, tmp_path: Path,
                                                                 name: str) -> None:
    _start_alone(processes, name, tmp_path)
    proc = processes.popen(name)
    time.sleep(1.0)  # idle: an executor that serves only services sleeps in its wait by now
    note = _win_the_signal_race(proc.pid)
    os.killpg(proc.pid, signal.SIGINT)
    try:
        code = proc.wait(timeout=20.0)
    except subprocess.TimeoutExpired:
        pytest.fail(f"{name} still running 20 s after one SIGINT ({note}); its threads:\n{_stacks(proc.pid)}"
                    f"\nits log:\n{processes.log_text(name)[-3000:]}")
    log = processes.log_text(name)
    assert code == 0, (note, log[-3000:])
    for bad in ("Traceback", "KeyboardInterrupt", "RuntimeError"):
        assert bad not in log, f"{name}: {bad} in its log:\n{log[-3000:]}"
