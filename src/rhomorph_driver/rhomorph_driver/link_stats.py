"""A link's counters and its command-latency statistics: quantiles and a histogram whose bins
links can pool (pure, no rclpy)."""
from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass, field


@dataclass
class LinkStatistics:
    """Counters of a link since it was created."""

    bytes_tx: int = 0
    bytes_rx: int = 0
    frames_rx: int = 0
    telemetry_rx: int = 0
    telemetry_duplicates: int = 0
    commands_sent: int = 0
    commands_acked: int = 0
    commands_failed: int = 0
    command_resends: int = 0
    nacks: int = 0
    ack_duplicates: int = 0
    connects: int = 0
    disconnects: int = 0
    gateway_resets: int = 0
    commands_dropped_on_reset: int = 0  # queued / in flight at a link loss or gateway reset: not replayed
    latencies_s: deque[float] = field(default_factory=lambda: deque(maxlen=20000))
    direct_latencies_s: deque[float] = field(default_factory=lambda: deque(maxlen=20000))
    deferred_writes: int = 0


def quantiles(values: deque[float]) -> tuple[int, float, float]:
    """(count, median, p99) of `values`."""
    lat = sorted(values)
    if not lat:
        return 0, math.nan, math.nan
    return len(lat), lat[len(lat) // 2], lat[min(len(lat) - 1, math.ceil(0.99 * len(lat)) - 1)]


LATENCY_BIN_S = 50e-6  # latency histogram: 50 µs bins up to 5 ms, then one bin per ms up to 50 ms


def latency_bin(seconds: float) -> int:
    """Histogram bin of a latency: 0..99 are 50 µs wide (0-5 ms), 100..144 one ms wide, 145 = 50 ms or more."""
    if seconds < 100 * LATENCY_BIN_S:
        return max(0, int(seconds / LATENCY_BIN_S))
    return min(145, 100 + int((seconds - 100 * LATENCY_BIN_S) / 1e-3))


def latency_bin_upper_s(index: int) -> float:
    """Upper edge of a latency histogram bin [s] (inf for the last)."""
    if index < 100:
        return (index + 1) * LATENCY_BIN_S
    return math.inf if index >= 145 else 100 * LATENCY_BIN_S + (index - 99) * 1e-3


def histogram_quantile(hist: dict[int, int], q: float) -> float:
    """Upper edge [s] of the bin holding quantile q of a latency histogram (conservative); nan if empty."""
    total = sum(hist.values())
    if not total:
        return math.nan
    rank = math.ceil(q * total)
    seen = 0
    for index in sorted(hist):
        seen += hist[index]
        if seen >= rank:
            return latency_bin_upper_s(index)
    return math.inf
