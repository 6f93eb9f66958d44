"""Which topics to record and with which QoS (pure: no rclpy)."""
from __future__ import annotations

import re
from collections.abc import Iterable, Sequence
from dataclasses import dataclass

from .errors import TopicSelectionError

# Never recorded unless named explicitly: ROS's own logging and parameter chatter.
DEFAULT_EXCLUDE = r"^/(rosout|parameter_events)$"
# Topics of the recorder's own node that come and go with it.
_TOPIC_NAME_RE = re.compile(r"^/[A-Za-z0-9_~{}/]*[A-Za-z0-9_]$")


@dataclass(frozen=True)
class TopicSelector:
    """Explicit topic names, a regex, or everything; minus an exclude regex."""

    topics: tuple[str, ...] = ()
    regex: str | None = None
    all_topics: bool = False
    exclude: str | None = DEFAULT_EXCLUDE

    def __post_init__(self) -> None:
        """Validate names and compile the regexes; TopicSelectionError says which is bad."""
        modes = sum((bool(self.topics), self.regex is not None, self.all_topics))
        if modes == 0:
            raise TopicSelectionError("choose the topics: a list of names, --regex, or --all")
        if self.all_topics and (self.topics or self.regex is not None):
            raise TopicSelectionError("--all records every topic: do not combine it with names or --regex")
        for name in self.topics:
            if not _TOPIC_NAME_RE.match(name):
                raise TopicSelectionError(f"{name!r} is not an absolute topic name (e.g. /rhomorph/configuration)")
        for label, pattern in (("regex", self.regex), ("exclude", self.exclude)):
            if pattern is not None:
                try:
                    re.compile(pattern)
                except re.error as err:
                    raise TopicSelectionError(f"bad {label} {pattern!r}: {err}") from err

    def matches(self, topic: str) -> bool:
        """Whether `topic` is to be recorded (explicit names beat the exclude regex)."""
        if topic in self.topics:
            return True
        if self.exclude is not None and re.search(self.exclude, topic):
            return False
        if self.all_topics:
            return True
        return self.regex is not None and re.search(self.regex, topic) is not None

    def select(self, topics: Iterable[str]) -> list[str]:
        """The matching names among `topics`, sorted."""
        return sorted(t for t in set(topics) if self.matches(t))


@dataclass(frozen=True)
class QosChoice:
    """Reliability and durability for the recorder's subscription to one topic."""

    reliable: bool
    transient_local: bool


def adapt_qos(publishers: Sequence[tuple[bool, bool]]) -> QosChoice:
    """QoS compatible with every publisher, given (reliable, transient_local) per publisher.

    Reliable only if every publisher is reliable (a reliable reader matches no best-effort
    writer); transient-local likewise, so latched topics hand over their last sample.
    """
    if not publishers:
        raise TopicSelectionError("no publisher to match the QoS to")
    return QosChoice(reliable=all(r for r, _ in publishers),
                     transient_local=all(t for _, t in publishers))
