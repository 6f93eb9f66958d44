"""node_main on SIGINT, in a real process: an idle executor (services only, no timer) ends,
the context's on_shutdown callbacks run, exit 0, also when the main thread wins the race with
the thread that handles the signal (all threads on one CPU, the main thread SCHED_FIFO: the
order in which rclpy's own signal handling left the executor waiting for good)."""
from __future__ import annotations

import os
import signal
import subprocess
import sys
import time

import pytest

NODE = r"""
import sys
import rclpy
from rclpy.executors import SingleThreadedExecutor
from rhomorph_common.shutdown import node_main


class Flag:
    def set(self):  # a bound method: rclpy keeps it as a WeakMethod
        print("on_shutdown called", flush=True)


flag = Flag()
with node_main(sys.argv):
    node = rclpy.create_node("idle_%d" % __import__("os").getpid())
    node.create_service(__import__("std_srvs.srv", fromlist=["Trigger"]).Trigger, "nothing",
                        lambda req, res: res)
    node.context.on_shutdown(flag.set)
    executor = SingleThreadedExecutor()
    executor.add_node(node)
    print("spinning", flush=True)
    try:
        executor.spin()
    finally:
        executor.shutdown(timeout_sec=2.0)
        if "--hung-teardown" in sys.argv:
            import ctypes
            from rhomorph_common.shutdown import exit_if_teardown_hangs

            print("teardown armed", exit_if_teardown_hangs(after_s=1.5), flush=True)
            ctypes.PyDLL(None).sleep(30)  # as Fast DDS's set_listener: in C, holding the GIL
        node.destroy_node()
        print("spin ended", flush=True)
        if "--slow-cleanup" in sys.argv:
            import time
            from rhomorph_common.shutdown import STACKS_AFTER_S

            def slow_cleanup():
                time.sleep(STACKS_AFTER_S + 1.5)
            slow_cleanup()
"""


def _pin_and_prioritise(pid: int) -> str:
    cpu = min(os.sched_getaffinity(pid))
    for tid in os.listdir(f"/proc/{pid}/task"):
        os.sched_setaffinity(int(tid), {cpu})
    try:
        os.sched_setscheduler(pid, os.SCHED_FIFO, os.sched_param(10))
    except PermissionError:
        return "pinned, SCHED_FIFO refused"
    return "pinned, main thread SCHED_FIFO"


@pytest.mark.parametrize("race", [False, True], ids=["plain", "main thread wins the race"])
@pytest.mark.parametrize("signum", [signal.SIGINT, signal.SIGTERM], ids=["SIGINT", "SIGTERM"])
def test_one_signal_ends_an_idle_spin_and_runs_the_on_shutdown_callbacks(race: bool, signum: int) -> None:
    out, note = _interrupt(signum, race)
    assert "on_shutdown called" in out and "spin ended" in out, (note, out)
    assert "Traceback" not in out and "most recent call first" not in out, out


def test_a_node_still_alive_after_the_signal_writes_every_threads_stack() -> None:
    """A cleanup (or an exit) that hangs shows where: the stacks, STACKS_AFTER_S after the signal."""
    out, note = _interrupt(signal.SIGINT, False, "--slow-cleanup")
    stacks = out[out.index("spin ended"):]
    assert "most recent call first" in stacks and "in slow_cleanup" in stacks, out


def test_a_teardown_that_hangs_in_c_with_the_gil_held_still_ends_the_process_with_its_code() -> None:
    """fake_hardware hung for good in its DDS teardown after Ctrl-C (Fast DDS's
    DomainParticipant::set_listener spinning with a mutex that a receive thread waits for,
    the GIL held; see rhomorph_common.shutdown): ros2 launch SIGKILLed it. A teardown armed with
    exit_if_teardown_hangs ends 1.5 s later with the exit code the main meant (0 after a
    signal), after faulthandler wrote where it hung; nothing in Python could (no thread of it
    runs while the GIL is held)."""
    t0 = time.monotonic()
    out, _ = _interrupt(signal.SIGINT, False, "--hung-teardown")
    assert "teardown armed True" in out, out
    assert "spin ended" not in out  # it never came back from the C call
    assert "Timeout (0:00:01)!" in out and "most recent call first" in out, out
    assert time.monotonic() - t0 < 15.0  # not the 30 s of the C call


def _interrupt(signum: int, race: bool, *args: str) -> tuple[str, str]:
    """Start NODE, send it one `signum` while it spins (after winning the race, see
    _pin_and_prioritise, if `race`); its output once it exited 0, and how it ran."""
    proc = subprocess.Popen([sys.executable, "-c", NODE, *args], stdout=subprocess.PIPE,
                            stderr=subprocess.STDOUT, text=True, start_new_session=True)
    try:
        assert proc.stdout is not None
        first = proc.stdout.readline()
        assert first.strip() == "spinning", first
        time.sleep(0.5)  # inside the executor's wait by now
        note = _pin_and_prioritise(proc.pid) if race else "not pinned"
        os.kill(proc.pid, signum)
        try:
            out, _ = proc.communicate(timeout=20.0)
        except subprocess.TimeoutExpired:
            pytest.fail(f"still spinning 20 s after one {signal.Signals(signum).name} ({note})")
        assert proc.returncode == 0, (note, out)
        return out, note
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
