"""Figures (matplotlib, Agg), CSV tables and the Markdown report of the analyses."""
from __future__ import annotations

import csv
import math
from collections.abc import Sequence
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
from matplotlib.axes import Axes  # noqa: E402
from matplotlib.typing import ColorType  # noqa: E402
import numpy as np  # noqa: E402
from rhomorph_kinematics.tree import KinematicTree  # noqa: E402

from .accuracy import AccuracyResult  # noqa: E402
from .cable import CableResult  # noqa: E402
from .docking import DockingTrial  # noqa: E402
from .frames import Frame  # noqa: E402

PAPER_RMSE_MM = (4.77, 14.96)


def _write_csv(path: Path, header: list[str], rows: Sequence[Sequence[object]]) -> Path:
    with path.open("w", newline="", encoding="utf-8") as f:
        w = csv.writer(f)
        w.writerow(header)
        w.writerows(rows)
    return path


def _outline(ax: Axes, v: np.ndarray, facecolor: ColorType, edgecolor: ColorType, alpha: float,
             linewidth: float) -> None:
    """A module's outline (vertices `v`, mm) filled."""
    ax.fill(v[:, 0], v[:, 1], facecolor=facecolor, edgecolor=edgecolor, alpha=alpha, linewidth=linewidth)


def accuracy_outputs(res: AccuracyResult, out: Path) -> list[Path]:
    """accuracy.csv (per configuration), accuracy_samples.csv, accuracy.png."""
    ids = sorted(res.config.modules)
    rows = [[r.index, *[f"{r.thetas_deg[m]:.2f}" for m in ids], r.samples, f"{r.fk_xy[0]:.2f}", f"{r.fk_xy[1]:.2f}",
             f"{r.measured_xy[0]:.2f}", f"{r.measured_xy[1]:.2f}", f"{r.mean_dx:.2f}", f"{r.mean_dy:.2f}",
             f"{r.rmse_x:.2f}", f"{r.rmse_y:.2f}", r.sigma_source] for r in res.rows]
    p1 = _write_csv(out / "accuracy.csv", ["config", *[f"theta_{m}_deg" for m in ids], "samples", "fk_x_mm",
                                            "fk_y_mm", "measured_x_mm", "measured_y_mm", "mean_dx_mm",
                                            "mean_dy_mm", "rmse_x_mm", "rmse_y_mm", "sigma_source"], rows)
    p2 = _write_csv(out / "accuracy_samples.csv", ["dx_mm", "dy_mm"],
                    [[f"{e[0]:.3f}", f"{e[1]:.3f}"] for e in res.errors])
    fig, (ax1, ax2) = plt.subplots(1, 2, figsize=(12, 5.5))
    tree = KinematicTree.build(res.config)
    cmap = plt.get_cmap("viridis")
    for k, th in enumerate(res.holds_thetas):
        poses = tree.forward(th)
        col = cmap(k / max(1, len(res.holds_thetas) - 1))
        for m in tree.order:
            _outline(ax1, poses.vertices[m], facecolor=col, alpha=0.12, edgecolor=col, linewidth=0.8)
    ax1.plot([r.fk_xy[0] for r in res.rows], [r.fk_xy[1] for r in res.rows], "o", mfc="none", color="C0",
             label="FK from encoders")
    ax1.plot([r.measured_xy[0] for r in res.rows], [r.measured_xy[1] for r in res.rows], "x", color="C3",
             label="camera")
    ax1.set_aspect("equal")
    ax1.set_xlabel("x [mm]")
    ax1.set_ylabel("y [mm]")
    ax1.set_title(f"chain swings: V2 (E1∩E2) of module {res.end_module}")
    ax1.legend(loc="best", fontsize=8)
    idx = [r.index for r in res.rows]
    ax2.bar(np.array(idx) - 0.2, [r.mean_dx for r in res.rows], 0.4, label="mean Δx")
    ax2.bar(np.array(idx) + 0.2, [r.mean_dy for r in res.rows], 0.4, label="mean Δy")
    ax2.axhline(0, color="k", linewidth=0.5)
    ax2.set_xlabel("configuration")
    ax2.set_ylabel("FK − camera [mm]")
    ax2.set_title(f"RMSE x {res.rmse_x:.2f} mm, y {res.rmse_y:.2f} mm "
                  f"(paper {PAPER_RMSE_MM[0]}, {PAPER_RMSE_MM[1]})")
    ax2.legend(fontsize=8)
    fig.tight_layout()
    p3 = out / "accuracy.png"
    fig.savefig(p3, dpi=110)
    plt.close(fig)
    return [p1, p2, p3]


def docking_outputs(trials: list[DockingTrial], out: Path) -> list[Path]:
    """docking.csv and docking.png (connector offset per trial)."""
    keys = ["connector_mm", "tangential_mm", "normal_mm", "angle_deg"]
    rows = [[t.trial, f"{t.t_s:.2f}", str(t.pair), t.samples, *[f"{t.measured[k]:.2f}" for k in keys],
             *[f"{t.predicted[k]:.2f}" for k in keys]] for t in trials]
    p1 = _write_csv(out / "docking.csv", ["trial", "t_s", "pair", "samples", *[f"measured_{k}" for k in keys],
                                          *[f"fk_{k}" for k in keys]], rows)
    fig, (ax1, ax2) = plt.subplots(1, 2, figsize=(11, 4.5))
    n = np.array([t.trial for t in trials])
    ax1.bar(n - 0.2, [t.measured["connector_mm"] for t in trials], 0.4, label="camera")
    ax1.bar(n + 0.2, [t.predicted["connector_mm"] for t in trials], 0.4, label="FK from encoders")
    ax1.set_xlabel("trial")
    ax1.set_ylabel("magnet–plate offset [mm]")
    ax1.set_title("connector offset at the final approach")
    ax1.legend(fontsize=8)
    ax2.plot(n, [t.measured["tangential_mm"] for t in trials], "o-", label="slip along edge [mm]")
    ax2.plot(n, [t.measured["normal_mm"] for t in trials], "s-", label="gap across edge [mm]")
    ax2.plot(n, [t.measured["angle_deg"] for t in trials], "^-", label="angle [deg]")
    ax2.axhline(0, color="k", linewidth=0.5)
    ax2.set_xlabel("trial")
    ax2.set_title("components (camera)")
    ax2.legend(fontsize=8)
    fig.tight_layout()
    p2 = out / "docking.png"
    fig.savefig(p2, dpi=110)
    plt.close(fig)
    return [p1, p2]


def cable_outputs(res: CableResult, out: Path) -> list[Path]:
    """cable.csv and cable.png (strokes forward/reverse and cable length against θ)."""
    rows = [[f"{c:.1f}", "" if math.isnan(f) else f"{f:.0f}", "" if math.isnan(r) else f"{r:.0f}", f"{L:.2f}"]
            for c, f, r, L in zip(res.theta_deg, res.forward, res.reverse, res.cable_mm)]
    p1 = _write_csv(out / "cable.csv", ["theta_deg", "forward_counts", "reverse_counts", "cable_length_mm"], rows)
    fig, ax = plt.subplots(figsize=(7, 4.5))
    ax.plot(res.theta_deg, res.forward, "-", color="C0", label="servo stroke, forward (θ increasing)")
    ax.plot(res.theta_deg, res.reverse, "-", color="C1", label="servo stroke, reverse (θ decreasing)")
    ax.set_xlabel("θ [deg]")
    ax.set_ylabel("servo position [counts]")
    ax2 = ax.twinx()
    ax2.plot(res.theta_deg, res.cable_mm, "--", color="C2", label="total cable length L(θ)")
    ax2.set_ylabel("cable length [mm]")
    h1, l1 = ax.get_legend_handles_labels()
    h2, l2 = ax2.get_legend_handles_labels()
    ax.legend(h1 + h2, l1 + l2, fontsize=8, loc="upper center")
    ax.set_title(f"module {res.module}: forward/reverse offset {res.offset_counts:.0f} counts "
                 f"({res.offset_servo_deg:.0f}° of servo)")
    fig.tight_layout()
    p2 = out / "cable.png"
    fig.savefig(p2, dpi=110)
    plt.close(fig)
    return [p1, p2]


def frames_outputs(frames: list[Frame], out: Path) -> list[Path]:
    """frames.csv and frames.png (one panel per topology, tree edge labels)."""
    rows = [[f.index, f"{f.t_s:.2f}", f.config.root, " ".join(str(c) for c in sorted(f.config.connections))]
            for f in frames]
    p1 = _write_csv(out / "frames.csv", ["frame", "t_s", "root", "connections"], rows)
    n = len(frames)
    cols = min(4, n)
    nrows = math.ceil(n / cols)
    fig, axes = plt.subplots(nrows, cols, figsize=(3.6 * cols, 3.6 * nrows), squeeze=False)
    allv = np.concatenate([v for f in frames for v in f.outlines.values()])
    lo, hi = allv.min(axis=0) - 40, allv.max(axis=0) + 40
    for ax, f in zip(axes.flat, frames):
        for m, v in f.outlines.items():
            _outline(ax, v, facecolor="C0" if m != f.config.root else "C1", alpha=0.35, edgecolor="k",
                     linewidth=0.8)
            c = v.mean(axis=0)
            ax.text(c[0], c[1], f"M{m}", ha="center", va="center", fontsize=8, weight="bold")
            for k in range(4):
                mid = (v[k] + v[(k + 1) % 4]) / 2
                p = mid + 0.18 * (c - mid)
                ax.text(p[0], p[1], f"E{k}", ha="center", va="center", fontsize=6, color="darkred")
        ax.set_xlim(lo[0], hi[0])
        ax.set_ylim(lo[1], hi[1])
        ax.set_aspect("equal")
        ax.set_title(f"frame {f.index} (t = {f.t_s:.1f} s)", fontsize=9)
        ax.tick_params(labelsize=6)
    for ax in list(axes.flat)[n:]:
        ax.axis("off")
    fig.tight_layout()
    p2 = out / "frames.png"
    fig.savefig(p2, dpi=110)
    plt.close(fig)
    return [p1, p2]


def report(out: Path, bag: Path, sections: dict[str, str]) -> Path:
    """report.md: one section per analysis (or why it was skipped)."""
    text = [f"# RhoMorph experiments from `{bag}`", ""]
    for title, body in sections.items():
        text += [f"## {title}", "", body.rstrip(), ""]
    path = out / "report.md"
    path.write_text("\n".join(text), encoding="utf-8")
    return path
