"""Experiment 2: docking alignment after repeated morphpivotings (paper Sec. V-C).

A trial is a steady hold in which the approaching modules stand at the approach angle
(119° in the paper) with the mating pair not yet latched. The pair is the free edge pair
closest to coinciding by FK. Its connector offset is measured from the camera frames and the
true σ (simulator θ in the hold, encoder θ otherwise) and predicted by FK from the encoders.
Units: mm, deg.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from rhomorph_kinematics.configuration import Configuration, Connection
from rhomorph_kinematics.contacts import find_contacts
from rhomorph_kinematics.tree import KinematicTree

from ..errors import AnalysisError
from .bagdata import ConfigSample, GroundTruthSample, TelemetrySeries
from .geometry import connector_offset, edge_from_frame
from .holds import find_holds, theta_at


@dataclass
class DockingTrial:
    """One approach: the edge pair, measured (camera) and predicted (FK) offsets, medians over samples."""

    trial: int
    t_s: float
    pair: Connection
    thetas_deg: dict[int, float]
    samples: int
    measured: dict[str, float]
    predicted: dict[str, float]


def _topology_at(samples: list[ConfigSample], t_ns: int) -> Configuration | None:
    before = [s for s in samples if s.t_ns <= t_ns]
    return before[-1].config if before else None


def _closest_pair(config: Configuration, tree: KinematicTree, thetas: dict[int, float],
                  tol_mm: float, tol_deg: float) -> Connection | None:
    poses = tree.forward(thetas)
    cands = find_contacts(config.with_thetas(thetas), poses, tol_mm, tol_deg)
    if not cands:
        return None

    def dist(c: Connection) -> float:
        ma, _ = poses.edge_midpoint_direction(c.module_a, c.edge_a)
        mb, _ = poses.edge_midpoint_direction(c.module_b, c.edge_b)
        return float(np.hypot(*(ma - mb)))
    return min(cands, key=dist)


def docking_trials(topology: list[ConfigSample], telemetry: dict[int, TelemetrySeries],
                   ground_truth: list[GroundTruthSample], approach_deg: dict[int, float],
                   latches: list[ConfigSample] | None = None, tol_deg: float = 0.6,
                   settle_s: float = 0.5, pair_tol_mm: float = 40.0, pair_tol_deg: float = 15.0,
                   min_samples: int = 3) -> list[DockingTrial]:
    """Every steady hold with each module of `approach_deg` at its angle [deg] is one trial."""
    if not ground_truth:
        raise AnalysisError("no /rhomorph/ground_truth (camera) samples in the bag")
    if not topology:
        raise AnalysisError("no configuration messages (topology) in the bag")
    ids = sorted(topology[0].config.modules)
    row_of = {m: i for i, m in enumerate(ids)}
    holds = find_holds(telemetry, ids, [g.t_ns for g in ground_truth], settle_s)
    by_time = {g.t_ns: g for g in ground_truth}
    t0 = min(g.t_ns for g in ground_truth)
    trials: list[DockingTrial] = []
    for h in holds:
        if len(h.times) < min_samples:
            continue
        if any(abs(math.degrees(h.thetas[m]) - deg) > tol_deg for m, deg in approach_deg.items()):
            continue
        config = _topology_at(topology, h.start_ns) or topology[0].config
        tree = KinematicTree.build(config)
        pair = _closest_pair(config, tree, h.thetas, pair_tol_mm, pair_tol_deg)
        if pair is None:
            continue
        true = {}
        for m in (pair.module_a, pair.module_b):
            inside = [s for s in (latches or []) if h.start_ns <= s.t_ns <= h.end_ns and m in s.config.modules]
            true[m] = inside[-1].config.modules[m].theta if inside else None
        meas: list[dict[str, float]] = []
        pred: list[dict[str, float]] = []
        for t in h.times:
            th = {m: theta_at(telemetry[m], t) for m in ids}
            poses = tree.forward(th)
            pred.append(connector_offset(poses.edge_segment(pair.module_a, pair.edge_a),
                                         poses.edge_segment(pair.module_b, pair.edge_b)))
            sig = tree.sigmas({**th, **{m: v for m, v in true.items() if v is not None}})
            gt = by_time[t].poses
            ea = edge_from_frame(gt[row_of[pair.module_a]], sig[pair.module_a],
                                 tree.tree_edge_of(pair.module_a, pair.edge_a))
            eb = edge_from_frame(gt[row_of[pair.module_b]], sig[pair.module_b],
                                 tree.tree_edge_of(pair.module_b, pair.edge_b))
            meas.append(connector_offset(ea, eb))

        def med(rows: list[dict[str, float]]) -> dict[str, float]:
            return {k: float(np.median([r[k] for r in rows])) for k in rows[0]}
        trials.append(DockingTrial(len(trials) + 1, (h.start_ns - t0) / 1e9, pair,
                                   {m: math.degrees(v) for m, v in h.thetas.items()}, len(h.times),
                                   med(meas), med(pred)))
    return trials
