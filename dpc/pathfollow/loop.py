"""The path-correction loop: the robot runs a nominal path (modal DPM), the tracker
measures tool and part throughout, and offsets are streamed while it moves.

Read top to bottom in :meth:`PathLoop.run`:

1. **at the start pose, at rest**: ``start_frames`` frames of tool and part give the
   error there; the first correction (the robot's kinematic error at the start, 1–3 mm)
   is planned as a ZV-shaped ramp and the path's schedule gets a dwell long enough for
   the arm to execute it (the robot waits at the start with modal DPM on);
2. **along the path**: every valid frame (the :class:`dpc.correction.FrameGate`) gives
   the error of the tool against the path's pose *at the schedule's time of the frame's
   exposure*, the part pose averaged over the last frames; the
   :class:`~dpc.pathfollow.predictor.PathPredictor` turns it into the offset to have
   sent, and the change is streamed one ITP at a time over the next frame period;
3. the deviation of the tool from the path (distance to the closest path point, in the
   part frame) is recorded per frame as measured and, in simulation, true and
   uncorrected (:class:`dpc.pathfollow.device.PathGroundTruth`);
4. after the schedule's end, ``settle_s`` more of frames; the offsets still queued are
   waited for; modal DPM ends.

A safety rule (accumulated or single offset beyond the envelope, a deviation beyond
``stop_deviation_mm``, tracking lost for longer than the timeout, a device error) stops
the path at once (:meth:`PathFollower.end_path` with ``force``: the robot holds on the
path, queued offsets are discarded) and the run ends ``aborted`` with the reason;
every frame up to the stop has been reported.
"""

from __future__ import annotations

import logging
import math
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from dpc.clock import Clock
from dpc.correction import FrameGate, GateTimeout
from dpc.devices import GroundTruth, Robot, Tracker
from dpc.errors import DpcError
from dpc.pathfollow.device import PathFollower, PathGroundTruth, PathResumes
from dpc.pathfollow.geometry import PosePath, SpeedProfile, TimedPath
from dpc.pathfollow.predictor import PathLag, PathPredictor
from dpc.records import Correction, PoseError
from dpc.report.results import CycleRecord
from dpc.response import RobotResponse, TrackerResponse
from dpc.response_model import shaped_increments
from dpc.spatial import invert, mean_pose, rotation_angle_deg, rotvec_from_matrix, uframe_error

_log = logging.getLogger(__name__)


@dataclass(frozen=True)
class PathSettings:
    """What the loop needs from the recipe (mm, deg, s)."""

    tool_model: str
    part_model: str
    speed_mm_s: float
    accel_mm_s2: float
    tracking_timeout_s: float = 1.0
    max_step_mm: float = 10.0
    max_step_deg: float = 2.0
    max_total_mm: float = 10.0
    max_total_deg: float = 2.0
    stop_deviation_mm: float = 5.0
    start_frames: int = 10
    still_mm: float = 0.04
    still_timeout_s: float = 5.0
    part_window: int = 30
    settle_s: float = 0.3
    window_s: float = 0.7
    correct: bool = True
    shaping: str = "zv"
    gain: float = 0.3
    extra_lag: bool = True
    off_path_lag: bool = True


@dataclass
class PathSample:
    """One frame along the path: schedule arc length ``s_mm``, the measured deviation
    (closest point: ``meas_s_mm`` where, ``meas_mm`` how far, ``meas_deg`` orientation),
    and the true and uncorrected ones (None without ground truth)."""

    clock_s: float
    s_mm: float
    meas_s_mm: float
    meas_mm: float
    meas_deg: float
    true_s_mm: float | None = None
    true_mm: float | None = None
    true_deg: float | None = None
    unc_s_mm: float | None = None
    unc_mm: float | None = None
    unc_deg: float | None = None


@dataclass
class PathOutcome:
    """How a path run ended: ``status`` 'completed' or 'aborted' (with ``reason``)."""

    status: str
    reason: str | None
    samples: list[PathSample] = field(default_factory=list)
    started_s: float | None = None
    duration_s: float | None = None
    initial_error: PoseError | None = None
    max_offset_mm: float = 0.0
    max_offset_deg: float = 0.0
    schedule_holds_s: float = 0.0
    """How long the robot held the path's schedule (s; :class:`PathResumes`)."""
    stale_plans: int = 0
    """How often the offsets planned waited for a frame: none for longer than the
    tracker's latency and three frame periods."""


class PathAbort(Exception):
    """A safety rule stopped the path (``reason`` says which)."""

    def __init__(self, reason: str) -> None:
        super().__init__(reason)
        self.reason = reason


def _deviation(
    path: PosePath, tool2part: np.ndarray, hint_s: float, turn_s: float | None = None
) -> tuple[float, float, float]:
    """(arc length, distance mm, orientation deg) of a tool pose against the path: the
    closest point and the angle to the path's orientation there, or at ``turn_s`` when
    given (a smoothed closest point, :data:`ORIENTATION_FRAMES`)."""
    s, d = path.project(tool2part[:3, 3], hint_s)
    R_path = path.poses(s if turn_s is None else turn_s)[:3, :3]
    return s, d, rotation_angle_deg(R_path.T @ tool2part[:3, :3])


ORIENTATION_FRAMES = 7
"""Where the tool turns along the path (``tangent``), the measured orientation is judged
at the closest point smoothed over this many frames: the path's orientation there
depends on the point, and the tracker's position noise along the path (≈ 0.03 mm a
frame) would move it by 1.4°/mm on an arc of radius 40 mm — 0.04° of orientation
'error' that is noise of the position. The smoothing is of the point's offset from
where the response model expects the arm (the schedule minus its lag along the path),
which is steady also on the speed ramps."""


def mode_safe_accel(accel_mm_s2: float, speed_mm_s: float, response: RobotResponse) -> float:
    """The peak acceleration (mm/s²) of the path's speed ramps, lowered so that each ramp
    leaves the arm's structural mode at rest.

    A raised-cosine speed ramp of duration T accelerates as a half sine, whose spectrum
    is ∝ cos(π f T) / (1 − (2 f T)²): its first zero is at f·T = 3/2. A ramp of at least
    1.5 mode periods (T = π v / (2 a), so a ≤ π v f / 3) ends without ringing, where the
    recipe's 500 mm/s² at 20 mm/s (T = 63 ms) leaves ≈ 2/3 of a step's ringing at 10 Hz:
    ≈ 0.14 mm at the path's end on the nominal cell. No mode (``mode_hz`` 0): unchanged.
    """
    if response.mode_hz <= 0.0:
        return accel_mm_s2
    damped_hz = response.mode_hz * math.sqrt(max(1.0 - response.mode_damping**2, 0.0))
    return min(accel_mm_s2, math.pi * speed_mm_s * damped_hz / 3.0)


class PathLoop:
    """Runs one path (see the module docstring). ``path2part`` is the path in the part
    frame; ``on_cycle`` receives a :class:`CycleRecord` per frame (``label`` as its hole)."""

    def __init__(
        self,
        tracker: Tracker,
        robot: Robot,
        clock: Clock,
        uframe2sensor: np.ndarray,
        response: tuple[RobotResponse, TrackerResponse],
        settings: PathSettings,
        on_cycle: Callable[[CycleRecord], None] | None = None,
        *,
        label: str = "path",
        round_: int = 1,
    ) -> None:
        if not isinstance(robot, PathFollower):
            raise TypeError("the robot does not follow paths (dpc.pathfollow.device.PathFollower)")
        self.tracker = tracker
        self.robot = robot
        self.follower: PathFollower = robot
        self.clock = clock
        self.uframe2sensor = uframe2sensor
        self.robot_response, self.tracker_response = response
        self.s = settings
        self.on_cycle = on_cycle
        self.label = label
        self.round = round_
        self._cycle = 0
        self._t0: float | None = None
        self._along: deque[float] = deque(maxlen=ORIENTATION_FRAMES)

    # -- the pieces --------------------------------------------------------------------

    def timed_path(self, path2uframe: PosePath, dwell_s: float) -> TimedPath:
        """The path in the user frame on the recipe's schedule after a dwell, its speed
        ramps no shorter than :func:`mode_safe_accel` allows."""
        accel = mode_safe_accel(self.s.accel_mm_s2, self.s.speed_mm_s, self.robot_response)
        profile = SpeedProfile(path2uframe.length, self.s.speed_mm_s, accel, dwell_s)
        return TimedPath(path2uframe, profile)

    def _record(
        self,
        state: str,
        err: PoseError | None,
        true_err: PoseError | None,
        corr: np.ndarray | None,
        samples: int,
    ) -> None:
        if self.on_cycle is None:
            return
        self._cycle += 1
        now = self.clock.now()
        t0 = self._t0 if self._t0 is not None else now
        pending = self.robot.pending().position_mm if state != "aborted" else None
        self.on_cycle(
            CycleRecord(
                self.round,
                self.label,
                self._cycle,
                now - t0,
                now,
                state,
                err,
                true_err,
                None if corr is None else Correction(*(float(v) for v in corr)),
                pending,
                samples,
            )
        )

    # -- the run ---------------------------------------------------------------------------

    def run(self, path2part: PosePath, part2sensor: np.ndarray) -> PathOutcome:
        """Run the path from the robot's current pose, which must be the path's first
        pose as commanded (the job moved there). ``part2sensor``: the part as measured
        before (places the path in the user frame)."""
        outcome = PathOutcome("completed", None)
        try:
            self._run(path2part, part2sensor, outcome)
        except PathAbort as exc:
            outcome.status, outcome.reason = "aborted", exc.reason
        except GateTimeout as exc:
            outcome.status, outcome.reason = "aborted", f"tracking lost: {exc.reason}"
        except DpcError as exc:
            outcome.status, outcome.reason = "aborted", str(exc)
        if outcome.status == "aborted":
            self._safe_stop()
            self._record("aborted", None, None, None, 0)
        return outcome

    def _safe_stop(self) -> None:
        try:
            self.follower.end_path(force=True)
        except DpcError as exc:  # the stop goes on: the robot's own stop holds it
            _log.warning("safe stop: the robot refused ending the path: %s", exc)

    def _run(self, path2part: PosePath, part2sensor: np.ndarray, out: PathOutcome) -> None:
        s, clock = self.s, self.clock
        tool, part = s.tool_model, s.part_model
        uframe2sensor = self.uframe2sensor
        sensor2uframe = invert(uframe2sensor)
        itp = float(self.robot.itp_s)
        limits = self.follower.path_limits()
        # the arm's predicted lag along the path (its schedule without the dwell: the
        # dwell only delays it). Computed now, before the tracker data the first
        # correction comes from is taken: on a real-time robot it takes ~0.1 s
        lag = PathLag(
            self.robot_response,
            itp,
            0.0,
            _path_rows(
                self.timed_path(path2part.transformed(sensor2uframe @ part2sensor), 0.0), itp
            ),
        )
        truth_dev = isinstance(self.tracker, GroundTruth)
        unc_truth = isinstance(self.robot, PathGroundTruth)

        # 1. at rest at the start: the error there, from tool and part together
        gate = FrameGate(
            self.tracker, clock, [tool, part], s.tracking_timeout_s, not_before_s=clock.now()
        )
        parts: deque[np.ndarray] = deque(maxlen=max(1, s.part_window))
        tools: deque[np.ndarray] = deque(maxlen=s.start_frames)
        stamps: deque[float] = deque(maxlen=s.start_frames)
        give_up = clock.now() + s.still_timeout_s
        while True:
            frame = gate.next()
            assert frame is not None
            tools.append(frame.pose(tool))
            stamps.append(frame.timestamp)
            parts.append(frame.pose(part))
            if len(tools) < s.start_frames:
                continue
            spread = float(np.max(np.std([T[:3, 3] for T in tools], axis=0)))
            if spread <= s.still_mm:
                break
            if clock.now() > give_up:
                raise PathAbort(
                    f"the tool is not still at the path's start after {s.still_timeout_s:g} s "
                    f"(spread {spread:.3f} mm over {s.start_frames} frames, at most "
                    f"{s.still_mm:g} mm): the arm still rings or the tracker is noisy"
                )
        part_now = mean_pose(list(parts))
        path2uframe = path2part.transformed(sensor2uframe @ part2sensor)
        start_tool = mean_pose(list(tools))
        e0 = uframe_error(start_tool, part_now @ path2part.poses(0.0), uframe2sensor)
        out.initial_error = e0
        pieces = np.zeros((0, 6))
        if s.correct:
            pieces = shaped_increments(
                self.robot_response,
                itp,
                s.shaping,
                e0.as_array(),
                0.95 * limits.max_mm_per_itp,
                0.95 * limits.max_deg_per_itp,
            )
        r = self.robot_response
        frame_period = 1.0 / float(getattr(self.tracker, "rate_hz", 29.0) or 29.0)
        # the first correction starts with the first frame after the path started (a
        # real-time robot takes round trips to start it: the start frames are old by
        # then, and offsets computed from old frames are refused)
        first_frame = frame_period + self.tracker_response.latency_s
        dwell = (
            first_frame + len(pieces) * itp + r.dead_time_s + 3.0 * r.servo_lag_s + 0.05
            if s.correct
            else 0.1
        )
        dwell = math.ceil(dwell / itp - 1e-9) * itp  # whole ITPs: the lag's grid is the robot's
        timed = self.timed_path(path2uframe, dwell)

        # 2. run it
        t0 = self.follower.start_path(timed)
        lag.t0_s = float(t0) + dwell
        self._t0 = t0
        out.started_s, out.duration_s = t0, timed.duration_s
        profile = timed.profile
        pred = PathPredictor(
            self.robot_response,
            self.tracker_response,
            itp,
            clock.now(),
            lag,
            frame_period_s=frame_period,
            window_s=s.window_s,
            max_mm_per_itp=limits.max_mm_per_itp,
            max_deg_per_itp=limits.max_deg_per_itp,
            extra_lag=s.extra_lag,
        )
        for t_e, tl in zip(stamps, tools, strict=True):
            pred.add(
                t_e, uframe_error(tl, part_now @ path2part.poses(0.0), uframe2sensor).as_array()
            )
        plan: deque[np.ndarray] = deque(pieces)
        newest: float | None = stamps[-1] if stamps else None  # the frame behind the offsets
        fresh = False  # a frame arrived since the path started
        # the oldest data offsets are still streamed from: its latency and three frames
        stale_s = self.tracker_response.latency_s + 3.0 * frame_period
        was_stale = False
        # the offsets planned against the model arm's deviation from the path (−D at the
        # time they take effect): known ahead, so planned whole, not through the gain
        ff_planned = np.zeros(6)
        next_itp = (math.floor(clock.now() / itp + 1e-9) + 1) * itp
        end_s = t0 + timed.duration_s + s.settle_s
        resumes = isinstance(self.follower, PathResumes)
        while clock.now() < end_s:
            # a robot that held its schedule (a streamed path whose stream stalled): the
            # schedule, the lag model and the end move with it
            if resumes:
                later = float(self.follower.path_start_s()) - t0  # type: ignore[attr-defined]
                if later > 1e-9 and math.isfinite(later):
                    t0, lag.t0_s, end_s = t0 + later, lag.t0_s + later, end_s + later
                    out.schedule_holds_s += later
            # the frames stopped coming (a stalled tracker or PC): no offsets from data
            # this old — the plan waits for the next frame, which plans the gap afresh
            stale = newest is not None and clock.now() - newest > stale_s
            if stale and plan and not was_stale:
                out.stale_plans += 1
            was_stale = stale
            streaming = bool(plan) and fresh and not stale
            if streaming and clock.now() >= next_itp - 1e-9:
                self._send(pred, plan.popleft(), newest)
                next_itp = (math.floor(clock.now() / itp + 1e-9) + 1) * itp
            frame = gate.next(until_s=min(next_itp if streaming else end_s, end_s))
            if frame is None:
                continue
            newest, fresh = frame.timestamp, True
            parts.append(frame.pose(part))
            part_now = mean_pose(list(parts)) if len(parts) > 1 else parts[0]
            t_sched = frame.timestamp - t0
            s_sched = float(profile.s(t_sched))
            # where the model expects the arm along the path (its lag is along it)
            expected = s_sched + float(lag.at(frame.timestamp)[:3] @ lag.direction(frame.timestamp))
            desired2sensor = part_now @ path2part.poses(s_sched)
            tool2sensor = frame.pose(tool)
            err = uframe_error(tool2sensor, desired2sensor, uframe2sensor)
            sample, true_err = self._sample(
                path2part, part_now, tool2sensor, s_sched, truth_dev, unc_truth, expected
            )
            out.samples.append(sample)
            if sample.meas_mm > s.stop_deviation_mm:
                raise PathAbort(
                    f"the tool is {sample.meas_mm:.2f} mm off the path at s = {sample.meas_s_mm:.1f} mm "
                    f"(stop_deviation_mm {s.stop_deviation_mm:g})"
                )
            pred.add(frame.timestamp, err.as_array())
            corr = None
            if s.correct and t_sched >= 0.0:
                planned = pred.sent + (np.sum(plan, axis=0) if plan else 0.0)
                ff = -pred.off_path(clock.now() + pred.lead_s) if s.off_path_lag else ff_planned
                # a fraction `gain` of the gap per frame: the offsets average the frames'
                # noise down (β changes slowly along a path; the start was corrected at rest)
                delta = s.gain * (pred.target(clock.now()) - (planned - ff_planned))
                delta = delta + (ff - ff_planned)
                ff_planned = ff
                self._check_envelope(delta, planned + delta)
                n = max(1, round(pred.frame_period_s / itp))
                plan = _superpose(plan, np.repeat(delta[None] / n, n, axis=0))
                corr = delta
            self._record("correct" if corr is not None else "measure", err, true_err, corr, 1)
            sent = pred.sent
            out.max_offset_mm = max(out.max_offset_mm, float(np.linalg.norm(sent[:3])))
            out.max_offset_deg = max(out.max_offset_deg, float(np.linalg.norm(sent[3:])))
        # 4. the rest of the plan is dropped (the path is over); wait for the queue
        deadline = clock.now() + 3.0
        while (
            self.robot.pending().position_mm > 1e-6 or self.robot.pending().orientation_deg > 1e-6
        ):
            if clock.now() > deadline:
                raise PathAbort("offsets still pending after the path")
            clock.sleep(itp)
        self.follower.end_path()

    def _send(self, pred: PathPredictor, piece: np.ndarray, measured_at_s: float | None) -> None:
        now = self.clock.now()
        self.robot.apply(Correction(*(float(v) for v in piece)), measured_at_s=measured_at_s)
        pred.command(now, piece)

    def _check_envelope(self, delta: np.ndarray, total: np.ndarray) -> None:
        s = self.s
        step_mm, step_deg = float(np.linalg.norm(delta[:3])), float(np.linalg.norm(delta[3:]))
        tot_mm, tot_deg = float(np.linalg.norm(total[:3])), float(np.linalg.norm(total[3:]))
        if step_mm > s.max_step_mm or step_deg > s.max_step_deg:
            raise PathAbort(
                f"correction step {step_mm:.3f} mm / {step_deg:.3f}° beyond the safety envelope "
                f"(max_step {s.max_step_mm:g} mm / {s.max_step_deg:g}°)"
            )
        if tot_mm > s.max_total_mm or tot_deg > s.max_total_deg:
            raise PathAbort(
                f"accumulated correction {tot_mm:.3f} mm / {tot_deg:.3f}° beyond the safety "
                f"envelope (max_total {s.max_total_mm:g} mm / {s.max_total_deg:g}°)"
            )

    def _sample(
        self,
        path2part: PosePath,
        part2sensor: np.ndarray,
        tool2sensor: np.ndarray,
        s_sched: float,
        truth_dev: bool,
        unc_truth: bool,
        expected_s: float | None = None,
    ) -> tuple[PathSample, PoseError | None]:
        """The deviation of a frame (and the truth now): the sample and the true error
        of the tool against the path's pose at the schedule's arc length; the measured
        orientation at the smoothed closest point (:data:`ORIENTATION_FRAMES`) where the
        tool turns along the path and ``expected_s`` (mm) is given."""
        tool2part = invert(part2sensor) @ tool2sensor
        s_m, d_m, o_m = _deviation(path2part, tool2part, s_sched)
        if expected_s is not None and path2part.orientation.mode == "tangent":
            self._along.append(s_m - expected_s)
            turn_s = expected_s + float(np.mean(self._along))
            o_m = _deviation(path2part, tool2part, s_sched, turn_s)[2]
        sample = PathSample(self.clock.now(), s_sched, s_m, d_m, o_m)
        if not truth_dev:
            return sample, None
        truth = self.tracker.true_poses()  # type: ignore[attr-defined]
        tool, part = self.s.tool_model, self.s.part_model
        if tool not in truth or part not in truth:
            return sample, None
        true_err = uframe_error(
            truth[tool], truth[part] @ path2part.poses(s_sched), self.uframe2sensor
        )
        sensor2part = invert(truth[part])
        t2p = sensor2part @ truth[tool]
        sample.true_s_mm, sample.true_mm, sample.true_deg = _deviation(path2part, t2p, s_m)
        if unc_truth:
            try:
                unc2tool = self.robot.uncorrected2tool()  # type: ignore[attr-defined]
            except DpcError:  # the path already stopped (e.g. by the controller): no truth
                return sample, true_err
            sample.unc_s_mm, sample.unc_mm, sample.unc_deg = _deviation(
                path2part, sensor2part @ truth[tool] @ unc2tool, s_m
            )
        return sample, true_err


def _path_rows(timed: TimedPath, itp_s: float) -> np.ndarray:
    """The path's cumulative six-axis command per ITP from its start (mm, deg summed
    rotation increments), as the robot's interpolator outputs it."""
    n = max(1, math.ceil(timed.duration_s / itp_s)) + 1
    poses = timed.poses(np.arange(n) * itp_s)
    R = poses[:, :3, :3]
    inc = np.zeros((n, 3))
    if n > 1 and timed.path.orientation.mode != "held":
        rel = R[1:] @ np.transpose(R[:-1], (0, 2, 1))
        inc[1:] = np.degrees([rotvec_from_matrix(r) for r in rel])
    return np.hstack([poses[:, :3, 3] - poses[0, :3, 3], np.cumsum(inc, axis=0)])


def _superpose(plan: deque[np.ndarray], more: np.ndarray) -> deque[np.ndarray]:
    """The per-ITP plan with ``more`` added piece by piece from its head."""
    rows = list(plan)
    for i, piece in enumerate(more):
        if i < len(rows):
            rows[i] = rows[i] + piece
        else:
            rows.append(piece.copy())
    return deque(rows)
