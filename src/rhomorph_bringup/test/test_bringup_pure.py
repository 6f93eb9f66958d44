"""Pure parts of rhomorph_bringup: parameter arguments, figures of configuration sequences."""
from __future__ import annotations

from pathlib import Path

from rhomorph_bringup.figures import Panel, draw_sequence, write_docs_figures
from rhomorph_bringup.supervisor import ros_args


def test_ros_args_formats_parameters_for_the_command_line() -> None:
    assert ros_args({"fleet_file": Path("/f.yaml"), "max_speed": 0.5, "dry": True,
                     "dropout_modules": [2, 3]}) == [
        "--ros-args", "-p", "fleet_file:=/f.yaml", "-p", "max_speed:=0.5", "-p", "dry:=true",
        "-p", "dropout_modules:=[2, 3]"]


def test_docs_figures_are_written_as_png(tmp_path: Path) -> None:
    paths = write_docs_figures(tmp_path)
    assert sorted(p.name for p in paths) == ["mu_and_f_shapes.png", "mu_to_f_sequence.png",
                                             "three_module_sequence.png"]
    for p in paths:
        assert p.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and p.stat().st_size > 10_000


def test_a_single_panel_figure(tmp_path: Path) -> None:
    from rhomorph_kinematics import lattice

    config = lattice.configuration_from_lattice({1: (0, 0), 2: (1, 0)}, root=1)
    out = draw_sequence([Panel("two", config)], tmp_path / "sub" / "two.png")
    assert out.exists() and out.read_bytes()[:4] == b"\x89PNG"
