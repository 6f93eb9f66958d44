"""Kinematic tree: BFS, prefer_parents, e0 relabeling, FK vs independent construction, loops, eq (6)."""
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from numpy.testing import assert_allclose
from rhomorph_kin_reference import build_world, frame_from_vertices, tree_vertices

from rhomorph_kinematics.configuration import Configuration, Connection, ModuleSpec, make_configuration
from rhomorph_kinematics.constants import A_MM, THETA_MAX, THETA_MIN
from rhomorph_kinematics.errors import (
    DisconnectedConfigurationError,
    InvalidRootError,
    KinematicsError,
    ThetaOutOfRangeError,
    UnknownEdgeError,
    UnknownModuleError,
)
from rhomorph_kinematics.geometry import center_transform, edge_transform
from rhomorph_kinematics.lattice import configuration_from_lattice
from rhomorph_kinematics.tree import KinematicTree
from rhomorph_kinematics.updateinform import relabel_transform

D = math.radians


@st.composite
def random_trees(draw, max_modules=12):
    """A random tree configuration (any edges, overlaps allowed: FK does not care) + θ."""
    n = draw(st.integers(min_value=1, max_value=max_modules))
    root_edge = draw(st.integers(0, 3))
    free = {0: [e for e in range(4)]}
    conns = []
    for i in range(1, n):
        p = draw(st.sampled_from(sorted(m for m in free if free[m])))
        pe = draw(st.sampled_from(free[p]))
        ce = draw(st.integers(0, 3))
        free[p].remove(pe)
        free[i] = [e for e in range(4) if e != ce]
        conns.append(Connection(p, pe, i, ce))
    th = {i: draw(st.floats(THETA_MIN, THETA_MAX)) for i in range(n)}
    return make_configuration(th, conns, root=0, root_edge=root_edge)


def reference_frames(config, tree):
    parents = {}
    for m in tree.order[1:]:
        c = tree.parent[m]
        p = tree.parent_id[m]
        parents[m] = (p, c.edge_of(p), c.edge_of(m))
    world = build_world(config.thetas(), config.root, config.root_edge, parents)
    return {m: tree_vertices(world[m], tree.e0_edge[m]) for m in tree.order}


@settings(max_examples=150, deadline=None)
@given(random_trees())
def test_fk_matches_independent_vertex_construction(config):
    tree = KinematicTree.build(config)
    poses = tree.forward()
    ref = reference_frames(config, tree)
    naive = tree.forward_naive()
    for m in tree.order:
        assert_allclose(poses.vertices[m], ref[m], atol=1e-6)
        assert_allclose(poses.frames[m], frame_from_vertices(ref[m]), atol=1e-6)
        assert_allclose(poses.frames[m], naive[m], atol=1e-6)
        assert_allclose(poses.centers[m], ref[m].mean(axis=0), atol=1e-6)


@settings(max_examples=60, deadline=None)
@given(random_trees(), st.lists(st.floats(THETA_MIN, THETA_MAX), min_size=12, max_size=12))
def test_batched_outlines_equal_forward_row_by_row(config, extra):
    """outlines_batch (the collision check's path FK) gives forward()'s vertices and centres."""
    tree = KinematicTree.build(config)
    n = len(tree.order)
    rows = np.array([[extra[(k + i) % len(extra)] for i in range(n)] for k in range(5)])
    verts, centres = tree.outlines_batch(rows)
    assert verts.shape == (5, n, 4, 2) and centres.shape == (5, n, 2)
    for k in range(5):
        poses = tree.forward(rows[k])
        assert_allclose(verts[k], poses.vertex_array, atol=1e-9)
        assert_allclose(centres[k], poses.center_array, atol=1e-9)
    with pytest.raises(UnknownModuleError):
        tree.outlines_batch(rows[:, :-1] if n > 1 else np.zeros((2, 2)))


@settings(max_examples=60, deadline=None)
@given(random_trees(), st.lists(st.floats(THETA_MIN, THETA_MAX), min_size=12, max_size=12))
def test_batched_path_check_finds_the_first_overlapping_sample(config, goal):
    """The vectorised path check stops at the same sample as overlapping_pairs one by one."""
    from rhomorph_kinematics.collision import _first_colliding_sample, overlapping_pairs

    tree = KinematicTree.build(config)
    a = np.array([config.modules[m].theta for m in tree.order])
    b = np.array(goal[:len(a)])
    one_by_one = next((s for s in range(9)
                       if overlapping_pairs(tree.forward(a + s / 8 * (b - a)), 0.5)), None)
    assert _first_colliding_sample(tree, lambda f: a + f * (b - a), 8, 0.5) == one_by_one


def test_root_frame_is_base_and_root_edge_relabels():
    c = make_configuration({1: D(70)}, [], root=1, root_edge=1)
    p = KinematicTree.build(c).forward()
    assert_allclose(p.frames[1], np.eye(3), atol=1e-12)
    assert p.sigma[1] == pytest.approx(D(110))  # odd E0: σ = π − θ
    s, e = p.edge_segment(1, 1)
    assert_allclose(s, [-A_MM, 0], atol=1e-12)
    assert_allclose(e, [A_MM, 0], atol=1e-12)
    s2, e2 = KinematicTree.build(c).edge_segment(1, 2)  # P2 = tree E1: V1 -> V2
    assert_allclose(s2, [A_MM, 0], atol=1e-12)
    assert_allclose(e2, [A_MM + 2 * A_MM * math.cos(D(110)), 2 * A_MM * math.sin(D(110))], atol=1e-9)


def test_serial_chain_paper_fig_a():
    """Serial 4-module chain M0-M1-M2-M3 (E2 to E0 each): eq (4) is the product of eq (2)s."""
    th = {0: D(80), 1: D(100), 2: D(120), 3: D(60)}
    c = make_configuration(th, [(0, 2, 1, 0), (1, 2, 2, 0), (2, 2, 3, 0)], root=0)
    t = KinematicTree.build(c)
    p = t.forward()
    expected = np.eye(3)
    for m in (0, 1, 2):
        expected = expected @ edge_transform(2, th[m])
    assert_allclose(p.frames[3], expected, atol=1e-9)
    # end module's E1–E2 intersection (the point the paper measured) = V2 of M3
    far = np.array([A_MM + 2 * A_MM * math.cos(th[3]), 2 * A_MM * math.sin(th[3]), 1])
    assert_allclose(p.vertices[3][2], (expected @ far)[:2], atol=1e-9)
    assert t.order == [0, 1, 2, 3] and t.cut_connections == []


def block_2x2(thetas=None):
    """Paper Fig. (b): M0 (0,0), M1 (0,1), M2 (1,1), M3 (1,0), all orientation 0, every face latched."""
    base = configuration_from_lattice({0: (0, 0), 1: (0, 1), 2: (1, 1), 3: (1, 0)}, root=0)
    return base if thetas is None else base.with_thetas(thetas)


VIA_M1 = {2: Connection(1, 1, 2, 3)}


def test_block_2x2_connections_and_cuts():
    c = block_2x2()
    assert c.connections == frozenset({Connection(0, 1, 3, 3), Connection(0, 2, 1, 0),
                                       Connection(1, 1, 2, 3), Connection(2, 0, 3, 2)})
    plain = KinematicTree.build(c)  # BFS reaches M2 from M3 first (M3 is visited before M1)
    assert plain.order == [0, 3, 1, 2] and plain.parent_id[2] == 3
    assert plain.cut_connections == [Connection(1, 1, 2, 3)]
    t = KinematicTree.build(c, prefer_parents=VIA_M1)
    assert t.cut_connections == [Connection(2, 0, 3, 2)]  # path M0 M3
    t2 = KinematicTree.build(c, prefer_parents={3: Connection(2, 0, 3, 2)})
    assert t2.cut_connections == [Connection(0, 1, 3, 3)]  # serial path M0 M1 M2 M3
    assert t2.path_to_root(3) == [3, 2, 1, 0]
    assert t2.e0_edge == {0: 0, 1: 0, 2: 3, 3: 2}
    for tree in (t, t2):
        (r,) = tree.loop_residuals(tree.forward())
        assert r.position_mm == pytest.approx(0, abs=1e-9) and r.angle_deg == pytest.approx(0, abs=1e-9)


# θ0 + θ2 = θ1 + θ3 closes the 2x2 loop (angles around the shared centre vertex sum to 2π)
CLOSED = [{0: D(90), 1: D(90), 2: D(90), 3: D(90)},
          {0: D(100), 1: D(110), 2: D(120), 3: D(110)},
          {0: D(60), 1: D(130), 2: D(120), 3: D(50)}]


@pytest.mark.parametrize("th", CLOSED)
def test_eq6_both_paths_give_m3_centre(th):
    c = block_2x2(th)
    via_m0 = KinematicTree.build(c, prefer_parents=VIA_M1)  # cut M2–M3
    serial = KinematicTree.build(c, prefer_parents={3: Connection(2, 0, 3, 2)})  # cut M0–M3
    p1, p2 = serial.forward(), via_m0.forward()
    assert_allclose(p1.centers[3], p2.centers[3], atol=1e-9)
    for tree, p in ((serial, p1), (via_m0, p2)):
        (r,) = tree.loop_residuals(p)
        assert r.position_mm < 1e-9 and r.angle_deg < 1e-9
    # eq (6) literally, with σ of each labeling
    s0, s1, s2 = th[0], th[1], math.pi - th[2]  # M2's E0 is P3 (odd)
    s3, s3p = th[3], math.pi - th[3]  # M3: E0 = P2 on the serial path, P3 via M0
    lhs = edge_transform(2, s0) @ edge_transform(1, s1) @ edge_transform(1, s2) @ center_transform(s3)
    rhs = edge_transform(1, s0) @ center_transform(s3p)
    assert_allclose(lhs[:2, 2], rhs[:2, 2], atol=1e-9)  # centre POSITION agrees
    # ... but as a full SE(2) equality it fails: the frames differ by the E0 relabeling
    assert not np.allclose(lhs, rhs, atol=1e-6)
    # the full-pose constraint holds with the relabeling transform (E0: P2 -> P3)
    f_serial = p1.frames[3]
    f_m0 = p2.frames[3]
    assert_allclose(f_serial @ relabel_transform(s3, old_e0=2, new_e0=3), f_m0, atol=1e-9)


def test_open_loop_residual_is_reported():
    th = {0: D(100), 1: D(90), 2: D(90), 3: D(90)}
    t = KinematicTree.build(block_2x2(th), prefer_parents=VIA_M1)
    (r,) = t.loop_residuals(t.forward())
    assert r.connection == Connection(2, 0, 3, 2)
    assert r.position_mm > 10.0 and r.angle_deg == pytest.approx(10.0, abs=1e-6)


def test_build_is_deterministic_and_arrays_accepted():
    c = block_2x2()
    t1, t2 = KinematicTree.build(c), KinematicTree.build(c)
    assert t1.order == t2.order and t1.parent == t2.parent
    arr = np.array([c.modules[m].theta for m in t1.order])
    assert_allclose(t1.forward(arr).vertex_array, t1.forward().vertex_array)


def test_build_errors():
    c = block_2x2()
    with pytest.raises(InvalidRootError, match="root 0"):
        KinematicTree.build(c, prefer_parents={0: Connection(0, 1, 3, 3)})
    with pytest.raises(UnknownEdgeError, match="not a latched"):
        KinematicTree.build(c, prefer_parents={3: Connection(1, 3, 3, 0)})
    with pytest.raises(UnknownModuleError, match="module 1"):
        KinematicTree.build(c, prefer_parents={1: Connection(0, 1, 3, 3)})
    with pytest.raises(KinematicsError, match="unreachable"):
        KinematicTree.build(c, prefer_parents={1: Connection(1, 1, 2, 3), 2: Connection(1, 1, 2, 3)})
    mods = {1: ModuleSpec(1), 2: ModuleSpec(2)}
    with pytest.raises(DisconnectedConfigurationError):
        KinematicTree.build(Configuration(mods, frozenset(), 1))
    t = KinematicTree.build(c)
    with pytest.raises(UnknownModuleError, match="no θ given for module"):
        t.forward({0: 1.0})
    with pytest.raises(ThetaOutOfRangeError, match="not finite"):
        t.forward({0: 1.0, 1: float("nan"), 2: 1.0, 3: 1.0})
    with pytest.raises(UnknownModuleError, match="module 9"):
        t.forward().edge_segment(9, 0)
    with pytest.raises(UnknownEdgeError):
        t.forward().edge_segment(1, 7)
