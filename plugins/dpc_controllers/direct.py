"""The ``direct`` controller: the thesis's "without control algorithm" (§6.3).

The measured uframe error is sent as the incremental offset: ``increment = e``,
optionally limited per step. In an ideal consume-then-measure loop this is
deadbeat; against a real robot it overshoots whenever the robot's response gain is
above one or the filtered measurement lags the motion (Table 6.1: 20–80 %). The
engine's loop produces that behaviour; this controller is just ``u = e``.
"""

from __future__ import annotations

from pydantic import BaseModel, ConfigDict, Field

from dpc.quantities import Number
from dpc.records import Correction, PoseError
from dpc_controllers import check_output, error_array, saturate


class DirectConfig(BaseModel):
    """Config of the ``direct`` controller."""

    model_config = ConfigDict(extra="forbid", allow_inf_nan=False)

    max_step_mm: Number | None = Field(
        None,
        gt=0,
        description="largest position step (length of x,y,z, mm) sent in one update; "
        "null: no limit (the thesis's raw offset)",
    )
    max_step_deg: Number | None = Field(
        None,
        gt=0,
        description="largest rotation step (max |w|,|p|,|r|, deg) sent in one update; "
        "null: no limit",
    )


class DirectController:
    """``increment = e`` (saturated if configured). Stateless."""

    def __init__(self, config: DirectConfig | None = None) -> None:
        self.config = config or DirectConfig()

    def reset(self) -> None:
        """Nothing to forget."""

    def update(self, error: PoseError, dt_s: float) -> Correction:
        e = error_array(error, dt_s)
        step, _, _ = saturate(e, self.config.max_step_mm, self.config.max_step_deg)
        return Correction.from_array(check_output(step))


def make_direct(config: DirectConfig, context: object = None) -> DirectController:
    """Factory registered as ``direct``."""
    return DirectController(config)
