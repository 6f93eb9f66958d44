"""BackgroundNode: an rclpy node in its own context, spun by one executor in a background thread.

For clients, scripts and tests that talk to the graph from ordinary (blocking) code: the
caller's thread never spins; `close()` stops the spin thread before the executor and the
context go away (see SpinThread).
"""
from __future__ import annotations

import rclpy
from collections.abc import Callable

from rclpy.context import Context
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rclpy.signals import SignalHandlerOptions

from .threads import SpinThread


class BackgroundNode:
    """`node` spinning in a thread; a private context unless one is given.

    `signal_handlers=False` (the default) leaves SIGINT to the program (a client's Ctrl-C
    cancels its goal instead of shutting rclpy down under it).
    """

    def __init__(self, name: str, context: Context | None = None, signal_handlers: bool = False,
                 thread_name: str = "background-node") -> None:
        self._own_context = context is None
        self.context = context or Context()
        if self._own_context:
            rclpy.init(context=self.context, signal_handler_options=(
                SignalHandlerOptions.ALL if signal_handlers else SignalHandlerOptions.NO))
        self.node: Node = rclpy.create_node(name, context=self.context)
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        self._spin = SpinThread(self.executor, name=thread_name).start()

    def close(self, before_node: Callable[[], None] | None = None) -> None:
        """Stop spinning and shut the executor down, then (after `before_node()`, e.g. destroying
        an action client) the node and, if ours, the context."""
        self._spin.stop()
        if before_node is not None:
            before_node()
        self.node.destroy_node()
        if self._own_context:
            self.context.try_shutdown()
