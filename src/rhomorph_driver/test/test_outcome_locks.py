"""A command's outcome never waits for a lock its sender may hold (issue 15: hangs on SIGINT).

A θ target to a driver whose link is down fails at once, inside link.send, in the command
thread, while the driver holds its own lock: the outcome callback took that lock again, the
command thread deadlocked (no command for any module of the fleet from then on) and Ctrl-C hung
in set_active(False). The link's thread called outcome callbacks under the link's lock, the
opposite order to a sender that holds its lock while it calls link.send.
"""
from __future__ import annotations

import math
import threading
import time

import serial

from rhomorph_driver import protocol as p
from rhomorph_driver.link import CommandOutcome, GatewayLink, LinkConfig


def _wait(pred: object, timeout: float) -> bool:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if pred():  # type: ignore[operator]
            return True
        time.sleep(0.01)
    return bool(pred())  # type: ignore[operator]


def test_a_target_while_the_link_is_down_fails_and_the_command_thread_serves_on() -> None:
    """Over real DDS, through the driver's CommandThread: the target fails ("link down"), the
    next command is served, and deactivation (what Ctrl-C does) returns."""
    import rclpy
    from rclpy.parameter import Parameter
    from rhomorph_common.threads import CommandThread

    from rhomorph_driver.driver_node import ModuleDriver
    from rhomorph_msgs.msg import ServoCommand

    ctx = rclpy.Context()
    rclpy.init(context=ctx)
    commands: CommandThread | None = None
    try:
        link = GatewayLink("gw", [])  # never started: the link is down
        drv = ModuleDriver(link, 6, [Parameter("module_id", value=6)], context=ctx)
        drv.on_telemetry(p.Telemetry(1, 1024, 0, 0, 0, 12150, 0, 0), time.monotonic())  # θ known
        commands = CommandThread(drv.command_subscriptions, ctx, name="commands")
        drv.command_thread = commands
        commands.start()
        sender = rclpy.create_node("outcome_sender", context=ctx)
        pub = sender.create_publisher(ServoCommand, "/rhomorph/module_6/servo_command", 10)
        assert _wait(lambda: pub.get_subscription_count() == 1, 10.0)
        for k, deg in enumerate((100.0, 80.0), start=1):
            pub.publish(ServoCommand(mode=ServoCommand.MODE_TARGET, target_theta=math.radians(deg), max_speed=0.5))
            assert _wait(lambda k=k: drv.commands_failed >= k, 5.0), \
                f"command {k} not served: the command thread is stuck ({drv.commands_failed} failed)"
        assert "link down" in drv._last_failure, drv._last_failure
        done = threading.Thread(target=drv.set_active, args=(False,), daemon=True)
        done.start()
        done.join(2.0)
        assert not done.is_alive(), "set_active(False) blocked (what Ctrl-C runs)"
        sender.destroy_node()
        drv.destroy_node()
    finally:
        if commands is not None:
            commands.stop()
        rclpy.try_shutdown(context=ctx)


def test_a_timed_out_command_is_reported_outside_the_links_lock() -> None:
    """The callback of a command that times out in flight runs while another thread can take
    the link's lock (a real pyserial loopback port as the gateway that never acknowledges)."""
    link = GatewayLink("gw", [], LinkConfig(ack_timeout_s=0.01, command_timeout_s=0.05))  # not started
    link._serial = serial.serial_for_url("loop://", timeout=0.01)
    link.connected.set()
    free: list[bool] = []

    def on_done(outcome: CommandOutcome, why: str) -> None:
        other = threading.Thread(target=link.inflight, daemon=True)  # takes the link's lock
        other.start()
        other.join(1.0)
        free.append(not other.is_alive())

    link.send(2, p.ServoTarget(100, 0), on_done)
    assert link.inflight() == 1
    worker = threading.Thread(target=link._retransmit, args=(time.monotonic() + 1.0,), daemon=True)
    worker.start()
    worker.join(5.0)
    assert free == [True], "the outcome callback ran with the link's lock held"
    link.close()  # never started: nothing to join
