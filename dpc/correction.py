"""The correction loop for one target (DESIGN §3):

    tracker.read() → filter window → desired pose → uframe error → controller
      → safety envelope → robot.apply() → wait (fixed | until consumed | none)

until the filtered error is within the tolerance on every controlled axis. The
loop never corrects on a bad frame: a stale frame, an invisible tool or part, or
non-finite / non-rigid poses hold the corrections, and tracking lost for longer
than the safety timeout aborts the target with a reason. Every estimate is
reported as a :class:`dpc.report.CycleRecord` (measured and, in simulation, true
error), and the job's ``dpc_on_cycle`` hook sees it.
"""

from __future__ import annotations

import functools
import time
from abc import ABC, abstractmethod
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from dpc.clock import Clock
from dpc.devices import Controller, GroundTruth, Robot, Tracker
from dpc.errors import TrackingLost
from dpc.filters import make_window
from dpc.recipe.schema import FilterSpec, Safety, Tolerance, WaitSpec
from dpc.records import Correction, Measurement, PoseError
from dpc.report.records import CycleRecord
from dpc.spatial import uframe_error

_ROTATION_ZERO = np.array([1.0, 1.0, 1.0, 0.0, 0.0, 0.0])


# --- targets -------------------------------------------------------------------------


class Target(ABC):
    """Where the tool must go, as ``desired2sensor`` (mm)."""

    needs_part: bool = False

    @abstractmethod
    def desired2sensor(self, part2sensor: np.ndarray | None) -> np.ndarray:
        """The desired tool pose given the filtered part pose (None if not tracked)."""

    def true_desired2sensor(self, truth: dict[str, np.ndarray]) -> np.ndarray | None:
        """The same target computed from true poses (simulation reports only)."""
        return None


@dataclass
class PartRelativeTarget(Target):
    """A pose taught relative to a tracked part (thesis eq. 6.2–6.4): desired =
    ``part2sensor · approach2part``; follows the part when it moves."""

    approach2part: np.ndarray
    part_model: str
    true_approach2part: np.ndarray | None = None
    needs_part: bool = True

    def desired2sensor(self, part2sensor: np.ndarray | None) -> np.ndarray:
        assert part2sensor is not None
        return part2sensor @ self.approach2part

    def true_desired2sensor(self, truth: dict[str, np.ndarray]) -> np.ndarray | None:
        if self.true_approach2part is None or self.part_model not in truth:
            return None
        return truth[self.part_model] @ self.true_approach2part


@dataclass
class FixedTarget(Target):
    """A fixed pose in the sensor frame (a probed hole, a servo target)."""

    pose2sensor: np.ndarray
    truth: Callable[[dict[str, np.ndarray]], np.ndarray | None] | None = None
    needs_part: bool = False

    def desired2sensor(self, part2sensor: np.ndarray | None) -> np.ndarray:
        return self.pose2sensor

    def true_desired2sensor(self, truth: dict[str, np.ndarray]) -> np.ndarray | None:
        return None if self.truth is None else self.truth(truth)


# --- settings and result ---------------------------------------------------------------


@dataclass(frozen=True)
class LoopSettings:
    """What the loop needs from the recipe."""

    tool_model: str
    part_model: str | None
    filter: FilterSpec
    wait: WaitSpec
    tolerance: Tolerance
    safety: Safety
    position_only: bool = False


@dataclass
class LoopResult:
    """How one target's correction ended."""

    status: str  # "converged" | "aborted" | "completed" (servo) | "rejected" (first_check)
    reason: str | None
    cycles: int
    time_to_tolerance_s: float | None
    time_to_goal_s: float | None
    initial_error_measured: PoseError | None
    initial_error_true: PoseError | None
    final_error_measured: PoseError | None
    final_error_true: PoseError | None
    times_s: list[float] = field(default_factory=list)
    errors_measured: list[np.ndarray] = field(default_factory=list)
    errors_true: list[np.ndarray] = field(default_factory=list)
    compute_s: list[float] = field(default_factory=list)
    final_truth: dict[str, np.ndarray] | None = None
    final_desired_true: np.ndarray | None = None
    accumulated: Correction = field(default_factory=Correction)
    started_s: float = 0.0
    """Job clock (s) when tracking started: the zero of ``times_s``."""
    final_desired2sensor: np.ndarray | None = None
    """The desired pose (mm) of the last estimate (it follows a tracked part)."""

    def error_array(self) -> np.ndarray:
        """The measured errors of every estimate, (N, 6) mm/deg (N may be 0)."""
        return np.asarray(self.errors_measured) if self.errors_measured else np.zeros((0, 6))


class _Abort(Exception):
    def __init__(self, reason: str) -> None:
        self.reason = reason


@functools.cache
def _t_quantile(confidence: float, dof: int) -> float:
    """One-sided Student-t quantile (scipy, cached: the loop asks for a few values)."""
    from scipy.stats import t

    return float(t.ppf(confidence, max(dof, 1)))


def _grown(window, kind: str, length: int):
    """A longer window holding the frames of ``window`` (oldest first)."""
    out = make_window(kind, length)
    for pose, t in zip(window.poses, window.times, strict=True):
        out.add(pose, float(t))
    return out


# --- the loop --------------------------------------------------------------------------


class CorrectionLoop:
    """Corrects the tool onto targets; one instance per job, :meth:`run` per target."""

    def __init__(
        self,
        tracker: Tracker,
        robot: Robot,
        controller: Controller,
        uframe2sensor: np.ndarray,
        settings: LoopSettings,
        clock: Clock,
        on_cycle: Callable[[CycleRecord], None] | None = None,
    ) -> None:
        self.tracker = tracker
        self.robot = robot
        self.controller = controller
        self.uframe2sensor = uframe2sensor
        self.settings = settings
        self.clock = clock
        self.on_cycle = on_cycle
        self.truth: GroundTruth | None = tracker if isinstance(tracker, GroundTruth) else None

    # -- public -------------------------------------------------------------------

    def run(
        self,
        target: Target,
        hole: str,
        round_: int,
        duration_s: float | None = None,
        first_check: Callable[[np.ndarray], str | None] | None = None,
    ) -> LoopResult:
        """Correct until on target or aborted. The robot must be at the FINE point;
        stationary tracking is started here and stopped by the caller. With
        ``duration_s`` the loop servos for that long instead of stopping on target
        (status 'completed'), for response studies like thesis §4.3.
        ``first_check(tool2sensor)`` sees the first filtered tool pose before anything
        is sent: a reason it returns ends the run with status 'rejected' (no
        correction sent); the job uses it to verify a learned start."""
        s = self.settings
        tol = s.tolerance
        self.controller.reset()
        self.robot.start_tracking()
        self._t0 = self.clock.now()
        self._round, self._hole = round_, hole
        self._cycle = 0
        self._held = False
        result = LoopResult("aborted", None, 0, None, None, None, None, None, None)
        result.started_s = self._t0
        window_n = s.filter.window
        tool_w = make_window(s.filter.kind, window_n)
        part_w = (
            make_window(s.filter.kind, s.filter.part_window or window_n)
            if target.needs_part
            else None
        )
        acc = np.zeros(6)
        last_update: float | None = None
        last_good = self._t0
        frames_since = 0
        # frames exposed before tracking started may be buffered from the gross move
        discard_before = self._t0
        skip = 0
        goal_cycles = 0
        fine = False
        try:
            while True:
                elapsed = self.clock.now() - self._t0
                if duration_s is not None:
                    if elapsed >= duration_s:
                        result.status = "completed"
                        break
                elif elapsed > s.safety.hole_timeout_s:
                    raise _Abort(
                        f"not on target after {s.safety.hole_timeout_s:g} s (hole_timeout_s)"
                    )
                try:
                    frame = self.tracker.read(timeout_s=s.safety.tracking_timeout_s)
                except TrackingLost as exc:
                    raise _Abort(f"tracking lost: {exc}") from None
                problem = self._frame_problem(frame, target.needs_part)
                if problem:
                    if self.clock.now() - last_good > s.safety.tracking_timeout_s:
                        raise _Abort(
                            f"tracking lost for more than {s.safety.tracking_timeout_s:g} s: {problem}"
                        )
                    if not self._held:
                        self._emit("hold", None, None, None, 0)
                        self._held = True
                    continue
                self._held = False
                last_good = self.clock.now()
                if frame.timestamp < discard_before:
                    continue
                if skip > 0:
                    skip -= 1
                    continue
                tool_w.add(frame.pose(s.tool_model), frame.timestamp)
                if part_w is not None:
                    self._add_part(part_w, frame.pose(s.part_model), frame.timestamp)
                frames_since += 1
                early = fine and s.filter.early_decision > 0
                if not tool_w.full and not (early and tool_w.count >= window_n):
                    continue
                if (
                    s.wait.strategy == "fixed"
                    and last_update is not None
                    and frames_since < s.wait.fixed_frames
                ):
                    continue

                # -- one estimate: the compute the engine owns (timed) --
                c0 = time.perf_counter()
                tool_est = tool_w.value()
                part_est = part_w.value() if part_w is not None else None
                desired = target.desired2sensor(part_est)
                err_vec = uframe_error(tool_est, desired, self.uframe2sensor).as_array()
                if s.position_only:
                    err_vec = err_vec * _ROTATION_ZERO
                if not np.all(np.isfinite(err_vec)):
                    raise _Abort("non-finite pose error (NaN in the filtered measurement)")
                margin = self._noise_margin(tool_w, part_w)
                goal = (
                    tol.goal_position_mm or tol.position_mm,
                    tol.goal_orientation_deg or tol.orientation_deg,
                )
                near = self._within(err_vec, 2 * tol.position_mm, 2 * tol.orientation_deg, 0.0)
                if near and s.filter.fine_window and tool_w.length < s.filter.fine_window:
                    # near the target one short window is not trusted: grow the window
                    # (keeping its frames) and decide on the longer average
                    fine = True
                    tool_w = _grown(tool_w, s.filter.kind, s.filter.fine_window)
                    if s.filter.early_decision <= 0 or tool_w.full:
                        continue
                if fine and s.filter.early_decision > 0 and not tool_w.full:
                    # sequential decision: clearly inside or clearly outside the band
                    se = self._margins(tool_w, part_w, s.filter.early_decision)
                    in_tol = self._within_se(err_vec, tol.position_mm, tol.orientation_deg, se)
                    outside = self._outside_se(err_vec, tol.position_mm, tol.orientation_deg, se)
                    if not in_tol and not outside:
                        continue  # undecided: one more frame
                    in_goal = self._within_se(err_vec, *goal, se)
                else:
                    in_tol = self._within(err_vec, tol.position_mm, tol.orientation_deg, margin)
                    in_goal = self._within(err_vec, *goal, margin)
                compute = time.perf_counter() - c0

                now = self.clock.now()
                t_rel = now - self._t0
                err = PoseError.from_array(err_vec)
                true_err = self._true_error(target)
                self._cycle += 1
                result.times_s.append(t_rel)
                result.errors_measured.append(err_vec)
                if true_err is not None:
                    result.errors_true.append(true_err.as_array())
                if result.initial_error_measured is None:
                    result.initial_error_measured, result.initial_error_true = err, true_err
                result.final_error_measured, result.final_error_true = err, true_err
                result.final_desired2sensor = desired
                if first_check is not None and self._cycle == 1:
                    rejected = first_check(tool_est)
                    if rejected:
                        result.status, result.reason = "rejected", rejected
                        self._emit("measure", err, true_err, None, tool_w.count)
                        break
                if in_tol and result.time_to_tolerance_s is None:
                    result.time_to_tolerance_s = t_rel
                if (
                    duration_s is None
                    and in_tol
                    and (in_goal or goal_cycles >= tol.max_goal_cycles)
                ):
                    result.time_to_goal_s = t_rel
                    result.status = "converged"
                    result.compute_s.append(compute)
                    self._emit("converged", err, true_err, None, tool_w.count)
                    break
                if in_tol:
                    goal_cycles += 1

                c1 = time.perf_counter()
                dt = 0.0 if last_update is None else now - last_update
                corr_vec = np.asarray(self.controller.update(err, dt), dtype=float)
                if s.position_only:
                    corr_vec = corr_vec * _ROTATION_ZERO
                self._check_envelope(corr_vec, acc)
                correction = Correction.from_array(corr_vec)
                result.compute_s.append(compute + time.perf_counter() - c1)

                self.robot.apply(correction)
                result.cycles += 1  # corrections sent
                acc += corr_vec
                last_update = now
                frames_since = 0
                self._emit("correct", err, true_err, correction, tool_w.count)

                # -- wait --
                if near and s.filter.fine_window and not fine:
                    fine = True
                    tool_w = make_window(s.filter.kind, s.filter.fine_window)
                if s.wait.strategy == "until_consumed":
                    self._wait_consumed(s.wait.consume_timeout_s)
                    discard_before = self.clock.now()
                    skip = s.wait.settle_frames
                    tool_w.clear()
        except _Abort as exc:
            result.status, result.reason = "aborted", exc.reason
            self._emit(
                "aborted",
                result.final_error_measured,
                result.final_error_true,
                None,
                0,
            )
        result.accumulated = Correction.from_array(acc)
        if self.truth is not None:
            result.final_truth = self.truth.true_poses()
            result.final_desired_true = target.true_desired2sensor(result.final_truth)
        return result

    # -- helpers ----------------------------------------------------------------------

    def _frame_problem(self, frame: Measurement, needs_part: bool) -> str | None:
        s = self.settings
        if frame.stale:
            return "stale frame"
        models = [s.tool_model] + ([s.part_model] if needs_part and s.part_model else [])
        for model in models:
            if not frame.visible(model):
                return f"model {model!r} not visible"
            pose = frame.pose(model)
            if not np.all(np.isfinite(pose)):
                return f"NaN in the pose of model {model!r}"
            R = pose[:3, :3]
            if abs(np.linalg.det(R) - 1.0) > 1e-3:
                return f"pose of model {model!r} is not a rigid transform"
        return None

    def _add_part(self, window, pose: np.ndarray, t: float) -> None:
        if (
            window.count
            and np.linalg.norm(pose[:3, 3] - window.value()[:3, 3])
            > self.settings.filter.part_jump_mm
        ):
            window.clear()
        window.add(pose, t)

    def _noise_margin(self, tool_w, part_w) -> float:
        k = self.settings.tolerance.noise_margin_sigma
        if k <= 0 or tool_w.count < 2:
            return 0.0
        var = np.square(tool_w.spread_mm()) / tool_w.count
        if part_w is not None and part_w.count >= 2:
            var = var + np.square(part_w.spread_mm()) / part_w.count
        return k * float(np.sqrt(np.max(var)))

    @staticmethod
    def _margins(tool_w, part_w, confidence: float) -> np.ndarray:
        """Per-axis margins (mm ×3, deg ×3) of a one-sided Student-t test on the window
        means: t(confidence, n − 1) · standard error, tool and part noise combined."""
        n = tool_w.count
        var = np.concatenate([np.square(tool_w.spread_mm()), np.square(tool_w.spread_deg())]) / n
        if part_w is not None and part_w.count >= 2:
            var = (
                var
                + np.concatenate([np.square(part_w.spread_mm()), np.square(part_w.spread_deg())])
                / part_w.count
            )
        return _t_quantile(confidence, n - 1) * np.sqrt(var)

    def _within_se(self, err: np.ndarray, tol_mm: float, tol_deg: float, m: np.ndarray) -> bool:
        a = np.abs(err) + m
        if self.settings.position_only:
            return bool(np.all(a[:3] <= tol_mm))
        return bool(np.all(a[:3] <= tol_mm) and np.all(a[3:] <= tol_deg))

    def _outside_se(self, err: np.ndarray, tol_mm: float, tol_deg: float, m: np.ndarray) -> bool:
        a = np.abs(err) - m
        if self.settings.position_only:
            return bool(np.any(a[:3] > tol_mm))
        return bool(np.any(a[:3] > tol_mm) or np.any(a[3:] > tol_deg))

    def _within(self, err: np.ndarray, tol_mm: float, tol_deg: float, margin_mm: float) -> bool:
        pos_ok = bool(np.all(np.abs(err[:3]) + margin_mm <= tol_mm))
        if self.settings.position_only:
            return pos_ok
        return pos_ok and bool(np.all(np.abs(err[3:]) <= tol_deg))

    def _check_envelope(self, corr: np.ndarray, acc: np.ndarray) -> None:
        sf = self.settings.safety
        if not np.all(np.isfinite(corr)):
            raise _Abort("controller returned a non-finite correction")
        step_mm = float(np.linalg.norm(corr[:3]))
        step_deg = float(np.max(np.abs(corr[3:])))
        if step_mm > sf.max_step_mm:
            raise _Abort(
                f"correction of {step_mm:.3f} mm exceeds max_step_mm {sf.max_step_mm:g} mm"
            )
        if step_deg > sf.max_step_deg:
            raise _Abort(f"correction of {step_deg:.3f}° exceeds max_step_deg {sf.max_step_deg:g}°")
        total = acc + corr
        total_mm = float(np.linalg.norm(total[:3]))
        total_deg = float(np.max(np.abs(total[3:])))
        if total_mm > sf.max_total_mm:
            raise _Abort(
                f"accumulated correction of {total_mm:.3f} mm would exceed max_total_mm {sf.max_total_mm:g} mm"
            )
        if total_deg > sf.max_total_deg:
            raise _Abort(
                f"accumulated correction of {total_deg:.3f}° would exceed max_total_deg {sf.max_total_deg:g}°"
            )

    def _wait_consumed(self, timeout_s: float) -> None:
        deadline = self.clock.now() + timeout_s
        while True:
            pending = self.robot.pending()
            if pending.position_mm < 1e-6 and pending.orientation_deg < 1e-6:
                return
            if self.clock.now() > deadline:
                raise _Abort(
                    f"offset not consumed within {timeout_s:g} s ({pending.position_mm:.3f} mm still pending)"
                )
            self.clock.sleep(self.robot.itp_s)

    def _true_error(self, target: Target) -> PoseError | None:
        if self.truth is None:
            return None
        truth = self.truth.true_poses()
        desired = target.true_desired2sensor(truth)
        if desired is None or self.settings.tool_model not in truth:
            return None
        e = uframe_error(truth[self.settings.tool_model], desired, self.uframe2sensor).as_array()
        if self.settings.position_only:
            e = e * _ROTATION_ZERO
        return PoseError.from_array(e)

    def _emit(
        self,
        state: str,
        err: PoseError | None,
        true_err: PoseError | None,
        correction: Correction | None,
        samples: int,
    ) -> None:
        if self.on_cycle is None:
            return
        now = self.clock.now()
        pending = self.robot.pending().position_mm if state == "correct" else None
        self.on_cycle(
            CycleRecord(
                round=self._round,
                hole=self._hole,
                cycle=self._cycle,
                t_s=now - self._t0,
                clock_s=now,
                state=state,
                error_measured=err,
                error_true=true_err,
                correction=correction,
                pending_mm=pending,
                samples=samples,
            )
        )
