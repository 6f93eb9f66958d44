"""Free edge pairs that coincide (could latch): midpoints within tol_mm, antiparallel within tol_deg."""
from __future__ import annotations

import math
from collections.abc import Mapping, Sequence, Set
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from .configuration import Configuration, Connection
from .constants import NUM_EDGES
from .tree import Poses

_CHUNK = 256  # rows of the pairwise comparison at a time (memory: _CHUNK x edges per array)
_FEW = 16  # up to this many free edges the comparison runs in plain floats (numpy's call overhead dominates)


@dataclass(frozen=True)
class FreeEdges:
    """The unlatched edges of a vertex array (N, 4, 2): row and tree-edge index k of each, and
    its module and physical edge (k + e0 mod 4)."""

    rows: npt.NDArray[np.intp]
    ks: npt.NDArray[np.intp]
    modules: npt.NDArray[np.int64]
    phys: npt.NDArray[np.int64]


def _free_edge_lists(ids: Sequence[int], e0_edge: Mapping[int, int], latched: Set[tuple[int, int]]
                     ) -> tuple[list[int], list[int], list[int], list[int]]:
    """The free edges of `ids` as plain lists: (row, frame edge k, module, physical edge)."""
    rows: list[int] = []
    ks: list[int] = []
    mods: list[int] = []
    phys: list[int] = []
    for n, mid in enumerate(ids):
        e0 = e0_edge[mid]
        for k in range(NUM_EDGES):
            ph = (k + e0) % NUM_EDGES
            if (mid, ph) not in latched:
                rows.append(n)
                ks.append(k)
                mods.append(mid)
                phys.append(ph)
    return rows, ks, mods, phys


def free_edges(ids: Sequence[int], e0_edge: Mapping[int, int], latched: Set[tuple[int, int]]) -> FreeEdges:
    """The edges of the modules `ids` (row n = ids[n]) whose (module, physical edge) is not latched."""
    rows, ks, mods, phys = _free_edge_lists(ids, e0_edge, latched)
    return FreeEdges(np.array(rows, dtype=np.intp), np.array(ks, dtype=np.intp),
                     np.array(mods, dtype=np.int64), np.array(phys, dtype=np.int64))


def coincident_edges(vertex_array: npt.NDArray[np.float64], free: FreeEdges, tol_mm: float,
                     tol_deg: float) -> list[Connection]:
    """Pairs of `free` edges of different modules whose midpoints are within tol_mm [mm] and
    whose directions are antiparallel within tol_deg [deg], sorted; vertex_array (N, 4, 2) [mm]."""
    if len(free.rows) < 2:
        return []
    if len(free.rows) <= _FEW:
        return _coincident_few(vertex_array, free, tol_mm, tol_deg)
    start = vertex_array[free.rows, free.ks]
    end = vertex_array[free.rows, (free.ks + 1) % NUM_EDGES]
    mid = (start + end) / 2.0
    d = end - start
    ang = np.arctan2(d[:, 1], d[:, 0])
    ux, uy = np.cos(ang), np.sin(ang)
    cos_tol = math.cos(math.radians(tol_deg))
    count = len(free.rows)
    cols = np.arange(count)
    out: set[Connection] = set()
    tol2 = tol_mm * tol_mm
    for i0 in range(0, count - 1, _CHUNK):
        i1 = min(count - 1, i0 + _CHUNK)
        dx = mid[None, :, 0] - mid[i0:i1, None, 0]
        dy = mid[None, :, 1] - mid[i0:i1, None, 1]
        # antiparallel: u_i · u_j ≈ −1 (squared distances: np.hypot costs 30x a product here)
        dot = -(ux[i0:i1, None] * ux[None, :] + uy[i0:i1, None] * uy[None, :])
        hit = ((dx * dx + dy * dy <= tol2) & (dot >= cos_tol - 1e-12) & (cols[None, :] > cols[i0:i1, None])
               & (free.modules[None, :] != free.modules[i0:i1, None]))
        for a, j in zip(*np.nonzero(hit)):
            i = i0 + int(a)
            out.add(Connection(int(free.modules[i]), int(free.phys[i]), int(free.modules[j]), int(free.phys[j])))
    return sorted(out)


def _coincident_few(vertex_array: npt.NDArray[np.float64], free: FreeEdges, tol_mm: float,
                    tol_deg: float) -> list[Connection]:
    """coincident_edges for a few free edges: the same arithmetic term by term, plain floats."""
    return _coincident_lists(vertex_array, free.rows.tolist(), free.ks.tolist(),
                             free.modules.tolist(), free.phys.tolist(), tol_mm, tol_deg)


def _coincident_lists(vertex_array: npt.NDArray[np.float64], rows: list[int], ks: list[int],
                      mods: list[int], phys: list[int], tol_mm: float, tol_deg: float) -> list[Connection]:
    """_coincident_few of free edges given as plain lists (row, tree edge, module, physical edge)."""
    if len(rows) < 2:
        return []
    verts = vertex_array.tolist()
    edges = []
    for r, k in zip(rows, ks):
        (sx, sy), (ex, ey) = verts[r][k], verts[r][(k + 1) % NUM_EDGES]
        ang = math.atan2(ey - sy, ex - sx)
        edges.append(((sx + ex) / 2.0, (sy + ey) / 2.0, math.cos(ang), math.sin(ang)))
    cos_tol = math.cos(math.radians(tol_deg)) - 1e-12
    tol2 = tol_mm * tol_mm
    out: set[Connection] = set()
    for i, (mx, my, ux, uy) in enumerate(edges):
        for j in range(i + 1, len(edges)):
            if mods[j] == mods[i]:
                continue
            nx, ny, vx, vy = edges[j]
            dx, dy = nx - mx, ny - my
            if dx * dx + dy * dy <= tol2 and -(ux * vx + uy * vy) >= cos_tol:
                out.add(Connection(mods[i], phys[i], mods[j], phys[j]))
    return sorted(out)


def find_contacts(config: Configuration, poses: Poses, tol_mm: float = 2.0, tol_deg: float = 2.0) -> list[Connection]:
    """Return the unlatched edge pairs of different modules that coincide, sorted.

    Edges already latched (to anything) are not candidates. poses: FK of this configuration.
    """
    if tol_mm < 0 or tol_deg < 0:
        raise ValueError(f"tolerances must be >= 0 (got {tol_mm} mm, {tol_deg}°)")
    latched = {end for c in config.connections for end in c.ends()}
    if len(poses.ids) * NUM_EDGES - len(latched) <= _FEW:
        # a few free edges: listed and compared in plain floats (no arrays made to be read back)
        rows, ks, mods, phys = _free_edge_lists(poses.ids, poses.e0_edge, latched)
        return _coincident_lists(poses.vertex_array, rows, ks, mods, phys, tol_mm, tol_deg)
    free = free_edges(poses.ids, poses.e0_edge, latched)
    return coincident_edges(poses.vertex_array, free, tol_mm, tol_deg)
