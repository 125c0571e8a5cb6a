"""Motion of the simulated part: fixed, stepped between holes, stepped at given
times, and slow drift. Deterministic from the job seed."""

from __future__ import annotations

from typing import Any

import numpy as np
from pydantic import BaseModel, ConfigDict, Field

from dpc.quantities import Number
from dpc.spatial import make_transform, pose_from_xyzwpr, wpr_to_matrix


class TimedStep(BaseModel):
    """A step of the part at a given time, relative to its pose just before."""

    model_config = ConfigDict(extra="forbid", allow_inf_nan=False)

    at_s: Number = Field(ge=0, description="simulated time of the step (s)")
    offset: tuple[Number, Number, Number, Number, Number, Number] = Field(
        description="step [X, Y, Z, W, P, R] in world (mm, deg), rotation about the part origin"
    )


class PartMotionConfig(BaseModel):
    """How the simulated part moves during a job."""

    model_config = ConfigDict(extra="forbid", allow_inf_nan=False)

    step_between_holes_mm: Number = Field(
        0.0,
        ge=0,
        description="random step of this size (mm, random direction in the table plane) at every gross robot move",
    )
    step_between_holes_deg: Number = Field(
        0.0,
        ge=0,
        description="random rotation of this size (deg, about the vertical) at every gross robot move",
    )
    steps: list[TimedStep] = Field(default_factory=list, description="explicit timed steps")
    drift_mm_s: tuple[Number, Number, Number] = Field(
        (0.0, 0.0, 0.0), description="constant drift velocity in world (mm/s)"
    )
    drift_deg_s: Number = Field(
        0.0, description="constant rotation rate about the vertical (deg/s)"
    )


class PartMotion:
    """The true ``part2world`` over time."""

    def __init__(
        self, config: PartMotionConfig, part2world_start: np.ndarray, rng: np.random.Generator
    ) -> None:
        self.config = config
        self._base = part2world_start.copy()
        self._rng = rng
        self._timed = sorted(config.steps, key=lambda s: s.at_s)
        self.step_count = 0

    def part2world(self, t_s: float) -> np.ndarray:
        """True part pose at time ``t_s`` (s)."""
        T = self._base.copy()
        for step in self._timed:
            if step.at_s <= t_s:
                T = _step(T, pose_from_xyzwpr(step.offset))
        drift = np.asarray(self.config.drift_mm_s) * t_s
        if drift.any() or self.config.drift_deg_s:
            D = make_transform(wpr_to_matrix(0.0, 0.0, self.config.drift_deg_s * t_s), drift)
            T = _step(T, D)
        return T

    def on_gross_move(self, move: Any = None) -> None:
        """Called by the simulated world when the robot starts a blocking move; the
        part steps on gross moves (``kind == "move_to"``: between holes)."""
        if move is not None and getattr(move, "kind", "move_to") != "move_to":
            return
        c = self.config
        if c.step_between_holes_mm <= 0 and c.step_between_holes_deg <= 0:
            return
        angle = self._rng.uniform(0.0, 2 * np.pi)
        size = c.step_between_holes_mm * self._rng.uniform(0.5, 1.0)
        rot = c.step_between_holes_deg * self._rng.uniform(-1.0, 1.0)
        offset = (size * np.cos(angle), size * np.sin(angle), 0.0, 0.0, 0.0, rot)
        self._base = _step(self._base, pose_from_xyzwpr(offset))
        self.step_count += 1


def _step(part2world: np.ndarray, offset: np.ndarray) -> np.ndarray:
    """Apply an offset given in world axes, rotating about the part origin."""
    out = part2world.copy()
    out[:3, :3] = offset[:3, :3] @ part2world[:3, :3]
    out[:3, 3] = part2world[:3, 3] + offset[:3, 3]
    return out
