"""Which device a gateway link opens (override, ports file written by fake_hardware, or the fleet
file) and which gateway it must find there (the peer expectation its HELLO is checked against)."""
from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from typing import Any

from .fleet_config import GatewayConfig, read_ports_file
from .peer import PeerExpectation


def port_candidates(gw: GatewayConfig, ports_file: str, override: str) -> Callable[[], list[str]]:
    """A callable giving the port candidates of a gateway, re-evaluated on every reconnect:
    the `port` override, else (with a ports file) the ports file's entry and nothing else, else the
    fleet file's port (comma-separated candidates: devices, globs, pty paths, socket://host:port).

    With a ports file the fleet file's port is never tried: it names the real gateway's device
    (/dev/ttyUSB0), which a fake-hardware fleet was not given (issue 14.2). A gateway the ports
    file does not list (yet, or any more: its fake hardware stopped) has no candidate."""
    def resolve() -> list[str]:
        if override:
            return [c.strip() for c in override.split(",") if c.strip()]
        if ports_file:
            port = read_ports_file(ports_file).get(gw.name)
            return [port] if port else []
        return [c.strip() for c in gw.port.split(",") if c.strip()]
    return resolve


def peer_expectation(gw: GatewayConfig, session: int, gateway_id: str = "") -> PeerExpectation:
    """What the HELLO behind `gw`'s port must show: its id (`gateway_id` overrides the fleet
    file's), the session token (0: a real gateway) and its modules."""
    return PeerExpectation(gateway_id or gw.expected_id, session, gw.modules, gw.legacy_hello)


def wait_ports_file(path: str, names: Sequence[str], timeout: float, logger: Any) -> None:
    """Wait (deadline) until the ports file lists every gateway; warn and continue otherwise."""
    if not path:
        return
    logger.info(f"gateway ports from {path}")
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        ports = read_ports_file(path)
        if all(n in ports for n in names):
            return
        time.sleep(0.05)
    logger.warning(f"ports file {path} does not list {list(names)} after {timeout:.1f} s; "
                   "the links keep retrying")
