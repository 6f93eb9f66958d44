"""A rosbag2 bag writer (v9 metadata, MCAP storage) that splits files and survives a kill.

Files are `<bag>/<bag>_<i>.mcap`. Each finished file is closed with its full MCAP summary;
the active one is a valid summary-less MCAP after every flush (`FlushingMcapWriter`).
metadata.yaml is written when the bag opens and rewritten atomically whenever it would
change what a reader sees: a new topic (before its first message reaches the disk), every
flushed chunk (counts, times), every split and the close. So a SIGKILLed bag opens as it is
with every flushed message; `recovery.reindex` is for the rest (a torn last write).
"""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from rosbags.interfaces import (
    Connection,
    ConnectionExtRosbag2,
    MessageDefinition,
    MessageDefinitionFormat,
    Qos,
)

from .bagmeta import FileInfo, TopicInfo, dump_yaml, metadata_dict, qos_yaml, write_metadata
from .errors import BagWriteError
from .mcapio import FlushingMcapWriter


@dataclass(frozen=True)
class SplitPolicy:
    """When to start a new file: after `max_bytes` bytes or `max_duration_ns` of messages (0 = never)."""

    max_bytes: int = 0
    max_duration_ns: int = 0

    def __post_init__(self) -> None:
        """Reject negative limits and files too small to hold a chunk header."""
        if self.max_bytes < 0 or self.max_duration_ns < 0:
            raise BagWriteError(f"split limits must be >= 0, got {self.max_bytes} B, {self.max_duration_ns} ns")
        if 0 < self.max_bytes < 4096:
            raise BagWriteError(f"split size {self.max_bytes} B is below the 4096 B minimum")


class BagWriter:
    """Write serialized messages into a new bag directory; use as a context manager."""

    def __init__(self, path: Path | str, split: SplitPolicy = SplitPolicy(),
                 flush_interval_s: float = 0.5, custom_data: dict[str, str] | None = None) -> None:
        """Prepare (not create) the bag at `path`; BagWriteError if it exists already."""
        self.path = Path(path)
        if self.path.exists():
            raise BagWriteError(f"{self.path} exists already, not overwriting")
        if flush_interval_s <= 0:
            raise BagWriteError(f"flush interval must be > 0 s, got {flush_interval_s}")
        self.split = split
        self.flush_interval_s = flush_interval_s
        self.custom_data = dict(custom_data or {})
        self.topics: list[TopicInfo] = []
        self.files: list[FileInfo] = []
        self._connections: list[Connection] = []
        self._by_topic: dict[str, Connection] = {}
        self._file: FlushingMcapWriter | None = None
        self._schemas_in_file: set[str] = set()
        self._closed = False
        self._flushes_seen = 0
        self._flushed = FileInfo(path="")   # the active file as of its last flush
        self._topics_dirty = False          # topics added since metadata.yaml was written

    def __enter__(self) -> BagWriter:
        """Open the bag."""
        self.open()
        return self

    def __exit__(self, *exc: object) -> None:
        """Close the bag (also on error: what was written stays readable)."""
        self.close()

    @property
    def active_file(self) -> Path | None:
        """Path of the file being written, if any."""
        return self._file.path if self._file else None

    def open(self) -> None:
        """Create the bag directory and its first file."""
        try:
            self.path.mkdir(mode=0o755, parents=True)
        except FileExistsError:
            raise BagWriteError(f"{self.path} exists already, not overwriting") from None
        self._start_file()
        self._write_metadata()

    def _write_metadata(self, durable: bool = False) -> None:
        """Rewrite metadata.yaml (atomically) from what is on disk now: the active file as of
        its last flush, never the messages still pending in memory."""
        files = [*self.files[:-1], self._flushed] if self._file is not None else self.files
        write_metadata(self.path, metadata_dict(self.topics, files, self.custom_data), durable)

    def _before_flush(self) -> None:
        """A chunk is about to reach the disk: first list the topics it may hold for the first
        time (counts still as of the last flush), so metadata.yaml never misses a topic."""
        if self._topics_dirty:
            self._topics_dirty = False
            self._write_metadata()

    def _after_write(self) -> None:
        """Rewrite metadata.yaml if the active file flushed a chunk since the last look."""
        if self._file is not None and self._file.flushes != self._flushes_seen:
            self._flushes_seen = self._file.flushes
            cur = self.files[-1]   # a flush writes everything written so far
            self._flushed = FileInfo(cur.path, cur.start_ns, cur.end_ns, dict(cur.counts))
            self._write_metadata()

    def _start_file(self) -> None:
        name = f"{self.path.name}_{len(self.files)}.mcap"
        self._file = FlushingMcapWriter(self.path / name, self.flush_interval_s,
                                        before_flush=self._before_flush)
        self._flushes_seen = 0
        self.files.append(FileInfo(path=name))
        self._flushed = FileInfo(path=name)
        self._schemas_in_file = set()
        for conn, topic in zip(self._connections, self.topics):
            self._add_to_file(conn, topic)

    def _add_to_file(self, conn: Connection, topic: TopicInfo) -> None:
        assert self._file is not None
        if conn.msgtype not in self._schemas_in_file:
            self._file.add_msgtype(conn)
            self._schemas_in_file.add(conn.msgtype)
        self._file.add_connection(conn, qos_yaml(topic.qos))

    def add_topic(self, topic: str, msgtype: str, schema_text: str, rihs01: str,
                  qos: list[Qos] | None = None) -> Connection:
        """Register a topic (ros2msg schema text, RIHS01 hash); BagWriteError if already there."""
        if self._file is None or self._closed:
            raise BagWriteError(f"{self.path}: bag is not open")
        if topic in self._by_topic:
            raise BagWriteError(f"{self.path}: topic {topic} is registered already")
        info = TopicInfo(topic, msgtype, rihs01, list(qos or []))
        conn = Connection(
            id=len(self._connections) + 1, topic=topic, msgtype=msgtype,
            msgdef=MessageDefinition(MessageDefinitionFormat.MSG, schema_text), digest=rihs01,
            msgcount=0, ext=ConnectionExtRosbag2("cdr", list(qos or [])), owner=self,
        )
        self._connections.append(conn)
        self.topics.append(info)
        self._by_topic[topic] = conn
        self._add_to_file(conn, info)
        self._topics_dirty = True  # listed before any of its messages reaches the disk
        return conn

    def connection(self, topic: str) -> Connection:
        """The connection of a registered topic."""
        return self._by_topic[topic]

    def _needs_split(self, timestamp: int) -> bool:
        assert self._file is not None
        cur = self.files[-1]
        if not cur.message_count:
            return False
        if self.split.max_bytes and self._file.size_bytes() >= self.split.max_bytes:
            return True
        return bool(self.split.max_duration_ns and timestamp - cur.start_ns >= self.split.max_duration_ns)

    def write(self, conn: Connection, timestamp: int, data: bytes | memoryview) -> None:
        """Write one serialized CDR message (receive time in ns) as it is."""
        if self._file is None or self._closed:
            raise BagWriteError(f"{self.path}: bag is not open")
        if self._needs_split(timestamp):
            self._finish_file()
            self._start_file()
            self._write_metadata(durable=True)
        assert self._file is not None
        cur = self.files[-1]
        # counted first: a chunk this write flushes must be in the metadata written after it
        cur.counts[conn.topic] = cur.counts.get(conn.topic, 0) + 1
        cur.start_ns = min(cur.start_ns, timestamp)
        cur.end_ns = max(cur.end_ns, timestamp)
        self._file.write(conn, timestamp, data)
        self._after_write()

    def tick(self) -> None:
        """Flush the pending chunk if it is older than the flush interval (call when idle)."""
        if self._file is not None:
            self._file.tick()
            self._after_write()

    def flush(self) -> None:
        """Flush the pending chunk now (and metadata.yaml with it)."""
        if self._file is not None and self._file.chunk.msgs:
            self._file.close_chunk()
            self._after_write()

    def _finish_file(self) -> None:
        assert self._file is not None
        info = metadata_dict(self.topics, [self.files[-1]], self.custom_data)
        self._file.close(9, dump_yaml(info).strip())
        self._file = None

    def close(self) -> Path:
        """Close the active file and write metadata.yaml; returns its path. Idempotent."""
        meta = self.path / "metadata.yaml"
        if self._closed or self._file is None:
            return meta
        self._finish_file()
        self._closed = True
        return write_metadata(self.path, metadata_dict(self.topics, self.files, self.custom_data))
