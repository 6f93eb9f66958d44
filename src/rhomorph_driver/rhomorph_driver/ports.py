"""Port resolution of a gateway link: override, ports file (written by fake_hardware) or fleet file."""
from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from typing import Any

from .fleet_config import GatewayConfig, read_ports_file


def port_candidates(gw: GatewayConfig, ports_file: str, override: str) -> Callable[[], list[str]]:
    """A callable giving the port candidates of a gateway, re-evaluated on every reconnect:
    the `port` override, else the ports file's entry, else the fleet file's port (comma-separated
    candidates: devices, globs, pty paths, socket://host:port)."""
    def resolve() -> list[str]:
        if override:
            return [c.strip() for c in override.split(",") if c.strip()]
        if ports_file:
            port = read_ports_file(ports_file).get(gw.name)
            if port:
                return [port]
        return [c.strip() for c in gw.port.split(",") if c.strip()]
    return resolve


def wait_ports_file(path: str, names: Sequence[str], timeout: float, logger: Any) -> None:
    """Wait (deadline) until the ports file lists every gateway; warn and continue otherwise."""
    if not path:
        return
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        ports = read_ports_file(path)
        if all(n in ports for n in names):
            return
        time.sleep(0.05)
    logger.warning(f"ports file {path} does not list {list(names)} after {timeout:.1f} s; "
                   "the links keep retrying")
