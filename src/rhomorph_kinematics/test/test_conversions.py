"""msg <-> model conversions (no node needed): units (mm -> m), yaw, marker contents, bad msgs."""
import math

import numpy as np
import pytest
from numpy.testing import assert_allclose
from rhomorph_msgs import msg as rm

from rhomorph_kinematics import conversions as cv
from rhomorph_kinematics.errors import EdgeAlreadyLatchedError, InvalidRootError, ThetaOutOfRangeError, UnknownModuleError
from rhomorph_kinematics.lattice import configuration_from_lattice
from rhomorph_kinematics.tree import KinematicTree

D = math.radians


def config():
    return configuration_from_lattice({1: (0, 0), 2: (1, 0), 3: (0, 1)}, {1: 0, 2: 1, 3: 1}, root=1).with_thetas(
        {1: D(100), 2: D(110), 3: D(120)})


def test_configuration_round_trip():
    c = config()
    m = cv.configuration_to_msg(c)
    assert m.header.frame_id == "rhomorph_base" and m.root_module == 1
    assert [(s.id, s.cell_x, s.cell_y, s.orientation) for s in m.modules] == [(1, 0, 0, 0), (2, 1, 0, 1), (3, 0, 1, 1)]
    assert cv.configuration_from_msg(m) == c


@pytest.mark.parametrize("mutate,err,match", [
    (lambda m: setattr(m.connections[0], "module_b", 42), UnknownModuleError, "unknown module 42"),
    (lambda m: setattr(m.modules[1], "theta", 3.0), ThetaOutOfRangeError, "module 2"),
    (lambda m: setattr(m, "root_module", 9), InvalidRootError, "root 9"),
    (lambda m: m.connections.append(m.connections[0]), EdgeAlreadyLatchedError, "twice"),
    (lambda m: m.modules.append(rm.ModuleState(id=1, theta=1.5)), UnknownModuleError, "module 1 appears twice"),
])
def test_bad_configuration_msgs(mutate, err, match):
    m = cv.configuration_to_msg(config())
    mutate(m)
    with pytest.raises(err, match=match):
        cv.configuration_from_msg(m)


def test_tree_msg_units_and_fields():
    c = config()
    tree = KinematicTree.build(c)
    poses = tree.forward()
    msg = cv.tree_to_msg(tree, poses, {3: True}, cv.Time(sec=5), "base")
    assert [n.module_id for n in msg.modules] == tree.order
    for n in msg.modules:
        f = poses.frames[n.module_id]
        assert_allclose([n.pose.position.x, n.pose.position.y], f[:2, 2] / 1000.0, atol=1e-12)
        assert cv.yaw_of(n.pose) == pytest.approx(math.atan2(f[1, 0], f[0, 0]), abs=1e-12)
        assert_allclose([n.center.x, n.center.y], poses.centers[n.module_id] / 1000.0, atol=1e-12)
        assert_allclose([[v.x, v.y] for v in n.vertices], poses.vertices[n.module_id] / 1000.0, atol=1e-12)
        assert n.theta_stale == (n.module_id == 3)
        assert n.sigma == pytest.approx(poses.sigma[n.module_id])
    root = msg.modules[0]
    assert root.is_root and root.parent_id == 1 and root.e0_edge == 0
    m3 = next(n for n in msg.modules if n.module_id == 3)
    assert (m3.parent_id, m3.parent_edge, m3.e0_edge) == (1, 2, 3)
    assert msg.residuals == [] and msg.header.frame_id == "base"


def test_markers_outline_and_latch_colours():
    c = config()
    tree = KinematicTree.build(c)
    poses = tree.forward()
    arr = cv.markers(c, tree, poses, {2: True}, cv.Time(), "base", delete_all=True)
    assert arr.markers[0].action == arr.markers[0].DELETEALL
    outlines = {m.id: m for m in arr.markers if m.ns == "outline"}
    assert_allclose([[p.x, p.y] for p in outlines[2].points[:4]], poses.vertices[2] / 1000.0, atol=1e-12)
    assert outlines[2].points[4] == outlines[2].points[0]
    assert outlines[2].color.r > 0.9 and outlines[1].color.r < 0.5  # stale module drawn orange
    conn = {m.id: m for m in arr.markers if m.ns == "connectors"}
    # M3 (E0 = P3): tree edges E0..E3 are P3, P0, P1, P2; latched: P3 only
    assert [col.g > 0.7 for col in conn[3].colors] == [True, True, False, False, False, False, False, False]
    pts = np.array([[p.x, p.y] for p in conn[3].points]) * 1000.0
    v = poses.vertices[3]
    assert np.linalg.norm(pts[0] - v[0]) == pytest.approx(70.0)  # magnet b from the start vertex
    assert np.linalg.norm(pts[1] - v[0]) == pytest.approx(210.0)  # plate at 2a - b
