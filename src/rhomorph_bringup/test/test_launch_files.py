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
            ("rhomorph_kinematics", "kinematics"): set(KinematicsNode.PARAMETERS),
            ("rhomorph_planner", "planner"): set(PARAMS)}


def _calls(tree: ast.AST, name: str) -> list[ast.Call]:
    return [n for n in ast.walk(tree) if isinstance(n, ast.Call)
            and getattr(n.func, "id", getattr(n.func, "attr", None)) == name]


def _kw(call: ast.Call, key: str) -> ast.expr | None:
    return next((k.value for k in call.keywords if k.arg == key), None)


def test_there_are_launch_files_and_they_are_installed() -> None:
    assert [f.name for f in FILES] == ["fake_fleet.launch.py", "fleet.launch.py"]
    share = INSTALL / "rhomorph_bringup" / "share" / "rhomorph_bringup" / "launch"
    for f in FILES:
        assert (share / f.name).read_text() == f.read_text()


@pytest.mark.parametrize("path", FILES, ids=[f.name for f in FILES])
def test_launch_file_nodes_arguments_and_parameters(path: Path) -> None:
    tree = ast.parse(path.read_text(), filename=str(path))
    assert any(isinstance(n, ast.FunctionDef) and n.name == "generate_launch_description"
               for n in tree.body)
    declared_args = {ast.literal_eval(c.args[0]) for c in _calls(tree, "DeclareLaunchArgument")}
    used_args = {ast.literal_eval(c.args[0]) for c in _calls(tree, "LaunchConfiguration")}
    assert used_args <= declared_args, used_args - declared_args
    params = _declared_params()
    nodes = _calls(tree, "Node")
    assert nodes
    for node in nodes:
        pkg, exe = (ast.literal_eval(_kw(node, k)) for k in ("package", "executable"))  # type: ignore[arg-type]
        assert (INSTALL / pkg / "lib" / pkg / exe).exists(), f"{pkg}/{exe} is not installed"
        for d in ast.walk(_kw(node, "parameters") or ast.List(elts=[])):
            if isinstance(d, ast.Dict):
                keys = {ast.literal_eval(k) for k in d.keys if k is not None}
                assert keys <= params[(pkg, exe)], (exe, keys - params[(pkg, exe)])
    # a default fleet file given as share/config/<name> exists there
    for c in _calls(tree, "DeclareLaunchArgument"):
        default = _kw(c, "default_value")
        if isinstance(default, ast.Call) and getattr(default.func, "attr", "") == "join":
            parts = [ast.literal_eval(a) for a in default.args[1:]]
            assert (INSTALL / "rhomorph_bringup" / "share" / "rhomorph_bringup" / Path(*parts)).exists()
