"""A path as a robot controller's motion statements, and back (device-free).

A robot that runs a path itself (Fanuc ``L``/``C``, KRL ``LIN``/``CIRC``, RAPID
``MoveL``/``MoveC``) is sent the path's motion statements; its emulator rebuilds the
engine's :class:`~dpc.pathfollow.geometry.TimedPath` from them to run it on the
simulated arm. Both directions live here; a plugin only writes the statements in its
own wire format (``dpc_fanuc.path``, ``dpc_robotlink.path_wire``).

- :class:`LinearMove`: a straight motion from where the previous one ended to a target
  pose;
- :class:`CircularMove`: a circular motion through an auxiliary pose toward a target
  pose, for a given sweep or (``sweep_deg`` None) up to the target.

:func:`motions_of` writes a path's segments as motions: a line is one linear motion to
its end pose; an arc is circular motions of at most ``max_arc_deg`` each, the auxiliary
and target poses at the fractions ``aux_at`` and ``target_at`` of each (Fanuc: ½ and 1,
≤ 120°, since a circular statement cannot end where it starts; KRL: ⅓ and ⅔ with the
angle, so one ``CIRC … CA 360`` is a full circle). Each pose is the path's tool pose
there on that segment without corner blending
(:meth:`~dpc.pathfollow.geometry.PosePath.pose_on`: a controller interpolates the
orientation between statements and blends corners its own way; the blend goes to an
emulator as a number of the run).

:func:`timed_from_motions` rebuilds the path from the start pose and the motions: lines,
arcs through start, aux and target (:func:`~dpc.pathfollow.geometry.arc_through`), the
tool orientation held or tangent (given, or told from the poses), the corner blending,
and the engine's speed profile; it refuses motions whose poses are not on that
orientation (an emulator runs held or tangent orientations only; a real controller
interpolates any; the poses are compared with the unblended orientation). Frame: the one the poses are in (the user frame); mm, degrees.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from dpc.pathfollow.geometry import (
    Line,
    PathGeometry,
    PosePath,
    Segment,
    SpeedProfile,
    TimedPath,
    ToolOrientation,
    arc_through,
)
from dpc.spatial import rotation_angle_deg

ORIENTATION_TOLERANCE_DEG = 0.01
"""How far a motion's pose may be turned from the rebuilt path's there (deg: a wire's
resolution of the angles and their rounding)."""


@dataclass(frozen=True)
class LinearMove:
    """A straight motion to ``target2frame`` (the tool pose at its end, 4×4, mm)."""

    target2frame: np.ndarray


@dataclass(frozen=True)
class CircularMove:
    """A circular motion from where the previous one ended through ``aux2frame`` toward
    ``target2frame`` (tool poses, 4×4, mm) for ``sweep_deg`` (0 < sweep ≤ 360), or up to
    the target when ``sweep_deg`` is None."""

    aux2frame: np.ndarray
    target2frame: np.ndarray
    sweep_deg: float | None = None


Motion = LinearMove | CircularMove


class MotionError(ValueError):
    """A motion that cannot be rebuilt: ``index`` (0-based) of the motion, ``reason``."""

    def __init__(self, index: int, reason: str) -> None:
        super().__init__(f"motion {index + 1}: {reason}")
        self.index, self.reason = index, reason


def motions_of(
    path: PosePath, *, max_arc_deg: float = 360.0, aux_at: float = 0.5, target_at: float = 1.0
) -> list[Motion]:
    """The motions of ``path`` (see the module docstring): an arc split into the fewest
    circular motions of at most ``max_arc_deg`` (deg), each with its aux and target poses
    at the fractions ``aux_at`` < ``target_at`` ≤ 1 of it and its sweep."""
    if not 0.0 < max_arc_deg <= 360.0:
        raise ValueError(f"max_arc_deg: must be in (0, 360], got {max_arc_deg:g}")
    if not 0.0 < aux_at < target_at <= 1.0:
        raise ValueError(f"need 0 < aux_at < target_at ≤ 1, got {aux_at:g}, {target_at:g}")
    out: list[Motion] = []
    for k, seg in enumerate(path.geometry.segments):
        if isinstance(seg, Line):
            out.append(LinearMove(path.pose_on(k, seg.length)))
            continue
        n = max(1, math.ceil(abs(seg.sweep_deg) / max_arc_deg - 1e-9))
        piece = seg.length / n
        for a in np.arange(n) * piece:
            out.append(
                CircularMove(
                    path.pose_on(k, a + aux_at * piece),
                    path.pose_on(k, a + target_at * piece),
                    abs(seg.sweep_deg) / n,
                )
            )
    return out


def segment_from(at: np.ndarray, motion: Motion) -> Segment:
    """The segment ``motion`` runs from the point ``at`` (mm); ValueError when it is of
    zero length or its three points are on a line."""
    at = np.asarray(at, dtype=float).reshape(3)
    if isinstance(motion, LinearMove):
        return Line(at.copy(), np.asarray(motion.target2frame[:3, 3], dtype=float).copy())
    return arc_through(at, motion.aux2frame[:3, 3], motion.target2frame[:3, 3], motion.sweep_deg)


def _end_point(seg: Segment) -> np.ndarray:
    return np.asarray(seg.point(np.array([seg.length])), dtype=float).reshape(3)


def timed_from_motions(
    start2frame: np.ndarray,
    motions: list[Motion],
    speed_mm_s: float,
    accel_mm_s2: float,
    dwell_s: float,
    *,
    orientation: str | None = None,
    blend_mm: float = 0.0,
) -> TimedPath:
    """The path ``motions`` run from ``start2frame`` (the current tool pose) on the
    engine's schedule (dwell, raised-cosine ramps at ``accel_mm_s2``, ``speed_mm_s``).
    ``orientation``: ``held`` / ``tangent``, or None to tell it from the poses (held when
    every pose has the start's rotation); ``blend_mm``: a tangent tool's corner blending
    (:class:`~dpc.pathfollow.geometry.PosePath`). MotionError naming the motion when one
    cannot be rebuilt or its poses are off that orientation; ValueError for the rest."""
    if not motions:
        raise ValueError("a path needs at least one motion")
    segs: list[Segment] = []
    at = np.asarray(start2frame[:3, 3], dtype=float)
    for i, m in enumerate(motions):
        try:
            segs.append(segment_from(at, m))
        except ValueError as exc:
            raise MotionError(i, str(exc)) from None
        at = _end_point(segs[-1])
    R0 = np.asarray(start2frame[:3, :3], dtype=float)
    poses = [
        [m.target2frame] if isinstance(m, LinearMove) else [m.aux2frame, m.target2frame]
        for m in motions
    ]
    if orientation is None:
        turned = (rotation_angle_deg(R0.T @ T[:3, :3]) for ps in poses for T in ps)
        orientation = "tangent" if any(a >= ORIENTATION_TOLERANCE_DEG for a in turned) else "held"
    geometry = PathGeometry(tuple(segs))
    path = PosePath(
        geometry,
        ToolOrientation(orientation, R0[:, 2], R0[:, 0]),
        0.0,
        float(blend_mm) if orientation == "tangent" else 0.0,
    )
    for i, (seg, ps) in enumerate(zip(segs, poses, strict=True)):
        for T in ps:
            u = seg.closest(np.asarray(T[:3, 3], dtype=float))[0]
            off = rotation_angle_deg(path.pose_on(i, u)[:3, :3].T @ T[:3, :3])
            if off > ORIENTATION_TOLERANCE_DEG:
                raise MotionError(
                    i,
                    f"its orientation is {off:.3f}° from a {orientation} orientation along the "
                    "path (the emulator runs held or tangent orientations only)",
                )
    profile = SpeedProfile(geometry.length, float(speed_mm_s), float(accel_mm_s2), float(dwell_s))
    return TimedPath(path, profile)


__all__ = [
    "ORIENTATION_TOLERANCE_DEG",
    "CircularMove",
    "LinearMove",
    "Motion",
    "MotionError",
    "motions_of",
    "segment_from",
    "timed_from_motions",
]
