"""`plan` (offline target-shape planning): its pairs file replays through the dry run to the
target, its figure is written, and bad input / unreachable targets get their exit status."""
from __future__ import annotations

import subprocess
import sys
from pathlib import Path

from rhomorph_kinematics.configuration import Connection

from rhomorph_bringup.plan_cli import main
from rhomorph_planner.algorithm import Pair, Planner
from rhomorph_planner.goalfile import load_goal
from rhomorph_planner.persistence import load_configuration
from rhomorph_planner.target import load_target

CONFIG = Path(__file__).resolve().parents[1] / "config"


def test_plan_writes_a_pairs_file_reconfigure_accepts_and_a_figure(tmp_path: Path, capsys) -> None:
    out, fig = tmp_path / "pairs.yaml", tmp_path / "plan.png"
    rc = main(["--fleet", str(CONFIG / "mu_seven.yaml"), "--target",
               str(CONFIG / "mu_to_f_target.yaml"), "-o", str(out), "--figure", str(fig)])
    text = capsys.readouterr().out
    assert rc == 0
    assert "1 steps, proven shortest" in text and "states searched" in text
    assert "connect M5.P1–M7.P2, disconnect M5.P0–M6.P2" in text
    goal = load_goal(out)   # the client's own parser
    config, parents = load_configuration(CONFIG / "mu_seven.yaml")
    plan = Planner().plan(config, [Pair(Connection(*c), Connection(*d)) for c, d in goal.pairs],
                          parents)
    cells = {s.cell for s in plan.final.modules.values()}
    assert cells == set(load_target(CONFIG / "mu_to_f_target.yaml").cells)
    assert fig.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and fig.stat().st_size > 10_000


def test_plan_exit_status_for_bad_and_unreachable_targets(tmp_path: Path, capsys) -> None:
    bad = tmp_path / "bad.yaml"
    bad.write_text("cells: [[0, 0], [0, 0], [1, 0]]\n", encoding="utf-8")
    three = str(CONFIG / "three_module.yaml")
    assert main(["--fleet", three, "--target", str(bad)]) == 2
    assert "listed more than once" in capsys.readouterr().err
    line = tmp_path / "line.yaml"
    line.write_text("rows: '###'\n", encoding="utf-8")
    out = tmp_path / "never.yaml"
    assert main(["--fleet", three, "--target", str(line), "-o", str(out)]) == 3
    err = capsys.readouterr().err
    assert "no sequence exists: all 3 reachable configurations" in err and "NO_SEQUENCE" in err
    assert not out.exists()


def test_plan_runs_as_a_command_without_ros(tmp_path: Path) -> None:
    """The module runs on a plain interpreter (no rclpy import on this path)."""
    code = ("import sys, rhomorph_bringup.plan_cli as p; rc = p.main(sys.argv[1:]); "
            "assert 'rclpy' not in sys.modules, 'plan imported rclpy'; sys.exit(rc)")
    res = subprocess.run([sys.executable, "-c", code, "--fleet", str(CONFIG / "three_module.yaml"),
                          "--target", str(CONFIG / "three_module_target.yaml")],
                         capture_output=True, text=True, timeout=120)
    assert res.returncode == 0, res.stderr
    assert "1 steps, proven shortest" in res.stdout
