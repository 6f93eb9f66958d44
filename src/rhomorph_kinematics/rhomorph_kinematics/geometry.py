"""Geometry of one module in its own frame {O_i} (paper Sec. IV-A). Lengths mm, angles rad.

Frame {O_i}: origin at the midpoint of tree edge E0, x along E0 (counterclockwise
direction), y the inward normal. σ is the interior angle between E0 and E3, at V0.
Vertices: V0 = (−a, 0), V1 = (a, 0), V2 = (a + 2a cosσ, 2a sinσ), V3 = (−a + 2a cosσ, 2a sinσ);
tree edge Ek runs V_k → V_{k+1}.

A child mated on Ek has its frame at the midpoint of Ek rotated by direction(Ek) + π, since
the two mated edges are traversed in opposite directions. This gives the paper's eq (1)
(T_E1) and eq (2) (T_E2) exactly, but NOT the printed eq (3): the paper prints
x = a − a·cosσ for T_E3, which at σ = 90° would put E3's midpoint at (a, a), i.e. on E1.
The midpoint of E3 = (V3 + V0)/2 = (−a + a·cosσ, a·sinσ); geometry wins, see README.
"""
from __future__ import annotations

import math

import numpy as np
import numpy.typing as npt

from .constants import A_MM, B_MM, EDGE_MM, NUM_EDGES
from .errors import UnknownEdgeError
from .se2 import SE2, transform


def check_edge(edge: int, what: str = "edge") -> int:
    """Return the edge index if it is an int in 0..3, else raise UnknownEdgeError."""
    if isinstance(edge, bool) or not isinstance(edge, (int, np.integer)) or not 0 <= int(edge) < NUM_EDGES:
        raise UnknownEdgeError(f"{what} {edge!r} is not an edge index 0..3")
    return int(edge)


def sigma_from_theta(theta: float, e0_edge: int) -> float:
    """Return σ [rad] for measured θ [rad] when physical edge e0_edge is tree edge E0.

    θ is the interior angle between physical P0 and P3 (at the start vertex of P0); the
    opposite vertex (start of P2) has θ too, the other two π − θ.
    """
    check_edge(e0_edge, "e0_edge")
    return theta if e0_edge % 2 == 0 else math.pi - theta


def tree_edge(physical_edge: int, e0_edge: int) -> int:
    """Return the tree label k of a physical edge when e0_edge is E0."""
    return (check_edge(physical_edge, "physical edge") - check_edge(e0_edge, "e0_edge")) % NUM_EDGES


def physical_edge(tree_edge_k: int, e0_edge: int) -> int:
    """Return the physical edge that carries tree label Ek when e0_edge is E0."""
    return (check_edge(tree_edge_k, "tree edge") + check_edge(e0_edge, "e0_edge")) % NUM_EDGES


def vertices_local(sigma: float, a: float = A_MM) -> npt.NDArray[np.float64]:
    """Return the (4,2) vertices V0..V3 in the module frame {O_i} [mm]."""
    c, s = math.cos(sigma), math.sin(sigma)
    return np.array(
        [[-a, 0.0], [a, 0.0], [a + 2 * a * c, 2 * a * s], [-a + 2 * a * c, 2 * a * s]]
    )


def edge_direction_local(k: int, sigma: float) -> float:
    """Return the direction angle [rad] of tree edge Ek (V_k → V_{k+1}) in {O_i}."""
    k = check_edge(k, "tree edge")
    return (0.0, sigma, math.pi, sigma + math.pi)[k]


def edge_midpoint_local(k: int, sigma: float, a: float = A_MM) -> npt.NDArray[np.float64]:
    """Return the midpoint of tree edge Ek in {O_i} [mm]."""
    k = check_edge(k, "tree edge")
    c, s = math.cos(sigma), math.sin(sigma)
    return np.array(
        [(0.0, 0.0), (a + a * c, a * s), (2 * a * c, 2 * a * s), (-a + a * c, a * s)][k]
    )


def edge_transform(k: int, sigma: float, a: float = A_MM) -> SE2:
    """Return T from {O_i} to the frame of a child mated on tree edge Ek (mm, rad).

    k = 1, 2, 3 are the paper's eqs (1), (2), (3) (with eq (3)'s x sign corrected);
    k = 0 (a child on the root's E0) is [Rz(π) | 0].
    """
    mid = edge_midpoint_local(k, sigma, a)
    return transform(float(mid[0]), float(mid[1]), edge_direction_local(k, sigma) + math.pi)


def edge_frame(k: int, sigma: float, a: float = A_MM) -> SE2:
    """Return the frame of tree edge Ek itself (midpoint, x along Ek) in {O_i}."""
    mid = edge_midpoint_local(k, sigma, a)
    return transform(float(mid[0]), float(mid[1]), edge_direction_local(k, sigma))


def center_transform(sigma: float, a: float = A_MM) -> SE2:
    """Return T_c = [I | (a cosσ, a sinσ)] from {O_i} to the module centre; T_c·T_c = T_E2."""
    return transform(a * math.cos(sigma), a * math.sin(sigma), 0.0)


def center_local(sigma: float, a: float = A_MM) -> npt.NDArray[np.float64]:
    """Return the module centre in {O_i} [mm] (not on the y axis unless σ = 90°)."""
    return np.array([a * math.cos(sigma), a * math.sin(sigma)])


def paper_printed_eq3(sigma: float, a: float = A_MM) -> SE2:
    """Return eq (3) exactly as printed (x = a − a cosσ): WRONG, kept for the test that shows it."""
    return transform(a - a * math.cos(sigma), a * math.sin(sigma), sigma)


def connector_positions_local(
    sigma: float, a: float = A_MM, b: float = B_MM
) -> npt.NDArray[np.float64]:
    """Return (4,2,2) connector points in {O_i} [mm]: [k, 0] magnet, [k, 1] iron plate of Ek.

    The magnet sits b from the edge's start vertex, the plate 2a − b from it, so two
    antiparallel mated edges put magnet on plate.
    """
    v = vertices_local(sigma, a)
    out = np.empty((NUM_EDGES, 2, 2))
    edge = 2.0 * a
    for k in range(NUM_EDGES):
        start, end = v[k], v[(k + 1) % NUM_EDGES]
        u = (end - start) / edge
        out[k, 0] = start + b * u
        out[k, 1] = start + (edge - b) * u
    return out


def rhombus_area_mm2(theta: float) -> float:
    """Return the module area (2a)² sinθ [mm²]."""
    return EDGE_MM * EDGE_MM * math.sin(theta)
