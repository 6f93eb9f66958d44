"""YAML files of connect/disconnect pairs (the client's goal format; no rclpy).

    pairs:                                  # executed first to last
      - connect: [2, 1, 3, 0]               # [module_a, edge_a, module_b, edge_b], physical edges
        disconnect: [1, 2, 3, 3]
    max_speed: 0.0                          # optional θ speed limit [rad/s], 0 = planner default

Only the shape is checked here; modules, edges and feasibility are the planner's verdict.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import yaml

from .errors import GoalFileError

RawConnection = tuple[int, int, int, int]


@dataclass(frozen=True)
class GoalFile:
    """The pairs (raw integer 4-tuples) and the optional speed limit [rad/s]."""

    pairs: tuple[tuple[RawConnection, RawConnection], ...]
    max_speed: float = 0.0


FIELDS = ("module_a", "edge_a", "module_b", "edge_b")
MODULE_MAX = 0xFFFE  # the message's uint16; 0xFFFF is the protocol's broadcast address


def check_connection(value: Any, where: str) -> RawConnection:
    """[module_a, edge_a, module_b, edge_b] range-checked before it becomes a message field
    (uint16 module ids, uint8 edges: a value out of range would wrap silently, 257 -> P1,
    65538 -> M2). GoalFileError names `where` and the field."""
    if not isinstance(value, (list, tuple)) or len(value) != 4:
        raise GoalFileError(f"{where}: {value!r} is not [module_a, edge_a, module_b, edge_b]")
    for k, (name, v) in enumerate(zip(FIELDS, value)):
        at = f"{where}[{k}] ({name})"
        if isinstance(v, bool) or not isinstance(v, int):
            raise GoalFileError(f"{at}: {v!r} is not an integer")
        if name.startswith("edge") and not 0 <= v <= 3:
            raise GoalFileError(f"{at}: {v} is not an edge 0..3")
        if name.startswith("module") and not 1 <= v <= MODULE_MAX:
            raise GoalFileError(f"{at}: {v} is not a module id 1..{MODULE_MAX}")
    return (int(value[0]), int(value[1]), int(value[2]), int(value[3]))


_connection = check_connection


def parse_goal(data: Any, source: str = "<goal>") -> GoalFile:
    """Parse the goal document; GoalFileError names the file and the item."""
    if not isinstance(data, dict) or not isinstance(data.get("pairs"), list):
        raise GoalFileError(f"{source}: needs a top-level 'pairs' list")
    pairs = []
    for n, item in enumerate(data["pairs"]):
        where = f"{source}: pairs[{n}]"
        if not isinstance(item, dict) or set(item) != {"connect", "disconnect"}:
            raise GoalFileError(f"{where}: needs exactly 'connect' and 'disconnect'")
        pairs.append((_connection(item["connect"], where + ".connect"),
                      _connection(item["disconnect"], where + ".disconnect")))
    speed = data.get("max_speed", 0.0)
    if isinstance(speed, bool) or not isinstance(speed, (int, float)) or not math.isfinite(
            float(speed)) or speed < 0:
        raise GoalFileError(f"{source}: max_speed {speed!r} is not a number >= 0 [rad/s]")
    return GoalFile(tuple(pairs), float(speed))


def load_goal(path: str | Path) -> GoalFile:
    """Load a goal YAML file."""
    p = Path(path)
    try:
        data = yaml.safe_load(p.read_text(encoding="utf-8"))
    except (OSError, yaml.YAMLError) as err:
        raise GoalFileError(f"{p}: cannot read: {err}") from err
    return parse_goal(data, str(p))
