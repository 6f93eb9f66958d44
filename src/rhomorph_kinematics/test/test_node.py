"""The installed `kinematics` executable over real DDS: θ + configuration in, poses out."""
from __future__ import annotations

import math
import threading
import time
from pathlib import Path

import numpy as np
import pytest
from geometry_msgs.msg import PoseArray
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from rhomorph_msgs.msg import FleetConfiguration, KinematicTree as KinematicTreeMsg
from ros_testing import executable, wait_for
from sensor_msgs.msg import JointState
from visualization_msgs.msg import Marker, MarkerArray

from rhomorph_kinematics.configuration import Connection, dump_fleet_file
from rhomorph_kinematics.conversions import configuration_to_msg, yaw_of
from rhomorph_kinematics.lattice import configuration_from_lattice
from rhomorph_kinematics.tree import KinematicTree

SENSOR = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.VOLATILE)
LATCHED = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.TRANSIENT_LOCAL)
D = math.radians


class Inbox:
    """Latest message per topic, filled by subscriptions on the test node."""

    def __init__(self, ros_node):
        self.lock = threading.Lock()
        self.last: dict[str, object] = {}
        node = ros_node.node
        for topic, typ in (("/rhomorph/module_poses", PoseArray), ("/rhomorph/kinematic_tree", KinematicTreeMsg),
                           ("/rhomorph/markers", MarkerArray)):
            node.create_subscription(typ, topic, lambda m, t=topic: self._put(t, m), SENSOR)

    def _put(self, topic, msg):
        with self.lock:
            self.last[topic] = msg

    def get(self, topic):
        with self.lock:
            return self.last.get(topic)


def paper_l():
    return configuration_from_lattice({1: (0, 0), 2: (1, 0), 3: (0, 1)}, {1: 0, 2: 1, 3: 1}, root=1)


def publish_thetas(pubs, thetas):
    for mid, th in thetas.items():
        pubs[mid].publish(JointState(name=[f"module_{mid}_theta"], position=[th]))


def matches_library(msg: PoseArray, config, thetas) -> bool:
    tree = KinematicTree.build(config)
    poses = tree.forward(thetas)
    if len(msg.poses) != len(tree.order):
        return False
    for n, mid in enumerate(tree.order):
        f = poses.frames[mid]
        p = msg.poses[n]
        if not np.allclose([p.position.x, p.position.y], f[:2, 2] / 1000.0, atol=1e-9):
            return False
        if abs(math.remainder(yaw_of(p) - math.atan2(f[1, 0], f[0, 0]), 2 * math.pi)) > 1e-9:
            return False
    return True


def test_node_poses_match_library_and_flag_stale(processes, ros_node):
    node = ros_node.node
    inbox = Inbox(ros_node)
    cfg_pub = node.create_publisher(FleetConfiguration, "/rhomorph/configuration", LATCHED)
    pubs = {m: node.create_publisher(JointState, f"/rhomorph/module_{m}/joint_states", SENSOR) for m in (1, 2, 3)}
    config = paper_l()
    cfg_pub.publish(configuration_to_msg(config))  # transient_local: the node gets it on start
    processes.start("kinematics", [executable("rhomorph_kinematics", "kinematics"), "--ros-args",
                                   "-p", "rate_hz:=20.0", "-p", "stale_timeout_s:=0.5"])
    thetas = {1: D(100), 2: D(110), 3: D(120)}

    def fresh_and_matching():
        publish_thetas(pubs, thetas)
        msg = inbox.get("/rhomorph/module_poses")
        return msg is not None and matches_library(msg, config, thetas)

    wait_for(fresh_and_matching, timeout=30.0, interval=0.05, what="poses matching the library")

    def tree_ok():
        publish_thetas(pubs, thetas)
        t = inbox.get("/rhomorph/kinematic_tree")
        return t is not None and [m.module_id for m in t.modules] == [1, 2, 3] and not any(m.theta_stale for m in t.modules)

    t = wait_for(tree_ok, timeout=10.0, interval=0.05, what="a fresh tree message")
    t = inbox.get("/rhomorph/kinematic_tree")
    node2 = next(m for m in t.modules if m.module_id == 2)
    assert node2.parent_id == 1 and node2.e0_edge == 2 and node2.sigma == pytest.approx(D(110))
    assert node2.theta == pytest.approx(D(110))
    assert t.header.frame_id == "rhomorph_base"
    markers = wait_for(lambda: inbox.get("/rhomorph/markers"), timeout=10.0, what="markers")
    outlines = [m for m in markers.markers if m.ns == "outline"]
    connectors = [m for m in markers.markers if m.ns == "connectors"]
    assert sorted(m.id for m in outlines) == [1, 2, 3] and all(m.type == Marker.LINE_STRIP for m in outlines)
    assert all(len(m.points) == 5 for m in outlines) and all(len(m.points) == 8 for m in connectors)
    m1 = next(m for m in connectors if m.id == 1)
    # M1: P1 and P2 latched (green), P0 and P3 free (grey): two points per edge, E0 = P0
    greens = [c.g > 0.7 for c in m1.colors]
    assert greens == [False, False, True, True, True, True, False, False]

    # stop publishing θ of module 3: flagged stale (not silently reused), others fresh
    def m3_stale():
        publish_thetas(pubs, {1: thetas[1], 2: thetas[2]})
        msg = inbox.get("/rhomorph/kinematic_tree")
        flags = {m.module_id: m.theta_stale for m in msg.modules}
        return flags == {1: False, 2: False, 3: True}

    wait_for(m3_stale, timeout=10.0, interval=0.05, what="module 3 flagged stale")
    wait_for(lambda: "module 3: no θ" in processes.log_text("kinematics"), timeout=5.0, what="stale log line")

    # a new configuration (M2–M3 closed at 120°) replaces the old one; residual reported
    closed = config.with_thetas({m: D(120) for m in (1, 2, 3)}).connect(Connection(2, 1, 3, 0))
    cfg_pub.publish(configuration_to_msg(closed))
    th120 = {m: D(120) for m in (1, 2, 3)}

    def loop_reported():
        publish_thetas(pubs, th120)
        msg = inbox.get("/rhomorph/kinematic_tree")
        return msg is not None and len(msg.residuals) == 1 and msg.residuals[0].position_error_mm < 1e-6

    wait_for(loop_reported, timeout=10.0, interval=0.05, what="loop residual of the closed triangle")
    msg = inbox.get("/rhomorph/kinematic_tree")
    assert msg.cut_connections[0].module_a == msg.residuals[0].cut.module_a

    # a bad configuration (unknown module in a connection) is rejected, the last one kept
    bad = configuration_to_msg(closed)
    bad.connections[0].module_b = 42
    cfg_pub.publish(bad)
    wait_for(lambda: "configuration rejected" in processes.log_text("kinematics"), timeout=10.0, what="rejection log")
    publish_thetas(pubs, th120)
    wait_for(lambda: (publish_thetas(pubs, th120), matches_library(inbox.get("/rhomorph/module_poses"), closed, th120))[1],
             timeout=10.0, interval=0.05, what="poses of the kept configuration")


def test_node_starts_from_fleet_file(processes, ros_node, tmp_path):
    inbox = Inbox(ros_node)
    config = configuration_from_lattice({4: (0, 0), 5: (0, 1)}, root=4).with_thetas({4: D(80)})
    path = tmp_path / "fleet.yaml"
    dump_fleet_file(config, path)
    proc = processes.start("kinematics", [executable("rhomorph_kinematics", "kinematics"), "--ros-args",
                                          "-p", f"fleet_file:={path}", "-p", "rate_hz:=20.0"])
    msg = wait_for(lambda: inbox.get("/rhomorph/kinematic_tree"), timeout=30.0, what="tree from the fleet file")
    # no θ received yet: the file's θ is used and flagged stale
    assert [m.module_id for m in msg.modules] == [4, 5]
    assert all(m.theta_stale for m in msg.modules)
    assert msg.modules[0].theta == pytest.approx(D(80))
    wait_for(lambda: inbox.get("/rhomorph/module_poses") is not None, timeout=10.0, what="poses")
    assert matches_library(inbox.get("/rhomorph/module_poses"), config, config.thetas())
    wait_for(lambda: "module 5: no θ received yet" in processes.log_text("kinematics"), timeout=10.0,
             what="the never-received θ to be logged")
    log = processes.log_text("kinematics")
    processes.stop("kinematics")  # SIGINT: clean exit
    assert proc.returncode == 0, log
    assert "Traceback" not in log


def test_node_rejects_bad_parameter(processes):
    proc = processes.start("kinematics", [executable("rhomorph_kinematics", "kinematics"), "--ros-args",
                                          "-p", "rate_hz:=-5.0"])
    wait_for(lambda: proc.poll() is not None, timeout=30.0, what="the node to refuse rate_hz = -5")
    assert proc.returncode == 2
    log = processes.log_text("kinematics")
    assert "invalid parameter" in log and "rate_hz" in log and "Traceback" not in log


def test_node_refuses_bad_fleet_file(processes, tmp_path):
    bad = tmp_path / "bad_fleet.yaml"
    bad.write_text("modules: [{id: 1}, {id: 2}]\nconnections: [[1, 1, 3, 3]]\n")
    proc = processes.start("kinematics", [executable("rhomorph_kinematics", "kinematics"), "--ros-args",
                                          "-p", f"fleet_file:={bad}"])
    wait_for(lambda: proc.poll() is not None, timeout=30.0, what="the node to refuse the fleet file")
    assert proc.returncode == 2
    log = processes.log_text("kinematics")
    assert "bad_fleet.yaml" in log and "unknown module 3" in log and "Traceback" not in log


def _tf_inbox(ros_node):
    from tf2_msgs.msg import TFMessage

    box: dict[str, object] = {}
    ros_node.node.create_subscription(TFMessage, "/tf", lambda m: box.__setitem__("tf", m),
                                      QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE))
    return box


def test_node_logs_configuration_changes_not_repetitions_and_broadcasts_tf(processes, ros_node):
    """Bug 14.5: the planner republishes its configuration every second, and the node logged
    each at INFO. Five identical republishes (and one with other θ only) log once; a change
    logs again. /tf carries module_N in the base frame and its connectors module_N/P<k>."""
    pytest.importorskip("tf2_msgs", reason="tf2_msgs comes with the ros2 tools (make tools)")
    node = ros_node.node
    tf = _tf_inbox(ros_node)
    cfg_pub = node.create_publisher(FleetConfiguration, "/rhomorph/configuration", LATCHED)
    pubs = {m: node.create_publisher(JointState, f"/rhomorph/module_{m}/joint_states", SENSOR) for m in (1, 2, 3)}
    config = paper_l()
    processes.start("kinematics", [executable("rhomorph_kinematics", "kinematics"), "--ros-args",
                                   "-p", "rate_hz:=20.0"])
    line = "configuration from /rhomorph/configuration"
    cfg_pub.publish(configuration_to_msg(config))
    wait_for(lambda: line in processes.log_text("kinematics"), 30.0, what="the first configuration log")
    thetas = {1: D(100), 2: D(110), 3: D(120)}
    for _ in range(5):
        cfg_pub.publish(configuration_to_msg(config))
        publish_thetas(pubs, thetas)
        time.sleep(0.2)
    cfg_pub.publish(configuration_to_msg(config.with_thetas({m: D(95) for m in (1, 2, 3)})))
    # /tf: the module frames are the library's FK; mated connectors coincide, antiparallel
    poses = KinematicTree.build(config).forward(thetas)

    def tf_matches() -> bool:
        publish_thetas(pubs, thetas)
        msg = tf.get("tf")
        if msg is None:
            return False
        by_child = {t.child_frame_id: t for t in msg.transforms}
        if sorted(by_child) != sorted([f"module_{m}" for m in (1, 2, 3)]
                                      + [f"module_{m}/P{k}" for m in (1, 2, 3) for k in range(4)]):
            return False
        for m in (1, 2, 3):
            t = by_child[f"module_{m}"]
            if t.header.frame_id != "rhomorph_base":
                return False
            f = poses.frames[m]
            if not np.allclose([t.transform.translation.x, t.transform.translation.y], f[:2, 2] / 1000.0, atol=1e-6):
                return False
        return True

    wait_for(tf_matches, 15.0, interval=0.05, what="/tf matching the library's FK")
    by_child = {t.child_frame_id: t for t in tf["tf"].transforms}

    def world(child: str) -> tuple[float, float, float]:
        x = y = yaw = 0.0
        chain = []
        while child in by_child:
            chain.append(by_child[child])
            child = by_child[child].header.frame_id
        for t in reversed(chain):
            tx, ty = t.transform.translation.x, t.transform.translation.y
            x, y = x + math.cos(yaw) * tx - math.sin(yaw) * ty, y + math.sin(yaw) * tx + math.cos(yaw) * ty
            yaw += 2.0 * math.atan2(t.transform.rotation.z, t.transform.rotation.w)
        return x, y, yaw

    for a, ea, b, eb in [(1, 1, 2, 2), (1, 2, 3, 3)]:  # the L's latched connections
        pa, pb = world(f"module_{a}/P{ea}"), world(f"module_{b}/P{eb}")
        assert math.hypot(pa[0] - pb[0], pa[1] - pb[1]) < 1e-6, (a, b, pa, pb)
        assert abs(math.remainder(pa[2] - pb[2] - math.pi, 2 * math.pi)) < 1e-6, (a, b, pa, pb)
    assert processes.log_text("kinematics").count(line) == 1, processes.log_text("kinematics")
    # a real change (M2–M3 latched) is logged
    cfg_pub.publish(configuration_to_msg(config.with_thetas({m: D(120) for m in (1, 2, 3)})
                                         .connect(Connection(2, 1, 3, 0))))
    wait_for(lambda: processes.log_text("kinematics").count(line) == 2, 10.0, what="the change logged")
    assert "1 loops" in processes.log_text("kinematics").split(line)[-1].splitlines()[0]


def test_node_runs_without_tf2_msgs(processes, ros_node, tmp_path):
    """Where tf2_msgs is absent (wheels without the ros2 tools), the node says so once and
    publishes everything else."""
    import os

    env = {"PYTHONPATH": os.pathsep.join(p for p in os.environ.get("PYTHONPATH", "").split(os.pathsep)
                                         if p and not (Path(p) / "tf2_msgs").exists())}
    inbox = Inbox(ros_node)
    cfg_pub = ros_node.node.create_publisher(FleetConfiguration, "/rhomorph/configuration", LATCHED)
    cfg_pub.publish(configuration_to_msg(paper_l()))
    processes.start("kinematics", [executable("rhomorph_kinematics", "kinematics")], env=env)
    wait_for(lambda: inbox.get("/rhomorph/module_poses"), 30.0, what="poses without tf2_msgs")
    text = processes.log_text("kinematics")
    assert text.count("tf2_msgs is not installed: no /tf") == 1, text
    assert "Traceback" not in text
