#!/usr/bin/env python3
"""Benchmark of the gateway link, all across processes: fake_hardware <-> ptys <-> fleet process(es) <-> DDS.

Scenarios, in one run:
  A. 7 modules @ 50 Hz on one gateway (one fleet process)
  B. 32 modules on one gateway asking for 100 Hz: the radio caps what it carries (one fleet process)
  C. 100 modules over 5 gateways (20 each) @ 50 Hz, one fleet process per gateway
Figures per scenario, from the drivers' own /diagnostics: achieved telemetry rate per module
(median / min), serial bytes/s per gateway against 115200 and 1 Mbaud (10 bits per byte),
radio utilisation (gateway status), command latency ROS message in (the middleware's reception
time, from the message info) -> frame written (median, p99; pooled over the gateways through
the drivers' latency histograms) while this script publishes servo targets. The fake hardware
runs at nice 10 (it stands in for radios that cost the PC no CPU; on a kernel with autogroup
scheduling that is its session's nice, see autogroup_nice); scenario C is repeated with it at
normal priority ("C0") to show what sharing two cores with the simulator costs. Baselines measured in the same run:
encode + write of one frame straight through pyserial on a pty, without ROS; and per scenario the
machine's scheduling floor, the wake-up lateness of a separate idle process during the measurement.
"""
from __future__ import annotations

import math
import os
import signal
import statistics
import subprocess
import sys
import tempfile
import threading
import time
import tty
from collections import defaultdict
from pathlib import Path

import rclpy
import serial
import yaml
from diagnostic_msgs.msg import DiagnosticArray
from rclpy.executors import SingleThreadedExecutor

from rhomorph_driver import protocol as p
from rhomorph_common.threads import SpinThread
from rhomorph_driver.link_stats import histogram_quantile
from rhomorph_msgs.msg import ServoCommand

WS = Path(__file__).resolve().parent.parent
LIB = WS / "install" / "rhomorph_driver" / "lib" / "rhomorph_driver"
WARMUP_S = 4.0
MEASURE_S = 12.0
SIM_NICE = 10  # the fake hardware stands in for radios that use no PC CPU: it yields the cores first


PROBE = r"""
import sys, time
end = time.monotonic() + float(sys.argv[1]); late = []
while time.monotonic() < end:
    t0 = time.monotonic(); time.sleep(0.001); late.append(time.monotonic() - t0 - 0.001)
late.sort(); print(late[len(late) // 2], late[int(0.99 * (len(late) - 1))])
"""


def start_probe(seconds: float) -> subprocess.Popen:
    """The machine's scheduling floor in the same run: a separate, otherwise idle Python process
    that sleeps 1 ms at a time and reports how late it woke (median, p99 [s]). No command
    path on this machine can beat it."""
    return subprocess.Popen([sys.executable, "-c", PROBE, str(seconds)], stdout=subprocess.PIPE, text=True)


def probe_result(proc: subprocess.Popen) -> tuple[float, float]:
    out, _ = proc.communicate(timeout=30)
    med, p99 = (float(x) for x in out.split())
    return med, p99


def cpu_s(pid: int) -> float:
    """CPU time (user + system) of a process and its threads [s]."""
    try:
        fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    except OSError:
        return math.nan
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def autogroup_nice(pid: int, nice: int) -> str:
    """Give a process's autogroup the niceness `nice`; returns what was done.

    With autogroup scheduling (kernel.sched_autogroup_enabled = 1) every session is its own
    scheduling group and the groups share the CPU equally, whatever their tasks' nice: `nice -n`
    on a process that leads its own session (start_new_session) changes nothing against the
    other sessions. The group's own niceness, /proc/PID/autogroup, does."""
    try:
        if Path("/proc/sys/kernel/sched_autogroup_enabled").read_text().strip() != "1":
            return f"nice {nice}"  # no autogroups: the plain nice applies
        Path(f"/proc/{pid}/autogroup").write_text(str(nice))
        return f"autogroup nice {nice}"
    except OSError as err:
        return f"autogroup nice refused ({err.strerror})"


def fleet_file(path: Path, n: int, gateways: int) -> None:
    """A line of n modules (no loops), split evenly over `gateways` gateways."""
    per = math.ceil(n / gateways)
    data = {
        "fleet": {"name": f"bench_{n}", "root": 1, "root_edge": 0},
        "modules": [{"id": i, "cell": [i - 1, 0], "orientation": 0, "theta_deg": 90} for i in range(1, n + 1)],
        "connections": "lattice",
        "gateways": [{"name": f"gw{g}", "port": "/dev/null", "baud": 1000000,
                      "modules": list(range(1 + g * per, min(n, (g + 1) * per) + 1))} for g in range(gateways)],
    }
    path.write_text(yaml.safe_dump(data, sort_keys=False))


def baseline_write_latency() -> float:
    """Median time [s] to encode and write one SERVO_TARGET frame through pyserial on a pty."""
    master, slave = os.openpty()
    tty.setraw(slave)
    ser = serial.serial_for_url(os.ttyname(slave), baudrate=1000000, timeout=0.01)
    samples = []
    for k in range(2000):
        t0 = time.monotonic()
        ser.write(b"\x00" + p.encode_frame(k & 0xFFFF, 1, p.ServoTarget(k, 0)))
        samples.append(time.monotonic() - t0)
        if k % 50 == 0:
            os.read(master, 65536)
    ser.close()
    os.close(master)
    os.close(slave)
    return statistics.median(samples)


class Observer:
    """Collects the drivers' diagnostics values."""

    def __init__(self, node: rclpy.node.Node) -> None:
        self.lock = threading.Lock()
        self.samples: dict[int, list[dict[str, str]]] = defaultdict(list)
        self.recording = False
        node.create_subscription(DiagnosticArray, "/diagnostics", self._on, 200)

    def _on(self, msg: DiagnosticArray) -> None:
        for st in msg.status:
            if not st.name.startswith("rhomorph_driver: module_"):
                continue
            mid = int(st.name.rsplit("_", 1)[1])
            vals = {kv.key: kv.value for kv in st.values}
            with self.lock:
                if self.recording or not self.samples[mid]:
                    self.samples[mid].append(vals)
                else:
                    self.samples[mid][-1] = vals


def run(name: str, n: int, gateways: int, period_ms: int, cmd_hz_per_module: float, split: bool,
        tmp: Path, node: rclpy.node.Node, obs: Observer, sim_nice: int = SIM_NICE) -> dict:
    """One scenario: start the processes, command, observe, stop; return the figures."""
    ff = tmp / f"{name}.yaml"
    ports = tmp / f"{name}_ports.json"
    fleet_file(ff, n, gateways)
    nice = ["nice", "-n", str(sim_nice)] if sim_nice else []
    procs = [subprocess.Popen([*nice, str(LIB / "fake_hardware"), "--ros-args", "-p", f"fleet_file:={ff}",
                               "-p", f"ports_file:={ports}", "-p", "reset_delay_s:=0.2",
                               "-p", "ground_truth_rate_hz:=2.0", "-p", f"telemetry_period_ms:={period_ms}",
                               "--log-level", "warn"],
                              stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True)]
    sim_sched = autogroup_nice(procs[0].pid, sim_nice) if sim_nice else "normal"
    groups = [[f"gw{g}"] for g in range(gateways)] if split else [[]]
    for grp in groups:
        sel = ["-p", f"gateways:={','.join(grp)}"] if grp else []
        procs.append(subprocess.Popen([str(LIB / "fleet"), "--ros-args", "-p", f"fleet_file:={ff}",
                                       "-p", f"ports_file:={ports}", "-p", f"telemetry_period_ms:={period_ms}",
                                       *sel, "--log-level", "warn"],
                                      stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True))
    pubs = {m: node.create_publisher(ServoCommand, f"/rhomorph/module_{m}/servo_command", 10)
            for m in range(1, n + 1)}
    with obs.lock:
        obs.samples.clear()
        obs.recording = False
    try:
        deadline = time.monotonic() + 60
        while True:
            with obs.lock:
                ready = [m for m in range(1, n + 1) if obs.samples.get(m)
                         and obs.samples[m][-1].get("link_connected") == "True"
                         and float(obs.samples[m][-1].get("telemetry_hz", "0")) > 0]
            if len(ready) == n:
                break
            if time.monotonic() > deadline:
                raise TimeoutError(f"{name}: only {len(ready)}/{n} modules came up")
            time.sleep(0.2)
        for pub in pubs.values():  # DDS discovery of our publishers before the clock starts
            deadline = time.monotonic() + 20
            while pub.get_subscription_count() == 0 and time.monotonic() < deadline:
                time.sleep(0.05)
        time.sleep(WARMUP_S)
        with obs.lock:
            obs.samples.clear()
            obs.recording = True
        cpu0 = [cpu_s(pr.pid) for pr in procs]
        probe = start_probe(MEASURE_S)
        t0 = time.monotonic()
        k = 0
        step = 1.0 / (cmd_hz_per_module * n)
        while time.monotonic() - t0 < MEASURE_S:
            m = 1 + k % n
            pubs[m].publish(ServoCommand(target_theta=math.radians(80.0 if (k // n) % 2 else 100.0)))
            k += 1
            time.sleep(max(0.0, t0 + k * step - time.monotonic()))
        wall = time.monotonic() - t0
        cpu = [(cpu_s(pr.pid) - c) / wall for pr, c in zip(procs, cpu0)]
        load = os.getloadavg()[0]
        floor_med, floor_p99 = probe_result(probe)
        time.sleep(2.0)  # the last diagnostics (period 0.5 s, latency summary cached 0.5 s) carry the last commands
        with obs.lock:
            samples = {m: list(v) for m, v in obs.samples.items()}
            obs.recording = False
    finally:
        for pr in reversed(procs):
            try:
                os.killpg(pr.pid, signal.SIGINT)
            except ProcessLookupError:
                pass
        for pr in procs:
            try:
                pr.wait(10)
            except subprocess.TimeoutExpired:
                os.killpg(pr.pid, signal.SIGKILL)
        for pub in pubs.values():
            node.destroy_publisher(pub)
    per = math.ceil(n / gateways)
    gw_of = {m: (m - 1) // per for m in range(1, n + 1)}
    rates = [statistics.median(float(s["telemetry_hz"]) for s in samples[m][1:-2] or samples[m]) for m in samples]
    by_gw: dict[int, list[dict[str, str]]] = defaultdict(list)
    for m, ss in samples.items():
        by_gw[gw_of[m]].extend(ss[1:-2] or ss)
    serial_bps = [statistics.median(float(s["link_rx_Bps"]) + float(s["link_tx_Bps"]) for s in ss)
                  for ss in by_gw.values()]
    util = [statistics.median(float(s["radio_utilisation"]) for s in ss) * 100 for ss in by_gw.values()]
    last = {g: max(ss, key=lambda s: int(s["cmd_latency_n"])) for g, ss in by_gw.items()}
    pooled: dict[int, int] = defaultdict(int)  # every gateway's latencies together (one histogram)
    for s in last.values():
        for pair in s.get("cmd_latency_hist", "").split():
            b, c = pair.split(":")
            pooled[int(b)] += int(c)
    return {"name": name, "modules": n, "gateways": gateways, "procs": len(groups), "req_hz": 1000.0 / period_ms,
            "rate_med": statistics.median(rates), "rate_min": min(rates),
            "serial_Bps": max(serial_bps), "util": max(util),
            "lat_med": (float(next(iter(last.values()))["cmd_latency_p50_ms"]) if len(last) == 1
                        else histogram_quantile(pooled, 0.5) * 1e3),
            "lat_p99": (max(float(s["cmd_latency_p99_ms"]) for s in last.values()) if len(last) == 1
                        else histogram_quantile(pooled, 0.99) * 1e3),
            "lat_p99_worst_gw": max(float(s["cmd_latency_p99_ms"]) for s in last.values()),
            "cmds": sum(int(s["cmd_latency_n"]) for s in last.values()), "sent": k,
            "deferred": sum(int(s["cmd_deferred"]) for s in last.values()),
            "lat_p99_direct": max(float(s["cmd_latency_direct_p99_ms"]) for s in last.values()),
            "cpu_sim": cpu[0], "sim_sched": sim_sched, "cpu_fleet": sum(cpu[1:]), "load": load,
            "fleet_us_per_tel": sum(cpu[1:]) / max(1e-9, sum(rates)) * 1e6,
            "floor_med": floor_med * 1e3, "floor_p99": floor_p99 * 1e3}


def main() -> int:
    """Run the three scenarios and print the figures."""
    if not (LIB / "fake_hardware").exists():
        print(f"{LIB}/fake_hardware missing: run `make build`", file=sys.stderr)
        return 1
    base = baseline_write_latency()
    tel_frame = 1 + len(p.encode_frame(1, 1, p.Telemetry(1, 1024, 0, 0, 15, 12000, 0, 1)))
    print(f"baseline: encode + write of one frame on a pty, no ROS: median {base * 1e6:.0f} µs")
    print(f"telemetry frame on the wire: {tel_frame} bytes with delimiters; the radio limit of 1200/s is "
          f"{1200 * tel_frame * 10 / 1e6 * 100:.1f} % of 1 Mbaud and "
          f"{1200 * tel_frame * 10 / 115200 * 100:.0f} % of 115200 baud")
    rclpy.init(args=["bench_link", "--ros-args", "--log-level", "warn"])
    node = rclpy.create_node("bench_link")
    obs = Observer(node)
    ex = SingleThreadedExecutor()
    ex.add_node(node)
    spin = SpinThread(ex, name="bench-link").start()
    results = []
    try:
        with tempfile.TemporaryDirectory() as d:
            tmp = Path(d)
            only = sys.argv[1:] or ["A", "B", "C"]
            if "A" in only:
                results.append(run("A 7@50Hz", 7, 1, 20, 10.0, False, tmp, node, obs))
            if "B" in only:
                results.append(run("B 32@max(1 gw)", 32, 1, 10, 3.0, False, tmp, node, obs))
            if "C" in only:
                results.append(run("C 100 over 5 gw", 100, 5, 20, 1.0, True, tmp, node, obs))
            if "C0" in only or not sys.argv[1:]:
                results.append(run("C, sim not niced", 100, 5, 20, 1.0, True, tmp, node, obs, sim_nice=0))
    finally:
        spin.stop()  # the spin thread must be gone before rclpy shuts down (else abort)
        node.destroy_node()
        rclpy.try_shutdown()
    print(f"{'scenario':16} {'mods':>4} {'gw':>2} {'proc':>4} {'req Hz':>6} {'Hz/mod med':>10} {'min':>5} "
          f"{'serial B/s':>10} {'%1M':>5} {'%115k':>5} {'radio%':>6} {'lat med ms':>10} {'p99 ms':>7} "
          f"{'p99/base':>8} {'cmds':>5}")
    for r in results:
        sb = r["serial_Bps"]
        print(f"{r['name']:16} {r['modules']:4d} {r['gateways']:2d} {r['procs']:4d} {r['req_hz']:6.0f} "
              f"{r['rate_med']:10.1f} {r['rate_min']:5.1f} {sb:10.0f} {sb * 10 / 1e6 * 100:5.1f} "
              f"{sb * 10 / 115200 * 100:5.0f} {r['util']:6.1f} {r['lat_med']:10.3f} {r['lat_p99']:7.3f} "
              f"{r['lat_p99'] / (base * 1e3):8.0f} {r['cmds']:5d}")
    print("serial B/s: busiest gateway, both directions; radio%: busiest gateway's airtime use; latency: from\n"
          "the middleware's reception of the ROS message to the frame written; with several gateways the p99 is\n"
          "of all gateways' commands pooled (50 µs histogram bins, upper edge).")
    for r in results:
        print(f"{r['name']:16} CPU: fake_hardware {r['cpu_sim'] * 100:.0f} % ({r['sim_sched']}), fleet process(es) "
              f"{r['cpu_fleet'] * 100:.0f} % ({r['fleet_us_per_tel']:.0f} µs CPU per telemetry message), "
              f"machine load average {r['load']:.1f} on {os.cpu_count()} cores; "
              f"{r['sent']} commands published, {r['cmds']} written, {r['deferred']} of them after waiting "
              f"for a window slot; p99 of those written at once {r['lat_p99_direct']:.3f} ms; "
              f"worst single gateway's p99 {r['lat_p99_worst_gw']:.3f} ms; scheduling floor (an idle "
              f"process's wake-up lateness) median {r['floor_med']:.3f} ms, p99 {r['floor_p99']:.3f} ms")
    print("targets: serial < 60 % of 1 Mbaud at the radio's limit (B); command latency p99 < 2 ms")
    return 0


if __name__ == "__main__":
    sys.exit(main())
