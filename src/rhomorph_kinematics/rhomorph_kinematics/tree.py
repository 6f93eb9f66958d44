"""The kinematic tree of a configuration (BFS from the root), forward kinematics, loop residuals.

Internally a pose is a unit complex number u = e^{iφ} (rotation) plus a complex position z
[mm]; composing (u1, z1)∘(u2, z2) = (u1·u2, z1 + u1·z2). Forward kinematics composes the
per-module local transforms by pointer jumping (log2(depth) batched numpy steps), with the
jump index arrays precomputed at build time.
"""
from __future__ import annotations

import math
from collections import deque
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from functools import cached_property

import numpy as np
import numpy.typing as npt

from .constants import A_MM, NUM_EDGES
from .configuration import Configuration, Connection
from .errors import InvalidRootError, KinematicsError, UnknownEdgeError, UnknownModuleError
from .geometry import check_edge
from .se2 import SE2

_C0 = np.array([0.0, A_MM, 0.0, -A_MM])  # midpoint of Ek = C0[k] + C1[k]·a·e^{iσ}
_C1 = np.array([0.0, 1.0, 2.0, 1.0])
_DIR = np.array([1.0, 1.0, -1.0, -1.0])  # e^{i·dir(Ek)} = DIR[k]·(e^{iσ} if k odd else 1)


@dataclass(frozen=True)
class LoopResidual:
    """Loop-closure error of a cut connection: midpoint distance [mm], deviation from antiparallel [deg]."""

    connection: Connection
    position_mm: float
    angle_deg: float


# the outline V0..V3 of a module in its own frame is -a, a, a + 2a·w, -a + 2a·w (w = e^{iσ}):
# BASE + STEP·w, term by term what np.stack([-a, a, a + 2a·w, -a + 2a·w]) computes
_OUTLINE_BASE = np.array([-A_MM, A_MM, A_MM, -A_MM], dtype=complex)
_OUTLINE_STEP = np.array([0.0, 0.0, 2 * A_MM, 2 * A_MM], dtype=complex)


def _outline_local(w: npt.NDArray[np.complex128]) -> npt.NDArray[np.complex128]:
    """Local vertices (..., 4) for w (..., 1)."""
    return _OUTLINE_BASE + _OUTLINE_STEP * w


def _xy(c: npt.NDArray[np.complex128]) -> npt.NDArray[np.float64]:
    """Complex points (...) as (..., 2) floats: the complex array's own memory, no copy."""
    c = np.ascontiguousarray(c)
    return c.view(np.float64).reshape(c.shape + (2,))


def _as_se2(u: complex, z: complex) -> SE2:
    """Return the 3x3 matrix of the pose (u, z)."""
    return np.array([[u.real, -u.imag, z.real], [u.imag, u.real, z.imag], [0.0, 0.0, 1.0]])


class Poses:
    """Forward kinematics result: module frames, centres, vertices in the base frame (mm, rad).

    Arrays are in the tree's BFS order (`ids`); the dict views are built on first use.
    """

    def __init__(self, tree: KinematicTree, u: npt.NDArray[np.complex128], z: npt.NDArray[np.complex128],
                 sigma_arr: npt.NDArray[np.float64], theta_arr: npt.NDArray[np.float64]) -> None:
        """Wrap the arrays computed by KinematicTree.forward."""
        self.tree = tree
        self.u = u
        self.z = z
        self.sigma_array = sigma_arr
        self.theta_array = theta_arr
        self.e0_edge = tree.e0_edge

    @property
    def ids(self) -> list[int]:
        """Module ids in array order (the tree's BFS order)."""
        return self.tree.order

    @cached_property
    def _w(self) -> npt.NDArray[np.complex128]:
        """e^{iσ} per module."""
        return np.exp(1j * self.sigma_array)

    @cached_property
    def vertex_array(self) -> npt.NDArray[np.float64]:
        """(N,4,2) vertices V0..V3 of the tree edges in the base frame [mm]."""
        world = self.z[:, None] + self.u[:, None] * _outline_local(self._w[:, None])
        out = _xy(world)
        out.setflags(write=False)  # shared (KinematicTree.forward's memo)
        return out

    @cached_property
    def center_array(self) -> npt.NDArray[np.float64]:
        """(N,2) module centres in the base frame [mm]."""
        out = _xy(self.z + self.u * (A_MM * self._w))
        out.setflags(write=False)  # shared (KinematicTree.forward's memo)
        return out

    @cached_property
    def frames(self) -> dict[int, SE2]:
        """id -> 3x3 SE(2) of {O_i} in the base frame [mm]."""
        return {mid: _as_se2(complex(u), complex(z)) for mid, u, z in zip(self.ids, self.u, self.z)}

    @cached_property
    def centers(self) -> dict[int, npt.NDArray[np.float64]]:
        """id -> centre (x, y) in the base frame [mm]."""
        return {mid: self.center_array[n] for n, mid in enumerate(self.ids)}

    @cached_property
    def vertices(self) -> dict[int, npt.NDArray[np.float64]]:
        """id -> (4,2) V0..V3 (start vertices of tree edges E0..E3) in the base frame [mm]."""
        return {mid: self.vertex_array[n] for n, mid in enumerate(self.ids)}

    @cached_property
    def sigma(self) -> dict[int, float]:
        """id -> σ [rad]."""
        return {mid: float(s) for mid, s in zip(self.ids, self.sigma_array)}

    @cached_property
    def heading(self) -> dict[int, float]:
        """id -> angle of {O_i}'s x axis in the base frame [rad]."""
        return {mid: float(np.angle(u)) for mid, u in zip(self.ids, self.u)}

    def frame(self, module: int) -> SE2:
        """Return {O_module} in the base frame."""
        n = self.tree.index_of(module)
        return _as_se2(complex(self.u[n]), complex(self.z[n]))

    def outline(self, module: int) -> npt.NDArray[np.float64]:
        """Return the (4,2) counterclockwise outline of a module (its vertices) [mm]."""
        return self.vertex_array[self.tree.index_of(module)]

    def edge_segment(self, module: int, physical_edge: int) -> tuple[npt.NDArray[np.float64], npt.NDArray[np.float64]]:
        """Return (start, end) of a module's physical edge in the base frame [mm], counterclockwise."""
        n = self.tree.index_of(module)
        k = (check_edge(physical_edge) - self.e0_edge[module]) % NUM_EDGES
        v = self.vertex_array[n]
        return v[k].copy(), v[(k + 1) % NUM_EDGES].copy()

    def edge_midpoint_direction(self, module: int, physical_edge: int) -> tuple[npt.NDArray[np.float64], float]:
        """Return the midpoint [mm] and direction angle [rad] of a module's physical edge."""
        s, e = self.edge_segment(module, physical_edge)
        d = e - s
        return (s + e) / 2.0, math.atan2(d[1], d[0])


_TREES: dict[tuple[object, ...], KinematicTree] = {}  # KinematicTree.build's trees by topology
_TREES_MAX = 4096


class KinematicTree:
    """Spanning tree of a configuration from its root; cut_connections close the cycles."""

    def __init__(self) -> None:
        """Use KinematicTree.build()."""
        self.config: Configuration
        self.order: list[int] = []
        self.parent: dict[int, Connection | None] = {}
        self.parent_id: dict[int, int | None] = {}
        self.e0_edge: dict[int, int] = {}
        self.children: dict[int, list[int]] = {}
        self.depth: dict[int, int] = {}
        self.cut_connections: list[Connection] = []
        self._index: dict[int, int] = {}
        self._last: tuple[bytes, Poses] | None = None  # forward's memo: the last θ and its Poses

    # -- construction -----------------------------------------------------------
    @classmethod
    def build(cls, config: Configuration, prefer_parents: Mapping[int, Connection] | None = None) -> KinematicTree:
        """Build the tree by BFS from the root, neighbours in (connection) order; deterministic.

        prefer_parents maps a module id to the connection that must be its parent edge
        (the planner's AssignNewParent); other modules take the first BFS discovery.

        The tree depends only on the module ids, the connections, the root and the preferred
        parents, never on θ: a tree built before for the same ones (and so validated the same
        way) is handed out again with this configuration (`_TREES`; the dry run builds the
        same few trees over and over).
        """
        prefer = dict(prefer_parents or {})
        key = (tuple(config.modules), config.connections, config.root, config.root_edge,
               frozenset(prefer.items()))
        known = _TREES.get(key)
        if known is not None:
            t = cls.__new__(cls)
            t.__dict__.update(known.__dict__)
            t.config = config
            t._last = None
            return t
        t = cls._build(config, prefer)
        if len(_TREES) >= _TREES_MAX:
            _TREES.clear()
        _TREES[key] = t
        return t

    @classmethod
    def _build(cls, config: Configuration, prefer: dict[int, Connection]) -> KinematicTree:
        config.validate()
        for mid, conn in prefer.items():
            config.require_module(mid)
            if mid == config.root:
                raise InvalidRootError(f"prefer_parents names the root {mid}, which has no parent")
            if conn not in config.connections:
                raise UnknownEdgeError(f"prefer_parents[{mid}] = {conn} is not a latched connection")
            if mid not in (conn.module_a, conn.module_b):
                raise UnknownModuleError(f"prefer_parents[{mid}] = {conn} does not involve module {mid}")
        adj: dict[int, list[Connection]] = {m: [] for m in config.modules}
        for c in sorted(config.connections):
            adj[c.module_a].append(c)
            adj[c.module_b].append(c)
        t = cls()
        t.config = config
        root = config.root
        t.parent[root] = None
        t.parent_id[root] = None
        t.e0_edge[root] = config.root_edge
        t.depth[root] = 0
        t.order.append(root)
        used: set[Connection] = set()
        queue = deque([root])
        while queue:
            u = queue.popleft()
            t.children.setdefault(u, [])
            for c in adj[u]:
                v = c.other(u)
                if v in t.parent:
                    continue
                if v in prefer and prefer[v] != c:
                    continue
                t.parent[v] = c
                t.parent_id[v] = u
                t.e0_edge[v] = c.edge_of(v)
                t.depth[v] = t.depth[u] + 1
                t.children[u].append(v)
                t.order.append(v)
                used.add(c)
                queue.append(v)
        missing = sorted(set(config.modules) - set(t.parent))
        if missing:
            raise KinematicsError(
                f"prefer_parents makes modules {missing} unreachable (their preferred parents form a cycle)"
            )
        t.cut_connections = sorted(set(config.connections) - used)
        t._index = {m: n for n, m in enumerate(t.order)}
        t._precompute()
        return t

    def _precompute(self) -> None:
        """Index arrays for the vectorised forward kinematics."""
        n = len(self.order)
        idx = self._index
        parent_idx = np.zeros(n, dtype=np.intp)
        k_idx = np.zeros(n, dtype=np.intp)
        for i, mid in enumerate(self.order):
            c = self.parent[mid]
            if c is None:
                parent_idx[i] = i
                continue
            p = self.parent_id[mid]
            assert p is not None
            parent_idx[i] = idx[p]
            k_idx[i] = (c.edge_of(p) - self.e0_edge[p]) % NUM_EDGES
        self._parent_idx = parent_idx
        self._k_idx = k_idx
        self._is_root = parent_idx == np.arange(n)
        self._odd_e0 = np.array([self.e0_edge[m] % 2 == 1 for m in self.order])
        self._odd_list = self._odd_e0.tolist()
        self._ids_arr = np.array(self.order)
        self._c0 = _C0[k_idx]
        self._c1 = _C1[k_idx]
        self._dir = _DIR[k_idx]
        self._k_odd = (k_idx % 2 == 1)
        # folded constants of _compose_w, the same numbers bit for bit: c1·(a·w) = (c1·a)·w as
        # c1 ∈ {0, 1, 2} scales exactly; −dir·(w or 1), with the root's entry 1 (its frame is
        # the base: c0 = c1 = 0 give z = 0 exactly, and u = 1 as assigned before)
        self._c1a = self._c1 * A_MM
        neg_dir = -self._dir
        neg_dir[self._is_root] = 1.0
        self._neg_dir = neg_dir
        jumps = []
        anc = parent_idx.copy()
        max_depth = max(self.depth.values()) if self.depth else 0
        steps = 0
        while (1 << steps) < max(max_depth, 1):
            steps += 1
        steps = max(steps, 1) if max_depth > 0 else 0
        for _ in range(steps):
            jumps.append(anc)
            anc = anc[anc]
        self._jumps = jumps

    # -- queries ------------------------------------------------------------------
    def index_of(self, module: int) -> int:
        """Return the array index of a module (BFS position)."""
        try:
            return self._index[module]
        except (KeyError, TypeError) as err:
            raise UnknownModuleError(f"module {module!r} is not in the kinematic tree") from err

    def tree_edge_of(self, module: int, physical_edge: int) -> int:
        """Return the tree label k of a module's physical edge."""
        self.index_of(module)
        return (check_edge(physical_edge) - self.e0_edge[module]) % NUM_EDGES

    def path_to_root(self, module: int) -> list[int]:
        """Return [module, parent, ..., root]."""
        self.index_of(module)
        out = [module]
        while (parent := self.parent_id[out[-1]]) is not None:
            out.append(parent)
        return out

    def path(self, a: int, b: int) -> list[int]:
        """Return the tree path of module ids from a to b (both included)."""
        pa, pb = self.path_to_root(a), self.path_to_root(b)
        sb = set(pb)
        lca = next(m for m in pa if m in sb)
        return pa[: pa.index(lca) + 1] + list(reversed(pb[: pb.index(lca)]))

    def sigmas(self, thetas: Mapping[int, float] | None = None) -> dict[int, float]:
        """Return id -> σ [rad] for θ (default: the configuration's θ)."""
        if thetas is None or not isinstance(thetas, Mapping):
            th = self._theta_array(thetas)
            s = np.where(self._odd_e0, np.pi - th, th)
            return {m: float(v) for m, v in zip(self.order, s)}
        # a mapping: in plain floats, π − θ being the same IEEE subtraction numpy makes
        try:
            values = [float(thetas[m]) for m in self.order]
        except KeyError as err:
            raise UnknownModuleError(f"no θ given for module {err.args[0]}") from err
        if not all(map(math.isfinite, values)):
            self._theta_array(values)  # raises, naming the module
        pi = math.pi
        return {m: (pi - v if odd else v) for m, v, odd in zip(self.order, values, self._odd_list)}

    # -- forward kinematics ------------------------------------------------------------
    def _theta_array(self, thetas: Mapping[int, float] | Sequence[float] | npt.NDArray[np.float64] | None) -> npt.NDArray[np.float64]:
        """Return θ in BFS order; mapping keys must cover every module."""
        if thetas is None:
            thetas = self.config.thetas()
        if isinstance(thetas, Mapping):
            try:
                values = [thetas[m] for m in self.order]
            except KeyError as err:
                raise UnknownModuleError(f"no θ given for module {err.args[0]}") from err
            arr = np.fromiter(values, dtype=float, count=len(values))
        else:
            arr = np.asarray(thetas, dtype=float)
            if arr.shape != (len(self.order),):
                raise UnknownModuleError(f"θ array has shape {arr.shape}, expected ({len(self.order)},) in BFS order")
        # finite: a plain-float test of the few values (numpy's sum costs more than the values)
        if not all(map(math.isfinite, arr.tolist())):
            bad = self.order[int(np.argmin(np.isfinite(arr)))]
            from .errors import ThetaOutOfRangeError
            raise ThetaOutOfRangeError(f"module {bad}: θ is not finite")
        return arr

    def forward(self, thetas: Mapping[int, float] | Sequence[float] | npt.NDArray[np.float64] | None = None) -> Poses:
        """Return the Poses for θ [rad] (mapping id -> θ, or an array in BFS order; default config θ).

        The last θ's Poses are kept: the dry run asks the same tree for the same θ several
        times in a row (alignment, contacts, separation, cells). Its arrays are read-only,
        so the object can be shared."""
        th = self._theta_array(thetas)
        if isinstance(thetas, np.ndarray):
            th = th.copy()  # not the caller's array: it becomes read-only below
        key = th.tobytes()
        last = self._last
        if last is not None and last[0] == key:
            return last[1]
        sigma = np.where(self._odd_e0, np.pi - th, th)
        u, z, w = self._compose_w(sigma)
        for arr in (th, sigma, u, z, w):
            arr.setflags(write=False)
        poses = Poses(self, u, z, sigma, th)
        poses.__dict__["_w"] = w  # the cached e^{iσ}: the same array it would compute
        self._last = key, poses
        return poses

    def _compose(self, sigma: npt.NDArray[np.float64]) -> tuple[npt.NDArray[np.complex128], npt.NDArray[np.complex128]]:
        """Return (u, z) of every module frame in the base frame, by pointer jumping.

        sigma has shape (N,) or (batch, N) in BFS order; the outputs have the same shape.
        """
        u, z, _ = self._compose_w(sigma)
        return u, z

    def _compose_w(self, sigma: npt.NDArray[np.float64],
                   ) -> tuple[npt.NDArray[np.complex128], npt.NDArray[np.complex128], npt.NDArray[np.complex128]]:
        """`_compose`, and w = e^{iσ} (the outlines need it too)."""
        w = np.exp(1j * sigma)
        if w.ndim == 1:  # the hot path: plain fancy indexing is ~30 % faster than [..., idx]
            wp = w[self._parent_idx]
            z = self._c0 + self._c1a * wp
            u = self._neg_dir * np.where(self._k_odd, wp, 1.0)
            for anc in self._jumps:
                ua = u[anc]
                z = z[anc] + ua * z
                u = ua * u
            return u, z, w
        wp = w[..., self._parent_idx]
        # child frame = (midpoint of parent's Ek, direction(Ek) + π)
        z = self._c0 + self._c1a * wp
        u = self._neg_dir * np.where(self._k_odd, wp, 1.0)
        for anc in self._jumps:
            ua = u[..., anc]
            z = z[..., anc] + ua * z
            u = ua * u
        return u, z, w

    def outlines_batch(self, theta: npt.NDArray[np.float64]
                       ) -> tuple[npt.NDArray[np.float64], npt.NDArray[np.float64]]:
        """Vertices (S, N, 4, 2) and centres (S, N, 2) [mm] for S θ rows (S, N) in BFS order.

        The same FK as `forward` (Poses.vertex_array / center_array), for many θ at once: a
        morph's collision check evaluates every sample of the path in one pass.
        """
        verts, (u, z, w) = self._vertices_batch(theta)
        centres = z + u * (A_MM * w)
        return verts, _xy(centres)

    def vertices_batch(self, theta: npt.NDArray[np.float64]) -> npt.NDArray[np.float64]:
        """The vertices of `outlines_batch` alone (S, N, 4, 2) [mm]: the same numbers."""
        return self._vertices_batch(theta)[0]

    def _vertices_batch(self, theta: npt.NDArray[np.float64]) -> tuple[
            npt.NDArray[np.float64],
            tuple[npt.NDArray[np.complex128], npt.NDArray[np.complex128], npt.NDArray[np.complex128]]]:
        th = np.asarray(theta, dtype=float)
        if th.ndim != 2 or th.shape[1] != len(self.order):
            raise UnknownModuleError(f"θ batch has shape {th.shape}, expected (S, {len(self.order)})")
        sigma = np.where(self._odd_e0, np.pi - th, th)
        u, z, w = self._compose_w(sigma)
        world = z[..., None] + u[..., None] * _outline_local(w[..., None])
        return _xy(world), (u, z, w)

    def forward_naive(self, thetas: Mapping[int, float] | None = None) -> dict[int, SE2]:
        """Return id -> 3x3 frame by a per-module Python loop of 3x3 matmuls (reference/baseline)."""
        from .geometry import edge_transform, sigma_from_theta

        th = self.config.thetas() if thetas is None else thetas
        frames: dict[int, SE2] = {}
        for m in self.order:
            c = self.parent[m]
            if c is None:
                frames[m] = np.eye(3)
                continue
            p = self.parent_id[m]
            assert p is not None
            k = (c.edge_of(p) - self.e0_edge[p]) % NUM_EDGES
            frames[m] = frames[p] @ edge_transform(k, sigma_from_theta(th[p], self.e0_edge[p]))
        return frames

    def edge_segment(self, module: int, physical_edge: int, poses: Poses | None = None,
                     ) -> tuple[npt.NDArray[np.float64], npt.NDArray[np.float64]]:
        """Return (start, end) of a module's physical edge in the base frame [mm] (poses: default FK at config θ)."""
        return (poses if poses is not None else self.forward()).edge_segment(module, physical_edge)

    def loop_residuals(self, poses: Poses) -> list[LoopResidual]:
        """Return, per cut connection, the midpoint distance [mm] and antiparallel error [deg]."""
        return [connection_residual(poses, c) for c in self.cut_connections]


def connection_residual(poses: Poses, c: Connection) -> LoopResidual:
    """Return how far the two edges of a connection are from mated (midpoints, antiparallel).

    In plain floats: what `Poses.edge_midpoint_direction` of both ends computes with 2-vectors
    (midpoint (s + e) / 2, direction atan2 of e − s, then np.hypot of the midpoints' offset),
    operation by operation on the same doubles, so the same numbers to the last bit."""
    ax, ay, da = _edge_mid_dir(poses, c.module_a, c.edge_a)
    bx, by, db = _edge_mid_dir(poses, c.module_b, c.edge_b)
    dang = (da - db - math.pi + math.pi) % (2 * math.pi) - math.pi
    return LoopResidual(c, float(np.hypot(ax - bx, ay - by)), abs(math.degrees(dang)))


def _edge_mid_dir(poses: Poses, module: int, physical_edge: int) -> tuple[float, float, float]:
    """Midpoint (x, y) [mm] and direction [rad] of a module's physical edge, plain floats."""
    n = poses.tree.index_of(module)
    k = (check_edge(physical_edge) - poses.e0_edge[module]) % NUM_EDGES
    v = poses.vertex_array[n]
    sx, sy = v[k].tolist()
    ex, ey = v[(k + 1) % NUM_EDGES].tolist()
    return (sx + ex) / 2.0, (sy + ey) / 2.0, math.atan2(ey - sy, ex - sx)
