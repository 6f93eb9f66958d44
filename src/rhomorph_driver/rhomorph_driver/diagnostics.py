"""Diagnostics policy of a module driver: which level and message its state earns (pure).

Levels are diagnostic_msgs/DiagnosticStatus's (OK 0, WARN 1, ERROR 2, STALE 3), as bytes,
the message field's type. The fleet process publishes DIAG_CHUNK module statuses per
DiagnosticArray, spread over the diagnostics period.
"""
from __future__ import annotations

import math

from . import protocol as p

OK, WARN, ERROR, STALE = b"\x00", b"\x01", b"\x02", b"\x03"
DIAG_CHUNK = 8  # module statuses per DiagnosticArray of a fleet process


def module_level(*, connected: bool, gateway: str, last_error: str, tel: p.Telemetry | None, stale: bool,
                 age_s: float, failed: str, low_battery_v: float, quality: float, refusals: int,
                 last_refusal: str) -> tuple[bytes, str]:
    """(level, message) of a module's diagnostics, the most serious condition first."""
    if not connected:
        return ERROR, f"gateway {gateway} not connected: {last_error}"
    if tel is None or stale:
        return STALE, f"no telemetry for {age_s:.2f} s"
    if tel.flags & (p.FLAG_ENCODER | p.FLAG_SERVO_STALL | p.FLAG_MAGNET):
        return ERROR, f"module fault flags 0x{tel.flags:x}"
    if failed:
        return WARN, failed
    if tel.battery_mv / 1000.0 < low_battery_v or tel.flags & p.FLAG_LOW_BATTERY:
        return WARN, f"battery low ({tel.battery_mv / 1000:.2f} V)"
    if math.isfinite(quality) and quality < 0.5:
        return WARN, f"radio quality {quality:.2f}"
    if refusals:
        return WARN, f"{refusals} command(s) refused; last: {last_refusal}"
    return OK, "ok"


def chunks(module_ids: list[int], size: int = DIAG_CHUNK) -> list[list[int]]:
    """The modules in groups of `size`, one DiagnosticArray each ([[]] for no module)."""
    ids = sorted(module_ids)
    return [ids[k:k + size] for k in range(0, len(ids), size)] or [[]]
