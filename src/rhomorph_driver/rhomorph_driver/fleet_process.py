"""The fleet process: a lifecycle node (/rhomorph/fleet) that makes one GatewayLink per gateway
and one ModuleDriver per module on configure, and the threads that serve them (commands on a
CommandThread, diagnostics on a PeriodicThread, parameter and lifecycle services on an
executor that sleeps otherwise); lifecycle.py says what each transition does."""
from __future__ import annotations

import gc
from collections.abc import Callable, Mapping, Sequence
from typing import Any

import rclpy
from diagnostic_msgs.msg import DiagnosticArray
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.lifecycle import LifecycleNode
from rclpy.node import Node
from rclpy.parameter import Parameter
from rhomorph_common import topics
from rhomorph_common.params import declare

from . import protocol as p
from .control import Calibration
from .diagnostics import chunks
from .driver_node import ModuleDriver
from .errors import FleetConfigError
from .fleet_config import DriverFleetConfig, fleet_slack_counts, load_driver_config
from .lifecycle import DriverResources, Transitions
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


class FleetProcess(Transitions, LifecycleNode):
    """/rhomorph/fleet, a lifecycle node: every module of a fleet file, one GatewayLink per
    gateway and one ModuleDriver per module, made on configure (see lifecycle.py)."""

    def __init__(self, context: rclpy.context.Context | None = None) -> None:
        super().__init__("fleet", namespace=topics.NAMESPACE, context=context)
        self.params = declare(self, LINK_PARAMS)
        self.command_rt_priority = int(self.params["command_rt_priority"])
        self.links: dict[str, GatewayLink] = {}
        self.drivers: dict[int, ModuleDriver] = {}
        self.config: DriverFleetConfig | None = None
        self._res: DriverResources | None = None
        self._diag_pub = self.create_publisher(DiagnosticArray, topics.DIAGNOSTICS, 10)
        self._diag_chunks: list[list[int]] = [[]]
        self._diag_next = 0
        self.diagnostics_tick_s = 0.5

    # ------------------------------------------------------------ transitions (see Transitions)
    def wants_autostart(self) -> bool:
        return bool(self.params["autostart"])

    def _diagnostics(self) -> tuple[Callable[[], None], float]:
        return self.publish_diagnostics, self.diagnostics_tick_s

    def _configure(self) -> None:
        params = self.params
        fleet_file = str(params["fleet_file"])
        if not fleet_file:
            raise FleetConfigError("parameter fleet_file is required")
        self.config = load_driver_config(fleet_file)
        slack = fleet_slack_counts(fleet_file)
        ports_file = str(params["ports_file"])
        wait_ports_file(ports_file, [g.name for g in self.config.gateways], float(params["ports_wait_s"]),
                        self.get_logger())
        wanted = [g.strip() for g in str(params["gateways"]).split(",") if g.strip()]
        known = [g.name for g in self.config.gateways]
        unknown = sorted(set(wanted) - set(known))
        if unknown:
            raise FleetConfigError(f"parameter gateways names unknown gateways {unknown} (fleet file has {known})")
        for gw in self.config.gateways:
            if wanted and gw.name not in wanted:
                continue
            link = GatewayLink(gw.name, port_candidates(gw, ports_file, ""),
                               link_config(params, gw.baud), logger=self.get_logger(),
                               peer=peer_expectation(gw, int(params["session"])))
            self.links[gw.name] = link
            for mid in gw.modules:
                self.drivers[mid] = ModuleDriver(
                    link, mid, calibration_overrides(self.config.calibration_of(mid), mid, slack[mid]),
                    context=self.context, active=False)
            link.add_telemetry_callback(self._route)
        executor = self.executor
        if executor is not None:  # their parameter services
            for drv in self.drivers.values():
                executor.add_node(drv)
        period = min((d.diagnostics_period_s for d in self.drivers.values()), default=0.5)
        # Every module once per period, DIAG_CHUNK modules per message spread over the period:
        # converting one array of 32 statuses held the GIL for milliseconds at a stretch, and a
        # command arriving meanwhile waited for it.
        self._diag_chunks = chunks(list(self.drivers))
        self._diag_next = 0
        self.diagnostics_tick_s = period / len(self._diag_chunks)
        self._res = DriverResources(self, list(self.links.values()), list(self.drivers.values()),
                                    self.command_rt_priority)
        self._res.open(float(params["connect_timeout_s"]))

    def _release(self) -> None:
        """Close what configure made: threads, links, the driver nodes."""
        if self._res is not None:
            self._res.close()
            self._res = None
        else:
            for link in self.links.values():
                link.close()
        executor = self.executor
        for drv in self.drivers.values():
            if executor is not None:
                executor.remove_node(drv)
            drv.destroy_node()
        self.links.clear()
        self.drivers.clear()
        self._diag_chunks = [[]]

    # ------------------------------------------------------------ active
    def publish_diagnostics(self) -> None:
        """One DiagnosticArray with the statuses of the next chunk of modules (every diagnostics_tick_s)."""
        chunk = self._diag_chunks[self._diag_next % len(self._diag_chunks)]
        self._diag_next = (self._diag_next + 1) % len(self._diag_chunks)
        if not chunk:
            return
        arr = DiagnosticArray()
        arr.header.stamp = self.get_clock().now().to_msg()
        arr.status = [self.drivers[m].diagnostic_status() for m in chunk]
        self._diag_pub.publish(arr)

    def _route(self, module: int, tel: p.Telemetry, t_rx: float) -> None:
        drv = self.drivers.get(module)
        if drv is not None:
            drv.on_telemetry(tel, t_rx)

    def nodes(self) -> list[Node]:
        """All nodes of this process."""
        return [self, *self.drivers.values()]


def spin(nodes: Sequence[Node], executor: SingleThreadedExecutor | None = None) -> None:
    """Spin `nodes` on an executor until shutdown: their parameter and lifecycle services only
    (commands: a CommandThread, diagnostics: a PeriodicThread, see lifecycle.py), so it sleeps
    unless a service is called."""
    if executor is None:
        executor = SingleThreadedExecutor()
        for n in nodes:
            executor.add_node(n)
    # Everything allocated so far (modules, message classes, the middleware's Python side)
    # lives until exit: move it out of the collector's reach, so a full collection, which
    # walks every tracked object, does not stall a command for milliseconds.
    gc.collect()
    gc.freeze()
    try:
        executor.spin()
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        executor.shutdown(timeout_sec=2.0)
