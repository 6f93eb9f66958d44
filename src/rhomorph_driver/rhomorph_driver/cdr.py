"""Pre-compiled CDR encodings of the driver's two per-telemetry messages (pure, no rclpy).

Every telemetry frame becomes a sensor_msgs/JointState and a rhomorph_msgs/ModuleTelemetry.
Filling rclpy message objects and letting rclpy convert and serialise them was about a third
of the link thread's time holding the GIL, the time the command path waits for. For one
module both messages have a fixed shape (the frame id and the joint name never change), so
their serialised form is one `struct.Struct` each: `pack` fills in the varying fields and the
publisher takes the bytes as they are (rclpy `Publisher.publish(bytes)`).

The layout is plain CDR (XCDR1, little endian), what rmw_fastrtps and rmw_cyclonedds put on
the wire: a 4-byte encapsulation header (0x00 0x01 0x00 0x00), then the fields in
declaration order, each aligned to its own size (at most 8) counted from the end of the
header; strings are a uint32 length including the NUL, the bytes, the NUL; sequences a uint32
count, then the elements. The driver checks the layout against the middleware's own
serialiser once at start-up and publishes message objects if they differ (ModuleDriver).
"""
from __future__ import annotations

import struct
from dataclasses import dataclass, field

ENCAPSULATION_CDR_LE = b"\x00\x01\x00\x00"
MAGNET_RELEASED = 0
MAGNET_HOLDING = 1


@dataclass
class _Layout:
    """Builds a little-endian struct format field by field, with CDR alignment padding."""

    fmt: list[str] = field(default_factory=lambda: ["<", "4s"])
    offset: int = 0  # bytes after the encapsulation header

    def _align(self, size: int) -> None:
        pad = -self.offset % size
        if pad:
            self.fmt.append(f"{pad}x")
            self.offset += pad

    def prim(self, code: str, count: int = 1) -> None:
        size = struct.calcsize("<" + code)
        self._align(min(size, 8))
        self.fmt.append(f"{count}{code}" if count > 1 else code)
        self.offset += size * count

    def const_string(self, text: str) -> bytes:
        """A string whose content never changes: its length word and bytes are a constant."""
        raw = text.encode("utf-8") + b"\x00"
        self.prim("I")
        self.fmt.append(f"{len(raw)}s")
        self.offset += len(raw)
        return raw

    def compile(self) -> struct.Struct:
        return struct.Struct("".join(self.fmt))


class JointStatePacker:
    """sensor_msgs/JointState with one joint (name, position; no velocity, no effort)."""

    def __init__(self, frame_id: str, joint: str) -> None:
        lay = _Layout()
        lay.prim("i")  # header.stamp.sec
        lay.prim("I")  # header.stamp.nanosec
        self._frame = lay.const_string(frame_id)
        lay.prim("I")  # name: 1 element
        self._joint = lay.const_string(joint)
        lay.prim("I")  # position: 1 element
        lay.prim("d")
        lay.prim("I")  # velocity: empty
        lay.prim("I")  # effort: empty
        self._struct = lay.compile()

    def pack(self, sec: int, nanosec: int, position: float) -> bytes:
        """The serialised message for a stamp (sec, nanosec) and θ [rad]."""
        return self._struct.pack(ENCAPSULATION_CDR_LE, sec, nanosec, len(self._frame), self._frame,
                                 1, len(self._joint), self._joint, 1, position, 0, 0)


class TelemetryPacker:
    """rhomorph_msgs/ModuleTelemetry of one module (header.frame_id fixed)."""

    def __init__(self, frame_id: str) -> None:
        lay = _Layout()
        lay.prim("i")  # header.stamp.sec
        lay.prim("I")  # header.stamp.nanosec
        self._frame = lay.const_string(frame_id)
        lay.prim("H")  # module_id
        lay.prim("I")  # sequence
        lay.prim("d")  # theta
        lay.prim("H")  # raw_count
        lay.prim("i")  # servo_position
        lay.prim("d")  # target_theta
        lay.prim("B")  # target_reached (CDR boolean: one byte 0 / 1)
        lay.prim("B", 4)  # magnets uint8[4]
        lay.prim("f")  # battery_voltage
        lay.prim("I", 6)  # link: sent, acked, retries, lost, duplicates, corrupt
        lay.prim("f")  # link.quality
        lay.prim("H")  # fault_flags
        self._struct = lay.compile()

    def pack(self, sec: int, nanosec: int, module_id: int, sequence: int, theta: float, raw_count: int,
             servo_position: int, target_theta: float, target_reached: bool, magnet_bits: int,
             battery_voltage: float, link: tuple[int, int, int, int, int, int, float],
             fault_flags: int) -> bytes:
        """The serialised message; `magnet_bits` bit k = connector Pk holding, `link` as in LinkStats."""
        return self._struct.pack(
            ENCAPSULATION_CDR_LE, sec, nanosec, len(self._frame), self._frame, module_id,
            sequence & 0xFFFFFFFF, theta, raw_count, servo_position, target_theta, 1 if target_reached else 0,
            magnet_bits & 1, (magnet_bits >> 1) & 1, (magnet_bits >> 2) & 1, (magnet_bits >> 3) & 1,
            battery_voltage, *link[:6], link[6], fault_flags & 0xFFFF)
