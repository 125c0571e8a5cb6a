"""The path mode's geometry on the wire: a :class:`dpc.pathfollow.geometry.TimedPath`
as the controller's motion statements, and back.

The PC sends a path as points of the path buffer (``PATH_POINT``: PR[101..] on the
controller), each the tool pose in the user frame at the end of a motion statement:

- a line becomes ``L PR[i]`` (its end pose);
- an arc becomes ``C PR[i] PR[i+1]`` statements of at most :data:`MAX_ARC_DEG` each
  (a via pose half way and the end pose; a full circle is three of them, since a
  circular statement cannot start and end at the same point).

The controller (and the emulator, :func:`timed_from_points`) runs them from the
current pose at the requested speed. The emulator rebuilds the same lines and arcs
from the points (an arc is the circle through its start, via and end points) and the
tool orientation along them (held, or the tool's x axis along the path: what a
circular statement does when the orientations of its three points are so), to run
the path on its simulated arm with the schedule the engine planned
(:class:`~dpc.pathfollow.geometry.SpeedProfile`). Units: mm, degrees.
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass

import numpy as np

from dpc.pathfollow.geometry import (
    Arc,
    Line,
    PathGeometry,
    PosePath,
    SpeedProfile,
    TimedPath,
    ToolOrientation,
)
from dpc.spatial import rotation_angle_deg
from dpc_fanuc.protocol import MAX_PATH_POINTS, PathMotion

MAX_ARC_DEG = 120.0
"""Largest sweep of one circular statement (deg)."""

ORIENTATION_TOLERANCE_DEG = 0.01
"""How far a point's orientation may be from the rebuilt path's (deg; the wire's 1e-4°
resolution of W, P, R and rounding)."""


@dataclass(frozen=True)
class PathPoint:
    """One point of the path buffer: its motion statement and the tool pose at it
    (``tool2uframe``, 4×4, mm)."""

    motion: PathMotion
    tool2uframe: np.ndarray


def points_of(timed: TimedPath) -> list[PathPoint]:
    """The motion statements of ``timed`` (see the module docstring); ValueError when
    the path needs more than :data:`~dpc_fanuc.protocol.MAX_PATH_POINTS` points."""
    path = timed.path
    out: list[PathPoint] = []
    start = 0.0
    for seg in path.geometry.segments:
        end = start + seg.length
        if isinstance(seg, Line):
            out.append(PathPoint(PathMotion.LINE, path.poses(end)))
        else:
            n = max(1, math.ceil(abs(seg.sweep_deg) / MAX_ARC_DEG - 1e-9))
            edges = np.linspace(start, end, n + 1)
            for a, b in itertools.pairwise(edges):
                out.append(PathPoint(PathMotion.CIRCLE_VIA, path.poses(0.5 * (a + b))))
                out.append(PathPoint(PathMotion.CIRCLE_END, path.poses(b)))
        start = end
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


def _arc_through(p0: np.ndarray, pv: np.ndarray, p1: np.ndarray, where: str) -> Arc:
    """The circular arc from ``p0`` through ``pv`` to ``p1`` (mm)."""
    a, b = pv - p0, p1 - pv
    n = np.cross(a, b)
    nn = float(np.linalg.norm(n))
    if nn < 1e-9 * max(1.0, float(np.linalg.norm(a)) * float(np.linalg.norm(b))):
        raise ValueError(f"{where}: the start, via and end points are on a line")
    normal = n / nn
    # circumcentre of the triangle p0, pv, p1
    u, v = pv - p0, p1 - p0
    w = np.cross(u, v)
    center = p0 + (np.dot(u, u) * np.cross(v, w) + np.dot(v, v) * np.cross(w, u)) / (
        2.0 * float(np.dot(w, w))
    )
    radius = float(np.linalg.norm(p0 - center))
    ref = (p0 - center) / radius
    y = np.cross(normal, ref)
    d = p1 - center
    sweep = math.degrees(math.atan2(float(d @ y), float(d @ ref))) % 360.0
    if sweep < 1e-6:
        sweep = 360.0
    return Arc(center, normal, radius, 0.0, sweep, ref)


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
    :class:`~dpc.pathfollow.geometry.PosePath`). ValueError saying which point when the sequence is invalid or the
    orientations are neither held nor along the path (the emulator's limit; a real
    controller interpolates any orientation)."""
    why = check_sequence([int(p.motion) for p in points])
    if why is not None:
        raise ValueError(why)
    segs: list[Line | Arc] = []
    prev = np.asarray(start2uframe[:3, 3], dtype=float)
    i = 0
    while i < len(points):
        p = points[i]
        if p.motion == PathMotion.LINE:
            end = p.tool2uframe[:3, 3]
            if float(np.linalg.norm(end - prev)) < 1e-3:
                raise ValueError(f"point {i + 1}: a line of zero length")
            segs.append(Line(prev.copy(), end.copy()))
            prev = end
            i += 1
        else:
            via, end = p.tool2uframe[:3, 3], points[i + 1].tool2uframe[:3, 3]
            segs.append(_arc_through(prev, via, end, f"point {i + 1}"))
            prev = end
            i += 2
    geometry = PathGeometry(tuple(segs))
    R0 = np.asarray(start2uframe[:3, :3], dtype=float)
    rots = [R0] + [p.tool2uframe[:3, :3] for p in points]
    mode = (
        "held"
        if all(rotation_angle_deg(R0.T @ R) < ORIENTATION_TOLERANCE_DEG for R in rots)
        else "tangent"
    )
    pose_path = PosePath(
        geometry,
        ToolOrientation(mode, R0[:, 2], R0[:, 0]),
        0.0,
        float(blend_mm) if mode == "tangent" else 0.0,
    )
    # every point's orientation must be the rebuilt path's there
    ends = np.cumsum([0.0] + [s.length for s in segs])
    s_of: list[float] = []
    k = 0
    for p in points:
        if p.motion == PathMotion.CIRCLE_VIA:
            s_of.append(0.5 * (ends[k] + ends[k + 1]))
        else:
            k += 1
            s_of.append(float(ends[k]))
    for idx, (p, s) in enumerate(zip(points, s_of, strict=True), start=1):
        off = rotation_angle_deg(pose_path.poses(s)[:3, :3].T @ p.tool2uframe[:3, :3])
        if off > ORIENTATION_TOLERANCE_DEG:
            raise ValueError(
                f"point {idx}: its orientation is {off:.3f}° from a {mode} orientation along "
                "the path (the emulator runs held or tangent orientations only)"
            )
    profile = SpeedProfile(geometry.length, float(speed_mm_s), float(accel_mm_s2), float(dwell_s))
    return TimedPath(pose_path, profile)
