"""θ calibration and the closed θ loop on the AS5600 reading (pure, no rclpy).

Angles in rad unless a name ends in _deg; servo positions in servo counts. The actuator model
(CableModel) is rhomorph_kinematics.mechanics'; the cable slack is followed here (ThetaController.track).
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

from rhomorph_kinematics.constants import DEFAULT_SLACK_COUNTS, THETA_MAX, THETA_MIN
from rhomorph_kinematics.mechanics import CableModel

from .errors import CalibrationError, CommandRejectedError

@dataclass(frozen=True)
class Calibration:
    """AS5600 calibration: θ = direction * (raw - zero_offset_count) * 2π / counts_per_turn (mod 2π)."""

    zero_offset_count: int = 0
    direction: int = 1
    counts_per_turn: int = 4096

    def __post_init__(self) -> None:
        if self.direction not in (1, -1):
            raise CalibrationError(f"direction must be +1 or -1, got {self.direction}")
        if self.counts_per_turn <= 0:
            raise CalibrationError(f"counts_per_turn must be > 0, got {self.counts_per_turn}")
        if not 0 <= self.zero_offset_count < self.counts_per_turn:
            raise CalibrationError(
                f"zero_offset_count must be in [0, {self.counts_per_turn}), got {self.zero_offset_count}")

    def theta(self, raw: int) -> float:
        """θ [rad] in [0, 2π) from a raw AS5600 count."""
        steps = (self.direction * (raw - self.zero_offset_count)) % self.counts_per_turn
        return steps * 2.0 * math.pi / self.counts_per_turn

    def raw(self, theta: float) -> int:
        """Raw count (0..counts_per_turn-1) the encoder reads at θ [rad] (inverse of `theta`)."""
        steps = round(theta * self.counts_per_turn / (2.0 * math.pi))
        return (self.zero_offset_count + self.direction * steps) % self.counts_per_turn


def validate_theta_target(theta: float, max_speed: float = 0.0) -> None:
    """Raise CommandRejectedError unless θ [rad] is finite and in [45°, 135°] and max_speed [rad/s] >= 0."""
    if not math.isfinite(theta):
        raise CommandRejectedError(f"θ target {theta} is not a finite number")
    if not THETA_MIN - 1e-9 <= theta <= THETA_MAX + 1e-9:
        raise CommandRejectedError(
            f"θ target {math.degrees(theta):.2f}° is outside [45°, 135°]")
    if not math.isfinite(max_speed) or max_speed < 0.0:
        raise CommandRejectedError(f"max_speed {max_speed} rad/s must be finite and >= 0")


@dataclass
class ControllerConfig:
    """Tuning of the θ loop: tolerance [rad], settle detection, slack estimate [servo counts], limits."""

    tolerance: float = math.radians(0.5)
    aim: float = math.radians(0.2)  # corrections stop once |error| <= aim (margin inside tolerance)
    slack_counts: float = DEFAULT_SLACK_COUNTS
    settle_counts: int = 30  # servo within this of its target counts as arrived
    settle_samples: int = 3  # consecutive samples with θ still (within 1.5 encoder counts)
    max_corrections: int = 12
    timeout_s: float = 20.0
    correction_gain: float = 0.9
    # in-flight re-aim: once θ has moved this far on a taut cable, a least-squares line
    # through every taut sample (servo counts against model counts) gives the real servo
    # counts per model count (winch and gearing against the nominal) and the servo count of
    # the target; the servo is re-aimed while it still travels, and the scale is remembered
    # for the next move's feed-forward
    reaim_after: float = math.radians(4.0)
    reaim_until: float = 0.15  # no re-aim once less than this fraction of the move remains
    reaim_min_counts: float = 15.0
    reaim_max: int = 8
    scale_limits: tuple[float, float] = (0.8, 1.25)


@dataclass
class ThetaController:
    """Closes the loop on measured θ: feed-forward through the cable model plus slack-aware corrections.

    `start` and `update` return a servo target [counts] to send, or None when nothing changes.
    """

    model: CableModel = field(default_factory=CableModel)
    config: ControllerConfig = field(default_factory=ControllerConfig)
    target: float = math.nan
    servo_command: int | None = None
    reached: bool = False
    failed: str = ""
    corrections: int = 0
    # servo minus cable position [counts], within ±slack/2: where the servo stands in the
    # cable slack (the backlash), followed through every servo position reported; 0 (the
    # middle) until known
    _backlash: float = 0.0
    _servo_seen: int | None = None
    _dir: int = 0
    _started: float = 0.0
    _history: list[float] = field(default_factory=list)
    scale: float = 1.0  # learned servo counts per nominal model count
    reaims: int = 0
    _taut: bool = False  # the cable is taut on this move's side (θ follows the servo)
    _fit: list[float] = field(default_factory=lambda: [0.0] * 5)  # n, Σx, Σy, Σxx, Σxy
    _x0: float = math.nan  # model counts where the cable went taut this move
    _theta0: float = math.nan

    @property
    def active(self) -> bool:
        """A target is being tracked (reached or not)."""
        return math.isfinite(self.target)

    def track(self, servo_position: int) -> None:
        """Follow the servo through the cable slack: the cable moves only once the servo has
        crossed the slack, so the backlash is the running sum of the servo's moves, clipped to
        ±slack/2. Called with every servo position the module reports (idempotent for the same
        one). Until 2026-12-17 the slack to take up came from the last commanded direction
        alone: a target that came while a reversal was still inside the slack (the planner's
        next phase during the driver's overshoot correction) took up a whole slack again, and
        θ ran up to 10° past a 0.5° step."""
        if self._servo_seen is not None:
            half = self.config.slack_counts / 2.0
            self._backlash = max(-half, min(half, self._backlash + servo_position - self._servo_seen))
        self._servo_seen = servo_position

    def slack_towards(self, direction: int) -> float:
        """Servo travel [counts] before the cable moves in `direction` (+1 wind, -1 unwind):
        0 right after a move that way, the whole slack after one the other way, half when
        nothing is known; the rest of it when a reversal was interrupted inside the slack."""
        return self.config.slack_counts / 2.0 - direction * self._backlash

    def forget_slack(self) -> None:
        """The module reset (its servo counts start again): the backlash is unknown."""
        self._backlash = 0.0
        self._servo_seen = None

    def start(self, target: float, theta: float, servo_position: int, now: float) -> int:
        """Begin tracking θ target [rad] from the current θ [rad] / servo counts; returns the first servo target."""
        validate_theta_target(target)
        self.target = target
        self.reached = abs(target - theta) <= self.config.tolerance
        self.failed = ""
        self.corrections = 0
        self._started = now
        self._history.clear()
        direction = 1 if target > theta else -1
        self.track(servo_position)
        slack = direction * self.slack_towards(direction)
        self._dir = direction
        self._taut = False
        self._fit = [0.0] * 5
        self._x0 = math.nan
        self._theta0 = theta
        self.reaims = 0
        travel = self.scale * (self.model.counts(target) - self.model.counts(theta))
        self.servo_command = round(servo_position + travel + slack)
        return self.servo_command

    def _reaim(self, theta: float, servo_position: int) -> int | None:
        """While travelling on a taut cable: fit the scale, maybe re-aim the servo target.

        servo = c + k * model_counts(θ) on the taut part of the move; the fit over every
        sample averages the encoder noise (a two-point estimate put the landing up to 0.6°
        off with the simulator's 0.5-count noise).
        """
        cfg = self.config
        if not self._taut:
            if self._dir * (theta - self._theta0) < math.radians(1.0):
                return None
            self._taut = True  # the slack is taken up: θ follows the servo from here
        x = self.model.counts(theta)
        y = float(servo_position)
        if not math.isfinite(self._x0):
            self._x0 = x
        xr = x - self._x0  # centred for numerical conditioning
        f = self._fit
        f[0] += 1.0
        f[1] += xr
        f[2] += y
        f[3] += xr * xr
        f[4] += xr * y
        if self.reaims >= cfg.reaim_max or abs(xr) < cfg.reaim_after * self.model.counts_per_rad(theta):
            return None
        n, sx, sy, sxx, sxy = f
        den = n * sxx - sx * sx
        if n < 3 or den <= 1e-9:
            return None
        k = (n * sxy - sx * sy) / den
        lo, hi = cfg.scale_limits
        if not lo <= k <= hi:
            return None
        c = (sy - k * sx) / n
        remaining = self.model.counts(self.target) - x
        if self._dir * remaining <= 0:
            return None
        self.scale = k
        if abs(self.target - theta) < cfg.reaim_until * abs(self.target - self._theta0):
            return None  # too late to re-aim smoothly (the servo decelerates): only learn
        aim = round(c + k * (self.model.counts(self.target) - self._x0))
        if abs(aim - (self.servo_command or 0)) < cfg.reaim_min_counts:
            return None
        self.reaims += 1
        self.servo_command = aim
        return aim

    def stop(self) -> None:
        """Stop tracking (idle)."""
        self.target = math.nan
        self.reached = False

    def update(self, theta: float, servo_position: int, servo_target_echo: int, now: float) -> int | None:
        """Feed one telemetry sample (θ [rad], servo counts, module's servo target); maybe return a new target."""
        self.track(servo_position)
        if not self.active or self.servo_command is None:
            return None
        cfg = self.config
        error = self.target - theta
        self.reached = abs(error) <= cfg.tolerance
        self._history.append(theta)
        del self._history[:-cfg.settle_samples]
        if self.failed:
            return None
        if now - self._started > cfg.timeout_s and not self.reached:
            self.failed = f"θ target not reached within {cfg.timeout_s:.0f} s (error {math.degrees(error):.2f}°)"
            return None
        if servo_target_echo != self.servo_command or abs(servo_position - self.servo_command) > cfg.settle_counts:
            if servo_target_echo == self.servo_command and not self.corrections:
                return self._reaim(theta, servo_position)
            return None  # still travelling (or the command has not reached the module yet)
        if len(self._history) < cfg.settle_samples:
            return None
        still = max(self._history) - min(self._history) <= 1.5 * 2 * math.pi / 4096
        if not still:
            return None
        mean_theta = sum(self._history) / len(self._history)
        error = self.target - mean_theta
        if abs(error) <= cfg.aim:
            return None
        if self.corrections >= cfg.max_corrections:
            if not self.reached:
                self.failed = f"θ target not reached after {cfg.max_corrections} corrections"
            return None
        delta = cfg.correction_gain * error * self.model.counts_per_rad(mean_theta)
        direction = 1 if delta > 0 else -1
        delta += direction * self.slack_towards(direction)  # the slack on the other side first
        self.corrections += 1
        self._history.clear()
        self.servo_command = round(self.servo_command + delta)
        return self.servo_command

    def speed_counts(self, max_speed: float, theta: float) -> int:
        """Servo speed [counts/s, u16] for a θ speed limit [rad/s] at θ; 0 = module default."""
        if max_speed <= 0.0:
            return 0
        return max(1, min(0xFFFF, round(max_speed * self.model.counts_per_rad(theta))))
