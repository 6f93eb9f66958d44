"""Message definitions read from the installed share dirs: schema text and hashes match rosidl."""
from __future__ import annotations

import json

import pytest
from rclpy.serialization import serialize_message
from rhomorph_experiments.errors import MessageDefinitionError
from rhomorph_experiments.msgdefs import MessageDefinitions, ament_share_lookup, typestore_from_schemas

FLEET_TYPES = [
    "rhomorph_msgs/msg/ModuleTelemetry", "rhomorph_msgs/msg/ServoCommand", "rhomorph_msgs/msg/MagnetCommand",
    "rhomorph_msgs/msg/KinematicTree", "rhomorph_msgs/msg/FleetConfiguration",
    "rhomorph_msgs/action/Reconfigure_FeedbackMessage", "action_msgs/msg/GoalStatusArray",
    "sensor_msgs/msg/JointState", "geometry_msgs/msg/PoseArray", "diagnostic_msgs/msg/DiagnosticArray",
    "visualization_msgs/msg/MarkerArray",
]


def _rosidl_hash(msgtype: str) -> str:
    package, kind, name = msgtype.split("/")
    base = name.removesuffix("_FeedbackMessage")
    data = json.loads((ament_share_lookup(package) / kind / f"{base}.json").read_text())
    return next(h["hash_string"] for h in data["type_hashes"] if h["type_name"] == msgtype)


@pytest.mark.parametrize("msgtype", FLEET_TYPES)
def test_hash_matches_rosidl(msgtype: str) -> None:
    defs = MessageDefinitions()
    text, rihs01 = defs.schema(msgtype)
    assert rihs01 == _rosidl_hash(msgtype)
    # the embedded text alone rebuilds a typestore that hashes the same
    fresh = typestore_from_schemas([(msgtype, text)])
    assert fresh.hash_rihs01(msgtype) == rihs01


def test_fresh_typestore_decodes_rclpy_bytes() -> None:
    from rhomorph_msgs.msg import Connection, FleetConfiguration, ModuleState

    msg = FleetConfiguration(root_module=3, root_edge=2)
    msg.header.frame_id = "rhomorph_base"
    msg.modules = [ModuleState(id=3, cell_x=-1, cell_y=4, orientation=1, theta=1.25)]
    msg.connections = [Connection(module_a=1, edge_a=1, module_b=3, edge_b=3)]
    text, _ = MessageDefinitions().schema("rhomorph_msgs/msg/FleetConfiguration")
    store = typestore_from_schemas([("rhomorph_msgs/msg/FleetConfiguration", text)])
    out = store.deserialize_cdr(bytes(serialize_message(msg)), "rhomorph_msgs/msg/FleetConfiguration")
    assert out.header.frame_id == "rhomorph_base"
    assert (out.root_module, out.root_edge) == (3, 2)
    assert out.modules[0].cell_y == 4 and out.modules[0].theta == 1.25
    assert (out.connections[0].module_b, out.connections[0].edge_b) == (3, 3)


def test_schema_lists_each_dependency_once() -> None:
    text, _ = MessageDefinitions().schema("rhomorph_msgs/msg/KinematicTree")
    headers = [line for line in text.splitlines() if line.startswith("MSG: ")]
    assert len(headers) == len(set(headers))
    assert "MSG: geometry_msgs/Point" in headers and "MSG: rhomorph_msgs/TreeNode" in headers


def test_unknown_type_is_a_typed_error() -> None:
    defs = MessageDefinitions()
    with pytest.raises(MessageDefinitionError, match="rhomorph_msgs/msg/NoSuchThing"):
        defs.schema("rhomorph_msgs/msg/NoSuchThing")
    with pytest.raises(MessageDefinitionError, match="not a 'package/msg/Name'"):
        defs.schema("ModuleTelemetry")
    with pytest.raises(MessageDefinitionError, match="no_such_pkg"):
        defs.schema("no_such_pkg/msg/X")
