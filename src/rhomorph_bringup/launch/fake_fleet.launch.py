"""Whole graph on fake hardware (full Jazzy install): `ros2 launch rhomorph_bringup fake_fleet.launch.py`.

Arguments: fleet_file (default: the μ fleet of the demo), state_file (planner persistence),
ports_file (where fake_hardware writes its pty names for the drivers), servo_speed_counts_s.
"""
import os

from ament_index_python.packages import get_package_share_directory
from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument
from launch.substitutions import LaunchConfiguration
from launch_ros.actions import Node


def generate_launch_description() -> LaunchDescription:
    """fake_hardware, fleet drivers, kinematics and planner from one fleet file."""
    share = get_package_share_directory("rhomorph_bringup")
    fleet = LaunchConfiguration("fleet_file")
    ports = LaunchConfiguration("ports_file")
    return LaunchDescription([
        DeclareLaunchArgument("fleet_file", default_value=os.path.join(share, "config", "mu_seven.yaml")),
        DeclareLaunchArgument("state_file", default_value="/tmp/rhomorph_planner_state.yaml"),
        DeclareLaunchArgument("ports_file", default_value="/tmp/rhomorph_fake_ports.json"),
        DeclareLaunchArgument("servo_speed_counts_s", default_value="6750.0"),
        Node(package="rhomorph_driver", executable="fake_hardware", output="screen",
             parameters=[{"fleet_file": fleet, "ports_file": ports,
                          "servo_speed_counts_s": LaunchConfiguration("servo_speed_counts_s")}]),
        Node(package="rhomorph_driver", executable="fleet", output="screen",
             parameters=[{"fleet_file": fleet, "ports_file": ports}]),
        Node(package="rhomorph_kinematics", executable="kinematics", output="screen",
             parameters=[{"fleet_file": fleet}]),
        Node(package="rhomorph_planner", executable="planner", output="screen",
             parameters=[{"fleet_file": fleet, "state_file": LaunchConfiguration("state_file")}]),
    ])
