"""`ros2 launch` of the whole graph: the 7-module fleet driven by `ros2 run … reconfigure`, the
real-hardware launch (fleet.launch.py) against a fake hardware on TCP with latches confirmed
from FK, and Ctrl-C of `ros2 launch` as a terminal delivers it and to the launch alone.

Real processes, real DDS on the session's private domain, the drivers' serial code path.
"""
from __future__ import annotations

import json
import re
from pathlib import Path
from typing import Any

import pytest
import yaml

from ros2_cli import launch_until_up, node_names, ros2, unclean_stop_lines
from ros_testing import ProcessGroup, RosTestNode, executable, wait_for
from test_e2e_support import CONFIG_DIR, SERVO_SPEED, Probe, cells, connections
from test_ros2_tools import A_CELLS, A_FINAL, PAPER_A, send_goal

B_FINAL = {(1, 1, 2, 3), (2, 1, 3, 3), (3, 0, 5, 2), (3, 1, 4, 3), (4, 0, 7, 1), (5, 1, 7, 2),
           (6, 1, 7, 3)}
B_CELLS = {1: ((0, 2), 0), 2: ((1, 2), 0), 3: ((2, 2), 0), 4: ((3, 2), 0), 5: ((2, 1), 0),
           6: ((3, 0), 1), 7: ((3, 1), 1)}
PLANNER = r"/(rhomorph/|rhomorph_)planner"
KINEMATICS = r"/(rhomorph/)?kinematics"


def assert_stopped(launch: Any) -> None:
    """The launch and every node it started are gone within the SIGINT deadline (how cleanly:
    test_sigint_stops_the_launch_cleanly_in_repeated_trials)."""
    launch.interrupt(whole_group=False)
    text = launch.text()
    assert len(re.findall(r"process started with pid", text)) == len(
        re.findall(r"process has (finished cleanly|died)", text)), text[-4000:]
    # bug 14.6: the stop is not a lost link, and nothing logs through a dead rosout
    stop = text[text.index("sending signal 'SIGINT'"):] if "sending signal 'SIGINT'" in text else text
    assert "link lost" not in stop and "Failed to publish log message to rosout" not in stop, stop[-4000:]


def launch_ports_file(text: str) -> Path:
    """The ports file the launch gave its fleet (the fleet logs it), in a directory of its own."""
    m = re.search(r"gateway ports from (\S+)", text)
    assert m, text[-3000:]
    path = Path(m.group(1))
    assert path.parent.name.startswith("rhomorph_launch_") and "rhomorph_fake_ports" not in str(path), path
    return path


def assert_clean_stop(rc: int, text: str, nodes: int) -> None:
    """Exit 0, no traceback / "process has died", every node finished cleanly."""
    assert rc == 0, text[-4000:]
    assert unclean_stop_lines(text) == [], "\n".join(unclean_stop_lines(text)) + text[-3000:]
    assert len(re.findall(r"process has finished cleanly", text)) == nodes, text[-4000:]


def test_launch_seven_modules_mu_to_f_with_ros2_run(ros2_tools: Any, tmp_path: Path,
                                                    ros_node: RosTestNode) -> None:
    """The demo's μ → F through the lab's commands: `ros2 launch` of the 7-module fleet, every
    node up, `ros2 run rhomorph_planner reconfigure` of the pairs file, then the simulator's
    latches and camera against the F; Ctrl-C to the launch process stops it cleanly."""
    from test_e2e_reconfigure import assert_camera_sees

    launch = launch_until_up(tmp_path, "fake_fleet.launch.py", {
        "fleet_file": CONFIG_DIR / "mu_seven.yaml", "state_file": tmp_path / "state.yaml",
        "ports_file": tmp_path / "ports.json", "servo_speed_counts_s": f"{SERVO_SPEED}"})
    try:
        node_names(60.0, ["/rhomorph/fake_hardware", "/rhomorph/fleet", PLANNER, KINEMATICS]
                   + [f"/rhomorph/module_{m}/driver" for m in range(1, 8)])
        probe = Probe(ros_node, range(1, 8))
        probe.wait_server()
        wait_for(lambda: len(probe.theta) == 7, 30.0, what="θ of every module")
        run = ros2(["run", "rhomorph_planner", "reconfigure", str(CONFIG_DIR / "mu_to_f_pairs.yaml")],
                   timeout=240.0)
        assert "success" in run.stdout.lower() or "done" in run.stdout.lower(), run.stdout
        wait_for(lambda: probe.latches == B_FINAL, 15.0, what="the ground-truth latches of the F")
        assert_camera_sees(probe, B_CELLS, B_FINAL)
        wait_for(lambda: connections(probe.configuration) == B_FINAL, 10.0, what="/rhomorph/configuration")
        assert cells(probe.configuration) == B_CELLS
        assert_stopped(launch)
    finally:
        launch.kill()


def test_fleet_launch_on_tcp_hardware_confirms_latches_from_fk(
        ros2_tools: Any, tmp_path: Path, processes: ProcessGroup, ros_node: RosTestNode) -> None:
    """fleet.launch.py (the real-hardware launch: no fake hardware in it, latch_source fk) against
    a fake hardware serving its gateway on TCP, named in the fleet file as a lab names its port."""
    ports = tmp_path / "ports.json"
    processes.start("fake_hardware", [executable("rhomorph_driver", "fake_hardware"), "--ros-args",
                                      "-p", f"fleet_file:={CONFIG_DIR / 'three_module.yaml'}",
                                      "-p", "transport:=tcp", "-p", f"ports_file:={ports}",
                                      "-p", f"servo_speed_counts_s:={SERVO_SPEED}"])
    wait_for(ports.exists, 30.0, what="the fake hardware's ports file")
    url = json.loads(ports.read_text())["gw0"]
    assert url.startswith("socket://127.0.0.1:"), url
    fleet = yaml.safe_load((CONFIG_DIR / "three_module.yaml").read_text())
    fleet["gateways"][0]["port"] = url
    fleet_file = tmp_path / "lab_fleet.yaml"
    fleet_file.write_text(yaml.safe_dump(fleet, sort_keys=False))
    launch = launch_until_up(tmp_path, "fleet.launch.py", {
        "fleet_file": fleet_file, "state_file": tmp_path / "state.yaml"})
    try:
        launch.wait_log(re.escape(f"connected on {url}"), 30.0)
        assert "fake_hardware" not in re.findall(r"\[INFO\] \[(\w+)-\d+\]: process started", launch.text())
        probe = Probe(ros_node, [1, 2, 3])
        probe.wait_server()
        wait_for(lambda: len(probe.theta) == 3, 30.0, what="θ of every module")
        status, res, out = send_goal("{" + PAPER_A + "}", timeout=180.0)
        assert status == "SUCCEEDED", out
        assert res["success"] is True and res["steps_executed"] == 1, res
        # what the planner confirmed from FK of the measured θ is what the simulated magnets did
        wait_for(lambda: probe.latches == A_FINAL, 15.0, what="the ground-truth latches of (a)")
        wait_for(lambda: connections(probe.configuration) == A_FINAL, 10.0, what="/rhomorph/configuration")
        assert cells(probe.configuration) == A_CELLS
        assert_stopped(launch)
    finally:
        launch.kill()


# Bug 14.1 is h15's (the redesign's shutdown pattern): on a terminal's Ctrl-C every node gets
# SIGINT twice (terminal + launch), raises KeyboardInterrupt in its cleanup and exits -2; on a
# loaded machine a node can also miss launch's SIGINT grace period and die by SIGTERM. Until
# that lands these trials are expected to fail (not strict: on a quiet machine the launch-only
# stop is often clean already); the marker goes with the fix.
@pytest.mark.parametrize("whole_group", [True, False], ids=["terminal-ctrl-c", "sigint-to-launch"])
def test_sigint_stops_the_launch_cleanly_in_repeated_trials(ros2_tools: Any, tmp_path: Path,
                                                            whole_group: bool) -> None:
    """Ctrl-C in a terminal reaches the whole process group (every node gets SIGINT from the
    terminal and again from launch); `kill -INT <launch>` reaches launch alone, which forwards it.
    Either way: exit 0, no traceback, no "process has died", every node finished cleanly.

    Bug 14.2: no ports_file is given, as a user runs it: every launch writes its own (never a
    shared default), and removes it at shutdown."""
    seen: set[Path] = set()
    for trial in range(3):
        launch = launch_until_up(tmp_path, "fake_fleet.launch.py", {
            "fleet_file": CONFIG_DIR / "three_module.yaml", "state_file": tmp_path / f"state{trial}.yaml",
            "servo_speed_counts_s": f"{SERVO_SPEED}"}, name=f"launch{trial}")
        try:
            launch.wait_log(r"hearing every module.s telemetry", 30.0)  # the graph is up and heard
            ports = launch_ports_file(launch.text())
            assert ports.exists() and ports not in seen, (ports, seen)
            seen.add(ports)
            rc = launch.interrupt(whole_group=whole_group)
        finally:
            launch.kill()
        assert_clean_stop(rc, launch.text(), 4)
        assert not ports.parent.exists(), f"{ports.parent} left behind by the launch"
