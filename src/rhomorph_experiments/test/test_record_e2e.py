"""`record` against real publishers over DDS: nothing lost, clean stops, kill recovery, splitting."""
from __future__ import annotations

import json
import signal
import subprocess
import time
from pathlib import Path

import pytest
import yaml
from rhomorph_experiments.mcapio import scan_mcap
from rhomorph_experiments.msgdefs import typestore_from_schemas
from rosbags.rosbag2 import Reader
from ros_testing import ProcessGroup, RosTestNode, executable, wait_for

PKG = "rhomorph_experiments"
TEL = "rhomorph_msgs/msg/ModuleTelemetry"


def _start_recorder(processes: ProcessGroup, args: list[str]) -> subprocess.Popen[bytes]:
    return processes.start("record", [executable(PKG, "record"), *args])


def _publish(processes: ProcessGroup, modules: int, rate: float, duration: float,
             extra: tuple[str, ...] = ()) -> subprocess.Popen[bytes]:
    return processes.start("publisher", [executable(PKG, "publish_telemetry"), "--modules", str(modules),
                                         "--rate", str(rate), "--duration", str(duration), "--timeout", "60",
                                         *extra])


def _published(processes: ProcessGroup, proc: subprocess.Popen[bytes], timeout: float = 120) -> dict:
    assert proc.wait(timeout=timeout) == 0, processes.log_text("publisher")
    line = [x for x in processes.log_text("publisher").splitlines() if x.startswith("{")][-1]
    return json.loads(line)


def _decode_all(bag: Path) -> tuple[dict, dict[str, list]]:
    """Metadata and per-topic decoded messages, decoded ONLY with the definitions in the bag."""
    meta = yaml.safe_load((bag / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    out: dict[str, list] = {}
    with Reader(bag) as reader:
        store = typestore_from_schemas({(c.msgtype, c.msgdef.data) for c in reader.connections})
        for conn, _t, raw in reader.messages():
            out.setdefault(conn.topic, []).append(store.deserialize_cdr(raw, conn.msgtype))
    return meta, out


def test_nothing_lost_at_32_modules_50_hz_sigint(processes: ProcessGroup, tmp_path: Path) -> None:
    bag = tmp_path / "bag"
    rec = _start_recorder(processes, ["--all", "-o", str(bag)])
    pub = _publish(processes, modules=32, rate=50, duration=3)
    published = _published(processes, pub)["published"]
    processes.stop("record", sig=signal.SIGINT, timeout=30)
    assert rec.returncode == 0
    meta, msgs = _decode_all(bag)
    assert meta["version"] == 9 and meta["storage_identifier"] == "mcap"
    recorded = {t: len(v) for t, v in msgs.items() if t in published}
    assert recorded == published                      # 32 topics x 150 messages, count for count
    assert sum(recorded.values()) == 32 * 150
    for topic, seq in msgs.items():                    # in order, no duplicate, custom type decoded
        assert [m.sequence for m in seq] == list(range(150)), topic
        assert all(m.module_id == int(topic.split("_")[1].split("/")[0]) for m in seq)
        assert list(seq[0].magnets) == [1, 1, 1, 1]
    meta_counts = {t["topic_metadata"]["name"]: t["message_count"] for t in meta["topics_with_message_count"]}
    assert {t: meta_counts[t] for t in published} == published
    assert "/rosout" not in meta_counts


def test_sigterm_regex_latched_topic_and_duration_split(processes: ProcessGroup, ros_node: RosTestNode,
                                                         tmp_path: Path) -> None:
    from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy

    from rhomorph_msgs.msg import FleetConfiguration, ModuleState

    latched = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE,
                         durability=DurabilityPolicy.TRANSIENT_LOCAL)
    cfg_pub = ros_node.node.create_publisher(FleetConfiguration, "/rhomorph/configuration", latched)
    cfg = FleetConfiguration(root_module=1, root_edge=0)
    cfg.modules = [ModuleState(id=1, theta=1.5707963267948966), ModuleState(id=2, cell_x=1, theta=2.0)]
    cfg_pub.publish(cfg)                               # published before the recorder exists
    bag = tmp_path / "bag"
    _start_recorder(processes, ["--regex", r"^/rhomorph/(configuration|module_[12]/telemetry)$",
                                "--max-bag-duration", "1", "-o", str(bag)])
    pub = _publish(processes, modules=4, rate=50, duration=3.5, extra=("--wait-modules", "1,2"))
    published = _published(processes, pub)["published"]
    wait_for(lambda: "recording /rhomorph/configuration" in processes.log_text("record"), 30,
             what="the recorder to pick up the latched configuration")
    processes.stop("record", sig=signal.SIGTERM, timeout=30)
    assert "SIGTERM: stopping" in processes.log_text("record")
    meta, msgs = _decode_all(bag)
    assert set(msgs) == {"/rhomorph/configuration", "/rhomorph/module_1/telemetry",
                         "/rhomorph/module_2/telemetry"}
    for t in ("/rhomorph/module_1/telemetry", "/rhomorph/module_2/telemetry"):
        assert len(msgs[t]) == published[t] == 175
    (got,) = msgs["/rhomorph/configuration"]
    assert [m.id for m in got.modules] == [1, 2] and got.modules[1].theta == 2.0
    topics = {t["topic_metadata"]["name"]: t["topic_metadata"] for t in meta["topics_with_message_count"]}
    assert topics["/rhomorph/configuration"]["offered_qos_profiles"][0]["durability"] == "transient_local"
    assert topics["/rhomorph/module_1/telemetry"]["offered_qos_profiles"][0]["durability"] == "volatile"
    files = sorted(bag.glob("*.mcap"))
    assert len(files) >= 3 and len(meta["files"]) == len(files)
    assert all(scan_mcap(f).complete for f in files)


def test_sigkill_leaves_a_bag_that_reads_as_it_is_and_reindex_indexes_it(processes: ProcessGroup,
                                                                           tmp_path: Path) -> None:
    bag = tmp_path / "bag"
    rec = _start_recorder(processes, ["--all", "--flush-interval", "0.2", "--max-bag-duration", "1",
                                      "-o", str(bag)])
    _publish(processes, modules=8, rate=50, duration=30)

    def active_file_has_flushed_messages() -> bool:
        files = sorted(bag.glob("bag_*.mcap"), key=lambda p: int(p.stem.split("_")[-1]))
        return len(files) >= 3 and bool(scan_mcap(files[-1]).messages)
    wait_for(active_file_has_flushed_messages, 60, interval=0.1,
             what="two finished files and flushed messages in the active one")
    processes.stop("record", sig=signal.SIGKILL)
    assert rec.returncode == -signal.SIGKILL
    processes.stop("publisher")
    files = sorted(bag.glob("bag_*.mcap"), key=lambda p: int(p.stem.split("_")[-1]))
    # as the kill left it: metadata.yaml lists every file, the active one summary-less, all readable
    meta = yaml.safe_load((bag / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    assert meta["relative_file_paths"] == [f.name for f in files]
    active = scan_mcap(files[-1])
    assert active.complete and not active.indexed
    before_meta, before = _decode_all(bag)
    n_before = sum(len(v) for v in before.values())
    assert n_before >= before_meta["message_count"] > 0
    for topic, seq in before.items():                  # each topic: an unbroken prefix of what was sent
        assert [m.sequence for m in seq] == list(range(len(seq))), topic
    # --reindex indexes the active file; nothing is added or lost
    out = subprocess.run([executable(PKG, "record"), "--reindex", str(bag)], capture_output=True,
                         text=True, timeout=60, check=False)
    assert out.returncode == 0, out.stderr
    assert "indexed (it was readable without its summary)" in out.stdout and "metadata.yaml" in out.stdout
    meta, msgs = _decode_all(bag)
    assert scan_mcap(files[-1]).indexed
    assert {t: [m.sequence for m in v] for t, v in msgs.items()} == \
        {t: [m.sequence for m in v] for t, v in before.items()}
    assert meta["message_count"] == n_before
    counts = {len(v) for v in msgs.values()}
    assert max(counts) - min(counts) <= 2              # all topics cut at (nearly) the same instant


def test_bad_arguments_exit_2_and_create_nothing(tmp_path: Path) -> None:
    rec = executable(PKG, "record")
    for args, needle in ([[], "choose the topics"], [["--regex", "("], "bad regex"],
                         [["--all", "--max-bag-size", "10"], "4096"]):
        out = subprocess.run([rec, *args, "-o", str(tmp_path / "bag")], capture_output=True, text=True,
                             timeout=30, check=False)
        assert out.returncode == 2 and needle in out.stderr
        assert not (tmp_path / "bag").exists()
    (tmp_path / "bag").mkdir()
    out = subprocess.run([rec, "--all", "-o", str(tmp_path / "bag")], capture_output=True, text=True,
                         timeout=30, check=False)
    assert out.returncode == 2 and "exists already" in out.stderr


def test_action_feedback_and_status_are_recorded(processes: ProcessGroup, ros_node: RosTestNode,
                                                 tmp_path: Path) -> None:
    from rclpy.action import ActionServer
    from rhomorph_planner.action_client import ThreadSafeActionClient

    from rhomorph_msgs.action import Reconfigure

    def execute(goal_handle):  # type: ignore[no-untyped-def]
        for step in range(3):
            fb = Reconfigure.Feedback(step=step, steps_total=3, phase=Reconfigure.Feedback.PHASE_MORPH,
                                      module_ids=[1, 3], target_theta=[2.0, 2.1], progress=(step + 1) / 3)
            goal_handle.publish_feedback(fb)
        goal_handle.succeed()
        return Reconfigure.Result(success=True, steps_executed=3, steps_total=3)
    server = ActionServer(ros_node.node, Reconfigure, "/rhomorph/reconfigure", execute_callback=execute)
    client = ThreadSafeActionClient(ros_node.node, Reconfigure, "/rhomorph/reconfigure")
    bag = tmp_path / "bag"
    _start_recorder(processes, ["--regex", r"^/rhomorph/reconfigure/_action/(feedback|status)$", "-o", str(bag)])
    wait_for(lambda: "recording /rhomorph/reconfigure/_action/feedback" in processes.log_text("record")
             and "recording /rhomorph/reconfigure/_action/status" in processes.log_text("record"), 30,
             what="the recorder to subscribe to the action topics")
    assert client.wait_for_server(timeout_sec=10)
    fut = client.send_goal_async(Reconfigure.Goal(dry_run=True))
    wait_for(lambda: fut.done(), 10, what="goal acceptance")
    res = fut.result().get_result_async()
    wait_for(lambda: res.done(), 10, what="the result")
    assert res.result().result.success
    time.sleep(0.5)                                    # the last status update is still in flight
    processes.stop("record", sig=signal.SIGINT, timeout=30)
    server.destroy()
    client.destroy()
    _meta, msgs = _decode_all(bag)
    fb = msgs["/rhomorph/reconfigure/_action/feedback"]
    assert [m.feedback.step for m in fb] == [0, 1, 2]
    assert list(fb[2].feedback.module_ids) == [1, 3] and fb[2].feedback.progress == 1.0
    assert len(set(bytes(m.goal_id.uuid) for m in fb)) == 1
    statuses = [s.status for arr in msgs["/rhomorph/reconfigure/_action/status"] for s in arr.status_list]
    assert 4 in statuses                               # GoalStatus.STATUS_SUCCEEDED


def test_demo_recording_helper(processes: ProcessGroup, tmp_path: Path) -> None:
    from rhomorph_experiments.demo_recording import Recording

    bag = tmp_path / "demo_bag"
    pub = None
    with Recording(bag, wait_topics=()) as rec:
        pub = _publish(processes, modules=2, rate=50, duration=1)
        published = _published(processes, pub)["published"]
    assert rec.bag == bag.resolve()
    meta, msgs = _decode_all(bag)
    assert {t: len(v) for t, v in msgs.items()} == published
    assert "bag closed" in rec.log_path.read_text()
    # the hook form (start/stop) replacing the earlier bag, and saying where it is
    said: list[str] = []
    rec = Recording(bag, overwrite=True, announce=said.append).start()
    assert rec.stop() == bag.resolve()
    assert said[0] == f"recording to {bag.resolve()}" and said[1].startswith("bag closed in ")
    assert str(bag.resolve()) in said[1]
    (bag / "notes.txt").write_text("mine")
    from rhomorph_experiments.errors import ScenarioError
    with pytest.raises(ScenarioError, match="not a bag, not removed"):
        Recording(bag, overwrite=True).start()
    assert (bag / "notes.txt").exists()
