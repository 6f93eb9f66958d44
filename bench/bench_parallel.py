"""Parallel rounds benchmark: the same reconfiguration sequentially and in parallel rounds.

For the comb fleets of 25, 50 and 100 modules (src/rhomorph_bringup/config/comb_<n>.yaml,
spread over 3, 5 and 9 fake gateways) and their goals (comb_<n>_pairs.yaml: every tooth's
forward pivot, then half of them back: two rounds), in one run:
- planning in-process: the sequential dry run (Planner.plan) and the rounds (plan_rounds,
  which includes it), median of 3;
- execution: RUNS fresh graphs per mode (fake_hardware, fleet drivers, planner in a private
  ROS domain), goal `sequential: true` and then the default (parallel), at the fake servo's
  speed limit; wall time from sending the goal to its result (dry run included), median;
- physical minimum of each mode, from the simulator's own servo model (bench_planner's
  physical_minimum: cable travel + slack at the speed limit with its ramps, one radio slot
  per magnet switch), for the parallel one per round the longest step of the round.
Prints the figures and the ratios parallel / sequential (goal <= 0.5 for n >= 25) and wall /
minimum. RHOMORPH_BENCH_RUNS (default 1) runs per mode; RHOMORPH_BENCH_SIZES (default
"25,50,100") the fleets; RHOMORPH_BENCH_MODES (default "sequential,parallel");
RHOMORPH_BENCH_TELEMETRY_MS (default 20) the drivers' telemetry period.
"""
from __future__ import annotations

import os
import statistics
import sys
import tempfile
import time
from pathlib import Path
from types import SimpleNamespace

sys.path.insert(0, str(Path(__file__).resolve().parent))

from bench_planner import (PLANNER_PARAMS, SERVO_SPEED, _counts_per_mm,  # noqa: E402
                           physical_minimum)

RUNS = int(os.environ.get("RHOMORPH_BENCH_RUNS", "1"))
SIZES = [int(n) for n in os.environ.get("RHOMORPH_BENCH_SIZES", "25,50,100").split(",")]
MODES = [m == "sequential" for m in os.environ.get("RHOMORPH_BENCH_MODES",
                                                  "sequential,parallel").split(",")]
DEADLINE_MARGIN_S = 8.0
TELEMETRY_MS = int(os.environ.get("RHOMORPH_BENCH_TELEMETRY_MS", "20"))  # the drivers' poll period
CFG = Path(__file__).resolve().parent.parent / "src" / "rhomorph_bringup" / "config"


def _execute(fleet: Path, module_ids: list[int], goal: object, timeout: float
             ) -> tuple[float | None, str]:
    """One fresh graph, one goal: (wall time [s], or None when it failed; a note)."""
    from rhomorph_bringup.supervisor import GraphSpec, Supervisor

    from rhomorph_planner.client import ReconfigureClient

    with tempfile.TemporaryDirectory(prefix="rhomorph_bench_par_") as tmp:
        spec = GraphSpec(fleet_file=fleet, workdir=Path(tmp), kinematics=False,
                         sim_params={"servo_speed_counts_s": SERVO_SPEED,
                                     "ground_truth_rate_hz": 5.0})
        spec.planner_params.update(PLANNER_PARAMS)
        # the morph deadline is a fault detector, not part of the figure: on the shared 2-core
        # machine the simulator of 50-100 modules runs behind real time while a round moves
        # two dozen of them (comb_50 round 1 stopped 0.7° short of 120° at the 2.9 s deadline)
        spec.planner_params["deadline_margin_s"] = DEADLINE_MARGIN_S
        # the same for the latch / release confirmations (comb_100 at a load of 14: "M40 did not
        # report connector P3 released within 2.0 s" in the sequential run)
        spec.planner_params["latch_timeout_s"] = DEADLINE_MARGIN_S
        spec.fleet_params["telemetry_period_ms"] = TELEMETRY_MS
        with Supervisor(spec) as sup:
            client = ReconfigureClient("rhomorph_bench_parallel")
            try:
                client.wait_for_server(120.0)
                client.wait_for_telemetry(module_ids, 120.0)
                o = client.send(goal, timeout)
            finally:
                client.close()
            log = sup.log_tail("planner", 40000)
            if not o.result.success:
                warn = [ln for name in ("planner", "fleet", "fake_hardware")
                        for ln in sup.log_tail(name, 200000).splitlines() if "WARN" in ln or "ERROR" in ln]
                return None, f"FAILED: {o.result.error_msg}; " + " | ".join(warn[-4:])
    lines = log.splitlines()
    rounds = next((ln.split("rounds: ")[1] for ln in lines if "rounds: " in ln), "")
    # where the wall went, from the planner's own log: the dry run in the node, each round
    dry = next((ln.split("(")[-1].split(")")[0] for ln in lines if "dry run: " in ln), "?")
    times = next((ln.split("round times: ")[1] for ln in lines if "round times: " in ln), "?")
    return o.wall_s, (f"{o.result.steps_executed} steps, {o.result.rounds_executed} rounds; dry run "
                      f"{dry}; round times {times}; {rounds}")


def main() -> int:
    """Run the benchmark and print its figures."""
    import math

    from rhomorph_bringup.supervisor import claim_private_domain

    domain = claim_private_domain()
    from rhomorph_kinematics.configuration import Connection

    from rhomorph_planner.algorithm import Pair, Planner
    from rhomorph_planner.conversions import pairs_to_goal
    from rhomorph_planner.goalfile import load_goal
    from rhomorph_planner.persistence import load_configuration
    from rhomorph_planner.rounds import plan_rounds

    limit_rad_s = SERVO_SPEED / (2.0 * 140.0 * math.sin(math.pi / 4.0) * _counts_per_mm(5.0))
    print(f"bench_parallel: ROS_DOMAIN_ID={domain}, fake servo {SERVO_SPEED:.0f} counts/s "
          f"(θ speed at 90° = {limit_rad_s:.3f} rad/s), {RUNS} run(s) per mode", flush=True)
    rows = []
    for n in SIZES:
        fleet = CFG / f"comb_{n}.yaml"
        config, parents = load_configuration(fleet)
        goal_file = load_goal(CFG / f"comb_{n}_pairs.yaml")
        pairs = [Pair(Connection(*c), Connection(*d)) for c, d in goal_file.pairs]
        seq_ms, par_ms = [], []
        rp = None
        for _ in range(3):
            t0 = time.perf_counter()
            Planner().plan(config, pairs, parents)
            seq_ms.append(1e3 * (time.perf_counter() - t0))
            t0 = time.perf_counter()
            rp = plan_rounds(Planner(), config, pairs, parents)
            par_ms.append(1e3 * (time.perf_counter() - t0))
        assert rp is not None
        sizes = [len(r.groups) for r in rp.rounds]
        min_seq = physical_minimum(rp.sequential)
        min_par = physical_minimum(SimpleNamespace(steps=rp.rounds))  # each round: its longest step
        walls: dict[bool, list[float]] = {True: [], False: []}
        notes: dict[bool, str] = {}
        timeout = 60.0 + 10.0 * len(pairs)
        failed = False
        for _ in range(RUNS):
            for sequential in MODES:
                goal = pairs_to_goal(goal_file.pairs, limit_rad_s, sequential=sequential)
                wall, note = _execute(fleet, sorted(config.modules), goal, timeout)
                mode = "sequential" if sequential else "parallel  "
                if wall is None:
                    print(f"comb_{n} {mode}: {note}", flush=True)
                    failed = True
                    break
                walls[sequential].append(wall)
                notes[sequential] = note
                print(f"comb_{n} {mode}: {wall:7.2f} s ({note})", flush=True)
            if failed:
                break
        # medians of the runs that completed (a failed run ends the size; its line says why)
        med = {k: statistics.median(v) if v else math.nan for k, v in walls.items()}
        rows.append((n, len(pairs), sizes, statistics.median(seq_ms), statistics.median(par_ms),
                     min_seq, min_par, med[True], med[False]))
    print()
    print(f"{'fleet':<6} {'steps':>5} {'rounds':>12} {'dry run':>9} {'rounds':>9} "
          f"{'seq min':>8} {'seq wall':>9} {'ratio':>6} {'par min':>8} {'par wall':>9} {'ratio':>6} "
          f"{'par/seq':>8}")
    for n, steps, sizes, s_ms, p_ms, mn_s, mn_p, w_s, w_p in rows:
        print(f"{n:<6} {steps:>5} {'+'.join(map(str, sizes)):>12} {s_ms:7.0f}ms {p_ms:7.0f}ms "
              f"{mn_s:7.2f}s {w_s:8.2f}s {w_s / mn_s:6.2f} {mn_p:7.2f}s {w_p:8.2f}s {w_p / mn_p:6.2f} "
              f"{w_p / w_s:8.3f}")
    print("(nan: a run failed, see its line above; the physical minima are the model's)")
    print("\ngoal: parallel wall <= 0.5 x sequential wall for n >= 25 (walls: median of "
          f"{RUNS} run(s), goal sent -> result, dry run included; min: the physical minimum, "
          "for the rounds the longest step of each round)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
