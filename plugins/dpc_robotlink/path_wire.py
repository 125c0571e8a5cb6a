"""A path over the command channel: the PC side turns a
:class:`~dpc.pathfollow.geometry.TimedPath` (the tool poses in the user frame on the
recipe's schedule) into the controller's motion statements, and the emulated controller
(:class:`PathAssembler`) turns them back into the same ``TimedPath`` for its simulated
arm (:meth:`dpc_sim.robot.SimRobot.start_path`: the sim robot's interpolation with its
kinematic errors and dynamics — there is no second interpolator). The statements and
the path rebuilt from them are the engine's (:mod:`dpc.pathfollow.statements`); this
module writes and reads them as command-channel requests.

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

from collections.abc import Callable
from typing import Any

import numpy as np

from dpc.errors import DeviceError
from dpc.pathfollow.geometry import TimedPath
from dpc.pathfollow.statements import (
    CircularMove,
    LinearMove,
    Motion,
    MotionError,
    motions_of,
    segment_from,
    timed_from_motions,
)

from . import protocol as P

MAX_SEGMENTS = 64
"""Most motion statements in one path (the KRL/RAPID arrays are this long)."""

MODES = {"held": "CONST", "tangent": "PATH"}


def _num(v: float) -> str:
    return f"{float(v):.6f}"


def _pose_words(T: np.ndarray) -> tuple[str, ...]:
    return tuple(_num(v) for v in P.pose_args(T))


def path_requests(timed: TimedPath) -> list[tuple[str, tuple[str, ...]]]:
    """The command-channel requests (command, arguments) of a path in the user frame
    (see the module docstring); ``PATH_RUN`` is the last."""
    path = timed.path
    motions = motions_of(path, max_arc_deg=360.0, aux_at=1.0 / 3.0, target_at=2.0 / 3.0)
    if len(motions) > MAX_SEGMENTS:
        raise DeviceError(
            f"the path has {len(motions)} segments; the controller program takes at most "
            f"{MAX_SEGMENTS}"
        )
    out = [("PATH_BEGIN", _pose_words(path.poses(0.0)))]
    for m in motions:
        if isinstance(m, LinearMove):
            out.append(("PATH_LIN", _pose_words(m.target2frame)))
        else:
            words = (*_pose_words(m.aux2frame), *_pose_words(m.target2frame), _num(m.sweep_deg))
            out.append(("PATH_CIRC", words))
    prof = timed.profile
    run = (_num(prof.speed_mm_s), _num(prof.accel_mm_s2), _num(prof.dwell_s))
    blend = float(path.blend_mm)
    more = (_num(blend),) if blend > 0.0 and path.orientation.mode == "tangent" else ()
    out.append(("PATH_RUN", (*run, MODES[path.orientation.mode], *more)))
    return out


class PathAssembler:
    """The emulated controller's side: collects ``PATH_BEGIN`` / ``PATH_LIN`` /
    ``PATH_CIRC`` and builds the :class:`TimedPath` at ``PATH_RUN`` (DeviceError saying
    which statement is wrong: the reply carries it)."""

    def __init__(self) -> None:
        self._start: np.ndarray | None = None
        self._motions: list[Motion] = []
        self._names: list[str] = []
        self._at: np.ndarray | None = None

    def commands(self) -> dict[str, Callable[[tuple[str, ...]], tuple[Any, ...]]]:
        """Handlers for :attr:`dpc_robotlink.server.ProgramServer.extra`."""
        return {"PATH_BEGIN": self.begin, "PATH_LIN": self.lin, "PATH_CIRC": self.circ}

    def begin(self, args: tuple[str, ...]) -> tuple[()]:
        self._start = P.pose_from_args(args)
        self._motions, self._names = [], []
        self._at = self._start[:3, 3].copy()
        return ()

    def _add(self, what: str, motion: Motion) -> tuple[()]:
        """Check ``motion`` from where the last one ended and keep it."""
        if self._at is None:
            raise DeviceError(f"{what} before PATH_BEGIN")
        if len(self._motions) >= MAX_SEGMENTS:
            raise DeviceError(f"{what}: more than {MAX_SEGMENTS} motions in one path")
        name = f"{what} {len(self._motions) + 1}"
        try:
            seg = segment_from(self._at, motion)
        except ValueError as exc:
            raise DeviceError(f"{name}: {exc}") from None
        self._motions.append(motion)
        self._names.append(name)
        self._at = np.asarray(seg.point(np.array([seg.length])), dtype=float).reshape(3)
        return ()

    def lin(self, args: tuple[str, ...]) -> tuple[()]:
        return self._add("PATH_LIN", LinearMove(P.pose_from_args(args)))

    def circ(self, args: tuple[str, ...]) -> tuple[()]:
        if len(args) != 13:
            raise P.LinkProtocolError("PATH_CIRC aux(X Y Z A B C) end(X Y Z A B C) angle")
        aux, end = P.pose_from_args(args[:6]), P.pose_from_args(args[6:12])
        return self._add("PATH_CIRC", CircularMove(aux, end, P.number(args[12])))

    def timed(self, args: tuple[str, ...]) -> TimedPath:
        """The path of the statements so far on ``PATH_RUN``'s schedule."""
        if len(args) not in (4, 5) or args[3] not in MODES.values():
            raise P.LinkProtocolError("PATH_RUN speed accel dwell CONST|PATH [blend]")
        if self._start is None or not self._motions:
            raise DeviceError("PATH_RUN without a path (PATH_BEGIN and its motions first)")
        speed, accel, dwell = (P.number(a) for a in args[:3])
        mode = next(k for k, v in MODES.items() if v == args[3])
        blend = P.number(args[4]) if len(args) == 5 else 0.0
        try:
            return timed_from_motions(
                self._start, self._motions, speed, accel, dwell, orientation=mode, blend_mm=blend
            )
        except MotionError as exc:
            raise DeviceError(f"{self._names[exc.index]}: {exc.reason}") from None
        except (ValueError, TypeError) as exc:
            raise DeviceError(f"PATH_RUN: {exc}") from None


def reach_command(robot: Any) -> Callable[[tuple[str, ...]], tuple[()]]:
    """``REACH pose`` on the simulated arm: DeviceError (code 4) when its inverse
    kinematics or joint limits refuse the pose (KRL ``INVERSE``, RAPID ``CalcJointT``)."""

    def reach(args: tuple[str, ...]) -> tuple[()]:
        robot.check_path(None, P.pose_from_args(args)[None])
        return ()

    return reach
