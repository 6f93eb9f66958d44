"""Module geometry against an independent vertex construction; the paper's eqs (1)-(3), T_c."""
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from numpy.testing import assert_allclose
from rhomorph_kin_reference import frame_from_vertices, physical_vertices, tree_vertices

from rhomorph_kinematics import geometry as g
from rhomorph_kinematics.constants import A_MM, B_MM, THETA_MAX, THETA_MIN
from rhomorph_kinematics.errors import UnknownEdgeError
from rhomorph_kinematics.se2 import apply, inverse, transform

thetas = st.floats(min_value=THETA_MIN, max_value=THETA_MAX)
edges = st.integers(min_value=0, max_value=3)


def local_tree_vertices(theta, e0):
    """Independent: physical rhombus, relabelled, expressed in its own {O_i}."""
    v = tree_vertices(physical_vertices(theta), e0)
    return apply(inverse(frame_from_vertices(v)), v)


@settings(max_examples=200, deadline=None)
@given(thetas, edges)
def test_vertices_match_independent_construction(theta, e0):
    sigma = g.sigma_from_theta(theta, e0)
    assert_allclose(g.vertices_local(sigma), local_tree_vertices(theta, e0), atol=1e-9)


@settings(max_examples=200, deadline=None)
@given(thetas, edges, st.integers(min_value=1, max_value=3))
def test_child_transform_is_midpoint_and_reversed_direction(theta, e0, k):
    v = local_tree_vertices(theta, e0)
    start, end = v[k], v[(k + 1) % 4]
    t = g.edge_transform(k, g.sigma_from_theta(theta, e0))
    # the child's E0 runs end -> start: its V0 = (−a, 0) maps onto `end`, V1 onto `start`
    assert_allclose(apply(t, [[-A_MM, 0.0], [A_MM, 0.0]]), [end, start], atol=1e-9)


@pytest.mark.parametrize("deg", [45.0, 60.0, 90.0, 120.0, 135.0])
def test_printed_eq1_eq2_agree(deg):
    s = math.radians(deg)
    a = A_MM
    assert_allclose(g.edge_transform(1, s), transform(a + a * math.cos(s), a * math.sin(s), s + math.pi), atol=1e-12)
    assert_allclose(g.edge_transform(2, s), transform(2 * a * math.cos(s), 2 * a * math.sin(s), 0.0), atol=1e-12)


@pytest.mark.parametrize("deg", [45.0, 60.0, 120.0, 135.0, 90.0])
def test_printed_eq3_has_wrong_x_sign(deg):
    s = math.radians(deg)
    ours = g.edge_transform(3, s)
    printed = g.paper_printed_eq3(s)
    mid_e3 = (g.vertices_local(s)[3] + g.vertices_local(s)[0]) / 2
    assert_allclose(ours[:2, 2], mid_e3, atol=1e-12)
    assert_allclose(ours[:2, :2], printed[:2, :2], atol=1e-12)  # rotation Rz(σ) is right
    assert ours[0, 2] == pytest.approx(-(printed[0, 2]))  # only the x sign differs
    if deg == 90.0:
        # printed eq (3) would put E3's midpoint on E1's
        assert_allclose(printed[:2, 2], g.edge_midpoint_local(1, s), atol=1e-12)


@settings(max_examples=100, deadline=None)
@given(thetas)
def test_center_transform_squares_to_e2(sigma):
    tc = g.center_transform(sigma)
    assert_allclose(tc @ tc, g.edge_transform(2, sigma), atol=1e-9)
    assert_allclose(g.center_local(sigma), g.vertices_local(sigma).mean(axis=0), atol=1e-9)


def test_center_off_axis_unless_square():
    assert g.center_local(math.radians(90))[0] == pytest.approx(0.0, abs=1e-12)
    assert abs(g.center_local(math.radians(120))[0]) > 50.0


@settings(max_examples=100, deadline=None)
@given(thetas, st.integers(min_value=1, max_value=3))
def test_connectors_put_magnet_on_plate(sigma, k):
    parent = g.connector_positions_local(sigma)
    t = g.edge_transform(k, sigma)
    child = apply(t, g.connector_positions_local(sigma)[0])  # child's E0 connectors (any σ works)
    assert_allclose(child[0], parent[k, 1], atol=1e-9)  # child magnet on parent plate
    assert_allclose(child[1], parent[k, 0], atol=1e-9)
    v = g.vertices_local(sigma)
    assert np.linalg.norm(parent[k, 0] - v[k]) == pytest.approx(B_MM)


@pytest.mark.parametrize("bad", [-1, 4, 1.5, "1", True])
def test_bad_edge_raises(bad):
    with pytest.raises(UnknownEdgeError, match="edge"):
        g.edge_transform(bad, 1.0)


def test_sigma_parity():
    assert g.sigma_from_theta(1.0, 0) == 1.0
    assert g.sigma_from_theta(1.0, 2) == 1.0
    assert g.sigma_from_theta(1.0, 1) == pytest.approx(math.pi - 1.0)
    assert g.sigma_from_theta(1.0, 3) == pytest.approx(math.pi - 1.0)
    assert g.tree_edge(1, 3) == 2 and g.physical_edge(2, 3) == 1
