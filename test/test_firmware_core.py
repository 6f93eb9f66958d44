"""The firmware's portable C core (firmware/core), built for the host and driven through ctypes:
the protocol document's test vectors, fuzzed frames against the Python decoder, the gateway's
command window, duplicate table, polling schedule and counters, the module's duplicate rule,
commands, faults and radio-silence failsafe. The same C is what the AVR build compiles."""
from __future__ import annotations

import random
import re
import struct
import sys


from ros_testing import WORKSPACE

sys.path.insert(0, str(WORKSPACE / "firmware" / "host"))
import rmcore  # noqa: E402
from rhomorph_driver import protocol as p  # noqa: E402

DOC = WORKSPACE / "docs" / "protocol.md"
GW_TYPES = bytes([0x01, 0x10, 0x11, 0x12, 0x13])   # what the gateway accepts from the PC


def vectors() -> list[tuple[str, bytes, bytes]]:
    """(title, raw, wire) of every test vector in docs/protocol.md §9."""
    text = DOC.read_text().split("## 9. Test vectors", 1)[1]
    out = []
    for m in re.finditer(r"^(\S.*)\n\s+raw : ([0-9A-F ]+)\n\s+wire: ([0-9A-F ]+)$", text, re.M):
        out.append((m.group(1), bytes.fromhex(m.group(2)), bytes.fromhex(m.group(3))))
    return out


def test_document_vectors_encode_and_decode() -> None:
    vs = vectors()
    assert len(vs) >= 8, "the test vectors of docs/protocol.md §9 were not found"
    L = rmcore.lib()
    assert L.rm_crc16(b"123456789", 9, 0xFFFF) == 0x29B1
    for title, raw, wire in vs:
        ver, typ, plen, seq, module = struct.unpack_from("<BBBHH", raw)
        payload = raw[7:7 + plen]
        out = bytes(300)
        n = L.rm_frame_encode(typ, seq, module, payload, plen, out)
        assert out[:n] == wire[1:], title            # the wire bytes, after the leading 0x00
        enc = bytes(300)
        assert out[:L.rm_cobs_encode(raw, len(raw), enc)] == enc[:len(wire) - 2] == wire[1:-1], title
        frames = rmcore.Decoder().feed(wire)
        assert frames == [(typ, seq, module, payload)], title


def test_cobs_matches_the_python_codec_on_random_data() -> None:
    L = rmcore.lib()
    rng = random.Random(16)
    cases = [b"", b"\0", b"\0\0", bytes(range(1, 255)), bytes(range(1, 255)) + b"\0", b"\1" * 300]
    cases += [bytes(rng.choice([0, rng.randrange(256)]) for _ in range(rng.randrange(1, 400)))
              for _ in range(300)]
    for data in cases:
        out = bytes(len(data) + len(data) // 254 + 2)
        n = L.rm_cobs_encode(data, len(data), out)
        assert out[:n] == p.cobs_encode(data)
        back = bytes(len(data) + 1)
        assert L.rm_cobs_decode(out, n, back) == len(data) and back[:len(data)] == data
    for bad in (b"\x00", b"\x05\x01", b"\x03\x01\x00"):
        assert L.rm_cobs_decode(bad, len(bad), bytes(8)) == -1


def _random_command(rng: random.Random) -> bytes:
    seq, mod = rng.randrange(1, 65536), rng.randrange(0, 65536)
    body = rng.choice([p.Ping(), p.ServoTarget(rng.randrange(-2 ** 31, 2 ** 31), rng.randrange(65536)),
                       p.MagnetCmd(tuple(p.MagnetAction(rng.randrange(3)) for _ in range(4))),
                       p.TelemetryRate(rng.randrange(65536)), p.ServoHold()])
    return p.encode_frame(seq, mod, body)


def test_fuzzed_streams_give_the_python_decoders_frames() -> None:
    """Garbage, truncation, bit flips and overruns: the C decoder (as on the gateway) keeps
    exactly the frames the Python decoder keeps, and drops (and counts) the rest."""
    rng = random.Random(1616)
    accept = GW_TYPES
    total_frames = total_dropped = 0
    for _ in range(150):
        stream = bytearray()
        for _ in range(rng.randrange(1, 12)):
            frame = bytearray(_random_command(rng))
            kind = rng.random()
            if kind < 0.15:
                frame = frame[:rng.randrange(1, len(frame))] + b"\0"           # truncated
            elif kind < 0.3:
                frame[rng.randrange(len(frame) - 1)] ^= 1 << rng.randrange(8)  # bit flip
            elif kind < 0.4:
                frame = bytearray(rng.randrange(1, 256) for _ in range(rng.randrange(252, 600))) + frame  # overrun
            elif kind < 0.5:
                frame = bytearray(rng.randrange(256) for _ in range(rng.randrange(1, 40))) + frame  # garbage
            stream += b"\0" + frame
        want = p.Decoder(accept=frozenset(p.MsgType(t) for t in accept))
        expected = [(int(f.type), f.seq, f.module, p.encode_body(f.body)) for f in want.feed(bytes(stream))]
        dec = rmcore.Decoder(accept)
        got = dec.feed(bytes(stream))
        assert got == expected
        total_frames += len(got)
        total_dropped += lib_dropped(dec)
        assert (lib_dropped(dec) > 0) == (want.stats.dropped > 0)
    print(f"fuzz: {total_frames} frames kept, {total_dropped} dropped")
    assert total_frames > 200 and total_dropped > 100


def lib_dropped(dec: rmcore.Decoder) -> int:
    s = dec.stats()
    return sum(v for k, v in s.items() if k != "frames")


def test_overrun_is_counted_once_and_the_next_delimiter_resynchronises() -> None:
    dec = rmcore.Decoder(GW_TYPES)
    good = p.encode_frame(7, 2, p.ServoTarget(-5, 9))
    assert dec.feed(b"\1" * 251 + b"\0" + good) == [(0x10, 7, 2, struct.pack("<iH", -5, 9))]
    assert dec.stats()["overrun"] == 0 and dec.stats()["length"] == 1   # 251: still a frame, too long
    assert dec.feed(b"\1" * 600 + good) == []                           # the good frame is eaten by the run
    assert dec.stats()["overrun"] == 1
    assert dec.feed(b"\0" + good) == [(0x10, 7, 2, struct.pack("<iH", -5, 9))]
    # a frame of a type the gateway does not accept, and a MAGNET with action 3
    assert dec.feed(p.encode_frame(1, 1, p.Ack(1))) == []
    bad_magnet = bytearray(p.encode_frame(3, 1, p.MagnetCmd((p.MagnetAction.KEEP,) * 4)))
    raw = bytearray(p.cobs_decode(bytes(bad_magnet[:-1])) or b"")
    raw[7] = 0xC0
    raw[-2:] = struct.pack("<H", p.crc16_ccitt(bytes(raw[:-2])))
    assert dec.feed(p.cobs_encode(bytes(raw)) + b"\0") == []
    assert dec.stats()["type"] == 1 and dec.stats()["length"] == 2


# ------------------------------------------------------------------ gateway

class GatewayRig:
    """The gateway core with a Python decoder on its serial output."""

    def __init__(self, ids: list[int] = [1, 2, 3]) -> None:  # noqa: B006
        self.t = 1000
        self.gw = rmcore.Gateway(ids, self.t)
        self.dec = p.Decoder()

    def frames(self) -> list[p.Frame]:
        return self.dec.feed(self.gw.take())

    def send(self, seq: int, module: int, body: p.Body) -> list[p.Frame]:
        self.gw.rx(b"\0" + p.encode_frame(seq, module, body), self.t)
        return self.frames()

    def send_raw(self, frame: bytes) -> list[p.Frame]:
        self.gw.rx(b"\0" + frame, self.t)
        return self.frames()

    def step(self, ms: int = 1) -> rmcore.RadioJob | None:
        self.t += ms
        self.gw.tick(self.t)
        return self.gw.next_radio(self.t)


def hold_frame(seq: int, module: int) -> bytes:
    """SERVO_HOLD on the wire, from the Python codec."""
    return p.encode_frame(seq, module, p.ServoHold())


def test_hello_on_reset_and_on_ping() -> None:
    rig = GatewayRig([3, 1, 2])
    out = rig.gw.take()
    assert out[0] == 0, "a delimiter precedes the first frame"
    (f,) = rig.dec.feed(out)
    assert f.seq == 0 and f.body == p.Hello(1, p.HelloReason.RESET, "RMGW1.1", 1200, 3, (3, 1, 2), "gw0", 0)
    (f,) = rig.send(0x4242, 0, p.Ping())
    assert f.seq == 0x4242 and f.body.reason == p.HelloReason.PING and f.body.gateway_id == "gw0"


def test_hello_identity_block_is_the_gateway_id_and_session_it_was_given() -> None:
    """Issue 14.2: the PC proves its peer from HELLO's identity block (docs/protocol.md §5)."""
    from rhomorph_driver.peer import PeerExpectation, refusal

    for gid in ("lab-gw-A", "x" * 16):
        gw = rmcore.Gateway([4, 5], 0, gateway_id=gid, session=0xDEADBEEF)
        (f,) = p.Decoder().feed(gw.take())
        assert (f.body.gateway_id, f.body.session) == (gid, 0xDEADBEEF)
        assert refusal(f.body, PeerExpectation(gid, 0xDEADBEEF, (4, 5))) == ""
        assert "session 0xdeadbeef, not the expected" in refusal(f.body, PeerExpectation(gid, 1, (4, 5)))
    old = rmcore.Gateway([4, 5], 0, gateway_id=None)   # as firmware 1.0: no identity block
    (f,) = p.Decoder().feed(old.take())
    assert f.body.gateway_id is None and f.body.session == 0
    assert "no identity block" in refusal(f.body, PeerExpectation("gw0", 0, (4, 5)))


def test_window_ack_nack_and_queue_full() -> None:
    rig = GatewayRig()
    rig.frames()
    for seq in (11, 12, 13):
        assert rig.send(seq, 1 + seq % 3, p.ServoTarget(seq, 0)) == []
    assert rig.gw.queue_len == 3
    (f,) = rig.send(14, 1, p.ServoTarget(14, 0))
    assert (f.seq, f.module, f.body) == (14, 1, p.Nack(p.NackReason.QUEUE_FULL))
    (f,) = rig.send(15, 9, p.ServoTarget(1, 0))
    assert f.body == p.Nack(p.NackReason.UNKNOWN_MODULE) and f.module == 9
    (f,) = rig.send(16, 0xFFFF, p.MagnetCmd((p.MagnetAction.HOLD,) * 4))
    assert f.body == p.Nack(p.NackReason.UNKNOWN_MODULE)
    # commands go first, in order, with 5 retransmissions allowed
    job = rig.step()
    assert job is not None and job.is_command and job.arc == 5 and job.module == 3
    assert rmcore.job_payload(job) == bytes([0x10]) + struct.pack("<HiH", 11, 11, 0)
    m = rmcore.Module(3, rig.t)
    m.tick(rig.t, raw=100, servo=5)
    tel = m.telemetry()
    rig.gw.radio_done(rig.t, 3, tel)
    ack, telem = rig.frames()
    assert (ack.seq, ack.module, ack.body) == (11, 3, p.Ack(3))
    assert telem.type == p.MsgType.TELEMETRY and telem.module == 3 and telem.body.raw_count == 100
    job = rig.step()
    assert job.module == 1 and rmcore.job_payload(job)[1:3] == struct.pack("<H", 12)
    rig.gw.radio_done(rig.t, 0)
    (f,) = rig.frames()
    assert (f.seq, f.body) == (12, p.Nack(p.NackReason.RADIO_LOST))
    assert rig.gw.stat(1, "lost") == 1 and rig.gw.stat(1, "retries") == 5
    assert rig.gw.stat(3, "retries") == 2 and rig.gw.stat(3, "acked") == 1
    # a SERVO_HOLD goes over the radio like SERVO_TARGET
    rig.step()
    rig.gw.radio_done(rig.t, 1)
    rig.frames()
    assert rig.send_raw(hold_frame(20, 2)) == []
    job = rig.step(5)
    assert job.is_command and rmcore.job_payload(job) == bytes([0x13, 20, 0])


def test_duplicates_are_acked_again_and_sent_once() -> None:
    rig = GatewayRig()
    rig.frames()
    rig.send(100, 2, p.MagnetCmd((p.MagnetAction.RELEASE,) + (p.MagnetAction.KEEP,) * 3))
    assert rig.send(100, 2, p.MagnetCmd((p.MagnetAction.RELEASE,) + (p.MagnetAction.KEEP,) * 3)) == []  # queued already
    assert rig.gw.queue_len == 1
    job = rig.step()
    rig.gw.radio_done(rig.t, 1)
    assert [f.body for f in rig.frames()] == [p.Ack(1)]
    (f,) = rig.send(100, 2, p.MagnetCmd((p.MagnetAction.RELEASE,) + (p.MagnetAction.KEEP,) * 3))
    assert f.body == p.Ack(0) and f.seq == 100 and rig.gw.queue_len == 0
    assert rig.gw.stat(2, "duplicates") == 1
    # the table holds the last 64 delivered commands
    for seq in range(200, 264):
        rig.send(seq, 1, p.ServoTarget(seq, 0))
        assert rig.step(2).is_command
        rig.gw.radio_done(rig.t, 1)
    rig.frames()
    assert rig.send(263, 1, p.ServoTarget(263, 0))[0].body == p.Ack(0)
    assert rig.send(200, 1, p.ServoTarget(200, 0))[0].body == p.Ack(0)   # 64th newest: still known
    assert rig.send(100, 2, p.MagnetCmd((p.MagnetAction.KEEP,) * 4)) == []  # forgotten: queued again
    assert rig.gw.queue_len == 1
    del job


def test_telemetry_rate_and_the_polling_schedule() -> None:
    rig = GatewayRig([1, 2, 3])
    rig.frames()
    (f,) = rig.send(5, 0xFFFF, p.TelemetryRate(20))
    assert (f.seq, f.module, f.body) == (5, 0xFFFF, p.Ack(0))
    (f,) = rig.send(6, 3, p.TelemetryRate(50))
    assert f.body == p.Ack(0) and rig.gw.period(3) == 50 and rig.gw.period(1) == 20
    (f,) = rig.send(7, 4, p.TelemetryRate(10))
    assert f.body == p.Nack(p.NackReason.UNKNOWN_MODULE)
    polls = {1: 0, 2: 0, 3: 0}
    for _ in range(2000):
        job = rig.step()
        if job is not None:
            assert not job.is_command and job.arc == 1 and job.len == 3 and job.payload[0] == 0x01
            polls[job.module] += 1
            rig.gw.radio_done(rig.t, 1)
    assert polls[1] in (100, 101) and polls[2] in (100, 101) and polls[3] in (40, 41)  # 2 s at 20, 20, 50 ms
    rig.frames()                            # GATEWAY_STATUS meanwhile
    (f,) = rig.send(8, 2, p.TelemetryRate(0))
    assert f.body == p.Ack(0)
    polls = {1: 0, 2: 0, 3: 0}
    for _ in range(1000):
        job = rig.step()
        if job is not None:
            polls[job.module] += 1
            rig.gw.radio_done(rig.t, 1)
    assert polls[2] == 0 and polls[1] == 50


def test_saturated_radio_is_shared_round_robin_within_1200_slots() -> None:
    ids = list(range(1, 25))
    rig = GatewayRig(ids)
    rig.send(1, 0xFFFF, p.TelemetryRate(5))  # 24 x 200/s = 4800/s wanted
    polls = dict.fromkeys(ids, 0)
    for _ in range(3000):
        job = rig.step()
        while job is not None:          # as many exchanges as the gateway hands out this ms
            polls[job.module] += 1
            rig.gw.radio_done(rig.t, 1)
            job = rig.gw.next_radio(rig.t)
    total = sum(polls.values())
    assert 3 * 1200 - 5 <= total <= 3 * 1200 + 2
    assert max(polls.values()) - min(polls.values()) <= 2, polls


def test_gateway_status_counters_once_per_second() -> None:
    rig = GatewayRig([1, 2])
    rig.frames()
    rig.send(1, 0xFFFF, p.TelemetryRate(10))
    rig.frames()
    rig.gw.rx(b"\0\x05\x01\x02\x03\x04\0", rig.t)  # a corrupt frame: counted
    statuses: list[p.Frame] = []
    for k in range(1100):
        job = rig.step()
        if job is not None:
            rig.gw.radio_done(rig.t, 2 if job.module == 1 else (0 if k % 2 else 1))
        statuses += [f for f in rig.frames() if f.type == p.MsgType.GATEWAY_STATUS]
    gws, m1, m2 = statuses[:3]
    assert gws.module == 0 and gws.body.serial_rx_dropped == 1 and gws.body.radio_packets_per_s == 1200
    assert 150 <= gws.body.radio_utilisation_permille <= 175   # 200 slots in the second
    assert m1.module == 1 and m1.body.sent == m1.body.acked and m1.body.retries == m1.body.sent
    assert m2.module == 2 and m2.body.lost + m2.body.acked == m2.body.sent and m2.body.lost > 0
    assert len({f.seq for f in statuses}) == len(statuses)


def test_invalid_ack_payloads_are_not_relayed() -> None:
    rig = GatewayRig([1])
    rig.frames()
    rig.step()
    rig.gw.radio_done(rig.t, 1, bytes([0x20, 0, 0]) + bytes(20))  # one byte short
    rig.step(20)
    tel = bytearray(rmcore.Module(1, 0).telemetry())
    tel[3 + 4:3 + 6] = struct.pack("<H", 4096)                     # raw count out of range
    rig.gw.radio_done(rig.t, 1, bytes(tel))
    assert rig.frames() == [] and rig.gw.bad_ack_payloads == 2


# ------------------------------------------------------------------ module

def radio(mtype: int, seq: int, body: bytes = b"") -> bytes:
    return bytes([mtype]) + struct.pack("<H", seq) + body


def servo(seq: int, pos: int, speed: int = 0) -> bytes:
    return radio(0x10, seq, struct.pack("<iH", pos, speed))


def magnet(seq: int, *acts: int) -> bytes:
    return radio(0x11, seq, bytes([sum(a << (2 * k) for k, a in enumerate(acts))]))


def tel_of(m: rmcore.Module) -> p.Telemetry:
    kind, seq, body = p.decode_radio(m.telemetry())
    assert kind == p.MsgType.TELEMETRY and seq == body.sequence & 0xFFFF
    return body


def test_module_holds_after_reset_and_reports_brownout_once() -> None:
    m = rmcore.Module(4, 0)
    assert not m.servo_valid
    m.tick(1, raw=2000, servo=-12345, battery_mv=12400)
    assert m.servo_valid and m.servo_target == -12345 and m.coils == 0
    t = tel_of(m)
    assert t.flags & p.FLAG_BROWNOUT and t.magnets == 0b1111 and t.servo_target == -12345
    assert t.raw_count == 2000 and t.battery_mv == 12400
    assert m.on_radio(2, radio(0x01, 1)) == 0
    assert not tel_of(m).flags & p.FLAG_BROWNOUT


def test_module_commands_and_its_16_seq_duplicate_rule() -> None:
    m = rmcore.Module(4, 0)
    m.tick(1, servo=100)
    assert m.on_radio(2, servo(1, 5000, 300)) == 1
    assert (m.servo_target, m.servo_speed) == (5000, 300)
    assert m.on_radio(3, servo(2, 6000, 0)) == 1 and m.servo_speed == 13500      # 0: default
    assert m.on_radio(3, servo(3, 6000, 60000)) == 1 and m.servo_speed == 13500  # clamped
    assert m.on_radio(4, servo(1, -1, 1)) == 0 and m.servo_target == 6000        # a repeat
    assert m.on_radio(5, magnet(4, 2, 0, 2, 1)) == 1 and m.coils == 0b0101
    assert m.on_radio(5, magnet(5, 1, 0, 0, 0)) == 1 and m.coils == 0b0100
    assert m.on_radio(5, magnet(6, 3, 0, 0, 0)) == -1 and m.coils == 0b0100      # invalid action
    assert m.on_radio(5, radio(0x10, 7, b"\1\2")) == -1 and m.malformed == 2
    t = tel_of(m)
    assert t.magnets == 0b1011 and t.last_command_seq == 5
    m.tick(6, servo=4321)
    assert m.on_radio(7, radio(0x13, 8)) == 1 and m.servo_target == 4321         # SERVO_HOLD
    for seq in range(9, 24):
        assert m.on_radio(8, servo(seq, seq)) == 1
    assert m.on_radio(9, servo(8, 1)) == 0          # 16 newest: 8..23
    assert m.on_radio(9, servo(7, 77)) == 1 and m.servo_target == 77  # 7 was forgotten
    assert m.duplicates == 2


def test_radio_silence_failsafe_holds_theta_and_never_releases_a_magnet() -> None:
    m = rmcore.Module(2, 0)
    m.tick(0, servo=0)
    m.on_radio(10, servo(1, 20000))
    m.on_radio(10, magnet(2, 2, 0, 0, 0))    # P0 released (its coil on)
    t = 10
    pos = 0
    while t < 990 + 10:                      # moving, and the gateway silent
        t += 10
        pos += 100
        m.tick(t, servo=pos)
        assert not m.failsafe and m.servo_target == 20000 and m.coils == 1
    for _ in range(5):
        t += 10
        pos += 100
        m.tick(t, servo=pos)
    assert m.failsafe
    held = m.servo_target
    assert 0 < held < 20000 and held <= pos and m.coils == 0   # stopped where it was; every magnet holds
    for _ in range(200):                     # a long silence changes nothing more
        t += 10
        m.tick(t, servo=held)
        assert m.servo_target == held and m.coils == 0
    assert tel_of(m).flags & p.FLAG_RADIO
    assert m.on_radio(t, radio(0x01, 9)) == 0 and not m.failsafe
    assert m.servo_target == held and m.coils == 0   # nothing moves when the radio comes back
    assert not tel_of(m).flags & p.FLAG_RADIO


def test_module_faults_encoder_low_battery_stall_and_magnet_driver() -> None:
    m = rmcore.Module(2, 0)
    m.tick(0, raw=100, servo=0, battery_mv=12000, coil_ma=0)
    m.telemetry()                              # the one that reports the reset ...
    m.on_radio(1, radio(0x01, 1))              # ... went out with this ACK
    assert tel_of(m).flags == 0
    m.tick(2, encoder_ok=False, servo=0, battery_mv=12000, coil_ma=0)
    assert tel_of(m).flags == p.FLAG_ENCODER and tel_of(m).raw_count == 100   # the last good count
    m.tick(3, battery_mv=11050, servo=0, coil_ma=0)
    assert m.flags == p.FLAG_LOW_BATTERY
    m.tick(4, battery_mv=11150, servo=0, coil_ma=0)
    assert m.flags == p.FLAG_LOW_BATTERY      # hysteresis: 100 mV
    m.tick(5, battery_mv=11250, servo=0, coil_ma=0)
    assert m.flags == 0
    # a stalled servo: commanded away, not moving
    m.on_radio(6, servo(2, 5000))
    for t in range(10, 500, 10):
        m.tick(t, servo=0, battery_mv=12000, coil_ma=0)
        m.on_radio(t, radio(0x01, 3))
    assert not m.flags & p.FLAG_SERVO_STALL
    m.tick(520, servo=0, battery_mv=12000, coil_ma=0)
    assert m.flags & p.FLAG_SERVO_STALL
    m.tick(530, servo=200, battery_mv=12000, coil_ma=0)
    assert not m.flags & p.FLAG_SERVO_STALL   # it moves
    # coil current must match the coils switched on (500 mA each)
    m.on_radio(540, magnet(4, 2, 2, 0, 0))
    m.tick(540, servo=5000, battery_mv=12000, coil_ma=980)
    m.tick(700, servo=5000, battery_mv=12000, coil_ma=1010)
    assert not m.flags & 64
    m.tick(710, servo=5000, battery_mv=12000, coil_ma=500)   # one coil open
    m.tick(790, servo=5000, battery_mv=12000, coil_ma=500)
    assert not m.flags & 64                                    # not yet 100 ms
    m.tick(815, servo=5000, battery_mv=12000, coil_ma=500)
    assert m.flags & 64 and tel_of(m).flags & 64


def test_a_firmware_magnet_fault_is_an_error_in_the_drivers_diagnostics() -> None:
    from rhomorph_driver import diagnostics

    m = rmcore.Module(5, 0)
    m.on_radio(0, magnet(1, 2, 0, 0, 0))
    m.tick(0, servo=0, coil_ma=0)            # P0's coil is on, but no current flows
    m.tick(150, servo=0, coil_ma=0)
    tel = tel_of(m)
    assert tel.flags & p.FLAG_MAGNET
    level, msg = diagnostics.module_level(connected=True, gateway="gw0", last_error="", tel=tel, stale=False,
                                          age_s=0.0, failed="", low_battery_v=11.1, quality=1.0, refusals=0,
                                          last_refusal="")
    assert level == diagnostics.ERROR and "0x" in msg
