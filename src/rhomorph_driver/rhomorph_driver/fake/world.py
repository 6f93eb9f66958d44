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
from dataclasses import dataclass, field

import networkx as nx
import numpy as np
from rhomorph_kinematics import mechanics
from rhomorph_kinematics.configuration import Configuration, Connection, ModuleSpec
from rhomorph_kinematics.constants import THETA_MAX, THETA_MIN
from rhomorph_kinematics.contacts import find_contacts
from rhomorph_kinematics.tree import KinematicTree, connection_residual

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
class World:
    """Latched connections and module poses; step() with the modules' θ [rad] and magnet states."""

    config: Configuration
    capture_tol_mm: float = 6.0
    capture_tol_deg: float = 4.0
    tear_tol_mm: float = 15.0
    events: list[LatchEvent] = field(default_factory=list)
    frames: dict[int, Frame] = field(default_factory=dict)
    vertices: dict[int, np.ndarray] = field(default_factory=dict)
    refused_release: set[Connection] = field(default_factory=set)

    def __post_init__(self) -> None:
        self.connections: set[Connection] = set(self.config.connections)
        # pairs that just came apart: not re-captured until their edges separated (the releasing
        # module pulls away; a mate's magnet does not grab an edge that is being pulled off it)
        self.separating: set[Connection] = set()
        self._components = [_Component(self.config.root, self.config.root_edge, np.eye(3))]
        self._thetas = self.config.thetas()
        self._e0: dict[int, int] = {}
        self._trees: dict[object, KinematicTree] = {}
        self._poses: list[tuple[Configuration, KinematicTree, object, _Component]] = []
        self._recompute()

    # ------------------------------------------------------------ geometry
    def _sub(self, comp: _Component, members: set[int]) -> Configuration:
        mods = {m: ModuleSpec(m, min(THETA_MAX, max(THETA_MIN, self._thetas[m]))) for m in members}
        conns = frozenset(c for c in self.connections if c.module_a in members and c.module_b in members)
        return Configuration(mods, conns, comp.root, comp.root_edge)

    def _groups(self) -> list[set[int]]:
        g = nx.Graph()
        g.add_nodes_from(self.config.modules)
        g.add_edges_from((c.module_a, c.module_b) for c in self.connections)
        return [set(s) for s in nx.connected_components(g)]

    def _recompute(self) -> None:
        """FK per connected part (each anchored at its component root's last pose)."""
        groups = self._groups()
        comps: list[_Component] = []
        for members in groups:
            owner = next((c for c in self._components if c.root in members), None)
            if owner is None:  # a new part split off: anchor it where it is now
                r = min(members)
                owner = _Component(r, self._e0.get(r, 0), self.frames[r].copy())
            comps.append(owner)
        self._components = comps
        self._poses = []
        for members, comp in zip(groups, comps):
            sub = self._sub(comp, members)
            key = (comp.root, comp.root_edge, sub.connections)
            tree = self._trees.get(key)
            if tree is None:
                tree = KinematicTree.build(sub)
                self._trees[key] = tree
            poses = tree.forward(sub.thetas())
            self._poses.append((sub, tree, poses, comp))
            for mid in tree.order:
                self.frames[mid] = comp.base @ poses.frame(mid)
                self._e0[mid] = tree.e0_edge[mid]
                v = poses.vertices[mid]
                self.vertices[mid] = (comp.base[:2, :2] @ v.T).T + comp.base[:2, 2]

    def _fix_merges(self) -> None:
        """After a latch joins parts, the merged part is driven from the fleet root (or its oldest anchor)."""
        groups = self._groups()
        fixed: list[_Component] = []
        for members in groups:
            cands = [c for c in self._components if c.root in members]
            main = next((c for c in cands if c.root == self.config.root), None) or cands[0]
            fixed.append(main)
        self._components = fixed

    # ------------------------------------------------------------ dynamics
    def step(self, t: float, thetas: Mapping[int, float], magnets: Mapping[int, list[bool]]) -> list[LatchEvent]:
        """Update poses for θ [rad]; apply releases, tears and new latches; return the new events."""
        self._thetas = dict(thetas)
        new: list[LatchEvent] = []
        for c in sorted(self.connections):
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
        return new

    def _contacts(self) -> list[Connection]:
        if len(self._poses) == 1:
            sub, _, poses, _ = self._poses[0]
            return find_contacts(sub, poses, self.capture_tol_mm, self.capture_tol_deg)
        # several parts: compare free edges across parts in base coordinates
        latched = {end for c in self.connections for end in c.ends()}
        keys, mids, dirs = [], [], []
        for mid, v in self.vertices.items():
            e0 = self._e0[mid]
            for k in range(4):
                phys = (k + e0) % 4
                if (mid, phys) in latched:
                    continue
                s, e = v[k], v[(k + 1) % 4]
                keys.append((mid, phys))
                mids.append((s + e) / 2.0)
                d = e - s
                dirs.append(math.atan2(d[1], d[0]))
        out = set()
        cos_tol = math.cos(math.radians(self.capture_tol_deg))
        for i in range(len(keys)):
            for j in range(i + 1, len(keys)):
                if keys[i][0] == keys[j][0]:
                    continue
                if math.dist(mids[i], mids[j]) <= self.capture_tol_mm and \
                        -math.cos(dirs[i] - dirs[j]) >= cos_tol - 1e-12:
                    out.add(Connection(keys[i][0], keys[i][1], keys[j][0], keys[j][1]))
        return sorted(out)

    def _edge_mid(self, module: int, physical_edge: int) -> np.ndarray:
        k = (physical_edge - self._e0[module]) % 4
        v = self.vertices[module]
        return (v[k] + v[(k + 1) % 4]) / 2.0

    def _edge_distance_mm(self, c: Connection) -> float:
        """Distance between the midpoints of a connection's two edges [mm]."""
        return float(np.hypot(*(self._edge_mid(c.module_a, c.edge_a) - self._edge_mid(c.module_b, c.edge_b))))

    def centers(self) -> dict[int, np.ndarray]:
        """Module centres (x, y) in the base frame [mm]."""
        return {m: v.mean(axis=0) for m, v in self.vertices.items()}
