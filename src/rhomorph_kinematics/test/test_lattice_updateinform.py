"""Lattice <-> model both ways (hypothesis polyominoes); UpdateInform relabel / σ remap, every case."""
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from numpy.testing import assert_allclose
from rhomorph_kin_reference import frame_from_vertices, physical_vertices, tree_vertices

from rhomorph_kinematics.configuration import Configuration, Connection
from rhomorph_kinematics.constants import EDGE_MM, THETA_MAX, THETA_MIN
from rhomorph_kinematics.contacts import find_contacts
from rhomorph_kinematics.geometry import sigma_from_theta, vertices_local
from rhomorph_kinematics.lattice import (
    base_to_lattice,
    cells_from_poses,
    configuration_from_lattice,
    edge_on_side,
    lattice_connections,
    side_of,
)
from rhomorph_kinematics.se2 import apply
from rhomorph_kinematics.tree import KinematicTree
from rhomorph_kinematics.updateinform import relabel_edges, relabel_transform, remap_sigma, update_inform


@st.composite
def polyominoes(draw, max_cells=10):
    """Random connected set of cells with random orientations, root and root edge."""
    n = draw(st.integers(1, max_cells))
    cells = [(0, 0)]
    while len(cells) < n:
        x, y = draw(st.sampled_from(cells))
        dx, dy = draw(st.sampled_from([(1, 0), (-1, 0), (0, 1), (0, -1)]))
        if (x + dx, y + dy) not in cells:
            cells.append((x + dx, y + dy))
    ids = draw(st.permutations(list(range(10, 10 + n))))
    mapping = dict(zip(ids, cells))
    orient = {i: draw(st.integers(0, 3)) for i in ids}
    root = draw(st.sampled_from(sorted(ids)))
    return configuration_from_lattice(mapping, orient, root=root, root_edge=draw(st.integers(0, 3)))


@settings(max_examples=80, deadline=None)
@given(polyominoes())
def test_lattice_model_round_trip(config):
    tree = KinematicTree.build(config)
    poses = tree.forward()
    # model -> lattice: FK at 90° recovers every cell and orientation
    recovered = cells_from_poses(config, poses)
    for mid, spec in config.modules.items():
        assert recovered[mid] == (spec.cell, spec.orientation)
    # lattice squares: FK centres are the cell centres in lattice coordinates
    t = base_to_lattice(config)
    for mid, spec in config.modules.items():
        centre = apply(t, poses.centers[mid])
        assert_allclose(centre, (np.array(spec.cell) + 0.5) * EDGE_MM, atol=1e-6)
    # every lattice connection closes (residual 0), and with only the tree latched
    # the contacts found are exactly the cut ones
    for lr in tree.loop_residuals(poses):
        assert lr.position_mm < 1e-6 and lr.angle_deg < 1e-6
    tree_only = Configuration(config.modules, frozenset(c for c in tree.parent.values() if c), config.root, config.root_edge)
    p2 = KinematicTree.build(tree_only).forward()
    assert set(find_contacts(tree_only, p2, 0.01, 0.01)) == set(tree.cut_connections)
    # and the YAML dict round trip keeps it all
    assert Configuration.from_dict(config.to_dict()) == config


def test_side_edge_maps_are_inverse():
    for o in range(4):
        for p in range(4):
            assert edge_on_side(side_of(p, o), o) == p
    # o = 0: P0 south, P1 east, P2 north, P3 west
    assert [side_of(p, 0) for p in range(4)] == [0, 1, 2, 3]


def test_lattice_connections_orientation():
    from rhomorph_kinematics.configuration import ModuleSpec
    mods = {1: ModuleSpec(1, cell=(0, 0), orientation=0), 2: ModuleSpec(2, cell=(0, 1), orientation=2)}
    # 1's north (P2) faces 2's south: at o = 2 the south side carries P2
    assert lattice_connections(mods) == frozenset({Connection(1, 2, 2, 2)})


@pytest.mark.parametrize("old_e0", range(4))
@pytest.mark.parametrize("new_e0", range(4))
@pytest.mark.parametrize("theta_deg", [50.0, 90.0, 125.0])
def test_update_inform_every_case(old_e0, new_e0, theta_deg):
    theta = math.radians(theta_deg)
    s_old = sigma_from_theta(theta, old_e0)
    s_new = remap_sigma(s_old, old_e0, new_e0)
    j = (new_e0 - old_e0) % 4
    assert s_new == pytest.approx(s_old if j % 2 == 0 else math.pi - s_old)
    assert s_new == pytest.approx(sigma_from_theta(theta, new_e0))
    # independent: the physical rhombus relabelled both ways
    q = physical_vertices(theta)
    v_old, v_new = tree_vertices(q, old_e0), tree_vertices(q, new_e0)
    f_old, f_new = frame_from_vertices(v_old), frame_from_vertices(v_new)
    assert_allclose(f_old @ relabel_transform(s_old, old_e0, new_e0), f_new, atol=1e-9)
    assert_allclose(apply(f_new, vertices_local(s_new)), v_new, atol=1e-9)
    # edge map: old tree edge k is new tree edge (k − j) mod 4 (same physical edge)
    m = relabel_edges(old_e0, new_e0)
    for k in range(4):
        assert (m[k] + new_e0) % 4 == (k + old_e0) % 4


def test_update_inform_on_a_parent_change():
    """Paper's 2x2 block: M3 moves from parent M0 (E0 = P3) to parent M2 (E0 = P2)."""
    c = configuration_from_lattice({0: (0, 0), 1: (0, 1), 2: (1, 1), 3: (1, 0)}, root=0).with_thetas(
        {0: math.radians(100), 1: math.radians(110), 2: math.radians(120), 3: math.radians(110)})
    t_old = KinematicTree.build(c, prefer_parents={2: Connection(1, 1, 2, 3)})
    new_parent = Connection(2, 0, 3, 2)
    t_new = KinematicTree.build(c, prefer_parents={3: new_parent})
    rel = update_inform(c, 3, new_parent, old_e0=t_old.e0_edge[3])
    assert (rel.old_e0, rel.new_e0, rel.shift) == (3, 2, 3)
    p_old, p_new = t_old.forward(), t_new.forward()
    assert rel.sigma_old == pytest.approx(p_old.sigma[3]) and rel.sigma_new == pytest.approx(p_new.sigma[3])
    assert rel.sigma_new == pytest.approx(math.pi - rel.sigma_old)
    assert_allclose(p_old.frames[3] @ relabel_transform(rel.sigma_old, 3, 2), p_new.frames[3], atol=1e-9)
    # the same physical outline, only the labels rotate
    for k in range(4):
        assert_allclose(p_old.vertices[3][k], p_new.vertices[3][rel.old_to_new[k]], atol=1e-9)


@settings(max_examples=60, deadline=None)
@given(st.floats(THETA_MIN, THETA_MAX), st.integers(0, 3), st.integers(0, 3))
def test_remap_is_involutive(theta, a, b):
    s = sigma_from_theta(theta, a)
    assert remap_sigma(remap_sigma(s, a, b), b, a) == pytest.approx(s)
