"""Typed errors of the RhoMorph driver package (protocol, link, control, configuration)."""
from __future__ import annotations


class DriverError(Exception):
    """Base class of every error raised by rhomorph_driver."""


class ProtocolError(DriverError):
    """A message cannot be encoded (field out of range, payload too long)."""


class LinkError(DriverError):
    """The serial link to a gateway failed (open, write, handshake)."""


class HandshakeTimeoutError(LinkError):
    """No HELLO banner from the gateway before the deadline."""


class CommandTimeoutError(LinkError):
    """A command was not acknowledged by the gateway before its deadline."""


class CommandRejectedError(DriverError):
    """A command was refused before anything was sent (bad target, unknown connector, NaN, ...)."""


class CalibrationError(DriverError):
    """Calibration parameters are invalid (direction not +-1, counts per turn <= 0, ...)."""


class FleetConfigError(DriverError):
    """The gateways/calibration sections of a fleet file are invalid."""


class SimulationError(DriverError):
    """The fake hardware was configured inconsistently (unknown module, bad parameter)."""
