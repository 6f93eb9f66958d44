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


def _unit_normals(polys: npt.NDArray[np.float64]) -> npt.NDArray[np.float64]:
    """Unit edge normals (K, N, 2) of K convex polygons (K, N, 2)."""
    edges = np.roll(polys, -1, axis=1) - polys
    normals = np.stack([-edges[..., 1], edges[..., 0]], axis=-1)
    return normals / np.linalg.norm(normals, axis=-1, keepdims=True)


def penetrations_mm(p: npt.NDArray[np.float64], q: npt.NDArray[np.float64]) -> npt.NDArray[np.float64]:
    """`penetration_mm` of K polygon pairs at once: p (K, N, 2), q (K, M, 2) -> (K,) [mm]."""
    axes = np.concatenate([_unit_normals(p), _unit_normals(q)], axis=1)  # (K, N+M, 2)
    pp = np.einsum("kvd,kad->kva", p, axes)
    qq = np.einsum("kvd,kad->kva", q, axes)
    overlap = np.minimum(pp.max(axis=1), qq.max(axis=1)) - np.maximum(pp.min(axis=1), qq.min(axis=1))
    return overlap.min(axis=1)


def _near_pair_depths(verts: npt.NDArray[np.float64], centres: npt.NDArray[np.float64],
                      moving: npt.NDArray[np.bool_] | None = None,
                      ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Overlap depths of every near pair in S samples of N outlines, in one pass.

    verts (S, N, 4, 2), centres (S, N, 2): returns (sample, i, j, depth) arrays over the pairs
    i < j whose centres are closer than two circumradii (each ≤ half the long diagonal < 2a);
    the other pairs cannot overlap. `moving` (N,): only the pairs with a moving module.
    """
    n = verts.shape[1]
    ii, jj = np.triu_indices(n, k=1)
    if moving is not None:
        keep = moving[ii] | moving[jj]
        ii, jj = ii[keep], jj[keep]
    d = np.hypot(*np.moveaxis(centres[:, jj] - centres[:, ii], -1, 0))  # (S, P)
    ks, ps = np.nonzero(d < EDGE_MM * 2.0)
    i, j = ii[ps], jj[ps]
    depth = penetrations_mm(verts[ks, i], verts[ks, j]) if len(ks) else np.zeros(0)
    return ks, i, j, depth


def overlapping_pairs(poses: Poses, tol_mm: float = 0.5) -> list[tuple[int, int, float]]:
    """Return (a, b, depth) for every pair of modules overlapping by more than tol_mm, sorted."""
    ids = poses.ids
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
    f = np.arange(samples + 1, dtype=float)[:, None] / samples
    verts, centres = tree.outlines_batch(at(f))
    # Two modules that both keep their outline (their own θ and every ancestor's unchanged)
    # have the same relative pose, bit for bit, at every sample: their pair is decided by
    # sample 0. Samples 1.. only test the pairs in which one module moves.
    moved = (verts != verts[:1]).any(axis=(0, 2, 3))
    ks, i, j, depth = _near_pair_depths(verts[:1], centres[:1])
    if moved.any() and samples > 0:
        ks1, i1, j1, depth1 = _near_pair_depths(verts[1:], centres[1:], moved)
        ks, i, j, depth = (np.concatenate([ks, ks1 + 1]), np.concatenate([i, i1]),
                           np.concatenate([j, j1]), np.concatenate([depth, depth1]))
    over = depth > tol_mm
    if skip and over.any():
        order = tree.order
        over[over] = [frozenset((order[a], order[b])) not in skip for a, b in zip(i[over], j[over])]
    hit = ks[over]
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
