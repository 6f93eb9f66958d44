"""The configuration a fleet is really in, judged from measurements (pure, no rclpy).

Used twice by the planner: after a fault, to re-read the configuration before the result and
the state file are written (with `latch_source: fk` there is no latch sensor), and before a
goal, to compare the persisted topology with the fleet (ERROR_STATE_MISMATCH).

What FK of the measured θ can tell, and what it cannot:
- a modelled connection that closes a loop (a cut connection of the kinematic tree) whose two
  edges are more than `apart_mm` apart at the measured θ is gone (torn, or never there);
- a free edge pair that coincides (midpoints within `meet_mm`, antiparallel within
  `meet_deg`) with both magnets powered is a connection (the connectors capture it);
- a modelled connection with a magnet reported released is gone when both sides are
  released, or one is and the module's θ lets it pull free (the torque rule), as long as the
  structure stays connected without it;
- a tree connection is coincident in FK by construction: its loss is invisible to θ (it needs
  a latch sensor or a released magnet), and two lattice shapes at θ = 90° look alike.
"""
from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass

from rhomorph_kinematics import errors as kerr
from rhomorph_kinematics import mechanics
from rhomorph_kinematics.configuration import Configuration, Connection
from rhomorph_kinematics.constants import THETA_MAX, THETA_MIN
from rhomorph_kinematics.contacts import find_contacts
from rhomorph_kinematics.tree import KinematicTree, connection_residual

APART_MM = 15.0      # the planner's separation_mm: edges this far apart are not latched
MEET_MM = 6.0        # the connectors' capture tolerance (PlannerSettings.contact_tol_mm)
MEET_DEG = 4.0


@dataclass(frozen=True)
class MeasuredConfiguration:
    """The measured configuration and how its connections differ from the model's."""

    config: Configuration
    gone: frozenset[Connection]        # in the model, not in the fleet
    new: frozenset[Connection]         # in the fleet, not in the model

    @property
    def agrees(self) -> bool:
        """Whether the fleet has exactly the model's connections."""
        return not self.gone and not self.new

    def describe(self) -> str:
        """'latched but not in the model: …; in the model but not latched: …' (empty if equal)."""
        return describe_difference(self.gone, self.new)


def describe_difference(gone: frozenset[Connection], new: frozenset[Connection]) -> str:
    """The connections that differ, for people (M5.P1–M6.P3 style, sorted)."""
    parts = []
    if new:
        parts.append("latched but not in the model: " + ", ".join(str(c) for c in sorted(new)))
    if gone:
        parts.append("in the model but not latched: " + ", ".join(str(c) for c in sorted(gone)))
    return "; ".join(parts)


def _with_connections(config: Configuration, connections: frozenset[Connection]) -> Configuration:
    return Configuration(config.modules, connections, config.root, config.root_edge,
                         name=config.name, base_frame=config.base_frame)


def _released(conn: Connection, thetas: Mapping[int, float],
              magnets: Mapping[int, Sequence[bool]]) -> bool:
    """Whether the magnets reported for `conn` mean it came apart (World's rule, mechanics)."""
    ma, mb = magnets.get(conn.module_a), magnets.get(conn.module_b)
    hold_a = True if ma is None else bool(ma[conn.edge_a])
    hold_b = True if mb is None else bool(mb[conn.edge_b])
    if hold_a and hold_b:
        return False
    if not hold_a and not hold_b:
        return True
    releaser = conn.module_a if not hold_a else conn.module_b
    return mechanics.release_allowed(thetas[releaser])


def measure_configuration(model: Configuration, thetas: Mapping[int, float], *,
                          prefer: Mapping[int, Connection | None] | None = None,
                          magnets: Mapping[int, Sequence[bool]] | None = None,
                          apart_mm: float = APART_MM, meet_mm: float = MEET_MM,
                          meet_deg: float = MEET_DEG) -> MeasuredConfiguration:
    """The configuration the fleet is in: the model at the measured θ [rad] (clamped to the
    range; modules without a reading keep the model's), its connections judged as the module
    docstring says. `prefer`: tree parents (the planner's), `magnets`: holding state of P0..P3
    per module (None or missing: unknown, taken as holding). KinematicsError if the model
    cannot be built at these θ."""
    clamped = {m: min(THETA_MAX, max(THETA_MIN, float(t))) for m, t in thetas.items()
               if m in model.modules}
    config = model.with_thetas(clamped)
    th = config.thetas()
    gone: set[Connection] = set()
    conns = set(config.connections)
    if magnets:
        for c in sorted(conns):
            if _released(c, th, magnets):
                rest = _with_connections(config, frozenset(conns - {c}))
                if rest.is_connected():   # a release that would split it did not happen
                    conns.discard(c)
                    gone.add(c)
    config = _with_connections(config, frozenset(conns))
    parents = {m: c for m, c in (prefer or {}).items() if c is not None and c in conns and m != config.root}
    tree = KinematicTree.build(config, prefer_parents=parents)
    poses = tree.forward(th)
    torn = {c for c in tree.cut_connections if connection_residual(poses, c).position_mm > apart_mm}
    gone |= torn
    config = _with_connections(config, frozenset(conns - torn))
    new: set[Connection] = set()
    used = {end for c in config.connections for end in c.ends()}
    for c in find_contacts(config, poses, meet_mm, meet_deg):
        if magnets and not all(
                magnets.get(m) is None or bool(magnets[m][e]) for m, e in c.ends()):
            continue     # a released magnet does not capture (e.g. the edge just let go)
        if any(end in used for end in c.ends()):
            continue     # one edge meets two: ambiguous, keep the first
        used.update(c.ends())
        new.add(c)
    measured = _with_connections(config, frozenset(config.connections | new)).validate()
    model_conns = model.connections
    return MeasuredConfiguration(measured, frozenset(model_conns - measured.connections),
                                 frozenset(measured.connections - model_conns))


def compare_reported(model: Configuration, reported: frozenset[Connection]) -> MeasuredConfiguration:
    """A latch sensor's connections against the model's (the sensor is the truth)."""
    try:
        config = _with_connections(model, reported).validate()
    except kerr.KinematicsError:  # a sensor view that is not a valid fleet: keep the model's
        config = model
    return MeasuredConfiguration(config, frozenset(model.connections - reported),
                                 frozenset(reported - model.connections))
