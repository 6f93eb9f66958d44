"""Figures of configuration sequences (matplotlib, Agg; no rclpy). Lengths in mm, base frame.

Each panel draws every module's rhombus from forward kinematics, its id, the physical
edge labels P0..P3 (E0, the edge towards the parent, drawn thick), latched connections
as dots at the edge midpoints and, optionally, one connection to highlight (the step's
new connection in red, the released one dashed).
"""
from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
from matplotlib.axes import Axes  # noqa: E402
import numpy as np  # noqa: E402

from rhomorph_kinematics.configuration import Configuration, Connection  # noqa: E402
from rhomorph_kinematics.tree import KinematicTree  # noqa: E402

if TYPE_CHECKING:
    from rhomorph_planner.algorithm import Plan


@dataclass(frozen=True)
class Panel:
    """One configuration to draw, with a title and the connections to highlight."""

    title: str
    config: Configuration
    parents: Mapping[int, Connection | None] | None = None
    new: Connection | None = None
    released: Connection | None = None


def _tree(config: Configuration, parents: Mapping[int, Connection | None] | None) -> KinematicTree:
    prefer = {m: c for m, c in (parents or {}).items()
              if c is not None and c in config.connections and m != config.root}
    try:
        return KinematicTree.build(config, prefer)
    except Exception:  # noqa: BLE001 - a stale preference: fall back to plain BFS
        return KinematicTree.build(config)


def draw_panel(ax: Axes, panel: Panel) -> None:
    """Draw one configuration on `ax`."""
    tree = _tree(panel.config, panel.parents)
    poses = tree.forward(panel.config.thetas())
    colours = [f"C{k}" for k in range(10)]  # matplotlib's default cycle (tab10)
    for n, m in enumerate(tree.order):
        v = poses.vertices[m]
        col = colours[(m - 1) % len(colours)]
        ax.fill(v[:, 0], v[:, 1], color=col, alpha=0.35, lw=0)
        ax.plot(np.r_[v[:, 0], v[0, 0]], np.r_[v[:, 1], v[0, 1]], color="k", lw=0.8)
        e0 = tree.e0_edge[m]
        c = v.mean(axis=0)
        for k in range(4):
            s, e = v[k], v[(k + 1) % 4]
            phys = (k + e0) % 4
            if k == 0:
                ax.plot([s[0], e[0]], [s[1], e[1]], color="k", lw=2.6)
            mid = (s + e) / 2.0
            lab = mid + 0.22 * (c - mid)
            ax.text(lab[0], lab[1], f"P{phys}", fontsize=5, ha="center", va="center", color="0.25")
        ax.text(c[0], c[1], f"M{m}" + (" (root)" if m == panel.config.root else ""), fontsize=7,
                ha="center", va="center", weight="bold")
    for conn in sorted(panel.config.connections):
        mid, _ = poses.edge_midpoint_direction(conn.module_a, conn.edge_a)
        is_new = panel.new is not None and conn == panel.new
        ax.plot(mid[0], mid[1], "o", ms=5 if is_new else 3, color="red" if is_new else "k")
    if panel.released is not None and panel.released not in panel.config.connections:
        try:
            s, e = poses.edge_segment(panel.released.module_a, panel.released.edge_a)
            ax.plot([s[0], e[0]], [s[1], e[1]], ls="--", color="tab:blue", lw=1.5)
        except Exception:  # noqa: BLE001 - purely decorative
            pass
    ax.set_title(panel.title, fontsize=8)
    ax.set_aspect("equal")
    ax.axis("off")


def draw_sequence(panels: Sequence[Panel], path: str | Path, title: str = "",
                  columns: int = 3) -> Path:
    """Write a PNG with one panel per configuration (row-major) and return its path."""
    n = len(panels)
    cols = min(columns, n)
    rows = (n + cols - 1) // cols
    fig, axes = plt.subplots(rows, cols, figsize=(3.6 * cols, 3.2 * rows), squeeze=False)
    for ax, panel in zip(axes.flat, panels):
        draw_panel(ax, panel)
    for ax in list(axes.flat)[n:]:
        ax.axis("off")
    if title:
        fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    out = Path(path)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=150)
    plt.close(fig)
    return out


def plan_panels(plan: Plan, label: str = "") -> list[Panel]:
    """Panels of a Plan: the start, then per step the connected (morphed) and the final state."""
    panels = [Panel(f"{label}start".strip(), plan.initial, plan.initial_parents)]
    for step in plan.steps:
        i = step.index + 1
        panels.append(Panel(f"step {i}: morph + connect {step.pair.connect}", step.connected,
                            None, new=step.pair.connect))
        panels.append(Panel(f"step {i}: release {step.pair.disconnect}, morph back",
                            step.after, step.parents, released=step.pair.disconnect))
    return panels


def write_docs_figures(out_dir: str | Path) -> list[Path]:
    """Regenerate the pictures of docs/demos.md from the bringup configs (dry run on the model)."""
    from rhomorph_kinematics.configuration import Connection as Conn

    from rhomorph_planner.algorithm import Pair, Planner
    from rhomorph_planner.goalfile import load_goal
    from rhomorph_planner.persistence import load_configuration

    cfg = Path(__file__).resolve().parent.parent / "config"
    if not cfg.exists():
        from ament_index_python.packages import get_package_share_directory

        cfg = Path(get_package_share_directory("rhomorph_bringup")) / "config"
    out = Path(out_dir)
    written = []
    for fleet, pairs, stem, title in (
            ("mu_seven.yaml", "mu_to_f_pairs.yaml", "mu_to_f", "μ → F (7 modules)"),
            ("three_module.yaml", "three_module_pairs.yaml", "three_module",
             "3-module morphpivoting")):
        config, parents = load_configuration(cfg / fleet)
        goal = load_goal(cfg / pairs)
        plan = Planner().plan(config, [Pair(Conn(*c), Conn(*d)) for c, d in goal.pairs], parents)
        written.append(draw_sequence(plan_panels(plan), out / f"{stem}_sequence.png", title))
        if stem == "mu_to_f":
            written.append(draw_sequence(
                [Panel("horizontally placed μ (start)", plan.initial, plan.initial_parents),
                 Panel("horizontally placed F (goal)", plan.final, plan.final_parents)],
                out / "mu_and_f_shapes.png", "the two shapes on the lattice", columns=2))
    return written


if __name__ == "__main__":
    import sys

    for p in write_docs_figures(sys.argv[1] if len(sys.argv) > 1 else "docs/img"):
        print(p)
