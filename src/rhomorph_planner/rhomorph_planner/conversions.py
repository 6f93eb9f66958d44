"""Message <-> model conversions of the planner (the only module that touches both)."""
from __future__ import annotations

import math
from collections.abc import Iterable, Sequence

from rhomorph_kinematics import errors as kerr
from rhomorph_kinematics.configuration import Configuration, Connection
from rhomorph_msgs import msg as rm
from rhomorph_msgs.action import Reconfigure

from .algorithm import Pair
from .errors import ErrorCode, GoalFileError, PlanningError
from .fleet_io import Feedback, Magnet, Phase
from .target import TargetShape, from_fields


def connection_to_msg(c: Connection) -> rm.Connection:
    """Model connection -> rhomorph_msgs/Connection (physical edges)."""
    return rm.Connection(module_a=c.module_a, edge_a=c.edge_a, module_b=c.module_b,
                         edge_b=c.edge_b)


def connection_from_msg(m: rm.Connection, what: str = "connection") -> Connection:
    """rhomorph_msgs/Connection -> model; PlanningError(UNKNOWN_EDGE / UNKNOWN_MODULE) if bad."""
    try:
        return Connection(int(m.module_a), int(m.edge_a), int(m.module_b), int(m.edge_b))
    except kerr.UnknownModuleError as err:
        raise PlanningError(f"{what}: {err}", None, ErrorCode.UNKNOWN_MODULE) from err
    except kerr.KinematicsError as err:
        raise PlanningError(f"{what} M{m.module_a} P{m.edge_a} – M{m.module_b} P{m.edge_b}: {err}",
                            None, ErrorCode.UNKNOWN_EDGE) from err


def pairs_from_goal(goal: Reconfigure.Goal, known: Iterable[int]) -> list[Pair]:
    """Goal -> pairs; unknown modules / edges and malformed goals raise PlanningError."""
    if has_target(goal):
        raise PlanningError("the goal has a target_shape: it is planned, not read as pairs",
                            None, ErrorCode.INVALID_GOAL)
    if not math.isfinite(goal.max_speed) or goal.max_speed < 0.0:
        raise PlanningError(f"max_speed {goal.max_speed} rad/s must be finite and >= 0", None,
                            ErrorCode.INVALID_GOAL)
    if not goal.pairs:
        raise PlanningError("the goal has no connect/disconnect pairs", None,
                            ErrorCode.INVALID_GOAL)
    ids = set(known)
    pairs = []
    for n, p in enumerate(goal.pairs):
        for label, m in (("connect", p.connect), ("disconnect", p.disconnect)):
            for mid in (m.module_a, m.module_b):
                if mid not in ids:
                    raise PlanningError(f"step {n + 1}: {label} names unknown module M{mid}", n,
                                        ErrorCode.UNKNOWN_MODULE)
        try:
            pairs.append(Pair(connection_from_msg(p.connect, f"step {n + 1}: connect"),
                              connection_from_msg(p.disconnect, f"step {n + 1}: disconnect")))
        except PlanningError as err:
            err.step = n
            raise
    return pairs


def has_target(goal: Reconfigure.Goal) -> bool:
    """True if the goal names a target shape (any cell or pin)."""
    t = goal.target_shape
    return bool(len(t.cells_x) or len(t.cells_y) or len(t.pinned_ids))


def target_from_goal(goal: Reconfigure.Goal, default_deadline_s: float,
                     max_deadline_s: float) -> tuple[TargetShape, float] | None:
    """(target, planning deadline [s]) of a target-shape goal, None for a pairs goal.

    INVALID_GOAL for both pairs and a target, or a deadline that is not a number in
    (0, max_deadline_s] (0 = the default); INVALID_TARGET for a malformed shape."""
    if not has_target(goal):
        return None
    if goal.pairs:
        raise PlanningError("the goal gives both pairs and a target_shape: give one of them",
                            None, ErrorCode.INVALID_GOAL)
    d = float(goal.planning_deadline_s)
    if not math.isfinite(d) or d < 0.0 or d > max_deadline_s:
        raise PlanningError(f"planning_deadline_s {goal.planning_deadline_s} must be a number in "
                            f"[0, {max_deadline_s:g}] s (0 = the planner's default)", None,
                            ErrorCode.INVALID_GOAL)
    if not math.isfinite(goal.max_speed) or goal.max_speed < 0.0:
        raise PlanningError(f"max_speed {goal.max_speed} rad/s must be finite and >= 0", None,
                            ErrorCode.INVALID_GOAL)
    t = goal.target_shape
    target = from_fields(t.cells_x, t.cells_y, int(t.placement), t.pinned_ids, t.pinned_x,
                         t.pinned_y)
    return target, (d if d > 0.0 else default_deadline_s)


def target_to_goal(target: TargetShape, deadline_s: float = 0.0, max_speed: float = 0.0,
                   dry_run: bool = False) -> Reconfigure.Goal:
    """A target-shape goal (no validation beyond the shape's own: the server decides)."""
    goal = Reconfigure.Goal()
    cells = sorted(target.cells)
    goal.target_shape = rm.TargetShape(
        cells_x=[c[0] for c in cells], cells_y=[c[1] for c in cells], placement=target.placement,
        pinned_ids=list(target.pins), pinned_x=[c[0] for c in target.pins.values()],
        pinned_y=[c[1] for c in target.pins.values()])
    goal.planning_deadline_s = float(deadline_s)
    goal.max_speed = float(max_speed)
    goal.dry_run = bool(dry_run)
    return goal


def search_feedback(states: int, best_depth: int) -> Reconfigure.Feedback:
    """PHASE_PLANNING feedback of a target-shape search."""
    return Reconfigure.Feedback(phase=Reconfigure.Feedback.PHASE_PLANNING,
                                states_searched=int(states), best_depth=int(best_depth))


def pair_to_msg(pair: Pair) -> rm.ConnectDisconnectPair:
    """Model pair -> rhomorph_msgs/ConnectDisconnectPair."""
    return rm.ConnectDisconnectPair(connect=connection_to_msg(pair.connect),
                                    disconnect=connection_to_msg(pair.disconnect))


def pairs_to_goal(pairs: Sequence[tuple[Sequence[int], Sequence[int]]], max_speed: float = 0.0,
                  dry_run: bool = False, sequential: bool = False,
                  check: bool = True) -> Reconfigure.Goal:
    """Raw ([a, ea, b, eb], [a, ea, b, eb]) pairs -> goal; `sequential`: one step at a time (no
    parallel rounds). Every number is range-checked first (GoalFileError naming
    pairs[n].connect[k] and its field): a message field would wrap it silently (edge 257 -> P1,
    module 65538 -> M2). Whether the modules exist is the planner's verdict. `check=False`
    only for tests that send raw values to the server on purpose."""
    from .goalfile import check_connection

    if check:
        for n, (con, dis) in enumerate(pairs):
            check_connection(con, f"pairs[{n}].connect")
            check_connection(dis, f"pairs[{n}].disconnect")
        if isinstance(max_speed, bool) or not isinstance(max_speed, (int, float)) or not \
                math.isfinite(float(max_speed)) or max_speed < 0:
            raise GoalFileError(f"max_speed {max_speed!r} is not a number >= 0 [rad/s]")
    goal = Reconfigure.Goal()
    for con, dis in pairs:
        goal.pairs.append(rm.ConnectDisconnectPair(
            connect=rm.Connection(module_a=int(con[0]), edge_a=int(con[1]), module_b=int(con[2]),
                                  edge_b=int(con[3])),
            disconnect=rm.Connection(module_a=int(dis[0]), edge_a=int(dis[1]),
                                     module_b=int(dis[2]), edge_b=int(dis[3]))))
    goal.max_speed = float(max_speed)
    goal.dry_run = bool(dry_run)
    goal.sequential = bool(sequential)
    return goal


def configuration_to_msg(config: Configuration, stamp: object | None = None) -> rm.FleetConfiguration:
    """Model configuration -> FleetConfiguration (θ rad; cells -1/-1 never: 0 when unknown)."""
    out = rm.FleetConfiguration(root_module=config.root, root_edge=config.root_edge)
    out.header.frame_id = config.base_frame
    if stamp is not None:
        out.header.stamp = stamp
    for m, spec in config.modules.items():
        cx, cy = spec.cell if spec.cell is not None else (0, 0)
        out.modules.append(rm.ModuleState(id=m, cell_x=cx, cell_y=cy,
                                          orientation=spec.orientation, theta=spec.theta))
    out.connections = [connection_to_msg(c) for c in sorted(config.connections)]
    return out


def connections_from_msg(msg: rm.FleetConfiguration) -> frozenset[Connection]:
    """The connections of a FleetConfiguration (malformed ones skipped)."""
    out = set()
    for c in msg.connections:
        try:
            out.add(Connection(int(c.module_a), int(c.edge_a), int(c.module_b), int(c.edge_b)))
        except kerr.KinematicsError:
            continue
    return frozenset(out)


# the executor's magnet actions -> MagnetCommand's (the one place they meet)
MAGNET_TO_MSG: dict[Magnet, int] = {Magnet.KEEP: rm.MagnetCommand.KEEP, Magnet.HOLD: rm.MagnetCommand.HOLD,
                                    Magnet.RELEASE: rm.MagnetCommand.RELEASE}


def magnet_msg(edges: Sequence[Magnet]) -> rm.MagnetCommand:
    """A MagnetCommand (stamp unset) from the executor's action per connector P0..P3."""
    return rm.MagnetCommand(edges=[MAGNET_TO_MSG[e] for e in edges])


# the executor's phases <-> the action's PHASE_* (the one place they meet)
PHASE_TO_MSG: dict[Phase, int] = {
    Phase.PLANNING: Reconfigure.Feedback.PHASE_PLANNING, Phase.MORPH: Reconfigure.Feedback.PHASE_MORPH,
    Phase.CONNECT: Reconfigure.Feedback.PHASE_CONNECT, Phase.DISCONNECT: Reconfigure.Feedback.PHASE_DISCONNECT,
    Phase.MORPH_BACK: Reconfigure.Feedback.PHASE_MORPH_BACK, Phase.DONE: Reconfigure.Feedback.PHASE_DONE}
PHASE_FROM_MSG: dict[int, Phase] = {v: k for k, v in PHASE_TO_MSG.items()}


def phase_name(msg_phase: int) -> str:
    """'morph back' for PHASE_MORPH_BACK, ...; the number itself if unknown."""
    phase = PHASE_FROM_MSG.get(msg_phase)
    return phase.name.lower().replace("_", " ") if phase is not None else str(msg_phase)


def feedback_to_msg(fb: Feedback) -> Reconfigure.Feedback:
    """Executor feedback -> action feedback."""
    out = Reconfigure.Feedback(step=fb.step, steps_total=fb.steps_total, phase=PHASE_TO_MSG[fb.phase],
                               progress=float(fb.progress))
    if fb.pair_connect is not None and fb.pair_disconnect is not None:
        out.pair = pair_to_msg(Pair(fb.pair_connect, fb.pair_disconnect))
    out.module_ids = list(fb.module_ids)
    out.target_theta = [float(t) for t in fb.target_theta]
    out.measured_theta = [float(t) for t in fb.measured_theta]
    # a round's feedback (round_executor.RoundFeedback): the round, its steps, each group's phase
    out.round = int(getattr(fb, "round", 0))
    out.rounds_total = int(getattr(fb, "rounds_total", 0))
    out.round_steps = [int(i) for i in getattr(fb, "round_steps", ())]
    out.group_phases = [int(p) for p in getattr(fb, "group_phases", ())]
    return out
