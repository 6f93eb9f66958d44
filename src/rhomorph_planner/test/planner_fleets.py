"""Fleets shared by the planner's unit tests (lattice descriptions at θ = 90°)."""
from __future__ import annotations

import importlib.util
import math
import sys
from pathlib import Path
from types import ModuleType

from rhomorph_kinematics import lattice
from rhomorph_kinematics.configuration import Configuration, Connection

from rhomorph_planner.algorithm import Pair
from rhomorph_planner.goalfile import load_goal
from rhomorph_planner.persistence import load_configuration

CONFIG_DIR = Path(__file__).resolve().parents[2] / "rhomorph_bringup" / "config"
ROOT = Path(__file__).resolve().parents[3]


def bench_module(name: str = "bench_shape_planner") -> ModuleType:
    """bench/<name>.py imported from the checkout: by default bench_shape_planner (its fleet
    grower, random walk, cases and plain BFS); "fuzz_shape_planner" for the exhaustive search."""
    spec = importlib.util.spec_from_file_location(name, ROOT / "bench" / f"{name}.py")
    assert spec is not None and spec.loader is not None
    mod = importlib.util.module_from_spec(spec)
    sys.modules.setdefault(name, mod)
    spec.loader.exec_module(mod)
    return mod


def three() -> Configuration:
    """Paper (a): M1 (0,0) o0, M2 (1,0) o1, M3 (0,1) o1, lattice connections, root M1."""
    return lattice.configuration_from_lattice({1: (0, 0), 2: (1, 0), 3: (0, 1)}, {2: 1, 3: 1},
                                              root=1)


PAIR_A = Pair(Connection(2, 1, 3, 0), Connection(1, 2, 3, 3))


def with_theta_deg(config: Configuration, **deg: float) -> Configuration:
    """Copy with θ [deg] per module (keys m1, m2, ...)."""
    return config.with_thetas({int(k[1:]): math.radians(v) for k, v in deg.items()})


def demo(name: str, pairs: str) -> tuple[Configuration, list[Pair]]:
    """A fleet file and its pairs from rhomorph_bringup/config."""
    config, _ = load_configuration(CONFIG_DIR / name)
    goal = load_goal(CONFIG_DIR / pairs)
    return config, [Pair(Connection(*c), Connection(*d)) for c, d in goal.pairs]
