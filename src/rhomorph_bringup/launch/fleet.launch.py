"""Real fleet (full Jazzy install): drivers on the gateways of the fleet file, kinematics, planner.

    ros2 launch rhomorph_bringup fleet.launch.py fleet_file:=/path/fleet.yaml
"""
from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument
from launch.substitutions import LaunchConfiguration
from launch_ros.actions import Node


def generate_launch_description() -> LaunchDescription:
    """fleet drivers (ports from the fleet file's gateways), kinematics, planner."""
    fleet = LaunchConfiguration("fleet_file")
    return LaunchDescription([
        DeclareLaunchArgument("fleet_file"),
        DeclareLaunchArgument("state_file", default_value="/var/tmp/rhomorph_planner_state.yaml"),
        Node(package="rhomorph_driver", executable="fleet", output="screen",
             parameters=[{"fleet_file": fleet}]),
        Node(package="rhomorph_kinematics", executable="kinematics", output="screen",
             parameters=[{"fleet_file": fleet}]),
        Node(package="rhomorph_planner", executable="planner", output="screen",
             # Real hardware has no simulator ground truth: confirm latches from FK of measured θ.
             parameters=[{"fleet_file": fleet, "state_file": LaunchConfiguration("state_file"),
                          "latch_source": "fk"}]),
    ])
