"""The morph IK solver of the previous round, kept as the baseline of bench_kinematics and the tests.

`solve_morph_baseline` takes solve_morph's arguments (no warm start) and runs the same input
checks, variable selection, residual checks, unreachable explanation and overlap refusal as
ik.solve_morph; only the numeric core differs: Gauss–Newton restoration with a batched
forward-difference Jacobian, then first-order tangent steps toward θ_current, each followed by
a restoration and accepted only if it brings θ closer (see ik.py for the solver that replaced
it). Not for production use: it is 10–100x slower.
"""
from __future__ import annotations

from collections.abc import Iterable, Mapping

import numpy as np
import numpy.typing as npt

from .configuration import Configuration, Connection
from .constants import THETA_MAX, THETA_MIN
from .ik import _FEASIBLE, _MAX_STEP, MorphSolution, _bounded_step, _explain, _finish, _prepare, _Problem
from .tree import KinematicTree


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


def solve_morph_baseline(
    config: Configuration, connect: Connection, thetas: Mapping[int, float] | None = None, *,
    tol_mm: float = 0.1, tol_deg: float = 0.05, max_iter: int = 60,
    tree: KinematicTree | None = None, movable: Iterable[int] | None = None,
    allow_overlap: bool = False, overlap_tol_mm: float = 0.5,
) -> MorphSolution:
    """ik.solve_morph with the previous round's numeric core (same checks, same errors)."""
    tree, current, constraints, var_list = _prepare(config, connect, thetas, tree, movable)
    problem = _Problem(tree, constraints, var_list)
    theta0 = np.array([current[m] for m in tree.order])

    def numeric(p: _Problem, bounded: bool) -> npt.NDArray[np.float64]:
        return _solve(p, theta0, bounded=bounded, max_iter=max_iter)[0]

    th = numeric(problem, True)
    err_mm, err_deg = problem.errors(th)
    if err_mm >= tol_mm or err_deg >= tol_deg:
        raise _explain(problem, connect, constraints, err_mm, err_deg, numeric)
    return _finish(tree, connect, current, th, err_mm, err_deg, allow_overlap, overlap_tol_mm)
