"""Morph IK: θ values that close a new connection while every latched loop stays closed.

Solves  min |θ − θ_current|²  s.t.  r(θ) = 0,  THETA_MIN ≤ θ ≤ THETA_MAX  by Gauss–Newton
projection steps (min-norm least squares on the linearised constraints, finite-difference
Jacobian), clamping at the range limits (active set). r stacks, for the new connection and
every cut loop that shares a moving module, the midpoint offset [mm] and the deviation
from antiparallel [rad] scaled by a [mm]. Angles in rad, lengths in mm.
"""
from __future__ import annotations

import math
from collections.abc import Iterable, Mapping
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from .configuration import Configuration, Connection, check_theta
from .constants import A_MM, THETA_MAX, THETA_MIN
from .errors import EdgeAlreadyLatchedError, UnreachableError
from .tree import _C0, _C1, _DIR, KinematicTree

RANGE_LIMITS = "range limits"
CONFLICTING_LOOP = "conflicting loop"
CANNOT_MEET = "edges cannot meet"
NO_MOBILITY = "not in one loop"
OVERLAP = "closure overlaps"


@dataclass(frozen=True)
class MorphSolution:
    """IK result: full θ map [rad], modules whose θ changed, final residual (mm, deg)."""

    thetas: dict[int, float]
    moved: tuple[int, ...]
    residual_mm: float
    residual_deg: float


class _Problem:
    """Residual of a set of connections as a function of the θ of some modules."""

    def __init__(self, tree: KinematicTree, constraints: list[Connection], variables: list[int]) -> None:
        """Precompute the index arrays of the constrained edges."""
        self.tree = tree
        self.constraints = constraints
        self.var_idx = np.array([tree.index_of(m) for m in variables], dtype=np.intp)
        ia, ka, ib, kb = [], [], [], []
        for c in constraints:
            ia.append(tree.index_of(c.module_a))
            ka.append(tree.tree_edge_of(c.module_a, c.edge_a))
            ib.append(tree.index_of(c.module_b))
            kb.append(tree.tree_edge_of(c.module_b, c.edge_b))
        self.ia, self.ib = np.array(ia, dtype=np.intp), np.array(ib, dtype=np.intp)
        ka_, kb_ = np.array(ka), np.array(kb)
        self.c0a, self.c1a, self.da, self.oa = _C0[ka_], _C1[ka_], _DIR[ka_], ka_ % 2 == 1
        self.c0b, self.c1b, self.db, self.ob = _C0[kb_], _C1[kb_], _DIR[kb_], kb_ % 2 == 1
        self.odd = tree._odd_e0

    def edges(self, theta_all: npt.NDArray[np.float64]) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Return (mid_a, dir_a, mid_b, dir_b) as complex numbers in the base frame; θ (N,) or (batch, N)."""
        sigma = np.where(self.odd, np.pi - theta_all, theta_all)
        u, z = self.tree._compose(sigma)
        w = np.exp(1j * sigma)
        wa, wb = w[..., self.ia], w[..., self.ib]
        mid_a = z[..., self.ia] + u[..., self.ia] * (self.c0a + self.c1a * A_MM * wa)
        mid_b = z[..., self.ib] + u[..., self.ib] * (self.c0b + self.c1b * A_MM * wb)
        dir_a = u[..., self.ia] * self.da * np.where(self.oa, wa, 1.0)
        dir_b = u[..., self.ib] * self.db * np.where(self.ob, wb, 1.0)
        return mid_a, dir_a, mid_b, dir_b

    def residual(self, theta_all: npt.NDArray[np.float64]) -> npt.NDArray[np.float64]:
        """Return the stacked residual [dx, dy, a·dφ] per constraint [mm]; θ (N,) or (batch, N)."""
        mid_a, dir_a, mid_b, dir_b = self.edges(theta_all)
        dpos = mid_a - mid_b
        dang = np.angle(dir_a / (-dir_b))
        out = np.stack([dpos.real, dpos.imag, A_MM * dang], axis=-1)
        return out.reshape(out.shape[:-2] + (-1,))

    def errors(self, theta_all: npt.NDArray[np.float64]) -> tuple[float, float]:
        """Return the worst midpoint distance [mm] and antiparallel error [deg]."""
        mid_a, dir_a, mid_b, dir_b = self.edges(theta_all)
        return float(np.max(np.abs(mid_a - mid_b))), float(np.degrees(np.max(np.abs(np.angle(dir_a / (-dir_b))))))

    def jacobian(self, theta_all: npt.NDArray[np.float64], r0: npt.NDArray[np.float64], cols: npt.NDArray[np.intp]) -> npt.NDArray[np.float64]:
        """Return dr/dθ for the variable columns `cols` (indices into var_idx): forward differences, one batch."""
        h = 1e-7
        batch = np.repeat(theta_all[None, :], cols.size, axis=0)
        batch[np.arange(cols.size), self.var_idx[cols]] += h
        return ((self.residual(batch) - r0) / h).T


def _influencing_modules(tree: KinematicTree, c: Connection) -> set[int]:
    """Return the modules whose θ changes the relative pose of the two edges of c."""
    return set(tree.path(c.module_a, c.module_b))


def _step(jac: npt.NDArray[np.float64], r: npt.NDArray[np.float64], e: npt.NDArray[np.float64],
          fixed_d: npt.NDArray[np.float64] | None, fixed: npt.NDArray[np.bool_]) -> npt.NDArray[np.float64]:
    """Return d minimising |d − e| s.t. J d = −r, with d[fixed] = fixed_d[fixed]."""
    d = np.zeros_like(e)
    rhs = -r.copy()
    if fixed_d is not None and fixed.any():
        d[fixed] = fixed_d[fixed]
        rhs -= jac[:, fixed] @ d[fixed]
    free = ~fixed
    if free.any():
        jf = jac[:, free]
        corr, *_ = np.linalg.lstsq(jf, rhs - jf @ e[free], rcond=1e-6)
        d[free] = e[free] + corr
    return d


_MAX_STEP = math.radians(15.0)  # per Gauss–Newton step, keeps the linearisation honest
_FEASIBLE = 1e-8  # |r| [mm] counted as on the constraint manifold


def _bounded_step(jac: npt.NDArray[np.float64], r: npt.NDArray[np.float64], e: npt.NDArray[np.float64],
                  cur: npt.NDArray[np.float64], fixed: npt.NDArray[np.bool_], bounded: bool) -> npt.NDArray[np.float64]:
    """Return _step's d, fixing (at the bound) every variable the step would push out of range."""
    fixed = fixed.copy()
    to_bound = np.zeros_like(cur)
    d = _step(jac, r, e, to_bound, fixed)
    if bounded:
        for _guard in range(cur.size):
            nxt = cur + d
            out = ((nxt < THETA_MIN - 1e-12) | (nxt > THETA_MAX + 1e-12)) & ~fixed
            if not out.any():
                break
            fixed |= out
            to_bound = np.where(fixed, np.clip(nxt, THETA_MIN, THETA_MAX) - cur, 0.0)
            d = _step(jac, r, e, to_bound, fixed)
    return d


def _restore(problem: _Problem, th: npt.NDArray[np.float64], bounded: bool, iters: int = 30,
             ) -> tuple[npt.NDArray[np.float64], bool]:
    """Return θ pulled onto r = 0 by min-norm Gauss–Newton steps, and whether it got there."""
    var = problem.var_idx
    cols = np.arange(var.size)
    th = th.copy()
    for _ in range(iters):
        r = problem.residual(th)
        if float(np.linalg.norm(r)) < _FEASIBLE:
            return th, True
        jac = problem.jacobian(th, r, cols)
        cur = th[var]
        d = _bounded_step(jac, r, np.zeros_like(cur), cur, np.zeros(var.size, dtype=bool), bounded)
        big = float(np.max(np.abs(d))) if d.size else 0.0
        if big > _MAX_STEP:
            d *= _MAX_STEP / big
        th[var] = cur + d
        if bounded:
            th[var] = np.clip(th[var], THETA_MIN, THETA_MAX)
        if big < 1e-13:
            break
    return th, float(np.linalg.norm(problem.residual(th))) < _FEASIBLE


def _solve(problem: _Problem, theta0: npt.NDArray[np.float64], bounded: bool, max_iter: int,
           ) -> tuple[npt.NDArray[np.float64], float]:
    """Return (θ in BFS order, |r|): feasibility by Gauss–Newton, then tangent steps toward θ0.

    Each tangent step (the part of θ0 − θ in the null space of the constraint Jacobian,
    range-limited) is followed by a restoration onto r = 0 and accepted only if it brings θ
    closer to θ0 (step halving otherwise): the first-order optimality of the closest point.
    """
    var = problem.var_idx
    cols = np.arange(var.size)
    th, ok = _restore(problem, theta0, bounded)
    if not ok:
        return th, float(np.linalg.norm(problem.residual(th)))
    dist = float(np.linalg.norm(th[var] - theta0[var]))
    for _ in range(max_iter):
        r = problem.residual(th)
        jac = problem.jacobian(th, r, cols)
        cur = th[var]
        e = theta0[var] - cur
        fixed = np.zeros(var.size, dtype=bool)
        if bounded:
            fixed = ((cur <= THETA_MIN + 1e-12) & (e < 0)) | ((cur >= THETA_MAX - 1e-12) & (e > 0))
        t = _bounded_step(jac, np.zeros_like(r), e, cur, fixed, bounded)
        t[fixed] = 0.0
        if float(np.max(np.abs(t))) < 1e-7:  # rad (6e-6°): closer than the FD Jacobian can tell
            break
        alpha, accepted = 1.0, False
        for _halving in range(12):
            cand = th.copy()
            cand[var] = cur + alpha * t
            if bounded:
                cand[var] = np.clip(cand[var], THETA_MIN, THETA_MAX)
            cand, ok = _restore(problem, cand, bounded, iters=10)
            new_dist = float(np.linalg.norm(cand[var] - theta0[var]))
            if ok and new_dist < dist - 1e-12:
                th, dist, accepted = cand, new_dist, True
                break
            alpha *= 0.5
        if not accepted:
            break
    return th, float(np.linalg.norm(problem.residual(th)))


def solve_morph(
    config: Configuration, connect: Connection, thetas: Mapping[int, float] | None = None, *,
    tol_mm: float = 0.1, tol_deg: float = 0.05, max_iter: int = 60,
    tree: KinematicTree | None = None, movable: Iterable[int] | None = None,
    allow_overlap: bool = False, overlap_tol_mm: float = 0.5,
) -> MorphSolution:
    """Return θ [rad] (in range, closest to the current ones) that bring connect's two edges together.

    Every latched loop through a moving module stays closed. thetas: current θ (default:
    the configuration's). movable: only these modules may change θ (default: every module
    on the loops involved). A solution whose outlines overlap (deeper than overlap_tol_mm)
    is refused unless allow_overlap. Raises UnreachableError with the reason (`.reason`), or the
    configuration's typed errors for bad input (unknown module/edge, edge already latched).
    """
    config.validate()
    for module, edge in connect.ends():
        config.require_module(module)
        other = config.connection_at(module, edge)
        if other is not None:
            raise EdgeAlreadyLatchedError(f"module {module} edge {edge} is already latched ({other})")
    current = config.thetas()
    if thetas is not None:
        for mid, th in thetas.items():
            config.require_module(mid)
            current[mid] = check_theta(mid, th)
    tree = tree if tree is not None else KinematicTree.build(config)
    variables = _influencing_modules(tree, connect)
    constraints = [connect]
    pending = list(tree.cut_connections)
    changed = True
    while changed:
        changed = False
        for c in list(pending):
            infl = _influencing_modules(tree, c)
            if infl & variables:
                variables |= infl
                constraints.append(c)
                pending.remove(c)
                changed = True
    if movable is not None:
        allowed = set(movable)
        for m in allowed:
            config.require_module(m)
        variables &= allowed
    var_list = [m for m in tree.order if m in variables]
    if not var_list:
        raise UnreachableError(f"{connect}: {NO_MOBILITY}: no movable module lies on the loop it closes",
                               reason=NO_MOBILITY)
    problem = _Problem(tree, constraints, var_list)
    theta0 = np.array([current[m] for m in tree.order])
    th, _ = _solve(problem, theta0, bounded=True, max_iter=max_iter)
    err_mm, err_deg = problem.errors(th)
    if err_mm >= tol_mm or err_deg >= tol_deg:
        raise _explain(problem, theta0, connect, constraints, err_mm, err_deg, max_iter)
    result = dict(current)
    for m, v in zip(tree.order, th):
        result[m] = float(min(max(v, THETA_MIN), THETA_MAX))
    if not allow_overlap:
        # a loop can also close winding twice around a vertex (e.g. 6 x 120°): not a real pose;
        # pairs that keep their relative pose (overlapping or not already) are not the morph's doing
        from .collision import overlapping_pairs

        p_new = tree.forward(result)
        hits = overlapping_pairs(p_new, overlap_tol_mm)
        if hits:
            p_now = tree.forward(current)

            def moved_apart(a: int, b: int) -> bool:
                rel_now = np.linalg.inv(p_now.frame(a)) @ p_now.frame(b)
                rel_new = np.linalg.inv(p_new.frame(a)) @ p_new.frame(b)
                return not np.allclose(rel_now, rel_new, atol=1e-6)

            hits = [h for h in hits if moved_apart(h[0], h[1])]
        if hits:
            a, b, depth = hits[0]
            raise UnreachableError(
                f"{connect}: {OVERLAP}: the closest closure puts modules {a} and {b} "
                f"{depth:.1f} mm into each other", reason=OVERLAP)
    moved = tuple(m for m in tree.order if abs(result[m] - current[m]) > 1e-9)
    return MorphSolution(result, moved, err_mm, err_deg)


def _explain(problem: _Problem, theta0: npt.NDArray[np.float64], connect: Connection,
             constraints: list[Connection], err_mm: float, err_deg: float, max_iter: int) -> UnreachableError:
    """Build the UnreachableError saying why the bounded solve failed."""
    tree = problem.tree
    th_u, _ = _solve(problem, theta0, bounded=False, max_iter=max_iter)
    u_mm, u_deg = problem.errors(th_u)
    loops = constraints[1:]
    if u_mm < 1e-3 and u_deg < 1e-3:
        out = [(tree.order[i], math.degrees(th_u[i])) for i in problem.var_idx
               if not THETA_MIN - 1e-9 <= th_u[i] <= THETA_MAX + 1e-9]
        if out:
            detail = ", ".join(f"module {m} would need θ = {deg:.1f}°" for m, deg in out)
            return UnreachableError(
                f"{connect}: {RANGE_LIMITS}: {detail} (range [{math.degrees(THETA_MIN):.0f}°, {math.degrees(THETA_MAX):.0f}°])",
                reason=RANGE_LIMITS)
    if loops:
        # can the new connection close if the loops were free to open?
        alone = _Problem(tree, [connect], [tree.order[i] for i in problem.var_idx])
        th_a, _ = _solve(alone, theta0, bounded=True, max_iter=max_iter)
        a_mm, a_deg = alone.errors(th_a)
        if a_mm < 1e-3 and a_deg < 1e-3:
            return UnreachableError(
                f"{connect}: {CONFLICTING_LOOP}: closing it would open the latched loop(s) "
                f"{', '.join(str(c) for c in loops)} (best residual {err_mm:.2f} mm, {err_deg:.2f}°)",
                reason=CONFLICTING_LOOP)
    return UnreachableError(
        f"{connect}: {CANNOT_MEET} by folding modules {sorted(tree.order[i] for i in problem.var_idx)} "
        f"within the range limits (closest: {err_mm:.2f} mm, {err_deg:.2f}°)", reason=CANNOT_MEET)
