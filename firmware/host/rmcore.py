"""ctypes access to the firmware core (build/host/librmcore.so): the same C that runs on the
ATmega328P, driven from Python by the tests and by radio_bridge.py. No rclpy."""
from __future__ import annotations

import ctypes as C
import subprocess
import threading
from pathlib import Path

FIRMWARE = Path(__file__).resolve().parent.parent
LIB_PATH = FIRMWARE / "build" / "host" / "librmcore.so"
GATEWAY_HOST = FIRMWARE / "build" / "host" / "gateway_host"
_build_lock = threading.Lock()


def build_host() -> None:
    """`make -C firmware host` (incremental): the shared library and the host gateway."""
    with _build_lock:
        subprocess.run(["make", "-s", "-C", str(FIRMWARE), "host"], check=True)


class RadioJob(C.Structure):
    """rm_radio_job_t."""

    _fields_ = [("module", C.c_uint16), ("len", C.c_uint8), ("arc", C.c_uint8),
                ("is_command", C.c_uint8), ("payload", C.c_uint8 * 12)]


WRITE_FN = C.CFUNCTYPE(None, C.c_void_p, C.POINTER(C.c_uint8), C.c_uint16)
_lib: C.CDLL | None = None


def lib() -> C.CDLL:
    """The loaded core library (built first if needed)."""
    global _lib
    if _lib is None:
        build_host()
        L = C.CDLL(str(LIB_PATH))
        u8, u16, u32, i32, vp = C.c_uint8, C.c_uint16, C.c_uint32, C.c_int32, C.c_void_p
        sig = {
            "rm_crc16": (u16, [C.c_char_p, C.c_size_t, u16]),
            "rm_cobs_encode": (C.c_size_t, [C.c_char_p, C.c_size_t, C.c_char_p]),
            "rm_cobs_decode": (C.c_int, [C.c_char_p, C.c_size_t, C.c_char_p]),
            "rm_frame_encode": (C.c_size_t, [u8, u16, u16, C.c_char_p, u8, C.c_char_p]),
            "rm_dec_init": (None, [vp, vp]),
            "rm_dec_feed": (C.c_int, [vp, u8, vp]),
            "rm_dec_dropped": (u16, [vp]),
            "rm_dec_get_stat": (u16, [vp, u8]),
            "rm_dec_sizeof": (u32, []),
            "rm_frame_sizeof": (u32, []),
            "rm_gw_sizeof": (u32, []),
            "rm_gw_init": (None, [vp, C.POINTER(u16), u8, C.c_char_p, u32, u32, WRITE_FN, vp]),
            "rm_gw_rx_byte": (None, [vp, u8, u32]),
            "rm_gw_tick": (None, [vp, u32]),
            "rm_gw_next_radio": (C.c_int, [vp, u32, C.POINTER(RadioJob)]),
            "rm_gw_radio_done": (None, [vp, u32, u8, C.c_char_p, u8]),
            "rm_gw_get_queue_len": (u8, [vp]),
            "rm_gw_get_dropped": (u16, [vp]),
            "rm_gw_get_bad_ack_payloads": (u16, [vp]),
            "rm_gw_get_stat": (u32, [vp, u16, u8]),
            "rm_gw_get_period": (u16, [vp, u16]),
            "rm_mod_sizeof": (u32, []),
            "rm_mod_init": (None, [vp, u16, u32]),
            "rm_mod_set_inputs": (None, [vp, u32, u8, u16, u8, i32, u16, u16]),
            "rm_mod_on_radio": (C.c_int, [vp, u32, C.c_char_p, u8]),
            "rm_mod_telemetry": (u8, [vp, C.c_char_p]),
            "rm_mod_get_servo_valid": (u8, [vp]), "rm_mod_get_servo_target": (i32, [vp]),
            "rm_mod_get_servo_speed": (u16, [vp]), "rm_mod_get_coils": (u8, [vp]),
            "rm_mod_get_failsafe": (u8, [vp]), "rm_mod_get_flags": (u16, [vp]),
            "rm_mod_get_duplicates": (u16, [vp]), "rm_mod_get_applied": (u16, [vp]),
            "rm_mod_get_malformed": (u16, [vp]), "rm_mod_get_last_command_seq": (u16, [vp]),
        }
        for name, (res, args) in sig.items():
            fn = getattr(L, name)
            fn.restype = res
            fn.argtypes = args
        _lib = L
    return _lib


COIL_SENSE_NONE = 0xFFFF


class Decoder:
    """rm_decoder_t with the gateway's accepted types (accept=None: every known type)."""

    STATS = ("frames", "cobs", "short", "crc", "version", "length", "type", "overrun")

    def __init__(self, accept: bytes | None = None) -> None:
        L = lib()
        self._buf = C.create_string_buffer(L.rm_dec_sizeof())
        self._accept = C.create_string_buffer(accept + b"\0") if accept is not None else None
        self._frame = C.create_string_buffer(L.rm_frame_sizeof())
        L.rm_dec_init(self._buf, self._accept)

    def feed(self, data: bytes) -> list[tuple[int, int, int, bytes]]:
        """Frames (type, seq, module, payload) completed by `data`."""
        L = lib()
        out = []
        for b in data:
            if L.rm_dec_feed(self._buf, b, self._frame):
                raw = self._frame.raw
                out.append((raw[0], raw[2] | raw[3] << 8, raw[4] | raw[5] << 8, raw[6:6 + raw[1]]))
        return out

    def stats(self) -> dict[str, int]:
        """Counters by name."""
        return {n: lib().rm_dec_get_stat(self._buf, i) for i, n in enumerate(self.STATS)}


class Gateway:
    """The gateway core; serial output collects in `out`."""

    def __init__(self, ids: list[int], now_ms: int, gateway_id: str | None = "gw0", session: int = 0) -> None:
        """`gateway_id`/`session`: HELLO's identity block (gateway_id None: none, as older firmware)."""
        self._buf = C.create_string_buffer(lib().rm_gw_sizeof())
        self.out = bytearray()
        self._cb = WRITE_FN(self._write)  # kept alive as long as the gateway
        self.gateway_id = gateway_id
        self.session = session
        self.reset(ids, now_ms)

    def _write(self, _ctx: int, data: C._Pointer[C.c_uint8], n: int) -> None:
        self.out += C.string_at(data, n)

    def reset(self, ids: list[int], now_ms: int) -> None:
        """rm_gw_init: the Nano's reset (sends HELLO)."""
        arr = (C.c_uint16 * max(1, len(ids)))(*ids)
        gid = None if self.gateway_id is None else self.gateway_id.encode("ascii")
        lib().rm_gw_init(self._buf, arr, len(ids), gid, self.session, now_ms & 0xFFFFFFFF, self._cb, None)

    def take(self) -> bytes:
        """Serial bytes written since the last take."""
        data = bytes(self.out)
        self.out.clear()
        return data

    def rx(self, data: bytes, now_ms: int) -> None:
        """Bytes from the PC."""
        for b in data:
            lib().rm_gw_rx_byte(self._buf, b, now_ms & 0xFFFFFFFF)

    def tick(self, now_ms: int) -> None:
        lib().rm_gw_tick(self._buf, now_ms & 0xFFFFFFFF)

    def next_radio(self, now_ms: int) -> RadioJob | None:
        """The radio exchange due now, or None."""
        job = RadioJob()
        return job if lib().rm_gw_next_radio(self._buf, now_ms & 0xFFFFFFFF, C.byref(job)) else None

    def radio_done(self, now_ms: int, attempts: int, ack: bytes = b"") -> None:
        lib().rm_gw_radio_done(self._buf, now_ms & 0xFFFFFFFF, attempts, ack, len(ack))

    def stat(self, module: int, which: str) -> int:
        """Radio counter of a module: sent, acked, retries, lost, duplicates."""
        return lib().rm_gw_get_stat(self._buf, module, ("sent", "acked", "retries", "lost", "duplicates").index(which))

    def period(self, module: int) -> int:
        return lib().rm_gw_get_period(self._buf, module)

    @property
    def queue_len(self) -> int:
        return lib().rm_gw_get_queue_len(self._buf)

    @property
    def dropped(self) -> int:
        return lib().rm_gw_get_dropped(self._buf)

    @property
    def bad_ack_payloads(self) -> int:
        return lib().rm_gw_get_bad_ack_payloads(self._buf)


def job_payload(job: RadioJob) -> bytes:
    """The radio payload of a job."""
    return bytes(job.payload[:job.len])


class Module:
    """The module core."""

    def __init__(self, module_id: int, now_ms: int) -> None:
        self._buf = C.create_string_buffer(lib().rm_mod_sizeof())
        self.module_id = module_id
        lib().rm_mod_init(self._buf, module_id, now_ms & 0xFFFFFFFF)

    def tick(self, now_ms: int, raw: int = 1024, servo: int = 0, battery_mv: int = 12000,
             encoder_ok: bool = True, servo_ok: bool = True, coil_ma: int = COIL_SENSE_NONE) -> None:
        lib().rm_mod_set_inputs(self._buf, now_ms & 0xFFFFFFFF, int(encoder_ok), raw, int(servo_ok), servo,
                                battery_mv, coil_ma)

    def on_radio(self, now_ms: int, payload: bytes) -> int:
        return lib().rm_mod_on_radio(self._buf, now_ms & 0xFFFFFFFF, payload, len(payload))

    def telemetry(self) -> bytes:
        buf = C.create_string_buffer(32)
        n = lib().rm_mod_telemetry(self._buf, buf)
        return buf.raw[:n]

    def __getattr__(self, name: str) -> int:
        fn = getattr(lib(), f"rm_mod_get_{name}", None)
        if fn is None:
            raise AttributeError(name)
        return int(fn(self._buf))
