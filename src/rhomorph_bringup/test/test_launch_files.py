"""The launch files for a full Jazzy install, checked without `launch` (not installable here).

Parsed as Python: every Node names an installed executable and only parameters that node
declares; every LaunchConfiguration is a declared argument; default paths exist in the share
directory. What a `ros2 launch` would do beyond that is not exercised on this machine.
"""
from __future__ import annotations

import ast
from pathlib import Path

import pytest

from ros_testing import INSTALL

LAUNCH_DIR = Path(__file__).resolve().parents[1] / "launch"
FILES = sorted(LAUNCH_DIR.glob("*.launch.py"))


def _declared_params() -> dict[tuple[str, str], set[str]]:
    from rhomorph_driver.fake.params import SIM_PARAMS
    from rhomorph_driver.params import LINK_PARAMS
    from rhomorph_kinematics.node import KinematicsNode
    from rhomorph_planner.planner_node import PARAMS

    return {("rhomorph_driver", "fake_hardware"): {p.name for p in SIM_PARAMS},
            ("rhomorph_driver", "fleet"): {p.name for p in LINK_PARAMS},
            ("rhomorph_kinematics", "kinematics"): {p.name for p in KinematicsNode.PARAMETERS},
            ("rhomorph_planner", "planner"): {p.name for p in PARAMS}}


def _calls(tree: ast.AST, name: str) -> list[ast.Call]:
    return [n for n in ast.walk(tree) if isinstance(n, ast.Call)
            and getattr(n.func, "id", getattr(n.func, "attr", None)) == name]


def _kw(call: ast.Call, key: str) -> ast.expr | None:
    return next((k.value for k in call.keywords if k.arg == key), None)


def _kw_source(call: ast.Call, key: str) -> str:
    """The source of keyword argument `key` of `call` (AssertionError if it has none)."""
    value = _kw(call, key)
    assert value is not None, f"{ast.unparse(call.func)}() has no {key}="
    return ast.unparse(value)


def test_there_are_launch_files_and_they_are_installed() -> None:
    assert [f.name for f in FILES] == ["fake_fleet.launch.py", "fleet.launch.py"]
    share = INSTALL / "rhomorph_bringup" / "share" / "rhomorph_bringup" / "launch"
    for f in FILES:
        assert (share / f.name).read_text() == f.read_text()


def _arguments(tree: ast.Module) -> list[tuple[str, ast.expr, ast.expr]]:
    """(name, default, description) of the ARGUMENTS table."""
    table = next(n.value for n in tree.body if isinstance(n, ast.Assign)
                 and any(getattr(t, "id", "") == "ARGUMENTS" for t in n.targets))
    assert isinstance(table, ast.Tuple)
    out = []
    for entry in table.elts:
        assert isinstance(entry, ast.Tuple) and len(entry.elts) == 3, ast.dump(entry)
        name, default, description = entry.elts
        out.append((ast.literal_eval(name), default, description))
    return out


def test_the_launch_file_declares_every_argument_with_a_description_and_starts_the_graph() -> None:
    path = LAUNCH_DIR / "fleet.launch.py"
    tree = ast.parse(path.read_text(), filename=str(path))
    assert any(isinstance(n, ast.FunctionDef) and n.name == "generate_launch_description" for n in tree.body)
    args = _arguments(tree)
    names = [a[0] for a in args]
    assert names[0] == "use_fake_hardware" and {"fleet_file", "state_file", "ports_file"} <= set(names)
    for name, default, description in args:
        text = ast.unparse(description)
        assert len(text) > 20, f"launch argument {name} has no real description: {text}"
    use_fake_default = next(d for n, d, _ in args if n == "use_fake_hardware")
    assert ast.literal_eval(use_fake_default) == "false"  # a real fleet unless asked
    assert _calls(tree, "DeclareLaunchArgument") and _calls(tree, "OpaqueFunction")
    # the nodes come from the graph description, not from a list of their own
    node = _calls(tree, "Node")
    assert len(node) == 1 and _kw_source(node[0], "package") == "n.package"
    assert "graph.nodes(fake)" in path.read_text() and "graph.parameters(" in path.read_text()
    # the fake default fleet file exists in the share directory
    share = INSTALL / "rhomorph_bringup" / "share" / "rhomorph_bringup"
    assert (share / "config" / "mu_seven.yaml").exists()


def test_fake_fleet_launch_is_the_launch_file_with_fake_hardware() -> None:
    path = LAUNCH_DIR / "fake_fleet.launch.py"
    tree = ast.parse(path.read_text(), filename=str(path))
    include = _calls(tree, "IncludeLaunchDescription")
    assert len(include) == 1 and not _calls(tree, "Node")
    assert "fleet.launch.py" in path.read_text()
    launch_args = _kw_source(include[0], "launch_arguments")
    assert "'use_fake_hardware': 'true'" in launch_args


@pytest.mark.parametrize("fake", [True, False], ids=["fake", "real"])
def test_graph_nodes_are_installed_and_get_only_parameters_they_declare(fake: bool) -> None:
    from rhomorph_bringup import graph

    params = _declared_params()
    nodes = graph.nodes(fake)
    assert [n.name for n in nodes] == (["fake_hardware"] if fake else []) + ["fleet", "kinematics", "planner"]
    for node in nodes:
        pkg, exe = node.package, node.executable
        assert (INSTALL / pkg / "lib" / pkg / exe).exists(), f"{pkg}/{exe} is not installed"
        keys = set(graph.parameters(node, "fleet.yaml", fake, "ports.json", "state.yaml"))
        assert keys <= params[(pkg, exe)], (exe, keys - params[(pkg, exe)])
    planner = graph.parameters(graph.PLANNER, "fleet.yaml", fake)
    assert planner["latch_source"] == ("ground_truth" if fake else "fk")
    assert ("ports_file" in graph.parameters(graph.FLEET, "f", fake, "p")) == fake
