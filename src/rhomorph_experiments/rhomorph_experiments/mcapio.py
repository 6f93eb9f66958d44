"""MCAP files of a rosbag2 bag: a flushing writer on top of rosbags' and a salvaging scanner.

rosbags' McapWriter keeps the current chunk (up to 1 MiB) in memory and writes the index
and footer only at close. Here every closed chunk is flushed to the OS at once, followed by
a summary-less footer, and a chunk is also closed when it is older than `flush_interval_s`:
a killed recorder leaves a file that reads as it is, missing at most that much.
`scan_mcap` reads a file record by record and stops at the first incomplete one, which is
how a torn (killed mid-write, cut) file is salvaged.
"""
from __future__ import annotations

import os
import struct
import time
from collections import defaultdict
from collections.abc import Callable
from dataclasses import dataclass, field
from importlib.metadata import version
from io import BytesIO
from pathlib import Path

from rosbags.interfaces import Connection
from rosbags.rosbag2.storage_mcap import McapWriter, PendingChunk, decompress, write_record, write_string

from .errors import BagRecoveryError

MAGIC = b"\x89MCAP0\r\n"
OP_HEADER, OP_FOOTER, OP_SCHEMA, OP_CHANNEL, OP_MESSAGE, OP_CHUNK = 0x01, 0x02, 0x03, 0x04, 0x05, 0x06
OP_DATA_END = 0x0F
FOOTER_LEN = 37


# What follows the data after every flush: a Data End record (no CRC) and a Footer whose
# summary_start is 0 ("no summary"), then the closing magic. Readers that find no summary scan
# the records (rosbags' meta_scan/messages_scan, mcap's NonSeekingReader fallback).
TRAILER = (bytes([OP_DATA_END]) + struct.pack("<QI", 4, 0)
           + bytes([OP_FOOTER]) + struct.pack("<QQQI", 20, 0, 0, 0) + MAGIC)


class _Staged(BytesIO):
    """An in-memory stand-in for the file that reports file offsets (base + position)."""

    def __init__(self, base: int) -> None:
        super().__init__()
        self.base = base

    def tell(self) -> int:
        """The file offset this buffer's end will have once it is written at `base`."""
        return self.base + super().tell()

    def close(self) -> None:
        """Keep the bytes (McapWriter.close closes its file at the end)."""


class FlushingMcapWriter(McapWriter):
    """rosbags' MCAP writer on an explicit file path that keeps the file readable as it grows.

    Every closed chunk goes to the OS at once, with a trailer (Data End, a summary-less Footer,
    the magic) behind it; the next chunk overwrites the trailer and brings its own. So after a
    SIGKILL the file is a valid MCAP without a summary (readers scan it), up to the last
    flushed chunk; only a kill inside that one write(2) leaves a torn end (`record --reindex`).
    A chunk is closed at `max_chunk_bytes` or when older than `flush_interval_s`. At close the
    usual summary (indexes, statistics, rosbag2 metadata record) replaces the trailer.
    """

    def __init__(self, file_path: Path, flush_interval_s: float = 0.5,
                 max_chunk_bytes: int = 1 << 20,
                 before_flush: Callable[[], None] | None = None) -> None:
        """Create `file_path` (must not exist) and write the MCAP header; times in seconds.
        `before_flush` is called before each chunk is written."""
        # Mirrors McapWriter.__init__, which derives the file name from the bag directory.
        self.path = file_path
        self._fd = os.open(file_path, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o644)
        self._data_end = 0            # file offset where the trailer starts
        head = _Staged(0)
        head.write(MAGIC)
        rec = BytesIO()
        write_string(rec, "ros2")
        write_string(rec, f"rosbags-{version('rosbags')}")
        write_record(head, OP_HEADER, rec)
        self.bio = head
        self.schemas = []
        self.channels = []
        self.chunks = []
        self.chunk = PendingChunk(2**63 - 1, 0, BytesIO(), defaultdict(list))
        self.compression = ""
        self.compressor = lambda x: x
        self.message_start_time = 2**63 - 1
        self.message_end_time = 0
        self.channel_stats = {}
        self.flush_interval_s = flush_interval_s
        self.max_chunk_bytes = max_chunk_bytes
        self.flushes = 0              # chunks handed to the OS so far
        self._before_flush = before_flush
        self._chunk_opened = time.monotonic()
        self._commit(head.getvalue(), trailer=True)

    def _commit(self, data: bytes, trailer: bool) -> None:
        """Write `data` at the trailer's place (plus a new trailer) in one pwrite."""
        out = memoryview(data + TRAILER if trailer else data)
        offset = self._data_end
        while out:
            n = os.pwrite(self._fd, out, offset)
            out, offset = out[n:], offset + n
        self._data_end += len(data)

    def close_chunk(self) -> None:
        """Write the pending chunk and its message indexes with a trailer, then hand them to the OS."""
        if self._before_flush is not None:
            self._before_flush()
        self.bio = _Staged(self._data_end)
        super().close_chunk()
        self._commit(self.bio.getvalue(), trailer=True)
        self.flushes += 1
        self._chunk_opened = time.monotonic()

    def write(self, connection: Connection, timestamp: int, data: bytes | memoryview) -> None:
        """Append one serialized message (timestamp in ns) to the pending chunk."""
        if not self.chunk.msgs:
            self._chunk_opened = time.monotonic()
        super().write(connection, timestamp, data)
        if self.chunk.bio.tell() >= self.max_chunk_bytes:
            self.close_chunk()
        else:
            self.tick()

    def tick(self) -> None:
        """Close the pending chunk if it holds messages older than the flush interval."""
        if self.chunk.msgs and time.monotonic() - self._chunk_opened >= self.flush_interval_s:
            self.close_chunk()

    def size_bytes(self) -> int:
        """Bytes written so far plus the pending chunk."""
        return self._data_end + self.chunk.bio.tell()

    def close(self, version: int, metadata: str) -> None:
        """Flush the pending chunk, replace the trailer by the full summary and close the file."""
        if self.chunk.bio.tell():
            self.close_chunk()
        self.bio = _Staged(self._data_end)
        super().close(version, metadata)   # writes the summary into the staged buffer
        self._commit(self.bio.getvalue(), trailer=False)
        os.ftruncate(self._fd, self._data_end)
        os.close(self._fd)

    def abort(self) -> None:
        """Close without a summary (the file keeps its summary-less trailer)."""
        os.close(self._fd)


@dataclass
class ScannedSchema:
    """A schema record: id, type name, encoding ('ros2msg') and definition text."""

    id: int
    name: str
    encoding: str
    data: str


@dataclass
class ScannedChannel:
    """A channel record: id, schema id, topic, message encoding and metadata map."""

    id: int
    schema_id: int
    topic: str
    encoding: str
    metadata: dict[str, str]


@dataclass
class ScanResult:
    """What a record-by-record scan of one MCAP file found."""

    path: Path
    complete: bool                     # footer present and valid
    indexed: bool = False              # ... and it points at a summary (a closed file)
    schemas: dict[int, ScannedSchema] = field(default_factory=dict)
    channels: dict[int, ScannedChannel] = field(default_factory=dict)
    messages: list[tuple[int, int, bytes]] = field(default_factory=list)  # (channel id, log time ns, data)
    valid_bytes: int = 0               # offset just after the last complete record
    truncated_bytes: int = 0           # bytes after it (a partial record)

    def counts(self) -> dict[int, int]:
        """Message count per channel id."""
        out: dict[int, int] = defaultdict(int)
        for cid, _t, _d in self.messages:
            out[cid] += 1
        return dict(out)


def _string(buf: memoryview, pos: int) -> tuple[str, int]:
    (n,) = struct.unpack_from("<I", buf, pos)
    return bytes(buf[pos + 4:pos + 4 + n]).decode(), pos + 4 + n


def _inner_records(buf: memoryview, res: ScanResult) -> None:
    """Parse schema/channel/message records of a (decompressed) chunk or the data section."""
    pos = 0
    while pos + 9 <= len(buf):
        op = buf[pos]
        (length,) = struct.unpack_from("<Q", buf, pos + 1)
        body = buf[pos + 9:pos + 9 + length]
        if len(body) < length:
            return
        _record(op, body, res)
        pos += 9 + length


def _record(op: int, body: memoryview, res: ScanResult) -> None:
    if op == OP_SCHEMA:
        (sid,) = struct.unpack_from("<H", body, 0)
        name, p = _string(body, 2)
        enc, p = _string(body, p)
        data, p = _string(body, p)
        res.schemas[sid] = ScannedSchema(sid, name, enc, data)
    elif op == OP_CHANNEL:
        cid, sid = struct.unpack_from("<HH", body, 0)
        topic, p = _string(body, 4)
        enc, p = _string(body, p)
        (mlen,) = struct.unpack_from("<I", body, p)
        p += 4
        end = p + mlen
        meta: dict[str, str] = {}
        while p < end:
            k, p = _string(body, p)
            v, p = _string(body, p)
            meta[k] = v
        res.channels[cid] = ScannedChannel(cid, sid, topic, enc, meta)
    elif op == OP_MESSAGE:
        (cid,) = struct.unpack_from("<H", body, 0)
        (log_time,) = struct.unpack_from("<Q", body, 6)
        res.messages.append((cid, log_time, bytes(body[22:])))


def scan_mcap(path: Path) -> ScanResult:
    """Read every complete record of an MCAP file, stopping at the first partial one."""
    raw = path.read_bytes()
    if len(raw) < len(MAGIC) or raw[:len(MAGIC)] != MAGIC:
        raise BagRecoveryError(f"{path}: not an MCAP file (bad or missing magic)")
    # The footer record (op, length, 20-byte body) plus the closing magic is the last 37 bytes.
    complete = len(raw) >= len(MAGIC) + FOOTER_LEN and raw.endswith(MAGIC) \
        and raw[-FOOTER_LEN] == OP_FOOTER
    indexed = complete and struct.unpack_from("<Q", raw, len(raw) - FOOTER_LEN + 9)[0] != 0
    res = ScanResult(path=path, complete=complete, indexed=indexed)
    buf = memoryview(raw)
    pos = len(MAGIC)
    while pos + 9 <= len(buf):
        op = buf[pos]
        (length,) = struct.unpack_from("<Q", buf, pos + 1)
        if pos + 9 + length > len(buf):
            break
        body = buf[pos + 9:pos + 9 + length]
        if op == OP_CHUNK:
            _start, _end, usize, crc = struct.unpack_from("<QQQI", body, 0)
            comp, p = _string(body, 28)
            (csize,) = struct.unpack_from("<Q", body, p)
            data = bytes(body[p + 8:p + 8 + csize])
            try:
                inner = decompress(data, comp, usize, crc)
            except Exception as err:
                raise BagRecoveryError(f"{path}: chunk at byte {pos} is damaged: {err}") from err
            _inner_records(memoryview(inner), res)
        elif op in (OP_DATA_END, OP_FOOTER):
            pos += 9 + length
            res.valid_bytes = pos
            break
        elif op in (OP_SCHEMA, OP_CHANNEL, OP_MESSAGE):
            _record(op, body, res)
        pos += 9 + length
        res.valid_bytes = pos
    if not complete:
        res.truncated_bytes = len(raw) - res.valid_bytes
    return res
