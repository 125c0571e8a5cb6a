"""Estimators of the correction loop: from valid tracker frames to the pose error.

Two estimators, one interface (:meth:`add` a frame → an :class:`Estimate` or None;
:meth:`commanded` an offset as it is sent to the robot):

:class:`KalmanEstimator` (``estimator.kind: kalman``) uses every frame, also those
seen while the arm is still moving or ringing. Per uframe axis it estimates

    b = the error the tool had when tracking started (target − start pose),

from each frame's measured error ``y_i = b − m(t_i) + n_i``, where ``m(t_i)`` is the
arm's motion at the frame's exposure predicted from the offsets commanded so far
through the cell's response model (:class:`dpc.response_model.ArmPredictor`: DPM
queue, dead time, servo lag, structural mode — a Smith predictor), and ``n_i`` is the
tracker's AR(1) noise (``n_i = a·n_{i−1} + w``, ``a = ρ^(Δt·rate)``), carried in the
Kalman state so that correlated frames count as the fewer independent samples they
are, and carried in the state also: the **tail** the gross move that brought the tool
left (the arm still behind the commanded end by the servo lag, and ringing in the
structural mode: the free response of the same chain, three states per axis). A
frame's model error grows with the motion still in transit (``model_error``
× |commanded − predicted arm|), so frames during a move count little and settled
frames count fully; every predicted move adds ``gain_sigma`` × its size to the
uncertainty of b (response-gain error and cross-axis coupling of the real arm).
The estimate handed to the controller is the **settled error** ``s = b − U`` (U: all
offsets commanded, executed or not), i.e. what will be left once the arm arrives;
the loop also gets the current error ``b − m(now)`` and both standard deviations.

:class:`WindowEstimator` (``estimator.kind: window``, the default) is dpc's first
loop and the thesis's: a window filter (rms | mean) of ``filter.window`` frames,
optionally a longer ``fine_window`` near the target and a sequential Student-t
decision; frames seen before the robot consumed the last offset are not used
(``wait.strategy``).

Both keep their state per run (one instance per target); nothing is kept on the
long-lived loop. Units: mm and degrees, uframe; times in seconds on the job clock.
"""

from __future__ import annotations

import cmath
import functools
import math
from dataclasses import dataclass
from statistics import NormalDist

import numpy as np

from dpc.filters import make_window
from dpc.recipe.schema import EstimatorSpec, FilterSpec, Tolerance, WaitSpec
from dpc.records import Measurement
from dpc.response import RobotResponse, TrackerResponse
from dpc.response_model import ArmPredictor
from dpc.spatial import (
    make_transform,
    near_orthogonal_step,
    nearest_rotation,
    uframe_error_array,
    uframe_error_rows,
)

ROTATION_ZERO = np.array([1.0, 1.0, 1.0, 0.0, 0.0, 0.0])
"""Multiplies a six-axis array to zero w, p, r (position-only control)."""

AUTO_CANCEL_AFTER_S = 1.5
"""``shaping: auto`` cancels the ringing (``cancel``) when it would otherwise take longer
than this to decay below the arrival threshold, else shapes the move (``zv``): cancelling
is sized from a phasor estimated from a few noisy frames, so it costs accuracy, and pays
only against a long-lived ringing (measured: the pessimistic cell's gross move leaves
≈ 0.2 mm at 8 Hz, ζ 0.03 → 2.5 s; nominal's ≈ 0.1 mm at 10 Hz, ζ 0.05 → 1 s)."""


@dataclass
class Estimate:
    """One estimate of the pose error (mm ×3, deg ×3; uframe)."""

    error: np.ndarray
    """Current error (desired − tool now): what is logged and judged for tolerance."""
    settled: np.ndarray
    """Error once the commanded offsets are executed and the arm settled: the controller's input."""
    tool2sensor: np.ndarray
    """Filtered tool pose (mm) behind the estimate."""
    desired2sensor: np.ndarray
    """Desired tool pose (mm) of the estimate."""
    samples: int
    """Frames behind the estimate."""
    in_tol: bool
    """Judged within the tolerance (with the estimator's confidence rule)."""
    in_goal: bool
    """Judged within the goal (trimmed enough to insert)."""
    ready: bool = True
    """True when the loop may decide or correct on this estimate (False: informational only)."""
    sigma_settled: np.ndarray | None = None
    sigma_error: np.ndarray | None = None
    in_transit: np.ndarray | None = None
    worth_correcting: bool = True
    """False when the settled error is not significantly outside the goal: wait for frames."""
    ringing: np.ndarray | None = None
    """Amplitude (6: mm, deg) of the structural mode's ringing the error still has (kalman)."""


@functools.cache
def _t_quantile(confidence: float, dof: int) -> float:
    """One-sided Student-t quantile (``scipy.special.stdtrit``, the same values as
    ``scipy.stats.t.ppf`` without importing scipy.stats: 0.7–1.4 s; cached)."""
    from scipy.special import stdtrit

    return float(stdtrit(max(dof, 1), confidence))


@functools.cache
def _z_quantile(confidence: float) -> float:
    """One-sided standard normal quantile (stdlib: no scipy.stats import on the hot path)."""
    return NormalDist().inv_cdf(confidence)


class _PartWindow:
    """The part pose as the mean of the last ``length`` frames (a running sum: the
    chordal rotation mean by one 3×3 SVD per frame) that restarts when the part jumps
    by more than ``jump_mm``. ``window`` (:class:`dpc.filters.PoseWindow` of ``kind``)
    holds the same frames for the window estimator's spread and rms filter."""

    def __init__(self, kind: str, length: int, jump_mm: float, spread: bool = True) -> None:
        self.window = make_window(kind, length)
        self.kind = kind
        self.length = length
        self.jump_mm = jump_mm
        self.spread = spread or kind != "mean"  # without: ``window`` stays empty (faster)
        self._value: np.ndarray | None = None
        self._ring: list[np.ndarray] = []
        self._sum = np.zeros((4, 4))

    @property
    def count(self) -> int:
        """Frames in the window."""
        return len(self._ring)

    def add(self, pose: np.ndarray, t: float) -> None:
        n = len(self._ring)
        if n:
            S = self._sum  # from the window's mean position:
            d0 = float(pose[0, 3]) - float(S[0, 3]) / n
            d1 = float(pose[1, 3]) - float(S[1, 3]) / n
            d2 = float(pose[2, 3]) - float(S[2, 3]) / n
            if math.sqrt(d0 * d0 + d1 * d1 + d2 * d2) > self.jump_mm:
                self.window.clear()
                self._ring, self._sum = [], np.zeros((4, 4))
        if self.spread:
            self.window.add(pose, t)
        self._ring.append(pose)
        self._sum = self._sum + pose
        if len(self._ring) > self.length:
            self._sum = self._sum - self._ring.pop(0)
        self._value = None

    def value(self) -> np.ndarray:
        """The window's filtered pose (cached until the next sample)."""
        if self._value is None:
            if self.kind == "mean":
                self._value = _mean_pose(self._sum / len(self._ring))
            else:
                self._value = self.window.value()
        return self._value


# --- the Kalman estimator -----------------------------------------------------------------


class KalmanEstimator:
    """Per-axis Kalman filter on the error driven by the commanded offsets (see the
    module docstring). One instance per target."""

    def __init__(
        self,
        spec: EstimatorSpec,
        filter_spec: FilterSpec,
        tolerance: Tolerance,
        robot_response: RobotResponse,
        tracker_response: TrackerResponse,
        uframe2sensor: np.ndarray,
        target,
        tool_model: str,
        part_model: str | None,
        itp_s: float,
        t0_s: float,
        position_only: bool,
    ) -> None:
        self.spec = spec
        self.tol = np.array([tolerance.position_mm] * 3 + [tolerance.orientation_deg] * 3)
        self.goal = np.array(
            [tolerance.goal_position_mm or tolerance.position_mm] * 3
            + [tolerance.goal_orientation_deg or tolerance.orientation_deg] * 3
        )
        self.uframe2sensor = uframe2sensor
        self._uframe_rows = np.asarray(uframe2sensor, dtype=float).tolist()
        self._desired_ref_rows: list[list[float]] = []
        self.target = target
        self.tool_model = tool_model
        self.part_model = part_model
        self.mask = ROTATION_ZERO if position_only else np.ones(6)
        self._masked = bool(position_only)  # False: the mask is all ones (× mask is a no-op)
        self.predictor = ArmPredictor(
            robot_response, itp_s, t0_s, spec.max_mm_per_itp, spec.max_deg_per_itp
        )
        rho = (
            spec.noise_correlation
            if spec.noise_correlation is not None
            else tracker_response.noise_correlation
        )
        self.rho = float(rho)
        self.sigma = np.array([spec.noise_mm] * 3 + [spec.noise_deg] * 3)
        self._sigma2 = self.sigma**2
        self._r_floor_list = ((0.05 * self.sigma) ** 2).tolist()  # the frame variance's floor
        self.part = (
            _PartWindow(
                filter_spec.kind,
                filter_spec.part_window or 60,
                filter_spec.part_jump_mm,
                spread=False,
            )
            if target.needs_part
            else None
        )
        self.z = _z_quantile(spec.confidence)
        resp = robot_response
        self.tail = _TailModel.of(resp)
        self.mode_w = self.tail.w
        self.mode_z = self.tail.z
        # state per axis: [b, n, s, q, q̇] (s: the servo's lag behind the commanded end of
        # the gross move, q: the free ringing of the structural mode; as errors)
        self.x = np.zeros((6, 5))
        self.P = np.zeros((6, 5, 5))
        self.P[:, 0, 0] = 1e6
        self.P[:, 1, 1] = self.sigma**2
        ring = np.array([spec.ringing_mm] * 3 + [spec.ringing_deg] * 3)
        if self.tail.tau > 0:
            self.P[:, 2, 2] = (_LAG_PRIOR_PER_RINGING * ring) ** 2
        if self.mode_w > 0:
            self.P[:, 3, 3] = ring**2
            self.P[:, 4, 4] = (self.mode_w * ring) ** 2
        self._H = np.array([1.0, 1.0, 1.0, 1.0, 0.0])
        self._transitions: dict[
            tuple[float, float | None], tuple[float, np.ndarray, np.ndarray, list[float]]
        ] = {}
        self._settle_sigma = np.array([spec.settle_sigma_mm] * 3 + [spec.settle_sigma_deg] * 3)
        self._arrived_tol = spec.arrived_fraction * self.tol
        # the same as Python floats for the per-axis arithmetic of _estimate
        self._mask_list = self.mask.tolist()
        self._sigma2_list = self._sigma2.tolist()
        self._tol_list = self.tol.tolist()
        self._goal_list = self.goal.tolist()
        self._settle_sigma_list = self._settle_sigma.tolist()
        self._arrived_list = self._arrived_tol.tolist()
        self.backlash_mm = resp.backlash_mm
        self.backlash_var = np.zeros(6)
        self.last_sign = np.zeros(3)
        self.since_reversal = np.zeros(3)  # moved (mm) since the last reversal, per axis
        self.commanded_run = np.zeros(3)  # commanded (mm) since the last reversal, per axis
        self.count = 0
        self.desired_ref: np.ndarray | None = None
        self.last_t: float | None = None
        self.last_motion = np.zeros(6)
        self.period_s: float | None = None
        self.tool_sum = np.zeros((4, 4))
        self.tool_n = 0
        self.tool_mean: np.ndarray | None = None
        self._b_delta = np.zeros(6)  # b + the desired pose's shift, at the last estimate

    def _tail_at(self, t_s: float) -> np.ndarray:
        """The tail's state [s, q, q̇] (6, 3) propagated from the last frame to ``t_s``."""
        if self.last_t is None:
            return self.x[:, 2:]
        return self.x[:, 2:] @ self.tail.step_t(max(t_s - self.last_t, 0.0))

    def _tail_err_list(self, t_s: float, rows: list[list[float]]) -> list[float]:
        """The tail's error s + q per axis at ``t_s`` (:meth:`_tail_at`'s first two
        columns summed) on Python floats, ``rows`` being ``self.x.tolist()``."""
        if self.last_t is None:
            return [r[2] + r[3] for r in rows]
        h0, h1, h2 = self.tail.err_weights(max(t_s - self.last_t, 0.0))
        return [r[2] * h0 + r[3] * h1 + r[4] * h2 for r in rows]

    def ringing(self, t_s: float) -> np.ndarray:
        """The ringing of the structural mode the error will have as complex phasors (6)
        at ``t_s``: q(t) = Re(c·e^{p(t−t_s)}), p = −ζω + iω_d — the gross move's (the
        estimated tail) and the one the offsets commanded so far leave (predicted; the
        error rings opposite to the arm). Zeros without a mode."""
        return np.array(self._ringing_list(t_s))

    def _ringing_list(self, t_s: float, rows: list[list[float]] | None = None) -> list[complex]:
        """:meth:`ringing` on Python numbers (``rows``: ``self.x.tolist()`` if at hand)."""
        if self.mode_w <= 0 or self.last_t is None:
            return [0j] * 6
        tail = [r[2:] for r in (self.x.tolist() if rows is None else rows)]
        mine = self.tail.phasor_list(tail, t_s - self.last_t)
        arm = self.predictor.ringing_list(t_s)
        return [u - v for u, v in zip(mine, arm, strict=True)]

    def ringing_decay_s(self, t_s: float) -> float:
        """Seconds from ``t_s`` until the mode's ringing (:meth:`ringing`) has decayed
        below the arrival threshold (``arrived_fraction`` of the tolerance) on every
        axis; 0 if it is below already or there is no mode."""
        if self.mode_w <= 0 or self.mode_z <= 0:
            return 0.0
        ratio = np.abs(self.ringing(t_s)) * self.mask / self._arrived_tol
        top = float(ratio.max())
        return math.log(top) / (self.mode_z * self.mode_w) if top > 1.0 else 0.0

    def ringing_sigma(self) -> np.ndarray:
        """1σ (6: mm, deg) of the estimated tail's ringing phasor (:meth:`ringing`): the
        root of E|δc|² for the phasor's error δc, from the covariance of the whole tail
        state [s, q, q̇] — the phase is as uncertain as q̇, not only q."""
        return self.tail.phasor_sigma(self.P[:, 2:, 2:])

    # -- inputs ---------------------------------------------------------------------

    def commanded(self, t_s: float, offset: np.ndarray, taken_up: np.ndarray | None = None) -> None:
        """An offset (6: mm, deg) was sent to the robot at ``t_s`` (the tool's share: the
        play taken up ahead of it, :meth:`play_take_up`, not included). After a reversal
        on a linear axis the motion may be lost to backlash, up to its width: the first
        ``backlash_mm`` moved in the new direction add their square to the variance of b
        (a trim of 5 µm that reverses can lose 5 µm, not the whole play) — except on the
        axes of ``taken_up`` (3, bool), whose play the robot was sent ahead."""
        off = np.asarray(offset, dtype=float) * self.mask
        sign = np.sign(off[:3])
        reversed_ = (sign != 0) & (self.last_sign != 0) & (sign != self.last_sign)
        if self.backlash_mm > 0:
            b = self.backlash_mm
            known = self.last_sign != 0  # the first move on an axis takes up the play unseen
            moved = np.where(reversed_, 0.0, np.where(known, self.since_reversal, b))
            if taken_up is not None:
                moved = np.where(taken_up, b, moved)
            grown = moved + np.abs(off[:3])
            self.backlash_var[:3] += np.minimum(grown, b) ** 2 - np.minimum(moved, b) ** 2
            self.since_reversal = grown
        run = np.where(reversed_, 0.0, self.commanded_run) + np.abs(off[:3])
        if taken_up is not None:  # the robot was commanded the play too
            run = np.where(taken_up, run + self.backlash_mm, run)
        self.commanded_run = run
        self.last_sign = np.where(sign != 0, sign, self.last_sign)
        self.predictor.command(t_s, off)

    def predicted_crossing(self, pieces: np.ndarray, t_s: float, itp_s: float) -> np.ndarray:
        """Per axis (6: mm, deg), how far the predicted error would swing past zero against
        its sign at ``t_s`` if ``pieces`` (per-ITP offsets from ``t_s``) were sent: the
        error b − m(t) + tail(t) through the response model (the offsets' motion and the
        gross move's tail), over the pieces, the dead time and 1.5 periods of the mode (per ITP);
        also for an axis inside the tolerance at ``t_s`` (report.json's ``overshoot_true_mm``
        counts every axis: a cancelling move must not carry one that starts near zero across
        it), 0 for an axis at exactly zero."""
        pred = self.predictor.fork()
        for k, piece in enumerate(np.asarray(pieces, dtype=float)):
            pred.command(t_s + k * itp_s, piece * self.mask)
        period = 2.0 * math.pi / self.mode_w if self.mode_w > 0 else 0.0
        span = len(pieces) * itp_s + pred.response.dead_time_s + 1.5 * period
        span += 3.0 * self.tail.tau
        ts = t_s + np.arange(0.0, span + 1e-9, itp_s)
        # every instant at once: the arm in closed form once the pieces are executed, the
        # tail through its transitions per instant (as _tail_at: dt rounded to the µs)
        e = self._b_delta - pred.motion_many(ts) + self._tail_err_many(ts)
        if self._masked:
            e = e * self.mask
        sign = np.sign(e[0])
        return np.maximum((-e * sign).max(axis=0), 0.0)

    def _tail_err_many(self, ts: np.ndarray) -> np.ndarray:
        """The tail's error s + q (N, 6) at the times ``ts`` (:meth:`_tail_at` of each)."""
        x = self.x[:, 2:]
        if self.last_t is None:
            return np.broadcast_to(x[:, 0] + x[:, 1], (len(ts), 6))
        last = self.last_t
        F = self.tail.steps_many([max(t - last, 0.0) for t in ts.tolist()])  # (N, 3, 3)
        tail = x @ F.transpose(0, 2, 1)  # (N, 6, 3)
        return tail[:, :, 0] + tail[:, :, 1]

    def lost_to_play(self, offset: np.ndarray) -> np.ndarray:
        """Per axis (6, bool): an offset that reverses the last commanded direction of a
        linear axis by less than the lost motion (``backlash_mm``), which it could not
        move the arm out of (rotations have none)."""
        off = np.asarray(offset, dtype=float)
        lost = np.zeros(6, dtype=bool)
        if self.backlash_mm > 0:
            sign = np.sign(off[:3])
            lost[:3] = (
                (sign != 0)
                & (self.last_sign != 0)
                & (sign != self.last_sign)
                & (np.abs(off[:3]) < self.backlash_mm)
            )
        return lost

    def play_take_up(self, offset: np.ndarray) -> np.ndarray:
        """Per axis (6: mm), what to send the robot ahead of ``offset`` so that all of it
        moves the tool: ``backlash_mm`` in its direction on a linear axis that reverses
        a direction commanded for at least the play since the last reversal (the play
        then sits wholly on the other side, whichever side the gross move left it on:
        the play operator of ``plugins/dpc_sim/dynamics.py``); 0 elsewhere (rotations, an
        axis not yet moved that far in the loop)."""
        off = np.asarray(offset, dtype=float) * self.mask
        up = np.zeros(6)
        if self.backlash_mm > 0:
            sign = np.sign(off[:3])
            engaged = (
                (sign != 0)
                & (self.last_sign != 0)
                & (sign != self.last_sign)
                & (self.commanded_run >= self.backlash_mm)
            )
            up[:3] = np.where(engaged, sign * self.backlash_mm, 0.0)
        return up

    def restart(self, t_s: float) -> None:
        """Nothing to do: every frame stays useful after a correction."""

    def add(self, frame: Measurement, now_s: float) -> Estimate | None:
        """Fold a valid frame in; an estimate once ``min_frames`` frames were seen."""
        tool = frame.pose(self.tool_model)
        t = float(frame.timestamp)
        if self.part is not None:
            assert self.part_model is not None
            self.part.add(frame.pose(self.part_model), t)
            desired = self.target.desired2sensor(self.part.value())
        else:
            desired = self.target.desired2sensor(None)
        if self.desired_ref is None:
            self.desired_ref = desired
            self._desired_ref_rows = desired.tolist()
        y_vals = uframe_error_rows(tool.tolist(), self._desired_ref_rows, self._uframe_rows)
        if not all(map(math.isfinite, y_vals)):
            return None
        y = np.array(y_vals)
        if self._masked:
            y = y * self.mask
        pred = self.predictor
        m = pred.motion_at(t)
        ex = pred.executed_list(t)
        # when within its ITP the real arm makes a step is not known to better than the
        # step itself (the exposure time against the controller's ITP grid)
        half = 0.5 * pred.itp_s
        hi, lo = pred.motion_list(t + half), pred.motion_list(t - half)
        # the frame's variance: the motion in transit, the timing, a floor (per axis)
        me = self.spec.model_error
        R = [
            (me * abs(e - u)) * (me * abs(e - u)) + (0.5 * abs(h - v)) * (0.5 * abs(h - v)) + r
            for e, u, h, v, r in zip(ex, m.tolist(), hi, lo, self._r_floor_list, strict=True)
        ]
        self._update(y, m, np.array(R), t)
        self.count += 1
        if not pred.sent.any():  # the tool at rest at the start
            self.tool_sum += tool
            self.tool_n += 1
            self.tool_mean = None
        if self.count < self.spec.min_frames:
            return None
        return self._estimate(desired, tool, now_s)

    # -- the filter -----------------------------------------------------------------------

    def _update(self, y: np.ndarray, m: np.ndarray, R: np.ndarray, t: float) -> None:
        """The filter's step to a frame at ``t``: predict (the transition since the last
        frame, its process noise) and correct with ``y + m = b + n + s + q + v`` (R: the
        variance of v per axis)."""
        sp = self.spec
        if self.last_t is not None:
            dt = max(t - self.last_t, 1e-6)
            if self.period_s is None or dt < self.period_s:
                self.period_s = max(dt, 1e-3)
            _, F, FT, q_n = self._transition(dt)
            m0, m1, m2, m3, m4, m5 = (m - self.last_motion).tolist()
            size_mm = math.sqrt(m0 * m0 + m1 * m1 + m2 * m2)
            size_deg = math.sqrt(m3 * m3 + m4 * m4 + m5 * m5)
            g_mm, g_deg = sp.gain_sigma * size_mm, sp.gain_sigma * size_deg
            g_mm, g_deg = g_mm * g_mm, g_deg * g_deg
            drift = (sp.drift_mm_s * dt) ** 2
            if self.mode_w > 0:
                e_mm, e_deg = sp.model_error * 0.2 * size_mm, sp.model_error * 0.2 * size_deg
                e_mm, e_deg = e_mm * e_mm, e_deg * e_deg
            else:
                e_mm = e_deg = 0.0
            # the process noise on the diagonal of P per axis: b (the gain error of the
            # move, the backlash of a reversal, the drift), n (the AR(1) innovation), q
            # (the move's model error) — added in one go on the diagonal's strided view
            bv = self.backlash_var.tolist()
            Q = np.array(
                [[bv[i] + g_mm + drift, q_n[i], 0.0, e_mm, 0.0] for i in range(3)]
                + [[bv[i] + g_deg, q_n[i], 0.0, e_deg, 0.0] for i in range(3, 6)]
            )
            self.backlash_var = np.zeros(6)
            self.x = self.x @ FT
            P = F @ self.P @ FT
            P.reshape(6, 25)[:, ::6] += Q
            self.P = P
        self.last_t = t
        self.last_motion = m
        H = self._H
        innov = y + m - self.x @ H
        PH = self.P @ H  # (6, 5)
        S = PH @ H + R
        K = PH / S[:, None]
        self.x = self.x + K * innov[:, None]
        self.P = self.P - K[:, :, None] * PH[:, None, :]

    def _transition(self, dt: float) -> tuple[float, np.ndarray, np.ndarray, list[float]]:
        """(noise correlation a, F, Fᵀ, the noise state's process variance σ²(1 − a²))
        over ``dt`` seconds between frames (cached per µs)."""
        key = (round(dt, 6), self.period_s)
        hit = self._transitions.get(key)
        if hit is None:
            assert self.period_s is not None
            a = self.rho ** (dt / self.period_s) if self.rho > 0 else 0.0
            F = np.zeros((5, 5))
            F[0, 0], F[1, 1] = 1.0, a
            F[2:, 2:] = self.tail.step(dt)
            hit = (a, F, np.ascontiguousarray(F.T), (self._sigma2 * (1.0 - a * a)).tolist())
            if len(self._transitions) < 1024:
                self._transitions[key] = hit
        return hit

    def _estimate(self, desired: np.ndarray, tool: np.ndarray, now_s: float) -> Estimate:
        # per axis on Python floats (six of each): at this size a numpy call costs more
        # than its arithmetic, and the loop makes ~60 of them per frame otherwise; the
        # same IEEE operations in the same order, so the same numbers
        sp = self.spec
        assert self.desired_ref is not None
        mask = self._mask_list if self._masked else None
        delta = uframe_error_rows(self._desired_ref_rows, desired.tolist(), self._uframe_rows)
        if mask is not None:
            delta = [d * k for d, k in zip(delta, mask, strict=True)]
        var_b = self.P[:, 0, 0].tolist()
        part_var = None  # the part pose's variance (none: no part, or no frame of it)
        if self.part is not None and self.part.count:
            n = self.part.count
            neff = max(n * (1 - self.rho) / (1 + self.rho) if self.rho > 0 else n, 1.0)
            part_var = [v / neff for v in self._sigma2_list]
        pred = self.predictor
        m_now = pred.motion_list(now_s)
        executed = pred.executed_list(now_s)
        sent = pred.sent.tolist()
        x_rows = self.x.tolist()
        b = [r[0] for r in x_rows]
        rem = [u - v for u, v in zip(sent, m_now, strict=True)]
        r0, r1, r2, r3, r4, r5 = rem
        g_mm = sp.gain_sigma * math.sqrt(r0 * r0 + r1 * r1 + r2 * r2)
        g_deg = sp.gain_sigma * math.sqrt(r3 * r3 + r4 * r4 + r5 * r5)
        g_mm, g_deg = g_mm * g_mm, g_deg * g_deg
        gain_var = (g_mm, g_mm, g_mm, g_deg, g_deg, g_deg)
        self._b_delta = np.array([u + d for u, d in zip(b, delta, strict=True)])
        settled = [u - v + d for u, v, d in zip(b, sent, delta, strict=True)]
        var_s = [u + g for u, g in zip(var_b, gain_var, strict=True)]
        tail_err = self._tail_err_list(now_s, x_rows)
        current = [u - v + e + d for u, v, e, d in zip(b, m_now, tail_err, delta, strict=True)]
        # still to come: current − settled (the commanded motion not yet made and the
        # gross move's tail) less the mode's ringing in it, which counts by its amplitude
        ring = self._ringing_list(now_s, x_rows)
        transit_now = [abs(r + e - c.real) for r, e, c in zip(rem, tail_err, ring, strict=True)]
        ring_amp = [abs(c) for c in ring]
        me = sp.model_error
        var_e = [u + (me * r) * (me * r) for u, r in zip(var_b, rem, strict=True)]
        if part_var is not None:
            var_s = [u + v for u, v in zip(var_s, part_var, strict=True)]
            var_e = [u + v for u, v in zip(var_e, part_var, strict=True)]
        sig_s = [math.sqrt(v) for v in var_s]
        sig_e = [math.sqrt(v) for v in var_e]
        if mask is not None:
            settled = [v * k for v, k in zip(settled, mask, strict=True)]
            sig_s = [v * k for v, k in zip(sig_s, mask, strict=True)]
            current = [v * k for v, k in zip(current, mask, strict=True)]
            ring_amp = [v * k for v, k in zip(ring_amp, mask, strict=True)]
            sig_e = [v * k for v, k in zip(sig_e, mask, strict=True)]
            transit_masked = [v * k for v, k in zip(transit_now, mask, strict=True)]
        else:
            transit_masked = transit_now
        tol, z = self._tol_list, self.z
        arrived = self._arrived_list
        in_tol = (
            all(abs(c) + z * e <= t for c, e, t in zip(current, sig_e, tol, strict=True))
            and all(abs(v) + z * e <= t for v, e, t in zip(settled, sig_s, tol, strict=True))
            and all(e <= t for e, t in zip(sig_s, self._settle_sigma_list, strict=True))
            and all(v + a <= t for v, a, t in zip(transit_masked, ring_amp, arrived, strict=True))
        )
        k = sp.step_sigmas
        significant = any(
            abs(v) > g and abs(v) > k * e
            for v, g, e in zip(settled, self._goal_list, sig_s, strict=True)
        )
        # worth correcting: a significant settled error, or a ringing above the arrival
        # threshold and clearly above its own uncertainty — while nothing is in flight
        worth = (
            not pred.queue_ticks()
            and not any(abs(u - v) > 1e-9 for u, v in zip(sent, executed, strict=True))
            and (significant or self._ringing_clearly(ring_amp))
        )
        if self.tool_mean is None and self.tool_n:
            self.tool_mean = _mean_pose(self.tool_sum / self.tool_n)
        tool_est = tool if self.tool_mean is None else self.tool_mean
        rows = np.array([current, settled, sig_s, sig_e, transit_now, ring_amp])  # one array
        return Estimate(
            error=rows[0],
            settled=rows[1],
            tool2sensor=tool_est,
            desired2sensor=desired,
            samples=self.count,
            in_tol=in_tol,
            in_goal=not significant,
            sigma_settled=rows[2],
            sigma_error=rows[3],
            in_transit=rows[4],
            worth_correcting=worth,
            ringing=rows[5],
        )

    def _ringing_clearly(self, ring_amp: list[float]) -> bool:
        """Some axis rings above the arrival threshold and above twice the 1σ of its
        estimated phasor (:meth:`ringing_sigma`, computed only when the first holds)."""
        above = [a > t for a, t in zip(ring_amp, self._arrived_list, strict=True)]
        if not any(above):
            return False
        sig = self.ringing_sigma().tolist()
        return any(u and a > 2.0 * g for u, a, g in zip(above, ring_amp, sig, strict=True))


_LAG_PRIOR_PER_RINGING = 3.0
"""Prior 1σ of the servo lag's part of the tail at the start, per ``ringing_mm``: the
arm can still be a millimetre behind the end of a fast gross move (dead time and lag
at the end of its deceleration)."""


class _TailModel:
    """The free response of the arm's chain after a gross move, as an error: per axis
    ``[s, q, q̇]``, s the servo lag's deficit (ṡ = −s/τ), q the structural mode's
    relative deflection driven by the base's acceleration s̈ = s/τ²
    (q̈ = −ω²q − 2ζωq̇ − s/τ²); the error's tail is s + q. Transitions in closed form
    (modal: the eigenvalues −1/τ and −ζω ± iω_d), cached per dt (µs)."""

    def __init__(self, tau: float, w: float, z: float) -> None:
        self.tau, self.w, self.z = tau, w, z
        A = np.zeros((3, 3))
        if tau > 0:
            A[0, 0] = -1.0 / tau
        if w > 0:
            A[1, 2] = 1.0
            A[2, 0] = -1.0 / (tau * tau) if tau > 0 else 0.0
            A[2, 1], A[2, 2] = -w * w, -2.0 * z * w
        self.A = A
        # modal form of the active states (lag: 0, mode: 1, 2)
        idx = ([0] if tau > 0 else []) + ([1, 2] if w > 0 else [])
        self._idx = idx
        self.mode_index: int | None = None
        if idx:
            lam, V = np.linalg.eig(A[np.ix_(idx, idx)])
            self._lam, self._V, self._Vinv = lam, V, np.linalg.inv(V)
            up = [i for i, v in enumerate(lam) if v.imag > 0]
            self.mode_index = up[0] if up else None
            H = np.array([1.0, 1.0, 0.0])[idx]  # the error's tail: s + q
            self._HV = H @ V
        self._cache: dict[float, tuple[np.ndarray, np.ndarray, tuple[float, float, float]]] = {}
        # the phasor of the mode's part of a tail x (3, the inactive states' entries 0):
        # c2 · (x · v) · e^{λ dt}; its variance for a covariance P: Σᵢⱼ Pᵢⱼ Re(gᵢ ḡⱼ)
        self._gram: np.ndarray | None = None
        if self.mode_index is not None:
            j = self.mode_index
            self._vinv_j = np.zeros(3, dtype=complex)
            self._vinv_j[idx] = self._Vinv[j]
            self._vinv_list = self._vinv_j.tolist()
            self._c2 = complex(2.0 * self._HV[j])
            self._lam_j = complex(self._lam[j])
            g = self._c2 * self._vinv_j
            self._gram = np.ascontiguousarray(np.outer(g, g.conj()).real.reshape(9))

    @staticmethod
    @functools.cache
    def of(resp: RobotResponse) -> _TailModel:
        """The tail model of a response (servo lag below 0.1 ms: none)."""
        tau = float(resp.servo_lag_s) if resp.servo_lag_s >= 1e-4 else 0.0
        return _TailModel(tau, 2.0 * math.pi * float(resp.mode_hz), float(resp.mode_damping))

    def step(self, dt: float) -> np.ndarray:
        """Transition (3×3) over ``dt`` ≥ 0 seconds."""
        return self._steps(dt)[0]

    def step_t(self, dt: float) -> np.ndarray:
        """The transpose of :meth:`step` (contiguous: ``x @ step_t`` for states (6, 3))."""
        return self._steps(dt)[1]

    def steps_many(self, dts: list[float]) -> np.ndarray:
        """:meth:`step` of many ``dt`` ≥ 0 (s) at once, (N, 3, 3) (not cached)."""
        keys = np.array([round(dt, 6) for dt in dts])
        F = np.zeros((len(keys), 3, 3))
        idx = self._idx
        if idx:
            e = np.exp(np.multiply.outer(keys, self._lam))  # (N, n)
            E = ((self._V[None, :, :] * e[:, None, :]) @ self._Vinv).real
            F[np.ix_(range(len(keys)), idx, idx)] = E
        return F

    def err_weights(self, dt: float) -> tuple[float, float, float]:
        """The weights h (3) with ``tail_err = x · h`` ``dt`` s later for a tail x = [s, q, q̇]
        (the error's tail s + q of :meth:`step`: its first two rows summed)."""
        return self._steps(dt)[2]

    def _steps(self, dt: float) -> tuple[np.ndarray, np.ndarray, tuple[float, float, float]]:
        key = round(dt, 6)
        hit = self._cache.get(key)
        if hit is None:
            F = np.zeros((3, 3))
            idx = self._idx
            if idx:
                E = ((self._V * np.exp(self._lam * key)) @ self._Vinv).real
                F[np.ix_(idx, idx)] = E
            h0, h1, h2 = (F[0] + F[1]).tolist()
            hit = (F, np.ascontiguousarray(F.T), (h0, h1, h2))
            if len(self._cache) < 4096:
                self._cache[key] = hit
        return hit

    def phasor_sigma(self, P: np.ndarray) -> np.ndarray:
        """1σ of :meth:`phasor` at dt = 0 for tail covariances ``P`` (6, 3, 3):
        √(g P gᴴ) with the phasor's gain g (complex, 3), per axis — for a symmetric P
        the real quadratic form ``Σᵢⱼ Pᵢⱼ Re(gᵢ ḡⱼ)`` (one product, precomputed weights)."""
        if self._gram is None:
            return np.zeros(len(P))
        var = P.reshape(len(P), 9) @ self._gram
        return np.sqrt(np.maximum(var, 0.0))

    def phasor(self, x: np.ndarray, dt: float) -> np.ndarray:
        """The mode's part of the tail ``x`` (6, 3) ``dt`` seconds later, as phasors (6)."""
        return np.array(self.phasor_list(x.tolist(), dt))

    def phasor_list(self, rows: list[list[float]], dt: float) -> list[complex]:
        """:meth:`phasor` of tails given as rows (6 × [s, q, q̇]) on Python numbers."""
        if self.mode_index is None:
            return [0j] * len(rows)
        e = self._c2 * cmath.exp(self._lam_j * dt)
        v0, v1, v2 = self._vinv_list
        return [(s_ * v0 + q * v1 + qd * v2) * e for s_, q, qd in rows]


def _mean_pose(summed: np.ndarray) -> np.ndarray:
    """The pose nearest (chordal) to an averaged 4×4 matrix (the rotation of a mean of
    close rotations by one Newton–Schulz step on Python floats, the pose built at once)."""
    (r0, r1, r2, _) = s = summed.tolist()
    rows = near_orthogonal_step([r0[:3], r1[:3], r2[:3]])
    if rows is None:
        return make_transform(nearest_rotation(summed[:3, :3]), summed[:3, 3])
    (a, b, c), (d, e, f), (g, h, i) = rows
    return np.array(
        [[a, b, c, s[0][3]], [d, e, f, s[1][3]], [g, h, i, s[2][3]], [0.0, 0.0, 0.0, 1.0]]
    )


# --- the window estimator (dpc's first loop, the thesis's) -------------------------------


def _grown(window, kind: str, length: int):
    """A longer window holding the frames of ``window`` (oldest first)."""
    out = make_window(kind, length)
    for pose, t in zip(window.poses, window.times, strict=True):
        out.add(pose, float(t))
    return out


class WindowEstimator:
    """A window filter over the frames seen since the robot last consumed an offset
    (see the module docstring). One instance per target."""

    def __init__(
        self,
        filter_spec: FilterSpec,
        wait: WaitSpec,
        tolerance: Tolerance,
        uframe2sensor: np.ndarray,
        target,
        tool_model: str,
        part_model: str | None,
        t0_s: float,
        position_only: bool,
    ) -> None:
        self.f = filter_spec
        self.wait = wait
        self.tolerance = tolerance
        self.uframe2sensor = uframe2sensor
        self.target = target
        self.tool_model = tool_model
        self.part_model = part_model
        self.position_only = position_only
        self.tool_w = make_window(filter_spec.kind, filter_spec.window)
        self.part = (
            _PartWindow(
                filter_spec.kind,
                filter_spec.part_window or filter_spec.window,
                filter_spec.part_jump_mm,
            )
            if target.needs_part
            else None
        )
        # frames exposed before tracking started may be buffered from the gross move
        self.discard_before = t0_s
        self.skip = 0
        self.frames_since = 0
        self.corrected = False
        self.fine = False
        self.near = False

    def commanded(self, t_s: float, offset: np.ndarray) -> None:
        """An offset was sent: the next estimate waits (``wait.strategy``)."""
        self.corrected = True
        self.frames_since = 0
        f = self.f
        if self.near and f.fine_window and not self.fine:
            self.fine = True
            self.tool_w = make_window(f.kind, f.fine_window)

    def restart(self, t_s: float) -> None:
        """The robot consumed the offsets at ``t_s``: frames before are not used
        (``until_consumed``), then ``settle_frames`` are discarded."""
        self.discard_before = t_s
        self.skip = self.wait.settle_frames
        self.tool_w.clear()

    def add(self, frame: Measurement, now_s: float) -> Estimate | None:
        f, tol = self.f, self.tolerance
        if frame.timestamp < self.discard_before:
            return None
        if self.skip > 0:
            self.skip -= 1
            return None
        self.tool_w.add(frame.pose(self.tool_model), frame.timestamp)
        if self.part is not None:
            assert self.part_model is not None
            self.part.add(frame.pose(self.part_model), frame.timestamp)
        self.frames_since += 1
        early = self.fine and f.early_decision > 0
        if not self.tool_w.full and not (early and self.tool_w.count >= f.window):
            return None
        if (
            self.wait.strategy == "fixed"
            and self.corrected
            and self.frames_since < self.wait.fixed_frames
        ):
            return None
        tool_est = self.tool_w.value()
        part_w = self.part.window if self.part is not None else None
        part_est = part_w.value() if part_w is not None else None
        desired = self.target.desired2sensor(part_est)
        err = uframe_error_array(tool_est, desired, self.uframe2sensor)
        if self.position_only:
            err = err * ROTATION_ZERO
        if not np.isfinite(err).all():
            return Estimate(err, err, tool_est, desired, self.tool_w.count, False, False)
        margin = self._noise_margin(part_w)
        goal = (
            tol.goal_position_mm or tol.position_mm,
            tol.goal_orientation_deg or tol.orientation_deg,
        )
        self.near = self._within(err, 2 * tol.position_mm, 2 * tol.orientation_deg, 0.0)
        if self.near and f.fine_window and self.tool_w.length < f.fine_window:
            # near the target one short window is not trusted: grow the window
            # (keeping its frames) and decide on the longer average
            self.fine = True
            self.tool_w = _grown(self.tool_w, f.kind, f.fine_window)
            if f.early_decision <= 0 or self.tool_w.full:
                return None
        if self.fine and f.early_decision > 0 and not self.tool_w.full:
            # sequential decision: clearly inside or clearly outside the band
            se = self._margins(part_w, f.early_decision)
            in_tol = self._within_se(err, tol.position_mm, tol.orientation_deg, se)
            outside = self._outside_se(err, tol.position_mm, tol.orientation_deg, se)
            if not in_tol and not outside:
                return None  # undecided: one more frame
            in_goal = self._within_se(err, *goal, se)
        else:
            in_tol = self._within(err, tol.position_mm, tol.orientation_deg, margin)
            in_goal = self._within(err, *goal, margin)
        return Estimate(err, err, tool_est, desired, self.tool_w.count, in_tol, in_goal)

    # -- helpers ------------------------------------------------------------------------

    def _noise_margin(self, part_w) -> float:
        k = self.tolerance.noise_margin_sigma
        tool_w = self.tool_w
        if k <= 0 or tool_w.count < 2:
            return 0.0
        var = np.square(tool_w.spread_mm()) / tool_w.count
        if part_w is not None and part_w.count >= 2:
            var = var + np.square(part_w.spread_mm()) / part_w.count
        return k * float(np.sqrt(np.max(var)))

    def _margins(self, part_w, confidence: float) -> np.ndarray:
        """Per-axis margins of a one-sided Student-t test on the window means."""
        tool_w = self.tool_w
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
        if self.position_only:
            return bool((a[:3] <= tol_mm).all())
        return bool((a[:3] <= tol_mm).all() and (a[3:] <= tol_deg).all())

    def _outside_se(self, err: np.ndarray, tol_mm: float, tol_deg: float, m: np.ndarray) -> bool:
        a = np.abs(err) - m
        if self.position_only:
            return bool((a[:3] > tol_mm).any())
        return bool((a[:3] > tol_mm).any() or (a[3:] > tol_deg).any())

    def _within(self, err: np.ndarray, tol_mm: float, tol_deg: float, margin_mm: float) -> bool:
        pos_ok = bool((np.abs(err[:3]) + margin_mm <= tol_mm).all())
        if self.position_only:
            return pos_ok
        return pos_ok and bool((np.abs(err[3:]) <= tol_deg).all())
