"""Section III mechanics: actuation torque M_d(θ), resisting torque M_f, single-sided release;
the actuator: cable length L(θ), the nominal servo-count <-> θ map, cable slack.

Torques in kg·cm, θ in rad, lengths in mm, servo positions in servo counts (4096 per servo
output turn, multi-turn). The servo winds the cable on a winch of radius r through the bevel
pair (winch turns = servo turns * Z2 / Z1); winding shortens the diagonal through the θ
vertex, L(θ) = 4a cos(θ/2), so θ grows with the servo count.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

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
    SERVO_COUNTS_PER_TURN,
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


def cable_length_mm(theta: float, a_mm: float = A_MM) -> float:
    """Return the cable length L(θ) = 4a·cos(θ/2) [mm], the diagonal through the θ vertex."""
    return 4.0 * a_mm * math.cos(theta / 2.0)


@dataclass(frozen=True)
class CableModel:
    """Nominal servo-count <-> θ map (no slack); servo count 0 at θ = 90°."""

    a_mm: float = A_MM
    winch_radius_mm: float = WINCH_RADIUS_MM
    z1: int = GEAR_Z1
    z2: int = GEAR_Z2
    counts_per_turn: int = SERVO_COUNTS_PER_TURN

    @property
    def mm_per_count(self) -> float:
        """Cable wound per servo count [mm]."""
        return 2.0 * math.pi * self.winch_radius_mm * (self.z2 / self.z1) / self.counts_per_turn

    def counts(self, theta: float) -> float:
        """Servo counts (relative to θ = 90°) that put the module at θ [rad] with a taut cable."""
        return (cable_length_mm(math.pi / 2, self.a_mm) - cable_length_mm(theta, self.a_mm)) / self.mm_per_count

    def theta(self, counts: float) -> float:
        """Inverse of `counts`: θ [rad] (not clamped to the mechanical range)."""
        length = cable_length_mm(math.pi / 2, self.a_mm) - counts * self.mm_per_count
        return 2.0 * math.acos(max(-1.0, min(1.0, length / (4.0 * self.a_mm))))

    def counts_per_rad(self, theta: float) -> float:
        """d(servo counts)/dθ at θ [counts/rad] (= 2a sin(θ/2) / mm_per_count)."""
        return 2.0 * self.a_mm * math.sin(theta / 2.0) / self.mm_per_count


def slack_to_take_up(last_dir: int, direction: int, slack: float) -> float:
    """Cable slack (unsigned, same unit as `slack`) a move in `direction` takes up first.

    Against the last winding direction: all of it; the same direction: none; the first move
    (last_dir 0, the slack's side unknown): half. The planner's morph timing estimates with
    it; the drivers' θ loop gives the same after a finished move and follows the servo
    through the slack otherwise (rhomorph_driver.control.ThetaController.track).
    """
    if last_dir == 0:
        return slack / 2.0
    return slack if direction != last_dir else 0.0


def cable_path(a: npt.ArrayLike, b: npt.ArrayLike, f: npt.ArrayLike) -> npt.NDArray[np.float64]:
    """θ [rad] at fractions f of a morph from θ a to θ b that winds every cable at a constant
    speed: L(θ) moves linearly from L(a) to L(b) (the path the servos drive, see
    rhomorph_planner.timing.synchronised_speeds). Vectorised: f of shape (k, 1) with a, b
    of shape (n,) gives (k, n)."""
    la = 4.0 * A_MM * np.cos(np.asarray(a, dtype=float) / 2.0)
    lb = 4.0 * A_MM * np.cos(np.asarray(b, dtype=float) / 2.0)
    length = la + np.asarray(f, dtype=float) * (lb - la)
    return 2.0 * np.arccos(np.clip(length / (4.0 * A_MM), -1.0, 1.0))
