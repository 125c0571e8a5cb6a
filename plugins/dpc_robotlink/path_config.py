"""Config fields of a robot that follows paths over the command channel (pydantic
only: imported when dpc lists plugins). mm, degrees, seconds."""

from __future__ import annotations

from typing import Annotated

from pydantic import Field

from dpc.quantities import Number, StrictModel, plausible

from .config import Mm, OffsetDeg

MmS = Annotated[Number, plausible(0.1, 10_000.0, "mm/s")]
MmS2 = Annotated[Number, plausible(1.0, 100_000.0, "mm/s²")]


class PathRobotFields(StrictModel):
    """The limits a robot of :mod:`dpc_robotlink.path_client` states for ``follow_path``
    (:class:`dpc.pathfollow.device.PathLimits`); ``dpc validate`` refuses a path step
    beyond them."""

    path_max_speed_mm_s: MmS = Field(
        250.0,
        gt=0,
        description="fastest tool speed along a path corrected while moving (mm/s); an estimate for "
        "process paths (sealing, deburring) guided by a sensor",
    )
    path_max_accel_mm_s2: MmS2 = Field(
        2000.0, gt=0, description="largest path acceleration the robot is given (mm/s²)"
    )
    path_max_total_mm: Mm = Field(
        10.0,
        gt=0,
        description="largest accumulated correction along one path (mm); more is refused and stops "
        "the path (as Fanuc's DPM schedule limit; keep it within the controller's own: POSCORR, "
        "\\MaxPosDeviation)",
    )
    path_max_total_deg: OffsetDeg = Field(
        2.5, gt=0, description="… and the largest accumulated rotation (deg)"
    )
