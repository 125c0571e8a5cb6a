"""The ``predictive`` controller: a delay-aware deadbeat.

The arm reaches a commanded offset only after the DPM queue, the dead time, the servo
lag and the structural mode, and the tracker shows it a latency later; a controller
that corrects the error it *sees* corrects again what is already on its way (the
overshoot of ``direct`` on a real cell). ``predictive`` steps only what is not yet
on its way (a Smith predictor):

    Δ = e − (sent − seen),

where ``sent`` is every offset it sent since :meth:`reset` and ``seen`` what of them
the error it was given already shows:

* ``input: settled`` (default; for ``estimator.kind: kalman``, whose estimate is the
  error the arm will settle at): everything sent is already accounted for, Δ = e;
* ``input: measured`` (for the window estimator): ``seen`` is the arm's motion
  predicted by the response model (:class:`dpc.response_model.ArmPredictor`, the
  same model the engine's estimator uses) at the mid-exposure of the estimate,
  ``tracker latency + measurement_delay_s`` before the update, on the controller's
  own clock (the sum of ``dt_s``).

A remainder larger than twice ``standoff`` is stepped short by it: the arm lands on
the near side of the target, where the ringing it may still have (of the gross move
that brought it, or of a response gain above one) does not carry it past zero, and
the rest is trimmed once seen. Axes whose |e| is within the noise get no step (no
chasing noise); the step is saturated keeping direction. The response comes from ``response:`` (a preset or a
response file), else the job's, else ``nominal``. Deterministic; :meth:`reset`
forgets every step.
"""

from __future__ import annotations

from typing import Any, Literal

import numpy as np
from pydantic import BaseModel, ConfigDict, Field

from dpc.records import Correction, PoseError
from dpc.response_model import ArmPredictor
from dpc_controllers import check_output, error_array, saturate
from dpc_controllers.response_ref import resolve_response

_ITP_S = 0.008


class PredictiveConfig(BaseModel):
    """Config of the ``predictive`` controller."""

    model_config = ConfigDict(extra="forbid")

    input: Literal["settled", "measured"] = Field(
        "settled",
        description="'settled': the error given is already the settled error (kalman estimator); "
        "'measured': the error is what the tracker saw, the controller predicts what is on its way",
    )
    response: str | None = Field(
        None,
        description="a response preset (ideal | nominal | pessimistic) or a response file; null: "
        "the job's (estimator.response), else nominal",
    )
    measurement_delay_s: float = Field(
        2.0 / 29.0,
        ge=0,
        description="for 'measured': how long before the update the estimate's frames were "
        "exposed on average, besides the tracker latency (s; half the filter window)",
    )
    gain: float = Field(1.0, gt=0, le=1, description="fraction of the remainder stepped")
    standoff_mm: float = Field(
        0.05,
        ge=0,
        description="an x, y, z remainder larger than twice this is stepped short by it (mm): the "
        "arm lands on the near side of the target, where the ringing it still has (the gross move's, "
        "the gain error) does not carry it past zero; the rest is trimmed once it is seen",
    )
    standoff_deg: float = Field(0.02, ge=0, description="as standoff_mm, for w, p, r (deg)")
    noise_mm: float = Field(0.005, ge=0, description="x, y, z errors within this (mm) get no step")
    noise_deg: float = Field(
        0.003, ge=0, description="w, p, r errors within this (deg) get no step"
    )
    max_step_mm: float | None = Field(
        8.6, gt=0, description="largest position step (length of x,y,z, mm); null: no limit"
    )
    max_step_deg: float | None = Field(
        2.0, gt=0, description="largest rotation step (max |w|,|p|,|r|, deg); null: no limit"
    )


class PredictiveController:
    """Delay-aware deadbeat; see the module docstring."""

    def __init__(self, config: PredictiveConfig | None = None, context: Any = None) -> None:
        self.config = cfg = config or PredictiveConfig()
        self._robot, self._tracker = resolve_response(cfg.response, context)
        self._noise = np.array([cfg.noise_mm] * 3 + [cfg.noise_deg] * 3)
        self._standoff = np.array([cfg.standoff_mm] * 3 + [cfg.standoff_deg] * 3)
        self.reset()

    def reset(self) -> None:
        """Forget every step sent."""
        self._t = 0.0
        # only 'measured' asks where the arm is: with 'settled' a predictor would replay
        # every ITP between two updates for nothing (≈ 0.3 ms per update, in the loop)
        measured = self.config.input == "measured"
        self._pred = ArmPredictor(self._robot, _ITP_S, 0.0) if measured else None

    def update(self, error: PoseError, dt_s: float) -> Correction:
        cfg = self.config
        e = error_array(error, dt_s)
        self._t += float(dt_s)
        if self._pred is not None:  # input: measured
            lag = self._tracker.latency_s + cfg.measurement_delay_s
            seen = self._pred.motion_at(max(self._t - lag, 0.0))
            remainder = e - (self._pred.sent - seen)
        else:
            remainder = e
        far = np.abs(remainder) > 2.0 * self._standoff
        remainder = np.where(far, remainder - np.sign(remainder) * self._standoff, remainder)
        step = np.where(np.abs(e) <= self._noise, 0.0, cfg.gain * remainder)
        step, _, _ = saturate(step, cfg.max_step_mm, cfg.max_step_deg)
        step = check_output(step)
        if self._pred is not None:
            self._pred.command(self._t, step)
        return Correction.from_array(step)


def make_predictive(config: PredictiveConfig, context: Any = None) -> PredictiveController:
    """Factory registered as ``predictive``."""
    return PredictiveController(config, context)
