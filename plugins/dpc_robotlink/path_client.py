"""What the ``abb_egm`` and ``kuka_rsi`` robots share to follow a path while taking
corrections (:class:`dpc.pathfollow.device.PathFollower`): the limits from the config
(:class:`~dpc_robotlink.path_config.PathRobotFields`), the reach check over the command
channel (``REACH`` per pose), the start check, the path's clock, its end (``PATH_END``;
``FORCE``: stop on the path now) and the accumulated correction's limit.

A robot gives :meth:`LinkedPathFollower._run_path` (how its controller runs the path:
KUKA runs the motions itself while RSI corrects, ABB's EGM follows the poses this PC
streams) and :meth:`LinkedPathFollower._path_rate` (the correction's largest piece per
cycle). It is mixed in front of a :class:`~dpc_robotlink.streaming.StreamingArm`.
"""

from __future__ import annotations

import contextlib
import itertools
import math
from abc import abstractmethod
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from dpc.errors import DeviceError
from dpc.pathfollow.device import PathLimits
from dpc.pathfollow.geometry import TimedPath
from dpc.records import Correction
from dpc.spatial import rotation_angle_deg, wpr_to_matrix

from . import protocol as P
from .client import CommandRejected

START_MM = 0.5
START_DEG = 0.1
"""How close to the path's first pose the robot must stand when the path starts."""


@dataclass
class LinkedPath:
    """A path the robot runs: its schedule starts at ``t0_s`` (job clock; ``inf`` until
    the controller said when), ``hold_s`` the schedule time it holds at after a stop,
    ``lead_s`` how far ahead of the schedule the PC commands it (a filter's lag fed
    forward), ``lin_mm`` / ``R`` the corrections accepted so far."""

    timed: TimedPath
    t0_s: float = math.inf
    hold_s: float | None = None
    lead_s: float = 0.0
    lin_mm: np.ndarray = field(default_factory=lambda: np.zeros(3))
    R: np.ndarray = field(default_factory=lambda: np.eye(3))

    @property
    def end_s(self) -> float:
        return self.t0_s + self.timed.duration_s

    def schedule_s(self, now: float) -> float:
        """The schedule's time (s) the robot is commanded at, at job clock ``now``."""
        if self.hold_s is not None:
            return self.hold_s
        return min(max(now + self.lead_s - self.t0_s, 0.0), self.timed.duration_s)


class LinkedPathFollower:
    """See the module docstring (mixed in front of a ``StreamingArm``)."""

    _path_run: LinkedPath | None = None
    config: Any
    clock: Any
    link: Any
    itp_s: float
    NAME: str
    _state: Any
    _tracking: bool
    _failure: str | None

    @abstractmethod
    def _run_path(self, run: LinkedPath) -> float:
        """Start the path on the controller (``run`` is the robot's path from now on);
        the job clock time its schedule starts at."""

    @abstractmethod
    def _path_rate(self) -> tuple[float, float]:
        """The correction's largest piece per cycle (mm, deg)."""

    def path_limits(self) -> PathLimits:
        """The limits of the config (:class:`PathLimits`; no connection needed)."""
        c = self.config
        mm, deg = self._path_rate()
        return PathLimits(
            max_speed_mm_s=float(c.path_max_speed_mm_s),
            max_accel_mm_s2=float(c.path_max_accel_mm_s2),
            max_mm_per_itp=mm,
            max_deg_per_itp=deg,
            max_total_mm=float(c.path_max_total_mm),
            max_total_deg=float(c.path_max_total_deg),
        )

    def check_path(self, path: TimedPath, samples: np.ndarray) -> None:
        """Ask the controller (``REACH``) for every pose of ``samples`` (N×4×4,
        ``tool2uframe``); DeviceError naming the first it cannot reach. Nothing moves."""
        poses = np.asarray(samples, dtype=float)
        for i, pose in enumerate(poses):
            try:
                self.link.call("REACH", *P.pose_args(pose))
            except CommandRejected as exc:
                where = ", ".join(f"{v:.1f}" for v in pose[:3, 3])
                raise DeviceError(
                    f"{self.NAME}: path pose {i + 1} of {len(poses)} ({where} mm in the user "
                    f"frame) is out of reach: {exc.message}",
                    hint=exc.hint,
                ) from None

    def start_path(self, path: TimedPath) -> float:
        """Start ``path`` (non-blocking) with corrections on; the robot must stand at its
        first pose. Returns the job clock time of the schedule's start."""
        self._check_idle("start_path")  # type: ignore[attr-defined]
        here = self.pose()  # type: ignore[attr-defined]
        first = path.pose(0.0)
        off = float(np.linalg.norm(first[:3, 3] - here[:3, 3]))
        turn = rotation_angle_deg(first[:3, :3] @ here[:3, :3].T)
        if off > START_MM or turn > START_DEG:
            raise DeviceError(
                f"{self.NAME}: start_path() {off:.2f} mm / {turn:.2f}° away from the path's first pose",
                hint="move to the path's first pose (FINE) before starting it",
            )
        run = LinkedPath(path)
        with self._state:
            self._path_run = run
        try:
            t0 = self._run_path(run)
        except BaseException:
            # the controller may have started the path (no datagram came, say): stop it
            if self.link.open:
                with contextlib.suppress(DeviceError):
                    self.link.call("PATH_END", "FORCE", timeout_s=self.config.track_timeout_s)
            with self._state:
                self._tracking = False
                self._path_run = None
            raise
        # on the job clock's ITP grid, as the sim robot's (the engine's lag model of the
        # path is laid on that grid): the grid point at or before it — the reply took its
        # way here after the controller started (an in-process emulator's arm shares the
        # job clock and its grid); a real controller's IPO grid is within an ITP
        t0 = math.floor(t0 / self.itp_s + 1e-6) * self.itp_s
        with self._state:
            run.t0_s = t0
        return t0

    def path_start_s(self) -> float:
        """Where the running path's schedule starts now (job clock, s;
        :class:`dpc.pathfollow.device.PathResumes`): ``start_path``'s time, later by
        every hold of a streamed path (``inf`` without a path)."""
        run = self._path_run
        return math.inf if run is None else float(run.t0_s)

    def path_running(self) -> bool:
        """True until the path's schedule has commanded its last pose."""
        run = self._path_run
        return run is not None and run.hold_s is None and self.clock.now() < run.end_s

    def end_path(self, *, force: bool = False) -> None:
        """``PATH_END``: leave the path mode once it ended (DeviceError while it runs or
        corrections are pending, unless ``force``: then the robot stops on the path at
        once — ``PATH_END FORCE``, also when the stream failed — and the queue is
        discarded). A no-op without a path."""
        run = self._path_run
        if run is None:
            return
        if not force:
            self._raise_failure()  # type: ignore[attr-defined]
            if self.path_running():
                raise DeviceError(
                    f"{self.NAME}: end_path() while the path still runs",
                    hint="wait for its end, or end_path(force=True) to stop on the path",
                )
            if any(abs(v) > 1e-9 for v in self.pending()):  # type: ignore[attr-defined]
                raise DeviceError(
                    f"{self.NAME}: end_path() while corrections are pending",
                    hint="wait until pending() is zero, or end_path(force=True)",
                )
        else:
            with self._state:
                run.hold_s = run.schedule_s(self.clock.now())
                self._clear_queue()  # type: ignore[attr-defined]
        timeout = float(self.config.track_timeout_s) + 0.5
        try:
            if force and self.link.open:
                with contextlib.suppress(DeviceError):
                    self.link.call("PATH_END", "FORCE", timeout_s=timeout)
            elif self._failure is None:
                self.link.call("PATH_END", timeout_s=timeout)
        finally:
            with self._state:
                self._tracking = False
                self._path_run = None
        if not force:
            self._raise_failure()  # type: ignore[attr-defined]

    def apply(self, correction: Correction, measured_at_s: float | None = None) -> None:
        """During a path: refuse (DeviceError) a correction that takes the path's
        accumulated correction beyond ``path_max_total_mm`` / ``_deg``; then as the
        robot's own ``apply``."""
        run = self._path_run
        if run is None:
            super().apply(correction, measured_at_s)  # type: ignore[misc]
            return
        c = np.asarray(tuple(correction), dtype=float)
        lin = run.lin_mm + c[:3]
        R = wpr_to_matrix(*c[3:]) @ run.R if np.all(np.isfinite(c)) else run.R
        cfg = self.config
        if float(np.linalg.norm(lin)) > cfg.path_max_total_mm or (
            rotation_angle_deg(R) > cfg.path_max_total_deg
        ):
            raise DeviceError(
                f"{self.NAME}: accumulated path correction {float(np.linalg.norm(lin)):.3f} mm / "
                f"{rotation_angle_deg(R):.3f}° beyond path_max_total_mm {cfg.path_max_total_mm:g} / "
                f"path_max_total_deg {cfg.path_max_total_deg:g}",
                hint="the path is further from the part than the robot may correct",
            )
        super().apply(correction, measured_at_s)  # type: ignore[misc]
        run.lin_mm, run.R = lin, R


def path_rates(timed: TimedPath, cycle_s: float) -> tuple[float, float]:
    """The path's fastest tool speed (mm/s) and turn rate (deg/s), sampled per cycle."""
    t = np.arange(0.0, timed.duration_s + cycle_s, cycle_s)
    poses = timed.poses(t)
    v = np.linalg.norm(np.diff(poses[:, :3, 3], axis=0), axis=1) / cycle_s
    R = poses[:, :3, :3]
    turns = [rotation_angle_deg(b @ a.T) for a, b in itertools.pairwise(R)]
    return float(v.max(initial=0.0)), float(max(turns, default=0.0)) / cycle_s
