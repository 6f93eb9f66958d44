"""Message definitions for the bag: a rosbags typestore built from installed .msg/.action files.

The definitions are read from each interface package's share directory (the same files
rosidl generated the Python types from), so the ros2msg schema text embedded in the MCAP
file and its RIHS01 hash match the types on the wire.
"""
from __future__ import annotations

import re
from collections.abc import Callable, Iterable
from pathlib import Path

from rosbags.interfaces import Nodetype
from rosbags.interfaces.typing import FieldDesc, Typesdict
from rosbags.typesys import Stores, get_types_from_msg, get_typestore
from rosbags.typesys.store import Typestore

from .errors import MessageDefinitionError

ShareLookup = Callable[[str], Path]

_BUILTINS = frozenset({
    "bool", "byte", "char", "float32", "float64", "int8", "uint8", "int16", "uint16",
    "int32", "uint32", "int64", "uint64", "string", "wstring", "time", "duration",
})
_ACTION_SUFFIXES = ("Goal", "Result", "Feedback", "FeedbackMessage")
_TYPE_RE = re.compile(r"^([A-Za-z0-9_]+)/(msg|action|srv)/([A-Za-z0-9_]+)$")


def ament_share_lookup(package: str) -> Path:
    """Share directory of an installed ROS package (ament index)."""
    from ament_index_python.packages import PackageNotFoundError, get_package_share_directory

    try:
        return Path(get_package_share_directory(package))
    except PackageNotFoundError as err:
        raise MessageDefinitionError(f"interface package {package!r} is not installed") from err


def _qualify(text: str, package: str) -> str:
    """Prefix bare (same-package) type names in a .msg body with `package/`."""
    out = []
    for line in text.splitlines():
        stripped = line.split("#", 1)[0].strip()
        if not stripped:
            out.append(line)
            continue
        typ = stripped.split()[0]
        base = re.split(r"[\[<]", typ, maxsplit=1)[0]
        if "/" not in base and base not in _BUILTINS:
            line = line.replace(typ, f"{package}/{typ}", 1)
        out.append(line)
    return "\n".join(out) + "\n"


def _action_parts(text: str, package: str, action: str) -> dict[str, str]:
    """Split a .action file into the .msg bodies of its topic types (Goal, Result, Feedback, FeedbackMessage)."""
    parts = re.split(r"^---\s*$", text, flags=re.MULTILINE)
    if len(parts) != 3:
        raise MessageDefinitionError(f"{package}/action/{action}: expected 3 sections separated by ---")
    goal, result, feedback = (_qualify(p, package) for p in parts)
    return {
        f"{package}/action/{action}_Goal": goal,
        f"{package}/action/{action}_Result": result,
        f"{package}/action/{action}_Feedback": feedback,
        f"{package}/action/{action}_FeedbackMessage":
            f"unique_identifier_msgs/UUID goal_id\n{package}/action/{action}_Feedback feedback\n",
    }


def definition_source(msgtype: str, share: ShareLookup = ament_share_lookup) -> dict[str, str]:
    """.msg text of `msgtype` ("pkg/msg/Name" or an action topic type), keyed by full type name."""
    m = _TYPE_RE.match(msgtype)
    if not m:
        raise MessageDefinitionError(f"{msgtype!r} is not a 'package/msg/Name' type name")
    package, kind, name = m.groups()
    root = share(package)
    if kind == "msg":
        path = root / "msg" / f"{name}.msg"
        if not path.is_file():
            raise MessageDefinitionError(f"{msgtype}: no definition at {path}")
        return {msgtype: _qualify(path.read_text(encoding="utf-8"), package)}
    if kind == "action":
        for suffix in _ACTION_SUFFIXES:
            if name.endswith("_" + suffix):
                action = name[: -len(suffix) - 1]
                path = root / "action" / f"{action}.action"
                if not path.is_file():
                    raise MessageDefinitionError(f"{msgtype}: no definition at {path}")
                return _action_parts(path.read_text(encoding="utf-8"), package, action)
    raise MessageDefinitionError(f"{msgtype}: only message and action topic types can be recorded")


def _nested_names(fielddesc: FieldDesc) -> Iterable[str]:
    """Type names referenced by one rosbags field description (nested, array or sequence)."""
    if fielddesc[0] == Nodetype.NAME:
        yield fielddesc[1]
    elif fielddesc[0] == Nodetype.ARRAY or fielddesc[0] == Nodetype.SEQUENCE:
        yield from _nested_names(fielddesc[1][0])


def _header_name(msgtype: str) -> str:
    """Name of a dependency in a ros2msg 'MSG:' header (pkg/Name for messages)."""
    package, kind, name = msgtype.split("/")
    return f"{package}/{name}" if kind == "msg" else msgtype


class MessageDefinitions:
    """Typestore plus the .msg text of every registered type, read from installed share dirs."""

    def __init__(self, share: ShareLookup = ament_share_lookup) -> None:
        """Start empty; `add()` loads types and their dependencies on demand."""
        self._share = share
        self.store: Typestore = get_typestore(Stores.EMPTY)
        self._sources: dict[str, str] = {}
        self._deps: dict[str, list[str]] = {}

    def add(self, msgtype: str) -> None:
        """Register `msgtype` and everything it references; MessageDefinitionError if unknown."""
        pending = [msgtype]
        while pending:
            typ = pending.pop()
            if typ in self._sources:
                continue
            sources = definition_source(typ, self._share)
            try:
                types: Typesdict = {}
                for full, text in sources.items():
                    types.update(get_types_from_msg(text, full))
            except Exception as err:  # rosbags' parser raises its own error types
                raise MessageDefinitionError(f"{typ}: cannot parse its definition: {err}") from err
            self.store.register(types)
            for full, (_consts, fields) in types.items():
                self._sources[full] = sources[full]
                deps = [n for _f, desc in fields for n in _nested_names(desc)]
                self._deps[full] = deps
                pending.extend(d for d in deps if d not in self._sources)

    def schema(self, msgtype: str) -> tuple[str, str]:
        """(ros2msg schema text: the type then each dependency once, RIHS01 hash) of `msgtype`."""
        self.add(msgtype)
        order: list[str] = []
        stack = [msgtype]
        seen = {msgtype}
        while stack:
            typ = stack.pop(0)
            for dep in self._deps[typ]:
                if dep not in seen:
                    seen.add(dep)
                    order.append(dep)
                    stack.append(dep)
        parts = [self._sources[msgtype].rstrip("\n") + "\n"]
        for dep in order:
            parts.append("=" * 80 + f"\nMSG: {_header_name(dep)}\n" + self._sources[dep].rstrip("\n") + "\n")
        try:
            rihs01 = self.store.hash_rihs01(msgtype)
        except Exception as err:
            raise MessageDefinitionError(f"{msgtype}: cannot hash its definition: {err}") from err
        return "".join(parts), rihs01


def typestore_from_schemas(schemas: Iterable[tuple[str, str]]) -> Typestore:
    """A fresh typestore built only from (msgtype, ros2msg schema text) pairs, e.g. those in a bag."""
    store = get_typestore(Stores.EMPTY)
    for msgtype, text in schemas:
        sections = text.split("=" * 80 + "\n")
        types: Typesdict = dict(get_types_from_msg(sections[0], msgtype))
        for sec in sections[1:]:
            header, _, body = sec.partition("\n")
            if not header.startswith("MSG: "):
                raise MessageDefinitionError(f"{msgtype}: schema section without 'MSG:' header")
            types.update(get_types_from_msg(body, header[5:].strip()))
        store.register(types)
    return store
