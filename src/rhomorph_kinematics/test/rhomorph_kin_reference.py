"""Independent construction of module outlines from vertices only (no σ, no library transforms).

Each rhombus is built from its physical vertices Q0..Q3 (θ at Q0 between P0 and P3, edges
counterclockwise), then placed rigidly so that a mated edge runs opposite to its parent's.
"""
from __future__ import annotations

import math

import numpy as np

A = 140.0


def physical_vertices(theta: float) -> np.ndarray:
    """Q0..Q3 of a rhombus with interior angle θ at Q0, in its own drawing frame."""
    q0 = np.zeros(2)
    q1 = np.array([2 * A, 0.0])
    q3 = 2 * A * np.array([math.cos(theta), math.sin(theta)])
    return np.array([q0, q1, q1 + q3, q3])


def place(q: np.ndarray, edge: int, start: np.ndarray, end: np.ndarray) -> np.ndarray:
    """Rigidly move vertices q so that physical edge `edge` runs from `start` to `end`."""
    a, b = q[edge], q[(edge + 1) % 4]
    ang = math.atan2(*(end - start)[::-1]) - math.atan2(*(b - a)[::-1])
    c, s = math.cos(ang), math.sin(ang)
    r = np.array([[c, -s], [s, c]])
    return (q - a) @ r.T + start


def build_world(thetas: dict, root: int, root_edge: int, parents: dict) -> dict:
    """Return id -> world physical vertices Q0..Q3; parents: child -> (parent, parent_edge, child_edge), in order."""
    world = {root: place(physical_vertices(thetas[root]), root_edge, np.array([-A, 0.0]), np.array([A, 0.0]))}
    for child, (p, pe, ce) in parents.items():
        pv = world[p]
        s, e = pv[pe], pv[(pe + 1) % 4]
        world[child] = place(physical_vertices(thetas[child]), ce, e, s)
    return world


def tree_vertices(world_q: np.ndarray, e0: int) -> np.ndarray:
    """V0..V3 in tree labels: V_k = Q_{(e0 + k) mod 4}."""
    return np.array([world_q[(e0 + k) % 4] for k in range(4)])


def frame_from_vertices(v: np.ndarray) -> np.ndarray:
    """{O_i} from tree vertices: origin mid(V0,V1), x along V0→V1, y = x rotated +90° (checked inward)."""
    o = (v[0] + v[1]) / 2
    x = (v[1] - v[0]) / np.linalg.norm(v[1] - v[0])
    y = np.array([-x[1], x[0]])
    assert np.dot(v.mean(axis=0) - o, y) > 0, "y is not the inward normal"
    return np.array([[x[0], y[0], o[0]], [x[1], y[1], o[1]], [0, 0, 1.0]])
