"""Parse the `gateways` and `calibration` sections of a fleet YAML file (pure, no rclpy).

The kinematics library parses fleet/modules/connections; this module only reads what the
driver needs, plus the module ids (to check every module has exactly one gateway).
"""
from __future__ import annotations

import json
import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import yaml
from rhomorph_kinematics.configuration import check_fleet_module_id
from rhomorph_kinematics.errors import ConfigurationFileError

from .control import Calibration
from .errors import CalibrationError, FleetConfigError

SUPPORTED_BAUDS = (115200, 250000, 500000, 1000000, 2000000)


GATEWAY_ID_MAX = 16  # characters of HELLO's gateway_id (docs/protocol.md §3)


@dataclass(frozen=True)
class GatewayConfig:
    """One radio gateway: name, serial port (device, glob, pty path or socket://host:port), baud,
    module ids; `id` is what its HELLO must announce (empty: the name), `legacy_hello` accepts a
    gateway whose HELLO has no identity block (older firmware; docs/protocol.md §5)."""

    name: str
    port: str
    baud: int
    modules: tuple[int, ...]
    id: str = ""
    legacy_hello: bool = False

    @property
    def expected_id(self) -> str:
        """The gateway_id its HELLO must carry."""
        return self.id or self.name


def check_gateway_id(text: str, what: str) -> str:
    """`text` if it can be a HELLO gateway_id (1..16 printable ASCII characters), else FleetConfigError."""
    if not 1 <= len(text) <= GATEWAY_ID_MAX or not all(" " <= ch <= "~" for ch in text):
        raise FleetConfigError(f"{what} {text!r} cannot be a gateway id: 1..{GATEWAY_ID_MAX} printable "
                               "ASCII characters (what the gateway's HELLO announces; set `id:`)")
    return text


@dataclass(frozen=True)
class DriverFleetConfig:
    """What the driver needs from a fleet file: gateways and per-module calibration."""

    gateways: tuple[GatewayConfig, ...]
    calibration: dict[int, Calibration]
    module_ids: tuple[int, ...]

    def gateway_of(self, module_id: int) -> GatewayConfig:
        """The gateway that serves `module_id`; FleetConfigError if none."""
        for gw in self.gateways:
            if module_id in gw.modules:
                return gw
        raise FleetConfigError(f"module {module_id} is not served by any gateway")

    def calibration_of(self, module_id: int) -> Calibration:
        """Calibration of `module_id` (defaults when the file has none for it)."""
        return self.calibration.get(module_id, Calibration())


def _int(value: Any, what: str) -> int:
    if isinstance(value, bool) or not isinstance(value, int):
        raise FleetConfigError(f"{what} must be an integer, got {value!r}")
    return value


def parse_driver_config(data: dict[str, Any], source: str = "<dict>") -> DriverFleetConfig:
    """Validate the driver sections of a parsed fleet file; FleetConfigError names the bad entry."""
    if not isinstance(data, dict):
        raise FleetConfigError(f"{source}: a fleet file must be a mapping")
    modules = data.get("modules")
    if not isinstance(modules, list) or not modules:
        raise FleetConfigError(f"{source}: `modules` must be a non-empty list")
    ids: list[int] = []
    for n, m in enumerate(modules):
        if not isinstance(m, dict) or "id" not in m:
            raise FleetConfigError(f"{source}: module entry {m!r} has no id")
        try:  # the same check (and message) as the kinematics' reading of the file
            ids.append(check_fleet_module_id(m["id"], f"{source}: modules[{n}].id"))
        except ConfigurationFileError as err:
            raise FleetConfigError(str(err)) from err
    if len(set(ids)) != len(ids):
        raise FleetConfigError(f"{source}: duplicate module ids in {ids}")
    gws_raw = data.get("gateways")
    if not isinstance(gws_raw, list) or not gws_raw:
        raise FleetConfigError(f"{source}: `gateways` must be a non-empty list")
    gateways: list[GatewayConfig] = []
    served: dict[int, str] = {}
    for g in gws_raw:
        if not isinstance(g, dict):
            raise FleetConfigError(f"{source}: gateway entry {g!r} is not a mapping")
        name = g.get("name")
        port = g.get("port")
        if not isinstance(name, str) or not name:
            raise FleetConfigError(f"{source}: gateway {g!r} needs a name")
        if not isinstance(port, str) or not port:
            raise FleetConfigError(f"{source}: gateway {name} needs a port")
        baud = _int(g.get("baud", 1000000), f"{source}: gateway {name} baud")
        if baud not in SUPPORTED_BAUDS:
            raise FleetConfigError(f"{source}: gateway {name} baud {baud} not one of {SUPPORTED_BAUDS}")
        mods = g.get("modules")
        if not isinstance(mods, list) or not mods:
            raise FleetConfigError(f"{source}: gateway {name} needs a non-empty module list")
        mod_ids = tuple(_int(m, f"{source}: gateway {name} module") for m in mods)
        for m in mod_ids:
            if m not in ids:
                raise FleetConfigError(f"{source}: gateway {name} lists unknown module {m}")
            if m in served:
                raise FleetConfigError(f"{source}: module {m} is on gateways {served[m]} and {name}")
            served[m] = name
        if any(gw.name == name for gw in gateways):
            raise FleetConfigError(f"{source}: duplicate gateway name {name}")
        unknown_keys = set(g) - {"name", "port", "baud", "modules", "id", "legacy_hello"}
        if unknown_keys:
            raise FleetConfigError(f"{source}: gateway {name}: unknown keys {sorted(unknown_keys)}")
        gid = g.get("id", "")
        if not isinstance(gid, str):
            raise FleetConfigError(f"{source}: gateway {name} id must be a string, got {gid!r}")
        check_gateway_id(gid or name, f"{source}: gateway {name}" + (" id" if gid else " name"))
        legacy = g.get("legacy_hello", False)
        if not isinstance(legacy, bool):
            raise FleetConfigError(f"{source}: gateway {name} legacy_hello must be true or false, got {legacy!r}")
        if any(gw.expected_id == (gid or name) for gw in gateways):
            raise FleetConfigError(f"{source}: gateway {name}: id {gid or name!r} is another gateway's too")
        gateways.append(GatewayConfig(name, port, baud, mod_ids, gid, legacy))
    missing = sorted(set(ids) - set(served))
    if missing:
        raise FleetConfigError(f"{source}: modules {missing} are not served by any gateway")
    calib: dict[int, Calibration] = {}
    for key, entry in (data.get("calibration") or {}).items():
        mid = _int(key, f"{source}: calibration key")
        if mid not in ids:
            raise FleetConfigError(f"{source}: calibration for unknown module {mid}")
        if not isinstance(entry, dict):
            raise FleetConfigError(f"{source}: calibration of module {mid} must be a mapping")
        unknown = set(entry) - {"zero_offset_count", "direction", "counts_per_turn"}
        if unknown:
            raise FleetConfigError(f"{source}: calibration of module {mid}: unknown keys {sorted(unknown)}")
        try:
            calib[mid] = Calibration(
                zero_offset_count=_int(entry.get("zero_offset_count", 0), f"module {mid} zero_offset_count"),
                direction=_int(entry.get("direction", 1), f"module {mid} direction"),
                counts_per_turn=_int(entry.get("counts_per_turn", 4096), f"module {mid} counts_per_turn"))
        except CalibrationError as err:
            raise FleetConfigError(f"{source}: calibration of module {mid}: {err}") from err
    return DriverFleetConfig(tuple(gateways), calib, tuple(ids))


def load_driver_config(path: str | Path) -> DriverFleetConfig:
    """Read and validate a fleet YAML file's driver sections."""
    try:
        data = yaml.safe_load(Path(path).read_text())
    except (OSError, yaml.YAMLError) as err:
        raise FleetConfigError(f"cannot read fleet file {path}: {err}") from err
    return parse_driver_config(data, str(path))


def fleet_slack_counts(path: str | Path) -> dict[int, float]:
    """Cable slack [servo counts] per module from the fleet file (rhomorph_kinematics reads it,
    for the planner too); FleetConfigError on a bad value."""
    from rhomorph_kinematics.configuration import load_slack_counts
    from rhomorph_kinematics.errors import KinematicsError

    try:
        return load_slack_counts(path)
    except KinematicsError as err:
        raise FleetConfigError(str(err)) from err


def read_ports_file(path: str | Path) -> dict[str, str]:
    """Gateway name -> port URL written by fake_hardware (JSON); empty if the file does not exist yet."""
    try:
        text = Path(path).read_text()
    except FileNotFoundError:
        return {}
    try:
        data = json.loads(text)
    except json.JSONDecodeError:
        return {}  # being rewritten right now; the caller retries
    return {str(k): str(v) for k, v in data.items()} if isinstance(data, dict) else {}


def write_ports_file(path: str | Path, ports: dict[str, str]) -> None:
    """Atomically write gateway name -> port URL as JSON."""
    p = Path(path)
    tmp = p.with_name(f"{p.name}.{os.getpid()}.tmp")
    tmp.write_text(json.dumps(ports, indent=1, sort_keys=True))
    tmp.replace(p)


def remove_ports_file(path: str | Path, ports: dict[str, str]) -> bool:
    """Remove the ports file if it still lists `ports` (what we wrote; not a successor's); True if removed."""
    if read_ports_file(path) != ports:
        return False
    Path(path).unlink(missing_ok=True)
    return True
