"""Topic selection and QoS adaptation (pure)."""
from __future__ import annotations

import pytest
from rhomorph_experiments.errors import TopicSelectionError
from rhomorph_experiments.selection import QosChoice, TopicSelector, adapt_qos

TOPICS = ["/rhomorph/module_1/telemetry", "/rhomorph/module_12/telemetry", "/rhomorph/module_1/joint_states",
          "/rosout", "/parameter_events", "/diagnostics", "/rhomorph/reconfigure/_action/feedback"]


def test_explicit_list() -> None:
    sel = TopicSelector(topics=("/diagnostics", "/rosout"))
    assert sel.select(TOPICS) == ["/diagnostics", "/rosout"]  # explicit names beat the exclude


def test_regex() -> None:
    sel = TopicSelector(regex=r"module_1/")
    assert sel.select(TOPICS) == ["/rhomorph/module_1/joint_states", "/rhomorph/module_1/telemetry"]


def test_all_excludes_ros_chatter_but_keeps_action_topics() -> None:
    sel = TopicSelector(all_topics=True)
    got = sel.select(TOPICS)
    assert "/rosout" not in got and "/parameter_events" not in got
    assert "/rhomorph/reconfigure/_action/feedback" in got and len(got) == 5


def test_all_with_custom_exclude() -> None:
    # a custom exclude replaces the default one, so /rosout is recorded then
    got = TopicSelector(all_topics=True, exclude="telemetry").select(TOPICS)
    assert got == sorted(t for t in TOPICS if "telemetry" not in t)
    assert "/rosout" in got


@pytest.mark.parametrize("kwargs, match", [
    ({}, "choose the topics"),
    ({"all_topics": True, "regex": "x"}, "do not combine"),
    ({"topics": ("relative/name",)}, "not an absolute topic name"),
    ({"regex": "("}, "bad regex"),
    ({"all_topics": True, "exclude": "[z"}, "bad exclude"),
])
def test_bad_selection(kwargs: dict, match: str) -> None:
    with pytest.raises(TopicSelectionError, match=match):
        TopicSelector(**kwargs)


def test_adapt_qos() -> None:
    assert adapt_qos([(True, True)]) == QosChoice(True, True)
    assert adapt_qos([(True, True), (True, False)]) == QosChoice(True, False)
    assert adapt_qos([(False, False), (True, True)]) == QosChoice(False, False)
    with pytest.raises(TopicSelectionError, match="no publisher"):
        adapt_qos([])


def test_qos_to_bag_matches_rosbag2_spelling() -> None:
    from rclpy.duration import Duration
    from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
    from rhomorph_experiments.conversions import qos_to_bag, subscription_qos
    from rosbags.interfaces import QosDurability, QosReliability

    prof = QoSProfile(depth=1, reliability=ReliabilityPolicy.BEST_EFFORT, durability=DurabilityPolicy.TRANSIENT_LOCAL)
    prof.deadline = Duration(nanoseconds=2**63 - 1)
    prof.lifespan = Duration(seconds=3, nanoseconds=5)
    q = qos_to_bag(prof)
    assert q.reliability == QosReliability.BEST_EFFORT and q.durability == QosDurability.TRANSIENT_LOCAL
    assert (q.deadline.sec, q.deadline.nsec) == (9223372036, 854775807)
    assert (q.lifespan.sec, q.lifespan.nsec) == (3, 5) and q.depth == 1
    sub = subscription_qos(QosChoice(reliable=False, transient_local=True), depth=1000)
    assert sub.reliability == ReliabilityPolicy.BEST_EFFORT and sub.durability == DurabilityPolicy.TRANSIENT_LOCAL
    assert sub.depth == 1000
