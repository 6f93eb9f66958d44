#!/usr/bin/env python3
"""Benchmark of rhomorph_kinematics: vectorised FK vs a naive per-module 3x3 loop, and morph IK.

Prints medians (of repeats) measured in this run; targets: FK of 1000 modules < 1 ms and
>= 20x the naive loop; morph IK (solve_morph) < 1 ms for the 3-module loop and < 10 ms for
the 10-module loop, against the previous round's solver (ik_baseline) timed in the same run,
interleaved, with the same residual checks. The load average is printed: the machine is shared.
"""
from __future__ import annotations

import math
import os
import random
import statistics
import time
from collections.abc import Callable

import numpy as np

from rhomorph_kinematics.configuration import Configuration, Connection, ModuleSpec
from rhomorph_kinematics.geometry import edge_transform, sigma_from_theta
from rhomorph_kinematics.ik import MorphSolution, solve_morph
from rhomorph_kinematics.ik_baseline import solve_morph_baseline
from rhomorph_kinematics.lattice import configuration_from_lattice
from rhomorph_kinematics.tree import KinematicTree


def median_time(fn: Callable[[], object], repeats: int, inner: int = 1,
                clock: Callable[[], float] = time.perf_counter) -> float:
    """Median time of fn() [s] over `repeats` runs of `inner` calls each (wall clock by default)."""
    samples = []
    for _ in range(repeats):
        t0 = clock()
        for _ in range(inner):
            fn()
        samples.append((clock() - t0) / inner)
    return statistics.median(samples)


def random_tree(n: int, seed: int) -> Configuration:
    """A random tree of n modules (random parents and edges; overlaps do not matter for FK)."""
    rng = random.Random(seed)
    free = {0: [0, 1, 2, 3]}
    conns = []
    open_ids = [0]
    for i in range(1, n):
        p = rng.choice(open_ids)
        pe = free[p].pop(rng.randrange(len(free[p])))
        if not free[p]:
            open_ids.remove(p)
        ce = rng.randrange(4)
        free[i] = [e for e in range(4) if e != ce]
        open_ids.append(i)
        conns.append(Connection(p, pe, i, ce))
    mods = {i: ModuleSpec(i, math.radians(rng.uniform(45, 135))) for i in range(n)}
    return Configuration(mods, frozenset(conns), 0)


def naive_fk(tree: KinematicTree, thetas: dict[int, float]) -> dict[int, np.ndarray]:
    """Baseline: one 3x3 matmul per module in BFS order (Python loop)."""
    frames: dict[int, np.ndarray] = {}
    for m in tree.order:
        c = tree.parent[m]
        if c is None:
            frames[m] = np.eye(3)
            continue
        p = tree.parent_id[m]
        k = (c.edge_of(p) - tree.e0_edge[p]) % 4
        frames[m] = frames[p] @ edge_transform(k, sigma_from_theta(thetas[p], tree.e0_edge[p]))
    return frames


def vertex_ring(n: int) -> tuple[Configuration, Connection]:
    """n modules chained around one shared vertex (θ-vertex of each), open; closes at θ = 360°/n."""
    mods = {i: ModuleSpec(i, math.radians(90.0)) for i in range(1, n + 1)}
    chain = frozenset(Connection(i, 1, i + 1, 2) for i in range(1, n))
    return Configuration(mods, chain, 1), Connection(n, 1, 1, 2)


def lattice_ring(cols: int) -> tuple[Configuration, Connection]:
    """2 x cols lattice cells latched as a closed snake minus one face, one θ perturbed to 100°."""
    cells = {}
    for x in range(cols):
        cells[x] = (x, 0)
        cells[2 * cols - 1 - x] = (x, 1)
    full = configuration_from_lattice(cells, root=0)
    ids = sorted(cells)

    def face(a: int, b: int) -> Connection:
        return next(c for c in full.connections if {c.module_a, c.module_b} == {a, b})

    snake = Configuration(full.modules, frozenset(face(a, b) for a, b in zip(ids, ids[1:])), 0)
    return snake.with_thetas({1: math.radians(100)}), face(ids[-1], ids[0])


def ring(n: int) -> tuple[Configuration, Connection]:
    """The IK benchmark loops: the paper's 3-module L, a 5-module vertex ring, a 2x5 lattice ring."""
    if n == 3:
        c = configuration_from_lattice({1: (0, 0), 2: (1, 0), 3: (0, 1)}, {1: 0, 2: 1, 3: 1}, root=1)
        return c, Connection(2, 1, 3, 0)
    if n <= 8:
        return vertex_ring(n)
    return lattice_ring(n // 2)


def main() -> None:
    """Run and print the figures."""
    results: dict[str, float] = {}
    print("FK (median of repeats; vectorised pointer-jumping vs naive 3x3 loop, same trees)")
    print(f"{'modules':>8} {'vectorised':>12} {'naive':>12} {'ratio':>8}")
    for n in (10, 100, 1000, 10000):
        config = random_tree(n, seed=n)
        tree = KinematicTree.build(config)
        th_map = config.thetas()
        th_arr = np.array([th_map[m] for m in tree.order])
        check = tree.forward(th_arr)
        ref = naive_fk(tree, th_map)
        worst = max(float(np.abs(check.frame(m) - ref[m]).max()) for m in tree.order[:: max(1, n // 50)])
        assert worst < 1e-6, worst
        inner = max(1, 2000 // n)
        fast = median_time(lambda: tree.forward(th_arr), repeats=25, inner=inner)
        fast_map = median_time(lambda: tree.forward(th_map), repeats=15, inner=inner)
        slow = median_time(lambda: naive_fk(tree, th_map), repeats=7 if n < 10000 else 3)
        results[f"fk{n}"], results[f"ratio{n}"] = fast, slow / fast
        print(f"{n:>8} {fast * 1e3:>9.3f} ms {slow * 1e3:>9.3f} ms {slow / fast:>7.1f}x"
              f"   (θ as dict: {fast_map * 1e3:.3f} ms; depth {max(tree.depth.values())})")
    print()
    print("IK: solve_morph closing a loop vs the previous solver (ik_baseline), same run, interleaved;")
    print("medians over single calls (15 rounds x 40 new / 3 baseline calls; 10 / 2 for 10 modules) of")
    print("wall time and of this process's CPU time (the machine is shared: CPU time is what the solver")
    print("costs, wall time adds the waits for a core)")
    print(f"{'loop':>8} {'new wall':>10} {'old wall':>10} {'ratio':>6} {'new CPU':>9} {'old CPU':>9} {'ratio':>6}"
          f"  {'|Δθ| max':>8} {'dist new/old':>13}  residual new / old")
    for n in (3, 5, 10):
        config, conn = ring(n)
        sol = solve_morph(config, conn)
        ref = solve_morph_baseline(config, conn)
        now = config.thetas()
        dtheta = max(abs(sol.thetas[m] - ref.thetas[m]) for m in now)

        def dist(s: MorphSolution) -> float:
            return math.sqrt(sum((s.thetas[m] - now[m]) ** 2 for m in now))

        samples: dict[str, list[float]] = {"fw": [], "sw": [], "fc": [], "sc": []}
        n_new, n_old = (40, 3) if n < 10 else (10, 2)
        for _round in range(15):  # interleaved: both see the same load; one call per sample
            for clock, f_key, s_key in ((time.perf_counter, "fw", "sw"), (time.process_time, "fc", "sc")):
                for _ in range(n_new):
                    samples[f_key].append(median_time(lambda: solve_morph(config, conn), 1, clock=clock))
                for _ in range(n_old):
                    samples[s_key].append(median_time(lambda: solve_morph_baseline(config, conn), 1, clock=clock))
        med = {k: statistics.median(v) for k, v in samples.items()}
        results[f"ik{n}"], results[f"ik_ratio{n}"] = med["fw"], med["sw"] / med["fw"]
        results[f"ik_cpu{n}"], results[f"ik_cpu_ratio{n}"] = med["fc"], med["sc"] / med["fc"]
        print(f"{n:>3}-module {med['fw'] * 1e3:7.3f} ms {med['sw'] * 1e3:7.2f} ms {med['sw'] / med['fw']:5.1f}x"
              f" {med['fc'] * 1e3:6.3f} ms {med['sc'] * 1e3:6.2f} ms {med['sc'] / med['fc']:5.1f}x"
              f"  {math.degrees(dtheta):7.4f}° {dist(sol):.5f}/{dist(ref):.5f}  "
              f"{sol.residual_mm:.1e} / {ref.residual_mm:.1e} mm, moved {len(sol.moved)}")
    config, conn = ring(10)
    tree = KinematicTree.build(config)
    warm = solve_morph(config, conn).thetas
    given = median_time(lambda: solve_morph(config, conn, tree=tree), repeats=100)
    warmed = median_time(lambda: solve_morph(config, conn, tree=tree, initial=warm), repeats=100)
    print(f" 10-module with the tree given (as the planner calls it): {given * 1e3:.3f} ms; "
          f"warm-started from the answer: {warmed * 1e3:.3f} ms")
    print(f"load average during the run: {' '.join(f'{v:.2f}' for v in os.getloadavg())} on {os.cpu_count()} cores")
    print()
    print(f"target FK(1000) < 1 ms: {results['fk1000'] * 1e3:.3f} ms -> {'met' if results['fk1000'] < 1e-3 else 'MISSED'}")
    print(f"target FK(1000) >= 20x naive: {results['ratio1000']:.1f}x -> {'met' if results['ratio1000'] >= 20 else 'MISSED'}")
    for n, target in ((3, 1e-3), (10, 1e-2)):
        wall, cpu = results[f"ik{n}"], results[f"ik_cpu{n}"]
        print(f"target IK({n}) < {target * 1e3:.0f} ms: wall {wall * 1e3:.3f} ms "
              f"({results[f'ik_ratio{n}']:.1f}x the baseline) -> {'met' if wall < target else 'MISSED'}; "
              f"CPU {cpu * 1e3:.3f} ms ({results[f'ik_cpu_ratio{n}']:.1f}x) -> {'met' if cpu < target else 'MISSED'}")


if __name__ == "__main__":
    main()
