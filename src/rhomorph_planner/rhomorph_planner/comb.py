"""Comb fleets: many independent morphpivotings, for parallel rounds (pure, no rclpy).

A spine along y = 0 (orientation 0, root = its first module) carries, every third cell,
one "tooth" above and one below (the lower one the upper one turned by 180°). A tooth is
the paper's three-module experiment (a) on a stem: S (x0, 1) on the spine, then
G1 (x0, 2) o0, G2 (x0+1, 2) o1, G3 (x0, 3) o1 (the paper's M1, M2, M3). Its forward step
pivots G3 about the lattice point (x0+1, 3) into (x0+1, 3) — connect G2.P1–G3.P0, release
G1.P2–G3.P3, all three at 120° — and the reverse step pivots it back. Only G1..G3 move
(G1's parent edge is its P0 on the stem), the teeth are two cells apart, so the forward
steps of all teeth are independent, and so are the reverse steps.

    y=3   G3 .  G3 .  G3        forward: G3 → (x0+1, 3)
    y=2   G1 G2 G1 G2 G1 G2
    y=1   S  .  S  .  S
    y=0   spine ...............
    (below: the same turned by 180°)
"""
from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

from rhomorph_kinematics import lattice
from rhomorph_kinematics.configuration import Configuration, Connection

from .algorithm import Pair

# modules per gateway: at 50 Hz telemetry one radio polls at most 24 (1200 slots/s, docs/
# protocol.md §6-7); 12 leave half of the slots for the commands of a round, where every
# moving module takes servo and magnet commands at once
MODULES_PER_GATEWAY = 12


@dataclass(frozen=True)
class Tooth:
    """The modules of one tooth: stem S, then the paper's M1, M2, M3."""

    stem: int
    g1: int
    g2: int
    g3: int

    def forward(self) -> Pair:
        """G3 pivots onto G2: connect G2.P1–G3.P0, release G1.P2–G3.P3."""
        return Pair(Connection(self.g2, 1, self.g3, 0), Connection(self.g1, 2, self.g3, 3))

    def reverse(self) -> Pair:
        """G3 pivots back onto G1: connect G1.P2–G3.P3, release G2.P1–G3.P0."""
        return Pair(Connection(self.g1, 2, self.g3, 3), Connection(self.g2, 1, self.g3, 0))


def comb_fleet(periods: int, extra_spine: int = 0, name: str = "") -> tuple[Configuration, list[Tooth]]:
    """A comb of `periods` × 2 teeth (11 modules per period) and a spine of 3 × periods +
    `extra_spine` cells; returns the configuration and the teeth (upper, lower, upper, ...)."""
    if periods < 1 or extra_spine < 0:
        raise ValueError(f"periods must be >= 1 and extra_spine >= 0 (got {periods}, {extra_spine})")
    cells: dict[int, tuple[int, int]] = {}
    orient: dict[int, int] = {}
    mid = 1
    for x in range(3 * periods + extra_spine):
        cells[mid] = (x, 0)
        orient[mid] = 0
        mid += 1
    teeth: list[Tooth] = []
    for k in range(periods):
        x0 = 3 * k + 1
        for sign, turn in ((1, 0), (-1, 2)):
            ids = []
            for dx, dy, o in ((0, 1, 0), (0, 2, 0), (1, 2, 1), (0, 3, 1)):
                cells[mid] = (x0 + sign * dx, sign * dy)
                orient[mid] = (o + turn) % 4
                ids.append(mid)
                mid += 1
            teeth.append(Tooth(*ids))
    config = lattice.configuration_from_lattice(cells, orient, root=1, name=name)
    return config, teeth


def size_for(n_modules: int) -> tuple[int, int]:
    """(periods, extra spine cells) of the comb with exactly `n_modules` (>= 11) modules."""
    if n_modules < 11:
        raise ValueError(f"a comb needs at least 11 modules (got {n_modules})")
    periods = n_modules // 11
    return periods, n_modules - 11 * periods


def gateways(module_ids: Sequence[int], per_gateway: int = MODULES_PER_GATEWAY) -> list[dict[str, Any]]:
    """The fleet file's gateway list: consecutive ids, at most `per_gateway` each, as evenly
    as possible; placeholder ports (fake hardware replaces them through its ports file)."""
    ids = sorted(module_ids)
    n = -(-len(ids) // per_gateway)
    out = []
    for g in range(n):
        lo, hi = g * len(ids) // n, (g + 1) * len(ids) // n
        out.append({"name": f"gw{g}", "port": f"/dev/ttyUSB{g}", "baud": 1000000,
                    "modules": ids[lo:hi]})
    return out
