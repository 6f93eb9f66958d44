"""ThreadSafeActionClient: a response that beats the caller's bookkeeping is not lost."""
from __future__ import annotations

import time
from typing import Any

from ros_testing import ProcessGroup, RosTestNode, WORKSPACE, python, wait_for

from rhomorph_msgs import msg as rm
from rhomorph_msgs.action import Reconfigure
from rhomorph_planner.action_client import ThreadSafeActionClient


class _SlowBookkeeping:
    """Client handle proxy: after sending a goal request, stall before returning.

    This forces the interleaving seen in CI: the server's response is taken by the executor
    thread before send_goal_async has recorded the future waiting for it.
    """

    def __init__(self, handle: Any) -> None:
        self._handle = handle

    def send_goal_request(self, request: Any) -> Any:
        seq = self._handle.send_goal_request(request)
        time.sleep(0.5)
        return seq

    def __getattr__(self, name: str) -> Any:
        return getattr(self._handle, name)


def test_goal_response_arriving_before_the_future_is_recorded(processes: ProcessGroup,
                                                                ros_node: RosTestNode) -> None:
    processes.start("echo_server", [python(), str(WORKSPACE / "test/helpers/echo_reconfigure_server.py")])
    client = ThreadSafeActionClient(ros_node.node, Reconfigure, "/rhomorph/reconfigure")
    assert client.wait_for_server(timeout_sec=20.0)
    client._client_handle = _SlowBookkeeping(client._client_handle)  # noqa: SLF001
    pair = rm.ConnectDisconnectPair(connect=rm.Connection(module_a=2, edge_a=1, module_b=3, edge_b=0),
                                    disconnect=rm.Connection(module_a=1, edge_a=2, module_b=3, edge_b=3))
    send = client.send_goal_async(Reconfigure.Goal(pairs=[pair]))
    handle = wait_for(lambda: send.done() and send.result(), 10.0, what="goal response")
    assert handle.accepted
    res = handle.get_result_async()
    wait_for(res.done, 20.0, what="result")
    assert res.result().result.steps_executed == 1
