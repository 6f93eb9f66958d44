"""Fleet configurations: modules, latched connections (physical edges), root; fleet YAML I/O.

Angles in rad inside the model (theta_deg in the YAML file, for people).
"""
from __future__ import annotations

import math
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from types import MappingProxyType
from typing import Any

import networkx as nx
import yaml

from .constants import MODULE_ID_MAX, MODULE_ID_MIN, NUM_EDGES, THETA_LATTICE, THETA_MAX, THETA_MIN
from .errors import (
    ConfigurationFileError,
    DisconnectedConfigurationError,
    EdgeAlreadyLatchedError,
    InvalidRootError,
    KinematicsError,
    ThetaOutOfRangeError,
    UnknownEdgeError,
    UnknownModuleError,
)
from .geometry import check_edge

_THETA_TOL = 1e-9  # rad: accept round-off at the range limits


class ConnectionNotLatchedError(UnknownEdgeError):
    """disconnect() of a connection that is not latched in the configuration."""


def _check_module_id(module_id: object, what: str = "module id") -> int:
    """Return a valid module id (int 0..65535, the msg's uint16) or raise UnknownModuleError."""
    if isinstance(module_id, bool) or not isinstance(module_id, int) or not 0 <= module_id <= 0xFFFF:
        raise UnknownModuleError(f"{what} {module_id!r} is not an integer 0..65535")
    return module_id


def check_theta(module_id: int, theta: float) -> float:
    """Return θ [rad] if finite and within [THETA_MIN, THETA_MAX], else raise ThetaOutOfRangeError."""
    try:
        value = float(theta)
    except (TypeError, ValueError) as err:
        raise ThetaOutOfRangeError(f"module {module_id}: θ {theta!r} is not a number") from err
    if not math.isfinite(value) or not THETA_MIN - _THETA_TOL <= value <= THETA_MAX + _THETA_TOL:
        raise ThetaOutOfRangeError(
            f"module {module_id}: θ = {math.degrees(value) if math.isfinite(value) else value:.3f}° "
            f"is outside [{math.degrees(THETA_MIN):.0f}°, {math.degrees(THETA_MAX):.0f}°]"
        )
    return value


@dataclass(frozen=True, order=True)
class Connection:
    """A latched connection between physical edge edge_a of module_a and edge_b of module_b.

    Canonical order module_a < module_b (the constructor swaps the ends if needed).
    """

    module_a: int
    edge_a: int
    module_b: int
    edge_b: int

    def __post_init__(self) -> None:
        """Validate ids and edges, and put the ends in canonical order."""
        ma = _check_module_id(self.module_a, "connection module")
        mb = _check_module_id(self.module_b, "connection module")
        ea = check_edge(self.edge_a, f"M{ma}'s connection edge")
        eb = check_edge(self.edge_b, f"M{mb}'s connection edge")
        if ma == mb:
            raise UnknownEdgeError(f"connection joins module {ma} to itself (edges {ea} and {eb})")
        if ma > mb:
            ma, ea, mb, eb = mb, eb, ma, ea
        object.__setattr__(self, "module_a", ma)
        object.__setattr__(self, "edge_a", ea)
        object.__setattr__(self, "module_b", mb)
        object.__setattr__(self, "edge_b", eb)

    @classmethod
    def trusted(cls, module_a: int, edge_a: int, module_b: int, edge_b: int) -> Connection:
        """The connection of two ends already known valid and in canonical order (module ids
        and edges read from a checked configuration, module_a < module_b): the object the
        constructor makes, without its checks (the move generator makes one per edge pair)."""
        c = object.__new__(cls)
        # the four fields in one step (what four object.__setattr__ calls store, in that order)
        c.__dict__.update(module_a=module_a, edge_a=edge_a, module_b=module_b, edge_b=edge_b)
        return c

    def other(self, module: int) -> int:
        """Return the module at the other end from `module`."""
        if module == self.module_a:
            return self.module_b
        if module == self.module_b:
            return self.module_a
        raise UnknownModuleError(f"module {module} is not an end of {self}")

    def edge_of(self, module: int) -> int:
        """Return the physical edge of `module` in this connection."""
        if module == self.module_a:
            return self.edge_a
        if module == self.module_b:
            return self.edge_b
        raise UnknownModuleError(f"module {module} is not an end of {self}")

    def ends(self) -> tuple[tuple[int, int], tuple[int, int]]:
        """Return ((module_a, edge_a), (module_b, edge_b))."""
        return (self.module_a, self.edge_a), (self.module_b, self.edge_b)

    def as_list(self) -> list[int]:
        """Return [module_a, edge_a, module_b, edge_b] (the fleet file form)."""
        return [self.module_a, self.edge_a, self.module_b, self.edge_b]

    def __str__(self) -> str:
        """Show as M<a>.P<ea>–M<b>.P<eb>."""
        return f"M{self.module_a}.P{self.edge_a}–M{self.module_b}.P{self.edge_b}"


@dataclass(frozen=True)
class ModuleSpec:
    """One module: id, folding angle θ [rad], lattice cell at θ = 90° (or None), orientation 0..3."""

    id: int
    theta: float = THETA_LATTICE
    cell: tuple[int, int] | None = None
    orientation: int = 0

    def __post_init__(self) -> None:
        """Validate every field (typed errors naming the module)."""
        mid = _check_module_id(self.id)
        object.__setattr__(self, "theta", check_theta(mid, self.theta))
        if self.cell is not None:
            cell = tuple(self.cell)
            if len(cell) != 2 or any(isinstance(c, bool) or not isinstance(c, int) for c in cell):
                raise ConfigurationFileError(f"module {mid}: cell {self.cell!r} is not two integers")
            object.__setattr__(self, "cell", (int(cell[0]), int(cell[1])))
        if isinstance(self.orientation, bool) or not isinstance(self.orientation, int) or not 0 <= self.orientation < 4:
            raise ConfigurationFileError(f"module {mid}: orientation {self.orientation!r} is not 0..3")

    def with_theta(self, theta: float) -> ModuleSpec:
        """Return a copy with another θ [rad] (checked; the other fields were checked already)."""
        spec = object.__new__(ModuleSpec)
        for name, value in (("id", self.id), ("theta", check_theta(self.id, theta)),
                            ("cell", self.cell), ("orientation", self.orientation)):
            object.__setattr__(spec, name, value)
        return spec


@dataclass(frozen=True)
class Configuration:
    """Modules, latched connections, and the root whose E0 (physical root_edge) is the base frame.

    The constructor checks structure (known modules, edges 0..3, no edge latched twice,
    valid root, θ in range); validate() also checks that every module reaches the root.
    """

    modules: Mapping[int, ModuleSpec]
    connections: frozenset[Connection]
    root: int
    root_edge: int = 0
    name: str = field(default="", compare=False)
    base_frame: str = field(default="rhomorph_base", compare=False)

    def __post_init__(self) -> None:
        """Freeze the containers and check the structure."""
        mods: dict[int, ModuleSpec] = {}
        for key, spec in dict(self.modules).items():
            if not isinstance(spec, ModuleSpec):
                raise UnknownModuleError(f"module {key!r}: {spec!r} is not a ModuleSpec")
            if key != spec.id:
                raise UnknownModuleError(f"module key {key!r} does not match its spec id {spec.id}")
            mods[spec.id] = spec
        mods = dict(sorted(mods.items()))
        conns = frozenset(self.connections)
        for c in conns:
            if not isinstance(c, Connection):
                raise UnknownEdgeError(f"{c!r} is not a Connection")
        used: dict[tuple[int, int], Connection] = {}
        for c in sorted(conns):
            for module, edge in c.ends():
                if module not in mods:
                    raise UnknownModuleError(f"connection {c} names unknown module {module}")
                if (module, edge) in used:
                    raise EdgeAlreadyLatchedError(
                        f"module {module} edge {edge} is latched twice: {used[(module, edge)]} and {c}"
                    )
                used[(module, edge)] = c
        if isinstance(self.root, bool) or not isinstance(self.root, int) or self.root not in mods:
            raise InvalidRootError(f"root {self.root!r} is not a module of the configuration")
        if isinstance(self.root_edge, bool) or not isinstance(self.root_edge, int) or not 0 <= self.root_edge < NUM_EDGES:
            raise InvalidRootError(f"root {self.root}: root_edge {self.root_edge!r} is not an edge 0..3")
        object.__setattr__(self, "modules", MappingProxyType(mods))
        object.__setattr__(self, "connections", conns)

    def __hash__(self) -> int:
        """Hash by content (modules, connections, root)."""
        return hash((tuple(self.modules.values()), self.connections, self.root, self.root_edge))

    # -- queries ---------------------------------------------------------------
    def validate(self) -> Configuration:
        """Raise DisconnectedConfigurationError if some module does not reach the root; return self."""
        if not self.is_connected():
            reached = nx.node_connected_component(self.graph(), self.root)
            missing = sorted(set(self.modules) - reached)
            raise DisconnectedConfigurationError(
                f"modules {missing} are not connected to root {self.root}"
            )
        return self

    def graph(self) -> nx.MultiGraph:
        """Return the connection graph (nodes = module ids, one edge per Connection, key = the Connection)."""
        g = nx.MultiGraph()
        g.add_nodes_from(self.modules)
        for c in sorted(self.connections):
            g.add_edge(c.module_a, c.module_b, key=c, connection=c)
        return g

    def is_connected(self) -> bool:
        """Return True if every module reaches the root through latched connections."""
        # a plain flood fill: 10x faster than building the networkx graph, and the morph IK
        # and every tree build ask this of every configuration they see
        adj: dict[int, list[int]] = {m: [] for m in self.modules}
        for c in self.connections:
            adj[c.module_a].append(c.module_b)
            adj[c.module_b].append(c.module_a)
        seen = {self.root}
        stack = [self.root]
        while stack:
            for n in adj[stack.pop()]:
                if n not in seen:
                    seen.add(n)
                    stack.append(n)
        return len(seen) == len(self.modules)

    def thetas(self) -> dict[int, float]:
        """Return id -> θ [rad]."""
        return {i: s.theta for i, s in self.modules.items()}

    def require_module(self, module_id: int) -> ModuleSpec:
        """Return the spec of a module or raise UnknownModuleError."""
        try:
            return self.modules[module_id]
        except (KeyError, TypeError) as err:
            raise UnknownModuleError(f"module {module_id!r} is not in the configuration") from err

    def connections_of(self, module_id: int) -> list[Connection]:
        """Return the latched connections of a module, sorted."""
        self.require_module(module_id)
        return sorted(c for c in self.connections if module_id in (c.module_a, c.module_b))

    def neighbors(self, module_id: int) -> list[int]:
        """Return the ids of modules latched to `module_id`, sorted."""
        return sorted({c.other(module_id) for c in self.connections_of(module_id)})

    def connection_at(self, module_id: int, edge: int) -> Connection | None:
        """Return the connection latched on (module, physical edge), or None if free."""
        self.require_module(module_id)
        check_edge(edge)
        for c in self.connections:
            if (module_id, edge) in c.ends():
                return c
        return None

    def is_latched(self, module_id: int, edge: int) -> bool:
        """Return True if the physical edge of the module is latched."""
        return self.connection_at(module_id, edge) is not None

    # -- derived configurations -------------------------------------------------
    def with_thetas(self, thetas: Mapping[int, float]) -> Configuration:
        """Return a copy with the given θ [rad] per module id (others unchanged)."""
        mods = dict(self.modules)
        for mid, th in thetas.items():
            spec = self.require_module(mid)
            # the same θ (a float equal to the one checked before): the spec itself, which is
            # what with_theta would copy field for field
            mods[mid] = spec if type(th) is float and th == spec.theta else spec.with_theta(th)
        return self._same_structure(mods, self.connections)

    def with_cells(self, cells: Mapping[int, tuple[tuple[int, int], int]]) -> Configuration:
        """Return a copy with every module's (cell, orientation) replaced, θ and connections kept
        (the dry run's cells from FK after every step). Only what changes is checked (cells two
        ints, orientations 0..3): every other check of __post_init__ passed for self."""
        mods: dict[int, ModuleSpec] = {}
        for mid, spec in self.modules.items():
            (x, y), orientation = cells[mid]
            if not (type(x) is int and type(y) is int and type(orientation) is int  # noqa: E721
                    and 0 <= orientation < NUM_EDGES):
                raise ConfigurationFileError(f"module {mid}: cell {(x, y)!r} / orientation "
                                             f"{orientation!r} are not two integers and 0..3")
            new = object.__new__(ModuleSpec)
            for name, value in (("id", mid), ("theta", spec.theta), ("cell", (x, y)),
                                ("orientation", orientation)):
                object.__setattr__(new, name, value)
            mods[mid] = new
        return self._same_structure(mods, self.connections)

    def connect(self, connection: Connection) -> Configuration:
        """Return a copy with one more latched connection (errors if an edge is taken)."""
        if connection in self.connections:
            raise EdgeAlreadyLatchedError(f"{connection} is already latched")
        return self._replace(connections=self.connections | {connection})

    def connect_free(self, connection: Connection) -> Configuration:
        """`connect` of a connection whose two ends are free edges of modules of this
        configuration (the dry run's Connect, after IdentifyEdges checked them): the same
        configuration, with only what the new connection could break checked (its modules
        known, its ends not latched), not the whole structure again."""
        mods = self.modules
        a, b = connection.ends()
        if connection.module_a not in mods or connection.module_b not in mods:
            raise UnknownModuleError(f"connection {connection} names a module not in the configuration")
        for c in self.connections:
            for end in c.ends():
                if end == a or end == b:
                    raise EdgeAlreadyLatchedError(
                        f"module {end[0]} edge {end[1]} is latched twice: {c} and {connection}")
        return self._same_structure(dict(mods), self.connections | {connection})

    def disconnect(self, connection: Connection) -> Configuration:
        """Return a copy without the connection (ConnectionNotLatchedError if not latched)."""
        if connection not in self.connections:
            raise ConnectionNotLatchedError(f"{connection} is not latched")
        return self._same_structure(dict(self.modules), self.connections - {connection})

    def with_root(self, root: int, root_edge: int = 0) -> Configuration:
        """Return a copy with another root module / root edge."""
        return self._replace(root=root, root_edge=root_edge)

    def _same_structure(self, modules: dict[int, ModuleSpec], connections: frozenset[Connection],
                        ) -> Configuration:
        """A copy with the same module ids in the same order (new θ at most) and a subset of the
        connections: nothing __post_init__ checks can fail that did not fail for self, so it
        is not run again (the dry run derives several configurations per move)."""
        new = object.__new__(Configuration)
        for name, value in (("modules", MappingProxyType(modules)), ("connections", connections),
                            ("root", self.root), ("root_edge", self.root_edge), ("name", self.name),
                            ("base_frame", self.base_frame)):
            object.__setattr__(new, name, value)
        return new

    def _replace(self, **changes: Any) -> Configuration:
        """Return a validated copy with fields replaced."""
        fields_: dict[str, Any] = dict(
            modules=self.modules, connections=self.connections, root=self.root,
            root_edge=self.root_edge, name=self.name, base_frame=self.base_frame,
        )
        fields_.update(changes)
        return Configuration(**fields_)

    # -- fleet file ------------------------------------------------------------
    @classmethod
    def from_dict(cls, data: Mapping[str, Any], source: str = "<dict>") -> Configuration:
        """Parse a fleet description (the YAML's fleet/modules/connections; other keys ignored)."""
        return _config_from_dict(data, source)

    def to_dict(self) -> dict[str, Any]:
        """Return the fleet-file dict (theta_deg per module, explicit connection list)."""
        modules = []
        for spec in self.modules.values():
            entry: dict[str, Any] = {"id": spec.id}
            if spec.cell is not None:
                entry["cell"] = [spec.cell[0], spec.cell[1]]
            entry["orientation"] = spec.orientation
            entry["theta_deg"] = round(math.degrees(spec.theta), 9)
            modules.append(entry)
        return {
            "fleet": {"name": self.name, "root": self.root, "root_edge": self.root_edge,
                      "base_frame": self.base_frame},
            "modules": modules,
            "connections": [c.as_list() for c in sorted(self.connections)],
        }


def _int_field(value: Any, where: str) -> int:
    """Return an int from the file or raise ConfigurationFileError naming `where`."""
    if isinstance(value, bool) or not isinstance(value, int):
        raise ConfigurationFileError(f"{where}: {value!r} is not an integer")
    return value


def check_fleet_module_id(value: Any, where: str) -> int:
    """A module id from a fleet file: an int MODULE_ID_MIN..MODULE_ID_MAX (0 is the gateway's
    address and 0xFFFF the broadcast in docs/protocol.md, so no module may have them);
    ConfigurationFileError names `where` (file, entry, field)."""
    mid = _int_field(value, where)
    if not MODULE_ID_MIN <= mid <= MODULE_ID_MAX:
        raise ConfigurationFileError(
            f"{where}: {mid} is not a module id {MODULE_ID_MIN}..{MODULE_ID_MAX} "
            "(0 is the gateway, 65535 the broadcast address)")
    return mid


_MODULE_KEYS = {"id", "cell", "orientation", "theta_deg", "slack_counts"}
SLACK_COUNTS_RANGE = (0.0, 10000.0)  # servo counts: the drivers' slack_counts parameter range


def _config_from_dict(data: Mapping[str, Any], source: str) -> Configuration:
    """Build and validate a Configuration from a fleet dict; errors name `source` and the item."""
    from .lattice import lattice_connections  # lattice builds on this module

    if not isinstance(data, Mapping):
        raise ConfigurationFileError(f"{source}: top level is not a mapping")
    fleet = data.get("fleet", {}) or {}
    if not isinstance(fleet, Mapping):
        raise ConfigurationFileError(f"{source}: 'fleet' is not a mapping")
    raw_modules = data.get("modules")
    if not isinstance(raw_modules, list) or not raw_modules:
        raise ConfigurationFileError(f"{source}: 'modules' must be a non-empty list")
    specs: dict[int, ModuleSpec] = {}
    try:
        for n, entry in enumerate(raw_modules):
            where = f"{source}: modules[{n}]"
            if not isinstance(entry, Mapping) or "id" not in entry:
                raise ConfigurationFileError(f"{where}: needs a mapping with an 'id'")
            unknown = set(entry) - _MODULE_KEYS
            if unknown:
                raise ConfigurationFileError(f"{where}: unknown keys {sorted(unknown)}")
            mid = check_fleet_module_id(entry["id"], f"{where}.id")
            if mid in specs:
                raise ConfigurationFileError(f"{where}: module id {mid} appears twice")
            theta_deg = entry.get("theta_deg", 90.0)
            if isinstance(theta_deg, bool) or not isinstance(theta_deg, (int, float)):
                raise ConfigurationFileError(f"{where}: theta_deg {theta_deg!r} is not a number")
            cell = entry.get("cell")
            if cell is not None:
                if not isinstance(cell, (list, tuple)) or len(cell) != 2:
                    raise ConfigurationFileError(f"{where}: cell {cell!r} is not [x, y]")
                cell = (_int_field(cell[0], f"{where}.cell"), _int_field(cell[1], f"{where}.cell"))
            orientation = _int_field(entry.get("orientation", 0), f"{where}.orientation")
            specs[mid] = ModuleSpec(mid, math.radians(theta_deg), cell, orientation)
        raw_conns = data.get("connections", [])
        if raw_conns is None:
            raw_conns = []
        if raw_conns == "lattice":
            conns = lattice_connections(specs)
        elif isinstance(raw_conns, list):
            parsed = []
            for n, item in enumerate(raw_conns):
                if not isinstance(item, (list, tuple)) or len(item) != 4:
                    raise ConfigurationFileError(
                        f"{source}: connections[{n}] {item!r} is not [module_a, edge_a, module_b, edge_b]"
                    )
                vals = [_int_field(v, f"{source}: connections[{n}]") for v in item]
                parsed.append(Connection(*vals))
            if len(set(parsed)) != len(parsed):
                raise EdgeAlreadyLatchedError(f"{source}: a connection is listed twice")
            conns = frozenset(parsed)
        else:
            raise ConfigurationFileError(f"{source}: 'connections' must be a list or 'lattice'")
        root = _int_field(fleet.get("root", min(specs)), f"{source}: fleet.root")
        root_edge = _int_field(fleet.get("root_edge", 0), f"{source}: fleet.root_edge")
        config = Configuration(
            specs, conns, root, root_edge, name=str(fleet.get("name", "")),
            base_frame=str(fleet.get("base_frame", "rhomorph_base")),
        )
        config.validate()
        check_geometry(config, raw_modules)
        return config
    except KinematicsError as err:
        if str(err).startswith(source):
            raise
        # keep the specific type (callers catch it) but say which file
        raise type(err)(f"{source}: {err}") from err


OVERLAP_TOL_MM = 2.0  # lattice neighbours touch (depth ≈ 0; measured θ adds noise); more: two bodies in one place
LOOP_TOL_MM = 5.0  # a declared loop must close at the file's θ (the planner's alignment tolerance)


def check_geometry(config: Configuration, entries: list[Any] | None = None) -> None:
    """The fleet as a body: no two declared cells alike, no two modules overlapping in the
    forward kinematics of the connections at the file's θ, every declared loop closed.

    However the connections are given ('lattice' from cells, or an explicit list that may
    wrap a module onto another's cell), the geometry decides. ConfigurationFileError names
    the modules (and the entries of `entries`, the file's module list, when given).
    """
    from .collision import overlapping_pairs  # builds on this module
    from .tree import KinematicTree

    index = {}
    if entries is not None:
        index = {e.get("id"): n for n, e in enumerate(entries) if isinstance(e, Mapping)}

    def name(m: int) -> str:
        return f"modules[{index[m]}] (M{m})" if m in index else f"M{m}"

    seen: dict[tuple[int, int], int] = {}
    for mid, spec in config.modules.items():
        if spec.cell is None:
            continue
        if spec.cell in seen:
            raise ConfigurationFileError(f"{name(mid)}.cell: {list(spec.cell)} is also the cell of "
                                         f"{name(seen[spec.cell])}: two modules in one cell")
        seen[spec.cell] = mid
    tree = KinematicTree.build(config)
    poses = tree.forward(config.thetas())
    overlaps = overlapping_pairs(poses, OVERLAP_TOL_MM)
    if overlaps:
        a, b, depth = overlaps[0]
        raise ConfigurationFileError(
            f"{name(a)} and {name(b)} overlap by {depth:.0f} mm in the geometry of the connections "
            f"(connections put two modules in one place)")
    for r in tree.loop_residuals(poses):
        if r.position_mm > LOOP_TOL_MM:
            raise ConfigurationFileError(
                f"connection {r.connection} does not close: its edges are {r.position_mm:.1f} mm "
                "apart at the file's θ")


def load_fleet_file(path: str | Path) -> Configuration:
    """Load and validate a fleet YAML file."""
    p = Path(path)
    try:
        text = p.read_text(encoding="utf-8")
    except OSError as err:
        raise ConfigurationFileError(f"{p}: cannot read: {err}") from err
    try:
        data = yaml.safe_load(text)
    except yaml.YAMLError as err:
        mark = getattr(err, "problem_mark", None)
        where = f" at line {mark.line + 1}, column {mark.column + 1}" if mark is not None else ""
        what = getattr(err, "problem", None) or " ".join(str(err).split())
        raise ConfigurationFileError(f"{p}: not valid YAML{where}: {what}") from err  # one line
    return Configuration.from_dict(data, source=str(p))


def load_slack_counts(path: str | Path) -> dict[int, float]:
    """Cable slack [servo counts] of every module of a fleet file: its `slack_counts`, else
    DEFAULT_SLACK_COUNTS. The one value both the module's driver (its θ loop) and the
    planner (morph timing) use; ConfigurationFileError names a bad entry."""
    from .constants import DEFAULT_SLACK_COUNTS

    p = Path(path)
    try:
        data = yaml.safe_load(p.read_text(encoding="utf-8"))
    except (OSError, yaml.YAMLError) as err:
        raise ConfigurationFileError(f"{p}: cannot read: {err}") from err
    modules = data.get("modules") if isinstance(data, Mapping) else None
    if not isinstance(modules, list):
        raise ConfigurationFileError(f"{p}: 'modules' must be a list")
    lo, hi = SLACK_COUNTS_RANGE
    out: dict[int, float] = {}
    for n, entry in enumerate(modules):
        where = f"{p}: modules[{n}]"
        if not isinstance(entry, Mapping) or "id" not in entry:
            raise ConfigurationFileError(f"{where}: needs a mapping with an 'id'")
        value = entry.get("slack_counts", DEFAULT_SLACK_COUNTS)
        if isinstance(value, bool) or not isinstance(value, (int, float)) or not lo <= value <= hi:
            raise ConfigurationFileError(f"{where}.slack_counts: {value!r} is not a number in [{lo:g}, {hi:g}]")
        out[_int_field(entry["id"], f"{where}.id")] = float(value)
    return out


def dump_fleet_file(config: Configuration, path: str | Path, extra: Mapping[str, Any] | None = None) -> None:
    """Write a configuration as a fleet YAML file (extra top-level sections, e.g. gateways, kept)."""
    data = config.to_dict()
    if extra:
        for key, value in extra.items():
            if key not in data:
                data[key] = value
    Path(path).write_text(yaml.safe_dump(data, sort_keys=False), encoding="utf-8")


def make_configuration(
    thetas: Mapping[int, float], connections: Iterable[Connection | tuple[int, int, int, int]],
    root: int, root_edge: int = 0,
) -> Configuration:
    """Convenience: build and validate a configuration from θ [rad] per id and connection tuples."""
    mods = {i: ModuleSpec(i, th) for i, th in thetas.items()}
    conns = frozenset(c if isinstance(c, Connection) else Connection(*c) for c in connections)
    return Configuration(mods, conns, root, root_edge).validate()
