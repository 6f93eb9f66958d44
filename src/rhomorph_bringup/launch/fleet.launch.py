"""The fleet graph (full Jazzy install), real or fake hardware chosen by one argument:

    ros2 launch rhomorph_bringup fleet.launch.py fleet_file:=/path/fleet.yaml      # real gateways
    ros2 launch rhomorph_bringup fleet.launch.py use_fake_hardware:=true           # fake hardware

The nodes, their order and their parameters are rhomorph_bringup.graph's (the `bringup`
supervisor and the tests start the same graph): with use_fake_hardware, fake_hardware starts
first and the planner also confirms latches from the simulator's ground truth; on a real
fleet the drivers open the fleet file's gateways and the planner confirms latches from FK
of the measured θ.
"""
import os

from ament_index_python.packages import get_package_share_directory
from launch import LaunchContext, LaunchDescription
from launch.actions import DeclareLaunchArgument, OpaqueFunction
from launch.substitutions import LaunchConfiguration
from launch_ros.actions import Node

from rhomorph_bringup import graph

FAKE_FLEET_FILE = os.path.join(get_package_share_directory("rhomorph_bringup"), "config", "mu_seven.yaml")
STATE_FILE = {True: "/tmp/rhomorph_planner_state.yaml", False: "/var/tmp/rhomorph_planner_state.yaml"}

ARGUMENTS = (
    ("use_fake_hardware", "false", "true: simulated gateways and modules (fake_hardware) instead of the "
                                   "fleet file's radio gateways"),
    ("fleet_file", "", "fleet configuration YAML (modules, connections, gateways); required on real "
                       f"hardware, default with fake hardware: {FAKE_FLEET_FILE}"),
    ("state_file", "", "where the planner persists the configuration (resumed if it exists); default "
                       f"{STATE_FILE[False]} (real) or {STATE_FILE[True]} (fake)"),
    ("ports_file", "/tmp/rhomorph_fake_ports.json", "fake hardware only: where fake_hardware writes "
                                                    "its pty names for the drivers"),
    ("servo_speed_counts_s", "6750.0", "fake hardware only: servo speed limit [counts/s] "
                                       "(6750 ≈ 30°/s of θ at 90°)"),
)


def _truthy(text: str) -> bool:
    if text.lower() in ("true", "1", "yes", "on"):
        return True
    if text.lower() in ("false", "0", "no", "off"):
        return False
    raise ValueError(f"use_fake_hardware must be true or false, got {text!r}")


def _graph(context: LaunchContext) -> list[Node]:
    """The graph's nodes for the arguments given."""
    arg = {name: LaunchConfiguration(name).perform(context) for name, _, _ in ARGUMENTS}
    fake = _truthy(arg["use_fake_hardware"])
    fleet = arg["fleet_file"] or (FAKE_FLEET_FILE if fake else "")
    if not fleet:
        raise ValueError("fleet_file:=/path/fleet.yaml is required on real hardware "
                         "(or use_fake_hardware:=true)")
    overrides = {graph.FAKE_HARDWARE: {"servo_speed_counts_s": float(arg["servo_speed_counts_s"])}}
    return [Node(package=n.package, executable=n.executable, output="screen",
                 parameters=[graph.parameters(n, fleet, fake, arg["ports_file"],
                                              arg["state_file"] or STATE_FILE[fake], overrides.get(n))])
            for n in graph.nodes(fake)]


def generate_launch_description() -> LaunchDescription:
    """The launch arguments, then the graph of rhomorph_bringup.graph."""
    return LaunchDescription([
        *(DeclareLaunchArgument(name, default_value=default, description=description)
          for name, default, description in ARGUMENTS),
        OpaqueFunction(function=_graph),
    ])
