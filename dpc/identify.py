"""Response identification (``dpc identify``): how the cell's arm answers a DPM offset.

Device-agnostic: it uses only the :class:`~dpc.devices.Robot` and
:class:`~dpc.devices.Tracker` protocols. At a pose in the work area (the origin of the
recipe's first ``teach_uframe`` step, or where the robot stands) the robot enters
stationary tracking and, axis by axis (x, y, z in mm; w, p, r in degrees, the user
frame), the tool is stepped by small offsets while the tracker watches:

    pre-step −a (takes up the lost motion; rests) │ +a │ −a │ +a   (ends where it began)

The *commanded* side is recorded by polling ``robot.pose()`` (what the controller
reports; a change is dated at the middle of the poll interval that saw it), the
*arm* by the tracker's frames, dated by their **exposure** timestamps — so the
tracker's pipeline latency does not enter the fit at all; it is measured separately
as ``received − timestamp`` and reported under ``tracker``.

Model (per axis, the response of the arm's position to the commanded offset u):

    y(t) = Σᵢ Δuᵢ · s(t − tᵢ − d),     s = step response of
    H(s) = (2ζω s + ω²) / ((τ s + 1)(s² + 2ζω s + ω²))   (or 1/(τ s + 1) without a mode)

with dead time ``d``, servo lag ``τ`` and one structural mode (ω = 2π·f, ζ): the
model of :mod:`dpc.response`. The measured coordinates (tool position in the sensor
frame, or its rotation vector) need no user frame: for each axis the three sensor
coordinates are fitted as ``offset + drift·t + g_pre·r_pre(t) + g·r(t)`` with the
linear coefficients solved exactly for every trial of the nonlinear parameters
(variable projection) and (d, τ, f, ζ) by :func:`scipy.optimize.least_squares` from
several starting frequencies; a mode is kept only when it lowers the residual
clearly. The recorded steps are all reversals, so the lost motion is
``a · (1 − |g|)`` on the linear axes.

An identification is refused (:class:`IdentificationError`, exit 3, nothing written)
when the steps are not seen (too small a response, or no frames) or the fit is poor
(normalised residual above the limit); the message gives the residual.

Units: s, Hz, mm, degrees.
"""

from __future__ import annotations

import math
import tempfile
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from dpc.clock import Clock
from dpc.devices import Robot, Tracker, robot_identity
from dpc.errors import DeviceError, DpcError, TrackingLost
from dpc.job import Job
from dpc.manager import PluginManager
from dpc.recipe.schema import step_kind, step_params
from dpc.records import Correction
from dpc.response import ResponseFile, RobotResponse, TrackerResponse
from dpc.spatial import angle_axis, pose_from_xyzwpr

AXES = ("x", "y", "z", "w", "p", "r")


class IdentificationError(DpcError):
    """The response could not be identified (steps not seen, poor fit); nothing written."""

    exit_code = 3


@dataclass(frozen=True)
class StepPlan:
    """How the cell is excited (mm, deg, s)."""

    step_mm: float = 0.3
    step_deg: float = 0.05
    steps: int = 3
    """recorded steps per axis after the pre-step (odd: the axis ends where it began)"""
    rest_s: float = 1.5
    """rest after the pre-step (and before the first axis)"""
    hold_s: float = 1.2
    """time each recorded step is watched"""
    poll_s: float = 0.002
    """interval of ``robot.pose()`` polls while an offset is being consumed"""
    axes: tuple[str, ...] = AXES
    max_residual: float = 0.2
    """largest RMS fit residual, in units of the step, accepted"""
    min_response: float = 0.4
    """smallest fitted response, as a fraction of the commanded step, accepted"""
    frame_timeout_s: float = 1.0
    settle_s: float = 3.0
    """wait after entering tracking (the arm rings after the move there), not recorded"""
    static_frames: int = 200
    """frames of the still tool recorded before the steps, for the tracker's noise colour"""


@dataclass
class AxisRecord:
    """What one axis's steps produced: command changes and tracker frames."""

    axis: str
    amplitude: float
    changes: list[tuple[float, float, bool]] = field(default_factory=list)
    """(time s, change of the commanded offset, part of the pre-step?)"""
    times: list[float] = field(default_factory=list)
    """exposure times of the frames (s)"""
    values: list[np.ndarray] = field(default_factory=list)
    """tool position (mm, sensor frame) or rotation vector (deg, sensor frame) per frame"""
    _arrays: tuple[np.ndarray, np.ndarray] | None = field(default=None, repr=False)

    @property
    def rotational(self) -> bool:
        return self.axis in ("w", "p", "r")


# -- the model ----------------------------------------------------------------------------


def _poles_residues(
    servo_lag_s: float, mode_hz: float, damping: float
) -> tuple[np.ndarray, np.ndarray]:
    """Poles p_k of H and the coefficients c_k = N(p_k) / (p_k D'(p_k)) of its unit step
    response s(t) = 1 + Σ c_k e^{p_k t} (t > 0); D'(p_k) = τ Π_{j≠k} (p_k − p_j)."""
    tau = max(servo_lag_s, 1e-5)
    if mode_hz <= 0:
        return np.array([-1.0 / tau], dtype=complex), np.array([-1.0], dtype=complex)
    w = 2.0 * math.pi * mode_hz
    wd = w * math.sqrt(max(1.0 - damping * damping, 1e-12))
    poles = [complex(-1.0 / tau), complex(-damping * w, wd), complex(-damping * w, -wd)]
    coefs = []
    for k, p in enumerate(poles):
        dprime = tau
        for j, q in enumerate(poles):
            if j != k:
                dprime *= p - q
        coefs.append((2.0 * damping * w * p + w * w) / (p * dprime))
    return np.array(poles), np.array(coefs)


def _step_matrix(t: np.ndarray, poles: np.ndarray, coefs: np.ndarray) -> np.ndarray:
    """Unit step response at times ``t`` (any shape) after the step; 0 before."""
    out = np.zeros(t.shape)
    after = t > 0
    out[after] = 1.0 + (np.exp(t[after][:, None] * poles) @ coefs).real
    return out


def step_response(t: np.ndarray, servo_lag_s: float, mode_hz: float, damping: float) -> np.ndarray:
    """Unit step response of the lag (and mode) at times ``t`` after the step (0 before)."""
    return _step_matrix(np.asarray(t, dtype=float), *_poles_residues(servo_lag_s, mode_hz, damping))


def _basis(
    rec: AxisRecord, t: np.ndarray, d: float, poles: np.ndarray, coefs: np.ndarray
) -> np.ndarray:
    changes = rec.changes
    times = np.array([c[0] for c in changes]) + d
    du = np.array([c[1] for c in changes]) / rec.amplitude
    pre = np.array([c[2] for c in changes])
    S = _step_matrix(t[None, :] - times[:, None], poles, coefs)  # (changes, frames)
    t0 = t[0] if len(t) else 0.0
    return np.column_stack([np.ones_like(t), t - t0, (du * pre) @ S, (du * ~pre) @ S])


@dataclass
class AxisFit:
    """The fitted response of one axis (or of all, ``axis == "cell"``)."""

    axis: str
    response: RobotResponse
    residual: float
    """RMS residual in units of the step"""
    gains: dict[str, float]
    """|g| per axis: the fitted response as a fraction of the commanded step"""
    frames: int
    with_mode: bool
    residuals: dict[str, np.ndarray] = field(default_factory=dict, repr=False)


def _arrays(rec: AxisRecord) -> tuple[np.ndarray, np.ndarray]:
    if rec._arrays is None or len(rec._arrays[0]) != len(rec.times):
        rec._arrays = (np.asarray(rec.times, dtype=float), np.asarray(rec.values, dtype=float))
    return rec._arrays


def _residuals(
    records: list[AxisRecord], theta: tuple[float, float, float, float]
) -> tuple[np.ndarray, dict[str, float], dict[str, np.ndarray]]:
    out, gains, per_axis = [], {}, {}
    poles, coefs = _poles_residues(theta[1], theta[2], theta[3])
    for rec in records:
        t, Y = _arrays(rec)
        A = _basis(rec, t, theta[0], poles, coefs)
        try:  # normal equations: 4 well-scaled columns
            beta = np.linalg.solve(A.T @ A, A.T @ Y)
        except np.linalg.LinAlgError:
            beta, *_ = np.linalg.lstsq(A, Y, rcond=None)
        r = (Y - A @ beta) / rec.amplitude
        gains[rec.axis] = float(np.linalg.norm(beta[3])) / rec.amplitude
        per_axis[rec.axis] = r
        out.append(r.ravel())
    return np.concatenate(out), gains, per_axis


def fit_response(
    records: list[AxisRecord], axis: str = "cell", start: RobotResponse | None = None
) -> AxisFit:
    """Fit dead time, lag and (if it helps) one mode to the records (shared by all of
    them), from several starting points, or from ``start`` (e.g. the cell-wide fit).
    Lost motion from the gains of the linear axes."""
    from scipy.optimize import least_squares

    n_frames = sum(len(r.times) for r in records)

    def run(
        with_mode: bool, starts: list[tuple[float, ...]], keep: int = 4
    ) -> tuple[float, np.ndarray]:
        """Best of the starts: each screened with a few iterations, the ``keep`` best
        refined to convergence."""
        if with_mode:
            lo, hi = [0.0, 1e-4, 1.0, 0.002], [0.3, 0.5, 40.0, 0.9]

            def fun(x: np.ndarray) -> np.ndarray:
                return _residuals(records, (x[0], x[1], x[2], x[3]))[0]
        else:
            lo, hi = [0.0, 1e-4], [0.3, 0.5]

            def fun(x: np.ndarray) -> np.ndarray:
                return _residuals(records, (x[0], x[1], 0.0, 0.0))[0]

        def solve(x0: np.ndarray, max_nfev: int | None) -> tuple[float, np.ndarray]:
            sol = least_squares(
                fun, x0, bounds=(lo, hi), x_scale="jac", diff_step=1e-3, max_nfev=max_nfev
            )
            return float(np.mean(sol.fun**2)), sol.x

        x0s = [np.clip(np.asarray(x0, dtype=float), lo, hi) for x0 in starts]
        if len(x0s) > keep:
            screened = sorted((solve(x0, 25) for x0 in x0s), key=lambda cx: cx[0])
            x0s = [x for _, x in screened[:keep]]
        return min((solve(x0, None) for x0 in x0s), key=lambda cx: cx[0])

    if start is not None:
        s0 = start
        plain = run(False, [(s0.dead_time_s, max(s0.servo_lag_s, 0.005))])
        f0 = s0.mode_hz if s0.mode_hz > 0 else 10.0
        z0 = s0.mode_damping if s0.mode_hz > 0 else 0.05
        mode = run(True, [(s0.dead_time_s, max(s0.servo_lag_s, 0.005), f0, z0)])
    else:
        d0 = _dead_time_guess(records)
        plain = run(False, [(d0, 0.02), (d0, 0.06)])
        # a grid of frequencies from two (d, τ) guesses: the frames (29 Hz at the tracker)
        # alias modes near their Nyquist rate, so neighbouring minima are common
        grid = (4.0, 6.0, 8.0, 10.0, 12.5, 15.0, 18.0, 23.0, 30.0)
        mode = run(
            True,
            [(plain[1][0], plain[1][1], f, 0.05) for f in grid]
            + [(d0, 0.02, f, 0.05) for f in grid],
        )
    with_mode = bool(mode[0] < 0.8 * plain[0] and mode[1][3] < 0.85 and 1.05 < mode[1][2] < 39.0)
    x = mode[1] if with_mode else np.array([plain[1][0], plain[1][1], 0.0, 0.0])
    theta = (float(x[0]), float(x[1]), float(x[2]), float(x[3]))
    res, gains, per_axis = _residuals(records, theta)
    lin = [r for r in records if not r.rotational]
    backlash = (
        float(np.mean([max(0.0, r.amplitude * (1.0 - gains[r.axis])) for r in lin])) if lin else 0.0
    )
    response = RobotResponse(
        dead_time_s=round(theta[0], 5),
        servo_lag_s=round(theta[1], 5) if theta[1] > 2e-4 else 0.0,
        mode_hz=round(theta[2], 4) if with_mode else 0.0,
        mode_damping=round(theta[3], 4) if with_mode else 0.0,
        backlash_mm=round(min(backlash, 1.0), 4),
    )
    return AxisFit(
        axis,
        response,
        float(np.sqrt(np.mean(res**2))),
        gains,
        n_frames,
        with_mode,
        per_axis,
    )


def _dead_time_guess(records: list[AxisRecord]) -> float:
    """First frame after a recorded step that moved 20 % of the way, minus the step time,
    minus a lag-ish share; a start value only."""
    guesses = []
    for rec in records:
        t, Y = _arrays(rec)
        rec_changes = [c for c in rec.changes if not c[2]]
        if not rec_changes or len(t) < 4:
            continue
        t_step = rec_changes[0][0]
        before = Y[t < t_step]
        after_mask = t >= t_step
        if len(before) < 2 or not after_mask.any():
            continue
        base = before[-5:].mean(axis=0)
        moved = np.linalg.norm(Y[after_mask] - base, axis=1)
        idx = np.nonzero(moved > 0.2 * rec.amplitude)[0]
        if len(idx):
            guesses.append(t[after_mask][idx[0]] - t_step)
    return float(np.clip(np.median(guesses) - 0.02, 0.0, 0.2)) if guesses else 0.01


# -- the experiment -------------------------------------------------------------------------


def _offset(axis: str, amount: float) -> Correction:
    values = [0.0] * 6
    values[AXES.index(axis)] = amount
    return Correction(*values)


class _Experiment:
    """Steps one axis after the other, recording commands and frames."""

    def __init__(
        self, robot: Robot, tracker: Tracker, clock: Clock, tool_model: str, plan: StepPlan
    ) -> None:
        self.robot, self.tracker, self.clock = robot, tracker, clock
        self.tool_model, self.plan = tool_model, plan
        self.latencies: list[float] = []
        self.start_pose = robot.pose()
        self.invisible = 0

    def _command(self, axis: str) -> float:
        pose = self.robot.pose()
        i = AXES.index(axis)
        if i < 3:
            return float(pose[i, 3] - self.start_pose[i, 3])
        angle, ax = angle_axis(pose[:3, :3] @ self.start_pose[:3, :3].T)
        return float(angle * ax[i - 3])

    def _frames_until(self, rec: AxisRecord, t_end: float, ref: np.ndarray | None) -> None:
        while self.clock.now() < t_end:
            try:
                frame = self.tracker.read(timeout_s=self.plan.frame_timeout_s)
            except TrackingLost as exc:
                raise IdentificationError(
                    f"identify: the tracker delivered no frame while axis {rec.axis} stepped ({exc})",
                    hint="check that the tracker runs and sees the tool",
                ) from None
            if frame.received is not None:
                self.latencies.append(frame.received - frame.timestamp)
            if frame.stale or not frame.visible(self.tool_model):
                self.invisible += 1
                continue
            T = frame.pose(self.tool_model)
            if not np.all(np.isfinite(T)):
                self.invisible += 1
                continue
            if rec.rotational:
                assert ref is not None
                angle, ax = angle_axis(T[:3, :3] @ ref.T)
                value = angle * np.asarray(ax, dtype=float)
            else:
                value = T[:3, 3].copy()
            rec.times.append(frame.timestamp)
            rec.values.append(np.asarray(value, dtype=float))

    def _step(self, rec: AxisRecord, amount: float, pre: bool) -> float:
        """Apply one offset; poll the commanded pose until it is consumed. Returns the
        time the offset was applied."""
        u_prev = self._command(rec.axis)
        t_prev = self.clock.now()
        self.robot.apply(_offset(rec.axis, amount))
        t_apply = t_prev
        while True:
            self.clock.sleep(self.plan.poll_s)
            t = self.clock.now()
            u = self._command(rec.axis)
            if abs(u - u_prev) > 1e-9:
                rec.changes.append((0.5 * (t_prev + t), u - u_prev, pre))
                u_prev = u
            pending = self.robot.pending()
            if all(abs(v) < 1e-9 for v in pending):
                return t_apply
            if t - t_apply > 2.0:
                raise DeviceError(
                    f"identify: the robot did not consume a {amount:g} offset on {rec.axis} within 2 s"
                )
            t_prev = t

    def run_axis(self, axis: str) -> AxisRecord:
        p = self.plan
        rotational = axis in ("w", "p", "r")
        a = p.step_deg if rotational else p.step_mm
        rec = AxisRecord(axis, a)
        ref = None
        if rotational:  # orientation reference: a frame before the steps
            ref = self._reference_rotation()
        self._frames_until(rec, self.clock.now() + 0.5, ref)
        t = self._step(rec, -a, pre=True)
        self._frames_until(rec, t + p.rest_s, ref)
        sign = 1.0
        for _ in range(p.steps):
            t = self._step(rec, sign * a, pre=False)
            self._frames_until(rec, t + p.hold_s, ref)
            sign = -sign
        return rec

    def still_frames(self, count: int) -> list[np.ndarray]:
        """Positions (mm, sensor frame) of the still tool over ``count`` frames, as runs of
        consecutive frames (an invisible frame ends a run)."""
        runs: list[list[np.ndarray]] = [[]]
        for _ in range(count):
            frame = self.tracker.read(timeout_s=self.plan.frame_timeout_s)
            if frame.received is not None:
                self.latencies.append(frame.received - frame.timestamp)
            ok = (
                not frame.stale
                and frame.visible(self.tool_model)
                and np.all(np.isfinite(frame.pose(self.tool_model)))
            )
            if ok:
                runs[-1].append(frame.pose(self.tool_model)[:3, 3].copy())
            elif runs[-1]:
                runs.append([])
        return [np.array(r) for r in runs if r]

    def _reference_rotation(self) -> np.ndarray:
        for _ in range(100):
            frame = self.tracker.read(timeout_s=self.plan.frame_timeout_s)
            if frame.visible(self.tool_model) and np.all(np.isfinite(frame.pose(self.tool_model))):
                return frame.pose(self.tool_model)[:3, :3].copy()
        raise IdentificationError(
            f"identify: the tracker does not see the tool model {self.tool_model!r}",
            hint="check the recipe's models.tool and the tracker's view of the tool",
        )


@dataclass
class Identification:
    """The result: the response file to write and the fits behind it."""

    file: ResponseFile
    cell_fit: AxisFit
    axis_fits: dict[str, AxisFit]
    records: list[AxisRecord]

    def summary(self) -> dict[str, Any]:
        """The JSON of ``dpc identify --json``."""
        r = self.file.robot
        out: dict[str, Any] = {
            "dead_time_s": r.dead_time_s,
            "servo_lag_s": r.servo_lag_s,
            "mode_hz": r.mode_hz,
            "mode_damping": r.mode_damping,
            "backlash_mm": r.backlash_mm,
            "cell": self.file.cell,
            "axes": {k: v.model_dump() for k, v in self.file.axes.items()},
            "tracker": self.file.tracker.model_dump() if self.file.tracker else None,
            "fit": self.file.fit,
        }
        return out


def format_identification(result: Identification) -> str:
    """A table of the cell-wide and per-axis fits (s, Hz, mm)."""
    rows = [("cell", result.file.robot, result.cell_fit.residual)]
    rows += [(a, f.response, f.residual) for a, f in result.axis_fits.items()]
    lines = [
        f"{'axis':<5} {'dead ms':>8} {'lag ms':>7} {'mode Hz':>8} {'zeta':>6} {'lash mm':>8} {'resid':>6}"
    ]
    for name, r, res in rows:
        mode = f"{r.mode_hz:8.2f}" if r.mode_hz else f"{'-':>8}"
        zeta = f"{r.mode_damping:6.3f}" if r.mode_hz else f"{'-':>6}"
        lash = f"{r.backlash_mm:8.4f}" if name not in ("w", "p", "r") else f"{'-':>8}"
        lines.append(
            f"{name:<5} {r.dead_time_s * 1e3:8.1f} {r.servo_lag_s * 1e3:7.1f} {mode} {zeta} {lash} {res:6.3f}"
        )
    t = result.file.tracker
    if t is not None:
        lines.append(
            f"tracker: latency {t.latency_s * 1e3:.1f} ms (received − exposure), noise "
            f"correlation {t.noise_correlation:.2f} (frame to frame, still tool)"
        )
    lines.append(
        f"cell: {result.file.cell or '(the robot gives no identity)'}; residual in step units"
    )
    return "\n".join(lines)


def run_identification(
    robot: Robot,
    tracker: Tracker,
    clock: Clock,
    tool_model: str,
    plan: StepPlan | None = None,
    *,
    start_pose: np.ndarray | None = None,
    progress: Callable[[str], None] | None = None,
) -> Identification:
    """Step the robot's axes (robot connected, idle; tracker connected), fit the
    response and return it. Raises :class:`IdentificationError` when the steps are not
    seen or the fit is poor. Leaves the robot out of tracking where it started."""
    plan = plan or StepPlan()
    say = progress or (lambda _msg: None)
    if start_pose is not None:
        robot.move_to(start_pose)
    robot.start_tracking()
    records: list[AxisRecord] = []
    try:
        exp = _Experiment(robot, tracker, clock, tool_model, plan)
        clock.sleep(plan.settle_s)
        say("identify: watching the still tool")
        still = exp.still_frames(plan.static_frames)
        for axis in plan.axes:
            say(f"identify: stepping {axis}")
            records.append(exp.run_axis(axis))
    finally:
        try:
            robot.stop_tracking()
        except DpcError:
            robot.stop_tracking(force=True)
    for rec in records:
        if len(rec.times) < 10 or not rec.changes:
            raise IdentificationError(
                f"identify: axis {rec.axis}: the steps were not seen ({len(rec.times)} frames with "
                f"the tool visible, {exp.invisible} without)",
                hint="check that the tracker sees the tool model during the steps",
            )
    say("identify: fitting")
    cell = fit_response(records, "cell")
    axis_fits = {rec.axis: fit_response([rec], rec.axis, cell.response) for rec in records}
    _check(cell, plan)
    latency = float(np.median(exp.latencies)) if exp.latencies else None
    correlation = noise_correlation(still)
    fit: dict[str, Any] = {
        "method": "variable-projection least squares on exposure-timestamped step responses",
        "residual_rms_steps": round(cell.residual, 5),
        "residual_rms_steps_per_axis": {
            k: round(float(np.sqrt(np.mean(v**2))), 5) for k, v in cell.residuals.items()
        },
        "response_gain_per_axis": {k: round(v, 4) for k, v in cell.gains.items()},
        "per_axis_residual_rms_steps": {k: round(v.residual, 5) for k, v in axis_fits.items()},
        "step_mm": plan.step_mm,
        "step_deg": plan.step_deg,
        "steps_per_axis": plan.steps,
        "frames": cell.frames,
        "frames_without_tool": exp.invisible,
        "mode_detected": cell.with_mode,
        "tracker_latency": "measured as median(received − exposure timestamp); the fit uses "
        "exposure timestamps, so it does not contain the latency",
    }
    tracker_response = None
    if latency is not None:
        tracker_response = TrackerResponse(
            latency_s=round(min(max(latency, 0.0), 1.0), 5),
            noise_correlation=round(min(max(correlation, 0.0), 0.95), 3),
        )
    file = ResponseFile(
        cell=robot_identity(robot),
        robot=cell.response,
        axes={k: v.response for k, v in axis_fits.items()},
        tracker=tracker_response,
        fit=fit,
    )
    return Identification(file, cell, axis_fits, records)


def _check(fit: AxisFit, plan: StepPlan) -> None:
    for axis, g in fit.gains.items():
        if g < plan.min_response:
            raise IdentificationError(
                f"identify: axis {axis}: the steps were not seen by the tracker (fitted response "
                f"{g:.2f} of the commanded step, residual {fit.residual:.3f} step RMS)",
                hint="the tool must be tracked while the robot steps; check models.tool",
            )
    if fit.residual > plan.max_residual:
        raise IdentificationError(
            f"identify: the fit is poor (residual {fit.residual:.3f} step RMS > "
            f"{plan.max_residual:g}); nothing written",
            hint="a noisy or moving tracker, or a cell the model does not describe; try larger steps",
        )


def noise_correlation(runs: list[np.ndarray]) -> float:
    """Lag-one autocorrelation of a still tool's positions (runs of consecutive frames,
    each frames × 3) about their common mean, pooled over the runs and the coordinates,
    and corrected for the small-sample bias of the estimator (E r₁ ≈ ρ − (1 + 4ρ)/N)."""
    runs = [np.asarray(r, dtype=float) for r in runs if len(r) >= 2]
    if not runs:
        return 0.0
    mean = np.concatenate(runs).mean(axis=0)  # the tool is still: one mean for all runs
    num = sum(float(np.sum((r[:-1] - mean) * (r[1:] - mean))) for r in runs)
    den = sum(float(np.sum((r - mean) ** 2)) for r in runs)
    n = sum(len(r) for r in runs)
    if den <= 0 or n < 20:
        return 0.0
    r = num / den
    return r + (1.0 + 4.0 * r) / n


# -- a recipe's cell ----------------------------------------------------------------------


def work_pose(loaded: Any) -> np.ndarray | None:
    """Where to identify: the origin of the recipe's first ``teach_uframe`` step (a
    commanded tool2uframe in the work area), or None (the robot's current pose)."""
    for step in loaded.recipe.steps:
        if step_kind(step) == "teach_uframe":
            return pose_from_xyzwpr(step_params(step).origin)
    return None


def identify_recipe(
    loaded: Any,
    plan: StepPlan | None = None,
    *,
    manager: PluginManager,
    seed: int | None = None,
    at: np.ndarray | None = None,
    here: bool = False,
    progress: Callable[[str], None] | None = None,
) -> Identification:
    """Build the recipe's robot and tracker as ``dpc run`` does and identify the arm's
    response at ``at`` (a commanded tool2uframe), else at :func:`work_pose`, else (or
    with ``here``) where the robot stands, with the plugins of ``manager``. Devices are
    closed afterwards."""
    with tempfile.TemporaryDirectory(prefix="dpc-identify-") as tmp:
        job = Job(loaded, Path(tmp), manager, seed=seed, plots=False)
        try:
            job.build_devices()
            assert job.robot is not None and job.tracker is not None
            start = None if here else (at if at is not None else work_pose(loaded))
            return run_identification(
                job.robot,
                job.tracker,
                job.context.clock,
                loaded.recipe.models.tool,
                plan,
                start_pose=start,
                progress=progress,
            )
        finally:
            job.close_devices()
