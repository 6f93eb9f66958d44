"""Threads serving rclpy entities (and received_monotonic, the reception time of a message).

CommandThread: a fixed set of subscriptions (the drivers' commands, the planner's telemetry)
from one static wait set. SpinThread: an executor in a background thread that can be stopped
safely. PeriodicThread: a periodic callback that keeps
the executor asleep.

Why not an rclpy executor: on every wake-up an executor rebuilds its wait set in Python from
every entity of every node (parameter services, timers, QoS-event waitables...). In a fleet
process that walk costs 0.3-1.5 ms per command, and with a MultiThreadedExecutor it also ran
beside the callback and fought it for the GIL: 2.6 ms median, 17 ms p99 from the middleware's
reception to the frame on the serial line (bench_link, 7 modules). The command subscriptions
never change after start-up, so, like rclcpp's StaticSingleThreadedExecutor, this thread
builds its wait set once per wake-up from a fixed list (the same low-level calls as
rclpy.wait_for_message) and calls the callback at once. Everything else of the nodes
(parameter services) stays on an ordinary executor: the subscriptions are created in a
ThreadServedCallbackGroup, which no executor may execute. Periodic work (diagnostics) runs on a
PeriodicThread, so that executor sleeps until a service is called.
"""
from __future__ import annotations

import logging
import os
import threading
import time
import traceback
from collections.abc import Callable, Sequence
from contextlib import ExitStack

from rclpy.callback_groups import CallbackGroup
from rclpy.context import Context
from rclpy.executors import Executor
from rclpy.guard_condition import GuardCondition
from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy
from rclpy.subscription import Subscription


def received_monotonic(info: object) -> float:
    """time.monotonic() at which the middleware received a message (rclpy message info).

    The command latency is counted from there, not from the callback's start, so the time a
    message waits in the process for the executor counts too. Falls back to "now" when the
    RMW gives no reception time.
    """
    now_mono, now_ns = time.monotonic(), time.time_ns()
    received = info.get("received_timestamp", 0) if isinstance(info, dict) else 0
    if not received or received > now_ns:
        return now_mono
    return now_mono - (now_ns - received) * 1e-9


_WAIT_NS = 200_000_000  # the command thread re-checks its stop flag at least this often [ns]


class ThreadServedCallbackGroup(CallbackGroup):
    """Callback group whose entities executors skip: a CommandThread serves them."""

    def can_execute(self, entity: object) -> bool:
        return False

    def beginning_execution(self, entity: object) -> bool:
        return False

    def ending_execution(self, entity: object) -> None:
        pass


class CommandThread:
    """One thread taking messages of a fixed set of subscriptions and calling their callbacks."""

    def __init__(self, subscriptions: Sequence[Subscription], context: Context,
                 name: str = "commands", logger: object = None, rt_priority: int = 0) -> None:
        """`rt_priority` > 0: the thread asks for SCHED_FIFO at that priority (1..99) and stays at
        normal scheduling if the OS refuses (see `scheduling`)."""
        if not 0 <= rt_priority <= 99:
            raise ValueError(f"rt_priority must be 0..99, got {rt_priority}")
        self.rt_priority = rt_priority
        self.scheduling = "not started"
        self.realtime = False
        self._subs = list(subscriptions)
        for sub in self._subs:
            if not isinstance(sub.callback_group, ThreadServedCallbackGroup):
                raise ValueError(f"subscription {sub.topic_name} is not in a ThreadServedCallbackGroup: "
                                 "an executor would take its messages too")
        self._context = context
        self._log = logger or logging.getLogger("rhomorph_common.commands")
        self._stop = threading.Event()
        self._wake = GuardCondition(None, None, context)
        self._thread = threading.Thread(target=self._run, name=name, daemon=True)
        context.on_shutdown(self.stop_async)

    def start(self) -> None:
        """Start serving."""
        self._thread.start()

    def stop_async(self) -> None:
        """Ask the thread to stop (returns at once; safe from any thread and on context shutdown)."""
        self._stop.set()
        try:
            self._wake.trigger()
        except Exception:  # noqa: BLE001 - the guard condition may be gone with the context
            pass

    def stop(self, timeout: float = 2.0) -> None:
        """Stop and join the thread."""
        self.stop_async()
        if self._thread.is_alive():
            self._thread.join(timeout)

    def _set_scheduling(self) -> None:
        """SCHED_FIFO for this thread if asked and permitted (root, CAP_SYS_NICE or an rtprio limit).

        On a machine whose cores are busy, a normal thread woken by a command waits for a core:
        on the 2-core bench machine an idle process's wake-up lateness had a p99 of 2.2 ms with
        100 modules' fleet and simulator running. A real-time thread preempts them at once; it
        only ever blocks in the middleware's wait or runs a short callback.
        """
        if self.rt_priority <= 0:
            self.scheduling = "normal"
            return
        try:
            os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(self.rt_priority))
        except OSError as err:  # PermissionError without root / CAP_SYS_NICE / rtprio
            self.scheduling = (f"normal (SCHED_FIFO {self.rt_priority} refused: {err.strerror or err}; "
                               "allow it with an rtprio limit, e.g. /etc/security/limits.conf)")
            self._log.info(f"command thread: {self.scheduling}")
            return
        self.realtime = True
        self.scheduling = f"SCHED_FIFO {self.rt_priority}"

    def _run(self) -> None:
        self._set_scheduling()
        subs = self._subs
        with ExitStack() as handles:
            for sub in subs:
                handles.enter_context(sub.handle)
            handles.enter_context(self._wake.handle)
            with self._context.handle:
                wait_set = _rclpy.WaitSet(len(subs), 1, 0, 0, 0, 0, self._context.handle)
            while not self._stop.is_set():
                wait_set.clear_entities()
                for sub in subs:
                    wait_set.add_subscription(sub.handle)
                wait_set.add_guard_condition(self._wake.handle)
                try:
                    # a bounded wait: should the wake-up on stop be lost (a guard condition
                    # triggered as its context shut down), the thread still ends, and with it
                    # its hold on the subscriptions' handles, which destroy_node waits for
                    wait_set.wait(_WAIT_NS)
                except Exception as err:  # noqa: BLE001 - context shut down under us
                    if not self._stop.is_set():
                        self._log.error(f"command wait failed: {err}")
                    return
                if self._stop.is_set():
                    return
                ready = wait_set.get_ready_entities("subscription")
                for sub in subs:
                    if sub.handle.pointer not in ready:
                        continue
                    taken = sub.handle.take_message(sub.msg_type, sub.raw)
                    if taken is None:
                        continue
                    try:
                        sub.callback(*taken) if sub._callback_type == Subscription.CallbackType.WithMessageInfo \
                            else sub.callback(taken[0])
                    except Exception:  # a bad callback must not stop every module's commands
                        self._log.error(f"command callback on {sub.topic_name} failed: {traceback.format_exc()}")


class SpinThread:
    """An executor spun in a background thread, stopped without racing its shutdown.

    `Executor.shutdown()` while another thread is inside `spin()` destroys the executor's guard
    conditions under it (rclpy 7.1): the spin thread then dies with AttributeError /
    InvalidHandle, or a handler's last `trigger()` fails ("exception was never retrieved").
    Here the thread runs `spin_once` until asked to stop; `stop()` wakes it, joins it, and
    only then shuts the executor down. Use a SingleThreadedExecutor: its callbacks run in this
    thread, so none is still running when the executor is shut down.
    """

    def __init__(self, executor: Executor, name: str = "spin") -> None:
        self.executor = executor
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name=name, daemon=True)

    def start(self) -> SpinThread:
        """Start spinning; returns self."""
        self._thread.start()
        return self

    def _run(self) -> None:
        context = self.executor.context
        while not self._stop.is_set() and context.ok():
            self.executor.spin_once(timeout_sec=0.1)

    def stop(self, timeout: float = 5.0) -> None:
        """Stop spinning, join the thread, then shut the executor down."""
        self._stop.set()
        self.executor.wake()
        self._thread.join(timeout)
        self.executor.shutdown(timeout_sec=2.0)


class PeriodicThread:
    """Calls `fn()` every `period_s` of the monotonic clock, in its own thread.

    For the drivers' diagnostics. An rclpy timer would wake the executor, and each wake-up
    of an executor walks every entity of every node in Python with the GIL held: 1.2 ms of
    CPU per wake-up in a 20-module fleet process, and on a busy machine the walk stretched to
    5-13 ms of wall time, during which a command waited for the GIL (half of the commands over
    2 ms in bench_link scenario C). Here nothing but `fn` runs. The pace is the wall clock's
    (a driver of real hardware reports at its own rate even while a simulated clock pauses);
    `fn` stamps its messages with the node clock. A late tick is not made up for by a burst.
    """

    def __init__(self, fn: Callable[[], None], period_s: float, name: str = "periodic",
                 logger: object = None, context: Context | None = None) -> None:
        """With `context`, ticking stops when that context shuts down (Ctrl-C), so no tick
        publishes into a middleware that is going away."""
        if not period_s > 0:
            raise ValueError(f"period_s must be > 0, got {period_s}")
        self._fn = fn
        self.period_s = period_s
        self._log = logger or logging.getLogger("rhomorph_common.periodic")
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name=name, daemon=True)
        self.ticks = 0
        self.failures = 0
        self._context = context
        if context is not None:
            context.on_shutdown(self._stop.set)

    def start(self) -> PeriodicThread:
        """Start ticking; returns self."""
        self._thread.start()
        return self

    def _run(self) -> None:
        next_t = time.monotonic() + self.period_s
        while not self._stop.wait(max(0.0, next_t - time.monotonic())):
            try:
                self._fn()
                self.ticks += 1
            except Exception:  # noqa: BLE001 - one failed tick must not end the diagnostics
                if self._stop.is_set() or (self._context is not None and not self._context.ok()):
                    return  # shut down under the tick: nothing left to publish to
                self.failures += 1
                self._log.error(f"periodic callback failed: {traceback.format_exc()}")
            next_t = max(next_t + self.period_s, time.monotonic())

    def stop(self, timeout: float = 2.0) -> None:
        """Stop and join the thread (a tick in progress finishes first)."""
        self._stop.set()
        if self._thread.is_alive() and self._thread is not threading.current_thread():
            self._thread.join(timeout)
