"""Waiting until the arm is still, judged from the tracker, before a teach step samples.

A teach step that measures right after a jog or a move trusts the robot's word that it
has arrived. A real arm (and the simulated one with ``dynamics``) still lags its
command and rings for a while after a fast move: a 10 Hz mode with damping 0.05
decays with a time constant of 1/(ζω) ≈ 0.3 s, so millimetres after a 1 m/s jog take
one to two seconds to fall below the tracker's noise. An integrator teaching a real
cell watches the readings until they stop changing; :func:`measure_still` does the
same: it slides a window over the tracker frames and takes the first window in which
the measured pose neither spreads nor drifts more than the tracker's noise allows
(:class:`StillSpec`), with a timeout and a clear error if the arm never comes to rest.

The teach steps watch the tool in the tracker's measurement frame (the sensor's, or a
dynamic reference's): the arm's rest, which a part moving under the tool does not
delay. ``relative_to`` watches it in another model's frame instead. Units: mm,
degrees, seconds.
"""

from __future__ import annotations

from collections import deque
from collections.abc import Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, Annotated

import numpy as np
from pydantic import Field

from dpc.correction import FrameGate, GateTimeout
from dpc.errors import AbortError, TeachError
from dpc.quantities import Count, Number, plausible
from dpc.recipe.schema import Strict
from dpc.spatial import invert, mean_pose, rotvec_from_matrix

if TYPE_CHECKING:
    from dpc.steps.context import JobContext


class StillSpec(Strict):
    """When the arm counts as still (judged from tracker frames, mm, deg, s).

    A window of frames is still when, over it, the watched pose's largest per-axis
    standard deviation is within ``spread_mm`` / ``spread_deg`` (ringing) and the means
    of its first and second halves differ by at most ``drift_mm`` / ``drift_deg`` on
    every axis (lag, creep). The defaults suit a C-Track (thesis §3.4: σ up to 0.019 mm
    along Z, correlated frame to frame): pure noise passes, a ringing of more than
    ≈ 0.07 mm amplitude does not; a noisier tracker needs larger values."""

    min_frames: Annotated[Count, Field(ge=4, le=1000)] = Field(
        10, description="frames of the shortest window judged (≈ 0.35 s at 29 Hz)"
    )
    spread_mm: Annotated[Number, plausible(0.001, 10.0, "mm")] = Field(
        0.05, gt=0, description="largest per-axis standard deviation of the position (mm)"
    )
    spread_deg: Annotated[Number, plausible(0.0001, 5.0, "deg")] = Field(
        0.05, gt=0, description="largest per-axis standard deviation of the orientation (deg)"
    )
    drift_mm: Annotated[Number, plausible(0.001, 10.0, "mm")] = Field(
        0.03, gt=0, description="largest difference of the two half-window means, per axis (mm)"
    )
    drift_deg: Annotated[Number, plausible(0.0001, 5.0, "deg")] = Field(
        0.03, gt=0, description="as drift_mm, for the orientation (deg)"
    )
    timeout_s: Annotated[Number, plausible(0.1, 600.0, "s")] = Field(
        10.0,
        gt=0,
        description="give up (a teach error, exit 3) if the arm is not still by then (s)",
    )


@dataclass(frozen=True)
class Motion:
    """How much a window of frames moved: largest per-axis standard deviation and
    half-window mean difference of the position (mm) and orientation (deg)."""

    spread_mm: float
    spread_deg: float
    drift_mm: float
    drift_deg: float

    def still(self, spec: StillSpec) -> bool:
        """True when every figure is within ``spec``."""
        return (
            self.spread_mm <= spec.spread_mm
            and self.spread_deg <= spec.spread_deg
            and self.drift_mm <= spec.drift_mm
            and self.drift_deg <= spec.drift_deg
        )

    def describe(self, spec: StillSpec) -> str:
        return (
            f"spread {self.spread_mm:.3f} mm / {self.spread_deg:.4f}° "
            f"(max {spec.spread_mm:g} / {spec.spread_deg:g}), drift {self.drift_mm:.3f} mm / "
            f"{self.drift_deg:.4f}° (max {spec.drift_mm:g} / {spec.drift_deg:g})"
        )


def pose_features(watched2ref: np.ndarray, R_first: np.ndarray) -> np.ndarray:
    """One frame's position (mm) and its rotation from ``R_first`` as a rotation vector
    (deg): six numbers whose spread and drift over a window describe the motion."""
    rv = np.degrees(rotvec_from_matrix(R_first.T @ watched2ref[:3, :3]))
    return np.concatenate([watched2ref[:3, 3], rv])


def features_motion(features: np.ndarray) -> Motion:
    """The :class:`Motion` of a window of :func:`pose_features` rows (N × 6, N ≥ 2)."""
    f = np.asarray(features, dtype=float)
    if f.ndim != 2 or f.shape[1] != 6 or len(f) < 2:
        raise ValueError("features_motion needs at least two rows of six features")
    spread = np.std(f, axis=0)
    half = len(f) // 2
    drift = np.abs(f[half:].mean(axis=0) - f[:half].mean(axis=0))
    return Motion(
        spread_mm=float(np.max(spread[:3])),
        spread_deg=float(np.max(spread[3:])),
        drift_mm=float(np.max(drift[:3])),
        drift_deg=float(np.max(drift[3:])),
    )


def window_motion(watched2ref: Sequence[np.ndarray]) -> Motion:
    """The :class:`Motion` of a sequence of poses (4×4, mm), at least 2."""
    T = np.asarray(watched2ref, dtype=float)
    if T.ndim != 3 or T.shape[0] < 2:
        raise ValueError("window_motion needs at least two 4×4 poses")
    R_first = T[0, :3, :3]
    return features_motion(np.array([pose_features(P, R_first) for P in T]))


@dataclass(frozen=True)
class StillMeasurement:
    """The mean ``model2sensor`` of each model over the still window (mm), how long the
    arm took to come to rest (s, from the call), the window's :class:`Motion` and the
    exposure times of its frames (s; for :meth:`dpc.steps.context.JobContext.truth_at`)."""

    poses: dict[str, np.ndarray]
    waited_s: float
    frames_skipped: int
    motion: Motion
    stamps: tuple[float, ...] = ()


def measure_still(
    ctx: JobContext,
    models: list[str],
    samples: int,
    spec: StillSpec,
    *,
    watch: str,
    relative_to: str | None = None,
    what: str = "the teach step",
) -> StillMeasurement:
    """Mean ``model2sensor`` (mm) of each of ``models`` over the first window of
    ``max(samples, spec.min_frames)`` consecutive valid frames, exposed after this call,
    in which ``watch`` (in the frame of ``relative_to``, else of the sensor) is still.

    Raises :class:`dpc.errors.TeachError` (exit 3) when no window is still within
    ``spec.timeout_s``, with the last window's figures; :class:`dpc.errors.AbortError`
    when tracking is lost for ``safety.tracking_timeout_s``."""
    need = [*models, *(m for m in (watch, relative_to) if m is not None and m not in models)]
    n = max(samples, spec.min_frames)
    clock = ctx.clock
    start = clock.now()
    gate = FrameGate(ctx.tracker, clock, need, ctx.recipe.safety.tracking_timeout_s, None, start)
    frames: deque[dict[str, np.ndarray]] = deque(maxlen=n)
    stamps: deque[float] = deque(maxlen=n)
    watched: deque[np.ndarray] = deque(maxlen=n)  # pose_features of each frame
    R_first: np.ndarray | None = None
    seen = 0
    motion: Motion | None = None
    while True:
        try:
            frame = gate.next()
        except GateTimeout as exc:
            raise AbortError(f"{what}: while measuring {', '.join(need)}: {exc.reason}") from None
        assert frame is not None
        seen += 1
        poses = {m: frame.pose(m) for m in need}
        frames.append(poses)
        stamps.append(float(frame.timestamp))
        pose = poses[watch]
        pose = pose if relative_to is None else invert(poses[relative_to]) @ pose
        if R_first is None:
            R_first = pose[:3, :3].copy()
        watched.append(pose_features(pose, R_first))
        if len(watched) == n:
            motion = features_motion(np.array(watched))
            if motion.still(spec):
                waited = clock.now() - start
                return StillMeasurement(
                    {m: mean_pose([f[m] for f in frames]) for m in models},
                    waited,
                    seen - n,
                    motion,
                    tuple(stamps),
                )
        if clock.now() - start > spec.timeout_s:
            where = f"relative to {relative_to}" if relative_to else "in the sensor frame"
            figures = motion.describe(spec) if motion is not None else f"only {seen} frames seen"
            raise TeachError(
                f"{what}: {watch} did not come to rest {where} within {spec.timeout_s:g} s: over "
                f"the last {n} frames, {figures}",
                hint="the arm still moves or vibrates (or the part does): give it longer "
                "(still.timeout_s), or, with a noisier tracker, raise still.spread_mm / drift_mm",
            )
