#!/usr/bin/env python3
"""fuzz_shape_planner: the target-shape planner against an exhaustive search over the dry run,
on seeded random cases nobody drew by hand (issue 12: "judged on cases kept outside the
repository, against an exhaustive search over the same dry run").

The reference trusts nothing of the planner's search: from the start it runs breadth-first over
*every* free edge pair × *every* latched connection through the plain `Planner.morphpivoting`
(no move generator, no filter, no cache, no prediction) until no new state appears, keeping every
reachable state (configuration + tree parents, the dry run's answer depends on both) with its
depth and its accepted moves. Its goal test is its own (`ref_matches`), not `TargetShape.matches`.
One exploration per fleet answers every target of that fleet: the optimum is the smallest depth
of a reachable state that forms the target; none: "no sequence", and the planner must count
exactly the reachable states (N = states = configuration + tree parents, as `plain_bfs`).

What is varied (every draw seeded):
- fleets of n cells: random polyominoes (with 2×2 blocks = latched 4-loops, or 2×2-free),
  every adjacent face latched or only a random spanning tree of them plus some (unlatched
  neighbours: holes in the latch graph), random orientations, random module ids, the root
  any module (not the first cell), root_edge 0..3, the fleet offset on the lattice; each fleet
  goes through its YAML form (`Configuration.from_dict`) first;
- targets: the start itself (zero steps), reachable states (random walks of the reference's
  moves, at every depth), drawn at random (polyominoes of n cells: mostly unreachable), a
  reachable shape with pins that swap modules; placements exact, translate, rigid (the shape
  moved and turned accordingly), pins of 0..2 modules; every target through its YAML form,
  as a list of [x, y] or as rows of text (with an origin), parsed by `parse_target`.

Checked per target: (1) a plan exactly when the reference has one, of the optimal length,
proven shortest, lower bound = length; (2) "no sequence" only when the reference has none,
with N = the reference's state count (NO_LEGAL_MOVE when the start has no accepted move);
(3) the plan re-proven by the plain `Planner.plan`, its final cells forming the target under
the reference's goal test, and equal to the planner's own final configuration.
Checked per reachable state: the moves the dry run accepts ⊆ `MoveGenerator.candidates`,
= `MoveGenerator.moves`, and `predict_lattice_step` / the predicted landing = the dry run's end.

Optional dimensions (off by default; they draw from a random stream of their own, so a seed's
fleets and targets stay those of the default run):
- `--settings P`: a share P of the fleets under one of SETTINGS_VARIANTS (collision samples,
  separation, contact / loop / lattice tolerances), the reference and the generator alike;
- `--cellless P`: a share P of the lattice fleets given to the planner as a file with explicit
  connections and no cells: with the root's cell it must answer as for the fleet with its
  cells (the dry run recovers them from FK after its first step) and its plan must pass the
  plain dry run of the cell-less fleet; without the root's cell it must refuse, naming it;
- `--greedy`: also `method="greedy"` per target: a plan re-proven by `Planner.plan` that ends
  in the target, no shorter than the optimum, its lower bound ≤ the optimum, "proven
  shortest" only at the optimum, never "no sequence" (with `--walks`: against the BFS
  planner's proven answer, n = 7..10);
- `--stops K`: each search also stopped by its deadline and by a cancel at K points of its
  run (`Ticks`: a clock that moves one unit per reading, so every point is reproducible):
  either the full answer or no plan, nothing proven, and a lower bound ≤ the optimum.

    python bench/fuzz_shape_planner.py                      # defaults below
    python bench/fuzz_shape_planner.py --seed 7 --fleets 40 --sizes 3,4,5,6 --ref-budget-s 120
    python bench/fuzz_shape_planner.py --seed 8 --settings 1 --cellless 0.3 --greedy --stops 6
    python bench/fuzz_shape_planner.py --seed 9 --fleets 0 --walks 8 --walk-sizes 8,9,10 --greedy --stops 4

Exit status 1 if any mismatch was found (each printed with a reproducer: fleet and target as
YAML dicts).
"""
from __future__ import annotations

import argparse
import itertools
import math
import random
import sys
import tempfile
import time
from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[1]
for pkg in ("rhomorph_kinematics", "rhomorph_planner"):
    sys.path.insert(0, str(ROOT / "src" / pkg))

import yaml  # noqa: E402
from rhomorph_kinematics.configuration import Configuration, Connection  # noqa: E402
from rhomorph_kinematics.errors import KinematicsError  # noqa: E402

from rhomorph_kinematics import lattice  # noqa: E402
from rhomorph_planner.algorithm import Pair, Planner, PlannerSettings, tree_parents  # noqa: E402
from rhomorph_planner.errors import PlanningError  # noqa: E402
from rhomorph_planner.moves import MoveGenerator  # noqa: E402
from rhomorph_planner.persistence import configuration_document, load_configuration  # noqa: E402
from rhomorph_planner.search import CANCELED, FOUND, NO_LEGAL_MOVE, NO_SEQUENCE, TIMEOUT, plan_to_target  # noqa: E402
from rhomorph_planner.target import PLACEMENTS, parse_target  # noqa: E402

Cell = tuple[int, int]
_NB = ((1, 0), (-1, 0), (0, 1), (0, -1))


# ---------------------------------------------------------------------------- fleets
def polyomino(n: int, rng: random.Random, square_free: bool) -> list[Cell]:
    """n 4-connected cells grown at random from (0, 0) (no 2×2 block if square_free)."""
    while True:
        cells, taken, tries = [(0, 0)], {(0, 0)}, 0
        while len(cells) < n and tries < 1000:
            tries += 1
            x, y = rng.choice(cells)
            dx, dy = rng.choice(_NB)
            c = (x + dx, y + dy)
            if c in taken:
                continue
            if square_free and any({(c[0] + sx, c[1] + sy), (c[0] + sx, c[1]), (c[0], c[1] + sy)} <= taken
                                   for sx in (-1, 1) for sy in (-1, 1)):
                continue
            taken.add(c)
            cells.append(c)
        if len(cells) == n:
            return cells


def _random_parents(config: Configuration, rng: random.Random) -> dict[int, Connection | None]:
    """A random spanning tree of the latched connections, hung from the root (tree parents)."""
    parents: dict[int, Connection | None] = {config.root: None}
    edges = [c for c in config.connections]
    while len(parents) < len(config.modules):
        rng.shuffle(edges)
        for c in edges:
            a, b = c.module_a, c.module_b
            if (a in parents) != (b in parents):
                parents[b if a in parents else a] = c
                break
    return parents


def make_fleet(n: int, rng: random.Random, off_lattice: float = 0.0
               ) -> tuple[Configuration, dict[int, Connection | None], dict[str, Any]]:
    """A random fleet (see the module docstring), its tree parents (maybe none: the dry run's
    BFS tree) and what was drawn."""
    square_free = rng.random() < 0.5
    cells = polyomino(n, rng, square_free)
    ox, oy = rng.randint(-3, 3), rng.randint(-3, 3)
    ids = rng.sample(range(1, 60), n) if rng.random() < 0.5 else list(range(1, n + 1))
    rng.shuffle(ids)
    by_id = {m: (x + ox, y + oy) for m, (x, y) in zip(ids, cells)}
    orient = {m: rng.randrange(4) for m in ids} if rng.random() < 0.6 else {}
    full = lattice.configuration_from_lattice(by_id, orient, root=ids[0])
    latching = "all"
    conns = set(full.connections)
    if rng.random() < 0.4 and len(conns) > n - 1:
        # a random spanning tree of the adjacencies, plus each other adjacency with p = 1/2
        latching = "partial"
        order = list(conns)
        rng.shuffle(order)
        comp = {m: m for m in ids}

        def find(m: int) -> int:
            while comp[m] != m:
                m = comp[m]
            return m

        keep = set()
        for c in order:
            ra, rb = find(c.module_a), find(c.module_b)
            if ra != rb:
                comp[ra] = rb
                keep.add(c)
            elif rng.random() < 0.5:
                keep.add(c)
        conns = keep
        if conns == set(full.connections):
            latching = "all"
    root = rng.choice(ids[1:]) if rng.random() < 0.7 else ids[0]
    root_edge = rng.randrange(4) if rng.random() < 0.5 else 0
    config = lattice.configuration_from_lattice(by_id, orient, root=root, root_edge=root_edge,
                                                connections=frozenset(conns))
    off = 0
    if off_lattice and rng.random() < off_lattice:
        # a fleet at rest off the lattice (a cancelled morph leaves one): one or two modules at
        # another θ, on their cells; tried until the loader accepts the geometry
        for _ in range(20):
            bent = {m: math.radians(rng.choice((60, 75, 80, 100, 105, 120)))
                    for m in rng.sample(ids, rng.randint(1, min(2, n)))}
            try:
                trial = Configuration.from_dict(config.with_thetas(bent).to_dict(), "<fuzz fleet>")
            except KinematicsError:
                continue
            config, off = trial, len(bent)
            break
    loops = len(config.connections) - n + 1
    # a loop lets the tree be chosen: a state file records it (planner.parents)
    parents = _random_parents(config, rng) if loops and rng.random() < 0.5 else {}
    # through the fleet (state) file's form and loader (geometry, loops closed, parents)
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "fleet.yaml"
        path.write_text(yaml.safe_dump(configuration_document(config, parents)), encoding="utf-8")
        config, parents = load_configuration(path)
    kind = {"n": n, "square_free": square_free, "latching": latching, "loops": loops,
            "oriented": bool(orient), "root_first": root == ids[0], "root_edge": root_edge,
            "off_lattice": off, "parents": bool(parents)}
    return config, parents, kind


def special_fleets() -> list[tuple[str, Configuration, dict[int, Connection | None]]]:
    """Hand-picked shapes random growth rarely draws: μ (n = 7, the demo), a ring of 8 around a
    hole (one latched 8-loop), the same ring with one face unlatched (a C whose ends touch), a
    3×3 block minus its centre and a corner (n = 7, a hole, no loop), a 2×3 block (two 4-loops)."""
    ring = [(0, 0), (1, 0), (2, 0), (2, 1), (2, 2), (1, 2), (0, 2), (0, 1)]
    out = []
    mu, parents = load_configuration(ROOT / "src" / "rhomorph_bringup" / "config" / "mu_seven.yaml")
    out.append(("mu", mu, parents))
    full = lattice.configuration_from_lattice({i + 1: c for i, c in enumerate(ring)}, root=3)
    out.append(("ring8", full, {}))
    cut = next(c for c in full.connections if {c.module_a, c.module_b} == {1, 8})
    out.append(("ring8 open", lattice.configuration_from_lattice(
        {i + 1: c for i, c in enumerate(ring)}, root=3, connections=full.connections - {cut}), {}))
    hole = [c for c in ring if c != (2, 2)]
    out.append(("3x3 - centre - corner", lattice.configuration_from_lattice(
        {i + 1: c for i, c in enumerate(hole)}, {2: 1, 5: 3}, root=4), {}))
    out.append(("2x3", lattice.configuration_from_lattice(
        {i + 1: c for i, c in enumerate([(0, 0), (1, 0), (2, 0), (0, 1), (1, 1), (2, 1)])}, root=2), {}))
    return out


# ---------------------------------------------------------------------------- reference
def ref_key(config: Configuration, parents: Any) -> tuple[Any, ...]:
    """The reference's own state identity: cells, orientations, θ, latches, tree parents."""
    mods = tuple((m, s.cell, s.orientation, round(s.theta, 6)) for m, s in sorted(config.modules.items()))
    return (mods, frozenset(config.connections),
            tuple(sorted((m, c) for m, c in parents.items() if c is not None)))


@dataclass
class RefState:
    config: Configuration
    parents: Any
    depth: int
    moves: dict[Pair, tuple[Any, ...]] = field(default_factory=dict)  # accepted pair -> key


@dataclass
class Reachable:
    states: dict[tuple[Any, ...], RefState]
    start: tuple[Any, ...]
    complete: bool
    dry_runs: int
    seconds: float


def exhaustive(config: Configuration, budget_s: float, max_states: int = 400,
               settings: PlannerSettings | None = None,
               parents: dict[int, Connection | None] | None = None,
               split_first: bool = True) -> Reachable:
    """Every state the dry run reaches: BFS, every free edge pair × every latched connection
    through the plain `Planner.morphpivoting`.

    split_first: a pair whose release splits the structure once the connect is made is counted
    as refused without running the dry run. That is the dry run's own WOULD_SPLIT check, taken
    before its morph: `morphpivoting` refuses every such pair whatever its morph does (the
    check is on the connections alone: `connected.disconnect(d).is_connected()`), so the
    reachable set and the accepted moves are the same (test_the_split_shortcut_changes_nothing);
    it saves the morph IK of most pairs."""
    t0 = time.perf_counter()
    planner = Planner(settings)
    parents = tree_parents(planner.initialize_ktree(config, parents or None))
    start = ref_key(config, parents)
    states = {start: RefState(config, parents, 0)}
    frontier = [start]
    runs = 0
    while frontier:
        nxt = []
        for key in frontier:
            st = states[key]
            c = st.config
            latched = {end for x in c.connections for end in x.ends()}
            free = [(m, e) for m in sorted(c.modules) for e in range(4) if (m, e) not in latched]
            for (a, ea), (b, eb) in itertools.combinations(free, 2):
                if a == b:
                    continue
                joined = c.connect(Connection(a, ea, b, eb)) if split_first else None
                for d in sorted(c.connections):
                    if time.perf_counter() - t0 > budget_s or len(states) > max_states:
                        return Reachable(states, start, False, runs, time.perf_counter() - t0)
                    if joined is not None and not joined.disconnect(d).is_connected():
                        continue
                    runs += 1
                    pair = Pair(Connection(a, ea, b, eb), d)
                    try:
                        step = planner.morphpivoting(0, c, st.parents, pair)
                    except PlanningError:
                        continue
                    k = ref_key(step.after, step.parents)
                    st.moves[pair] = k
                    if k not in states:
                        states[k] = RefState(step.after, step.parents, st.depth + 1)
                        nxt.append(k)
        frontier = nxt
    return Reachable(states, start, True, runs, time.perf_counter() - t0)


def _norm(cells: list[Cell]) -> frozenset[Cell]:
    mx, my = min(x for x, _ in cells), min(y for _, y in cells)
    return frozenset((x - mx, y - my) for x, y in cells)


def on_lattice(config: Configuration) -> bool:
    """Every module a square (θ within 1e-6 rad of 90°): only then do its cells mean anything
    (the dry run recovers cells from FK at θ = 90° only, and keeps the old ones otherwise)."""
    return all(abs(s.theta - math.pi / 2) < 1e-6 and s.cell is not None for s in config.modules.values())


def ref_matches(cells: dict[int, Cell | None], target: dict[str, Any]) -> bool:
    """The reference's goal test on the target's own description (placement, cells, pins in
    the target's frame): independent of TargetShape. (For a state on the lattice: on_lattice.)"""
    if any(c is None for c in cells.values()):
        return False
    tcells = [tuple(c) for c in target["cells"]]
    pins = {int(m): tuple(c) for m, c in target.get("pins", {}).items()}
    place = target["placement"]
    occupied = list(cells.values())
    if len(set(occupied)) != len(occupied) or len(occupied) != len(tcells):
        return False
    if place == "exact":
        return set(occupied) == set(tcells) and all(cells[m] == c for m, c in pins.items())
    turns = range(4) if place == "rigid" else range(1)
    for k in turns:
        def rot(c: Cell, k: int = k) -> Cell:
            x, y = c
            for _ in range(k):
                x, y = -y, x
            return x, y
        shape = [rot(c) for c in tcells]
        # the translation that maps the turned shape onto the occupied cells, if any
        sx, sy = min(x for x, _ in shape), min(y for _, y in shape)
        ox, oy = min(x for x, _ in occupied), min(y for _, y in occupied)
        dx, dy = ox - sx, oy - sy
        if {(x + dx, y + dy) for x, y in shape} != set(occupied):
            continue
        if all(cells[m] == (rot(c)[0] + dx, rot(c)[1] + dy) for m, c in pins.items()):
            return True
    return False


def ref_optimum(reach: Reachable, target: dict[str, Any]) -> int | None:
    """Smallest depth of a reachable state forming the target (None: none does)."""
    best = None
    for st in reach.states.values():
        cells = {m: s.cell for m, s in st.config.modules.items()}
        if on_lattice(st.config) and ref_matches(cells, target) and (best is None or st.depth < best):
            best = st.depth
    return best


# ---------------------------------------------------------------------------- targets
def _place(cells: dict[int, Cell], placement: str, rng: random.Random
           ) -> tuple[dict[int, Cell], Cell]:
    """Cells moved (translate) or moved and turned (rigid) as the placement allows."""
    if placement == "exact":
        return dict(cells), (0, 0)
    k = rng.randrange(4) if placement == "rigid" else 0
    dx, dy = rng.randint(-5, 5), rng.randint(-5, 5)
    out = {}
    for m, (x, y) in cells.items():
        for _ in range(k):
            x, y = -y, x
        out[m] = (x + dx, y + dy)
    return out, (dx, dy)


def target_dict(cells: dict[int, Cell], placement: str, pins: list[int], rng: random.Random
                ) -> dict[str, Any]:
    """The YAML document of a target: cells (or rows with an origin) and pins; under the key
    "truth" the same target as cells (the reference's goal test reads that, never the rows)."""
    placed, _ = _place(cells, placement, rng)
    out: dict[str, Any] = {"placement": placement}
    truth: dict[str, Any] = {"placement": placement, "cells": sorted(placed.values()),
                             "pins": {m: placed[m] for m in pins}}
    cs = sorted(placed.values())
    if rng.random() < 0.5:
        # a list of [x, y], in any order, maybe relative to an origin
        origin = (rng.randint(-4, 4), rng.randint(-4, 4)) if rng.random() < 0.3 else (0, 0)
        out["cells"] = [[x - origin[0], y - origin[1]] for x, y in rng.sample(cs, len(cs))]
        if origin != (0, 0):
            out["origin"] = list(origin)
    else:
        xs, ys = [c[0] for c in cs], [c[1] for c in cs]
        rows = ["".join("#" if (x, y) in placed.values() else "." for x in range(min(xs), max(xs) + 1))
                for y in range(max(ys), min(ys) - 1, -1)]
        if rng.random() < 0.3:  # spaces for empty cells, trailing ones left out
            rows = [r.replace(".", " ").rstrip() for r in rows]
        out["rows"] = "\n".join(rows) + "\n"
        out["origin"] = [min(xs), min(ys)]
    if pins:
        out["pins"] = {m: list(placed[m]) for m in pins}
    out["truth"] = truth
    return out


def targets_for(config: Configuration, reach: Reachable, rng: random.Random, count: int
                ) -> list[tuple[str, dict[str, Any]]]:
    """(kind, target document) for one fleet."""
    ids = sorted(config.modules)
    root_cell = config.modules[config.root].cell
    assert root_cell is not None
    out = []
    placements = ["exact", "translate", "rigid"]
    start_cells = {m: s.cell for m, s in config.modules.items() if s.cell is not None}
    out.append(("start", target_dict(start_cells, rng.choice(placements), [], rng)))
    others = [k for k in reach.states if k != reach.start]
    rng.shuffle(others)
    for k in others[:max(1, count // 2)]:
        st = reach.states[k]
        cells = {m: s.cell for m, s in st.config.modules.items() if s.cell is not None}
        if len(cells) != len(ids):
            continue
        pins = rng.sample(ids, rng.randint(0, 2))
        out.append((f"reachable d{st.depth}", target_dict(cells, rng.choice(placements), pins, rng)))
    # drawn at random: mostly unreachable
    for _ in range(max(1, count // 4)):
        shape = polyomino(len(ids), rng, rng.random() < 0.5)
        placement = rng.choice(placements)
        if placement == "exact":  # must hold the root's cell (else INVALID_TARGET, checked apart)
            ax, ay = rng.choice(shape)
            shape = [(x - ax + root_cell[0], y - ay + root_cell[1]) for x, y in shape]
        perm = rng.sample(ids, len(ids))
        cells = dict(zip(perm, shape))
        pins = [m for m in rng.sample(ids, rng.randint(0, 2)) if not (placement == "exact" and m == config.root)]
        out.append(("random", target_dict(cells, placement, pins, rng)))
    # a reachable shape with two modules' pins swapped (often unreachable)
    if others and len(ids) >= 2:
        st = reach.states[rng.choice(others)]
        cells = {m: s.cell for m, s in st.config.modules.items() if s.cell is not None}
        a, b = rng.sample([m for m in ids if m != config.root] or ids, 2) if len(ids) > 2 else ids
        cells[a], cells[b] = cells[b], cells[a]
        out.append(("swapped pins", target_dict(cells, rng.choice(placements), [a, b], rng)))
    return out


# ---------------------------------------------------------------------------- checks
@dataclass
class Tally:
    fleets: Counter[str] = field(default_factory=Counter)
    targets: Counter[str] = field(default_factory=Counter)
    outcomes: Counter[str] = field(default_factory=Counter)
    states_checked: int = 0
    moves_checked: int = 0
    skipped_fleets: int = 0
    not_started: int = 0  # fleets left out by run's time budget
    invalid_targets: int = 0
    mismatches: list[str] = field(default_factory=list)


def check_generator(reach: Reachable, gen: MoveGenerator, tally: Tally, label: str,
                    only: set[tuple[Any, ...]] | None = None) -> None:
    """Per reachable state (or those of `only`): accepted ⊆ candidates, = moves(), and the
    predictions exact."""
    planner = Planner(gen.settings)
    for key, st in reach.states.items():
        if only is not None and key not in only:
            continue
        tree = gen.planner._build(st.config, st.parents)
        cands = set(gen.candidates(st.config, tree))
        accepted = set(st.moves)
        missing = accepted - cands
        if missing:
            tally.mismatches.append(f"{label}: state d{st.depth}: the generator misses accepted moves "
                                    f"{sorted(map(str, missing))[:3]}\n  fleet: {st.config.to_dict()}\n"
                                    f"  parents: {dict(st.parents)}")
        lattice_state = on_lattice(st.config)
        for pair in (accepted & cands) if lattice_state else ():
            cells = gen.predicted_cells(st.config, pair)
            after = reach.states[st.moves[pair]].config
            if cells != {m: s.cell for m, s in after.modules.items()}:
                tally.mismatches.append(f"{label}: predicted landing of {pair} differs from the dry run's")
        gen_moves = {p for p, _ in gen.moves(st.config, st.parents)}
        if gen_moves != accepted:
            tally.mismatches.append(f"{label}: state d{st.depth}: MoveGenerator.moves differs: "
                                    f"extra {sorted(map(str, gen_moves - accepted))[:3]}, "
                                    f"missing {sorted(map(str, accepted - gen_moves))[:3]}\n"
                                    f"  fleet: {st.config.to_dict()}")
        for pair, k in st.moves.items() if lattice_state else ():
            pred = planner.predict_lattice_step(st.config, st.parents, pair)
            if pred is None or ref_key(*pred) != k:
                tally.mismatches.append(f"{label}: predict_lattice_step of {pair} is not the dry run's end")
        tally.states_checked += 1
        tally.moves_checked += len(st.moves)


def check_target(config: Configuration, reach: Reachable, kind: str, doc: dict[str, Any],
                 tally: Tally, label: str, deadline_s: float,
                 settings: PlannerSettings | None = None,
                 parents: dict[int, Connection | None] | None = None,
                 extra: Extra | None = None, plan_config: Configuration | None = None) -> None:
    """One target against the reference. `plan_config`: the fleet the planner is given when it
    is not `config` itself (the same fleet without its cells: `--cellless`); `extra`: the
    dimensions of `--greedy` / `--stops` checked on the same target."""
    truth = doc["truth"]
    doc = {k: v for k, v in doc.items() if k != "truth"}
    given = config if plan_config is None else plan_config
    where = (f"{label} [{kind}, {doc['placement']}]\n  fleet: {given.to_dict()}\n  target: {doc}"
             f"\n  settings: {settings}\n  parents: {parents}")
    target = parse_target(yaml.safe_load(yaml.safe_dump(doc)), "<fuzz target>")
    if (target.cells != frozenset(truth["cells"]) or dict(target.pins) != truth["pins"]
            or PLACEMENTS[truth["placement"]] != target.placement):
        tally.mismatches.append(f"{where}\n  parse_target read {target}")
    try:
        target.check_fleet(config)  # valid for the fleet itself (the planner must then plan it)
    except PlanningError:
        tally.invalid_targets += 1
        return
    tally.targets[f"{kind.split()[0]} {doc['placement']}{' pinned' if doc.get('pins') else ''}"] += 1
    want = ref_optimum(reach, truth)
    kwargs: dict[str, Any] = {"settings": settings, "parents": parents or None}
    try:
        res = plan_to_target(given, target, deadline_s=deadline_s, **kwargs)
    except Exception as err:  # noqa: BLE001 - any refusal of a valid problem is a mismatch
        tally.outcomes["raised"] += 1
        tally.mismatches.append(f"{where}\n  reference: {want}; planner raised {type(err).__name__}: {err}")
        return
    tally.outcomes[res.outcome] += 1
    judge(res, "bfs", want, reach, truth, given, tally, where, settings, parents)
    if extra is not None:
        check_extra(given, target, want, reach, truth, tally, where, deadline_s, kwargs, extra)


def judge(res: Any, mode: str, want: int | None, reach: Reachable | None, truth: dict[str, Any],
          config: Configuration, tally: Tally, where: str, settings: PlannerSettings | None,
          parents: dict[int, Connection | None] | None) -> None:
    """One planner answer against the optimum `want` (None: no reachable state forms the
    target; `reach` None: `want` is the BFS planner's own proven answer, no state count known).

    mode "bfs": the exact answer (module docstring). "greedy": a valid plan no shorter than the
    optimum, its lower bound true, "proven shortest" only at the optimum; no claim of "no
    sequence" (the local moves prove nothing). "stopped" (a deadline or a cancel may have
    ended it): the exact answer if it finished, else no plan, nothing proven, a true bound."""
    tag = f"[{mode}] "
    if res.outcome == FOUND:
        if want is None:
            tally.mismatches.append(f"{where}\n  {tag}reference: no plan among "
                                    f"{len(reach.states) if reach else '?'} states; planner "
                                    f"found {len(res.pairs)} steps: {res.pairs}")
            return
        n = len(res.pairs)
        if mode == "greedy":
            bad = (n < want or res.lower_bound > want or res.lower_bound > n
                   or (res.proven_shortest and n != want))
        else:
            bad = n != want or not res.proven_shortest or res.lower_bound != want
        if bad:
            tally.mismatches.append(f"{where}\n  {tag}reference: {want} steps; planner: {n} steps, "
                                    f"proven {res.proven_shortest}, bound {res.lower_bound}")
        if res.pairs:
            try:
                plan = Planner(settings).plan(config, res.pairs, parents or None)
            except PlanningError as err:
                tally.mismatches.append(f"{where}\n  {tag}Planner.plan refuses the plan: {err}")
                return
            final = {m: s.cell for m, s in plan.final.modules.items()}
            if not on_lattice(plan.final) or not ref_matches(final, truth):
                tally.mismatches.append(f"{where}\n  {tag}the re-proven plan does not end in the target")
            if res.final is None or final != {m: s.cell for m, s in res.final.modules.items()}:
                tally.mismatches.append(f"{where}\n  {tag}the plan's final configuration is not the dry run's")
        return
    if res.pairs or res.proven_shortest:
        tally.mismatches.append(f"{where}\n  {tag}{res.outcome} with pairs {res.pairs} / proven "
                                f"{res.proven_shortest}")
    if res.outcome in (TIMEOUT, CANCELED) and (mode != "bfs" or res.outcome == CANCELED):
        if want is not None and res.lower_bound > want:
            tally.mismatches.append(f"{where}\n  {tag}reference: {want} steps; planner {res.outcome} "
                                    f"claims a lower bound {res.lower_bound}: {res.message}")
        if mode == "bfs" and res.outcome == CANCELED:
            tally.mismatches.append(f"{where}\n  {tag}canceled without a cancel")
        return
    if want is not None:
        tally.mismatches.append(f"{where}\n  {tag}reference: {want} steps; planner: {res.outcome}: "
                                f"{res.message}")
        return
    if reach is None:
        return  # the BFS planner's own answer is the reference: nothing to count
    start = reach.states[reach.start]
    expect = NO_LEGAL_MOVE if not start.moves else NO_SEQUENCE
    if mode == "greedy" and res.outcome == TIMEOUT:
        return  # no plan among the local moves: not a proof, and none is claimed
    if res.outcome != expect:
        tally.mismatches.append(f"{where}\n  {tag}reference: {expect} ({len(reach.states)} states); planner "
                                f"{res.outcome}: {res.message}")
    elif expect == NO_SEQUENCE and (res.states_searched != len(reach.states)
                                    or f"all {len(reach.states)} reachable" not in res.message):
        tally.mismatches.append(f"{where}\n  {tag}reference: {len(reach.states)} reachable states; planner "
                                f"counted {res.states_searched}: {res.message}")
    elif expect == NO_SEQUENCE:
        configs = len({k[:2] for k in reach.states})
        if configs != len(reach.states) and f": {configs} distinct configurations" not in res.message:
            tally.mismatches.append(f"{where}\n  {tag}reference: {configs} distinct configurations; planner: "
                                    f"{res.message}")


@dataclass
class Extra:
    """What `--greedy` / `--stops` add per target."""

    greedy: bool = False
    stops: int = 0                  # deadline and cancel points per target (each both ways)
    rng: random.Random = field(default_factory=lambda: random.Random(0))


class Ticks:
    """A clock that moves one unit per reading: a deadline of K units expires at the K-th
    reading after the start, wherever in the search that is (deterministic, load-free)."""

    def __init__(self) -> None:
        self.t = 0.0

    def __call__(self) -> float:
        self.t += 1.0
        return self.t


def check_extra(config: Configuration, target: Any, want: int | None, reach: Reachable | None,
                truth: dict[str, Any], tally: Tally, where: str, deadline_s: float,
                kwargs: dict[str, Any], extra: Extra) -> None:
    """`method="greedy"` on the same target (module docstring: a valid plan, a true bound), and
    the search stopped by its deadline and by a cancel at `extra.stops` points of its run."""
    settings, parents = kwargs["settings"], kwargs["parents"]
    if extra.greedy:
        res = plan_to_target(config, target, deadline_s=deadline_s, method="greedy", **kwargs)
        tally.outcomes[f"greedy {res.outcome}"] += 1
        if res.outcome == FOUND and want is not None and len(res.pairs) > want:
            tally.outcomes["greedy longer than optimal"] += 1
        judge(res, "greedy", want, reach, truth, config, tally, where, settings, parents)
    if not extra.stops:
        return
    for method in ("auto", "greedy") if extra.greedy else ("auto",):
        full = Ticks()
        plan_to_target(config, target, deadline_s=1e12, method=method, clock=full, **kwargs)
        total = int(full.t)
        if total < 3:
            continue  # the start forms the target: nothing to stop
        points = sorted(set(extra.rng.sample(range(1, total), min(extra.stops, total - 1))))
        for k in points:
            res = plan_to_target(config, target, deadline_s=float(k), method=method, clock=Ticks(),
                                 **kwargs)
            tally.outcomes[f"stopped {method} {res.outcome}"] += 1
            judge(res, "stopped" if method == "auto" else "greedy", want, reach, truth, config,
                  tally, f"{where}\n  deadline at tick {k} of {total} ({method})", settings, parents)
            calls = itertools.count(1)
            res = plan_to_target(config, target, deadline_s=1e12, method=method, clock=Ticks(),
                                 cancel=lambda k=k: next(calls) >= k, **kwargs)
            tally.outcomes[f"cancel {method} {res.outcome}"] += 1
            judge(res, "stopped" if method == "auto" else "greedy", want, reach, truth, config,
                  tally, f"{where}\n  cancel at call {k} ({method})", settings, parents)


def accepted_moves(planner: Planner, config: Configuration, parents: Any) -> dict[Pair, Any]:
    """Every pair the plain dry run accepts from one state (as `exhaustive`): pair -> StepPlan."""
    out = {}
    latched = {end for x in config.connections for end in x.ends()}
    free = [(m, e) for m in sorted(config.modules) for e in range(4) if (m, e) not in latched]
    for (a, ea), (b, eb) in itertools.combinations(free, 2):
        if a == b:
            continue
        joined = config.connect(Connection(a, ea, b, eb))
        for d in sorted(config.connections):
            if not joined.disconnect(d).is_connected():
                continue  # the dry run's own split check (exhaustive, split_first)
            pair = Pair(Connection(a, ea, b, eb), d)
            try:
                out[pair] = planner.morphpivoting(0, config, parents, pair)
            except PlanningError:
                continue
    return out


def run_walks(seed: int, fleets: int, sizes: list[int], steps: int, deadline_s: float,
              verbose: bool = True, greedy: bool = False, stops: int = 0) -> Tally:
    """Fleets too large for the exhaustive reference (n = 7..10): a random walk of `steps` moves
    of the plain dry run; on every state of the walk the generator check (every accepted move ⊆
    the candidates, = `moves`, predictions exact), and the walk's end as a target: a plan no
    longer than the walk, proven shortest, re-proven by `Planner.plan`. With `greedy` / `stops`
    (`Extra`, a random stream of its own) the BFS planner's proven answer is the reference of
    `method="greedy"` and of the search stopped by its deadline or a cancel."""
    rng = random.Random(seed)
    extra = Extra(greedy, stops, random.Random(f"{seed}-extra")) if greedy or stops else None
    tally = Tally()
    for i in range(fleets):
        n = sizes[i % len(sizes)]
        config, parents, kind = make_fleet(n, rng, 0.0)
        label = f"seed {seed} walk {i} (n={n})"
        planner = Planner()
        parents = tree_parents(planner.initialize_ktree(config, parents or None))
        states: dict[tuple[Any, ...], RefState] = {}
        key = ref_key(config, parents)
        states[key] = RefState(config, parents, 0)
        walked = [key]
        t0 = time.perf_counter()
        for depth in range(steps):
            st = states[walked[-1]]
            moves = accepted_moves(planner, st.config, st.parents)
            for pair, step in moves.items():
                k = ref_key(step.after, step.parents)
                st.moves[pair] = k
                states.setdefault(k, RefState(step.after, step.parents, depth + 1))
            fresh = [k for k in st.moves.values() if k not in walked]
            if not fresh:
                break
            walked.append(rng.choice(sorted(fresh, key=repr)))
        reach = Reachable(states, walked[0], False, 0, time.perf_counter() - t0)
        check_generator(reach, MoveGenerator(), tally, label, only=set(walked[:-1]))
        tally.fleets[f"walk n={n} loops {kind['loops']}"] += 1
        end = states[walked[-1]].config
        if len(walked) > 1 and on_lattice(end):
            cells = {m: s.cell for m, s in end.modules.items() if s.cell is not None}
            placement = rng.choice(["exact", "translate", "rigid"])
            doc = target_dict(cells, placement, rng.sample(sorted(cells), rng.randint(0, 2)), rng)
            truth = doc.pop("truth")
            target = parse_target(doc, "<walk target>")
            tally.targets[f"walk end {placement}"] += 1
            res = plan_to_target(config, target, deadline_s=deadline_s, parents=parents)
            tally.outcomes[res.outcome] += 1
            where = f"{label}: walk of {len(walked) - 1}\n  fleet: {config.to_dict()}\n  target: {doc}"
            if res.outcome != FOUND or len(res.pairs) > len(walked) - 1:
                tally.mismatches.append(f"{where}\n  planner: {res.outcome} {len(res.pairs)} steps: {res.message}")
            elif res.pairs:
                plan = Planner().plan(config, res.pairs, parents)
                if not on_lattice(plan.final) or not ref_matches(
                        {m: s.cell for m, s in plan.final.modules.items()}, truth):
                    tally.mismatches.append(f"{where}\n  the re-proven plan does not end in the target")
            if extra is not None and res.outcome == FOUND and res.proven_shortest:
                check_extra(config, target, len(res.pairs), None, truth, tally, where, deadline_s,
                            {"settings": None, "parents": parents}, extra)
        if verbose:
            print(f"# {label}: walked {len(walked) - 1}, {len(walked) - 1} states checked "
                  f"({time.perf_counter() - t0:.1f} s); mismatches {len(tally.mismatches)}", flush=True)
    return tally


# Settings a user can choose (the planner node's parameters collision_samples 2..1000,
# separation_mm 0.5..100, release_either_end; `plan --release-either-end`) and the other
# PlannerSettings fields a caller of the library may set: `--settings` plans a share of the
# fleets under one of these (the reference, the generator check and the planner alike).
SETTINGS_VARIANTS: dict[str, dict[str, Any]] = {
    "collision_samples=2": {"collision_samples": 2},
    "collision_samples=6": {"collision_samples": 6},
    "collision_samples=80": {"collision_samples": 80},
    "separation_mm=0.5": {"separation_mm": 0.5},
    "separation_mm=100": {"separation_mm": 100.0},
    "contact 2 mm / 1 deg": {"contact_tol_mm": 2.0, "contact_tol_deg": 1.0},
    "contact 15 mm / 8 deg": {"contact_tol_mm": 15.0, "contact_tol_deg": 8.0},
    "contact 40 mm / 20 deg": {"contact_tol_mm": 40.0, "contact_tol_deg": 20.0},
    "loop 0.5 mm / 0.2 deg": {"loop_tol_mm": 0.5, "loop_tol_deg": 0.2},
    "loop 15 mm / 8 deg": {"loop_tol_mm": 15.0, "loop_tol_deg": 8.0},
    "lattice_tol 0.01 deg": {"lattice_tol_rad": math.radians(0.01)},
}


def without_cells(config: Configuration, keep_root: bool) -> Configuration:
    """The same fleet as a file that gives explicit connections and no cells (but the root's,
    if keep_root), through `Configuration.from_dict`."""
    doc = config.to_dict()
    for entry in doc["modules"]:
        if not (keep_root and entry["id"] == config.root):
            entry.pop("cell", None)
    return Configuration.from_dict(yaml.safe_load(yaml.safe_dump(doc)), "<fuzz fleet without cells>")


def check_no_root_cell(config: Configuration, targets: list[tuple[str, dict[str, Any]]],
                       tally: Tally, label: str, settings: PlannerSettings | None) -> None:
    """A fleet without any cell: the dry run never recovers one (cells come from FK anchored
    at the root's cell), so no reachable state has a shape to judge. The planner must refuse
    every target with its own clear error (naming the root's missing cell), before a search."""
    from rhomorph_planner.target import TargetError

    for kind, doc in targets:
        doc = {k: v for k, v in doc.items() if k != "truth"}
        target = parse_target(yaml.safe_load(yaml.safe_dump(doc)), "<fuzz target>")
        if len(target.cells) != len(config.modules):
            continue
        try:
            res = plan_to_target(config, target, settings=settings)
        except TargetError as err:
            tally.outcomes["refused: no cells"] += 1
            if f"M{config.root}" not in str(err) or "cell" not in str(err):
                tally.mismatches.append(f"{label} [{kind}]: no cells: unclear refusal: {err}")
            continue
        tally.mismatches.append(f"{label} [{kind}]: no cells: planner answered {res.outcome}: "
                                f"{res.message}\n  fleet: {config.to_dict()}\n  target: {doc}")


def run(seed: int, fleets: int, sizes: list[int], targets_per_fleet: int, ref_budget_s: float,
        deadline_s: float, verbose: bool = True, max_states: int = 400,
        off_lattice: float = 0.0, either_end: float = 0.0, special: bool = False,
        greedy: bool = False, stops: int = 0, settings_share: float = 0.0,
        cellless: float = 0.0, variants: list[str] | None = None,
        time_budget_s: float | None = None) -> Tally:
    """Draw `fleets` fleets (sizes in turn) and check each (module docstring).

    The new dimensions draw from a random stream of their own (`seed`-extra), so the fleets
    and targets are those of the same seed without them: greedy / stops (`Extra`), a share
    `settings_share` of the fleets under one of `variants` (default all SETTINGS_VARIANTS), a
    share `cellless` of the fleets on the lattice given to the planner without their cells
    (half of them keeping the root's: those must be planned as the fleet with its cells; the
    other half none: refused). `time_budget_s`: no new fleet is started after this long (the
    fleets not started are counted in `tally.not_started`)."""
    t_start = time.perf_counter()
    rng = random.Random(seed)
    more = random.Random(f"{seed}-extra")
    extra = Extra(greedy, stops, more) if greedy or stops else None
    names = variants or list(SETTINGS_VARIANTS)
    tally = Tally()
    drawn = [None] * fleets + (special_fleets() if special else [])
    for i, fixed in enumerate(drawn):
        if time_budget_s is not None and time.perf_counter() - t_start > time_budget_s:
            tally.not_started = len(drawn) - i
            break
        n = sizes[i % len(sizes)] if fixed is None else len(fixed[1].modules)
        if fixed is None:
            config, parents, kind = make_fleet(n, rng, off_lattice)
        else:
            name, config, parents = fixed
            kind = {"n": n, "square_free": name, "latching": "as drawn",
                    "loops": len(config.connections) - n + 1, "oriented": False,
                    "root_first": False, "root_edge": config.root_edge, "off_lattice": 0}
        either = rng.random() < either_end
        variant = more.choice(names) if settings_share and more.random() < settings_share else None
        fields = dict(SETTINGS_VARIANTS[variant]) if variant else {}
        if either:
            fields["release_either_end"] = True
        settings = PlannerSettings(**fields) if fields else None
        kind["release_either_end"] = either
        kind["settings"] = variant or "default"
        no_cells = None
        if cellless and on_lattice(config) and more.random() < cellless:
            no_cells = "no cells but the root's" if more.random() < 0.5 else "no cells"
        label = f"seed {seed} fleet {i} (n={n})"
        reach = exhaustive(config, ref_budget_s, max_states, settings, parents)
        if not reach.complete:
            tally.skipped_fleets += 1
            if verbose:
                print(f"# {label}: reference over budget ({len(reach.states)} states in "
                      f"{reach.seconds:.1f} s): skipped", flush=True)
            continue
        shape = kind["square_free"] if isinstance(kind["square_free"], str) else (
            "2x2-free" if kind["square_free"] else "any")
        tally.fleets[f"n={n} {shape} {kind['latching']} "
                     f"latched, loops {kind['loops']}"] += 1
        tally.fleets["root not first" if not kind["root_first"] else "root first"] += 1
        tally.fleets[f"root_edge {kind['root_edge']}"] += 1
        tally.fleets["oriented" if kind["oriented"] else "orientation 0"] += 1
        tally.fleets[f"{kind['off_lattice']} modules off 90°"] += 1
        before = len(tally.mismatches)
        tally.fleets["release by either end" if either else "release by the child"] += 1
        tally.fleets["tree parents from the file" if parents else "BFS tree"] += 1
        if variant:
            tally.fleets[f"settings {variant}"] += 1
        if no_cells:
            tally.fleets[no_cells] += 1
        check_generator(reach, MoveGenerator(settings), tally, label)
        targets = targets_for(config, reach, rng, targets_per_fleet)
        if no_cells == "no cells":
            check_no_root_cell(without_cells(config, False), targets, tally, label, settings)
        else:
            plan_config = without_cells(config, True) if no_cells else None
            for tkind, doc in targets:
                check_target(config, reach, tkind, doc, tally, label, deadline_s, settings, parents,
                             extra, plan_config)
        if verbose:
            print(f"# {label}: {len(reach.states)} states, {reach.dry_runs} dry runs, "
                  f"{reach.seconds:.1f} s; {kind}; {no_cells or 'cells'}; mismatches "
                  f"{len(tally.mismatches) - before}", flush=True)
    return tally


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--fleets", type=int, default=24)
    ap.add_argument("--sizes", default="3,4,5,6")
    ap.add_argument("--targets", type=int, default=8, help="targets per fleet (about)")
    ap.add_argument("--ref-budget-s", type=float, default=120.0)
    ap.add_argument("--max-states", type=int, default=400)
    ap.add_argument("--deadline-s", type=float, default=300.0)
    ap.add_argument("--special", action="store_true",
                    help="also the hand-picked fleets (μ, rings of 8, a hole, 2×3)")
    ap.add_argument("--either-end", type=float, default=0.25,
                    help="share of fleets planned with release_either_end (reference alike)")
    ap.add_argument("--off-lattice", type=float, default=0.15,
                    help="share of fleets starting with 1-2 modules off θ = 90°")
    ap.add_argument("--walks", type=int, default=0,
                    help="also this many random-walk fleets of --walk-sizes (generator check)")
    ap.add_argument("--walk-sizes", default="7,8,9,10")
    ap.add_argument("--walk-steps", type=int, default=3)
    ap.add_argument("--greedy", action="store_true",
                    help="also method=greedy on every target: a valid plan, a true lower bound")
    ap.add_argument("--stops", type=int, default=0,
                    help="also stop each search by its deadline and by a cancel at this many "
                         "points of its run (a tick clock): no false claim, a true bound")
    ap.add_argument("--settings", type=float, default=0.0,
                    help="share of fleets planned under non-default PlannerSettings "
                         "(SETTINGS_VARIANTS; reference alike)")
    ap.add_argument("--variants", default="",
                    help="comma-separated names of SETTINGS_VARIANTS to draw from (default all)")
    ap.add_argument("--cellless", type=float, default=0.0,
                    help="share of lattice fleets given to the planner without cells")
    ap.add_argument("--time-budget-s", type=float, default=None,
                    help="start no new fleet after this long (the report says how many were left)")
    args = ap.parse_args()
    t0 = time.perf_counter()
    if args.walks:
        walks = run_walks(args.seed, args.walks, [int(v) for v in args.walk_sizes.split(",")],
                          args.walk_steps, args.deadline_s, greedy=args.greedy, stops=args.stops)
        print(f"walks: {walks.states_checked} states / {walks.moves_checked} accepted moves checked; "
              + ", ".join(f"{k}: {v}" for k, v in sorted((walks.fleets + walks.targets + walks.outcomes).items()))
              + f"; mismatches {len(walks.mismatches)}")
        for m in walks.mismatches:
            print("MISMATCH " + m)
    tally = run(args.seed, args.fleets, [int(v) for v in args.sizes.split(",")], args.targets,
                args.ref_budget_s, args.deadline_s, max_states=args.max_states,
                off_lattice=args.off_lattice, either_end=args.either_end, special=args.special,
                greedy=args.greedy, stops=args.stops, settings_share=args.settings,
                cellless=args.cellless, variants=[v for v in args.variants.split(",") if v] or None,
                time_budget_s=args.time_budget_s)
    print(f"fuzz_shape_planner: seed {args.seed}, {sum(tally.targets.values())} targets on "
          f"{args.fleets + (5 if args.special else 0) - tally.skipped_fleets - tally.not_started} fleets "
          f"({tally.skipped_fleets} over the reference's budget, {tally.not_started} not started "
          f"within the time budget), {tally.states_checked} states / {tally.moves_checked} accepted moves checked "
          f"against the generator, {tally.invalid_targets} invalid targets, "
          f"{time.perf_counter() - t0:.0f} s")
    for name, counter in (("fleets", tally.fleets), ("targets", tally.targets), ("outcomes", tally.outcomes)):
        print(f"{name}: " + ", ".join(f"{k}: {v}" for k, v in sorted(counter.items())))
    print(f"mismatches: {len(tally.mismatches)}")
    for m in tally.mismatches:
        print("MISMATCH " + m)
    return 1 if tally.mismatches or (args.walks and walks.mismatches) else 0


if __name__ == "__main__":
    sys.exit(main())
