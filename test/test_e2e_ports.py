"""End to end: a fleet whose gateway port does not exist says so (issue 17.5).

It logged three INFO lines and then nothing for 25 s and more; only /diagnostics said
"cannot open". Now the reason is logged at WARN on the first failure and when it changes (not
on every retry), and connect_timeout_s makes the process fail fast for scripts.
"""
from __future__ import annotations

from pathlib import Path

import pytest
import yaml

from ros_testing import ProcessGroup, RosTestNode, executable, wait_for


def _fleet(tmp: Path) -> tuple[Path, str]:
    port = str(tmp / "ttyNOPE0")  # no such device
    path = tmp / "fleet.yaml"
    path.write_text(yaml.safe_dump({
        "fleet": {"name": "noport", "root": 1},
        "modules": [{"id": 1, "cell": [0, 0]}, {"id": 2, "cell": [1, 0]}],
        "connections": "lattice",
        "gateways": [{"name": "gw0", "port": port, "modules": [1, 2]}]}, sort_keys=False))
    return path, port


@pytest.mark.slow
def test_a_port_that_does_not_exist_is_logged_once_as_a_warning_and_fails_fast_if_asked(
        processes: ProcessGroup, ros_node: RosTestNode, tmp_path: Path) -> None:
    from diagnostic_msgs.msg import DiagnosticArray

    fleet, port = _fleet(tmp_path)
    diags: list[str] = []
    ros_node.node.create_subscription(
        DiagnosticArray, "/diagnostics",
        lambda msg: diags.extend(s.message for s in msg.status if "module_1" in s.name), 50)
    fast = processes.start("fleet_fast", [executable("rhomorph_driver", "fleet"), "--ros-args",
                                          "-p", f"fleet_file:={fleet}",
                                          "-p", "connect_timeout_s:=2.0"])
    processes.start("fleet", [executable("rhomorph_driver", "fleet"), "--ros-args",
                              "-p", f"fleet_file:={fleet}"])
    # fail fast: exit 1 with the reason
    assert fast.wait(timeout=60) == 1
    log = processes.log_text("fleet_fast")
    assert "not connected within 2 s" in log and "cannot open" in log and port in log, log
    # the other keeps retrying: the reason once, at WARN, however many retries (the backoff
    # retries 5 times in the first 3 s; the diagnostics publish twice a second)
    wait_for(lambda: len([d for d in diags if "not connected" in d]) >= 10, 60.0,
             what="five seconds of diagnostics saying 'not connected'")
    log = processes.log_text("fleet")
    lines = [ln for ln in log.splitlines() if "cannot connect" in ln]
    assert len(lines) == 1, log
    assert "[WARN]" in lines[0] and port in lines[0] and "cannot open" in lines[0], lines[0]
