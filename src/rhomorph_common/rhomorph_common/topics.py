"""Every topic and action name of the workspace, in one place (absolute names).

Per-module topics live in the module's namespace /rhomorph/module_N; the driver node of a
module uses the relative names (MODULE_TOPICS) inside it.
"""
from __future__ import annotations

NAMESPACE = "/rhomorph"
CONFIGURATION = f"{NAMESPACE}/configuration"            # planner -> everyone (transient local)
GROUND_TRUTH = f"{NAMESPACE}/ground_truth"              # fake hardware's camera (PoseArray)
GROUND_TRUTH_LATCHES = f"{NAMESPACE}/ground_truth_latches"  # fake hardware's latch sensor
FAKE_HARDWARE_STATUS = f"{NAMESPACE}/fake_hardware/status"
KINEMATIC_TREE = f"{NAMESPACE}/kinematic_tree"
MODULE_POSES = f"{NAMESPACE}/module_poses"
MARKERS = f"{NAMESPACE}/markers"
RECONFIGURE = f"{NAMESPACE}/reconfigure"                # the action
DIAGNOSTICS = "/diagnostics"

JOINT_STATES, TELEMETRY, SERVO_COMMAND, MAGNET_COMMAND = "joint_states", "telemetry", "servo_command", "magnet_command"
MODULE_TOPICS = (JOINT_STATES, TELEMETRY, SERVO_COMMAND, MAGNET_COMMAND)


def module_namespace(module_id: int) -> str:
    """/rhomorph/module_N."""
    return f"{NAMESPACE}/module_{module_id}"


def module_topic(module_id: int, name: str) -> str:
    """/rhomorph/module_N/<name> for one of MODULE_TOPICS."""
    if name not in MODULE_TOPICS:
        raise ValueError(f"{name!r} is not a module topic {MODULE_TOPICS}")
    return f"{module_namespace(module_id)}/{name}"
