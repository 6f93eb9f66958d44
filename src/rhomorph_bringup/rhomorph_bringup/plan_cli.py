"""`plan`: offline target-shape planning (no ROS): fleet + target shape -> pairs file + figure.

    plan --fleet FLEET.yaml --target SHAPE.yaml [-o PAIRS.yaml] [--figure PLAN.png]
         [--deadline S] [--method auto|bfs|greedy] [--release-either-end]

Prints the steps, whether the plan is proven shortest, the states searched and the time.
The pairs file is the `reconfigure` goal format as it is (review, edit, replay it). The fleet
file may be a planner state file (its recorded tree parents are used, as the planner would).
Exit status: 0 plan found (or nothing to do), 2 bad input (files, invalid target),
3 no sequence / no legal move / planning timeout.
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

import yaml
from rhomorph_planner.algorithm import PlannerSettings
from rhomorph_planner.errors import PlannerError
from rhomorph_planner.persistence import load_configuration
from rhomorph_planner.search import FOUND, SearchResult, plan_to_target
from rhomorph_planner.target import PLACEMENT_NAMES, load_target


def pairs_document(result: SearchResult, fleet: str, target: str) -> str:
    """The pairs file (goal format) with a comment header saying where it came from."""
    lines = [f"# planned by `plan` from {fleet} to {target}",
             f"# {len(result.pairs)} steps, "
             + ("proven shortest" if result.proven_shortest else
                f"not proven shortest (lower bound {result.lower_bound})")
             + f", {result.states_searched} states searched, {result.planning_time_s:.2f} s"]
    body = yaml.safe_dump({"pairs": [{"connect": p.connect.as_list(),
                                      "disconnect": p.disconnect.as_list()}
                                     for p in result.pairs]},
                          sort_keys=False, default_flow_style=None)
    return "\n".join(lines) + "\n" + body


def main(argv: list[str] | None = None) -> int:
    """Entry point (returns the exit status)."""
    ap = argparse.ArgumentParser(prog="plan", description=__doc__.split("\n\n")[0])
    ap.add_argument("--fleet", required=True, help="fleet (or planner state) YAML file")
    ap.add_argument("--target", required=True, help="target-shape YAML file")
    ap.add_argument("-o", "--output", help="write the pairs file here")
    ap.add_argument("--figure", help="write a PNG of the sequence here")
    ap.add_argument("--deadline", type=float, default=60.0, help="planning deadline [s]")
    ap.add_argument("--method", choices=("auto", "bfs", "greedy"), default="auto")
    ap.add_argument("--release-either-end", action="store_true",
                    help="let either end of a release de-energise its magnet (the planner "
                         "node's parameter of the same name must match when replaying)")
    args = ap.parse_args(argv)
    try:
        config, parents = load_configuration(args.fleet)
        target = load_target(args.target)
        print(f"plan: {len(config.modules)} modules from {args.fleet} to "
              f"{PLACEMENT_NAMES[target.placement]} target {args.target}:")
        for row in target.rows():
            print(f"    {row}")
        result = plan_to_target(config, target, parents=parents or None,
                                deadline_s=args.deadline, method=args.method,
                                settings=PlannerSettings(release_either_end=args.release_either_end))
    except PlannerError as err:
        print(f"plan: {err}", file=sys.stderr)
        return 2
    if result.outcome != FOUND:
        print(f"plan: {result.message} [{result.code.name}]", file=sys.stderr)
        return 3
    assert result.plan is not None
    for step in result.plan.steps:
        auto = ("; latches by itself " + ", ".join(str(c) for c in step.auto_latched)
                if step.auto_latched else "")
        print(f"  {step.index + 1}. connect {step.pair.connect}, disconnect {step.pair.disconnect}"
              f"  (moves {list(step.moved)}, M{step.releasing_module} releases{auto})")
    print(f"plan: {result.message} [{result.method}]")
    if args.output:
        Path(args.output).write_text(pairs_document(result, args.fleet, args.target),
                                     encoding="utf-8")
        print(f"plan: pairs written to {args.output}")
    if args.figure:
        from .figures import draw_sequence, plan_panels

        title = (f"{Path(args.fleet).stem} → {Path(args.target).stem}: {len(result.pairs)} steps"
                 + (" (proven shortest)" if result.proven_shortest else ""))
        draw_sequence(plan_panels(result.plan), args.figure, title=title)
        print(f"plan: figure written to {args.figure}")
    return 0


def entry() -> None:
    """Console script."""
    sys.exit(main())
