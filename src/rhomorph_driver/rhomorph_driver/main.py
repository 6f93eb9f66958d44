"""The driver package's executables: `fleet` (every module of a fleet file in one process) and
`driver` (one module, its own link). Both are lifecycle nodes (lifecycle.py) that configure
and activate themselves unless started with `autostart:=false`."""
from __future__ import annotations

import sys

import rclpy
from rclpy.executors import SingleThreadedExecutor
from rhomorph_common.shutdown import node_main

from .driver_process import DriverProcess, driver_overrides
from .errors import DriverError
from .fleet_process import FleetProcess, spin


def main_fleet(args: list[str] | None = None) -> None:
    """`fleet --ros-args -p fleet_file:=F [-p ports_file:=P] [-p autostart:=false]`: every
    module of a fleet file in one process (lifecycle node /rhomorph/fleet)."""
    sys.setswitchinterval(0.0002)  # hand the GIL over sooner: lower command latency under telemetry load
    fleet: FleetProcess | None = None
    with node_main(args):
        try:
            fleet = FleetProcess()
            executor = SingleThreadedExecutor()
            executor.add_node(fleet)  # before configure, which adds the driver nodes to it
            if fleet.params["autostart"]:
                fleet.autostart()
            spin([fleet], executor)
        except DriverError as err:
            rclpy.logging.get_logger("rhomorph_fleet").fatal(str(err))
            sys.exit(1)
        finally:
            if fleet is not None:
                fleet.close()


def main_driver(args: list[str] | None = None) -> None:
    """`driver --ros-args -p module_id:=N (-p port:=URL | -p fleet_file:=F) [-p autostart:=false]`:
    one module, its own link (lifecycle node /rhomorph/module_N/driver)."""
    sys.setswitchinterval(0.0002)
    node: DriverProcess | None = None
    with node_main(args):
        try:
            mid, overrides = driver_overrides(sys.argv if args is None else args)
            node = DriverProcess(mid, overrides)
            if node.link_params["autostart"]:
                node.autostart()
            spin([node])
        except DriverError as err:
            rclpy.logging.get_logger("rhomorph_driver").fatal(str(err))
            sys.exit(1)
        finally:
            if node is not None:
                node.close()
