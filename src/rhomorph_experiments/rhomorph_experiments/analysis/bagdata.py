"""Read a bag into plain samples (mm, rad, ns) using only the definitions embedded in it.

Times are the bag's receive timestamps [ns]. Positions from SI topics (m) are converted to mm.
"""
from __future__ import annotations

import math
import re
from collections.abc import Iterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Protocol

import numpy as np
from rhomorph_kinematics.configuration import Configuration, Connection, ModuleSpec

from rhomorph_common.topics import CONFIGURATION, GROUND_TRUTH, GROUND_TRUTH_LATCHES, KINEMATIC_TREE

from ..errors import BagReadError
from ..msgdefs import typestore_from_schemas

TELEMETRY_RE = re.compile(r"^/rhomorph/module_(\d+)/telemetry$")
JOINT_RE = re.compile(r"^/rhomorph/module_(\d+)/joint_states$")


@dataclass
class TelemetrySeries:
    """One module's telemetry: times [ns], θ [rad], servo position [counts], target θ [rad] (NaN idle)."""

    module: int
    t_ns: np.ndarray
    theta: np.ndarray
    servo: np.ndarray
    target: np.ndarray


@dataclass
class GroundTruthSample:
    """The camera's module frames at one time: (N,3) rows x [mm], y [mm], yaw [rad], sorted by id."""

    t_ns: int
    poses: np.ndarray


@dataclass
class ConfigSample:
    """A fleet configuration (topology and θ) published at time t_ns."""

    t_ns: int
    config: Configuration


@dataclass
class TreeSample:
    """A KinematicTree message: per module (id, e0_edge, parent_id, (4,2) vertices V0..V3 [mm])."""

    t_ns: int
    modules: list[tuple[int, int, int, np.ndarray]]


@dataclass
class BagData:
    """Everything the analyses use, decoded from one bag."""

    path: Path
    topics: dict[str, int] = field(default_factory=dict)          # topic -> message count
    telemetry: dict[int, TelemetrySeries] = field(default_factory=dict)
    ground_truth: list[GroundTruthSample] = field(default_factory=list)
    latches: list[ConfigSample] = field(default_factory=list)
    configurations: list[ConfigSample] = field(default_factory=list)
    trees: list[TreeSample] = field(default_factory=list)

    @property
    def start_ns(self) -> int:
        """Earliest timestamp seen (0 if empty)."""
        ts = [s.t_ns[0] for s in self.telemetry.values() if len(s.t_ns)]
        ts += [g.t_ns for g in self.ground_truth[:1]] + [c.t_ns for c in self.configurations[:1]]
        return int(min(ts)) if ts else 0


# The fields this module reads of the messages a bag holds (rosbags deserialises them into
# dataclasses of its own, made at run time from the definitions in the bag: typed here by shape).
class _Quaternion(Protocol):
    z: float
    w: float


class _ModuleStateMsg(Protocol):
    id: int
    theta: float
    cell_x: int
    cell_y: int
    orientation: int


class _ConnectionMsg(Protocol):
    module_a: int
    edge_a: int
    module_b: int
    edge_b: int


class _FleetConfigurationMsg(Protocol):
    """rhomorph_msgs/FleetConfiguration (also the fake hardware's ground-truth latches)."""

    @property
    def modules(self) -> Sequence[_ModuleStateMsg]: ...
    @property
    def connections(self) -> Sequence[_ConnectionMsg]: ...
    root_module: int
    root_edge: int


def _yaw(q: _Quaternion) -> float:
    return 2.0 * math.atan2(q.z, q.w)  # planar: rotation about z only


def config_from_msg(msg: _FleetConfigurationMsg) -> Configuration:
    """A FleetConfiguration message (SI) as a kinematics Configuration (rad)."""
    mods = {}
    for m in msg.modules:
        mods[int(m.id)] = ModuleSpec(int(m.id), float(m.theta), (int(m.cell_x), int(m.cell_y)), int(m.orientation))
    conns = frozenset(Connection(int(c.module_a), int(c.edge_a), int(c.module_b), int(c.edge_b))
                      for c in msg.connections)
    return Configuration(mods, conns, int(msg.root_module), int(msg.root_edge))


def _messages(path: Path) -> Iterator[tuple[str, int, Any]]:
    """(topic, receive time [ns], message) of every message in the bag. The message's type is
    known only at run time (the bag's own definitions): Any, at this one boundary."""
    from rosbags.rosbag2 import Reader

    try:
        reader = Reader(path)
        reader.open()
    except Exception as err:
        raise BagReadError(f"{path}: cannot open the bag: {err}") from err
    try:
        store = typestore_from_schemas({(c.msgtype, c.msgdef.data) for c in reader.connections})
        for conn, t_ns, raw in reader.messages():
            yield conn.topic, int(t_ns), store.deserialize_cdr(raw, conn.msgtype)
    finally:
        reader.close()


def load_bag(path: Path | str) -> BagData:
    """Decode the topics the analyses use from a bag directory."""
    path = Path(path)
    data = BagData(path)
    tel: dict[int, list[tuple[int, float, int, float]]] = {}
    for topic, t_ns, msg in _messages(path):
        data.topics[topic] = data.topics.get(topic, 0) + 1
        m = TELEMETRY_RE.match(topic)
        if m:
            tel.setdefault(int(m.group(1)), []).append(
                (t_ns, float(msg.theta), int(msg.servo_position), float(msg.target_theta)))
        elif topic == GROUND_TRUTH:
            poses = [(p.position.x * 1000.0, p.position.y * 1000.0, _yaw(p.orientation)) for p in msg.poses]
            data.ground_truth.append(GroundTruthSample(t_ns, np.array(poses, dtype=float).reshape(-1, 3)))
        elif topic == GROUND_TRUTH_LATCHES:
            data.latches.append(ConfigSample(t_ns, config_from_msg(msg)))
        elif topic == CONFIGURATION:
            data.configurations.append(ConfigSample(t_ns, config_from_msg(msg)))
        elif topic == KINEMATIC_TREE:
            mods = [(int(n.module_id), int(n.e0_edge), int(n.parent_id),
                     np.array([[v.x * 1000.0, v.y * 1000.0] for v in n.vertices]))
                    for n in msg.modules]
            data.trees.append(TreeSample(t_ns, mods))
    for mid, rows in tel.items():
        data.telemetry[mid] = TelemetrySeries(
            mid, np.array([r[0] for r in rows], dtype=np.int64), np.array([r[1] for r in rows]),
            np.array([r[2] for r in rows], dtype=float), np.array([r[3] for r in rows]))
    return data
