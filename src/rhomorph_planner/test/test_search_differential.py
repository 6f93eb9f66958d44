"""The target-shape search against an exhaustive search over the dry run (bench/fuzz_shape_planner.py):
every free edge pair × every latched connection through the plain `Planner.morphpivoting`, no
move generator, no filter, no cache, its own goal test. Seeded slices of the fuzzer, and the
mismatches it found, each pinned by a test of its own."""
from __future__ import annotations

import math
from types import ModuleType

import pytest

from rhomorph_planner.algorithm import Planner
from rhomorph_planner.search import FOUND, NO_SEQUENCE, plan_to_target
from rhomorph_planner.target import parse_target

from planner_fleets import bench_module, three


def fuzz_module() -> ModuleType:
    """bench/fuzz_shape_planner.py, imported from the checkout."""
    return bench_module("fuzz_shape_planner")


def test_an_off_lattice_start_is_planned_as_the_dry_run_explores_it() -> None:
    # A fleet at rest with a module folded (a cancelled morph leaves one so): the dry run plans
    # from it (the morph back brings every moved module to 90°), the planner refused it ("not on
    # the lattice"). And its own cells at θ = 90° are a state of their own, two steps away (the
    # state identity must hold θ, else that state is taken for the start).
    fuzz = fuzz_module()
    bent = three().with_thetas({3: math.radians(80.0)})
    reach = fuzz.exhaustive(bent, 120.0)
    assert reach.complete and len(reach.states) == 4
    own = parse_target({"rows": "#.\n##", "placement": "exact"})  # the start's cells
    res = plan_to_target(bent, own)
    assert res.outcome == FOUND and res.proven_shortest
    assert len(res.pairs) == 2 == fuzz.ref_optimum(reach, {"placement": "exact", "cells": sorted(own.cells),
                                                           "pins": {}})
    final = Planner().plan(bent, res.pairs).final
    assert fuzz.on_lattice(final) and own.matches({m: s.cell for m, s in final.modules.items()})
    one = plan_to_target(bent, parse_target({"rows": "##\n#.", "placement": "exact"}))
    assert one.outcome == FOUND and len(one.pairs) == 1
    line = plan_to_target(bent, parse_target({"rows": "###"}))
    assert line.outcome == NO_SEQUENCE and line.states_searched == len(reach.states) == 4


@pytest.mark.parametrize("seed,sizes", [(11, [3, 4]), (12, [4, 3, 5])])
def test_planner_agrees_with_the_exhaustive_search_on_random_cases(seed, sizes) -> None:
    # random fleets (2×2 loops or not, partial latching, orientations, root anywhere, root_edge,
    # some folded off 90°) and targets (the start, reachable states with pins, random shapes,
    # swapped pins; exact / translate / rigid; cells or rows): plan iff the reference has one,
    # of its length, proven; "no sequence" with the reference's state count; the plan re-proven;
    # and on every reachable state the accepted moves ⊆ the generator's candidates = its moves
    fuzz = fuzz_module()
    tally = fuzz.run(seed, 8, sizes, 6, ref_budget_s=20.0, deadline_s=120.0, verbose=False,
                     max_states=10, off_lattice=0.3, either_end=0.3)
    assert not tally.mismatches, "\n".join(tally.mismatches)
    assert sum(tally.targets.values()) >= 20
    assert tally.outcomes[FOUND] >= 5 and tally.outcomes[NO_SEQUENCE] + tally.outcomes["no_legal_move"] >= 3
    assert tally.states_checked >= 8


def test_the_split_shortcut_changes_nothing() -> None:
    # the reference skips the dry run of a pair whose release splits the structure (the dry run's
    # own WOULD_SPLIT, which refuses it whatever the morph does): same states, same moves
    from rhomorph_kinematics import lattice

    fuzz = fuzz_module()
    fleets = [three(),
              lattice.configuration_from_lattice({1: (0, 0), 2: (1, 0), 3: (2, 0), 4: (0, 1)}, {}, root=2),
              lattice.configuration_from_lattice({1: (0, 0), 2: (1, 0), 3: (0, 1), 4: (1, 1), 5: (2, 1)},
                                                 {}, root=5)]
    for config in fleets:
        plain = fuzz.exhaustive(config, 300.0, split_first=False)
        quick = fuzz.exhaustive(config, 300.0)
        assert plain.complete and quick.complete
        assert quick.dry_runs < plain.dry_runs
        assert plain.states.keys() == quick.states.keys()
        for key, st in plain.states.items():
            assert st.moves == quick.states[key].moves and st.depth == quick.states[key].depth


def test_a_fleet_whose_cells_contradict_its_connections_is_refused() -> None:
    # paper (a) with M3 declared at (-1, 1) while its connection M1.P2-M3.P3 puts it at (0, 1):
    # the loader accepts it (no overlap, no loop), the dry run ends its first step with the cells
    # from FK, the planner predicted its moves from the declared cells and answered a one-step
    # target with two steps. Now it is refused, naming the module, before any search.
    from rhomorph_kinematics.configuration import Configuration

    from rhomorph_planner.target import TargetError, TargetShape

    doc = three().to_dict()
    doc["modules"][2]["cell"] = [-1, 1]
    config = Configuration.from_dict(doc, "<test>")
    one_step = TargetShape(frozenset({(0, 0), (1, 1), (0, 1)}), 0)
    fuzz = fuzz_module()
    reach = fuzz.exhaustive(config, 120.0)
    assert fuzz.ref_optimum(reach, {"placement": "exact", "cells": sorted(one_step.cells), "pins": {}}) == 1
    with pytest.raises(TargetError, match=r"M3 is declared at cell \[-1, 1\] orientation 1, its "
                                          r"connections put it at \[0, 1\]"):
        plan_to_target(config, one_step)
    plan_to_target(three(), one_step)  # the consistent fleet is planned


def test_a_square_with_an_unlatched_face_agrees_with_the_exhaustive_search() -> None:
    # a 2×2 block + 1 whose M1-M3 faces touch but are not latched (no loop, two free edges that
    # coincide): every target kind of the fuzzer, and the generator on all 5 reachable states
    import random

    from rhomorph_kinematics import lattice

    from rhomorph_planner.moves import MoveGenerator

    fuzz = fuzz_module()
    cells = {1: (0, 0), 2: (1, 0), 3: (0, 1), 4: (1, 1), 5: (2, 1)}
    full = lattice.configuration_from_lattice(cells, root=5)
    drop = next(c for c in full.connections if {c.module_a, c.module_b} == {1, 3})
    config = lattice.configuration_from_lattice(cells, root=5, connections=full.connections - {drop})
    reach = fuzz.exhaustive(config, 120.0)
    assert reach.complete and len(reach.states) == 5
    tally = fuzz.Tally()
    fuzz.check_generator(reach, MoveGenerator(), tally, "square with an unlatched face")
    for kind, doc in fuzz.targets_for(config, reach, random.Random(3), 10):
        fuzz.check_target(config, reach, kind, doc, tally, "square with an unlatched face", 120.0)
    assert not tally.mismatches, "\n".join(tally.mismatches)
    assert tally.states_checked == 5 and tally.outcomes[FOUND] >= 3
