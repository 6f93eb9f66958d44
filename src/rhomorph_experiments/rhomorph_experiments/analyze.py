"""`analyze`: the paper's experiments from a bag, as PNG figures, CSV tables and report.md.

    analyze BAG [-o OUT] [--only accuracy,docking,cable,frames] [--end-module N]
            [--approach 1:119,3:119] [--cable-module N] [--require]

Each analysis runs when the bag has its data; otherwise report.md says why it was skipped
(with --require a skipped analysis is an error, exit 1).
"""
from __future__ import annotations

import argparse
import sys
from collections.abc import Callable, Sequence
from pathlib import Path

from .errors import AnalysisError, ExperimentsError

ANALYSES = ("accuracy", "docking", "cable", "frames")


def _approach(text: str) -> dict[int, float]:
    try:
        out = {int(k): float(v) for k, v in (item.split(":") for item in text.split(",") if item)}
    except ValueError as err:
        raise argparse.ArgumentTypeError(f"expected id:deg[,id:deg...], got {text!r}") from err
    if not out or any(not 45.0 <= v <= 135.0 for v in out.values()):
        raise argparse.ArgumentTypeError(f"approach angles must lie in [45, 135] deg, got {text!r}")
    return out


def build_parser() -> argparse.ArgumentParser:
    """Options of `analyze` (defaults: the paper's set-up)."""
    p = argparse.ArgumentParser(prog="analyze", description=__doc__.split("\n")[0],
                                formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    p.add_argument("bag", type=Path, help="bag directory (metadata.yaml + .mcap files)")
    p.add_argument("-o", "--output", type=Path, default=None, help="output directory (default BAG/analysis)")
    p.add_argument("--only", default=",".join(ANALYSES), help="comma-separated subset of " + ", ".join(ANALYSES))
    p.add_argument("--end-module", type=int, default=None, help="chain end module (default: farthest from root)")
    p.add_argument("--approach", type=_approach, default={1: 119.0, 3: 119.0},
                   help="final-approach θ per module for the docking trials, id:deg pairs")
    p.add_argument("--cable-module", type=int, default=None,
                   help="module whose telemetry gives the cable figure (default: widest θ range)")
    p.add_argument("--require", action="store_true", help="fail (exit 1) if a selected analysis is skipped")
    return p


def run(args: argparse.Namespace) -> tuple[dict[str, str], list[Path], list[str]]:
    """Run the selected analyses; returns (report sections, files written, skipped names)."""
    from .analysis import outputs
    from .analysis.accuracy import chain_accuracy
    from .analysis.bagdata import load_bag
    from .analysis.cable import cable_strokes
    from .analysis.docking import docking_trials
    from .analysis.frames import reconfiguration_frames

    only = [x.strip() for x in args.only.split(",") if x.strip()]
    bad = [x for x in only if x not in ANALYSES]
    if bad:
        raise AnalysisError(f"unknown analyses {bad}; choose from {', '.join(ANALYSES)}")
    out = args.output or args.bag / "analysis"
    out.mkdir(parents=True, exist_ok=True)
    data = load_bag(args.bag)
    topology = data.configurations or data.latches
    sections: dict[str, str] = {}
    files: list[Path] = []
    skipped: list[str] = []
    sections["Bag"] = "\n".join(f"- `{t}`: {n} messages" for t, n in sorted(data.topics.items()))

    def attempt(name: str, title: str, fn: Callable[[], tuple[str, list[Path]]]) -> None:
        if name not in only:
            return
        try:
            body, paths = fn()
            sections[title] = body
            files.extend(paths)
        except AnalysisError as err:
            sections[title] = f"Skipped: {err}"
            skipped.append(name)

    def accuracy() -> tuple[str, list[Path]]:
        if not topology:
            raise AnalysisError("no configuration or ground-truth latches message (topology) in the bag")
        res = chain_accuracy(topology[0].config, data.telemetry, data.ground_truth, data.latches,
                             args.end_module)
        lines = [f"End module {res.end_module}, vertex V2 (E1∩E2), {len(res.rows)} configurations, "
                 f"{len(res.errors)} camera samples.", "",
                 f"**RMSE x = {res.rmse_x:.2f} mm, y = {res.rmse_y:.2f} mm** "
                 f"(paper: {outputs.PAPER_RMSE_MM[0]} mm, {outputs.PAPER_RMSE_MM[1]} mm).", "",
                 "| config | θ [deg] | samples | mean Δx [mm] | mean Δy [mm] | RMSE x | RMSE y |",
                 "|---|---|---|---|---|---|---|"]
        for r in res.rows:
            th = ", ".join(f"{v:.1f}" for _, v in sorted(r.thetas_deg.items()))
            lines.append(f"| {r.index} | {th} | {r.samples} | {r.mean_dx:.2f} | {r.mean_dy:.2f} | "
                         f"{r.rmse_x:.2f} | {r.rmse_y:.2f} |")
        lines += ["", "![accuracy](accuracy.png)"]
        return "\n".join(lines), outputs.accuracy_outputs(res, out)

    def docking() -> tuple[str, list[Path]]:
        if not topology:
            raise AnalysisError("no configuration or ground-truth latches message (topology) in the bag")
        trials = docking_trials(topology, data.telemetry, data.ground_truth, args.approach, data.latches)
        if not trials:
            raise AnalysisError(f"no steady hold with {args.approach} (id: deg) and an approaching edge pair")
        lines = [f"{len(trials)} trials at the final approach {args.approach} (id: deg).", "",
                 "| trial | pair | connector offset [mm] (camera / FK) | slip [mm] | gap [mm] | angle [deg] |",
                 "|---|---|---|---|---|---|"]
        for t in trials:
            m = t.measured
            lines.append(f"| {t.trial} | {t.pair} | {m['connector_mm']:.2f} / {t.predicted['connector_mm']:.2f} | "
                         f"{m['tangential_mm']:.2f} | {m['normal_mm']:.2f} | {m['angle_deg']:.2f} |")
        lines += ["", "![docking](docking.png)"]
        return "\n".join(lines), outputs.docking_outputs(trials, out)

    def cable() -> tuple[str, list[Path]]:
        if not data.telemetry:
            raise AnalysisError("no module telemetry in the bag")
        mid = args.cable_module
        if mid is None:
            mid = max(data.telemetry, key=lambda m: float(data.telemetry[m].theta.max() - data.telemetry[m].theta.min()))
        if mid not in data.telemetry:
            raise AnalysisError(f"no telemetry for module {mid}")
        res = cable_strokes(data.telemetry[mid])
        body = (f"Module {mid}: θ {res.theta_deg.min():.0f}°..{res.theta_deg.max():.0f}°, "
                f"{res.samples_forward} forward / {res.samples_reverse} reverse samples.\n\n"
                f"**Forward/reverse stroke offset: {res.offset_counts:.0f} counts "
                f"({res.offset_servo_deg:.0f}° of servo)** (paper: about 1500 counts, 131°). "
                f"Cable length L(θ) = 4a·cos(θ/2): {res.cable_mm.max():.0f} mm to {res.cable_mm.min():.0f} mm.\n\n"
                "![cable](cable.png)")
        return body, outputs.cable_outputs(res, out)

    def frames() -> tuple[str, list[Path]]:
        samples = data.configurations or data.latches
        fr = reconfiguration_frames(samples)
        src = "/rhomorph/configuration" if data.configurations else "/rhomorph/ground_truth_latches"
        lines = [f"{len(fr)} topologies from `{src}`.", "", "| frame | t [s] | connections |", "|---|---|---|"]
        for f in fr:
            lines.append(f"| {f.index} | {f.t_s:.1f} | {' '.join(str(c) for c in sorted(f.config.connections))} |")
        lines += ["", "![frames](frames.png)"]
        return "\n".join(lines), outputs.frames_outputs(fr, out)

    attempt("accuracy", "1. Kinematic accuracy of the chain form", accuracy)
    attempt("docking", "2. Docking alignment after repeated morphpivotings", docking)
    attempt("cable", "3. Servo strokes and cable length against θ", cable)
    attempt("frames", "4. Frames of the reconfiguration", frames)
    files.append(outputs.report(out, args.bag, sections))
    return sections, files, skipped


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of `analyze`."""
    args = build_parser().parse_args(argv)
    try:
        _sections, files, skipped = run(args)
    except ExperimentsError as err:
        print(f"analyze: {err}", file=sys.stderr)
        return 2
    for f in files:
        print(f)
    if skipped:
        print(f"analyze: skipped {', '.join(skipped)} (see report.md)", file=sys.stderr)
        return 1 if args.require else 0
    return 0


if __name__ == "__main__":
    sys.exit(main())
