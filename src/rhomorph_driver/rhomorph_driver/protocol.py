"""RhoMorph PC <-> gateway wire protocol v1 and gateway <-> module radio payloads (pure, no rclpy).

Serial frame (see docs/protocol.md):  COBS( header | payload | crc16 ) 0x00
  header  = version u8, type u8, payload length u8, seq u16, module id u16   (7 bytes)
  crc16   = CRC-16/CCITT-FALSE (poly 0x1021, init 0xFFFF) over header+payload, little endian
All multi-byte fields are little endian (the AVR's byte order).
"""
from __future__ import annotations

import binascii
import enum
import struct
from collections import OrderedDict
from dataclasses import dataclass, field

from .errors import ProtocolError

PROTOCOL_VERSION = 1
HEADER = struct.Struct("<BBBHH")
HEADER_LEN = HEADER.size  # 7
CRC_LEN = 2
MAX_PAYLOAD = 240
MAX_FRAME = HEADER_LEN + MAX_PAYLOAD + CRC_LEN  # unencoded
MAX_ENCODED = MAX_FRAME + 2  # COBS overhead (one code byte per 254) + delimiter
RADIO_MAX_PAYLOAD = 32  # nRF24L01+ payload limit
GATEWAY_RX_BUFFER = 64  # Arduino Nano hardware serial receive ring
BROADCAST_MODULE = 0xFFFF
GATEWAY_MODULE = 0
FIRMWARE_ID_LEN = 8
GATEWAY_ID_LEN = 16  # HELLO's gateway_id: ASCII, NUL padded (docs/protocol.md §3, the identity block)
SESSION_NONE = 0     # HELLO's session of a real gateway: no session (fake hardware: the launch's token)


class MsgType(enum.IntEnum):
    """Frame types; 0x0_/0x1_ are PC -> gateway, 0x2_.. are gateway -> PC (HELLO is both ways' answer)."""

    PING = 0x01
    HELLO = 0x02
    SERVO_TARGET = 0x10
    MAGNET = 0x11
    TELEMETRY_RATE = 0x12
    SERVO_HOLD = 0x13
    TELEMETRY = 0x20
    ACK = 0x30
    NACK = 0x31
    GATEWAY_STATUS = 0x40


class MagnetAction(enum.IntEnum):
    """Per-connector magnet action (2 bits each in MAGNET)."""

    KEEP = 0
    HOLD = 1
    RELEASE = 2


class NackReason(enum.IntEnum):
    """Why the gateway refused or gave up on a command."""

    UNKNOWN_MODULE = 1
    BAD_PAYLOAD = 2
    RADIO_LOST = 3
    QUEUE_FULL = 4
    BAD_VERSION = 5
    UNKNOWN_TYPE = 6


class HelloReason(enum.IntEnum):
    """Why the gateway sent HELLO."""

    RESET = 0
    PING = 1


# Telemetry flags (same bit values as rhomorph_msgs/ModuleTelemetry FAULT_*).
FLAG_ENCODER = 1
FLAG_SERVO_STALL = 2
FLAG_LOW_BATTERY = 4
FLAG_BROWNOUT = 8
FLAG_RADIO = 16
FLAG_MAGNET = 64  # magnet driver fault (coil current disagrees with the coils switched on)

PC_TO_GATEWAY = frozenset({MsgType.PING, MsgType.SERVO_TARGET, MsgType.MAGNET, MsgType.TELEMETRY_RATE,
                           MsgType.SERVO_HOLD})


# ---------------------------------------------------------------- checksums and stuffing

def crc16_ccitt(data: bytes, crc: int = 0xFFFF) -> int:
    """CRC-16/CCITT-FALSE of `data` (poly 0x1021, init 0xFFFF, no reflection, no xorout)."""
    return binascii.crc_hqx(data, crc)


_CODE_BYTE = [bytes((i,)) for i in range(256)]


def cobs_encode(data: bytes) -> bytes:
    """Consistent-overhead byte stuffing: the result contains no 0x00 byte.

    Per run of non-zero bytes (split at the zeros, in C): a code byte (run length + 1) and the
    run; a run of 254 bytes or more goes out in blocks of 254 behind 0xFF (no zero implied),
    and a final run that ends exactly on such a block gets no empty block after it.
    """
    runs = data.split(b"\x00")
    if len(data) < 254:  # every frame: no run can fill a block
        parts = []
        for run in runs:
            parts.append(_CODE_BYTE[len(run) + 1])
            parts.append(run)
        return b"".join(parts)
    out = bytearray()
    last = len(runs) - 1
    for k, run in enumerate(runs):
        while len(run) >= 254:
            out.append(255)
            out += run[:254]
            run = run[254:]
            if not run and k == last:
                return bytes(out)
        out.append(len(run) + 1)
        out += run
    return bytes(out)


def cobs_decode(data: bytes) -> bytes | None:
    """Inverse of cobs_encode; None if `data` is not a valid COBS block sequence."""
    out = bytearray()
    idx = 0
    n = len(data)
    while idx < n:
        code = data[idx]
        end = idx + code
        if code == 0 or end > n:
            return None
        block = data[idx + 1:end]
        if 0 in block:
            return None
        out += block
        idx = end
        if code < 255 and idx < n:
            out.append(0)
    return bytes(out)


# ---------------------------------------------------------------- message bodies

_SERVO = struct.Struct("<iH")
_MAGNET = struct.Struct("<B")
_RATE = struct.Struct("<H")
_TELEMETRY = struct.Struct("<IHiiBHHH")
_ACK = struct.Struct("<B")
_NACK = struct.Struct("<B")
_HELLO_HEAD = struct.Struct("<BB8sHBB")
_HELLO_IDENTITY = struct.Struct("<16sI")  # gateway_id, session: after module_ids
_GW_STATUS = struct.Struct("<IHHHB")
_MOD_STATUS = struct.Struct("<IIIII")


@dataclass(frozen=True)
class Ping:
    """PC -> gateway: ask for a HELLO (used when opening the port does not reset the gateway)."""


@dataclass(frozen=True)
class Hello:
    """Gateway -> PC banner: protocol version, firmware id, radio capacity, command window, module
    ids, and the identity block: the gateway's id (its EEPROM name; None when the HELLO has no
    identity block, an older gateway) and the session token (0 on real gateways)."""

    protocol_version: int
    reason: HelloReason
    firmware_id: str
    radio_packets_per_s: int
    window: int
    modules: tuple[int, ...]
    gateway_id: str | None = None
    session: int = SESSION_NONE


@dataclass(frozen=True)
class ServoTarget:
    """PC -> module: drive the servo to `position` [servo counts, multi-turn]; max_speed [counts/s], 0 = default."""

    position: int
    max_speed: int = 0


@dataclass(frozen=True)
class ServoHold:
    """PC -> module: "stop where you are": the module sets its servo target to the servo position
    it measures when it applies the command. No payload, so a late or repeated HOLD can never
    move anything to a stale position (docs/protocol.md, SERVO_HOLD)."""


@dataclass(frozen=True)
class MagnetCmd:
    """PC -> module: per physical edge P0..P3 a MagnetAction (exactly four: ValueError otherwise)."""

    actions: tuple[MagnetAction, ...]

    def __post_init__(self) -> None:
        if len(self.actions) != 4:
            raise ValueError(f"MagnetCmd needs 4 actions (P0..P3), got {len(self.actions)}")


@dataclass(frozen=True)
class TelemetryRate:
    """PC -> gateway: poll period for a module (or BROADCAST_MODULE) [ms]; 0 stops telemetry."""

    period_ms: int


@dataclass(frozen=True)
class Telemetry:
    """Module -> PC: raw AS5600 count (0..4095), servo counts, magnet bits (bit k = P_k holding), battery [mV]."""

    sequence: int
    raw_count: int
    servo_position: int
    servo_target: int
    magnets: int
    battery_mv: int
    flags: int
    last_command_seq: int


@dataclass(frozen=True)
class Ack:
    """Gateway -> PC: the command with this frame's seq reached the module after `attempts` radio attempts."""

    attempts: int


@dataclass(frozen=True)
class Nack:
    """Gateway -> PC: the command with this frame's seq was refused or lost."""

    reason: NackReason


@dataclass(frozen=True)
class GatewayStatus:
    """Gateway -> PC (module 0): uptime [ms], radio utilisation [permille], slots/s, bad serial frames, queue depth."""

    uptime_ms: int
    radio_utilisation_permille: int
    radio_packets_per_s: int
    serial_rx_dropped: int
    queue_depth: int


@dataclass(frozen=True)
class ModuleStatus:
    """Gateway -> PC (module N): radio statistics of one module since gateway start."""

    sent: int
    acked: int
    retries: int
    lost: int
    duplicates: int


Body = Ping | Hello | ServoTarget | ServoHold | MagnetCmd | TelemetryRate | Telemetry | Ack | Nack | GatewayStatus | ModuleStatus


@dataclass(frozen=True)
class Frame:
    """One decoded frame: type, sequence number (u16), module id (0 = gateway) and body."""

    type: MsgType
    seq: int
    module: int
    body: Body


_TYPE_OF: dict[type, MsgType] = {
    Ping: MsgType.PING, Hello: MsgType.HELLO, ServoTarget: MsgType.SERVO_TARGET,
    ServoHold: MsgType.SERVO_HOLD,
    MagnetCmd: MsgType.MAGNET, TelemetryRate: MsgType.TELEMETRY_RATE, Telemetry: MsgType.TELEMETRY,
    Ack: MsgType.ACK, Nack: MsgType.NACK,
    GatewayStatus: MsgType.GATEWAY_STATUS, ModuleStatus: MsgType.GATEWAY_STATUS,
}


def _type_of(body: Body) -> MsgType:
    return _TYPE_OF[type(body)]


def encode_body(body: Body) -> bytes:
    """Serialise a message body; raises ProtocolError if a field is out of range."""
    try:
        if isinstance(body, Telemetry):  # the most frequent by far (every poll of every module)
            return _TELEMETRY.pack(body.sequence, body.raw_count, body.servo_position, body.servo_target,
                                   body.magnets, body.battery_mv, body.flags, body.last_command_seq)
        if isinstance(body, (Ping, ServoHold)):
            return b""
        if isinstance(body, ServoTarget):
            return _SERVO.pack(body.position, body.max_speed)
        if isinstance(body, MagnetCmd):
            if len(body.actions) != 4:
                raise ProtocolError(f"MAGNET needs 4 actions, got {len(body.actions)}")
            v = 0
            for k, a in enumerate(body.actions):
                v |= (int(MagnetAction(a)) & 3) << (2 * k)
            return _MAGNET.pack(v)
        if isinstance(body, TelemetryRate):
            return _RATE.pack(body.period_ms)
        if isinstance(body, Ack):
            return _ACK.pack(body.attempts)
        if isinstance(body, Nack):
            return _NACK.pack(int(body.reason))
        if isinstance(body, Hello):
            fw = body.firmware_id.encode("ascii")[:FIRMWARE_ID_LEN]
            ident = b""
            if body.gateway_id is not None:
                gid = body.gateway_id.encode("ascii")
                if not 1 <= len(gid) <= GATEWAY_ID_LEN or b"\0" in gid:
                    raise ProtocolError(f"HELLO gateway_id {body.gateway_id!r}: 1..{GATEWAY_ID_LEN} ASCII "
                                        "characters, no NUL")
                ident = _HELLO_IDENTITY.pack(gid, body.session)
            if len(body.modules) > (MAX_PAYLOAD - _HELLO_HEAD.size - len(ident)) // 2:
                raise ProtocolError(f"HELLO lists too many modules ({len(body.modules)})")
            return _HELLO_HEAD.pack(body.protocol_version, int(body.reason), fw, body.radio_packets_per_s,
                                    body.window, len(body.modules)) + struct.pack(
                f"<{len(body.modules)}H", *body.modules) + ident
        if isinstance(body, GatewayStatus):
            return _GW_STATUS.pack(body.uptime_ms, body.radio_utilisation_permille, body.radio_packets_per_s,
                                   body.serial_rx_dropped, body.queue_depth)
        if isinstance(body, ModuleStatus):
            return _MOD_STATUS.pack(body.sent, body.acked, body.retries, body.lost, body.duplicates)
    except (struct.error, ValueError, UnicodeEncodeError) as err:
        raise ProtocolError(f"cannot encode {body!r}: {err}") from err
    raise ProtocolError(f"unknown body type {type(body).__name__}")


def decode_body(mtype: int, module: int, payload: bytes) -> Body | None:
    """Parse a payload of frame type `mtype`; None if the type is unknown or the length/values are wrong."""
    try:
        if mtype == MsgType.PING:
            return Ping() if not payload else None
        if mtype == MsgType.SERVO_HOLD:
            return ServoHold() if not payload else None
        if mtype == MsgType.SERVO_TARGET:
            p, s = _SERVO.unpack(payload)
            return ServoTarget(p, s)
        if mtype == MsgType.MAGNET:
            (v,) = _MAGNET.unpack(payload)
            acts = tuple(MagnetAction((v >> (2 * k)) & 3) for k in range(4))
            return MagnetCmd(acts)
        if mtype == MsgType.TELEMETRY_RATE:
            return TelemetryRate(*_RATE.unpack(payload))
        if mtype == MsgType.TELEMETRY:
            t = Telemetry(*_TELEMETRY.unpack(payload))
            return t if t.raw_count < 4096 and t.magnets < 16 else None
        if mtype == MsgType.ACK:
            return Ack(*_ACK.unpack(payload))
        if mtype == MsgType.NACK:
            return Nack(NackReason(_NACK.unpack(payload)[0]))
        if mtype == MsgType.HELLO:
            if len(payload) < _HELLO_HEAD.size:
                return None
            ver, reason, fw, cap, window, n = _HELLO_HEAD.unpack_from(payload)
            end = _HELLO_HEAD.size + 2 * n
            if len(payload) not in (end, end + _HELLO_IDENTITY.size):
                return None
            mods = struct.unpack_from(f"<{n}H", payload, _HELLO_HEAD.size)
            gateway_id: str | None = None
            session = SESSION_NONE
            if len(payload) > end:
                gid, session = _HELLO_IDENTITY.unpack_from(payload, end)
                gateway_id = gid.rstrip(b"\0").decode("ascii", "replace")
            return Hello(ver, HelloReason(reason), fw.rstrip(b"\0").decode("ascii", "replace"), cap, window,
                         tuple(mods), gateway_id, session)
        if mtype == MsgType.GATEWAY_STATUS:
            if module == GATEWAY_MODULE:
                return GatewayStatus(*_GW_STATUS.unpack(payload))
            return ModuleStatus(*_MOD_STATUS.unpack(payload))
    except (struct.error, ValueError):
        return None
    return None


def encode_frame(seq: int, module: int, body: Body) -> bytes:
    """Encode one frame, COBS-stuffed, with its trailing 0x00 delimiter."""
    if not 0 <= seq <= 0xFFFF or not 0 <= module <= 0xFFFF:
        raise ProtocolError(f"seq {seq} / module {module} out of u16 range")
    payload = encode_body(body)
    if len(payload) > MAX_PAYLOAD:
        raise ProtocolError(f"payload of {len(payload)} bytes exceeds {MAX_PAYLOAD}")
    raw = HEADER.pack(PROTOCOL_VERSION, int(_type_of(body)), len(payload), seq, module) + payload
    raw += struct.pack("<H", crc16_ccitt(raw))
    return cobs_encode(raw) + b"\x00"


# ---------------------------------------------------------------- streaming decoder

@dataclass
class DecoderStats:
    """Counters of a Decoder: frames accepted and dropped (by reason), bytes seen."""

    bytes_in: int = 0
    frames: int = 0
    dropped_cobs: int = 0
    dropped_short: int = 0
    dropped_crc: int = 0
    dropped_version: int = 0
    dropped_length: int = 0
    dropped_type: int = 0
    dropped_overrun: int = 0

    @property
    def dropped(self) -> int:
        """All dropped frames (any reason)."""
        return (self.dropped_cobs + self.dropped_short + self.dropped_crc + self.dropped_version
                + self.dropped_length + self.dropped_type + self.dropped_overrun)


class Decoder:
    """Streaming frame decoder: feed arbitrary bytes, get valid frames; never raises, resyncs on 0x00."""

    def __init__(self, accept: frozenset[MsgType] | None = None) -> None:
        self._buf = bytearray()
        self._overrun = False
        self._accept = accept
        self.stats = DecoderStats()

    def feed(self, data: bytes) -> list[Frame]:
        """Consume `data`; return the frames completed by it (corrupt ones are dropped and counted)."""
        frames: list[Frame] = []
        self.stats.bytes_in += len(data)
        start = 0
        while True:
            end = data.find(b"\x00", start)
            if end < 0:
                chunk = data[start:]
                if not self._overrun:
                    self._buf += chunk
                    if len(self._buf) > MAX_ENCODED:
                        self._buf.clear()
                        self._overrun = True
                        self.stats.dropped_overrun += 1
                return frames
            if self._overrun:
                self._overrun = False
                self._buf.clear()
            else:
                self._buf += data[start:end]
                if len(self._buf) > MAX_ENCODED:
                    self.stats.dropped_overrun += 1
                elif self._buf:
                    frame = self._parse(bytes(self._buf))
                    if frame is not None:
                        frames.append(frame)
                self._buf.clear()
            start = end + 1

    def _parse(self, encoded: bytes) -> Frame | None:
        raw = cobs_decode(encoded)
        s = self.stats
        if raw is None:
            s.dropped_cobs += 1
            return None
        if len(raw) < HEADER_LEN + CRC_LEN:
            s.dropped_short += 1
            return None
        body_end = len(raw) - CRC_LEN
        if crc16_ccitt(raw[:body_end]) != struct.unpack_from("<H", raw, body_end)[0]:
            s.dropped_crc += 1
            return None
        ver, mtype, plen, seq, module = HEADER.unpack_from(raw)
        if ver != PROTOCOL_VERSION:
            s.dropped_version += 1
            return None
        if plen != body_end - HEADER_LEN:
            s.dropped_length += 1
            return None
        if mtype not in MsgType.__members__.values() or (
                self._accept is not None and mtype not in self._accept):
            s.dropped_type += 1
            return None
        body = decode_body(mtype, module, raw[HEADER_LEN:body_end])
        if body is None:
            s.dropped_length += 1
            return None
        s.frames += 1
        return Frame(MsgType(mtype), seq, module, body)


# ---------------------------------------------------------------- duplicate suppression

@dataclass
class SequenceFilter:
    """Remembers the last `depth` sequence numbers per key; `is_new` is False for a repeat (counted)."""

    depth: int = 32
    duplicates: int = 0
    _seen: dict[object, OrderedDict[int, None]] = field(default_factory=dict)

    def is_new(self, key: object, seq: int) -> bool:
        """True the first time (key, seq) is seen within the recent window."""
        seen = self._seen.setdefault(key, OrderedDict())
        if seq in seen:
            self.duplicates += 1
            return False
        seen[seq] = None
        while len(seen) > self.depth:
            seen.popitem(last=False)
        return True


def unwrap_u16(previous: int, value: int) -> int:
    """Extend a wrapping u16 counter to an unbounded int given the previous unwrapped value."""
    delta = (value - previous) & 0xFFFF
    if delta >= 0x8000:
        delta -= 0x10000
    return previous + delta


# ---------------------------------------------------------------- radio payloads (gateway <-> module)

RADIO_HEADER = struct.Struct("<BH")  # type, seq


def encode_radio(mtype: MsgType, seq: int, body: Body) -> bytes:
    """Gateway <-> module nRF24 payload: type u8, seq u16, body; at most 32 bytes."""
    out = RADIO_HEADER.pack(int(mtype), seq & 0xFFFF) + encode_body(body)
    if len(out) > RADIO_MAX_PAYLOAD:
        raise ProtocolError(f"radio payload of {len(out)} bytes exceeds {RADIO_MAX_PAYLOAD}")
    return out


def decode_radio(payload: bytes) -> tuple[MsgType, int, Body] | None:
    """Parse a radio payload; None if malformed (the nRF24 CRC already guards it in the air)."""
    if len(payload) < RADIO_HEADER.size or len(payload) > RADIO_MAX_PAYLOAD:
        return None
    mtype, seq = RADIO_HEADER.unpack_from(payload)
    body = decode_body(mtype, 1, payload[RADIO_HEADER.size:])
    if body is None:
        return None
    return MsgType(mtype), seq, body


def max_command_frame_len() -> int:
    """Longest PC -> gateway frame on the wire (leading delimiter, encoded frame, trailing delimiter) [bytes]."""
    return 1 + max(len(encode_frame(0xFFFF, 0xFFFF, b)) for b in (
        Ping(), ServoTarget(-(2 ** 31), 0xFFFF), MagnetCmd((MagnetAction.RELEASE,) * 4),
        TelemetryRate(0xFFFF)))


def command_window() -> int:
    """Frames the PC may have unacknowledged so their bytes always fit the gateway's 64-byte RX buffer."""
    return max(1, GATEWAY_RX_BUFFER // max_command_frame_len())
