"""Planner benchmark: the paper's (a) and (b) on fake hardware, wall time vs the physical minimum.

For each scenario:
- planning: the dry run (Algorithm 1 on the model) in-process, median of 20, and through the
  action server (dry_run goal round trip), median of 5;
- execution: RUNS fresh graphs (fake_hardware, fleet drivers, planner in a private ROS
  domain), the goal at the fake servo's speed limit; wall time from sending the goal to its
  result (dry run included), median;
- physical minimum, from the simulator's own servo model: per phase the slowest module's
  servo counts (cable travel |ΔL| over the true winch, plus the cable slack taken up at
  each reversal) at the servo speed limit with its acceleration ramp, until θ is within the
  planner's tolerance of the target (the last tolerance's worth of counts is covered during
  the deceleration, so that part of the ramp is not needed), plus one radio
  command slot (telemetry period) per magnet switch (latch and release). Two figures: the
  loose bound lets every phase start from rest at the previous arrival; the tight one also
  makes a servo that reverses stop first (it cannot reverse while it still decelerates).
  Both use the noise-free θ: with the simulator's 0.5-count encoder noise a reading can enter
  the tolerance ~1.5 counts early, up to ~10 ms per phase before the bound says it can.
Prints the figures and the ratio wall / minimum (target 1.05).
"""
from __future__ import annotations

import math
import os
import statistics
import sys
import tempfile
import time
from pathlib import Path
from typing import TYPE_CHECKING

if TYPE_CHECKING:  # imported at run time after the workspace's paths are set up
    from rhomorph_planner.algorithm import Plan

RUNS = int(os.environ.get("RHOMORPH_BENCH_RUNS", "3"))
SERVO_SPEED = 13500.0       # counts/s: fake_hardware default (≈ 60°/s of θ at 90°)
SERVO_ACCEL = 40000.0       # counts/s²: fake_hardware default
SLACK = 1500.0              # counts: fake_hardware default cable slack
TRUE_WINCH_MM = 5.1         # fake_hardware default (the driver assumes 5.0)
TELEMETRY_S = 0.02          # one radio command slot ≈ one telemetry period
# the fake hardware's magnets switch when the command arrives (no field to decay): no settle
PLANNER_PARAMS = {"theta_tol_deg": float(os.environ.get("RHOMORPH_BENCH_TOL_DEG", "0.5")),
                  "magnet_settle_s": 0.0}
TOL_RAD = math.radians(PLANNER_PARAMS["theta_tol_deg"])


def _counts_per_mm(winch_mm: float) -> float:
    return 4096.0 / (2.0 * math.pi * winch_mm * 24.0 / 12.0)


def _servo_time(counts: float) -> float:
    """Trapezoid time [s] of a servo move of `counts` at SERVO_SPEED / SERVO_ACCEL."""
    if counts <= 0:
        return 0.0
    ramp = SERVO_SPEED ** 2 / SERVO_ACCEL
    if counts >= ramp:
        return counts / SERVO_SPEED + SERVO_SPEED / SERVO_ACCEL
    return 2.0 * math.sqrt(counts / SERVO_ACCEL)


def physical_minimum(plan: Plan, reversal_stops: bool = False) -> float:
    """Minimum execution time [s] of a plan on the simulated hardware (see module doc).

    Per phase, each module's servo makes its stroke (cable travel over the true winch plus the
    slack it takes up) on the trapezoid of the speed and acceleration limits; the phase ends
    when the last module's θ is within the tolerance, which it reaches while it still
    decelerates through the last tolerance's worth of counts.

    `reversal_stops`: a servo cannot reverse before it has stopped, so a module whose next
    stroke goes the other way starts it no earlier than the end of its previous deceleration
    (the magnet switching in between overlaps with it). At a θ limit the mechanical stop may
    end the stroke early, so there the stroke counts as ended on arrival. Without it, every
    phase starts from rest at the previous arrival: a looser bound.
    """
    from rhomorph_kinematics.constants import THETA_MAX, THETA_MIN
    from rhomorph_kinematics.mechanics import cable_length_mm

    cpm = _counts_per_mm(TRUE_WINCH_MM)
    last_dir: dict[int, int] = {}
    at_rest: dict[int, float] = {}  # when each module's servo has stopped [s]
    t = 0.0
    for step in plan.steps:
        start = step.before.thetas()
        for k, (frm, to) in enumerate(((start, step.morph_targets),
                                       (dict(step.morph_targets), step.back_targets))):
            phase_end = t
            for m, target in to.items():
                d_l = cable_length_mm(frm[m]) - cable_length_mm(target)  # > 0: cable wound in
                direction = 1 if d_l > 0 else -1
                counts = abs(d_l) * cpm
                begin = t
                if m in last_dir and last_dir[m] != direction:
                    counts += SLACK
                    if reversal_stops:
                        begin = max(t, at_rest.get(m, t))
                elif m not in last_dir:
                    counts += SLACK / 2.0
                last_dir[m] = direction
                # arrival = θ within the tolerance (the planner's own criterion): the last
                # tol_counts of the stroke are covered while the servo decelerates
                tol_counts = min(counts, TOL_RAD * 2.0 * 140.0 * math.sin(target / 2.0) * cpm)
                stroke = _servo_time(counts)
                arrival = begin + stroke - math.sqrt(2.0 * tol_counts / SERVO_ACCEL)
                at_limit = min(abs(target - THETA_MAX), abs(target - THETA_MIN)) < 1e-6
                at_rest[m] = arrival if at_limit else begin + stroke
                phase_end = max(phase_end, arrival)
            t = phase_end
            if k == 0:
                t += 2.0 * TELEMETRY_S  # latch, then release, between the morph and the morph back
    return t


def main() -> int:
    """Run the benchmark and print its figures."""
    from rhomorph_bringup.supervisor import GraphSpec, Supervisor, claim_private_domain

    domain = claim_private_domain()
    from rhomorph_kinematics.configuration import Connection

    from rhomorph_planner.algorithm import Pair, Planner
    from rhomorph_planner.client import ReconfigureClient
    from rhomorph_planner.conversions import pairs_to_goal
    from rhomorph_planner.goalfile import load_goal
    from rhomorph_planner.persistence import load_configuration

    cfg_dir = Path(__file__).resolve().parent.parent / "src" / "rhomorph_bringup" / "config"
    # θ speed at 90° that makes the longest-travel servo wind at exactly SERVO_SPEED
    # (the driver converts with the nominal 5 mm winch)
    limit_rad_s = SERVO_SPEED / (2.0 * 140.0 * math.sin(math.pi / 4.0) * _counts_per_mm(5.0))
    print(f"bench_planner: ROS_DOMAIN_ID={domain}, fake servo {SERVO_SPEED:.0f} counts/s "
          f"(θ speed at 90° = {limit_rad_s:.3f} rad/s = {math.degrees(limit_rad_s):.1f}°/s), "
          f"{RUNS} runs per scenario")
    rows = []
    for label, fleet, pairs_name in (("(a) 3-module", "three_module.yaml", "three_module_pairs.yaml"),
                                     ("(b) mu -> F", "mu_seven.yaml", "mu_to_f_pairs.yaml")):
        config, parents = load_configuration(cfg_dir / fleet)
        goal_file = load_goal(cfg_dir / pairs_name)
        pairs = [Pair(Connection(*c), Connection(*d)) for c, d in goal_file.pairs]
        planner = Planner()
        times = []
        plan = None
        for _ in range(20):
            t0 = time.perf_counter()
            plan = planner.plan(config, pairs, parents)
            times.append(time.perf_counter() - t0)
        plan_ms = 1e3 * statistics.median(times)
        minimum = physical_minimum(plan)
        tight = physical_minimum(plan, reversal_stops=True)
        walls, dry_ms = [], []
        for run in range(RUNS):
            with tempfile.TemporaryDirectory(prefix="rhomorph_bench_") as tmp:
                spec = GraphSpec(fleet_file=cfg_dir / fleet, workdir=Path(tmp), kinematics=False,
                                 sim_params={"servo_speed_counts_s": SERVO_SPEED,
                                             "ground_truth_rate_hz": 20.0})
                spec.planner_params.update(PLANNER_PARAMS)
                with Supervisor(spec) as sup:
                    client = ReconfigureClient("rhomorph_bench")
                    try:
                        client.wait_for_server(60.0)
                        client.wait_for_telemetry(sorted(config.modules), 60.0)
                        if run == 0:
                            for _ in range(5):
                                o = client.send(pairs_to_goal(goal_file.pairs, dry_run=True), 30.0)
                                dry_ms.append(1e3 * o.wall_s)
                        o = client.send(pairs_to_goal(goal_file.pairs, limit_rad_s), 120.0)
                    finally:
                        client.close()
                    if not o.result.success:
                        for name in ("planner", "fleet", "fake_hardware"):
                            print(f"----- {name} -----\n{sup.log_tail(name, 2500)}")
                    phase_line = next((ln.split("phase times: ")[1] for ln in
                                       sup.log_tail("planner", 20000).splitlines()
                                       if "phase times: " in ln), "")
                if not o.result.success:
                    print(f"{label}: run {run + 1} FAILED: {o.result.error_msg}")
                    return 1
                walls.append(o.wall_s)
        wall = statistics.median(walls)
        rows.append((label, plan_ms, statistics.median(dry_ms), minimum, tight, wall, walls))
        print(f"{label}: planner phase times of the last run: {phase_line}", flush=True)
    print()
    print(f"{'scenario':<14} {'dry run':>9} {'dry run':>10} {'minimum':>8} {'ratio':>6} "
          f"{'minimum':>8} {'ratio':>6} {'wall':>8}")
    print(f"{'':<14} {'in-proc':>9} {'(action)':>10} {'loose':>8} {'':>6} {'tight':>8} {'':>6} "
          f"{'median':>8}")
    for label, p_ms, d_ms, mn, tg, w, ws in rows:
        print(f"{label:<14} {p_ms:7.1f}ms {d_ms:8.1f}ms {mn:7.3f}s {w / mn:6.3f} {tg:7.3f}s "
              f"{w / tg:6.3f} {w:7.3f}s   runs: {', '.join(f'{x:.3f}' for x in ws)} s")
    print("\ntarget: wall <= 1.05 x physical minimum (wall includes the dry run and every "
          "confirmation; loose: each phase from rest at the previous arrival, tight: a "
          "reversing servo stops first)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
