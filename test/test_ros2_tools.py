"""The lab path through the real upstream tools: `ros2 launch/action/run/topic/param/interface`.

One `ros2 launch rhomorph_bringup fake_fleet.launch.py` of the 3-module fleet is shared by
the tests of this file that do not disturb each other (read-only tools, dry runs, rejected
goals, fault parameters set and reset), in file order; the real goal that moves the fleet
comes last, then the Ctrl-C of the launch. Multi-process, real DDS on the session's private
domain, the drivers on the fake hardware through their serial code path (pty).
"""
from __future__ import annotations

import math
import os
import re
import shutil
import signal
import statistics
import subprocess
import sys
import time
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import pytest
import yaml

from ros2_cli import (Launch, interesting_frames, assert_clean_stop, launch_ports_file, launch_until_up,
                      native_stacks, node_names, retry_ros2, ros2)
from ros_testing import WORKSPACE, RosTestNode, wait_for
from test_e2e_support import CONFIG_DIR, Probe, cells, connections

THREE = CONFIG_DIR / "three_module.yaml"
ACTION = "rhomorph_msgs/action/Reconfigure"
# The paper's 3-module morphpivoting (three_module_pairs.yaml) as a goal in YAML.
PAPER_A = ("pairs: [{connect: {module_a: 2, edge_a: 1, module_b: 3, edge_b: 0}, "
           "disconnect: {module_a: 1, edge_a: 2, module_b: 3, edge_b: 3}}]")
A_FINAL = {(1, 1, 2, 2), (2, 1, 3, 0)}
A_CELLS = {1: ((0, 0), 0), 2: ((1, 0), 1), 3: ((1, 1), 0)}
# (the planner's and kinematics' names move under /rhomorph with h15's redesign: either)
NODES_3 = ["/rhomorph/fake_hardware", "/rhomorph/fleet", "/rhomorph/module_1/driver",
           "/rhomorph/module_2/driver", "/rhomorph/module_3/driver",
           r"/(rhomorph/|rhomorph_)planner", r"/(rhomorph/)?kinematics"]


@dataclass
class Graph:
    launch: Launch
    workdir: Path
    state: Path


@pytest.fixture(scope="module")
def graph3(ros2_tools: Any, tmp_path_factory: pytest.TempPathFactory) -> Iterator[Graph]:
    d = tmp_path_factory.mktemp("launch3")
    state = d / "state.yaml"
    launch = launch_until_up(d, "fake_fleet.launch.py", {
        "fleet_file": THREE, "state_file": state,  # its ports file: the launch's own (bug 14.2)
        "servo_speed_counts_s": "13500.0"})
    try:
        yield Graph(launch, d, state)
    finally:
        launch.kill()


@pytest.fixture(scope="module")
def probe3(graph3: Graph) -> Iterator[Probe]:
    """A DDS probe of the launched graph (commands, ground truth, configuration)."""
    node = RosTestNode("ros2_tools_probe")
    try:
        probe = Probe(node, [1, 2, 3])
        probe.wait_server()
        yield probe
    finally:
        node.close()


def send_goal(goal_yaml: str, timeout: float = 120.0,
              env: dict[str, str] | None = None) -> tuple[str, dict[str, Any], str]:
    """`ros2 action send_goal --feedback`: (final status, the result's top-level fields, output)."""
    out = ros2(["action", "send_goal", "--feedback", "/rhomorph/reconfigure", ACTION, goal_yaml],
               timeout=timeout, env=env).stdout
    status = re.search(r"Goal finished with status: (\w+)", out)
    assert status, out[-3000:]
    fields: dict[str, Any] = {}
    for key in ("success", "error_code", "error_msg", "steps_executed", "steps_total"):
        m = re.search(rf"^\s*{key}: (.*)$", out.split("Result:", 1)[1], re.M)
        assert m, (key, out[-3000:])
        fields[key] = yaml.safe_load(m.group(1))
    return status.group(1), fields, out


# ------------------------------------------------------------ no graph needed
def test_interface_show_reconfigure(ros2_tools: Any) -> None:
    """`ros2 interface show` lists every line of our .action, in order, with the nested types
    expanded (so launch, the CLI and our rosidl build agree on the interface)."""
    out = ros2(["interface", "show", ACTION]).stdout
    src = (WORKSPACE / "src" / "rhomorph_msgs" / "action" / "Reconfigure.action").read_text()

    def norm(lines: list[str]) -> list[str]:
        return [" ".join(ln.split("#", 1)[0].split()) for ln in lines if ln.split("#", 1)[0].strip()]
    want = norm(src.splitlines())
    top = norm([ln for ln in out.splitlines() if not ln.startswith(("\t", " "))])
    assert top == want
    assert "uint16 ERROR_STATE_MISMATCH=20" in top
    # nested: a pair's connection and the target shape's fields are shown indented
    assert re.search(r"^\tConnection connect", out, re.M), out
    assert re.search(r"^\t\tuint16 module_a", out, re.M), out
    assert re.search(r"^\tint32\[\] cells_x", out, re.M), out
    bad = ros2(["interface", "show", "rhomorph_msgs/action/NoSuchAction"], check=False)
    assert bad.returncode != 0


def test_a_node_that_hangs_after_sigint_gets_its_native_stacks_taken(tmp_path: Path) -> None:
    """The diagnosis of a node that ignores Ctrl-C (fake_hardware once hung in rclpy's
    Publisher.destroy, in C, where its own faulthandler dump ends): the nodes launch reports
    started and not ended, and their native stacks (gdb, where installed)."""
    log = tmp_path / "l.log"
    hung = subprocess.Popen([sys.executable, "-c", "import signal, time; signal.signal(signal.SIGINT, "
                             "signal.SIG_IGN); print('up', flush=True); time.sleep(60)"],
                            stdout=subprocess.PIPE, text=True)
    try:
        assert hung.stdout is not None and hung.stdout.readline() == "up\n"
        log.write_text(f"[INFO] [fake_hardware-1]: process started with pid [{hung.pid}]\n"
                       "[INFO] [fleet-2]: process started with pid [1]\n"
                       "[INFO] [fleet-2]: process has finished cleanly [pid 1]\n")
        launch = Launch.__new__(Launch)
        launch.log_path = log
        assert launch.running_nodes() == {"fake_hardware-1": hung.pid}
        hung.send_signal(signal.SIGINT)
        stacks = native_stacks(launch.running_nodes())
        if shutil.which("gdb") is None:
            assert stacks == ""
        else:
            assert f"native stacks of fake_hardware-1 (pid {hung.pid})" in stacks, stacks[-2000:]
            assert "nanosleep" in interesting_frames(stacks), stacks[-3000:]  # the main thread's time.sleep
    finally:
        hung.kill()
        hung.wait()


# ------------------------------------------------------------ the launched 3-module graph
def test_launch_three_modules_all_nodes_up(graph3: Graph) -> None:
    node_names(60.0, NODES_3)
    # every module's driver reached its gateway through the ports file of this launch
    graph3.launch.wait_log(r"gateway gw0: connected", 10.0)
    want = ("/rhomorph/module_3/telemetry", "/rhomorph/module_1/joint_states", "/rhomorph/configuration",
            "/rhomorph/ground_truth")
    topics = retry_ros2(["topic", "list"], want)  # one call once discovery reached them all
    assert set(want) <= set(topics.split()), topics


def test_topic_echo_once_joint_states_and_telemetry(graph3: Graph, probe3: Probe) -> None:
    """`ros2 topic echo --once` of one module's θ and telemetry: what the fake module measures.
    (The two CLIs run at once: each waits mostly for discovery.)"""
    echo = {topic: _cli(["topic", "echo", "--once", "--no-daemon", f"/rhomorph/module_2/{topic}", kind])
            for topic, kind in (("joint_states", "sensor_msgs/msg/JointState"),
                                ("telemetry", "rhomorph_msgs/msg/ModuleTelemetry"))}
    out = {topic: _finish(p, 60.0) for topic, p in echo.items()}
    js = yaml.safe_load(out["joint_states"].split("---")[0])
    assert js["name"] == ["module_2_theta"] and js["header"]["frame_id"] == "module_2", js
    assert abs(js["position"][0] - math.pi / 2) < math.radians(2.0), js
    tm = yaml.safe_load(out["telemetry"].split("---")[0])
    assert tm["module_id"] == 2 and abs(tm["theta"] - js["position"][0]) < math.radians(2.0), tm
    assert tm["magnets"] == [1, 1, 1, 1] and 11.0 < tm["battery_voltage"] < 13.0, tm
    assert tm["link"]["acked"] > 0 and tm["fault_flags"] == 0, tm


def _cli(args: list[str]) -> subprocess.Popen[str]:
    """`ros2 <args>` in the background (its own session), output on a pipe."""
    return subprocess.Popen(["ros2", *args], stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                            start_new_session=True, env=dict(os.environ, PYTHONUNBUFFERED="1"))


def _finish(p: subprocess.Popen[str], timeout: float) -> str:
    """The output of a background CLI, which must exit 0 within `timeout` s."""
    try:
        out, _ = p.communicate(timeout=timeout)
    except subprocess.TimeoutExpired:
        os.killpg(p.pid, signal.SIGKILL)
        out, _ = p.communicate()
        raise AssertionError(f"`{' '.join(map(str, p.args))}` did not finish in {timeout:.0f} s:\n{out[-3000:]}") from None
    assert p.returncode == 0, f"`{' '.join(map(str, p.args))}` exited {p.returncode}:\n{out[-3000:]}"
    return out


def _hz(topic: str) -> subprocess.Popen[str]:
    return _cli(["topic", "hz", "--window", "20", topic])


def test_topic_hz_joint_states_and_telemetry(graph3: Graph) -> None:
    """`ros2 topic hz` on θ and telemetry: both at the fake modules' poll rate (50 Hz: 20 ms)."""
    procs = {t: _hz(f"/rhomorph/module_1/{t}") for t in ("joint_states", "telemetry")}
    rates: dict[str, list[float]] = {t: [] for t in procs}
    try:
        for t, p in procs.items():
            assert p.stdout is not None
            deadline = time.monotonic() + 60.0
            while len(rates[t]) < 3 and time.monotonic() < deadline:
                line = p.stdout.readline()
                if not line:
                    break
                m = re.match(r"average rate: ([0-9.]+)", line)
                if m:
                    rates[t].append(float(m.group(1)))
    finally:
        for p in procs.values():
            os.killpg(p.pid, signal.SIGINT)
            p.communicate(timeout=30)
    for t, r in rates.items():
        assert len(r) == 3, (t, r)
        # 50 Hz nominal; loose bounds: a loaded machine delays, it does not invent messages
        assert 15.0 < statistics.median(r) < 65.0, (t, r)


def test_param_set_fault_parameters(graph3: Graph, probe3: Probe) -> None:
    """`ros2 param set` of the fake hardware's fault parameters: accepted in range, refused out of
    range, and the radio loss it sets is seen by the link (retries), then reset."""
    from rhomorph_msgs.msg import ModuleTelemetry

    node = "/rhomorph/fake_hardware"
    retries: dict[int, int] = {}
    # Not destroyed afterwards: destroying an entity of the probe's node while its executor
    # spins killed the spin thread now and then (rclpy 7.1: InvalidHandle while the executor
    # added the subscription's event handlers to its wait set), and every later test of the
    # module then saw a probe frozen in time. It lives as long as the probe.
    probe3.ros.node.create_subscription(
        ModuleTelemetry, "/rhomorph/module_1/telemetry",
        lambda m: retries.__setitem__(0, m.link.retries + m.link.lost), 10)
    try:
        wait_for(lambda: 0 in retries, 20.0, what="module 1 telemetry")
        base = retries[0]
        out = retry_ros2(["param", "set", node, "loss_rate", "0.3"], "Set parameter successful")
        assert "Set parameter successful" in out
        wait_for(lambda: retries[0] >= base + 5, 30.0, what="link retries under 30 % radio loss")
        refused = retry_ros2(["param", "set", node, "loss_rate", "1.5"], "parameter ")
        assert "Setting parameter failed" in refused, refused
    finally:
        ros2(["param", "set", node, "loss_rate", "0.0"], check=False)
    assert "Double value is: 0.0" in retry_ros2(["param", "get", node, "loss_rate"],
                                                "Double value is")


def test_send_goal_dry_run_with_feedback(graph3: Graph, probe3: Probe) -> None:
    before = probe3.commands()
    status, res, out = send_goal("{" + PAPER_A + ", dry_run: true}")
    assert status == "SUCCEEDED", out
    assert res["success"] is True and res["error_code"] == 0, res
    assert res["steps_total"] == 1 and res["steps_executed"] == 0, res
    assert "nothing moved" in res["error_msg"]
    assert "Feedback:" in out, out  # --feedback printed the planner's feedback
    assert probe3.commands() == before  # a dry run commands nothing


@pytest.mark.parametrize("goal, code, words", [
    # module 9 is not in the fleet: ERROR_UNKNOWN_MODULE
    ("{pairs: [{connect: {module_a: 9, edge_a: 1, module_b: 3, edge_b: 0}, "
     "disconnect: {module_a: 1, edge_a: 2, module_b: 3, edge_b: 3}}]}", 2, "9"),
    # the disconnect names a connection that is not latched: ERROR_UNKNOWN_EDGE
    ("{pairs: [{connect: {module_a: 2, edge_a: 1, module_b: 3, edge_b: 0}, "
     "disconnect: {module_a: 1, edge_a: 0, module_b: 3, edge_b: 2}}]}", 3, "is not a latched connection"),
    # M1 P0 and M3 P2 cannot meet by folding: ERROR_UNREACHABLE
    ("{pairs: [{connect: {module_a: 1, edge_a: 0, module_b: 3, edge_b: 2}, "
     "disconnect: {module_a: 1, edge_a: 2, module_b: 3, edge_b: 3}}]}", 4, "cannot bring M1 P0"),
    # neither pairs nor a target shape: ERROR_INVALID_GOAL
    ("{}", 1, ""),
], ids=["unknown-module", "not-latched", "unreachable", "empty"])
def test_send_goal_rejected_with_code(graph3: Graph, probe3: Probe, goal: str, code: int,
                                      words: str) -> None:
    before = probe3.commands()
    status, res, out = send_goal(goal)
    assert status == "ABORTED", out
    assert res["success"] is False and res["error_code"] == code, res
    assert words in str(res["error_msg"]), res
    assert probe3.commands() == before  # rejected before anything moved


@pytest.mark.parametrize("connect, words", [
    ("{module_a: 2, edge_a: 257, module_b: 3, edge_b: 0}", "'edge_a' field must be an unsigned integer in [0, 255]"),
    ("{module_a: 65538, edge_a: 1, module_b: 3, edge_b: 0}",
     "'module_a' field must be an unsigned integer in [0, 65535]"),
], ids=["edge-257", "module-65538"])
def test_send_goal_with_a_value_that_would_wrap_is_refused(graph3: Graph, probe3: Probe, connect: str,
                                                           words: str) -> None:
    """Issue 17 (rest): rosidl's Python messages range-check fields only with
    ROS_PYTHON_CHECK_FIELDS=1; without it `ros2 action send_goal` serialised edge 257 as P1 and
    module 65538 as M2, a valid pair here (PAPER_A's): the fleet moved. Sourcing the workspace
    sets the variable (rhomorph_msgs' environment hook), so the tool refuses the goal before it
    reaches the planner: a clear error, non-zero exit, zero commands."""
    assert os.environ.get("ROS_PYTHON_CHECK_FIELDS") == "1", "the workspace's setup did not set it"
    before = probe3.commands()
    goal = "{pairs: [{connect: " + connect + ", disconnect: {module_a: 1, edge_a: 2, module_b: 3, edge_b: 3}}]}"
    out = ros2(["action", "send_goal", "/rhomorph/reconfigure", ACTION, goal], check=False)
    assert out.returncode != 0, out.stdout
    assert "Failed to populate message fields" in out.stdout and words in out.stdout, out.stdout
    assert "Goal accepted" not in out.stdout and "Sending goal" not in out.stdout, out.stdout
    time.sleep(1.0)                                   # a command would have been on its way
    assert probe3.commands() == before
    # what the variable prevents: without it the same value wraps into a valid pair (dry run only)
    status, res, wrapped = send_goal(goal[:-1] + ", dry_run: true}", env={"ROS_PYTHON_CHECK_FIELDS": ""})
    assert status == "SUCCEEDED" and res["success"] is True and res["steps_total"] == 1, wrapped
    assert probe3.commands() == before


def test_ros2_run_reconfigure_dry_run(graph3: Graph, probe3: Probe) -> None:
    """`ros2 run rhomorph_planner reconfigure` (our client) against the launched graph."""
    before = probe3.commands()
    p = ros2(["run", "rhomorph_planner", "reconfigure", str(CONFIG_DIR / "three_module_pairs.yaml"),
              "--dry-run"], timeout=120.0)
    assert "feasible" in p.stdout, p.stdout
    assert probe3.commands() == before


def test_send_goal_paper_a_succeeds_on_the_hardware(graph3: Graph, probe3: Probe) -> None:
    """A real goal: the fleet moves; the result and the simulator's own latches and camera agree."""
    from test_e2e_reconfigure import assert_camera_sees

    status, res, out = send_goal("{" + PAPER_A + "}", timeout=180.0)
    assert status == "SUCCEEDED", out
    assert res["success"] is True and res["steps_executed"] == 1, res
    wait_for(lambda: probe3.latches == A_FINAL, 15.0, what="the ground-truth latches of (a)")
    assert_camera_sees(probe3, A_CELLS, A_FINAL)
    wait_for(lambda: connections(probe3.configuration) == A_FINAL, 10.0, what="/rhomorph/configuration")
    assert cells(probe3.configuration) == A_CELLS
    assert sorted(tuple(c) for c in yaml.safe_load(graph3.state.read_text())["connections"]) \
        == sorted(A_FINAL)
    # /tf from the kinematics node, read back with the CLI: M3's frame where the camera sees it
    tf = yaml.safe_load(ros2(["topic", "echo", "--once", "--no-daemon", "/tf", "tf2_msgs/msg/TFMessage"],
                             timeout=60.0).stdout.split("---")[0])
    frames = {t["child_frame_id"]: t for t in tf["transforms"]}
    assert {f"module_{m}" for m in (1, 2, 3)} <= set(frames) and "module_3/P0" in frames, sorted(frames)
    assert frames["module_3"]["header"]["frame_id"] == "rhomorph_base"
    cam = probe3.ground_truth[-1].poses[2].position
    m3 = frames["module_3"]["transform"]["translation"]
    assert math.hypot(m3["x"] - cam.x, m3["y"] - cam.y) < 0.005, (m3, cam)


def test_launch_stops_on_sigint(graph3: Graph) -> None:
    """Ctrl-C as a terminal delivers it (SIGINT to the whole group: every node gets it from the
    terminal and again from launch) after all the tools above: exit 0, every node finished
    cleanly (bugs 14.1 and 14.6; one of the Ctrl-C trials of test_ros2_launch.py's count), and
    the launch's own ports directory is gone (bug 14.2)."""
    ports = launch_ports_file(graph3.launch.text())
    assert_clean_stop(graph3.launch, whole_group=True, nodes=4)
    assert not ports.parent.exists(), ports
