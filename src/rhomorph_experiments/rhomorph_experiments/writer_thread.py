"""The bag writer on its own thread, fed by a queue, so the executor never waits on disk."""
from __future__ import annotations

import queue
import threading
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

from rosbags.interfaces import Qos

from .bagwriter import BagWriter
from .errors import BagWriteError


@dataclass
class WriterStats:
    """Counters of the writer thread (messages per topic, queue high-water mark)."""

    written: dict[str, int] = field(default_factory=dict)
    enqueued: int = 0
    max_queue: int = 0
    error: str | None = None

    @property
    def total(self) -> int:
        """Messages written."""
        return sum(self.written.values())


# the queue's items: a topic registration, a message, or None (stop)
_TopicItem = tuple[str, str, str, str, str, list[Qos]]  # ("topic", name, type, schema, rihs01, qos)
_MessageItem = tuple[str, int, bytes]  # (topic, timestamp [ns], serialized message)


class QueuedBagWriter:
    """Owns a BagWriter; `put()` from any thread, the disk work happens in a worker thread."""

    def __init__(self, writer: BagWriter, idle_tick_s: float = 0.1,
                 on_error: Callable[[str], None] | None = None) -> None:
        """Wrap `writer` (not yet opened); `idle_tick_s` is how often an idle writer flushes."""
        self._writer = writer
        self._queue: queue.SimpleQueue[_TopicItem | _MessageItem | None] = queue.SimpleQueue()
        self._idle_tick_s = idle_tick_s
        self._on_error = on_error
        self.stats = WriterStats()
        self._thread = threading.Thread(target=self._run, name="bag-writer", daemon=True)
        self._started = False

    @property
    def path(self) -> Path:
        """The bag directory."""
        return self._writer.path

    def start(self) -> None:
        """Open the bag and start the worker thread."""
        self._writer.open()
        self._started = True
        self._thread.start()

    def add_topic(self, topic: str, msgtype: str, schema_text: str, rihs01: str, qos: list[Qos]) -> None:
        """Queue the registration of a topic (ordered before its first message)."""
        self._queue.put(("topic", topic, msgtype, schema_text, rihs01, qos))

    def put(self, topic: str, timestamp_ns: int, data: bytes) -> None:
        """Queue one serialized message; never blocks."""
        self._queue.put((topic, timestamp_ns, data))
        self.stats.enqueued += 1

    def _run(self) -> None:
        w = self._writer
        while True:
            try:
                item = self._queue.get(timeout=self._idle_tick_s)
            except queue.Empty:
                w.tick()
                continue
            if item is None:
                break
            try:
                if len(item) == 6:  # a registration (a message is a 3-tuple)
                    _, topic, msgtype, text, rihs01, qos = item
                    w.add_topic(topic, msgtype, text, rihs01, qos)
                    self.stats.written.setdefault(topic, 0)
                else:
                    topic, t_ns, data = item
                    w.write(w.connection(topic), t_ns, data)
                    self.stats.written[topic] += 1
                    depth = self._queue.qsize()
                    if depth > self.stats.max_queue:
                        self.stats.max_queue = depth
                    if depth == 0:
                        w.tick()
            except (BagWriteError, OSError) as err:
                self.stats.error = str(err)
                if self._on_error:
                    self._on_error(str(err))
                break

    def stop(self, timeout_s: float = 30.0) -> Path:
        """Write everything queued, close the bag (metadata.yaml) and return its path."""
        if not self._started:
            raise BagWriteError(f"{self._writer.path}: writer was never started")
        self._queue.put(None)
        self._thread.join(timeout=timeout_s)
        if self._thread.is_alive():
            raise BagWriteError(f"{self._writer.path}: writer thread did not drain within {timeout_s} s")
        return self._writer.close()
