"""Predicting where the arm is from the offsets commanded to it (the estimator's plant).

:class:`ArmPredictor` replays, per interpolation period (ITP) of the robot, what the
controller does with the offsets the loop sent (a DPM-like queue executing at most
``max_mm_per_itp`` of the linear and ``max_deg_per_itp`` of the rotational offset per
ITP) and what the arm does with that command, through a :class:`dpc.response.RobotResponse`:

* dead time ``dead_time_s`` (whole ITPs: the offset is taken at an ITP boundary),
* a first-order servo lag ``servo_lag_s``,
* one structural mode (``mode_hz``, ``mode_damping``) excited by the acceleration
  of the lagged command: the relative coordinate ``q`` of a base-excited
  oscillator, ``q̈ + 2ζω q̇ + ω² q = −ÿ``, arm = ``y + q``.

The command is taken as linear within an ITP (the servo interpolates), so its
velocity is piecewise constant and the LTI system above is discretised exactly
(matrix exponential, zero-order hold on the velocity). Backlash is not predicted
(it is a non-linearity the estimator treats as model error). Six axes (x, y, z mm;
w, p, r deg in uframe, small angles) share the model.

:func:`shaper` gives the input shaper that cancels the mode's residual vibration
(ZV, or ZVD for robustness to a wrong mode frequency): the correction is sent in
pieces at ITP-aligned delays, each piece small enough to be executed before the
next one starts so that the pieces superpose linearly.
"""

from __future__ import annotations

import math
from collections import deque

import numpy as np
from scipy.linalg import expm

from dpc.response import RobotResponse

DPM_MAX_MM_PER_ITP = 0.2
"""Fanuc DPM: largest linear offset executed per ITP (mm)."""
DPM_MAX_DEG_PER_ITP = 0.05
"""Largest rotation executed per ITP (deg) of the simulated cell."""

_MIN_LAG_S = 1e-4  # a servo lag of 0 is modelled as this (keeps the system proper)


def _discretise(resp: RobotResponse, itp_s: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(A, B, C) of the ITP-discretised model: state [c, y, q, q̇], input the command
    velocity over the next ITP, output arm = y + q (per axis)."""
    tau = max(resp.servo_lag_s, _MIN_LAG_S)
    w = 2.0 * math.pi * resp.mode_hz
    z = resp.mode_damping
    # states: c (command), y (lagged), q, qd (mode); input v = ċ
    A = np.zeros((4, 4))
    B = np.zeros(4)
    A[0, :] = 0.0
    B[0] = 1.0
    A[1, 0], A[1, 1] = 1.0 / tau, -1.0 / tau
    if w > 0.0:
        # ÿ = (v − ẏ)/τ = (v − (c − y)/τ)/τ ; q̈ = −2ζω q̇ − ω² q − ÿ
        A[2, 3] = 1.0
        A[3, 0], A[3, 1] = 1.0 / tau**2, -1.0 / tau**2
        A[3, 2], A[3, 3] = -(w**2), -2.0 * z * w
        B[3] = -1.0 / tau
    M = np.zeros((5, 5))
    M[:4, :4] = A * itp_s
    M[:4, 4] = B * itp_s
    E = expm(M)
    C = np.array([0.0, 1.0, 1.0, 0.0])
    return E[:4, :4], E[:4, 4], C


class ArmPredictor:
    """The arm's predicted motion (uframe, mm/deg, relative to where tracking started)
    from the offsets commanded since ``t0_s`` (see the module docstring)."""

    def __init__(
        self,
        response: RobotResponse,
        itp_s: float,
        t0_s: float,
        max_mm_per_itp: float = DPM_MAX_MM_PER_ITP,
        max_deg_per_itp: float = DPM_MAX_DEG_PER_ITP,
    ) -> None:
        self.response = response
        self.itp_s = float(itp_s)
        self._A, self._B, self._C = _discretise(response, self.itp_s)
        self._delay = round(response.dead_time_s / self.itp_s)
        self._max_mm = float(max_mm_per_itp)
        self._max_deg = float(max_deg_per_itp)
        self._x = np.zeros((4, 6))  # model state per axis
        self._queue = np.zeros(6)  # commanded, not yet executed by the interpolator
        self._inflight: deque[np.ndarray] = deque([np.zeros(6)] * self._delay)
        self.sent = np.zeros(6)
        """Every offset commanded so far (mm ×3, deg ×3)."""
        self._k = math.ceil(t0_s / self.itp_s - 1e-9)  # next ITP boundary index
        self._times = [self._k * self.itp_s]
        self._arm = [np.zeros(6)]
        self._executed = [np.zeros(6)]

    def command(self, t_s: float, offset: np.ndarray) -> None:
        """An offset (6: mm, deg) sent at ``t_s``: executed from the next ITP boundary."""
        self.advance(t_s)
        off = np.asarray(offset, dtype=float)
        self._queue = self._queue + off
        self.sent = self.sent + off

    def _tick(self) -> None:
        step = np.zeros(6)
        lin, rot = self._queue[:3], self._queue[3:]
        n = float(np.linalg.norm(lin))
        step[:3] = lin if n <= self._max_mm else lin * (self._max_mm / n)
        r = float(np.linalg.norm(rot))
        step[3:] = rot if r <= self._max_deg else rot * (self._max_deg / r)
        self._queue = self._queue - step
        self._inflight.append(step)
        taken = self._inflight.popleft()
        v = taken / self.itp_s
        self._x = self._A @ self._x + np.outer(self._B, v)
        self._k += 1
        self._times.append(self._k * self.itp_s)
        self._arm.append(self._C @ self._x)
        self._executed.append(self._executed[-1] + step)

    def advance(self, t_s: float) -> None:
        """Simulate every ITP boundary up to ``t_s``."""
        while self._k * self.itp_s <= t_s + 1e-12:
            self._tick()

    def motion_at(self, t_s: float) -> np.ndarray:
        """Predicted arm displacement at ``t_s`` (6: mm, deg), linear between ITPs."""
        self.advance(t_s)
        return self._interp(self._arm, t_s)

    def _interp(self, series: list[np.ndarray], t_s: float) -> np.ndarray:
        times = self._times
        if t_s <= times[0]:
            return series[0].copy()
        i = int((t_s - times[0]) / self.itp_s)
        i = min(max(i, 0), len(times) - 2)
        f = (t_s - times[i]) / self.itp_s
        f = min(max(f, 0.0), 1.0)
        return series[i] * (1.0 - f) + series[i + 1] * f

    def executed_at(self, t_s: float) -> np.ndarray:
        """What the interpolator had executed by ``t_s`` (6: mm, deg), linear between ITPs."""
        self.advance(t_s)
        return self._interp(self._executed, t_s)

    def in_transit(self, t_s: float) -> np.ndarray:
        """|commanded − predicted arm| per axis at ``t_s``: motion still to come (6)."""
        return np.abs(self.sent - self.motion_at(t_s))

    def queue_ticks(self) -> int:
        """ITPs the interpolator still needs for what is queued."""
        lin = float(np.linalg.norm(self._queue[:3])) / self._max_mm
        rot = float(np.linalg.norm(self._queue[3:])) / self._max_deg
        return math.ceil(max(lin, rot) - 1e-9)


def shaped_increments(
    response: RobotResponse,
    itp_s: float,
    kind: str,
    correction: np.ndarray,
    max_mm_per_itp: float = DPM_MAX_MM_PER_ITP,
    max_deg_per_itp: float = DPM_MAX_DEG_PER_ITP,
) -> np.ndarray:
    """A correction (6: mm, deg) as the offsets to send one per ITP, (N, 6), whose sum
    is the correction: a ramp at (95 % of) the DPM rate limit, convolved with the input
    shaper ``kind`` of the response's mode — 'zv' (two impulses half a damped period
    apart), 'zvd' (three; robust to ±20 % in the mode frequency) or 'none'. Each ITP's
    offset is within the per-ITP limits, so the interpolator executes it whole in the
    ITP after it is sent and the shaped command reaches the servo unchanged."""
    c = np.asarray(correction, dtype=float)
    rate_mm = 0.95 * max_mm_per_itp / itp_s
    rate_deg = 0.95 * max_deg_per_itp / itp_s
    ramp_s = max(
        float(np.linalg.norm(c[:3])) / rate_mm, float(np.linalg.norm(c[3:])) / rate_deg, itp_s
    )
    if kind == "none" or response.mode_hz <= 0.0:
        delays, weights = [0.0], [1.0]
    else:
        z = response.mode_damping
        half = 0.5 / (response.mode_hz * math.sqrt(1.0 - z * z))
        K = math.exp(-z * math.pi / math.sqrt(1.0 - z * z))
        raw = [1.0, K] if kind == "zv" else [1.0, 2.0 * K, K * K]
        delays = [i * half for i in range(len(raw))]
        weights = [a / sum(raw) for a in raw]
    n = max(1, math.ceil((ramp_s + delays[-1]) / itp_s - 1e-9))
    t = np.arange(n + 1) * itp_s
    profile = sum(
        w * np.clip((t - d) / ramp_s, 0.0, 1.0) for w, d in zip(weights, delays, strict=True)
    )
    profile[-1] = 1.0
    return np.outer(np.diff(profile), c)
