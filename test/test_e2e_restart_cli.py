"""End to end: a planner restart resumes from the persisted configuration; the reconfigure
client (dry run, verdict exit codes, Ctrl-C cancel); the bringup supervisor."""
from __future__ import annotations

import math
import os
import signal
import subprocess
import time
from pathlib import Path

import pytest
import yaml

from ros_testing import ProcessGroup, RosTestNode, executable, wait_for
from test_e2e_support import (CONFIG_DIR, Probe, cells, connections, settle, start_hardware,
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

@pytest.mark.parametrize("case", ["wrapped connections", "declared cells"])
def test_a_fleet_file_with_two_modules_in_one_place_is_refused_by_every_node(
        processes: ProcessGroup, tmp_path: Path, case: str) -> None:
    """Issue 17.4: explicit connections that wrap M5 onto M1's place, or two modules declaring one
    cell, were accepted by the planner, the kinematics node and the fake hardware (and
    persisted). The overlap is checked from the geometry, however the connections are given."""
    bad = tmp_path / "overlap.yaml"
    if case == "wrapped connections":
        modules = [{"id": m, "theta_deg": 90} for m in range(1, 6)]
        conns: object = [[1, 1, 2, 3], [2, 2, 3, 0], [3, 3, 4, 1], [4, 0, 5, 2]]
        words = ["M1", "M5", "overlap"]
    else:
        modules = [{"id": 1, "cell": [0, 0]}, {"id": 2, "cell": [1, 0]}, {"id": 3, "cell": [1, 0]}]
        conns = [[1, 1, 2, 3], [1, 2, 3, 0]]
        words = ["modules[2] (M3).cell", "[1, 0]", "M2", "two modules in one cell"]
    bad.write_text(yaml.safe_dump({
        "fleet": {"name": "bad", "root": 1}, "modules": modules, "connections": conns,
        "gateways": [{"name": "gw0", "port": "/dev/null", "modules": [m["id"] for m in modules]}]},
        sort_keys=False))
    state = tmp_path / "state.yaml"
    procs = {
        "planner": [executable("rhomorph_planner", "planner"), "--ros-args", "-p",
                    f"fleet_file:={bad}", "-p", f"state_file:={state}"],
        "kinematics": [executable("rhomorph_kinematics", "kinematics"), "--ros-args", "-p",
                       f"fleet_file:={bad}"],
        "fake_hardware": [executable("rhomorph_driver", "fake_hardware"), "--ros-args", "-p",
                          f"fleet_file:={bad}", "-p", f"ports_file:={tmp_path / 'ports.json'}"],
    }
    started = {name: processes.start(name, argv) for name, argv in procs.items()}
    for name, proc in started.items():
        assert proc.wait(timeout=60) != 0, name
        log = processes.log_text(name)
        for w in words:
            assert w in log, (name, w, log)
    assert not state.exists()  # nothing persisted


def test_a_fleet_file_with_module_id_0_is_refused_by_every_node(processes: ProcessGroup,
                                                                tmp_path: Path) -> None:
    """Module id 0 is the gateway's own address (docs/protocol.md), 0xFFFF the broadcast: a fleet
    file that gives a module either was accepted by every node (and M0 commanded the gateway).
    Every node that reads the file refuses it with the one-line message naming file, entry, field."""
    bad = tmp_path / "id0.yaml"
    bad.write_text(yaml.safe_dump({
        "fleet": {"name": "bad", "root": 0},
        "modules": [{"id": 0, "cell": [0, 0]}, {"id": 2, "cell": [1, 0]}], "connections": "lattice",
        "gateways": [{"name": "gw0", "port": "/dev/null", "modules": [0, 2]}]}, sort_keys=False))
    state = tmp_path / "state.yaml"
    procs = {
        "planner": [executable("rhomorph_planner", "planner"), "--ros-args", "-p",
                    f"fleet_file:={bad}", "-p", f"state_file:={state}"],
        "kinematics": [executable("rhomorph_kinematics", "kinematics"), "--ros-args", "-p",
                       f"fleet_file:={bad}"],
        "fake_hardware": [executable("rhomorph_driver", "fake_hardware"), "--ros-args", "-p",
                          f"fleet_file:={bad}", "-p", f"ports_file:={tmp_path / 'ports.json'}"],
        "fleet": [executable("rhomorph_driver", "fleet"), "--ros-args", "-p", f"fleet_file:={bad}"],
    }
    started = {name: processes.start(name, argv) for name, argv in procs.items()}
    for name, proc in started.items():
        assert proc.wait(timeout=60) != 0, name
        log = processes.log_text(name)
        assert f"{bad}: modules[0].id: 0 is not a module id 1..65534" in log, (name, log)
    assert not state.exists()


def _client(args: list[str], check_fields: bool = True, start_new_session: bool = False) -> subprocess.Popen[str]:
    """The reconfigure CLI; `check_fields=False` runs it without rosidl's field checks
    (ROS_PYTHON_CHECK_FIELDS unset), so only its own range checks stand between a value and a wrap."""
    env = dict(os.environ, PYTHONUNBUFFERED="1")
    if not check_fields:
        env.pop("ROS_PYTHON_CHECK_FIELDS", None)
    return subprocess.Popen([executable("rhomorph_planner", "reconfigure"), *args],
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, env=env,
                            start_new_session=start_new_session)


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
    # values that a message field would wrap (uint8 257 -> P1, uint16 65538 -> M2) or a type
    # that is not an int: refused by the client before anything is sent, naming entry and field
    # (issue 17.2: the first two dry-ran as SUCCESS, and without --dry-run moved the fleet)
    for connect, words in (("[2, 257, 3, 0]", ["pairs[0].connect[1] (edge_a)", "257", "0..3"]),
                           ("[65538, 1, 3, 0]", ["pairs[0].connect[0] (module_a)", "65538"]),
                           ("[2, 1.0, 3, 0]", ["pairs[0].connect[1] (edge_a)", "not an integer"]),
                           ("[2, true, 3, 0]", ["pairs[0].connect[1] (edge_a)", "not an integer"]),
                           ("[2, 1, 3, -1]", ["pairs[0].connect[3] (edge_b)", "-1"])):
        wrapped = tmp_path / "wrapped.yaml"
        wrapped.write_text(f"pairs:\n  - {{connect: {connect}, disconnect: [1, 2, 3, 3]}}\n")
        for extra in (["--dry-run"], []):
            # the client's own checks, not rosidl's (which the workspace's setup turns on)
            proc = _client([str(wrapped), *extra], check_fields=False)
            out, _ = proc.communicate(timeout=60)
            assert proc.returncode == 1, (connect, out)  # ERROR_INVALID_GOAL
            for w in words:
                assert w in out, (connect, w, out)
    proc = _client([str(pairs), "--max-speed", "nan"])
    out, _ = proc.communicate(timeout=60)
    assert proc.returncode == 1 and "max_speed" in out, out
    settle(0.5)
    assert probe.commands() == before
    slow = tmp_path / "slow.yaml"
    slow.write_text("pairs:\n  - {connect: [2, 1, 3, 0], disconnect: [1, 2, 3, 3]}\n"
                    "max_speed: 0.15\n")
    servo_before = len(probe.servo)
    proc = _client([str(slow)], start_new_session=True)
    wait_for(lambda: len(probe.servo) >= servo_before + 3, 30.0, what="the morph to start")
    t_morph = time.monotonic()  # the goal was sent before this
    wait_for(lambda: probe.theta[2] > math.radians(104.0), 30.0, what="the slow morph past 104°")
    t_int = time.monotonic()
    os.killpg(proc.pid, signal.SIGINT)
    out, _ = proc.communicate(timeout=60)
    assert proc.returncode == 10, out  # ERROR_CANCELED
    assert "canceling" in out and "CANCELED" in out
    # the wall time counts from when the goal was sent, not from the Ctrl-C (issue 17.7)
    wall = float(out.split("wall time: ")[1].split(" s")[0])
    assert wall >= t_int - t_morph > 1.0, (wall, t_int - t_morph, out)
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
        # every node of the graph under /rhomorph (issue 14.7)
        graph_nodes = {("fake_hardware", "/rhomorph"), ("fleet", "/rhomorph"), ("kinematics", "/rhomorph"),
                       ("planner", "/rhomorph")}
        wait_for(lambda: graph_nodes <= set(ros_node.node.get_node_names_and_namespaces()), 20.0,
                 what=f"the nodes {sorted(graph_nodes)}")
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


BAD_FLEETS = {
    # name: (fleet file text, words of the one-line message)
    "duplicate_id": ("modules: [{id: 1, cell: [0, 0]}, {id: 1, cell: [1, 0]}]\nconnections: lattice\n",
                     ["modules[1]", "module id 1 appears twice"]),
    "two_in_a_cell": ("modules: [{id: 1, cell: [0, 0]}, {id: 2, cell: [0, 0]}]\nconnections: lattice\n",
                      ["both occupy cell [0, 0]"]),
    "theta_30": ("modules: [{id: 1, cell: [0, 0], theta_deg: 30}, {id: 2, cell: [1, 0]}]\n"
                 "connections: lattice\n", ["module 1", "30.000°", "outside"]),
    "missing_id": ("modules: [{cell: [0, 0]}, {id: 2, cell: [1, 0]}]\nconnections: lattice\n",
                   ["modules[0]", "'id'"]),
    "module_id_0": ("modules: [{id: 0, cell: [0, 0]}, {id: 2, cell: [1, 0]}]\nconnections: lattice\n",
                    ["modules[0].id", "0 is not a module id 1..65534", "gateway"]),
    "yaml_syntax": ("modules: [{id: 1, cell: [0, 0]\n", ["not valid YAML"]),
    "no_gateway": ("modules: [{id: 1, cell: [0, 0]}, {id: 2, cell: [1, 0]}]\nconnections: lattice\n"
                   "gateways: [{name: gw0, port: /dev/null, modules: [1]}]\n",
                   ["modules [2] are not served by any gateway"]),
}


def test_bringup_refuses_a_bad_fleet_file_up_front_with_the_nodes_message(tmp_path: Path) -> None:
    """Issue 17.3: for every bad fleet file bringup printed only 'process exited: fake_hardware
    (code 1); logs in ...'. It validates the file once, before starting anything, with the
    nodes' one-line message (file, entry, field)."""
    for name, (text, words) in BAD_FLEETS.items():
        if "gateways" not in text and "YAML" not in words[0]:
            text += "gateways: [{name: gw0, port: /dev/null, modules: [1, 2]}]\n"
        bad = tmp_path / f"{name}.yaml"
        bad.write_text(text)
        work = tmp_path / f"work_{name}"
        proc = subprocess.run([executable("rhomorph_bringup", "bringup"), "--fleet", str(bad),
                               "--workdir", str(work)], capture_output=True, text=True,
                              timeout=120, env=dict(os.environ, PYTHONUNBUFFERED="1"))
        assert proc.returncode == 2, (name, proc.stdout, proc.stderr)
        err = proc.stderr.strip().splitlines()
        assert len(err) == 1 and err[0].startswith("bringup: ") and str(bad) in err[0], (name, err)
        for w in words:
            assert w in err[0], (name, w, err)
        assert not list(work.glob("*.log")) if work.exists() else True  # nothing started


def test_bringup_prints_the_last_error_line_of_a_child_that_died(tmp_path: Path) -> None:
    """A valid fleet file, but the planner refuses the state file of another fleet: bringup
    names the child and prints its last error line, not only its exit code."""
    state = tmp_path / "state.yaml"
    state.write_text((CONFIG_DIR / "mu_seven.yaml").read_text())  # another fleet's state
    proc = subprocess.run([executable("rhomorph_bringup", "bringup"), "--fleet", str(FLEET),
                           "--workdir", str(tmp_path / "work"), "--state-file", str(state)],
                          capture_output=True, text=True, timeout=180,
                          env=dict(os.environ, PYTHONUNBUFFERED="1"))
    assert proc.returncode == 1, (proc.stdout, proc.stderr)
    lines = [ln for ln in proc.stderr.splitlines() if ln.startswith("planner: ")]
    assert lines and "another fleet's state" in lines[0] and "FATAL" in lines[0], proc.stderr
