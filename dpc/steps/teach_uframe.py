"""Step ``teach_uframe``: teach the user frame from three measured points (thesis
§5.2.4, eq. 5.1–5.4)."""

from __future__ import annotations

from typing import Annotated, Any

from pydantic import Field

from dpc import frames
from dpc.errors import TeachError
from dpc.quantities import XYZWPR, Number, plausible
from dpc.recipe.schema import Samples, Strict
from dpc.spatial import invert, pose_from_xyzwpr, xyzwpr_from_pose
from dpc.steps.base import StepBase
from dpc.steps.context import JobContext
from dpc.steps.stillness import StillSpec, measure_still


class TeachUFrameParams(Strict):
    """Teach the user frame from points A, B, C (thesis §5.2.4, eq. 5.1–5.4): the robot
    moves to A = B + d·X, B, and C = B + d·Y in its user frame while the tracker measures
    the tool."""

    origin: XYZWPR = Field(description="commanded tool pose at point B, in uframe (mm, deg)")
    distance_mm: Annotated[Number, plausible(1.0, 5000.0, "mm")] = Field(
        150.0, gt=0, description="jog distance d from B to A and to C (mm)"
    )
    samples: Samples = Field(10, ge=1, description="frames averaged per point")
    still: StillSpec | None = Field(
        default_factory=StillSpec,
        description="average only once the tool is still in the sensor frame, judged from the "
        "frames (the arm lags and rings after a move); null: the first frames after the move",
    )


class TeachUFrame(StepBase):
    """Moves the tool to A, B, C and sets ``ctx.uframe2sensor`` from the measured points."""

    teaches_uframe = True
    params: TeachUFrameParams

    def run(self, ctx: JobContext) -> dict[str, Any]:
        p = self.params
        tool = ctx.tool_model
        B = pose_from_xyzwpr(p.origin)
        A = B.copy()
        A[:3, 3] += (p.distance_mm, 0.0, 0.0)
        C = B.copy()
        C[:3, 3] += (0.0, p.distance_mm, 0.0)
        points = []
        waited = []
        for name, pose in zip("ABC", (A, B, C), strict=True):  # §5.2.4: A, −x to B, +y to C
            ctx.robot.move_to(pose)
            if p.still is None:
                points.append(ctx.measure([tool], p.samples)[tool][:3, 3])
                continue
            rest = measure_still(
                ctx, [tool], p.samples, p.still, watch=tool, what=f"teach_uframe point {name}"
            )
            points.append(rest.poses[tool][:3, 3])
            waited.append(round(rest.waited_s, 3))
        try:
            res = frames.uframe_from_points(*points)
        except ValueError as exc:  # degenerate measured points: the data, not a bug
            raise TeachError(
                f"cannot teach the user frame from the measured points: {exc}",
                hint="check that the tracker sees the tool follow the robot (A, B, C "
                f"{p.distance_mm:g} mm apart were commanded)",
            ) from None
        # The taught frame has its origin at B and (ideally) the axes of the robot's
        # uframe; the same construction on the commanded points gives taught2uframe,
        # so uframe2sensor = taught2sensor · inv(taught2uframe) carries the robot's origin.
        commanded = frames.uframe_from_points(A[:3, 3], B[:3, 3], C[:3, 3])
        ctx.uframe2sensor = res.uframe2sensor @ invert(commanded.uframe2sensor)
        info = {
            "uframe2sensor": xyzwpr_from_pose(ctx.uframe2sensor).round(4).tolist(),
            "angle_deg": round(float(res.angle_deg), 4),
        }
        if waited:
            info["still_after_s"] = waited
        ctx.teach("uframe", info)
        ctx.message(f"user frame taught: angle BA–BC {res.angle_deg:.3f}°")
        return info
