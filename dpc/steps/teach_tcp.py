"""Step ``teach_tcp``: teach the TCP from flange poses with the tool tip on one point."""

from __future__ import annotations

from typing import Annotated, Any

from pydantic import Field

from dpc import frames
from dpc.devices import JogTarget
from dpc.errors import TeachError
from dpc.quantities import WPR, XYZ, Number, plausible
from dpc.recipe.schema import Strict
from dpc.spatial import xyzwpr_from_pose
from dpc.steps.base import StepBase
from dpc.steps.context import JobContext
from dpc.steps.stillness import StillSpec, measure_still


class TeachTcpParams(Strict):
    """Teach the TCP: the tool tip touches one fixed point in N ≥ 3 orientations (the
    three-point method generalised, least squares)."""

    point: XYZ = Field(description="approximate fixed point (mm, uframe) the tip is jogged to")
    orientations: list[WPR] = Field(
        min_length=3, description="tool orientations [W, P, R] (deg), at least 3"
    )
    max_rms_mm: Annotated[Number, plausible(0.001, 50.0, "mm")] = Field(
        1.5,
        gt=0,
        description="refuse the result if the fit residual rms exceeds this (mm); the flange poses "
        "come from the robot's nominal kinematics, so an uncalibrated robot leaves ~0.3–1 mm",
    )
    still: StillSpec | None = Field(
        default_factory=StillSpec,
        description="read each flange pose only once the tracker sees the tool still (a window "
        "of still.min_frames; the arm lags and rings after a jog); null: at once (a tracker "
        "that cannot see the tool in these orientations)",
    )


class TeachTcp(StepBase):
    """Jogs the tip onto the point in each orientation and sets the fitted TCP."""

    params: TeachTcpParams

    def run(self, ctx: JobContext) -> dict[str, Any]:
        p = self.params
        robot = ctx.robot
        flanges = []
        waited = []
        for wpr in p.orientations:
            robot.jog(
                JogTarget(
                    kind="tip_on_point",
                    description=f"touch the fixed point with the tool tip at W,P,R {list(wpr)}",
                    point_uframe=tuple(p.point),
                    wpr_deg=tuple(wpr),
                )
            )
            if p.still is not None:
                rest = measure_still(
                    ctx,
                    [ctx.tool_model],
                    1,
                    p.still,
                    watch=ctx.tool_model,
                    what=f"teach_tcp at W,P,R {list(wpr)}",
                )
                waited.append(round(rest.waited_s, 3))
            flanges.append(robot.flange_pose())
        try:
            res = frames.tcp_from_flange_poses(flanges)
        except ValueError as exc:
            raise TeachError(
                f"cannot fit the TCP: {exc}", hint="use orientations that differ more"
            ) from None
        if res.rms_mm > p.max_rms_mm:
            raise TeachError(
                f"TCP fit residual {res.rms_mm:.3f} mm exceeds max_rms_mm {p.max_rms_mm:g} mm",
                hint="re-touch the point more carefully or use more different orientations",
            )
        robot.set_tcp(res.tool2flange)
        ctx.tool2flange = res.tool2flange
        info = {
            "tool2flange": xyzwpr_from_pose(res.tool2flange).round(4).tolist(),
            "rms_mm": round(float(res.rms_mm), 5),
        }
        if waited:
            info["still_after_s"] = waited
        ctx.teach("tcp", info)
        return info
