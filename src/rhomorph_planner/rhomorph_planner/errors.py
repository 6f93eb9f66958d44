"""Typed errors of the planner; each carries the Reconfigure action's ERROR_* code."""
from __future__ import annotations

from enum import IntEnum


class ErrorCode(IntEnum):
    """Mirror of rhomorph_msgs/action/Reconfigure result codes (checked by a unit test)."""

    NONE = 0
    INVALID_GOAL = 1
    UNKNOWN_MODULE = 2
    UNKNOWN_EDGE = 3
    UNREACHABLE = 4
    WOULD_SPLIT = 5
    COLLISION = 6
    THETA_OUT_OF_RANGE = 7
    TORQUE_INSUFFICIENT = 8
    BUSY = 9
    CANCELED = 10
    TIMEOUT = 11
    MODULE_SILENT = 12
    LATCH_NOT_CONFIRMED = 13
    SEPARATION_FAILED = 14
    INVALID_TARGET = 15
    NO_SEQUENCE = 16
    PLANNING_TIMEOUT = 17
    NOT_READY = 18
    NO_LEGAL_MOVE = 19
    STATE_MISMATCH = 20
    INTERNAL = 99


class PlannerError(Exception):
    """Base of every planner error: a code, the 0-based step (or None) and a message."""

    code: ErrorCode = ErrorCode.INTERNAL

    def __init__(self, message: str, step: int | None = None,
                 code: ErrorCode | None = None) -> None:
        super().__init__(message)
        self.step = step
        if code is not None:
            self.code = code

    @property
    def message(self) -> str:
        """The human-readable reason (names the step and the modules)."""
        return str(self.args[0])


class PlanningError(PlannerError):
    """The dry run proved the goal infeasible; nothing was sent to any module."""


class ExecutionError(PlannerError):
    """Execution stopped safely (fault or cancel); the fleet holds its θ and latches."""


class ConfigurationStoreError(PlannerError):
    """The persisted configuration file could not be read or written."""

    code = ErrorCode.INTERNAL


class GoalFileError(PlannerError):
    """A YAML file of connect/disconnect pairs is malformed."""

    code = ErrorCode.INVALID_GOAL
