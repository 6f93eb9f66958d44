"""ROS message <-> driver model conversions (the only place that knows both sides)."""
from __future__ import annotations

import math

from builtin_interfaces.msg import Time
from diagnostic_msgs.msg import DiagnosticStatus, KeyValue
from sensor_msgs.msg import JointState

from rhomorph_msgs.msg import LinkStats, MagnetCommand, ModuleTelemetry

from . import cdr
from . import protocol as p
from .errors import CommandRejectedError


def joint_name(module_id: int) -> str:
    """Joint name of a module's θ in JointState."""
    return f"module_{module_id}_theta"


def joint_state(module_id: int, theta: float, stamp: Time, msg: JointState | None = None) -> JointState:
    """JointState with one joint, θ [rad] (fills `msg` if given)."""
    if msg is None:
        msg = JointState()
    msg.header.stamp = stamp
    msg.header.frame_id = f"module_{module_id}"
    msg.name = [joint_name(module_id)]
    msg.position = [float(theta)]
    return msg


def link_stats(status: p.ModuleStatus | None, corrupt: int) -> LinkStats:
    """LinkStats from the gateway's per-module radio counters and the link's dropped-frame count."""
    msg = LinkStats(corrupt=min(corrupt, 2 ** 32 - 1))
    if status is None:
        msg.quality = math.nan
        return msg
    msg.sent, msg.acked, msg.retries = status.sent, status.acked, status.retries
    msg.lost, msg.duplicates = status.lost, status.duplicates
    attempts = status.sent + status.retries
    msg.quality = float(status.acked / attempts) if attempts else math.nan
    return msg


def link_tuple(link: LinkStats) -> tuple[int, int, int, int, int, int, float]:
    """LinkStats as the tuple cdr.TelemetryPacker takes."""
    return (link.sent, link.acked, link.retries, link.lost, link.duplicates, link.corrupt, link.quality)


def packers_agree(module_id: int, js_pack: cdr.JointStatePacker, tel_pack: cdr.TelemetryPacker) -> bool:
    """True if the middleware reads the packers' bytes as the messages built field by field.

    Checked at start-up (once per layout: driver_node._layout_agrees), on sample values, with the middleware's own
    (de)serialiser (rclpy.serialization); padding bytes may differ, the values may not.
    """
    from rclpy.serialization import deserialize_message, serialize_message

    stamp = Time(sec=1_700_000_123, nanosec=456_789)
    tel = p.Telemetry(4_000_000_001, 3001, -123456, 0, 0b1010, 11870, 0, 0)
    link = LinkStats(sent=7, acked=6, retries=5, lost=4, duplicates=3, corrupt=2, quality=0.75)
    want_js = joint_state(module_id, 1.2345, stamp)
    want_tel = telemetry_msg(module_id, tel, 2.25, tel.sequence, 1.75, True, 0x21, link, stamp)
    try:
        got_js = deserialize_message(js_pack.pack(stamp.sec, stamp.nanosec, 1.2345), JointState)
        got_tel = deserialize_message(tel_pack.pack(
            stamp.sec, stamp.nanosec, module_id, tel.sequence, 2.25, tel.raw_count, tel.servo_position, 1.75,
            True, tel.magnets, tel.battery_mv / 1000.0, link_tuple(link), 0x21), ModuleTelemetry)
    except Exception:  # noqa: BLE001 - any failure means: do not use the packers
        return False
    # the reference goes through the middleware too (float32 fields come back rounded)
    want_js = deserialize_message(serialize_message(want_js), JointState)
    want_tel = deserialize_message(serialize_message(want_tel), ModuleTelemetry)
    return bool(got_js == want_js and got_tel == want_tel)


def telemetry_msg(module_id: int, tel: p.Telemetry, theta: float, sequence: int, target: float,
                  reached: bool, fault_flags: int, link: LinkStats, stamp: Time,
                  msg: ModuleTelemetry | None = None) -> ModuleTelemetry:
    """ModuleTelemetry from a decoded telemetry frame and the driver's calibrated θ [rad] (fills `msg` if given)."""
    if msg is None:
        msg = ModuleTelemetry()
    msg.header.stamp = stamp
    msg.header.frame_id = f"module_{module_id}"
    msg.module_id = module_id
    msg.sequence = sequence & 0xFFFFFFFF
    msg.theta = float(theta)
    msg.raw_count = tel.raw_count
    msg.servo_position = tel.servo_position
    msg.target_theta = float(target)
    msg.target_reached = bool(reached)
    msg.magnets = [ModuleTelemetry.MAGNET_HOLDING if tel.magnets & (1 << k) else ModuleTelemetry.MAGNET_RELEASED
                   for k in range(4)]
    msg.battery_voltage = tel.battery_mv / 1000.0
    msg.link = link
    msg.fault_flags = fault_flags & 0xFFFF
    return msg


# the wire's FLAG_* -> ModuleTelemetry's FAULT_* (the one place they meet)
FAULT_OF_FLAG: dict[int, int] = {p.FLAG_ENCODER: ModuleTelemetry.FAULT_ENCODER,
                                 p.FLAG_SERVO_STALL: ModuleTelemetry.FAULT_SERVO_STALL,
                                 p.FLAG_LOW_BATTERY: ModuleTelemetry.FAULT_LOW_BATTERY,
                                 p.FLAG_BROWNOUT: ModuleTelemetry.FAULT_BROWNOUT,
                                 p.FLAG_RADIO: ModuleTelemetry.FAULT_RADIO}
_FLAG_MASK = sum(FAULT_OF_FLAG)
_FAULTS = [sum(fault for flag, fault in FAULT_OF_FLAG.items() if bits & flag) for bits in range(_FLAG_MASK + 1)]


def fault_flags(wire_flags: int) -> int:
    """ModuleTelemetry.fault_flags for a telemetry frame's flags (unknown bits dropped; a table
    lookup: it runs for every telemetry frame)."""
    return _FAULTS[wire_flags & _FLAG_MASK]


# MagnetCommand's KEEP/HOLD/RELEASE <-> the wire's MagnetAction (the one place they meet)
MAGNET_FROM_MSG: dict[int, p.MagnetAction] = {MagnetCommand.KEEP: p.MagnetAction.KEEP,
                                              MagnetCommand.HOLD: p.MagnetAction.HOLD,
                                              MagnetCommand.RELEASE: p.MagnetAction.RELEASE}


def magnet_actions(msg: MagnetCommand) -> tuple[p.MagnetAction, p.MagnetAction, p.MagnetAction, p.MagnetAction]:
    """Validated per-edge actions of a MagnetCommand; CommandRejectedError names the bad connector."""
    edges = list(msg.edges)
    if len(edges) != 4:
        raise CommandRejectedError(f"magnet command needs 4 connector entries, got {len(edges)}")
    acts = []
    for k, v in enumerate(edges):
        if v not in MAGNET_FROM_MSG:
            raise CommandRejectedError(f"connector P{k}: unknown magnet action {v} (KEEP=0, HOLD=1, RELEASE=2)")
        acts.append(MAGNET_FROM_MSG[v])
    return (acts[0], acts[1], acts[2], acts[3])


def diagnostic_status(name: str, hardware_id: str, level: bytes, message: str,
                      values: dict[str, object]) -> DiagnosticStatus:
    """A DiagnosticStatus with string key/values."""
    st = DiagnosticStatus(name=name, hardware_id=hardware_id, message=message)
    st.level = level
    st.values = [KeyValue(key=k, value=str(v)) for k, v in values.items()]
    return st
