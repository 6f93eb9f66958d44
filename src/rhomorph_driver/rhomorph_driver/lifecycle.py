"""The driver processes' lifecycle (rclpy.lifecycle, the shape of ros2/demos' lifecycle_py).

Both executables are managed nodes: `fleet` (/rhomorph/fleet, every module of a fleet file)
and `driver` (/rhomorph/module_N/driver, one module). Each transition does the same to their
links, driver nodes and threads (DriverResources):

- configure: read the parameters, open the links (the I/O threads connect, and reconnect, on
  their own; with connect_timeout_s > 0 configure waits that long for every gateway's HELLO
  and FAILS with the reason otherwise), start the command thread. Drivers are inactive.
- activate: the drivers publish telemetry / joint states and take commands; diagnostics tick.
- deactivate: nothing is published and commands are refused; a module whose θ loop was running
  is held where it is (SERVO_HOLD), so nothing moves unsupervised.
- cleanup / shutdown: the threads stop and the links close (the fleet's driver nodes go too).

With `autostart` (default true, like nav2's lifecycle manager) the process configures and
activates itself at start, so `ros2 run`, the launch files and the tests get an active driver
as before; a configure that fails then ends the process with exit code 1 and the reason.
`autostart:=false` leaves it unconfigured for a manager (`ros2 lifecycle set <node> configure`,
or the node's lifecycle services).
"""
from __future__ import annotations

import time
import traceback
from collections.abc import Callable, Iterable, Sequence

from rclpy.lifecycle import LifecycleState, TransitionCallbackReturn
from rclpy.node import Node
from rhomorph_common.threads import CommandThread, PeriodicThread

from .driver_node import ModuleDriver
from .errors import DriverError
from .link import GatewayLink

SUCCESS, FAILURE, ERROR = (TransitionCallbackReturn.SUCCESS, TransitionCallbackReturn.FAILURE,
                           TransitionCallbackReturn.ERROR)


def await_connected(links: Iterable[GatewayLink], timeout_s: float) -> None:
    """connect_timeout_s > 0 (fail fast): DriverError naming the gateway and the reason unless
    every link connected within `timeout_s`."""
    if timeout_s <= 0.0:
        return
    deadline = time.monotonic() + timeout_s
    for link in links:
        if not link.wait_connected(max(0.0, deadline - time.monotonic())):
            raise DriverError(f"gateway {link.name}: not connected within {timeout_s:g} s "
                              f"(connect_timeout_s): {link.last_error or 'no reason known'}")


class DriverResources:
    """What configure creates and cleanup releases (links, command thread), and the thread of
    the active state (diagnostics)."""

    def __init__(self, owner: Node, links: Sequence[GatewayLink], drivers: Sequence[ModuleDriver],
                 rt_priority: int) -> None:
        self.owner = owner
        self.links = list(links)
        self.drivers = list(drivers)
        self._rt_priority = rt_priority
        self._commands: CommandThread | None = None
        self._periodic: PeriodicThread | None = None

    def open(self, connect_timeout_s: float) -> None:
        """Start the links (and wait for them, connect_timeout_s > 0: DriverError with the
        reason), then the command thread."""
        for link in self.links:
            # the links stop the moment the context does (SIGINT: node_main's ShutdownWatcher
            # runs the on_shutdown callbacks), before the peer vanishes. rclpy keeps a bound
            # method weakly: the link lives in self.links as long as it may be called.
            self.owner.context.on_shutdown(link.stop_async)
            link.start()
        await_connected(self.links, connect_timeout_s)
        self._commands = CommandThread([s for d in self.drivers for s in d.command_subscriptions],
                                       self.owner.context, logger=self.owner.get_logger(),
                                       rt_priority=self._rt_priority)
        for d in self.drivers:
            d.command_thread = self._commands
        self._commands.start()

    def activate(self, diagnostics: Callable[[], None], tick_s: float) -> None:
        """The drivers publish and take commands; `diagnostics()` every `tick_s`."""
        for d in self.drivers:
            d.set_active(True)
        self._periodic = PeriodicThread(diagnostics, tick_s, name="diagnostics", logger=self.owner.get_logger(),
                                        context=self.owner.context).start()

    def deactivate(self) -> None:
        """No more publications or commands (modules held), no diagnostics."""
        if self._periodic is not None:
            self._periodic.stop()
            self._periodic = None
        for d in self.drivers:
            d.set_active(False)

    def close(self) -> None:
        """Deactivate, stop the command thread, close the links."""
        self.deactivate()
        if self._commands is not None:
            self._commands.stop()
            self._commands = None
        for link in self.links:
            link.close()
        for d in self.drivers:
            d.command_thread = None


class Transitions:
    """Mixin for the driver processes' lifecycle nodes (before the rclpy lifecycle class in the
    bases): the transition callbacks of lifecycle.py, the same for both processes; each gives
    `_configure` (makes `_res`, the DriverResources), `_release` (closes what it made),
    `_diagnostics` (what the active state ticks) and `wants_autostart`. A transition's body is
    run, and why it failed is logged and kept (rclpy turns an exception in a transition
    callback into ERROR, unlogged)."""

    last_transition_failure = ""
    _res: DriverResources | None = None

    # ------------------------------------------------------------ what each process gives
    def _configure(self) -> None:
        """Read the parameters, make the links and drivers, `_res`, and open them."""
        raise NotImplementedError

    def _release(self) -> None:
        """Close and forget what `_configure` made (safe to call twice, or after a failed configure)."""
        raise NotImplementedError

    def _diagnostics(self) -> tuple[Callable[[], None], float]:
        """(publish one tick of diagnostics, the tick [s]) of the active state."""
        raise NotImplementedError

    def wants_autostart(self) -> bool:
        """Parameter autostart."""
        raise NotImplementedError

    # ------------------------------------------------------------ the transitions
    def on_configure(self, state: LifecycleState) -> TransitionCallbackReturn:
        return self._transition("configure", self._configure, self._release)

    def on_activate(self, state: LifecycleState) -> TransitionCallbackReturn:
        def activate() -> None:
            assert self._res is not None
            self._res.activate(*self._diagnostics())
        return self._transition("activate", activate)

    def on_deactivate(self, state: LifecycleState) -> TransitionCallbackReturn:
        return self._transition("deactivate", lambda: self._res.deactivate() if self._res else None)

    def on_cleanup(self, state: LifecycleState) -> TransitionCallbackReturn:
        return self._transition("cleanup", self._release)

    def on_shutdown(self, state: LifecycleState) -> TransitionCallbackReturn:
        return self._transition("shutdown", self._release)

    def on_error(self, state: LifecycleState) -> TransitionCallbackReturn:
        return self._transition("error recovery", self._release)

    def _transition(self, name: str, fn: Callable[[], None],
                    on_failure: Callable[[], None] | None = None) -> TransitionCallbackReturn:
        """SUCCESS, or FAILURE with the reason logged (a DriverError: its message; anything
        else: the traceback) after `on_failure()` released what `fn` had made."""
        try:
            fn()
        except DriverError as err:
            self._failed(f"{name} failed: {err}", on_failure)
            return FAILURE
        except Exception:  # noqa: BLE001 - a transition reports, it does not raise
            self._failed(f"{name} failed: {traceback.format_exc()}", on_failure)
            return FAILURE
        self.get_logger().info(f"lifecycle: {name} done")
        return SUCCESS

    def _failed(self, why: str, on_failure: Callable[[], None] | None) -> None:
        self.last_transition_failure = why
        self.get_logger().error(why)
        if on_failure is not None:
            try:
                on_failure()
            except Exception:  # noqa: BLE001 - releasing after a failure must not hide the failure
                self.get_logger().error(f"releasing after the failed transition failed: "
                                        f"{traceback.format_exc()}")

    def autostart(self) -> None:
        """configure + activate now (parameter autostart): DriverError with the reason if either fails."""
        for name in ("configure", "activate"):
            if getattr(self, f"trigger_{name}")() != SUCCESS:
                raise DriverError(self.last_transition_failure or f"{name} failed")

    def close(self, before_destroy: Callable[[], object] | None = None) -> None:
        """Release everything and destroy the node (at exit, after the executor stopped: no
        transition, the context may be gone); `before_destroy()` runs in between (the main's
        exit_if_teardown_hangs: the node's own resources are released by then)."""
        self._release()
        if before_destroy is not None:
            before_destroy()
        self.destroy_node()


__all__ = ["DriverResources", "LifecycleState", "Transitions", "await_connected", "SUCCESS", "FAILURE", "ERROR"]
