"""The ``deadbeat`` controller: approach, learn the robot's gain, land.

In the engine's consume-then-measure loop the robot is, per axis, a discrete
integrator with an unknown gain g close to 1 (nominal vs true kinematics, a TCP a
little off, filter bias)::

    e[k+1] = e[k] − g·Δ[k] + noise

The fastest correction is ``Δ = e/g``. Two things spoil a naive ``Δ = e``: a g
above the believed value overshoots, and a step that lands *inside* the tolerance
band but not on target makes the engine stop with the residual (the engine stops
as soon as the measured error is within ±0.05 mm). Per axis this controller

1. **learns g** with a scalar Kalman filter (recursive least squares with a prior
   ``N(prior_gain, gain_sigma²)``): the observation is the error decrease
   ``y = e[k−1] − e[k]`` for the sent step ``s = Δ[k−1]``, ``y = g·s + v`` with
   ``var(v) = 2·noise²``. A large step pins g down to a fraction of a percent; a step
   near the noise tells almost nothing, one below ``estimate_min_step`` is not used,
   and one whose implied gain ``y/s`` is outside [gain_min, gain_max] is treated as a
   disturbance (the part moved) and ignored. The estimate is clipped to that range.
2. With the plausible gain range ``[g_lo, g_hi] = ĝ ∓ confidence_sigmas·σ̂``
   (first cycle, by default: 0.8–1.2), it computes the **landing** step
   ``min(gain·|e|/ĝ, (|e| + overshoot_allowance)/g_hi)`` — the one-step correction,
   capped so that even g_hi overshoots by no more than the allowance — and its
   worst true residual over the range.
3. If that worst residual (plus 1σ noise) is above ``precision`` (0.02 mm / 0.02°),
   it takes an **approach** step ``(|e| − standoff)/g_hi`` instead: it stops short by
   at least the standoff (0.1 mm / 0.1°, outside the tolerance band) whatever g in
   the range is true, so the engine measures again — and that large step has
   taught the filter g to ~0.3 %, so the next step lands. Approach steps smaller
   than ``estimate_min_step`` are not taken (they would teach nothing).
4. It **does not chase noise**: an axis with ``|e| ≤ noise`` gets no step.
5. It **saturates** the step (position length ≤ max_step_mm, rotation max ≤
   max_step_deg), keeping direction.

Ideal-plant figures (tests/test_controllers.py): from 1–3 mm and 0.1–0.5° with any
g in [0.8, 1.2], 2 cycles (3 at most, mostly for g < 0.9), never more than the
allowance plus noise past zero, true final error ≈ the noise of the last
measurement (median 0.008 mm, 95 % ≤ 0.02 mm with a 10-frame mean). A robot known
to respond within ±2 % (``gain_sigma: 0.01``) lands errors up to 0.5 mm in one
cycle. Everything is a deterministic function of the inputs; :meth:`reset`
restores the prior exactly (no estimate is carried from hole to hole).
"""

from __future__ import annotations

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, model_validator

from dpc.quantities import Number
from dpc.records import Correction, PoseError
from dpc_controllers import check_output, error_array, saturate


class DeadbeatConfig(BaseModel):
    """Config of the ``deadbeat`` controller."""

    model_config = ConfigDict(extra="forbid", allow_inf_nan=False)

    gain: Number = Field(
        1.0,
        gt=0,
        le=1,
        description="fraction of the estimated one-step correction e/ĝ to aim at (1: deadbeat; "
        "< 1 trades speed for robustness)",
    )
    prior_gain: Number = Field(
        1.0, gt=0, description="believed robot response gain before any step is observed"
    )
    gain_sigma: Number = Field(
        0.1,
        gt=0,
        description="1σ uncertainty of prior_gain; with confidence_sigmas it bounds the gain "
        "range the first step is guaranteed not to overshoot for (default 1 ± 0.2)",
    )
    confidence_sigmas: Number = Field(
        2.0,
        ge=0,
        description="how many σ of the gain estimate the overshoot guard allows for",
    )
    gain_min: Number = Field(0.5, gt=0, description="lowest plausible robot response gain")
    gain_max: Number = Field(1.5, gt=0, description="highest plausible robot response gain")
    noise_mm: Number = Field(
        0.007,
        gt=0,
        description="1σ noise of the filtered x,y,z error (mm): smaller errors are not "
        "corrected, and it weights the gain estimate",
    )
    noise_deg: Number = Field(
        0.003,
        gt=0,
        description="1σ noise of the filtered w,p,r error (deg): smaller errors are not "
        "corrected, and it weights the gain estimate",
    )
    estimate_min_step_mm: Number = Field(
        0.05,
        gt=0,
        description="x,y,z steps smaller than this (mm) do not update the gain estimate "
        "and are never used as an approach step",
    )
    estimate_min_step_deg: Number = Field(
        0.03,
        gt=0,
        description="w,p,r steps smaller than this (deg) do not update the gain estimate "
        "and are never used as an approach step",
    )
    precision_mm: Number = Field(
        0.02,
        gt=0,
        description="x,y,z true residual (mm) a landing step must reach for every plausible "
        "gain (plus 1σ noise); when it cannot, an approach step is taken first",
    )
    precision_deg: Number = Field(
        0.02,
        gt=0,
        description="w,p,r true residual (deg) a landing step must reach (see precision_mm)",
    )
    standoff_mm: Number = Field(
        0.1,
        ge=0,
        description="an approach step stops this short (mm) even at the top of the gain "
        "range; keep it above the engine's tolerance + 3σ noise so the engine measures again",
    )
    standoff_deg: Number = Field(
        0.1,
        ge=0,
        description="an approach step stops this short (deg); above the tolerance + 3σ noise",
    )
    overshoot_allowance_mm: Number = Field(
        0.01,
        ge=0,
        description="how far past zero (mm) an x,y,z step may go if the robot responds with "
        "the top of the plausible gain range",
    )
    overshoot_allowance_deg: Number = Field(
        0.01,
        ge=0,
        description="how far past zero (deg) a w,p,r step may go at the top of the gain range",
    )
    max_step_mm: Number | None = Field(
        8.6,
        gt=0,
        description="largest position step (length of x,y,z, mm) per update; null: no limit",
    )
    max_step_deg: Number | None = Field(
        2.0,
        gt=0,
        description="largest rotation step (max |w|,|p|,|r|, deg) per update; null: no limit",
    )

    @model_validator(mode="after")
    def _check_gain_range(self) -> DeadbeatConfig:
        if self.gain_min >= self.gain_max:
            raise ValueError(f"gain_min ({self.gain_min}) must be below gain_max ({self.gain_max})")
        if not self.gain_min <= self.prior_gain <= self.gain_max:
            raise ValueError(
                f"prior_gain {self.prior_gain} must lie in [gain_min, gain_max] = "
                f"[{self.gain_min}, {self.gain_max}]"
            )
        return self


def _six(mm: float, deg: float) -> np.ndarray:
    return np.array([mm] * 3 + [deg] * 3, dtype=float)


class DeadbeatController:
    """Per-axis adaptive deadbeat; see the module docstring."""

    def __init__(self, config: DeadbeatConfig | None = None) -> None:
        self.config = cfg = config or DeadbeatConfig()
        self._noise = _six(cfg.noise_mm, cfg.noise_deg)
        self._min_step = _six(cfg.estimate_min_step_mm, cfg.estimate_min_step_deg)
        self._allowance = _six(cfg.overshoot_allowance_mm, cfg.overshoot_allowance_deg)
        self._standoff = _six(cfg.standoff_mm, cfg.standoff_deg)
        self._precision = _six(cfg.precision_mm, cfg.precision_deg)
        self.reset()

    # -- state ----------------------------------------------------------------

    def reset(self) -> None:
        """Back to the prior gain and no history."""
        cfg = self.config
        self._gain = np.full(6, cfg.prior_gain)
        self._variance = np.full(6, cfg.gain_sigma**2)
        self._previous: np.ndarray | None = None
        self._sent = np.zeros(6)
        self._rejected = 0

    @property
    def gain_estimate(self) -> tuple[float, ...]:
        """Current estimate ĝ of the robot response gain per axis."""
        return tuple(float(v) for v in self._gain)

    @property
    def gain_sigma_estimate(self) -> tuple[float, ...]:
        """1σ uncertainty of :attr:`gain_estimate` per axis."""
        return tuple(float(v) for v in np.sqrt(self._variance))

    @property
    def rejected(self) -> int:
        """Observations ignored as disturbances since the last reset."""
        return self._rejected

    # -- control ----------------------------------------------------------------

    def _learn(self, e: np.ndarray) -> None:
        """Update the gain estimate from the response to the previously sent step."""
        if self._previous is None:
            return
        cfg = self.config
        s = self._sent
        y = self._previous - e
        usable = (np.abs(s) >= self._min_step) & (np.abs(s) > 0.0)
        safe_s = np.where(usable, s, 1.0)
        implied = y / safe_s
        plausible = (implied >= cfg.gain_min) & (implied <= cfg.gain_max)
        self._rejected += int(np.count_nonzero(usable & ~plausible))
        update = usable & plausible
        r = 2.0 * self._noise**2
        k = self._variance * s / (s * s * self._variance + r)
        gain = np.clip(self._gain + k * (y - self._gain * s), cfg.gain_min, cfg.gain_max)
        variance = (1.0 - k * s) * self._variance
        self._gain = np.where(update, gain, self._gain)
        self._variance = np.where(update, variance, self._variance)

    def update(self, error: PoseError, dt_s: float) -> Correction:
        cfg = self.config
        e = error_array(error, dt_s)
        self._learn(e)

        mag = np.abs(e)
        sigma = np.sqrt(self._variance)
        g_high = np.clip(self._gain + cfg.confidence_sigmas * sigma, self._gain, cfg.gain_max)
        g_low = np.clip(self._gain - cfg.confidence_sigmas * sigma, cfg.gain_min, self._gain)
        # land: the estimated one-step correction, capped so that g_high overshoots by
        # at most the allowance
        land = np.minimum(cfg.gain * mag / self._gain, (mag + self._allowance) / g_high)
        worst = np.maximum(g_high * land - mag, mag - g_low * land)
        # approach: stop short by the standoff even if the robot responds with g_high,
        # so the next measurement is outside the tolerance band and the next step uses
        # the gain learnt from this one
        approach = (mag - self._standoff) / g_high
        use_approach = (
            (worst + self._noise > self._precision)
            & (approach >= self._min_step)
            & (approach < land)
        )
        size = np.where(use_approach, approach, land)
        step = np.where(mag <= self._noise, 0.0, np.sign(e) * size)
        step, _, _ = saturate(step, cfg.max_step_mm, cfg.max_step_deg)
        step = check_output(step)

        self._previous = e
        self._sent = step
        return Correction.from_array(step)


def make_deadbeat(config: DeadbeatConfig, context: object = None) -> DeadbeatController:
    """Factory registered as ``deadbeat``."""
    return DeadbeatController(config)
