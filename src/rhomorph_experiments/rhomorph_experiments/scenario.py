"""`scenario`: run the paper's experiments on fake hardware, record them, regenerate the figures.

    scenario [chain|docking|reconfig|all] -o OUT [--trials 7] [--hold 2.0] [--camera-noise-mm 1.0]
             [--seed 1] [--no-analyze]

Starts fake_hardware, the fleet drivers and `record` as processes, drives the modules with
servo and magnet commands (the morphpivoting steps are sent directly to the drivers, not
through the planner's action), stops everything cleanly and runs `analyze` on each bag:
  chain    -> OUT/chain/bag    (chain swings + cable sweep: accuracy, cable figures)
  docking  -> OUT/docking/bag  (7 pivots observed at 119°: docking figure, its frames)
  reconfig -> OUT/reconfig/bag (μ -> F, 7 modules, through the planner's /rhomorph/reconfigure
              action, as `make demo` runs it: frames figure from /rhomorph/configuration)
"""
from __future__ import annotations

import argparse
import json
import math
import sys
import threading
import time
from collections import deque
from collections.abc import Callable, Sequence
from typing import Any
from pathlib import Path

import yaml
from rhomorph_common import topics
from rhomorph_bringup.processes import ProcessError, ProcessGroup, find_executable
from rhomorph_bringup.supervisor import GraphSpec, Supervisor

from .analysis.holds import STEADY_DEG, STEADY_SETTLE_S
from .errors import ExperimentsError, ScenarioError
from .scenarios import CHAIN_FLEET, CHAIN_SWINGS, DOCKING_FLEET, Step, chain_steps, docking_steps

RECORD_REGEX = r"^/rhomorph/|^/diagnostics$"


class FleetClient:
    """rclpy node sending servo/magnet commands and watching telemetry and latches (own context)."""

    RESEND_S = 0.25     # a command the telemetry does not show yet is published again after this

    def __init__(self, modules: list[int]) -> None:
        """Create the node and spin it in a thread."""
        from rhomorph_common.background import BackgroundNode
        from rhomorph_common.qos import COMMAND_QOS, LATCHED_QOS, SENSOR_QOS

        from rhomorph_msgs.msg import FleetConfiguration, MagnetCommand, ModuleTelemetry, ServoCommand

        self._ServoCommand, self._MagnetCommand = ServoCommand, MagnetCommand
        self._bg = BackgroundNode("rhomorph_scenario", thread_name="scenario")
        self.context, self.node = self._bg.context, self._bg.node
        qos, latched = SENSOR_QOS, LATCHED_QOS
        self.modules = modules
        self.published: dict[str, int] = {}
        self.resent = 0                          # commands published again (resend_*_unshown)
        self._sent_at: dict[int, float] = {}     # module -> when its current command last went out
        self._lock = threading.Lock()
        self.telemetry: dict[int, Any] = {}
        # (receive time [s, monotonic], θ [rad]) per module, for the steadiness check
        self._history: dict[int, deque[tuple[float, float]]] = {m: deque(maxlen=400) for m in modules}
        self.latches: set[tuple[int, int, int, int]] | None = None
        self.servo = {m: self.node.create_publisher(ServoCommand, topics.module_topic(m, topics.SERVO_COMMAND),
                                                    COMMAND_QOS) for m in modules}
        self.magnet = {m: self.node.create_publisher(MagnetCommand, topics.module_topic(m, topics.MAGNET_COMMAND),
                                                     COMMAND_QOS) for m in modules}
        for m in modules:
            self.node.create_subscription(ModuleTelemetry, topics.module_topic(m, topics.TELEMETRY),
                                          lambda msg, m=m: self._on_tel(m, msg), qos)
        self.node.create_subscription(FleetConfiguration, topics.GROUND_TRUTH_LATCHES, self._on_latches, latched)

    def _on_tel(self, module: int, msg: Any) -> None:
        with self._lock:
            self.telemetry[module] = msg
            self._history[module].append((time.monotonic(), float(msg.theta)))

    def steady(self, modules: list[int], window_s: float, span_rad: float) -> bool:
        """Every module's θ stayed within span_rad over the last window_s (samples on both ends)."""
        now = time.monotonic()
        with self._lock:
            for m in modules:
                hist = self._history.get(m)
                if not hist or hist[0][0] > now - window_s:
                    return False            # not heard for the whole window yet
                recent = [th for t, th in hist if t >= now - window_s]
                if len(recent) < 2 or max(recent) - min(recent) > span_rad:
                    return False
        return True

    def _on_latches(self, msg: Any) -> None:
        with self._lock:
            self.latches = {(c.module_a, c.edge_a, c.module_b, c.edge_b) for c in msg.connections}

    def wait(self, pred: Callable[[], object], timeout_s: float, what: str, procs: ProcessGroup,
             tick: Callable[[], object] | None = None) -> None:
        """Poll `pred` until true (calling `tick` between polls); ScenarioError after `timeout_s`
        or if a process died."""
        deadline = time.monotonic() + timeout_s
        while not pred():
            procs.check_alive()
            if time.monotonic() > deadline:
                raise ScenarioError(f"timed out after {timeout_s:.0f} s waiting for {what}")
            if tick is not None:
                tick()
            time.sleep(0.02)

    def subscribers_missing(self, count: int) -> list[str]:
        """The command topics whose publisher has matched fewer than `count` subscriptions."""
        pubs = [*self.servo.values(), *self.magnet.values()]
        return [p.topic_name for p in pubs if p.get_subscription_count() < count]

    def wait_subscribed(self, count: int, timeout_s: float, procs: ProcessGroup) -> None:
        """Wait until every command publisher has matched `count` subscriptions (driver, recorder).

        Telemetry flowing from a driver says the client matched the driver's publisher, not that
        the client's command publisher matched the driver's subscription: a volatile sample
        published before that is never delivered (a CI run lost the first swing's targets so and
        timed out after 39 s with no module moving)."""
        self.wait(lambda: not self.subscribers_missing(count), timeout_s,
                  f"{count} subscriptions on every command topic (missing: {self.subscribers_missing(count)})",
                  procs)

    def _servo_msg(self, rad: float, speed_deg_s: float) -> Any:
        msg = self._ServoCommand()
        msg.header.stamp = self.node.get_clock().now().to_msg()
        msg.target_theta = rad
        msg.max_speed = math.radians(speed_deg_s)
        return msg

    def send_thetas(self, thetas_deg: dict[int, float], speed_deg_s: float = 0.0) -> dict[int, float]:
        """Publish θ targets (deg in, rad on the topic); returns the targets in rad."""
        targets = {}
        for m, deg in thetas_deg.items():
            msg = self._servo_msg(math.radians(deg), speed_deg_s)
            self.servo[m].publish(msg)
            self._count(self.servo[m].topic_name)
            targets[m] = msg.target_theta
        self._sent_at = dict.fromkeys(targets, time.monotonic())
        return targets

    def resend_unshown(self, targets: dict[int, float], speed_deg_s: float) -> list[int]:
        """Publish a target again to each module whose telemetry does not show it yet, at most
        every RESEND_S; returns the modules re-sent to.

        A target is absolute and still the latest one, so sending it again is idempotent and
        never stale; it covers a sample lost while the driver's subscription had not yet matched
        this publisher (reliable delivery then waits for a heartbeat, seconds under load)."""
        now = time.monotonic()
        again = []
        with self._lock:
            shown = {m: (tel := self.telemetry.get(m)) is not None and abs(tel.target_theta - tgt) < 1e-6
                     for m, tgt in targets.items()}
        for m, tgt in targets.items():
            if shown[m] or now - self._sent_at.get(m, 0.0) < self.RESEND_S:
                continue
            self.servo[m].publish(self._servo_msg(tgt, speed_deg_s))
            self._count(self.servo[m].topic_name)
            self._sent_at[m] = now
            again.append(m)
        self.resent += len(again)
        return again

    def reached(self, targets: dict[int, float]) -> bool:
        """Every module reports the given target and that it reached it."""
        with self._lock:
            for m, tgt in targets.items():
                tel = self.telemetry.get(m)
                if tel is None or not abs(tel.target_theta - tgt) < 1e-6 or not tel.target_reached:
                    return False
        return True

    def send_magnets(self, magnets: dict[int, dict[int, str]]) -> None:
        """Publish HOLD/RELEASE for the named physical edges (others KEEP)."""
        for m, edges in magnets.items():
            self._send_magnet(m, edges)
        self._sent_at = dict.fromkeys(magnets, time.monotonic())

    def _send_magnet(self, m: int, edges: dict[int, str]) -> None:
        msg = self._MagnetCommand()
        msg.header.stamp = self.node.get_clock().now().to_msg()
        arr = [self._MagnetCommand.KEEP] * 4
        for e, state in edges.items():
            arr[e] = self._MagnetCommand.HOLD if state == "hold" else self._MagnetCommand.RELEASE
        msg.edges = arr
        self.magnet[m].publish(msg)
        self._count(self.magnet[m].topic_name)

    def resend_magnets_unshown(self, magnets: dict[int, dict[int, str]]) -> list[int]:
        """Like `resend_unshown` for magnet commands (HOLD/RELEASE of named edges is idempotent)."""
        now = time.monotonic()
        again = []
        for m, edges in magnets.items():
            if self.magnets_are({m: edges}) or now - self._sent_at.get(m, 0.0) < self.RESEND_S:
                continue
            self._send_magnet(m, edges)
            self._sent_at[m] = now
            again.append(m)
        self.resent += len(again)
        return again

    def _count(self, topic: str) -> None:
        self.published[topic] = self.published.get(topic, 0) + 1

    def magnets_are(self, magnets: dict[int, dict[int, str]]) -> bool:
        """Telemetry shows each named edge in the commanded state."""
        with self._lock:
            for m, edges in magnets.items():
                tel = self.telemetry.get(m)
                if tel is None:
                    return False
                for e, state in edges.items():
                    if bool(tel.magnets[e]) != (state == "hold"):
                        return False
        return True

    def latched(self, conn: tuple[int, int, int, int]) -> bool | None:
        """Whether the simulator reports `conn` latched (None before its first message)."""
        with self._lock:
            return None if self.latches is None else conn in self.latches

    def close(self) -> None:
        """Stop spinning and shut the executor down before the context."""
        self._bg.close()


def run_steps(client: FleetClient, steps: list[Step], procs: ProcessGroup, log: Callable[[str], None]) -> None:
    """Execute the steps with a deadline on every wait."""
    for st in steps:
        if st.label:
            log(st.label)
        if st.kind == "theta":
            targets = client.send_thetas(st.thetas, st.speed_deg_s)
            span = max(abs(math.degrees(t)) for t in targets.values())
            speed = st.speed_deg_s
            client.wait(lambda: client.reached(targets), 30.0 + span / max(st.speed_deg_s, 10.0),
                        f"θ targets {st.thetas} (deg)", procs,
                        tick=lambda: client.resend_unshown(targets, speed))
        elif st.kind == "magnet":
            client.send_magnets(st.magnets)
            magnets = st.magnets
            client.wait(lambda: client.magnets_are(magnets), 10.0, f"magnets {st.magnets}", procs,
                        tick=lambda: client.resend_magnets_unshown(magnets))
        elif st.kind == "hold":
            # "Reached" is the driver's tolerance; a module still settles around its target for
            # a while after it (most after a reversal, which takes up the cable slack), longer on a
            # loaded machine. A hold is meant to observe a steady configuration, so it starts
            # only once every module is steady by the analysis' own rule (find_holds).
            window_s = STEADY_SETTLE_S + 0.1
            client.wait(lambda: client.steady(client.modules, window_s, math.radians(STEADY_DEG)),
                        20.0, f"θ steady within {STEADY_DEG}° over {window_s:.1f} s", procs)
            end = time.monotonic() + st.seconds
            while time.monotonic() < end:
                procs.check_alive()
                time.sleep(0.05)
        elif st.kind in ("await_latch", "await_release"):
            c = st.connection
            assert c is not None
            key = (c.module_a, c.edge_a, c.module_b, c.edge_b)
            want = st.kind == "await_latch"
            client.wait(lambda: client.latched(key) is want, st.seconds,
                        f"connection {c} {'latched' if want else 'released'}", procs)
        else:
            raise ScenarioError(f"unknown step kind {st.kind!r}")


def run_one(name: str, fleet: dict, steps: list[Step], out: Path, noise_mm: float, seed: int,
            log: Callable[[str], None]) -> Path:
    """One recorded run on fake hardware; returns the bag directory."""
    run_dir = out / name
    (run_dir / "logs").mkdir(parents=True, exist_ok=False)
    fleet_file = run_dir / "fleet.yaml"
    fleet_file.write_text(yaml.safe_dump(fleet, sort_keys=False), encoding="utf-8")
    bag = run_dir / "bag"
    modules = [m["id"] for m in fleet["modules"]]
    # the graph without kinematics and planner: the steps command the drivers directly
    sup = Supervisor(GraphSpec(fleet_file=fleet_file, workdir=run_dir / "logs", kinematics=False, planner=False,
                               sim_params={"camera_noise_mm": noise_mm, "seed": seed}))
    procs = sup.group
    client: FleetClient | None = None
    try:
        sup.start()
        procs.start("record", [find_executable("rhomorph_experiments", "record"), "--regex", RECORD_REGEX, "-o", str(bag)])
        client = FleetClient(modules)
        need = [topics.module_topic(m, t) for m in modules
                for t in ("telemetry", "servo_command", "magnet_command")]
        need += [topics.GROUND_TRUTH, topics.GROUND_TRUTH_LATCHES]
        client.wait(lambda: all(f"recording {t} " in procs.log_text("record") for t in need), 60.0,
                    "the recorder to subscribe to telemetry and ground truth", procs)
        client.wait(lambda: len(client.telemetry) == len(modules) and client.latches is not None, 30.0,
                    "telemetry from every module", procs)
        client.wait_subscribed(2, 30.0, procs)      # the module's driver and the recorder
        run_steps(client, steps, procs, log)
        if client.resent:
            log(f"{name}: {client.resent} command(s) published again: their telemetry did not show them "
                f"within {client.RESEND_S} s")
        # the commands this run published, for a count-for-count check against the bag
        (run_dir / "published.json").write_text(json.dumps(client.published, indent=1, sort_keys=True))
        time.sleep(0.5)   # let the last commands reach the recorder
        rc = procs.stop("record", timeout=30.0)
        if rc != 0:
            raise ScenarioError(f"record exited with {rc}:\n{procs.log_text('record')[-1500:]}")
    finally:
        if client is not None:
            client.close()
        procs.stop_all()
    log(f"{name}: bag at {bag}")
    return bag


def run_reconfig(out: Path, log: Callable[[str], None]) -> Path:
    """μ -> F through the planner: the demo (`demo.run_demo`), recorded; returns the bag."""
    from rhomorph_planner.client import ClientError, format_result

    from .demo import config_dir, run_demo

    run_dir = out / "reconfig"
    cfg = config_dir()
    need = (topics.CONFIGURATION, topics.GROUND_TRUTH, topics.KINEMATIC_TREE,
            f"{topics.RECONFIGURE}/_action/feedback", f"{topics.RECONFIGURE}/_action/status")
    try:
        # 1 s before the goal: the latched configuration and a few camera samples; 1.5 s after:
        # the planner re-publishes the final configuration
        run = run_demo(run_dir, cfg / "mu_seven.yaml", cfg / "mu_to_f_pairs.yaml", "rhomorph_scenario_reconfig",
                       record_topics=need, settle_s=(1.0, 1.5), announce=log)
    except (ProcessError, ClientError) as err:
        raise ScenarioError(f"reconfig run: {err} (logs in {run_dir / 'logs'})") from err
    log(format_result(run.outcome.result))
    if not run.outcome.result.success:
        raise ScenarioError(f"μ -> F failed: {run.outcome.result.error_msg}")
    log(f"reconfig: bag at {run.bag}")
    return run.bag


def build_parser() -> argparse.ArgumentParser:
    """Options of `scenario`."""
    p = argparse.ArgumentParser(prog="scenario", description=__doc__.split("\n")[0],
                                formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    p.add_argument("which", nargs="?", choices=("chain", "docking", "reconfig", "all"), default="all")
    p.add_argument("-o", "--output", type=Path, required=True, help="output directory (must not exist)")
    p.add_argument("--trials", type=int, default=7, help="docking trials (1..20)")
    p.add_argument("--swings", type=int, default=len(CHAIN_SWINGS), help=f"chain configurations (2..{len(CHAIN_SWINGS)})")
    p.add_argument("--hold", type=float, default=2.0, help="seconds each observed configuration is held (0.5..30)")
    p.add_argument("--cable-sweeps", type=int, default=2, help="full down/up sweeps of the end module (1..10)")
    p.add_argument("--camera-noise-mm", type=float, default=1.0, help="σ of the fake camera's position noise [mm]")
    p.add_argument("--seed", type=int, default=1, help="fake hardware random seed")
    p.add_argument("--no-analyze", action="store_true", help="record only")
    return p


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of `scenario`."""
    args = build_parser().parse_args(argv)
    if not (1 <= args.trials <= 20 and 2 <= args.swings <= len(CHAIN_SWINGS) and 0.5 <= args.hold <= 30
            and 1 <= args.cable_sweeps <= 10 and 0.0 <= args.camera_noise_mm <= 100.0):
        print("scenario: --trials 1..20, --swings 2..8, --hold 0.5..30, --cable-sweeps 1..10, "
              "--camera-noise-mm 0..100", file=sys.stderr)
        return 2
    out: Path = args.output.resolve()
    if out.exists():
        print(f"scenario: {out} exists already", file=sys.stderr)
        return 2

    def log(text: str) -> None:
        print(f"[scenario {time.strftime('%H:%M:%S')}] {text}", flush=True)
    from . import analyze
    try:
        out.mkdir(parents=True)
        runs = []
        if args.which in ("chain", "all"):
            steps = chain_steps(CHAIN_SWINGS[: args.swings], args.hold, args.cable_sweeps)
            runs.append(("chain", run_one("chain", CHAIN_FLEET, steps, out, args.camera_noise_mm, args.seed, log),
                         "accuracy,cable"))
        if args.which in ("docking", "all"):
            steps = docking_steps(args.trials, args.hold)
            runs.append(("docking", run_one("docking", DOCKING_FLEET, steps, out, args.camera_noise_mm,
                                            args.seed, log), "docking,frames"))
        if args.which in ("reconfig", "all"):
            runs.append(("reconfig", run_reconfig(out, log), "frames"))
        if args.no_analyze:
            return 0
        index = ["# RhoMorph experiments on fake hardware", ""]
        for name, bag, only in runs:
            rc = analyze.main([str(bag), "-o", str(out / name / "analysis"), "--only", only, "--require"])
            if rc != 0:
                raise ScenarioError(f"analyze failed on {bag} (exit {rc})")
            index.append(f"- [{name}]({name}/analysis/report.md): bag `{name}/bag`")
        (out / "README.md").write_text("\n".join(index) + "\n", encoding="utf-8")
        log(f"figures and report: {out}/README.md")
        return 0
    except (ExperimentsError, ProcessError) as err:
        print(f"scenario: {err}", file=sys.stderr)
        return 1


if __name__ == "__main__":
    sys.exit(main())
