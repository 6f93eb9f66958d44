"""Discussion figure: servo strokes forward / reverse and total cable length against θ.

From one module's telemetry: θ [rad] and the servo's multi-turn position [counts]. Motion
with dθ/dt above a threshold is forward (θ increasing) or reverse; each is binned by θ and the
median servo position per bin is its stroke. The forward-reverse offset is the cable slack
(the paper: about 1500 counts, 131° of servo). Cable length is the model L(θ) = 4a·cos(θ/2).
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from rhomorph_kinematics.mechanics import cable_length_mm

from ..errors import AnalysisError
from .bagdata import TelemetrySeries

COUNTS_PER_TURN = 4096


@dataclass
class CableResult:
    """Bin centres θ [deg], strokes [counts, relative to the 90° mid-stroke], cable length [mm], offset."""

    module: int
    theta_deg: np.ndarray
    forward: np.ndarray            # NaN where no forward motion crossed the bin
    reverse: np.ndarray
    cable_mm: np.ndarray
    offset_counts: float           # median over bins with both directions of (reverse - forward)
    offset_servo_deg: float
    samples_forward: int
    samples_reverse: int


def cable_strokes(series: TelemetrySeries, bin_deg: float = 1.0, min_speed_deg_s: float = 3.0,
                  smooth: int = 3) -> CableResult:
    """Split one module's motion by direction and bin the servo position by θ."""
    if len(series.t_ns) < 10:
        raise AnalysisError(f"module {series.module}: too little telemetry ({len(series.t_ns)} samples)")
    t = (series.t_ns - series.t_ns[0]) / 1e9
    th = np.degrees(series.theta)
    k = max(1, smooth)
    # moving average, edges padded with the end values (no artificial slope at the ends)
    th_s = np.convolve(np.pad(th, (k // 2, k - 1 - k // 2), mode="edge"), np.ones(k) / k, mode="valid")
    rate = np.gradient(th_s, t)
    fwd = rate > min_speed_deg_s
    rev = rate < -min_speed_deg_s
    if not fwd.any() or not rev.any():
        raise AnalysisError(f"module {series.module}: the telemetry needs motion in both directions")
    lo = math.floor(th.min() / bin_deg) * bin_deg
    hi = math.ceil(th.max() / bin_deg) * bin_deg
    edges = np.arange(lo, hi + bin_deg, bin_deg)
    centres = (edges[:-1] + edges[1:]) / 2
    idx = np.digitize(th, edges) - 1

    def binned(mask: np.ndarray) -> np.ndarray:
        out = np.full(len(centres), np.nan)
        for b in range(len(centres)):
            sel = mask & (idx == b)
            if sel.any():
                out[b] = float(np.median(series.servo[sel]))
        return out
    f, r = binned(fwd), binned(rev)
    both = ~np.isnan(f) & ~np.isnan(r)
    if not both.any():
        raise AnalysisError(f"module {series.module}: forward and reverse motion cover no common θ bin")
    offset = float(np.median(r[both] - f[both]))
    ref_bin = int(np.argmin(np.where(both, np.abs(centres - 90.0), np.inf)))
    ref = (f[ref_bin] + r[ref_bin]) / 2
    cable = np.array([cable_length_mm(math.radians(c)) for c in centres])
    return CableResult(series.module, centres, f - ref, r - ref, cable, offset,
                       offset * 360.0 / COUNTS_PER_TURN, int(fwd.sum()), int(rev.sum()))
