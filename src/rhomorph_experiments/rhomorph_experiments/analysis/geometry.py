"""Module geometry shared by the analyses: local vertices, edges and connectors (mm, rad)."""
from __future__ import annotations

import math

import numpy as np
from rhomorph_kinematics.constants import A_MM, B_MM, EDGE_MM


def local_vertices(sigma: float) -> np.ndarray:
    """(4,2) V0..V3 in the module frame {O_i} for σ [rad] (tree labels, mm)."""
    a = A_MM
    c, s = math.cos(sigma), math.sin(sigma)
    return np.array([[-a, 0.0], [a, 0.0], [a + 2 * a * c, 2 * a * s], [-a + 2 * a * c, 2 * a * s]])


def to_base(pose: np.ndarray, pts: np.ndarray) -> np.ndarray:
    """Points (N,2) of a frame with pose (x [mm], y [mm], yaw [rad]) in the base frame."""
    x, y, yaw = pose
    c, s = math.cos(yaw), math.sin(yaw)
    out: np.ndarray = pts @ np.array([[c, s], [-s, c]]) + np.array([x, y])  # numpy types `@` as Any
    return out


def edge_from_frame(pose: np.ndarray, sigma: float, tree_edge: int) -> tuple[np.ndarray, np.ndarray]:
    """(start, end) of tree edge E_k of a module whose frame is `pose`, in the base frame [mm]."""
    v = to_base(pose, local_vertices(sigma))
    return v[tree_edge % 4], v[(tree_edge + 1) % 4]


def connector_offset(edge_a: tuple[np.ndarray, np.ndarray], edge_b: tuple[np.ndarray, np.ndarray]
                     ) -> dict[str, float]:
    """Misalignment of two edges meant to mate (antiparallel): connector and edge offsets.

    Magnet at b from an edge's start, iron plate at 2a - b, so A's magnet should sit on B's
    plate and vice versa. Returns, in mm and deg: `connector_mm` (mean magnet-plate distance),
    `tangential_mm` (slip along A), `normal_mm` (gap across A, + = apart), `angle_deg`
    (deviation from antiparallel).
    """
    sa, ea = edge_a
    sb, eb = edge_b
    ua = (ea - sa) / np.linalg.norm(ea - sa)
    ub = (eb - sb) / np.linalg.norm(eb - sb)
    na = np.array([-ua[1], ua[0]])           # inward normal of A (counterclockwise edges)
    mag_a, plate_a = sa + B_MM * ua, sa + (EDGE_MM - B_MM) * ua
    mag_b, plate_b = sb + B_MM * ub, sb + (EDGE_MM - B_MM) * ub
    d = (sb + eb) / 2 - (sa + ea) / 2
    cross = ua[0] * -ub[1] - ua[1] * -ub[0]
    dot = float(np.dot(ua, -ub))
    return {
        "connector_mm": float((np.linalg.norm(mag_a - plate_b) + np.linalg.norm(mag_b - plate_a)) / 2),
        "tangential_mm": float(np.dot(d, ua)),
        "normal_mm": float(-np.dot(d, na)),
        "angle_deg": math.degrees(math.atan2(cross, dot)),
    }
