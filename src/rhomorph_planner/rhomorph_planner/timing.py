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


@dataclass(frozen=True)
class MorphSchedule:
    """When to command each module [s after the first command], at which θ speed limit
    [rad/s, at its start θ], and the morph's duration [s]."""

    speeds: dict[int, float]
    delays: dict[int, float]
    duration: float


def lockstep_schedule(start: Mapping[int, float], targets: Mapping[int, float], max_speed: float,
                      slack_mm: Mapping[int, float], lockstep: set[int],
                      ratio_cap: float = 1.0, min_travel_mm: float = 1.0) -> MorphSchedule:
    """synchronised_speeds, plus lockstep for the modules of a closed loop.

    The modules of a latched loop must move together all the way, not only arrive at
    once: the dry run proved the cable path (every cable winding linearly, at one common
    fraction), and a loop whose modules leave that path is pulled apart. A module that
    reverses first takes up its cable slack while θ stands still; when every module starts
    at once, the others move θ during that time and the loop opens (15.7 mm in the μ → F
    demonstration's step 2; the simulator tore the latch). So the loop's modules get one common θ-motion interval [t_s, D] ending with the
    phase: module m winds its θ travel T_m over τ = D − t_s and is commanded S_m / v_m before
    t_s (S_m its slack, v_m = T_m / τ), the one with the largest S/T first, at once. With
    r = max S/T, t_s = r τ, and D grows only if the loop's fastest module would otherwise
    exceed the speed limit. A module with S/T above `ratio_cap` (a short move after a
    reversal) would make the loop crawl; it keeps the plain synchronised schedule.
    """
    speeds, duration = synchronised_speeds(start, targets, max_speed, slack_mm)
    delays = {m: 0.0 for m in targets}
    travel = _cable_travel_mm(start, targets)
    ratio = {m: slack_mm.get(m, 0.0) / travel[m] for m in targets if travel[m] > min_travel_mm}
    group = [m for m in targets if m in lockstep and m in ratio and ratio[m] <= ratio_cap]
    if len(group) < 2 or duration <= 0.0:
        return MorphSchedule(speeds, delays, duration)
    r = max(ratio[m] for m in group)
    v_max = _cable_speed_mm_s(max_speed)
    need = max(travel[m] for m in group) / v_max * (1.0 + r)
    if need > duration:  # the loop sets the pace: every other module slows to arrive with it
        for m in targets:
            if m not in group:
                speeds[m] *= duration / need
        duration = need
    tau = duration / (1.0 + r)
    for m in group:
        speeds[m] = _theta_speed(travel[m] / tau, start[m])
        delays[m] = tau * (r - ratio[m])
    return MorphSchedule(speeds, delays, duration)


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
