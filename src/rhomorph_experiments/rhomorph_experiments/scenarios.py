"""The experiment runs as data (pure): fleet files and the step lists the runner executes.

Angles in degrees here (as in the paper); the runner converts to rad for the topics.
Edges are physical edges P0..P3. The docking fleet is the paper's three-module set-up: M1 on
the base, M2 east of it, M3 north of it, the θ-corners of all three at the common vertex, so
θ = 120° on all three closes the loop M2-M3 (3 x 120° = 360°).
"""
from __future__ import annotations

from dataclasses import dataclass, field

from rhomorph_kinematics.configuration import Connection

CHAIN_FLEET = {
    "fleet": {"name": "chain4", "root": 1, "root_edge": 0, "base_frame": "rhomorph_base"},
    "modules": [{"id": m, "cell": [0, m - 1], "orientation": 0, "theta_deg": 90} for m in (1, 2, 3, 4)],
    "connections": "lattice",
    "gateways": [{"name": "gw0", "port": "/dev/ttyUSB0", "baud": 1000000, "modules": [1, 2, 3, 4]}],
}

DOCKING_FLEET = {
    "fleet": {"name": "three_pivot", "root": 1, "root_edge": 0, "base_frame": "rhomorph_base"},
    "modules": [{"id": 1, "cell": [0, 0], "orientation": 0, "theta_deg": 90},
                {"id": 2, "cell": [1, 0], "orientation": 1, "theta_deg": 90},
                {"id": 3, "cell": [0, 1], "orientation": 1, "theta_deg": 90}],
    "connections": "lattice",
    "gateways": [{"name": "gw0", "port": "/dev/ttyUSB0", "baud": 1000000, "modules": [1, 2, 3]}],
}

# M3 on M1 (lattice) and M3 on M2 (after a pivot): the two connections a trial swaps.
ON_M1 = Connection(1, 2, 3, 3)
ON_M2 = Connection(2, 1, 3, 0)

# Chain swings (θ per module, deg), each held for the camera.
CHAIN_SWINGS: list[dict[int, float]] = [
    {1: 90, 2: 90, 3: 90, 4: 90}, {1: 100, 2: 110, 3: 95, 4: 120}, {1: 80, 2: 70, 3: 85, 4: 60},
    {1: 120, 2: 100, 3: 130, 4: 110}, {1: 60, 2: 75, 3: 80, 4: 95}, {1: 95, 2: 125, 3: 70, 4: 80},
    {1: 110, 2: 80, 3: 110, 4: 130}, {1: 70, 2: 95, 3: 120, 4: 70},
]

CABLE_MODULE = 4
CABLE_SWEEP_DEG = (50.0, 130.0)


@dataclass
class Step:
    """One runner action: θ targets [deg] (wait for them), magnets, a hold [s], or a latch wait."""

    kind: str                                   # "theta" | "magnet" | "hold" | "await_latch" | "await_release"
    thetas: dict[int, float] = field(default_factory=dict)
    magnets: dict[int, dict[int, str]] = field(default_factory=dict)   # module -> {edge: "hold"|"release"}
    seconds: float = 0.0
    connection: Connection | None = None
    speed_deg_s: float = 0.0
    label: str = ""


def chain_steps(swings: list[dict[int, float]], hold_s: float, cable_sweeps: int = 2) -> list[Step]:
    """Swing the chain through `swings` (hold each), then sweep the end module for the cable figure."""
    steps: list[Step] = []
    for k, sw in enumerate(swings):
        steps += [Step("theta", thetas=dict(sw), label=f"swing {k}"), Step("hold", seconds=hold_s)]
    lo, hi = CABLE_SWEEP_DEG
    steps.append(Step("theta", thetas={m: 90.0 for m in (1, 2, 3, 4)}, label="cable: chain straight"))
    for k in range(cable_sweeps):
        steps += [Step("theta", thetas={CABLE_MODULE: lo}, speed_deg_s=30, label=f"cable sweep {k} down"),
                  Step("theta", thetas={CABLE_MODULE: hi}, speed_deg_s=30, label=f"cable sweep {k} up")]
    steps.append(Step("theta", thetas={CABLE_MODULE: 90.0}, speed_deg_s=30, label="cable: back to 90"))
    return steps


def docking_steps(trials: int, hold_s: float, approach_deg: float = 119.0, loop_deg: float = 120.0) -> list[Step]:
    """`trials` morphpivotings of M3 between M1 and M2, each observed at the approach angle.

    Per trial: release the magnets of the two approaching edges (so nothing latches early),
    morph M1, M2, M3 to (approach, loop, approach) and hold for the camera, close the loop at
    (loop, loop, loop), hold the approaching magnets so they latch, release both magnets of the
    old connection, morph back to 90° and re-arm them. (A single-sided release is allowed at
    120° but the fake hardware re-latches the still-coinciding edges at once, since the other
    magnet holds; releasing both sides is what keeps the connection open while M3 pivots.)
    """
    steps: list[Step] = []
    on, new = ON_M1, ON_M2
    for k in range(trials):
        steps.append(Step("magnet", magnets={new.module_a: {new.edge_a: "release"},
                                             new.module_b: {new.edge_b: "release"}},
                          label=f"trial {k + 1}: approach edges released"))
        steps.append(Step("theta", thetas={1: approach_deg, 2: loop_deg, 3: approach_deg},
                          label=f"trial {k + 1}: final approach"))
        steps.append(Step("hold", seconds=hold_s, label=f"trial {k + 1}: docking observation"))
        steps.append(Step("theta", thetas={1: loop_deg, 2: loop_deg, 3: loop_deg}, label=f"trial {k + 1}: loop"))
        steps.append(Step("magnet", magnets={new.module_a: {new.edge_a: "hold"}, new.module_b: {new.edge_b: "hold"}},
                          label=f"trial {k + 1}: connect"))
        steps.append(Step("await_latch", connection=new, seconds=10.0))
        steps.append(Step("magnet", magnets={on.module_a: {on.edge_a: "release"}, on.module_b: {on.edge_b: "release"}},
                          label=f"trial {k + 1}: disconnect"))
        steps.append(Step("await_release", connection=on, seconds=10.0))
        steps.append(Step("theta", thetas={1: 90.0, 2: 90.0, 3: 90.0}, label=f"trial {k + 1}: back to lattice"))
        steps.append(Step("magnet", magnets={on.module_a: {on.edge_a: "hold"}, on.module_b: {on.edge_b: "hold"}},
                          label=f"trial {k + 1}: magnets re-armed"))
        steps.append(Step("hold", seconds=0.5))
        on, new = new, on
    return steps
