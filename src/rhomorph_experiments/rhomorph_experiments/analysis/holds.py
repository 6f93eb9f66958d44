"""Steady holds: time windows in which every module's measured θ stays put (rad, ns)."""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..errors import AnalysisError
from .bagdata import TelemetrySeries

STEADY_SETTLE_S = 0.5   # a sample counts as steady when θ stayed put this long before it ...
STEADY_DEG = 0.3        # ... within this span (every module)


@dataclass
class Hold:
    """A steady window: sample times (ns) inside it and the mean measured θ per module [rad]."""

    index: int
    start_ns: int                 # first steady sample minus the settle window
    end_ns: int
    times: list[int]
    thetas: dict[int, float]


def theta_at(series: TelemetrySeries, t_ns: int) -> float:
    """Latest measured θ [rad] at or before t_ns (NaN before the first sample)."""
    i = int(np.searchsorted(series.t_ns, t_ns, side="right")) - 1
    return float(series.theta[i]) if i >= 0 else float("nan")


def is_steady(series: TelemetrySeries, t_ns: int, settle_ns: int, steady_rad: float,
              guard_ns: int = 100_000_000) -> bool:
    """Whether θ stayed within steady_rad over [t - settle, t + guard] (measured on both sides).

    The guard after t drops samples taken just as a move starts, when the camera already sees
    motion the last telemetry before t does not show yet.
    """
    lo = int(np.searchsorted(series.t_ns, t_ns - settle_ns, side="left"))
    hi = int(np.searchsorted(series.t_ns, t_ns + guard_ns, side="right"))
    if lo == 0 or hi >= len(series.t_ns) or hi - lo < 2:
        return False
    window = series.theta[lo - 1:hi]
    return float(window.max() - window.min()) <= steady_rad


def find_holds(telemetry: dict[int, TelemetrySeries], modules: list[int], times: list[int],
               settle_s: float = STEADY_SETTLE_S, steady_deg: float = STEADY_DEG, group_deg: float = 1.0,
               max_gap_s: float = 1.0) -> list[Hold]:
    """Group the sample `times` at which all `modules` are steady into holds of one configuration.

    A new hold starts when some θ differs from the hold's first by more than group_deg or when
    no steady sample came for max_gap_s.
    """
    missing = [m for m in modules if m not in telemetry]
    if missing:
        raise AnalysisError(f"no telemetry recorded for modules {missing}")
    settle_ns = int(settle_s * 1e9)
    steady = np.radians(steady_deg)
    group = np.radians(group_deg)
    holds: list[Hold] = []
    cur: list[tuple[int, dict[int, float]]] = []

    def close() -> None:
        if cur:
            th = {m: float(np.mean([c[1][m] for c in cur])) for m in modules}
            holds.append(Hold(len(holds), cur[0][0] - settle_ns, cur[-1][0], [c[0] for c in cur], th))
            cur.clear()
    for t in sorted(times):
        if not all(is_steady(telemetry[m], t, settle_ns, steady) for m in modules):
            continue
        th = {m: theta_at(telemetry[m], t) for m in modules}
        if cur and (t - cur[-1][0] > max_gap_s * 1e9
                    or any(abs(th[m] - cur[0][1][m]) > group for m in modules)):
            close()
        cur.append((t, th))
    close()
    return holds
