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

from ros2_cli import assert_clean_stop, launch_ports_file, launch_until_up, node_names, ros2
from ros_testing import ProcessGroup, RosTestNode, executable, wait_for
from test_e2e_support import CONFIG_DIR, SERVO_SPEED, Probe, cells, connections
from test_ros2_tools import A_CELLS, A_FINAL, PAPER_A, send_goal

B_FINAL = {(1, 1, 2, 3), (2, 1, 3, 3), (3, 0, 5, 2), (3, 1, 4, 3), (4, 0, 7, 1), (5, 1, 7, 2),
           (6, 1, 7, 3)}
B_CELLS = {1: ((0, 2), 0), 2: ((1, 2), 0), 3: ((2, 2), 0), 4: ((3, 2), 0), 5: ((2, 1), 0),
           6: ((3, 0), 1), 7: ((3, 1), 1)}
PLANNER = r"/(rhomorph/|rhomorph_)planner"
KINEMATICS = r"/(rhomorph/)?kinematics"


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
        assert_clean_stop(launch, whole_group=False, nodes=4)  # a Ctrl-C trial of the 7-module graph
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
        assert_clean_stop(launch, whole_group=False, nodes=3)  # a Ctrl-C trial of the real-hardware graph
    finally:
        launch.kill()


# Bug 14.1: on a terminal's Ctrl-C every node got SIGINT twice (terminal + launch), raised
# KeyboardInterrupt in its cleanup and exited -2; on a loaded machine a node could also miss
# launch's SIGINT grace period and die by SIGTERM. Fixed by one shutdown pattern
# (rhomorph_common.shutdown); the trials keep it fixed.
#
# The trials: every launch of the tool tests ends with the same check (assert_clean_stop), so
# besides the one dedicated launch per way below, Ctrl-C to the whole group also ends the shared
# 3-module graph of test_ros2_tools (2 trials in all), and SIGINT to launch alone also ends the
# 7-module and the real-hardware launches above (3 trials, three different graphs). There were
# three dedicated launches per way (6 of the 9 launches of these files). Why one is enough:
# with the pre-fix signal handling put back (rhomorph_common.shutdown's handlers not
# installed), the group trial failed on its first launch in 2 runs of 2, every node exiting -2:
# the double SIGINT reaches every node in every group trial, so each trial reproduces the bug.
# SIGINT to launch alone passed both of its trials on the pre-fix code at load 9: that way
# never was the deterministic one, and its trials are a robustness check, now on three graphs.
@pytest.mark.parametrize("whole_group", [True, False], ids=["terminal-ctrl-c", "sigint-to-launch"])
def test_sigint_stops_the_launch_cleanly(ros2_tools: Any, tmp_path: Path, whole_group: bool) -> None:
    """Ctrl-C in a terminal reaches the whole process group (every node gets SIGINT from the
    terminal and again from launch); `kill -INT <launch>` reaches launch alone, which forwards it.
    Either way: exit 0, no traceback, no "process has died", every node finished cleanly.

    Bug 14.2: no ports_file is given, as a user runs it: the launch writes its own (in a
    directory of its own, never a shared default) and removes it at shutdown."""
    launch = launch_until_up(tmp_path, "fake_fleet.launch.py", {
        "fleet_file": CONFIG_DIR / "three_module.yaml", "state_file": tmp_path / "state.yaml",
        "servo_speed_counts_s": f"{SERVO_SPEED}"})
    try:
        launch.wait_log(r"hearing every module.s telemetry", 30.0)  # the graph is up and heard
        ports = launch_ports_file(launch.text())
        assert ports.exists(), ports
        assert_clean_stop(launch, whole_group=whole_group, nodes=4)
        # before kill(), which would remove it for a killed launch
        assert not ports.parent.exists(), f"{ports.parent} left behind by the launch"
    finally:
        launch.kill()
