"""End to end: a planner restart resumes from the persisted configuration; the reconfigure
client (dry run, verdict exit codes, Ctrl-C cancel); the bringup supervisor."""
from __future__ import annotations

import os
import signal
import subprocess
from pathlib import Path

import pytest
import yaml

from ros_testing import ProcessGroup, RosTestNode, executable, wait_for
from test_e2e_support import (CONFIG_DIR, Probe, cells, connections, start_hardware,
                              start_planner)

FLEET = CONFIG_DIR / "three_module.yaml"
A = [([2, 1, 3, 0], [1, 2, 3, 3])]
A_BACK = [([1, 2, 3, 3], [2, 1, 3, 0])]        # the inverse morphpivoting
A_START = {(1, 1, 2, 2), (1, 2, 3, 3)}
A_FINAL = {(1, 1, 2, 2), (2, 1, 3, 0)}


@pytest.mark.slow
def test_restart_resumes_from_the_persisted_configuration(
        processes: ProcessGroup, ros_node: RosTestNode, tmp_path: Path) -> None:
    state = tmp_path / "state.yaml"
    start_hardware(processes, FLEET, tmp_path)
    start_planner(processes, FLEET, state)
    probe = Probe(ros_node, [1, 2, 3])
    probe.wait_server()
    wait_for(lambda: len(probe.theta) == 3, 20.0, what="θ")
    assert probe.run(A).success
    processes.stop("planner")
    probe.configuration = None
    start_planner(processes, FLEET, state, name="planner_again")  # same fleet_file, same state
    wait_for(lambda: probe.configuration is not None
             and connections(probe.configuration) == A_FINAL, 30.0,
             what="the restarted planner's configuration")
    assert cells(probe.configuration)[3] == ((1, 1), 0)
    probe.wait_server()
    # the old pair is now invalid (M2.P1 is latched) and the inverse one is feasible
    stale = probe.run(A, timeout=30.0)
    assert stale.error_code == stale.ERROR_UNKNOWN_EDGE and "already latched" in stale.error_msg
    back = probe.run(A_BACK)
    assert back.success, back.error_msg
    assert connections(back.final_configuration) == A_START
    wait_for(lambda: probe.latches == A_START, 10.0, what="latches back to the start")
    saved = yaml.safe_load(state.read_text())
    assert sorted(tuple(c) for c in saved["connections"]) == sorted(A_START)



def test_a_state_file_of_another_fleet_is_refused(processes: ProcessGroup, tmp_path: Path) -> None:
    """A planner must not resume a topology that is not its fleet's (e.g. a shared default path)."""
    state = tmp_path / "state.yaml"
    state.write_text(FLEET.read_text())  # the three-module fleet's configuration
    proc = processes.start("planner", [executable("rhomorph_planner", "planner"), "--ros-args",
                                       "-p", f"fleet_file:={CONFIG_DIR / 'mu_seven.yaml'}",
                                       "-p", f"state_file:={state}"])
    assert proc.wait(timeout=30) == 2
    log = processes.log_text("planner")
    assert "another fleet's state" in log and "[1, 2, 3]" in log, log
    assert state.read_text() == FLEET.read_text()  # left as it was

def _client(args: list[str], **kw) -> subprocess.Popen:  # type: ignore[no-untyped-def]
    return subprocess.Popen([executable("rhomorph_planner", "reconfigure"), *args],
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                            env=dict(os.environ, PYTHONUNBUFFERED="1"), **kw)


@pytest.mark.slow
def test_reconfigure_client_dry_run_verdicts_and_ctrl_c(
        processes: ProcessGroup, ros_node: RosTestNode, tmp_path: Path) -> None:
    start_hardware(processes, FLEET, tmp_path)
    start_planner(processes, FLEET, tmp_path / "state.yaml")
    probe = Probe(ros_node, [1, 2, 3])
    probe.wait_server()
    wait_for(lambda: len(probe.theta) == 3, 20.0, what="θ")
    pairs = CONFIG_DIR / "three_module_pairs.yaml"
    proc = _client([str(pairs), "--dry-run"])
    out, _ = proc.communicate(timeout=60)
    assert proc.returncode == 0 and "SUCCESS" in out and "dry run" in out, out
    assert probe.commands() == 0  # a dry run moves nothing
    # a real run: exit 0, live progress (not a tty: one line per phase, with the bar and step)
    proc = _client([str(pairs)])
    out, _ = proc.communicate(timeout=90)
    assert proc.returncode == 0 and "SUCCESS" in out, out
    # not a tty: one line per phase, each with the bar, the step and the phase, in order
    progress = [ln.split("step 1/1")[1].split("  ")[1].strip() for ln in out.splitlines()
                if ln.startswith("[") and "step 1/1" in ln]
    assert progress == ["planning", "morph", "connect", "disconnect", "morph back", "done"] or \
        progress == ["planning", "morph", "connect", "disconnect", "morph back"], out
    assert probe.commands() > 0
    wait_for(lambda: probe.latches == A_FINAL, 10.0, what="latches of (a)")
    back = tmp_path / "back.yaml"
    back.write_text("pairs:\n  - {connect: [1, 2, 3, 3], disconnect: [2, 1, 3, 0]}\n")
    proc = _client([str(back)])
    out, _ = proc.communicate(timeout=90)
    assert proc.returncode == 0, out
    wait_for(lambda: probe.latches == A_START, 10.0, what="latches back to the start")
    bad = tmp_path / "bad.yaml"
    bad.write_text("pairs:\n  - {connect: [2, 1, 9, 0], disconnect: [1, 2, 3, 3]}\n")
    before = probe.commands()
    proc = _client([str(bad)])
    out, _ = proc.communicate(timeout=60)
    assert proc.returncode == 2 and "UNKNOWN_MODULE" in out, out  # ERROR_UNKNOWN_MODULE
    assert probe.commands() == before
    slow = tmp_path / "slow.yaml"
    slow.write_text("pairs:\n  - {connect: [2, 1, 3, 0], disconnect: [1, 2, 3, 3]}\n"
                    "max_speed: 0.15\n")
    servo_before = len(probe.servo)
    proc = _client([str(slow)], start_new_session=True)
    wait_for(lambda: len(probe.servo) >= servo_before + 3, 30.0, what="the morph to start")
    os.killpg(proc.pid, signal.SIGINT)
    out, _ = proc.communicate(timeout=60)
    assert proc.returncode == 10, out  # ERROR_CANCELED
    assert "canceling" in out and "CANCELED" in out
    assert probe.releases() == [(3, 3), (3, 0)]  # the two full runs' releases, none after
    assert probe.latches == A_START


@pytest.mark.slow
def test_bringup_starts_the_graph_and_stops_it_on_ctrl_c(tmp_path: Path,
                                                          ros_node: RosTestNode) -> None:
    proc = subprocess.Popen([executable("rhomorph_bringup", "bringup"), "--fleet", str(FLEET),
                             "--workdir", str(tmp_path), "--state-file",
                             str(tmp_path / "state.yaml")],
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                            start_new_session=True, env=dict(os.environ, PYTHONUNBUFFERED="1"))
    try:
        probe = Probe(ros_node, [1, 2, 3])
        probe.wait_server(60.0)
        wait_for(lambda: len(probe.theta) == 3, 30.0, what="θ from the drivers")
        assert connections(probe.configuration) == A_START
        dry = probe.run(A, dry_run=True, timeout=30.0)
        assert dry.success and "nothing moved" in dry.error_msg
        os.killpg(proc.pid, signal.SIGINT)
        out, _ = proc.communicate(timeout=60)
        assert proc.returncode == 0, out
        assert "all processes stopped" in out
        for name in ("fake_hardware", "fleet", "kinematics", "planner"):
            assert (tmp_path / f"{name}.log").exists()
    finally:
        if proc.poll() is None:  # a failed assertion: still stop the graph in order first
            os.killpg(proc.pid, signal.SIGINT)
            try:
                proc.wait(timeout=30)
            except subprocess.TimeoutExpired:
                os.killpg(proc.pid, signal.SIGKILL)
                proc.wait(timeout=10)


def _cmdline(pid: int) -> str:
    try:
        return Path(f"/proc/{pid}/cmdline").read_bytes().replace(b"\0", b" ").decode(errors="replace")
    except OSError:
        return ""


def _processes_mentioning(text: str) -> list[int]:
    """PIDs of live processes whose command line contains `text` (read from /proc)."""
    pids = []
    for d in Path("/proc").iterdir():
        if not d.name.isdigit():
            continue
        try:
            cmd = (d / "cmdline").read_bytes().replace(b"\0", b" ").decode(errors="replace")
            state = (d / "stat").read_text().rsplit(")", 1)[1].split()[0]
        except OSError:
            continue
        if text in cmd and state != "Z":
            pids.append(int(d.name))
    return pids


@pytest.mark.slow
def test_bringup_killed_outright_leaves_no_orphans(tmp_path: Path) -> None:
    """SIGKILL of the supervisor takes its children along (an orphaned planner would keep
    answering goals on the same ROS domain)."""
    workdir = tmp_path / "graph"
    proc = subprocess.Popen([executable("rhomorph_bringup", "bringup"), "--fleet", str(FLEET),
                             "--workdir", str(workdir), "--no-kinematics"],
                            stdout=subprocess.DEVNULL, stderr=subprocess.STDOUT,
                            start_new_session=True)
    try:
        # fake_hardware and fleet name the ports file in the work directory on their command
        # line (a child forked but not yet exec'd still shows bringup's, so look for both)
        def started(exe: str) -> bool:
            return any(exe in _cmdline(pid) for pid in _processes_mentioning(str(workdir)))

        wait_for(lambda: started("/fake_hardware ") and started("/fleet "), 60.0,
                 what="the supervised processes")
        os.killpg(proc.pid, signal.SIGKILL)
        proc.wait(timeout=10)
        wait_for(lambda: not _processes_mentioning(str(workdir)), 20.0,
                 what="the children to die with their supervisor")
    finally:
        for pid in _processes_mentioning(str(workdir)):
            try:
                os.kill(pid, signal.SIGKILL)
            except ProcessLookupError:
                pass
