"""The fleet graph on fake hardware (full Jazzy install): fleet.launch.py with use_fake_hardware:=true.

    ros2 launch rhomorph_bringup fake_fleet.launch.py [fleet_file:=...] [state_file:=...]

Every argument of fleet.launch.py is passed through (see `ros2 launch rhomorph_bringup
fleet.launch.py --show-args`).
"""
import os

from ament_index_python.packages import get_package_share_directory
from launch import LaunchDescription
from launch.actions import IncludeLaunchDescription
from launch.launch_description_sources import PythonLaunchDescriptionSource


def generate_launch_description() -> LaunchDescription:
    """fleet.launch.py, fake hardware."""
    fleet_launch = os.path.join(get_package_share_directory("rhomorph_bringup"), "launch", "fleet.launch.py")
    return LaunchDescription([
        IncludeLaunchDescription(PythonLaunchDescriptionSource(fleet_launch),
                                 launch_arguments={"use_fake_hardware": "true"}.items()),
    ])
