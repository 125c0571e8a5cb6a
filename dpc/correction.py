"""The correction loop for one target, as a small state machine:

    frame gate  → estimator → decide → actuator
    (valid frame)  (error)    (in tolerance, settled? insert)
                                      (else: controller → safety envelope → apply → wait)

read top to bottom in :meth:`CorrectionLoop.run`:

- the **frame gate** (:class:`FrameGate`, shared with ``Job.measure``) hands on only
  valid frames: a stale frame, an invisible tool or part, non-finite or non-rigid
  poses are held, and tracking lost for longer than the safety timeout aborts the
  target with a reason;
- the **estimator** (:mod:`dpc.estimator`: ``window``, the thesis's loop, or ``kalman``,
  which knows the offsets it commanded and the cell's response) turns frames into the
  current error and the error the arm will settle at;
- the **decision**: in tolerance (with the estimator's confidence) and trimmed to the
  goal → converged;
- the **actuator** (:class:`Actuator`): the controller sees the estimate, the safety
  envelope checks the correction, which is applied (whole, or with ``kalman`` streamed
  one ITP at a time through an input shaper) and waited for (``wait.strategy`` with
  the window estimator; not at all with ``kalman``: its frames stay useful).

Tracking (DPM stationary tracking) is started and stopped in one place, the
:func:`tracking` context manager the job wraps around a run. Every estimate is
reported as a :class:`dpc.report.CycleRecord` (measured and, in simulation, true
error), and the job's ``dpc_on_cycle`` hook sees it. Nothing of a run is kept on the
loop object: its state lives in the run's estimator, actuator and :class:`_Run`.
"""

from __future__ import annotations

import math
import time
from abc import ABC, abstractmethod
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field

import numpy as np

from dpc.clock import Clock
from dpc.devices import Controller, GroundTruth, Robot, Tracker
from dpc.errors import AbortError, TrackingLost
from dpc.estimator import (
    AUTO_CANCEL_AFTER_S,
    ROTATION_ZERO,
    Estimate,
    KalmanEstimator,
    WindowEstimator,
)
from dpc.recipe.schema import EstimatorSpec, FilterSpec, Safety, Tolerance, WaitSpec
from dpc.records import Correction, Measurement, PoseError
from dpc.report.results import CycleRecord
from dpc.response import ROBOT_PRESETS, TRACKER_PRESETS, RobotResponse, TrackerResponse
from dpc.response_model import cancelling_increments, shaped_increments
from dpc.spatial import uframe_error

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
    """What the loop needs from the recipe (and the cell's response model)."""

    tool_model: str
    part_model: str | None
    filter: FilterSpec
    wait: WaitSpec
    tolerance: Tolerance
    safety: Safety
    position_only: bool = False
    estimator: EstimatorSpec = field(default_factory=EstimatorSpec)
    robot_response: RobotResponse = ROBOT_PRESETS["nominal"]
    tracker_response: TrackerResponse = TRACKER_PRESETS["nominal"]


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
    """CPU time (s, this thread) of the engine's work per cycle: estimator, decision,
    controller, envelope — not the devices' (a loaded machine does not inflate it)."""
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


# --- tracking: started and stopped in one place ---------------------------------------------


class TrackingSession:
    """Stationary tracking in progress (see :func:`tracking`)."""

    def __init__(self) -> None:
        self.keep_offsets = True

    def discard(self) -> None:
        """End tracking with ``force``: offsets still pending are dropped (after an
        abort, a rejected start, a servo run)."""
        self.keep_offsets = False


@contextmanager
def tracking(robot: Robot, clock: Clock, consume_timeout_s: float) -> Iterator[TrackingSession]:
    """DPM stationary tracking around a block: ``start_tracking()`` on entry; on exit
    the sync signal, after waiting (bounded by ``consume_timeout_s``; AbortError when
    exceeded) for the offsets still pending — or at once, discarding them, when the
    block raised or called :meth:`TrackingSession.discard`."""
    robot.start_tracking()
    session = TrackingSession()
    try:
        yield session
    except BaseException:
        robot.stop_tracking(force=True)
        raise
    if not session.keep_offsets:
        robot.stop_tracking(force=True)
        return
    deadline = clock.now() + consume_timeout_s
    while not _consumed(robot.pending()):
        if clock.now() > deadline:
            robot.stop_tracking(force=True)
            raise AbortError("offsets still pending at the end of tracking")
        clock.sleep(robot.itp_s)
    robot.stop_tracking()


def _consumed(pending: Correction) -> bool:
    return pending.position_mm < 1e-6 and pending.orientation_deg < 1e-6


# --- the frame gate ---------------------------------------------------------------------------


class GateTimeout(Exception):
    """No valid frame for longer than the tracking timeout (``reason`` says why)."""

    def __init__(self, reason: str) -> None:
        super().__init__(reason)
        self.reason = reason


def frame_problem(frame: Measurement, models: list[str]) -> str | None:
    """Why a frame cannot be used for ``models`` (None: it can): stale, a model not
    visible, NaN in a pose, or a pose that is not a rigid transform."""
    if frame.stale:
        return "stale frame"
    for model in models:
        if not frame.visible(model):
            return f"model {model!r} not visible"
        pose = frame.pose(model)
        if not np.all(np.isfinite(pose)):
            return f"NaN in the pose of model {model!r}"
        if abs(np.linalg.det(pose[:3, :3]) - 1.0) > 1e-3:
            return f"pose of model {model!r} is not a rigid transform"
    return None


class FrameGate:
    """Valid frames from a tracker: holds bad ones, times out after ``timeout_s``
    without a valid frame (:class:`GateTimeout`). ``on_hold`` is called once per run
    of bad frames with the problem."""

    def __init__(
        self,
        tracker: Tracker,
        clock: Clock,
        models: list[str],
        timeout_s: float,
        on_hold: Callable[[str], None] | None = None,
        not_before_s: float | None = None,
    ) -> None:
        self.tracker = tracker
        self.clock = clock
        self.models = models
        self.timeout_s = timeout_s
        self.on_hold = on_hold
        self.not_before_s = not_before_s
        self.last_good = clock.now()
        self.held = False

    def next(self, until_s: float | None = None) -> Measurement | None:
        """The next valid frame; None if ``until_s`` (clock time) came first."""
        while True:
            now = self.clock.now()
            wait = self.timeout_s
            if until_s is not None:
                if now >= until_s:
                    return None
                wait = min(wait, until_s - now)
            try:
                frame = self.tracker.read(timeout_s=wait)
            except TrackingLost as exc:
                if (
                    until_s is not None
                    and self.clock.now() >= until_s - 1e-9
                    and (self.clock.now() - self.last_good <= self.timeout_s)
                ):
                    return None  # nothing yet, and something else is due
                raise GateTimeout(f"tracking lost: {exc}") from None
            if self.not_before_s is not None and frame.timestamp < self.not_before_s:
                continue  # exposed before the caller's reference time (e.g. during a move)
            problem = frame_problem(frame, self.models)
            if problem is None:
                self.held = False
                self.last_good = self.clock.now()
                return frame
            if self.clock.now() - self.last_good > self.timeout_s:
                raise GateTimeout(f"tracking lost for more than {self.timeout_s:g} s: {problem}")
            if not self.held and self.on_hold is not None:
                self.on_hold(problem)
            self.held = True


# --- the actuator ---------------------------------------------------------------------------


class Actuator:
    """Controller → safety envelope → apply → wait, for one run."""

    def __init__(
        self,
        robot: Robot,
        controller: Controller,
        clock: Clock,
        settings: LoopSettings,
        estimator: WindowEstimator | KalmanEstimator,
    ) -> None:
        self.robot = robot
        self.controller = controller
        self.clock = clock
        self.s = settings
        self.estimator = estimator
        self.streamed = isinstance(estimator, KalmanEstimator)
        self.acc = np.zeros(6)
        self.last_update: float | None = None
        self.queue: list[np.ndarray] = []
        self.next_due: float | None = None
        self.take_up = np.zeros(6)  # the play sent ahead of the next piece (mm)
        self.measured_at_s: float | None = None
        """When the newest frame the loop used was taken (job clock, s): told to the robot
        with every offset (its freshness gate)."""

    @property
    def busy(self) -> bool:
        """Still streaming the pieces of the last correction."""
        return bool(self.queue)

    def correction(self, est: Estimate, now: float) -> np.ndarray:
        """The controller's correction for the estimate, checked against the envelope."""
        s = self.s
        dt = 0.0 if self.last_update is None else now - self.last_update
        corr = np.asarray(
            self.controller.update(PoseError.from_array(self._aim(est)), dt), dtype=float
        )
        if s.position_only:
            corr = corr * ROTATION_ZERO
        self._check_envelope(corr)
        self.last_update = now
        return corr

    def _aim(self, est: Estimate) -> np.ndarray:
        """The error the controller is given: the settled error, stepped short per axis
        by ``estimator.ringing_standoff`` × the amplitude of the ringing the arm still has
        (the gross move's tail and what the offsets sent leave; at most half the error,
        only where the ringing exceeds the goal). The tool lands on the near side of the
        target by what it still swings, so the swing does not carry it past zero; the rest
        is trimmed once the ringing has decayed or was cancelled."""
        s = est.settled
        k = self.s.estimator.ringing_standoff
        if est.ringing is None or k <= 0:
            return s
        assert isinstance(self.estimator, KalmanEstimator)
        goal = self.estimator.goal.tolist()
        out = []  # per axis on Python floats (six numbers: cheaper than numpy calls)
        for v, r, g in zip(s.tolist(), est.ringing.tolist(), goal, strict=True):
            ring = k * r
            short = min(0.5 * abs(v), ring) if ring > g else 0.0
            out.append(v - (1.0 if v > 0 else -1.0 if v < 0 else 0.0) * short)
        return np.array(out)

    def send(self, corr: np.ndarray, take_up: bool = True) -> np.ndarray:
        """Apply a correction: whole (window estimator), or shaped and streamed one ITP
        at a time (kalman: the first piece now, the others by :meth:`service`); with
        ``take_up`` (and ``estimator.take_up_play`` not none) a reversal's lost motion is
        sent ahead of it (:meth:`KalmanEstimator.play_take_up`). Returns what the robot
        is sent in all (mm, deg): ``corr`` and the play taken up (logged as sent)."""
        self.acc = self.acc + corr
        now = self.clock.now()
        if not self.streamed:
            self.robot.apply(Correction.from_array(corr), self.measured_at_s)
            self.estimator.commanded(now, corr)
            return corr
        es = self.s.estimator
        est = self.estimator
        assert isinstance(est, KalmanEstimator)
        shaping = es.shaping
        if shaping == "auto":
            shaping = "cancel" if est.ringing_decay_s(now) > AUTO_CANCEL_AFTER_S else "zv"
        if shaping == "cancel":
            ring = est.ringing(now)
            sig = est.ringing_sigma()
            # cancel only the ringing seen clearly: shrink a phasor near its noise
            amp = np.maximum(np.abs(ring), 1e-12)
            ring = ring * np.clip(1.0 - (2.0 * sig / amp) ** 2, 0.0, 1.0)
            pieces = self._cancelling(corr, ring, now)
        else:
            pieces = shaped_increments(
                self.s.robot_response,
                self.robot.itp_s,
                shaping,
                corr,
                es.max_mm_per_itp,
                es.max_deg_per_itp,
            )
        self.queue = list(pieces)
        # the lost motion of a reversal is sent ahead of its first piece (not of a
        # cancelling move, whose pieces go back and forth)
        self.take_up = (
            est.play_take_up(corr)
            if take_up and es.take_up_play != "none" and shaping != "cancel"
            else np.zeros(6)
        )
        sent = corr + self.take_up
        self.next_due = now
        self.service()
        return sent

    def _cancelling(self, corr: np.ndarray, ring: np.ndarray, now: float) -> np.ndarray:
        """The pieces of a cancelling move (:func:`cancelling_increments`). The ramps that
        cancel a ringing move an axis back and forth while they run; where the predicted
        error would then swing past zero by more than a quarter of the tolerance, that
        axis cancels half as much (then a quarter, then nothing: a vibration-free move
        that leaves the ringing to decay), so the cancelling does not carry the tool
        across the target the tail alone would not have crossed."""
        es = self.s.estimator
        est = self.estimator
        assert isinstance(est, KalmanEstimator)
        itp = self.robot.itp_s
        limit = 0.25 * est.tol
        f = np.ones(6)
        best: tuple[float, np.ndarray] | None = None
        for _ in range(4):
            pieces = cancelling_increments(
                self.s.robot_response,
                itp,
                now,
                corr,
                -ring * f * est.mask,  # the error rings opposite to the arm
                es.max_mm_per_itp,
                es.max_deg_per_itp,
            )
            excess = est.predicted_crossing(pieces, now, itp) - limit
            worst = float(excess.max())
            if best is None or worst < best[0]:
                best = (worst, pieces)
            over = excess > 0
            if not over.any() or not (f[over] > 0).any():
                break
            f = np.where(over, np.where(f > 0.3, 0.5 * f, 0.0), f)
        assert best is not None
        return best[1]

    def service(self) -> None:
        """Send the piece that is due: one per ITP at most — late (a real-time read that
        overran), the stream stretches instead of flooding the controller's offset queue."""
        if self.queue and self.next_due is not None and self.clock.now() >= self.next_due - 1e-9:
            piece = self.queue.pop(0)
            up, self.take_up = self.take_up, np.zeros(6)
            self.robot.apply(Correction.from_array(piece + up), self.measured_at_s)
            now = self.clock.now()
            if up.any():
                assert isinstance(self.estimator, KalmanEstimator)
                self.estimator.commanded(now, piece, taken_up=up[:3] != 0)
            else:
                self.estimator.commanded(now, piece)
            self.next_due = max(self.next_due + self.robot.itp_s, now + 0.5 * self.robot.itp_s)
        if not self.queue:
            self.next_due = None

    def wait(self) -> None:
        """After a correction (window estimator): wait as ``wait.strategy`` says."""
        if self.streamed or self.s.wait.strategy != "until_consumed":
            return
        timeout_s = self.s.wait.consume_timeout_s
        deadline = self.clock.now() + timeout_s
        while True:
            pending = self.robot.pending()
            if _consumed(pending):
                break
            if self.clock.now() > deadline:
                raise _Abort(
                    f"offset not consumed within {timeout_s:g} s ({pending.position_mm:.3f} mm still pending)"
                )
            self.clock.sleep(self.robot.itp_s)
        self.estimator.restart(self.clock.now())

    def _check_envelope(self, corr: np.ndarray) -> None:
        sf = self.s.safety
        c = corr.tolist()  # six numbers: Python floats are cheaper than numpy calls
        if not all(math.isfinite(v) for v in c):
            raise _Abort("controller returned a non-finite correction")
        step_mm = math.sqrt(c[0] * c[0] + c[1] * c[1] + c[2] * c[2])
        step_deg = max(abs(c[3]), abs(c[4]), abs(c[5]))
        if step_mm > sf.max_step_mm:
            raise _Abort(
                f"correction of {step_mm:.3f} mm exceeds max_step_mm {sf.max_step_mm:g} mm"
            )
        if step_deg > sf.max_step_deg:
            raise _Abort(f"correction of {step_deg:.3f}° exceeds max_step_deg {sf.max_step_deg:g}°")
        t = [a + v for a, v in zip(self.acc.tolist(), c, strict=True)]
        total_mm = math.sqrt(t[0] * t[0] + t[1] * t[1] + t[2] * t[2])
        total_deg = max(abs(t[3]), abs(t[4]), abs(t[5]))
        if total_mm > sf.max_total_mm:
            raise _Abort(
                f"accumulated correction of {total_mm:.3f} mm would exceed max_total_mm {sf.max_total_mm:g} mm"
            )
        if total_deg > sf.max_total_deg:
            raise _Abort(
                f"accumulated correction of {total_deg:.3f}° would exceed max_total_deg {sf.max_total_deg:g}°"
            )


# --- the loop ---------------------------------------------------------------------------


@dataclass
class _Run:
    """The state of one run of the loop (one target)."""

    round: int
    hole: str
    t0: float
    cycle: int = 0
    goal_cycles: int = 0
    trims: int = 0
    """Final trims (``estimator.final_trim``) sent so far."""


class CorrectionLoop:
    """Corrects the tool onto targets; one instance per job, :meth:`run` per target.
    The robot must be tracking (:func:`tracking`) during :meth:`run`."""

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

    def _estimator(self, target: Target, t0: float) -> WindowEstimator | KalmanEstimator:
        s = self.settings
        if s.estimator.kind == "kalman":
            return KalmanEstimator(
                s.estimator,
                s.filter,
                s.tolerance,
                s.robot_response,
                s.tracker_response,
                self.uframe2sensor,
                target,
                s.tool_model,
                s.part_model,
                self.robot.itp_s,
                t0,
                s.position_only,
            )
        return WindowEstimator(
            s.filter,
            s.wait,
            s.tolerance,
            self.uframe2sensor,
            target,
            s.tool_model,
            s.part_model,
            t0,
            s.position_only,
        )

    def run(
        self,
        target: Target,
        hole: str,
        round_: int,
        duration_s: float | None = None,
        first_check: Callable[[np.ndarray], str | None] | None = None,
    ) -> LoopResult:
        """Correct until on target or aborted; the robot is at the FINE point and
        tracking. With ``duration_s`` the loop servos for that long instead of
        stopping on target (status 'completed'), for response studies like thesis
        §4.3. ``first_check(tool2sensor)`` sees the first filtered tool pose before
        anything is sent: a reason it returns ends the run with status 'rejected' (no
        correction sent); the job uses it to verify a learned start."""
        s = self.settings
        self.controller.reset()
        run = _Run(round_, hole, self.clock.now())
        result = LoopResult("aborted", None, 0, None, None, None, None, None, None)
        result.started_s = run.t0
        models = [s.tool_model] + ([s.part_model] if target.needs_part and s.part_model else [])
        gate = FrameGate(
            self.tracker,
            self.clock,
            models,
            s.safety.tracking_timeout_s,
            on_hold=lambda _problem: self._emit(run, "hold", None, None, None, 0),
        )
        estimator = self._estimator(target, run.t0)
        act = Actuator(self.robot, self.controller, self.clock, s, estimator)
        try:
            while True:
                # -- time limits --
                elapsed = self.clock.now() - run.t0
                if duration_s is not None and elapsed >= duration_s:
                    result.status = "completed"
                    break
                if duration_s is None and elapsed > s.safety.hole_timeout_s:
                    raise _Abort(
                        f"not on target after {s.safety.hole_timeout_s:g} s (hole_timeout_s)"
                    )
                # -- frame gate (and the pieces of a streamed correction as they fall due) --
                try:
                    frame = gate.next(until_s=act.next_due)
                except GateTimeout as exc:
                    raise _Abort(exc.reason) from None
                if frame is not None:
                    act.measured_at_s = frame.timestamp
                act.service()
                if frame is None:
                    continue
                # -- estimator: the compute the engine owns (timed) --
                c0 = time.thread_time()
                est = estimator.add(frame, self.clock.now())
                compute = time.thread_time() - c0
                if est is None:
                    continue
                if not np.all(np.isfinite(est.error)):
                    raise _Abort("non-finite pose error (NaN in the filtered measurement)")
                now = self.clock.now()
                t_rel = now - run.t0
                err = PoseError.from_array(est.error)
                true_err = self._true_error(target)
                run.cycle += 1
                result.times_s.append(t_rel)
                result.errors_measured.append(est.error)
                if true_err is not None:
                    result.errors_true.append(true_err.as_array())
                if result.initial_error_measured is None:
                    result.initial_error_measured, result.initial_error_true = err, true_err
                result.final_error_measured, result.final_error_true = err, true_err
                result.final_desired2sensor = est.desired2sensor
                if first_check is not None and run.cycle == 1:
                    rejected = first_check(est.tool2sensor)
                    if rejected:
                        result.status, result.reason = "rejected", rejected
                        self._emit(run, "measure", err, true_err, None, est.samples)
                        break
                # -- decide --
                inside = self._point_in_tol(est.error) if act.streamed else est.in_tol
                if result.time_to_tolerance_s is None and inside:
                    result.time_to_tolerance_s = t_rel
                decided = (
                    duration_s is None
                    and est.in_tol
                    and (est.in_goal or run.goal_cycles >= s.tolerance.max_goal_cycles)
                )
                trim = self._final_trim(est, run, act) if decided else None
                if trim == "wait":
                    decided = False
                elif trim == "send":
                    run.trims += 1
                    c1 = time.thread_time()
                    corr = act.correction(est, now)
                    # an axis whose trim would reverse into the lost motion is left as it is
                    assert isinstance(estimator, KalmanEstimator)
                    lost = estimator.lost_to_play(corr)
                    if s.estimator.take_up_play != "none":
                        lost &= estimator.play_take_up(corr) == 0.0
                    corr = np.where(lost, 0.0, corr)
                    result.compute_s.append(compute + time.thread_time() - c1)
                    if np.any(corr):
                        sent = act.send(corr)
                        result.cycles += 1
                        self._emit(
                            run, "correct", err, true_err, Correction.from_array(sent), est.samples
                        )
                        continue
                if decided:
                    result.time_to_goal_s = t_rel
                    result.status = "converged"
                    result.compute_s.append(compute)
                    self._emit(run, "converged", err, true_err, None, est.samples)
                    break
                if act.busy or (act.streamed and not est.worth_correcting):
                    result.compute_s.append(compute)
                    self._emit(run, "measure", err, true_err, None, est.samples)
                    continue
                # -- act: controller, envelope, apply, wait --
                c1 = time.thread_time()
                corr = act.correction(est, now)
                result.compute_s.append(compute + time.thread_time() - c1)
                if est.in_tol:
                    run.goal_cycles += 1
                sent = act.send(corr, take_up=s.estimator.take_up_play == "all")
                result.cycles += 1  # corrections sent
                self._emit(run, "correct", err, true_err, Correction.from_array(sent), est.samples)
                act.wait()
        except _Abort as exc:
            result.status, result.reason = "aborted", exc.reason
            self._emit(
                run, "aborted", result.final_error_measured, result.final_error_true, None, 0
            )
        result.accumulated = Correction.from_array(act.acc)
        if self.truth is not None:
            result.final_truth = self.truth.true_poses()
            result.final_desired_true = target.true_desired2sensor(result.final_truth)
        return result

    # -- helpers ----------------------------------------------------------------------

    def _final_trim(self, est: Estimate, run: _Run, act: Actuator) -> str | None:
        """At an insertion decision (kalman): ``"send"`` the final trim when a settled
        error above ``final_trim`` × the goal is left on some axis and none was sent yet,
        ``"wait"`` while a sent trim is still in transit above that, else None (decide).
        The trim uses no new frames: it moves the tool onto the estimate's zero, so what
        is left is the estimate's error, not that plus up to the goal."""
        frac = self.settings.estimator.final_trim
        if not act.streamed or not frac or est.in_transit is None:
            return None
        assert isinstance(act.estimator, KalmanEstimator)
        limit = frac * act.estimator.goal * act.estimator.mask
        if act.busy or (run.trims and bool((est.in_transit * act.estimator.mask > limit).any())):
            return "wait"
        most = self.settings.estimator.final_trims
        if run.trims < most and bool((np.abs(est.settled) > limit).any()):
            return "send"
        return None

    def _point_in_tol(self, err: np.ndarray) -> bool:
        """The filtered estimate inside the tolerance (the thesis's response time)."""
        tol = self.settings.tolerance
        if not np.all(np.abs(err[:3]) <= tol.position_mm):
            return False
        return self.settings.position_only or bool(np.all(np.abs(err[3:]) <= tol.orientation_deg))

    def _true_error(self, target: Target) -> PoseError | None:
        if self.truth is None:
            return None
        truth = self.truth.true_poses()
        desired = target.true_desired2sensor(truth)
        if desired is None or self.settings.tool_model not in truth:
            return None
        e = uframe_error(truth[self.settings.tool_model], desired, self.uframe2sensor).as_array()
        if self.settings.position_only:
            e = e * ROTATION_ZERO
        return PoseError.from_array(e)

    def _emit(
        self,
        run: _Run,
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
                round=run.round,
                hole=run.hole,
                cycle=run.cycle,
                t_s=now - run.t0,
                clock_s=now,
                state=state,
                error_measured=err,
                error_true=true_err,
                correction=correction,
                pending_mm=pending,
                samples=samples,
            )
        )
