"""The driver package's executables: `fleet` (every module of a fleet file in one process) and
`driver` (one module, its own link). Both are lifecycle nodes (lifecycle.py) that configure
and activate themselves unless started with `autostart:=false`."""
from __future__ import annotations

import sys
from collections.abc import Callable

import rclpy
from rclpy.executors import SingleThreadedExecutor
from rhomorph_common.shutdown import exit_code_in_flight, exit_if_teardown_hangs, node_main

from .driver_process import DriverProcess, driver_overrides
from .errors import DriverError
from .fleet_process import FleetProcess, spin


def _serve(args: list[str] | None, make: Callable[[], FleetProcess | DriverProcess], logger: str) -> None:
    """Both executables: make the lifecycle node, configure + activate it (autostart), serve it
    until SIGINT; a DriverError (bad parameters, a configure that failed) ends the process with
    exit code 1 and the reason; the node is released and destroyed in any case."""
    sys.setswitchinterval(0.0002)  # hand the GIL over sooner: lower command latency under telemetry load
    node: FleetProcess | DriverProcess | None = None
    with node_main(args):
        try:
            node = make()
            executor = SingleThreadedExecutor()
            executor.add_node(node)  # before configure, which adds the fleet's driver nodes to it
            if node.wants_autostart():
                node.autostart()
            spin([node], executor)
        except DriverError as err:
            rclpy.logging.get_logger(logger).fatal(str(err))
            sys.exit(1)
        finally:
            if node is not None:
                code = exit_code_in_flight()  # here: close() runs no except clause of its own
                node.close(before_destroy=lambda: exit_if_teardown_hangs(code))


def main_fleet(args: list[str] | None = None) -> None:
    """`fleet --ros-args -p fleet_file:=F [-p ports_file:=P] [-p autostart:=false]`: every
    module of a fleet file in one process (lifecycle node /rhomorph/fleet)."""
    _serve(args, FleetProcess, "rhomorph_fleet")


def main_driver(args: list[str] | None = None) -> None:
    """`driver --ros-args -p module_id:=N (-p port:=URL | -p fleet_file:=F) [-p autostart:=false]`:
    one module, its own link (lifecycle node /rhomorph/module_N/driver)."""
    _serve(args, lambda: DriverProcess(*driver_overrides(sys.argv if args is None else args)), "rhomorph_driver")
