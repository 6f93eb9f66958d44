"""Sourcing the workspace turns on rosidl's Python field checks (ROS_PYTHON_CHECK_FIELDS=1).

Without them a goal or message built by another tool (`ros2 action send_goal`, `ros2 topic
pub`, a script) wraps out-of-range values silently when it is serialised: edge 257 -> P1,
module id 65538 -> M2. rhomorph_msgs installs an ament environment hook (.dsv for colcon's
setup scripts, .sh for ament's per-package ones); these tests source each setup script in a
clean shell, as a user would.
"""
from __future__ import annotations

import subprocess

import pytest

from ros_testing import WORKSPACE

INSTALL = WORKSPACE / "install"
SCRIPTS = ["setup.bash", "local_setup.bash", "setup.sh", "local_setup.sh",
           "rhomorph_msgs/share/rhomorph_msgs/local_setup.bash",
           "rhomorph_msgs/share/rhomorph_msgs/local_setup.sh"]


def _sourced(script: str, preset: str | None = None) -> str:
    env = {"PATH": "/usr/bin:/bin", "HOME": "/tmp"}
    if preset is not None:
        env["ROS_PYTHON_CHECK_FIELDS"] = preset
    out = subprocess.run(["bash", "-c", f'. "{INSTALL / script}" >/dev/null 2>&1; '
                                        'printf "[%s]" "${ROS_PYTHON_CHECK_FIELDS-unset}"'],
                         env=env, capture_output=True, text=True, timeout=60, check=True)
    return out.stdout


@pytest.mark.parametrize("script", SCRIPTS)
def test_sourcing_the_workspace_sets_ros_python_check_fields(script: str) -> None:
    assert (INSTALL / script).exists(), script
    assert _sourced(script) == "[1]"
    assert _sourced(script, preset="0") == "[0]"     # a user's explicit choice is kept


def test_scripts_env_sh_sets_it_too() -> None:
    out = subprocess.run(["bash", "-c", f'. "{WORKSPACE / "scripts" / "env.sh"}" >/dev/null 2>&1; '
                                        'printf "[%s]" "${ROS_PYTHON_CHECK_FIELDS-unset}"'],
                         env={"PATH": "/usr/bin:/bin", "HOME": "/tmp"}, capture_output=True, text=True,
                         timeout=120, check=True)
    assert out.stdout == "[1]"
