"""The path mode's geometry on the wire: a :class:`dpc.pathfollow.geometry.TimedPath`
as the controller's motion statements, and back.

The PC sends a path as points of the path buffer (``PATH_POINT``: PR[101..] on the
controller), each the tool pose in the user frame at the end of a motion statement:

- a line becomes ``L PR[i]`` (its end pose);
- an arc becomes ``C PR[i] PR[i+1]`` statements of at most :data:`MAX_ARC_DEG` each
  (a via pose half way and the end pose; a full circle is three of them, since a
  circular statement cannot start and end at the same point).

The controller (and the emulator, :func:`timed_from_points`) runs them from the
current pose at the requested speed. The statements and the path rebuilt from them
are the engine's (:mod:`dpc.pathfollow.statements`: an arc is the circle through its
start, via and end points, the tool orientation held or along the path); this module
writes them as the path buffer's points. Units: mm, degrees.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from dpc.pathfollow.geometry import TimedPath
from dpc.pathfollow.statements import (
    CircularMove,
    LinearMove,
    Motion,
    MotionError,
    motions_of,
    timed_from_motions,
)
from dpc_fanuc.protocol import MAX_PATH_POINTS, PathMotion

MAX_ARC_DEG = 120.0
"""Largest sweep of one circular statement (deg)."""


@dataclass(frozen=True)
class PathPoint:
    """One point of the path buffer: its motion statement and the tool pose at it
    (``tool2uframe``, 4×4, mm)."""

    motion: PathMotion
    tool2uframe: np.ndarray


def points_of(timed: TimedPath) -> list[PathPoint]:
    """The motion statements of ``timed`` (see the module docstring); ValueError when
    the path needs more than :data:`~dpc_fanuc.protocol.MAX_PATH_POINTS` points."""
    out: list[PathPoint] = []
    for m in motions_of(timed.path, max_arc_deg=MAX_ARC_DEG, aux_at=0.5, target_at=1.0):
        if isinstance(m, LinearMove):
            out.append(PathPoint(PathMotion.LINE, m.target2frame))
        else:
            out.append(PathPoint(PathMotion.CIRCLE_VIA, m.aux2frame))
            out.append(PathPoint(PathMotion.CIRCLE_END, m.target2frame))
    if len(out) > MAX_PATH_POINTS:
        raise ValueError(
            f"the path needs {len(out)} motion points; the controller's path buffer holds "
            f"{MAX_PATH_POINTS}"
        )
    return out


def check_sequence(motions: list[int]) -> str | None:
    """Why the motions of points 1..n are not a valid sequence (a via point not followed
    by an end point, an end point without its via point), or None when they are."""
    for i, m in enumerate(motions, start=1):
        if m not in PathMotion._value2member_map_:
            return f"point {i}: unknown motion {m}"
        if m == PathMotion.CIRCLE_VIA and (
            i == len(motions) or motions[i] != PathMotion.CIRCLE_END
        ):
            return f"point {i}: a circle's via point must be followed by its end point"
        if m == PathMotion.CIRCLE_END and (i == 1 or motions[i - 2] != PathMotion.CIRCLE_VIA):
            return f"point {i}: a circle's end point must follow its via point"
    return None


def timed_from_points(
    start2uframe: np.ndarray,
    points: list[PathPoint],
    speed_mm_s: float,
    accel_mm_s2: float,
    dwell_s: float,
    blend_mm: float = 0.0,
) -> TimedPath:
    """The path the motion statements ``points`` run from ``start2uframe`` (the current
    tool pose), on the engine's schedule (dwell, raised-cosine ramps at ``accel_mm_s2``,
    ``speed_mm_s``; ``blend_mm``: the corner blending of a tangent orientation,
    :class:`~dpc.pathfollow.geometry.PosePath`). ValueError saying which point when the
    sequence is invalid or the orientations are neither held nor along the path (the
    emulator's limit; a real controller interpolates any orientation)."""
    why = check_sequence([int(p.motion) for p in points])
    if why is not None:
        raise ValueError(why)
    motions: list[Motion] = []
    first_point: list[int] = []  # the point number each motion starts at
    i = 0
    while i < len(points):
        first_point.append(i + 1)
        if points[i].motion == PathMotion.LINE:
            motions.append(LinearMove(points[i].tool2uframe))
            i += 1
        else:
            motions.append(CircularMove(points[i].tool2uframe, points[i + 1].tool2uframe))
            i += 2
    try:
        return timed_from_motions(
            start2uframe, motions, speed_mm_s, accel_mm_s2, dwell_s, blend_mm=blend_mm
        )
    except MotionError as exc:
        raise ValueError(f"point {first_point[exc.index]}: {exc.reason}") from None
