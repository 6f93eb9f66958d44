"""The move generator of the target-shape search: every morphpivoting step the dry run accepts.

A move is one Con_DisconPair. It is legal only if `Planner.morphpivoting` (the dry run of
Algorithm 1) accepts it; nothing here replaces that proof. What this module adds is the
order of the work, so that the expensive parts (morph IK, sampled collision checks) run only
for candidates that could pass:

1. **Lattice-level necessary conditions** (no IK), each sound — a candidate they reject
   would be rejected by the dry run too:
   - *rotation*: the connect's two edges must end antiparallel. Along the tree path between
     the two modules (the only modules whose θ changes their relative pose), a module whose
     two path edges are opposite (P0/P2, P1/P3) keeps their directions parallel at any θ; a
     module whose two path edges are adjacent turns one against the other by exactly the
     change of θ (the interior angle at their shared vertex is θ or π − θ), at most
     ±45° within [45°, 135°] from the lattice's 90°. So the quarter turns the pair is away
     from antiparallel, times 90°, must be ≤ 45° × (number of such "bending" modules).
   - *reach*: the two edge midpoints are joined by the chain of path modules, each
     contributing the distance between the midpoints of its two path edges: 2a for opposite
     edges, 2a·sin(φ/2) ≤ 2a·sin(67.5°) for adjacent ones (φ the interior angle between
     them, within [45°, 135°]). Their sum bounds the distance the morph can close.
   - *release*: after the morph back every θ is restored, so two modules whose relative
     pose is fixed by a path that avoids the new connection end exactly where they started.
     The released edges then still coincide and re-latch (the dry run's SEPARATION_FAILED),
     unless the released connection is a **bridge** of the start's connection graph whose
     removal separates the two modules of the new connection (then the connect is the only
     path and the far side pivots). So the disconnect candidates are the bridges on the tree
     path between the connect's modules — which also keeps the structure connected.
   - *landing*: after the morph back every θ is 90° again, the root's side of the released
     bridge has not moved and the far side hangs from the new connection, face to face: its
     cells are the old ones turned and shifted so that the connect's edge lands on its mate's
     side (`predict`). A far side landing on an occupied cell would end the morph back inside
     another module (the dry run's COLLISION), so such a candidate is dropped. The prediction
     also gives the greedy search the cells a move leads to before it is proven.
2. **A cache of the morph IK keyed by the local neighbourhood**: the IK's answer depends only
   on the modules whose θ it may change (the tree path and the latched loops through it),
   their cells, orientations and θ, and the edges it must close. The key is that set
   translated to the first module's cell, so the same local morph elsewhere in the lattice,
   in another state or with another disconnect, is solved once. The cached solution is then
   checked for overlaps against the *whole* structure, exactly as `ik.solve_morph` does
   (that part is global and never cached), and the rest of `morphpivoting` runs unchanged.

`MoveGenerator.verify` re-runs a finished sequence through the plain `Planner.plan` (no
cache): a plan is returned only with that proof.
"""
from __future__ import annotations

import math
from collections.abc import Callable, Iterator, Mapping
from dataclasses import dataclass, field
from typing import NamedTuple

import numpy as np
from rhomorph_kinematics.collision import overlapping_pairs
from rhomorph_kinematics.configuration import Configuration, Connection
from rhomorph_kinematics.constants import THETA_LATTICE, THETA_MAX, THETA_MIN
from rhomorph_kinematics.tree import KinematicTree

from rhomorph_kinematics import errors as kerr
from rhomorph_kinematics import ik, lattice

from .closure import Signature, can_close_memo
from .algorithm import LATTICE_THETA, Pair, Planner, PlannerSettings, StepPlan, describe
from .errors import ErrorCode, PlanningError

_BEND_MAX = max(THETA_MAX - THETA_LATTICE, THETA_LATTICE - THETA_MIN)  # 45°: per adjacent-edge module
_ADJ_REACH = math.sin(max(THETA_MAX, math.pi - THETA_MIN) / 2.0)       # sin 67.5° (in units of 2a)
_EPS = 1e-9

Parents = Mapping[int, Connection | None]
Cell = tuple[int, int]
IkKey = tuple[object, ...]


class _IkRefusal(NamedTuple):
    """The morph IK refused a local neighbourhood: the dry run's code and message."""

    code: ErrorCode
    text: str


# the morph IK's answer for a local neighbourhood: ((cell relative to the connect's first
# module, θ [rad]) of every module it moves, ...), or its refusal
IkAnswer = tuple[tuple[Cell, float], ...] | _IkRefusal


@dataclass
class MoveStats:
    """Counters of the work done (for benchmarks, feedback and the README's figures)."""

    states_expanded: int = 0
    edge_pairs: int = 0          # free edge pairs looked at
    after_lattice_filter: int = 0  # connect candidates that passed rotation + reach
    closure_rejected: int = 0    # of those, proven unable to close in the θ box (closure.py)
    closure_proofs: int = 0      # closure proofs run (distinct chain signatures)
    closure_cached: int = 0      # closure answers taken from the memo
    candidates: int = 0          # (connect, disconnect) pairs given to the dry run
    ik_solved: int = 0           # IK runs (cache misses)
    ik_cached: int = 0           # IK answers taken from the cache
    accepted: int = 0            # moves the dry run accepted
    proofs_refused: int = 0      # lazy search: moves of a candidate plan the dry run refused
    predicted: int = 0           # lazy search: successor states predicted without a dry run

    def as_dict(self) -> dict[str, int]:
        """The counters as a plain dict."""
        return dict(self.__dict__)


def lattice_state(config: Configuration) -> bool:
    """True if every module is a square on a lattice cell (θ = 90°, cells known)."""
    return all(s.cell is not None and abs(s.theta - LATTICE_THETA) < 1e-6
               for s in config.modules.values())


def lattice_cells(config: Configuration) -> dict[int, Cell]:
    """id -> cell of a lattice state (raises ValueError if a module has none)."""
    out = {}
    for m, s in config.modules.items():
        if s.cell is None:
            raise ValueError(f"M{m} is not on a lattice cell")
        out[m] = s.cell
    return out


def _side_mid(cell: tuple[int, int], side: int) -> tuple[float, float]:
    """Midpoint of a cell side in units of the edge length 2a."""
    dx, dy = ((0.0, -0.5), (0.5, 0.0), (0.0, 0.5), (-0.5, 0.0))[side]
    return cell[0] + 0.5 + dx, cell[1] + 0.5 + dy


class _CachingPlanner(Planner):
    """The dry run with its morph IK behind a cache keyed by the local neighbourhood."""

    def __init__(self, settings: PlannerSettings | None, stats: MoveStats, max_entries: int) -> None:
        super().__init__(settings)
        self.stats = stats
        self.max_entries = max_entries
        self._ik: dict[IkKey, IkAnswer] = {}

    def _solve_morph(self, index: int, config: Configuration, tree: KinematicTree,
                     connect: Connection) -> dict[int, float]:
        if not lattice_state(config):
            self.stats.ik_solved += 1
            return super()._solve_morph(index, config, tree, connect)
        variables, constraints = _ik_scope(tree, connect)
        key, cells = _local_key(config, tree, variables, constraints, connect)
        base = cells[connect.module_a]
        hit = self._ik.get(key)
        if hit is None:
            self.stats.ik_solved += 1
            value: IkAnswer
            try:
                sol = ik.solve_morph(config, connect, thetas=config.thetas(), tree=tree,
                                     allow_overlap=True)
                value = tuple(sorted(
                    ((cells[m][0] - base[0], cells[m][1] - base[1]), float(sol.thetas[m]))
                    for m in sol.moved))
            except kerr.UnreachableError as err:
                code = {ik.RANGE_LIMITS: ErrorCode.THETA_OUT_OF_RANGE, ik.OVERLAP: ErrorCode.COLLISION
                        }.get(getattr(err, "reason", ""), ErrorCode.UNREACHABLE)
                value = _IkRefusal(code, str(err))
            except kerr.ThetaOutOfRangeError as err:
                value = _IkRefusal(ErrorCode.THETA_OUT_OF_RANGE, str(err))
            if len(self._ik) < self.max_entries:
                self._ik[key] = value
            hit = value
        else:
            self.stats.ik_cached += 1
        if isinstance(hit, _IkRefusal):
            raise PlanningError(f"step {index + 1}: morph IK cannot bring {describe(connect)} "
                                f"together: {hit.text} (same local morph as before)", index, hit.code)
        by_cell = {(c[0] - base[0], c[1] - base[1]): m for m, c in cells.items()}
        targets = {by_cell[rel]: th for rel, th in hit}
        self._check_overlap(index, config, tree, connect, targets)
        return targets

    @staticmethod
    def _check_overlap(index: int, config: Configuration, tree: KinematicTree,
                       connect: Connection, targets: Mapping[int, float]) -> None:
        """ik.solve_morph's overlap refusal, on the whole structure (never cached)."""
        current = config.thetas()
        result = dict(current)
        result.update(targets)
        p_new = tree.forward(result)
        hits = overlapping_pairs(p_new, 0.5)
        if not hits:
            return
        p_now = tree.forward(current)
        for a, b, depth in hits:
            rel_now = np.linalg.inv(p_now.frame(a)) @ p_now.frame(b)
            rel_new = np.linalg.inv(p_new.frame(a)) @ p_new.frame(b)
            if not np.allclose(rel_now, rel_new, atol=1e-6):
                raise PlanningError(
                    f"step {index + 1}: morph IK cannot bring {describe(connect)} together: "
                    f"{connect}: {ik.OVERLAP}: the closest closure puts modules {a} and {b} "
                    f"{depth:.1f} mm into each other", index, ErrorCode.COLLISION)


def _ik_scope(tree: KinematicTree, connect: Connection) -> tuple[set[int], list[Connection]]:
    """The modules the morph IK may move and the loops it keeps closed (as ik.solve_morph)."""
    variables = set(tree.path(connect.module_a, connect.module_b))
    constraints = [connect]
    pending = list(tree.cut_connections)
    changed = True
    while changed:
        changed = False
        for c in list(pending):
            infl = set(tree.path(c.module_a, c.module_b))
            if infl & variables:
                variables |= infl
                constraints.append(c)
                pending.remove(c)
                changed = True
    return variables, constraints


def _local_key(config: Configuration, tree: KinematicTree, variables: set[int],
               constraints: list[Connection], connect: Connection,
               ) -> tuple[IkKey, dict[int, Cell]]:
    """Translation-normalised description of everything the morph IK depends on."""
    cells = lattice_cells(config)
    base = cells[connect.module_a]

    def rel(m: int) -> Cell:
        c = cells[m]
        return c[0] - base[0], c[1] - base[1]

    def end(m: int, e: int) -> tuple[tuple[int, int], int]:
        return rel(m), lattice.side_of(e, config.modules[m].orientation)

    mods = tuple(sorted((rel(m), config.modules[m].orientation, round(config.modules[m].theta, 9))
                        for m in variables))
    links = tuple(sorted(tuple(sorted((end(c.module_a, c.edge_a), end(c.module_b, c.edge_b))))
                         for m in variables if (c := tree.parent.get(m)) is not None
                         and c.other(m) in variables))
    loops = tuple(sorted(tuple(sorted((end(c.module_a, c.edge_a), end(c.module_b, c.edge_b))))
                         for c in constraints[1:]))
    con = (end(connect.module_a, connect.edge_a), end(connect.module_b, connect.edge_b))
    return (mods, links, loops, con), cells


def chain_signature(tree: KinematicTree, path: list[int], ea: int, eb: int) -> Signature:
    """(entry, exit) physical edges of every module of the tree path from the connect's first
    module (entered through ea) to its second (left through eb): closure.Signature."""
    ins, outs = [ea], []
    for u, v in zip(path, path[1:]):
        link = tree.parent[v] if tree.parent_id.get(v) == u else tree.parent[u]
        assert link is not None
        outs.append(link.edge_of(u))
        ins.append(link.edge_of(v))
    outs.append(eb)
    return tuple(zip(ins, outs))


def _subtree(tree: KinematicTree, top: int) -> set[int]:
    """`top` and every module below it in the tree."""
    out, stack = set(), [top]
    while stack:
        m = stack.pop()
        out.add(m)
        stack.extend(tree.children.get(m, ()))
    return out


_STEP = ((0, -1), (1, 0), (0, 1), (-1, 0))


def _landed_cells(cells: Mapping[int, Cell], landed: Mapping[int, tuple[Cell, int]]) -> dict[int, Cell]:
    """The cells `cells` with the far side moved to where `_land` puts it."""
    out = dict(cells)
    for m, (cell, _) in landed.items():
        out[m] = cell
    return out


def _land(config: Configuration, far: set[int], a: int, ea: int, b: int, eb: int,
          ) -> dict[int, tuple[tuple[int, int], int]]:
    """Cells and orientations of the far side `far` once the connect (a, ea)–(b, eb) is made
    face to face at θ = 90° (the near side stays): a quarter turn + shift of the far side."""
    if a in far:
        a, ea, b, eb = b, eb, a, ea
    sa = lattice.side_of(ea, config.modules[a].orientation)
    sb = lattice.side_of(eb, config.modules[b].orientation)
    r = (sa + 2 - sb) % 4
    ca, cb = config.modules[a].cell, config.modules[b].cell
    assert ca is not None and cb is not None
    nb = (ca[0] + _STEP[sa][0], ca[1] + _STEP[sa][1])
    out = {}
    for m in far:
        spec = config.modules[m]
        assert spec.cell is not None
        dx, dy = spec.cell[0] - cb[0], spec.cell[1] - cb[1]
        for _ in range(r):
            dx, dy = -dy, dx
        out[m] = ((nb[0] + dx, nb[1] + dy), (spec.orientation + r) % 4)
    return out


def _pair(connect: Connection, disconnect: Connection) -> Pair:
    """Pair(connect, disconnect) without the frozen dataclass's per-field __setattr__ calls:
    the same fields, in the same order (the generator makes one per candidate)."""
    p = object.__new__(Pair)
    p.__dict__.update(connect=connect, disconnect=disconnect)
    return p


def _land_fast(config: Configuration, far: set[int], a: int, ea: int, b: int, eb: int,
               sides: Mapping[tuple[int, int], int]) -> dict[int, tuple[tuple[int, int], int]]:
    """`_land` with the free edges' cell sides looked up (`sides`: (module, edge) -> side) and
    the quarter turns done in one step: the same integers, in the same order."""
    if a in far:
        a, ea, b, eb = b, eb, a, ea
    sa, sb = sides[(a, ea)], sides[(b, eb)]
    r = (sa + 2 - sb) % 4
    mods = config.modules
    ca, cb = mods[a].cell, mods[b].cell
    assert ca is not None and cb is not None
    step = _STEP[sa]
    nx_, ny_ = ca[0] + step[0], ca[1] + step[1]
    bx, by = cb
    out = {}
    for m in far:
        spec = mods[m]
        cell = spec.cell
        assert cell is not None
        dx, dy = cell[0] - bx, cell[1] - by
        if r == 1:
            dx, dy = -dy, dx
        elif r == 2:
            dx, dy = -dx, -dy
        elif r == 3:
            dx, dy = dy, -dx
        out[m] = ((nx_ + dx, ny_ + dy), (spec.orientation + r) % 4)
    return out


@dataclass
class MoveGenerator:
    """Legal moves of a configuration, each proven by the dry run (see the module docstring)."""

    settings: PlannerSettings | None = None
    max_cache_entries: int = 200_000
    # None: complete (every free edge pair). A number: only pairs whose edge midpoints are at
    # most this far apart on the lattice [units of 2a] — the local moves a scalable search uses
    # on large fleets (incomplete: a long chain can close a wider gap).
    max_gap: float | None = None
    stats: MoveStats = field(default_factory=MoveStats)
    # the chain-closure proof before the IK (closure.can_close); off only to test it against
    # the generator without it
    closure_filter: bool = True

    def __post_init__(self) -> None:
        self._cells: tuple[Configuration, dict[int, Cell]] | None = None
        self.planner = _CachingPlanner(self.settings, self.stats, self.max_cache_entries)
        self._tol_mm = self.planner.settings.contact_tol_mm
        self._tol_deg = self.planner.settings.contact_tol_deg

    def _can_close(self, signature: Signature) -> bool:
        """closure.can_close with the dry run's contact tolerances (memoised: closure.MEMO)."""
        answer, hit = can_close_memo(signature, self._tol_mm, self._tol_deg)
        if hit:
            self.stats.closure_cached += 1
        else:
            self.stats.closure_proofs += 1
        return answer

    # ------------------------------------------------------------------ candidates
    def candidates(self, config: Configuration, tree: KinematicTree,
                   landing: Callable[[dict[int, Cell]], bool] | None = None,
                   defer_closure: bool = False) -> list[Pair]:
        """(connect, disconnect) pairs that pass the lattice-level necessary conditions.

        On a configuration that is not on the lattice (θ ≠ 90° somewhere) only the graph
        conditions apply (every free edge pair × every bridge between them). `landing`, when
        given, keeps only the pairs whose predicted cells it accepts (the goal test of the
        search's last layer), before the dearer closure proof. `defer_closure` leaves the
        closure proof out and records each pair's chain signature instead (`signature`), for a
        caller that runs `closes` only on the pairs it is about to use."""
        self._predictions: dict[Pair, dict[int, tuple[tuple[int, int], int]]] = {}
        self._signatures: dict[Pair, Signature] = {}
        cells = lattice_cells(config) if lattice_state(config) else None
        self._cells = (config, cells) if cells is not None else None  # for predicted_cells
        out: list[Pair] = []
        for pair, sig, landed in self.iter_candidates(config, tree, landing, defer_closure, cells):
            if landed is not None:
                self._predictions[pair] = landed
            if defer_closure:
                self._signatures[pair] = sig
            out.append(pair)
        return out

    def iter_candidates(self, config: Configuration, tree: KinematicTree,
                        landing: Callable[[dict[int, Cell]], bool] | None = None,
                        defer_closure: bool = False, cells: dict[int, Cell] | None = None,
                        ) -> Iterator[tuple[Pair, Signature, dict[int, tuple[Cell, int]] | None]]:
        """`candidates` one at a time, in the same order, as (pair, its chain signature, its
        predicted landing: module -> (cell, orientation) of the far side, None off the
        lattice): a caller that needs only the first few (the lazy search's goal layer) does
        not pay for the rest. Keeps its own state (several may run interleaved); `cells`: the
        configuration's lattice cells if the caller has them."""
        on_lattice = lattice_state(config)
        if on_lattice and cells is None:
            cells = lattice_cells(config)
        latched = {end for c in config.connections for end in c.ends()}
        free = [(m, e) for m in sorted(config.modules) for e in range(4) if (m, e) not in latched]
        # A tree link is a bridge of the connection graph unless a latched loop runs through it:
        # the loops are the cut connections' tree paths (a second connection between the same two
        # modules is one, so a doubled link is never a bridge).
        on_loop: set[frozenset[int]] = set()
        for c in tree.cut_connections:
            loop = tree.path(c.module_a, c.module_b)
            on_loop.update(frozenset(uv) for uv in zip(loop, loop[1:]))
        # per module pair: the tree path, the physical edges its links enter and leave each
        # module by, and its bridges (link, the module below it) in path order
        routes: dict[tuple[int, int], tuple[list[int], list[int], list[int],
                                            list[tuple[Connection, int]], list[bool], int]] = {}
        subtrees: dict[int, set[int]] = {}
        occupied = {s.cell: m for m, s in config.modules.items()} if on_lattice else {}
        # per free edge, once (not per edge pair): its cell side and that side's midpoint, the
        # numbers `_could_meet` and `_land` compute from the module's cell and orientation
        sides: dict[tuple[int, int], int] = {}
        mids: dict[tuple[int, int], tuple[float, float]] = {}
        if on_lattice:
            for m, e in free:
                spec = config.modules[m]
                assert spec.cell is not None
                side = sides[(m, e)] = (e + spec.orientation) % 4  # lattice.side_of
                mids[(m, e)] = _side_mid(spec.cell, side)
        half_pi = math.pi / 2.0
        for (a, ea), (b, eb) in self._edge_pairs(config, free, on_lattice):
            self.stats.edge_pairs += 1
            route = routes.get((a, b))
            if route is None:
                path = tree.path(a, b)
                ins, outs, bridges = [], [], []
                for u, v in zip(path, path[1:]):
                    down = tree.parent_id.get(v) == u
                    link = tree.parent[v] if down else tree.parent[u]
                    assert link is not None
                    outs.append(link.edge_of(u))
                    ins.append(link.edge_of(v))
                    if frozenset((u, v)) not in on_loop:
                        bridges.append((link, v if down else u))
                # the chain signature's middle (entry, exit) pairs, ins[i - 1] and outs[i], do not
                # depend on the end edges: whether each is a bending (adjacent-edge) module
                bend = [(ins[i - 1] - outs[i]) % 2 == 1 for i in range(1, len(outs))]
                route = routes[(a, b)] = (path, ins, outs, bridges, bend, sum(bend))
            path, ins, outs, bridges, bend, mid_bends = route
            if on_lattice:
                # _could_meet(config, sig, a, ea, b, eb), the same operations on the same numbers
                # (the bends counted, then the reach summed module by module in path order), the
                # signature made only for the pairs it keeps
                side_a, side_b = sides[(a, ea)], sides[(b, eb)]
                quarter = (side_a - side_b - 2) % 4
                turn = min(quarter, 4 - quarter) * half_pi
                first, last = (ea - outs[0]) % 2 == 1, (ins[-1] - eb) % 2 == 1
                if turn > (first + mid_bends + last) * _BEND_MAX + _EPS:
                    continue
                reach = 0.0
                reach += _ADJ_REACH if first else 1.0
                for odd in bend:
                    reach += _ADJ_REACH if odd else 1.0
                reach += _ADJ_REACH if last else 1.0
                ma, mb = mids[(a, ea)], mids[(b, eb)]
                if not math.hypot(ma[0] - mb[0], ma[1] - mb[1]) <= reach + _EPS:
                    continue
            sig: Signature = tuple(zip([ea, *ins], [*outs, eb]))  # chain_signature(tree, path, ea, eb)
            self.stats.after_lattice_filter += 1
            # a < b and both ends free edges of this checked configuration (`free` is sorted)
            connect = Connection.trusted(a, ea, b, eb)
            mine: list[tuple[Pair, dict[int, tuple[Cell, int]] | None]] = []
            for link, child in bridges:
                pair = _pair(connect, link)
                landed = None
                if on_lattice:
                    assert cells is not None
                    far = subtrees.get(child)
                    if far is None:
                        far = subtrees[child] = _subtree(tree, child)
                    landed = _land_fast(config, far, a, ea, b, eb, sides)
                    if any(occupied.get(cell) not in (None, *far) for cell, _ in landed.values()):
                        continue
                    if landing is not None and not landing(_landed_cells(cells, landed)):
                        continue
                mine.append((pair, landed))
            # the closure proof last: it is the dearest of the necessary conditions
            if mine and not defer_closure and self.closure_filter and not self._can_close(sig):
                self.stats.closure_rejected += 1
                continue
            for pair, landed in mine:
                yield pair, sig, landed

    def signature(self, pair: Pair) -> Signature:
        """The chain signature of a pair of the last `candidates(..., defer_closure=True)`."""
        return self._signatures[pair]

    def closes(self, signature: Signature) -> bool:
        """The closure proof (`candidates` runs it itself unless deferred): False only if the
        chain provably cannot close the connect (closure.py); True when the filter is off."""
        if not self.closure_filter:
            return True
        if self._can_close(signature):
            return True
        self.stats.closure_rejected += 1
        return False

    def predicted_cells(self, config: Configuration, pair: Pair) -> dict[int, tuple[int, int]]:
        """Cells after `pair` as `predict` lands it (for a pair of the last `candidates`)."""
        known = self._cells
        return _landed_cells(known[1] if known is not None and known[0] is config
                             else lattice_cells(config), self._predictions[pair])

    def _edge_pairs(self, config: Configuration, free: list[tuple[int, int]],
                    on_lattice: bool) -> Iterator[tuple[tuple[int, int], tuple[int, int]]]:
        """Free edge pairs of different modules (within max_gap when set, on the lattice)."""
        if self.max_gap is None or not on_lattice:
            for i, (a, ea) in enumerate(free):
                for b, eb in free[i + 1:]:
                    if a != b:
                        yield (a, ea), (b, eb)
            return
        mids = {}
        grid: dict[tuple[int, int], list[int]] = {}
        cells = lattice_cells(config)
        for n, (m, e) in enumerate(free):
            mid = _side_mid(cells[m], lattice.side_of(e, config.modules[m].orientation))
            mids[n] = mid
            grid.setdefault((math.floor(mid[0]), math.floor(mid[1])), []).append(n)
        reach = int(math.ceil(self.max_gap))
        for n, (a, ea) in enumerate(free):
            mx, my = mids[n]
            gx, gy = math.floor(mx), math.floor(my)
            for dx in range(-reach, reach + 1):
                for dy in range(-reach, reach + 1):
                    for k in grid.get((gx + dx, gy + dy), ()):
                        b, eb = free[k]
                        if k <= n or a == b:
                            continue
                        if math.hypot(mids[k][0] - mx, mids[k][1] - my) <= self.max_gap + _EPS:
                            yield (a, ea), (b, eb)

    @staticmethod
    def _could_meet(config: Configuration, edges: Signature, a: int, ea: int, b: int, eb: int) -> bool:
        """Rotation and reach conditions (module docstring) for edges (a, ea) and (b, eb), whose
        tree path enters and leaves its modules by `edges` (chain_signature)."""
        spec_a, spec_b = config.modules[a], config.modules[b]
        side_a = lattice.side_of(ea, spec_a.orientation)
        side_b = lattice.side_of(eb, spec_b.orientation)
        quarter = (side_a - side_b - 2) % 4
        turn = min(quarter, 4 - quarter) * (math.pi / 2.0)
        bends, reach = 0, 0.0
        for e1, e2 in edges:
            if (e1 - e2) % 2 == 1:
                bends += 1
                reach += _ADJ_REACH
            else:
                reach += 1.0
        if turn > bends * _BEND_MAX + _EPS:
            return False
        assert spec_a.cell is not None and spec_b.cell is not None  # a lattice state
        ma = _side_mid(spec_a.cell, side_a)
        mb = _side_mid(spec_b.cell, side_b)
        return math.hypot(ma[0] - mb[0], ma[1] - mb[1]) <= reach + _EPS

    # ------------------------------------------------------------------ moves
    def moves(self, config: Configuration, parents: Parents,
              should_stop: Callable[[], None] | None = None) -> Iterator[tuple[Pair, StepPlan]]:
        """Yield every (pair, step) the dry run accepts from (config, parents).

        should_stop is called before each dry run (it raises to end the search: deadline, cancel)."""
        tree = self.planner._build(config, parents)
        self.stats.states_expanded += 1
        for pair in self.candidates(config, tree):
            if should_stop is not None:
                should_stop()
            self.stats.candidates += 1
            try:
                step = self.planner.morphpivoting(0, config, parents, pair)
            except PlanningError:
                continue
            self.stats.accepted += 1
            yield pair, step

    def verify(self, config: Configuration, pairs: list[Pair],
               parents: Parents | None = None) -> object:
        """The plain dry run (`Planner.plan`, no cache) of a finished sequence: its Plan."""
        return Planner(self.settings).plan(config, pairs, parents)
