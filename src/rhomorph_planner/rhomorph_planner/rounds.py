"""Parallel rounds of morphpivoting steps: the scheduler and the proof of a round (pure).

A goal's ordered pair list is first proven step by step (`Planner.plan`, the sequential
dry run). `schedule` then groups the steps into rounds: a step joins the earliest round
after every earlier step it conflicts with, so two steps in one round never conflict and a
step that depends on an earlier one (shares a moving module, an edge it connects or
releases, or swept area) always runs after it. Steps that conflict with nothing between
them may run before a step that was listed earlier: they commute with it.

`plan_rounds` proves every round as one combined motion from the configuration it really
starts from (`prove_round`): all morphs together, the connects, the releases, the morphs
back; and it checks that the round ends exactly where its steps run in order end. A round
that fails is split in two and each half proven again, down to single steps (Algorithm 1's
own proof); if a single step fails where it was moved to, or the rounds do not end where the
sequential plan ends, the whole goal falls back to the sequential plan. Nothing runs that
was not proven. Lengths in mm, angles in rad.
"""
from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field

import numpy as np
import numpy.typing as npt

from rhomorph_kinematics import collision, contacts, mechanics
from rhomorph_kinematics import errors as kerr
from rhomorph_kinematics.configuration import Configuration, Connection
from rhomorph_kinematics.tree import KinematicTree

from .algorithm import Pair, Plan, Planner, StepPlan, describe, tree_parents
from .errors import PlanningError

Edge = tuple[int, int]  # (module, physical edge)


# ------------------------------------------------------------------------------- footprints
@dataclass(frozen=True)
class Footprint:
    """What a step touches: modules whose θ or pose changes, the ends of its connect and
    disconnect, the edges it connects, releases or auto-latches, and the outlines [mm, base
    frame] its moving modules sweep (samples of the morph and morph-back paths)."""

    index: int
    moving: frozenset[int]
    ends: frozenset[int]
    edges: frozenset[Edge]
    outlines: npt.NDArray[np.float64] = field(repr=False, compare=False)  # (K, 4, 2)

    @property
    def box(self) -> tuple[float, float, float, float]:
        """Axis-aligned bounds of the swept outlines (xmin, ymin, xmax, ymax) [mm]."""
        if not len(self.outlines):
            return (math.inf, math.inf, -math.inf, -math.inf)
        lo = self.outlines.reshape(-1, 2).min(axis=0)
        hi = self.outlines.reshape(-1, 2).max(axis=0)
        return (float(lo[0]), float(lo[1]), float(hi[0]), float(hi[1]))


def _sweep(tree: KinematicTree, start: Mapping[int, float], goal: Mapping[int, float],
           samples: int) -> tuple[set[int], list[npt.NDArray[np.float64]]]:
    """Modules whose pose changes along the cable path start -> goal and their outlines."""
    ids = tree.order
    a = np.array([start[m] for m in ids])
    b = np.array([goal[m] for m in ids])
    f = np.arange(samples + 1, dtype=float)[:, None] / samples
    verts, _ = tree.outlines_batch(mechanics.cable_path(a, b, f))  # (S, N, 4, 2)
    moved = np.abs(verts - verts[0]).max(axis=(0, 2, 3)) > 1e-6
    idx = np.nonzero(moved)[0]
    return {ids[i] for i in idx}, [verts[:, i] for i in idx]


def step_footprint(planner: Planner, step: StepPlan, samples: int | None = None) -> Footprint:
    """The footprint of a proven step (on the configurations of its own dry run)."""
    n = samples or planner.settings.collision_samples
    pair = step.pair
    start = step.before.thetas()
    goal = dict(start)
    goal.update(step.morph_targets)
    back = dict(goal)
    back.update(step.back_targets)
    tree = planner._build(step.before, None)
    moved1, out1 = _sweep(tree, start, goal, n)
    tree_r = planner._build(step.released, step.parents)
    moved2, out2 = _sweep(tree_r, goal, back, n)
    moving = moved1 | moved2 | set(step.morph_targets)
    edges: set[Edge] = set()
    for c in (pair.connect, pair.disconnect, *step.auto_latched):
        edges.update(c.ends())
    ends = {pair.connect.module_a, pair.connect.module_b, pair.disconnect.module_a,
            pair.disconnect.module_b}
    outlines = np.concatenate([o.reshape(-1, 4, 2) for o in out1 + out2]) if out1 or out2 \
        else np.zeros((0, 4, 2))
    return Footprint(step.index, frozenset(moving), frozenset(ends), frozenset(edges), outlines)


def swept_overlap(a: Footprint, b: Footprint, clearance_mm: float) -> bool:
    """True if some outline a sweeps comes within `clearance_mm` of one b sweeps (separating
    axes: a gap below the clearance along every axis counts as a meeting)."""
    if not len(a.outlines) or not len(b.outlines):
        return False
    ax0, ay0, ax1, ay1 = a.box
    bx0, by0, bx1, by1 = b.box
    if ax0 > bx1 + clearance_mm or bx0 > ax1 + clearance_mm or \
            ay0 > by1 + clearance_mm or by0 > ay1 + clearance_mm:
        return False
    pa = _near(a.outlines, b.box, clearance_mm)
    pb = _near(b.outlines, a.box, clearance_mm)
    if not len(pa) or not len(pb):
        return False
    gi, gj = np.meshgrid(np.arange(len(pa)), np.arange(len(pb)), indexing="ij")
    ii, jj = gi.ravel(), gj.ravel()
    for lo in range(0, len(ii), 20000):
        sl = slice(lo, lo + 20000)
        if (collision.penetrations_mm(pa[ii[sl]], pb[jj[sl]]) > -clearance_mm).any():
            return True
    return False


def _near(outlines: npt.NDArray[np.float64], box: tuple[float, float, float, float],
          margin: float) -> npt.NDArray[np.float64]:
    """The outlines whose bounds come within `margin` of `box`."""
    lo = outlines.min(axis=1)
    hi = outlines.max(axis=1)
    keep = (lo[:, 0] <= box[2] + margin) & (hi[:, 0] >= box[0] - margin) & \
        (lo[:, 1] <= box[3] + margin) & (hi[:, 1] >= box[1] - margin)
    near: npt.NDArray[np.float64] = outlines[keep]
    return near


def conflict(a: Footprint, b: Footprint, clearance_mm: float) -> str | None:
    """Why two steps may not run together (None: they may): a shared moving module, a module
    one moves that the other connects or releases, a shared edge, or swept areas closer than
    `clearance_mm`."""
    shared = a.moving & (b.moving | b.ends) | b.moving & a.ends
    if shared:
        return "module " + ", ".join(f"M{m}" for m in sorted(shared))
    edges = a.edges & b.edges
    if edges:
        return "edge " + ", ".join(f"M{m} P{e}" for m, e in sorted(edges))
    if swept_overlap(a, b, clearance_mm):
        return "swept area"
    return None


def schedule(footprints: Sequence[Footprint], clearance_mm: float) -> list[list[int]]:
    """Rounds of step indices: each step in the first round after every earlier step it
    conflicts with (list order = the order the steps were given)."""
    level: list[int] = []
    for j, fp in enumerate(footprints):
        r = 0
        for i in range(j):
            if level[i] >= r and conflict(footprints[i], fp, clearance_mm) is not None:
                r = level[i] + 1
        level.append(r)
    rounds: list[list[int]] = [[] for _ in range(max(level, default=-1) + 1)]
    for fp, r in zip(footprints, level):
        rounds[r].append(fp.index)
    return rounds


# ------------------------------------------------------------------------------- round plans
@dataclass(frozen=True)
class GroupPlan:
    """One step inside a round: its pair, the modules it morphs and where, its release."""

    index: int                          # the step's index in the goal's pair list
    pair: Pair
    morph_targets: Mapping[int, float]  # θ [rad] at the end of the round's morph
    back_targets: Mapping[int, float]   # θ [rad] restored by the morph back
    releasing_module: int
    releasing_edge: int


@dataclass(frozen=True)
class RoundPlan:
    """A round proven as one combined motion."""

    index: int
    groups: tuple[GroupPlan, ...]
    before: Configuration
    connected: Configuration      # every connect of the round latched (θ = morph targets)
    released: Configuration       # every disconnect released
    auto_latched: tuple[Connection, ...]
    after: Configuration
    parents: Mapping[int, Connection | None]
    steps: tuple[StepPlan, ...]   # the round's steps run in order from `before` (the proof of
                                  # "same result"; a one-step round is executed as this step)

    @property
    def step_indices(self) -> tuple[int, ...]:
        """The goal's step indices in this round."""
        return tuple(g.index for g in self.groups)

    @property
    def morph_targets(self) -> dict[int, float]:
        """θ targets of every module the round morphs."""
        return {m: t for g in self.groups for m, t in g.morph_targets.items()}

    @property
    def back_targets(self) -> dict[int, float]:
        """θ restored by every group's morph back."""
        return {m: t for g in self.groups for m, t in g.back_targets.items()}


@dataclass(frozen=True)
class RoundsPlan:
    """A goal proven as rounds; `sequential` is its step-by-step proof."""

    initial: Configuration
    rounds: tuple[RoundPlan, ...]
    initial_parents: Mapping[int, Connection | None]
    sequential: Plan
    fallbacks: tuple[str, ...] = ()   # why rounds were split (for logs)

    @property
    def steps_total(self) -> int:
        """Steps of the goal."""
        return len(self.sequential.steps)

    @property
    def final(self) -> Configuration:
        """The configuration after the last round."""
        return self.rounds[-1].after if self.rounds else self.initial

    @property
    def final_parents(self) -> Mapping[int, Connection | None]:
        """Tree parents after the last round."""
        return self.rounds[-1].parents if self.rounds else self.initial_parents


class RoundFailure(Exception):
    """A round cannot be proven as one motion (the caller splits it)."""


def _from_step(index: int, step: StepPlan) -> RoundPlan:
    """A one-step round: Algorithm 1's own step."""
    g = GroupPlan(step.index, step.pair, dict(step.morph_targets), dict(step.back_targets),
                  step.releasing_module, step.releasing_edge)
    return RoundPlan(index, (g,), step.before, step.connected, step.released, step.auto_latched,
                     step.after, dict(step.parents), (step,))


def same_configuration(a: Configuration, b: Configuration, tol_rad: float = 1e-6) -> bool:
    """Same connections, cells, orientations and θ (within tol_rad)."""
    if a.connections != b.connections or set(a.modules) != set(b.modules):
        return False
    for m, sa in a.modules.items():
        sb = b.modules[m]
        if sa.cell != sb.cell or sa.orientation != sb.orientation or abs(sa.theta - sb.theta) > tol_rad:
            return False
    return True


def prove_round(planner: Planner, index: int, config: Configuration,
                parents: Mapping[int, Connection | None], items: Sequence[tuple[int, Pair]],
                clearance_mm: float | None = None,
                in_order: Sequence[StepPlan] | None = None) -> RoundPlan:
    """Prove the steps `items` ((goal index, pair)) as one round from `config`; raise
    RoundFailure naming the reason (a step that fails even alone raises PlanningError).
    `in_order`: the steps already proven in order from this very configuration and parents
    (the sequential plan's, when the round is its next consecutive steps), not proven again."""
    s = planner.settings
    clear = s.separation_mm if clearance_mm is None else clearance_mm
    # the steps in order from here: what the round must end in, and each step's own proof
    seq: list[StepPlan] = list(in_order or ())
    if len(seq) != len(items):
        seq = []
        cur, cur_parents = config, parents
        for idx, pair in items:
            step = planner.morphpivoting(idx, cur, cur_parents, pair)
            seq.append(step)
            cur, cur_parents = step.after, step.parents
    if len(items) == 1:
        return _from_step(index, seq[0])
    try:
        return _prove_combined(planner, index, config, parents, items, seq, clear)
    except PlanningError as err:
        raise RoundFailure(err.message) from err
    except kerr.KinematicsError as err:
        raise RoundFailure(str(err)) from err


def _prove_combined(planner: Planner, index: int, config: Configuration,
                    parents: Mapping[int, Connection | None], items: Sequence[tuple[int, Pair]],
                    seq: Sequence[StepPlan], clearance_mm: float) -> RoundPlan:
    s = planner.settings
    start = config.thetas()
    tree = planner._build(config, parents)
    # Morph IK of every group on the round's start, as in its own step.
    targets: list[dict[int, float]] = []
    owner: dict[int, int] = {}
    for (idx, pair), step in zip(items, seq):
        planner.identify_edges(idx, config, pair)
        t = planner._solve_morph(idx, config, tree, pair.connect)
        if set(t) != set(step.morph_targets) or any(
                abs(t[m] - step.morph_targets[m]) > 1e-6 for m in t):
            raise RoundFailure(f"step {idx + 1}: its morph from the round's start differs from "
                               "its morph in order")
        for m in t:
            if m in owner:
                raise RoundFailure(f"steps {owner[m] + 1} and {idx + 1} both morph M{m}")
            owner[m] = idx
        targets.append(t)
    goal = dict(start)
    for t in targets:
        goal.update(t)
    planner._check_range(items[0][0], "round morph", goal)
    # Every latched loop closes through the modules of one group at most: then each loop
    # moves with its own group only, whatever the groups' relative timing.
    for c in tree.cut_connections:
        movers = {owner[m] for m in tree.path(c.module_a, c.module_b) if m in owner}
        if len(movers) > 1:
            raise RoundFailure(f"the latched loop {describe(c)} is moved by steps "
                               + ", ".join(str(g + 1) for g in sorted(movers)))
    # Each group's morph on its own (the others standing at their start): collisions with
    # everything that does not move, every loop closed, no unplanned contact.
    sweeps: list[list[npt.NDArray[np.float64]]] = []
    moving_sets: list[set[int]] = []
    for (idx, pair), t in zip(items, targets):
        g_goal = dict(start)
        g_goal.update(t)
        planner._check_path(idx, "round morph", config, tree, start, g_goal, allowed=pair.connect)
        moved, out = _sweep(tree, start, g_goal, s.collision_samples)
        sweeps.append(out)
        moving_sets.append(moved | set(t))
    # Connect every pair at the combined targets.
    morphed = config.with_thetas(goal)
    connected = morphed
    for idx, pair in items:
        planner._check_aligned(idx, morphed, tree, pair.connect)
        connected = connected.connect(pair.connect)
    allowed = {pair.connect for _, pair in items}
    for c in contacts.find_contacts(morphed, tree.forward(goal), s.contact_tol_mm, s.contact_tol_deg):
        if c not in allowed:
            raise RoundFailure(f"at the end of the round's morph free edges {describe(c)} meet")
    # Release every disconnect: connected at every instant (any subset of the releases leaves
    # a superset of the released graph), and the torque condition for each releasing module.
    released = connected
    for _, pair in items:
        released = released.disconnect(pair.disconnect)
    if not released.is_connected():
        raise RoundFailure("releasing all of the round's disconnects together would split the "
                           "structure")
    tree_c = planner._build(connected, tree_parents(tree))
    new_parents = dict(tree_parents(tree_c))
    releases: list[tuple[int, int]] = []
    for (idx, pair), step in zip(items, seq):
        child = planner.determine_child(tree_c, pair.disconnect)
        # the end that releases as the step in order chose it (the child, or with
        # release_either_end its mate), at its θ in the round
        releasing = step.releasing_module
        try:
            mechanics.check_release(releasing, goal[releasing])
        except kerr.TorqueInsufficientError as err:
            raise RoundFailure(f"step {idx + 1}: release by M{releasing}: {err}") from err
        releases.append((releasing, step.releasing_edge))
        if child is not None:
            _, conn = planner.assign_new_parent(tree_c, released, child, pair.disconnect)
            new_parents[child] = conn
            if conn is None:
                for m in tree_c.order:
                    if child in tree_c.path_to_root(m):
                        new_parents[m] = None
    try:
        tree_r = planner.rebuild(released, new_parents)
    except kerr.KinematicsError:
        tree_r = planner.rebuild(released, {})
    # Morph back: each group restores its start θ (the others at their targets).
    back_thetas = dict(goal)
    for (idx, pair), t, out, moved in zip(items, targets, sweeps, moving_sets):
        g_back = dict(goal)
        g_back.update({m: start[m] for m in t})
        back_thetas.update({m: start[m] for m in t})
        planner._check_path(idx, "round morph back", released, tree_r, goal, g_back,
                            allowed=None, capture=True)
        moved2, out2 = _sweep(tree_r, goal, g_back, s.collision_samples)
        out.extend(out2)
        moved |= moved2
    # The groups' swept areas stay apart: no collision between groups at any timing.
    fps = [Footprint(idx, frozenset(mv), frozenset(), frozenset(),
                     np.concatenate([o.reshape(-1, 4, 2) for o in out]) if out else np.zeros((0, 4, 2)))
           for (idx, _), mv, out in zip(items, moving_sets, sweeps)]
    for i in range(len(fps)):
        for j in range(i + 1, len(fps)):
            if fps[i].moving & fps[j].moving:
                raise RoundFailure(f"steps {fps[i].index + 1} and {fps[j].index + 1} both move "
                                   + ", ".join(f"M{m}" for m in sorted(fps[i].moving & fps[j].moving)))
            if swept_overlap(fps[i], fps[j], clearance_mm):
                raise RoundFailure(f"steps {fps[i].index + 1} and {fps[j].index + 1} sweep "
                                   "through the same area")
    back_config = released.with_thetas(back_thetas)
    for idx, pair in items:
        planner._check_separated(idx, back_config, tree_r, pair.disconnect)
    released_set = {pair.disconnect for _, pair in items}
    auto = tuple(c for c in contacts.find_contacts(
        back_config, tree_r.forward(back_thetas), s.contact_tol_mm, s.contact_tol_deg)
        if c not in released_set)
    for c in auto:
        back_config = back_config.connect(c)
    if auto:
        tree_r = planner.rebuild(back_config, tree_parents(tree_r))
    after = planner._with_cells(back_config, tree_r)
    if not same_configuration(after, seq[-1].after):
        raise RoundFailure("the round would not end where its steps end in order")
    groups = tuple(GroupPlan(idx, pair, dict(t), {m: start[m] for m in t}, rm, re)
                   for (idx, pair), t, (rm, re) in zip(items, targets, releases))
    return RoundPlan(index, groups, config, connected, released, auto, after,
                     tree_parents(tree_r), tuple(seq))


def plan_rounds(planner: Planner, config: Configuration, pairs: Sequence[Pair],
                parents: Mapping[int, Connection | None] | None = None,
                sequential: bool = False, clearance_mm: float | None = None) -> RoundsPlan:
    """Prove a goal (PlanningError as `Planner.plan`) and schedule it in proven rounds
    (`sequential`: one step per round, Algorithm 1 as the paper runs it)."""
    plan = planner.plan(config, pairs, parents)
    single = RoundsPlan(config, tuple(_from_step(i, st) for i, st in enumerate(plan.steps)),
                        plan.initial_parents, plan)
    if sequential or len(plan.steps) < 2:
        return single
    clear = planner.settings.separation_mm if clearance_mm is None else clearance_mm
    fps = [step_footprint(planner, st) for st in plan.steps]
    groups = schedule(fps, clear)
    rounds: list[RoundPlan] = []
    notes: list[str] = []
    cur, cur_parents = config, plan.initial_parents

    def prove(idxs: list[int]) -> bool:
        nonlocal cur, cur_parents
        items = [(i, pairs[i]) for i in idxs]
        # the sequential plan's own steps when the round continues it from where it stands
        in_order = None
        k = idxs[0]
        if idxs == list(range(k, k + len(idxs))) and same_configuration(cur, plan.steps[k].before) \
                and dict(cur_parents) == dict(plan.steps[k - 1].parents if k else plan.initial_parents):
            in_order = plan.steps[k:k + len(idxs)]
        try:
            rp = prove_round(planner, len(rounds), cur, cur_parents, items, clear, in_order)
        except RoundFailure as err:
            notes.append(f"steps {', '.join(str(i + 1) for i in idxs)}: {err}")
            half = len(idxs) // 2
            return prove(idxs[:half]) and prove(idxs[half:])
        except PlanningError as err:  # a step moved ahead of its place does not work there
            notes.append(f"step(s) {', '.join(str(i + 1) for i in idxs)}: {err.message}")
            return False
        rounds.append(rp)
        cur, cur_parents = rp.after, rp.parents
        return True

    for idxs in groups:
        if not prove(idxs):
            return RoundsPlan(config, single.rounds, plan.initial_parents, plan,
                              tuple(notes) + ("fell back to one step per round",))
    if not same_configuration(cur, plan.final):
        return RoundsPlan(config, single.rounds, plan.initial_parents, plan,
                          tuple(notes) + ("the rounds end elsewhere than the steps in order; "
                                          "one step per round",))
    return RoundsPlan(config, tuple(rounds), plan.initial_parents, plan, tuple(notes))


def describe_rounds(rp: RoundsPlan) -> str:
    """'round 1: steps 1, 2 | round 2: step 3' for logs."""
    return " | ".join(f"round {r.index + 1}: step{'s' if len(r.groups) > 1 else ''} "
                      + ", ".join(str(i + 1) for i in r.step_indices) for r in rp.rounds)

