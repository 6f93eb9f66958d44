"""A throw-away Reconfigure action server for the interface round-trip test.

It accepts a goal, sends one feedback per pair and phase, and succeeds with a result that
echoes the pairs (steps_executed = number of pairs). It moves nothing.
"""
from __future__ import annotations

import sys
import time

import rclpy
from rclpy.action import ActionServer, GoalResponse
from rclpy.action.server import ServerGoalHandle
from rclpy.executors import ExternalShutdownException, MultiThreadedExecutor
from rclpy.node import Node

from rhomorph_msgs.action import Reconfigure


class EchoServer(Node):
    """Echo the goal's pairs as feedback phases and a successful result."""

    def __init__(self) -> None:
        super().__init__("echo_reconfigure_server")
        self._server = ActionServer(self, Reconfigure, "/rhomorph/reconfigure",
                                    execute_callback=self.execute_callback,
                                    goal_callback=self.goal_callback)

    def goal_callback(self, goal: Reconfigure.Goal) -> GoalResponse:
        return GoalResponse.REJECT if not goal.pairs else GoalResponse.ACCEPT

    def execute_callback(self, handle: ServerGoalHandle) -> Reconfigure.Result:
        pairs = handle.request.pairs
        # The client's feedback subscription may not be matched yet by DDS discovery when
        # the goal arrives; feedback sent before that is dropped. Wait for it (bounded).
        deadline = time.monotonic() + 10.0
        while self.count_subscribers("/rhomorph/reconfigure/_action/feedback") < 1:
            if time.monotonic() > deadline:
                break
            time.sleep(0.01)
        phases = (Reconfigure.Feedback.PHASE_MORPH, Reconfigure.Feedback.PHASE_CONNECT,
                  Reconfigure.Feedback.PHASE_DISCONNECT, Reconfigure.Feedback.PHASE_MORPH_BACK)
        for i, pair in enumerate(pairs):
            for k, phase in enumerate(phases):
                fb = Reconfigure.Feedback(step=i, steps_total=len(pairs), pair=pair, phase=phase,
                                          module_ids=[pair.connect.module_a],
                                          target_theta=[2.0944], measured_theta=[1.5708],
                                          progress=(i * 4 + k + 1) / (4 * len(pairs)))
                handle.publish_feedback(fb)
                time.sleep(0.02)
        handle.succeed()
        result = Reconfigure.Result(success=True, error_code=Reconfigure.Result.ERROR_NONE,
                                    steps_executed=len(pairs), steps_total=len(pairs))
        result.final_configuration.root_module = pairs[0].connect.module_a
        return result


def main() -> int:
    rclpy.init()
    node = EchoServer()
    executor = MultiThreadedExecutor()
    executor.add_node(node)
    print("echo server ready", flush=True)
    try:
        executor.spin()
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        executor.shutdown()
        node.destroy_node()
        rclpy.try_shutdown()
    return 0


if __name__ == "__main__":
    sys.exit(main())
