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

The interpolator's output is held per ITP and the chain is discretised exactly for
that zero-order hold (:class:`ResponseChain`: matrix exponential; the simulated cell's
physics, ``dpc_sim.dynamics``, is built on the same class); between ITP boundaries the
prediction is interpolated linearly. Backlash is not predicted
(it is a non-linearity the estimator treats as model error). Six axes (x, y, z mm;
w, p, r deg in uframe, small angles) share the model.

:func:`shaper` gives the input shaper that cancels the mode's residual vibration
(ZV, or ZVD for robustness to a wrong mode frequency): the correction is sent in
pieces at ITP-aligned delays, each piece small enough to be executed before the
next one starts so that the pieces superpose linearly.
"""

from __future__ import annotations

import cmath
import copy
import functools
import math

import numpy as np

from dpc.response import RobotResponse

DPM_MAX_MM_PER_ITP = 0.2
"""Fanuc DPM: largest linear offset executed per ITP (mm)."""
DPM_MAX_DEG_PER_ITP = 0.05
"""Largest rotation executed per ITP (deg) of the simulated cell."""
_BATCH_TICKS = 3
"""ITPs with nothing queued from which :meth:`ArmPredictor.advance` steps in one batch."""
_BATCH_MAX = 32
"""ITPs of one such batch at most (the stacked powers are cached per batch length)."""


class ResponseChain:
    """The linear part of the chain (servo lag and mode, no dead time, no play) as a
    continuous state space ``ẋ = A x + B u``, ``y = C x + D u`` per axis, and its exact
    zero-order-hold discretisation."""

    def __init__(self, response: RobotResponse, itp_s: float) -> None:
        self.response = response
        self.itp_s = float(itp_s)
        self.dead_time_s = float(response.dead_time_s)
        tau = float(response.servo_lag_s)
        w = 2.0 * math.pi * float(response.mode_hz)
        z = float(response.mode_damping)
        blocks: list[tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]] = []
        if tau > 0.0:
            blocks.append(
                (
                    np.array([[-1.0 / tau]]),
                    np.array([[1.0 / tau]]),
                    np.array([[1.0]]),
                    np.zeros((1, 1)),
                )
            )
        if w > 0.0:
            # controllable canonical form of (2ζω s + ω²) / (s² + 2ζω s + ω²)
            blocks.append(
                (
                    np.array([[0.0, 1.0], [-w * w, -2.0 * z * w]]),
                    np.array([[0.0], [1.0]]),
                    np.array([[w * w, 2.0 * z * w]]),
                    np.zeros((1, 1)),
                )
            )
        A = np.zeros((0, 0))
        B = np.zeros((0, 1))
        C = np.zeros((1, 0))
        D = np.ones((1, 1))
        for A2, B2, C2, D2 in blocks:  # series connection: (A,B,C,D) then (A2,B2,C2,D2)
            n1, n2 = A.shape[0], A2.shape[0]
            A = np.block([[A, np.zeros((n1, n2))], [B2 @ C, A2]])
            B = np.vstack([B, B2 @ D])
            C = np.hstack([D2 @ C, C2])
            D = D2 @ D
        self.A, self.B, self.C, self.D = A, B, C, D
        self.order = A.shape[0]
        self._free_stacks: dict[int, tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]] = {}
        # Φ, Γ (`phi`, `gamma`) on first use: scipy.linalg takes ~0.4 s to import, and a
        # chain built with a device in check mode (`dpc validate`) never steps
        # state at rest for a unit input: A x + B = 0 (A is Hurwitz: τ > 0, ω > 0, ζ ≥ 0)
        self.x_rest = np.linalg.solve(A, -B[:, 0]) if self.order else np.zeros(0)
        # modal form for the closed-form hold over any time (distinct eigenvalues:
        # −1/τ is real, the mode's pair is complex for ζ < 1)
        self.mode_index: int | None = None
        """Index of the mode's eigenvalue with ω_d > 0 in ``lam`` (None without a mode)."""
        if self.order:
            self._lam, self._V = np.linalg.eig(A)
            self._Vinv = np.linalg.inv(self._V)
            self.lam, self.Vinv = self._lam, self._Vinv
            self.CV = self.C[0] @ self._V
            up = [i for i, v in enumerate(self._lam) if v.imag > 0]
            self.mode_index = up[0] if up else None
            if self.mode_index is not None:
                j = self.mode_index
                self.ringing_terms = (
                    self._Vinv[j].tolist(),
                    self.x_rest.tolist(),
                    complex(2.0 * self.CV[j]),
                    complex(self._lam[j]),
                )
                """(V⁻¹)ⱼ, x_rest, 2 (C V)ⱼ, λⱼ of the mode (Python numbers)."""

    @staticmethod
    @functools.lru_cache(maxsize=64)
    def of(response: RobotResponse, itp_s: float) -> ResponseChain:
        """A shared (cached) chain of ``response`` at ``itp_s``: treat it as read-only."""
        return ResponseChain(response, itp_s)

    @functools.cached_property
    def _itp_step(self) -> tuple[np.ndarray, np.ndarray]:
        return self.step_matrices(self.itp_s)

    @property
    def phi(self) -> np.ndarray:
        """Φ of one ITP's zero-order-hold step (``x ← Φ x + Γ u``)."""
        return self._itp_step[0]

    @property
    def gamma(self) -> np.ndarray:
        """Γ of one ITP's zero-order-hold step (``x ← Φ x + Γ u``)."""
        return self._itp_step[1]

    def step_matrices(self, h_s: float) -> tuple[np.ndarray, np.ndarray]:
        """(Φ, Γ) of a zero-order-hold step of ``h_s`` seconds: ``x ← Φ x + Γ u``."""
        from scipy.linalg import expm  # here: `dpc --help` imports this module, not scipy

        n = self.order
        M = np.zeros((n + 1, n + 1))
        M[:n, :n] = self.A
        M[:n, n:] = self.B
        E = expm(M * h_s)
        return E[:n, :n], E[:n, n]

    def output(self, x: np.ndarray, u: np.ndarray) -> np.ndarray:
        """``C x + D u`` for a state of shape (n, axes) and inputs of shape (axes,)."""
        return self.C[0] @ x + self.D[0, 0] * u

    def propagate(self, x: np.ndarray, u: np.ndarray, h_s: float) -> np.ndarray:
        """The state ``h_s`` ≥ 0 seconds after ``x`` with the input ``u`` held (exact:
        ``e^{Ah}(x − x_rest u) + x_rest u``, through the modal form)."""
        if not self.order or h_s <= 0.0:
            return x
        rest = np.multiply.outer(self.x_rest, u)
        E = ((self._V * np.exp(self._lam * h_s)) @ self._Vinv).real
        return E @ (x - rest) + rest

    def hold(self, x: np.ndarray, u: np.ndarray, steps: int) -> np.ndarray:
        """The state after ``steps`` ITPs of a constant input ``u`` (closed form)."""
        return self.propagate(x, u, steps * self.itp_s)

    def partial(self, x: np.ndarray, u: np.ndarray, h_s: float) -> np.ndarray:
        """The output ``h_s`` (0 ≤ h < ITP) after a state, with input ``u`` held."""
        return self.output(self.propagate(x, u, h_s), u)

    def free_stack(self, n: int) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """For ``n`` ITPs of a held input: (G, h, Φⁿ, Sₙ) with rows ``G[m−1] = C Φᵐ`` and
        ``h[m−1] = C Sₘ`` (m = 1 … n), ``Sₘ = Σ_{i<m} Φⁱ Γ``: the output after m steps
        is ``G[m−1] x + h[m−1] u`` and the state after n is ``Φⁿ x + Sₙ u`` (cached per n)."""
        hit = self._free_stacks.get(n)
        if hit is None:
            phi, gamma, C = self.phi, self.gamma, self.C[0]
            G = np.zeros((n, self.order))
            h = np.zeros(n)
            Pm, Sm = np.eye(self.order), np.zeros(self.order)
            for m in range(n):
                Pm, Sm = phi @ Pm, phi @ Sm + gamma
                G[m], h[m] = C @ Pm, C @ Sm
            hit = (G, h, Pm, Sm)
            if len(self._free_stacks) < 256:
                self._free_stacks[n] = hit
        return hit

    def settle_time_s(self) -> float:
        """A time after which any transient has decayed by ≥ e⁻³⁰ (s)."""
        r = self.response
        t = self.dead_time_s + 30.0 * r.servo_lag_s
        if r.mode_hz > 0:
            t += 30.0 / max(r.mode_damping * 2.0 * math.pi * r.mode_hz, 1e-3)
        return t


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
        self._chain = chain = ResponseChain.of(response, T)
        self._phi, self._gamma = chain.phi, chain.gamma
        self._Cv, self._Dv = chain.C[0], float(chain.D[0, 0])
        self._dead = float(response.dead_time_s)
        self._max_mm = float(max_mm_per_itp)
        self._max_deg = float(max_deg_per_itp)
        self._order = chain.order
        self._gamma_col = np.ascontiguousarray(self._gamma[:, None])
        self._x = np.zeros((chain.order, 6))  # chain state per axis
        self._cx = self._Cv @ self._x  # C x: the chain's output less D u (kept per tick)
        self._queue = np.zeros(6)  # commanded, not yet executed by the interpolator
        self._queued = False
        self._cmd = np.zeros(6)  # executed by the interpolator (cumulative)
        self._at_rest = True  # the chain's state is at rest for the command (nothing to tick)
        self.sent = np.zeros(6)
        """Every offset commanded so far (mm ×3, deg ×3)."""
        self._k = math.floor(t0_s / T + 1e-9) + 1  # the next ITP to execute
        self._k0 = self._k
        self._arm = [np.zeros(6)]
        self._executed = [np.zeros(6)]

    def fork(self) -> ArmPredictor:
        """An independent copy at the same state (for a what-if: commands sent to it do
        not reach this one); it keeps the recent past only (queries from a second before
        the newest ITP on)."""
        out = copy.copy(self)
        keep = max(2, math.ceil((self._dead + 1.0) / self.itp_s) + 2)
        out._arm = self._arm[-keep:]
        out._executed = self._executed[-keep:]
        out._k0 = self._k - len(out._arm) + 1
        return out

    def command(self, t_s: float, offset: np.ndarray) -> None:
        """An offset (6: mm, deg) sent at ``t_s``: executed from the next ITP on."""
        self.advance(t_s)
        off = np.asarray(offset, dtype=float)
        self._queue = self._queue + off
        self._queued = bool(np.any(self._queue))
        self.sent = self.sent + off

    def _interpolate(self) -> None:
        """One ITP of the DPM queue: at most ``max_mm_per_itp`` / ``max_deg_per_itp`` of
        it is added to the command."""
        if self._queued:
            q = self._queue
            n = math.sqrt(q[0] * q[0] + q[1] * q[1] + q[2] * q[2])
            r = math.sqrt(q[3] * q[3] + q[4] * q[4] + q[5] * q[5])
            fl = 1.0 if n <= self._max_mm else self._max_mm / n
            fr = 1.0 if r <= self._max_deg else self._max_deg / r
            if fl == 1.0 and fr == 1.0:
                step = q
                self._queue = np.zeros(6)
                self._queued = False
            else:
                step = q * np.array([fl, fl, fl, fr, fr, fr])
                self._queue = q - step
            self._cmd = self._cmd + step
            self._at_rest = False

    def _tick(self) -> None:
        self._interpolate()
        # the command of ITP k is held over [kT, (k+1)T); the arm follows it d later
        cmd = self._cmd
        if self._at_rest or not self._order:
            arm_start = arm_end = cmd
        else:
            # C x is kept from the previous tick (x has not changed since): one product
            # per ITP; D u is added only where the chain has a direct term
            dcmd = self._Dv * cmd if self._Dv else None
            cx = self._cx
            arm_start = cx if dcmd is None else cx + dcmd
            self._x = x = self._phi @ self._x + self._gamma_col * cmd
            self._cx = cx = self._Cv @ x
            arm_end = cx if dcmd is None else cx + dcmd
            if (
                not self._queued
                and abs(arm_end - cmd).max() < 1e-12
                and abs(arm_start - cmd).max() < 1e-12
            ):
                self._at_rest = True  # settled to well below a nanometre
        self._arm[-1] = arm_start
        self._executed[-1] = cmd
        self._k += 1
        self._arm.append(arm_end)
        self._executed.append(cmd)

    def advance(self, t_s: float) -> None:
        """Simulate every ITP that starts (in arm time, dead time included) by ``t_s``:
        one by one while the interpolator has a queue, in one batch where it has none
        (:meth:`_free_ticks`)."""
        T = self.itp_s
        while self._k * T <= t_s + 1e-12:
            if not self._queued and not self._at_rest and self._order:
                n = 1
                while n < _BATCH_MAX and (self._k + n) * T <= t_s + 1e-12:
                    n += 1
                if n >= _BATCH_TICKS and self._free_ticks(n):
                    continue
            self._tick()

    def _free_ticks(self, n: int) -> bool:
        """``n`` ITPs with nothing queued (the command held) at once: the arm at the
        ``n`` boundaries ``C Φᵐ x + C Sₘ u`` and the state ``Φⁿ x + Sₙ u`` from stacked
        powers (:meth:`ResponseChain.free_stack`) — a dozen array operations instead of
        seven per ITP, the same to rounding. False (nothing done) where the arm comes
        within the at-rest threshold: those ITPs are stepped one by one, so the at-rest
        snap happens exactly where it would."""
        G, h, Pn, Sn = self._chain.free_stack(n)
        x, cmd = self._x, self._cmd
        arm = G @ x + np.multiply.outer(h, cmd)  # (n, 6): boundaries k+1 … k+n
        if self._Dv:
            arm = arm + self._Dv * cmd
        if abs(arm - cmd).max(axis=1).min() < 1e-12 or abs(self._cx - cmd).max() < 1e-12:
            return False
        self._x = Pn @ x + np.multiply.outer(Sn, cmd)
        self._cx = self._Cv @ self._x
        self._k += n
        self._arm.extend(arm)
        self._executed.extend([cmd] * n)
        return True

    def motion_at(self, t_s: float) -> np.ndarray:
        """Predicted arm displacement at ``t_s`` (6: mm, deg), linear within an ITP."""
        self.advance(t_s)
        return self._interp(self._arm, t_s - self._dead)

    def motion_many(self, ts: np.ndarray) -> np.ndarray:
        """:meth:`motion_at` of many times (N, ascending) at once, (N, 6), as a loop of it
        would answer: while the interpolator still has a queue each time is asked in turn
        (stepping the ITPs up to it); once the queue is empty the command is held and the
        chain's free response is taken in closed form (its modal form:
        ``x(mT) = x_rest u + V e^{Λ mT} V⁻¹ (x − x_rest u)``), so a query over a long span
        costs a few array operations, not one step per ITP — the same numbers to rounding
        (and to the at-rest snap below 1e-12). The ITPs computed in closed form are not
        kept: the predictor stays where the queue emptied."""
        ts = np.asarray(ts, dtype=float)
        N = len(ts)
        out = np.empty((N, 6))
        j = 0
        while j < N and self._queued:
            out[j] = self.motion_at(float(ts[j]))
            j += 1
        if j == N:
            return out
        T = self.itp_s
        t_last = float(ts[-1])
        # the ITP boundaries a loop of motion_at would have stepped to: k0 … k_end
        k_end = self._k
        while k_end * T <= t_last + 1e-12:
            k_end += 1
        rest_ts = ts[j:]
        u = (rest_ts - self._dead) / T - self._k0  # each query's place in the series
        n_have = len(self._arm)
        n_all = n_have + (k_end - self._k)
        i = np.maximum(np.minimum(np.floor(np.maximum(u, 0.0)).astype(int), n_all - 2), 0)
        lo = min(int(i.min()), n_have - 1)
        past = np.array(self._arm[lo:n_have])
        future = self._free_arm(k_end - self._k)
        series = np.vstack([past, future]) if len(future) else past
        a = series[i - lo]
        b = series[i + 1 - lo] if n_all > 1 else a
        f = np.minimum(u - i, 1.0)[:, None]
        part = np.where(f > 0.0, a + (b - a) * f, a)
        part[u < 0.0] = 0.0
        out[j:] = part
        return out

    def _free_arm(self, m: int) -> np.ndarray:
        """The arm at the next ``m`` ITP boundaries (m, 6) with nothing queued (the
        command held): closed form, without stepping."""
        cmd = self._cmd
        if m <= 0:
            return np.zeros((0, 6))
        if self._at_rest or not self._order:
            return np.broadcast_to(cmd, (m, 6))
        chain = self._chain
        rest = np.multiply.outer(chain.x_rest, cmd)
        eta = chain.Vinv @ (self._x - rest)  # modal coordinates of the deviation
        mu = np.exp(np.multiply.outer(np.arange(1, m + 1) * self.itp_s, chain.lam))  # (m, n)
        arm = ((chain.CV * mu) @ eta).real + self._Cv @ rest
        return arm + self._Dv * cmd if self._Dv else arm

    def executed_at(self, t_s: float) -> np.ndarray:
        """What the interpolator had executed by ``t_s`` (6: mm, deg)."""
        self.advance(t_s)
        return self._interp(self._executed, t_s)

    def _interp(self, series: list[np.ndarray], t_s: float) -> np.ndarray:
        """The series (one row per ITP boundary) at ``t_s``, linear within an ITP."""
        return np.array(self._interp_list(series, t_s))

    def ringing(self, t_s: float) -> np.ndarray:
        """The structural mode's ringing of the predicted arm (6 complex phasors at
        ``t_s``: the arm's mode part is Re(c·e^{p(t−t_s)}), p = −ζω + iω_d) once the
        offsets commanded so far are executed; zeros without a mode. Exact (the chain's
        modal form), valid when nothing is queued."""
        return np.array(self.ringing_list(t_s))

    def ringing_list(self, t_s: float) -> list[complex]:
        """:meth:`ringing` as six Python complex numbers (computed on them: per axis
        a dot product of three, cheaper than the numpy calls)."""
        self.advance(t_s)
        chain = self._chain
        j = chain.mode_index
        if j is None:
            return [0j] * 6
        # deviation from rest in modal coordinates, at chain time k·T = arm time k·T + d:
        # c = 2 (C V)ⱼ · (V⁻¹)ⱼ (x − x_rest u)
        v, r, c2, lam = chain.ringing_terms
        e = c2 * cmath.exp(lam * (t_s - self._k * self.itp_s - self._dead))
        X = self._x.tolist()
        out = []
        for a, u in enumerate(self._cmd.tolist()):
            eta = 0j
            for vi, ri, row in zip(v, r, X, strict=True):
                eta += vi * (row[a] - ri * u)
            out.append(eta * e)
        return out

    def motion_list(self, t_s: float) -> list[float]:
        """:meth:`motion_at` as six Python floats (the same numbers)."""
        self.advance(t_s)
        return self._interp_list(self._arm, t_s - self._dead)

    def executed_list(self, t_s: float) -> list[float]:
        """:meth:`executed_at` as six Python floats (the same numbers)."""
        self.advance(t_s)
        return self._interp_list(self._executed, t_s)

    def _interp_list(self, series: list[np.ndarray], t_s: float) -> list[float]:
        """:meth:`_interp` as six Python floats (the same numbers)."""
        u = t_s / self.itp_s - self._k0
        if u < 0.0:
            return [0.0] * 6
        i = min(int(u), len(series) - 2)
        if i < 0:
            return series[0].tolist()
        f = min(u - i, 1.0)
        a, b = series[i], series[i + 1]
        if f <= 0.0 or a is b:
            return a.tolist()
        return [x + (y - x) * f for x, y in zip(a.tolist(), b.tolist(), strict=True)]

    def in_transit(self, t_s: float) -> np.ndarray:
        """|commanded − predicted arm| per axis at ``t_s``: motion still to come (6)."""
        return np.abs(self.sent - self.motion_at(t_s))

    def queue_ticks(self) -> int:
        """ITPs the interpolator still needs for what is queued."""
        if not self._queued:
            return 0
        q = self._queue
        lin = math.sqrt(q[0] * q[0] + q[1] * q[1] + q[2] * q[2]) / self._max_mm
        rot = math.sqrt(q[3] * q[3] + q[4] * q[4] + q[5] * q[5]) / self._max_deg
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
        # the ramp is as fast as the correction allows (at least 3 ITPs); when cancelling
        # the ringing does not fit at that speed the ramp is made longer (up to 3×), and a
        # ringing too large even then is cancelled in part (halved until it fits)
        fastest_s = max(float(np.linalg.norm(cg)) / rate, 3 * itp_s)
        a = None
        for stretch, f in ((1.0, 1.0), (1.5, 1.0), (2.0, 1.0), (3.0, 1.0), (3.0, 0.5), (3.0, 0.25)):
            ramp_s = fastest_s * stretch
            n = max(1, math.ceil((ramp_s + delays[-1]) / itp_s - 1e-9))
            phi0, t_ref = _unit_ramp_phasor(response, itp_s, t_s, ramp_s, n)
            phi = phi0 * np.exp(-p * delays)
            M = np.vstack([phi.real, phi.imag, np.ones(3)])
            target = tg * np.exp(p * (t_ref - t_s))
            a_move = np.linalg.solve(M, np.vstack([np.zeros(3), np.zeros(3), cg]))
            a_cancel = np.linalg.solve(M, np.vstack([-target.real, -target.imag, np.zeros(3)]))
            trial = a_move + f * a_cancel
            if speed_s(trial) <= ramp_s * 1.0001:
                a = trial
                break
        if a is None:
            ramp_s = fastest_s
            n = max(1, math.ceil((ramp_s + delays[-1]) / itp_s - 1e-9))
            phi0, _ = _unit_ramp_phasor(response, itp_s, t_s, ramp_s, n)
            phi = phi0 * np.exp(-p * delays)
            M = np.vstack([phi.real, phi.imag, np.ones(3)])
            a = np.linalg.solve(M, np.vstack([np.zeros(3), np.zeros(3), cg]))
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
    t = np.arange(n + 1) * itp_s
    prof = np.clip(t / ramp_s, 0.0, 1.0)
    prof[-1] = 1.0
    t_ref = t_s + (n + 1) * itp_s + response.dead_time_s + 8.0 * max(response.servo_lag_s, itp_s)
    h = 1e-3
    q, q_hi, q_lo = _unit_ramp_motion(
        response, itp_s, t_s, np.diff(prof).tolist(), (t_ref, t_ref + h, t_ref - h)
    )
    q -= 1.0
    qd = (q_hi - q_lo) / (2 * h)
    z = response.mode_damping
    w = 2.0 * math.pi * response.mode_hz
    wd = w * math.sqrt(1.0 - z * z)
    return complex(q, -(qd + z * w * q) / wd), t_ref


def _unit_ramp_motion(
    response: RobotResponse,
    itp_s: float,
    t_s: float,
    pieces: list[float],
    queries: tuple[float, ...],
) -> list[float]:
    """The arm's motion on one axis at the ``queries`` (asked in that order) when
    ``pieces`` are sent one per ITP from ``t_s``: what :meth:`ArmPredictor.motion_at` of
    a predictor without rate limits answers (each piece executed whole at the first ITP
    after it is sent, the arm linear between ITP boundaries a dead time behind), on
    Python floats for one axis instead of arrays of six — ~0.25 ms instead of ~1.5 ms;
    the same to rounding."""
    T = float(itp_s)
    chain = ResponseChain.of(response, T)
    order = chain.order
    if not order:  # no dynamics: the predictor itself (never asked for a ramp's ringing)
        pred = ArmPredictor(response, itp_s, t_s, 1e9, 1e9)
        for j, d in enumerate(pieces):
            pred.command(t_s + j * itp_s, np.array([d, 0, 0, 0, 0, 0]))
        return [float(pred.motion_at(tq)[0]) for tq in queries]
    phi = chain.phi.tolist()
    gamma = chain.gamma.tolist()
    C = chain.C[0].tolist()
    rows = range(order)
    dead = float(response.dead_time_s)
    k0 = math.floor(t_s / T + 1e-9) + 1  # the first ITP, as ArmPredictor
    k = k0  # the next ITP to step
    x = [0.0] * order
    cmd = queue = 0.0
    arm = [0.0]  # the arm at the ITP boundaries k0, k0 + 1, … (D = 0: C x)

    def advance(t: float) -> None:
        nonlocal k, x, cmd, queue
        while k * T <= t + 1e-12:
            cmd += queue
            queue = 0.0
            x = [sum(phi[r][c] * x[c] for c in rows) + gamma[r] * cmd for r in rows]
            arm.append(sum(C[c] * x[c] for c in rows))
            k += 1

    for j, d in enumerate(pieces):
        advance(t_s + j * itp_s)
        queue += d
    out = []
    for tq in queries:
        advance(tq)
        u = (tq - dead) / T - k0
        if u < 0.0:
            out.append(0.0)
            continue
        i = min(int(u), len(arm) - 2)
        f = min(u - i, 1.0)
        a, b = arm[i], arm[i + 1]
        out.append(a if f <= 0.0 else a + (b - a) * f)
    return out
