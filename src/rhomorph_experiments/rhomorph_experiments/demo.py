"""`make demo`: the paper's experiment (b), "μ" -> "F" (7 modules), end to end on fake hardware.

Brings the graph up as processes (rhomorph_bringup's supervisor: fake_hardware, fleet
drivers, kinematics, planner), records it (`record`), sends the target shape of
config/mu_to_f_target.yaml to /rhomorph/reconfigure — the planner searches the shortest
morphpivoting sequence, then executes it with live progress; the demo prints the plan,
whether it is proven shortest and the planning time (`--pairs config/mu_to_f_pairs.yaml`
sends the hand-made pairs instead) — then leaves under
artifacts/demo/: the figure of the sequence of configurations (the dry run's model, like the
paper's simulation figure, plus the measured final state), the final configuration file, the
planner's persisted state, the bag and every process log. Exit 0 on success. `run_demo` is
the demo itself; the `scenario` executable's reconfig run is the same function.

Fake servo speed: 6750 counts/s ≈ 30°/s of θ at 90° (a brisk but realistic winch servo);
the planner's morph speed 0.5 rad/s ≈ 28.6°/s stays just under it, so the synchronised
speeds are the ones the modules really run.
"""
from __future__ import annotations

import argparse
import os
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from rhomorph_common import topics

SIM_SERVO_SPEED_COUNTS_S = 6750.0
PLANNER_SPEED_RAD_S = 0.5
GOAL_TIMEOUT_S = 170.0


def config_dir() -> Path:
    """rhomorph_bringup's config directory (fleet and pair files)."""
    from ament_index_python.packages import get_package_share_directory

    return Path(get_package_share_directory("rhomorph_bringup")) / "config"


@dataclass
class DemoRun:
    """What a run of the demo left: the proven plan, the goal's outcome, where things are."""

    plan: Any
    outcome: Any
    state_file: Path
    log_dir: Path
    bag: Path


def run_demo(out: Path, fleet: Path, pairs_file: Path | None, client_name: str = "rhomorph_demo",
             record_topics: tuple[str, ...] = ("/rhomorph/configuration",),
             on_feedback: Callable[[Any], None] | None = None, settle_s: tuple[float, float] = (0.0, 0.0),
             announce: Callable[[str], None] = print, target_file: Path | None = None) -> DemoRun:
    """The demo, once: prove the pairs on the model, bring up the graph on fake hardware with the
    demo's speeds, wait for the fleet, record into <out>/bag, send the goal; the graph is
    stopped before this returns. `settle_s`: seconds recorded before the goal and after it.

    PlannerError: not feasible on the model; ProcessError / ClientError: the graph or the goal.
    """
    from rhomorph_bringup.supervisor import GraphSpec, Supervisor
    from rhomorph_kinematics.configuration import Connection
    from rhomorph_planner.algorithm import Pair, Planner
    from rhomorph_planner.client import ReconfigureClient
    from rhomorph_planner.conversions import pairs_to_goal
    from rhomorph_planner.goalfile import load_goal
    from rhomorph_planner.conversions import target_to_goal
    from rhomorph_planner.persistence import load_configuration
    from rhomorph_planner.target import PLACEMENT_NAMES, load_target

    from .demo_recording import Recording

    out.mkdir(parents=True, exist_ok=True)
    state = out / "planner_state.yaml"
    state.unlink(missing_ok=True)
    config, parents = load_configuration(fleet)
    plan = None
    if target_file is not None:
        target = load_target(target_file)
        target.check_fleet(config)
        goal = target_to_goal(target)
        rows = " / ".join(target.rows())
        announce(f"{fleet.name} -> {target_file.name} ({rows}, placement "
                 f"{PLACEMENT_NAMES[target.placement]}): the planner searches the sequence; "
                 f"bringing up the graph on fake hardware (ROS_DOMAIN_ID={os.environ.get('ROS_DOMAIN_ID')}) ...")
    else:
        assert pairs_file is not None
        goal_file = load_goal(pairs_file)
        pairs = [Pair(Connection(*c), Connection(*d)) for c, d in goal_file.pairs]
        plan = Planner().plan(config, pairs, parents)  # the same dry run the planner does
        goal = pairs_to_goal(goal_file.pairs)
        announce(f"{fleet.name} + {pairs_file.name}: {len(plan.steps)} morphpivoting steps proven "
                 f"on the model; bringing up the graph on fake hardware (ROS_DOMAIN_ID={os.environ.get('ROS_DOMAIN_ID')}) ...")
    spec = GraphSpec(fleet_file=fleet, workdir=out / "logs", state_file=state,
                     sim_params={"servo_speed_counts_s": SIM_SERVO_SPEED_COUNTS_S},
                     planner_params={"max_speed": PLANNER_SPEED_RAD_S})
    bag = out / "bag"
    with Supervisor(spec) as sup:
        client = ReconfigureClient(client_name)
        try:
            client.wait_for_server(60.0)
            client.wait_for_telemetry(sorted(config.modules), 60.0)  # the fleet is up
            sup.check_alive()
            # Every topic the run uses is subscribed by the recorder before the goal goes out,
            # and each command topic shows that subscription in the graph (the planner's
            # publishers send only to readers they have matched): a loaded run had recorded
            # one of M5's two servo commands, the recorder having subscribed after the first.
            commands = [topics.module_topic(m, t) for m in sorted(config.modules)
                        for t in ("servo_command", "magnet_command")]
            wait_topics = tuple(dict.fromkeys(
                [*record_topics, *commands, topics.GROUND_TRUTH_LATCHES,
                 *(topics.module_topic(m, t) for m in sorted(config.modules)
                   for t in ("telemetry", "joint_states"))]))
            with Recording(bag, wait_topics=wait_topics, timeout_s=60.0, overwrite=True,
                           log=spec.workdir / "record.log", announce=announce):
                _wait_subscribers(client.node, commands, 2, 60.0)  # the driver and the recorder
                sup.check_alive()
                time.sleep(settle_s[0])
                outcome = client.send(goal, GOAL_TIMEOUT_S, on_feedback)
                time.sleep(settle_s[1])
        finally:
            client.close()
    if plan is None:  # the planned pairs, proven again here for the figure
        planned = [Pair(Connection(p.connect.module_a, p.connect.edge_a, p.connect.module_b,
                                   p.connect.edge_b),
                        Connection(p.disconnect.module_a, p.disconnect.edge_a,
                                   p.disconnect.module_b, p.disconnect.edge_b))
                   for p in outcome.result.planned_pairs]
        plan = Planner().plan(config, planned, parents) if planned else None
    return DemoRun(plan, outcome, state, spec.workdir, bag)


def _wait_subscribers(node: Any, names: list[str], count: int, timeout_s: float) -> None:
    """Until every topic in `names` has `count` subscribers in `node`'s view of the graph."""
    from .errors import ScenarioError

    deadline = time.monotonic() + timeout_s
    while True:
        short = [t for t in names if node.count_subscribers(t) < count]
        if not short:
            return
        if time.monotonic() > deadline:
            raise ScenarioError(f"{short} have fewer than {count} subscribers after {timeout_s:g} s")
        time.sleep(0.05)


def main(argv: list[str] | None = None) -> int:
    """Run the demo; returns the exit code."""
    from rhomorph_bringup.supervisor import claim_private_domain

    claim_private_domain()  # before rclpy: other sessions on this machine stay apart
    from rhomorph_bringup.figures import Panel, draw_sequence, plan_panels
    from rhomorph_bringup.processes import ProcessError
    from rhomorph_planner.client import ClientError, format_feedback, format_result
    from rhomorph_planner.errors import PlannerError
    from rhomorph_planner.persistence import load_configuration, save_configuration

    ap = argparse.ArgumentParser(prog="demo", description=__doc__.split("\n\n")[0])
    ap.add_argument("--out", type=Path, default=Path("artifacts/demo"), help="artifact directory")
    ap.add_argument("--fleet", type=Path, default=None, help="fleet file (default: mu_seven.yaml)")
    ap.add_argument("--target", type=Path, default=None,
                    help="target-shape file the planner plans to (default: mu_to_f_target.yaml)")
    ap.add_argument("--pairs", type=Path, default=None,
                    help="send these pairs instead of planning (e.g. mu_to_f_pairs.yaml)")
    args = ap.parse_args(argv)
    cfg_dir = config_dir()
    fleet = (args.fleet or cfg_dir / "mu_seven.yaml").resolve()
    pairs_file = args.pairs.resolve() if args.pairs else None
    target_file = None if pairs_file else (args.target or cfg_dir / "mu_to_f_target.yaml").resolve()
    out = args.out.resolve()
    t_start = time.monotonic()
    last: list[tuple[int, int, float]] = [(-1, -1, 0.0)]  # step, phase, progress printed

    def show(fb: Any) -> None:
        # every phase of every step, and the progress every 2.5 % in between
        step, phase, progress = last[0]
        searching = fb.phase == 0 and fb.states_searched > 0  # PHASE_PLANNING: the search
        if (step, phase) != (fb.step, fb.phase) or fb.progress >= progress + 0.025 or searching:
            print("  " + format_feedback(fb), flush=True)
            last[0] = (fb.step, fb.phase, fb.progress)

    try:
        run = run_demo(out, fleet, pairs_file, on_feedback=show,
                       announce=lambda s: print(f"demo: {s}", flush=True), target_file=target_file)
    except PlannerError as err:
        print(f"demo: the goal is not feasible on the model: {err}", file=sys.stderr)
        return 1
    except (ProcessError, ClientError) as err:
        print(f"demo: {err} (logs in {out / 'logs'})", file=sys.stderr)
        return 1
    result = run.outcome.result
    print(format_result(result), flush=True)
    if target_file is not None:
        print(f"demo: plan: {len(result.planned_pairs)} steps, "
              + ("proven shortest" if result.proven_shortest else
                 f"not proven shortest (lower bound {result.lower_bound})")
              + f"; planning time {result.planning_time_s:.2f} s, {result.states_searched} states "
              "searched", flush=True)
    if run.plan is None:
        print(f"demo: FAILED: {result.error_msg}", file=sys.stderr)
        return 1
    print(f"demo: execution wall time {run.outcome.wall_s:.1f} s", flush=True)
    state = run.state_file
    if not state.exists():
        print("demo: the planner did not persist its configuration", file=sys.stderr)
        return 1
    final, final_parents = load_configuration(state)
    final_file = out / "final_configuration.yaml"
    save_configuration(final_file, final, final_parents)
    panels = plan_panels(run.plan)
    panels.append(Panel("measured final (planner state)", final, final_parents))
    figure = draw_sequence(panels, out / "mu_to_f_sequence.png",
                           title="μ → F by morphpivoting (Algorithm 1) on fake hardware", columns=3)
    print(f"demo: figure            {figure}")
    print(f"demo: final config      {final_file}")
    print(f"demo: logs              {run.log_dir}")
    print(f"demo: total {time.monotonic() - t_start:.1f} s", flush=True)
    expected = run.plan.final
    ok = (result.success and final.connections == expected.connections
          and all(final.modules[m].cell == expected.modules[m].cell for m in expected.modules))
    if not ok:
        print("demo: FAILED: the final configuration differs from the plan", file=sys.stderr)
        return 1
    print("demo: SUCCESS: the fleet is an F", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
