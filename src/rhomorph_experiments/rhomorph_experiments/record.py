"""`record`: record fleet topics into a rosbag2 bag (MCAP, v9 metadata) as serialized CDR.

    record [-o BAG] (TOPIC ... | --regex RE | --all) [--exclude RE]
           [--max-bag-size BYTES] [--max-bag-duration S] [--flush-interval S]
    record --reindex BAG        # salvage a bag whose recorder was killed
"""
from __future__ import annotations

import argparse
import signal
import sys
import threading
import time
from collections.abc import Sequence
from datetime import datetime
from pathlib import Path

from .bagwriter import BagWriter, SplitPolicy
from .errors import ExperimentsError, MessageDefinitionError
from .msgdefs import MessageDefinitions
from .selection import DEFAULT_EXCLUDE, TopicSelector, adapt_qos
from .writer_thread import QueuedBagWriter

SUBSCRIPTION_DEPTH = 1000   # reader-side queue: bursts wait here, not in the writer's history


def _positive(kind: type) -> object:
    def parse(text: str) -> object:
        value = kind(text)
        if value <= 0:
            raise argparse.ArgumentTypeError(f"must be > 0, got {text}")
        return value
    return parse


def _non_negative(kind: type) -> object:
    def parse(text: str) -> object:
        value = kind(text)
        if value < 0:
            raise argparse.ArgumentTypeError(f"must be >= 0, got {text}")
        return value
    return parse


def build_parser() -> argparse.ArgumentParser:
    """Every option of `record`, with its default, range and meaning (the one place they live)."""
    p = argparse.ArgumentParser(prog="record", description=__doc__.split("\n")[0],
                                formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    p.add_argument("topics", nargs="*", help="absolute topic names to record")
    p.add_argument("-o", "--output", type=Path, default=None,
                   help="bag directory to create (must not exist); default ./rhomorph_<date>_<time>")
    p.add_argument("-a", "--all", action="store_true", help="record every topic, also ones that appear later")
    p.add_argument("-e", "--regex", default=None, help="record topics matching this regex (re.search)")
    p.add_argument("-x", "--exclude", default=DEFAULT_EXCLUDE, help="never record topics matching this regex")
    p.add_argument("--max-bag-size", type=_non_negative(int), default=0,
                   help="start a new file after this many bytes (0 = never; >= 4096)")
    p.add_argument("--max-bag-duration", type=_non_negative(float), default=0.0,
                   help="start a new file after this many seconds of messages (0 = never)")
    p.add_argument("--flush-interval", type=_positive(float), default=0.5,
                   help="close and flush the pending MCAP chunk at least this often [s]: "
                        "the most a SIGKILL can lose")
    p.add_argument("--discovery-interval", type=_positive(float), default=0.5,
                   help="how often to look for new topics and publishers [s]")
    p.add_argument("--reindex", type=Path, default=None, metavar="BAG",
                   help="do not record: salvage the MCAP files of BAG and rebuild its metadata.yaml")
    return p


def _default_output() -> Path:
    return Path(datetime.now().strftime("rhomorph_%Y_%m_%d-%H_%M_%S"))


def _make_node(selector: TopicSelector, writer: QueuedBagWriter, discovery_interval: float):
    """Create the Recorder node (imports rclpy here so --reindex works without it)."""
    from rclpy.node import Node

    from .conversions import message_class, publisher_flags, qos_to_bag, subscription_qos

    class Recorder(Node):
        """Subscribes (raw) to every selected topic as its publishers appear; queues CDR bytes."""

        def __init__(self) -> None:
            super().__init__("rhomorph_recorder")
            self._selector = selector
            self._writer = writer
            self._defs = MessageDefinitions()
            self._subs: dict[str, object] = {}
            self._skipped: set[str] = set()
            self.received: dict[str, int] = {}
            self._timer = self.create_timer(discovery_interval, self.discover)
            self.discover()

        def discover(self) -> None:
            """Subscribe to selected topics that gained a publisher since the last look."""
            for topic, types in self.get_topic_names_and_types():
                if topic in self._subs or topic in self._skipped or not self._selector.matches(topic):
                    continue
                if len(types) != 1:
                    self.get_logger().warning(f"{topic} has several types {types}: not recorded")
                    self._skipped.add(topic)
                    continue
                pubs = self.get_publishers_info_by_topic(topic)
                if not pubs:
                    continue  # only subscribers so far: wait for a publisher to match its QoS
                msgtype = types[0]
                try:
                    schema, rihs01 = self._defs.schema(msgtype)
                    cls = message_class(msgtype)
                except MessageDefinitionError as err:
                    self.get_logger().warning(f"{topic}: not recorded: {err}")
                    self._skipped.add(topic)
                    continue
                choice = adapt_qos([publisher_flags(p.qos_profile) for p in pubs])
                self._writer.add_topic(topic, msgtype, schema, rihs01, [qos_to_bag(p.qos_profile) for p in pubs])
                self.received[topic] = 0
                self._subs[topic] = self.create_subscription(
                    cls, topic, self._callback_for(topic),
                    subscription_qos(choice, SUBSCRIPTION_DEPTH), raw=True)
                self.get_logger().info(
                    f"recording {topic} [{msgtype}] "
                    f"({'reliable' if choice.reliable else 'best effort'}, "
                    f"{'transient local' if choice.transient_local else 'volatile'})")

        def _callback_for(self, topic: str):
            clock = self.get_clock()
            put = self._writer.put
            received = self.received

            def on_message(data: bytes) -> None:
                received[topic] += 1
                put(topic, clock.now().nanoseconds, data)
            return on_message

        @property
        def topic_count(self) -> int:
            return len(self._subs)

    return Recorder()


def reindex_main(bag: Path) -> int:
    """CLI of --reindex: print what was salvaged."""
    from .recovery import reindex

    meta, reports = reindex(bag)
    for r in reports:
        if r.was_complete:
            state = "whole"
        elif r.was_readable:
            state = "indexed (it was readable without its summary)"
        else:
            state = f"salvaged ({r.dropped_bytes} partial bytes dropped)"
        print(f"{bag / r.path}: {r.messages} messages, {state}")
    print(f"wrote {meta}")
    return 0


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of `record`."""
    args = build_parser().parse_args(argv)
    try:
        if args.reindex is not None:
            return reindex_main(args.reindex)
        selector = TopicSelector(tuple(args.topics), args.regex, args.all, args.exclude)
        split = SplitPolicy(args.max_bag_size, int(args.max_bag_duration * 1e9))
        out = (args.output or _default_output()).resolve()
        bag = BagWriter(out, split, args.flush_interval,
                        custom_data={"recorder": "rhomorph_experiments record"})
    except ExperimentsError as err:
        print(f"record: {err}", file=sys.stderr)
        return 2
    return _record(selector, bag, args.discovery_interval)


def _record(selector: TopicSelector, bag: BagWriter, discovery_interval: float) -> int:
    import rclpy
    from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
    from rclpy.signals import SignalHandlerOptions

    stop = threading.Event()
    signame: list[str] = []

    def on_signal(signum: int, _frame: object) -> None:
        signame.append(signal.Signals(signum).name)
        stop.set()

    rclpy.init(signal_handler_options=SignalHandlerOptions.NO)
    signal.signal(signal.SIGINT, on_signal)
    signal.signal(signal.SIGTERM, on_signal)
    executor = SingleThreadedExecutor()
    node = None
    spinner = None
    writer = QueuedBagWriter(bag, on_error=lambda msg: stop.set())
    try:
        writer.start()
        node = _make_node(selector, writer, discovery_interval)
        log = node.get_logger()
        log.info(f"recording to {bag.path}")
        executor.add_node(node)

        def spin() -> None:
            try:
                executor.spin()
            except (ExternalShutdownException, KeyboardInterrupt):
                pass
        spinner = threading.Thread(target=spin, name="executor", daemon=True)
        spinner.start()
        while not stop.wait(0.2):
            pass
        log.info(f"{'/'.join(signame) or 'writer error'}: stopping, closing the bag")
    finally:
        executor.shutdown(timeout_sec=5.0)
        if spinner is not None:
            spinner.join(timeout=5.0)
        received = dict(node.received) if node is not None else {}
        t0 = time.monotonic()
        meta = writer.stop() if writer._started else None  # noqa: SLF001 - our own object
        if node is not None:
            log = node.get_logger()
            if writer.stats.error:
                log.error(f"bag writer failed: {writer.stats.error}")
            log.info(
                f"bag closed in {time.monotonic() - t0:.2f} s: {bag.path} "
                f"({writer.stats.total} of {sum(received.values())} received messages written, "
                f"{len(received)} topics, {len(bag.files)} file(s), metadata {meta})")
            node.destroy_node()
        rclpy.try_shutdown()
    return 1 if writer.stats.error else 0


if __name__ == "__main__":
    sys.exit(main())
