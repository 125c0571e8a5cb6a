"""``follow_path`` on the ``abb_egm`` robot (:class:`dpc.pathfollow.device.PathFollower`),
in EGM's **pose mode**: this PC streams the path's poses on the recipe's schedule plus the
corrections, one target per 4 ms EGM cycle; the RAPID module (``PATH_STREAM``) runs
``EGMActPose`` with the path's ``\\MaxSpeedDeviation`` / ``\\MaxPosDeviation`` and
``EGMRunPose \\NoWaitCond``; EGM's position controller moves the robot along the
targets through its filter (``controller/DPC_EGM.mod``, **untested on a controller**).

Why not EGM's *path correction* mode (``EGMSetupUC \\PathCorr``, ``EGMActMove``,
``EGMMoveL``/``EGMMoveC``, ``EgmSensorPathCorr``): there the controller runs the
programmed path and the sensor sends a position offset in *path coordinates* (the
directions across the path, y and z; none along it, no rotation) at most every 48 ms
(``\\SampleRate`` in multiples of 48 ms). dpc's path corrections are six-axis offsets in
the user frame on the engine's schedule — along the path too (the robot's error along
the path is part of the pose error) and in orientation — streamed at the controller's
cycle. Pose mode carries all of them at 250 Hz, and the schedule is the engine's own
(:class:`~dpc.pathfollow.geometry.TimedPath`, no second interpolator), where a ``MoveL``
would have the controller's velocity profile.

Each cycle the target is ``T = (R_c · R_path(t), p_path(t) + p_c)``: the path's pose at
the schedule time ``t`` with the correction added as DPM does (position added, rotation
pre-multiplied about the TCP, :func:`dpc.spatial.apply_correction`). The correction
``c`` moves toward the queued one by at most ``path_mm_per_cycle`` /
``path_deg_per_cycle`` per cycle; ``pending()`` is what is not yet in it. After a stop
(``end_path(force=True)``) the target holds at the pose of that moment.
"""

from __future__ import annotations

import math

import numpy as np
from dpc_robotlink.path_client import LinkedPath, LinkedPathFollower, path_rates

from dpc.records import Correction
from dpc.spatial import (
    angle_axis,
    make_transform,
    matrix_from_angle_axis,
    matrix_to_wpr,
    wpr_to_matrix,
)
from dpc_abb_egm.client import AbbEgmRobot

SPEED_MARGIN = 1.2
"""EGM's \\MaxSpeedDeviation for a path: this times the path's fastest speed (and turn
rate), plus the correction's rate."""


class _Offsets:
    """The correction of a streamed path: queued (``goal``) and in the targets (``sent``)."""

    def __init__(self) -> None:
        self.goal_lin, self.goal_R = np.zeros(3), np.eye(3)
        self.sent_lin, self.sent_R = np.zeros(3), np.eye(3)

    def drop_queue(self) -> None:
        self.goal_lin, self.goal_R = self.sent_lin.copy(), self.sent_R.copy()

    def rest(self) -> Correction:
        d = self.goal_lin - self.sent_lin
        w, p, r = matrix_to_wpr(self.goal_R @ self.sent_R.T)
        return Correction(float(d[0]), float(d[1]), float(d[2]), w, p, r)

    def step(self, mm: float, deg: float) -> bool:
        """Move the sent correction toward the queued one by at most ``mm`` / ``deg``."""
        d = self.goal_lin - self.sent_lin
        n = float(np.linalg.norm(d))
        if n > 0.0:
            self.sent_lin = self.sent_lin + (d if n <= mm else d * (mm / n))
        angle, axis = angle_axis(self.goal_R @ self.sent_R.T)
        if angle > 0.0:
            self.sent_R = matrix_from_angle_axis(min(angle, deg), axis) @ self.sent_R
        return n > 0.0 or angle > 0.0


class AbbEgmPathRobot(LinkedPathFollower, AbbEgmRobot):
    """The ``abb_egm`` robot with path correction (see the module docstring)."""

    _offsets: _Offsets | None = None
    _last_step_s: float | None = None
    path_holds: list[tuple[float, float]] = []  # noqa: RUF012 (replaced per path)
    """The holds of the running path's schedule: (job clock time, how long s)."""

    def _path_rate(self) -> tuple[float, float]:
        return float(self.config.path_mm_per_cycle), float(self.config.path_deg_per_cycle)

    def egm_path_limits(self, run: LinkedPath) -> tuple[float, float, float]:
        """``\\MaxSpeedDeviation`` (mm/s, deg/s) and ``\\MaxPosDeviation`` (mm) for the
        path: its speed and turn rate with a margin plus the correction's rate; its
        extent from the first pose plus the largest accumulated correction."""
        mm, deg = self._path_rate()
        v, w = path_rates(run.timed, self.itp_s)
        poses = run.timed.path.poses(np.linspace(0.0, run.timed.path.length, 200))
        extent = float(np.max(np.linalg.norm(poses[:, :3, 3] - poses[0, :3, 3], axis=1)))
        return (
            SPEED_MARGIN * v + mm / self.itp_s,
            SPEED_MARGIN * w + deg / self.itp_s,
            extent + float(self.config.path_max_total_mm) + 1.0,
        )

    def _run_path(self, run: LinkedPath) -> float:
        """``PATH_STREAM`` (EGMActPose with the path's limits, EGMRunPose); the
        schedule starts at the first EGM message after it (the targets hold at the
        first pose until then)."""
        speed, turn, extent = self.egm_path_limits(run)
        with self._state:
            self._offsets = _Offsets()
            self._last_step_s = None
            self.path_holds = []
            run.lead_s = float(self.config.path_lead_s)
        _, _, replied = self._start_stream("PATH_STREAM", speed, turn, extent)
        return math.ceil(max(replied, self.clock.now()) / self.itp_s) * self.itp_s

    # -- the stream's targets (under the state lock) --------------------------------------

    def _step_target(self) -> np.ndarray:
        run, off = self._path_run, self._offsets
        if run is None or off is None:
            return super()._step_target()
        mm, deg = self._path_rate()
        if off.step(mm, deg):
            self.corrections_sent += 1
        now = self.clock.now()
        self._hold_stalled(run, now)
        pose = run.timed.pose(run.schedule_s(now))
        target = make_transform(off.sent_R @ pose[:3, :3], pose[:3, 3] + off.sent_lin)
        # after the path the plain EGM target holds here (not where tracking started)
        self._sent, self._goal = target, target.copy()
        return target

    def _hold_stalled(self, run: LinkedPath, now: float) -> None:
        """A gap of the stream (this PC stalled, or the robot's messages did) held the
        robot at the last target: the schedule resumes where it was — its start moves
        by the gap, in whole cycles (the engine's lag model lies on their grid) — instead
        of the next target jumping ahead by the gap's travel (3 mm after 0.15 s at
        20 mm/s: the arm chasing it at \\MaxSpeedDeviation, its mode ringing, and the
        job's predictor taking the arm's lag for an error along the path)."""
        last, self._last_step_s = self._last_step_s, now
        if last is None or run.hold_s is not None or not run.t0_s < last < run.end_s:
            return
        held = round((now - last) / self.itp_s) - 1
        if held >= 2:
            run.t0_s += held * self.itp_s
            self.path_holds.append((last, held * self.itp_s))

    def _queue(self, lin: np.ndarray, wpr: np.ndarray) -> None:
        off = self._offsets
        if self._path_run is None or off is None:
            super()._queue(lin, wpr)
            return
        off.goal_lin = off.goal_lin + lin
        off.goal_R = wpr_to_matrix(*wpr) @ off.goal_R

    def _clear_queue(self) -> None:
        if self._path_run is not None and self._offsets is not None:
            self._offsets.drop_queue()
            return
        super()._clear_queue()

    def pending(self) -> Correction:
        """Along a path: the queued correction not yet in the streamed targets (mm, deg,
        work object); else as :meth:`AbbEgmRobot.pending`."""
        if self._path_run is None or self._offsets is None:
            return super().pending()
        self._raise_failure()
        with self._state:
            rest = self._offsets.rest()
        if rest.position_mm < 1e-9 and rest.orientation_deg < 1e-9:
            return Correction()
        return rest
