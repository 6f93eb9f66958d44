"""The square lattice at θ = 90°: cells of side 2a, orientation = quarter turns of P0.

Sides of a cell: 0 = south, 1 = east, 2 = north, 3 = west. At orientation o, physical edge p
lies on side (p + o) mod 4. Lattice coordinates: cell (x, y) covers
[2a·x, 2a·(x+1)] × [2a·y, 2a·(y+1)] mm.
"""
from __future__ import annotations

import math
from collections.abc import Mapping
from typing import TYPE_CHECKING

import numpy as np
import numpy.typing as npt

from .constants import A_MM, EDGE_MM, NUM_EDGES, THETA_LATTICE
from .configuration import Configuration, Connection, ModuleSpec
from .errors import ConfigurationFileError, KinematicsError
from .se2 import SE2, angle_of, transform

if TYPE_CHECKING:  # tree.py is the heavier module; lattice needs only the type of its FK result
    from .tree import Poses

SOUTH, EAST, NORTH, WEST = 0, 1, 2, 3
_SIDE_STEP = {SOUTH: (0, -1), EAST: (1, 0), NORTH: (0, 1), WEST: (-1, 0)}
_ANGLE_TOL = math.radians(1.0)


def side_of(physical_edge: int, orientation: int) -> int:
    """Return the cell side (0 S, 1 E, 2 N, 3 W) of a physical edge at an orientation."""
    return (physical_edge + orientation) % NUM_EDGES


def edge_on_side(side: int, orientation: int) -> int:
    """Return the physical edge on a cell side at an orientation."""
    return (side - orientation) % NUM_EDGES


def _cells(modules: Mapping[int, ModuleSpec]) -> dict[tuple[int, int], int]:
    """Return cell -> module id; errors on a module without a cell or two in one cell."""
    cells: dict[tuple[int, int], int] = {}
    for mid, spec in sorted(modules.items()):
        if spec.cell is None:
            raise ConfigurationFileError(f"module {mid} has no cell (needed for the lattice)")
        if spec.cell in cells:
            raise ConfigurationFileError(
                f"modules {cells[spec.cell]} and {mid} both occupy cell {list(spec.cell)}"
            )
        cells[spec.cell] = mid
    return cells


def lattice_connections(modules: Mapping[int, ModuleSpec]) -> frozenset[Connection]:
    """Return every adjacent face pair of the lattice as Connections (physical edges)."""
    cells = _cells(modules)
    out = set()
    for (x, y), mid in cells.items():
        for side in (EAST, NORTH):
            dx, dy = _SIDE_STEP[side]
            nb = cells.get((x + dx, y + dy))
            if nb is None:
                continue
            e_self = edge_on_side(side, modules[mid].orientation)
            e_nb = edge_on_side((side + 2) % 4, modules[nb].orientation)
            out.add(Connection(mid, e_self, nb, e_nb))
    return frozenset(out)


def side_frame_lattice(cell: tuple[int, int], side: int, a: float = A_MM) -> SE2:
    """Return the frame (midpoint, x counterclockwise along the side) of a cell side, lattice mm."""
    cx, cy = (cell[0] + 0.5) * 2 * a, (cell[1] + 0.5) * 2 * a
    ang = side * math.pi / 2
    # the south side's midpoint is the centre minus a·ŷ; rotate for the others
    mx = cx + a * math.sin(ang)
    my = cy - a * math.cos(ang)
    return transform(mx, my, ang)


def base_to_lattice(config: Configuration) -> SE2:
    """Return T from the base frame (the root's E0 frame) to lattice coordinates (mm)."""
    spec = config.modules[config.root]
    if spec.cell is None:
        raise ConfigurationFileError(f"root module {config.root} has no cell")
    return side_frame_lattice(spec.cell, side_of(config.root_edge, spec.orientation))


def _base_to_lattice_floats(config: Configuration) -> tuple[float, float, float, float]:
    """base_to_lattice's (cos, sin, x, y) as plain floats: the same numbers side_frame_lattice
    and se2.transform put into the 3x3 matrix, without making it."""
    spec = config.modules[config.root]
    if spec.cell is None:
        raise ConfigurationFileError(f"root module {config.root} has no cell")
    a = A_MM
    cell, side = spec.cell, side_of(config.root_edge, spec.orientation)
    cx, cy = (cell[0] + 0.5) * 2 * a, (cell[1] + 0.5) * 2 * a
    ang = side * math.pi / 2
    return math.cos(ang), math.sin(ang), cx + a * math.sin(ang), cy - a * math.cos(ang)


def configuration_from_lattice(
    cells: Mapping[int, tuple[int, int]], orientations: Mapping[int, int] | None = None,
    root: int | None = None, root_edge: int = 0, connections: frozenset[Connection] | None = None,
    name: str = "",
) -> Configuration:
    """Build a validated configuration at θ = 90° from cells (and every adjacent pair latched by default)."""
    orientations = orientations or {}
    mods = {i: ModuleSpec(i, THETA_LATTICE, (c[0], c[1]), orientations.get(i, 0)) for i, c in cells.items()}
    conns = lattice_connections(mods) if connections is None else connections
    root = min(mods) if root is None else root
    return Configuration(mods, conns, root, root_edge, name=name).validate()


def cells_from_frames(
    frames: Mapping[int, SE2], e0_edges: Mapping[int, int], base_in_lattice: SE2,
    a: float = A_MM, tol_mm: float = 1.0,
) -> dict[int, tuple[tuple[int, int], int]]:
    """Recover id -> (cell, orientation) from module frames {O_i} in the base frame at θ = 90°.

    e0_edges: the physical edge that is each module's E0. Raises KinematicsError if a
    frame is not on the lattice (off-grid by more than tol_mm or not axis-aligned).
    """
    out: dict[int, tuple[tuple[int, int], int]] = {}
    for mid, frame in frames.items():
        f = base_in_lattice @ frame
        ang = angle_of(f)
        q = round(ang / (math.pi / 2))
        if abs(ang - q * math.pi / 2) > _ANGLE_TOL:
            raise KinematicsError(f"module {mid}: E0 at {math.degrees(ang):.2f}° is not axis-aligned")
        side = q % 4
        centre = f[:2, 2] + f[:2, :2] @ np.array([0.0, a])
        cell_f = centre / (2 * a) - 0.5
        cell = (int(round(cell_f[0])), int(round(cell_f[1])))
        if np.hypot(*(cell_f - np.array(cell))) * 2 * a > tol_mm:
            raise KinematicsError(f"module {mid}: centre {centre.round(2).tolist()} mm is not on a lattice cell")
        out[mid] = (cell, (side - e0_edges[mid]) % 4)
    return out


def cells_from_poses(config: Configuration, poses: Poses) -> dict[int, tuple[tuple[int, int], int]]:
    """Recover id -> (cell, orientation) from FK Poses (at θ = 90°), anchored at the root's cell.

    `cells_from_frames` of the poses' frames, composed in plain floats from the unit complex
    rotation u and position z of each frame (the 3x3 products term by term, no per-module
    numpy call: the dry run asks this after every step)."""
    bc, bs, bx, by = _base_to_lattice_floats(config)
    a, tol_mm, quarter = A_MM, 1.0, math.pi / 2
    e0_edges = poses.e0_edge
    out: dict[int, tuple[tuple[int, int], int]] = {}
    for mid, u, z in zip(poses.ids, poses.u.tolist(), poses.z.tolist()):
        c, s = bc * u.real - bs * u.imag, bs * u.real + bc * u.imag  # f = B @ frame: f00, f10
        ang = math.atan2(s, c)
        q = round(ang / quarter)
        if abs(ang - q * quarter) > _ANGLE_TOL:
            raise KinematicsError(f"module {mid}: E0 at {math.degrees(ang):.2f}° is not axis-aligned")
        px, py = bc * z.real - bs * z.imag + bx, bs * z.real + bc * z.imag + by
        cx, cy = px - s * a, py + c * a  # centre = f[:2, 2] + f[:2, :2] @ (0, a)
        fx, fy = cx / (2 * a) - 0.5, cy / (2 * a) - 0.5
        cell = (int(round(fx)), int(round(fy)))
        if math.hypot(fx - cell[0], fy - cell[1]) * 2 * a > tol_mm:
            raise KinematicsError(f"module {mid}: centre {[round(cx, 2), round(cy, 2)]} mm is not "
                                  "on a lattice cell")
        out[mid] = (cell, (q % 4 - e0_edges[mid]) % 4)
    return out


def lattice_centers_mm(config: Configuration) -> dict[int, npt.NDArray[np.float64]]:
    """Return each module's cell centre in lattice coordinates [mm]."""
    return {
        i: np.array([(s.cell[0] + 0.5) * EDGE_MM, (s.cell[1] + 0.5) * EDGE_MM])
        for i, s in config.modules.items() if s.cell is not None
    }
