"""Tracker-rate prediction for a tool moving along a known path.

A 29 Hz tracker with ≈ 50 ms latency sees where the tool *was*; the arm takes another
ITP, its dead time and its servo lag to execute an offset. Between the two the tool
travels 2–6 mm at 20–50 mm/s. The path is known, so most of what the tracker sees is
predictable (uframe, per axis x, y, z mm and w, p, r deg, small angles):

    e(t) = desired − tool = β(t) − L(t) − M(t) + n

- ``L(t)``: the arm's lag behind the commanded path — the commanded path (known in
  advance) through the response model (:class:`dpc.response_model.ArmPredictor`:
  dead time, servo lag, structural mode), minus the path itself;
- ``M(t)``: the arm's response to the offsets sent so far (the same model, with the
  DPM queue's per-ITP limits);
- ``β(t)``: what remains — the robot's kinematic error along the path, its TCP and
  user-frame errors, a part that moved — a smooth function of the position along the
  path, i.e. of time on the schedule;
- ``n``: tracker noise.

Each frame gives ``β = e + L(t_exposure) + M(t_exposure)`` at its *exposure* time; a
weighted line through the last ``window_s`` of them (a local constant-velocity model
of β) is extrapolated to the time an offset sent now takes effect: ``lead_s`` = one
ITP (the queue) + dead time + servo lag (a ramp through a first-order lag arrives
``τ`` late) + half the streaming ramp. The offset to have sent is ``β̂(now + lead)``.
The arm's own lag ``L`` is predicted, not fought: on a line it is along the path (the
tool is on the path, a few ms late) and feeding it back would ask for offsets the arm
cannot follow without ringing.

A cell slower than its response model (more dead time or servo lag) lags the path by
another ``Δτ · ṙ(t)`` (``ṙ``: the arm's velocity along the path as the model predicts
it from the schedule — an arm Δτ slower is the model's arm Δτ later):
the fit would take it for a disturbance along the path, fight it at constant speed
and carry it past the end of a line when the path stops (the tool overshoots by up
to ``Δτ · v``). With ``extra_lag`` the window fit has a third term, ``Δτ · ṙ(t)``
with one ``Δτ`` (s) for all axes, estimated online from the component of β along the
path against the commanded speed, where the speed changes (the ramps: at constant
speed it cannot be told from a constant — nor, on an arc, from the turning tangent —
and the estimate is kept: a ridge towards the previous one) and, like ``L``, excluded
from the offsets — once beyond a deadband (10 ms) that a cell matching its model stays
within.

Input shaping against the structural mode: the first (large) correction at the start
is a ZV-shaped ramp (:func:`dpc.response_model.shaped_increments`); the later ones are
the frame-to-frame change of a smooth estimate, spread as a ramp over one frame
period, so they carry no energy near the mode (10 Hz nominal, above the 29 Hz frames'
changes' content once filtered by the window).
"""

from __future__ import annotations

import math
from collections import deque

import numpy as np

from dpc.response import RobotResponse, TrackerResponse
from dpc.response_model import DPM_MAX_DEG_PER_ITP, DPM_MAX_MM_PER_ITP, ArmPredictor


class PathLag:
    """The predicted lag ``L(t)`` = arm − commanded path (6: mm, deg) of a path whose
    cumulative six-axis command per ITP is ``rows`` (N, 6; row k at ``t0_s + k·itp``).
    The lag depends on the start only through the shift: ``t0_s`` may be set once the
    robot says when the path started (computing it takes ~0.1 s for a long path)."""

    def __init__(
        self, response: RobotResponse, itp_s: float, t0_s: float, rows: np.ndarray
    ) -> None:
        self.itp_s = float(itp_s)
        self.t0_s = float(t0_s)
        rows = np.asarray(rows, dtype=float)
        tail = max(1, math.ceil(_settle_s(response) / itp_s))
        rows = np.vstack([rows, np.repeat(rows[-1:], tail, axis=0)])
        self._rows = rows
        # an ITP starts at t0 + k·T; a command given half an ITP before executes at it
        pred = ArmPredictor(response, itp_s, self.t0_s - itp_s, 1e9, 1e9)
        prev = np.zeros(6)
        lag = np.zeros_like(rows)
        for k, row in enumerate(rows):
            t = self.t0_s + k * itp_s
            pred.command(t - 0.5 * itp_s, row - prev)
            prev = row
            lag[k] = pred.motion_at(t) - row
        self._lag = lag
        # the arm's velocity as the model predicts it (the command through the response:
        # an arm Δτ slower is this arm Δτ later, off by Δτ times this velocity)
        self._vel = np.vstack([np.diff(rows + lag, axis=0) / itp_s, np.zeros((1, 6))])
        cmd_vel = np.diff(rows, axis=0) / itp_s
        speed = np.linalg.norm(cmd_vel[:, :3], axis=1)
        moving = np.flatnonzero(speed > 1e-9)
        direction = np.zeros((len(speed), 3))
        if len(moving):  # where it stands, the direction it leaves or arrived in
            nearest = moving[
                np.clip(np.searchsorted(moving, np.arange(len(speed))), 0, len(moving) - 1)
            ]
            before = moving[
                np.clip(np.searchsorted(moving, np.arange(len(speed)), "right") - 1, 0, None)
            ]
            idx = np.where(np.arange(len(speed)) > moving[-1], before, nearest)
            direction = cmd_vel[idx, :3] / speed[idx, None]
        self._dir = np.vstack([direction, direction[-1:]])
        self._speed = np.concatenate([speed, [0.0]])
        self._off_path = _off_path(rows, lag, back=tail, ahead=max(2, tail // 4))

    def velocity(self, t_s: float) -> np.ndarray:
        """The arm's velocity along the path as the model predicts it (the commanded
        velocity ``ṙ`` through the response; 6: mm/s, deg/s) at clock time ``t_s``
        (zero before the path and once it has settled after its end)."""
        x = (t_s - self.t0_s) / self.itp_s - 0.5  # a difference of rows: mid-ITP
        if x <= -0.5 or x >= len(self._vel) - 1:
            return np.zeros(6)
        i = min(max(math.floor(x), 0), len(self._vel) - 2)
        f = min(max(x - i, 0.0), 1.0)
        return self._vel[i] * (1.0 - f) + self._vel[i + 1] * f

    def direction(self, t_s: float) -> np.ndarray:
        """The unit direction of the commanded motion at ``t_s`` (3; standing at the
        start or the end: the direction it leaves or arrived in)."""
        return self._dir[self._index(t_s)].copy()

    def commanded_speed(self, t_s: float) -> float:
        """The commanded tool speed (mm/s) at ``t_s`` (0 before and after the path)."""
        x = (t_s - self.t0_s) / self.itp_s - 0.5
        return 0.0 if x <= -0.5 else float(self._speed[self._index(t_s)])

    def _index(self, t_s: float) -> int:
        x = (t_s - self.t0_s) / self.itp_s - 0.5
        return min(max(round(x), 0), len(self._dir) - 1)

    def at(self, t_s: float) -> np.ndarray:
        """``L`` at clock time ``t_s`` (zero before the path; held after its end)."""
        return self._interp(self._lag, t_s)

    def off_path(self, t_s: float) -> np.ndarray:
        """``D``: the part of the lag that is not a delay along the path (6: mm, deg) at
        clock time ``t_s`` — the model arm minus the commanded path at the point of it
        closest to the arm (zero before the path). On a line it is zero (the lag is
        along it); on an arc the arm cuts inside by ≈ r·(ωτ)²/2, and where the turn rate
        changes (a tangent tool at a join) its orientation lags otherwise than its
        position: both are geometric deviations from the path, which the offsets can
        take out ahead (the delay along the path they leave alone)."""
        return self._interp(self._off_path, t_s)

    def _interp(self, table: np.ndarray, t_s: float) -> np.ndarray:
        x = (t_s - self.t0_s) / self.itp_s
        if x <= 0.0:
            return np.zeros(6) if x < -1e-9 else table[0].copy()
        i = min(int(x), len(table) - 2)
        f = min(x - i, 1.0)
        return table[i] * (1.0 - f) + table[i + 1] * f


def _off_path(rows: np.ndarray, lag: np.ndarray, back: int, ahead: int) -> np.ndarray:
    """Per row, the model arm (``rows + lag``) minus the commanded path (the polyline of
    ``rows``) at its point closest to the arm's position, searched from ``back`` rows
    behind to ``ahead`` rows ahead (the arm lags; a seam where the path returns to an
    earlier point stays out of reach). (N, 6), mm and deg."""
    arm = rows + lag
    n = len(rows)
    pos = rows[:, :3]
    idx = np.arange(n)
    cand = np.clip(idx[:, None] + np.arange(-back, ahead + 1)[None, :], 0, n - 1)
    d2 = np.sum((pos[cand] - arm[:, None, :3]) ** 2, axis=2)
    j = cand[idx, np.argmin(d2, axis=1)]
    best = rows[j].copy()
    best_d2 = np.sum((pos[j] - arm[:, :3]) ** 2, axis=1)
    for a, b in ((np.maximum(j - 1, 0), j), (j, np.minimum(j + 1, n - 1))):
        seg = pos[b] - pos[a]
        l2 = np.sum(seg * seg, axis=1)
        f = np.where(
            l2 > 1e-18, np.sum((arm[:, :3] - pos[a]) * seg, axis=1) / np.maximum(l2, 1e-18), 0.0
        )
        f = np.clip(f, 0.0, 1.0)[:, None]
        q = rows[a] * (1.0 - f) + rows[b] * f
        qd2 = np.sum((q[:, :3] - arm[:, :3]) ** 2, axis=1)
        better = qd2 < best_d2
        best[better], best_d2[better] = q[better], qd2[better]
    return arm - best


def _settle_s(response: RobotResponse) -> float:
    t = response.dead_time_s + 10.0 * response.servo_lag_s
    if response.mode_hz > 0:
        t += 3.0 / max(response.mode_damping * 2.0 * math.pi * response.mode_hz, 0.5)
    return t + 0.05


class PathPredictor:
    """Latency-compensated estimate of the offset a tool on a known path needs (see the
    module docstring). Times are job clock times (s); six-axis values uframe mm/deg."""

    def __init__(
        self,
        robot_response: RobotResponse,
        tracker_response: TrackerResponse,
        itp_s: float,
        t0_s: float,
        lag: PathLag | None,
        *,
        frame_period_s: float = 1.0 / 29.0,
        window_s: float = 0.7,
        max_mm_per_itp: float = DPM_MAX_MM_PER_ITP,
        max_deg_per_itp: float = DPM_MAX_DEG_PER_ITP,
        extra_lag: bool = False,
        extra_lag_prior: float = 50.0,
    ) -> None:
        self.response = robot_response
        self.tracker = tracker_response
        self.itp_s = float(itp_s)
        self.window_s = float(window_s)
        self.frame_period_s = float(frame_period_s)
        self.arm = ArmPredictor(robot_response, itp_s, t0_s, max_mm_per_itp, max_deg_per_itp)
        self.lag = lag
        self.lead_s = (
            self.itp_s
            + robot_response.dead_time_s
            + robot_response.servo_lag_s
            + 0.5 * self.frame_period_s
        )
        """How far ahead of now an offset sent now takes effect (s)."""
        self._obs: deque[tuple[float, np.ndarray, np.ndarray]] = deque()
        self.extra_lag = bool(extra_lag and lag is not None)
        self.extra_lag_prior = float(extra_lag_prior)
        """Ridge weight of the previous Δτ ((mm/s)²: a window whose detrended commanded
        speed carries less than this, summed over its frames, moves the estimate little)."""
        self.extra_lag_s = 0.0
        """Δτ: the arm's lag beyond the model's, estimated (s; with ``extra_lag``)."""
        self.extra_lag_deadband_s = 0.010
        """Estimates within ± this are taken as 0 (the model right): on cells that match
        their model the estimate stays within ±6 ms (ringing and the first correction
        near the ramps), and a wrong small Δτ costs more on an arc than it gains."""

    @property
    def extra_lag_used_s(self) -> float:
        """The Δτ taken out of the estimate (s): :attr:`extra_lag_s` beyond the deadband."""
        d = self.extra_lag_s
        return d if self.extra_lag and abs(d) >= self.extra_lag_deadband_s else 0.0

    @property
    def sent(self) -> np.ndarray:
        """Every offset commanded so far (6)."""
        return self.arm.sent.copy()

    def command(self, t_s: float, offset: np.ndarray) -> None:
        """An offset sent to the robot at ``t_s``."""
        self.arm.command(t_s, np.asarray(offset, dtype=float))

    def disturbance(self, t_exposure_s: float, error: np.ndarray) -> np.ndarray:
        """β at a frame's exposure: its error (desired − tool) plus the predicted lag and
        the predicted response to the offsets."""
        b = np.asarray(error, dtype=float) + self.arm.motion_at(t_exposure_s)
        if self.lag is not None:
            b = b + self.lag.at(t_exposure_s)
        return b

    def add(self, t_exposure_s: float, error: np.ndarray) -> np.ndarray:
        """Add a frame's error (desired − tool, 6) exposed at ``t_exposure_s``; returns its β."""
        b = self.disturbance(t_exposure_s, error)
        v = np.zeros(10)
        if self.extra_lag and self.lag is not None:
            v = np.concatenate(
                [
                    self.lag.velocity(t_exposure_s),
                    self.lag.direction(t_exposure_s),
                    [self.lag.commanded_speed(t_exposure_s)],
                ]
            )
        self._obs.append((float(t_exposure_s), b, v))
        while self._obs and self._obs[0][0] < t_exposure_s - self.window_s:
            self._obs.popleft()
        if self.extra_lag:
            self._update_extra_lag()
        return b

    def _window(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Exposure times, β (6) and the model arm's velocity (6), the direction of
        motion (3) and the commanded speed (1) of the frames in the window."""
        t = np.array([o[0] for o in self._obs])
        B = np.array([o[1] for o in self._obs])
        V = np.array([o[2] for o in self._obs])
        return t, B, V

    def _update_extra_lag(self) -> None:
        """Δτ from the window: the least-squares ``Δτ`` of ``β·u ≈ a + b·t + Δτ·v`` (the
        component along the direction of motion ``u`` against the commanded speed
        ``v``), with a ridge towards the previous estimate; only while the window's
        change of speed lies in its middle half."""
        t, B, V = self._window()
        if len(t) < 8:
            return
        cmd = V[:, 9]
        changing = np.flatnonzero(np.abs(np.diff(cmd)) > 1e-6 * max(1.0, float(cmd.max())))
        edge = len(t) // 4
        if not len(changing) or changing[0] < edge or changing[-1] + 1 > len(t) - 1 - edge:
            # no change of speed, or one at the window's edge, where the line fit gives a
            # frame or two all the leverage: keep the estimate
            return
        dt = t - t.mean()
        den = float(dt @ dt)

        def detrend(x: np.ndarray) -> np.ndarray:
            x = x - x.mean()
            return x - dt * (dt @ x) / den if den > 0 else x

        u = V[:, 6:9]
        along = detrend(np.einsum("ij,ij->i", B[:, :3], u))
        speed = detrend(np.einsum("ij,ij->i", V[:, :3], u))  # the model arm's, along u
        lam = self.extra_lag_prior
        tau = (lam * self.extra_lag_s + float(speed @ along)) / (float(speed @ speed) + lam)
        self.extra_lag_s = float(np.clip(tau, -0.1, 0.25))

    def estimate(self, t_s: float) -> np.ndarray:
        """β̂ at clock time ``t_s`` from the window (a line through it; a constant with
        fewer than 3 frames or a window spanning less than two frame periods); with
        ``extra_lag`` the window without the estimated ``Δτ · ṙ``."""
        if not self._obs:
            return np.zeros(6)
        t, B, V = self._window()
        if self.extra_lag_used_s:
            B = B - self.extra_lag_used_s * V[:, :6]
        if len(t) < 3 or t[-1] - t[0] < 2.0 * self.frame_period_s:
            return B.mean(axis=0)
        tc = t.mean()
        dt = t - tc
        slope = (dt @ (B - B.mean(axis=0))) / float(dt @ dt)
        return B.mean(axis=0) + slope * (t_s - tc)

    def off_path(self, t_s: float) -> np.ndarray:
        """The model arm's deviation from the path at ``t_s`` (6;
        :meth:`PathLag.off_path`; zero without a lag model)."""
        return np.zeros(6) if self.lag is None else self.lag.off_path(t_s)

    def target(self, now_s: float) -> np.ndarray:
        """The total offset (6) to have commanded at ``now_s``: β̂(now + lead)."""
        return self.estimate(now_s + self.lead_s)

    def predicted_error(self, t_s: float) -> np.ndarray:
        """The error (desired − tool) the model expects at ``t_s`` from the estimate and
        the offsets sent: β̂ − L − M."""
        e = self.estimate(t_s) - self.arm.motion_at(t_s)
        if self.lag is not None:
            e = e - self.lag.at(t_s)
            if self.extra_lag_used_s:
                e = e + self.extra_lag_used_s * self.lag.velocity(t_s)
        return e
