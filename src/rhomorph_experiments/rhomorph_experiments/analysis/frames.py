"""Experiment 4: the frames of a reconfiguration (paper Fig. "μ → F"), from configuration messages.

One frame per distinct topology (set of latched connections) in the order they occurred;
within a topology the sample closest to the lattice (θ = 90° everywhere) is drawn. Outlines
by FK (mm), tree edge labels E0..E3 from the kinematic tree of that configuration.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from rhomorph_kinematics.configuration import Configuration
from rhomorph_kinematics.tree import KinematicTree

from ..errors import AnalysisError
from .bagdata import ConfigSample


@dataclass
class Frame:
    """One drawn state: time [s from the first sample], configuration, outlines and labels."""

    index: int
    t_s: float
    config: Configuration
    outlines: dict[int, np.ndarray]           # id -> (4,2) V0..V3 [mm] in the base frame
    e0_edge: dict[int, int]                   # id -> physical edge that is E0
    parent: dict[int, int | None]


def _lattice_distance(config: Configuration) -> float:
    return max(abs(m.theta - math.pi / 2) for m in config.modules.values())


def reconfiguration_frames(samples: list[ConfigSample]) -> list[Frame]:
    """Frames of every distinct consecutive topology in `samples` (time ordered)."""
    if not samples:
        raise AnalysisError("no configuration messages to draw frames from")
    runs: list[list[ConfigSample]] = []
    for s in sorted(samples, key=lambda s: s.t_ns):
        key = (s.config.connections, frozenset(s.config.modules))
        if runs and (runs[-1][0].config.connections, frozenset(runs[-1][0].config.modules)) == key:
            runs[-1].append(s)
        else:
            runs.append([s])
    t0 = runs[0][0].t_ns
    frames: list[Frame] = []
    for run in runs:
        best = min(run, key=lambda s: _lattice_distance(s.config))
        tree = KinematicTree.build(best.config)
        poses = tree.forward(best.config.thetas())
        frames.append(Frame(len(frames), (best.t_ns - t0) / 1e9, best.config,
                            {m: poses.vertices[m] for m in tree.order}, dict(tree.e0_edge),
                            {m: tree.parent_id[m] for m in tree.order}))
    return frames
