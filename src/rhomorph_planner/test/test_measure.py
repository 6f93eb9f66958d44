"""The measured configuration (FK of measured θ, magnets) against the model (issue 17, 14.3)."""
from __future__ import annotations

import math

import pytest
from rhomorph_kinematics.configuration import Connection

from planner_fleets import PAIR_A, demo, three
from rhomorph_planner.algorithm import Planner
from rhomorph_planner.measure import compare_reported, describe_difference, measure_configuration

HOLD4 = (True, True, True, True)


def _step_a():  # type: ignore[no-untyped-def]
    return Planner().plan(three(), [PAIR_A]).steps[0]


def test_a_fleet_at_the_model_s_theta_agrees() -> None:
    m = measure_configuration(three(), three().thetas(), magnets={i: HOLD4 for i in (1, 2, 3)})
    assert m.agrees and m.config == three() and m.describe() == ""


def test_measured_theta_that_closes_the_loop_is_a_new_connection() -> None:
    """Paper (a): at the morph targets M2.P1 meets M3.P0 — a fault there leaves it latched."""
    step = _step_a()
    m = measure_configuration(three(), step.morph_targets)
    assert m.new == {PAIR_A.connect} and not m.gone
    assert m.config.connections == three().connections | {PAIR_A.connect}
    assert m.config.modules[2].theta == pytest.approx(step.morph_targets[2])
    assert "latched but not in the model: M2.P1–M3.P0" in m.describe()


def test_a_released_magnet_does_not_capture() -> None:
    step = _step_a()
    magnets = {1: HOLD4, 2: (True, False, True, True), 3: HOLD4}   # M2.P1 released
    assert measure_configuration(three(), step.morph_targets, magnets=magnets).agrees


def test_a_loop_pulled_apart_is_torn() -> None:
    """The connected loop of paper (a), θ back at 90° without the release: one edge pair of
    the loop is torn apart (a cut connection of the tree, the planner's parents kept)."""
    step = _step_a()
    connected = step.connected
    m = measure_configuration(connected, three().thetas())
    assert len(m.gone) == 1 and not m.new
    (torn,) = m.gone
    assert torn in connected.connections and m.config.connections == connected.connections - {torn}
    assert m.config.is_connected()
    # the same θ as at the connect: nothing torn
    assert measure_configuration(connected, step.morph_targets).agrees


def test_a_released_magnet_at_a_theta_that_lets_it_go_is_gone() -> None:
    step = _step_a()
    rel, edge = step.releasing_module, step.releasing_edge
    magnets = {i: HOLD4 for i in (1, 2, 3)}
    magnets[rel] = tuple(e != edge for e in range(4))
    m = measure_configuration(step.connected, step.morph_targets, magnets=magnets)
    assert m.gone == {PAIR_A.disconnect} and m.config.connections == step.released.connections
    # below the torque floor the mate's magnet holds it: still latched
    low = dict(step.morph_targets)
    low[rel] = math.radians(50.0)
    cfg = step.connected.with_thetas(low)
    assert PAIR_A.disconnect in measure_configuration(cfg, low, magnets=magnets).config.connections


def test_a_release_that_would_split_the_fleet_did_not_happen() -> None:
    magnets = {1: HOLD4, 2: HOLD4, 3: (True, True, True, False)}     # M3.P3 off, M1.P2 on
    m = measure_configuration(three(), three().thetas(), magnets=magnets)
    assert m.agrees  # M3 hangs on that one connection: it cannot have come apart


def test_two_lattice_shapes_at_90_look_alike_to_fk_but_not_to_a_latch_sensor() -> None:
    """The relaunch of issue 14.3: the state says F, the hardware restarted as μ, all at 90°."""
    mu, pairs = demo("mu_seven.yaml", "mu_to_f_pairs.yaml")
    f = Planner().plan(mu, pairs).final
    assert measure_configuration(f, mu.thetas()).agrees       # FK's blind spot (documented)
    seen = compare_reported(f, mu.connections)
    assert not seen.agrees and seen.config.connections == mu.connections
    assert seen.new == mu.connections - f.connections and seen.gone == f.connections - mu.connections


def test_describe_difference_lists_both_sides_sorted() -> None:
    a, b = Connection(5, 1, 6, 3), Connection(1, 0, 2, 2)
    assert describe_difference(frozenset({a}), frozenset({b})) == (
        "latched but not in the model: M1.P0–M2.P2; in the model but not latched: M5.P1–M6.P3")
