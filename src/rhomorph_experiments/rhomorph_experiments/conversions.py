"""rclpy <-> model conversions of this package: QoS profiles and message classes."""
from __future__ import annotations

import importlib
from typing import Any

from rclpy.qos import (
    DurabilityPolicy,
    HistoryPolicy,
    LivelinessPolicy,
    QoSProfile,
    ReliabilityPolicy,
)
from rosbags.interfaces import (
    Qos,
    QosDurability,
    QosHistory,
    QosLiveliness,
    QosReliability,
    QosTime,
)

from .errors import MessageDefinitionError
from .selection import QosChoice

_REL = {ReliabilityPolicy.RELIABLE: QosReliability.RELIABLE,
        ReliabilityPolicy.BEST_EFFORT: QosReliability.BEST_EFFORT,
        ReliabilityPolicy.SYSTEM_DEFAULT: QosReliability.SYSTEM_DEFAULT}
_DUR = {DurabilityPolicy.TRANSIENT_LOCAL: QosDurability.TRANSIENT_LOCAL,
        DurabilityPolicy.VOLATILE: QosDurability.VOLATILE,
        DurabilityPolicy.SYSTEM_DEFAULT: QosDurability.SYSTEM_DEFAULT}
_HIST = {HistoryPolicy.KEEP_LAST: QosHistory.KEEP_LAST, HistoryPolicy.KEEP_ALL: QosHistory.KEEP_ALL,
         HistoryPolicy.SYSTEM_DEFAULT: QosHistory.SYSTEM_DEFAULT}
_LIVE = {LivelinessPolicy.AUTOMATIC: QosLiveliness.AUTOMATIC,
         LivelinessPolicy.MANUAL_BY_TOPIC: QosLiveliness.MANUAL_BY_TOPIC,
         LivelinessPolicy.SYSTEM_DEFAULT: QosLiveliness.SYSTEM_DEFAULT}

_INFINITE_NS = 0x7FFFFFFFFFFFFFFF


def _qtime(duration: Any) -> QosTime:
    """rclpy Duration as (sec, nsec); "infinite" is INT64_MAX ns = (9223372036, 854775807), as rosbag2 writes it."""
    ns = min(int(duration.nanoseconds), _INFINITE_NS)
    return QosTime(sec=ns // 1_000_000_000, nsec=ns % 1_000_000_000)


def qos_to_bag(profile: QoSProfile) -> Qos:
    """A publisher's rclpy QoS profile as the rosbags Qos stored in the bag's metadata."""
    return Qos(
        history=_HIST.get(profile.history, QosHistory.UNKNOWN),
        depth=int(profile.depth),
        reliability=_REL.get(profile.reliability, QosReliability.UNKNOWN),
        durability=_DUR.get(profile.durability, QosDurability.UNKNOWN),
        deadline=_qtime(profile.deadline),
        lifespan=_qtime(profile.lifespan),
        liveliness=_LIVE.get(profile.liveliness, QosLiveliness.UNKNOWN),
        liveliness_lease_duration=_qtime(profile.liveliness_lease_duration),
        avoid_ros_namespace_conventions=bool(profile.avoid_ros_namespace_conventions),
    )


def publisher_flags(profile: QoSProfile) -> tuple[bool, bool]:
    """(reliable, transient_local) of a publisher's profile."""
    return (profile.reliability == ReliabilityPolicy.RELIABLE,
            profile.durability == DurabilityPolicy.TRANSIENT_LOCAL)


def subscription_qos(choice: QosChoice, depth: int) -> QoSProfile:
    """The recorder's subscription profile for a QoS choice (keep-last `depth`)."""
    return QoSProfile(
        history=HistoryPolicy.KEEP_LAST, depth=depth,
        reliability=ReliabilityPolicy.RELIABLE if choice.reliable else ReliabilityPolicy.BEST_EFFORT,
        durability=DurabilityPolicy.TRANSIENT_LOCAL if choice.transient_local else DurabilityPolicy.VOLATILE,
    )


def message_class(msgtype: str) -> type:
    """The generated Python class of 'pkg/msg/Name' or an action topic type 'pkg/action/Name_FeedbackMessage'."""
    try:
        package, kind, name = msgtype.split("/")
        module = importlib.import_module(f"{package}.{kind}")
        if kind == "action":
            for suffix in ("FeedbackMessage", "Feedback", "Goal", "Result"):
                if name.endswith("_" + suffix):
                    action = getattr(module, name[: -len(suffix) - 1])
                    return getattr(action.Impl if suffix == "FeedbackMessage" else action, suffix)
        return getattr(module, name)
    except (ValueError, ImportError, AttributeError) as err:
        raise MessageDefinitionError(f"no Python class for {msgtype}: {err}") from err
