"""`make demo`'s job end to end: μ → F on fake hardware, its figure, final configuration and bag."""
from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest
import yaml

from test_e2e_reconfigure import B_FINAL


@pytest.mark.slow
def test_the_demo_runs_mu_to_f_and_leaves_its_artifacts(tmp_path: Path) -> None:
    out = tmp_path / "demo"
    proc = subprocess.run([sys.executable, "-m", "rhomorph_experiments.demo", "--out", str(out)],
                          capture_output=True, text=True, timeout=240,
                          env=dict(os.environ, PYTHONUNBUFFERED="1"))
    assert proc.returncode == 0, proc.stdout + proc.stderr
    text = proc.stdout
    assert "demo: SUCCESS: the fleet is an F" in text
    # progress: every phase of both steps was shown
    for step in (1, 2):
        for phase in ("morph ", "connect", "disconnect", "morph back"):
            assert any(f"step {step}/2  {phase}" in ln for ln in text.splitlines()), (step, phase, text)
    figure = out / "mu_to_f_sequence.png"
    assert f"demo: figure            {figure}" in text
    assert figure.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and figure.stat().st_size > 20_000
    final = yaml.safe_load((out / "final_configuration.yaml").read_text())
    assert {tuple(c) for c in final["connections"]} == B_FINAL
    meta = yaml.safe_load((out / "bag" / "metadata.yaml").read_text())
    assert meta["rosbag2_bagfile_information"]["message_count"] > 1000
