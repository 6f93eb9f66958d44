"""Morph timing: how fast and when each module of a morph is commanded, so that every module
arrives at once and the modules of a latched loop move together (pure, no rclpy).

A module's servo winds its cable at a constant speed; lengths in mm, angles in rad, speeds
in rad/s (θ) or mm/s (cable), times in s.
"""
from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass

import networkx as nx

from rhomorph_kinematics import mechanics
from rhomorph_kinematics.configuration import Configuration
from rhomorph_kinematics.constants import A_MM
from rhomorph_kinematics.mechanics import slack_to_take_up

from .algorithm import Plan


def _cable_speed_mm_s(max_speed: float) -> float:
    """Cable winding speed [mm/s] that moves θ at `max_speed` [rad/s] at θ = 90° (|dL/dθ| = 2a sin(θ/2))."""
    return max_speed * 2.0 * A_MM * math.sin(math.pi / 4.0)


def slack_to_take_up_mm(last_dir: Mapping[int, int], start: Mapping[int, float],
                        targets: Mapping[int, float], slack_mm: float | Mapping[int, float]) -> dict[int, float]:
    """Cable slack [mm of cable-equivalent servo travel] each module's servo must take up first.

    The drivers' own rule (rhomorph_kinematics.mechanics.slack_to_take_up) on the planner's record
    of each module's last commanded direction.
    """
    per_module = slack_mm if isinstance(slack_mm, Mapping) else {m: slack_mm for m in targets}
    return {m: slack_to_take_up(last_dir.get(m, 0), 1 if target > start[m] else -1, per_module[m])
            for m, target in targets.items()}


def _cable_travel_mm(start: Mapping[int, float], targets: Mapping[int, float]) -> dict[int, float]:
    """|L(target) - L(start)| per module [mm]: how far each cable winds."""
    return {m: abs(mechanics.cable_length_mm(targets[m]) - mechanics.cable_length_mm(start[m])) for m in targets}


def _theta_speed(cable_speed_mm_s: float, theta: float) -> float:
    """The θ speed limit [rad/s] at `theta` that winds the cable at `cable_speed_mm_s`
    (dL/dθ = -2a sin(θ/2)); at least 1e-3 (0 would mean the module's default speed)."""
    return max(cable_speed_mm_s / (2.0 * A_MM * math.sin(theta / 2.0)), 1e-3)


def synchronised_speeds(start: Mapping[int, float], targets: Mapping[int, float],
                        max_speed: float, slack_mm: Mapping[int, float] | None = None
                        ) -> tuple[dict[int, float], float]:
    """Per-module θ speed limits [rad/s, at each start θ] so every module arrives at once, and
    the duration [s].

    A module's servo winds its cable at a constant speed (the driver turns a θ speed at the
    start θ into a constant servo speed), so arrival is synchronised in cable length
    L(θ) = 4a cos(θ/2): the module with the longest cable travel winds at the speed limit
    (`max_speed` read as the θ speed at 90°), the others slower, all for the same duration.

    Servo travel that only takes up cable slack (`slack_mm`, see slack_to_take_up_mm) counts
    as travel: without it, a short move after a reversal crawled through its slack at the
    short move's low speed and arrived long after the others.
    """
    slack = slack_mm or {}
    travel = {m: t + slack.get(m, 0.0) for m, t in _cable_travel_mm(start, targets).items()}
    longest = max(travel.values(), default=0.0)
    if longest <= 1e-9:
        return {m: max_speed for m in targets}, 0.0
    duration = longest / _cable_speed_mm_s(max_speed)
    return {m: _theta_speed(travel[m] / duration, start[m]) for m in targets}, duration


def loop_modules(config: Configuration) -> set[int]:
    """Modules on a closed loop of latched connections: the ends of every connection that is
    not a bridge of the connection graph."""
    bridges = {frozenset(e) for e in nx.bridges(config.graph())}
    return {m for c in config.connections if frozenset((c.module_a, c.module_b)) not in bridges
            for m in (c.module_a, c.module_b)}


TAKE_UP_STEP_RAD = math.radians(0.5)  # a loop module's first command: this far toward its target


@dataclass(frozen=True)
class MorphSchedule:
    """How a morph is commanded (see `morph_schedule`).

    `speeds`: the θ speed limit [rad/s, at the start θ] of every module commanded its target
    at the start. `take_up`: the θ [rad] each gated module is commanded to at the start,
    at `max_speed`, a small step toward its target; `targets` of these wait until
    `slack_taken_up` holds for every one of them, then go out together at `loop_speeds`.
    `duration`: the expected morph [s], the take-up at the speed limit included;
    `loop_duration`: the time [s] the loop's motion is given after the take-up (the rest of
    `duration`).
    """

    speeds: dict[int, float]
    take_up: dict[int, float]
    duration: float
    loop_duration: float = 0.0


def morph_schedule(start: Mapping[int, float], targets: Mapping[int, float], max_speed: float,
                   slack_mm: Mapping[int, float], lockstep: set[int],
                   take_up_step: float = TAKE_UP_STEP_RAD) -> MorphSchedule:
    """synchronised_speeds, with a latched loop's modules started on telemetry, not a clock.

    The modules of a latched loop must move together all the way, not only arrive at once:
    the dry run proved the cable path (every cable winding linearly, at one common fraction),
    and a loop whose modules leave that path is pulled apart. A module that reverses takes up
    its cable slack first while θ stands still; when every module started at once, the others
    moved θ during that time and the loop opened (15.7 mm in the μ → F demonstration's step 2;
    the simulator tore the latch). Until 2026-12-17 the planner then staggered the loop's
    commands by the slack each saves (0.128 s and 0.151 s in that step), timed by the PC's
    clock: a planner paused 0.3 s between them (SIGSTOP; a GC pause or a loaded 2-core
    machine does the same) let the first ones move alone and tore the loop (18-21 mm).

    Now, when at least two moving modules are on a loop (`lockstep`), every moving module of
    the morph is first commanded only `take_up_step` toward its target: its driver takes up
    whatever slack it has (the driver's own record of the last direction, as in every target),
    θ moves that step and no more. The targets are sent together once telemetry shows every
    such θ moved (`slack_taken_up`), from taut cables, at `loop_speeds`: a starved planner
    only delays the whole morph, and no module moves far alone. The modules outside the loop
    wait with it (until 2026-12-17 they were commanded at the start on the plain schedule):
    the dry run proved one path for the whole morph, every module at one common fraction, and
    a module outside the loop that runs ahead while the loop waits leaves that path (a starved
    planner let M6, the module that makes step 2's connection, swing most of its 45° before
    the loop had moved). Modules that do not move get their own θ at the start.
    """
    speeds, duration = synchronised_speeds(start, targets, max_speed, slack_mm)
    group = [m for m in targets if abs(targets[m] - start[m]) > 1e-6]
    if sum(m in lockstep for m in group) < 2 or duration <= 0.0:
        return MorphSchedule(speeds, {}, duration)
    take_up = {m: start[m] + math.copysign(min(take_up_step, abs(targets[m] - start[m])),
                                           targets[m] - start[m]) for m in group}
    v_max = _cable_speed_mm_s(max_speed)
    travel = _cable_travel_mm(start, targets)
    take_up_s = max(slack_mm.get(m, 0.0) for m in group) / v_max
    duration = max(duration, take_up_s + max(travel[m] for m in group) / v_max)
    still = {m: v for m, v in speeds.items() if m not in take_up}
    return MorphSchedule(still, take_up, duration, duration - take_up_s)


def slack_taken_up(start: float, measured: float, take_up: float, theta_tol: float) -> bool:
    """Whether a loop module's take-up command shows a taut cable: θ [rad] moved half its step
    from `start` toward `take_up` (θ follows the servo only once the slack is taken up). A
    step under half of `theta_tol` (the module's whole move is that small) is not told from
    encoder noise: it counts as taken up at once."""
    step = take_up - start
    return abs(step) < 0.5 * theta_tol or math.copysign(1.0, step) * (measured - start) >= 0.5 * abs(step)


def loop_speeds(start: Mapping[int, float], targets: Mapping[int, float], max_speed: float,
                duration: float = 0.0) -> tuple[dict[int, float], float]:
    """The loop's speeds once its slack is taken up: synchronised from the measured θ, with no
    slack left, so every cable winds at one common fraction from one instant (the proven
    path), over `duration` [s] (MorphSchedule.loop_duration: the loop ends with the phase, no
    faster than it must) or the speed limit's shorter time; and that duration."""
    speeds, fastest = synchronised_speeds(start, targets, max_speed)
    if duration <= fastest or fastest <= 0.0:
        return speeds, fastest
    travel = _cable_travel_mm(start, targets)
    return {m: _theta_speed(travel[m] / duration, start[m]) for m in targets}, duration


def physical_minimum_s(plan: Plan, max_speed: float, magnet_switch_s: float) -> float:
    """Lower bound of a plan's execution [s]: synchronised cable travel at the speed limit
    (no acceleration, no slack) + one magnet switch for the latch and one for the release."""
    total = 0.0
    for step in plan.steps:
        start = step.before.thetas()
        total += synchronised_speeds(start, step.morph_targets, max_speed)[1]
        total += synchronised_speeds(dict(step.morph_targets), step.back_targets, max_speed)[1]
        total += 2.0 * magnet_switch_s
    return total
