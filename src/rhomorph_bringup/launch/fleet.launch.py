"""The fleet graph (full Jazzy install), real or fake hardware chosen by one argument:

    ros2 launch rhomorph_bringup fleet.launch.py fleet_file:=/path/fleet.yaml      # real gateways
    ros2 launch rhomorph_bringup fleet.launch.py use_fake_hardware:=true           # fake hardware

The nodes, their order and their parameters are rhomorph_bringup.graph's (the `bringup`
supervisor and the tests start the same graph): with use_fake_hardware, fake_hardware starts
first and the planner also confirms latches from the simulator's ground truth; on a real
fleet the drivers open the fleet file's gateways and the planner confirms latches from FK
of the measured θ.

With fake hardware every launch has its own ports file (in a fresh temporary directory,
removed at shutdown, unless ports_file:= names one) and its own random session token: the
fake hardware announces it in every gateway's HELLO and the drivers refuse any gateway that
does not, so a launch never commands another launch's fake hardware (issue 14.2).
"""
import os
import shutil
import tempfile

from ament_index_python.packages import get_package_share_directory
from launch import LaunchContext, LaunchDescription
from launch.action import Action
from launch.actions import DeclareLaunchArgument, OpaqueFunction, RegisterEventHandler
from launch.event_handlers import OnShutdown
from launch.substitutions import LaunchConfiguration
from launch_ros.actions import Node

from rhomorph_bringup import graph
from rhomorph_driver.peer import SESSION_MAX, new_session

FAKE_FLEET_FILE = os.path.join(get_package_share_directory("rhomorph_bringup"), "config", "mu_seven.yaml")
STATE_FILE = {True: "/tmp/rhomorph_planner_state.yaml", False: "/var/tmp/rhomorph_planner_state.yaml"}

ARGUMENTS = (
    ("use_fake_hardware", "false", "true: simulated gateways and modules (fake_hardware) instead of the "
                                   "fleet file's radio gateways"),
    ("fleet_file", "", "fleet configuration YAML (modules, connections, gateways); required on real "
                       f"hardware, default with fake hardware: {FAKE_FLEET_FILE}"),
    ("state_file", "", "where the planner persists the configuration (resumed if it exists); default "
                       f"{STATE_FILE[False]} (real) or {STATE_FILE[True]} (fake)"),
    ("ports_file", "", "fake hardware only: where fake_hardware writes its pty names for the drivers; "
                       "default: a new file in a temporary directory of this launch, removed at shutdown"),
    ("session", "", "fake hardware only: the session token (1..4294967295) the fake gateways announce "
                    "and the drivers require in HELLO; default: a random one per launch"),
    ("servo_speed_counts_s", "6750.0", "fake hardware only: servo speed limit [counts/s] "
                                       "(6750 ≈ 30°/s of θ at 90°)"),
)


def _truthy(text: str) -> bool:
    if text.lower() in ("true", "1", "yes", "on"):
        return True
    if text.lower() in ("false", "0", "no", "off"):
        return False
    raise ValueError(f"use_fake_hardware must be true or false, got {text!r}")


def _session(text: str) -> int:
    if not text:
        return new_session()
    if not text.isdigit() or not 1 <= int(text) <= SESSION_MAX:
        raise ValueError(f"session must be an integer in 1..{SESSION_MAX}, got {text!r}")
    return int(text)


def _graph(context: LaunchContext) -> list[Action]:
    """The graph's nodes for the arguments given (and, with fake hardware and no ports_file,
    this launch's own ports directory, removed at shutdown)."""
    arg = {name: LaunchConfiguration(name).perform(context) for name, _, _ in ARGUMENTS}
    fake = _truthy(arg["use_fake_hardware"])
    fleet = arg["fleet_file"] or (FAKE_FLEET_FILE if fake else "")
    if not fleet:
        raise ValueError("fleet_file:=/path/fleet.yaml is required on real hardware "
                         "(or use_fake_hardware:=true)")
    session = _session(arg["session"]) if fake else 0
    ports_file = arg["ports_file"]
    actions: list[Action] = []
    if fake and not ports_file:
        ports_dir = tempfile.mkdtemp(prefix="rhomorph_launch_")
        ports_file = os.path.join(ports_dir, "ports.json")
        actions.append(RegisterEventHandler(OnShutdown(
            on_shutdown=lambda event, ctx: shutil.rmtree(ports_dir, ignore_errors=True))))
    overrides = {graph.FAKE_HARDWARE: {"servo_speed_counts_s": float(arg["servo_speed_counts_s"])}}
    return actions + [Node(package=n.package, executable=n.executable, output="screen",
                           parameters=[graph.parameters(n, fleet, fake, ports_file,
                                                        arg["state_file"] or STATE_FILE[fake], overrides.get(n),
                                                        session)])
                      for n in graph.nodes(fake)]


def generate_launch_description() -> LaunchDescription:
    """The launch arguments, then the graph of rhomorph_bringup.graph."""
    return LaunchDescription([
        *(DeclareLaunchArgument(name, default_value=default, description=description)
          for name, default, description in ARGUMENTS),
        OpaqueFunction(function=_graph),
    ])
