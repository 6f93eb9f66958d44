"""The `kinematics` node: θ of every module + the configuration in, tree/poses/markers out.

Subscribes /rhomorph/module_N/joint_states (joint `module_N_theta`, θ [rad]) for every
module of the current configuration and /rhomorph/configuration (transient_local).
Publishes at rate_hz /rhomorph/kinematic_tree, /rhomorph/module_poses (m) and
/rhomorph/markers. A θ older than stale_timeout_s is flagged (TreeNode.theta_stale) and
logged; until a module's first θ arrives the configuration's θ is used, flagged stale too.
"""
from __future__ import annotations

import math
import time
from dataclasses import dataclass

import rclpy
from geometry_msgs.msg import PoseArray
from rcl_interfaces.msg import SetParametersResult
from rclpy.exceptions import InvalidParameterTypeException, InvalidParameterValueException
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from rhomorph_common import topics
from rhomorph_common.params import ParamSpec, declare
from rhomorph_common.qos import LATCHED_QOS, SENSOR_QOS
from rhomorph_common.shutdown import exit_if_teardown_hangs, node_main
from rclpy.subscription import Subscription
from rhomorph_msgs.msg import FleetConfiguration
from rhomorph_msgs.msg import KinematicTree as KinematicTreeMsg
from sensor_msgs.msg import JointState
from visualization_msgs.msg import MarkerArray

from . import conversions
from .configuration import Configuration, load_fleet_file
from .errors import KinematicsError
from .tree import KinematicTree

try:  # tf2_msgs: with a full Jazzy, or built from ../shared/ros2-tools; the node runs without
    from tf2_msgs.msg import TFMessage
except ImportError:  # pragma: no cover - exercised by test_node's subprocess without tf2_msgs
    TFMessage = None

@dataclass
class _Theta:
    """Latest θ of one module: value [rad] and monotonic arrival time [s] (None: never)."""

    value: float
    since: float
    received: float | None = None
    stale_logged: bool = False


def _structure_key(config: Configuration) -> tuple[object, ...]:
    """What makes two configurations the same structure: modules (cell, orientation), latched
    connections, root; not θ, the name or the frame."""
    return (config.root, config.root_edge, config.connections,
            tuple(sorted((m, s.cell, s.orientation) for m, s in config.modules.items())))


class KinematicsNode(Node):
    """Thin wrapper around rhomorph_kinematics: converts messages and delegates."""

    # the one place parameters are declared (rate_hz and stale_timeout_s can change at run time)
    PARAMETERS = (
        ParamSpec("rate_hz", 10.0, "publish rate of tree, poses and markers [Hz]", 0.1, 200.0, dynamic=True),
        ParamSpec("stale_timeout_s", 1.0, "θ older than this is flagged stale [s]", 0.01, 3600.0, dynamic=True),
        ParamSpec("fleet_file", "", "fleet YAML to start from before a configuration arrives (empty: none)"),
        ParamSpec("base_frame", "rhomorph_base", "frame id of the published poses when the configuration names none"),
        ParamSpec("publish_tf", True, "broadcast /tf (tf2_msgs/TFMessage): module_N in the base frame and its "
                  "connectors module_N/P0..P3, as robot_state_publisher does"),
    )

    def __init__(self) -> None:
        """Declare parameters, load the optional fleet file, create publishers and timer."""
        super().__init__("kinematics", namespace=topics.NAMESPACE)
        declare(self, self.PARAMETERS)
        self._rate_hz = float(self.get_parameter("rate_hz").value)
        self._stale_s = float(self.get_parameter("stale_timeout_s").value)
        self._base_frame = str(self.get_parameter("base_frame").value)
        self.add_on_set_parameters_callback(self._on_set_parameters)
        self._config: Configuration | None = None
        self._tree: KinematicTree | None = None
        self._thetas: dict[int, _Theta] = {}
        self._joint_subs: dict[int, Subscription] = {}
        self._markers_reset = True
        self._logged_key: tuple[object, ...] | None = None
        self._bad_joint_msgs = 0
        self._tree_pub = self.create_publisher(KinematicTreeMsg, topics.KINEMATIC_TREE, SENSOR_QOS)
        self._pose_pub = self.create_publisher(PoseArray, topics.MODULE_POSES, SENSOR_QOS)
        self._marker_pub = self.create_publisher(MarkerArray, topics.MARKERS, SENSOR_QOS)
        self._tf_pub = None
        if bool(self.get_parameter("publish_tf").value):
            if TFMessage is None:
                self.get_logger().warning("tf2_msgs is not installed: no /tf (the poses are on "
                                          "/rhomorph/module_poses)")
            else:
                # the QoS of tf2_ros' TransformBroadcaster
                self._tf_pub = self.create_publisher(TFMessage, "/tf", QoSProfile(
                    depth=100, reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.VOLATILE))
        self.create_subscription(FleetConfiguration, topics.CONFIGURATION, self._on_configuration, LATCHED_QOS)
        fleet_file = str(self.get_parameter("fleet_file").value)
        if fleet_file:
            # a bad file is a start-up error (fail fast, main() exits 2): raises KinematicsError
            self._set_configuration(load_fleet_file(fleet_file), f"fleet file {fleet_file}")
        self._timer = self.create_timer(1.0 / self._rate_hz, self._publish)

    def _on_set_parameters(self, params: list[Parameter]) -> SetParametersResult:
        """Accept run-time changes of rate_hz / stale_timeout_s (ranges enforced by the descriptors)."""
        for p in params:
            if p.name == "rate_hz":
                self._rate_hz = float(p.value)
                self._timer.cancel()
                self._timer = self.create_timer(1.0 / self._rate_hz, self._publish)
            elif p.name == "stale_timeout_s":
                self._stale_s = float(p.value)
            elif p.name in ("fleet_file", "base_frame", "publish_tf"):
                return SetParametersResult(successful=False, reason=f"{p.name} is read at start only")
        return SetParametersResult(successful=True)

    # -- inputs --------------------------------------------------------------------
    def _on_configuration(self, msg: FleetConfiguration) -> None:
        """Adopt a new configuration; a bad one is logged and the previous one kept."""
        try:
            config = conversions.configuration_from_msg(msg)
        except KinematicsError as err:
            self.get_logger().error(f"configuration rejected, keeping the previous one: {err}")
            return
        self._set_configuration(config, topics.CONFIGURATION)

    def _set_configuration(self, config: Configuration, source: str) -> None:
        """Build the tree (all or nothing) and (un)subscribe module θ topics."""
        tree = KinematicTree.build(config)
        self._config, self._tree = config, tree
        for mid in list(self._joint_subs):
            if mid not in config.modules:
                self.destroy_subscription(self._joint_subs.pop(mid))
                self._thetas.pop(mid, None)
        for mid, spec in config.modules.items():
            if mid not in self._joint_subs:
                self._thetas[mid] = _Theta(spec.theta, time.monotonic())
                self._joint_subs[mid] = self.create_subscription(
                    JointState, topics.module_topic(mid, topics.JOINT_STATES),
                    lambda m, mid=mid: self._on_joint_state(mid, m), SENSOR_QOS)
        # The planner republishes its configuration every second: log a change, not a repetition
        # (bug 14.5: 348 identical INFO lines in 6 minutes). A republish with other θ only is
        # the same structure.
        key = _structure_key(config)
        if key == self._logged_key:
            self.get_logger().debug(f"configuration from {source}: unchanged")
            return
        self._logged_key = key
        self._markers_reset = True
        self.get_logger().info(
            f"configuration from {source}: {len(config.modules)} modules, root {config.root}, "
            f"{len(config.connections)} connections, {len(tree.cut_connections)} loops")

    def _on_joint_state(self, module_id: int, msg: JointState) -> None:
        """Store θ of `module_N_theta`; malformed messages are counted and dropped."""
        name = f"module_{module_id}_theta"
        try:
            theta = float(msg.position[list(msg.name).index(name)])
        except (ValueError, IndexError):
            theta = math.nan
        if not math.isfinite(theta):
            self._bad_joint_msgs += 1
            self.get_logger().warning(f"dropped joint_states without a finite {name} ({self._bad_joint_msgs} so far)",
                                      throttle_duration_sec=5.0)
            return
        entry = self._thetas.get(module_id)
        if entry is None:
            return
        if entry.stale_logged:
            self.get_logger().info(f"module {module_id}: θ is fresh again")
        entry.value, entry.received, entry.stale_logged = theta, time.monotonic(), False

    # -- output --------------------------------------------------------------------
    def _stale_flags(self) -> dict[int, bool]:
        """Return id -> stale, logging each module once when it goes stale."""
        now = time.monotonic()
        flags = {}
        for mid, entry in self._thetas.items():
            stale = entry.received is None or now - entry.received > self._stale_s
            if stale and not entry.stale_logged:
                if entry.received is not None:
                    self.get_logger().warning(
                        f"module {mid}: no θ for {now - entry.received:.2f} s (> {self._stale_s} s): pose flagged stale")
                    entry.stale_logged = True
                elif now - entry.since > self._stale_s:
                    self.get_logger().warning(
                        f"module {mid}: no θ received yet: using the configuration's θ, flagged stale")
                    entry.stale_logged = True
            flags[mid] = stale
        return flags

    def _publish(self) -> None:
        """Compute FK from the latest θ and publish tree, poses and markers."""
        if self._tree is None or self._config is None:
            return
        stale = self._stale_flags()
        thetas = {mid: e.value for mid, e in self._thetas.items()}
        try:
            poses = self._tree.forward(thetas)
        except KinematicsError as err:
            self.get_logger().error(f"forward kinematics failed: {err}", throttle_duration_sec=5.0)
            return
        stamp = self.get_clock().now().to_msg()
        frame = self._config.base_frame or self._base_frame
        self._tree_pub.publish(conversions.tree_to_msg(self._tree, poses, stale, stamp, frame))
        self._pose_pub.publish(conversions.pose_array(self._tree, poses, stamp, frame))
        self._marker_pub.publish(conversions.markers(self._config, self._tree, poses, stale, stamp, frame,
                                                     delete_all=self._markers_reset))
        self._markers_reset = False
        if self._tf_pub is not None:
            self._tf_pub.publish(TFMessage(transforms=conversions.tf_transforms(self._tree, poses, stamp, frame)))


def main(args: list[str] | None = None) -> None:
    """Run the kinematics node until SIGINT / shutdown; exit 2 on an invalid parameter or fleet file."""
    node: KinematicsNode | None = None
    with node_main(args):
        executor = SingleThreadedExecutor()
        try:
            try:
                node = KinematicsNode()
            except (InvalidParameterValueException, InvalidParameterTypeException) as err:
                rclpy.logging.get_logger("kinematics").fatal(f"invalid parameter: {err}")
                raise SystemExit(2) from err
            except KinematicsError as err:
                rclpy.logging.get_logger("kinematics").fatal(f"fleet_file: {err}")
                raise SystemExit(2) from err
            executor.add_node(node)
            executor.spin()
        finally:
            executor.shutdown()
            if node is not None:
                exit_if_teardown_hangs()
                node.destroy_node()


if __name__ == "__main__":
    main()
