"""The recipe's ``follow_path`` step: its parameters (pydantic, every field described)
and how they become a :class:`~dpc.pathfollow.geometry.PosePath` in the part frame.

::

    - follow_path:
        id: top_edge
        segments:
          - line: {start: [-50, 50.8, 50.8], end: [50, 50.8, 50.8]}
        speed_mm_s: 20
    - follow_path:
        id: round_H1
        segments:
          - arc: {hole: H1, radius_mm: 40, sweep_deg: 360}
        speed_mm_s: 20

Units: mm, degrees, seconds; points and directions in the part frame.
"""

from __future__ import annotations

import math
import re
from typing import Annotated, Any, Literal

import numpy as np
from pydantic import BaseModel, Discriminator, Field, Tag, field_validator, model_validator

from dpc.pathfollow.geometry import Arc, Line, PathGeometry, PosePath, ToolOrientation
from dpc.quantities import XYZ, Count, Number, StrictModel, Vector3, plausible

_ID = re.compile(r"^[A-Za-z0-9][A-Za-z0-9_.-]{0,63}$")


class LineSpec(StrictModel):
    """A straight segment in the part frame (mm)."""

    start: XYZ = Field(description="where it starts [X, Y, Z] (mm, part frame)")
    end: XYZ = Field(description="where it ends [X, Y, Z] (mm, part frame)")

    @model_validator(mode="after")
    def _not_a_point(self) -> LineSpec:
        if math.dist(self.start, self.end) < 1e-3:
            raise ValueError(f"start and end coincide ({list(self.start)}): a line needs a length")
        return self


class ArcSpec(StrictModel):
    """A circular arc in the part frame, round a point (`center`) or a hole's mouth (`hole`)."""

    center: XYZ | None = Field(None, description="centre [X, Y, Z] (mm, part frame); or `hole`")
    hole: str | None = Field(
        None, description="a hole id of the part: the arc goes round its mouth (instead of center)"
    )
    normal: Vector3 | None = Field(
        None,
        description="normal of the arc's plane (part frame; sweep_deg turns counter-clockwise "
        "about it); default: out of the hole (minus its axis), else +Z",
    )
    radius_mm: Annotated[Number, plausible(0.1, 5000.0, "mm")] = Field(
        gt=0, description="radius (mm), > 0"
    )
    start_deg: Number = Field(
        0.0, ge=-360.0, le=360.0, description="angle where it starts, from `ref` (deg)"
    )
    sweep_deg: Number = Field(
        360.0,
        ge=-360.0,
        le=360.0,
        description="angle it sweeps (deg, ±; 360: a full circle; not 0)",
    )
    ref: Vector3 = Field(
        (1.0, 0.0, 0.0),
        description="in-plane direction of angle 0 (part frame; projected into the plane)",
    )

    @model_validator(mode="after")
    def _center_or_hole(self) -> ArcSpec:
        if (self.center is None) == (self.hole is None):
            raise ValueError("give exactly one of `center` and `hole`")
        if self.sweep_deg == 0:
            raise ValueError("sweep_deg is 0: an arc needs an angle")
        for name in ("normal", "ref"):
            v = getattr(self, name)
            if v is not None and math.hypot(*v) < 1e-9:
                raise ValueError(f"{name} {list(v)} is the zero vector: it needs a direction")
        return self


class LineStep(StrictModel):
    """A path segment: `- line: {start, end}` or `- arc: {center | hole, radius_mm, ...}`."""

    line: LineSpec = Field(description="a straight segment in the part frame (mm)")


class ArcStep(StrictModel):
    """A path segment: `- arc: {center | hole, radius_mm, ...}`."""

    arc: ArcSpec = Field(
        description="a circular arc in the part frame, round a point (`center`) or a hole's "
        "mouth (`hole`)"
    )


def _segment_tag(value: Any) -> str | None:
    if isinstance(value, dict) and len(value) == 1:
        key = next(iter(value))
        return key if key in ("line", "arc") else None
    if isinstance(value, BaseModel):
        return "line" if isinstance(value, LineStep) else "arc"
    return None


SegmentSpec = Annotated[
    Annotated[LineStep, Tag("line")] | Annotated[ArcStep, Tag("arc")],
    Discriminator(
        _segment_tag,
        custom_error_type="segment_kind",
        custom_error_message="a segment is a mapping with one key: line or arc",
    ),
]


class Workspace(StrictModel):
    """A box in the user frame every pose of the path (and its approach) must stay in."""

    min: XYZ = Field(description="lowest corner [X, Y, Z] (mm, uframe)")
    max: XYZ = Field(description="highest corner [X, Y, Z] (mm, uframe)")

    @model_validator(mode="after")
    def _ordered(self) -> Workspace:
        if any(lo >= hi for lo, hi in zip(self.min, self.max, strict=True)):
            raise ValueError(
                f"min {list(self.min)} must be below max {list(self.max)} on every axis"
            )
        return self


class FollowPathParams(StrictModel):
    """Run the tool along a path defined in the part frame (a line, an arc, or a chain
    of them), correcting it from the tracker while it moves (modal DPM). The robot
    approaches the first pose from ``approach_mm`` back along the tool axis, runs the
    path at ``speed_mm_s`` and leaves the same way; the report gives the deviation from
    the path along its length, without the first ``lead_in_mm``."""

    id: str = Field(description="name of this path in the report (letters, digits, _ . -)")
    segments: list[SegmentSpec] = Field(
        min_length=1,
        description="the path: `line: {start, end}` and `arc: {center | hole, radius_mm, ...}` "
        "segments, each starting where the previous one ends",
    )
    speed_mm_s: Annotated[Number, plausible(0.1, 5000.0, "mm/s")] = Field(
        gt=0, description="tool speed along the path (mm/s)"
    )
    accel_mm_s2: Annotated[Number, plausible(1.0, 50_000.0, "")] = Field(
        500.0,
        gt=0,
        description="peak acceleration of the speed ramps at the ends (mm/s²); lowered so that a ramp lasts at least 1.5 periods of the response model's structural mode (no ringing at the stop)",
    )
    standoff_mm: Annotated[Number, plausible(None, 1000.0, "mm")] = Field(
        5.0, ge=0, description="the tool point this far back from the path along the tool axis (mm)"
    )
    tool_z: Vector3 = Field(
        (0.0, 0.0, -1.0),
        description="direction of the tool axis (its z) in the part frame; default: pointing down "
        "onto the top face",
    )
    tool_x: Vector3 = Field(
        (1.0, 0.0, 0.0),
        description="direction of the tool's x axis in the part frame (projected off tool_z), "
        "with orientation 'held'",
    )
    orientation: Literal["held", "tangent"] = Field(
        "held",
        description="'held': one tool orientation along the whole path; 'tangent': the tool's x "
        "axis along the path (the tool turns with an arc)",
    )
    corner_blend_mm: Annotated[Number, plausible(None, 1000.0, "mm")] = Field(
        10.0,
        ge=0,
        description="with orientation 'tangent': the tool's turn about its axis is blended over "
        "this arc length where segments meet (its turn rate ramps instead of stepping where a "
        "line meets an arc, which the arm's lag would turn into an orientation error); 0: "
        "exactly tangent. Ignored with 'held'",
    )
    approach_mm: Annotated[Number, plausible(None, 1000.0, "mm")] = Field(
        20.0, ge=0, description="approach and leave distance along the tool axis (mm)"
    )
    lead_in_mm: Annotated[Number, plausible(None, 10_000.0, "mm")] = Field(
        10.0,
        ge=0,
        description="the first part of the path not counted in the deviation figures (mm): the "
        "correction converging while the robot accelerates",
    )
    tolerance_mm: Annotated[Number, plausible(0.001, 20.0, "mm")] = Field(
        0.1,
        gt=0,
        description="the band the path should stay in (mm): the report's status and the plot's band",
    )
    orientation_tolerance_deg: Annotated[Number, plausible(0.001, 20.0, "deg")] = Field(
        0.05,
        gt=0,
        description="the band for the tool orientation (deg): the report's status and the plot",
    )
    correct: bool = Field(
        True, description="stream corrections (false: run the nominal path uncorrected, measured)"
    )
    start_frames: Annotated[Count, Field(ge=3, le=1000)] = Field(
        10, description="frames at the start pose, the tool still, for the first correction"
    )
    still_mm: Annotated[Number, plausible(0.001, 10.0, "mm")] = Field(
        0.04,
        gt=0,
        description="the tool counts as still at the start when the standard deviation of its "
        "position over start_frames is at most this (mm): the arm's ringing after the approach",
    )
    still_timeout_s: Annotated[Number, plausible(0.01, 600.0, "s")] = Field(
        5.0, gt=0, description="stop when the tool is not still at the start after this (s)"
    )
    stop_deviation_mm: Annotated[Number, plausible(0.01, 500.0, "mm")] = Field(
        5.0, gt=0, description="stop the path safely when the tool is measured this far off it (mm)"
    )
    window_s: Annotated[Number, plausible(0.01, 10.0, "s")] = Field(
        0.7,
        gt=0,
        description="the predictor's window of frames (s): a line through the disturbance "
        "seen over this long is extrapolated over the latency",
    )
    gain: Number = Field(
        0.3,
        gt=0,
        le=1,
        description="fraction of the gap between the offset needed and the offsets sent that "
        "each frame sends (1: all at once; lower averages the tracker noise down)",
    )
    extra_lag: bool = Field(
        True,
        description="estimate online how much more the arm lags than its response model "
        "(from the known speed schedule, where the speed changes) and leave that lag "
        "along the path uncorrected, like the modelled one (false: the model's lag only)",
    )
    off_path_lag: bool = Field(
        True,
        description="take out ahead the part of the arm's predicted lag (response model) that "
        "leaves the path — on an arc the arm cuts inside, at a tangent tool's join its turn lags "
        "its position — leaving the delay along the path alone (false: none of the model's lag "
        "is corrected)",
    )
    workspace: Workspace | None = Field(
        None,
        description="a box in the user frame the path and its approach must stay in (the cell's "
        "safety envelope); checked once the part is measured, before the robot moves",
    )

    @field_validator("id")
    @classmethod
    def _id(cls, v: str) -> str:
        if not _ID.match(v):
            raise ValueError(
                f"{v!r}: use letters, digits and _ . - (at most 64, starting with a letter or digit)"
            )
        return v

    @model_validator(mode="after")
    def _directions(self) -> FollowPathParams:
        z = np.asarray(self.tool_z, dtype=float)
        if np.linalg.norm(z) < 1e-9:
            raise ValueError("tool_z is the zero vector: it needs a direction")
        x = np.asarray(self.tool_x, dtype=float)
        if self.orientation == "held" and np.linalg.norm(np.cross(x, z)) < 1e-6 * max(
            np.linalg.norm(x), 1e-12
        ) * np.linalg.norm(z):
            raise ValueError(
                f"tool_x {list(self.tool_x)} is parallel to tool_z: it gives no x axis"
            )
        return self


def build_path(params: FollowPathParams, part: Any) -> PosePath:
    """The step's path in the part frame. ``part`` (:class:`dpc.part.PartSpec`) resolves
    ``hole`` references. Raises ValueError saying which segment and why (a hole the part
    does not have, a gap between segments, an orientation the path cannot take)."""
    segs = []
    for i, spec in enumerate(params.segments):
        where = f"segments[{i}]"
        try:
            if isinstance(spec, LineStep):
                segs.append(Line(np.array(spec.line.start), np.array(spec.line.end)))
                continue
            a = spec.arc
            if a.hole is not None:
                ids = list(part.hole_ids()) if part is not None else []
                if a.hole not in ids:
                    raise ValueError(
                        f"hole {a.hole!r} is not a hole of the part (holes: {', '.join(ids) or 'none'})"
                    )
                hole = part.hole(a.hole)
                center = np.asarray(hole.center, dtype=float)
                normal = (
                    -np.asarray(hole.axis, dtype=float) if a.normal is None else np.array(a.normal)
                )
            else:
                center = np.asarray(a.center, dtype=float)
                normal = np.array((0.0, 0.0, 1.0) if a.normal is None else a.normal)
            ref = np.asarray(a.ref, dtype=float)
            if np.linalg.norm(np.cross(ref, normal)) < 1e-6 * np.linalg.norm(ref) * np.linalg.norm(
                normal
            ):
                # the default ref along the normal: fall back to the part's y axis
                ref = np.array((0.0, 1.0, 0.0)) if a.ref == (1.0, 0.0, 0.0) else ref
            segs.append(
                Arc(center, normal, float(a.radius_mm), float(a.start_deg), float(a.sweep_deg), ref)
            )
        except ValueError as exc:
            raise ValueError(f"{where}: {exc}") from None
    geometry = PathGeometry(tuple(segs))
    if params.lead_in_mm >= geometry.length:
        raise ValueError(
            f"lead_in_mm {params.lead_in_mm:g} mm is not shorter than the path "
            f"({geometry.length:.1f} mm): nothing would be measured"
        )
    orientation = ToolOrientation(
        params.orientation,
        np.array(params.tool_z, dtype=float),
        np.array(params.tool_x, dtype=float),
    )
    blend = float(params.corner_blend_mm) if params.orientation == "tangent" else 0.0
    return PosePath(geometry, orientation, float(params.standoff_mm), blend)
