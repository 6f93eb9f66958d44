"""Our bags are standard rosbag2/MCAP: a second, independent reader (the `mcap` and
`mcap-ros2-support` packages, which share no code with rosbags or with our writer) reads a
bag that `record` wrote, topic by topic and message by message, and agrees with rosbags."""
from __future__ import annotations

import json
import signal
from pathlib import Path

import yaml
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from rhomorph_experiments.msgdefs import typestore_from_schemas
from rosbags.rosbag2 import Reader
from ros_testing import ProcessGroup, RosTestNode, executable, wait_for

PKG = "rhomorph_experiments"


def _rosbags(bag: Path) -> dict[str, list]:
    out: dict[str, list] = {}
    with Reader(bag) as reader:
        store = typestore_from_schemas({(c.msgtype, c.msgdef.data) for c in reader.connections})
        for conn, stamp, raw in reader.messages():
            out.setdefault(conn.topic, []).append((stamp, store.deserialize_cdr(raw, conn.msgtype)))
    return out


def _mcap(files: list[Path]) -> tuple[dict[str, list], dict[str, tuple[str, str]], dict[str, int]]:
    """Decoded messages per topic, (schema encoding, message encoding) per topic, and the
    message counts of the files' summaries."""
    msgs: dict[str, list] = {}
    enc: dict[str, tuple[str, str]] = {}
    counts: dict[str, int] = {}
    for f in files:
        with f.open("rb") as fh:
            reader = make_reader(fh, decoder_factories=[DecoderFactory()])
            header = reader.get_header()
            assert header.profile == "ros2", header
            summary = reader.get_summary()
            assert summary is not None and summary.statistics is not None, f
            for cid, n in summary.statistics.channel_message_counts.items():
                topic = summary.channels[cid].topic
                counts[topic] = counts.get(topic, 0) + n
            for schema, channel, message, decoded in reader.iter_decoded_messages(log_time_order=True):
                assert schema is not None
                enc[channel.topic] = (schema.encoding, channel.message_encoding)
                msgs.setdefault(channel.topic, []).append((message.log_time, decoded))
    return msgs, enc, counts


def test_mcap_reader_reads_every_message_of_a_recorded_bag(processes: ProcessGroup, ros_node: RosTestNode,
                                                          tmp_path: Path) -> None:
    from rhomorph_msgs.msg import FleetConfiguration, ModuleState

    latched = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.TRANSIENT_LOCAL)
    cfg_pub = ros_node.node.create_publisher(FleetConfiguration, "/rhomorph/configuration", latched)
    cfg = FleetConfiguration(root_module=1, root_edge=0)
    cfg.modules = [ModuleState(id=1, theta=1.5707963267948966), ModuleState(id=2, cell_x=1, theta=2.0)]
    cfg_pub.publish(cfg)
    bag = tmp_path / "bag"
    processes.start("record", [executable(PKG, "record"), "--regex",
                               r"^/rhomorph/(configuration|module_\d+/telemetry)$", "--max-bag-duration", "1",
                               "-o", str(bag)])
    pub = processes.start("publisher", [executable(PKG, "publish_telemetry"), "--modules", "3", "--rate", "50",
                                        "--duration", "2.5", "--timeout", "60", "--wait-modules", "1,2,3"])
    assert pub.wait(timeout=120) == 0, processes.log_text("publisher")
    published = json.loads([x for x in processes.log_text("publisher").splitlines() if x.startswith("{")][-1])["published"]
    wait_for(lambda: "recording /rhomorph/configuration" in processes.log_text("record"), 30,
             what="the recorder to pick up the latched configuration")
    processes.stop("record", sig=signal.SIGINT, timeout=30)
    meta = yaml.safe_load((bag / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    files = [bag / f for f in meta["relative_file_paths"]]
    assert len(files) >= 2  # split by duration: the reader follows every file

    theirs, enc, counts = _mcap(files)
    ours = _rosbags(bag)
    assert set(theirs) == set(ours) == set(published) | {"/rhomorph/configuration"}
    for topic in sorted(ours):
        assert enc[topic] == ("ros2msg", "cdr"), (topic, enc[topic])
        a, b = ours[topic], theirs[topic]
        assert len(a) == len(b) == counts[topic], topic
        if topic in published:
            assert len(a) == published[topic], topic
        for (ta, ma), (tb, mb) in zip(a, b):
            assert ta == tb, topic
            if topic == "/rhomorph/configuration":
                assert [m.id for m in mb.modules] == [1, 2] and mb.modules[1].theta == 2.0
                assert mb.root_module == ma.root_module == 1
                continue
            assert (mb.module_id, mb.sequence, mb.theta, mb.raw_count, list(mb.magnets), mb.link.acked) == \
                (ma.module_id, ma.sequence, ma.theta, ma.raw_count, list(ma.magnets), ma.link.acked), topic
        if topic != "/rhomorph/configuration":
            assert [m.sequence for _, m in b] == list(range(len(b))), topic
