"""Typed errors of the RhoMorph driver package (protocol, control, configuration, fake hardware).

The link raises nothing: it reconnects on its own, and each command ends with a
link.CommandOutcome (acknowledged, superseded, refused, timed out, closed)."""
from __future__ import annotations


class DriverError(Exception):
    """Base class of every error raised by rhomorph_driver."""


class ProtocolError(DriverError):
    """A message cannot be encoded (field out of range, payload too long)."""


class CommandRejectedError(DriverError):
    """A command was refused before anything was sent (bad target, unknown connector, NaN, ...)."""


class CalibrationError(DriverError):
    """Calibration parameters are invalid (direction not +-1, counts per turn <= 0, ...)."""


class FleetConfigError(DriverError):
    """The gateways/calibration sections of a fleet file are invalid."""


class SimulationError(DriverError):
    """The fake hardware was configured inconsistently (unknown module, bad parameter)."""
