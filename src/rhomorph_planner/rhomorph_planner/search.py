"""Target-shape search: the shortest morphpivoting sequence the dry run proves (pure, no rclpy).

States are (configuration, tree parents): the dry run's outcome depends on both (which side
of a release is the root side, which tree path the morph IK bends), so two states are the
same only if cells, orientations, latches and parents all agree. Every step costs 1.

- `bfs` (fleets of up to `BFS_MAX_MODULES`, the default there): breadth-first over the
  legal moves; the first plan found is the shortest there is (proven_shortest), and a search
  that runs dry has visited every reachable configuration ("no sequence exists"). When the
  deadline ends it, every depth completed is a proven lower bound.
  It runs *lazily* (`_lazy_bfs`): breadth-first over the candidate moves (`MoveGenerator.
  candidates`: a superset of the legal moves, since its conditions only drop moves the dry
  run refuses), each leading to the state `Planner.predict_lattice_step` says the dry run
  would end in; only the moves of the shortest candidate plan are run through the plain
  `Planner.morphpivoting`, step by step from the start, as `Planner.plan` does. A refused
  move is dropped and the shortest path is searched again (the expansions are kept). The
  first plan whose every step is proven is the shortest: no path of the superset is shorter,
  and the superset holds every legal move with its exact successor (tests:
  test_lazy_search.py). If a proven step ever ended elsewhere than predicted, or the superset
  holds no path at all (no sequence, no legal move: the answer counts what the dry run
  reaches), the eager search (`_bfs`: every move of every expanded state proven) decides.
- `greedy` (larger fleets): best-first on the number of target cells left empty, ties by
  depth, over the local moves only (connect edges at most GREEDY_MAX_GAP apart: every
  3-module pivot, subtree pivot and 4- or 5-module loop; not a long chain closing a wide gap);
  returns the first plan found within the deadline, with its length and the lower
  bound (1 unless the start already is the target: a move can carry a whole subtree, so
  no count of misplaced cells bounds the number of moves).

The result always says which of five things happened: found, no sequence (all N reachable
configurations searched), timeout (none found within T s after N states), no legal move at
all, canceled. A found plan has been re-proven by the plain `Planner.plan` (no cache).
"""
from __future__ import annotations

import dataclasses
import heapq
import itertools
import math
import time
from collections.abc import Callable, Iterator, Mapping
from dataclasses import dataclass, field
from typing import Any, NamedTuple

from rhomorph_kinematics import lattice
from rhomorph_kinematics.configuration import Configuration, Connection
from rhomorph_kinematics.errors import KinematicsError
from rhomorph_kinematics.tree import KinematicTree

from .algorithm import Pair, Plan, Planner, PlannerSettings, StepPlan, tree_parents
from .errors import ErrorCode, PlannerError, PlanningError
from .closure import Signature
from .moves import MoveGenerator, lattice_state
from .target import TargetError, TargetShape

FOUND, NO_SEQUENCE, TIMEOUT, NO_LEGAL_MOVE, CANCELED = (
    "found", "no_sequence", "timeout", "no_legal_move", "canceled")
BFS_MAX_MODULES = 10
# the lazy search hands over to the eager one once its superset holds this many states: far
# from the start the superset (moves the dry run may refuse, their successors' moves, ...)
# grows much faster than the reachable set — μ and an unreachable line: 18 reachable states,
# > 10000 in the superset — while the plans it finds fast are short (README, "Speed")
LAZY_MAX_STATES = 400
GREEDY_PLACEMENTS = 12  # placements of a translate/rigid target the greedy heuristic compares
GREEDY_MAX_GAP = 1.5  # greedy's local moves: edge midpoints at most 1.5 × 2a apart
_CODES = {FOUND: ErrorCode.NONE, NO_SEQUENCE: ErrorCode.NO_SEQUENCE,
          TIMEOUT: ErrorCode.PLANNING_TIMEOUT, NO_LEGAL_MOVE: ErrorCode.NO_LEGAL_MOVE,
          CANCELED: ErrorCode.CANCELED}

Parents = Mapping[int, Connection | None]
Cell = tuple[int, int]
StateKey = tuple[tuple[tuple[int, Cell | None, int, float], ...], frozenset[Connection],
                 tuple[tuple[int, Connection], ...]]


class _Node(NamedTuple):
    """A search state and how it was reached (None for the start)."""

    config: Configuration
    parents: Parents
    prev: StateKey | None
    pair: Pair | None


@dataclass
class SearchResult:
    """What the search found, and how much it searched."""

    outcome: str
    pairs: list[Pair]
    plan: Plan | None
    proven_shortest: bool
    lower_bound: int
    states_searched: int
    planning_time_s: float
    message: str
    method: str
    stats: dict[str, int] = field(default_factory=dict)
    best_depth: int = 0  # depth the search reached

    @property
    def code(self) -> ErrorCode:
        """The action's result code for this outcome (NONE when found)."""
        return _CODES[self.outcome]

    @property
    def final(self) -> Configuration | None:
        """The planned final configuration (None when nothing was found)."""
        return self.plan.final if self.plan is not None else None


def state_key(config: Configuration, parents: Parents) -> StateKey:
    """Identity of a search state: cells, orientations, θ, latches and tree parents.

    θ counts because a fleet may start off the lattice (a module left folded, e.g. by a
    cancelled morph): its cells are then the ones it was given, and the same cells at θ = 90°
    after a step are another state (the dry run's answers differ)."""
    mods = tuple((m, s.cell, s.orientation, round(s.theta, 6)) for m, s in config.modules.items())
    return (mods, config.connections,
            tuple(sorted((m, c) for m, c in parents.items() if c is not None)))


def cells_of(config: Configuration) -> dict[int, tuple[int, int]]:
    """id -> lattice cell (every module of a lattice state has one)."""
    return {m: s.cell for m, s in config.modules.items() if s.cell is not None}


@dataclass
class _Edge:
    """A candidate move of the lazy search: its pair, whether the landing it predicts forms
    the target, and (once asked for) the state `Planner.predict_lattice_step` says it leads
    to (None: the prediction refused it)."""

    pair: Pair
    goal: bool
    signature: Signature
    closes: bool | None = None  # the closure proof, once run
    predicted: bool = False
    succ: StateKey | None = None


class _LazyEdges:
    """The candidate moves of a state, made on demand in `MoveGenerator.iter_candidates`'s
    order and kept: iterating gives every edge, in that order, however often it is iterated
    (a loop that stops early leaves the rest unmade until a later loop asks for them)."""

    def __init__(self, source: Iterator[_Edge]) -> None:
        self._made: list[_Edge] = []
        self._source: Iterator[_Edge] | None = source

    def __iter__(self) -> Iterator[_Edge]:
        made = self._made
        i = 0
        while True:
            if i < len(made):
                yield made[i]
                i += 1
                continue
            if self._source is None:
                return
            edge = next(self._source, None)
            if edge is None:
                self._source = None
                return
            made.append(edge)


def _landed(cells: Mapping[int, Cell], landed: Mapping[int, tuple[Cell, int]] | None) -> dict[int, Cell]:
    """The cells after a candidate move (its far side where `_land` puts it)."""
    out = dict(cells)
    for m, (cell, _) in (landed or {}).items():
        out[m] = cell
    return out


class _Eager(Exception):
    """The lazy search hands over to the eager one (see Search._lazy_bfs)."""


class _Stop(Exception):
    def __init__(self, outcome: str) -> None:
        super().__init__(outcome)
        self.outcome = outcome


class Search:
    """One planning problem: start (config, parents), target, deadline, cancel and progress."""

    def __init__(self, config: Configuration, target: TargetShape, *,
                 parents: Parents | None = None, deadline_s: float = 30.0,
                 method: str = "auto", settings: PlannerSettings | None = None,
                 cancel: Callable[[], bool] | None = None,
                 progress: Callable[[int, int], None] | None = None,
                 progress_period_s: float = 0.2, generator: MoveGenerator | None = None,
                 clock: Callable[[], float] = time.monotonic, lazy: bool = True,
                 lazy_max_states: int = LAZY_MAX_STATES) -> None:
        if not deadline_s > 0.0 or math.isnan(deadline_s):
            raise TargetError(f"planning deadline {deadline_s!r} s must be > 0")
        if method not in ("auto", "bfs", "greedy"):
            raise TargetError(f"search method {method!r} is not auto, bfs or greedy")
        target.check_fleet(config)  # every module has a cell, or FK gives it (θ may be off 90°: `forms`)
        self.target = target
        self.settings = settings
        planner = Planner(settings)
        # the tree the dry run builds from these parents (BFS for modules they do not name)
        tree = planner.initialize_ktree(config, parents)
        self.parents = tree_parents(tree)
        config = _complete_cells(config, tree)
        self.config = config
        if lattice_state(config):
            _check_cells(config, tree)
        self.deadline_s = float(deadline_s)
        self.method = method if method != "auto" else (
            "bfs" if len(config.modules) <= BFS_MAX_MODULES else "greedy")
        self.cancel = cancel
        self.progress = progress
        self.progress_period_s = progress_period_s
        self.generator = generator or MoveGenerator(
            settings, max_gap=None if self.method == "bfs" else GREEDY_MAX_GAP)
        self.clock = clock
        self.lazy = lazy
        self.lazy_max_states = lazy_max_states
        self._t0 = 0.0
        self._last_progress = -1e9
        self.best_depth = 0

    def forms(self, config: Configuration) -> bool:
        """The goal test: every module a square (θ = 90°) on the target's cells. A fleet that
        starts off the lattice (some θ ≠ 90°: its cells are the ones it was given) forms the
        target only after moves whose morph back brought every module to 90°."""
        return lattice_state(config) and self.target.matches(cells_of(config))

    # ------------------------------------------------------------------ control
    def _check(self, states: int) -> None:
        now = self.clock()
        if self.cancel is not None and self.cancel():
            raise _Stop(CANCELED)
        if now - self._t0 > self.deadline_s:
            raise _Stop(TIMEOUT)
        if self.progress is not None and now - self._last_progress >= self.progress_period_s:
            self._last_progress = now
            self.progress(states, self.best_depth)

    def _moves(self, config: Configuration, parents: Parents,
               states: int) -> Iterator[tuple[Pair, StepPlan]]:
        stop = self._check
        yield from self.generator.moves(config, parents, should_stop=lambda: stop(states))

    # ------------------------------------------------------------------ run
    def run(self) -> SearchResult:
        """Search; never raises for an unreachable target (see SearchResult.outcome)."""
        self._t0 = self.clock()
        if self.forms(self.config):
            plan = Plan(initial=self.config, steps=(), initial_parents=self.parents)
            return self._result(FOUND, [], plan, True, 0, 1,
                                "the fleet already forms the target: nothing to do")
        if self.method == "bfs":
            return self._lazy_bfs() if self.lazy else self._bfs()
        return self._greedy()

    def _result(self, outcome: str, pairs: list[Pair], plan: Plan | None, proven: bool,
                bound: int, states: int, message: str) -> SearchResult:
        return SearchResult(outcome, pairs, plan, proven, bound, states,
                            self.clock() - self._t0, message, self.method,
                            self.generator.stats.as_dict(), self.best_depth)

    def _found(self, pairs: list[Pair], bound: int, states: int, proven: bool,
               last: tuple[StateKey, StepPlan] | None = None,
               proven_plan: Plan | None = None) -> SearchResult:
        # proven_plan: every step already run by the plain morphpivoting, each from the state
        # the one before ended in (what Planner.plan does)
        plan = proven_plan if proven_plan is not None else self._prove(pairs, last)
        if not self.forms(plan.final):
            raise PlannerError("internal: the re-proven plan does not end in the target",
                               None, ErrorCode.INTERNAL)
        t = self.clock() - self._t0
        what = "proven shortest" if proven else f"not proven shortest (lower bound {bound})"
        return self._result(FOUND, pairs, plan, proven, bound, states,
                            f"{len(pairs)} steps, {what}; {states} states searched in {t:.2f} s")

    def _prove(self, pairs: list[Pair], last: tuple[StateKey, StepPlan] | None) -> Plan:
        """The plan re-proven by the plain dry run (no cache): `Planner.plan` of the pairs, or,
        when the last step was already proven by the plain `Planner.morphpivoting` from the
        state `last[0]`, `Planner.plan` of the others, which must end in that very state, and
        that step (what `Planner.plan` itself does step by step)."""
        if last is not None:
            before, step = last
            if len(pairs) == 1 and before == state_key(self.config, self.parents):
                return Plan(initial=self.config, steps=(step,), initial_parents=self.parents)
            prefix = self.generator.verify(self.config, pairs[:-1], self.parents)
            assert isinstance(prefix, Plan)
            if state_key(prefix.final, prefix.final_parents) == before:
                return Plan(initial=self.config, steps=(*prefix.steps, step),
                            initial_parents=prefix.initial_parents)
        plan = self.generator.verify(self.config, pairs, self.parents)  # plain Planner.plan
        assert isinstance(plan, Plan)
        return plan

    def _stopped(self, outcome: str, states: int, bound: int) -> SearchResult:
        t = self.clock() - self._t0
        if outcome == CANCELED:
            msg = f"planning canceled after {states} states ({t:.2f} s)"
        else:
            msg = (f"no sequence found within {self.deadline_s:g} s after {states} states "
                   f"(none shorter than {bound} steps exists)")
        return self._result(outcome, [], None, False, bound, states, msg)

    def _exhausted(self, states: int, first_moves: int, configurations: int | None = None
                   ) -> SearchResult:
        if self.generator.max_gap is not None:
            # only local moves were tried: running out of them proves nothing
            return self._result(TIMEOUT, [], None, False, 1, states,
                                f"no sequence found among the local moves after {states} states "
                                "(not a proof: longer-range moves were not tried)")
        if first_moves == 0:
            s = self.generator.stats
            return self._result(NO_LEGAL_MOVE, [], None, False, 0, 1,
                                "no legal move at all: the dry run accepts none of the "
                                f"{s.candidates} candidate pairs of this configuration")
        # N counts search states (states_searched, as a plain BFS over the dry run counts them);
        # where several trees of one configuration were reached, the configurations too
        also = ("" if configurations is None or configurations == states else
                f" (counted as search states, a configuration with its kinematic tree: "
                f"{configurations} distinct configurations)")
        return self._result(NO_SEQUENCE, [], None, False, 0, states,
                            f"no sequence exists: all {states} reachable configurations were "
                            f"searched and none forms the target{also}")

    @staticmethod
    def _path(nodes: dict[StateKey, _Node], key: StateKey) -> list[Pair]:
        out: list[Pair] = []
        while True:
            _, _, prev, pair = nodes[key]
            if prev is None or pair is None:
                return list(reversed(out))
            out.append(pair)
            key = prev

    def _bfs(self) -> SearchResult:
        start = state_key(self.config, self.parents)
        nodes: dict[StateKey, _Node] = {start: _Node(self.config, self.parents, None, None)}
        frontier = [start]
        depth = 0
        first_moves = -1
        try:
            while frontier:
                self.best_depth = depth
                # every plan of `depth` steps was looked at: prove first the moves whose lattice
                # landing already forms the target (the last layer then costs no expansion)
                hit = self._goal_first(nodes, frontier, depth)
                if hit is not None:
                    pairs = self._path(nodes, hit[0])
                    return self._found(pairs, len(pairs), len(nodes), True, hit[1])
                nxt = []
                for key in frontier:
                    config, parents, _, _ = nodes[key]
                    self._check(len(nodes))
                    count = 0
                    for pair, step in self._moves(config, parents, len(nodes)):
                        count += 1
                        k = state_key(step.after, step.parents)
                        if k in nodes:
                            continue
                        nodes[k] = _Node(step.after, step.parents, key, pair)
                        if self.forms(step.after):
                            pairs = self._path(nodes, k)
                            return self._found(pairs, len(pairs), len(nodes), True)
                        nxt.append(k)
                    if first_moves < 0:
                        first_moves = count
                frontier = nxt
                depth += 1
        except _Stop as stop:
            # every plan of `depth` steps or fewer was looked at and none ends in the target
            return self._stopped(stop.outcome, len(nodes), depth + 1)
        return self._exhausted(len(nodes), first_moves, len({k[:2] for k in nodes}))

    def _lazy_bfs(self) -> SearchResult:
        """Breadth-first over the candidate moves with predicted successors; only the moves of
        a plan are proven (module docstring). Falls back to the eager `_bfs` where the answer
        is not a plan (no path in the superset: its messages count the states the dry run
        reaches) or if a proven step ever ends elsewhere than predicted."""
        gen = self.generator
        plain = Planner(self.settings)
        start = state_key(self.config, self.parents)
        states: dict[StateKey, tuple[Configuration, Parents]] = {start: (self.config, self.parents)}
        expanded: dict[StateKey, _LazyEdges] = {}
        refused: set[tuple[StateKey, Pair]] = set()
        proven: dict[tuple[StateKey, Pair], StepPlan] = {}
        bound = 1  # no plan shorter than this exists (every depth below it was looked at)

        def expand(key: StateKey) -> _LazyEdges:
            edges = expanded.get(key)
            if edges is None:
                self._check(len(states))
                config, parents = states[key]
                if not lattice_state(config):
                    raise _Eager()  # predictions hold for lattice states only
                tree = gen.planner._build(config, parents)
                gen.stats.states_expanded += 1
                # the closure proof deferred to the edges the search uses (`usable`); the
                # candidates made as the search asks for them (the goal layer of a one-step plan
                # stops at the first target-forming move that proves)
                cells = cells_of(config)
                matches = self.target.matches
                edges = expanded[key] = _LazyEdges(
                    _Edge(pair, matches(_landed(cells, landed)), sig)
                    for pair, sig, landed in gen.iter_candidates(config, tree, defer_closure=True,
                                                                 cells=cells))
            return edges

        def usable(key: StateKey, edge: _Edge) -> bool:
            if (key, edge.pair) in refused:
                return False
            if edge.closes is None:
                edge.closes = gen.closes(edge.signature)
            return edge.closes

        def successor(key: StateKey, edge: _Edge) -> StateKey | None:
            if not edge.predicted:
                self._check(len(states))
                config, parents = states[key]
                after = plain.predict_lattice_step(config, parents, edge.pair)
                gen.stats.predicted += 1
                edge.predicted = True
                if after is not None:
                    edge.succ = state_key(*after)
                    states.setdefault(edge.succ, after)
                    if len(states) > self.lazy_max_states:
                        raise _Eager()  # the superset outgrows what the eager search would prove
            return edge.succ

        try:
            while True:
                # one round: the shortest path in the superset minus the refused moves
                prev: dict[StateKey, tuple[StateKey, Pair] | None] = {start: None}
                frontier = [start]
                depth = 0
                goal: tuple[StateKey, Pair] | None = None
                while frontier and goal is None:
                    self.best_depth = depth
                    for key in frontier:
                        for edge in expand(key):
                            if edge.goal and usable(key, edge):
                                goal = key, edge.pair
                                break
                        if goal is not None:
                            break
                    if goal is not None:
                        break
                    bound = max(bound, depth + 2)
                    nxt = []
                    for key in frontier:
                        for edge in expand(key):
                            if not usable(key, edge):
                                continue
                            k = successor(key, edge)
                            if k is not None and k not in prev:
                                prev[k] = key, edge.pair
                                nxt.append(k)
                    frontier = nxt
                    depth += 1
                if goal is None:
                    raise _Eager()  # no plan exists; the eager search counts what is reachable
                path = [goal]
                while (link := prev[path[-1][0]]) is not None:
                    path.append(link)
                path.reverse()
                steps: list[StepPlan] = []
                config: Configuration = self.config
                parents: Parents = self.parents
                for index, (key, pair) in enumerate(path):
                    step = proven.get((key, pair))
                    if step is None:
                        self._check(len(states))
                        gen.stats.candidates += 1
                        try:
                            step = plain.morphpivoting(index, config, parents, pair)
                        except PlanningError:
                            gen.stats.proofs_refused += 1
                            refused.add((key, pair))
                            break
                        gen.stats.accepted += 1
                        proven[key, pair] = step
                    elif step.index != index:
                        step = dataclasses.replace(step, index=index)
                    nxt_key = state_key(step.after, step.parents)
                    want = path[index + 1][0] if index + 1 < len(path) else None
                    if want is not None and nxt_key != want:
                        raise _Eager()  # a prediction was wrong: prove everything eagerly
                    steps.append(step)
                    config, parents = step.after, step.parents
                else:
                    states.setdefault(nxt_key, (config, parents))  # the goal (the last step's state)
                    plan = Plan(initial=self.config, steps=tuple(steps), initial_parents=self.parents)
                    return self._found([p for _, p in path], len(path), len(states), True,
                                       proven_plan=plan)
        except _Stop as stop:
            return self._stopped(stop.outcome, len(states), bound)
        except _Eager:
            return self._bfs()

    def _goal_first(self, nodes: dict[StateKey, _Node], frontier: list[StateKey], depth: int,
                    ) -> tuple[StateKey, tuple[StateKey, StepPlan]] | None:
        """A child of the frontier that forms the target, proven by the plain dry run (no cache:
        that proof is the final one of the plan's last step), or None."""
        gen = self.generator
        plain = Planner(self.settings)
        for key in frontier:
            config, parents, _, _ = nodes[key]
            self._check(len(nodes))
            tree = gen.planner._build(config, parents)
            for pair in gen.candidates(config, tree, landing=self.target.matches):
                gen.stats.candidates += 1
                try:
                    step = plain.morphpivoting(depth, config, parents, pair)
                except PlanningError:
                    continue
                gen.stats.accepted += 1
                if self.forms(step.after):
                    k = state_key(step.after, step.parents)
                    nodes.setdefault(k, _Node(step.after, step.parents, key, pair))
                    return k, (key, step)
        return None

    def _greedy(self) -> SearchResult:
        """Lazy best-first: candidates are queued by the heuristic of the cells `predict` says
        they land on, and proven by the dry run only when they come out of the queue."""
        gen = self.generator
        start = state_key(self.config, self.parents)
        nodes: dict[StateKey, _Node] = {start: _Node(self.config, self.parents, None, None)}
        anchor = self.config.modules[self.config.root].cell
        assert anchor is not None
        every = self.target.placements(anchor)
        start_cells = cells_of(self.config)
        every.sort(key=lambda p: TargetShape.distance_to(start_cells, [p]))
        placements = every[:GREEDY_PLACEMENTS]
        tie = itertools.count()
        heap: list[tuple[int, int, int, StateKey, Pair]] = []
        first_moves = -1

        def expand(key: StateKey, g: int) -> int:
            config, parents, _, _ = nodes[key]
            tree = gen.planner._build(config, parents)
            gen.stats.states_expanded += 1
            pairs = gen.candidates(config, tree)
            on = lattice_state(config)  # off the lattice no landing is predicted: its cells
            for pair in pairs:
                cells = gen.predicted_cells(config, pair) if on else cells_of(config)
                h = TargetShape.distance_to(cells, placements)
                heapq.heappush(heap, (h, g + 1, next(tie), key, pair))
            return len(pairs)

        try:
            self._check(len(nodes))
            if expand(start, 0) == 0:
                return self._exhausted(1, 0)
            proven_first = 0
            while heap:
                _, g, _, parent_key, pair = heapq.heappop(heap)
                self._check(len(nodes))
                config, parents, _, _ = nodes[parent_key]
                gen.stats.candidates += 1
                try:
                    step = gen.planner.morphpivoting(0, config, parents, pair)
                except PlanningError:
                    continue
                gen.stats.accepted += 1
                if parent_key == start:
                    proven_first += 1
                k = state_key(step.after, step.parents)
                if k in nodes:
                    continue
                nodes[k] = _Node(step.after, step.parents, parent_key, pair)
                self.best_depth = max(self.best_depth, g)
                if self.forms(step.after):
                    pairs = self._path(nodes, k)
                    return self._found(pairs, 1, len(nodes), len(pairs) == 1)
                expand(k, g)
            first_moves = proven_first
        except _Stop as stop:
            return self._stopped(stop.outcome, len(nodes), 1)
        return self._exhausted(len(nodes), first_moves)


def _complete_cells(config: Configuration, tree: KinematicTree) -> Configuration:
    """The fleet with the cells its file left out, from FK at θ = 90° anchored at the root's
    cell (TargetError if its connections do not put it on the lattice): what the dry run
    recovers after its first step. A fleet file may give explicit connections and the root's
    cell only (check_fleet refuses one without the root's cell, or off θ = 90°)."""
    if all(s.cell is not None for s in config.modules.values()):
        return config
    try:
        fk = lattice.cells_from_poses(config, tree.forward(config.thetas()))
    except KinematicsError as err:
        raise TargetError(f"the fleet's connections do not put it on the lattice: {err}") from err
    return config.with_cells({m: fk[m] if s.cell is None else (s.cell, s.orientation)
                              for m, s in config.modules.items()})


def _check_cells(config: Configuration, tree: KinematicTree) -> None:
    """TargetError unless the fleet's cells and orientations are where its connections put it
    (FK at θ = 90°, anchored at the root's cell). A fleet file may declare cells its explicit
    connections contradict (the loader checks overlaps and loops only); the dry run ends every
    step with the cells from FK, so such a start would be judged by cells it does not have and
    its moves predicted from them."""
    try:
        fk = lattice.cells_from_poses(config, tree.forward(config.thetas()))
    except KinematicsError as err:
        raise TargetError(f"the fleet's connections do not put it on the lattice: {err}") from err
    wrong = [(m, fk[m]) for m, s in config.modules.items() if fk[m] != (s.cell, s.orientation)]
    if wrong:
        m, (cell, o) = wrong[0]
        spec = config.modules[m]
        assert spec.cell is not None
        raise TargetError(
            f"the fleet's cells contradict its connections: M{m} is declared at cell "
            f"{list(spec.cell)} orientation {spec.orientation}, its connections put it at "
            f"{list(cell)} orientation {o}"
            + (f" ({len(wrong) - 1} more modules)" if len(wrong) > 1 else "")
            + "; correct the fleet file's cells (or use connections: lattice)")


def plan_to_target(config: Configuration, target: TargetShape, **kwargs: Any) -> SearchResult:
    """Search from `config` to `target` (keyword arguments as `Search`)."""
    return Search(config, target, **kwargs).run()


def reachable(config: Configuration, parents: Parents | None = None, *,
              generator: MoveGenerator | None = None, max_states: int = 1_000_000,
              deadline_s: float = 600.0) -> tuple[int, dict[int, int], bool]:
    """Size of the reachable set: (states, states per depth, complete) by plain BFS over moves."""
    gen = generator or MoveGenerator()
    start_parents: Parents = dict(parents) if parents else tree_parents(Planner().initialize_ktree(config))
    seen = {state_key(config, start_parents)}
    frontier: list[tuple[Configuration, Parents]] = [(config, start_parents)]
    per_depth = {0: 1}
    t0 = time.monotonic()
    depth = 0
    while frontier:
        depth += 1
        nxt: list[tuple[Configuration, Parents]] = []
        for c, p in frontier:
            if len(seen) >= max_states or time.monotonic() - t0 > deadline_s:
                return len(seen), per_depth, False
            for _, step in gen.moves(c, p):
                k = state_key(step.after, step.parents)
                if k not in seen:
                    seen.add(k)
                    nxt.append((step.after, step.parents))
        if nxt:
            per_depth[depth] = len(nxt)
        frontier = nxt
    return len(seen), per_depth, True
