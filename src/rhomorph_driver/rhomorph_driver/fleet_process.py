"""The fleet process: one GatewayLink per gateway, one ModuleDriver per module, and the threads
that serve them (commands on a CommandThread, diagnostics on a PeriodicThread, parameter
services on an executor that sleeps otherwise)."""
from __future__ import annotations

import gc
import time
from collections.abc import Callable, Iterable, Mapping, Sequence
from typing import Any

import rclpy
from diagnostic_msgs.msg import DiagnosticArray
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.node import Node
from rclpy.parameter import Parameter
from rhomorph_common import topics
from rhomorph_common.params import declare
from rhomorph_common.threads import CommandThread, PeriodicThread

from . import protocol as p
from .control import Calibration
from .diagnostics import chunks
from .driver_node import ModuleDriver
from .errors import DriverError, FleetConfigError
from .fleet_config import DriverFleetConfig, fleet_slack_counts, load_driver_config
from .link import GatewayLink, LinkConfig
from .params import LINK_PARAMS
from .ports import peer_expectation, port_candidates, wait_ports_file


def link_config(params: Mapping[str, Any], baud: int) -> LinkConfig:
    """The link's timing from the LINK_PARAMS values."""
    return LinkConfig(baud=baud, hello_timeout_s=float(params["hello_timeout_s"]),
                      ack_timeout_s=float(params["ack_timeout_s"]),
                      command_timeout_s=float(params["command_timeout_s"]),
                      telemetry_period_ms=int(params["telemetry_period_ms"]))


def calibration_overrides(cal: Calibration, module_id: int, slack_counts: float | None = None) -> list[Parameter]:
    """The parameters that give a driver node its module id and the fleet file's calibration
    (and its cable slack, the value the planner's morph timing uses too)."""
    slack = [] if slack_counts is None else [Parameter("slack_counts", value=float(slack_counts))]
    return slack + [Parameter("module_id", value=module_id),
            Parameter("zero_offset_count", value=cal.zero_offset_count),
            Parameter("direction", value=cal.direction),
            Parameter("counts_per_turn", value=cal.counts_per_turn)]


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


class FleetProcess:
    """Every module of a fleet file: one GatewayLink per gateway and one ModuleDriver per module."""

    def __init__(self, context: rclpy.context.Context | None = None) -> None:
        self.manager = Node("fleet", namespace=topics.NAMESPACE, context=context)
        params = declare(self.manager, LINK_PARAMS)
        self.command_rt_priority = int(params["command_rt_priority"])
        fleet_file = str(params["fleet_file"])
        if not fleet_file:
            raise FleetConfigError("parameter fleet_file is required")
        self.config: DriverFleetConfig = load_driver_config(fleet_file)
        slack = fleet_slack_counts(fleet_file)
        ports_file = str(params["ports_file"])
        wait_ports_file(ports_file, [g.name for g in self.config.gateways], float(params["ports_wait_s"]),
                        self.manager.get_logger())

        self.links: dict[str, GatewayLink] = {}
        self.drivers: dict[int, ModuleDriver] = {}
        wanted = [g.strip() for g in str(params["gateways"]).split(",") if g.strip()]
        known = [g.name for g in self.config.gateways]
        unknown = sorted(set(wanted) - set(known))
        if unknown:
            raise FleetConfigError(f"parameter gateways names unknown gateways {unknown} (fleet file has {known})")
        for gw in self.config.gateways:
            if wanted and gw.name not in wanted:
                continue
            link = GatewayLink(gw.name, port_candidates(gw, ports_file, ""),
                               link_config(params, gw.baud), logger=self.manager.get_logger(),
                               peer=peer_expectation(gw, int(params["session"])))
            self.links[gw.name] = link
            # the links stop the moment the context does (SIGINT), before the peer vanishes
            self.manager.context.on_shutdown(link.stop_async)
            for mid in gw.modules:
                drv = ModuleDriver(link, mid, calibration_overrides(self.config.calibration_of(mid), mid, slack[mid]),
                                   context=context)
                self.drivers[mid] = drv
            link.add_telemetry_callback(self._route)
        self._diag_pub = self.manager.create_publisher(DiagnosticArray, topics.DIAGNOSTICS, 10)
        period = min((d.diagnostics_period_s for d in self.drivers.values()), default=0.5)
        # Every module once per period, DIAG_CHUNK modules per message spread over the period:
        # converting one array of 32 statuses held the GIL for milliseconds at a stretch, and a
        # command arriving meanwhile waited for it.
        self._diag_chunks = chunks(list(self.drivers))
        self._diag_next = 0
        self.diagnostics_tick_s = period / len(self._diag_chunks)
        for link in self.links.values():
            link.start()
        await_connected(self.links.values(), float(params["connect_timeout_s"]))  # type: ignore[arg-type]

    def publish_diagnostics(self) -> None:
        """One DiagnosticArray with the statuses of the next chunk of modules (every diagnostics_tick_s)."""
        chunk = self._diag_chunks[self._diag_next]
        self._diag_next = (self._diag_next + 1) % len(self._diag_chunks)
        if not chunk:
            return
        arr = DiagnosticArray()
        arr.header.stamp = self.manager.get_clock().now().to_msg()
        arr.status = [self.drivers[m].diagnostic_status() for m in chunk]
        self._diag_pub.publish(arr)

    def _route(self, module: int, tel: p.Telemetry, t_rx: float) -> None:
        drv = self.drivers.get(module)
        if drv is not None:
            drv.on_telemetry(tel, t_rx)

    def nodes(self) -> list[Node]:
        """All nodes of this process."""
        return [self.manager, *self.drivers.values()]

    def close(self) -> None:
        """Stop the links and destroy the nodes."""
        for link in self.links.values():
            link.close()
        for n in self.nodes():
            n.destroy_node()


def spin(nodes: Sequence[Node], drivers: Sequence[ModuleDriver], diagnostics: Callable[[], None],
          diagnostics_tick_s: float, rt_priority: int = 0) -> None:
    """Spin until shutdown: the drivers' commands on a CommandThread, `diagnostics()` every
    `diagnostics_tick_s` on a PeriodicThread, the rest (parameter services) on an executor,
    which therefore sleeps unless a service is called."""
    commands = CommandThread([s for d in drivers for s in d.command_subscriptions], nodes[0].context,
                             logger=nodes[0].get_logger(), rt_priority=rt_priority)
    periodic = PeriodicThread(diagnostics, diagnostics_tick_s, name="diagnostics", logger=nodes[0].get_logger(),
                              context=nodes[0].context)
    for d in drivers:
        d.command_thread = commands
    executor = SingleThreadedExecutor()
    for n in nodes:
        executor.add_node(n)
    # Everything allocated so far (modules, message classes, the middleware's Python side)
    # lives until exit: move it out of the collector's reach, so a full collection, which
    # walks every tracked object, does not stall a command for milliseconds.
    gc.collect()
    gc.freeze()
    commands.start()
    periodic.start()
    try:
        executor.spin()
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        periodic.stop()
        commands.stop()
        executor.shutdown(timeout_sec=2.0)
