"""An rclpy ActionClient safe to call from a thread other than the executor's.

rclpy 7.1 (Jazzy) sends a goal, cancel or result request and only then records the
future awaiting its response, without a lock. When the executor spins in another thread
(every script, CLI and test here), a fast server's response can be taken and dispatched
in between; rclpy then logs "Ignoring unexpected goal response. There may be more than
one action server" and the caller waits forever. Seen in a CI run: a goal that the
planner accepted and executed timed out on the client side.

This subclass holds one lock around each send-and-record, and takes the same lock before
dispatching responses, so a response is only looked up once its future is recorded.
"""
from __future__ import annotations

import threading
from typing import Any

from rclpy.action import ActionClient


class ThreadSafeActionClient(ActionClient):
    """ActionClient whose requests may be sent from any thread."""

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        """Same arguments as rclpy.action.ActionClient."""
        self._request_lock = threading.Lock()
        super().__init__(*args, **kwargs)

    def send_goal_async(self, *args: Any, **kwargs: Any) -> Any:
        """Send a goal; its future is recorded before any response is dispatched."""
        with self._request_lock:
            return super().send_goal_async(*args, **kwargs)

    def _cancel_goal_async(self, *args: Any, **kwargs: Any) -> Any:
        with self._request_lock:
            return super()._cancel_goal_async(*args, **kwargs)

    def _get_result_async(self, *args: Any, **kwargs: Any) -> Any:
        with self._request_lock:
            return super()._get_result_async(*args, **kwargs)

    async def execute(self, taken_data: Any) -> None:
        """Dispatch taken responses once no send is half-recorded."""
        # A response can only exist for a request that was already sent, i.e. whose send
        # holds or held the lock: acquiring it here waits for the future to be recorded.
        with self._request_lock:
            pass
        await super().execute(taken_data)
