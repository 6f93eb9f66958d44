"""SE(2) helpers on plain numpy arrays: 3x3 homogeneous matrices, angles in rad, lengths in mm."""
from __future__ import annotations

import math

import numpy as np
import numpy.typing as npt

SE2 = npt.NDArray[np.float64]
"""A 3x3 homogeneous transform."""


def rot(angle: float) -> npt.NDArray[np.float64]:
    """Return the 2x2 rotation matrix Rz(angle) [rad]."""
    c, s = math.cos(angle), math.sin(angle)
    return np.array([[c, -s], [s, c]])


def transform(x: float, y: float, angle: float) -> SE2:
    """Return the 3x3 transform [Rz(angle) | (x, y)]."""
    c, s = math.cos(angle), math.sin(angle)
    return np.array([[c, -s, x], [s, c, y], [0.0, 0.0, 1.0]])


def identity() -> SE2:
    """Return the 3x3 identity transform."""
    return np.eye(3)


def inverse(t: SE2) -> SE2:
    """Return the inverse of a 3x3 SE(2) transform."""
    r = t[:2, :2]
    out = np.eye(3)
    out[:2, :2] = r.T
    out[:2, 2] = -r.T @ t[:2, 2]
    return out


def angle_of(t: SE2) -> float:
    """Return the rotation angle of a transform in (-π, π] [rad]."""
    return math.atan2(t[1, 0], t[0, 0])


def translation_of(t: SE2) -> npt.NDArray[np.float64]:
    """Return the translation (x, y) of a transform."""
    return np.array(t[:2, 2], dtype=float)


def apply(t: SE2, points: npt.ArrayLike) -> npt.NDArray[np.float64]:
    """Map (N,2) or (2,) points through the transform."""
    p = np.asarray(points, dtype=float)
    return p @ t[:2, :2].T + t[:2, 2]


def wrap_angle(angle: float) -> float:
    """Wrap an angle [rad] into [-π, π)."""
    return (angle + math.pi) % (2.0 * math.pi) - math.pi


def to_xytheta(t: SE2) -> tuple[float, float, float]:
    """Return (x, y, angle) of a transform."""
    return float(t[0, 2]), float(t[1, 2]), angle_of(t)
