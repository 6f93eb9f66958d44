"""Calibration, cable model and the θ loop, closed against the simulated module physics (no ROS)."""
from __future__ import annotations

import math
import random

import pytest

from rhomorph_kinematics.constants import THETA_MAX, THETA_MIN
from rhomorph_kinematics.mechanics import CableModel, cable_length_mm

from rhomorph_driver import protocol as p
from rhomorph_driver.control import Calibration, ThetaController, validate_theta_target
from rhomorph_driver.errors import CalibrationError, CommandRejectedError
from rhomorph_driver.fake.sim import PhysicsParams, SimModule

D = math.radians


def test_cable_model_matches_the_geometry_and_inverts() -> None:
    m = CableModel()
    assert cable_length_mm(math.pi / 2) == pytest.approx(4 * 140 * math.cos(math.pi / 4))
    assert m.counts(math.pi / 2) == pytest.approx(0.0)
    for deg in (45, 60, 90, 120, 135):
        assert m.theta(m.counts(D(deg))) == pytest.approx(D(deg), abs=1e-9)
    # full range of θ: the cable shortens by ~303 mm, ~19,800 servo counts (winch 5 mm, Z2/Z1 = 2)
    span = m.counts(THETA_MAX) - m.counts(THETA_MIN)
    assert 19000 < span < 20500
    h = 1e-6
    assert m.counts_per_rad(1.2) == pytest.approx((m.counts(1.2 + h) - m.counts(1.2 - h)) / (2 * h), rel=1e-5)


def test_calibration_round_trips_in_both_directions() -> None:
    for cal in (Calibration(), Calibration(1000, -1), Calibration(3900, 1)):
        for deg in (45.0, 90.0, 135.0):
            assert cal.theta(cal.raw(D(deg))) == pytest.approx(D(deg), abs=2 * math.pi / 4096)
    assert Calibration(0, 1).raw(D(90)) == 1024
    assert Calibration(1000, -1).raw(D(90)) == (1000 - 1024) % 4096
    # count -> angle from the counts_per_turn parameter (e.g. an encoder read at 10 bits)
    ten_bit = Calibration(100, -1, counts_per_turn=1024)
    assert ten_bit.raw(D(90)) == (100 - 256) % 1024
    assert ten_bit.theta((100 - 256) % 1024) == pytest.approx(D(90))
    assert ten_bit.theta(ten_bit.raw(D(121))) == pytest.approx(D(121), abs=2 * math.pi / 1024)


def test_bad_calibration_is_refused() -> None:
    with pytest.raises(CalibrationError, match="direction"):
        Calibration(0, 0)
    with pytest.raises(CalibrationError, match="zero_offset_count"):
        Calibration(5000, 1)
    with pytest.raises(CalibrationError, match="counts_per_turn"):
        Calibration(0, 1, counts_per_turn=0)
    with pytest.raises(CalibrationError, match="zero_offset_count"):
        Calibration(1024, 1, counts_per_turn=1024)  # the offset must be a count of that encoder


@pytest.mark.parametrize("theta", [D(44.9), D(135.1), math.nan, math.inf])
def test_targets_outside_the_range_are_refused(theta: float) -> None:
    with pytest.raises(CommandRejectedError):
        validate_theta_target(theta)


def _closed_loop(targets: list[float], slack: float = 1500.0, seed: int = 3, cal: Calibration | None = None,
                 period: float = 0.02) -> list[tuple[float, float, float]]:
    """Drive a simulated module through `targets`; return (target, true θ, measured θ) at each settle."""
    cal = cal or Calibration()
    mod = SimModule(1, D(90), cal, PhysicsParams(slack_counts=slack), random.Random(seed), servo_zero=12345.0)
    ctl = ThetaController()
    t = 0.0
    results = []
    seq = 0
    for target in targets:
        tel = mod.telemetry()
        cmd = ctl.start(target, cal.theta(tel.raw_count), tel.servo_position, t)
        seq += 1
        mod.apply(p.MsgType.SERVO_TARGET, seq, p.ServoTarget(cmd))
        settled_for = 0
        for _ in range(int(15 / period)):
            for _ in range(int(period / 0.004)):
                mod.step(0.004)
            t += period
            tel = mod.telemetry()
            new = ctl.update(cal.theta(tel.raw_count), tel.servo_position, tel.servo_target, t)
            if new is not None:
                seq += 1
                mod.apply(p.MsgType.SERVO_TARGET, seq, p.ServoTarget(new))
                settled_for = 0
            settled_for = settled_for + 1 if ctl.reached and tel.servo_position == tel.servo_target else 0
            if settled_for >= 10:
                break
        results.append((target, mod.theta, cal.theta(tel.raw_count)))
        assert not ctl.failed, ctl.failed
    return results


def test_loop_reaches_targets_forward_and_reverse_despite_the_slack() -> None:
    targets = [D(120), D(60), D(61), D(134.5), D(45.5), D(100), D(99.5)]
    for target, true_theta, _ in _closed_loop(targets, cal=Calibration(1000, -1)):
        assert abs(true_theta - target) <= D(0.5), (math.degrees(target), math.degrees(true_theta))


def test_feed_forward_alone_misses_by_the_slack() -> None:
    """Without corrections the servo position cannot give θ: reverse after forward is off by degrees."""
    mod = SimModule(1, D(90), Calibration(), PhysicsParams(), random.Random(1), servo_zero=0.0)
    model = CableModel()
    for target in (D(120), D(80)):
        mod.apply(p.MsgType.SERVO_TARGET, int(math.degrees(target)), p.ServoTarget(round(model.counts(target))))
        for _ in range(2000):
            mod.step(0.004)
    assert abs(mod.theta - D(80)) > D(1.5)


def test_reaim_learns_the_real_winch_and_arrives_without_stop_and_go() -> None:
    """The simulated winch is 2 % larger than the nominal 5 mm: the controller measures the
    servo counts per model count while the servo still travels, re-aims, and remembers it.
    Afterwards moves land within the tolerance on the first stroke (no settle-and-correct)."""
    cal = Calibration()
    mod = SimModule(1, D(90), cal, PhysicsParams(), random.Random(5), servo_zero=0.0)
    assert mod.physics.winch_radius_mm == pytest.approx(5.1)
    ctl = ThetaController()
    t, seq = 0.0, 0
    per_move = []
    for target in (D(120), D(90), D(125), D(60), D(100)):
        tel = mod.telemetry()
        seq += 1
        mod.apply(p.MsgType.SERVO_TARGET, seq, p.ServoTarget(ctl.start(target, cal.theta(tel.raw_count),
                                                                        tel.servo_position, t)))
        overshoot = 0.0
        for _ in range(int(6 / 0.02)):
            for _ in range(5):
                mod.step(0.004)
            t += 0.02
            tel = mod.telemetry()
            overshoot = max(overshoot, (mod.theta - target) * (1 if ctl._dir > 0 else -1))
            new = ctl.update(cal.theta(tel.raw_count), tel.servo_position, tel.servo_target, t)
            if new is not None:
                seq += 1
                mod.apply(p.MsgType.SERVO_TARGET, seq, p.ServoTarget(new))
            if tel.servo_position == tel.servo_target and mod.servo_vel == 0.0 and ctl.reached:
                break
        per_move.append((ctl.corrections, ctl.reaims, abs(mod.theta - target), overshoot))
    assert ctl.scale == pytest.approx(5.0 / 5.1, rel=0.01)  # the learned winch ratio
    assert per_move[0][1] >= 1  # the first move re-aimed in flight
    for corrections, _, error, overshoot in per_move:
        assert corrections == 0, per_move  # never stopped to correct
        assert error <= D(0.5) and overshoot <= D(0.5), per_move


def _drive(mod: SimModule, ctl: ThetaController, cal: Calibration, cmd: int, t: float, seconds: float,
           seq: list[int], until_servo: float | None = None) -> tuple[float, float]:
    """Apply servo target `cmd`, run the θ loop for `seconds` (or until the servo has run
    `until_servo` counts); returns (t, the largest θ seen)."""
    seq[0] += 1
    mod.apply(p.MsgType.SERVO_TARGET, seq[0], p.ServoTarget(cmd))
    start, peak = mod.servo, mod.theta
    for _ in range(int(seconds / 0.02)):
        for _ in range(5):
            mod.step(0.004)
        t += 0.02
        peak = max(peak, mod.theta)
        tel = mod.telemetry()
        if until_servo is not None and abs(tel.servo_position - start) >= until_servo:
            ctl.update(cal.theta(tel.raw_count), tel.servo_position, tel.servo_target, t)
            return t, peak
        new = ctl.update(cal.theta(tel.raw_count), tel.servo_position, tel.servo_target, t)
        if new is not None:
            seq[0] += 1
            mod.apply(p.MsgType.SERVO_TARGET, seq[0], p.ServoTarget(new))
    return t, peak


def test_a_target_that_arrives_while_the_servo_is_inside_the_slack_takes_up_only_what_is_left() -> None:
    """A new target while a reversing servo move is still inside the cable slack (the planner
    moved on within its tolerance while the driver corrected an overshoot, then the next
    phase's command came): the controller counted a whole slack again from the last direction
    alone, and the servo wound 1200 counts too far: θ ran 10° past a 0.5° step, alone, in a
    latched loop. It follows the servo through the slack (the backlash) instead."""
    cal = Calibration()
    mod = SimModule(1, D(90), cal, PhysicsParams(), random.Random(7), servo_zero=0.0)
    ctl = ThetaController()
    seq = [0]
    tel = mod.telemetry()
    t, _ = _drive(mod, ctl, cal, ctl.start(D(100), cal.theta(tel.raw_count), tel.servo_position, 0.0),
                  0.0, 6.0, seq)
    assert abs(mod.theta - D(100)) < D(0.5)
    tel = mod.telemetry()
    # a reversal (the whole slack first), interrupted 300 counts in: θ has not moved yet
    t, _ = _drive(mod, ctl, cal, ctl.start(D(99), cal.theta(tel.raw_count), tel.servo_position, t),
                  t, 3.0, seq, until_servo=300)
    assert abs(mod.theta - D(100)) < D(0.5)
    tel = mod.telemetry()
    before = mod.theta
    _, peak = _drive(mod, ctl, cal, ctl.start(before + D(0.5), cal.theta(tel.raw_count), tel.servo_position, t),
                     t, 3.0, seq)
    assert peak - before < D(1.0), math.degrees(peak - before)
