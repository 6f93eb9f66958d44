"""Configuration validation, derived configurations, fleet YAML load/dump, `connections: lattice`."""
import math

import pytest
import yaml

from rhomorph_kinematics.configuration import (
    Configuration,
    Connection,
    ConnectionNotLatchedError,
    ModuleSpec,
    dump_fleet_file,
    load_fleet_file,
    make_configuration,
)
from rhomorph_kinematics.errors import (
    ConfigurationFileError,
    DisconnectedConfigurationError,
    EdgeAlreadyLatchedError,
    InvalidRootError,
    KinematicsError,
    ThetaOutOfRangeError,
    UnknownEdgeError,
    UnknownModuleError,
)

R90 = math.pi / 2


def three():
    return make_configuration({1: R90, 2: R90, 3: R90}, [(1, 1, 2, 3), (1, 2, 3, 0)], root=1)


def test_connection_canonical_order_and_helpers():
    c = Connection(5, 2, 3, 1)
    assert (c.module_a, c.edge_a, c.module_b, c.edge_b) == (3, 1, 5, 2)
    assert c == Connection(3, 1, 5, 2)
    assert c.other(3) == 5 and c.edge_of(5) == 2
    with pytest.raises(UnknownModuleError, match="module 7"):
        c.other(7)


@pytest.mark.parametrize("args,err,match", [
    ((1, 4, 2, 0), UnknownEdgeError, "M1.s connection edge 4"),
    ((1, 0, 1, 2), UnknownEdgeError, "itself"),
    ((-1, 0, 2, 0), UnknownModuleError, "-1"),
])
def test_connection_bad(args, err, match):
    with pytest.raises(err, match=match):
        Connection(*args)


def test_module_spec_theta_range():
    with pytest.raises(ThetaOutOfRangeError, match="module 4"):
        ModuleSpec(4, math.radians(30))
    with pytest.raises(ThetaOutOfRangeError, match="module 4"):
        ModuleSpec(4, float("nan"))
    assert ModuleSpec(4, math.radians(135)).theta == pytest.approx(math.radians(135))


def test_validation_errors_name_the_item():
    mods = {i: ModuleSpec(i) for i in (1, 2, 3)}
    with pytest.raises(UnknownModuleError, match="unknown module 9"):
        Configuration(mods, frozenset({Connection(1, 1, 9, 3)}), 1)
    with pytest.raises(EdgeAlreadyLatchedError, match="module 1 edge 1"):
        Configuration(mods, frozenset({Connection(1, 1, 2, 3), Connection(1, 1, 3, 3)}), 1)
    with pytest.raises(InvalidRootError, match="root 7"):
        Configuration(mods, frozenset(), 7)
    with pytest.raises(InvalidRootError, match="root_edge 5"):
        Configuration(mods, frozenset(), 1, 5)
    with pytest.raises(DisconnectedConfigurationError, match=r"\[3\]"):
        Configuration(mods, frozenset({Connection(1, 1, 2, 3)}), 1).validate()


def test_derived_configurations_leave_original_unchanged():
    c = three()
    c2 = c.with_thetas({2: math.radians(120)})
    assert c.modules[2].theta == pytest.approx(R90)
    assert c2.modules[2].theta == pytest.approx(math.radians(120))
    new = Connection(2, 2, 3, 3)
    c3 = c.connect(new)
    assert new in c3.connections and new not in c.connections
    assert c3.disconnect(new) == c
    before = (dict(c.modules), c.connections)
    with pytest.raises(EdgeAlreadyLatchedError, match="module 1 edge 1"):
        c.connect(Connection(1, 1, 3, 1))
    assert (dict(c.modules), c.connections) == before  # nothing changed
    with pytest.raises(ConnectionNotLatchedError):
        c.disconnect(new)
    with pytest.raises(ThetaOutOfRangeError, match="module 3"):
        c.with_thetas({3: 3.0})
    with pytest.raises(UnknownModuleError, match="module 8"):
        c.with_thetas({8: 1.0})
    assert c.neighbors(1) == [2, 3] and c.neighbors(2) == [1]
    assert c.is_connected() and not c.disconnect(Connection(1, 2, 3, 0)).is_connected()
    assert c.thetas() == {1: R90, 2: R90, 3: R90}
    assert hash(c) == hash(three())


FLEET = """
fleet: {name: three_module, root: 1, root_edge: 0, base_frame: rhomorph_base}
modules:
  - {id: 1, cell: [0, 0], orientation: 0, theta_deg: 90}
  - {id: 2, cell: [1, 0], orientation: 0, theta_deg: 90}
  - {id: 3, cell: [0, 1], orientation: 1}
connections: lattice
gateways:
  - {name: gw0, port: /dev/ttyUSB0, baud: 1000000, modules: [1, 2]}
calibration:
  1: {zero_offset_count: 0, direction: 1}
"""


def test_load_lattice_fleet_file(tmp_path):
    p = tmp_path / "fleet.yaml"
    p.write_text(FLEET)
    c = load_fleet_file(p)
    # 1's east (P1) meets 2's west (P3); 1's north (P2) meets 3's south (o=1: P3)
    assert c.connections == frozenset({Connection(1, 1, 2, 3), Connection(1, 2, 3, 3)})
    assert c.name == "three_module" and c.root == 1
    assert c.modules[3].orientation == 1 and c.modules[3].theta == pytest.approx(R90)


def test_dump_load_round_trip(tmp_path):
    c = three().with_thetas({2: math.radians(101.5)})
    p = tmp_path / "out.yaml"
    dump_fleet_file(c, p, extra={"gateways": [{"name": "gw0"}]})
    data = yaml.safe_load(p.read_text())
    assert data["gateways"] == [{"name": "gw0"}]
    back = load_fleet_file(p)
    assert back == c
    assert back.modules[2].theta == pytest.approx(math.radians(101.5), abs=1e-12)


@pytest.mark.parametrize("text,err,match", [
    ("modules: []", ConfigurationFileError, "modules"),
    ("modules: [{id: 1, colour: red}]", ConfigurationFileError, "colour"),
    ("modules: [{id: 1}, {id: 1}]", ConfigurationFileError, "appears twice"),
    # issue 17 (rest): 0 addresses the gateway, 0xFFFF is the broadcast (docs/protocol.md)
    ("modules: [{id: 1}, {id: 0}]", ConfigurationFileError, r"modules\[1\]\.id: 0 is not a module id 1\.\.65534"),
    ("modules: [{id: 65535}]", ConfigurationFileError, r"modules\[0\]\.id: 65535 is not a module id"),
    ("modules: [{id: 70000}]", ConfigurationFileError, r"modules\[0\]\.id: 70000 is not a module id"),
    ("modules: [{id: -1}]", ConfigurationFileError, r"modules\[0\]\.id: -1 is not a module id"),
    ("modules: [{id: 1, theta_deg: 10}]", ThetaOutOfRangeError, "module 1"),
    ("modules: [{id: 1}, {id: 2}]\nconnections: [[1, 1, 3, 3]]", UnknownModuleError, "unknown module 3"),
    ("modules: [{id: 1}, {id: 2}]\nconnections: [[1, 1, 2]]", ConfigurationFileError, r"connections\[0\]"),
    ("modules: [{id: 1}, {id: 2}]\nconnections: [[1, 1, 2, 3]]\nfleet: {root: 4}", InvalidRootError, "root 4"),
    ("modules: [{id: 1}, {id: 2}]", DisconnectedConfigurationError, r"\[2\]"),
    ("modules: [{id: 1, cell: [0, 0]}, {id: 2, cell: [0, 0]}]\nconnections: lattice", ConfigurationFileError, "both occupy"),
    ("modules: [{id: 1}]\nconnections: lattice", ConfigurationFileError, "no cell"),
    ("modules: [{id: 1}, {id: 2}]\nconnections: [[1, 1, 2, 3], [1, 1, 2, 2]]", EdgeAlreadyLatchedError, "module 1 edge 1"),
    ("[1, 2", ConfigurationFileError, "YAML"),
    # issue 17.4: the overlap from the geometry, whatever way the connections are given
    ("modules: [{id: 1}, {id: 2}, {id: 3}, {id: 4}, {id: 5}]\n"
     "connections: [[1, 1, 2, 3], [2, 2, 3, 0], [3, 3, 4, 1], [4, 0, 5, 2]]",
     ConfigurationFileError, r"modules\[0\] \(M1\) and modules\[4\] \(M5\) overlap"),
    ("modules: [{id: 1, cell: [0, 0]}, {id: 2, cell: [1, 0]}, {id: 3, cell: [1, 0]}]\n"
     "connections: [[1, 1, 2, 3], [1, 2, 3, 0]]",
     ConfigurationFileError, r"modules\[2\] \(M3\)\.cell: \[1, 0\] is also the cell of modules\[1\]"),
])
def test_bad_fleet_files(tmp_path, text, err, match):
    p = tmp_path / "bad.yaml"
    p.write_text(text)
    with pytest.raises(err, match=match) as info:
        load_fleet_file(p)
    assert isinstance(info.value, KinematicsError)
    assert "bad.yaml" in str(info.value)


def test_missing_file():
    with pytest.raises(ConfigurationFileError, match="nope.yaml"):
        load_fleet_file("/nonexistent/nope.yaml")


def test_slack_counts_per_module_from_the_fleet_file(tmp_path):
    """One slack value per module, read by the drivers' θ loops and the planner's morph timing."""
    from rhomorph_kinematics.configuration import load_fleet_file, load_slack_counts
    from rhomorph_kinematics.constants import DEFAULT_SLACK_COUNTS

    doc = {"fleet": {"root": 1}, "connections": "lattice",
           "modules": [{"id": 1, "cell": [0, 0]}, {"id": 2, "cell": [1, 0], "orientation": 1, "slack_counts": 1320}]}
    path = tmp_path / "fleet.yaml"
    path.write_text(yaml.safe_dump(doc))
    assert load_slack_counts(path) == {1: DEFAULT_SLACK_COUNTS, 2: 1320.0}
    assert set(load_fleet_file(path).modules) == {1, 2}  # the kinematic model accepts the key
    for bad in (-1, 10001, "much", True):
        doc["modules"][1]["slack_counts"] = bad
        path.write_text(yaml.safe_dump(doc))
        with pytest.raises(ConfigurationFileError, match=r"modules\[1\]\.slack_counts"):
            load_slack_counts(path)
