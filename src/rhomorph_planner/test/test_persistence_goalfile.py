"""Atomic persistence of the configuration, goal files, and the error-code mirror."""
from __future__ import annotations

import os
from pathlib import Path

import pytest
from rhomorph_kinematics.configuration import Connection

from rhomorph_planner.algorithm import Planner
from rhomorph_planner.errors import ConfigurationStoreError, ErrorCode, GoalFileError
from rhomorph_planner.goalfile import load_goal, parse_goal
from rhomorph_planner.persistence import load_configuration, save_configuration

from planner_fleets import PAIR_A, three


def test_round_trip_keeps_topology_cells_theta_and_tree_parents(tmp_path: Path) -> None:
    plan = Planner().plan(three(), [PAIR_A])
    path = tmp_path / "state.yaml"
    save_configuration(path, plan.final, plan.final_parents)
    config, parents = load_configuration(path)
    assert config == plan.final
    assert {m: s.cell for m, s in config.modules.items()} == {1: (0, 0), 2: (1, 0), 3: (1, 1)}
    assert parents[3] == Connection(2, 1, 3, 0)
    assert [p.name for p in tmp_path.iterdir()] == ["state.yaml"]  # no temp file left


def test_a_failed_replace_leaves_the_old_file_intact(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    path = tmp_path / "state.yaml"
    save_configuration(path, three())
    before = path.read_text()

    def boom(src: str, dst: str) -> None:
        raise OSError("disk gone")

    monkeypatch.setattr(os, "replace", boom)
    plan = Planner().plan(three(), [PAIR_A])
    with pytest.raises(ConfigurationStoreError, match="disk gone"):
        save_configuration(path, plan.final)
    assert path.read_text() == before
    assert [p.name for p in tmp_path.iterdir()] == ["state.yaml"]


def test_a_corrupt_state_file_is_a_typed_error(tmp_path: Path) -> None:
    path = tmp_path / "state.yaml"
    path.write_text("modules: [{id: 1, theta_deg: 300}]\n")
    with pytest.raises(ConfigurationStoreError, match="state.yaml"):
        load_configuration(path)


def test_goal_file_parses_pairs_and_speed(tmp_path: Path) -> None:
    path = tmp_path / "g.yaml"
    path.write_text("pairs:\n  - {connect: [2, 1, 3, 0], disconnect: [1, 2, 3, 3]}\nmax_speed: 0.4\n")
    goal = load_goal(path)
    assert goal.pairs == (((2, 1, 3, 0), (1, 2, 3, 3)),) and goal.max_speed == 0.4


@pytest.mark.parametrize("doc, match", [
    ({}, "pairs"),
    ({"pairs": [{"connect": [1, 2, 3]}]}, "exactly"),
    ({"pairs": [{"connect": [1, 2, 3], "disconnect": [1, 2, 3, 4]}]}, r"pairs\[0\].connect"),
    ({"pairs": [{"connect": [1, 2, 3, -1], "disconnect": [1, 2, 3, 4]}]}, r"connect\[3\] \(edge_b\): -1 is not an edge 0..3"),
    ({"pairs": [], "max_speed": -1}, "max_speed"),
])
def test_bad_goal_files_name_the_item(doc: object, match: str) -> None:
    with pytest.raises(GoalFileError, match=match):
        parse_goal(doc, "g.yaml")


def test_error_codes_mirror_the_action_definition() -> None:
    from rhomorph_msgs.action import Reconfigure

    for code in ErrorCode:
        assert getattr(Reconfigure.Result, f"ERROR_{code.name}") == int(code)


@pytest.mark.parametrize("connect, field, words", [
    ([2, 257, 3, 0], "connect[1] (edge_a)", "not an edge 0..3"),
    ([65538, 1, 3, 0], "connect[0] (module_a)", "not a module id"),
    ([2, 1, 0, 0], "connect[2] (module_b)", "not a module id"),
    ([2, 1, 3, 1.0], "connect[3] (edge_b)", "not an integer"),
    ([2, True, 3, 0], "connect[1] (edge_a)", "not an integer"),
])
def test_numbers_that_a_message_would_wrap_are_refused_naming_entry_and_field(
        connect: list, field: str, words: str) -> None:
    from rhomorph_planner.conversions import pairs_to_goal
    from rhomorph_planner.errors import GoalFileError
    from rhomorph_planner.goalfile import parse_goal

    with pytest.raises(GoalFileError, match=r"pairs\[0\]\." + field.replace("[", r"\[").replace(
            "]", r"\]").replace("(", r"\(").replace(")", r"\)") + ".*" + words):
        parse_goal({"pairs": [{"connect": connect, "disconnect": [1, 2, 3, 3]}]}, "g.yaml")
    with pytest.raises(GoalFileError, match="pairs"):
        pairs_to_goal([(connect, [1, 2, 3, 3])])
    goal = pairs_to_goal([([2, 1, 3, 0], [1, 2, 3, 3])])  # in range: unchanged
    assert (goal.pairs[0].connect.module_a, goal.pairs[0].connect.edge_a) == (2, 1)
