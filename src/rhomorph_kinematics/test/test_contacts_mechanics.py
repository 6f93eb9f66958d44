"""find_contacts, Section III mechanics (Table II values), UpdateInform relabel basics."""
import math

import pytest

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
