#!/usr/bin/env python3
"""reachable_sets: how large is the reachable world under the dry run? (planner README)

For a few fleets, breadth-first over every legal move (the move generator, each move proven by
`Planner.morphpivoting`) until no new state appears or the budget ends. Prints per fleet and
per model (the paper's release by the child; `release_either_end`): states (configuration +
tree parents), distinct configurations (cells, orientations, latches), distinct shapes (cell
sets), whether the set is complete, the time.

    python bench/reachable_sets.py [BUDGET_S per fleet and model, default 900] [names...]
"""
from __future__ import annotations

import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
for pkg in ("rhomorph_kinematics", "rhomorph_planner"):
    sys.path.insert(0, str(ROOT / "src" / pkg))

from rhomorph_kinematics.configuration import load_fleet_file
from rhomorph_planner.algorithm import Planner, PlannerSettings, tree_parents
from rhomorph_planner.moves import MoveGenerator
from rhomorph_planner.search import cells_of, state_key

from rhomorph_kinematics import lattice


def fleets() -> dict:
    cfl = lattice.configuration_from_lattice
    return {
        "three (a)": cfl({1: (0, 0), 2: (1, 0), 3: (0, 1)}, {2: 1, 3: 1}, root=1),
        "L4": cfl({1: (0, 0), 2: (1, 0), 3: (2, 0), 4: (0, 1)}, root=1),
        "T4": cfl({1: (0, 0), 2: (1, 0), 3: (2, 0), 4: (1, 1)}, root=1),
        "P5 (torque)": cfl({1: (0, 0), 2: (0, 1), 3: (0, 2), 4: (1, 0), 5: (1, 1)}, root=1),
        "U5": cfl({1: (0, 0), 2: (1, 0), 3: (2, 0), 4: (0, 1), 5: (2, 1)}, root=1),
        "L5": cfl({1: (0, 0), 2: (1, 0), 3: (2, 0), 4: (3, 0), 5: (0, 1)}, root=1),
        "mu7": load_fleet_file(ROOT / "src/rhomorph_bringup/config/mu_seven.yaml"),
        "L8": cfl({i: (i - 1, 0) for i in range(1, 8)} | {8: (0, 1)}, root=1),
        "S8": cfl({1: (0, 0), 2: (1, 0), 3: (2, 0), 4: (3, 0), 5: (3, 1), 6: (4, 1), 7: (5, 1),
                   8: (6, 1)}, root=1),
    }


def reach(config, settings: PlannerSettings, budget_s: float):
    gen = MoveGenerator(settings)
    parents = tree_parents(Planner(settings).initialize_ktree(config))
    seen = {state_key(config, parents): config}
    frontier = [(config, parents)]
    t0 = time.perf_counter()
    complete = True
    while frontier and complete:
        nxt = []
        for c, p in frontier:
            if time.perf_counter() - t0 > budget_s:
                complete = False
                break
            for _, step in gen.moves(c, p):
                k = state_key(step.after, step.parents)
                if k not in seen:
                    seen[k] = step.after
                    nxt.append((step.after, step.parents))
        frontier = nxt
    configs = {(k[0], k[1]) for k in seen}
    shapes = {frozenset(cells_of(c).values()) for c in seen.values()}
    return len(seen), len(configs), len(shapes), complete, time.perf_counter() - t0


def main() -> int:
    budget = float(sys.argv[1]) if len(sys.argv) > 1 else 900.0
    names = sys.argv[2:]
    print("| fleet | n | model | states | configurations | shapes | complete | time [s] |")
    print("|---|---|---|---|---|---|---|---|")
    for name, config in fleets().items():
        if names and name.split()[0] not in names:
            continue
        for label, settings in (("child releases", PlannerSettings()),
                                ("either end", PlannerSettings(release_either_end=True))):
            s, c, sh, done, t = reach(config, settings, budget)
            print(f"| {name} | {len(config.modules)} | {label} | {s} | {c} | {sh} | "
                  f"{'yes' if done else 'no (budget)'} | {t:.0f} |", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
