"""The ``abb_egm`` robot's path fields (pydantic only). mm, degrees."""

from __future__ import annotations

from dpc_robotlink.config import Deg, Mm, Window
from dpc_robotlink.path_config import PathRobotFields
from pydantic import Field


class EgmPathFields(PathRobotFields):
    """How fast the corrections move the streamed path (:mod:`dpc_abb_egm.path`)."""

    path_mm_per_cycle: Mm = Field(
        0.1,
        gt=0,
        description="along a path, the correction added to the streamed poses grows by at most this "
        "per EGM cycle (mm; 0.1 mm per 4 ms = 25 mm/s, Fanuc DPM's rate); EGM's \\MaxSpeedDeviation "
        "for the path is the path's speed plus this rate",
    )
    path_deg_per_cycle: Deg = Field(
        0.025, gt=0, description="… and turns by at most this per cycle (deg; 6.25 °/s)"
    )
    path_lead_s: Window = Field(
        0.012,
        ge=0,
        description="the streamed path runs this far ahead of the schedule (s), the delay between a "
        "target and the robot's reference fed forward: one EGM cycle (the target answering the "
        "robot's message of cycle k is the position controller's input from cycle k+1: 4 ms) plus "
        "the low-pass filter's lag of a ramp, 1/(2π·\\LpFilter) (8 ms at 20 Hz); so the robot "
        "follows the schedule as the engine's response model of the arm expects (0: off)",
    )
