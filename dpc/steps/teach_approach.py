"""Step ``teach_approach``: teach each hole's approach pose relative to the tracked
part (thesis experiment 2, eq. 6.2)."""

from __future__ import annotations

from collections.abc import Sequence
from typing import Annotated, Any

from pydantic import Field

from dpc import frames
from dpc.correction import PartRelativeTarget
from dpc.devices import JogTarget
from dpc.errors import RecipeError
from dpc.part import PartSpec
from dpc.quantities import Number, plausible
from dpc.recipe.schema import HoleSelection, Recipe, Samples, Strict
from dpc.spatial import mean_pose, xyzwpr_from_pose
from dpc.steps.base import Step, StepIssue, TargetStep
from dpc.steps.context import JobContext


class TeachApproachParams(Strict):
    """Teach the approach pose of each hole relative to the part (experiment 2, eq. 6.2):
    the tool is jogged over the hole; tool and part are measured together."""

    holes: HoleSelection = "all"
    standoff_mm: Annotated[Number, plausible(None, 1000.0, "mm")] = Field(
        5.0, ge=0, description="height of the approach pose above the mouth (mm)"
    )
    samples: Samples = Field(20, ge=1, description="frames averaged for the taught pose")


class TeachApproach(TargetStep):
    """Jogs the tool over each hole and keeps its pose relative to the tracked part as
    the hole's target (which then follows the part)."""

    needs_uframe = True
    params: TeachApproachParams

    def check(self, recipe: Recipe, part: PartSpec, before: Sequence[Step]) -> list[StepIssue]:
        if recipe.models.part is not None:
            return []
        return [
            StepIssue(
                "needs a tracked part, but models.part is null",
                "set models.part to the tracker model of the part, "
                "or probe the holes instead (probe_holes)",
            )
        ]

    def run(self, ctx: JobContext) -> dict[str, Any]:
        p = self.params
        tool, part_model = ctx.tool_model, ctx.tracked_part
        if part_model is None:
            raise RecipeError("teach_approach needs a tracked part model", hint="set models.part")
        out = {}
        for hole_id in ctx.holes(p.holes):
            ctx.robot.jog(
                JogTarget(
                    kind="hole_approach",
                    description=f"jog the tool over hole {hole_id}, Z into the hole, {p.standoff_mm:g} mm above",
                    part=ctx.part.name,
                    hole=hole_id,
                    standoff_mm=p.standoff_mm,
                )
            )
            stamps: list[float] = []
            m = ctx.measure([tool, part_model], p.samples, stamps=stamps)
            approach2part = frames.approach_from_measurement(m[tool], m[part_model])
            # its ground truth: the true tool-in-part pose over the same exposures (the part
            # may drift under the still tool meanwhile), not the truth at the window's end
            truths = ctx.truth_at(stamps)
            true_a2p = None
            if truths and all(tool in t and part_model in t for t in truths):
                true_a2p = mean_pose(
                    [frames.approach_from_measurement(t[tool], t[part_model]) for t in truths]
                )
            ctx.targets[hole_id] = PartRelativeTarget(approach2part, part_model, true_a2p)
            out[hole_id] = {"approach2part": xyzwpr_from_pose(approach2part).round(4).tolist()}
        ctx.teach("approach", out)
        return out
