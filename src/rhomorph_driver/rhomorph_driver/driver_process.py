"""The single-module driver process: /rhomorph/module_N/driver as a lifecycle node that opens
its own link on configure (see lifecycle.py for what each transition does)."""
from __future__ import annotations

from collections.abc import Callable, Sequence

import rclpy
from rclpy.lifecycle import LifecycleNodeMixin
from rclpy.parameter import Parameter

from .driver_node import ModuleDriver
from .errors import FleetConfigError
from .fleet_config import GatewayConfig, fleet_slack_counts, load_driver_config
from .fleet_process import calibration_overrides, link_config
from .lifecycle import DriverResources, Transitions
from .link import GatewayLink
from .ports import peer_expectation, port_candidates


def cli_parameters(args: Sequence[str]) -> dict[str, str]:
    """The `-p name:=value` / `--param name:=value` pairs among the ROS arguments, as strings.

    The single driver's node lives in its module's namespace, so module_id must be known
    before the node exists (the driver's main used to make a node only to read it); and a
    fleet file's calibration overrides the command line's, as parameter overrides given to the
    node at construction. Both come from here; the node still declares every parameter as
    usual, and configure refuses a module_id from elsewhere (a parameter file) that disagrees
    with the namespace."""
    found: dict[str, str] = {}
    ros = False
    it = iter(args)
    for arg in it:
        if arg == "--ros-args":
            ros = True
        elif arg == "--":
            ros = False
        elif ros and arg in ("-p", "--param"):
            name, sep, value = next(it, "").partition(":=")
            if sep:
                found[name] = value
    return found


def driver_overrides(args: Sequence[str]) -> tuple[int, list[Parameter]]:
    """(module id, parameter overrides) of a `driver` command line: the fleet file's
    calibration and slack for that module if `fleet_file` is given (FleetConfigError if the
    module id is not an integer or the fleet file is bad)."""
    given = cli_parameters(args)
    try:
        mid = int(given.get("module_id", "1"))
    except ValueError:
        raise FleetConfigError(f"module_id:={given['module_id']} is not an integer") from None
    fleet_file = given.get("fleet_file", "")
    if not fleet_file:
        return mid, []
    cfg = load_driver_config(fleet_file)
    cfg.gateway_of(mid)  # the module must be in the file
    return mid, calibration_overrides(cfg.calibration_of(mid), mid, fleet_slack_counts(fleet_file).get(mid))


class DriverProcess(Transitions, LifecycleNodeMixin, ModuleDriver):
    """One module with its own GatewayLink: `driver --ros-args -p module_id:=N (-p port:=URL |
    -p fleet_file:=F)`. The port, the fleet file and the link's timing are read on configure."""

    def __init__(self, module_id: int, parameter_overrides: Sequence[Parameter] = (),
                 context: rclpy.context.Context | None = None) -> None:
        ModuleDriver.__init__(self, None, module_id, parameter_overrides, declare_link_params=True,
                              context=context, active=False)
        LifecycleNodeMixin.__init__(self)
        self.namespace_module_id = module_id
        self._res: DriverResources | None = None
        self._own_link: GatewayLink | None = None

    # ------------------------------------------------------------ transitions (see Transitions)
    def wants_autostart(self) -> bool:
        return bool(self.link_params["autostart"])

    def _diagnostics(self) -> tuple[Callable[[], None], float]:
        return self.publish_diagnostics, self.diagnostics_period_s

    def _configure(self) -> None:
        lp = self.link_params
        mid = self.module_id
        if mid != self.namespace_module_id:
            raise FleetConfigError(f"parameter module_id is {mid} but the node was made for module "
                                   f"{self.namespace_module_id} (give it as -p module_id:=N on the command line)")
        baud = int(lp["baud"])
        if lp["fleet_file"]:  # its calibration came as parameter overrides (driver_overrides)
            gw = load_driver_config(str(lp["fleet_file"])).gateway_of(mid)
            baud = gw.baud
        elif lp["port"] and lp["gateway_id"]:
            gw = GatewayConfig("gw", str(lp["port"]), baud, (mid,))
        else:
            raise FleetConfigError("set parameter fleet_file, or port and gateway_id (the id its HELLO "
                                   "must announce)")
        link = GatewayLink(gw.name, port_candidates(gw, str(lp["ports_file"]), str(lp["port"])),
                           link_config(lp, baud), logger=rclpy.logging.get_logger("rhomorph_driver.link"),
                           peer=peer_expectation(gw, int(lp["session"]), str(lp["gateway_id"])))
        link.add_telemetry_callback(lambda m, t, r: self.on_telemetry(t, r) if m == self.module_id else None)
        self.attach(link)
        self._own_link = link
        self._res = DriverResources(self, [link], [self], int(lp["command_rt_priority"]))
        self._res.open(float(lp["connect_timeout_s"]))

    def _release(self) -> None:
        if self._res is not None:
            self._res.close()
            self._res = None
        elif self._own_link is not None:
            self._own_link.close()
        self._own_link = None
        self.detach()
