"""Execution of proven rounds (rounds.RoundsPlan) through the FleetIO protocol (no rclpy).

A round of one step is Algorithm 1's step as `Executor` runs it. A round of several steps
runs their phases together: every group's morph at once (each group synchronised and, on a
latched loop, in lockstep, exactly as a step alone), then every connect (FK of the measured
θ, both magnets HOLD, the latch source), and only when every new latch of the round is
confirmed, every release (torque at the measured θ, the module's report), then every morph
back, the separations and the planned connections. A fault or a cancel anywhere in a round
stops every module of every group of the round (`Executor._safe_stop`) and releases
nothing more. Times in s (FleetIO.now clock), angles in rad.
"""
from __future__ import annotations

import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field, fields

from rhomorph_kinematics import errors as kerr
from rhomorph_kinematics import mechanics
from rhomorph_kinematics.configuration import Configuration, Connection
from rhomorph_kinematics.tree import KinematicTree

from .algorithm import describe, edge_alignment
from .errors import ErrorCode, ExecutionError
from .executor import _BEFORE, _W, Executor, _keep_cells
from .fleet_io import ExecutionResult, Feedback, Magnet, Phase
from .timing import loop_modules
from .rounds import RoundPlan, RoundsPlan


@dataclass(frozen=True)
class RoundFeedback(Feedback):
    """Feedback with the round: its index, the step indices in it, each group's phase."""

    round: int = 0
    rounds_total: int = 0
    round_steps: tuple[int, ...] = ()
    group_phases: tuple[Phase, ...] = ()


@dataclass
class RoundsResult(ExecutionResult):
    """ExecutionResult with the rounds completed."""

    rounds_executed: int = 0
    rounds_total: int = 0
    round_timings: list[tuple[int, float]] = field(default_factory=list)  # (round, s)


class RoundExecutor(Executor):
    """Drive a RoundsPlan; `run_rounds` returns a RoundsResult and never raises."""

    def run_rounds(self, plan: RoundsPlan, max_speed: float | None = None,
                   on_feedback: Callable[[Feedback], None] | None = None,
                   cancel_requested: Callable[[], bool] | None = None,
                   on_configuration: Callable[[Configuration, Mapping[int, Connection | None]], None]
                   | None = None) -> RoundsResult:
        """Execute every round; faults and cancel end in a safe stop of the whole round."""
        speed = self._begin(plan.initial, plan.initial_parents, max_speed, on_feedback,
                            cancel_requested, on_configuration)
        total, n_rounds = plan.steps_total, len(plan.rounds)
        self._rounds_total = n_rounds
        self._round: RoundPlan | None = None
        self._steps_done = 0
        self._group_phases: dict[int, Phase] = {}
        round_timings: list[tuple[int, float]] = []
        done_rounds = 0

        def result(ok: bool, code: ErrorCode, msg: str, config: Configuration) -> RoundsResult:
            return RoundsResult(ok, code, msg, self._steps_done, total, config, self._parents,
                                self._timings, done_rounds, n_rounds, round_timings)
        try:
            self._await_ready(plan.sequential)  # every module of every step, before any command
            for rnd in plan.rounds:
                t0 = self.io.now()
                self._round = rnd
                self._group_phases = {g.index: Phase.MORPH for g in rnd.groups}
                if len(rnd.groups) == 1:
                    self._run_step(rnd.steps[0], total, speed)
                else:
                    self._run_round(rnd, total, speed)
                self._steps_done += len(rnd.groups)
                done_rounds += 1
                round_timings.append((rnd.index, self.io.now() - t0))
        except ExecutionError as err:
            self._safe_stop()
            config = self._measured_config()
            return result(False, err.code, err.message + self.reread_note, config)
        except (kerr.KinematicsError, ValueError, KeyError) as err:  # a bug, still stop safely
            self._safe_stop()
            config = self._measured_config()
            return result(False, ErrorCode.INTERNAL, f"round {done_rounds + 1}: {err}"
                          + self.reread_note, config)
        self._round = None
        self._emit(Feedback(total - 1 if total else 0, total, Phase.DONE, None, None, progress=1.0),
                   force=True)
        return result(True, ErrorCode.NONE, f"{total} morphpivoting steps done in {n_rounds} "
                      f"round{'s' if n_rounds != 1 else ''}", self._current)

    # ---------------------------------------------------------------- one round
    def _run_round(self, rnd: RoundPlan, total: int, speed: float) -> None:
        s = self.settings
        first = rnd.groups[0].index
        where = self._where(rnd)
        involved: set[int] = set()
        for g in rnd.groups:
            involved |= set(g.morph_targets)
            for c in (g.pair.connect, g.pair.disconnect):
                involved |= {c.module_a, c.module_b}
        self._check_cancel(first, Phase.MORPH)
        self._await_alive(first, sorted(involved))
        # a fault anywhere in the round holds every module of every group
        self._moving = set(involved)

        # Morph: every group at once.
        self._mark(first, "start")
        self._morph_groups(rnd, total, Phase.MORPH, self._current, speed,
                           {g.index: g.morph_targets for g in rnd.groups})
        self._mark(first, "morph")

        # Connect every pair; every latch confirmed before anything is released.
        self._check_cancel(first, Phase.CONNECT)
        self._set_phase(rnd, Phase.CONNECT, total)
        tree = KinematicTree.build(self._current, self._prefer(self._current))
        measured = self._measured_thetas()
        for g in rnd.groups:
            con = g.pair.connect
            err_mm, err_deg = edge_alignment(tree, measured, con)
            if err_mm > s.align_tol_mm or err_deg > s.align_tol_deg:
                raise ExecutionError(f"{where}, step {g.index + 1}: measured θ put {describe(con)} "
                                     f"{err_mm:.1f} mm / {err_deg:.1f}° apart; not declaring the "
                                     "connection", g.index, ErrorCode.LATCH_NOT_CONFIRMED)
        for g in rnd.groups:
            con = g.pair.connect
            for m in (con.module_a, con.module_b):
                self._magnet(m, con.edge_of(m), Magnet.HOLD)
        connected = self._current.with_thetas(measured)
        for g in rnd.groups:
            self._wait_latch(g.index, g.pair.connect, present=True,
                             what=f"{where}: latch of {describe(g.pair.connect)}")
            connected = connected.connect(g.pair.connect)
        self._current = connected
        self._publish()
        self._mark(first, "connect")

        # Disconnect every pair: the torque condition at the measured θ of each, then release.
        self._check_cancel(first, Phase.DISCONNECT)
        self._set_phase(rnd, Phase.DISCONNECT, total)
        for g in rnd.groups:
            try:
                mechanics.check_release(g.releasing_module, measured[g.releasing_module])
            except kerr.TorqueInsufficientError as err:
                raise ExecutionError(f"{where}, step {g.index + 1}: release of "
                                     f"{describe(g.pair.disconnect)}: {err}", g.index,
                                     ErrorCode.TORQUE_INSUFFICIENT) from err
        for g in rnd.groups:
            self._released.append((g.releasing_module, g.releasing_edge))
            self._magnet(g.releasing_module, g.releasing_edge, Magnet.RELEASE)
        for g in rnd.groups:
            self._wait_released(g.index, g.releasing_module, g.releasing_edge)
        self._mark(first, "disconnect")

        # Morph back, every group at once; then every released pair apart.
        self._morph_groups(rnd, total, Phase.MORPH_BACK, rnd.released, speed,
                           {g.index: g.back_targets for g in rnd.groups})
        self._mark(first, "morph back")
        measured = self._measured_thetas()
        tree_r = KinematicTree.build(rnd.released, self._prefer_from(rnd.parents, rnd.released))
        for g in rnd.groups:
            dis = g.pair.disconnect
            gap, _ = edge_alignment(tree_r, measured, dis)
            if gap < s.separation_mm:
                raise ExecutionError(f"{where}, step {g.index + 1}: after the release "
                                     f"{describe(dis)} are only {gap:.1f} mm apart (need "
                                     f"{s.separation_mm:.1f} mm)", g.index,
                                     ErrorCode.SEPARATION_FAILED)
        for g in rnd.groups:
            self._wait_latch(g.index, g.pair.disconnect, present=False,
                             what=f"{where}: separation of {describe(g.pair.disconnect)}")
        self._wait_connections(first, rnd.after.connections)
        for g in rnd.groups:  # back to normally-on, the edges are apart
            self._magnet(g.releasing_module, g.releasing_edge, Magnet.HOLD)
            self._released.remove((g.releasing_module, g.releasing_edge))
        self._moving = set()
        self._current = _keep_cells(
            rnd.after.with_thetas({m: measured[m] for m in rnd.after.modules}), rnd.after)
        self._parents = dict(rnd.parents)
        self._publish()
        self._mark(first, "confirm")

    def _morph_groups(self, rnd: RoundPlan, total: int, phase: Phase, latched: Configuration,
                      speed: float, targets_by_step: Mapping[int, Mapping[int, float]]) -> None:
        """Every group's morph at once: each group on its own synchronised schedule, the
        latched loops of every group started together once their slack take-up is confirmed
        (Executor._drive), one deadline for the longest; a group's phase is reported until all
        have arrived."""
        first = rnd.groups[0].index
        self._check_cancel(first, phase)
        self._set_phase(rnd, phase, total)
        owner = {m: i for i, t in targets_by_step.items() for m in t}
        if not owner:
            return
        where = self._where(rnd)
        self._drive(first, phase, list(targets_by_step.values()), loop_modules(latched), speed,
                    lambda m: (f"{where}, step {owner[m] + 1}", owner[m]),
                    lambda t, frac, measured: self._round_fb(rnd, total, phase, t, frac, measured))

    # ---------------------------------------------------------------- feedback
    @staticmethod
    def _where(rnd: RoundPlan) -> str:
        return f"round {rnd.index + 1} (steps {', '.join(str(i + 1) for i in rnd.step_indices)})"

    def _set_phase(self, rnd: RoundPlan, phase: Phase, total: int) -> None:
        self._group_phases = {g.index: phase for g in rnd.groups}
        self._emit(self._round_fb(rnd, total, phase, {}, 0.0), force=True)

    def _round_fb(self, rnd: RoundPlan, total: int, phase: Phase, targets: Mapping[int, float],
                  frac: float, measured: Mapping[int, float] | None = None) -> Feedback:
        ids = tuple(sorted(targets))
        meas = measured or {}
        n = len(rnd.groups)
        progress = (self._steps_done + n * (_BEFORE[phase] + _W[phase] * frac)) / max(total, 1)
        g0 = rnd.groups[0]
        return Feedback(g0.index, total, phase, g0.pair.connect, g0.pair.disconnect, ids,
                        tuple(targets[m] for m in ids), tuple(meas.get(m, math.nan) for m in ids),
                        min(1.0, progress))

    def _emit(self, fb: Feedback, force: bool = False) -> None:
        """Every feedback with the round it belongs to (one-step rounds come from _run_step)."""
        rnd = getattr(self, "_round", None)
        if rnd is not None and not isinstance(fb, RoundFeedback):
            if len(rnd.groups) == 1:
                self._group_phases = {rnd.groups[0].index: fb.phase}
            base = {f.name: getattr(fb, f.name) for f in fields(Feedback)}
            if len(rnd.groups) == 1:  # _run_step's progress counts steps before this one
                base["progress"] = fb.progress
            fb = RoundFeedback(**base, round=rnd.index, rounds_total=self._rounds_total,
                               round_steps=rnd.step_indices,
                               group_phases=tuple(self._group_phases.get(i, fb.phase)
                                                  for i in rnd.step_indices))
        elif rnd is None and not isinstance(fb, RoundFeedback) and fb.phase == Phase.DONE:
            base = {f.name: getattr(fb, f.name) for f in fields(Feedback)}
            fb = RoundFeedback(**base, round=max(self._rounds_total - 1, 0),
                               rounds_total=self._rounds_total)
        super()._emit(fb, force)
