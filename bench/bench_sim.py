#!/usr/bin/env python3
"""Cost of the fake hardware's simulation loop for the comb fleets of 25, 50 and 100 modules.

The real SimRunner thread (physics every 4 ms, world every 50 ms and at every magnet switch,
radio slots and serial bytes at most 2 ms apart, replies when due) behind real ptys, one per gateway (3, 5 and 9), with
this script as the PC: it opens every pty, reads every byte, and sends servo targets over the
wire protocol. Two phases per fleet: at rest, then a round's worth of motion (every module
that is not on the spine gets a new servo target every 0.5 s, so half or more of the fleet
moves at once), then round trips (one command in flight per gateway, at rest: the time from
writing a SERVO_TARGET to reading its ACK, which the PC's command window waits for; the
model's radio latency is 1 ms of it). Figures per phase: the sim thread's CPU time per wall second (its own
/proc/self/task/<tid>/stat, so other processes on the machine do not count; 1.0 = one core)
and the telemetry it delivered (frames per module per second; the radio's schedule is 50 Hz):
a loop that costs more than a core, or more than the CPU share a loaded machine leaves it,
cannot keep its 50 Hz. Also the cost of one World.step (geometry, median) and of one
telemetry frame (module sample + frame encoding, median).

    python bench/bench_sim.py   # RHOMORPH_BENCH_SIZES=25,50,100 RHOMORPH_BENCH_PHASE_S=3 RHOMORPH_BENCH_RUNS=3

Figures are medians of RUNS runs (each a fresh runner). Before/after a change: run it with
PYTHONPATH pointing at the other sources (README: the figures of both, alternated in one session).
"""
from __future__ import annotations

import os
import random
import select
import statistics
import sys
import time
import tty
from pathlib import Path

from rhomorph_driver import protocol as p
from rhomorph_driver.fake.sim import PhysicsParams, RadioParams, SimGateway, build_modules
from rhomorph_driver.fake.sim_runner import SimRunner
from rhomorph_driver.fake.world import World
from rhomorph_driver.fleet_config import load_driver_config
from rhomorph_kinematics.configuration import load_fleet_file

CFG = Path(__file__).resolve().parent.parent / "src" / "rhomorph_bringup" / "config"
SIZES = [int(n) for n in os.environ.get("RHOMORPH_BENCH_SIZES", "25,50,100").split(",")]
PHASE_S = float(os.environ.get("RHOMORPH_BENCH_PHASE_S", "3"))
RUNS = int(os.environ.get("RHOMORPH_BENCH_RUNS", "3"))
TICK = os.sysconf("SC_CLK_TCK")


def _build(n: int) -> tuple[SimRunner, dict[str, list[int]], set[int]]:
    fleet = CFG / f"comb_{n}.yaml"
    config = load_fleet_file(fleet)
    drv = load_driver_config(fleet)
    modules = build_modules(config.thetas(), drv.calibration, PhysicsParams(), seed=1)
    rng = random.Random(8)
    gateways = {g.name: SimGateway(g.name, {m: modules[m] for m in g.modules}, RadioParams(),
                                   random.Random(rng.randrange(2 ** 31))) for g in drv.gateways}
    runner = SimRunner(modules, gateways, World(config))
    spine = {m for m, spec in config.modules.items() if spec.cell is not None and spec.cell[1] == 0}
    return runner, {g.name: list(g.modules) for g in drv.gateways}, set(modules) - spine


def _thread_cpu_s(tid: int) -> float:
    with open(f"/proc/self/task/{tid}/stat") as f:
        fields = f.read().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / TICK


def _phase(runner: SimRunner, fds: dict[int, str], decoders: dict[str, p.Decoder], movers: set[int],
           seconds: float) -> tuple[float, float]:
    """Drain every pty for `seconds`, re-targeting `movers` every 0.5 s: (CPU s per s, telemetry Hz)."""
    tid = runner._thread.native_id
    assert tid is not None
    counts = 0
    seq = 1000
    sign = 1
    next_cmd = 0.0
    cpu0, t0 = _thread_cpu_s(tid), time.monotonic()
    gw_of = {m: name for name, gw in runner.gateways.items() for m in gw.modules}
    by_name = {name: fd for fd, name in fds.items()}
    while (now := time.monotonic()) < t0 + seconds:
        if movers and now >= next_cmd:
            next_cmd = now + 0.5
            sign = -sign
            with runner.lock:
                targets = {m: round(runner.modules[m].servo) + sign * 6000 for m in movers}
            for m, pos in targets.items():
                seq = (seq + 1) & 0xFFFF
                os.write(by_name[gw_of[m]], p.encode_frame(seq, m, p.ServoTarget(pos, 0)))
        ready, _, _ = select.select(list(fds), [], [], 0.01)
        for fd in ready:
            try:
                data = os.read(fd, 65536)
            except BlockingIOError:
                continue
            counts += sum(1 for f in decoders[fds[fd]].feed(data) if f.type == p.MsgType.TELEMETRY)
    wall = time.monotonic() - t0
    return (_thread_cpu_s(tid) - cpu0) / wall, counts / wall / len(runner.modules)


def _round_trips(runner: SimRunner, fds: dict[int, str], decoders: dict[str, p.Decoder],
                 seconds: float) -> tuple[float, list[float]]:
    """One command in flight per gateway for `seconds` (a SERVO_TARGET to where the servo is, so
    nothing moves; the next one 0-4 ms after the ACK, so the sends do not lock onto the sim's
    loop): (CPU s per s, command -> ACK round trips [s])."""
    tid = runner._thread.native_id
    assert tid is not None
    rng = random.Random(3)
    by_name = {name: fd for fd, name in fds.items()}
    target = {name: min(gw.modules) for name, gw in runner.gateways.items()}
    inflight: dict[str, tuple[int, float]] = {}  # gateway -> (seq, sent at)
    next_send = dict.fromkeys(by_name, 0.0)
    rtts: list[float] = []
    seq = 20000
    cpu0, t0 = _thread_cpu_s(tid), time.monotonic()
    while (now := time.monotonic()) < t0 + seconds:
        for name, at in next_send.items():
            if name not in inflight and now >= at:
                m = target[name]
                with runner.lock:
                    pos = round(runner.modules[m].servo_target)
                seq = (seq + 1) & 0xFFFF
                inflight[name] = (seq, time.monotonic())
                os.write(by_name[name], p.encode_frame(seq, m, p.ServoTarget(pos, 0)))
        wait = min((at for name, at in next_send.items() if name not in inflight), default=now + 0.01)
        ready, _, _ = select.select(list(fds), [], [], max(0.0, min(0.01, wait - time.monotonic())))
        for fd in ready:
            try:
                data = os.read(fd, 65536)
            except BlockingIOError:
                continue
            got = time.monotonic()
            name = fds[fd]
            for f in decoders[name].feed(data):
                if f.type == p.MsgType.ACK and name in inflight and f.seq == inflight[name][0]:
                    rtts.append(got - inflight.pop(name)[1])
                    next_send[name] = got + rng.uniform(0.0, 0.004)
    wall = time.monotonic() - t0
    return (_thread_cpu_s(tid) - cpu0) / wall, rtts


def _unit_costs(n: int) -> tuple[float, float]:
    """Median cost of one World.step with every module just moved, and of one telemetry frame [ms]."""
    runner, _, movers = _build(n)
    mods, world = runner.modules, runner.world
    assert world is not None
    steps = []
    for k in range(40):
        th = {m: mod.theta + (1e-3 * (k % 2) if m in movers else 0.0) for m, mod in mods.items()}
        t0 = time.perf_counter()
        world.step(0.05 * k, th, {m: mod.magnets for m, mod in mods.items()})
        steps.append(time.perf_counter() - t0)
    mod = next(iter(mods.values()))
    tel = []
    for k in range(2000):
        t0 = time.perf_counter()
        p.encode_frame(k, mod.module_id, mod.telemetry())
        tel.append(time.perf_counter() - t0)
    for ep in runner.endpoints.values():
        ep.unplug()
    return 1e3 * statistics.median(steps), 1e3 * statistics.median(tel)


def _run_once(n: int) -> tuple[tuple[float, float], tuple[float, float], tuple[float, list[float]], int, int]:
    """One fresh runner behind its ptys: (rest, moving, round-trip) figures, gateways, moving modules."""
    runner, gws, movers = _build(n)
    fds: dict[int, str] = {}
    for name, ep in runner.endpoints.items():
        fd = os.open(ep.url, os.O_RDWR | os.O_NOCTTY | os.O_NONBLOCK)
        tty.setraw(fd)
        fds[fd] = name
    decoders = {name: p.Decoder() for name in gws}
    runner.start()
    try:
        _phase(runner, fds, decoders, set(), 1.0)  # the reset delay, HELLO, first polls
        rest = _phase(runner, fds, decoders, set(), PHASE_S)
        moving = _phase(runner, fds, decoders, movers, PHASE_S)
        _phase(runner, fds, decoders, set(), 1.0)  # the movers come to rest
        trips = _round_trips(runner, fds, decoders, PHASE_S)
    finally:
        runner.close()
        for fd in fds:
            os.close(fd)
    return rest, moving, trips, len(gws), len(movers)


def _median_p99(xs: list[float]) -> tuple[float, float]:
    if not xs:
        return float("nan"), float("nan")
    xs = sorted(xs)
    return statistics.median(xs), xs[int(0.99 * (len(xs) - 1))]


def main() -> int:
    """Run the benchmark and print its figures."""
    print(f"bench_sim: load average {os.getloadavg()[0]:.1f}, {PHASE_S:.0f} s per phase, {RUNS} runs "
          "(medians); CPU = the sim thread's own CPU seconds per wall second (1.0 = one core)", flush=True)
    rows = []
    for n in SIZES:
        world_ms, tel_ms = _unit_costs(n)
        runs = []
        trip_runs = []
        for _ in range(RUNS):
            rest, moving, (trip_cpu, rtts), gateways, movers = _run_once(n)
            runs.append((rest, moving))
            rtt_med, rtt_p99 = _median_p99(rtts)
            trip_runs.append((trip_cpu, rtt_med, rtt_p99))
            print(f"comb_{n}: rest {rest[0]:.3f} CPU, {rest[1]:.1f} Hz; {movers} moving "
                  f"{moving[0]:.3f} CPU, {moving[1]:.1f} Hz; round trips {trip_cpu:.3f} CPU, "
                  f"{len(rtts)} ACKs, median {1e3 * rtt_med:.2f} ms, p99 {1e3 * rtt_p99:.2f} ms", flush=True)
        med = [statistics.median(r[ph][k] for r in runs) for ph in (0, 1) for k in (0, 1)]
        trip = tuple(statistics.median(r[k] for r in trip_runs) for k in range(3))
        rows.append((n, gateways, movers, (med[0], med[1]), (med[2], med[3]), trip, world_ms, tel_ms))
        print(f"comb_{n}: World.step {world_ms:.2f} ms; telemetry frame {1e3 * tel_ms:.1f} µs", flush=True)
    print()
    print(f"{'fleet':<9} {'gateways':>8} {'moving':>6} {'rest CPU':>9} {'rest Hz':>8} {'move CPU':>9} "
          f"{'move Hz':>8} {'RTT CPU':>8} {'RTT med':>8} {'RTT p99':>8} {'World.step':>11} {'telemetry':>10}")
    for n, g, mv, rest, moving, trip, world_ms, tel_ms in rows:
        print(f"comb_{n:<4} {g:>8} {mv:>6} {rest[0]:9.3f} {rest[1]:8.1f} {moving[0]:9.3f} {moving[1]:8.1f} "
              f"{trip[0]:8.3f} {1e3 * trip[1]:6.2f}ms {1e3 * trip[2]:6.2f}ms "
              f"{world_ms:9.2f}ms {1e3 * tel_ms:8.1f}µs")
    print("(Hz: telemetry frames per module per second delivered to the PC; the schedule is 50 Hz;\n"
          " RTT: SERVO_TARGET written -> its ACK read, one in flight per gateway, the radio's latency 1 ms of it;\n"
          " medians over the runs of each run's median and p99)")
    print(f"load average at the end: {os.getloadavg()[0]:.1f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
