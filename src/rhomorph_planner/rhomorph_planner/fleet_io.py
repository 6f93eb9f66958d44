"""What the executor needs from the fleet (FleetIO) and the values it takes and gives: phases,
magnet actions, θ readings, settings, feedback, the result (pure, no rclpy).

The ROS node implements FleetIO over the per-module topics; the executor's tests over a
simulated clock. Times in s (FleetIO.now clock), angles in rad.
"""
from __future__ import annotations

import math
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from enum import IntEnum
from typing import Protocol

from rhomorph_kinematics.configuration import Configuration, Connection
from rhomorph_kinematics.constants import DEFAULT_SLACK_COUNTS
from rhomorph_kinematics.mechanics import CableModel

from .errors import ErrorCode


class Phase(IntEnum):
    """The phases of a step (mapped to the action's PHASE_* in conversions, nowhere else)."""

    PLANNING = 0
    MORPH = 1
    CONNECT = 2
    DISCONNECT = 3
    MORPH_BACK = 4
    DONE = 5


class Magnet(IntEnum):
    """What a connector is told (mapped to MagnetCommand KEEP/HOLD/RELEASE in conversions)."""

    KEEP = 0
    HOLD = 1
    RELEASE = 2


@dataclass(frozen=True)
class ThetaReading:
    """A measured θ [rad] and when it arrived [s, FleetIO.now clock]."""

    theta: float
    stamp: float


class FleetIO(Protocol):
    """What the executor needs from the fleet (the ROS node implements it over topics)."""

    def now(self) -> float:
        """Monotonic time [s]."""

    def sleep(self, seconds: float) -> None:
        """Wait `seconds` [s]."""

    def wait_update(self, seconds: float) -> None:
        """Wait at most `seconds` [s], less when new telemetry or latch data arrives."""

    def send_servo(self, module: int, target_theta: float, max_speed: float) -> None:
        """Command module θ to `target_theta` [rad] at most `max_speed` [rad/s] (> 0)."""

    def send_hold(self, module: int) -> None:
        """Tell a module to stop where it is (ServoCommand MODE_HOLD -> SERVO_HOLD): it holds the
        θ it measures when the command arrives; no target, so never a move to a stale θ."""

    def send_magnets(self, module: int, edges: Sequence[Magnet]) -> None:
        """Command the four connectors P0..P3 of a module (KEEP/HOLD/RELEASE each)."""

    def theta(self, module: int) -> ThetaReading | None:
        """Latest measured θ of a module, or None if nothing arrived yet."""

    def latched(self) -> frozenset[Connection] | None:
        """Latched connections reported by a latch sensor (None: none, or nothing reported yet);
        the executor reads it through its LatchConfirmation."""

    def magnets(self, module: int) -> tuple[bool, ...] | None:
        """Holding state of P0..P3 in the module's latest telemetry (None: nothing reported)."""


class LatchConfirmation(Protocol):
    """What confirms a connection beyond FK of the measured θ (which the executor always checks
    first): nothing more on a real fleet (FkOnly), a latch sensor on fake hardware (LatchTopic)."""

    def ready(self) -> bool:
        """Whether the source has reported at all (readiness before the first command waits for it)."""

    def shows(self, connection: Connection, present: bool) -> bool:
        """Whether the source agrees that `connection` is latched (present) or gone."""

    def mismatch(self, expected: frozenset[Connection]) -> tuple[frozenset[Connection], frozenset[Connection]] | None:
        """(missing, unexpected) connections against `expected`, or None when the source agrees."""

    def reported(self) -> frozenset[Connection] | None:
        """The connections the source reports, to rebuild the configuration after a stop (None: no report)."""


@dataclass(frozen=True)
class FkOnly:
    """A real fleet: FK of the measured θ is the only evidence of a latch; nothing to wait for."""

    def ready(self) -> bool:
        return True

    def shows(self, connection: Connection, present: bool) -> bool:
        return True

    def mismatch(self, expected: frozenset[Connection]) -> tuple[frozenset[Connection], frozenset[Connection]] | None:
        return None

    def reported(self) -> frozenset[Connection] | None:
        return None


class LatchTopic:
    """FK plus a latch sensor read by `read()` (fake hardware: /rhomorph/ground_truth_latches).

    `required`: readiness waits for the sensor's first report. Before that report the sensor
    does not contradict anything (as before readiness existed: an FK-confirmed latch passes).
    """

    def __init__(self, read: Callable[[], frozenset[Connection] | None], required: bool = True) -> None:
        self._read = read
        self.required = required

    def ready(self) -> bool:
        return not self.required or self._read() is not None

    def shows(self, connection: Connection, present: bool) -> bool:
        latched = self._read()
        return latched is None or (connection in latched) == present

    def mismatch(self, expected: frozenset[Connection]) -> tuple[frozenset[Connection], frozenset[Connection]] | None:
        latched = self._read()
        if latched is None or latched == expected:
            return None
        return expected - latched, latched - expected

    def reported(self) -> frozenset[Connection] | None:
        return self._read()


@dataclass(frozen=True)
class ExecutionSettings:
    """Tolerances and deadlines of execution (rad, rad/s, s, mm, deg)."""

    max_speed: float = 0.5
    theta_tol: float = math.radians(0.5)
    slack_mm: float = DEFAULT_SLACK_COUNTS * CableModel().mm_per_count  # the drivers' default
    module_slack_mm: Mapping[int, float] = field(default_factory=dict)  # per module (the fleet file's)
    deadline_factor: float = 1.5
    deadline_margin_s: float = 2.0
    silent_timeout_s: float = 1.5
    # before the first command: how long to wait for every involved module's first fresh
    # telemetry (and the latch source's first message) before aborting NOT_READY; a goal sent
    # right after bringup may come before the planner's subscriptions are matched (DDS
    # discovery takes seconds on a loaded machine), which is not a module gone silent
    ready_timeout_s: float = 15.0
    # of ready_timeout_s, how much the caller already waited for the same readiness before
    # handing over (the planner node measures the fleet first): reported in NOT_READY's message
    ready_waited_s: float = 0.0
    # after a fault or a cancel, before the result and the state file: wait this long for
    # telemetry of every module newer than the stop, with the modules standing still for
    # `still_s` (θ within theta_tol), then read the configuration from it and the latch source
    reread_timeout_s: float = 10.0
    still_s: float = 0.2
    align_tol_mm: float = 5.0
    align_tol_deg: float = 3.0
    separation_mm: float = 15.0
    latch_timeout_s: float = 2.0
    magnet_switch_s: float = 0.05  # wait after a release when the module does not report it
    magnet_settle_s: float = 0.005  # after the module reports the release: the field decays
    poll_s: float = 0.005
    feedback_period_s: float = 0.1

    def slack_mm_of(self, modules: Iterable[int]) -> dict[int, float]:
        """Cable slack [mm] of each module: the fleet file's value, else slack_mm."""
        return {m: self.module_slack_mm.get(m, self.slack_mm) for m in modules}


@dataclass(frozen=True)
class Feedback:
    """Progress of a running goal (module ids with target / measured θ [rad])."""

    step: int
    steps_total: int
    phase: Phase
    pair_connect: Connection | None
    pair_disconnect: Connection | None
    module_ids: tuple[int, ...] = ()
    target_theta: tuple[float, ...] = ()
    measured_theta: tuple[float, ...] = ()
    progress: float = 0.0


@dataclass
class ExecutionResult:
    """Outcome: the code, a message naming step and modules, the real configuration."""

    success: bool
    code: ErrorCode
    message: str
    steps_executed: int
    steps_total: int
    configuration: Configuration
    parents: Mapping[int, Connection | None] = field(default_factory=dict)
    timings: list[tuple[int, str, float]] = field(default_factory=list)  # (step, phase, s)
