"""Bag writer, splitting and reindexing, read back with rosbags (no ROS graph needed)."""
from __future__ import annotations

import shutil
from pathlib import Path

import pytest
import yaml
from rclpy.serialization import serialize_message
from rhomorph_experiments.bagwriter import BagWriter, SplitPolicy
from rhomorph_experiments.errors import BagRecoveryError, BagWriteError
from rhomorph_experiments.mcapio import scan_mcap
from rhomorph_experiments.msgdefs import MessageDefinitions, typestore_from_schemas
from rhomorph_experiments.recovery import reindex
from rosbags.highlevel import AnyReader
from rosbags.rosbag2 import Reader

TEL = "rhomorph_msgs/msg/ModuleTelemetry"
CFG = "rhomorph_msgs/msg/FleetConfiguration"


@pytest.fixture(scope="module")
def defs() -> MessageDefinitions:
    return MessageDefinitions()


def _telemetry(module: int, seq: int) -> bytes:
    from rhomorph_msgs.msg import ModuleTelemetry

    m = ModuleTelemetry(module_id=module, sequence=seq, theta=0.01 * seq, servo_position=-seq)
    m.magnets = [1, 0, 1, 1]
    return bytes(serialize_message(m))


def _write(bag: BagWriter, defs: MessageDefinitions, n: int, modules: int = 2, step_ns: int = 1_000_000,
           on_step=None) -> None:
    text, rihs = defs.schema(TEL)
    conns = [bag.add_topic(f"/rhomorph/module_{i}/telemetry", TEL, text, rihs) for i in range(1, modules + 1)]
    for k in range(n):
        for i, c in enumerate(conns, start=1):
            bag.write(c, 1_000_000_000 + k * step_ns, _telemetry(i, k))
        if on_step:
            on_step(k)


def _read_all(path: Path) -> dict[str, list[int]]:
    out: dict[str, list[int]] = {}
    with AnyReader([path]) as reader:
        for conn, _t, raw in reader.messages():
            out.setdefault(conn.topic, []).append(reader.deserialize(raw, conn.msgtype).sequence)
    return out


def test_roundtrip_metadata_v9_mcap(tmp_path: Path, defs: MessageDefinitions) -> None:
    with BagWriter(tmp_path / "bag") as bag:
        _write(bag, defs, 300)
    meta = yaml.safe_load((tmp_path / "bag" / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    assert meta["version"] == 9 and meta["storage_identifier"] == "mcap"
    assert meta["message_count"] == 600 and meta["relative_file_paths"] == ["bag_0.mcap"]
    assert {t["topic_metadata"]["type_description_hash"] for t in meta["topics_with_message_count"]} == {
        defs.schema(TEL)[1]}
    seqs = _read_all(tmp_path / "bag")
    assert seqs == {f"/rhomorph/module_{i}/telemetry": list(range(300)) for i in (1, 2)}
    with Reader(tmp_path / "bag") as reader:
        assert reader.message_count == 600
        # decode with a typestore built only from the schema text embedded in the MCAP file
        conn = reader.connections[0]
        store = typestore_from_schemas([(conn.msgtype, conn.msgdef.data)])
        _c, _t, raw = next(iter(reader.messages()))
        msg = store.deserialize_cdr(raw, TEL)
        assert list(msg.magnets) == [1, 0, 1, 1] and msg.servo_position == 0


def test_split_by_size(tmp_path: Path, defs: MessageDefinitions) -> None:
    with BagWriter(tmp_path / "bag", SplitPolicy(max_bytes=64_000)) as bag:
        _write(bag, defs, 1000)
    files = sorted((tmp_path / "bag").glob("*.mcap"))
    assert len(files) >= 3
    for f in files:
        assert scan_mcap(f).complete
    # every file but the last reached the limit; none is far past it (summary overhead only)
    sizes = [f.stat().st_size for f in files]
    assert all(64_000 <= s < 64_000 * 1.5 for s in sizes[:-1])
    meta = yaml.safe_load((tmp_path / "bag" / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    assert len(meta["files"]) == len(files) and sum(f["message_count"] for f in meta["files"]) == 2000
    assert _read_all(tmp_path / "bag")["/rhomorph/module_2/telemetry"] == list(range(1000))


def test_split_by_duration(tmp_path: Path, defs: MessageDefinitions) -> None:
    # 1000 steps of 10 ms = 10 s of messages, 2.5 s per file -> 4 files
    with BagWriter(tmp_path / "bag", SplitPolicy(max_duration_ns=2_500_000_000)) as bag:
        _write(bag, defs, 1000, step_ns=10_000_000)
    meta = yaml.safe_load((tmp_path / "bag" / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    assert [f["message_count"] for f in meta["files"]] == [500, 500, 500, 500]
    assert all(f["duration"]["nanoseconds"] < 2_500_000_000 for f in meta["files"])
    assert _read_all(tmp_path / "bag")["/rhomorph/module_1/telemetry"] == list(range(1000))


def test_copy_of_a_live_bag_reads_as_it_is_and_reindex_indexes_it(tmp_path: Path,
                                                                   defs: MessageDefinitions) -> None:
    """A copy taken mid-write is what a SIGKILL leaves: finished files whole, the active one a
    summary-less MCAP up to its last flush, metadata.yaml listing all of them (issue 17.7)."""
    from mcap.reader import make_reader

    live = tmp_path / "live"
    snap = tmp_path / "killed"
    bag = BagWriter(live, SplitPolicy(max_bytes=64_000), flush_interval_s=60)
    bag.open()

    def snapshot(k: int) -> None:
        if k == 700:
            bag.flush()  # what the flush interval does on a running recorder
            shutil.copytree(live, snap)
    _write(bag, defs, 1000, on_step=snapshot)
    bag.close()
    meta = yaml.safe_load((snap / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    present = sorted((p.name for p in snap.glob("*.mcap")), key=lambda n: int(n[5:-5]))
    assert meta["relative_file_paths"] == present and len(present) >= 3
    assert meta["message_count"] == 1402              # exactly what is on disk, nothing pending
    active = snap / present[-1]
    scan = scan_mcap(active)
    assert scan.complete and not scan.indexed and scan.messages
    # as it is: rosbags (the analyses' reader) and the mcap library read every flushed message
    assert _read_all(snap) == {f"/rhomorph/module_{i}/telemetry": list(range(701)) for i in (1, 2)}
    with Reader(snap) as reader:
        assert reader.message_count == 1402 == sum(1 for _ in reader.messages())
    n = 0
    for f in present:
        with (snap / f).open("rb") as fh:
            n += sum(1 for _ in make_reader(fh).iter_messages())
    assert n == 1402
    meta_path, reports = reindex(snap)
    assert [r.was_complete for r in reports] == [True] * (len(present) - 1) + [False]
    assert reports[-1].was_readable and reports[-1].dropped_bytes == 0
    assert _read_all(snap)["/rhomorph/module_2/telemetry"] == list(range(701))
    assert scan_mcap(active).indexed
    meta = yaml.safe_load(meta_path.read_text())["rosbag2_bagfile_information"]
    assert meta["message_count"] == 1402 and meta["version"] == 9


def test_a_bag_reads_from_its_first_moment(tmp_path: Path, defs: MessageDefinitions) -> None:
    """Opened, a topic registered, messages pending but never flushed: an empty, valid bag."""
    bag = BagWriter(tmp_path / "bag", flush_interval_s=60)
    bag.open()
    with Reader(tmp_path / "bag") as reader:
        assert reader.message_count == 0 and not reader.connections
    _write(bag, defs, 5, modules=1)
    with Reader(tmp_path / "bag") as reader:        # nothing on disk yet: still the empty bag
        assert sum(1 for _ in reader.messages()) == 0 == reader.message_count
    bag.flush()                                      # the topic is listed before its chunk is written
    meta = yaml.safe_load((tmp_path / "bag" / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    assert [t["topic_metadata"]["name"] for t in meta["topics_with_message_count"]] == [
        "/rhomorph/module_1/telemetry"] and meta["message_count"] == 5
    assert _read_all(tmp_path / "bag") == {"/rhomorph/module_1/telemetry": list(range(5))}
    bag.close()
    assert scan_mcap(tmp_path / "bag" / "bag_0.mcap").indexed


def test_reindex_cut_mid_record(tmp_path: Path, defs: MessageDefinitions) -> None:
    with BagWriter(tmp_path / "bag", flush_interval_s=0.05) as bag:
        _write(bag, defs, 200, modules=1)
    f = tmp_path / "bag" / "bag_0.mcap"
    full = scan_mcap(f)
    # cut inside the summary section and again inside the data: salvage keeps whole chunks only
    raw = f.read_bytes()
    f.write_bytes(raw[: len(raw) - 100])
    _, reports = reindex(tmp_path / "bag")
    assert reports[0].messages == len(full.messages) == 200
    (tmp_path / "bag" / "metadata.yaml").unlink()
    raw = f.read_bytes()
    f.write_bytes(raw[: len(raw) // 2])
    _, reports = reindex(tmp_path / "bag")
    got = _read_all(tmp_path / "bag").get("/rhomorph/module_1/telemetry", [])
    assert got == list(range(len(got))) and reports[0].dropped_bytes > 0


def test_errors(tmp_path: Path, defs: MessageDefinitions) -> None:
    (tmp_path / "exists").mkdir()
    with pytest.raises(BagWriteError, match="exists already"):
        BagWriter(tmp_path / "exists")
    with pytest.raises(BagWriteError, match="4096"):
        SplitPolicy(max_bytes=100)
    with pytest.raises(BagWriteError, match=">= 0"):
        SplitPolicy(max_duration_ns=-1)
    bag = BagWriter(tmp_path / "b")
    with pytest.raises(BagWriteError, match="not open"):
        bag.add_topic("/x", TEL, *defs.schema(TEL))
    bag.open()
    bag.add_topic("/x", TEL, *defs.schema(TEL))
    with pytest.raises(BagWriteError, match="registered already"):
        bag.add_topic("/x", TEL, *defs.schema(TEL))
    bag.close()
    with pytest.raises(BagRecoveryError, match="no .mcap"):
        reindex(tmp_path / "exists")
    (tmp_path / "exists" / "x_0.mcap").write_bytes(b"not an mcap file at all")
    with pytest.raises(BagRecoveryError, match="not an MCAP file"):
        reindex(tmp_path / "exists")
