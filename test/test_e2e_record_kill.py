"""End to end (issue 17.7): a recorder SIGKILLed in the middle of a run of the fake fleet leaves a
bag that opens as it is — no `record --reindex` — in rosbags, in the analyses' own reader and in
the second reader (mcap + mcap-ros2-support), with every message up to its last flush.

Before the fix the bag had no metadata.yaml (it was written only at a split or the close) and the
active MCAP file no footer: every reader refused it until `--reindex`.
"""
from __future__ import annotations

import signal
import threading
import time
from pathlib import Path

import yaml
from rhomorph_experiments.analysis.bagdata import load_bag
from rosbags.rosbag2 import Reader

from ros_testing import ProcessGroup, RosTestNode, executable, wait_for
from test_e2e_support import CONFIG_DIR, start_hardware

FLEET = CONFIG_DIR / "three_module.yaml"
MODULES = (1, 2, 3)
TOPICS = [f"/rhomorph/module_{m}/telemetry" for m in MODULES] + \
    [f"/rhomorph/module_{m}/joint_states" for m in MODULES]
FLUSH_S = 0.5


def _metadata(bag: Path) -> dict:
    return yaml.safe_load((bag / "metadata.yaml").read_text())["rosbag2_bagfile_information"]


def _meta_counts(meta: dict) -> dict[str, int]:
    return {t["topic_metadata"]["name"]: t["message_count"] for t in meta["topics_with_message_count"]}


def test_a_sigkilled_recorder_leaves_a_bag_that_opens_as_it_is(processes: ProcessGroup, ros_node: RosTestNode,
                                                               tmp_path: Path) -> None:
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory
    from rclpy.serialization import deserialize_message
    from rclpy.qos import QoSProfile, ReliabilityPolicy
    from sensor_msgs.msg import JointState

    from rhomorph_msgs.msg import ModuleTelemetry

    start_hardware(processes, FLEET, tmp_path)
    # what was published, as a second subscriber received it: (receive wall time, CDR bytes)
    seen: dict[str, list[tuple[float, bytes]]] = {t: [] for t in TOPICS}
    lock = threading.Lock()

    def keep(topic: str):  # type: ignore[no-untyped-def]
        def on_msg(data: bytes) -> None:
            with lock:
                seen[topic].append((time.time(), bytes(data)))
        return on_msg
    for t in TOPICS:
        cls = ModuleTelemetry if t.endswith("telemetry") else JointState
        ros_node.node.create_subscription(cls, t, keep(t), QoSProfile(
            depth=1000, reliability=ReliabilityPolicy.RELIABLE), raw=True)
    wait_for(lambda: all(seen[t] for t in TOPICS), 30.0, what="telemetry and joint states of every module")

    bag = tmp_path / "bag"
    rec = processes.start("record", [executable("rhomorph_experiments", "record"), "--regex",
                                     r"^/rhomorph/module_\d+/(telemetry|joint_states)$",
                                     "--flush-interval", str(FLUSH_S), "-o", str(bag)])
    wait_for(lambda: all(f"recording {t} " in processes.log_text("record") for t in TOPICS), 60.0,
             what="the recorder to subscribe to every topic")
    time.sleep(3.0)                                   # a few flushes; then kill it mid-run
    t_kill = time.time()
    processes.stop("record", sig=signal.SIGKILL)
    assert rec.returncode == -signal.SIGKILL
    time.sleep(0.5)
    with lock:
        published = {t: list(v) for t, v in seen.items()}
    meta = _metadata(bag)                            # as the kill left it: the last flush's
    flushed = _meta_counts(meta)
    assert meta["relative_file_paths"] == ["bag_0.mcap"] and meta["message_count"] == sum(flushed.values())

    # 1. rosbags, without --reindex
    recorded: dict[str, list[tuple[int, bytes]]] = {t: [] for t in TOPICS}
    with Reader(bag) as reader:
        assert {c.topic for c in reader.connections} == set(TOPICS)
        for conn, t_ns, raw in reader.messages():
            recorded[conn.topic].append((t_ns, bytes(raw)))
    for t in TOPICS:
        got = [raw for _t, raw in recorded[t]]
        assert len(got) >= flushed[t] > 0, t         # all that the last flush declared, or more
        mine = [raw for _t, raw in published[t]]
        # content and order: the bag holds an unbroken run of what was published, byte for byte
        start = mine.index(got[0])
        assert got == mine[start:start + len(got)], t
        # nothing before the last flush is lost: what the recorder missed at the end is its unflushed
        # tail, received within a flush interval (plus scheduling) of the kill
        lost = published[t][start + len(got):]
        assert all(w >= t_kill - (FLUSH_S + 2.0) for w, _ in lost), (t, t_kill - lost[0][0])
    telemetry = [deserialize_message(raw, ModuleTelemetry) for _t, raw in recorded[TOPICS[0]]]
    seqs = [m.sequence for m in telemetry]
    assert seqs == list(range(seqs[0], seqs[0] + len(seqs))) and all(m.module_id == 1 for m in telemetry)

    # 2. the analyses' own reader
    data = load_bag(bag)
    assert {t: data.topics[t] for t in TOPICS} == {t: len(v) for t, v in recorded.items()}
    assert [int(x) for x in data.telemetry[1].t_ns] == [t_ns for t_ns, _ in recorded[TOPICS[0]]]

    # 3. the second reader: the mcap library (summary-less: it scans the records) + mcap-ros2
    counts: dict[str, int] = {}
    with (bag / "bag_0.mcap").open("rb") as fh:
        reader2 = make_reader(fh, decoder_factories=[DecoderFactory()])
        assert reader2.get_summary() is None         # the recorder did not close it
        for _schema, channel, message, decoded in reader2.iter_decoded_messages(log_time_order=False):
            n = counts.get(channel.topic, 0)
            assert message.data == recorded[channel.topic][n][1]
            if channel.topic.endswith("telemetry"):
                assert decoded.module_id == int(channel.topic.split("_")[1].split("/")[0])
            counts[channel.topic] = n + 1
    assert counts == {t: len(v) for t, v in recorded.items()}
