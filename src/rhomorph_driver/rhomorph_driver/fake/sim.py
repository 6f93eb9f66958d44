"""Simulated radio gateway(s) and RhoMorph modules that speak the real wire protocol (pure, no rclpy).

Time is an explicit argument (seconds, any monotonic origin). Physics per module: a position
servo with speed and acceleration limits winding the cable (servo counts, 4096 per turn),
cable slack modelled as backlash of `slack_counts` between servo and cable, θ from the
cable geometry (diagonal L = 4a cos(θ/2), winch radius, Z2/Z1), AS5600 12-bit quantisation
plus Gaussian noise, four normally-on electromagnets, a draining 12 V battery. Radio per
gateway: one nRF24 shared by its modules, at most `radio_packets_per_s` ACKed exchanges per
second (one slot each, including auto-retries), the gateway polls every module and the
module's ACK payload carries its telemetry; loss per packet, bounded auto-retries,
extra latency. Geometry (which edges latch, which releases succeed) lives in `world`.
"""
from __future__ import annotations

import math
import random
from collections import OrderedDict, deque
from dataclasses import dataclass, field

from rhomorph_kinematics.constants import THETA_MAX, THETA_MIN
from rhomorph_kinematics.mechanics import CableModel

from .. import protocol as p
from ..control import Calibration
from ..errors import SimulationError


@dataclass
class PhysicsParams:
    """Module physics (Table II defaults); speeds in servo counts/s, accelerations in counts/s²."""

    servo_speed_counts_s: float = 13500.0  # ≈ 60°/s of θ at θ = 90°
    servo_accel_counts_s2: float = 40000.0
    slack_counts: float = 1500.0
    winch_radius_mm: float = 5.0 * 1.02  # the real winch differs from the nominal 5 mm by 2 %
    encoder_noise_counts: float = 0.5
    battery_capacity_ah: float = 2.0
    battery_full_v: float = 12.6
    battery_empty_v: float = 10.5
    idle_current_a: float = 0.15
    servo_current_a: float = 1.2
    coil_current_a: float = 0.5
    low_battery_v: float = 11.1


@dataclass
class RadioParams:
    """Radio model of one gateway: capacity, loss per packet (each direction), retries, latency [s]."""

    packets_per_s: float = 1200.0
    loss_rate: float = 0.0
    command_retries: int = 5  # nRF24 ARC for command payloads
    poll_retries: int = 1  # ARC for polls (telemetry is periodic, a lost one is replaced)
    latency_s: float = 0.001
    telemetry_period_s: float = 0.02
    queue_slots: int = 3
    baud: int = 1000000
    reset_delay_s: float = 0.3  # Nano bootloader after the DTR reset (real: ~1.6 s)
    status_period_s: float = 1.0
    corrupt_rate: float = 0.0  # per byte gateway -> PC, XOR with a random non-zero value
    garbage_bytes_per_s: float = 0.0  # random bytes inserted into the gateway -> PC stream
    rx_corrupt_rate: float = 0.0  # per byte PC -> gateway


# The module firmware's radio-silence failsafe (RM_MOD_FAILSAFE_MS, docs/protocol.md §6): no
# payload at all (no poll, no command) for this long and the module holds θ, every magnet holding
FAILSAFE_S = 1.0


@dataclass
class SimModule:
    """One module's true state; `theta` [rad], `servo` / `cable` [servo counts], magnets True = holding."""

    module_id: int
    theta: float
    calibration: Calibration
    physics: PhysicsParams
    rng: random.Random
    servo_zero: float = 0.0
    magnets: list[bool] = field(default_factory=lambda: [True] * 4)
    online: bool = True
    sequence: int = 0
    last_command_seq: int = 0
    duplicates: int = 0
    commands_applied: int = 0
    _flags: int = 0
    _battery_v: float = 12.6
    _charge_as: float = 0.0
    _idle_s: float = 0.0  # time at rest whose battery drain is not integrated yet [s]
    _recent: deque[int] = field(default_factory=lambda: deque(maxlen=16))
    theta_limit_hit: bool = False
    magnets_changed: bool = False  # a command switched a magnet (the world steps at once)
    # radio silence [s] after which the module holds as the firmware does (0 = never: a module
    # that keeps driving to its last target, for tests of what happens then)
    failsafe_s: float = FAILSAFE_S
    failsafe: bool = False  # in the failsafe now: holding θ, every coil off
    failsafes: int = 0  # how often it entered the failsafe
    _silence_s: float = 0.0  # since the last payload that reached this module [s]
    _radio_fault: bool = False  # the next telemetry reports RADIO (a failsafe ran)

    def __post_init__(self) -> None:
        self.model = CableModel(winch_radius_mm=self.physics.winch_radius_mm)
        self.cable = self.model.counts(self.theta)
        self.servo = self.cable + self.servo_zero
        self.servo_target = self.servo
        self.servo_vel = 0.0
        self.speed = self.physics.servo_speed_counts_s
        self._battery_v = self.physics.battery_full_v
        self.blocked: int = 0  # +1 / -1: θ may not move in this direction (loop constraint), 0 free
        self._cable_lo = self.model.counts(THETA_MIN)
        self._cable_hi = self.model.counts(THETA_MAX)

    @property
    def battery_v(self) -> float:
        """Battery voltage now [V]."""
        self._settle_idle()
        return self._battery_v

    @property
    def flags(self) -> int:
        """FLAG_* bits now (servo stall, low battery)."""
        self._settle_idle()
        return self._flags

    # ------------------------------------------------------------ commands
    def apply(self, mtype: p.MsgType, seq: int, body: p.Body) -> bool:
        """Apply a command delivered over the radio; False if `seq` was already applied (duplicate)."""
        self.heard()
        if seq in self._recent:
            self.duplicates += 1
            return False
        self._settle_idle()  # the drain at rest so far, with the coils as they were
        self._recent.append(seq)
        self.last_command_seq = seq
        self.commands_applied += 1
        if isinstance(body, p.ServoTarget):
            self.servo_target = float(body.position)
            self.speed = float(body.max_speed) if body.max_speed else self.physics.servo_speed_counts_s
            self.speed = min(self.speed, self.physics.servo_speed_counts_s)
        elif isinstance(body, p.ServoHold):
            # "stop where you are": the servo position measured now becomes the target
            self.servo_target = float(round(self.servo))
        elif isinstance(body, p.MagnetCmd):
            before = list(self.magnets)
            for k, act in enumerate(body.actions):
                if act == p.MagnetAction.HOLD:
                    self.magnets[k] = True
                elif act == p.MagnetAction.RELEASE:
                    self.magnets[k] = False
            self.magnets_changed = self.magnets_changed or self.magnets != before
        return True

    def heard(self) -> None:
        """A payload (poll or command) reached this module over the radio: the gateway is there."""
        self._silence_s = 0.0
        self.failsafe = False

    def _enter_failsafe(self) -> None:
        """As the firmware: the servo holds where it is measured, every coil off (every magnet
        holds); it never releases a magnet on its own."""
        self._settle_idle()  # the drain so far, with the coils as they were
        self.failsafe = True
        self.failsafes += 1
        self._radio_fault = True
        if self.servo != self.servo_target or self.servo_vel != 0.0:
            self.servo_target = float(round(self.servo))
        if not all(self.magnets):
            self.magnets = [True] * 4
            self.magnets_changed = True

    # ------------------------------------------------------------ physics
    def step(self, dt: float) -> None:
        """Advance servo, cable (with slack), θ and battery by dt [s]; the radio-silence failsafe."""
        ph = self.physics
        if self.failsafe_s > 0.0 and not self.failsafe:
            self._silence_s += dt
            if self._silence_s > self.failsafe_s:
                self._enter_failsafe()
        if self.servo == self.servo_target and self.servo_vel == 0.0 and not self._flags & p.FLAG_SERVO_STALL:
            # at rest nothing moves and the current is constant (idle + coils: a magnet only
            # switches in apply): the drain is integrated once, when it is read or ends
            self._idle_s += dt
            return
        self._settle_idle()
        d = self.servo_target - self.servo
        vmax = self.speed
        v_des = math.copysign(min(vmax, math.sqrt(2.0 * ph.servo_accel_counts_s2 * abs(d))), d)
        dv = max(-ph.servo_accel_counts_s2 * dt, min(ph.servo_accel_counts_s2 * dt, v_des - self.servo_vel))
        self.servo_vel += dv
        new_servo = self.servo + self.servo_vel * dt
        if (d > 0 and new_servo > self.servo_target) or (d < 0 and new_servo < self.servo_target) or abs(d) < 0.5:
            new_servo = self.servo_target
            self.servo_vel = 0.0
        # backlash: the cable only moves once the slack is taken up
        half = ph.slack_counts / 2.0
        rel = new_servo - self.servo_zero
        cable = self.cable
        if rel - cable > half:
            cable = rel - half
        elif cable - rel > half:
            cable = rel + half
        lo, hi = self._cable_lo, self._cable_hi
        if self.blocked > 0:
            hi = min(hi, self.cable)
        elif self.blocked < 0:
            lo = max(lo, self.cable)
        stalled = False
        if cable > hi or cable < lo:
            cable = min(hi, max(lo, cable))
            # the servo cannot wind past the stop: it stalls against the taut cable
            new_servo = self.servo_zero + cable + (half if rel > cable else -half)
            self.servo_vel = 0.0
            stalled = abs(self.servo_target - new_servo) > 1.0
        moving = abs(new_servo - self.servo) > 1e-6
        self.servo = new_servo
        self.cable = cable
        self.theta = self.model.theta(cable)
        self._flags = (self._flags & ~p.FLAG_SERVO_STALL) | (p.FLAG_SERVO_STALL if stalled else 0)
        self._drain(dt, moving or stalled)

    def _settle_idle(self) -> None:
        if self._idle_s:
            dt, self._idle_s = self._idle_s, 0.0
            self._drain(dt, False)

    def _drain(self, dt: float, servo_on: bool) -> None:
        ph = self.physics
        current = ph.idle_current_a + (ph.servo_current_a if servo_on else 0.0)
        current += ph.coil_current_a * sum(1 for m in self.magnets if not m)
        self._charge_as += current * dt
        frac = min(1.0, self._charge_as / (ph.battery_capacity_ah * 3600.0))
        self._battery_v = ph.battery_full_v - (ph.battery_full_v - ph.battery_empty_v) * frac
        low = self._battery_v < ph.low_battery_v
        self._flags = (self._flags & ~p.FLAG_LOW_BATTERY) | (p.FLAG_LOW_BATTERY if low else 0)

    def raw_count(self) -> int:
        """AS5600 reading: 12-bit quantised θ plus noise, through this module's calibration."""
        noisy = self.theta + self.rng.gauss(0.0, self.physics.encoder_noise_counts) * 2 * math.pi / 4096
        return self.calibration.raw(noisy)

    def telemetry(self) -> p.Telemetry:
        """The telemetry this module loads into its next ACK payload (increments its sequence);
        it goes out only with the ACK of a payload that reached the module (heard)."""
        self.heard()
        self.sequence = (self.sequence + 1) & 0xFFFFFFFF
        flags = self.flags | (p.FLAG_RADIO if self._radio_fault else 0)
        self._radio_fault = False  # reported once, like the firmware's latched RADIO
        return p.Telemetry(self.sequence, self.raw_count(), round(self.servo), round(self.servo_target),
                           sum(1 << k for k, m in enumerate(self.magnets) if m),
                           max(0, min(0xFFFF, round(self.battery_v * 1000))), flags,
                           self.last_command_seq)


@dataclass
class _RadioStats:
    sent: int = 0
    acked: int = 0
    retries: int = 0
    lost: int = 0
    duplicates: int = 0


@dataclass
class _Queued:
    frame: p.Frame
    arrival: float
    attempts: int = 0


class SimGateway:
    """A simulated gateway: serial bytes in/out through `receive`/`transmit`, radio slots in `advance`."""

    FIRMWARE_ID = "SIMGW1.1"  # 1.1: the HELLO identity block

    def __init__(self, name: str, modules: dict[int, SimModule], radio: RadioParams, rng: random.Random,
                 gateway_id: str | None = None, session: int = p.SESSION_NONE) -> None:
        """`gateway_id` (default: the name) and `session`: HELLO's identity block; set
        `legacy_hello` to model an older gateway whose HELLO has none."""
        self.name = name
        self.gateway_id = gateway_id or name
        self.session = session
        self.legacy_hello = False  # True: HELLO without the identity block (older firmware)
        self.modules = modules
        self.radio = radio
        self.rng = rng
        self.is_open = False
        self.ready = False
        self._rx_dropped_base = 0
        self._decoder = p.Decoder(accept=p.PC_TO_GATEWAY)
        self._tx: deque[tuple[float, bytes, bool]] = deque()  # (due, bytes, a reply the PC waits for)
        self._tx_budget = 0.0
        self._tx_last = 0.0
        self._tx_resume = 0.0  # when the UART's pacing lets the frame at the head out
        self._garbage_debt = 0.0
        self._queue: deque[_Queued] = deque()
        self._done: OrderedDict[tuple[int, int], None] = OrderedDict()
        self._stats = {m: _RadioStats() for m in modules}
        self._period = {m: radio.telemetry_period_s for m in modules}
        self._next_poll = {m: 0.0 for m in modules}
        self._slot_t = 0.0  # the next radio slot to simulate (jumps ahead over idle time to the next poll)
        self._free_at = 0.0  # when the slot in use ends
        self._busy: deque[float] = deque()
        self._seq = 0
        self._boot_at = 0.0
        self._next_status = 0.0
        self._start = 0.0
        # counters for tests and the bench
        self.commands_received = 0       # SERVO_TARGET / SERVO_HOLD / MAGNET
        self.rate_commands_received = 0  # TELEMETRY_RATE
        self.pings_received = 0
        self.queue_overflows = 0
        self.rx_bytes = 0
        self.tx_bytes = 0
        self.busy_slots_total = 0
        self.telemetry_sent = {m: 0 for m in modules}

    # ------------------------------------------------------------ serial side
    def open(self, now: float) -> None:
        """The PC opened the port: DTR resets the Nano; HELLO follows after the boot delay."""
        self.is_open = True
        self.ready = False
        self._boot_at = now + self.radio.reset_delay_s
        self._tx.clear()
        self._queue.clear()
        self._rx_dropped_base += self._decoder.stats.dropped
        self._decoder = p.Decoder(accept=p.PC_TO_GATEWAY)
        self._period = {m: self.radio.telemetry_period_s for m in self.modules}  # RAM is gone: defaults
        self._done.clear()
        self._start = now

    def close(self) -> None:
        """The PC closed the port (or the USB cable was pulled): the gateway stops."""
        self.is_open = False
        self.ready = False
        self._tx.clear()
        self._queue.clear()

    def _emit(self, now: float, module: int, body: p.Body, seq: int | None = None) -> None:
        if seq is None:
            self._seq = (self._seq + 1) & 0xFFFF
            seq = self._seq
        self._tx.append((now, p.encode_frame(seq, module, body), isinstance(body, _REPLIES)))

    def _hello(self, now: float, reason: p.HelloReason, seq: int = 0) -> None:
        self._tx.append((now, b"\x00", True))
        self._emit(now, 0, p.Hello(p.PROTOCOL_VERSION, reason, self.FIRMWARE_ID,
                                   round(self.radio.packets_per_s), self.radio.queue_slots,
                                   tuple(sorted(self.modules)),
                                   None if self.legacy_hello else self.gateway_id, self.session), seq)

    def receive(self, data: bytes, now: float) -> None:
        """Bytes from the PC arrived on the gateway's UART."""
        if not self.is_open or not self.ready:
            return  # the bootloader swallows what arrives during the reset
        if self.radio.rx_corrupt_rate > 0:
            data = _corrupt(data, self.radio.rx_corrupt_rate, self.rng)
        self.rx_bytes += len(data)
        for frame in self._decoder.feed(data):
            self._handle(frame, now)

    def _handle(self, frame: p.Frame, now: float) -> None:
        if frame.type == p.MsgType.PING:
            self.pings_received += 1
            self._hello(now, p.HelloReason.PING, frame.seq)
            return
        if frame.type == p.MsgType.TELEMETRY_RATE:
            self.rate_commands_received += 1
            assert isinstance(frame.body, p.TelemetryRate)
            targets = list(self.modules) if frame.module == p.BROADCAST_MODULE else [frame.module]
            if any(t not in self.modules for t in targets):
                self._emit(now, frame.module, p.Nack(p.NackReason.UNKNOWN_MODULE), frame.seq)
                return
            for t in targets:
                self._period[t] = frame.body.period_ms / 1000.0
            self._emit(now, frame.module, p.Ack(0), frame.seq)
            return
        # SERVO_TARGET / SERVO_HOLD / MAGNET: over the radio
        self.commands_received += 1
        if frame.module not in self.modules:
            self._emit(now, frame.module, p.Nack(p.NackReason.UNKNOWN_MODULE), frame.seq)
            return
        if (frame.module, frame.seq) in self._done:
            self._emit(now, frame.module, p.Ack(0), frame.seq)  # the PC resent after losing our ACK
            self._stats[frame.module].duplicates += 1
            return
        if any(q.frame.seq == frame.seq and q.frame.module == frame.module for q in self._queue):
            return
        if len(self._queue) >= self.radio.queue_slots:
            self.queue_overflows += 1
            self._emit(now, frame.module, p.Nack(p.NackReason.QUEUE_FULL), frame.seq)
            return
        if not self._queue:
            # an idle radio sends a command at once, as the firmware does (rm_gw_next_radio: a
            # queued command first, whenever a slot is free), not at the next poll's time
            self._slot_t = min(self._slot_t, max(now, self._free_at))
        self._queue.append(_Queued(frame, now))

    def transmit(self, now: float) -> bytes:
        """Bytes the gateway's UART sends to the PC by `now` (paced at baud / 10 bytes per second)."""
        if not self.is_open:
            return b""
        dt = max(0.0, now - self._tx_last)
        self._tx_budget = min(self._tx_budget + dt * self.radio.baud / 10.0, 4096.0)
        self._tx_last = now
        out = bytearray()
        while self._tx and self._tx[0][0] <= now:
            need = len(self._tx[0][1]) + 1
            if need > self._tx_budget:
                self._tx_resume = now + (need - self._tx_budget) / (self.radio.baud / 10.0)
                break
            _, chunk, _ = self._tx.popleft()
            if not out:
                out.append(0)  # a delimiter opens every burst: noise on the idle line cannot merge into it
                self._tx_budget -= 1
            self._tx_budget -= len(chunk)
            out += chunk
        if self.radio.garbage_bytes_per_s > 0:
            # line noise: bursts of ~4 random bytes (Poisson in time), at a random place in the output
            self._garbage_debt += dt * self.radio.garbage_bytes_per_s / 4.0
            while self._garbage_debt >= 1.0 or (self._garbage_debt > 0 and self.rng.random() < self._garbage_debt):
                self._garbage_debt -= 1.0
                burst = bytes(self.rng.randrange(256) for _ in range(self.rng.randint(1, 7)))
                at = self.rng.randint(0, len(out))
                out[at:at] = burst
        if self.radio.corrupt_rate > 0:
            out = bytearray(_corrupt(bytes(out), self.radio.corrupt_rate, self.rng))
        self.tx_bytes += len(out)
        return bytes(out)

    def next_due(self) -> float:
        """When this gateway next has something the PC is waiting for [s, the time base of `now`;
        inf: nothing]: the HELLO after the boot delay, a queued command's radio slot, a reply
        (ACK, NACK, HELLO) due on the wire. The runner sleeps until then (or until bytes arrive,
        or its longest wait): a reply leaves when it is due, not at the next periodic pass, while
        telemetry is still sent in batches."""
        if not self.is_open:
            return math.inf
        if not self.ready:
            return self._boot_at
        due = math.inf
        if self._queue:
            due = max(self._slot_t, self._queue[0].arrival)
        for t, _, reply in self._tx:  # a few frames: those of the last radio latency
            if reply:
                due = min(due, max(t, self._tx_resume))
                break
        return due

    @property
    def rx_dropped(self) -> int:
        """Serial frames from the PC dropped by the gateway's decoder since creation."""
        return self._rx_dropped_base + self._decoder.stats.dropped

    # ------------------------------------------------------------ radio side
    def utilisation(self, now: float) -> float:
        """Fraction of radio slots used over the last second."""
        while self._busy and self._busy[0] < now - 1.0:
            self._busy.popleft()
        return len(self._busy) / self.radio.packets_per_s

    def _exchange(self, module: SimModule) -> tuple[bool, bool]:
        """One radio attempt: (payload reached the module, ACK + its payload came back)."""
        if not module.online:
            return False, False
        loss = self.radio.loss_rate
        there = self.rng.random() >= loss
        back = there and self.rng.random() >= loss
        if there:
            module.heard()
        return there, back

    def advance(self, now: float) -> None:
        """Run the radio slots up to `now`; emit HELLO after boot and GATEWAY_STATUS periodically."""
        if not self.is_open:
            self._slot_t = now
            return
        if not self.ready:
            if now < self._boot_at:
                self._slot_t = now
                return
            self.ready = True
            self._hello(now, p.HelloReason.RESET)
            self._next_status = now + self.radio.status_period_s
            for m in self._next_poll:
                self._next_poll[m] = now
            self._slot_t = now
        slot = 1.0 / self.radio.packets_per_s
        while self._slot_t <= now:
            s = self._slot_t
            if self._queue and self._queue[0].arrival <= s:
                self._command_slot(s)
                continue
            due = [(t, m) for m, t in self._next_poll.items() if self._period[m] > 0]
            if not due:
                self._slot_t = now + slot
                break
            t_next, m = min(due)
            if t_next > s:
                nxt = t_next
                if self._queue:
                    nxt = min(nxt, self._queue[0].arrival)
                self._slot_t = max(s + 1e-9, nxt)
                continue
            self._poll_slot(s, m)
        if now >= self._next_status:
            self._next_status = now + self.radio.status_period_s
            self._emit(now, 0, p.GatewayStatus(round((now - self._start) * 1000) & 0xFFFFFFFF,
                                               min(1000, round(self.utilisation(now) * 1000)),
                                               round(self.radio.packets_per_s),
                                               min(0xFFFF, self._decoder.stats.dropped), len(self._queue)))
            for mid, st in self._stats.items():
                self._emit(now, mid, p.ModuleStatus(st.sent, st.acked, st.retries, st.lost, st.duplicates))

    def _use_slot(self, s: float) -> None:
        self._busy.append(s)
        self.busy_slots_total += 1
        self._slot_t = self._free_at = s + 1.0 / self.radio.packets_per_s

    def _command_slot(self, s: float) -> None:
        q = self._queue[0]
        mod = self.modules[q.frame.module]
        st = self._stats[q.frame.module]
        if q.attempts == 0:
            st.sent += 1
        else:
            st.retries += 1
        q.attempts += 1
        attempts = q.attempts
        self._use_slot(s)
        there, back = self._exchange(mod)
        if there:
            if not mod.apply(q.frame.type, q.frame.seq, q.frame.body):
                st.duplicates += 1
        if back:
            st.acked += 1
            self._queue.popleft()
            self._done[(q.frame.module, q.frame.seq)] = None
            while len(self._done) > 64:
                self._done.popitem(last=False)
            t = s + self.radio.latency_s
            self._emit(t, q.frame.module, p.Ack(attempts), q.frame.seq)
            self._emit_telemetry(t, mod)
        elif attempts > self.radio.command_retries:
            st.lost += 1
            self._queue.popleft()
            self._emit(s + self.radio.latency_s, q.frame.module, p.Nack(p.NackReason.RADIO_LOST), q.frame.seq)

    def _poll_slot(self, s: float, mid: int) -> None:
        mod = self.modules[mid]
        st = self._stats[mid]
        period = self._period[mid]
        # earliest-due first; at most one period of debt, so an overloaded radio is shared round robin
        self._next_poll[mid] = max(self._next_poll[mid] + period, s - period)
        st.sent += 1
        for attempt in range(self.radio.poll_retries + 1):
            if attempt:
                st.retries += 1
                self._use_slot(self._slot_t)
            else:
                self._use_slot(s)
            _, back = self._exchange(mod)
            if back:
                st.acked += 1
                self._emit_telemetry(s + self.radio.latency_s, mod)
                return
        st.lost += 1

    def _emit_telemetry(self, t: float, mod: SimModule) -> None:
        self.telemetry_sent[mod.module_id] += 1
        self._emit(t, mod.module_id, mod.telemetry())


_REPLIES = (p.Ack, p.Nack, p.Hello)  # frames the PC waits for (its command window, its handshake)


def _corrupt(data: bytes, rate: float, rng: random.Random) -> bytes:
    """Flip bytes of `data` with probability `rate` each (XOR with a random non-zero value)."""
    if not data:
        return data
    out = bytearray(data)
    for i in range(len(out)):
        if rng.random() < rate:
            out[i] ^= rng.randrange(1, 256)
    return bytes(out)


def build_modules(thetas: dict[int, float], calibrations: dict[int, Calibration], physics: PhysicsParams,
                  seed: int = 0, failsafe_s: float = FAILSAFE_S) -> dict[int, SimModule]:
    """Create the simulated modules at their initial θ [rad]; each servo has its own arbitrary
    zero; `failsafe_s`: their radio-silence failsafe (0 = off)."""
    rng = random.Random(seed)
    mods: dict[int, SimModule] = {}
    for mid, th in sorted(thetas.items()):
        if not THETA_MIN - 1e-9 <= th <= THETA_MAX + 1e-9:
            raise SimulationError(f"module {mid}: initial θ {math.degrees(th):.1f}° outside [45°, 135°]")
        mods[mid] = SimModule(mid, th, calibrations.get(mid, Calibration()), physics,
                              random.Random(rng.randrange(2 ** 31)),
                              servo_zero=float(rng.randrange(-30000, 30000)), failsafe_s=failsafe_s)
    return mods
