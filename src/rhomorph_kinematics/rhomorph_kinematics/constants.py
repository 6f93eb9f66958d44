"""Physical constants of a RhoMorph module (paper Table II). Lengths in mm, angles in rad."""
from __future__ import annotations

import math
from typing import Final

A_MM: Final[float] = 140.0
"""Half the side length a [mm]; a module edge is 2a long."""
EDGE_MM: Final[float] = 2.0 * A_MM
"""Side length 2a of the rhombus [mm]."""
B_MM: Final[float] = 70.0
"""Electromagnet position b along an edge, measured from the edge's start vertex [mm]."""
THETA_MIN: Final[float] = math.radians(45.0)
"""Lowest folding angle θ the module reaches [rad]."""
THETA_MAX: Final[float] = math.radians(135.0)
"""Highest folding angle θ the module reaches [rad]."""
THETA_LATTICE: Final[float] = math.pi / 2.0
"""θ at which modules are squares on the lattice [rad]."""
SERVO_TORQUE_KGCM: Final[float] = 4.5
"""Servo output torque T [kg·cm]."""
GEAR_Z1: Final[int] = 12
"""Teeth on the bevel output gear Z1."""
GEAR_Z2: Final[int] = 24
"""Teeth on the bevel input gear Z2."""
WINCH_RADIUS_MM: Final[float] = 5.0
"""Winch radius r [mm]."""
MAGNET_FORCE_N: Final[float] = 25.0
"""Electromagnet standard holding force F_e [N]."""
FRICTION_EPS_KGCM: Final[float] = 0.84
"""Extra frictional resistance ε at the contact surface [kg·cm] (measured, Sec. III)."""
G0: Final[float] = 9.80665
"""Standard gravity [m/s²], converts N to kgf."""
SERVO_COUNTS_PER_TURN: Final[int] = 4096
"""Servo position counts per servo output turn (multi-turn)."""
DEFAULT_SLACK_COUNTS: Final[float] = 1500.0
"""Cable slack: the servo's forward/reverse stroke offset [servo counts] (paper, Discussion)."""
NUM_EDGES: Final[int] = 4
"""Edges per module."""
MODULE_ID_MIN: Final[int] = 1
"""Lowest module id a fleet may use (docs/protocol.md: 0 addresses the gateway itself)."""
MODULE_ID_MAX: Final[int] = 0xFFFE
"""Highest module id a fleet may use (the msgs' uint16; 0xFFFF is the protocol's broadcast)."""
