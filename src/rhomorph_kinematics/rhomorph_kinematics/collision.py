"""Collision checking of module outlines (convex rhombi) along a straight θ-space path.

Two outlines collide when they overlap by more than tol_mm (separating-axis penetration
depth); shared edges and touching vertices have zero penetration and do not count.
Lengths in mm, θ in rad.
"""
from __future__ import annotations

from collections.abc import Callable, Collection, Mapping
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from .configuration import Configuration, check_theta
from .constants import EDGE_MM
from .errors import CollisionError, UnknownModuleError
from .mechanics import cable_path
from .tree import KinematicTree, Poses


@dataclass(frozen=True)
class Collision:
    """First overlap on a path: the two modules (a < b) and the path fraction 0..1 where it starts."""

    module_a: int
    module_b: int
    fraction: float
    depth_mm: float


def penetration_mm(p: npt.NDArray[np.float64], q: npt.NDArray[np.float64]) -> float:
    """Return the overlap depth [mm] of two convex polygons (N,2), (M,2); ≤ 0 when separated/touching."""
    best = np.inf
    for poly in (p, q):
        edges = np.roll(poly, -1, axis=0) - poly
        normals = np.stack([-edges[:, 1], edges[:, 0]], axis=1)
        normals /= np.linalg.norm(normals, axis=1, keepdims=True)
        pp, qq = p @ normals.T, q @ normals.T
        overlap = np.minimum(pp.max(axis=0), qq.max(axis=0)) - np.maximum(pp.min(axis=0), qq.min(axis=0))
        best = min(best, float(overlap.min()))
    return best


_PAIRS: dict[int, tuple[npt.NDArray[np.intp], npt.NDArray[np.intp]]] = {}
_NEXT: dict[tuple[int, int], npt.NDArray[np.intp]] = {}
_FEW_ALL_PAIRS = 4  # overlapping_pairs of up to this many modules: every pair, unfiltered
_FRACTIONS: dict[int, npt.NDArray[np.float64]] = {}  # samples -> the path fractions k / samples, (samples + 1, 1)


def _pair_indices(n: int) -> tuple[npt.NDArray[np.intp], npt.NDArray[np.intp]]:
    """np.triu_indices(n, k=1), made once per n (read-only: shared by every call)."""
    got = _PAIRS.get(n)
    if got is None:
        ii, jj = np.triu_indices(n, k=1)
        ii.setflags(write=False)
        jj.setflags(write=False)
        got = _PAIRS[n] = (ii, jj)
    return got


def _next_vertex(n: int, m: int) -> npt.NDArray[np.intp]:
    """For the vertices of an n-gon followed by an m-gon: the index of each one's next vertex
    (counterclockwise, within its own polygon), as np.roll(poly, -1) orders them."""
    got = _NEXT.get((n, m))
    if got is None:
        got = np.concatenate([np.roll(np.arange(n), -1), n + np.roll(np.arange(m), -1)])
        got.setflags(write=False)
        _NEXT[(n, m)] = got
    return got


def penetrations_mm(p: npt.NDArray[np.float64], q: npt.NDArray[np.float64]) -> npt.NDArray[np.float64]:
    """`penetration_mm` of K polygon pairs at once: p (K, N, 2), q (K, M, 2) -> (K,) [mm].

    Both polygons' vertices in one array: every edge normal (the separating axes) and every
    vertex's projection on every axis in a few whole-array operations (at a morph's few
    dozen pairs numpy's per-call overhead, not the arithmetic, is the cost). The same
    arithmetic as `penetration_mm` term by term (normal (−e_y, e_x)/|e|, projection
    x·n_x + y·n_y, extremes exact), so the same depths to the last bit."""
    return _sat_depths(np.concatenate([p, q], axis=1), p.shape[1], q.shape[1])


def _sat_depths(pq: npt.NDArray[np.float64], n: int, m: int) -> npt.NDArray[np.float64]:
    """penetrations_mm of pq (K, N+M, 2): each row an N-gon's vertices, then an M-gon's."""
    x, y = pq[..., 0], pq[..., 1]
    nxt = _next_vertex(n, m)
    ex, ey = x[:, nxt] - x, y[:, nxt] - y
    norm = np.sqrt(ey * ey + ex * ex)
    ax, ay = -ey / norm, ex / norm                         # (K, N+M) axes
    proj = ax[:, :, None] * x[:, None, :] + ay[:, :, None] * y[:, None, :]  # (K, axis, vertex)
    if n == m == 4:  # rhombi: elementwise extremes beat a reduction over a 4-long axis
        mx, mn = np.maximum, np.minimum
        p_max = mx(mx(proj[..., 0], proj[..., 1]), mx(proj[..., 2], proj[..., 3]))
        q_max = mx(mx(proj[..., 4], proj[..., 5]), mx(proj[..., 6], proj[..., 7]))
        p_min = mn(mn(proj[..., 0], proj[..., 1]), mn(proj[..., 2], proj[..., 3]))
        q_min = mn(mn(proj[..., 4], proj[..., 5]), mn(proj[..., 6], proj[..., 7]))
    else:
        pp, qq = proj[..., :n], proj[..., n:]
        p_max, q_max, p_min, q_min = pp.max(axis=2), qq.max(axis=2), pp.min(axis=2), qq.min(axis=2)
    overlap = np.minimum(p_max, q_max) - np.maximum(p_min, q_min)
    return overlap.min(axis=1)


def _outline_pair_depths(verts: npt.NDArray[np.float64], ks: npt.NDArray[np.intp],
                         i: npt.NDArray[np.intp], j: npt.NDArray[np.intp]) -> npt.NDArray[np.float64]:
    """penetrations_mm(verts[ks, i], verts[ks, j]) of outlines verts (S, N, 4, 2), gathered in
    one indexing step."""
    if not len(ks):
        return np.zeros(0)
    pq = verts[ks[:, None], np.stack([i, j], axis=1)]     # (K, 2, 4, 2)
    return _sat_depths(pq.reshape(len(ks), 8, 2), 4, 4)


def _near_pairs(centres: npt.NDArray[np.float64], moving: npt.NDArray[np.bool_] | None = None,
                first_all: bool = False, tested: npt.NDArray[np.bool_] | None = None,
                ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(sample, i, j) of the pairs i < j of S samples of N outlines (centres (S, N, 2)) whose
    centres are closer than two circumradii (each ≤ half the long diagonal < 2a); the other
    pairs cannot overlap. `moving` (N,): only the pairs with a moving module (in every sample
    but the first, with `first_all`). `tested` (one per pair i < j, np.triu_indices order):
    only those pairs."""
    ii, jj = _pair_indices(centres.shape[1])
    if tested is not None:
        ii, jj = ii[tested], jj[tested]
    if moving is not None and not first_all:
        keep = moving[ii] | moving[jj]
        ii, jj = ii[keep], jj[keep]
    diff = centres[:, jj] - centres[:, ii]
    near = np.hypot(diff[..., 0], diff[..., 1]) < EDGE_MM * 2.0  # (S, P)
    if moving is not None and first_all:
        near[1:] &= moving[ii] | moving[jj]
    ks, ps = np.nonzero(near)
    return ks, ii[ps], jj[ps]


def _near_pair_depths(verts: npt.NDArray[np.float64], centres: npt.NDArray[np.float64],
                      moving: npt.NDArray[np.bool_] | None = None,
                      ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Overlap depths of every near pair in S samples of N outlines, in one pass.

    verts (S, N, 4, 2), centres (S, N, 2): returns (sample, i, j, depth) arrays over the pairs
    i < j whose centres are closer than two circumradii (`_near_pairs`). `moving` (N,): only
    the pairs with a moving module.
    """
    ks, i, j = _near_pairs(centres, moving)
    return ks, i, j, _outline_pair_depths(verts, ks, i, j)


def overlapping_pairs(poses: Poses, tol_mm: float = 0.5) -> list[tuple[int, int, float]]:
    """Return (a, b, depth) for every pair of modules overlapping by more than tol_mm, sorted."""
    ids = poses.ids
    if len(ids) <= _FEW_ALL_PAIRS:
        # a few modules: every pair through the separating axes, no centre-distance filter
        # first (a pair it would leave out is millimetres apart: depth < 0, never reported)
        ii, jj = _pair_indices(len(ids))
        verts = poses.vertex_array
        depths = _sat_depths(np.concatenate((verts[ii], verts[jj]), axis=1), 4, 4)
    else:
        _, ii, jj, depths = _near_pair_depths(poses.vertex_array[None], poses.center_array[None])
    out = []
    for i, j, depth in zip(ii.tolist(), jj.tolist(), depths.tolist()):
        if depth > tol_mm:
            a, b = sorted((ids[i], ids[j]))
            out.append((a, b, depth))
    return sorted(out)


def check_morph_path(
    config: Configuration, thetas_from: Mapping[int, float], thetas_to: Mapping[int, float], *,
    samples: int = 40, tol_mm: float = 0.5, tree: KinematicTree | None = None, refine: int = 20,
    path: str = "theta", ignore: Collection[tuple[int, int]] = (),
) -> Collision | None:
    """Return the first collision on the path from thetas_from to thetas_to, or None.

    `path`: "theta", the straight θ path; "cable", every cable length moving linearly
    (mechanics.cable_path: what constant-speed winch servos drive). Modules missing from a
    mapping keep the configuration's θ. `ignore`: module pairs not tested (latched
    neighbours: off the straight θ path a strained loop shows as their overlap, which the
    loop-residual check measures). The fraction is refined by bisection between the last
    free sample and the first colliding one.
    """
    if path not in ("theta", "cable"):
        raise ValueError(f"path must be 'theta' or 'cable', got {path!r}")
    if samples < 1:
        raise ValueError(f"samples must be >= 1, got {samples}")
    tree = tree if tree is not None else KinematicTree.build(config)
    base = config.thetas()
    start, end = dict(base), dict(base)
    for src, dst in ((thetas_from, start), (thetas_to, end)):
        for m, th in src.items():
            if m not in base:
                raise UnknownModuleError(f"module {m!r} is not in the configuration")
            dst[m] = check_theta(m, th)
    a = np.array([start[m] for m in tree.order])
    b = np.array([end[m] for m in tree.order])
    return path_collision(tree, a, b, samples=samples, tol_mm=tol_mm, refine=refine, path=path,
                          ignore=ignore)


def path_collision(tree: KinematicTree, a: npt.NDArray[np.float64], b: npt.NDArray[np.float64], *,
                   samples: int = 40, tol_mm: float = 0.5, refine: int = 20, path: str = "theta",
                   ignore: Collection[tuple[int, int]] = ()) -> Collision | None:
    """`check_morph_path` of θ already checked: a, b the start and end θ of every module in the
    tree's BFS order (floats, each within the range: what check_morph_path makes of its
    mappings after checking them). The dry run calls it with θ it has range-checked itself."""
    if path not in ("theta", "cable"):
        raise ValueError(f"path must be 'theta' or 'cable', got {path!r}")

    def at(f: npt.ArrayLike) -> npt.NDArray[np.float64]:
        return cable_path(a, b, f) if path == "cable" else a + np.asarray(f) * (b - a)

    skip = frozenset(frozenset(pair) for pair in ignore)

    def hits(f: float) -> list[tuple[int, int, float]]:
        return [h for h in overlapping_pairs(tree.forward(at(f)), tol_mm) if frozenset(h[:2]) not in skip]

    s = _first_colliding_sample(tree, at, samples, tol_mm, skip)
    if s is None:
        return None
    if s == 0:
        ma, mb, depth = hits(0.0)[0]
        return Collision(ma, mb, 0.0, depth)
    lo, hi = (s - 1) / samples, s / samples
    for _ in range(refine):
        mid = 0.5 * (lo + hi)
        if hits(mid):
            hi = mid
        else:
            lo = mid
    ma, mb, depth = hits(hi)[0]
    return Collision(ma, mb, hi, depth)


def _first_colliding_sample(tree: KinematicTree, at: Callable[[npt.ArrayLike], npt.NDArray[np.float64]],
                            samples: int, tol_mm: float,
                            skip: frozenset[frozenset[int]] = frozenset()) -> int | None:
    """Index of the first of samples + 1 evenly spaced fractions of the path `at` (fractions
    (k, 1) -> θ (k, n)) with an overlap > tol_mm.

    Every sample in one vectorised pass (FK, centre distances, separating axes); the same
    verdict as `overlapping_pairs` sample by sample.
    """
    f = _FRACTIONS.get(samples)
    if f is None:
        f = _FRACTIONS[samples] = np.arange(samples + 1, dtype=float)[:, None] / samples
        f.setflags(write=False)
    n = len(tree.order)
    if n <= _FEW_MODULES:
        order = tree.order
        pairs = [(a, b) for a in range(n) for b in range(a + 1, n)
                 if frozenset((order[a], order[b])) not in skip]
        if len(pairs) <= _FEW_PAIRS:
            return _first_colliding_few(tree.vertices_batch(at(f)), pairs, samples, tol_mm)
    verts, centres = tree.outlines_batch(at(f))
    # Two modules that both keep their outline (their own θ and every ancestor's unchanged)
    # have the same relative pose, bit for bit, at every sample: their pair is decided by
    # sample 0. Samples 1.. only test the pairs in which one module moves; every sample's
    # pairs in one pass.
    moved = (verts != verts[:1]).any(axis=(0, 2, 3))
    # the skipped pairs (latched neighbours, in the dry run most near pairs) are left out
    # before their depths are computed, not after: the same verdict, less work
    tested = None
    if skip:
        n = len(tree.order)
        tested = np.ones(n * (n - 1) // 2, dtype=bool)
        index = tree._index
        for pair in skip:
            ends = sorted(index[m] for m in pair if m in index)
            if len(pair) == 2 and len(ends) == 2:
                a, b = ends
                tested[a * (2 * n - a - 1) // 2 + (b - a - 1)] = False  # (a, b)'s np.triu_indices position
    ks, i, j = _near_pairs(centres, moved, first_all=True, tested=tested)
    hit = ks[_outline_pair_depths(verts, ks, i, j) > tol_mm]
    return int(hit.min()) if len(hit) else None


_FEW_MODULES = 6  # up to this many modules the tested pairs are listed in plain Python
_FEW_PAIRS = 2  # ... and up to this many tested pairs go through the separating axes unfiltered
_SAMPLE_INDEX: dict[int, npt.NDArray[np.intp]] = {}  # samples -> arange(samples + 1)


def _first_colliding_few(verts: npt.NDArray[np.float64], pairs: list[tuple[int, int]],
                         samples: int, tol_mm: float) -> int | None:
    """`_first_colliding_sample` when at most _FEW_PAIRS module pairs (row indices a < b) are
    tested (at 3 modules with two latched pairs ignored, the dry run's usual case): every
    sample of a pair with a moving module (sample 0 of the others) through the separating
    axes, without the centre-distance filter first. The same verdict: a pair the filter leaves
    out (centres two circumradii apart or more) is separated by millimetres, its depth < 0 <
    tol_mm."""
    if not pairs:
        return None
    every = _SAMPLE_INDEX.get(samples)
    if every is None:
        every = _SAMPLE_INDEX[samples] = np.arange(samples + 1)
        every.setflags(write=False)
    if len(pairs) == 1:
        # one pair (the dry run's usual case at 3 modules): its outlines gathered in one step,
        # the arrays the loop below concatenates, and whether either moves in one comparison
        pq = verts[:, list(pairs[0])].reshape(len(verts), 8, 2)
        if not (pq != pq[:1]).any():
            pq, every = pq[:1], every[:1]
        hit = every[_sat_depths(pq, 4, 4) > tol_mm]
        return int(hit.min()) if len(hit) else None
    blocks, index = [], []
    for a, b in pairs:
        pa, pb = verts[:, a], verts[:, b]
        # the pair's relative pose changes only if one of them changes its outline
        moving = bool((pa != pa[:1]).any() or (pb != pb[:1]).any())
        rows = slice(None) if moving else slice(0, 1)
        blocks.append(np.concatenate((pa[rows], pb[rows]), axis=1))
        index.append(every if moving else every[:1])
    pq = blocks[0] if len(blocks) == 1 else np.concatenate(blocks)
    ks = index[0] if len(index) == 1 else np.concatenate(index)
    hit = ks[_sat_depths(pq, 4, 4) > tol_mm]
    return int(hit.min()) if len(hit) else None


def require_collision_free(
    config: Configuration, thetas_from: Mapping[int, float], thetas_to: Mapping[int, float], *,
    samples: int = 40, tol_mm: float = 0.5, tree: KinematicTree | None = None, refine: int = 20,
    path: str = "theta", ignore: Collection[tuple[int, int]] = (),
) -> None:
    """Raise CollisionError (naming the pair and fraction) if the path collides (the keyword
    arguments are check_morph_path's)."""
    hit = check_morph_path(config, thetas_from, thetas_to, samples=samples, tol_mm=tol_mm, tree=tree,
                           refine=refine, path=path, ignore=ignore)
    if hit is not None:
        raise CollisionError(
            f"modules {hit.module_a} and {hit.module_b} overlap by {hit.depth_mm:.1f} mm "
            f"at {hit.fraction:.3f} of the path"
        )
