"""What a robot offers to follow a path while taking corrections: the optional
capability :class:`PathFollower` (modal path correction, Fanuc DPM's *modal* mode
along a path) and its limits, and the simulation-only :class:`PathGroundTruth`.

Modal DPM (thesis §4.1, Fig. 4.2 a): the offsets are applied along the whole path of
the motion statements between ``Track DPM[i]`` and ``Track End``, not only at a
destination. The DPM schedule fixes the frame of the offsets (the user frame here),
the largest offset executed per interpolation period (ITP: 0.2 mm, 0.05°) and the
largest accumulated offset; each ITP the interpolator adds what the schedule allows of
the queued offsets to the path's interpolated pose. The robot runs the nominal path on
its own; the engine only streams offsets (:meth:`dpc.devices.Robot.apply`).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol, runtime_checkable

import numpy as np

from dpc.pathfollow.geometry import TimedPath


@dataclass(frozen=True)
class PathLimits:
    """A robot's limits for following a path with modal offsets (mm, deg, s).

    ``max_speed_mm_s``: the fastest tool speed along a path the robot runs with modal
    offsets; ``max_mm_per_itp`` / ``max_deg_per_itp``: the DPM schedule's per-ITP
    limits; ``max_total_mm`` / ``max_total_deg``: its largest accumulated offset."""

    max_speed_mm_s: float
    max_accel_mm_s2: float
    max_mm_per_itp: float
    max_deg_per_itp: float
    max_total_mm: float
    max_total_deg: float


@runtime_checkable
class PathFollower(Protocol):
    """Optional :class:`dpc.devices.Robot` capability: run a nominal path while
    executing uframe offsets (modal DPM). The robot must stand at the path's first
    pose (FINE) when the path starts."""

    itp_s: float

    def path_limits(self) -> PathLimits:
        """The robot's limits for paths (see :class:`PathLimits`)."""
        ...

    def check_path(self, path: TimedPath, samples: np.ndarray) -> None:
        """Raise :class:`dpc.errors.DeviceError` saying where and why when a pose of the
        path (``samples``: commanded ``tool2uframe`` poses, N×4×4, mm) is out of the
        robot's reach or joint limits; nothing moves."""
        ...

    def start_path(self, path: TimedPath) -> float:
        """Start running ``path`` (non-blocking) with modal offsets on; returns the job
        clock time (s) its schedule starts at (t = 0 of ``path``). ``apply`` queues
        offsets from now on; ``pending`` is what is not yet executed."""
        ...

    def path_running(self) -> bool:
        """True while the path's schedule has not ended (its last pose not commanded)."""
        ...

    def end_path(self, *, force: bool = False) -> None:
        """Leave modal mode once the path has ended (DeviceError while offsets are
        pending or the path still runs, unless ``force``). ``force`` is the safe stop:
        the robot holds where it is commanded now (a controlled stop on the path) and
        discards the offsets not yet executed."""
        ...


@runtime_checkable
class PathResumes(Protocol):
    """Optional capability of a :class:`PathFollower` that may hold its path's schedule
    while it runs: a robot whose path is streamed by this PC (ABB EGM pose mode) holds
    the last target while the stream stalls, and the schedule resumes where it was
    rather than jumping ahead. The loop reads where the schedule starts now."""

    def path_start_s(self) -> float:
        """The job clock time (s) the running path's schedule starts at now: what
        :meth:`PathFollower.start_path` returned, later by every hold since."""
        ...


@runtime_checkable
class PathGroundTruth(Protocol):
    """Optional capability of a simulated robot running a path: what its tool would
    do without the path's offsets, for reports only (the engine never controls on it)."""

    def uncorrected2tool(self) -> np.ndarray:
        """The true pose the tool would have now had no offset of the running path
        been applied, in the frame of the true tool now (4×4, mm)."""
        ...
