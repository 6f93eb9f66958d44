"""Target-shape files: both cell forms, every validation error on its own, the goal test."""
from __future__ import annotations

import pytest
import yaml

from rhomorph_planner.errors import ErrorCode
from rhomorph_planner.target import (EXACT, RIGID, TRANSLATE, TargetError, TargetShape, from_fields,
                                     load_target, parse_target)

from planner_fleets import CONFIG_DIR, demo

F_CELLS = [[0, 2], [1, 2], [2, 2], [3, 2], [2, 1], [3, 1], [3, 0]]
F_ROWS = "####\n..##\n...#\n"


def _err(data, match: str) -> TargetError:
    with pytest.raises(TargetError, match=match) as info:
        parse_target(data, "t.yaml")
    assert info.value.code == ErrorCode.INVALID_TARGET
    return info.value


def test_rows_and_cells_describe_the_same_shape() -> None:
    a = parse_target({"placement": "exact", "cells": F_CELLS})
    b = parse_target({"placement": "exact", "rows": F_ROWS})
    assert a == b and a.placement == EXACT
    assert a.rows() == ["####", "..##", "...#"]
    assert parse_target({"rows": "#\n#", "origin": [5, -3]}).cells == {(5, -3), (5, -2)}
    assert parse_target({"rows": "#"}).placement == TRANSLATE


def test_the_shipped_f_target_is_the_docs_f() -> None:
    target = load_target(CONFIG_DIR / "mu_to_f_target.yaml")
    assert target.cells == {tuple(c) for c in F_CELLS} and target.placement == EXACT
    config, _ = demo("mu_seven.yaml", "mu_to_f_pairs.yaml")
    target.check_fleet(config)


@pytest.mark.parametrize("data, match", [
    ({"cells": [[0, 0], [0, 0], [1, 0]]}, r"listed more than once"),
    ({"cells": [[0, 0], [2, 0]]}, r"not connected"),
    ({"rows": "#.#"}, r"not connected"),
    ({"cells": [[0, 0.5]]}, r"not an integer"),
    ({"cells": [[0, True]]}, r"not an integer"),
    ({"cells": [[0, 10 ** 9]]}, r"outside"),
    ({"cells": [[0]]}, r"not a cell"),
    ({"cells": []}, r"non-empty"),
    ({"cells": [[0, 0]], "rows": "#"}, r"exactly one"),
    ({}, r"exactly one"),
    ({"rows": "#x"}, r"neither"),
    ({"rows": "\n\n"}, r"no cell"),
    ({"rows": "#", "placement": "anywhere"}, r"placement"),
    ({"rows": "#", "colour": 1}, r"unknown keys"),
    ({"rows": "##", "pins": {1: [5, 5]}}, r"not a cell of the target"),
    ({"rows": "##", "pins": {1: [0, 0], 2: [0, 0]}}, r"same cell"),
    ({"rows": "##", "pins": {-1: [0, 0]}}, r"module id"),
    ({"rows": "##", "origin": [0.5, 0]}, r"not an integer"),
    ("cells", r"not a mapping"),
])
def test_every_malformed_target_gets_its_own_error(data, match) -> None:
    _err(data, match)


def test_fleet_checks_count_pins_and_the_root_cell() -> None:
    config, _ = demo("mu_seven.yaml", "mu_to_f_pairs.yaml")
    with pytest.raises(TargetError, match=r"6 cells but the fleet has 7 modules"):
        parse_target({"cells": F_CELLS[:6]}).check_fleet(config)
    with pytest.raises(TargetError, match=r"M9, which is not a module"):
        parse_target({"cells": F_CELLS, "pins": {9: [0, 2]}}).check_fleet(config)
    shifted = [[x + 1, y] for x, y in F_CELLS]   # M1 (the root) sits at (0, 2)
    with pytest.raises(TargetError, match=r"does not contain the root M1's cell \[0, 2\]"):
        parse_target({"placement": "exact", "cells": shifted}).check_fleet(config)
    parse_target({"placement": "translate", "cells": shifted}).check_fleet(config)
    with pytest.raises(TargetError, match=r"pins the root M1 to \[1, 2\]"):
        parse_target({"placement": "exact", "cells": F_CELLS, "pins": {1: [1, 2]}}).check_fleet(config)


def test_goal_test_follows_the_placement() -> None:
    line = {1: (0, 0), 2: (1, 0), 3: (2, 0)}
    up = {1: (4, 4), 2: (4, 5), 3: (4, 6)}
    exact = parse_target({"placement": "exact", "cells": [[0, 0], [1, 0], [2, 0]]})
    trans = parse_target({"placement": "translate", "cells": [[7, 1], [8, 1], [9, 1]]})
    rigid = parse_target({"placement": "rigid", "cells": [[7, 1], [8, 1], [9, 1]]})
    assert exact.matches(line) and not exact.matches({1: (1, 0), 2: (2, 0), 3: (3, 0)})
    assert trans.matches(line) and not trans.matches(up)
    assert rigid.matches(line) and rigid.matches(up)
    assert exact.distance(line) == 0 and exact.distance({1: (0, 0), 2: (1, 0), 3: (1, 1)}) == 1


def test_pins_move_with_the_shape() -> None:
    line = {1: (0, 0), 2: (1, 0), 3: (2, 0)}
    pinned = parse_target({"placement": "translate", "rows": "###", "pins": {1: [0, 0]}})
    assert pinned.matches(line)
    assert not pinned.matches({1: (2, 0), 2: (1, 0), 3: (0, 0)})
    turned = parse_target({"placement": "rigid", "rows": "#\n#\n#", "pins": {3: [0, 0]}})
    assert turned.matches(line)          # a quarter turn puts the bottom cell at either end
    assert not parse_target({"placement": "translate", "rows": "#\n#\n#",
                             "pins": {3: [0, 0]}}).matches(line)


def test_message_fields_are_checked_like_the_file() -> None:
    t = from_fields([0, 1], [0, 0], RIGID, [2], [1], [0])
    assert t.pins == {2: (1, 0)} and t.placement == RIGID
    for args, match in [(([0, 1], [0], 0), "cells_x"), (([0, 0], [0, 0], 0), "more than once"),
                        (([0, 1], [0, 0], 7), "placement"), (([0, 2], [0, 0], 0), "not connected"),
                        (([0, 1], [0, 0], 0, [1], [], []), "pinned_x"),
                        (([0, 1], [0, 0], 0, [1, 1], [0, 1], [0, 0]), "pinned twice")]:
        with pytest.raises(TargetError, match=match):
            from_fields(*args)


def test_load_target_names_the_file(tmp_path) -> None:
    p = tmp_path / "bad.yaml"
    p.write_text("rows: [", encoding="utf-8")
    with pytest.raises(TargetError, match=str(p)):
        load_target(p)
    p.write_text(yaml.safe_dump({"cells": [[0, 0], [3, 3]]}), encoding="utf-8")
    with pytest.raises(TargetError, match=r"bad.yaml: the target is not connected"):
        load_target(p)


def _plain_matches(target: TargetShape, cells: dict) -> bool:
    """The goal test written the plain way: every placement's cells and pins compared."""
    occupied = list(cells.values())
    if len(set(occupied)) != len(occupied):
        return False
    if target.placement == EXACT:
        return set(occupied) == set(target.cells) and len(cells) == len(target.cells) and all(
            cells.get(m) == c for m, c in target.pins.items())
    for k in (range(4) if target.placement == RIGID else range(1)):
        def turn(c, k=k):
            x, y = c
            for _ in range(k):
                x, y = -y, x
            return x, y
        shape = [turn(c) for c in target.cells]
        ox = min(x for x, _ in occupied) - min(x for x, _ in shape)
        oy = min(y for _, y in occupied) - min(y for _, y in shape)
        if {(x + ox, y + oy) for x, y in shape} == set(occupied) and all(
                m in cells and cells[m] == (turn(c)[0] + ox, turn(c)[1] + oy)
                for m, c in target.pins.items()):
            return True
    return False


def test_goal_test_equals_the_plain_comparison_of_every_placement() -> None:
    """`TargetShape.matches` (normalising inlined, no pin loop without pins) says what comparing
    the cells with every placement of the shape says: random shapes, every placement, pins or
    none, the shape itself moved and turned, one cell moved, two modules on one cell."""
    import random
    rng = random.Random(57)
    answers = {True: 0, False: 0}
    for _ in range(300):
        n = rng.randint(1, 7)
        cells = [(0, 0)]
        while len(cells) < n:
            x, y = rng.choice(cells)
            dx, dy = rng.choice(((1, 0), (-1, 0), (0, 1), (0, -1)))
            if (x + dx, y + dy) not in cells:
                cells.append((x + dx, y + dy))
        placement = rng.choice((EXACT, TRANSLATE, RIGID))
        pins = {m + 1: c for m, c in enumerate(cells) if rng.random() < 0.3}
        target = TargetShape(frozenset(cells), placement, pins)
        k, ox, oy = rng.randrange(4), rng.randint(-3, 3), rng.randint(-3, 3)
        ids = list(range(1, n + 1))
        if rng.random() < 0.5:
            rng.shuffle(ids)
        for variant in range(4):
            turned = [(x, y) for x, y in cells]
            for _ in range(k if variant else 0):
                turned = [(-y, x) for x, y in turned]
            fleet = {m: (x + ox * (variant > 0), y + oy * (variant > 0)) for m, (x, y) in zip(ids, turned)}
            if variant == 2:
                m = rng.choice(ids)
                fleet[m] = (fleet[m][0] + rng.choice((-1, 1)), fleet[m][1])
            if variant == 3 and n > 1:
                a, b = rng.sample(ids, 2)
                fleet[a] = fleet[b]
            want = _plain_matches(target, fleet)
            assert target.matches(fleet) == want, (cells, placement, pins, fleet)
            answers[want] += 1
    assert answers[True] >= 100 and answers[False] >= 300
