"""Bench of `record`: nothing lost at fleet rates, recorder CPU, and writer throughput.

Run with `make bench` (or `. scripts/env.sh && python bench/bench_record.py`). Prints:
1. offline writer throughput (messages/s, MB/s) of this package's BagWriter against rosbags'
   own MCAP Writer on the same 32-module telemetry stream, measured in this run (median of 3);
2. live recording over DDS: `publish_telemetry` (32 modules x R Hz) into `record`, published
   vs recorded counts per rate, recorder CPU share and the writer queue's high-water mark.
"""
from __future__ import annotations

import fcntl
import json
import os
import random
import re
import signal
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

WS = Path(__file__).resolve().parent.parent
LIB = WS / "install" / "rhomorph_experiments" / "lib" / "rhomorph_experiments"


def claim_domain() -> tuple[int, object]:
    """A ROS_DOMAIN_ID no test session holds (same lock files as the root conftest)."""
    ids = list(range(1, 102))
    random.SystemRandom().shuffle(ids)
    for d in ids:
        f = open(f"/tmp/rhomorph-ros-domain-{d}.lock", "w")  # noqa: SIM115 - held while running
        try:
            fcntl.flock(f, fcntl.LOCK_EX | fcntl.LOCK_NB)
            return d, f
        except OSError:
            f.close()
    raise RuntimeError("no free ROS_DOMAIN_ID")


def telemetry_stream(n_steps: int, modules: int = 32) -> list[tuple[str, int, bytes]]:
    """(topic, t_ns, CDR) for n_steps x modules ModuleTelemetry messages at 50 Hz."""
    from rclpy.serialization import serialize_message

    from rhomorph_msgs.msg import ModuleTelemetry

    out = []
    for k in range(n_steps):
        for i in range(1, modules + 1):
            m = ModuleTelemetry(module_id=i, sequence=k, theta=1.5)
            m.magnets = [1, 1, 1, 1]
            out.append((f"/rhomorph/module_{i}/telemetry", 1_000_000_000 + k * 20_000_000, bytes(serialize_message(m))))
    return out


def bench_writers(stream: list[tuple[str, int, bytes]]) -> None:
    """Offline: BagWriter (flushing, split) vs rosbags Writer on the same stream."""
    from rosbags.rosbag2 import StoragePlugin, Writer

    from rhomorph_experiments.bagwriter import BagWriter, SplitPolicy
    from rhomorph_experiments.msgdefs import MessageDefinitions

    defs = MessageDefinitions()
    text, rihs = defs.schema("rhomorph_msgs/msg/ModuleTelemetry")
    topics = sorted({t for t, _, _ in stream})
    nbytes = sum(len(d) for _, _, d in stream)

    def run_rosbags(path: Path) -> float:
        t0 = time.perf_counter()
        with Writer(path, version=9, storage_plugin=StoragePlugin.MCAP) as w:
            conns = {t: w.add_connection(t, "rhomorph_msgs/msg/ModuleTelemetry", msgdef=text, rihs01=rihs)
                     for t in topics}
            for t, ts, d in stream:
                w.write(conns[t], ts, d)
        return time.perf_counter() - t0

    def run_ours(path: Path, split: SplitPolicy) -> float:
        t0 = time.perf_counter()
        with BagWriter(path, split) as w:
            conns = {t: w.add_topic(t, "rhomorph_msgs/msg/ModuleTelemetry", text, rihs) for t in topics}
            for t, ts, d in stream:
                w.write(conns[t], ts, d)
                w.tick()
        return time.perf_counter() - t0

    results: dict[str, list[float]] = {"rosbags Writer (baseline)": [], "BagWriter": [],
                                       "BagWriter split 4 MB": []}
    with tempfile.TemporaryDirectory() as tmp:
        for k in range(3):
            results["rosbags Writer (baseline)"].append(run_rosbags(Path(tmp) / f"a{k}"))
            results["BagWriter"].append(run_ours(Path(tmp) / f"b{k}", SplitPolicy()))
            results["BagWriter split 4 MB"].append(run_ours(Path(tmp) / f"c{k}", SplitPolicy(max_bytes=4_000_000)))
    base = statistics.median(results["rosbags Writer (baseline)"])
    print(f"1. offline writer, {len(stream)} ModuleTelemetry messages ({nbytes / 1e6:.1f} MB payload), median of 3")
    for name, times in results.items():
        med = statistics.median(times)
        print(f"   {name:28s} {len(stream) / med:10.0f} msg/s {nbytes / med / 1e6:7.1f} MB/s"
              f"   time ratio vs baseline {med / base:.2f}")


def cpu_seconds(pid: int) -> float:
    """utime + stime of a process [s]."""
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def live(rate: float, modules: int, duration: float, env: dict[str, str], tmp: Path) -> dict:
    """One live run: recorder + publisher; returns counts and CPU."""
    bag = tmp / f"bag_{int(rate)}"
    rec = subprocess.Popen([str(LIB / "record"), "--all", "-o", str(bag)], env=env,
                           stdout=subprocess.PIPE, stderr=subprocess.STDOUT, start_new_session=True)
    try:
        time.sleep(1.0)
        c0, t0 = cpu_seconds(rec.pid), time.monotonic()
        pub = subprocess.run([str(LIB / "publish_telemetry"), "--modules", str(modules), "--rate", str(rate),
                              "--duration", str(duration), "--timeout", "60"], env=env, capture_output=True,
                             text=True, timeout=duration + 120, check=False)
        c1, t1 = cpu_seconds(rec.pid), time.monotonic()
        os.killpg(rec.pid, signal.SIGINT)
        log = rec.communicate(timeout=60)[0].decode()
    finally:
        if rec.poll() is None:
            os.killpg(rec.pid, signal.SIGKILL)
    res = json.loads([x for x in pub.stdout.splitlines() if x.startswith("{")][-1])
    from rosbags.rosbag2 import Reader

    with Reader(bag) as reader:
        recorded = {c.topic: c.msgcount for c in reader.connections}
    m = re.search(r"\((\d+) of (\d+) received", log)
    return {"rate": rate, "published": res["total"], "achieved_hz": res["achieved_rate_hz"],
            "recorded": sum(recorded.get(t, 0) for t in res["published"]),
            "per_topic_equal": all(recorded.get(t) == n for t, n in res["published"].items()),
            "cpu": (c1 - c0) / (t1 - t0), "written_log": m.group(0) if m else "?"}


def main() -> int:
    """Run both parts and print the figures."""
    stream = telemetry_stream(1000)
    bench_writers(stream)
    domain, lock = claim_domain()
    env = dict(os.environ, ROS_DOMAIN_ID=str(domain), ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST")
    duration = float(os.environ.get("BENCH_RECORD_SECONDS", "8"))
    print(f"2. live over DDS (domain {domain}): 32 modules, {duration:.0f} s per rate; recorder CPU = "
          f"share of one core while publishing")
    with tempfile.TemporaryDirectory() as tmp:
        for rate in (50.0, 100.0, 200.0):
            r = live(rate, 32, duration, env, Path(tmp))
            lost = r["published"] - r["recorded"]
            print(f"   {int(rate):4d} Hz x 32: published {r['published']:6d} (achieved {r['achieved_hz']:7.1f} msg/s)"
                  f"  recorded {r['recorded']:6d}  lost {lost:4d}  per-topic equal {r['per_topic_equal']}"
                  f"  recorder CPU {100 * r['cpu']:5.1f} %")
    lock.close()
    return 0


if __name__ == "__main__":
    sys.path.insert(0, str(WS / "src" / "rhomorph_experiments"))
    sys.exit(main())
