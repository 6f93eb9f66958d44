"""Parameter declaration from a table of ParamSpecs: description, type from the default, range,
read-only unless dynamic; integers accepted for float parameters (the one helper every node uses)."""
from __future__ import annotations

import weakref
from dataclasses import dataclass
from collections.abc import Iterable
from typing import Any

from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor
from rclpy.node import Node
from rclpy.parameter import Parameter


@dataclass(frozen=True)
class ParamSpec:
    """A parameter: name, default (its type is the parameter's type), description, optional [lo, hi] range."""

    name: str
    default: Any
    description: str
    lo: float | None = None
    hi: float | None = None
    dynamic: bool = False


def _descriptor(spec: ParamSpec) -> ParameterDescriptor:
    d = ParameterDescriptor(description=spec.description, read_only=not spec.dynamic)
    if spec.lo is not None and spec.hi is not None:
        if isinstance(spec.default, bool) or not isinstance(spec.default, (int, float)):
            pass
        elif isinstance(spec.default, int):
            d.integer_range = [IntegerRange(from_value=int(spec.lo), to_value=int(spec.hi), step=1)]
        else:
            d.floating_point_range = [FloatingPointRange(from_value=float(spec.lo), to_value=float(spec.hi),
                                                         step=0.0)]
    return d


def _integers_as_floats(node: Node, params: list[Parameter]) -> list[Parameter]:
    """Pre-set callback: an integer for a declared double parameter becomes that double
    (`ros2 param set /n speed 0`, YAML `speed: 13500`); anything else passes unchanged."""
    out = []
    for p in params:
        if p.type_ == Parameter.Type.INTEGER and node.has_parameter(p.name) \
                and node.get_parameter(p.name).type_ == Parameter.Type.DOUBLE:
            p = Parameter(p.name, Parameter.Type.DOUBLE, float(p.value))
        out.append(p)
    return out


_INT_AS_FLOAT: weakref.WeakSet[Node] = weakref.WeakSet()  # the nodes that have the callback


def accept_integers_for_floats(node: Node) -> None:
    """From now on, `ros2 param set` of an integer on a double parameter of `node` sets the double
    (rclpy refuses a type change otherwise); idempotent."""
    if node in _INT_AS_FLOAT:
        return
    node.add_pre_set_parameters_callback(lambda params: _integers_as_floats(node, params))
    _INT_AS_FLOAT.add(node)


def declare(node: Node, specs: Iterable[ParamSpec]) -> dict[str, Any]:
    """Declare `specs` on `node` (ranges enforced by rclpy) and return their current values.

    An integer given for a float parameter (a launch file's `servo_speed_counts_s: 13500`,
    `-p loss_rate:=0`, `ros2 param set ... 0`) is taken as that float, at declaration and later.
    """
    accept_integers_for_floats(node)
    overrides: dict[str, Parameter] = getattr(node, "_parameter_overrides", {})
    values: dict[str, Any] = {}
    for spec in specs:
        given = overrides.get(spec.name)
        if isinstance(spec.default, float) and given is not None and given.type_ == Parameter.Type.INTEGER:
            param = node.declare_parameter(spec.name, float(given.value), _descriptor(spec), ignore_override=True)
        else:
            param = node.declare_parameter(spec.name, spec.default, _descriptor(spec))
        values[spec.name] = param.value
    return values
