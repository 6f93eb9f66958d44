"""Typed errors of the kinematics library; every message names the offending module/edge."""
from __future__ import annotations


class KinematicsError(Exception):
    """Base class of every error raised by rhomorph_kinematics."""


class UnknownModuleError(KinematicsError, KeyError):
    """A module id that is not part of the configuration."""

    def __str__(self) -> str:
        """Show the message, not KeyError's repr of it."""
        return str(self.args[0]) if self.args else ""


class UnknownEdgeError(KinematicsError, ValueError):
    """An edge index outside 0..3, or a connection that does not name two edges properly."""


class EdgeAlreadyLatchedError(KinematicsError, ValueError):
    """An edge that would take part in two latched connections."""


class ThetaOutOfRangeError(KinematicsError, ValueError):
    """A folding angle θ outside [THETA_MIN, THETA_MAX] (or not finite)."""


class DisconnectedConfigurationError(KinematicsError, ValueError):
    """Modules not reachable from the root through latched connections."""


class InvalidRootError(KinematicsError, ValueError):
    """A root that is not a module, or a root edge outside 0..3."""


class UnreachableError(KinematicsError):
    """A morph target that no θ inside the range limits can reach; the message says why.

    `reason` is one of ik.RANGE_LIMITS, ik.CONFLICTING_LOOP, ik.CANNOT_MEET.
    """

    def __init__(self, message: str, reason: str = "") -> None:
        """Keep the machine-readable reason next to the message."""
        super().__init__(message)
        self.reason = reason


class CollisionError(KinematicsError):
    """Two module outlines overlap (beyond shared edges)."""


class TorqueInsufficientError(KinematicsError):
    """A single-sided release the torque condition M_f < M_d forbids."""


class ConfigurationFileError(KinematicsError, ValueError):
    """A fleet YAML file or dict that cannot be parsed; the message names file and item."""
