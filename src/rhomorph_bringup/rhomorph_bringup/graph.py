"""The fleet graph, written once: which nodes, in which order, with which parameters (no rclpy).

The launch file (`fleet.launch.py`, argument use_fake_hardware), the `bringup` supervisor,
the demo and the tests all start the graph from this description. Fake or real hardware
is decided here and nowhere else: with fake hardware, `fake_hardware` starts first and
writes the ports file the drivers read (one per launch, never a shared path), both given the
launch's session token, which the drivers check in every gateway's HELLO before they command
anything (issue 14.2); and the planner confirms latches from FK of the
measured θ and the simulator's ground-truth latches; on a real fleet (the default) the
drivers open the fleet file's ports and the planner confirms latches from FK only, the
one source a real fleet has.
"""
from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any


@dataclass(frozen=True)
class GraphNode:
    """One process of the graph; `name` is its node's name under /rhomorph and its log's name."""

    name: str
    package: str
    executable: str
    fake_only: bool = False


FAKE_HARDWARE = GraphNode("fake_hardware", "rhomorph_driver", "fake_hardware", fake_only=True)
FLEET = GraphNode("fleet", "rhomorph_driver", "fleet")
KINEMATICS = GraphNode("kinematics", "rhomorph_kinematics", "kinematics")
PLANNER = GraphNode("planner", "rhomorph_planner", "planner")

NODES: tuple[GraphNode, ...] = (FAKE_HARDWARE, FLEET, KINEMATICS, PLANNER)
"""Start order: the hardware (fake or the drivers' ports), the drivers, then their consumers."""


def nodes(use_fake_hardware: bool, kinematics: bool = True, planner: bool = True) -> list[GraphNode]:
    """The graph's nodes in start order."""
    skip = set() if kinematics else {KINEMATICS}
    if not planner:
        skip.add(PLANNER)
    return [n for n in NODES if n not in skip and (use_fake_hardware or not n.fake_only)]


def latch_source(use_fake_hardware: bool) -> str:
    """The planner's latch confirmation: FK of measured θ, plus the simulator's latches if fake."""
    return "ground_truth" if use_fake_hardware else "fk"


def parameters(node: GraphNode, fleet_file: Any, use_fake_hardware: bool, ports_file: Any = "",
               state_file: Any = "", overrides: Mapping[str, Any] | None = None,
               session: int = 0) -> dict[str, Any]:
    """The parameters of `node` (values may be launch substitutions); `overrides` last.
    `session`: the fake hardware's HELLO token the drivers expect (rhomorph_driver.peer)."""
    params: dict[str, Any] = {"fleet_file": fleet_file}
    if node in (FAKE_HARDWARE, FLEET) and use_fake_hardware:
        params["ports_file"] = ports_file
        params["session"] = session
    if node is PLANNER:
        if state_file:
            params["state_file"] = state_file
        params["latch_source"] = latch_source(use_fake_hardware)
    params.update(overrides or {})
    return params
