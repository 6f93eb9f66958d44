"""The shutdown pattern of every RhoMorph main (ROS 2 Jazzy): one or two SIGINTs, exit 0.

A terminal's Ctrl-C under `ros2 launch` reaches every node twice: from the terminal (the
whole process group) and forwarded by launch. The second one used to raise KeyboardInterrupt
inside the node's cleanup (exit -2 with a traceback). Here the Python handlers of SIGINT and
SIGTERM never raise: they only count the signals (`interrupted()`); a signal before rclpy.init
ends the main before the node starts. Use:

    def main(args=None):
        with node_main(args):
            node = MyNode()
            try:
                executor.spin()
            finally:
                ...cleanup...     # a second SIGINT cannot interrupt it

What happens on a signal: rclpy's own signal thread shuts the rcl context down (as in every
rclpy node), and a thread of ours, woken by the signal itself (`signal.set_wakeup_fd`), then
runs the context's on_shutdown callbacks, once the context is down. rclpy alone had two faults:

- Its signal thread wakes the executors (their SIGINT guard condition) *before* it shuts the
  contexts down (rclpy 7.1 signal_handler.cpp: trigger_guard_conditions, then
  shutdown_contexts). An executor that woke at once saw a live context and waited again; one
  that serves only services (the drivers' `fleet` and `driver`) was never woken a second time
  and the process hung for good after one SIGINT (issue 15; test_e2e_shutdown makes the main
  thread win that race every time).
- It shuts the context down below rclpy's Context, whose `on_shutdown` callbacks then never
  run (ros2/rclpy#532): the links, command and periodic threads that register theirs kept
  running after Ctrl-C.

The callbacks are the executors' `wake` (each executor registers one), so every executor wakes
to a context that is down, and the stop of every thread that registered one. They run in the
watcher thread with the context's lock held, as rclpy runs them: they must only set flags and
wake (never call `context.ok()`). The watcher does not shut the context down itself:
with `context.try_shutdown()` there (which also finalises rclpy's logging at once, while other
threads may still log), the fleet crashed natively at its exit in 2 of 132 runs of the race
test (heap corruption; std::system_error), cause not proven; with rclpy's signal thread doing
the shutdown, as here, 0 of 80.

Should a node still be alive STACKS_AFTER_S after the first signal (a cleanup or an exit that
hangs), faulthandler writes every thread's stack to stderr (its log), where the hang shows.

A node whose own cleanup is done arms `exit_if_teardown_hangs` before it destroys its nodes:
Fast DDS 2.14.5 can deadlock there when other participants leave at the same moment (every
node of a launch on Ctrl-C). Caught with gdb under a CPU hog (1 of 90 launch Ctrl-Cs):
fake_hardware's main thread in rcl_node_fini -> rmw destroy_participant ->
DomainParticipant::set_listener(nullptr), which waits with mtx_gs_ held, spinning in
steady_clock::now(), for the listener callbacks in flight to end; the UDP receive thread had
just run one (onWriterDiscovery of a leaving node's writer) and waits for that same mutex to
count itself out; the shared-memory receive threads wait behind it for the PDP mutex. The main
thread holds the GIL meanwhile, so no Python thread (and no signal handler) runs again: only
a native timer can end the process, with the exit code the main meant.

`node_main` returns normally (exit 0) on ExternalShutdownException or an error raised because
the context went away under a shutdown; any other error passes through. On leaving it ignores
SIGINT and SIGTERM: the second signal of a pair may arrive while the interpreter finalises,
when Python has put the default handlers back (which end the process with -2).
"""
from __future__ import annotations

import ctypes
import faulthandler
import logging
import os
import signal
import sys
import threading
import time
from collections.abc import Iterator, Sequence
from contextlib import contextmanager
from types import FrameType

import rclpy
from rclpy.context import Context
from rclpy.executors import ExternalShutdownException

_signals: list[int] = []
_SHUTDOWN_SIGNALS = (signal.SIGINT, signal.SIGTERM)
# ros2 launch escalates to SIGTERM 5 s after its SIGINT: the stacks come before that
STACKS_AFTER_S = 4.0
SHUTDOWN_WAIT_S = 2.0  # rclpy's signal thread shuts the context down within this of a signal
TEARDOWN_S = 3.0  # destroying a node's DDS entities takes well under a second (launch SIGTERMs at 5 s)


class _SigEvent(ctypes.Structure):
    """glibc's struct sigevent (x86_64 and aarch64 Linux: 64 bytes), SIGEV_THREAD fields."""

    _fields_ = [("sigev_value", ctypes.c_void_p), ("sigev_signo", ctypes.c_int), ("sigev_notify", ctypes.c_int),
                ("sigev_notify_function", ctypes.c_void_p), ("sigev_notify_attributes", ctypes.c_void_p),
                ("_pad", ctypes.c_int * 8)]


class _ITimerSpec(ctypes.Structure):
    _fields_ = [("it_interval_s", ctypes.c_long), ("it_interval_ns", ctypes.c_long),
                ("it_value_s", ctypes.c_long), ("it_value_ns", ctypes.c_long)]


_SIGEV_THREAD = 2
_CLOCK_MONOTONIC = 1
_teardown_timer = ctypes.c_void_p()  # kept: one per process


def exit_code_in_flight() -> int:
    """The exit code the main would end with, called in a `finally` around its spin: 0 after a
    normal end or a shutdown (as node_main makes it), a SystemExit's code, 1 for an error."""
    exc = sys.exc_info()[1]
    if exc is None or isinstance(exc, (ExternalShutdownException, KeyboardInterrupt)):
        return 0
    if isinstance(exc, SystemExit):
        return exc.code if isinstance(exc.code, int) else (0 if exc.code is None else 1)
    return 0 if interrupted() else 1


def exit_if_teardown_hangs(code: int | None = None, after_s: float = TEARDOWN_S) -> bool:
    """From now on the process ends with `code` `after_s` s later should it still be alive:
    for the teardown of the DDS entities after the node's own cleanup is done (see the module
    doc). A native POSIX timer (SIGEV_THREAD) calls libc's _exit(code) in a thread of its own,
    so it runs while the main thread holds the GIL; faulthandler writes every Python thread's
    stack half a second before (where it hung). `code` None: exit_code_in_flight(). False where
    the timer is not available."""
    if code is None:
        code = exit_code_in_flight()
    try:
        libc = ctypes.CDLL(None, use_errno=True)
        exit_fn = ctypes.cast(libc._exit, ctypes.c_void_p).value  # noqa: SLF001 - libc's _exit(2)
        ev = _SigEvent(sigev_value=int(code) & 0xFF, sigev_notify=_SIGEV_THREAD, sigev_notify_function=exit_fn)
        if libc.timer_create(_CLOCK_MONOTONIC, ctypes.byref(ev), ctypes.byref(_teardown_timer)) != 0:
            return False
        whole = int(after_s)
        spec = _ITimerSpec(0, 0, whole, int((after_s - whole) * 1e9))
        if libc.timer_settime(_teardown_timer, 0, ctypes.byref(spec), None) != 0:
            return False
    except (OSError, AttributeError):
        return False
    faulthandler.dump_traceback_later(max(0.1, after_s - 0.5), exit=False)
    return True


def _on_signal(signum: int, frame: FrameType | None) -> None:
    # Only counted: rclpy's own handler (installed by rclpy.init, in C) shuts the context down
    # and then calls this one, in the main thread between two bytecodes, possibly inside a
    # lock the main thread holds; the ShutdownWatcher, woken by the same signal, does the rest.
    _signals.append(signum)


def interrupted() -> bool:
    """Whether a SIGINT / SIGTERM arrived."""
    return bool(_signals)


def install_signal_handlers() -> None:
    """SIGINT and SIGTERM shut rclpy down and never raise KeyboardInterrupt (call before
    rclpy.init, so that rclpy's own handler chains to this one)."""
    signal.signal(signal.SIGINT, _on_signal)
    signal.signal(signal.SIGTERM, _on_signal)


class ShutdownWatcher:
    """A thread that runs `context`'s on_shutdown callbacks once a SIGINT or SIGTERM shut it
    down (see the module doc).

    Python's C-level signal handler writes every signal's number to the wakeup fd at once, in
    whatever thread the signal interrupted; this thread sleeps on the other end of that pipe, so
    it wakes even while the main thread blocks in a wait (where Python-level handlers cannot
    run). Make it in the main thread (set_wakeup_fd requires it), after install_signal_handlers."""

    def __init__(self, context: Context, logger: logging.Logger | None = None) -> None:
        self.context = context
        self._log = logger or logging.getLogger("rhomorph_common.shutdown")
        self._armed = False
        self._read_fd, self._write_fd = os.pipe()
        os.set_blocking(self._write_fd, False)  # the C handler must never block
        self._previous_fd = signal.set_wakeup_fd(self._write_fd, warn_on_full_buffer=False)
        self._thread = threading.Thread(target=self._run, name="shutdown-on-signal", daemon=True)
        self._thread.start()

    def _run(self) -> None:
        while True:
            try:
                data = os.read(self._read_fd, 64)
            except OSError:
                return
            if not data:  # close(): the write end is gone
                return
            if any(b in _SHUTDOWN_SIGNALS for b in data):
                if not self._armed:  # still running then: where each thread waits (not cancelled)
                    self._armed = True
                    faulthandler.dump_traceback_later(STACKS_AFTER_S, exit=False)
                try:
                    self._after_shutdown()
                except Exception as err:  # noqa: BLE001 - a failed callback must not end the watcher
                    self._log.error(f"running the on_shutdown callbacks after a signal failed: {err!r}")

    def _after_shutdown(self) -> None:
        """Once rclpy's signal thread shut the context down (at once, right after it woke the
        executors; SHUTDOWN_WAIT_S at most), run its on_shutdown callbacks, as
        Context.shutdown() would have (rclpy-private, unchanged since Foxy)."""
        ctx = self.context
        deadline = time.monotonic() + SHUTDOWN_WAIT_S
        while ctx.ok():
            if time.monotonic() > deadline:
                self._log.error(f"the context is still up {SHUTDOWN_WAIT_S:g} s after a signal")
                return
            time.sleep(0.001)
        with ctx._lock:  # noqa: SLF001 - what Context.shutdown() holds around them
            ctx._call_on_shutdown_callbacks()  # noqa: SLF001

    def close(self, timeout: float = 1.0) -> None:
        """Give the wakeup fd back and end the thread."""
        signal.set_wakeup_fd(self._previous_fd)
        os.close(self._write_fd)
        self._thread.join(timeout)
        if not self._thread.is_alive():
            os.close(self._read_fd)


@contextmanager
def node_main(args: Sequence[str] | None = None) -> Iterator[None]:
    """rclpy.init with the handlers above and a ShutdownWatcher; on leaving: rclpy.try_shutdown
    (see the module doc)."""
    install_signal_handlers()
    rclpy.init(args=list(args) if args is not None else sys.argv)
    watcher = ShutdownWatcher(rclpy.get_default_context())
    try:
        if interrupted():  # a signal before the watcher existed: the node stops at once
            rclpy.try_shutdown()
        yield
    except (ExternalShutdownException, KeyboardInterrupt):
        pass
    except Exception:
        if not interrupted():
            raise
        # the context shut down under the node's start-up or spin: rclpy calls fail from then on
    finally:
        rclpy.try_shutdown()
        # The main is done: a signal from now on (the second of a pair) must not kill the
        # interpreter while it finalises; Python restores the default handlers at exit (a
        # SIGINT then ends the process with -2) unless the handler is SIG_IGN.
        signal.signal(signal.SIGINT, signal.SIG_IGN)
        signal.signal(signal.SIGTERM, signal.SIG_IGN)
        watcher.close()
