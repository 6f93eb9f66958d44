"""The analyses on synthetic data with known answers (no ROS graph, no bag)."""
from __future__ import annotations

import math

import numpy as np
import pytest
from rhomorph_experiments.analysis.accuracy import chain_accuracy
from rhomorph_experiments.analysis.bagdata import ConfigSample, GroundTruthSample, TelemetrySeries
from rhomorph_experiments.analysis.cable import cable_strokes
from rhomorph_experiments.analysis.docking import docking_trials
from rhomorph_experiments.analysis.frames import reconfiguration_frames
from rhomorph_experiments.analysis.geometry import connector_offset, local_vertices, to_base
from rhomorph_experiments.errors import AnalysisError
from rhomorph_kinematics.configuration import Connection
from rhomorph_kinematics.constants import A_MM
from rhomorph_kinematics.lattice import configuration_from_lattice
from rhomorph_kinematics.tree import KinematicTree

S = 1_000_000_000
RNG = np.random.default_rng(7)


def chain4():
    return configuration_from_lattice({1: (0, 0), 2: (0, 1), 3: (0, 2), 4: (0, 3)}, {m: 0 for m in (1, 2, 3, 4)},
                                      root=1)


def three():
    return configuration_from_lattice({1: (0, 0), 2: (1, 0), 3: (0, 1)}, {1: 0, 2: 1, 3: 1}, root=1)


def simulate(config, holds_deg, noise_mm=0.0, hold_s=2.0, move_s=1.0, encoder_bias_deg=None):
    """Telemetry at 50 Hz, camera at 10 Hz, one latches message per hold; θ ramps between holds."""
    ids = sorted(config.modules)
    tree = KinematicTree.build(config)
    bias = {m: math.radians((encoder_bias_deg or {}).get(m, 0.0)) for m in ids}
    knots = []  # (t_s, thetas_rad)
    t = 0.0
    prev = None
    for h in holds_deg:
        th = {m: math.radians(h[m]) for m in ids}
        if prev is not None:
            t += move_s
        knots.append((t, th))
        t += hold_s
        knots.append((t, th))
        prev = th
    tk = np.array([k[0] for k in knots])

    def true_at(ts):
        return {m: float(np.interp(ts, tk, [k[1][m] for k in knots])) for m in ids}
    tel = {m: [] for m in ids}
    for ts in np.arange(0.0, t, 0.02):
        th = true_at(ts)
        for m in ids:
            tel[m].append((int(ts * S), th[m] + bias[m]))
    series = {m: TelemetrySeries(m, np.array([r[0] for r in rows], dtype=np.int64), np.array([r[1] for r in rows]),
                                 np.zeros(len(rows)), np.full(len(rows), np.nan)) for m, rows in tel.items()}
    gts = []
    for ts in np.arange(0.01, t, 0.1):
        th = true_at(ts)
        poses = tree.forward(th)
        rows = []
        for m in ids:
            f = poses.frames[m]
            rows.append([f[0, 2] + RNG.normal(0, noise_mm), f[1, 2] + RNG.normal(0, noise_mm),
                         math.atan2(f[1, 0], f[0, 0])])
        gts.append(GroundTruthSample(int(ts * S), np.array(rows)))
    latches = [ConfigSample(int((k[0] - 0.5 * hold_s) * S), config.with_thetas(k[1]))
               for i, k in enumerate(knots) if i % 2 == 1]
    return series, gts, latches


SWINGS = [{1: 90, 2: 90, 3: 90, 4: 90}, {1: 100, 2: 110, 3: 95, 4: 120}, {1: 80, 2: 70, 3: 85, 4: 60},
          {1: 120, 2: 100, 3: 130, 4: 110}, {1: 60, 2: 75, 3: 80, 4: 95}, {1: 95, 2: 125, 3: 70, 4: 80}]


def test_geometry_helpers() -> None:
    v = local_vertices(math.pi / 2)
    np.testing.assert_allclose(v, [[-A_MM, 0], [A_MM, 0], [A_MM, 2 * A_MM], [-A_MM, 2 * A_MM]], atol=1e-9)
    np.testing.assert_allclose(to_base(np.array([10.0, 5.0, math.pi / 2]), np.array([[1.0, 0.0]])), [[10, 6]])
    s = np.array([0.0, 0.0])
    e = np.array([280.0, 0.0])
    z = connector_offset((s, e), (e, s))        # mated exactly: magnet on plate
    assert all(abs(z[k]) < 1e-9 for k in z)
    off = connector_offset((s, e), (e + [3.0, -2.0], s + [3.0, -2.0]))
    assert off["tangential_mm"] == pytest.approx(3.0) and off["normal_mm"] == pytest.approx(2.0)
    assert off["connector_mm"] == pytest.approx(math.hypot(3, 2))


def test_accuracy_rmse_matches_injected_camera_noise() -> None:
    config = chain4()
    series, gts, latches = simulate(config, SWINGS, noise_mm=5.0)
    res = chain_accuracy(config, series, gts, latches)
    assert res.end_module == 4 and len(res.rows) == len(SWINGS)
    assert all(r.sigma_source == "ground_truth_latches" for r in res.rows)
    n = len(res.errors)
    assert n >= 6 * 12
    tol = 4 * 5.0 / math.sqrt(2 * n)                     # 4 standard errors of an RMS estimate
    assert res.rmse_x == pytest.approx(5.0, abs=tol) and res.rmse_y == pytest.approx(5.0, abs=tol)
    for row, h in zip(res.rows, SWINGS):
        assert all(abs(row.thetas_deg[m] - h[m]) < 0.01 for m in h)


def test_accuracy_without_noise_is_exact_and_an_encoder_bias_shows() -> None:
    config = chain4()
    series, gts, latches = simulate(config, SWINGS[:3])
    res = chain_accuracy(config, series, gts, latches)
    assert res.rmse_x < 1e-6 and res.rmse_y < 1e-6
    series, gts, latches = simulate(config, SWINGS[:3], encoder_bias_deg={1: 1.0})
    res = chain_accuracy(config, series, gts, latches)
    tree = KinematicTree.build(config)
    for row, h in zip(res.rows, SWINGS[:3]):
        th = {m: math.radians(v) for m, v in h.items()}
        want = tree.forward({**th, 1: th[1] + math.radians(1.0)}).vertices[4][2] - tree.forward(th).vertices[4][2]
        assert row.mean_dx == pytest.approx(want[0], abs=1e-6) and row.mean_dy == pytest.approx(want[1], abs=1e-6)
        assert math.hypot(row.mean_dx, row.mean_dy) > 3.0   # 1° at the root moves the tip by mm


def test_accuracy_errors() -> None:
    config = chain4()
    series, gts, latches = simulate(config, SWINGS[:2])
    with pytest.raises(AnalysisError, match="camera"):
        chain_accuracy(config, series, [], latches)
    with pytest.raises(AnalysisError, match=r"modules \[4\]"):
        chain_accuracy(config, {m: s for m, s in series.items() if m != 4}, gts, latches)


def test_docking_offsets_per_trial() -> None:
    config = three()
    pair = Connection(2, 1, 3, 0)
    trials_deg = []
    for _ in range(7):
        trials_deg += [{1: 90, 2: 90, 3: 90}, {1: 119, 2: 120, 3: 119}]
    series, gts, latches = simulate(config, trials_deg, noise_mm=0.0)
    trials = docking_trials([ConfigSample(0, config)], series, gts, {1: 119.0, 3: 119.0}, latches)
    assert [t.trial for t in trials] == list(range(1, 8))
    assert all(t.pair == pair for t in trials)
    # two degrees short of closing the loop: the edges meet at ~2°, their connectors a few mm apart
    for t in trials:
        assert abs(abs(t.measured["angle_deg"]) - 2.0) < 0.05
        assert 1.0 < t.measured["connector_mm"] < 20.0
        assert t.measured["connector_mm"] == pytest.approx(t.predicted["connector_mm"], abs=1e-6)
    # at 120° everywhere the loop closes: no offset at all
    series, gts, latches = simulate(config, [{1: 90, 2: 90, 3: 90}, {1: 120, 2: 120, 3: 120}])
    (t,) = docking_trials([ConfigSample(0, config)], series, gts, {1: 120.0, 3: 120.0}, latches)
    assert t.measured["connector_mm"] < 0.01 and abs(t.measured["angle_deg"]) < 0.01


def test_cable_offset_is_the_slack() -> None:
    t = np.arange(0, 40, 0.02)
    theta_deg = 95 + 35 * np.sin(2 * math.pi * t / 10)      # 60°..130°, two full cycles and more
    rising = np.gradient(theta_deg) > 0
    servo = 100.0 * (theta_deg - 90) + np.where(rising, -750.0, 750.0)
    series = TelemetrySeries(2, (t * S).astype(np.int64), np.radians(theta_deg), servo, np.full(len(t), np.nan))
    res = cable_strokes(series)
    assert res.offset_counts == pytest.approx(1500.0, abs=30)
    assert res.offset_servo_deg == pytest.approx(1500 * 360 / 4096, abs=3)
    i90 = int(np.argmin(abs(res.theta_deg - 90.5)))
    assert res.forward[i90] == pytest.approx(-750 + 50, abs=60) and res.reverse[i90] == pytest.approx(750 + 50, abs=60)
    assert res.cable_mm[0] > res.cable_mm[-1]              # the cable shortens as θ opens
    still = TelemetrySeries(2, (t * S).astype(np.int64), np.full(len(t), 1.5), servo, np.full(len(t), np.nan))
    with pytest.raises(AnalysisError, match="both directions"):
        cable_strokes(still)


def test_frames_one_per_topology() -> None:
    c0 = three()
    c1 = c0.connect(Connection(2, 1, 3, 0))
    c2 = c1.disconnect(Connection(1, 2, 3, 3))
    th90 = {m: math.pi / 2 for m in (1, 2, 3)}
    th120 = {m: math.radians(120) for m in (1, 2, 3)}
    samples = [ConfigSample(0, c0.with_thetas(th90)), ConfigSample(1 * S, c0.with_thetas(th120)),
               ConfigSample(2 * S, c1.with_thetas(th120)), ConfigSample(3 * S, c2.with_thetas(th120)),
               ConfigSample(4 * S, c2.with_thetas(th90))]
    frames = reconfiguration_frames(samples)
    assert [f.config.connections for f in frames] == [c0.connections, c1.connections, c2.connections]
    assert frames[0].t_s == 0.0 and frames[2].t_s == 4.0     # the most lattice-like sample of each
    # after the pivot, M3 hangs on M2: its E0 is the physical edge mated with M2
    assert frames[2].parent[3] == 2 and frames[2].e0_edge[3] == 0
    with pytest.raises(AnalysisError):
        reconfiguration_frames([])
