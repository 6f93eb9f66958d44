"""Fake hardware pieces without ROS: radio airtime, gateway command handling, geometric latching."""
from __future__ import annotations

import math
import random
from pathlib import Path

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from rhomorph_kinematics import mechanics
from rhomorph_kinematics.configuration import Connection, load_fleet_file

from rhomorph_driver import protocol as p
from rhomorph_driver.control import Calibration
from rhomorph_driver.fake.sim import FAILSAFE_S, PhysicsParams, RadioParams, SimGateway, build_modules
from rhomorph_driver.fake.sim_runner import SimRunner
from rhomorph_driver.fake.world import World

DATA = Path(__file__).parent / "data"
D = math.radians
_CLOCK: dict[int, float] = {}


def _gateway(n: int, period_s: float, loss: float = 0.0, seed: int = 1,
             failsafe_s: float = FAILSAFE_S) -> SimGateway:
    mods = build_modules({i: D(90) for i in range(1, n + 1)}, {}, PhysicsParams(), seed=seed, failsafe_s=failsafe_s)
    gw = SimGateway("gw", mods, RadioParams(telemetry_period_s=period_s, loss_rate=loss, reset_delay_s=0.0),
                    random.Random(seed))
    gw.open(0.0)
    _CLOCK[id(gw)] = 0.0    # an id can be reused by a later test's gateway: never inherit a clock
    return gw


def _run(gw: SimGateway, seconds: float, dt: float = 0.001) -> list[p.Frame]:
    """Advance the gateway's own clock by `seconds`; return the frames it sent meanwhile."""
    dec = p.Decoder()
    out: list[p.Frame] = []
    t = _CLOCK.get(id(gw), 0.0)
    end = t + seconds
    while t < end:
        t += dt
        gw.advance(t)
        out += dec.feed(gw.transmit(t))
    _CLOCK[id(gw)] = t
    return out


def _now(gw: SimGateway) -> float:
    return _CLOCK.get(id(gw), 0.0)


def test_one_gateway_never_exceeds_the_radio_airtime() -> None:
    """32 modules asking for 100 Hz each (3200 packets/s) get at most 1200 exchanges/s in total."""
    gw = _gateway(32, 0.01)
    frames = _run(gw, 2.0)
    tel = [f for f in frames if f.type == p.MsgType.TELEMETRY]
    assert gw.busy_slots_total <= 1200 * 2.0 + 1
    assert len(tel) <= 1200 * 2.0
    assert len(tel) > 0.9 * 1200 * 2.0  # and the radio is used, not idle
    per_module = [gw.telemetry_sent[m] for m in gw.modules]
    assert max(per_module) - min(per_module) <= 2  # round robin: nobody starves


def test_within_capacity_every_module_gets_its_rate() -> None:
    gw = _gateway(7, 0.02)
    _run(gw, 2.0)
    for m in gw.modules:
        assert 95 <= gw.telemetry_sent[m] <= 101  # 50 Hz for 2 s


def test_hello_first_then_commands_are_acked_and_applied_once() -> None:
    gw = _gateway(2, 0.02)
    frames = _run(gw, 0.01)
    assert isinstance(frames[0].body, p.Hello) and frames[0].body.modules == (1, 2)
    cmd = p.encode_frame(77, 2, p.ServoTarget(1234, 0))
    gw.receive(cmd, _now(gw))
    gw.receive(cmd, _now(gw))  # a resend of the same seq while queued is ignored
    frames = _run(gw, 0.2)
    acks = [f for f in frames if f.type == p.MsgType.ACK and f.seq == 77]
    assert len(acks) == 1
    assert gw.modules[2].commands_applied == 1 and gw.modules[2].servo_target == 1234
    gw.receive(cmd, _now(gw))  # resent after the ACK was lost on the wire: ACKed again, not re-applied
    frames = _run(gw, 0.1)
    assert [f.seq for f in frames if f.type == p.MsgType.ACK] == [77]
    assert gw.modules[2].commands_applied == 1


def test_next_due_is_the_reply_time_so_the_runner_need_not_poll_for_acks() -> None:
    """Issue 15, bench_link B: the runner waited a fixed 2 ms between loops, so an ACK due 1 ms
    after its radio slot reached the PC up to 2 ms late. next_due names the slot and the reply."""
    gw = _gateway(32, 0.01)  # the radio at its limit, as in bench_link B
    _run(gw, 0.5)
    assert gw.next_due() == math.inf  # telemetry alone does not wake the runner (it goes in batches)
    t = _now(gw)
    gw.receive(p.encode_frame(500, 7, p.ServoTarget(4321, 0)), t)
    slot = gw.next_due()
    assert t <= slot <= t + 1.0 / 1200 + 1e-9  # the next radio slot: commands go before polls
    gw.advance(slot)
    assert gw.modules[7].servo_target == 4321
    due = gw.next_due()
    assert due == pytest.approx(slot + RadioParams().latency_s, abs=1e-6)  # the ACK, after the radio's latency
    early = p.Decoder().feed(gw.transmit(due - 1e-4))
    assert not [f for f in early if f.type == p.MsgType.ACK]
    acks = [f for f in p.Decoder().feed(gw.transmit(due)) if f.type == p.MsgType.ACK]
    assert [f.seq for f in acks] == [500]
    assert gw.next_due() == math.inf


def test_the_runner_sleeps_until_a_reply_is_due_not_a_fixed_period() -> None:
    mods = build_modules({i: D(90) for i in range(1, 33)}, {}, PhysicsParams(), seed=1)
    gw = SimGateway("gw", mods, RadioParams(telemetry_period_s=0.01, reset_delay_s=0.0, latency_s=0.0002),
                    random.Random(1))
    runner = SimRunner(mods, {"gw": gw}, None)  # not started: its thread's wait is computed here
    try:
        assert runner.wait_s() == SimRunner.LOOP_S  # nothing open: the longest wait
        t = runner.now()
        gw.open(t - 0.5)  # opened half a second ago (HELLO, polls): its clock is the runner's
        for k in range(500, -1, -1):
            gw.advance(t - k * 0.001)
            gw.transmit(t - k * 0.001)
        assert runner.wait_s() == SimRunner.LOOP_S  # telemetry only: the longest wait
        gw.receive(p.encode_frame(9, 3, p.ServoTarget(100, 0)), t)
        gw.advance(t + 1.0 / 1200)  # its radio slot
        assert gw.next_due() < t + 1.0 / 1200 + 0.0002 + 1e-6
        assert runner.wait_s() <= gw.next_due() - t + SimRunner.WAKE_SLACK_S < SimRunner.LOOP_S
    finally:
        runner.close()


def test_an_idle_radio_sends_a_command_at_once_not_at_the_next_poll() -> None:
    """Between two polls the radio is idle; the firmware (rm_gw_next_radio) sends a queued command
    in the next free slot. The model used to hold it until the next poll was due (up to a
    telemetry period: 20 ms), which every command's ACK then waited for."""
    gw = _gateway(2, 0.02)  # two polls per 20 ms: idle ~92 % of the time
    _run(gw, 0.1)
    late = []
    for k in range(20):
        t = _now(gw) + 0.0013 * (k % 7)  # arrivals spread over the telemetry period
        _run(gw, t - _now(gw))
        gw.receive(p.encode_frame(600 + k, 1 + k % 2, p.ServoTarget(1000 + k, 0)), t)
        gw.advance(t)
        if gw.modules[1 + k % 2].servo_target != 1000 + k:
            late.append(k)
        _run(gw, 0.01)
    assert late == []


def test_unknown_module_and_full_queue_are_nacked() -> None:
    gw = _gateway(1, 0.02)
    _run(gw, 0.01)
    gw.receive(p.encode_frame(5, 9, p.ServoTarget(1, 0)), _now(gw))
    for s in range(10, 15):
        gw.receive(p.encode_frame(s, 1, p.MagnetCmd((p.MagnetAction.HOLD,) * 4)), _now(gw))
    frames = [f for f in p.Decoder().feed(gw.transmit(_now(gw)))]
    nacks = {f.seq: f.body.reason for f in frames if isinstance(f.body, p.Nack)}
    assert nacks[5] == p.NackReason.UNKNOWN_MODULE
    assert [s for s, r in nacks.items() if r == p.NackReason.QUEUE_FULL] == [13, 14]
    assert gw.queue_overflows == 2


def test_radio_loss_causes_retries_and_commands_still_arrive() -> None:
    gw = _gateway(3, 0.02, loss=0.2, seed=5)
    _run(gw, 0.01)
    for s in range(1, 31):
        gw.receive(p.encode_frame(s, 1 + s % 3, p.ServoTarget(s, 0)), _now(gw))
        _run(gw, 0.05)
    st_ = gw._stats
    assert sum(s.retries for s in st_.values()) > 0
    applied = sum(m.commands_applied for m in gw.modules.values())
    assert applied >= 28  # ARC 5 at 20 % loss: a loss every ~5000 commands; queue-full NACKs possible


@settings(max_examples=200, deadline=None)
@given(st.binary(max_size=2000))
def test_random_bytes_into_the_gateway_never_command_a_module(data: bytes) -> None:
    gw = _gateway(2, 0.02)
    _run(gw, 0.01)
    gw.receive(data, _now(gw))
    _run(gw, 0.05)
    assert all(m.commands_applied == 0 for m in gw.modules.values())


def test_servo_speed_limit_and_slack() -> None:
    mods = build_modules({1: D(90)}, {1: Calibration()}, PhysicsParams(servo_speed_counts_s=10000.0), seed=2)
    m = mods[1]
    start = m.servo
    def step(n: int) -> None:
        for _ in range(n):
            m.heard()               # polled meanwhile (else the radio-silence failsafe holds it after 1 s)
            m.step(0.004)
    m.apply(p.MsgType.SERVO_TARGET, 1, p.ServoTarget(round(start + 8000), 0))
    step(125)  # 0.5 s
    assert 5000 - 1500 < m.servo - start <= 5000  # speed limit (and the acceleration ramp)
    step(250)
    assert m.servo == round(start + 8000)
    theta_fwd = m.theta
    m.apply(p.MsgType.SERVO_TARGET, 2, p.ServoTarget(round(m.servo - 1000), 0))
    step(100)
    assert m.theta == theta_fwd  # reversing by less than the slack does not move θ


def _world() -> World:
    return World(load_fleet_file(DATA / "l_three.yaml"))


def _magnets(released: dict[int, list[int]] | None = None) -> dict[int, list[bool]]:
    mags = {m: [True] * 4 for m in (1, 2, 3)}
    for m, edges in (released or {}).items():
        for e in edges:
            mags[m][e] = False
    return mags


def test_edges_that_meet_latch_when_a_magnet_holds() -> None:
    w = _world()
    c13 = Connection(1, 2, 3, 3)
    ev = w.step(0.0, {1: D(120), 2: D(60), 3: D(120)}, _magnets())
    assert c13 in w.connections and [e.kind for e in ev] == ["latched"]
    w2 = _world()
    w2.step(0.0, {1: D(120), 2: D(60), 3: D(120)}, _magnets({1: [2], 3: [3]}))
    assert c13 not in w2.connections  # both magnets off: nothing holds the edges together
    w3 = _world()
    w3.step(0.0, {1: D(110), 2: D(60), 3: D(120)}, _magnets())
    assert c13 not in w3.connections  # 10° off: the edges are apart


def test_single_sided_release_needs_the_actuation_torque() -> None:
    w = _world()
    c12 = Connection(1, 1, 2, 3)
    assert not mechanics.release_allowed(D(48))
    ev = w.step(0.0, {1: D(48), 2: D(90), 3: D(90)}, _magnets({1: [1]}))
    assert c12 in w.connections and ev[0].kind == "refused"  # M_d(48°) < M_f: module 1 cannot pull free
    ev = w.step(0.1, {1: D(60), 2: D(90), 3: D(90)}, _magnets({1: [1]}))
    assert c12 not in w.connections and ev[0].kind == "released"
    # 2 and 3 rest where they were; re-holding does not re-grab an edge that is being pulled off
    before = w.frames[3].copy()
    w.step(0.2, {1: D(60), 2: D(90), 3: D(90)}, _magnets())
    assert c12 not in w.connections
    assert abs(w.frames[3] - before).max() < 1e-9


def test_one_holding_magnet_is_enough_to_latch() -> None:
    c13 = Connection(1, 2, 3, 3)
    for released in ({1: [2]}, {3: [3]}):  # one side de-energised, the other holds
        w = _world()
        ev = w.step(0.0, {1: D(120), 2: D(60), 3: D(120)}, _magnets(released))
        assert c13 in w.connections and [e.kind for e in ev] == ["latched"], released


def test_a_loop_pulled_apart_is_torn_and_its_largest_residual_is_kept() -> None:
    """The 2 x 2 block is one latched loop: one module off 90° opens it (about 2.4 mm per
    degree); the world keeps the largest residual any loop reached (the fake hardware reports
    it: how close a morph came to a tear) and tears the loop past tear_tol_mm."""
    w = World(load_fleet_file(DATA / "square_four.yaml"))
    mags = {m: [True] * 4 for m in range(1, 5)}
    assert len(w.connections) == 4
    w.step(0.0, {1: D(90), 2: D(90), 3: D(90), 4: D(90)}, mags)
    assert w.max_loop_residual_mm < 1e-6
    assert w.step(0.1, {1: D(94), 2: D(90), 3: D(90), 4: D(90)}, mags) == []
    assert 8.0 < w.max_loop_residual_mm < w.tear_tol_mm
    peak = w.max_loop_residual_mm
    w.step(0.2, {1: D(90), 2: D(90), 3: D(90), 4: D(90)}, mags)
    assert w.max_loop_residual_mm == peak  # the largest, not the last
    ev = w.step(0.3, {1: D(100), 2: D(90), 3: D(90), 4: D(90)}, mags)
    assert [e.kind for e in ev] == ["torn"] and len(w.connections) == 3
    assert w.max_loop_residual_mm > w.tear_tol_mm


def test_the_battery_drains_with_the_load_and_flags_low_voltage() -> None:
    ph = PhysicsParams(battery_capacity_ah=0.01)  # a tiny battery: minutes become seconds
    rest, busy, coil = (build_modules({1: D(90)}, {1: Calibration()}, ph, seed=1)[1] for _ in range(3))
    busy.apply(p.MsgType.SERVO_TARGET, 1, p.ServoTarget(round(busy.servo + 200000), 0))
    coil.apply(p.MsgType.MAGNET, 1, p.MagnetCmd((p.MagnetAction.RELEASE,) * 4))
    for _ in range(100):  # 1 s
        for m in (rest, busy, coil):
            m.step(0.01)
    full = ph.battery_full_v
    per_as = (ph.battery_full_v - ph.battery_empty_v) / (ph.battery_capacity_ah * 3600.0)  # V per A·s
    assert full - rest.battery_v == pytest.approx(ph.idle_current_a * 1.0 * per_as, rel=0.02)
    assert full - busy.battery_v == pytest.approx((ph.idle_current_a + ph.servo_current_a) * per_as, rel=0.05)
    assert full - coil.battery_v == pytest.approx((ph.idle_current_a + 4 * ph.coil_current_a) * per_as, rel=0.02)
    assert not rest.flags & p.FLAG_LOW_BATTERY
    assert rest.telemetry().battery_mv == round(rest.battery_v * 1000)
    while rest.battery_v >= ph.low_battery_v:
        rest.step(1.0)
    assert rest.flags & p.FLAG_LOW_BATTERY and rest.telemetry().flags & p.FLAG_LOW_BATTERY


def test_as5600_counts_are_12_bit_integers_with_the_configured_noise() -> None:
    cal = Calibration(zero_offset_count=1234, direction=-1)
    m = build_modules({1: D(100)}, {1: cal}, PhysicsParams(encoder_noise_counts=0.5), seed=5)[1]
    raws = [m.raw_count() for _ in range(4000)]
    assert all(isinstance(r, int) and 0 <= r < 4096 for r in raws)
    steps = [(-(r - 1234)) % 4096 for r in raws]  # back to counts of θ
    mean = sum(steps) / len(steps)
    sd = (sum((s - mean) ** 2 for s in steps) / len(steps)) ** 0.5
    assert mean == pytest.approx(D(100) / (2 * math.pi) * 4096, abs=0.1)
    assert 0.4 < sd < 0.75  # 0.5-count Gaussian noise plus the rounding to whole counts


def _run_physics(gw: SimGateway, seconds: float, dt: float = 0.001) -> list[p.Frame]:
    """`_run` with the modules' physics stepped alongside (as SimRunner does)."""
    out: list[p.Frame] = []
    for _ in range(round(seconds / 0.01)):
        out += _run(gw, 0.01, dt)
        for mod in gw.modules.values():
            mod.step(0.01)
    return out


def test_radio_silence_makes_a_module_hold_with_every_magnet_holding() -> None:
    """The firmware's failsafe (docs/protocol.md §6), which the fake hardware must share: no
    payload for 1 s and the module stops where it is and lets every magnet hold; the next
    payload ends it, nothing moves until a command, the next telemetry reports RADIO once."""
    gw = _gateway(2, 0.02)
    _run_physics(gw, 0.05)
    mod = gw.modules[2]
    start = mod.servo
    gw.receive(p.encode_frame(10, 2, p.ServoTarget(round(start + 1500), 300)), _now(gw))   # slow
    gw.receive(p.encode_frame(11, 2, p.MagnetCmd((p.MagnetAction.RELEASE,) + (p.MagnetAction.KEEP,) * 3)),
               _now(gw))
    _run_physics(gw, 0.5)
    assert mod.servo > start + 50 and mod.magnets == [False, True, True, True] and not mod.failsafe
    mod.online = False
    _run_physics(gw, 0.9)
    assert not mod.failsafe and mod.servo_vel > 0        # 0.9 s of silence: still going
    _run_physics(gw, 0.3)
    assert mod.failsafe and mod.failsafes == 1
    assert mod.magnets == [True] * 4 and mod.magnets_changed
    held = mod.servo_target
    assert held < start + 1500 and abs(held - mod.servo) < 40   # stopped where it was (decelerating)
    _run_physics(gw, 1.0)
    theta = mod.theta
    assert mod.servo == held and mod.servo_vel == 0.0
    assert gw.modules[1].failsafes == 0                    # the polled neighbour never noticed
    mod.online = True
    frames = _run_physics(gw, 0.2)
    tel = [f.body for f in frames if f.type == p.MsgType.TELEMETRY and f.module == 2]
    assert tel and tel[0].flags & p.FLAG_RADIO and not any(t.flags & p.FLAG_RADIO for t in tel[1:])
    assert not mod.failsafe and mod.theta == theta and mod.servo_target == held   # back: nothing moves


def test_a_module_polled_at_its_rate_never_fails_safe() -> None:
    gw = _gateway(3, 0.05)
    _run_physics(gw, 0.05)                                 # HELLO: the gateway takes commands
    gw.receive(p.encode_frame(20, 1, p.ServoTarget(round(gw.modules[1].servo + 800), 0)), _now(gw))
    _run_physics(gw, 3.0)
    assert [m.failsafes for m in gw.modules.values()] == [0, 0, 0]
    assert gw.modules[1].servo_target == round(gw.modules[1].servo)   # it reached its target


def test_with_the_failsafe_off_a_silent_module_keeps_driving_to_its_last_target() -> None:
    """failsafe_s = 0 (a fake_hardware parameter): the module the tests of a morph finished in
    an outage need; it never holds on its own, whatever the silence."""
    gw = _gateway(1, 0.02, failsafe_s=0.0)
    _run_physics(gw, 0.05)
    mod = gw.modules[1]
    target = round(mod.servo + 6000)
    gw.receive(p.encode_frame(10, 1, p.ServoTarget(target, 2000)), _now(gw))  # 3 s of travel
    _run_physics(gw, 0.1)
    mod.online = False
    _run_physics(gw, 3.5)
    assert not mod.failsafe and mod.failsafes == 0
    assert mod.servo == target
