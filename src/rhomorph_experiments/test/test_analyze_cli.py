"""`analyze` as a command: bad input, skipped analyses, a written bag read back end to end."""
from __future__ import annotations

import math
import subprocess
from pathlib import Path

import numpy as np
from rclpy.serialization import serialize_message
from rhomorph_experiments.bagwriter import BagWriter
from rhomorph_experiments.msgdefs import MessageDefinitions
from ros_testing import executable

TEL = "rhomorph_msgs/msg/ModuleTelemetry"


def _analyze(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run([executable("rhomorph_experiments", "analyze"), *args], capture_output=True, text=True,
                          timeout=120, check=False)


def _sweep_bag(path: Path) -> None:
    """Telemetry of module 2 sweeping 60°..130° and back twice; servo lags by ±700 counts (slack 1400)."""
    from rhomorph_msgs.msg import ModuleTelemetry

    defs = MessageDefinitions()
    with BagWriter(path) as bag:
        conn = bag.add_topic("/rhomorph/module_2/telemetry", TEL, *defs.schema(TEL))
        t = np.arange(0, 20, 0.02)
        theta = 95 + 35 * np.sin(2 * math.pi * t / 10)
        rising = np.gradient(theta) > 0
        for k, (ts, th, up) in enumerate(zip(t, theta, rising)):
            m = ModuleTelemetry(module_id=2, sequence=k, theta=math.radians(th),
                                servo_position=int(120 * (th - 90) + (-700 if up else 700)))
            bag.write(conn, int(1e18 + ts * 1e9), bytes(serialize_message(m)))


def test_bad_input(tmp_path: Path) -> None:
    res = _analyze(str(tmp_path / "nope"))
    assert res.returncode == 2 and "cannot open the bag" in res.stderr
    _sweep_bag(tmp_path / "bag")
    res = _analyze(str(tmp_path / "bag"), "--only", "accuracy,bogus")
    assert res.returncode == 2 and "unknown analyses ['bogus']" in res.stderr
    res = _analyze(str(tmp_path / "bag"), "--approach", "1:200")
    assert res.returncode == 2 and "[45, 135]" in res.stderr


def test_written_bag_cable_and_skipped_analyses(tmp_path: Path) -> None:
    _sweep_bag(tmp_path / "bag")
    out = tmp_path / "out"
    res = _analyze(str(tmp_path / "bag"), "-o", str(out))
    assert res.returncode == 0, res.stderr
    report = (out / "report.md").read_text()
    assert "Forward/reverse stroke offset: 1400 counts" in report
    assert "Skipped: no configuration or ground-truth latches" in report
    assert "`/rhomorph/module_2/telemetry`: 1000 messages" in report
    assert (out / "cable.png").stat().st_size > 10_000 and not (out / "accuracy.png").exists()
    res = _analyze(str(tmp_path / "bag"), "-o", str(out), "--only", "accuracy", "--require")
    assert res.returncode == 1 and "skipped accuracy" in res.stderr
