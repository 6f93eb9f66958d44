"""`reconfigure`: send a goal of connect/disconnect pairs to /rhomorph/reconfigure.

    reconfigure PAIRS.yaml [--dry-run] [--max-speed RAD_S] [--timeout S]
    reconfigure --to SHAPE.yaml [--deadline S] [--dry-run] ...   # the planner finds the pairs

A target-shape goal shows the search's progress (states searched, depth) and prints the
planned pairs, whether they are proven shortest, and the planning time.

Shows the phase, the step and a progress bar while it runs, prints the result, exits 0 on
success and with the result's error code otherwise (100: no server, 101: no result in
time). Ctrl-C cancels the goal and waits for the planner's safe stop. `ReconfigureClient`
is the same thing as a small blocking API for scripts (the demo and the bench use it).
"""
from __future__ import annotations

import argparse
import math
import sys
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import rclpy
from rhomorph_common import topics
from rhomorph_common.background import BackgroundNode
from rhomorph_planner.action_client import ThreadSafeActionClient
from rclpy.executors import SingleThreadedExecutor

from rhomorph_msgs.action import Reconfigure

from .conversions import pairs_to_goal, phase_name, target_to_goal
from .errors import ErrorCode, GoalFileError
from .goalfile import load_goal
from .target import TargetError, load_target

EXIT_NO_SERVER = 100
EXIT_NO_RESULT = 101


class ClientError(RuntimeError):
    """The server did not answer within a deadline."""

    def __init__(self, message: str, exit_code: int) -> None:
        super().__init__(message)
        self.exit_code = exit_code


@dataclass
class Outcome:
    """Result of one goal plus the wall time from sending to the result [s]."""

    result: Reconfigure.Result
    status: int
    wall_s: float


class ReconfigureClient:
    """Blocking client of /rhomorph/reconfigure in its own rclpy context and thread."""

    def __init__(self, name: str = "rhomorph_reconfigure_client",
                 context: rclpy.context.Context | None = None) -> None:
        self._bg = BackgroundNode(name, context=context, thread_name="reconfigure-client")
        self.context, self.node = self._bg.context, self._bg.node
        self._client = ThreadSafeActionClient(self.node, Reconfigure, topics.RECONFIGURE)
        self._goal_handle = None
        self._send_future = None
        self.t_sent: float | None = None

    def close(self) -> None:
        """Stop spinning and release the context."""
        self._bg.close(before_node=self._client.destroy)

    def wait_for_server(self, timeout: float) -> None:
        """Raise ClientError if the action server does not appear within `timeout` s.

        Also waits until the server's feedback publisher is discovered: `wait_for_server` only
        sees its services, and feedback (volatile) published before our subscription matched is
        lost — a target goal's planning feedback comes within milliseconds of the acceptance."""
        t0 = time.monotonic()
        if not self._client.wait_for_server(timeout_sec=timeout):
            raise ClientError(f"no action server /rhomorph/reconfigure within {timeout:.0f} s",
                              EXIT_NO_SERVER)
        feedback = f"{topics.RECONFIGURE}/_action/feedback"
        while self.node.count_publishers(feedback) < 1:
            if time.monotonic() - t0 > timeout:
                raise ClientError(f"no feedback publisher on {feedback} within {timeout:.0f} s",
                                  EXIT_NO_SERVER)
            time.sleep(0.02)

    def wait_for_telemetry(self, module_ids: list[int], timeout: float) -> None:
        """Raise ClientError unless every module's telemetry arrives within `timeout` s.

        The subscriptions live on a short-lived node spun here, in the calling thread, and are
        gone when this returns: kept on the client's node, every module's 50 Hz telemetry kept
        a Python executor busy for the whole goal (about one core of two in the planner bench,
        taken from the fleet and the planner), and destroying them while that executor spins
        races with its wait-set rebuild in rclpy (InvalidHandle kills the spin thread).
        """
        from rhomorph_msgs.msg import ModuleTelemetry

        last: dict[int, float] = {}

        def on_tel(msg: ModuleTelemetry, m: int) -> None:
            if not msg.fault_flags & ModuleTelemetry.FAULT_STALE:
                last[m] = time.monotonic()

        probe = rclpy.create_node(f"{self.node.get_name()}_telemetry_probe", context=self.context)
        executor = SingleThreadedExecutor(context=self.context)
        executor.add_node(probe)
        try:
            for m in module_ids:
                probe.create_subscription(ModuleTelemetry, topics.module_topic(m, topics.TELEMETRY),
                                          lambda msg, m=m: on_tel(msg, m), 10)
            deadline = time.monotonic() + timeout
            steady_since: float | None = None
            while True:  # every module fresh (< 0.3 s) for one second in a row
                executor.spin_once(timeout_sec=0.02)
                now = time.monotonic()
                fresh = all(now - last.get(m, -1e9) < 0.3 for m in module_ids)
                steady_since = (steady_since or now) if fresh else None
                if steady_since is not None and now - steady_since >= 1.0:
                    return
                if now > deadline:
                    missing = sorted(m for m in module_ids if now - last.get(m, -1e9) >= 0.3)
                    raise ClientError(f"no steady telemetry from modules {missing} within "
                                      f"{timeout:.0f} s", EXIT_NO_SERVER)
        finally:
            executor.shutdown(timeout_sec=1.0)
            probe.destroy_node()

    def send(self, goal: Reconfigure.Goal, timeout: float,
             on_feedback: Callable[[Reconfigure.Feedback], None] | None = None,
             cancel_event: threading.Event | None = None) -> Outcome:
        """Send `goal` and block until its result (cancel when `cancel_event` is set)."""
        t0 = time.monotonic()
        self.t_sent = t0  # the wall time of a goal counts from here, also after a Ctrl-C
        fb_cb = (lambda m: on_feedback(m.feedback)) if on_feedback else None
        send_future = self._client.send_goal_async(goal, feedback_callback=fb_cb)
        self._send_future = send_future
        deadline = t0 + 10.0
        while not _wait_done(send_future, 0.05):
            if time.monotonic() > deadline:
                raise ClientError("the planner did not answer the goal within 10 s",
                                  EXIT_NO_RESULT)
        handle = send_future.result()
        if handle is None or not handle.accepted:
            raise ClientError("the planner rejected the goal", EXIT_NO_RESULT)
        self._goal_handle = handle
        result_future = handle.get_result_async()
        deadline = t0 + timeout
        canceled = False
        while not _wait_done(result_future, 0.05):
            if cancel_event is not None and cancel_event.is_set() and not canceled:
                handle.cancel_goal_async()
                canceled = True
                deadline = time.monotonic() + 30.0  # the safe stop is quick; bounded wait
            if time.monotonic() > deadline:
                raise ClientError(f"no result within {timeout:.0f} s", EXIT_NO_RESULT)
        res = result_future.result()
        return Outcome(res.result, res.status, time.monotonic() - t0)


def _wait_done(future: Any, timeout: float) -> bool:
    """Poll an rclpy future for at most `timeout` s (True when done).

    Polled every 2 ms (prompt enough for the wall times the bench measures): a done callback
    would run as one more executor task per future.
    """
    deadline = time.monotonic() + timeout
    while not future.done():
        if time.monotonic() >= deadline:
            return False
        time.sleep(0.002)
    return True


def _bar(progress: float, width: int = 30) -> str:
    n = int(round(max(0.0, min(1.0, progress)) * width))
    return "[" + "#" * n + "." * (width - n) + "]"


def format_feedback(fb: Reconfigure.Feedback) -> str:
    """One status line: progress bar, step, phase, moving modules with measured/target θ [deg]."""
    parts = [f"{_bar(fb.progress)} {100.0 * fb.progress:5.1f}%",
             f"step {fb.step + 1}/{fb.steps_total}" if fb.steps_total else "step -",
             f"{phase_name(fb.phase):<10}"]
    mods = []
    for m, t, th in zip(fb.module_ids, fb.target_theta, fb.measured_theta):
        meas = "?" if math.isnan(th) else f"{math.degrees(th):.1f}"
        mods.append(f"M{m} {meas}/{math.degrees(t):.1f}°")
    if mods:
        parts.append(" ".join(mods))
    if fb.phase == Reconfigure.Feedback.PHASE_PLANNING and fb.states_searched:
        parts.append(f"{fb.states_searched} states searched, depth {fb.best_depth}")
    return "  ".join(parts)


def format_result(result: Reconfigure.Result) -> str:
    """The result for people: verdict, code, message, steps, final connections."""
    try:
        code = ErrorCode(result.error_code).name
    except ValueError:
        code = str(result.error_code)
    head = "SUCCESS" if result.success else f"FAILED ({code} = {result.error_code})"
    cfg = result.final_configuration
    conns = ", ".join(f"M{c.module_a}.P{c.edge_a}–M{c.module_b}.P{c.edge_b}"
                      for c in cfg.connections)
    cells = ", ".join(f"M{m.id}@({m.cell_x},{m.cell_y})/o{m.orientation} "
                      f"θ={math.degrees(m.theta):.1f}°" for m in cfg.modules)
    out = (f"{head}: {result.error_msg}\n  steps executed: {result.steps_executed}/"
           f"{result.steps_total}\n  connections: {conns}\n  modules: {cells}")
    if result.states_searched:
        out += (f"\n  planned: {len(result.planned_pairs)} steps, "
                + ("proven shortest" if result.proven_shortest else
                   f"not proven shortest (lower bound {result.lower_bound})")
                + f", {result.states_searched} states searched, planning time "
                f"{result.planning_time_s:.2f} s")
        for n, p in enumerate(result.planned_pairs):
            c, d = p.connect, p.disconnect
            out += (f"\n    {n + 1}. connect M{c.module_a}.P{c.edge_a}–M{c.module_b}.P{c.edge_b}, "
                    f"disconnect M{d.module_a}.P{d.edge_a}–M{d.module_b}.P{d.edge_b}")
    return out


def main(argv: list[str] | None = None) -> int:
    """CLI entry point; returns the process exit code."""
    ap = argparse.ArgumentParser(prog="reconfigure", description=__doc__.split("\n\n")[0])
    ap.add_argument("pairs_file", nargs="?", help="YAML file with a 'pairs' list (connect/disconnect)")
    ap.add_argument("--to", metavar="SHAPE.yaml", help="target-shape file: the planner plans the pairs")
    ap.add_argument("--deadline", type=float, default=0.0,
                    help="planning deadline of a --to goal [s] (0 = the planner's default)")
    ap.add_argument("--dry-run", action="store_true", help="plan and validate only")
    ap.add_argument("--max-speed", type=float, default=None, help="θ speed limit [rad/s]")
    ap.add_argument("--timeout", type=float, default=600.0, help="wait for the result [s]")
    ap.add_argument("--server-timeout", type=float, default=15.0, help="wait for the server [s]")
    args = ap.parse_args(argv)
    if (args.pairs_file is None) == (args.to is None):
        print("reconfigure: give a pairs file or --to SHAPE.yaml (one of them)", file=sys.stderr)
        return int(ErrorCode.INVALID_GOAL)
    if args.to is not None:
        try:
            target = load_target(args.to)
        except TargetError as err:
            print(f"reconfigure: {err}", file=sys.stderr)
            return int(ErrorCode.INVALID_TARGET)
        goal = target_to_goal(target, args.deadline, args.max_speed or 0.0, args.dry_run)
        source = f"target {args.to} ({len(target.cells)} cells)"
    else:
        try:
            goal_file = load_goal(args.pairs_file)
            speed = args.max_speed if args.max_speed is not None else goal_file.max_speed
            goal = pairs_to_goal(goal_file.pairs, speed, args.dry_run)  # every number checked
        except GoalFileError as err:
            print(f"reconfigure: {err}", file=sys.stderr)
            return int(ErrorCode.INVALID_GOAL)
        source = f"{len(goal.pairs)} pairs from {args.pairs_file}"
    client = ReconfigureClient()
    cancel = threading.Event()
    tty = sys.stdout.isatty()
    last = [""]
    shown: list[tuple[int, int] | None] = [None]  # (step, phase) last printed to a pipe

    def show(fb: Reconfigure.Feedback) -> None:
        line = format_feedback(fb)
        if tty:
            sys.stdout.write("\r" + line[:160].ljust(len(last[0])))
            sys.stdout.flush()
        elif shown[0] != (fb.step, fb.phase):
            shown[0] = (fb.step, fb.phase)
            print(line, flush=True)  # pipes and logs: one line per phase of each step
        last[0] = line

    try:
        client.wait_for_server(args.server_timeout)
        print(f"reconfigure: {source}" + (" (dry run)" if args.dry_run else ""), flush=True)
        while True:
            try:
                outcome = client.send(goal, args.timeout, show, cancel)
                break
            except KeyboardInterrupt:
                if cancel.is_set():
                    raise
                print("\nreconfigure: Ctrl-C, canceling the goal and waiting for the safe stop",
                      flush=True)
                cancel.set()
                outcome = _wait_canceled(client)
                break
        if tty:
            print()
        print(format_result(outcome.result), flush=True)
        print(f"  wall time: {outcome.wall_s:.2f} s", flush=True)
        return 0 if outcome.result.success else int(outcome.result.error_code) or 1
    except ClientError as err:
        print(f"\nreconfigure: {err}", file=sys.stderr)
        return err.exit_code
    except KeyboardInterrupt:
        print("\nreconfigure: interrupted again; the planner keeps its safe stop", file=sys.stderr)
        return int(ErrorCode.CANCELED)
    finally:
        client.close()


def _wait_canceled(client: ReconfigureClient) -> Outcome:
    """After Ctrl-C: cancel the active goal and wait (bounded) for its result; the wall time
    counts from when the goal was sent (not from the Ctrl-C)."""
    t0 = time.monotonic()
    t_sent = client.t_sent if client.t_sent is not None else t0
    handle = client._goal_handle  # noqa: SLF001 - same module
    fut = client._send_future  # noqa: SLF001
    if handle is None and fut is not None:  # Ctrl-C before the goal response arrived
        while not fut.done() and time.monotonic() - t0 < 10.0:
            time.sleep(0.01)
        handle = fut.result() if fut.done() else None
    if handle is None or not handle.accepted:
        raise ClientError("canceled before the goal was accepted", int(ErrorCode.CANCELED))
    handle.cancel_goal_async()
    fut = handle.get_result_async()
    while not fut.done():
        if time.monotonic() - t0 > 30.0:
            raise ClientError("no result within 30 s after the cancel", EXIT_NO_RESULT)
        time.sleep(0.01)
    res = fut.result()
    return Outcome(res.result, res.status, time.monotonic() - t_sent)


def entry() -> None:
    """console_scripts entry."""
    sys.exit(main())


if __name__ == "__main__":
    entry()
