"""A path over the command channel: the PC side turns a
:class:`~dpc.pathfollow.geometry.TimedPath` (the tool poses in the user frame on the
recipe's schedule) into the controller's motion statements, and the emulated controller
(:class:`PathAssembler`) turns them back into the same ``TimedPath`` for its simulated
arm (:meth:`dpc_sim.robot.SimRobot.start_path`: the sim robot's interpolation with its
kinematic errors and dynamics — there is no second interpolator).

The requests, in order (poses ``X Y Z A B C`` of the TCP in the user frame, mm, deg):

- ``PATH_BEGIN pose``: the path starts at the robot's current pose (it stands there, FINE);
- ``PATH_LIN pose``: a linear motion to ``pose`` (KRL ``LIN``, RAPID ``MoveL``);
- ``PATH_CIRC aux end angle``: a circular motion from where the last one ended through the
  auxiliary point ``aux`` toward ``end`` for ``angle`` degrees (KRL ``CIRC aux, end,
  CA angle``; RAPID ``MoveC`` splits it at most every 180°). ``aux`` and ``end`` are the
  points at a third and two thirds of the arc, so a full circle (which ends where it
  starts) is defined too;
- ``PATH_RUN speed accel dwell CONST|PATH [blend]``: run them at ``speed`` (mm/s) with a
  peak acceleration ``accel`` (mm/s²) after a ``dwell`` (s) at the start, the orientation
  constant (``CONST``: held) or turning with the path about the tool axis (``PATH``:
  tangent; KRL ``$ORI_TYPE = #CONSTANT`` / ``$CIRC_TYPE = #PATH``), ``blend`` the corner
  blending of a turning tool (mm of arc length, when the engine's path has it; the
  emulator's — a controller blends its own way). The reply's field is the time (s) from
  the reply to the schedule's start.

Numbers go with six decimals (1 nm, 1 µ°), so the emulator's path is the engine's to
far below the tracker's noise.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any

import numpy as np

from dpc.errors import DeviceError
from dpc.pathfollow.geometry import (
    Arc,
    Line,
    PathGeometry,
    PosePath,
    Segment,
    SpeedProfile,
    TimedPath,
    ToolOrientation,
)
from dpc.spatial import make_transform

from . import protocol as P

MAX_SEGMENTS = 64
"""Most motion statements in one path (the KRL/RAPID arrays are this long)."""

MODES = {"held": "CONST", "tangent": "PATH"}


def _num(v: float) -> str:
    return f"{float(v):.6f}"


def _pose_words(T: np.ndarray) -> tuple[str, ...]:
    return tuple(_num(v) for v in P.pose_args(T))


def _pose_on(path: PosePath, seg: Segment, u: float) -> np.ndarray:
    """The tool pose at arc length ``u`` of segment ``seg`` (not of the next one at a
    joint between two segments)."""
    R = path.orientation.rotations(np.atleast_2d(seg.tangent(np.array([u]))))[0]
    p = np.asarray(seg.point(np.array([u])), dtype=float).reshape(3)
    return make_transform(R, p - path.standoff_mm * R[:, 2])


def path_requests(timed: TimedPath) -> list[tuple[str, tuple[str, ...]]]:
    """The command-channel requests (command, arguments) of a path in the user frame
    (see the module docstring); ``PATH_RUN`` is the last."""
    path = timed.path
    segs = path.geometry.segments
    if len(segs) > MAX_SEGMENTS:
        raise DeviceError(
            f"the path has {len(segs)} segments; the controller program takes at most {MAX_SEGMENTS}"
        )
    out = [("PATH_BEGIN", _pose_words(path.poses(0.0)))]
    for seg in segs:
        L = seg.length
        if isinstance(seg, Line):
            out.append(("PATH_LIN", _pose_words(_pose_on(path, seg, L))))
        else:
            aux, end = _pose_on(path, seg, L / 3.0), _pose_on(path, seg, 2.0 * L / 3.0)
            words = (*_pose_words(aux), *_pose_words(end), _num(abs(seg.sweep_deg)))
            out.append(("PATH_CIRC", words))
    prof = timed.profile
    run = (_num(prof.speed_mm_s), _num(prof.accel_mm_s2), _num(prof.dwell_s))
    blend = float(getattr(path, "blend_mm", 0.0))
    more = (_num(blend),) if blend > 0.0 and path.orientation.mode == "tangent" else ()
    out.append(("PATH_RUN", (*run, MODES[path.orientation.mode], *more)))
    return out


def circle_through(p0: np.ndarray, p1: np.ndarray, p2: np.ndarray, angle_deg: float) -> Arc:
    """The arc from ``p0`` through ``p1`` toward ``p2`` for ``angle_deg`` (0 < angle ≤
    360) on the circle of the three points (mm); ValueError when they are (nearly) on a
    line."""
    a, b = p1 - p0, p2 - p0
    n = np.cross(a, b)
    nn = float(n @ n)
    if nn < 1e-12 * max(float(a @ a) * float(b @ b), 1e-30) or nn < 1e-12:
        raise ValueError("the circle's three points are on a line")
    center = p0 + (float(a @ a) * np.cross(b, n) + float(b @ b) * np.cross(n, a)) / (2.0 * nn)
    radius = float(np.linalg.norm(p0 - center))
    if not 0.0 < angle_deg <= 360.0:
        raise ValueError(f"a circular angle must be in (0, 360]°, got {angle_deg:g}")
    return Arc(center, n / math.sqrt(nn), radius, 0.0, angle_deg, (p0 - center) / radius)


class PathAssembler:
    """The emulated controller's side: collects ``PATH_BEGIN`` / ``PATH_LIN`` /
    ``PATH_CIRC`` and builds the :class:`TimedPath` at ``PATH_RUN`` (DeviceError saying
    which statement is wrong: the reply carries it)."""

    def __init__(self) -> None:
        self._start: np.ndarray | None = None
        self._segments: list[Segment] = []
        self._at: np.ndarray | None = None

    def commands(self) -> dict[str, Callable[[tuple[str, ...]], tuple[Any, ...]]]:
        """Handlers for :attr:`dpc_robotlink.server.ProgramServer.extra`."""
        return {"PATH_BEGIN": self.begin, "PATH_LIN": self.lin, "PATH_CIRC": self.circ}

    def begin(self, args: tuple[str, ...]) -> tuple[()]:
        self._start = P.pose_from_args(args)
        self._segments = []
        self._at = self._start[:3, 3].copy()
        return ()

    def _next(self, what: str) -> np.ndarray:
        if self._at is None:
            raise DeviceError(f"{what} before PATH_BEGIN")
        if len(self._segments) >= MAX_SEGMENTS:
            raise DeviceError(f"{what}: more than {MAX_SEGMENTS} motions in one path")
        return self._at

    def lin(self, args: tuple[str, ...]) -> tuple[()]:
        at = self._next("PATH_LIN")
        end = P.pose_from_args(args)[:3, 3]
        try:
            self._segments.append(Line(at, end))
        except ValueError as exc:
            raise DeviceError(f"PATH_LIN {len(self._segments) + 1}: {exc}") from None
        self._at = end.copy()
        return ()

    def circ(self, args: tuple[str, ...]) -> tuple[()]:
        at = self._next("PATH_CIRC")
        if len(args) != 13:
            raise P.LinkProtocolError("PATH_CIRC aux(X Y Z A B C) end(X Y Z A B C) angle")
        aux, end = P.pose_from_args(args[:6])[:3, 3], P.pose_from_args(args[6:12])[:3, 3]
        try:
            arc = circle_through(at, aux, end, P.number(args[12]))
        except ValueError as exc:
            raise DeviceError(f"PATH_CIRC {len(self._segments) + 1}: {exc}") from None
        self._segments.append(arc)
        self._at = np.asarray(arc.point(arc.length), dtype=float).reshape(3)
        return ()

    def timed(self, args: tuple[str, ...]) -> TimedPath:
        """The path of the statements so far on ``PATH_RUN``'s schedule."""
        if len(args) not in (4, 5) or args[3] not in MODES.values():
            raise P.LinkProtocolError("PATH_RUN speed accel dwell CONST|PATH [blend]")
        if self._start is None or not self._segments:
            raise DeviceError("PATH_RUN without a path (PATH_BEGIN and its motions first)")
        speed, accel, dwell = (P.number(a) for a in args[:3])
        mode = next(k for k, v in MODES.items() if v == args[3])
        blend = {"blend_mm": P.number(args[4])} if len(args) == 5 else {}
        R = self._start[:3, :3]
        try:
            geometry = PathGeometry(tuple(self._segments))
            orientation = ToolOrientation(mode, R[:, 2], R[:, 0])
            path = PosePath(geometry, orientation, 0.0, **blend)
            return TimedPath(path, SpeedProfile(geometry.length, speed, accel, dwell))
        except (ValueError, TypeError) as exc:
            raise DeviceError(f"PATH_RUN: {exc}") from None


def reach_command(robot: Any) -> Callable[[tuple[str, ...]], tuple[()]]:
    """``REACH pose`` on the simulated arm: DeviceError (code 4) when its inverse
    kinematics or joint limits refuse the pose (KRL ``INVERSE``, RAPID ``CalcJointT``)."""

    def reach(args: tuple[str, ...]) -> tuple[()]:
        robot.check_path(None, P.pose_from_args(args)[None])
        return ()

    return reach
