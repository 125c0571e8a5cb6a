"""The ``__plugin__`` recipe step.

It __summary__.

The robot moves (FINE) to each commanded ``tool2uframe`` of ``poses``; once the tool
is still, the tracker's mean ``tool2sensor`` is taken into the user frame taught by an earlier step
(``uframe2sensor``), and the difference to the pose the robot reports is the robot's
absolute error there — what dpc's correction removes. The tracker's tool model frame
is taken as the TCP, as ``teach_uframe`` takes it.

Units: mm and degrees; poses are 4x4 transforms named ``a2b``. What ``run`` returns
is kept in ``report.json`` under ``meta.steps`` (``{index, kind, round, result}``).
"""

from __future__ import annotations

from typing import Any

import numpy as np
from dpc.spatial import invert, pose_from_xyzwpr, rotation_angle_deg
from dpc.steps import JobContext, StepBase
from dpc.steps.stillness import measure_still

from .config import __Plugin__Params

NAME = "__plugin__"


def pose_error(commanded2uframe: np.ndarray, measured2uframe: np.ndarray) -> dict[str, Any]:
    """The error of a measured tool pose against the commanded one, both in uframe:
    ``xyz_mm`` (measured - commanded, uframe axes, mm), ``position_mm`` (its length)
    and ``orientation_deg`` (the angle of the rotation between them, deg)."""
    xyz = measured2uframe[:3, 3] - commanded2uframe[:3, 3]
    angle = rotation_angle_deg(commanded2uframe[:3, :3].T @ measured2uframe[:3, :3])
    return {
        "xyz_mm": [round(float(v), 4) for v in xyz],
        "position_mm": round(float(np.linalg.norm(xyz)), 4),
        "orientation_deg": round(float(angle), 4),
    }


class __Plugin__(StepBase):
    """Satisfies :class:`dpc.steps.Step`; :class:`dpc.steps.StepBase` gives every member
    a default but :meth:`run` (no targets, no holes recorded)."""

    needs_uframe = True  # `dpc validate` refuses it before teach_uframe (or `uframe:`)
    params: __Plugin__Params

    def __init__(self, params: __Plugin__Params) -> None:
        super().__init__(params)
        self.each_round = params.every_round

    def run(self, ctx: JobContext) -> dict[str, Any]:
        """Move to each pose, measure, and return the errors (mm, deg)."""
        p = self.params
        sensor2uframe = invert(ctx.need_uframe())
        tool = ctx.tool_model
        checked = []
        for i, xyzwpr in enumerate(p.poses):
            ctx.robot.move_to(pose_from_xyzwpr(xyzwpr))
            still = measure_still(
                ctx, [tool], p.samples, p.still, watch=tool, what=f"{NAME} pose {i}"
            )
            error = pose_error(ctx.robot.pose(), sensor2uframe @ still.poses[tool])
            checked.append({"pose": [float(v) for v in xyzwpr], **error})
            where = f"round {ctx.round} {NAME} (steps[{ctx.step_index}]) pose {i}"
            if p.max_error_mm is not None and error["position_mm"] > p.max_error_mm:
                ctx.warn(
                    f"{where}: position error {error['position_mm']:.3f} mm "
                    f"(max_error_mm {p.max_error_mm:g})"
                )
            if p.max_error_deg is not None and error["orientation_deg"] > p.max_error_deg:
                ctx.warn(
                    f"{where}: orientation error {error['orientation_deg']:.3f}° "
                    f"(max_error_deg {p.max_error_deg:g})"
                )
        worst_mm = max(c["position_mm"] for c in checked)
        worst_deg = max(c["orientation_deg"] for c in checked)
        ctx.message(f"{NAME}: {len(checked)} poses, worst {worst_mm:.3f} mm / {worst_deg:.3f}°")
        return {"poses": checked, "max_position_mm": worst_mm, "max_orientation_deg": worst_deg}
