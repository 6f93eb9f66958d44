"""Can a chain of modules close a connect at all? A sound test before the morph IK (pure).

A connect (a, ea)–(b, eb) is closed by the modules of the tree path a = m_1, ..., m_k = b:
the relative pose of the two edges depends on their θ only (the modules off the path do not
change it; the latched loops through the path only constrain it further). Module m_i is
entered through one physical edge and left through another (m_1 is "entered" through ea,
m_k "left" through eb), so the chain is described entirely by its **signature**
((in_1, out_1), ..., (in_k, out_k)) of physical edges — not by where it sits in the lattice,
its orientation or the rest of the fleet. `can_close(signature, ...)` answers, for every θ in
the box [THETA_MIN, THETA_MAX]^k, whether the two edges can come within the dry run's contact
tolerances (midpoints `tol_mm` apart, `tol_deg` from antiparallel); it returns False only
when it has *proven* that no θ in the box does.

Why that is sound for the dry run: `Planner.morphpivoting` accepts a connect only after the
morph IK's targets passed `_check_range` (every θ in [THETA_MIN, THETA_MAX], ± 1e-9) and
`_check_aligned` (`edge_alignment` ≤ contact_tol_mm and ≤ contact_tol_deg at those targets).
So an accepted candidate has a θ in the box with residual within the tolerances; a chain
proven to have none is rejected by the dry run too, whatever the IK, the loops, the
collisions or the release do.

The proof is a branch and bound over boxes of θ, with bounds that follow from the geometry
of one rhombus (side 2a; θ the interior angle at the start vertex of P0 and of P2, π − θ at
the other two):

- *rotation is linear in θ*: in a module's own frame the direction of physical edge k is
  0, θ, π, θ + π (k = 0..3); the direction of the chain's far edge relative to its near edge
  is Σ (dir(out_i) − dir(in_i)) + (k − 1)π, so each θ_i enters with slope s_i ∈ {−1, 0, +1}
  (0 for opposite edges, which stay parallel). Over a box the angle spans an interval, and the
  smallest deviation from antiparallel over that interval is exact.
- *position is Lipschitz in θ*: with the entry edge of m_i held still, changing θ_i moves
  everything after it rigidly. For opposite edges (P0/P2, P1/P3) the exit edge translates on
  a circle of radius 2a (the two sides pivot about the entry edge's ends): the far midpoint
  moves at 2a per radian. For adjacent edges the exit edge pivots about the vertex it shares
  with the entry edge: the far midpoint moves at its distance from that vertex, at most
  a + Σ_{j > i} D_j, with D_j the largest distance between m_j's entry and exit midpoints
  (2a for opposite edges, 2a·sin(67.5°) for adjacent ones, whose midpoints sit a from their
  common vertex at an angle in [45°, 135°]). The midpoint distance r is the same whichever
  end is held still, so |∂r/∂θ_i| ≤ a + min(Σ_{j > i} D_j, Σ_{j < i} D_j) =: L_i (2a for
  opposite edges). Over a box with centre c and half-widths h, r(θ) ≥ r(c) − Σ L_i h_i, and
  a box whose centre misses by more than that (plus the tolerance) holds no solution.

Boxes are split along the coordinate with the largest L_i h_i (breadth-first, a batch of
boxes per numpy evaluation), up to `max_boxes`; a box
whose centre is within the tolerances ends the search (a solution exists: the IK decides),
and so does the budget (undecided: the candidate is kept). `MEMO` keeps the answers for the
process (a planner node plans many goals) by `canonical` signature (every module's edges counted from its entry edge, which
the symmetry θ -> π − θ of the box allows): the same chain shape recurs across candidates,
disconnects, orientations and states.
For chains of up to six modules at the default tolerances the answers ship with the code
(`closure_table`, computed by `can_close` itself, recomputed by the tests): no proof runs.
`chain_residual` is the same chain's forward kinematics at given θ, tested against the
kinematic tree's FK (`test_closure.py`).
"""
from __future__ import annotations

import cmath
import math
from collections.abc import Sequence

import numpy as np
import numpy.typing as npt
from rhomorph_kinematics.constants import A_MM, THETA_MAX, THETA_MIN

from . import closure_table

Signature = tuple[tuple[int, int], ...]
"""(entry edge, exit edge) of every module of the chain, physical edges 0..3, near to far."""
FloatArray = npt.NDArray[np.float64]
ComplexArray = npt.NDArray[np.complex128]

_BOX_SLACK = 1e-9      # the dry run's _check_range admits θ this far outside the limits [rad]
_TOL_SLACK_MM = 1e-6   # floating-point margin on the proofs
_TOL_SLACK_RAD = 1e-9
_ADJ_SPAN = 2.0 * A_MM * math.sin(max(THETA_MAX, math.pi - THETA_MIN) / 2.0)
MAX_BOXES = 20000   # boxes a proof may look at before it gives up (undecided: keep)
MAX_LIVE = 4096     # boxes alive at once

MEMO: dict[tuple[Signature, float, float], bool] = {}
"""(canonical signature, tol_mm, tol_deg) -> can_close, for the process: a chain shape's answer
is a fact of the geometry, the same in every state, search and fleet (bench: cleared for its
cold figures)."""


def canonical(signature: Signature) -> Signature:
    """The signature with every module's edges renumbered from its entry edge: (0, out − in).

    Renumbering a module's edges by r (physical edge k becomes k − r) describes the same
    rhombus with θ' = θ for even r and π − θ for odd r (θ sits at the start vertices of P0
    and P2, π − θ at those of P1 and P3); the box [THETA_MIN, THETA_MAX] = [45°, 135°] maps
    onto itself under θ -> π − θ, so `can_close` gives the same answer for both. Read from
    its far end the chain is the same problem too; the smaller of the two is returned."""
    forward = tuple((0, (out - inn) % 4) for inn, out in signature)
    # the same chain from its far end: the relative pose is inverted, the distance and the
    # deviation from antiparallel are the same
    backward = tuple((0, (inn - out) % 4) for inn, out in reversed(signature))
    return min(forward, backward)


def _edge(k: int, theta: float) -> tuple[complex, complex]:
    """(unit direction, midpoint) of physical edge k in the module frame (origin at P0's
    midpoint, x along P0; σ = θ when P0 is E0: rhomorph_kinematics.geometry) [mm]."""
    a = A_MM
    c, s = math.cos(theta), math.sin(theta)
    mid = (0j, complex(a + a * c, a * s), complex(2 * a * c, 2 * a * s), complex(-a + a * c, a * s))[k]
    direction = (0.0, theta, math.pi, theta + math.pi)[k]
    return cmath.exp(1j * direction), mid


def _slope(signature: Signature) -> tuple[int, ...]:
    """d(direction of the far edge)/dθ_i: +1 / −1 / 0 (edges P1, P3 carry θ in their direction)."""
    return tuple((out % 2) - (inn % 2) for inn, out in signature)


def chain_pose(signature: Signature, thetas: Sequence[float]) -> tuple[complex, complex]:
    """Pose (unit direction, midpoint) of the far edge in the frame of the near edge [mm]."""
    u, z = 1 + 0j, 0j            # the current module's frame, in the near edge's frame
    for n, ((inn, out), th) in enumerate(zip(signature, thetas)):
        ui, zi = _edge(inn, th)
        if n == 0:
            # the near edge is the frame: module frame = inverse of the near edge's frame
            u, z = ui.conjugate(), -ui.conjugate() * zi
        else:
            # entered through `inn`, mated face to face (antiparallel) with the exit edge (u, z)
            u, z = -u * ui.conjugate(), z + (-u) * (-ui.conjugate() * zi)
        uo, zo = _edge(out, th)
        u, z = u * uo, z + u * zo  # now the exit edge's frame
    return u, z


def chain_residual(signature: Signature, thetas: Sequence[float]) -> tuple[float, float]:
    """(midpoint distance [mm], deviation from antiparallel [deg]) of the chain's two end edges,
    as `algorithm.edge_alignment` measures a connect."""
    u, z = chain_pose(signature, thetas)
    dang = (math.pi - cmath.phase(u)) % (2.0 * math.pi)
    dang = min(dang, 2.0 * math.pi - dang)
    return abs(z), math.degrees(dang)


def _lipschitz(signature: Signature) -> tuple[float, ...]:
    """Largest |∂r/∂θ_i| [mm/rad] of the end edges' midpoint distance r (module docstring):
    2a for opposite edges; for adjacent ones the distance from the pivot vertex to the nearer
    chain end, bounded on each side by a + the spans of the modules beyond it (r is the same
    whichever end is held still)."""
    spans = [2.0 * A_MM if (inn - out) % 2 == 0 else _ADJ_SPAN for inn, out in signature]
    out = []
    for i, (inn, out_e) in enumerate(signature):
        if (inn - out_e) % 2 == 0:
            out.append(2.0 * A_MM)
        else:
            out.append(A_MM + min(sum(spans[i + 1:]), sum(spans[:i])))
    return tuple(out)


def _min_abs_wrapped(lo: FloatArray, hi: FloatArray) -> FloatArray:
    """Smallest |x| modulo 2π (wrapped to [−π, π]) over each interval [lo, hi] [rad]."""
    two_pi = 2.0 * math.pi
    inside = np.floor(hi / two_pi) * two_pi >= lo  # a multiple of 2π lies in [lo, hi]
    r_lo, r_hi = np.mod(lo, two_pi), np.mod(hi, two_pi)
    ends = np.minimum(np.minimum(r_lo, two_pi - r_lo), np.minimum(r_hi, two_pi - r_hi))
    return np.where(inside, 0.0, ends)


def _edge_array(k: int, theta: FloatArray) -> tuple[ComplexArray, ComplexArray]:
    """`_edge` for an array of θ."""
    a = A_MM
    c, s = np.cos(theta), np.sin(theta)
    if k == 0:
        return np.ones_like(theta, dtype=complex), np.zeros_like(theta, dtype=complex)
    if k == 1:
        return np.exp(1j * theta), (a + a * c) + 1j * (a * s)
    if k == 2:
        return -np.ones_like(theta, dtype=complex), (2 * a * c) + 1j * (2 * a * s)
    return -np.exp(1j * theta), (-a + a * c) + 1j * (a * s)


def chain_pose_array(signature: Signature, thetas: FloatArray) -> tuple[ComplexArray, ComplexArray]:
    """`chain_pose` for a batch: thetas (N, k) -> (N,) directions and midpoints."""
    u = np.ones(thetas.shape[0], dtype=complex)
    z = np.zeros(thetas.shape[0], dtype=complex)
    for n, (inn, out) in enumerate(signature):
        th = thetas[:, n]
        ui, zi = _edge_array(inn, th)
        if n == 0:
            u, z = np.conj(ui), -np.conj(ui) * zi
        else:
            z = z + u * np.conj(ui) * zi
            u = -u * np.conj(ui)
        uo, zo = _edge_array(out, th)
        z = z + u * zo
        u = u * uo
    return u, z


# exit edge o of a module entered through edge 0, w = e^{iθ}: direction α_o + β_o·w,
# midpoint a·(γ_o + δ_o·w) (`_edge`: 1, 0 | w, a(1 + w) | −1, 2a·w | −w, a(w − 1))
_ALPHA = np.array([1.0, 0.0, -1.0, 0.0])
_BETA = np.array([0.0, 1.0, 0.0, -1.0])
_GAMMA = np.array([0.0, 1.0, 0.0, -1.0])
_DELTA = np.array([0.0, 1.0, 2.0, 1.0])


def _canonical_pose_array(outs: Sequence[int], thetas: FloatArray
                          ) -> tuple[ComplexArray, ComplexArray]:
    """`chain_pose_array` of a canonical chain (every module entered through its edge 0, exit
    edges `outs`), in a handful of numpy operations for the whole batch instead of a dozen per
    module.

    Entered through edge 0 (direction 1, midpoint 0: the module frame is the entry edge's
    frame), module j's exit edge has direction e_j and midpoint m_j (table above). The next
    module is mated face to face, so its frame is the exit edge's frame turned by π: with
    R_0 = 1 and R_{j+1} = −R_j·e_j, the far edge's midpoint is Σ_j R_j·m_j and its direction
    R_{k−1}·e_{k−1} = −R_k."""
    o = np.asarray(outs, dtype=np.intp)
    w = np.exp(1j * thetas)                                   # (N, k)
    e = _ALPHA[o] + _BETA[o] * w
    m = (A_MM * _GAMMA[o]) + (A_MM * _DELTA[o]) * w
    r = np.cumprod(-e, axis=1)                                # R_1 .. R_k
    r_prev = r * -np.conj(e)                                  # R_0 .. R_{k−1} (|e| = 1)
    return -r[:, -1], (r_prev * m).sum(axis=1)


def can_close(signature: Signature, tol_mm: float, tol_deg: float,
              max_boxes: int = MAX_BOXES) -> bool:
    """False only if no θ ∈ [THETA_MIN, THETA_MAX]^k brings the chain's end edges within
    (tol_mm, tol_deg) of mated (proof in the module docstring); True otherwise.

    The branch and bound runs breadth-first over a batch of boxes (numpy); more than
    `max_boxes` boxes looked at, or more than MAX_LIVE alive at once, leaves it undecided."""
    k = len(signature)
    if k < 2:
        return True  # not a chain between two modules: nothing to prove here
    slope = np.abs(np.array(_slope(signature), dtype=float))
    lip = np.array(_lipschitz(signature))
    tol_rad = math.radians(tol_deg)
    lo = np.full((1, k), THETA_MIN - _BOX_SLACK)
    hi = np.full((1, k), THETA_MAX + _BOX_SLACK)
    boxes = 0
    fast = all(inn == 0 for inn, _ in signature)  # canonical (closure.canonical): closed form
    outs = [out for _, out in signature]
    while lo.shape[0]:
        boxes += lo.shape[0]
        if boxes > max_boxes or lo.shape[0] > MAX_LIVE:
            return True  # undecided: keep the candidate
        c = (lo + hi) / 2.0
        h = (hi - lo) / 2.0
        u, z = (_canonical_pose_array(outs, c) if fast
                else chain_pose_array(signature, c))
        # deviation from antiparallel, π − angle(u): linear in θ with slopes ±1 / 0
        dev = math.pi - np.angle(u)
        spread = h @ slope
        miss = np.abs(z)
        keep = ((_min_abs_wrapped(dev - spread, dev + spread) <= tol_rad + _TOL_SLACK_RAD)
                & (miss - h @ lip <= tol_mm + _TOL_SLACK_MM))
        if np.any(keep & (miss <= tol_mm) & (_min_abs_wrapped(dev, dev) <= tol_rad)):
            return True  # a θ in one of the boxes closes it
        lo, hi, c, h = lo[keep], hi[keep], c[keep], h[keep]
        # split every surviving box in two along its coordinate of largest L_i h_i
        rows = np.arange(lo.shape[0])
        axis = np.argmax(h * lip, axis=1)
        mid = c[rows, axis]
        left_hi = hi.copy()
        left_hi[rows, axis] = mid
        right_lo = lo.copy()
        right_lo[rows, axis] = mid
        lo = np.concatenate([lo, right_lo])
        hi = np.concatenate([left_hi, hi])
    return False


# `can_close` of every canonical chain of 2..TABLE_MAX_LEN modules at the dry run's default
# contact tolerances (PlannerSettings: 6 mm, 4°), computed once by the function itself and
# shipped (closure_table.py: 2790 chain shapes, 401 closable); test_closure.py recomputes it.
TABLE_TOL = closure_table.TOL
TABLE_MAX_LEN = closure_table.MAX_LEN
TABLE_CLOSABLE = closure_table.CLOSABLE
USE_TABLE = True
"""False: every chain is proven at run time (the benchmark's "no table" figures)."""


def table_answer(signature: Signature, tol_mm: float, tol_deg: float) -> bool | None:
    """The shipped table's can_close for a canonical signature, or None where it has none."""
    if not USE_TABLE or (tol_mm, tol_deg) != TABLE_TOL or not 2 <= len(signature) <= TABLE_MAX_LEN:
        return None
    return "".join(str(out) for _, out in signature) in TABLE_CLOSABLE


def can_close_memo(signature: Signature, tol_mm: float, tol_deg: float) -> tuple[bool, bool]:
    """(can_close of the canonical signature, whether MEMO or the shipped table had it)."""
    key = (canonical(signature), tol_mm, tol_deg)
    hit = MEMO.get(key)
    if hit is not None:
        return hit, True
    shipped = table_answer(key[0], tol_mm, tol_deg)
    if shipped is not None:
        return shipped, True
    answer = MEMO[key] = can_close(key[0], tol_mm, tol_deg)
    return answer, False
