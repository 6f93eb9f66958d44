"""Target shapes: the lattice cells a fleet must occupy at θ = 90° (file format, checks, goal test).

A target file (YAML) gives the cells either as a list of [x, y] or as rows of text, a
placement and optional pins:

    # F lying on its side, drawn (top row = highest y; '#' occupied, '.' empty)
    placement: translate        # exact | translate | rigid   (default: translate)
    rows: |
      ####
      ..##
      ...#
    origin: [0, 0]              # lattice cell of the drawing's bottom-left corner (default [0, 0])
    pins:                       # optional: module id -> cell (in the shape's frame)
      4: [3, 2]

    # the same as a list of cells, in the root module's lattice frame
    placement: exact
    cells: [[0, 2], [1, 2], [2, 2], [3, 2], [2, 1], [3, 1], [3, 0]]

- `exact`: the cells are in the fleet's lattice frame (the root's cell stays put, so the
  target must contain it; a root pin elsewhere is refused).
- `translate`: the shape anywhere on the lattice; `rigid`: anywhere and turned by any
  quarter turn. Pins move with the shape.
- Modules are interchangeable unless pinned.

Every number is checked: cells and origin are integers within ±MAX_COORD, pins name modules
of the fleet and cells of the shape, no cell twice, the shape 4-connected, as many cells as
modules. Each problem raises `TargetError` (code INVALID_TARGET) with its own message.
"""
from __future__ import annotations

import math
from collections import Counter
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import yaml
from rhomorph_kinematics.configuration import Configuration

from .errors import ErrorCode, PlanningError

EXACT, TRANSLATE, RIGID = 0, 1, 2  # = TargetShape.msg PLACEMENT_*
PLACEMENTS = {"exact": EXACT, "translate": TRANSLATE, "rigid": RIGID}
PLACEMENT_NAMES = {v: k for k, v in PLACEMENTS.items()}
MAX_COORD = 100_000   # |x|, |y| of a cell: far beyond any fleet, well inside int32
MAX_CELLS = 10_000
_KEYS = {"placement", "cells", "rows", "origin", "pins"}

Cell = tuple[int, int]
Pins = tuple[tuple[int, Cell], ...]
# one placement of a shape on the lattice: (cells, pins, offset), see TargetShape.placements
Placement = tuple[frozenset[Cell], Pins, Cell]


class TargetError(PlanningError):
    """A target shape is malformed or does not fit the fleet; nothing moved."""

    code = ErrorCode.INVALID_TARGET

    def __init__(self, message: str) -> None:
        super().__init__(message, None, ErrorCode.INVALID_TARGET)


def _int(value: Any, where: str) -> int:
    if isinstance(value, bool) or not isinstance(value, int):
        raise TargetError(f"{where}: {value!r} is not an integer")
    if not -MAX_COORD <= value <= MAX_COORD:
        raise TargetError(f"{where}: {value} is outside ±{MAX_COORD}")
    return int(value)


def _cell(value: Any, where: str) -> Cell:
    if not isinstance(value, (list, tuple)) or len(value) != 2:
        raise TargetError(f"{where}: {value!r} is not a cell [x, y]")
    return _int(value[0], where + "[0]"), _int(value[1], where + "[1]")


def _rotate(cell: Cell, k: int) -> Cell:
    x, y = cell
    for _ in range(k % 4):
        x, y = -y, x
    return x, y


def _normalise(cells: Iterable[Cell]) -> tuple[frozenset[Cell], Cell]:
    cs = list(cells)
    mx, my = min([c[0] for c in cs]), min([c[1] for c in cs])
    return frozenset([(x - mx, y - my) for x, y in cs]), (mx, my)


@dataclass(frozen=True)
class TargetShape:
    """Occupied cells, placement (EXACT/TRANSLATE/RIGID) and pins (id -> cell, shape frame)."""

    cells: frozenset[Cell]
    placement: int = TRANSLATE
    pins: Mapping[int, Cell] = field(default_factory=dict)
    _variants: tuple[tuple[frozenset[Cell], Pins], ...] = field(default=(), compare=False, repr=False)

    def __post_init__(self) -> None:
        if self.placement not in PLACEMENT_NAMES:
            raise TargetError(f"placement {self.placement!r} is not exact (0), translate (1) or rigid (2)")
        cells = list(self.cells)
        if not cells:
            raise TargetError("the target has no cells")
        if len(cells) > MAX_CELLS:
            raise TargetError(f"the target has {len(cells)} cells (at most {MAX_CELLS})")
        for n, c in enumerate(cells):
            _cell(c, f"cell {n}")
        cset = frozenset(cells)
        _check_connected(cset)
        seen: dict[Cell, int] = {}
        for mid, c in sorted(self.pins.items()):
            if isinstance(mid, bool) or not isinstance(mid, int) or not 0 <= mid <= 0xFFFF:
                raise TargetError(f"pin {mid!r}: not a module id 0..65535")
            c = _cell(c, f"pin of M{mid}")
            if c not in cset:
                raise TargetError(f"pin of M{mid}: cell {list(c)} is not a cell of the target")
            if c in seen:
                raise TargetError(f"pins of M{seen[c]} and M{mid} name the same cell {list(c)}")
            seen[c] = mid
        object.__setattr__(self, "cells", cset)
        object.__setattr__(self, "pins", dict(sorted((m, tuple(c)) for m, c in self.pins.items())))
        rotations = range(4) if self.placement == RIGID else range(1)
        variants = []
        for k in rotations:
            shape, off = _normalise(_rotate(c, k) for c in cset)
            pins = tuple(sorted((m, (_rotate(c, k)[0] - off[0], _rotate(c, k)[1] - off[1]))
                                for m, c in self.pins.items()))
            variants.append((shape, pins))
        object.__setattr__(self, "_variants", tuple(dict.fromkeys(variants)))

    # ------------------------------------------------------------------ checks
    def check_fleet(self, config: Configuration) -> None:
        """TargetError unless the target fits this fleet (count, pins, the root's cell)."""
        n = len(config.modules)
        if len(self.cells) != n:
            raise TargetError(f"the target has {len(self.cells)} cells but the fleet has {n} modules")
        for mid in self.pins:
            if mid not in config.modules:
                raise TargetError(f"pin names M{mid}, which is not a module of the fleet")
        missing = sorted(m for m, s in config.modules.items() if s.cell is None)
        if missing and config.modules[config.root].cell is None:
            # the dry run recovers cells from FK anchored at the root's cell: none without it
            raise TargetError(f"the fleet gives no lattice cell for the root M{config.root} "
                              f"(modules {missing} have none): a target is placed by the "
                              "root's cell; give the root its cell (the others follow from "
                              "the connections)")
        folded = sorted(m for m, s in config.modules.items() if abs(s.theta - math.pi / 2) > 1e-6)
        if missing and folded:
            raise TargetError(f"modules {missing} have no lattice cell and M{folded[0]} is at "
                              f"θ = {math.degrees(config.modules[folded[0]].theta):.1f}°: their "
                              "cells cannot be recovered from the connections off θ = 90°")
        if self.placement == EXACT:
            root_cell = config.modules[config.root].cell
            assert root_cell is not None
            if root_cell not in self.cells:
                raise TargetError(f"exact target does not contain the root M{config.root}'s cell "
                                  f"{list(root_cell)}, and the root never moves")
            pinned = self.pins.get(config.root)
            if pinned is not None and pinned != root_cell:
                raise TargetError(f"exact target pins the root M{config.root} to {list(pinned)}, "
                                  f"but it stays at {list(root_cell)}")

    # ------------------------------------------------------------------ goal test
    def matches(self, cells: Mapping[int, Cell]) -> bool:
        """True if modules at `cells` (id -> cell) form the target under its placement and pins."""
        if self.placement == EXACT:
            if frozenset(cells.values()) != self.cells or len(cells) != len(self.cells):
                return False
            return all(cells.get(m) == c for m, c in self.pins.items())
        # _normalise inlined (the search asks this of every candidate move's landing)
        vals = list(cells.values())
        mx, my = min([c[0] for c in vals]), min([c[1] for c in vals])
        shape = frozenset([(x - mx, y - my) for x, y in vals])
        if len(shape) != len(cells):
            return False
        if not self.pins:
            for vshape, _ in self._variants:
                if vshape == shape:
                    return True
            return False
        for vshape, vpins in self._variants:
            if vshape == shape and all(
                    m in cells and (cells[m][0] - mx, cells[m][1] - my) == c for m, c in vpins):
                return True
        return False

    def distance(self, cells: Mapping[int, Cell], anchor: Cell | None = None) -> int:
        """Heuristic (not a bound): target cells left empty under the best placement.

        anchor: a cell that never moves (the root's): only placements with a target cell on
        it are tried (every placement that could be reached keeps the root where it is)."""
        occupied = frozenset(cells.values())
        if self.placement == EXACT:
            return len(self.cells - occupied) + sum(cells.get(m) != c for m, c in self.pins.items())
        shape, off = _normalise(occupied)
        best = len(self.cells) + len(self.pins)
        for vshape, vpins in self._variants:
            if anchor is not None:
                ax, ay = anchor[0] - off[0], anchor[1] - off[1]
                offsets = {(ax - x, ay - y) for x, y in vshape}
            else:
                offsets = {(sx - vx, sy - vy) for sx, sy in list(shape)[:1] for vx, vy in vshape}
            for ox, oy in offsets:
                d = sum((x + ox, y + oy) not in shape for x, y in vshape)
                if d >= best:
                    continue
                d += sum((cells[m][0] - off[0], cells[m][1] - off[1]) != (c[0] + ox, c[1] + oy)
                         for m, c in vpins if m in cells)
                best = min(best, d)
        return best

    def placements(self, anchor: Cell) -> list[Placement]:
        """Every placement (shape, pins, offset; absolute lattice cells) with a cell on `anchor`
        (the root's cell, which no move changes); the exact target's own cells if EXACT."""
        if self.placement == EXACT:
            return [(self.cells, tuple(self.pins.items()), (0, 0))]
        return [(vshape, vpins, (anchor[0] - x, anchor[1] - y))
                for vshape, vpins in self._variants for x, y in vshape]

    @staticmethod
    def distance_to(cells: Mapping[int, Cell], placements: Iterable[Placement]
                    ) -> int:
        """Heuristic (not a bound): fewest target cells left empty (+ pins off) over placements."""
        occupied = set(cells.values())
        best = None
        for shape, pins, (ox, oy) in placements:
            d = sum((x + ox, y + oy) not in occupied for x, y in shape)
            d += sum(cells.get(m) != (c[0] + ox, c[1] + oy) for m, c in pins)
            best = d if best is None else min(best, d)
        return 0 if best is None else best

    # ------------------------------------------------------------------ forms
    def to_dict(self) -> dict[str, Any]:
        """The file form (cells as a list)."""
        out: dict[str, Any] = {"placement": PLACEMENT_NAMES[self.placement],
                               "cells": [list(c) for c in sorted(self.cells)]}
        if self.pins:
            out["pins"] = {m: list(c) for m, c in self.pins.items()}
        return out

    def rows(self) -> list[str]:
        """The shape drawn as text rows ('#'/'.'), top row first."""
        xs = [c[0] for c in self.cells]
        ys = [c[1] for c in self.cells]
        return ["".join("#" if (x, y) in self.cells else "." for x in range(min(xs), max(xs) + 1))
                for y in range(max(ys), min(ys) - 1, -1)]


def _check_connected(cells: frozenset[Cell]) -> None:
    start = next(iter(cells))
    seen = {start}
    stack = [start]
    while stack:
        x, y = stack.pop()
        for nb in ((x + 1, y), (x - 1, y), (x, y + 1), (x, y - 1)):
            if nb in cells and nb not in seen:
                seen.add(nb)
                stack.append(nb)
    if len(seen) != len(cells):
        rest = sorted(cells - seen)
        raise TargetError(f"the target is not connected: cells {[list(c) for c in rest[:6]]}"
                          f"{' …' if len(rest) > 6 else ''} do not touch the cell {list(start)}'s part "
                          "(edge to edge)")


def parse_rows(text: Any, origin: Cell, where: str) -> list[Cell]:
    """Cells of a text drawing: '#' occupied, '.' or ' ' empty, top row = highest y."""
    if not isinstance(text, str):
        raise TargetError(f"{where}: rows must be text ('#' occupied, '.' empty)")
    lines = [ln.rstrip() for ln in text.splitlines()]
    while lines and not lines[-1].strip():
        lines.pop()
    while lines and not lines[0].strip():
        lines.pop(0)
    if not lines:
        raise TargetError(f"{where}: rows draw no cell")
    out = []
    top = len(lines) - 1
    for r, line in enumerate(lines):
        for x, ch in enumerate(line):
            if ch == "#":
                out.append((origin[0] + x, origin[1] + top - r))
            elif ch not in ". ":
                raise TargetError(f"{where}: row {r + 1} column {x + 1}: {ch!r} is neither '#' nor '.'")
    return out


def parse_target(data: Any, source: str = "<target>") -> TargetShape:
    """Target from the YAML document; TargetError names the file and the item."""
    if not isinstance(data, Mapping):
        raise TargetError(f"{source}: top level is not a mapping")
    unknown = set(data) - _KEYS
    if unknown:
        raise TargetError(f"{source}: unknown keys {sorted(unknown)} (known: {sorted(_KEYS)})")
    name = data.get("placement", "translate")
    if not isinstance(name, str) or name.lower() not in PLACEMENTS:
        raise TargetError(f"{source}: placement {name!r} is not exact, translate or rigid")
    placement = PLACEMENTS[name.lower()]
    if ("cells" in data) == ("rows" in data):
        raise TargetError(f"{source}: give the cells either as 'cells' ([x, y] list) or as 'rows' "
                          "(text), exactly one of them")
    origin = _cell(data.get("origin", [0, 0]), f"{source}: origin")
    if "cells" in data:
        raw = data["cells"]
        if not isinstance(raw, list) or not raw:
            raise TargetError(f"{source}: cells must be a non-empty list of [x, y]")
        cells = [(_cell(c, f"{source}: cells[{n}]")) for n, c in enumerate(raw)]
        cells = [(x + origin[0], y + origin[1]) for x, y in cells]
    else:
        cells = parse_rows(data["rows"], origin, f"{source}: rows")
    dup = sorted(c for c, k in Counter(cells).items() if k > 1)
    if dup:
        raise TargetError(f"{source}: cells {[list(c) for c in dup]} are listed more than once")
    pins_raw = data.get("pins", {}) or {}
    if not isinstance(pins_raw, Mapping):
        raise TargetError(f"{source}: pins must map module ids to cells")
    pins = {}
    for mid, c in pins_raw.items():
        if isinstance(mid, bool) or not isinstance(mid, int) or not 0 <= mid <= 0xFFFF:
            raise TargetError(f"{source}: pin {mid!r} is not a module id 0..65535")
        pins[mid] = _cell(c, f"{source}: pins[{mid}]")
    try:
        return TargetShape(frozenset(cells), placement, pins)
    except TargetError as err:
        raise TargetError(f"{source}: {err}") from err


def load_target(path: str | Path) -> TargetShape:
    """Load a target-shape YAML file."""
    p = Path(path)
    try:
        data = yaml.safe_load(p.read_text(encoding="utf-8"))
    except (OSError, yaml.YAMLError) as err:
        raise TargetError(f"{p}: cannot read: {err}") from err
    return parse_target(data, str(p))


def from_fields(cells_x: Iterable[int], cells_y: Iterable[int], placement: int,
                pinned_ids: Iterable[int] = (), pinned_x: Iterable[int] = (),
                pinned_y: Iterable[int] = ()) -> TargetShape:
    """Target from the TargetShape message's arrays (lengths and ranges checked)."""
    xs, ys = [int(v) for v in cells_x], [int(v) for v in cells_y]
    if len(xs) != len(ys):
        raise TargetError(f"target_shape: {len(xs)} cells_x but {len(ys)} cells_y")
    ids, px, py = [int(v) for v in pinned_ids], [int(v) for v in pinned_x], [int(v) for v in pinned_y]
    if not len(ids) == len(px) == len(py):
        raise TargetError(f"target_shape: {len(ids)} pinned_ids, {len(px)} pinned_x, {len(py)} pinned_y")
    cells = [(_int(x, f"target_shape cell {n} x"), _int(y, f"target_shape cell {n} y"))
             for n, (x, y) in enumerate(zip(xs, ys))]
    dup = sorted(c for c, k in Counter(cells).items() if k > 1)
    if dup:
        raise TargetError(f"target_shape: cells {[list(c) for c in dup]} are listed more than once")
    if len(set(ids)) != len(ids):
        raise TargetError("target_shape: a module is pinned twice")
    if placement not in PLACEMENT_NAMES:
        raise TargetError(f"target_shape: placement {placement} is not EXACT 0, TRANSLATE 1 or RIGID 2")
    return TargetShape(frozenset(cells), placement, dict(zip(ids, zip(px, py))))
