"""Wire protocol: round trips, CRC/COBS, a decoder that resyncs and never accepts corruption (hypothesis)."""
from __future__ import annotations

import random
import struct

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from rhomorph_driver import protocol as p
from rhomorph_driver.errors import ProtocolError

FUZZ = {"frames": 0, "corrupted": 0, "garbage_bytes": 0}

u16 = st.integers(0, 0xFFFF)
u32 = st.integers(0, 0xFFFFFFFF)
i32 = st.integers(-(2 ** 31), 2 ** 31 - 1)
actions = st.sampled_from(list(p.MagnetAction))
bodies = st.one_of(
    st.just(p.Ping()),
    st.just(p.ServoHold()),
    st.builds(p.ServoTarget, i32, u16),
    st.builds(p.MagnetCmd, st.tuples(actions, actions, actions, actions)),
    st.builds(p.TelemetryRate, u16),
    st.builds(p.Telemetry, u32, st.integers(0, 4095), i32, i32, st.integers(0, 15), u16, u16, u16),
    st.builds(p.Ack, st.integers(0, 255)),
    st.builds(p.Nack, st.sampled_from(list(p.NackReason))),
    st.builds(p.ModuleStatus, u32, u32, u32, u32, u32),
)
frames = st.builds(lambda s, m, b: p.Frame(p._type_of(b), s, m if not isinstance(b, p.ModuleStatus) else max(1, m), b),
                   u16, u16, bodies)


def enc(f: p.Frame) -> bytes:
    return p.encode_frame(f.seq, f.module, f.body)


def test_crc_matches_the_ccitt_false_check_value() -> None:
    assert p.crc16_ccitt(b"123456789") == 0x29B1


def test_every_message_round_trips_with_a_known_layout() -> None:
    hello = p.Hello(1, p.HelloReason.RESET, "GW-1.2", 1200, 3, (1, 2, 300))
    status = p.GatewayStatus(123456, 500, 1200, 3, 2)
    for body, module in [(hello, 0), (status, 0), (p.Telemetry(7, 1024, -31000, 5, 0b1011, 11750, 4, 9), 3)]:
        out = p.Decoder().feed(p.encode_frame(42, module, body))
        assert out == [p.Frame(p._type_of(body), 42, module, body)]
    raw = p.cobs_decode(p.encode_frame(0x0102, 7, p.ServoTarget(-2, 300))[:-1])
    assert raw is not None
    assert raw[:7] == bytes([1, 0x10, 6, 0x02, 0x01, 7, 0])  # version, type, len, seq LE, module LE
    assert struct.unpack_from("<iH", raw, 7) == (-2, 300)


@pytest.mark.parametrize("seq, module, body, wire", [
    (6, 4, p.ServoHold(), "03 01 13 02 06 02 04 03 96 76 00"),
    (0x0102, 7, p.ServoTarget(-2, 300), "07 01 10 06 02 01 07 09 FE FF FF FF 2C 01 A0 C5 00"),
    (5, 3, p.MagnetCmd((p.MagnetAction.KEEP, p.MagnetAction.KEEP, p.MagnetAction.RELEASE, p.MagnetAction.HOLD)),
     "05 01 11 01 05 02 03 04 60 F6 AA 00"),
    (42, 2, p.Telemetry(1000, 1024, -31000, -31000, 0b1011, 11750, 0, 5),
     "05 01 20 15 2A 02 02 03 E8 03 01 01 0D 04 E8 86 FF FF E8 86 FF FF 0B E6 2D 01 02 05 03 D0 75 00"),
])
def test_docs_protocol_md_test_vectors(seq: int, module: int, body: p.Body, wire: str) -> None:
    """The test vectors printed in docs/protocol.md, section 9."""
    data = bytes.fromhex(wire)
    assert p.encode_frame(seq, module, body) == data
    assert p.Decoder().feed(b"\x00" + data) == [p.Frame(p._type_of(body), seq, module, body)]


def test_encode_rejects_out_of_range_fields() -> None:
    with pytest.raises(ProtocolError, match="out of u16"):
        p.encode_frame(70000, 1, p.Ping())
    with pytest.raises(ProtocolError, match="cannot encode"):
        p.encode_frame(1, 1, p.ServoTarget(2 ** 40, 0))
    with pytest.raises(ProtocolError, match="32"):
        p.encode_radio(p.MsgType.HELLO, 1, p.Hello(1, p.HelloReason.RESET, "x", 1, 1, tuple(range(20))))


def test_servo_hold_has_no_payload_and_refuses_one() -> None:
    raw = p.cobs_decode(p.encode_frame(6, 4, p.ServoHold())[:-1])
    assert raw is not None and raw[:7] == bytes([1, 0x13, 0, 6, 0, 4, 0])
    assert p.decode_body(p.MsgType.SERVO_HOLD, 4, b"") == p.ServoHold()
    assert p.decode_body(p.MsgType.SERVO_HOLD, 4, b"\x01") is None  # a HOLD never carries a target
    assert p.decode_radio(p.encode_radio(p.MsgType.SERVO_HOLD, 6, p.ServoHold())) == (
        p.MsgType.SERVO_HOLD, 6, p.ServoHold())


def test_radio_payloads_fit_the_nrf24() -> None:
    tel = p.Telemetry(2 ** 32 - 1, 4095, -(2 ** 31), 2 ** 31 - 1, 15, 65535, 65535, 65535)
    assert len(p.encode_radio(p.MsgType.TELEMETRY, 1, tel)) <= p.RADIO_MAX_PAYLOAD
    assert p.decode_radio(p.encode_radio(p.MsgType.TELEMETRY, 9, tel)) == (p.MsgType.TELEMETRY, 9, tel)
    assert p.decode_radio(b"\x20\x01") is None


def test_command_window_keeps_the_gateway_rx_buffer_safe() -> None:
    assert p.command_window() * p.max_command_frame_len() <= p.GATEWAY_RX_BUFFER
    assert p.command_window() >= 2


@settings(max_examples=300, suppress_health_check=[HealthCheck.too_slow])
@given(st.binary(max_size=600))
def test_cobs_round_trip_and_no_zero(data: bytes) -> None:
    e = p.cobs_encode(data)
    assert 0 not in e
    assert p.cobs_decode(e) == data


def _cobs_reference(data: bytes) -> bytes:
    """COBS byte by byte, as the gateway firmware does it (the encoder's reference)."""
    out = bytearray()
    idx = 0
    while True:
        block = bytearray()
        while idx < len(data) and data[idx] != 0 and len(block) < 254:
            block.append(data[idx])
            idx += 1
        out.append(len(block) + 1)
        out += block
        if idx >= len(data):
            return bytes(out)
        if len(block) < 254:
            idx += 1  # the zero that ended this block


# long zero-free runs (254, 508 bytes: blocks of exactly 254) at the end and before a zero
runs = st.lists(st.one_of(st.binary(max_size=8), st.binary(min_size=250, max_size=520).map(
    lambda b: b.replace(b"\x00", b"\x01"))), max_size=4).map(lambda parts: b"\x00".join(parts))


@settings(max_examples=400, suppress_health_check=[HealthCheck.too_slow])
@given(st.one_of(st.binary(max_size=600), runs, st.sampled_from(
    [b"", b"\x00", b"\x01" * 254, b"\x01" * 254 + b"\x00", b"\x01" * 508, b"\x01" * 253 + b"\x00\x00"])))
def test_cobs_encode_equals_the_byte_by_byte_encoder(data: bytes) -> None:
    assert p.cobs_encode(data) == _cobs_reference(data)


@settings(max_examples=1500, deadline=None)
@given(st.lists(frames, min_size=1, max_size=12), st.lists(st.binary(max_size=40), max_size=12), st.randoms())
def test_frames_survive_garbage_between_them(fs: list[p.Frame], garbage: list[bytes], rnd: random.Random) -> None:
    """Garbage followed by a delimiter never hides the next frame; nothing extra is accepted."""
    stream = bytearray()
    for n, f in enumerate(fs):
        if n < len(garbage):
            stream += garbage[n] + b"\x00"
            FUZZ["garbage_bytes"] += len(garbage[n])
        stream += enc(f)
    dec = p.Decoder()
    out: list[p.Frame] = []
    pos = 0
    while pos < len(stream):  # feed in random chunk sizes
        k = rnd.randint(1, 64)
        out += dec.feed(bytes(stream[pos:pos + k]))
        pos += k
    FUZZ["frames"] += len(fs)
    assert [f for f in out if f in fs] == fs
    assert len(out) == len(fs)  # (a random garbage run forming a valid frame: 2^-16 odds, never seen)


@settings(max_examples=3000, deadline=None)
@given(frames, st.data())
def test_corrupted_frame_is_dropped_and_counted(f: p.Frame, data: st.DataObject) -> None:
    """Any 1..3 bit errors in the frame (before stuffing) are always detected (CRC-16 Hamming distance 4)."""
    raw = bytearray(p.cobs_decode(enc(f)[:-1]) or b"")
    nbits = data.draw(st.integers(1, 3))
    bits = data.draw(st.lists(st.integers(0, len(raw) * 8 - 1), min_size=nbits, max_size=nbits, unique=True))
    for b in bits:
        raw[b // 8] ^= 1 << (b % 8)
    dec = p.Decoder()
    out = dec.feed(p.cobs_encode(bytes(raw)) + b"\x00")
    FUZZ["corrupted"] += 1
    assert out == []
    assert dec.stats.dropped == 1


@settings(max_examples=2000, deadline=None)
@given(st.lists(frames, min_size=1, max_size=6), st.data())
def test_corrupted_stream_yields_only_frames_that_were_sent(fs: list[p.Frame], data: st.DataObject) -> None:
    """Byte substitutions/insertions/deletions on the wire: the decoder never raises, never invents a frame."""
    stream = bytearray(b"".join(enc(f) for f in fs))
    for _ in range(data.draw(st.integers(1, 6))):
        op = data.draw(st.sampled_from(["sub", "ins", "del"]))
        i = data.draw(st.integers(0, len(stream) - 1))
        if op == "sub":
            stream[i] = data.draw(st.integers(0, 255).filter(lambda v, old=stream[i]: v != old))
        elif op == "ins":
            stream.insert(i, data.draw(st.integers(0, 255)))
        elif len(stream) > 1:
            del stream[i]
    dec = p.Decoder()
    out = dec.feed(bytes(stream))
    FUZZ["frames"] += len(fs)
    FUZZ["corrupted"] += 1
    for f in out:
        assert f in fs
    assert len(out) <= len(fs)


@settings(max_examples=1000, deadline=None)
@given(st.binary(min_size=0, max_size=3000))
def test_random_bytes_never_raise_and_never_produce_a_frame(data: bytes) -> None:
    dec = p.Decoder()
    out = dec.feed(data)
    FUZZ["garbage_bytes"] += len(data)
    assert out == []
    assert dec.stats.bytes_in == len(data)


def test_overlong_garbage_is_counted_and_the_decoder_recovers() -> None:
    dec = p.Decoder()
    assert dec.feed(bytes(range(1, 256)) * 3) == []
    frame = p.encode_frame(5, 2, p.Ack(1))
    assert dec.feed(b"\x00" + frame) == [p.Frame(p.MsgType.ACK, 5, 2, p.Ack(1))]
    assert dec.stats.dropped_overrun == 1


def test_wrong_version_and_unknown_type_are_dropped() -> None:
    raw = bytearray(p.cobs_decode(p.encode_frame(1, 1, p.Ack(1))[:-1]) or b"")
    raw[0] = 2
    raw[-2:] = struct.pack("<H", p.crc16_ccitt(bytes(raw[:-2])))
    dec = p.Decoder()
    assert dec.feed(p.cobs_encode(bytes(raw)) + b"\x00") == []
    assert dec.stats.dropped_version == 1
    raw[0] = 1
    raw[1] = 0x7E
    raw[-2:] = struct.pack("<H", p.crc16_ccitt(bytes(raw[:-2])))
    assert dec.feed(p.cobs_encode(bytes(raw)) + b"\x00") == []
    assert dec.stats.dropped_type == 1


def test_sequence_filter_drops_duplicates_and_unwrap_handles_wrap() -> None:
    f = p.SequenceFilter(depth=4)
    assert f.is_new(1, 10) and f.is_new(2, 10) and not f.is_new(1, 10)
    assert f.duplicates == 1
    for s in range(11, 16):
        f.is_new(1, s)
    assert f.is_new(1, 10)  # forgotten after `depth` newer ones
    assert p.unwrap_u16(65535, 2) == 65538
    assert p.unwrap_u16(65538, 65534) == 65534 + 0  # a small step back across the wrap


def test_fuzz_totals_are_reported(capsys: pytest.CaptureFixture[str]) -> None:
    """Runs last in this file: prints how much was fuzzed (see the package README)."""
    with capsys.disabled():
        print(f"\n[protocol fuzz] frames={FUZZ['frames']} corrupted_cases={FUZZ['corrupted']} "
              f"garbage_bytes={FUZZ['garbage_bytes']}")
    assert FUZZ["frames"] > 0 or FUZZ["corrupted"] > 0


def test_a_magnet_command_has_exactly_four_actions() -> None:
    with pytest.raises(ValueError, match="needs 4 actions"):
        p.MagnetCmd((p.MagnetAction.KEEP,) * 3)
