"""The ``pid`` controller: per-axis PID of thesis §4.2 (eq. 4.1–4.3, Table 4.2).

For each of the six uframe errors e (x,y,z mm; w,p,r deg)::

    u = Kp·e + Ki·∫e dt + Kd·de/dt                                  (eq. 4.2)

How u becomes an incremental DPM offset (``mode``)
--------------------------------------------------

The engine runs a consume-then-measure loop: it sends an increment, waits until the
robot has executed it and fresh frames arrived, measures again. The robot is then
a discrete integrator, ``e[k+1] = e[k] − g·Δ[k]`` with g ≈ 1, and the loop gain per
cycle is what decides overshoot.

``rate`` (default) — u is a velocity-like command (mm/s, deg/s: the rate of the
    offset) integrated over the control interval T: ``Δ = u·T``. With Table 4.2
    gains and the thesis's interval T = 10·Ts = 0.345 s the proportional part moves
    ``Kp·T ≈ 0.5`` of the error per cycle, the derivative part ``Kd·(e[k] − e[k−1])``
    brakes, and the response is smooth and monotonic. This is the reading that
    reproduces Table 6.1: 3 mm reaches ±0.05 mm in 10 cycles (3.4 s; thesis:
    3.6 s) with no overshoot. It is also the thesis's own model (§4.3: eq. 4.9
    relates *velocities*, and the Simulink loop integrates the controller output).
    Gains are in 1/s (Kp), 1/s² (Ki) and s·(1/s) = 1 (Kd).

``position`` — u itself is the increment, ``Δ = u``. This is the literal reading of
    eq. 4.3; with Kp = 1.45 a consume-then-measure loop overshoots 45 % per cycle and
    with Table 4.2's Kd/T ≈ 0.87 it is unstable. Use it only with gains tuned for it
    (e.g. Kp ≤ 1, Ki = Kd = 0: a damped deadbeat). Gains are 1, 1/s and s.

The interval T is ``nominal_interval_s`` (default) so the per-cycle dynamics do not
depend on how long the engine's wait took (the plant moves by what it was sent,
not by how long it was given); ``interval: measured`` uses the engine's dt instead,
clamped to [min_interval_s, max_interval_s] (the nominal value on the first update,
whose dt is 0).

Integral and anti-windup
------------------------

In rate mode the plant already integrates, so an integral term makes the loop
type 2: the error must change sign before a running integral returns to zero, i.e.
a plain integral *forces* overshoot (≈ 1 mm from 5 mm with Table 4.2 Y/Z gains).
Three measures keep the integral for what it is for (a residual bias, a slowly
drifting part) without that overshoot:

* integral separation: an axis integrates only while ``|e| ≤ integral_band``
  (default 0.1 mm / 0.1°, twice the insertion tolerance; null: always);
* clamp: the integral's contribution to one step is at most ``integral_limit``;
* conditional integration: while a group's output is saturated, an axis whose
  error would drive it further into saturation does not integrate.

Derivative
----------

On the error, optionally low-pass filtered (first order, ``derivative_filter_s``);
zero on the first update after :meth:`PidController.reset` (no derivative kick).

Saturation
----------

Per step, keeping direction: position length ≤ ``max_step_mm`` (8.6 mm, eq. 6.12:
0.2 mm/8 ms over 10·Ts) and rotation max |w|,|p|,|r| ≤ ``max_step_deg`` (2°).
"""

from __future__ import annotations

from typing import Any, Literal

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, model_validator

from dpc.quantities import Number
from dpc.records import AXES, Correction, PoseError
from dpc.response import RobotResponse, TrackerResponse
from dpc_controllers import POSITION, ROTATION, check_output, error_array, saturate
from dpc_controllers.response_ref import resolve_response

THESIS_INTERVAL_S = 10.0 / 29.0
"""10 tracker samples at 29 Hz: the thesis's wait 10·Ts = 344.8 ms (§6.2)."""

TABLE_4_2: dict[str, dict[str, float]] = {
    "x": {"kp": 1.45, "ki": 0.7, "kd": 0.3},
    "y": {"kp": 1.45, "ki": 0.9, "kd": 0.3},
    "z": {"kp": 1.45, "ki": 0.9, "kd": 0.3},
    "w": {"kp": 1.3, "ki": 0.02, "kd": 0.25},
    "p": {"kp": 1.6, "ki": 0.02, "kd": 0.25},
    "r": {"kp": 1.5, "ki": 0.02, "kd": 0.25},
}
"""PID gains of thesis Table 4.2, by axis."""


class AxisGains(BaseModel):
    """PID gains of one axis (units depend on ``mode``, see :mod:`dpc_controllers.pid`)."""

    model_config = ConfigDict(extra="forbid", allow_inf_nan=False, frozen=True)

    kp: Number = Field(ge=0, description="proportional gain Kp")
    ki: Number = Field(ge=0, description="integral gain Ki")
    kd: Number = Field(ge=0, description="derivative gain Kd")


def _axis_field(axis: str) -> Any:
    defaults = TABLE_4_2[axis]
    return Field(
        default_factory=lambda: AxisGains(**defaults),
        description=f"gains of axis {axis.upper()} (default Table 4.2: kp {defaults['kp']}, "
        f"ki {defaults['ki']}, kd {defaults['kd']}); keys given override only themselves",
    )


class PidGains(BaseModel):
    """Gains of the six axes. A partial entry (``y: {ki: 0.5}``) keeps the other
    Table 4.2 values of that axis."""

    model_config = ConfigDict(extra="forbid", allow_inf_nan=False, frozen=True)

    x: AxisGains = _axis_field("x")
    y: AxisGains = _axis_field("y")
    z: AxisGains = _axis_field("z")
    w: AxisGains = _axis_field("w")
    p: AxisGains = _axis_field("p")
    r: AxisGains = _axis_field("r")

    @model_validator(mode="before")
    @classmethod
    def _merge_table_defaults(cls, data: Any) -> Any:
        if isinstance(data, dict):
            merged = dict(data)
            for axis, value in data.items():
                if axis in TABLE_4_2 and isinstance(value, dict):
                    merged[axis] = {**TABLE_4_2[axis], **value}
            return merged
        return data

    def array(self, name: str) -> np.ndarray:
        """One gain (``"kp"``, ``"ki"`` or ``"kd"``) of the six axes in AXES order."""
        return np.array([getattr(getattr(self, axis), name) for axis in AXES], dtype=float)


class PidConfig(BaseModel):
    """Config of the ``pid`` controller."""

    model_config = ConfigDict(extra="forbid", allow_inf_nan=False)

    tuning: Literal["table", "simc"] = Field(
        "table",
        description="'table': the gains given (default Table 4.2); 'simc': gains tuned from the "
        "cell's response by the SIMC rule for an integrating process with delay (rate mode; see "
        "the plugin README), replacing `gains`",
    )
    response: str | None = Field(
        None,
        description="for tuning 'simc': a response preset (ideal | nominal | pessimistic) or a "
        "response file of `dpc identify`; null: the job's (estimator.response), else nominal",
    )
    measurement_delay_s: float = Field(
        5.0 / 29.0,
        ge=0,
        description="for 'simc': the delay the loop's estimate adds (s; default half a 10-frame "
        "window at 29 Hz; 0 for the kalman estimator, which predicts the motion in transit)",
    )
    tau_c_s: float | None = Field(
        None,
        gt=0,
        description="for 'simc': the desired closed-loop time constant (s); null: the effective "
        "delay θ (SIMC's tight setting)",
    )

    mode: Literal["rate", "position"] = Field(
        "rate",
        description="how u of eq. 4.2 becomes the offset: 'rate' (u is an offset rate in "
        "mm/s, deg/s; increment = u·T, smooth, no overshoot with Table 4.2) or 'position' "
        "(increment = u, the literal eq. 4.3; unstable with Table 4.2 gains)",
    )
    gains: PidGains = Field(
        default_factory=PidGains, description="per-axis gains, Table 4.2 by default"
    )
    interval: Literal["nominal", "measured"] = Field(
        "nominal",
        description="control interval T used for u·T, ∫e dt and de/dt: 'nominal' "
        "(nominal_interval_s every cycle: per-cycle dynamics independent of the wait) or "
        "'measured' (the engine's dt, clamped to [min_interval_s, max_interval_s])",
    )
    nominal_interval_s: Number = Field(
        THESIS_INTERVAL_S,
        gt=0,
        description="nominal control interval (s); also used on the first update in "
        "'measured' mode (default 10/29 s = the thesis's 10·Ts)",
    )
    min_interval_s: Number = Field(0.01, gt=0, description="lower clamp of a measured interval (s)")
    max_interval_s: Number = Field(
        2 * THESIS_INTERVAL_S,
        gt=0,
        description="upper clamp of a measured interval (s): a long pause (e.g. tracking "
        "lost) must not turn into a large step or integral",
    )
    derivative_filter_s: Number = Field(
        0.0,
        ge=0,
        description="time constant (s) of the first-order low-pass on the derivative; "
        "0: unfiltered",
    )
    integral_band_mm: Number | None = Field(
        0.1,
        gt=0,
        description="x,y,z integrate only while |e| ≤ this (mm; integral separation against "
        "the overshoot a type-2 loop forces); null: always integrate",
    )
    integral_band_deg: Number | None = Field(
        0.1,
        gt=0,
        description="w,p,r integrate only while |e| ≤ this (deg); null: always integrate",
    )
    integral_limit_mm: Number = Field(
        0.2,
        gt=0,
        description="largest contribution (mm) of an x,y,z integral term to one step",
    )
    integral_limit_deg: Number = Field(
        0.2,
        gt=0,
        description="largest contribution (deg) of a w,p,r integral term to one step",
    )
    max_step_mm: Number | None = Field(
        8.6,
        gt=0,
        description="largest position step (length of x,y,z, mm) per update; 8.6 mm is "
        "eq. 6.12 (0.2 mm per 8 ms over 10·Ts); null: no limit",
    )
    max_step_deg: Number | None = Field(
        2.0,
        gt=0,
        description="largest rotation step (max |w|,|p|,|r|, deg) per update; null: no limit",
    )

    @model_validator(mode="after")
    def _check_intervals(self) -> PidConfig:
        if self.min_interval_s > self.max_interval_s:
            raise ValueError(
                f"min_interval_s ({self.min_interval_s}) is above "
                f"max_interval_s ({self.max_interval_s})"
            )
        return self


def _per_axis(mm: float | None, deg: float | None) -> np.ndarray:
    return np.array(
        [np.inf if mm is None else mm] * 3 + [np.inf if deg is None else deg] * 3, dtype=float
    )


def simc_gains(
    robot: RobotResponse,
    tracker: TrackerResponse,
    interval_s: float,
    measurement_delay_s: float,
    tau_c_s: float | None = None,
) -> tuple[float, float, float]:
    """(Kp, Ki, Kd) in rate mode by SIMC (Skogestad 2003) for the integrating process
    ``G(s) = e^{−θs} / (s·(τ₂s + 1))`` an offset rate sees: the DPM offset integrates
    the rate (gain 1), τ₂ = the servo lag, and the effective delay θ = dead time +
    tracker latency + ``measurement_delay_s`` + half the control interval (the
    sample-and-hold) + half the mode period (its phase lag, half rule). With τc = θ:
    Kc = 1/(τc + θ), τI = 4(τc + θ), τD = τ₂; parallel form Kp = Kc(1 + τD/τI),
    Ki = Kc/τI, Kd = Kc·τD."""
    theta = (
        robot.dead_time_s
        + tracker.latency_s
        + measurement_delay_s
        + interval_s / 2.0
        + (0.25 / robot.mode_hz if robot.mode_hz > 0 else 0.0)
    )
    tau_c = theta if tau_c_s is None else tau_c_s
    kc = 1.0 / (tau_c + theta)
    ti = 4.0 * (tau_c + theta)
    td = robot.servo_lag_s
    return kc * (1.0 + td / ti), kc / ti, kc * td


class PidController:
    """Six independent PID loops; see the module docstring for the design."""

    def __init__(self, config: PidConfig | None = None, context: Any = None) -> None:
        self.config = config or PidConfig()
        gains = self.config.gains
        self._kp = gains.array("kp")
        self._ki = gains.array("ki")
        self._kd = gains.array("kd")
        if self.config.tuning == "simc":
            robot, tracker = resolve_response(self.config.response, context)
            kp, ki, kd = simc_gains(
                robot,
                tracker,
                self.config.nominal_interval_s,
                self.config.measurement_delay_s,
                self.config.tau_c_s,
            )
            self._kp, self._ki, self._kd = np.full(6, kp), np.full(6, ki), np.full(6, kd)
        self._band = _per_axis(self.config.integral_band_mm, self.config.integral_band_deg)
        self._ilimit = _per_axis(self.config.integral_limit_mm, self.config.integral_limit_deg)
        # the integral's cap per unit of scale: ilimit / ki (no cap where ki is 0)
        ki_pos = self._ki > 0
        self._cap_unit = np.full(6, np.inf)
        self._cap_unit[ki_pos] = self._ilimit[ki_pos] / self._ki[ki_pos]
        self.reset()

    # -- state ----------------------------------------------------------------

    def reset(self) -> None:
        """Zero the integrals and the derivative filter; the next update has no derivative."""
        self._integral = np.zeros(6)
        self._derivative = np.zeros(6)
        self._previous: np.ndarray | None = None

    @property
    def integral(self) -> tuple[float, ...]:
        """∫e dt per axis (mm·s, deg·s), for logs and tests."""
        return tuple(float(v) for v in self._integral)

    # -- control ----------------------------------------------------------------

    def interval(self, dt_s: float) -> float:
        """The control interval T used for an update ``dt_s`` after the previous one."""
        cfg = self.config
        if cfg.interval == "nominal" or dt_s <= 0.0:
            return cfg.nominal_interval_s
        return min(max(float(dt_s), cfg.min_interval_s), cfg.max_interval_s)

    def update(self, error: PoseError, dt_s: float) -> Correction:
        cfg = self.config
        e = error_array(error, dt_s)
        t = self.interval(dt_s)
        scale = t if cfg.mode == "rate" else 1.0

        if self._previous is None:
            derivative = np.zeros(6)  # no derivative kick after reset
        else:
            raw = (e - self._previous) / t
            if cfg.derivative_filter_s > 0.0:
                alpha = t / (cfg.derivative_filter_s + t)
                derivative = self._derivative + alpha * (raw - self._derivative)
            else:
                derivative = raw

        integral = self._integral + np.where(np.abs(e) <= self._band, e * t, 0.0)
        cap = self._cap_unit / scale  # ilimit / (ki · scale); inf where ki is 0
        integral = np.clip(integral, -cap, cap)

        def step_for(i: np.ndarray) -> np.ndarray:
            return (self._kp * e + self._ki * i + self._kd * derivative) * scale

        unsaturated = step_for(integral)
        step, pos_sat, rot_sat = saturate(unsaturated, cfg.max_step_mm, cfg.max_step_deg)
        if pos_sat or rot_sat:
            saturated = np.zeros(6, dtype=bool)
            saturated[POSITION] = pos_sat
            saturated[ROTATION] = rot_sat
            winding = saturated & (e * unsaturated > 0)
            if winding.any():
                integral = np.where(winding, self._integral, integral)
                step, _, _ = saturate(step_for(integral), cfg.max_step_mm, cfg.max_step_deg)

        step = check_output(step)
        self._integral = integral
        self._derivative = derivative
        self._previous = e
        return Correction.from_array(step)


def make_pid(config: PidConfig, context: object = None) -> PidController:
    """Factory registered as ``pid``."""
    return PidController(config, context)
