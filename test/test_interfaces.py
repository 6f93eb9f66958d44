"""Every rhomorph_msgs message crosses DDS intact; the action round trip works across processes."""
from __future__ import annotations

import math
import threading

import pytest
from rhomorph_planner.action_client import ThreadSafeActionClient
from rclpy.qos import QoSProfile, ReliabilityPolicy, DurabilityPolicy

from rhomorph_msgs import msg as rm
from rhomorph_msgs.action import Reconfigure
from ros_testing import ProcessGroup, RosTestNode, WORKSPACE, python, wait_for


def _conn(a: int, ea: int, b: int, eb: int) -> rm.Connection:
    return rm.Connection(module_a=a, edge_a=ea, module_b=b, edge_b=eb)


def _samples() -> dict[type, object]:
    """One filled-in instance of every message type, with values that survive a round trip."""
    tele = rm.ModuleTelemetry(module_id=7, sequence=123456, theta=1.5708, raw_count=1024,
                              servo_position=-31000, target_theta=2.0944, target_reached=True,
                              magnets=[1, 0, 1, 1], battery_voltage=11.75,  # float32-exact
                              fault_flags=rm.ModuleTelemetry.FAULT_LOW_BATTERY)
    tele.header.frame_id = "module_7"
    tele.link = rm.LinkStats(sent=10, acked=9, retries=3, lost=1, duplicates=2, corrupt=4, quality=0.75)
    cfg = rm.FleetConfiguration(root_module=1, root_edge=0,
                                modules=[rm.ModuleState(id=1, cell_x=0, cell_y=0, orientation=0, theta=1.5708),
                                         rm.ModuleState(id=2, cell_x=1, cell_y=-1, orientation=3, theta=2.0)],
                                connections=[_conn(1, 1, 2, 3)])
    node = rm.TreeNode(module_id=2, is_root=False, parent_id=1, parent_edge=1, e0_edge=3,
                       theta=2.0, sigma=math.pi - 2.0, theta_stale=True)
    node.pose.position.x = 0.28
    node.vertices[2].y = 0.5
    tree = rm.KinematicTree(modules=[node], cut_connections=[_conn(1, 2, 3, 0)],
                            residuals=[rm.LoopResidual(cut=_conn(1, 2, 3, 0), position_error_mm=0.25,
                                                       angle_error_deg=0.01)])
    return {
        rm.LinkStats: tele.link,
        rm.ModuleTelemetry: tele,
        rm.ServoCommand: rm.ServoCommand(mode=rm.ServoCommand.MODE_HOLD, target_theta=2.0944, max_speed=0.5),
        rm.MagnetCommand: rm.MagnetCommand(edges=[rm.MagnetCommand.KEEP, rm.MagnetCommand.RELEASE,
                                                  rm.MagnetCommand.HOLD, rm.MagnetCommand.KEEP]),
        rm.Connection: _conn(3, 2, 4, 0),
        rm.ModuleState: cfg.modules[1],
        rm.FleetConfiguration: cfg,
        rm.TreeNode: node,
        rm.LoopResidual: tree.residuals[0],
        rm.KinematicTree: tree,
        rm.ConnectDisconnectPair: rm.ConnectDisconnectPair(connect=_conn(2, 2, 3, 1), disconnect=_conn(1, 2, 3, 0)),
        rm.TargetShape: rm.TargetShape(cells_x=[0, 1, -2], cells_y=[0, 0, 5],
                                       placement=rm.TargetShape.PLACEMENT_RIGID,
                                       pinned_ids=[3], pinned_x=[1], pinned_y=[0]),
    }


def test_every_message_type_is_listed() -> None:
    """The sample set covers every message the package generates (none forgotten)."""
    generated = {getattr(rm, n) for n in dir(rm) if not n.startswith("_") and isinstance(getattr(rm, n), type)}
    assert generated == set(_samples())


@pytest.mark.parametrize("msg_type", list(_samples()), ids=lambda t: t.__name__)
def test_message_round_trip_over_dds(ros_node: RosTestNode, msg_type: type) -> None:
    """A published message arrives equal to what was sent."""
    sample = _samples()[msg_type]
    got: list[object] = []
    done = threading.Event()
    topic = f"/rhomorph_test/{msg_type.__name__.lower()}"
    qos = QoSProfile(depth=5, reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.TRANSIENT_LOCAL)

    def cb(m: object) -> None:
        got.append(m)
        done.set()

    ros_node.node.create_subscription(msg_type, topic, cb, qos)
    pub = ros_node.node.create_publisher(msg_type, topic, qos)
    pub.publish(sample)
    assert done.wait(10.0), f"{msg_type.__name__} never arrived"
    assert got[0] == sample


def test_reconfigure_action_round_trip_between_processes(processes: ProcessGroup, ros_node: RosTestNode) -> None:
    """Goal -> feedback -> result with a server in another process."""
    processes.start("echo_server", [python(), str(WORKSPACE / "test/helpers/echo_reconfigure_server.py")])
    client = ThreadSafeActionClient(ros_node.node, Reconfigure, "/rhomorph/reconfigure")
    assert client.wait_for_server(timeout_sec=20.0), "action server not discovered"

    pairs = [rm.ConnectDisconnectPair(connect=_conn(2, 2, 3, 1), disconnect=_conn(1, 2, 3, 0)),
             rm.ConnectDisconnectPair(connect=_conn(4, 1, 5, 3), disconnect=_conn(4, 2, 6, 0))]
    feedback: list[Reconfigure.Feedback] = []
    send = client.send_goal_async(Reconfigure.Goal(pairs=pairs), feedback_callback=lambda f: feedback.append(f.feedback))
    handle = wait_for(lambda: send.done() and send.result(), 10.0, what="goal response")
    assert handle.accepted
    res = handle.get_result_async()
    wait_for(res.done, 20.0, what="result")
    result = res.result().result
    assert result.success and result.error_code == Reconfigure.Result.ERROR_NONE
    assert result.steps_executed == 2 and result.final_configuration.root_module == 2
    wait_for(lambda: len(feedback) == 8, 5.0, what="all feedback")
    assert [f.phase for f in feedback[:4]] == [1, 2, 3, 4]
    assert feedback[-1].pair == pairs[1] and feedback[-1].progress == pytest.approx(1.0)


def test_reconfigure_rejects_empty_goal_between_processes(processes: ProcessGroup, ros_node: RosTestNode) -> None:
    """The server's goal_callback decision reaches the client (an empty goal is rejected)."""
    processes.start("echo_server", [python(), str(WORKSPACE / "test/helpers/echo_reconfigure_server.py")])
    client = ThreadSafeActionClient(ros_node.node, Reconfigure, "/rhomorph/reconfigure")
    assert client.wait_for_server(timeout_sec=20.0)
    send = client.send_goal_async(Reconfigure.Goal())
    handle = wait_for(lambda: send.done() and send.result(), 10.0, what="goal response")
    assert not handle.accepted
