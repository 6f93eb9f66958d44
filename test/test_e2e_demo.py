"""`make demo`'s job end to end: μ → F planned from the target shape and executed on fake
hardware, its figure, final configuration and bag."""
from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest
import yaml

# the F of config/mu_to_f_target.yaml, reached by the planner's 1-step plan (M6-M7 pivot
# together about (3, 1)): every adjacent face of the F latched
F_CELLS = {(0, 2), (1, 2), (2, 2), (3, 2), (2, 1), (3, 1), (3, 0)}


@pytest.mark.slow
def test_the_demo_runs_mu_to_f_and_leaves_its_artifacts(tmp_path: Path) -> None:
    out = tmp_path / "demo"
    proc = subprocess.run([sys.executable, "-m", "rhomorph_experiments.demo", "--out", str(out)],
                          capture_output=True, text=True, timeout=240,
                          env=dict(os.environ, PYTHONUNBUFFERED="1"))
    assert proc.returncode == 0, proc.stdout + proc.stderr
    text = proc.stdout
    assert "demo: SUCCESS: the fleet is an F" in text
    assert "demo: plan: 1 steps, proven shortest; planning time" in text, text
    assert "1. connect M5.P1–M7.P2, disconnect M5.P0–M6.P2" in text
    # progress: the search, then every phase of the step was shown
    assert "states searched, depth" in text
    for phase in ("morph ", "connect", "disconnect", "morph back"):
        assert any(f"step 1/1  {phase}" in ln for ln in text.splitlines()), (phase, text)
    figure = out / "mu_to_f_sequence.png"
    assert f"demo: figure            {figure}" in text
    assert figure.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and figure.stat().st_size > 20_000
    final = yaml.safe_load((out / "final_configuration.yaml").read_text())
    assert {tuple(m["cell"]) for m in final["modules"]} == F_CELLS
    assert len(final["connections"]) == 7  # the 7 adjacent faces of the F, one loop
    meta = yaml.safe_load((out / "bag" / "metadata.yaml").read_text())
    # The bag holds the run: every module's θ, the moving modules' commands, the goal's
    # progress. (Not a message count: the telemetry rate is the simulator's, and a niced
    # simulator on a loaded machine publishes fewer; 816 messages in one loaded run, 1574 quiet.)
    info = meta["rosbag2_bagfile_information"]
    counts = {t["topic_metadata"]["name"]: t["message_count"] for t in info["topics_with_message_count"]}
    assert info["message_count"] == sum(counts.values())
    for m in range(1, 8):
        assert counts[f"/rhomorph/module_{m}/joint_states"] > 0, (m, counts)
        assert counts[f"/rhomorph/module_{m}/telemetry"] > 0, (m, counts)
    for m in (5, 6, 7):  # the step's modules: each was commanded to morph and to latch or release
        assert counts[f"/rhomorph/module_{m}/servo_command"] >= 2, (m, counts)
        assert counts[f"/rhomorph/module_{m}/magnet_command"] >= 1, (m, counts)
    for m in (1, 2, 3, 4):  # the rest of the fleet stayed put
        assert counts[f"/rhomorph/module_{m}/servo_command"] == 0, (m, counts)
    assert counts["/rhomorph/reconfigure/_action/feedback"] > 0
    assert counts["/rhomorph/ground_truth_latches"] > 0
