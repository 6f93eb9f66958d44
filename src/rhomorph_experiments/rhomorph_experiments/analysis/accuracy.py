"""Experiment 1: kinematic accuracy of the chain form (paper Sec. V-B).

For each steady configuration, the end module's E1∩E2 intersection (tree vertex V2) computed
by forward kinematics from the measured θ (encoders) is compared with the same point seen by
the camera: the end module's measured frame {O_e} (ground truth PoseArray) plus the vertex's
position in that frame for the true σ (the simulator's θ from /rhomorph/ground_truth_latches
taken in the same hold; the encoder θ where no such message exists). Units: mm, rad.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from rhomorph_kinematics.configuration import Configuration
from rhomorph_kinematics.tree import KinematicTree

from ..errors import AnalysisError
from .bagdata import ConfigSample, GroundTruthSample, TelemetrySeries
from .geometry import local_vertices, to_base
from .holds import STEADY_DEG, STEADY_SETTLE_S, find_holds, theta_at


@dataclass
class AccuracyRow:
    """One configuration: mean θ per module [deg], samples, mean and RMS error of V2 [mm]."""

    index: int
    thetas_deg: dict[int, float]
    samples: int
    fk_xy: tuple[float, float]
    measured_xy: tuple[float, float]
    mean_dx: float
    mean_dy: float
    rmse_x: float
    rmse_y: float
    sigma_source: str                  # "ground_truth_latches" or "encoder"


@dataclass
class AccuracyResult:
    """Per-configuration rows, every sample's error (N,2) [mm], overall RMSE x / y [mm]."""

    end_module: int
    rows: list[AccuracyRow]
    errors: np.ndarray
    rmse_x: float
    rmse_y: float
    config: Configuration
    holds_thetas: list[dict[int, float]]


def end_module_of(tree: KinematicTree) -> int:
    """The module farthest from the root (largest id among equals)."""
    return max(tree.order, key=lambda m: (len(tree.path_to_root(m)), m))


def _true_theta(latches: list[ConfigSample], module: int, start_ns: int, end_ns: int) -> float | None:
    inside = [s for s in latches if start_ns <= s.t_ns <= end_ns and module in s.config.modules]
    return inside[-1].config.modules[module].theta if inside else None


def chain_accuracy(config: Configuration, telemetry: dict[int, TelemetrySeries],
                   ground_truth: list[GroundTruthSample], latches: list[ConfigSample] | None = None,
                   end_module: int | None = None, settle_s: float = STEADY_SETTLE_S, steady_deg: float = STEADY_DEG,
                   min_samples: int = 3) -> AccuracyResult:
    """Compare FK and camera positions of the end module's V2 over every steady hold."""
    if not ground_truth:
        raise AnalysisError("no /rhomorph/ground_truth (camera) samples in the bag")
    tree = KinematicTree.build(config)
    end = end_module if end_module is not None else end_module_of(tree)
    tree.index_of(end)
    ids = sorted(config.modules)
    row_of = {m: i for i, m in enumerate(ids)}
    holds = [h for h in find_holds(telemetry, ids, [g.t_ns for g in ground_truth], settle_s, steady_deg)
             if len(h.times) >= min_samples]
    if not holds:
        raise AnalysisError("no steady configuration with camera samples found")
    by_time = {g.t_ns: g for g in ground_truth}
    rows: list[AccuracyRow] = []
    errors: list[tuple[float, float]] = []
    for h in holds:
        true_th = _true_theta(latches or [], end, h.start_ns, h.end_ns)
        errs, fks, meas = [], [], []
        for t in h.times:
            gt = by_time[t]
            if gt.poses.shape[0] != len(ids):
                raise AnalysisError(f"camera sample at {t} ns has {gt.poses.shape[0]} poses, fleet has {len(ids)}")
            th = {m: theta_at(telemetry[m], t) for m in ids}
            fk = tree.forward(th).vertices[end][2]
            sigma_theta = true_th if true_th is not None else th[end]
            sigma = tree.sigmas({**th, end: sigma_theta})[end]
            v2 = to_base(gt.poses[row_of[end]], local_vertices(sigma)[2:3])[0]
            errs.append(fk - v2)
            fks.append(fk)
            meas.append(v2)
        e = np.array(errs)
        errors.extend(map(tuple, e))
        rows.append(AccuracyRow(
            index=len(rows), thetas_deg={m: math.degrees(v) for m, v in h.thetas.items()}, samples=len(e),
            fk_xy=tuple(np.mean(fks, axis=0)), measured_xy=tuple(np.mean(meas, axis=0)),
            mean_dx=float(e[:, 0].mean()), mean_dy=float(e[:, 1].mean()),
            rmse_x=float(np.sqrt(np.mean(e[:, 0] ** 2))), rmse_y=float(np.sqrt(np.mean(e[:, 1] ** 2))),
            sigma_source="ground_truth_latches" if true_th is not None else "encoder"))
    err = np.array(errors)
    return AccuracyResult(end, rows, err, float(np.sqrt(np.mean(err[:, 0] ** 2))),
                          float(np.sqrt(np.mean(err[:, 1] ** 2))), config, [h.thetas for h in holds])
