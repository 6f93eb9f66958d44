"""The shutdown pattern of every RhoMorph main (ROS 2 Jazzy): one or two SIGINTs, exit 0.

A terminal's Ctrl-C under `ros2 launch` reaches every node twice: from the terminal (the
whole process group) and forwarded by launch. rclpy's own SIGINT handler shuts the context
down (spin ends with ExternalShutdownException) and then calls the handler that was
installed before it, which for Python's default is the one raising KeyboardInterrupt: the
second SIGINT raised it inside the node's cleanup, and the process exited -2 with a
traceback. Here the handler installed before rclpy's never raises: rclpy's handler shuts the
context down on the first signal (SIGINT or SIGTERM), this one only counts them (a signal
before rclpy.init ends the main before the node starts). Use:

    def main(args=None):
        with node_main(args):
            node = MyNode()
            try:
                executor.spin()
            finally:
                ...cleanup...     # a second SIGINT cannot interrupt it

`node_main` returns normally (exit 0) on ExternalShutdownException or an error raised
because the context went away under a shutdown; any other error passes through. On leaving
it ignores SIGINT and SIGTERM: the second signal of a pair may arrive while the interpreter
finalises, when Python has put the default handlers back (which end the process with -2).
"""
from __future__ import annotations

import signal
import sys
from collections.abc import Iterator, Sequence
from contextlib import contextmanager
from types import FrameType

import rclpy
from rclpy.executors import ExternalShutdownException

_signals: list[int] = []


def _on_signal(signum: int, frame: FrameType | None) -> None:
    # Only counted: rclpy's own handler (installed by rclpy.init, in C) shuts the context down
    # and then calls this one. Calling into rclpy from here could re-enter a lock the main
    # thread holds at that moment.
    _signals.append(signum)


def interrupted() -> bool:
    """Whether a SIGINT / SIGTERM arrived."""
    return bool(_signals)


def install_signal_handlers() -> None:
    """SIGINT and SIGTERM shut rclpy down and never raise KeyboardInterrupt (call before rclpy.init,
    so that rclpy's own handler chains to this one)."""
    signal.signal(signal.SIGINT, _on_signal)
    signal.signal(signal.SIGTERM, _on_signal)


@contextmanager
def node_main(args: Sequence[str] | None = None) -> Iterator[None]:
    """rclpy.init with the handlers above; on leaving: rclpy.try_shutdown (see the module doc)."""
    install_signal_handlers()
    rclpy.init(args=list(args) if args is not None else sys.argv)
    try:
        if interrupted():  # a signal before rclpy's handler existed: the node stops at once
            rclpy.try_shutdown()
        yield
    except (ExternalShutdownException, KeyboardInterrupt):
        pass
    except Exception:
        if not interrupted():
            raise
        # the context shut down under the node's start-up or spin: rclpy calls fail from then on
    finally:
        rclpy.try_shutdown()
        # The main is done: a signal from now on (the second of a pair) must not kill the
        # interpreter while it finalises; Python restores the default handlers at exit (a
        # SIGINT then ends the process with -2) unless the handler is SIG_IGN.
        signal.signal(signal.SIGINT, signal.SIG_IGN)
        signal.signal(signal.SIGTERM, signal.SIG_IGN)
