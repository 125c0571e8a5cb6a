"""Params of the ``__plugin__`` recipe step (mm, deg, s).

dpc validates the step's mapping in a recipe (``- __plugin__: {...}``) against this
model before anything runs; an error names the file, line and key path
(``steps[1] → __plugin__ → samples``). Unknown keys, NaN and infinity are errors
(:class:`dpc.quantities.StrictModel`).
"""

from __future__ import annotations

from dpc.quantities import XYZWPR, StrictModel
from dpc.steps.stillness import StillSpec
from pydantic import Field


class __Plugin__Params(StrictModel):
    """Move the tool to each of ``poses`` and measure how far from it the tracker sees
    the tool, in the taught user frame."""

    poses: list[XYZWPR] = Field(
        min_length=1,
        max_length=100,
        description="commanded tool poses to check, [X, Y, Z, W, P, R] in uframe (mm, deg)",
    )
    samples: int = Field(10, ge=1, le=1000, description="tracker frames averaged per pose (frames)")
    still: StillSpec = Field(
        default_factory=StillSpec,
        description="measure only once the tool is still in the sensor frame (mm, deg, s): "
        "the arm lags and rings after a move",
    )
    max_error_mm: float | None = Field(
        None,
        gt=0,
        le=100,
        description="warn in the report when a pose's position error exceeds this (mm); "
        "null: no warning",
    )
    max_error_deg: float | None = Field(
        None,
        gt=0,
        le=30,
        description="warn in the report when a pose's orientation error exceeds this (deg); "
        "null: no warning",
    )
    every_round: bool = Field(
        False, description="run in every round (false: in the first round only, like teaching)"
    )
