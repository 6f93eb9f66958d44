"""Morph IK: θ values that close a new connection while every latched loop stays closed.

Solves  min |θ − θ_current|²  s.t.  r(θ) = 0,  THETA_MIN ≤ θ ≤ THETA_MAX. r stacks, for the
new connection and every cut loop that shares a moving module, the midpoint offset [mm] and
the deviation from antiparallel [rad] scaled by a [mm]. Angles in rad, lengths in mm.

Two solvers, tried in this order:
* closed form, for a loop of modules that all pivot about one shared vertex (the paper's
  3-module experiment, vertex rings): the loop closes iff the interior angles at that vertex
  sum to 2πk, a hyperplane in θ; the closest point of hyperplane ∩ box is
  θ = clip(θ_current + λ·l) with λ from the piecewise-linear, monotone sum (exact);
* otherwise a Newton–SQP solver on an exact model of r: every edge midpoint offset is a sum
  of c·e^{i s·θ} with s ∈ {−1, 0, 1}^n (σ = θ or π − θ, frames compose by multiplying unit
  complex numbers), every direction error is linear in θ, so r, its Jacobian and the
  Hessian of λᵀr come from one matrix product and one exp per evaluation. Gauss–Newton
  restoration onto r = 0, then null-space Newton steps on the Lagrangian (quadratic
  convergence; range limits by an active set), each restored and accepted if θ gets closer.
The previous round's finite-difference solver is `ik_baseline.solve_morph_baseline`.
"""
from __future__ import annotations

import cmath
import math
from collections.abc import Callable, Iterable, Iterator, Mapping
from dataclasses import dataclass
from functools import cached_property

import numpy as np
import numpy.typing as npt

from .configuration import Configuration, Connection, check_theta
from .constants import A_MM, THETA_MAX, THETA_MIN
from .errors import EdgeAlreadyLatchedError, UnreachableError
from .tree import _C0, _C1, _DIR, KinematicTree, Poses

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
        self.odd = tree._odd_e0
        # both ends of every constraint in one array (errors_at: one pass instead of two), made
        # from the index lists directly: the same numbers as the per-end arrays concatenated
        # (c1·a·w is (c1·a)·w as written, u·dir·(w or 1) in that order); the per-end arrays
        # (`edges`, the numeric solver) are views or lookups made on first use
        self._n = len(constraints)
        self._i2 = np.array(ia + ib, dtype=np.intp)
        self._k2 = k2 = np.array(ka + kb)
        self._c02 = _C0[k2]
        self._c1a2 = _C1[k2] * A_MM
        self._d2 = _DIR[k2]
        self._o2 = k2 % 2 == 1

    @cached_property
    def ia(self) -> npt.NDArray[np.intp]:
        return self._i2[: self._n]

    @cached_property
    def ib(self) -> npt.NDArray[np.intp]:
        return self._i2[self._n:]

    @cached_property
    def c0a(self) -> npt.NDArray[np.float64]:
        return self._c02[: self._n]

    @cached_property
    def c0b(self) -> npt.NDArray[np.float64]:
        return self._c02[self._n:]

    @cached_property
    def c1a(self) -> npt.NDArray[np.float64]:
        return _C1[self._k2[: self._n]]

    @cached_property
    def c1b(self) -> npt.NDArray[np.float64]:
        return _C1[self._k2[self._n:]]

    @cached_property
    def da(self) -> npt.NDArray[np.float64]:
        return self._d2[: self._n]

    @cached_property
    def db(self) -> npt.NDArray[np.float64]:
        return self._d2[self._n:]

    @cached_property
    def oa(self) -> npt.NDArray[np.bool_]:
        return self._o2[: self._n]

    @cached_property
    def ob(self) -> npt.NDArray[np.bool_]:
        return self._o2[self._n:]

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

    def errors_at(self, poses: Poses) -> tuple[float, float]:
        """errors() from an FK already computed (the poses the overlap check uses)."""
        i2, n = self._i2, self._n
        w = poses._w[i2]  # np.exp(1j * poses.sigma_array), made by the FK already
        u = poses.u[i2]
        mid = poses.z[i2] + u * (self._c02 + self._c1a2 * w)
        dirs = u * self._d2 * np.where(self._o2, w, 1.0)
        return (float(np.abs(mid[:n] - mid[n:]).max()),
                float(np.degrees(np.abs(np.angle(dirs[:n] / (-dirs[n:]))).max())))

    def jacobian(self, theta_all: npt.NDArray[np.float64], r0: npt.NDArray[np.float64],
                 cols: npt.NDArray[np.intp]) -> npt.NDArray[np.float64]:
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
    return _bounded(lambda f, to_bound: _step(jac, r, e, to_bound, f), cur, bounded, fixed)


# -- the exact model: r(θ) as sums of complex exponentials -------------------------------------
_Mono = tuple[complex, dict[int, int]]  # c·e^{i Σ s_j x_j}: (c, {variable position j: s_j})


def _mul(p: _Mono, q: _Mono) -> _Mono:
    """Return the product of two monomials."""
    s = dict(p[1])
    for j, v in q[1].items():
        s[j] = s.get(j, 0) + v
    return p[0] * q[0], s


class _Model:
    """r(x) for x = θ of the variable modules (the others held at θ_current), exactly.

    Per constraint: P = mid_a − mid_b = Σ_k coef_k·e^{i S_k·x} (the path's frames composed as
    unit complex numbers from the tree path's common ancestor, turned into the base frame by
    the ancestor's rotation) and D = dir_a/(−dir_b) = e^{i(L·x + c)}. Rows as _Problem.residual.
    """

    def __init__(self, tree: KinematicTree, constraints: list[Connection], variables: list[int],
                 theta: npt.NDArray[np.float64]) -> None:
        """Expand the monomials of every constraint; theta: θ of every module in BFS order."""
        self.n = len(variables)
        pos = {m: j for j, m in enumerate(variables)}
        k_idx = tree._k_idx

        def w(m: int) -> _Mono:  # e^{iσ_m}; σ = θ (even E0) or π − θ (odd E0)
            odd = tree.e0_edge[m] % 2 == 1
            if m in pos:
                return (-1.0 + 0j, {pos[m]: -1}) if odd else (1.0 + 0j, {pos[m]: 1})
            th = float(theta[tree.index_of(m)])
            return cmath.exp(1j * (math.pi - th if odd else th)), {}

        def frame(down: list[int]) -> tuple[_Mono, list[_Mono]]:  # (u, z) of down[-1] in down[0]'s frame
            u: _Mono = (1.0 + 0j, {})
            z: list[_Mono] = []
            for p, child in zip(down, down[1:]):
                k = int(k_idx[tree.index_of(child)])
                wp = w(p)
                if _C0[k]:
                    z.append((u[0] * _C0[k], u[1]))
                z.append(_mul((u[0] * _C1[k] * A_MM, u[1]), wp))
                u = _mul((u[0] * -_DIR[k], u[1]), wp if k % 2 else (1.0 + 0j, {}))
            return u, z

        def edge(down: list[int], module: int, phys: int) -> tuple[list[_Mono], _Mono]:  # midpoint, direction
            u, z = frame(down)
            k = tree.tree_edge_of(module, phys)
            wm = w(module)
            mid = list(z)
            if _C0[k]:
                mid.append((u[0] * _C0[k], u[1]))
            mid.append(_mul((u[0] * _C1[k] * A_MM, u[1]), wm))
            return mid, _mul((u[0] * _DIR[k], u[1]), wm if k % 2 else (1.0 + 0j, {}))

        rows_s: list[list[float]] = []
        coef: list[complex] = []
        group: list[int] = []
        lin = np.zeros((len(constraints), self.n))
        off = np.zeros(len(constraints))
        for ci, c in enumerate(constraints):
            to_a = list(reversed(tree.path_to_root(c.module_a)))
            to_b = list(reversed(tree.path_to_root(c.module_b)))
            n_common = 0
            while n_common < min(len(to_a), len(to_b)) and to_a[n_common] == to_b[n_common]:
                n_common += 1
            u_lca, _ = frame(to_a[:n_common])
            mid_a, dir_a = edge(to_a[n_common - 1:], c.module_a, c.edge_a)
            mid_b, dir_b = edge(to_b[n_common - 1:], c.module_b, c.edge_b)
            terms: dict[tuple[tuple[int, int], ...], complex] = {}
            for sign, mids in ((1.0, mid_a), (-1.0, mid_b)):
                for m in mids:
                    cm, s = _mul(u_lca, m)
                    key = tuple(sorted((j, v) for j, v in s.items() if v))
                    terms[key] = terms.get(key, 0j) + sign * cm
            for key, cm in terms.items():
                if abs(cm) < 1e-12:
                    continue
                row = [0.0] * self.n
                for j, v in key:
                    row[j] = float(v)
                rows_s.append(row)
                coef.append(cm)
                group.append(ci)
            for j, v in dir_a[1].items():
                lin[ci, j] += v
            for j, v in dir_b[1].items():
                lin[ci, j] -= v
            off[ci] = cmath.phase(dir_a[0] / -dir_b[0])
        self.S = np.array(rows_s, dtype=float).reshape(len(coef), self.n)
        self.coef = np.array(coef, dtype=complex)
        self.G = np.zeros((len(constraints), len(coef)))
        self.G[group, np.arange(len(coef))] = 1.0
        self.L = lin
        self.off = off
        self.m = 3 * len(constraints)
        self.n_mono = len(coef)
        self.SL = np.vstack([self.S, lin])
        self.off_pi = off + math.pi

    def residual(self, x: npt.NDArray[np.float64]) -> tuple[npt.NDArray[np.float64], npt.NDArray[np.complex128]]:
        """Return r(x) (3 rows per constraint, as _Problem.residual) and the monomial values."""
        ph = self.SL @ x  # the monomials' phases, then the direction errors' angles
        e = self.coef * np.exp(1j * ph[: self.n_mono])
        p = self.G @ e
        out = np.empty((p.size, 3))
        out[:, 0] = p.real
        out[:, 1] = p.imag
        out[:, 2] = A_MM * ((ph[self.n_mono:] + self.off_pi) % (2.0 * math.pi) - math.pi)
        return out.ravel(), e

    def jacobian(self, e: npt.NDArray[np.complex128]) -> npt.NDArray[np.float64]:
        """Return dr/dx (m, n) from the monomial values of `residual`."""
        jp = (self.G * (1j * e)) @ self.S
        out = np.empty((self.G.shape[0], 3, self.n))
        out[:, 0] = jp.real
        out[:, 1] = jp.imag
        out[:, 2] = A_MM * self.L
        return out.reshape(self.m, self.n)

    def hessian(self, e: npt.NDArray[np.complex128], lam: npt.NDArray[np.float64]) -> npt.NDArray[np.float64]:
        """Return Σ_i λ_i ∇²r_i (the direction rows are linear: no share)."""
        lam3 = lam.reshape(-1, 3)
        mu = (lam3[:, 0] - 1j * lam3[:, 1]) @ self.G  # per monomial: Re(μ e) = λx·Re e + λy·Im e
        wts = (mu * e).real
        return -(self.S.T * wts) @ self.S


_RESTORE_RCOND = 1e-6  # as the baseline's lstsq: which restorations fail decides the unreachable reason


def _newton_step(model: _Model, x: npt.NDArray[np.float64], x0: npt.NDArray[np.float64],
                 r: npt.NDArray[np.float64], jac: npt.NDArray[np.float64], e: npt.NDArray[np.complex128],
                 fixed: npt.NDArray[np.bool_], d_fixed: npt.NDArray[np.float64], newton: bool,
                 rcond: float = 1e-10) -> npt.NDArray[np.float64]:
    """Return the SQP step d: J d = −r (min-norm), d[fixed] = d_fixed, and in J's null space the
    Newton step of ½|x + d − x0|² + λᵀr(x + d) (first order if the reduced Hessian is not
    positive definite, or if not `newton`)."""
    if not fixed.any():
        return _newton_free(model, x, x0, r, jac, e, newton, rcond)
    d = np.where(fixed, d_fixed, 0.0)
    free = ~fixed
    if not free.any():
        return d
    jf = jac[:, free]
    rhs = -r - jac[:, fixed] @ d[fixed] if fixed.any() else -r
    u, s, vt = np.linalg.svd(jf, full_matrices=True)
    k = int(np.count_nonzero(s > rcond * s[0])) if s.size and s[0] > 0 else 0
    uk, sk, vk = u[:, :k], s[:k], vt[:k]
    p = vk.T @ ((uk.T @ rhs) / sk)
    z = vt[k:].T
    if z.shape[1] == 0:
        d[free] = p
        return d
    g = (x - x0)[free]
    y = None
    if newton:
        lam = -uk @ ((vk @ g) / sk)
        hess = model.hessian(e, lam)
        hess[np.diag_indices_from(hess)] += 1.0
        hff = hess[np.ix_(free, free)]
        grad = g + hff @ p
        if fixed.any():
            grad = grad + hess[np.ix_(free, fixed)] @ d[fixed]
        # the reduced Hessian of the Lagrangian; not clearly positive definite (a saddle, or a
        # valley of almost equally close points): first-order step instead
        q, vecs = np.linalg.eigh(z.T @ hff @ z)
        if float(q[0]) > 1e-2:
            y = -(vecs @ ((vecs.T @ (z.T @ grad)) / q))
    if y is None:
        y = -(z.T @ (g + p))
    d[free] = p + z @ y
    return d


def _newton_free(model: _Model, x: npt.NDArray[np.float64], x0: npt.NDArray[np.float64],
                 r: npt.NDArray[np.float64], jac: npt.NDArray[np.float64], e: npt.NDArray[np.complex128],
                 newton: bool, rcond: float) -> npt.NDArray[np.float64]:
    """_newton_step with no variable held (the common case, without the index juggling)."""
    u, s, vt = np.linalg.svd(jac, full_matrices=True)
    k = int(np.count_nonzero(s > rcond * s[0])) if s.size and s[0] > 0 else 0
    uk, sk, vk = u[:, :k], s[:k], vt[:k]
    p = vk.T @ ((uk.T @ -r) / sk)
    if k >= x.size:
        return p
    z = vt[k:].T
    g = x - x0
    if newton:
        hess = model.hessian(e, -uk @ ((vk @ g) / sk))
        hess.flat[:: x.size + 1] += 1.0
        zt = z.T
        q, vecs = np.linalg.eigh(zt @ hess @ z)
        if float(q[0]) > 1e-2:
            return p - z @ (vecs @ ((vecs.T @ (zt @ (g + hess @ p))) / q))
    return p - z @ (z.T @ g)


def _bounded(step: Callable[[npt.NDArray[np.bool_], npt.NDArray[np.float64]], npt.NDArray[np.float64]],
             x: npt.NDArray[np.float64], bounded: bool,
             fixed: npt.NDArray[np.bool_] | None = None) -> npt.NDArray[np.float64]:
    """Return step(fixed, d_fixed), fixing at the bound every variable it would push out of range
    (besides those already `fixed`, whose d_fixed stays 0)."""
    fixed = np.zeros(x.size, dtype=bool) if fixed is None else fixed.copy()
    d_fixed = np.zeros_like(x)
    d = step(fixed, d_fixed)
    if bounded:
        for _guard in range(x.size):
            nxt = x + d
            out = ((nxt < THETA_MIN - 1e-12) | (nxt > THETA_MAX + 1e-12)) & ~fixed
            if not out.any():
                break
            fixed |= out
            d_fixed = np.where(fixed, np.clip(nxt, THETA_MIN, THETA_MAX) - x, 0.0)
            d = step(fixed, d_fixed)
    return d


def _fast_restore(model: _Model, x: npt.NDArray[np.float64], bounded: bool, iters: int = 30,
                  rcond: float = _RESTORE_RCOND) -> tuple[npt.NDArray[np.float64], bool]:
    """Return x pulled onto r = 0 by min-norm Gauss–Newton steps (exact Jacobian), and whether it got there.

    Gives up early once |r| has stalled for four steps (a least-squares point off r = 0: the
    edges cannot meet from here), which is where unreachable morphs spent their time.
    """
    norms: list[float] = []
    prev: npt.NDArray[np.float64] | None = None
    slow = 0  # consecutive full (unclamped) steps that did not even shrink |r| by 30 %
    clamped = True
    for it in range(iters):
        r, e = model.residual(x)
        norm = float(np.linalg.norm(r))
        if norm < _FEASIBLE:
            return x, True
        norms.append(norm)
        if it >= 4 and norm > 0.999 * norms[it - 4]:
            return x, False
        if it >= 1 and not clamped:
            slow = slow + 1 if norm > 0.7 * norms[it - 1] else 0
            if slow >= 3:  # converging linearly onto a least-squares point off r = 0
                return x, False
        d = _gn_step(model.jacobian(e), r, x, bounded, rcond)
        big = float(np.max(np.abs(d))) if d.size else 0.0
        if prev is not None and big > 0.0:
            # halving steps in one direction: converging onto a singular point of r = 0 (a
            # double root), where Gauss–Newton is linear; the double step lands on it
            ratio = big / float(np.max(np.abs(prev)))
            if 0.4 < ratio < 0.6 and float(d @ prev) > 0.99 * float(np.linalg.norm(d) * np.linalg.norm(prev)):
                d = 2.0 * d
                big *= 2.0
        prev = d
        clamped = big > _MAX_STEP
        if clamped:
            d = d * (_MAX_STEP / big)
        x = x + d
        if bounded:
            x = np.clip(x, THETA_MIN, THETA_MAX)
        if big < 1e-13:
            break
    return x, float(np.linalg.norm(model.residual(x)[0])) < _FEASIBLE


def _min_norm(jac: npt.NDArray[np.float64], rhs: npt.NDArray[np.float64], rcond: float) -> npt.NDArray[np.float64]:
    """Return the min-norm least-squares d of jac·d = rhs (singular values below rcond·s_max dropped)."""
    return np.asarray(np.linalg.lstsq(jac, rhs, rcond=rcond)[0], dtype=np.float64)


def _gn_step(jac: npt.NDArray[np.float64], r: npt.NDArray[np.float64], x: npt.NDArray[np.float64],
             bounded: bool, rcond: float) -> npt.NDArray[np.float64]:
    """Return the min-norm Gauss–Newton step of J d = −r, variables it would push out of range
    held at their bound (as the baseline's _bounded_step with e = 0)."""
    d = _min_norm(jac, -r, rcond)
    if not bounded:
        return d
    fixed = np.zeros(x.size, dtype=bool)
    for _guard in range(x.size):
        nxt = x + d
        out = ((nxt < THETA_MIN - 1e-12) | (nxt > THETA_MAX + 1e-12)) & ~fixed
        if not out.any():
            break
        fixed |= out
        d_fixed = np.clip(nxt, THETA_MIN, THETA_MAX) - x
        d = np.where(fixed, d_fixed, 0.0)
        free = ~fixed
        if free.any():
            d[free] = _min_norm(jac[:, free], -r - jac[:, fixed] @ d[fixed], rcond)
    return d


def _descend(model: _Model, x0: npt.NDArray[np.float64], x: npt.NDArray[np.float64], bounded: bool,
             max_iter: int) -> npt.NDArray[np.float64]:
    """Return the local closest point to x0 on r = 0 reached from a feasible x by restored steps."""
    dist = float(np.linalg.norm(x - x0))
    creeping = 0
    for _ in range(max_iter):
        r, e = model.residual(x)
        jac = model.jacobian(e)
        accepted, big, before = False, 0.0, dist
        # the Newton step first; where it does not help (near a singular point of the closure
        # set, e.g. a lattice loop at 90°, where branches cross) the first-order tangent step
        for newton in (True, False):
            d = _bounded(lambda fixed, d_fixed: _newton_step(model, x, x0, r, jac, e, fixed, d_fixed, newton),
                         x, bounded)
            big = float(np.max(np.abs(d))) if d.size else 0.0
            if big < 1e-11:
                break
            if big > _MAX_STEP:
                d *= _MAX_STEP / big
                big = _MAX_STEP
            alpha = 1.0
            for _halving in range(12 if big > 1e-5 else 1):  # a last-digits step: take it or stop
                cand = x + alpha * d
                if bounded:
                    cand = np.clip(cand, THETA_MIN, THETA_MAX)
                cand, ok = _fast_restore(model, cand, bounded, iters=10)
                new_dist = float(np.linalg.norm(cand - x0))
                # far out: θ must get closer; at the last digits a step that does not lose is taken
                if ok and (new_dist < dist - 1e-12 or (alpha * big < 1e-6 and new_dist < dist + 1e-12)):
                    x, dist, accepted = cand, new_dist, True
                    break
                alpha *= 0.5
            if accepted:
                break
        if not accepted or alpha * big < 1e-7:
            break  # a full Newton step under 1e-7 rad (6e-6°): the next one would be at rounding
        # along a flat valley each step gains almost nothing (< 1e-8 rad, 6e-7°): stop
        creeping = creeping + 1 if before - dist < 1e-8 else 0
        if creeping >= 3:
            break
    return x


_SINGULAR = 1e-4  # relative smallest singular value of J: the closure set has crossing branches here


def _cone_steps(model: _Model, x: npt.NDArray[np.float64], x0: npt.NDArray[np.float64],
                alternatives: bool = False) -> list[npt.NDArray[np.float64]]:
    """At a near-singular point of r = 0 (J drops one rank), return the step v to the closest
    point to x0 of the tangent cone {v ∈ ker J_regular : vᵀ Q v = 0}, Q the Hessian of the
    degenerate residual direction ([] if J is regular here); with `alternatives`, steps onto the
    cone's other branches instead (mirror images, and every direction of a degenerate eigenspace
    that a single module's θ points along).

    A lattice loop at 90° is such a point: along the rows every module's contribution to the
    loop's length is cos δ ≈ 1 − δ²/2, so "bottom row as long as the top row" is a quadratic
    cone, not a plane, and the closest point on one branch is a dead end for a plain
    Newton/tangent descent. Branch switching: step onto the cone, restore, descend again.
    """
    r, e = model.residual(x)
    jac = model.jacobian(e)
    u, s, vt = np.linalg.svd(jac, full_matrices=True)
    if s.size < 2 or s[0] <= 0:
        return []
    k = int(np.count_nonzero(s > _SINGULAR * s[0]))
    if k >= s.size or k >= x.size:
        return []
    z = vt[k:].T
    q, vecs = np.linalg.eigh(z.T @ model.hessian(e, u[:, k]) @ z)
    if q[0] >= -1e-9 * abs(q[-1]) or q[-1] <= 1e-9 * abs(q[0]):
        return []  # a definite form: no crossing branches
    h = vecs.T @ (z.T @ (x0 - x))
    qh = list(zip(q.tolist(), h.tolist()))  # the secular equation in plain floats (a few terms)

    def f(mu: float) -> float:
        return sum(qi * (hi / (1.0 + mu * qi)) ** 2 for qi, hi in qh)

    lo, hi = -1.0 / q[-1], -1.0 / q[0]  # 1 + μq > 0 between; f decreases from +∞ to −∞ (if h allows)
    eps = 1e-12 * (hi - lo)
    ys: list[npt.NDArray[np.float64]] = []
    if f(lo + eps) < 0.0 or f(hi - eps) > 0.0:
        # h has no share on the extreme eigenspace: the closest cone point leaves h's span
        end = 0 if f(hi - eps) > 0.0 else len(q) - 1
        mu = hi if end == 0 else lo
        space = np.abs(q - q[end]) <= 1e-6 * abs(q[end])
        y = np.where(space, 0.0, h / np.where(space, 1.0, 1.0 + mu * q))
        t = math.sqrt(max(0.0, -float(np.sum(q * y * y)) / q[end]))
        if not alternatives:
            y[end] = t
            ys.append(y)
        else:
            for i in range(x.size):  # the eigenspace direction module i's own θ leans to
                c = np.where(space, vecs.T @ z[i], 0.0)
                norm = float(np.linalg.norm(c))
                if norm > 1e-6:
                    ys.extend((y + t * c / norm, y - t * c / norm))
    else:
        a, b = lo + eps, hi - eps
        for _ in range(60):  # bisection: 2^-60 of the bracket, below double precision
            mid = 0.5 * (a + b)
            if f(mid) > 0.0:
                a = mid
            else:
                b = mid
        y = h / (1.0 + 0.5 * (a + b) * q)
        ys.extend([y] if not alternatives else [np.where(q < 0, -y, y), np.where(q > 0, -y, y)])
    return [z @ (vecs @ y) for y in ys]


def _branch(model: _Model, x0: npt.NDArray[np.float64], x: npt.NDArray[np.float64],
            v: npt.NDArray[np.float64], bounded: bool, max_iter: int) -> npt.NDArray[np.float64] | None:
    """Return the local closest point reached by stepping v from x onto a branch (None: lost)."""
    big = float(np.max(np.abs(v))) if v.size else 0.0
    if big < 1e-9:
        return None
    if big > _MAX_STEP:
        v = v * (_MAX_STEP / big)
    cand = x + v
    if bounded:
        cand = np.clip(cand, THETA_MIN, THETA_MAX)
    cand, ok = _fast_restore(model, cand, bounded)
    return _descend(model, x0, cand, bounded, max_iter) if ok else None


def _fast_solve(model: _Model, x0: npt.NDArray[np.float64], start: npt.NDArray[np.float64],
                bounded: bool, max_iter: int, branch_points: list[npt.NDArray[np.float64]] | None = None,
                ) -> npt.NDArray[np.float64]:
    """Return the variables' θ closest to x0 on r = 0 (range-limited if bounded), from `start`.

    branch_points, if given, collects the singular points where the descent switched branch
    (`_alternatives` explores the other branches from there)."""
    x, ok = _fast_restore(model, start, bounded)
    if not ok:
        return x
    if branch_points is not None and _cone_steps(model, x, x0):
        branch_points.append(x)  # restored onto a singular point (from a lattice pose, typically)
    x = _descend(model, x0, x, bounded, max_iter)
    dist = float(np.linalg.norm(x - x0))
    for _escape in range(3):
        steps = _cone_steps(model, x, x0)
        if not steps:
            break
        if branch_points is not None:
            branch_points.append(x)
        cand = _branch(model, x0, x, steps[0], bounded, max_iter)
        if cand is None:
            break
        new_dist = float(np.linalg.norm(cand - x0))
        if new_dist >= dist - 1e-12:
            break
        x, dist = cand, new_dist
    return x


def _alternatives(model: _Model, x0: npt.NDArray[np.float64], branch_points: list[npt.NDArray[np.float64]],
                  bounded: bool, max_iter: int) -> Iterator[npt.NDArray[np.float64]]:
    """Yield the local closest points on the other branches at the branch points, the branch
    whose cone point is closest first, lazily (for when the closest closure overlaps: a nearly
    as close one on another branch may not; the first that passes is usually the first tried)."""
    steps = [(float(np.linalg.norm(x + v - x0)), i, x, v) for x in branch_points
             for i, v in enumerate(_cone_steps(model, x, x0, alternatives=True))]
    found: list[npt.NDArray[np.float64]] = []
    for _pred, _i, x, v in sorted(steps, key=lambda t: (t[0], t[1])):
        cand = _branch(model, x0, x, v, bounded, max_iter)
        if cand is not None and not any(np.allclose(cand, f, atol=1e-6) for f in found):
            found.append(cand)
            yield cand


# -- the closed form: loops about one shared vertex -----------------------------------------------
def _fan(tree: KinematicTree, connect: Connection) -> list[int] | None:
    """Return, per module on connect's tree path (a → b), the physical vertex they all share, if
    every path connection and both of connect's edges meet there with connect's edges mating at
    it (V the start of one edge and the end of the other); None otherwise."""
    path = tree.path(connect.module_a, connect.module_b)
    if len(path) < 2:
        return None
    ea, eb = connect.edge_a, connect.edge_b
    for j0, j_end in ((ea, (eb + 1) % 4), ((ea + 1) % 4, eb)):
        j, verts = j0, [j0]
        for m, n in zip(path, path[1:]):
            c = tree.parent[n] if tree.parent_id[n] == m else tree.parent[m]
            assert c is not None
            e, e2 = c.edge_of(m), c.edge_of(n)
            if j == e:
                j = (e2 + 1) % 4
            elif j == (e + 1) % 4:
                j = e2
            else:
                break
            verts.append(j)
        else:
            if j == j_end:
                return verts
    return None


def _fan_closed_form(path: list[int], verts: list[int], variables: set[int], current: Mapping[int, float],
                     ) -> tuple[dict[int, float] | None, dict[int, float] | None, dict[int, float]]:
    """Return (closest in-range θ of the variables with Σ interior angles at the vertex = 2πk, or
    None if the hyperplane misses the box; the unbounded projection onto it, None at a tie
    between two k; the in-range θ nearest to the hyperplane). k: the nearest turn count ≥ 1
    (what the wrapped direction error points to)."""
    coef: dict[int, float] = {}
    total = 0.0  # Σ α at θ_current; α = θ at even vertices (Q0, Q2), π − θ at odd ones
    fixed_part = 0.0
    for m, j in zip(path, verts):
        alpha = current[m] if j % 2 == 0 else math.pi - current[m]
        total += alpha
        if m in variables:
            coef[m] = 1.0 if j % 2 == 0 else -1.0
            fixed_part += 0.0 if j % 2 == 0 else math.pi
        else:
            fixed_part += alpha
    tie = abs(total / (2.0 * math.pi) % 1.0 - 0.5) < 1e-9
    turns = max(1, round(total / (2.0 * math.pi)))
    target = 2.0 * math.pi * turns - fixed_part  # Σ l_m θ_m over the variables
    now = sum(l * current[m] for m, l in coef.items())
    lam_free = (target - now) / len(coef)
    projection = {m: current[m] + l * lam_free for m, l in coef.items()}

    def g(lam: float) -> float:
        return sum(l * min(max(current[m] + l * lam, THETA_MIN), THETA_MAX) for m, l in coef.items())

    brk = sorted({(b - current[m]) * l for m, l in coef.items() for b in (THETA_MIN, THETA_MAX)})
    if not g(brk[0]) - 1e-12 <= target <= g(brk[-1]) + 1e-12:
        end = brk[0] if target < g(brk[0]) else brk[-1]
        nearest = {m: min(max(current[m] + l * end, THETA_MIN), THETA_MAX) for m, l in coef.items()}
        return None, None if tie else projection, nearest
    lo, g_lo = brk[0], g(brk[0])
    lam = brk[-1]
    for b in brk[1:]:
        g_b = g(b)
        if g_b >= target:
            lam = lo if g_b == g_lo else lo + (target - g_lo) * (b - lo) / (g_b - g_lo)
            break
        lo, g_lo = b, g_b
    closed = {m: min(max(current[m] + l * lam, THETA_MIN), THETA_MAX) for m, l in coef.items()}
    return closed, projection, closed


def _fan_error(connect: Connection, variables: list[int], projection: Mapping[int, float] | None,
               err_mm: float, err_deg: float) -> UnreachableError:
    """The error of a vertex loop whose angle sum cannot reach 2πk in range (as _explain words it):
    RANGE_LIMITS naming the modules the unbounded closure puts outside [45°, 135°]; CANNOT_MEET
    if there is none (projection None: the angle sum is halfway between two turn counts, the
    edges point exactly the same way and no Newton step knows which way to turn)."""
    if projection is not None:
        out = [(m, math.degrees(projection[m])) for m in variables
               if not THETA_MIN - 1e-9 <= projection[m] <= THETA_MAX + 1e-9]
        if out:
            return _range_error(connect, out)
    return _cannot_meet(connect, sorted(variables), err_mm, err_deg)


# -- solve_morph -----------------------------------------------------------------------------------
def _prepare(config: Configuration, connect: Connection, thetas: Mapping[int, float] | None,
             tree: KinematicTree | None, movable: Iterable[int] | None,
             ) -> tuple[KinematicTree, dict[int, float], list[Connection], list[int]]:
    """Check the input; return (tree, θ_current, constraints, variables in BFS order)."""
    if tree is None:
        tree = KinematicTree.build(config)  # validates first, as below
    elif tree.config is not config:
        # (a tree built for this very configuration was built from its validated structure:
        # KinematicTree.build validates the first configuration of every topology it keeps)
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
    return tree, current, constraints, var_list


def _finish(tree: KinematicTree, connect: Connection, current: dict[int, float], th: npt.NDArray[np.float64],
            err_mm: float, err_deg: float, allow_overlap: bool, overlap_tol_mm: float,
            poses: Poses | None = None) -> MorphSolution:
    """Clamp, refuse a closure that overlaps (unless allowed), and wrap up the solution.

    poses: the FK at the clamped θ if the caller has it already."""
    result = dict(current)
    for m, v in zip(tree.order, th.tolist()):
        result[m] = min(max(v, THETA_MIN), THETA_MAX)
    if not allow_overlap:
        # a loop can also close winding twice around a vertex (e.g. 6 x 120°): not a real pose;
        # pairs that keep their relative pose (overlapping or not already) are not the morph's doing
        from .collision import overlapping_pairs

        p_new = poses if poses is not None else tree.forward(result)
        # (collision's one-pass separating axes beat a plain-float loop even at 3 modules)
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


def _range_error(connect: Connection, out: list[tuple[int, float]]) -> UnreachableError:
    """The RANGE_LIMITS error naming the modules that would leave [45°, 135°] (θ in deg)."""
    detail = ", ".join(f"module {m} would need θ = {deg:.1f}°" for m, deg in out)
    if any(not 0.5 < deg < 179.5 for _, deg in out):
        # no rhombus has such a θ (flat or inside out): the edges cannot meet at all, which
        # is UNREACHABLE, not a range limit a wider servo could lift
        return UnreachableError(f"{connect}: {CANNOT_MEET} at any θ a "
                                f"module can have ({detail})", reason=CANNOT_MEET)
    return UnreachableError(
        f"{connect}: {RANGE_LIMITS}: {detail} (range [{math.degrees(THETA_MIN):.0f}°, {math.degrees(THETA_MAX):.0f}°])",
        reason=RANGE_LIMITS)


def _explain(problem: _Problem, connect: Connection, constraints: list[Connection], err_mm: float,
             err_deg: float, solve: Callable[[_Problem, bool], npt.NDArray[np.float64]]) -> UnreachableError:
    """Build the UnreachableError saying why the bounded solve failed; solve(problem, bounded) -> θ."""
    tree = problem.tree
    th_u = solve(problem, False)
    u_mm, u_deg = problem.errors(th_u)
    loops = constraints[1:]
    if u_mm < 1e-3 and u_deg < 1e-3:
        out = [(tree.order[i], math.degrees(th_u[i])) for i in problem.var_idx
               if not THETA_MIN - 1e-9 <= th_u[i] <= THETA_MAX + 1e-9]
        if out:
            return _range_error(connect, out)
    if loops:
        # can the new connection close if the loops were free to open?
        alone = _Problem(tree, [connect], [tree.order[i] for i in problem.var_idx])
        th_a = solve(alone, True)
        a_mm, a_deg = alone.errors(th_a)
        if a_mm < 1e-3 and a_deg < 1e-3:
            return UnreachableError(
                f"{connect}: {CONFLICTING_LOOP}: closing it would open the latched loop(s) "
                f"{', '.join(str(c) for c in loops)} (best residual {err_mm:.2f} mm, {err_deg:.2f}°)",
                reason=CONFLICTING_LOOP)
    return _cannot_meet(connect, sorted(tree.order[i] for i in problem.var_idx), err_mm, err_deg)


def _cannot_meet(connect: Connection, modules: list[int], err_mm: float, err_deg: float) -> UnreachableError:
    """The CANNOT_MEET error: no θ in range brings the edges together (closest residual)."""
    return UnreachableError(
        f"{connect}: {CANNOT_MEET} by folding modules {modules} "
        f"within the range limits (closest: {err_mm:.2f} mm, {err_deg:.2f}°)", reason=CANNOT_MEET)


def solve_morph(
    config: Configuration, connect: Connection, thetas: Mapping[int, float] | None = None, *,
    tol_mm: float = 0.1, tol_deg: float = 0.05, max_iter: int = 60,
    tree: KinematicTree | None = None, movable: Iterable[int] | None = None,
    allow_overlap: bool = False, overlap_tol_mm: float = 0.5,
    initial: Mapping[int, float] | None = None,
) -> MorphSolution:
    """Return θ [rad] (in range, closest to the current ones) that bring connect's two edges together.

    Every latched loop through a moving module stays closed. thetas: current θ (default:
    the configuration's). movable: only these modules may change θ (default: every module
    on the loops involved). initial: a warm start for the numeric solver (e.g. the solution of
    a neighbouring morph; modules not named start at their current θ): the objective stays
    "closest to the current θ", a start near the answer only saves iterations (where the
    closure set has several local closest points, it picks the one near the start). A
    solution whose outlines overlap (deeper than overlap_tol_mm) is refused unless
    allow_overlap. Raises UnreachableError with the reason (`.reason`), or the
    configuration's typed errors for bad input (unknown module/edge, edge already latched).
    """
    tree, current, constraints, var_list = _prepare(config, connect, thetas, tree, movable)
    if initial is not None:
        for mid, value in initial.items():
            config.require_module(mid)
            check_theta(mid, value)
    problem = _Problem(tree, constraints, var_list)
    theta0 = np.array([current[m] for m in tree.order])
    if len(constraints) == 1:
        verts = _fan(tree, connect)
        if verts is not None:
            path = tree.path(connect.module_a, connect.module_b)
            closed, projection, nearest = _fan_closed_form(path, verts, set(var_list), current)
            if closed is None:
                th = theta0.copy()
                for m, v in nearest.items():
                    th[tree.index_of(m)] = v
                err_mm, err_deg = problem.errors(th)
                raise _fan_error(connect, var_list, projection, err_mm, err_deg)
            th = theta0.copy()
            for m, v in closed.items():
                th[tree.index_of(m)] = v
            poses = tree.forward(th)
            err_mm, err_deg = problem.errors_at(poses)
            if err_mm < tol_mm and err_deg < tol_deg:
                return _finish(tree, connect, current, th, err_mm, err_deg, allow_overlap, overlap_tol_mm, poses)

    models: dict[tuple[Connection, ...], _Model] = {}
    branch_points: list[npt.NDArray[np.float64]] = []

    def model_of(p: _Problem) -> _Model:
        key = tuple(p.constraints)
        model = models.get(key)
        if model is None:
            model = models[key] = _Model(tree, p.constraints, var_list, theta0)
        return model

    def numeric(p: _Problem, bounded: bool, start: Mapping[int, float] | None = None,
                points: list[npt.NDArray[np.float64]] | None = None) -> npt.NDArray[np.float64]:
        x0 = theta0[p.var_idx]
        x_start = x0 if start is None else np.array([start.get(m, current[m]) for m in var_list])
        th = theta0.copy()
        th[p.var_idx] = _fast_solve(model_of(p), x0, x_start, bounded, max_iter, points)
        return th

    th = np.clip(numeric(problem, True, initial, branch_points), THETA_MIN, THETA_MAX)
    poses = tree.forward(th)
    err_mm, err_deg = problem.errors_at(poses)
    if err_mm >= tol_mm or err_deg >= tol_deg:
        raise _explain(problem, connect, constraints, err_mm, err_deg, numeric)
    try:
        return _finish(tree, connect, current, th, err_mm, err_deg, allow_overlap, overlap_tol_mm, poses)
    except UnreachableError as err:
        if err.reason != OVERLAP or not branch_points:
            raise
        x0 = theta0[problem.var_idx]
        for x in _alternatives(model_of(problem), x0, branch_points, True, max_iter):
            th = theta0.copy()
            th[problem.var_idx] = np.clip(x, THETA_MIN, THETA_MAX)
            poses = tree.forward(th)
            err_mm, err_deg = problem.errors_at(poses)
            if err_mm < tol_mm and err_deg < tol_deg:
                try:
                    return _finish(tree, connect, current, th, err_mm, err_deg, False, overlap_tol_mm, poses)
                except UnreachableError as other:
                    if other.reason != OVERLAP:
                        raise
        raise
