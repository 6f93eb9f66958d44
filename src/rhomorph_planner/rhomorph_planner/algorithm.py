"""Algorithm 1 of the paper (morphpivoting reconfiguration) as a pure dry-run planner.

Everything here works on the kinematic model of `rhomorph_kinematics` (mm, rad, base
frame of the root module) and never imports rclpy. `Planner.plan` simulates every step of
a goal (InitializeKTree, IdentifyEdges, Morphpivoting = morph, Connect, Disconnect,
DetermineChild, AssignNewParent, UpdateInform, RebuildConns, morph back) and either
returns a `Plan` the model says works, or raises `PlanningError` with the action's
error code and a message naming the step and the modules.
"""
from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field

import numpy as np
import numpy.typing as npt

from rhomorph_kinematics import collision, contacts, ik, lattice, mechanics
from rhomorph_kinematics import errors as kerr
from rhomorph_kinematics.configuration import Configuration, Connection
from rhomorph_kinematics.constants import THETA_LATTICE, THETA_MAX, THETA_MIN
from rhomorph_kinematics.tree import KinematicTree, connection_residual

from .errors import ErrorCode, PlanningError

LATTICE_THETA = math.pi / 2.0


@dataclass(frozen=True)
class Pair:
    """One Con_DisconPair: make `connect`, then release `disconnect` (physical edges)."""

    connect: Connection
    disconnect: Connection


@dataclass(frozen=True)
class PlannerSettings:
    """Tolerances of the dry run (mm, deg) and the sampling density of morph paths."""

    contact_tol_mm: float = 6.0   # capture tolerance of the connectors
    contact_tol_deg: float = 4.0
    # a latched loop may open this far along a morph: on the cable path the servos drive, the
    # μ → F loop opens 2.7 mm (measured 3.1-3.6 mm with tracking); the simulator tears at 15 mm
    loop_tol_mm: float = 4.0
    loop_tol_deg: float = 2.0
    separation_mm: float = 15.0   # > 2 × capture: released edges clear of each other
    collision_samples: int = 24
    lattice_tol_rad: float = math.radians(1.0)
    # Either end of a release may be the one that de-energises its own magnet: the connector
    # is hermaphroditic (each side a magnet and a plate), so the mate's servo can pull free
    # against the child's magnet exactly as the child's against the mate's; M_d is that of the
    # releasing module at its θ. The child releases when it can (the paper's choice), else the
    # mate (rhomorph_planner/README.md, "How large is the reachable world?"). Off by default
    # (the paper's single-sided release by the child); the planner node's parameter
    # `release_either_end` and `plan --release-either-end` switch it on.
    release_either_end: bool = False


_DEFAULT_SETTINGS = PlannerSettings()


@dataclass(frozen=True)
class StepPlan:
    """One simulated morphpivoting step; θ maps are module id -> θ [rad]."""

    index: int
    pair: Pair
    before: Configuration              # at the start of the step
    morph_targets: Mapping[int, float]  # Morphpivoting: θ from the morph IK
    connected: Configuration           # after Connect (θ = morph targets)
    released: Configuration            # after Disconnect
    releasing_module: int              # the module whose own magnet releases (single-sided)
    releasing_edge: int                # its physical edge
    child: int | None                  # DetermineChild (None: the release cut a loop)
    new_parent: int | None             # AssignNewParent
    e0_before: Mapping[int, int]       # UpdateInform: physical edge of E0 before / after
    e0_after: Mapping[int, int]
    sigma_before: Mapping[int, float]  # σ [rad] of the child before / after the remap
    sigma_after: Mapping[int, float]
    back_targets: Mapping[int, float]  # morph back: θ restored
    auto_latched: tuple[Connection, ...]  # free edges that meet at the end and latch by themselves
    after: Configuration               # at the end of the step
    parents: Mapping[int, Connection | None] = field(default_factory=dict)  # RebuildConns

    @property
    def moved(self) -> tuple[int, ...]:
        """Modules whose θ changes in the morph (sorted ids)."""
        return tuple(sorted(self.morph_targets))


@dataclass(frozen=True)
class Plan:
    """A goal proven on the model: the steps and the configurations they lead to."""

    initial: Configuration
    steps: tuple[StepPlan, ...]
    initial_parents: Mapping[int, Connection | None]

    @property
    def final(self) -> Configuration:
        """The configuration after the last step."""
        return self.steps[-1].after if self.steps else self.initial

    @property
    def final_parents(self) -> Mapping[int, Connection | None]:
        """Tree parents after the last step."""
        return self.steps[-1].parents if self.steps else self.initial_parents


def make_connection(module_a: int, edge_a: int, module_b: int, edge_b: int) -> Connection:
    """Connection in canonical order (smaller module id first)."""
    if module_a > module_b:
        module_a, edge_a, module_b, edge_b = module_b, edge_b, module_a, edge_a
    return Connection(module_a, edge_a, module_b, edge_b)


def describe(c: Connection) -> str:
    """'M1 P2 – M3 P0' for messages."""
    return f"M{c.module_a} P{c.edge_a} – M{c.module_b} P{c.edge_b}"


def tree_parents(tree: KinematicTree) -> dict[int, Connection | None]:
    """Parent connection of every module of a built tree (None for the root)."""
    return {m: tree.parent[m] for m in tree.order}


class Planner:
    """Dry-run planner: Algorithm 1 simulated on the kinematic model."""

    def __init__(self, settings: PlannerSettings | None = None) -> None:
        # the defaults are frozen: one instance shared by every planner (a search makes three)
        self.settings = settings or _DEFAULT_SETTINGS

    # ----------------------------------------------------------------- InitializeKTree
    def initialize_ktree(self, config: Configuration,
                         parents: Mapping[int, Connection | None] | None = None) -> KinematicTree:
        """InitializeKTree: the kinematic tree of `config` (BFS from the root, or `parents`)."""
        try:
            config.validate()
        except kerr.ThetaOutOfRangeError as err:
            raise PlanningError(f"initial configuration: {err}", None,
                                ErrorCode.THETA_OUT_OF_RANGE) from err
        except kerr.DisconnectedConfigurationError as err:
            raise PlanningError(f"initial configuration: {err}", None,
                                ErrorCode.WOULD_SPLIT) from err
        except kerr.KinematicsError as err:
            raise PlanningError(f"initial configuration: {err}", None,
                                ErrorCode.INVALID_GOAL) from err
        return self._build(config, parents)

    def _build(self, config: Configuration,
               parents: Mapping[int, Connection | None] | None) -> KinematicTree:
        prefer = None
        if parents:
            prefer = {m: c for m, c in parents.items()
                      if c is not None and c in config.connections and m in config.modules}
        return KinematicTree.build(config, prefer_parents=prefer)

    # ----------------------------------------------------------------- the whole goal
    def plan(self, config: Configuration, pairs: Sequence[Pair],
             parents: Mapping[int, Connection | None] | None = None) -> Plan:
        """Simulate every pair on the model; raise PlanningError at the first infeasible one."""
        if not pairs:
            raise PlanningError("the goal has no connect/disconnect pairs", None,
                                ErrorCode.INVALID_GOAL)
        tree = self.initialize_ktree(config, parents)
        initial_parents = tree_parents(tree)
        steps: list[StepPlan] = []
        current: Configuration = config
        current_parents: Mapping[int, Connection | None] = initial_parents
        for index, pair in enumerate(pairs):
            step = self.morphpivoting(index, current, current_parents, pair)
            steps.append(step)
            current, current_parents = step.after, step.parents
        return Plan(initial=config, steps=tuple(steps), initial_parents=initial_parents)

    # ----------------------------------------------------------------- IdentifyEdges
    def identify_edges(self, index: int, config: Configuration, pair: Pair) -> None:
        """IdentifyEdges: both connections name existing modules and edges in the right state."""
        where = f"step {index + 1}"
        for label, c in (("connect", pair.connect), ("disconnect", pair.disconnect)):
            for m, e in ((c.module_a, c.edge_a), (c.module_b, c.edge_b)):
                if m not in config.modules:
                    raise PlanningError(f"{where}: {label} {describe(c)} names unknown module M{m}",
                                        index, ErrorCode.UNKNOWN_MODULE)
                if not 0 <= e <= 3:
                    raise PlanningError(f"{where}: {label} {describe(c)}: edge P{e} of M{m} "
                                        "is outside P0..P3", index, ErrorCode.UNKNOWN_EDGE)
            if c.module_a == c.module_b:
                raise PlanningError(f"{where}: {label} {describe(c)} joins M{c.module_a} to itself",
                                    index, ErrorCode.INVALID_GOAL)
        latched_edges = {(c.module_a, c.edge_a) for c in config.connections} | {
            (c.module_b, c.edge_b) for c in config.connections}
        con = pair.connect
        for m, e in ((con.module_a, con.edge_a), (con.module_b, con.edge_b)):
            if (m, e) in latched_edges:
                raise PlanningError(f"{where}: connect {describe(con)}: edge P{e} of M{m} is "
                                    "already latched", index, ErrorCode.UNKNOWN_EDGE)
        if pair.disconnect not in config.connections:
            raise PlanningError(f"{where}: disconnect {describe(pair.disconnect)} is not a latched "
                                "connection", index, ErrorCode.UNKNOWN_EDGE)

    # ----------------------------------------------------------------- Morphpivoting
    def morphpivoting(self, index: int, config: Configuration,
                      parents: Mapping[int, Connection | None], pair: Pair) -> StepPlan:
        """One step: morph, Connect, Disconnect, DetermineChild, AssignNewParent, morph back."""
        self.identify_edges(index, config, pair)
        where = f"step {index + 1}"
        start = config.thetas()
        tree = self._build(config, parents)

        # Morph: θ targets from the morph IK, then prove the whole (cable) path on the model.
        targets = self._solve_morph(index, config, tree, pair.connect)
        goal_thetas = dict(start)
        goal_thetas.update(targets)
        self._check_range(index, "morph", goal_thetas)
        self._check_path(index, "morph", config, tree, start, goal_thetas, allowed=pair.connect)

        # Connect: the two edges must coincide at the targets.
        morphed = config.with_thetas(goal_thetas)
        self._check_aligned(index, morphed, tree, pair.connect)
        connected = morphed.connect_free(pair.connect)  # IdentifyEdges: both ends free

        # Disconnect: connectivity must hold, and the single-sided release needs M_f < M_d.
        released = connected.disconnect(pair.disconnect)
        if not released.is_connected():
            raise PlanningError(f"{where}: releasing {describe(pair.disconnect)} after connecting "
                                f"{describe(pair.connect)} would split the structure",
                                index, ErrorCode.WOULD_SPLIT)
        tree_c = self._build(connected, tree_parents(tree))
        child = self.determine_child(tree_c, pair.disconnect)
        releasing = child if child is not None else pair.disconnect.module_b
        mate = pair.disconnect.other(releasing)
        if (self.settings.release_either_end and not mechanics.release_allowed(goal_thetas[releasing])
                and mechanics.release_allowed(goal_thetas[mate])):
            releasing = mate
        releasing_edge = pair.disconnect.edge_of(releasing)
        try:
            mechanics.check_release(releasing, goal_thetas[releasing])
        except kerr.TorqueInsufficientError as err:
            also = (f" (nor by M{mate} at θ = {math.degrees(goal_thetas[mate]):.1f}°)"
                    if self.settings.release_either_end else "")
            raise PlanningError(f"{where}: release of {describe(pair.disconnect)} by M{releasing} at "
                                f"θ = {math.degrees(goal_thetas[releasing]):.1f}°{also}: {err}",
                                index, ErrorCode.TORQUE_INSUFFICIENT) from err

        # DetermineChild / AssignNewParent / UpdateInform / RebuildConns.
        new_parents, new_parent = self._new_parents(tree_c, released, child, pair.disconnect)
        tree_r = self.rebuild(released, new_parents)
        # σ alone (what forward(...).sigma holds, without the rest of the FK)
        sigma_before = tree_c.sigmas(goal_thetas)
        sigma_after = tree_r.sigmas(goal_thetas)

        # Morph back: the modules that moved return to the lattice θ if they sit on lattice
        # cells (bug 14.7: after a cancelled morph they hold another θ, and "restore the start"
        # kept them off the lattice), else to their θ at the start; prove that path too.
        back = {m: THETA_LATTICE if config.modules[m].cell is not None else start[m] for m in targets}
        back_thetas = dict(goal_thetas)
        back_thetas.update(back)
        self._check_range(index, "morph back", back_thetas)
        self._check_path(index, "morph back", released, tree_r, goal_thetas, back_thetas,
                         allowed=None, capture=True)
        back_config = released.with_thetas(back_thetas)
        self._check_separated(index, back_config, tree_r, pair.disconnect)
        auto, back_config, tree_r = self._auto_latch(back_config, tree_r, pair.disconnect)
        after = self._with_cells(back_config, tree_r)
        return StepPlan(
            index=index, pair=pair, before=config, morph_targets=dict(targets),
            connected=connected, released=released, releasing_module=releasing,
            releasing_edge=releasing_edge, child=child, new_parent=new_parent,
            e0_before=dict(tree_c.e0_edge), e0_after=dict(tree_r.e0_edge),
            sigma_before=dict(sigma_before), sigma_after=dict(sigma_after),
            back_targets=back, auto_latched=auto, after=after, parents=tree_parents(tree_r))

    def predict_lattice_step(self, config: Configuration, parents: Mapping[int, Connection | None],
                             pair: Pair) -> tuple[Configuration, dict[int, Connection | None]] | None:
        """The state `morphpivoting` ends in if it accepts `pair` from a lattice state, without
        the morph: (after, parents), or None where its topology alone refuses it (the release
        splits the structure, or the released edges still meet after the morph back).

        From a lattice state every θ the morph changes is restored to 90° (every other θ never
        changed), so the state at the end depends only on the connections: this runs the very
        steps of `morphpivoting` that build it (Connect, Disconnect, DetermineChild,
        AssignNewParent, RebuildConns, the separation check, the auto-latching, the cells from
        FK) at the start θ, and skips the morph IK, the range, path, alignment and torque checks,
        which can only refuse. It proves nothing: a search that uses it proves its plan with
        `morphpivoting` (tests: the prediction is the dry run's state for every accepted move)."""
        tree = self._build(config, parents)
        connected = config.connect(pair.connect)
        released = connected.disconnect(pair.disconnect)
        if not released.is_connected():
            return None
        tree_c = self._build(connected, tree_parents(tree))
        child = self.determine_child(tree_c, pair.disconnect)
        new_parents, _ = self._new_parents(tree_c, released, child, pair.disconnect)
        tree_r = self.rebuild(released, new_parents)
        try:
            self._check_separated(0, released, tree_r, pair.disconnect)
        except PlanningError:
            return None
        _, back_config, tree_r = self._auto_latch(released, tree_r, pair.disconnect)
        return self._with_cells(back_config, tree_r), tree_parents(tree_r)

    # ----------------------------------------------------------------- tree updates
    def _new_parents(self, tree_c: KinematicTree, released: Configuration, child: int | None,
                     disconnect: Connection) -> tuple[dict[int, Connection | None], int | None]:
        """AssignNewParent / UpdateInform: the parents RebuildConns starts from, and the new
        parent of the child (None if the release cut a loop or no neighbour qualifies)."""
        new_parents = dict(tree_parents(tree_c))
        new_parent: int | None = None
        if child is not None:
            new_parent, conn = self.assign_new_parent(tree_c, released, child, disconnect)
            new_parents[child] = conn
            if conn is None:  # no neighbour qualifies: let RebuildConns re-hang the whole subtree
                for m in tree_c.order:
                    if child in tree_c.path_to_root(m):
                        new_parents[m] = None
        return new_parents, new_parent

    def _auto_latch(self, back_config: Configuration, tree_r: KinematicTree, disconnect: Connection,
                    ) -> tuple[tuple[Connection, ...], Configuration, KinematicTree]:
        """Normally-on magnets capture free edges that meet: the model latches them too."""
        auto = tuple(c for c in contacts.find_contacts(
            back_config, tree_r.forward(back_config.thetas()), self.settings.contact_tol_mm,
            self.settings.contact_tol_deg) if c != disconnect)
        for c in auto:
            back_config = back_config.connect(c)
        if auto:
            tree_r = self.rebuild(back_config, tree_parents(tree_r))
        return auto, back_config, tree_r

    @staticmethod
    def determine_child(tree: KinematicTree, disconnect: Connection) -> int | None:
        """DetermineChild: the module whose tree parent link is released (None: a cut link)."""
        for m in (disconnect.module_a, disconnect.module_b):
            if tree.parent.get(m) == disconnect:
                return m
        return None

    @staticmethod
    def tree_path(tree: KinematicTree, module: int) -> list[int]:
        """IsConn's path: module ids from the root down to `module` along tree parents."""
        return list(reversed(tree.path_to_root(module)))

    def assign_new_parent(self, tree: KinematicTree, released: Configuration, child: int,
                          disconnect: Connection) -> tuple[int | None, Connection | None]:
        """AssignNewParent: first neighbour M_near with IsConn(Root, M_near) and M ∉ Path."""
        for conn in sorted(released.connections, key=lambda c: (c.module_a, c.edge_a,
                                                                c.module_b, c.edge_b)):
            if child not in (conn.module_a, conn.module_b) or conn == disconnect:
                continue
            near = conn.other(child)
            path = self.tree_path(tree, near)
            if path and path[0] == tree.order[0] and child not in path:
                return near, conn
        return None, None  # RebuildConns falls back to a BFS for the child's subtree

    def rebuild(self, config: Configuration,
                parents: Mapping[int, Connection | None]) -> KinematicTree:
        """RebuildConns + UpdateInform: rebuild the tree (E0 redefined, σ remapped)."""
        return self._build(config, parents)

    # ----------------------------------------------------------------- model checks
    def _solve_morph(self, index: int, config: Configuration, tree: KinematicTree,
                     connect: Connection) -> dict[int, float]:
        where = f"step {index + 1}"
        try:
            sol = ik.solve_morph(config, connect, thetas=config.thetas(), tree=tree)
        except kerr.ThetaOutOfRangeError as err:
            raise PlanningError(f"{where}: morph for {describe(connect)}: {err}", index,
                                ErrorCode.THETA_OUT_OF_RANGE) from err
        except kerr.UnreachableError as err:
            reason = getattr(err, "reason", "")
            code = {ik.RANGE_LIMITS: ErrorCode.THETA_OUT_OF_RANGE,
                    ik.OVERLAP: ErrorCode.COLLISION}.get(reason, ErrorCode.UNREACHABLE)
            raise PlanningError(f"{where}: morph IK cannot bring {describe(connect)} together: "
                                f"{err}", index, code) from err
        return {m: float(sol.thetas[m]) for m in sol.moved}

    def _check_range(self, index: int, phase: str, thetas: Mapping[int, float]) -> None:
        for m, th in sorted(thetas.items()):
            if not THETA_MIN - 1e-9 <= th <= THETA_MAX + 1e-9:
                raise PlanningError(
                    f"step {index + 1}: {phase} needs θ = {math.degrees(th):.1f}° for M{m}, "
                    f"outside [{math.degrees(THETA_MIN):.0f}°, {math.degrees(THETA_MAX):.0f}°]",
                    index, ErrorCode.THETA_OUT_OF_RANGE)

    def _check_path(self, index: int, phase: str, config: Configuration, tree: KinematicTree,
                    start: Mapping[int, float], goal: Mapping[int, float],
                    allowed: Connection | None, capture: bool = False) -> None:
        """Collision-free path; loops stay closed; at the end no contact but `allowed` (or,
        with `capture`, any contact: it latches and the caller models it).

        The path is the one the executor drives: every module's cable length moving linearly
        (constant-speed winches, mechanics.cable_path), not the straight θ path; in a latched
        loop the two differ (the μ → F loop stays closed on the straight θ path, and opens by
        2.7 mm on the cable path)."""
        where = f"step {index + 1}"
        # every module's θ at both ends (the configuration's own, or range-checked by
        # _check_range): check_morph_path's arrays without its input checks
        order = tree.order
        hit = collision.path_collision(tree, np.array([float(start[m]) for m in order]),
                                       np.array([float(goal[m]) for m in order]),
                                       samples=self.settings.collision_samples, path="cable",
                                       ignore=[(c.module_a, c.module_b) for c in config.connections])
        if hit is not None:
            raise PlanningError(f"{where}: {phase}: M{hit.module_a} and M{hit.module_b} would "
                                f"collide at {100.0 * hit.fraction:.0f}% of the morph",
                                index, ErrorCode.COLLISION)
        n = self.settings.collision_samples
        s = self.settings
        if tree.cut_connections:  # a latched loop: it must not tear open anywhere on the path
            path = mechanics.cable_path(np.array([start[m] for m in order]),
                                        np.array([goal[m] for m in order]),
                                        np.arange(1, n + 1)[:, None] / n)
            # every sample's loop openings in one pass, then the samples that may tear (a margin
            # far above rounding) checked one by one as before: the first that tears is the one
            # the per-sample check finds, with its very numbers
            pos_mm, ang_deg = loop_openings(tree, path)
            suspects = ((pos_mm > s.loop_tol_mm - 1e-6) | (ang_deg > s.loop_tol_deg - 1e-6)).any(axis=1)
            for k in np.flatnonzero(suspects).tolist():
                f = (k + 1) / n
                poses = tree.forward(dict(zip(order, path[k].tolist())))
                for res in tree.loop_residuals(poses):
                    if res.position_mm > s.loop_tol_mm or res.angle_deg > s.loop_tol_deg:
                        raise PlanningError(
                            f"{where}: {phase}: the latched loop {describe(res.connection)} would be "
                            f"torn open ({res.position_mm:.1f} mm, {res.angle_deg:.1f}° at "
                            f"{100.0 * f:.0f}% of the morph)", index, ErrorCode.UNREACHABLE)
        if capture:
            return
        poses = tree.forward(dict(goal))
        # find_contacts reads only the latched connections of the configuration (the same at
        # the goal θ): no copy of it at the goal θ
        for c in contacts.find_contacts(config, poses, s.contact_tol_mm, s.contact_tol_deg):
            if allowed is not None and c == allowed:
                continue
            raise PlanningError(f"{where}: {phase}: free edges {describe(c)} would meet and latch "
                                "unplanned", index, ErrorCode.COLLISION)

    def _check_aligned(self, index: int, morphed: Configuration, tree: KinematicTree,
                       connect: Connection) -> None:
        err_mm, err_deg = edge_alignment(tree, morphed.thetas(), connect)
        if err_mm > self.settings.contact_tol_mm or err_deg > self.settings.contact_tol_deg:
            raise PlanningError(f"step {index + 1}: after the morph {describe(connect)} is "
                                f"{err_mm:.1f} mm / {err_deg:.1f}° apart", index,
                                ErrorCode.UNREACHABLE)

    def _check_separated(self, index: int, after: Configuration, tree: KinematicTree,
                         disconnect: Connection) -> None:
        err_mm, _ = edge_alignment(tree, after.thetas(), disconnect)
        if err_mm < self.settings.separation_mm:
            raise PlanningError(f"step {index + 1}: after the morph back the released edges "
                                f"{describe(disconnect)} are still {err_mm:.1f} mm apart and would "
                                "re-latch", index, ErrorCode.SEPARATION_FAILED)

    def _with_cells(self, config: Configuration, tree: KinematicTree) -> Configuration:
        """Lattice cells recovered from FK when every θ is at 90°, else the config unchanged."""
        th = config.thetas()
        if any(abs(t - LATTICE_THETA) > self.settings.lattice_tol_rad for t in th.values()):
            return config
        poses = tree.forward(th)
        try:
            cells = lattice.cells_from_poses(config, poses)
        except kerr.KinematicsError:
            return config
        return config.with_cells(cells)


def loop_openings(tree: KinematicTree, theta: npt.NDArray[np.float64],
                  ) -> tuple[npt.NDArray[np.float64], npt.NDArray[np.float64]]:
    """The loop residuals of every cut connection of `tree` at S θ rows (S, N) in BFS order, in
    one pass: midpoint distance [mm] and deviation from antiparallel [deg], each (S, C) — what
    `tree.loop_residuals(tree.forward(row))` gives row by row (to rounding)."""
    verts, _ = tree.outlines_batch(theta)
    cuts = tree.cut_connections
    ends = []
    for side in ((c.module_a, c.edge_a) for c in cuts), ((c.module_b, c.edge_b) for c in cuts):
        idx, k = zip(*((tree.index_of(m), tree.tree_edge_of(m, e)) for m, e in side))
        ki = np.array(k)
        start, end = verts[:, list(idx), ki], verts[:, list(idx), (ki + 1) % 4]
        d = end - start
        ends.append(((start + end) / 2.0, np.arctan2(d[..., 1], d[..., 0])))
    (mid_a, dir_a), (mid_b, dir_b) = ends
    gap = mid_a - mid_b
    dang = (dir_a - dir_b - math.pi + math.pi) % (2 * math.pi) - math.pi
    return np.hypot(gap[..., 0], gap[..., 1]), np.abs(np.degrees(dang))


def edge_alignment(tree: KinematicTree, thetas: Mapping[int, float],
                   c: Connection) -> tuple[float, float]:
    """Distance of the two edges' midpoints [mm] and deviation from antiparallel [deg]."""
    res = connection_residual(tree.forward(dict(thetas)), c)
    return res.position_mm, res.angle_deg
