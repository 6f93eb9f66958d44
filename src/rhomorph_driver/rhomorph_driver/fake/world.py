"""Simulated world geometry of the fake hardware: which connectors are latched (pure, no rclpy).

Uses the kinematics library: forward kinematics of the latched configuration (mm, rad, base
frame), `contacts.find_contacts` to capture new latches (free edges meeting within the
capture tolerance while at least one of the two magnets holds), and
`mechanics.release_allowed` for single-sided releases. A part of the fleet that a release
separates from the root keeps its last pose in the base frame (it rests on its casters).
"""
from __future__ import annotations

import math
from collections.abc import Mapping
from collections.abc import Set as AbstractSet
from dataclasses import dataclass, field

import networkx as nx
import numpy as np
from rhomorph_kinematics import mechanics
from rhomorph_kinematics.configuration import Configuration, Connection, ModuleSpec
from rhomorph_kinematics.constants import THETA_MAX, THETA_MIN
from rhomorph_kinematics.contacts import FreeEdges, coincident_edges, free_edges
from rhomorph_kinematics.tree import KinematicTree, Poses, connection_residual

Frame = np.ndarray  # 3x3 SE(2), base frame, mm


@dataclass(frozen=True)
class LatchEvent:
    """A latch or unlatch that happened at time t [s]: kind is 'latched', 'released', 'refused' or 'torn'."""

    t: float
    kind: str
    connection: Connection
    detail: str = ""


@dataclass
class _Component:
    root: int
    root_edge: int
    base: Frame  # {O_root} of this component in the base frame


@dataclass
class _Part:
    """A connected part for one latch topology: its members, anchor, sub-configuration, tree."""

    comp: _Component
    sub: Configuration
    tree: KinematicTree


@dataclass
class World:
    """Latched connections and module poses; step() with the modules' θ [rad] and magnet states.

    Per step only the FK of each part and the contact search run (vectorised over the fleet);
    the parts, their trees and the free edges are rebuilt only when the latches change, the
    frame and vertex dicts only when read, and a step whose θ and magnets equal the last one's
    (which changed nothing) is skipped: from the same inputs it would find the same state.
    """

    config: Configuration
    capture_tol_mm: float = 6.0
    capture_tol_deg: float = 4.0
    tear_tol_mm: float = 15.0
    events: list[LatchEvent] = field(default_factory=list)
    refused_release: set[Connection] = field(default_factory=set)
    # the largest residual [mm] any latched loop reached (torn or not): how close a morph came
    # to tearing a loop (the fake hardware's status reports it)
    max_loop_residual_mm: float = 0.0

    def __post_init__(self) -> None:
        self.connections: set[Connection] = set(self.config.connections)
        # pairs that just came apart: not re-captured until their edges separated (the releasing
        # module pulls away; a mate's magnet does not grab an edge that is being pulled off it)
        self.separating: set[Connection] = set()
        self._components = [_Component(self.config.root, self.config.root_edge, np.eye(3))]
        self._thetas = self.config.thetas()
        self._e0: dict[int, int] = {}
        self._trees: dict[object, KinematicTree] = {}
        self._poses: list[tuple[Configuration, KinematicTree, Poses, _Component]] = []
        self._structure: AbstractSet[Connection] | None = None  # a frozenset; compared with the set below
        self._sorted: list[Connection] = []  # of _structure
        self._parts: list[_Part] = []
        self._ids: list[int] = []  # row order of _vb: the parts' BFS orders one after the other
        self._row: dict[int, int] = {}
        self._free: FreeEdges | None = None
        self._vb = np.zeros((0, 4, 2))  # every module's vertices in the base frame [mm]
        self._frames: dict[int, Frame] | None = None
        self._vertices: dict[int, np.ndarray] | None = None
        self._last_in: tuple[dict[int, float], dict[int, tuple[bool, ...]]] | None = None
        self._recompute()

    # ------------------------------------------------------------ geometry
    @property
    def frames(self) -> dict[int, Frame]:
        """id -> 3x3 SE(2) of {O_i} in the base frame [mm]."""
        if self._frames is None:
            self._frames = {mid: comp.base @ f for _, _, poses, comp in self._poses
                            for mid, f in poses.frames.items()}
        return self._frames

    @property
    def vertices(self) -> dict[int, np.ndarray]:
        """id -> (4,2) vertices V0..V3 (tree edges) in the base frame [mm]."""
        if self._vertices is None:
            self._vertices = {mid: self._vb[n] for n, mid in enumerate(self._ids)}
        return self._vertices

    def _sub(self, comp: _Component, members: set[int]) -> Configuration:
        mods = {m: ModuleSpec(m, min(THETA_MAX, max(THETA_MIN, self._thetas[m]))) for m in members}
        conns = frozenset(c for c in self.connections if c.module_a in members and c.module_b in members)
        return Configuration(mods, conns, comp.root, comp.root_edge)

    def _groups(self) -> list[set[int]]:
        g = nx.Graph()
        g.add_nodes_from(self.config.modules)
        g.add_edges_from((c.module_a, c.module_b) for c in self.connections)
        return [set(s) for s in nx.connected_components(g)]

    def _rebuild_parts(self) -> None:
        """The connected parts of the latches now, each anchored at its component root's last pose."""
        groups = self._groups()
        parts: list[_Part] = []
        for members in groups:
            comp = next((c for c in self._components if c.root in members), None)
            if comp is None:  # a new part split off: anchor it where it is now
                r = min(members)
                comp = _Component(r, self._e0.get(r, 0), self.frames[r].copy())
            sub = self._sub(comp, members)
            key = (comp.root, comp.root_edge, sub.connections)
            tree = self._trees.get(key)
            if tree is None:
                tree = KinematicTree.build(sub)
                self._trees[key] = tree
            parts.append(_Part(comp, sub, tree))
        self._components = [part.comp for part in parts]
        self._parts = parts
        self._ids = [mid for part in parts for mid in part.tree.order]
        self._row = {mid: n for n, mid in enumerate(self._ids)}
        for part in parts:
            self._e0.update(part.tree.e0_edge)
        latched = {end for c in self.connections for end in c.ends()}
        self._free = free_edges(self._ids, self._e0, latched)
        self._structure = frozenset(self.connections)
        self._sorted = sorted(self._structure)

    def _recompute(self) -> None:
        """FK per connected part (each anchored at its component root's last pose)."""
        if self._structure != self.connections:
            self._rebuild_parts()
        poses_list = []
        blocks = []
        for part in self._parts:
            order = part.tree.order
            th = np.clip(np.fromiter((self._thetas[m] for m in order), dtype=float, count=len(order)),
                         THETA_MIN, THETA_MAX)
            poses = part.tree.forward(th)
            poses_list.append((part.sub, part.tree, poses, part.comp))
            base = part.comp.base
            blocks.append(poses.vertex_array @ base[:2, :2].T + base[:2, 2])
        self._poses = poses_list
        self._vb = np.concatenate(blocks) if blocks else np.zeros((0, 4, 2))
        self._frames = None
        self._vertices = None

    def _fix_merges(self) -> None:
        """After a latch joins parts, the merged part is driven from the fleet root (or its oldest anchor)."""
        groups = self._groups()
        fixed: list[_Component] = []
        for members in groups:
            cands = [c for c in self._components if c.root in members]
            main = next((c for c in cands if c.root == self.config.root), None) or cands[0]
            fixed.append(main)
        self._components = fixed
        self._structure = None  # the parts' anchors changed: rebuild them

    # ------------------------------------------------------------ dynamics
    def step(self, t: float, thetas: Mapping[int, float], magnets: Mapping[int, list[bool]]) -> list[LatchEvent]:
        """Update poses for θ [rad]; apply releases, tears and new latches; return the new events."""
        inputs = (dict(thetas), {m: tuple(v) for m, v in magnets.items()})
        if inputs == self._last_in:
            return []  # the same θ and magnets as the last step, which changed nothing
        self._thetas = inputs[0]
        new: list[LatchEvent] = []
        for c in self._sorted if self._structure == self.connections else sorted(self.connections):
            hold_a = magnets[c.module_a][c.edge_a]
            hold_b = magnets[c.module_b][c.edge_b]
            if hold_a and hold_b:
                self.refused_release.discard(c)
                continue
            if not hold_a and not hold_b:
                self.connections.discard(c)
                self.separating.add(c)
                new.append(LatchEvent(t, "released", c, "both sides released"))
                continue
            releaser = c.module_a if not hold_a else c.module_b
            th = self._thetas[releaser]
            if mechanics.release_allowed(th):
                self.connections.discard(c)
                self.separating.add(c)
                new.append(LatchEvent(t, "released", c, f"module {releaser} pulled free at "
                                                        f"{math.degrees(th):.1f}° (M_d > M_f)"))
            elif c not in self.refused_release:
                self.refused_release.add(c)
                new.append(LatchEvent(t, "refused", c, f"module {releaser} at {math.degrees(th):.1f}°: "
                                                       f"M_d {mechanics.actuation_torque_kgcm(th):.1f} <= M_f "
                                                       f"{mechanics.resisting_torque_kgcm():.1f} kg·cm"))
        self._recompute()
        # loops: a latched connection closing a cycle is torn if the θs pull its edges apart
        for sub, tree, poses, comp in self._poses:
            for c in tree.cut_connections:
                r = connection_residual(poses, c)
                self.max_loop_residual_mm = max(self.max_loop_residual_mm, r.position_mm)
                if r.position_mm > self.tear_tol_mm:
                    self.connections.discard(c)
                    new.append(LatchEvent(t, "torn", c, f"loop residual {r.position_mm:.1f} mm"))
        for c in list(self.separating):
            if self._edge_distance_mm(c) > 2.0 * self.capture_tol_mm:
                self.separating.discard(c)
        # new latches: free edges that meet while at least one magnet holds
        for c in self._contacts():
            if c in self.separating:
                continue
            if magnets[c.module_a][c.edge_a] or magnets[c.module_b][c.edge_b]:
                self.connections.add(c)
                new.append(LatchEvent(t, "latched", c))
        if any(e.kind in ("latched", "torn") for e in new):
            self._fix_merges()
            self._recompute()
        self.events.extend(new)
        self._last_in = None if new else inputs
        return new

    def _contacts(self) -> list[Connection]:
        """Free edges of different modules that meet (in the base frame, across every part)."""
        free = self._free
        if free is None or self._structure != self.connections:  # a tear freed edges this step
            free = free_edges(self._ids, self._e0, {end for c in self.connections for end in c.ends()})
        return coincident_edges(self._vb, free, self.capture_tol_mm, self.capture_tol_deg)

    def _edge_mid(self, module: int, physical_edge: int) -> np.ndarray:
        k = (physical_edge - self._e0[module]) % 4
        v = self._vb[self._row[module]]
        mid: np.ndarray = (v[k] + v[(k + 1) % 4]) / 2.0  # numpy types the row arithmetic as Any
        return mid

    def _edge_distance_mm(self, c: Connection) -> float:
        """Distance between the midpoints of a connection's two edges [mm]."""
        return float(np.hypot(*(self._edge_mid(c.module_a, c.edge_a) - self._edge_mid(c.module_b, c.edge_b))))

    def centers(self) -> dict[int, np.ndarray]:
        """Module centres (x, y) in the base frame [mm]."""
        return {m: self._vb[n].mean(axis=0) for n, m in enumerate(self._ids)}
