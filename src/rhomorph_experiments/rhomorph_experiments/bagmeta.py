"""rosbag2 metadata.yaml (version 9, MCAP storage) for a bag made of one or more files."""
from __future__ import annotations

import os
from dataclasses import dataclass, field
from io import StringIO
from pathlib import Path
from typing import Any

from rosbags.interfaces import Qos
from rosbags.rosbag2.metadata import dump_qos_v9
import yaml as pyyaml
from ruamel.yaml import YAML

BAG_VERSION = 9
STORAGE_ID = "mcap"


@dataclass
class TopicInfo:
    """One recorded topic: name, type, RIHS01 hash and the publishers' QoS profiles."""

    name: str
    msgtype: str
    rihs01: str
    qos: list[Qos] = field(default_factory=list)
    serialization_format: str = "cdr"


@dataclass
class FileInfo:
    """One storage file of the bag: relative path, first/last message time [ns], counts per topic."""

    path: str
    start_ns: int = 2**63 - 1
    end_ns: int = 0
    counts: dict[str, int] = field(default_factory=dict)

    @property
    def message_count(self) -> int:
        """Messages in this file."""
        return sum(self.counts.values())


def qos_yaml(qos: list[Qos]) -> str:
    """Offered QoS profiles as the YAML string stored in an MCAP channel's metadata."""
    stream = StringIO()
    yaml = YAML(typ="safe")
    yaml.default_flow_style = False
    yaml.dump(dump_qos_v9(qos), stream)
    return stream.getvalue().strip()


def metadata_dict(topics: list[TopicInfo], files: list[FileInfo],
                  custom_data: dict[str, str] | None = None) -> dict[str, Any]:
    """The 'rosbag2_bagfile_information' mapping of a v9 bag over `files` (in order)."""
    counted = [f for f in files if f.message_count]
    start = min((f.start_ns for f in counted), default=0)
    end = max((f.end_ns for f in counted), default=0)
    totals = {t.name: sum(f.counts.get(t.name, 0) for f in files) for t in topics}
    return {
        "version": BAG_VERSION,
        "storage_identifier": STORAGE_ID,
        "duration": {"nanoseconds": max(0, end - start)},
        "starting_time": {"nanoseconds_since_epoch": start},
        "message_count": sum(totals.values()),
        "topics_with_message_count": [
            {
                "topic_metadata": {
                    "name": t.name,
                    "type": t.msgtype,
                    "serialization_format": t.serialization_format,
                    "offered_qos_profiles": dump_qos_v9(t.qos),
                    "type_description_hash": t.rihs01,
                },
                "message_count": totals[t.name],
            }
            for t in topics
        ],
        "compression_format": "",
        "compression_mode": "",
        "relative_file_paths": [f.path for f in files],
        "files": [
            {
                "path": f.path,
                "starting_time": {"nanoseconds_since_epoch": f.start_ns if f.message_count else 0},
                "duration": {"nanoseconds": max(0, f.end_ns - f.start_ns) if f.message_count else 0},
                "message_count": f.message_count,
            }
            for f in files
        ],
        "custom_data": dict(custom_data) if custom_data else None,
        "ros_distro": "jazzy",
    }


def dump_yaml(data: dict[str, Any]) -> str:
    """Block-style YAML text of `data` (PyYAML's libyaml emitter: the metadata is rewritten
    while recording, and ruamel's pure-Python one took 0.8 s for 38 topics on a busy machine)."""
    dumper = getattr(pyyaml, "CSafeDumper", pyyaml.SafeDumper)
    return pyyaml.dump(data, Dumper=dumper, default_flow_style=False, sort_keys=False)


def write_metadata(bag_dir: Path, info: dict[str, Any], durable: bool = True) -> Path:
    """Atomically (tmp + rename) write <bag_dir>/metadata.yaml from an information mapping.

    `durable`: fsync before the rename (survives a power cut; at a split and the close). The
    rewrites while recording skip it: the rename alone is atomic against a killed process,
    and an fsync can take seconds on a busy disk (the writer thread would fall behind)."""
    path = bag_dir / "metadata.yaml"
    tmp = bag_dir / "metadata.yaml.tmp"
    with tmp.open("w", encoding="utf-8") as f:
        f.write(dump_yaml({"rosbag2_bagfile_information": info}))
        f.flush()
        if durable:
            os.fsync(f.fileno())
    os.replace(tmp, path)
    return path
