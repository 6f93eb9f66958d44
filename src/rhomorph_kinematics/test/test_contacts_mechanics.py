"""find_contacts, Section III mechanics (Table II values), UpdateInform relabel basics."""
import math

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from rhomorph_kinematics.configuration import Connection
from rhomorph_kinematics.contacts import find_contacts
from rhomorph_kinematics.errors import TorqueInsufficientError
from rhomorph_kinematics.lattice import configuration_from_lattice
from rhomorph_kinematics.mechanics import (
    actuation_torque_kgcm,
    cable_length_mm,
    check_release,
    release_allowed,
    release_threshold_rad,
    resisting_torque_kgcm,
)
from rhomorph_kinematics.tree import KinematicTree


def l_shape(**kw):
    return configuration_from_lattice({1: (0, 0), 2: (1, 0), 3: (0, 1)}, **kw)


def test_contacts_finds_unlatched_coincident_edges():
    # 2x2 block with one face not latched: contact finds exactly that face
    full = configuration_from_lattice({0: (0, 0), 1: (0, 1), 2: (1, 1), 3: (1, 0)}, root=0)
    missing = Connection(2, 0, 3, 2)
    c = full.disconnect(missing)
    poses = KinematicTree.build(c).forward()
    assert find_contacts(c, poses, tol_mm=0.5, tol_deg=0.5) == [missing]
    assert find_contacts(full, KinematicTree.build(full).forward()) == []


def test_contact_appears_when_the_l_closes():
    c = l_shape(root=1)
    assert find_contacts(c, KinematicTree.build(c).forward()) == []
    # orientation 0: the shared vertex (M1's NE corner) has θ1 in M1, π−θ in M2 (NW) and M3 (SE):
    # the M2–M3 gap closes when θ1 = θ2 + θ3
    c2 = c.with_thetas({1: math.radians(120), 2: math.radians(60), 3: math.radians(60)})
    p = KinematicTree.build(c2).forward()
    assert find_contacts(c2, p, tol_mm=0.01, tol_deg=0.01) == [Connection(2, 2, 3, 1)]
    c3 = c.with_thetas({1: math.radians(120), 2: math.radians(61), 3: math.radians(60)})
    p3 = KinematicTree.build(c3).forward()
    assert find_contacts(c3, p3, tol_mm=0.5, tol_deg=0.5) == []
    assert find_contacts(c3, p3, tol_mm=5.0, tol_deg=1.5) == [Connection(2, 2, 3, 1)]


def _contacts_reference(config, poses, tol_mm, tol_deg):
    """Every pair of free edges compared one by one in Python (the vectorised search's reference)."""
    latched = {end for c in config.connections for end in c.ends()}
    edges = []
    for mid in poses.ids:
        v = poses.vertices[mid]
        for k in range(4):
            phys = (k + poses.e0_edge[mid]) % 4
            if (mid, phys) not in latched:
                s, e = v[k], v[(k + 1) % 4]
                edges.append((mid, phys, (s + e) / 2.0, math.atan2(e[1] - s[1], e[0] - s[0])))
    out = set()
    cos_tol = math.cos(math.radians(tol_deg))
    for i, (ma, ea, pa, da) in enumerate(edges):
        for mb, eb, pb, db in edges[i + 1:]:
            if ma != mb and math.dist(pa, pb) <= tol_mm and -math.cos(da - db) >= cos_tol - 1e-9:
                out.add(Connection(ma, ea, mb, eb))
    return sorted(out)


@settings(max_examples=60, deadline=None)
@given(st.lists(st.floats(75.0, 105.0), min_size=9, max_size=9), st.floats(0.5, 40.0), st.floats(0.5, 20.0))
def test_find_contacts_equals_the_pairwise_search(thetas_deg, tol_mm, tol_deg):
    # a 3x3 block latched as a tree (the columns on the bottom row): the faces between the
    # columns are free edges that meet at the lattice θ and part or cross as the θ change
    full = configuration_from_lattice({m: ((m - 1) % 3, (m - 1) // 3) for m in range(1, 10)}, root=1)
    cut = full
    for c in sorted(full.connections):
        if c.module_a >= 4 and c.module_b == c.module_a + 1:
            cut = cut.disconnect(c)
    cfg = cut.with_thetas({m: math.radians(t) for m, t in zip(range(1, 10), thetas_deg)})
    poses = KinematicTree.build(cfg).forward()
    assert find_contacts(cfg, poses, tol_mm, tol_deg) == _contacts_reference(cfg, poses, tol_mm, tol_deg)


def test_torque_values_table_ii():
    assert actuation_torque_kgcm(math.radians(90)) == pytest.approx(89.1, abs=0.05)
    assert resisting_torque_kgcm() == pytest.approx(54.38, abs=0.01)
    assert math.degrees(release_threshold_rad()) == pytest.approx(51.14, abs=0.01)
    assert release_allowed(math.radians(52)) and not release_allowed(math.radians(50))
    check_release(3, math.radians(90))
    with pytest.raises(TorqueInsufficientError, match="module 3"):
        check_release(3, math.radians(47))


@pytest.mark.parametrize("deg", [45, 60, 90, 120, 135])
def test_virtual_work_cable_length(deg):
    """M_d = (cable force)·|dL/dθ|: the cable shortens the diagonal through the θ vertex."""
    th, h = math.radians(deg), 1e-6
    dl = (cable_length_mm(th + h) - cable_length_mm(th - h)) / (2 * h)
    cable_force_kgf = 4.5 / 0.5 * 12 / 24  # T/r (r = 0.5 cm), halved by Z1/Z2 = 12/24
    assert cable_force_kgf * abs(dl) / 10.0 == pytest.approx(actuation_torque_kgcm(th), rel=1e-6)
    assert cable_length_mm(math.pi / 2) == pytest.approx(4 * 140 * math.cos(math.pi / 4))


def test_cable_path_winds_every_cable_linearly_between_the_end_thetas() -> None:
    import numpy as np

    from rhomorph_kinematics.mechanics import cable_length_mm, cable_path

    a = np.radians([90.0, 90.0, 60.0])
    b = np.radians([135.0, 67.5, 60.0])
    f = np.linspace(0.0, 1.0, 11)[:, None]
    th = cable_path(a, b, f)
    assert th.shape == (11, 3)
    np.testing.assert_allclose(th[0], a, atol=1e-12)
    np.testing.assert_allclose(th[-1], b, atol=1e-12)
    lengths = np.vectorize(cable_length_mm)(th)
    np.testing.assert_allclose(np.diff(lengths, axis=0), np.diff(lengths, axis=0)[:1].repeat(10, 0), atol=1e-9)
    assert abs(th[5, 0] - math.radians(112.5)) > math.radians(1.0)  # not the straight θ path


def test_morph_path_check_on_the_cable_path_ignores_latched_neighbours() -> None:
    """Off the straight θ path a strained latched loop shows as overlap of latched neighbours;
    `ignore` leaves that to the loop-residual check, other pairs are still tested."""
    from rhomorph_kinematics.collision import check_morph_path

    # the loop M3-M4-M7-M5 of the μ → F demonstration's step 2, with its morph targets
    cfg = configuration_from_lattice({3: (0, 1), 4: (1, 1), 5: (0, 0), 7: (1, 0)}, {7: 1}, root=3)
    start = cfg.thetas()
    goal = {3: math.radians(67.5), 4: math.radians(112.5), 5: math.radians(67.5), 7: math.radians(67.5)}
    assert check_morph_path(cfg, start, goal, path="theta") is None  # the loop closes all the way
    hit = check_morph_path(cfg, start, goal, path="cable")
    assert hit is not None and (hit.module_a, hit.module_b) == (4, 7)  # latched: M4.P0-M7.P1
    latched = [(c.module_a, c.module_b) for c in cfg.connections]
    assert check_morph_path(cfg, start, goal, path="cable", ignore=latched) is None
    assert check_morph_path(cfg, start, goal, path="cable", ignore=[(3, 4)]) is not None
    with pytest.raises(ValueError, match="path"):
        check_morph_path(cfg, start, goal, path="spline")
