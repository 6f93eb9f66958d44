"""Reindex a bag directory: salvage torn MCAP files, index summary-less ones, rebuild metadata.yaml.

After a SIGKILL the recorder's active file is a valid MCAP without a summary (it reads as it
is); only a kill inside a write leaves its last record cut short, with no footer. Either way
every complete record is read back and rewritten into a whole, indexed MCAP file (same
schemas, channels and message bytes); finished (indexed) files are kept as they are.
"""
from __future__ import annotations

import os
import re
from dataclasses import dataclass
from pathlib import Path

from rosbags.interfaces import Connection, ConnectionExtRosbag2, MessageDefinition, MessageDefinitionFormat
from rosbags.rosbag2.metadata import parse_qos

from .bagmeta import FileInfo, TopicInfo, dump_yaml, metadata_dict, write_metadata
from .errors import BagRecoveryError
from .mcapio import FlushingMcapWriter, ScanResult, scan_mcap
from .msgdefs import typestore_from_schemas


@dataclass
class FileReport:
    """What reindexing did to one file."""

    path: str
    was_complete: bool            # closed with its summary: left as it was
    messages: int
    dropped_bytes: int            # partial record bytes cut off the end
    was_readable: bool = True     # a valid MCAP as it was (summary-less), only indexed now


def _file_index(path: Path) -> tuple[int, str]:
    m = re.search(r"_(\d+)\.mcap$", path.name)
    return (int(m.group(1)) if m else -1, path.name)


def _rewrite(scan: ScanResult, topics: dict[int, TopicInfo]) -> None:
    """Write the scanned records into a whole MCAP file replacing `scan.path`."""
    tmp = scan.path.with_name(scan.path.name + ".reindex")
    if tmp.exists():
        tmp.unlink()
    writer = FlushingMcapWriter(tmp)
    conns: dict[int, Connection] = {}
    added: set[str] = set()
    for cid, ch in sorted(scan.channels.items()):
        schema = scan.schemas.get(ch.schema_id)
        if schema is None:
            raise BagRecoveryError(f"{scan.path}: channel {ch.topic} names missing schema {ch.schema_id}")
        t = topics[cid]
        conn = Connection(cid, ch.topic, schema.name, MessageDefinition(MessageDefinitionFormat.MSG, schema.data),
                          t.rihs01, 0, ConnectionExtRosbag2(ch.encoding, t.qos), None)
        if schema.name not in added:
            writer.add_msgtype(conn)
            added.add(schema.name)
        writer.add_connection(conn, ch.metadata.get("offered_qos_profiles", ""))
        conns[cid] = conn
    for cid, t_ns, data in scan.messages:
        writer.write(conns[cid], t_ns, data)
    info = FileInfo(path=scan.path.name)
    for cid, t_ns, _ in scan.messages:
        info.counts[conns[cid].topic] = info.counts.get(conns[cid].topic, 0) + 1
        info.start_ns, info.end_ns = min(info.start_ns, t_ns), max(info.end_ns, t_ns)
    writer.close(9, dump_yaml(metadata_dict(list(topics.values()), [info])).strip())
    os.replace(tmp, scan.path)


def reindex(bag_dir: Path | str) -> tuple[Path, list[FileReport]]:
    """Salvage every MCAP file in `bag_dir` and (re)write its metadata.yaml; returns (path, reports)."""
    bag_dir = Path(bag_dir)
    files = sorted(bag_dir.glob("*.mcap"), key=_file_index)
    if not files:
        raise BagRecoveryError(f"{bag_dir}: no .mcap files to reindex")
    topics_by_name: dict[str, TopicInfo] = {}
    infos: list[FileInfo] = []
    reports: list[FileReport] = []
    for path in files:
        if path.stat().st_size == 0:
            path.unlink()   # created, nothing ever flushed
            continue
        scan = scan_mcap(path)
        schemas = {s.name: s.data for s in scan.schemas.values()}
        store = typestore_from_schemas(schemas.items())
        per_channel: dict[int, TopicInfo] = {}
        for cid, ch in scan.channels.items():
            msgtype = scan.schemas[ch.schema_id].name
            qos = parse_qos(ch.metadata.get("offered_qos_profiles", ""))
            info = topics_by_name.get(ch.topic) or TopicInfo(ch.topic, msgtype, store.hash_rihs01(msgtype), qos)
            topics_by_name.setdefault(ch.topic, info)
            per_channel[cid] = info
        if not scan.indexed:
            _rewrite(scan, per_channel)
        fi = FileInfo(path=path.name)
        for cid, t_ns, _ in scan.messages:
            name = scan.channels[cid].topic
            fi.counts[name] = fi.counts.get(name, 0) + 1
            fi.start_ns, fi.end_ns = min(fi.start_ns, t_ns), max(fi.end_ns, t_ns)
        infos.append(fi)
        reports.append(FileReport(path.name, scan.indexed, len(scan.messages), scan.truncated_bytes,
                                  scan.complete))
    custom = {"recovered_by": "rhomorph_experiments record --reindex"}
    meta = write_metadata(bag_dir, metadata_dict(list(topics_by_name.values()), infos, custom))
    return meta, reports
