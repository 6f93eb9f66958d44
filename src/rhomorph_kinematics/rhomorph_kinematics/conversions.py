"""Message <-> model conversions of the kinematics node (the one place that knows both sides).

Model: mm, rad. Messages: m, rad (REP 103).
"""
from __future__ import annotations

import math
from collections.abc import Mapping, Sequence

import numpy as np
import numpy.typing as npt

from builtin_interfaces.msg import Time
from geometry_msgs.msg import Point, Pose, PoseArray, TransformStamped
from rhomorph_msgs import msg as rm
from std_msgs.msg import ColorRGBA
from visualization_msgs.msg import Marker, MarkerArray

from .configuration import Configuration, Connection, ModuleSpec
from .geometry import connector_positions_local, edge_frame, physical_edge
from .se2 import apply
from .tree import KinematicTree, LoopResidual, Poses

MM_TO_M = 1e-3
_LATCHED = ColorRGBA(r=0.1, g=0.8, b=0.2, a=1.0)
_FREE = ColorRGBA(r=0.6, g=0.6, b=0.6, a=1.0)
_OUTLINE = ColorRGBA(r=0.2, g=0.4, b=1.0, a=1.0)
_STALE = ColorRGBA(r=1.0, g=0.3, b=0.1, a=1.0)


def connection_to_msg(c: Connection) -> rm.Connection:
    """Return the msg of a Connection."""
    return rm.Connection(module_a=c.module_a, edge_a=c.edge_a, module_b=c.module_b, edge_b=c.edge_b)


def connection_from_msg(m: rm.Connection) -> Connection:
    """Return the Connection of a msg (validated: KinematicsError on bad ids/edges)."""
    return Connection(int(m.module_a), int(m.edge_a), int(m.module_b), int(m.edge_b))


def configuration_from_msg(m: rm.FleetConfiguration) -> Configuration:
    """Return the validated Configuration of a FleetConfiguration msg (KinematicsError if bad)."""
    mods: dict[int, ModuleSpec] = {}
    for s in m.modules:
        mid = int(s.id)
        if mid in mods:
            from .errors import UnknownModuleError
            raise UnknownModuleError(f"module {mid} appears twice in the configuration message")
        mods[mid] = ModuleSpec(mid, float(s.theta), (int(s.cell_x), int(s.cell_y)), int(s.orientation))
    conns = [connection_from_msg(c) for c in m.connections]
    if len(set(conns)) != len(conns):
        from .errors import EdgeAlreadyLatchedError
        raise EdgeAlreadyLatchedError("a connection is listed twice in the configuration message")
    config = Configuration(mods, frozenset(conns), int(m.root_module), int(m.root_edge),
                           base_frame=m.header.frame_id or "rhomorph_base")
    return config.validate()


def configuration_to_msg(config: Configuration, stamp: Time | None = None) -> rm.FleetConfiguration:
    """Return the FleetConfiguration msg of a configuration (cells (0, 0) when unknown)."""
    out = rm.FleetConfiguration(root_module=config.root, root_edge=config.root_edge)
    out.header.frame_id = config.base_frame
    if stamp is not None:
        out.header.stamp = stamp
    for spec in config.modules.values():
        cx, cy = spec.cell if spec.cell is not None else (0, 0)
        out.modules.append(rm.ModuleState(id=spec.id, cell_x=cx, cell_y=cy, orientation=spec.orientation,
                                          theta=spec.theta))
    out.connections = [connection_to_msg(c) for c in sorted(config.connections)]
    return out


def _point(xy_mm: Sequence[float] | npt.NDArray[np.float64]) -> Point:
    """Return a Point [m] from (x, y) [mm]."""
    x, y = xy_mm
    return Point(x=float(x) * MM_TO_M, y=float(y) * MM_TO_M, z=0.0)


def pose_from_frame(u: complex, z: complex) -> Pose:
    """Return the Pose [m] of a planar frame (rotation e^{iφ} = u, position z [mm])."""
    p = Pose()
    p.position.x = z.real * MM_TO_M
    p.position.y = z.imag * MM_TO_M
    yaw = math.atan2(u.imag, u.real)
    p.orientation.z = math.sin(yaw / 2.0)
    p.orientation.w = math.cos(yaw / 2.0)
    return p


def yaw_of(pose: Pose) -> float:
    """Return the yaw [rad] of a planar pose quaternion."""
    q = pose.orientation
    return math.atan2(2.0 * (q.w * q.z + q.x * q.y), 1.0 - 2.0 * (q.y * q.y + q.z * q.z))


def residual_to_msg(r: LoopResidual) -> rm.LoopResidual:
    """Return the LoopResidual msg."""
    return rm.LoopResidual(cut=connection_to_msg(r.connection), position_error_mm=r.position_mm,
                           angle_error_deg=r.angle_deg)


def tree_to_msg(tree: KinematicTree, poses: Poses, stale: Mapping[int, bool], stamp: Time,
                frame_id: str) -> rm.KinematicTree:
    """Return the KinematicTree msg (modules in BFS order, poses in m, residuals per cut)."""
    out = rm.KinematicTree()
    out.header.stamp = stamp
    out.header.frame_id = frame_id
    centres = poses.center_array
    verts = poses.vertex_array
    for n, mid in enumerate(tree.order):
        parent, parent_id = tree.parent[mid], tree.parent_id[mid]
        node = rm.TreeNode(module_id=mid, is_root=parent is None,
                           parent_id=mid if parent_id is None else parent_id,
                           parent_edge=0 if parent is None or parent_id is None else parent.edge_of(parent_id),
                           e0_edge=tree.e0_edge[mid], theta=float(poses.theta_array[n]),
                           sigma=float(poses.sigma_array[n]), theta_stale=bool(stale.get(mid, False)))
        node.pose = pose_from_frame(complex(poses.u[n]), complex(poses.z[n]))
        node.center = _point(centres[n])
        node.vertices = [_point(v) for v in verts[n]]
        out.modules.append(node)
    out.cut_connections = [connection_to_msg(c) for c in tree.cut_connections]
    out.residuals = [residual_to_msg(r) for r in tree.loop_residuals(poses)]
    return out


def pose_array(tree: KinematicTree, poses: Poses, stamp: Time, frame_id: str) -> PoseArray:
    """Return the PoseArray of module frames {O_i} [m], in BFS order."""
    out = PoseArray()
    out.header.stamp = stamp
    out.header.frame_id = frame_id
    out.poses = [pose_from_frame(complex(u), complex(z)) for u, z in zip(poses.u, poses.z)]
    return out


def markers(config: Configuration, tree: KinematicTree, poses: Poses, stale: Mapping[int, bool],
            stamp: Time, frame_id: str, delete_all: bool = False) -> MarkerArray:
    """Return outlines (LINE_STRIP, ns "outline") and connectors (SPHERE_LIST, ns "connectors").

    Connector colours: green latched, grey free; an outline is orange while its θ is stale.
    """
    out = MarkerArray()
    if delete_all:
        out.markers.append(Marker(action=Marker.DELETEALL))
    latched = {end for c in config.connections for end in c.ends()}
    verts = poses.vertex_array
    for n, mid in enumerate(tree.order):
        outline = Marker(ns="outline", id=mid, type=Marker.LINE_STRIP, action=Marker.ADD)
        outline.header.stamp = stamp
        outline.header.frame_id = frame_id
        outline.pose.orientation.w = 1.0
        outline.scale.x = 0.005
        outline.color = _STALE if stale.get(mid, False) else _OUTLINE
        outline.points = [_point(v) for v in verts[n]] + [_point(verts[n][0])]
        out.markers.append(outline)
        conn = Marker(ns="connectors", id=mid, type=Marker.SPHERE_LIST, action=Marker.ADD)
        conn.header.stamp = stamp
        conn.header.frame_id = frame_id
        conn.pose.orientation.w = 1.0
        conn.scale.x = conn.scale.y = conn.scale.z = 0.02
        local = connector_positions_local(float(poses.sigma_array[n]))
        frame = poses.frame(mid)
        e0 = tree.e0_edge[mid]
        for k in range(4):
            colour = _LATCHED if (mid, (k + e0) % 4) in latched else _FREE
            for p in apply(frame, local[k]):
                conn.points.append(_point(p))
                conn.colors.append(colour)
        out.markers.append(conn)
    return out


def tf_transforms(tree: KinematicTree, poses: Poses, stamp: Time, frame_id: str,
                  edges: bool = True) -> list[TransformStamped]:
    """The /tf transforms of the fleet, as robot_state_publisher gives a robot's links:
    `module_N` ({O_i}: E0's midpoint, x along E0, y inward) in `frame_id` [m], and with `edges`
    each connector's frame `module_N/P<k>` (physical edge k: its midpoint, x along the edge)
    in `module_N`."""
    out: list[TransformStamped] = []
    for n, mid in enumerate(tree.order):
        child = f"module_{mid}"
        out.append(_transform(stamp, frame_id, child, complex(poses.u[n]), complex(poses.z[n])))
        if not edges:
            continue
        sigma = float(poses.sigma_array[n])
        for k in range(4):
            f = edge_frame(k, sigma)
            out.append(_transform(stamp, child, f"{child}/P{physical_edge(k, tree.e0_edge[mid])}",
                                  complex(f[0, 0], f[1, 0]), complex(f[0, 2], f[1, 2])))
    return out


def _transform(stamp: Time, parent: str, child: str, u: complex, z: complex) -> TransformStamped:
    t = TransformStamped()
    t.header.stamp = stamp
    t.header.frame_id = parent
    t.child_frame_id = child
    t.transform.translation.x = z.real * MM_TO_M
    t.transform.translation.y = z.imag * MM_TO_M
    yaw = math.atan2(u.imag, u.real)
    t.transform.rotation.z = math.sin(yaw / 2.0)
    t.transform.rotation.w = math.cos(yaw / 2.0)
    return t
