"""A servo target the module's telemetry does not show is published again; a hold ends that.

Under load a reliable publisher can count the driver's subscription as matched before that
subscription has matched the publisher: the first target was then dropped and came back
only with the writer's next heartbeat, seconds later, and the morph timed out with the module
never having moved ("M3 at 90.0° (target 120.0°) after 3.0 s"). Here the test node plays the
three modules over real DDS: its telemetry never shows the target, so the planner must keep
publishing it, and must stop the moment its safe stop sends MODE_HOLD.
"""
from __future__ import annotations

import math
import threading
import time
from pathlib import Path

from ros_testing import ProcessGroup, RosTestNode
from test_e2e_support import CONFIG_DIR, Probe, start_planner


def test_an_unacknowledged_servo_target_is_sent_again_until_the_hold(
        processes: ProcessGroup, ros_node: RosTestNode, tmp_path: Path) -> None:
    from rhomorph_msgs.msg import ModuleTelemetry

    fleet = CONFIG_DIR / "three_module.yaml"
    start_planner(processes, fleet, tmp_path / "state.yaml", latch_source="fk",
                  deadline_margin_s=2.0)
    probe = Probe(ros_node, [1, 2, 3])
    pubs = {m: ros_node.node.create_publisher(ModuleTelemetry, f"/rhomorph/module_{m}/telemetry", 10)
            for m in (1, 2, 3)}
    stop = threading.Event()

    def modules_that_never_apply_a_target() -> None:
        seq = 0
        while not stop.is_set():
            seq += 1
            for m, pub in pubs.items():
                msg = ModuleTelemetry(module_id=m, sequence=seq, theta=math.pi / 2,
                                      target_theta=math.nan, magnets=[1, 1, 1, 1])
                pub.publish(msg)
            time.sleep(0.02)
    feeder = threading.Thread(target=modules_that_never_apply_a_target, daemon=True)
    feeder.start()
    try:
        probe.wait_server()
        goal = probe.goal([((2, 1, 3, 0), (1, 2, 3, 3))])
        result = probe.result(probe.send(goal))
    finally:
        stop.set()
        feeder.join(timeout=2.0)
    assert not result.success and result.error_code == result.ERROR_TIMEOUT, result.error_msg
    with probe._lock:
        targets = list(probe.servo)
        holds = list(probe.holds)
    assert holds, "the safe stop sent no MODE_HOLD"
    per_module: dict[int, int] = {}
    for m, _ in targets:
        per_module[m] = per_module.get(m, 0) + 1
    # the morph's ~3 s deadline at one re-send per 0.25 s: far more than the one original
    assert max(per_module.values()) >= 4, per_module
    # nothing is re-sent once the hold went out
    n_at_hold = len(targets)
    time.sleep(1.0)
    with probe._lock:
        assert len(probe.servo) == n_at_hold, probe.servo[n_at_hold:]
    processes.check_alive()
