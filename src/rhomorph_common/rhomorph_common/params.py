"""Parameter declaration from a table of ParamSpecs: description, type from the default, range."""
from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor
from rclpy.node import Node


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


def declare(node: Node, specs: tuple[ParamSpec, ...]) -> dict[str, Any]:
    """Declare `specs` on `node` (ranges enforced by rclpy) and return their current values."""
    values: dict[str, Any] = {}
    for spec in specs:
        param = node.declare_parameter(spec.name, spec.default, _descriptor(spec))
        values[spec.name] = param.value
    return values
