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

import numpy as np

from dpc.response import RobotResponse

DPM_MAX_MM_PER_ITP = 0.2
"""Fanuc DPM: largest linear offset executed per ITP (mm)."""
DPM_MAX_DEG_PER_ITP = 0.05
"""Largest rotation executed per ITP (deg) of the simulated cell."""

_MIN_LAG_S = 1e-4  # a servo lag of 0 is modelled as this (keeps the system proper)


def _chain(resp: RobotResponse) -> tuple[np.ndarray, np.ndarray, np.ndarray, float]:
    """(A, B, C, D) of servo lag then mode, ``(2ζω s + ω²)/(s² + 2ζω s + ω²)``, in series
    (per axis; input the command, output the arm)."""
    blocks = []
    if resp.servo_lag_s > 0.0:
        tau = resp.servo_lag_s
        blocks.append((np.array([[-1.0 / tau]]), np.array([1.0 / tau]), np.array([1.0]), 0.0))
    if resp.mode_hz > 0.0:
        w, z = 2.0 * math.pi * resp.mode_hz, resp.mode_damping
        blocks.append(
            (
                np.array([[0.0, 1.0], [-w * w, -2.0 * z * w]]),
                np.array([0.0, 1.0]),
                np.array([w * w, 2.0 * z * w]),
                0.0,
            )
        )
    A, B, C, D = np.zeros((0, 0)), np.zeros(0), np.zeros(0), 1.0
    for A2, B2, C2, D2 in blocks:
        n1, n2 = A.shape[0], A2.shape[0]
        A = np.block([[A, np.zeros((n1, n2))], [np.outer(B2, C), A2]])
        B = np.concatenate([B, B2 * D])
        C = np.concatenate([D2 * C, C2])
        D = D2 * D
    return A, B, C, D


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
        self.itp_s = T = float(itp_s)
        A, B, self._C, self._D = _chain(response)
        n = A.shape[0]
        M = np.zeros((n + 1, n + 1))
        M[:n, :n], M[:n, n] = A * T, B * T
        from scipy.linalg import expm  # lazily: `dpc --help` must not load scipy

        E = expm(M)
        self._phi, self._gamma = E[:n, :n], E[:n, n]
        self._dead = float(response.dead_time_s)
        self._max_mm = float(max_mm_per_itp)
        self._max_deg = float(max_deg_per_itp)
        self._x = np.zeros((n, 6))  # chain state per axis
        self._queue = np.zeros(6)  # commanded, not yet executed by the interpolator
        self._cmd = np.zeros(6)  # executed by the interpolator (cumulative)
        self.sent = np.zeros(6)
        """Every offset commanded so far (mm ×3, deg ×3)."""
        self._k = math.floor(t0_s / T + 1e-9) + 1  # the next ITP to execute
        self._times = [self._k * T]
        self._arm = [np.zeros(6)]
        self._executed = [np.zeros(6)]

    def command(self, t_s: float, offset: np.ndarray) -> None:
        """An offset (6: mm, deg) sent at ``t_s``: executed from the next ITP on."""
        self.advance(t_s)
        off = np.asarray(offset, dtype=float)
        self._queue = self._queue + off
        self.sent = self.sent + off

    def _tick(self) -> None:
        lin, rot = self._queue[:3], self._queue[3:]
        step = np.zeros(6)
        n = float(np.linalg.norm(lin))
        step[:3] = lin if n <= self._max_mm else lin * (self._max_mm / n)
        r = float(np.linalg.norm(rot))
        step[3:] = rot if r <= self._max_deg else rot * (self._max_deg / r)
        self._queue = self._queue - step
        self._cmd = self._cmd + step
        # the command of ITP k is held over [kT, (k+1)T); the arm follows it d later
        arm_start = self._C @ self._x + self._D * self._cmd
        self._x = self._phi @ self._x + np.outer(self._gamma, self._cmd)
        t = self._k * self.itp_s
        self._times[-1] = t
        self._arm[-1] = arm_start
        self._executed[-1] = self._cmd.copy()
        self._k += 1
        self._times.append(self._k * self.itp_s)
        self._arm.append(self._C @ self._x + self._D * self._cmd)
        self._executed.append(self._cmd.copy())

    def advance(self, t_s: float) -> None:
        """Simulate every ITP that starts (in arm time, dead time included) by ``t_s``."""
        while self._k * self.itp_s <= t_s + 1e-12:
            self._tick()

    def motion_at(self, t_s: float) -> np.ndarray:
        """Predicted arm displacement at ``t_s`` (6: mm, deg), linear within an ITP."""
        self.advance(t_s)
        return self._interp(self._arm, t_s - self._dead)

    def executed_at(self, t_s: float) -> np.ndarray:
        """What the interpolator had executed by ``t_s`` (6: mm, deg)."""
        self.advance(t_s)
        return self._interp(self._executed, t_s)

    def _interp(self, series: list[np.ndarray], t_s: float) -> np.ndarray:
        times = self._times
        if t_s < times[0]:
            return np.zeros(6)
        i = int((t_s - times[0]) / self.itp_s)
        i = min(max(i, 0), len(times) - 2)
        f = min(max((t_s - times[i]) / self.itp_s, 0.0), 1.0)
        return series[i] * (1.0 - f) + series[i + 1] * f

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


def cancelling_increments(
    response: RobotResponse,
    itp_s: float,
    t_s: float,
    correction: np.ndarray,
    ringing: np.ndarray,
    max_mm_per_itp: float = DPM_MAX_MM_PER_ITP,
    max_deg_per_itp: float = DPM_MAX_DEG_PER_ITP,
) -> np.ndarray:
    """A correction (6: mm, deg) sent from ``t_s`` as per-ITP offsets (N, 6) that leave
    the arm at rest: three ramps a quarter of a damped period apart whose sizes (per axis,
    summing to the correction) are solved so that the ringing they excite cancels the
    ringing ``ringing`` already present (complex phasors at ``t_s``, see
    :meth:`dpc.estimator.KalmanEstimator.ringing`; zeros: a plain vibration-free move).
    The ramps' speed keeps every ITP within the per-ITP limits."""
    c = np.asarray(correction, dtype=float)
    if response.mode_hz <= 0.0:
        return shaped_increments(response, itp_s, "none", c, max_mm_per_itp, max_deg_per_itp)
    z = response.mode_damping
    w = 2.0 * math.pi * response.mode_hz
    wd = w * math.sqrt(1.0 - z * z)
    p = complex(-z * w, wd)
    half = math.pi / wd
    delays = np.array([0.0, 0.5 * half, half])  # phases 0°, 90°, 180°: any ringing can be cancelled
    tail = np.asarray(ringing, dtype=complex)
    parts = []
    for group, limit in ((slice(0, 3), max_mm_per_itp), (slice(3, 6), max_deg_per_itp)):
        rate = 0.95 * limit / itp_s

        def speed_s(a: np.ndarray, rate: float = rate) -> float:
            return float(np.linalg.norm(np.abs(a).sum(axis=0))) / rate

        cg, tg = c[group], tail[group]
        # the ramp is as fast as the correction allows (at least 3 ITPs); a ringing too
        # large to cancel at that speed is cancelled in part (halved until it fits)
        ramp_s = max(float(np.linalg.norm(cg)) / rate, 3 * itp_s)
        n = max(1, math.ceil((ramp_s + delays[-1]) / itp_s - 1e-9))
        phi0, t_ref = _unit_ramp_phasor(response, itp_s, t_s, ramp_s, n)
        phi = phi0 * np.exp(-p * delays)
        M = np.vstack([phi.real, phi.imag, np.ones(3)])
        target = tg * np.exp(p * (t_ref - t_s))
        a_move = np.linalg.solve(M, np.vstack([np.zeros(3), np.zeros(3), cg]))
        a_cancel = np.linalg.solve(M, np.vstack([-target.real, -target.imag, np.zeros(3)]))
        a = a_move
        for f in (1.0, 0.5, 0.25, 0.125):
            trial = a_move + f * a_cancel
            if speed_s(trial) <= ramp_s * 1.0001:
                a = trial
                break
        t = np.arange(n + 1) * itp_s
        prof = np.clip((t[:, None] - delays[None, :]) / ramp_s, 0.0, 1.0)  # (n+1, 3)
        P = prof @ a
        P[-1] = a.sum(axis=0)
        parts.append(np.diff(P, axis=0))
    n = max(len(q) for q in parts)
    out = np.zeros((n, 6))
    out[: len(parts[0]), :3] = parts[0]
    out[: len(parts[1]), 3:] = parts[1]
    return out


def _unit_ramp_phasor(
    response: RobotResponse, itp_s: float, t_s: float, ramp_s: float, n: int
) -> tuple[complex, float]:
    """The ringing phasor (at the returned reference time) a unit ramp of ``ramp_s``
    sent per ITP from ``t_s`` leaves on one axis."""
    pred = ArmPredictor(response, itp_s, t_s, 1e9, 1e9)
    t = np.arange(n + 1) * itp_s
    prof = np.clip(t / ramp_s, 0.0, 1.0)
    prof[-1] = 1.0
    for k, d in enumerate(np.diff(prof)):
        pred.command(t_s + k * itp_s, np.array([d, 0, 0, 0, 0, 0]))
    t_ref = t_s + (n + 1) * itp_s + response.dead_time_s + 8.0 * max(response.servo_lag_s, itp_s)
    h = 1e-3
    q = pred.motion_at(t_ref)[0] - 1.0
    qd = (pred.motion_at(t_ref + h)[0] - pred.motion_at(t_ref - h)[0]) / (2 * h)
    z = response.mode_damping
    w = 2.0 * math.pi * response.mode_hz
    wd = w * math.sqrt(1.0 - z * z)
    return complex(q, -(qd + z * w * q) / wd), t_ref
