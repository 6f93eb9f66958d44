#!/usr/bin/env python3
"""Draw the parallel rounds of the 25-module comb goal: docs/img/comb_25_rounds.png.

    .venv/bin/python scripts/figure_rounds.py      (after `. scripts/env.sh`)

Panels (forward kinematics of the proven model, rhomorph_bringup.figures): the start, then
per round the state with every group's morph done and every new connection latched (all
morphs of the round at once), and the state after the round's releases and morphs back.
"""
from __future__ import annotations

import sys
from pathlib import Path

from rhomorph_bringup.figures import Panel, draw_sequence
from rhomorph_kinematics.configuration import Connection

from rhomorph_planner.algorithm import Pair, Planner
from rhomorph_planner.goalfile import load_goal
from rhomorph_planner.persistence import load_configuration
from rhomorph_planner.rounds import plan_rounds

ROOT = Path(__file__).resolve().parents[1]
CFG = ROOT / "src" / "rhomorph_bringup" / "config"


def main() -> int:
    config, parents = load_configuration(CFG / "comb_25.yaml")
    goal = load_goal(CFG / "comb_25_pairs.yaml")
    pairs = [Pair(Connection(*c), Connection(*d)) for c, d in goal.pairs]
    rp = plan_rounds(Planner(), config, pairs, parents)
    panels = [Panel("start (25 modules, 3 gateways)", rp.initial, rp.initial_parents)]
    for r in rp.rounds:
        steps = ", ".join(str(i + 1) for i in r.step_indices)
        panels.append(Panel(f"round {r.index + 1}: steps {steps} morph together, connect",
                            r.connected))
        panels.append(Panel(f"round {r.index + 1}: all released, morphed back", r.after, r.parents))
    out = draw_sequence(panels, ROOT / "docs" / "img" / "comb_25_rounds.png",
                        f"comb_25: {len(pairs)} steps in {len(rp.rounds)} parallel rounds", columns=3)
    print(out)
    return 0


if __name__ == "__main__":
    sys.exit(main())
