"""UpdateInform (Algorithm 1): relabel a module's tree edges and remap σ when its E0 changes.

Angles in rad, lengths in mm. A shift j = (new_e0 − old_e0) mod 4 moves E0 onto old Ej:
σ' = σ for even j (the opposite vertex has the same angle), π − σ for odd j.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

from .configuration import Configuration, Connection
from .geometry import check_edge, edge_frame, sigma_from_theta
from .se2 import SE2


@dataclass(frozen=True)
class Relabeling:
    """Result of UpdateInform for one module: old/new E0 (physical), σ before/after, edge map."""

    module: int
    old_e0: int
    new_e0: int
    sigma_old: float
    sigma_new: float
    old_to_new: tuple[int, int, int, int]  # old tree label k -> new tree label

    @property
    def shift(self) -> int:
        """(new_e0 − old_e0) mod 4."""
        return (self.new_e0 - self.old_e0) % 4


def remap_sigma(sigma: float, old_e0: int, new_e0: int) -> float:
    """Return σ' [rad] after E0 moves from physical old_e0 to new_e0."""
    j = (check_edge(new_e0, "new e0") - check_edge(old_e0, "old e0")) % 4
    return sigma if j % 2 == 0 else math.pi - sigma


def relabel_edges(old_e0: int, new_e0: int) -> tuple[int, int, int, int]:
    """Return the map old tree label k -> new tree label."""
    j = (check_edge(new_e0, "new e0") - check_edge(old_e0, "old e0")) % 4
    return (-j) % 4, (1 - j) % 4, (2 - j) % 4, (3 - j) % 4


def relabel_transform(sigma_old: float, old_e0: int, new_e0: int) -> SE2:
    """Return T from the old frame {O_i} to the frame with E0 on physical new_e0.

    This is the transform the full-pose loop constraint (eq (6) as an SE(2) equality)
    needs: the new frame sits at old Ej's midpoint with x along old Ej.
    """
    j = (check_edge(new_e0, "new e0") - check_edge(old_e0, "old e0")) % 4
    return edge_frame(j, sigma_old)


def update_inform(config: Configuration, module: int, new_parent: Connection, old_e0: int) -> Relabeling:
    """Return the relabeling of `module` when its parent connection becomes new_parent."""
    spec = config.require_module(module)
    new_e0 = new_parent.edge_of(module)
    return Relabeling(
        module, old_e0, new_e0, sigma_from_theta(spec.theta, old_e0), sigma_from_theta(spec.theta, new_e0),
        relabel_edges(old_e0, new_e0),
    )
