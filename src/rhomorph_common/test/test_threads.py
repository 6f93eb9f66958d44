"""CommandThread over real DDS: it, not the executor, delivers the commands; it stops cleanly.
SpinThread and PeriodicThread start, serve and stop without racing the executor's shutdown."""
from __future__ import annotations

import threading
import time
from collections.abc import Callable, Iterator
from typing import Any

import pytest
from rclpy.context import Context


def _wait(pred: Callable[[], object], timeout: float) -> bool:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if pred():
            return True
        time.sleep(0.01)
    return pred()


def _publish_numbers(pub: Any, got: list[Any], n: int) -> None:
    """Once the thread's subscription is matched: publish Int32 0..n-1, wait for n callbacks."""
    from std_msgs.msg import Int32

    assert _wait(lambda: pub.get_subscription_count() == 1, 10.0)
    for k in range(n):
        pub.publish(Int32(data=k))
        time.sleep(0.005)
    assert _wait(lambda: len(got) >= n, 10.0), got


@pytest.fixture
def ros_context() -> Iterator[Context]:
    import rclpy

    ctx = rclpy.Context()
    rclpy.init(context=ctx)
    try:
        yield ctx
    finally:
        ctx.try_shutdown()


def _fifo_permitted(priority: int) -> bool:
    """Whether this process may put a thread on SCHED_FIFO (tried on a throwaway thread)."""
    import os

    ok: list[bool] = []

    def probe() -> None:
        try:
            os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(priority))
            ok.append(True)
        except OSError:
            ok.append(False)
    t = threading.Thread(target=probe)
    t.start()
    t.join()
    return ok[0]


def test_command_thread_runs_real_time_when_permitted_and_delivers_either_way(ros_context: Context) -> None:
    import os

    import rclpy
    from std_msgs.msg import Int32

    from rhomorph_common.threads import CommandThread, ThreadServedCallbackGroup

    node = rclpy.create_node("cmd_thread_rt_test", context=ros_context)
    got: list[tuple[int, int]] = []

    def on_msg(msg: Int32) -> None:  # the policy of the thread running the callback
        got.append((msg.data, os.sched_getscheduler(threading.get_native_id())))

    sub = node.create_subscription(Int32, "cmd_thread_rt_topic", on_msg, 10,
                                   callback_group=ThreadServedCallbackGroup())
    pub = node.create_publisher(Int32, "cmd_thread_rt_topic", 10)
    commands = CommandThread([sub], ros_context, name="cmd-rt", rt_priority=7)
    commands.start()
    try:
        _publish_numbers(pub, got, 5)
    finally:
        commands.stop()
    permitted = _fifo_permitted(7)
    assert commands.realtime == permitted, commands.scheduling
    want = os.SCHED_FIFO if permitted else os.SCHED_OTHER
    assert got == [(k, want) for k in range(5)]
    if permitted:
        assert commands.scheduling == "SCHED_FIFO 7"
    else:
        assert "refused" in commands.scheduling
    with pytest.raises(ValueError):
        CommandThread([sub], ros_context, rt_priority=100)
    node.destroy_node()


_REFUSED_SCRIPT = """
import time, rclpy
from rhomorph_common.threads import CommandThread
ctx = rclpy.Context(); rclpy.init(context=ctx)
t = CommandThread([], ctx, name="cmd-refused", rt_priority=7); t.start()
deadline = time.monotonic() + 10
while t.scheduling == "not started" and time.monotonic() < deadline:
    time.sleep(0.01)
print(t.realtime, t.scheduling, sep="|")
t.stop(); ctx.try_shutdown()
"""


def test_command_thread_stays_normal_when_real_time_is_refused() -> None:
    """Without CAP_SYS_NICE and with an rtprio limit of 0 the OS refuses SCHED_FIFO: the thread
    says so and keeps running at normal priority."""
    import os
    import shutil
    import subprocess
    import sys

    cmd = [shutil.which("prlimit") or "prlimit", "--rtprio=0:0"]
    if os.geteuid() == 0:  # root may always: drop the capability first
        cmd += [shutil.which("setpriv") or "setpriv", "--bounding-set", "-sys_nice", "--inh-caps", "-sys_nice"]
    out = subprocess.run(cmd + [sys.executable, "-c", _REFUSED_SCRIPT], capture_output=True, text=True,
                         timeout=60)
    assert out.returncode == 0, out.stderr
    realtime, scheduling = out.stdout.strip().splitlines()[-1].split("|", 1)
    assert realtime == "False"
    assert scheduling.startswith("normal (SCHED_FIFO 7 refused") and "rtprio" in scheduling


def test_command_thread_delivers_each_message_once_with_reception_time(ros_context: Context) -> None:
    import rclpy
    from rclpy.executors import SingleThreadedExecutor
    from std_msgs.msg import Int32

    from rhomorph_common.threads import CommandThread, SpinThread, ThreadServedCallbackGroup
    from rhomorph_common.threads import received_monotonic

    node = rclpy.create_node("cmd_thread_test", context=ros_context)
    got: list[tuple[int, str, float, float]] = []

    def on_msg(msg: Int32, info: object) -> None:
        got.append((msg.data, threading.current_thread().name, received_monotonic(info), time.monotonic()))

    sub = node.create_subscription(Int32, "cmd_thread_topic", on_msg, 10,
                                   callback_group=ThreadServedCallbackGroup())
    pub = node.create_publisher(Int32, "cmd_thread_topic", 10)
    # the executor spins the same node: it must leave the subscription to the thread
    executor = SingleThreadedExecutor(context=ros_context)
    executor.add_node(node)
    spin = SpinThread(executor).start()
    commands = CommandThread([sub], ros_context, name="cmd-test")
    commands.start()
    try:
        _publish_numbers(pub, got, 20)
        time.sleep(0.2)
        assert [g[0] for g in got] == list(range(20))  # each once, in order
        assert {g[1] for g in got} == {"cmd-test"}
        for _, _, received, called in got:  # reception time: before the callback, and recent
            assert received <= called + 1e-4
            assert called - received < 1.0
    finally:
        commands.stop()
        spin.stop()
    assert not commands._thread.is_alive()
    node.destroy_node()


def test_command_thread_stops_on_context_shutdown(ros_context: Context) -> None:
    import rclpy
    from std_msgs.msg import Int32

    from rhomorph_common.threads import CommandThread, ThreadServedCallbackGroup

    node = rclpy.create_node("cmd_thread_stop", context=ros_context)
    sub = node.create_subscription(Int32, "cmd_stop_topic", lambda m, i: None, 10,
                                   callback_group=ThreadServedCallbackGroup())
    commands = CommandThread([sub], ros_context)
    commands.start()
    time.sleep(0.1)
    assert commands._thread.is_alive()
    ros_context.try_shutdown()  # Ctrl-C path: rclpy shuts the context down
    assert _wait(lambda: not commands._thread.is_alive(), 5.0)


def test_command_thread_refuses_a_subscription_an_executor_would_also_take(ros_context: Context) -> None:
    import rclpy
    from std_msgs.msg import Int32

    from rhomorph_common.threads import CommandThread

    node = rclpy.create_node("cmd_thread_refuse", context=ros_context)
    sub = node.create_subscription(Int32, "cmd_refuse_topic", lambda m: None, 10)
    with pytest.raises(ValueError, match="ThreadServedCallbackGroup"):
        CommandThread([sub], ros_context)
    node.destroy_node()


def test_received_monotonic_falls_back_to_now_without_a_reception_time() -> None:
    from rhomorph_common.threads import received_monotonic

    for info in (None, {}, {"received_timestamp": 0}, {"received_timestamp": time.time_ns() + 10 ** 12}):
        t = received_monotonic(info)
        assert abs(t - time.monotonic()) < 0.01
    t = received_monotonic({"received_timestamp": time.time_ns() - 50_000_000})
    assert 0.04 < time.monotonic() - t < 0.2


def test_spin_thread_serves_callbacks_and_stops_before_the_executor_shuts_down(ros_context: Context) -> None:
    import rclpy
    from rclpy.executors import SingleThreadedExecutor
    from std_msgs.msg import Int32

    from rhomorph_common.threads import SpinThread

    node = rclpy.create_node("spin_thread_test", context=ros_context)
    got: list[int] = []
    node.create_subscription(Int32, "spin_thread_topic", lambda m: got.append(m.data), 10)
    pub = node.create_publisher(Int32, "spin_thread_topic", 10)
    errors: list[BaseException] = []
    old_hook = threading.excepthook
    threading.excepthook = lambda args: errors.append(args.exc_value)  # a dying spin thread
    try:
        for _ in range(3):  # stop right after traffic, repeatedly: no race with the shutdown
            executor = SingleThreadedExecutor(context=ros_context)
            executor.add_node(node)
            spin = SpinThread(executor, name="spin-test").start()
            got.clear()
            _publish_numbers(pub, got, 5)
            spin.stop()
            assert not spin._thread.is_alive()
            assert got == list(range(5))
    finally:
        threading.excepthook = old_hook
    assert errors == []
    node.destroy_node()


def test_periodic_thread_ticks_at_its_period_and_does_not_burst_after_a_stall() -> None:
    from rhomorph_common.threads import PeriodicThread

    times: list[float] = []
    stall = threading.Event()

    def tick() -> None:
        times.append(time.monotonic())
        if len(times) == 5:
            stall.set()
            time.sleep(0.25)  # a tick that overran 5 periods
    periodic = PeriodicThread(tick, 0.05, name="periodic-test").start()
    assert _wait(lambda: len(times) >= 12, 5.0)
    periodic.stop()
    assert not periodic._thread.is_alive()
    gaps = [b - a for a, b in zip(times, times[1:])]
    # on period before the stall (a mean: one late wake-up on a loaded machine shortens the next
    # gap, because the thread stays on its grid)
    assert 0.035 < sum(gaps[:4]) / 4 < 0.2, gaps[:4]
    assert gaps[4] >= 0.25
    # after the overrun: back on period at once, no catch-up burst of the 5 missed ticks (a
    # burst would put them all within a few ms of the first tick after the stall)
    after = times[5]
    assert sum(1 for t in times[5:] if t - after < 0.06) <= 2, gaps[5:]
    assert (times[-1] - after) / (len(times) - 6) > 0.035, gaps[5:]
    assert periodic.ticks == len(times)


def test_periodic_thread_survives_a_failing_tick_and_stops_with_its_context(ros_context: Context) -> None:
    from rhomorph_common.threads import PeriodicThread

    calls: list[int] = []

    def tick() -> None:
        calls.append(1)
        if len(calls) == 2:
            raise RuntimeError("one bad tick")
    periodic = PeriodicThread(tick, 0.02, context=ros_context).start()
    assert _wait(lambda: len(calls) >= 5, 5.0)
    assert periodic.failures == 1 and periodic.ticks >= 3
    ros_context.try_shutdown()  # Ctrl-C path
    assert _wait(lambda: not periodic._thread.is_alive(), 2.0)
    n = len(calls)
    time.sleep(0.1)
    assert len(calls) == n
    with pytest.raises(ValueError, match="period_s"):
        PeriodicThread(tick, 0.0)
