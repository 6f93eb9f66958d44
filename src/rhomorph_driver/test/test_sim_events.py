"""Latch and release events in the fake hardware do not disturb telemetry or rebuild the kinematics.

Regression guards for the reported "telemetry stalls ~1 s after a latch / release": the
simulated fleet is stepped on simulated time (as SimRunner does on the wall clock: physics
every 4 ms, geometry every 50 ms, radio and serial every 1 ms), so the assertions are counts.
"""
from __future__ import annotations

import inspect
import math
import random
from pathlib import Path
from typing import Any

import pytest
from rhomorph_kinematics import tree as tree_module
from rhomorph_kinematics.configuration import Connection, load_fleet_file

from rhomorph_driver import protocol as p
from rhomorph_driver.fake.sim import PhysicsParams, RadioParams, SimGateway, build_modules
from rhomorph_driver.fake.sim_runner import SimRunner
from rhomorph_driver.fake.world import World

DATA = Path(__file__).parent / "data"
D = math.radians
C13 = Connection(1, 2, 3, 3)  # module 1's P2 meets module 3's P3 at θ = (120°, 60°, 120°)


def _count_builds(monkeypatch: pytest.MonkeyPatch) -> list[int]:
    """Wrap KinematicTree.build (the real one is still called); returns a one-element counter."""
    calls = [0]
    real = inspect.getattr_static(tree_module.KinematicTree, "build").__func__  # the classmethod's function

    def counting(cls: type[tree_module.KinematicTree], *args: Any, **kwargs: Any) -> tree_module.KinematicTree:
        calls[0] += 1
        result: tree_module.KinematicTree = real(cls, *args, **kwargs)
        return result

    monkeypatch.setattr(tree_module.KinematicTree, "build", classmethod(counting))
    return calls


def test_world_steps_reuse_the_kinematic_tree_unless_the_topology_is_new(monkeypatch: pytest.MonkeyPatch) -> None:
    cfg = load_fleet_file(DATA / "l_three.yaml")  # loading validates the geometry with a tree of its own
    builds = _count_builds(monkeypatch)
    w = World(cfg)
    mags = {m: [True] * 4 for m in (1, 2, 3)}
    assert builds[0] == 1
    for k in range(40):  # θ moving, nothing latches or releases: FK only, no rebuild
        f = k / 39
        assert w.step(0.05 * k, {1: D(90 + 20 * f), 2: D(90 - 20 * f), 3: D(90 + 20 * f)}, mags) == []
    assert builds[0] == 1
    ev = w.step(2.0, {1: D(120), 2: D(60), 3: D(120)}, mags)
    assert [e.kind for e in ev] == ["latched"] and C13 in w.connections
    assert builds[0] == 2  # one new topology: one build
    for k in range(20):
        assert w.step(2.05 + 0.05 * k, {1: D(120), 2: D(60), 3: D(120)}, mags) == []
    assert builds[0] == 2
    mags[1][2] = mags[3][3] = False
    ev = w.step(3.1, {1: D(120), 2: D(60), 3: D(120)}, mags)
    assert [e.kind for e in ev] == ["released"] and C13 not in w.connections
    for k in range(20):  # back to the first topology: the cached tree, no rebuild
        w.step(3.15 + 0.05 * k, {1: D(120 - k), 2: D(60 + k), 3: D(120 - k)}, mags)
    assert builds[0] == 2


def test_telemetry_keeps_its_schedule_through_a_latch_and_a_release() -> None:
    cfg = load_fleet_file(DATA / "l_three.yaml")
    mods = build_modules(cfg.thetas(), {}, PhysicsParams(slack_counts=0.0, encoder_noise_counts=0.0), seed=3)
    gw = SimGateway("gw0", mods, RadioParams(telemetry_period_s=0.02, reset_delay_s=0.0), random.Random(3))
    world = World(cfg)
    gw.open(0.0)
    dec = p.Decoder()
    seq = [100]

    def send(module: int, body: p.Body, now: float) -> None:
        seq[0] += 1
        gw.receive(p.encode_frame(seq[0], module, body), now)

    def servo_to(module: int, theta: float, now: float) -> None:
        m = mods[module]
        send(module, p.ServoTarget(round(m.servo_zero + m.model.counts(theta)), 0), now)

    tel_times: dict[int, list[float]] = {m: [] for m in mods}
    events: list[tuple[float, str]] = []
    t, last_phys, last_world = 0.0, 0.0, 0.0
    dt = 0.001
    for i in range(1, 4001):  # 4 s of simulated time
        t = i * dt
        if i == 300:  # morph to the closing pose: 1's P2 meets 3's P3 and latches (all magnets hold)
            for mid, deg in ((1, 120.0), (2, 60.0), (3, 120.0)):
                servo_to(mid, D(deg), t)
        if i == 2500:  # release both sides of the new connection
            send(1, p.MagnetCmd((p.MagnetAction.KEEP, p.MagnetAction.KEEP, p.MagnetAction.RELEASE,
                                 p.MagnetAction.KEEP)), t)
            send(3, p.MagnetCmd((p.MagnetAction.KEEP, p.MagnetAction.KEEP, p.MagnetAction.KEEP,
                                 p.MagnetAction.RELEASE)), t)
        while t - last_phys >= SimRunner.PHYSICS_DT - 1e-12:
            last_phys += SimRunner.PHYSICS_DT
            for m in mods.values():
                m.step(SimRunner.PHYSICS_DT)
        if t - last_world >= SimRunner.WORLD_DT - 1e-12:
            last_world = t
            for e in world.step(t, {m: mod.theta for m, mod in mods.items()},
                                {m: mod.magnets for m, mod in mods.items()}):
                events.append((t, e.kind))
        gw.advance(t)
        for f in dec.feed(gw.transmit(t)):
            if f.type == p.MsgType.TELEMETRY:
                tel_times[f.module].append(t)
    kinds = [k for _, k in events]
    assert kinds == ["latched", "released"], events
    assert dec.stats.dropped == 0
    # every module's telemetry arrives in every 100 ms window (5 polls at 20 ms), also around both events
    for mid, times in tel_times.items():
        counts = [0] * 39
        for x in times:
            b = int(x / 0.1) - 1
            if 0 <= b < len(counts):
                counts[b] += 1
        assert min(counts) >= 4, (mid, counts, events)
