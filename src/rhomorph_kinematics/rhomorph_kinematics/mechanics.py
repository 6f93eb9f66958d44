"""Section III mechanics: actuation torque M_d(θ), resisting torque M_f, single-sided release.

Torques in kg·cm, θ in rad, lengths in mm.
"""
from __future__ import annotations

import math

import numpy as np
import numpy.typing as npt

from .constants import (
    A_MM,
    B_MM,
    FRICTION_EPS_KGCM,
    G0,
    GEAR_Z1,
    GEAR_Z2,
    MAGNET_FORCE_N,
    SERVO_TORQUE_KGCM,
    WINCH_RADIUS_MM,
)
from .errors import TorqueInsufficientError


def actuation_torque_kgcm(theta: float) -> float:
    """Return M_d = T·Z1/(r·Z2)·2a·sin(θ/2) [kg·cm] (eq. M_d; 2a/r is a pure ratio)."""
    return SERVO_TORQUE_KGCM * GEAR_Z1 / (WINCH_RADIUS_MM * GEAR_Z2) * 2.0 * A_MM * math.sin(theta / 2.0)


def resisting_torque_kgcm() -> float:
    """Return M_f = F_e·(2a − b) + ε [kg·cm] (F_e converted N → kgf with G0, 2a − b mm → cm)."""
    return MAGNET_FORCE_N / G0 * (2.0 * A_MM - B_MM) / 10.0 + FRICTION_EPS_KGCM


def release_threshold_rad() -> float:
    """Return the θ [rad] below which M_f ≥ M_d (single-sided release forbidden)."""
    ratio = resisting_torque_kgcm() / actuation_torque_kgcm(math.pi)
    return 2.0 * math.asin(min(1.0, ratio))


def release_allowed(theta: float) -> bool:
    """Return True if M_f < M_d at θ [rad], i.e. a single-sided release can pull free."""
    return resisting_torque_kgcm() < actuation_torque_kgcm(theta)


def check_release(module_id: int, theta: float) -> None:
    """Raise TorqueInsufficientError if module_id cannot release single-sided at θ [rad]."""
    if not release_allowed(theta):
        raise TorqueInsufficientError(
            f"module {module_id}: at θ = {math.degrees(theta):.1f}° M_d = {actuation_torque_kgcm(theta):.1f} kg·cm "
            f"does not exceed M_f = {resisting_torque_kgcm():.1f} kg·cm "
            f"(release needs θ > {math.degrees(release_threshold_rad()):.1f}°)"
        )


def cable_length_mm(theta: float) -> float:
    """Return the cable length L(θ) = 4a·cos(θ/2) [mm], the diagonal through the θ vertex."""
    return 4.0 * A_MM * math.cos(theta / 2.0)


def cable_path(a: npt.ArrayLike, b: npt.ArrayLike, f: npt.ArrayLike) -> npt.NDArray[np.float64]:
    """θ [rad] at fractions f of a morph from θ a to θ b that winds every cable at a constant
    speed: L(θ) moves linearly from L(a) to L(b) (the path the servos drive, see
    rhomorph_planner.executor.synchronised_speeds). Vectorised: f of shape (k, 1) with a, b
    of shape (n,) gives (k, n)."""
    la = 4.0 * A_MM * np.cos(np.asarray(a, dtype=float) / 2.0)
    lb = 4.0 * A_MM * np.cos(np.asarray(b, dtype=float) / 2.0)
    length = la + np.asarray(f, dtype=float) * (lb - la)
    return 2.0 * np.arccos(np.clip(length / (4.0 * A_MM), -1.0, 1.0))
