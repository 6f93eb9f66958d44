"""The experiment runs on fake hardware, recorded and analysed; numbers against the simulator's settings."""
from __future__ import annotations

import csv
import json
import math
import subprocess
from pathlib import Path

import numpy as np
import pytest
from rhomorph_experiments.msgdefs import typestore_from_schemas
from rhomorph_experiments.scenarios import ON_M1, ON_M2
from rosbags.rosbag2 import Reader
from ros_testing import executable

PKG = "rhomorph_experiments"
PNG = b"\x89PNG\r\n\x1a\n"
SIM_SLACK_COUNTS = 1500.0          # fake_hardware's default slack_counts


def _scenario(out: Path, *args: str, timeout: float = 240) -> subprocess.CompletedProcess[str]:
    res = subprocess.run([executable(PKG, "scenario"), *args, "-o", str(out)], capture_output=True, text=True,
                         timeout=timeout, check=False)
    if res.returncode != 0:
        logs = "\n".join(f"--- {p}\n{p.read_text(errors='replace')[-2000:]}" for p in out.glob("*/logs/*.log"))
        pytest.fail(f"scenario failed ({res.returncode}):\n{res.stdout[-3000:]}\n{res.stderr[-3000:]}\n{logs}")
    return res


def _rows(path: Path) -> list[dict[str, str]]:
    with path.open() as f:
        return list(csv.DictReader(f))


def _check_recording(run: Path) -> None:
    """The bag: v9 MCAP, every command the run published recorded, telemetry without a gap."""
    bag = run / "bag"
    published = json.loads((run / "published.json").read_text())
    meta = (bag / "metadata.yaml").read_text()
    assert "version: 9" in meta and "storage_identifier: mcap" in meta
    seqs: dict[str, list[int]] = {}
    with Reader(bag) as reader:
        counts = {c.topic: c.msgcount for c in reader.connections}
        store = typestore_from_schemas({(c.msgtype, c.msgdef.data) for c in reader.connections})
        for conn, _t, raw in reader.messages():
            if conn.topic.endswith("/telemetry"):
                seqs.setdefault(conn.topic, []).append(store.deserialize_cdr(raw, conn.msgtype).sequence)
    assert published and all(counts.get(topic, 0) == n for topic, n in published.items()), (published, counts)
    assert len(seqs) == len([t for t in counts if t.endswith("/telemetry")]) >= 3
    for topic, seq in seqs.items():            # the modules number their telemetry: no gap, no duplicate
        assert len(seq) > 100 and np.all(np.diff(seq) == 1), topic
        assert counts[topic] == len(seq)


def test_chain_swings_accuracy_and_cable(tmp_path: Path) -> None:
    sigma = 5.0
    out = tmp_path / "run"
    res = _scenario(out, "chain", "--swings", "5", "--hold", "2", "--cable-sweeps", "1",
                    "--camera-noise-mm", str(sigma))
    run = out / "chain"
    _check_recording(run)
    ana = run / "analysis"
    for name in ("accuracy.png", "cable.png"):
        assert (ana / name).read_bytes()[:8] == PNG
    rows = _rows(ana / "accuracy.csv")
    assert len(rows) == 5                                     # one row per commanded swing
    # every hold observed steady for most of its 2 s (the camera runs at 10 Hz): a hold that
    # started while a module still settled around its target gave 6 samples, or none under load
    assert all(int(r["samples"]) >= 10 for r in rows), [r["samples"] for r in rows]
    from rhomorph_experiments.scenarios import CHAIN_SWINGS
    for row, sw in zip(rows, CHAIN_SWINGS):
        for m, deg in sw.items():
            assert abs(float(row[f"theta_{m}_deg"]) - deg) < 1.0
    # the simulator's θ (1 Hz latches topic) lands in most holds; the others use the encoder θ
    assert sum(r["sigma_source"] == "ground_truth_latches" for r in rows) >= 3
    err = np.array([[float(r["dx_mm"]), float(r["dy_mm"])] for r in _rows(ana / "accuracy_samples.csv")])
    assert len(err) >= 25
    rmse = np.sqrt(np.mean(err ** 2, axis=0))
    # camera noise σ dominates: encoder quantisation adds ~1-2 mm in quadrature at most
    assert 0.7 * sigma < rmse[0] < 1.5 * sigma and 0.7 * sigma < rmse[1] < 1.5 * sigma, rmse
    report = (ana / "report.md").read_text()
    assert f"RMSE x = {rmse[0]:.2f} mm" in report
    cable = _rows(ana / "cable.csv")
    both = [(float(r["forward_counts"]), float(r["reverse_counts"])) for r in cable
            if r["forward_counts"] and r["reverse_counts"]]
    assert len(both) > 30                                     # 50°..130° swept both ways
    offset = float(np.median([r - f for f, r in both]))
    assert abs(abs(offset) - SIM_SLACK_COUNTS) < 0.1 * SIM_SLACK_COUNTS, offset
    lengths = [float(r["cable_length_mm"]) for r in cable]
    assert lengths == sorted(lengths, reverse=True)           # the cable shortens as θ opens
    assert "figures and report" in res.stdout


def test_docking_trials_and_frames(tmp_path: Path) -> None:
    out = tmp_path / "run"
    # hold 2.5 s: the driver's θ loop may still correct for ~0.6 s after `reached` (longer under
    # CPU load), and a hold needs a 0.5 s settle window plus >= 3 camera samples (10 Hz) after it
    _scenario(out, "docking", "--trials", "3", "--hold", "2.5", "--camera-noise-mm", "1.0")
    run = out / "docking"
    _check_recording(run)
    ana = run / "analysis"
    trials = _rows(ana / "docking.csv")
    assert [int(t["trial"]) for t in trials] == [1, 2, 3]
    # the pivot alternates: M3 approaches M2, then M1, then M2 again
    assert [t["pair"] for t in trials] == [str(ON_M2), str(ON_M1), str(ON_M2)]
    for t in trials:
        # 1° short on M1 and M3 each: the edges meet at ~2° and a few mm apart, as FK predicts
        assert 1.3 < abs(float(t["measured_angle_deg"])) < 2.7
        assert abs(float(t["measured_connector_mm"]) - float(t["fk_connector_mm"])) < 4.0
        assert 0.5 < float(t["fk_connector_mm"]) < 15.0
    frames = _rows(ana / "frames.csv")
    # initial L, then per trial: loop closed (both latched), then pivoted
    assert len(frames) == 1 + 2 * 3
    assert str(ON_M1) in frames[0]["connections"] and str(ON_M2) not in frames[0]["connections"]
    assert str(ON_M2) in frames[2]["connections"] and str(ON_M1) not in frames[2]["connections"]
    assert (ana / "frames.png").read_bytes()[:8] == PNG
    assert (ana / "docking.png").read_bytes()[:8] == PNG
    assert math.isfinite(float(trials[0]["measured_tangential_mm"]))


def test_reconfiguration_mu_to_f_through_the_planner(tmp_path: Path) -> None:
    from rhomorph_kinematics.configuration import load_fleet_file
    from rhomorph_planner.persistence import load_configuration

    out = tmp_path / "run"
    _scenario(out, "reconfig")
    run = out / "reconfig"
    frames = _rows(run / "analysis" / "frames.csv")
    from ament_index_python.packages import get_package_share_directory

    mu = load_fleet_file(Path(get_package_share_directory("rhomorph_bringup")) / "config" / "mu_seven.yaml")
    final, _parents = load_configuration(run / "planner_state.yaml")
    assert frames[0]["connections"] == " ".join(str(c) for c in sorted(mu.connections))
    assert frames[-1]["connections"] == " ".join(str(c) for c in sorted(final.connections))
    assert len(frames) >= 3                                   # μ, the intermediate states, F
    assert (run / "analysis" / "frames.png").read_bytes()[:8] == PNG
    # the action's feedback and status went into the bag and decode from the embedded definitions
    with Reader(run / "bag") as reader:
        store = typestore_from_schemas({(c.msgtype, c.msgdef.data) for c in reader.connections})
        fb, status = [], []
        for conn, _t, raw in reader.messages():
            if conn.topic == "/rhomorph/reconfigure/_action/feedback":
                fb.append(store.deserialize_cdr(raw, conn.msgtype).feedback)
            elif conn.topic == "/rhomorph/reconfigure/_action/status":
                status += [s.status for s in store.deserialize_cdr(raw, conn.msgtype).status_list]
    assert fb and {f.steps_total for f in fb} == {2} and max(f.step for f in fb) == 1
    assert 4 in status                                         # STATUS_SUCCEEDED
