"""Free edge pairs that coincide (could latch): midpoints within tol_mm, antiparallel within tol_deg."""
from __future__ import annotations

import math

import numpy as np

from .configuration import Configuration, Connection
from .tree import Poses


def find_contacts(config: Configuration, poses: Poses, tol_mm: float = 2.0, tol_deg: float = 2.0) -> list[Connection]:
    """Return the unlatched edge pairs of different modules that coincide, sorted.

    Edges already latched (to anything) are not candidates. poses: FK of this configuration.
    """
    if tol_mm < 0 or tol_deg < 0:
        raise ValueError(f"tolerances must be >= 0 (got {tol_mm} mm, {tol_deg}°)")
    latched = {end for c in config.connections for end in c.ends()}
    keys: list[tuple[int, int]] = []
    mids = []
    dirs = []
    for mid in poses.ids:
        v = poses.vertex_array[poses.tree.index_of(mid)]
        for k in range(4):
            phys = (k + poses.e0_edge[mid]) % 4
            if (mid, phys) in latched:
                continue
            s, e = v[k], v[(k + 1) % 4]
            keys.append((mid, phys))
            mids.append((s + e) / 2.0)
            d = e - s
            dirs.append(math.atan2(d[1], d[0]))
    if len(keys) < 2:
        return []
    m = np.array(mids)
    dang = np.array(dirs)
    out: list[Connection] = []
    cos_tol = math.cos(math.radians(tol_deg))
    ux, uy = np.cos(dang), np.sin(dang)
    for i in range(len(keys) - 1):
        d = np.hypot(m[i + 1:, 0] - m[i, 0], m[i + 1:, 1] - m[i, 1])
        # antiparallel: u_i · u_j ≈ −1
        dot = -(ux[i] * ux[i + 1:] + uy[i] * uy[i + 1:])
        hits = np.nonzero((d <= tol_mm) & (dot >= cos_tol - 1e-12))[0]
        for h in hits:
            j = i + 1 + int(h)
            if keys[i][0] != keys[j][0]:
                out.append(Connection(keys[i][0], keys[i][1], keys[j][0], keys[j][1]))
    return sorted(set(out))
