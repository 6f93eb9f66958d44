"""The target-shape search against the exhaustive search (bench/fuzz_shape_planner.py) on the
dimensions the first fuzz did not vary: fleets given without cells, non-default PlannerSettings,
method="greedy" (against the reference and against the BFS planner at n = 8..10), and searches
stopped by their deadline or a cancel at every point of their run (a tick clock). Seeded slices
of the fuzzer, and each mismatch it found pinned by a test of its own."""
from __future__ import annotations

from types import ModuleType

import pytest
from rhomorph_kinematics.configuration import Configuration

from rhomorph_planner.algorithm import Planner
from rhomorph_planner.search import FOUND, plan_to_target
from rhomorph_planner.target import TargetError, parse_target

from planner_fleets import bench_module, three


def fuzz_module() -> ModuleType:
    """bench/fuzz_shape_planner.py, imported from the checkout."""
    return bench_module("fuzz_shape_planner")


def _without_cells(config: Configuration, keep_root: bool) -> Configuration:
    doc = config.to_dict()
    for entry in doc["modules"]:
        if not (keep_root and entry["id"] == config.root):
            entry.pop("cell")
    return Configuration.from_dict(doc, "<test fleet without cells>")


def test_a_fleet_file_with_only_the_roots_cell_is_planned_as_the_fleet_with_its_cells() -> None:
    # paper (a) as a file with explicit connections and the root's cell only: the dry run
    # recovers every cell from FK after its first step (anchored at the root's cell), so the
    # exhaustive search reaches the one-step target; the planner refused the fleet ("modules
    # [2, 3] have no lattice cell: the fleet is not on the lattice") though every θ is 90° and
    # the connections place every module. Now its cells are completed from FK first.
    fuzz = fuzz_module()
    full = three()
    given = _without_cells(full, keep_root=True)
    assert {m: s.cell for m, s in given.modules.items()} == {1: (0, 0), 2: None, 3: None}
    one_step = parse_target({"rows": "##\n#.", "placement": "exact"})
    reach = fuzz.exhaustive(full, 120.0)
    want = fuzz.ref_optimum(reach, {"placement": "exact", "cells": sorted(one_step.cells), "pins": {}})
    assert want == 1
    res = plan_to_target(given, one_step)
    assert res.outcome == FOUND and len(res.pairs) == want and res.proven_shortest
    # the plain dry run of the file's own fleet accepts the plan and ends in the target
    final = Planner().plan(given, res.pairs).final
    assert one_step.matches({m: s.cell for m, s in final.modules.items()})
    # its own shape: nothing to do (its cells are FK's), as for the fleet with its cells
    start = parse_target({"rows": "#.\n##", "placement": "exact"})
    assert plan_to_target(given, start).pairs == [] == plan_to_target(full, start).pairs


def test_a_fleet_file_without_any_cell_is_refused_naming_the_roots_cell() -> None:
    # no cell at all: the dry run never recovers one (FK is anchored at the root's cell), so no
    # state of the exhaustive search has a shape; the planner refuses before a search, saying
    # what is missing (it said "the fleet is not on the lattice", which a fleet at θ = 90°
    # whose connections place every module is)
    given = _without_cells(three(), keep_root=False)
    with pytest.raises(TargetError, match=r"no lattice cell for the root M1"):
        plan_to_target(given, parse_target({"rows": "##\n#.", "placement": "translate"}))
    folded = _without_cells(three(), keep_root=True).with_thetas({3: 1.4})
    with pytest.raises(TargetError, match=r"modules \[2, 3\] have no lattice cell and M3 is at "
                                          r"θ = 80.2°"):
        plan_to_target(folded, parse_target({"rows": "##\n#.", "placement": "translate"}))


# the settings a user can choose (planner node parameters / `plan`): collision_samples,
# separation_mm (release_either_end is in the first fuzz's slices)
USER_SETTINGS = ["collision_samples=2", "collision_samples=6", "separation_mm=0.5", "separation_mm=100"]


@pytest.mark.parametrize("seed,variants", [(31, USER_SETTINGS),
                                           (32, ["contact 2 mm / 1 deg", "contact 15 mm / 8 deg",
                                                 "loop 0.5 mm / 0.2 deg", "lattice_tol 0.01 deg"])])
def test_planner_agrees_with_the_exhaustive_search_under_other_settings(seed, variants) -> None:
    # every fleet under one of the variants, the reference, the generator check (accepted ⊆
    # candidates = moves, predictions exact) and the planner alike
    fuzz = fuzz_module()
    tally = fuzz.run(seed, 3, [3, 4], 5, ref_budget_s=20.0, deadline_s=120.0, verbose=False,
                     max_states=10, off_lattice=0.2, either_end=0.3, settings_share=1.0,
                     variants=variants)
    assert not tally.mismatches, "\n".join(tally.mismatches)
    assert tally.skipped_fleets <= 1  # the reference over its 10 states
    assert sum(v for k, v in tally.fleets.items() if k.startswith("settings ")) == 3 - tally.skipped_fleets
    assert len([k for k in tally.fleets if k.startswith("settings ")]) >= 2
    assert tally.outcomes[FOUND] >= 3 and tally.states_checked >= 3


def test_greedy_and_stopped_searches_never_claim_more_than_the_exhaustive_search() -> None:
    # method="greedy" on every target (valid plan, no shorter than the optimum, true bound, no
    # "no sequence"), and every search stopped by its deadline and by a cancel at 4 points of
    # its run (tick clock): the full answer or no plan, nothing proven, bound ≤ the optimum
    fuzz = fuzz_module()
    tally = fuzz.run(33, 3, [3, 4], 5, ref_budget_s=20.0, deadline_s=120.0, verbose=False,
                     max_states=10, off_lattice=0.2, either_end=0.3, greedy=True, stops=4)
    assert not tally.mismatches, "\n".join(tally.mismatches)
    out = tally.outcomes
    assert out["greedy found"] >= 3
    assert out["stopped auto timeout"] >= 5 and out["cancel auto canceled"] >= 5
    assert out["stopped greedy timeout"] + out["cancel greedy canceled"] >= 5


def test_fleets_without_cells_agree_with_the_exhaustive_search() -> None:
    fuzz = fuzz_module()
    tally = fuzz.run(34, 4, [3, 4], 4, ref_budget_s=20.0, deadline_s=120.0, verbose=False,
                     max_states=10, cellless=1.0)
    assert not tally.mismatches, "\n".join(tally.mismatches)
    assert tally.fleets["no cells but the root's"] >= 2 and tally.outcomes["refused: no cells"] >= 2
    assert tally.outcomes[FOUND] >= 3


def test_greedy_against_the_bfs_planner_on_a_random_walk_of_eight_modules() -> None:
    # n = 8 (the reference is out of reach): the BFS planner's proven answer is the reference
    # of greedy and of the stopped searches; the walk's states go through the generator check
    fuzz = fuzz_module()
    tally = fuzz.run_walks(36, 1, [8], 1, 120.0, verbose=False, greedy=True, stops=2)
    assert not tally.mismatches, "\n".join(tally.mismatches)
    out = tally.outcomes
    assert out[FOUND] == 1 and out["greedy found"] == 1 and tally.states_checked == 1
    assert out["stopped greedy timeout"] + out["cancel greedy canceled"] >= 2
    assert out["stopped auto timeout"] + out["cancel auto canceled"] >= 1


def test_the_judge_catches_a_false_claim() -> None:
    # the checks of greedy / stopped answers can fail: a bound above the optimum, a plan
    # "proven shortest" above it, a "no sequence" where one exists
    import dataclasses

    fuzz = fuzz_module()
    config = three()
    reach = fuzz.exhaustive(config, 120.0)
    truth = {"placement": "exact", "cells": [(0, 0), (0, 1), (1, 1)], "pins": {}}
    want = fuzz.ref_optimum(reach, truth)
    target = parse_target({"cells": truth["cells"], "placement": "exact"})
    good = plan_to_target(config, target, method="greedy")
    stopped = plan_to_target(config, target, deadline_s=1.5, clock=fuzz.Ticks())
    assert want == 1 and good.outcome == FOUND and stopped.outcome == "timeout"
    for res, mode in ((good, "greedy"), (stopped, "stopped")):
        tally = fuzz.Tally()
        fuzz.judge(res, mode, want, reach, truth, config, tally, "ok", None, None)
        assert not tally.mismatches
    lies = [(dataclasses.replace(stopped, lower_bound=2), "stopped"),
            (dataclasses.replace(good, lower_bound=2), "greedy"),
            (dataclasses.replace(stopped, outcome="no_sequence"), "stopped"),
            (dataclasses.replace(stopped, outcome="no_sequence"), "greedy")]
    for res, mode in lies:
        tally = fuzz.Tally()
        fuzz.judge(res, mode, want, reach, truth, config, tally, "lie", None, None)
        assert tally.mismatches, (mode, res)
