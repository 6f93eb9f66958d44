#!/usr/bin/env python3
"""bench_shape_planner: the target-shape search against a plain breadth-first search over the
dry run, measured in the same run.

Cases: seeded random fleets (polyominoes grown cell by cell, every adjacent face latched,
root = the first cell) and targets made by a random walk of legal moves from them (so they are
reachable), plus the hand-made cases of docs/demos.md ((a), μ -> F). Placement `translate`
for most, `exact` for some.

- n = 3..10: the planner (`plan_to_target`: the lazy BFS over the candidate moves, a plan's moves proven)
  and the reference: BFS where every free edge pair × every latched connection goes through
  `Planner.morphpivoting` (no filter, no cache). Per n: share of plans of optimal length,
  planning time median / max (the wall clock around the whole `plan_to_target` call, its
  set-up included, as the reference's time includes its own; one untimed run of each side
  first, so neither pays the process's first calls; a cold planner run or a reference run under
  2 s is repeated, RHOMORPH_BENCH_REPEATS runs in all (default 3), and its median taken — the same
  rule for both sides), speed-up (reference time / planner time: median of the
  per-case ratios and ratio of the sums). A reference that exceeds its budget is counted
  and left out of the ratios. The planner runs cold (closure.MEMO empty, the shipped
  closure_table in use: the headline), cold without the table (every chain proven in the run), and
  warm (the memo the earlier cases' cold runs filled, as in a planner node that planned
  before).
- n = 20, 50, 100 (RHOMORPH_BENCH_LARGE, default "20,50,100"; RHOMORPH_BENCH_LARGE_CASES
  seeded cases each, default 5): the planner's greedy search
  with a deadline; success rate, time, plan length against its lower bound and against the
  random walk's length (an upper bound of the optimum).

    python bench/bench_shape_planner.py            # RHOMORPH_BENCH_CASES per n (default 4)
    RHOMORPH_BENCH_REF_S=300 RHOMORPH_BENCH_SEED=7 python bench/bench_shape_planner.py
"""
from __future__ import annotations

import itertools
import os
import random
import statistics
import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import TypeVar

ROOT = Path(__file__).resolve().parents[1]
for pkg in ("rhomorph_kinematics", "rhomorph_planner"):
    sys.path.insert(0, str(ROOT / "src" / pkg))

from rhomorph_kinematics.configuration import Configuration, Connection
from rhomorph_planner import closure
from rhomorph_planner.algorithm import Pair, Planner, tree_parents
from rhomorph_planner.errors import PlanningError
from rhomorph_planner.moves import MoveGenerator
from rhomorph_planner.persistence import load_configuration
from rhomorph_planner.search import FOUND, SearchResult, cells_of, plan_to_target, state_key
from rhomorph_planner.target import EXACT, TRANSLATE, TargetShape, load_target

from rhomorph_kinematics import lattice

CONFIG = ROOT / "src" / "rhomorph_bringup" / "config"
T = TypeVar("T")


def grow_fleet(n: int, rng: random.Random) -> Configuration:
    """A random polyomino of n cells without 2×2 blocks (they lock), every face latched."""
    cells = [(0, 0)]
    taken = {(0, 0)}
    while len(cells) < n:
        x, y = rng.choice(cells)
        nb = rng.choice(((1, 0), (-1, 0), (0, 1), (0, -1)))
        c = (x + nb[0], y + nb[1])
        if c in taken:
            continue
        square = any({(c[0] + dx, c[1] + dy), (c[0] + dx, c[1]), (c[0], c[1] + dy)} <= taken
                     for dx in (-1, 1) for dy in (-1, 1))
        if square:
            continue
        taken.add(c)
        cells.append(c)
    return lattice.configuration_from_lattice({i + 1: c for i, c in enumerate(cells)}, root=1)


def random_walk(config: Configuration, steps: int, rng: random.Random,
                gen: MoveGenerator) -> tuple[Configuration, int] | None:
    """The configuration after up to `steps` random legal moves (never back to a seen state)."""
    parents = tree_parents(Planner().initialize_ktree(config))
    seen = {state_key(config, parents)}
    done = 0
    for _ in range(steps):
        options = [s for _, s in gen.moves(config, parents)
                   if state_key(s.after, s.parents) not in seen]
        if not options:
            break
        step = rng.choice(options)
        config, parents = step.after, step.parents
        seen.add(state_key(config, parents))
        done += 1
    return (config, done) if done else None


def plain_bfs(config: Configuration, target: TargetShape, budget_s: float
              ) -> tuple[int | None, int, float, int]:
    """Reference: BFS, every candidate pair through the dry run.
    (length or None, states, s, dry runs)."""
    t0 = time.perf_counter()
    planner = Planner()
    parents = tree_parents(planner.initialize_ktree(config))
    seen = {state_key(config, parents)}
    frontier = [(config, parents)]
    depth = 0
    runs = 0
    while frontier:
        depth += 1
        nxt = []
        for c, p in frontier:
            latched = {end for x in c.connections for end in x.ends()}
            free = [(m, e) for m in c.modules for e in range(4) if (m, e) not in latched]
            for (a, ea), (b, eb) in itertools.combinations(free, 2):
                if a == b:
                    continue
                for d in sorted(c.connections):
                    if time.perf_counter() - t0 > budget_s:
                        return None, len(seen), time.perf_counter() - t0, runs
                    runs += 1
                    try:
                        step = planner.morphpivoting(0, c, p, Pair(Connection(a, ea, b, eb), d))
                    except PlanningError:
                        continue
                    k = state_key(step.after, step.parents)
                    if k in seen:
                        continue
                    seen.add(k)
                    if target.matches(cells_of(step.after)):
                        return depth, len(seen), time.perf_counter() - t0, runs
                    nxt.append((step.after, step.parents))
        frontier = nxt
    return None, len(seen), time.perf_counter() - t0, runs


def timed_plan(config: Configuration, target: TargetShape, deadline_s: float
               ) -> tuple[SearchResult, float]:
    """The planner on one case, timed by the wall clock around the whole call (its set-up
    included: the reference's time includes its own), [s]."""
    t0 = time.perf_counter()
    res = plan_to_target(config, target, deadline_s=deadline_s, method="bfs")
    return res, time.perf_counter() - t0


REPEAT_UNDER_S = 2.0  # a timed run shorter than this is repeated (RHOMORPH_BENCH_REPEATS runs in all)


def median_of_runs(run: Callable[[], tuple[T, float]], repeats: int) -> tuple[T, float]:
    """run() -> (result, seconds): the last result and the median time of `repeats` runs if the
    first took under REPEAT_UNDER_S, else the first run alone. The same rule for the planner
    and the reference: a run of a few ms measured once on a loaded machine is mostly the
    scheduler's time slices (the other sessions' load), not the run's own."""
    result, t = run()
    if t >= REPEAT_UNDER_S or repeats <= 1:
        return result, t
    times = [t]
    for _ in range(repeats - 1):
        result, t = run()
        times.append(t)
    return result, statistics.median(times)


def warm_up() -> None:
    """One untimed run of each side, so that neither pays the process's first calls (imports
    done lazily, numpy's first dispatches) inside a timed region."""
    config, _ = load_configuration(CONFIG / "three_module.yaml")
    target = load_target(CONFIG / "three_module_target.yaml")
    plan_to_target(config, target, deadline_s=60.0, method="bfs")
    plain_bfs(config, target, 60.0)
    closure.MEMO.clear()


def small_cases(n: int, count: int, rng: random.Random) -> list[tuple[str, Configuration, TargetShape]]:
    out = []
    if n == 3:
        config, _ = load_configuration(CONFIG / "three_module.yaml")
        out.append(("(a) by hand", config, load_target(CONFIG / "three_module_target.yaml")))
    if n == 7:
        config, _ = load_configuration(CONFIG / "mu_seven.yaml")
        out.append(("μ -> F by hand", config, load_target(CONFIG / "mu_to_f_target.yaml")))
    gen = MoveGenerator()
    tries = 0
    while len(out) < count and tries < 50 * count:
        tries += 1
        config = grow_fleet(n, rng)
        walk = random_walk(config, rng.randint(1, 3), rng, gen)
        if walk is None:
            continue
        end, k = walk
        placement = EXACT if len(out) % 3 == 2 else TRANSLATE
        target = TargetShape(frozenset(cells_of(end).values()), placement)
        if target.matches(cells_of(config)):
            continue
        out.append((f"walk {k}", config, target))
    return out


def main() -> int:
    seed = int(os.environ.get("RHOMORPH_BENCH_SEED", "1"))
    per_n = int(os.environ.get("RHOMORPH_BENCH_CASES", "4"))
    ref_budget = float(os.environ.get("RHOMORPH_BENCH_REF_S", "240"))
    sizes = [int(v) for v in os.environ.get("RHOMORPH_BENCH_SIZES", "3,4,5,6,7,8,9,10").split(",") if v]
    large = [int(v) for v in os.environ.get("RHOMORPH_BENCH_LARGE", "20,50,100").split(",") if v]
    deadline = float(os.environ.get("RHOMORPH_BENCH_DEADLINE_S", "60"))
    large_cases = int(os.environ.get("RHOMORPH_BENCH_LARGE_CASES", "5"))
    repeats = int(os.environ.get("RHOMORPH_BENCH_REPEATS", "3"))
    rng = random.Random(seed)
    print(f"bench_shape_planner: seed {seed}, {per_n} cases per n, reference budget {ref_budget:g} s, "
          f"cold planner and reference: median of {repeats} runs where a run takes < {REPEAT_UNDER_S:g} s")
    print("| n | cases | optimal | planner median / max [s] | plain BFS median [s] | speed-up median "
          "(sum ratio) | reference over budget | speed-up median, over-budget cases at budget/planner "
          "(a lower bound) | dry runs reference / planner (median) | warm memo: planner median [s], "
          "speed-up median | no shipped table (every chain proven): planner median [s], speed-up median |")
    print("|---|---|---|---|---|---|---|---|---|---|---|")
    warm_up()
    learned: dict = {}  # closure answers of the earlier cases' cold runs (the warm runs' memo)
    for n in sizes:
        cases = small_cases(n, per_n, rng)
        times, ratios, optimal, compared, over, ref_times, sum_p, sum_r = [], [], 0, 0, 0, [], 0.0, 0.0
        warm_times, warm_ratios, bounded, run_ratios = [], [], [], []
        bare_times, bare_ratios = [], []
        for label, config, target in cases:
            before = dict(learned)

            def cold() -> tuple[SearchResult, float]:
                closure.MEMO.clear()  # cold: no chain shape known yet
                return timed_plan(config, target, max(ref_budget, 60.0))

            res, plan_t = median_of_runs(cold, repeats)
            learned.update(closure.MEMO)
            closure.MEMO.clear()
            closure.MEMO.update(before)  # warm: what the earlier cases taught the process
            warm, warm_t = timed_plan(config, target, max(ref_budget, 60.0))
            warm_times.append(warm_t)
            closure.MEMO.clear()
            closure.USE_TABLE = False  # cold and without closure_table: every chain proven here
            bare, bare_t = timed_plan(config, target, max(ref_budget, 60.0))
            closure.USE_TABLE = True
            closure.MEMO.clear()
            bare_times.append(bare_t)
            assert len(bare.pairs) == len(res.pairs) == len(warm.pairs)

            def reference() -> tuple[tuple[int | None, int, int], float]:
                length, states, t, dry_runs = plain_bfs(config, target, ref_budget)
                return (length, states, dry_runs), t

            (ref_len, ref_states, ref_cands), ref_t = median_of_runs(reference, repeats)
            times.append(plan_t)
            found = res.outcome == FOUND
            st = res.stats
            print(f"#   n={n} {label}: planner {res.outcome} {len(res.pairs) if found else '-'} steps "
                  f"{plan_t:.3f} s {res.states_searched} states; reference "
                  f"{ref_len if ref_len is not None else 'over budget'} {ref_t:.3f} s {ref_states} states, "
                  f"{ref_cands} dry runs | planner: {st['edge_pairs']} edge pairs, "
                  f"{st['after_lattice_filter']} after rotation/reach, {st['closure_rejected']} closure-"
                  f"rejected ({st['closure_proofs']} proofs, {st['closure_cached']} memo hits), "
                  f"{st['candidates']} dry runs, IK {st['ik_solved']} solved / {st['ik_cached']} cached, "
                  f"{st['accepted']} accepted", flush=True)
            run_ratios.append(ref_cands / max(st['candidates'], 1))
            if ref_len is None:
                over += 1
                bounded.append(ref_t / max(plan_t, 1e-6))
                continue
            compared += 1
            optimal += int(found and len(res.pairs) == ref_len)
            ratios.append(ref_t / max(plan_t, 1e-6))
            bounded.append(ratios[-1])
            warm_ratios.append(ref_t / max(warm_t, 1e-6))
            bare_ratios.append(ref_t / max(bare_t, 1e-6))
            ref_times.append(ref_t)
            sum_p += plan_t
            sum_r += ref_t
        med = statistics.median(times) if times else float("nan")
        print(f"| {n} | {len(cases)} | {optimal}/{compared} | {med:.3f} / {max(times, default=0):.3f} | "
              f"{statistics.median(ref_times) if ref_times else float('nan'):.2f} | "
              f"{statistics.median(ratios) if ratios else float('nan'):.1f}× "
              f"({sum_r / sum_p if sum_p else float('nan'):.1f}×) | {over} | "
              f"≥ {statistics.median(bounded) if bounded else float('nan'):.1f}× | "
              f"{statistics.median(run_ratios) if run_ratios else float('nan'):.0f} | "
              f"{statistics.median(warm_times) if warm_times else float('nan'):.3f}, "
              f"{statistics.median(warm_ratios) if warm_ratios else float('nan'):.1f}× | "
              f"{statistics.median(bare_times) if bare_times else float('nan'):.3f}, "
              f"{statistics.median(bare_ratios) if bare_ratios else float('nan'):.1f}× |", flush=True)
    if large:
        print()
        print(f"| n | cases | found | time median / max [s] (deadline {deadline:g}) | length / lower bound "
              "/ walk length (medians) | length ≤ walk |")
        print("|---|---|---|---|---|---|")
    for n in large:
        cases = []
        gen = MoveGenerator(max_gap=1.5)
        tries = 0
        while len(cases) < large_cases and tries < 40 * large_cases:
            tries += 1
            config = grow_fleet(n, rng)
            walk = random_walk(config, 3, rng, gen)
            if walk is None:
                continue
            end, k = walk
            target = TargetShape(frozenset(cells_of(end).values()), TRANSLATE)
            if not target.matches(cells_of(config)):
                cases.append((config, target, k))
        found, times, lengths, bounds, walks = 0, [], [], [], []
        for config, target, k in cases:
            closure.MEMO.clear()  # cold
            t0 = time.perf_counter()
            res = plan_to_target(config, target, deadline_s=deadline, method="greedy")
            times.append(time.perf_counter() - t0)
            print(f"#   n={n}: {res.outcome} {len(res.pairs)} steps (walk {k}, lower bound "
                  f"{res.lower_bound}) {times[-1]:.2f} s {res.states_searched} states, "
                  f"{res.stats['candidates']} dry runs", flush=True)
            if res.outcome == FOUND:
                found += 1
                lengths.append(len(res.pairs))
                bounds.append(res.lower_bound)
                walks.append(k)
        print(f"| {n} | {len(cases)} | {found}/{len(cases)} | "
              f"{statistics.median(times) if times else float('nan'):.1f} / {max(times, default=0):.1f} | "
              f"{statistics.median(lengths) if lengths else '-'} / "
              f"{statistics.median(bounds) if bounds else '-'} / "
              f"{statistics.median(walks) if walks else '-'} | "
              f"{sum(x <= w for x, w in zip(lengths, walks))}/{len(lengths)} |", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
