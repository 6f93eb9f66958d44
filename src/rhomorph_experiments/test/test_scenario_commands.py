"""The scenario's commands reach modules that lost the first one, over real DDS.

A CI run failed in `test_chain_swings_accuracy_and_cable` with "timed out after 39 s waiting
for θ targets {1: 90, 2: 90, 3: 90, 4: 90}": telemetry from every driver had arrived, so the
scenario sent its first swing, but no module ever showed the target. Telemetry flowing says the
scenario matched the drivers' publishers, not that its volatile command publishers had matched
the drivers' subscriptions; a sample published before that is lost. Here the test node plays
the modules and drops the first command of every module, which is what the drivers saw; the
scenario must publish the command again until the telemetry shows it, and never after.
"""
from __future__ import annotations

import math
import threading
import time
from typing import Any

import pytest
from rhomorph_experiments.errors import ScenarioError
from rhomorph_experiments.scenario import FleetClient, run_steps
from rhomorph_experiments.scenarios import Step
from ros_testing import ProcessGroup, RosTestNode

MODULES = (1, 2)


class ForgetfulModules:
    """Telemetry of `MODULES` that applies a command only from its second copy on."""

    def __init__(self, ros: RosTestNode) -> None:
        from rhomorph_common.qos import COMMAND_QOS

        from rhomorph_msgs.msg import MagnetCommand, ModuleTelemetry, ServoCommand

        self._Tel = ModuleTelemetry
        self._lock = threading.Lock()
        self.servo: dict[int, list[float]] = {m: [] for m in MODULES}
        self.magnet: dict[int, list[list[int]]] = {m: [] for m in MODULES}
        self.target = dict.fromkeys(MODULES, math.nan)
        self.magnets = {m: [1, 1, 1, 1] for m in MODULES}
        n = ros.node
        self.pubs = {m: n.create_publisher(ModuleTelemetry, f"/rhomorph/module_{m}/telemetry", 10)
                     for m in MODULES}
        for m in MODULES:
            n.create_subscription(ServoCommand, f"/rhomorph/module_{m}/servo_command",
                                  lambda msg, m=m: self._on_servo(m, msg), COMMAND_QOS)
            n.create_subscription(MagnetCommand, f"/rhomorph/module_{m}/magnet_command",
                                  lambda msg, m=m: self._on_magnet(m, msg), COMMAND_QOS)
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()

    def _on_servo(self, m: int, msg: Any) -> None:
        with self._lock:
            self.servo[m].append(msg.target_theta)
            if len(self.servo[m]) >= 2:          # the first copy is "lost"
                self.target[m] = msg.target_theta

    def _on_magnet(self, m: int, msg: Any) -> None:
        with self._lock:
            self.magnet[m].append(list(msg.edges))
            if len(self.magnet[m]) >= 2:
                for e, action in enumerate(msg.edges):
                    if action == msg.HOLD:
                        self.magnets[m][e] = 1
                    elif action == msg.RELEASE:
                        self.magnets[m][e] = 0

    def _run(self) -> None:
        seq = 0
        while not self._stop.is_set():
            seq += 1
            with self._lock:
                for m, pub in self.pubs.items():
                    tgt = self.target[m]
                    pub.publish(self._Tel(module_id=m, sequence=seq, theta=tgt if tgt == tgt else math.pi / 2,
                                          target_theta=tgt, target_reached=tgt == tgt,
                                          magnets=list(self.magnets[m])))
            time.sleep(0.02)

    def copies(self) -> tuple[dict[int, int], dict[int, int]]:
        with self._lock:
            return {m: len(v) for m, v in self.servo.items()}, {m: len(v) for m, v in self.magnet.items()}

    def close(self) -> None:
        self._stop.set()
        self._thread.join(timeout=2.0)


def test_a_lost_command_is_published_again_until_the_telemetry_shows_it(
        processes: ProcessGroup, ros_node: RosTestNode) -> None:
    modules = ForgetfulModules(ros_node)
    client = FleetClient(list(MODULES))
    try:
        client.wait(lambda: len(client.telemetry) == len(MODULES), 30.0, "telemetry of the modules", processes)
        client.wait_subscribed(1, 30.0, processes)
        steps = [Step("theta", thetas={1: 100.0, 2: 80.0}, label="swing"),
                 Step("magnet", magnets={1: {2: "release"}, 2: {0: "release", 3: "hold"}})]
        run_steps(client, steps, processes, log=lambda _text: None)
        servo, magnet = modules.copies()
        # each module needed the second copy; the re-sends stop once the telemetry shows it
        assert all(servo[m] >= 2 for m in MODULES) and all(magnet[m] >= 2 for m in MODULES), (servo, magnet)
        assert client.resent >= 2 * len(MODULES)
        with client._lock:
            tel = {m: client.telemetry[m] for m in MODULES}
        assert abs(tel[1].target_theta - math.radians(100.0)) < 1e-6 and list(tel[2].magnets) == [0, 1, 1, 1]
        time.sleep(3 * client.RESEND_S)
        assert modules.copies() == (servo, magnet), "published again after the telemetry showed it"
        # every copy went out through the counted publishers (the count the bag check compares)
        assert sum(client.published.values()) == sum(servo.values()) + sum(magnet.values())
    finally:
        client.close()
        modules.close()


def test_a_command_topic_nobody_subscribes_to_is_a_clear_error(processes: ProcessGroup) -> None:
    client = FleetClient([7])
    try:
        with pytest.raises(ScenarioError, match=r"subscriptions on every command topic.*module_7/servo_command"):
            client.wait_subscribed(1, 1.0, processes)
        assert client.published == {}
    finally:
        client.close()

