"""The driver package's executables: `fleet` (every module of a fleet file in one process) and
`driver` (one module, its own link)."""
from __future__ import annotations

import sys

import rclpy
from rclpy.node import Node
from rclpy.parameter import Parameter
from rhomorph_common.params import declare
from rhomorph_common.shutdown import node_main

from .driver_node import ModuleDriver
from .errors import DriverError, FleetConfigError
from .fleet_config import GatewayConfig, fleet_slack_counts, load_driver_config
from .fleet_process import FleetProcess, await_connected, calibration_overrides, link_config, spin
from .link import GatewayLink
from .params import LINK_PARAMS
from .ports import peer_expectation, port_candidates


def main_fleet(args: list[str] | None = None) -> None:
    """`fleet --ros-args -p fleet_file:=F [-p ports_file:=P]`: every module of a fleet file in one process."""
    sys.setswitchinterval(0.0002)  # hand the GIL over sooner: lower command latency under telemetry load
    fleet: FleetProcess | None = None
    with node_main(args):
        try:
            fleet = FleetProcess()
            spin(fleet.nodes(), list(fleet.drivers.values()), fleet.publish_diagnostics, fleet.diagnostics_tick_s,
                 fleet.command_rt_priority)
        except DriverError as err:
            rclpy.logging.get_logger("rhomorph_fleet").fatal(str(err))
            sys.exit(1)
        finally:
            if fleet is not None:
                fleet.close()


def main_driver(args: list[str] | None = None) -> None:
    """`driver --ros-args -p module_id:=N (-p port:=URL | -p fleet_file:=F)`: one module, its own link."""
    sys.setswitchinterval(0.0002)
    node: ModuleDriver | None = None
    link: GatewayLink | None = None
    with node_main(args):
        try:
            probe = Node("driver_setup")
            lp = declare(probe, LINK_PARAMS)
            mid = int(probe.declare_parameter("module_id", 1).value)
            probe.destroy_node()
            overrides: list[Parameter] = []
            baud = int(lp["baud"])
            if lp["fleet_file"]:
                cfg = load_driver_config(str(lp["fleet_file"]))
                gw = cfg.gateway_of(mid)
                baud = gw.baud
                overrides = calibration_overrides(cfg.calibration_of(mid), mid,
                                                  fleet_slack_counts(str(lp["fleet_file"])).get(mid))
            elif lp["port"] and lp["gateway_id"]:
                gw = GatewayConfig("gw", str(lp["port"]), baud, (mid,))
            else:
                raise FleetConfigError("set parameter fleet_file, or port and gateway_id (the id its HELLO "
                                       "must announce)")
            link = GatewayLink(gw.name, port_candidates(gw, str(lp["ports_file"]), str(lp["port"])),
                               link_config(lp, baud), logger=rclpy.logging.get_logger("rhomorph_driver.link"),
                               peer=peer_expectation(gw, int(lp["session"]), str(lp["gateway_id"])))
            node = ModuleDriver(link, mid, overrides, declare_link_params=True)
            drv = node
            link.add_telemetry_callback(lambda m, t, r: drv.on_telemetry(t, r) if m == drv.module_id else None)
            link.start()
            await_connected([link], float(lp["connect_timeout_s"]))
            spin([node], [node], node.publish_diagnostics, node.diagnostics_period_s,
                  int(lp["command_rt_priority"]))
        except DriverError as err:
            rclpy.logging.get_logger("rhomorph_driver").fatal(str(err))
            sys.exit(1)
        finally:
            if link is not None:
                link.close()
            if node is not None:
                node.destroy_node()
