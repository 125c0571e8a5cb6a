"""Step ``follow_path``: check the path, approach it, run it with corrections
streamed while moving (:class:`~dpc.pathfollow.loop.PathLoop`), leave it, report it
(``rounds[].paths`` in ``report.json``). Runs in every round. The path maths lives in
:mod:`dpc.pathfollow`; ``docs/path-following.md`` tells the whole story.

What can be known before anything moves is refused with :class:`dpc.errors.RecipeError`
(exit 2): a robot that cannot follow paths, a part that is not tracked, a hole the part
does not have, a gap between segments, a speed or acceleration above the robot's limits
(:class:`~dpc.pathfollow.device.PathLimits`), and — once the part is measured and the
path placed in the user frame — a pose out of the robot's reach or outside
``workspace``. What happens while moving (tracking lost, the tool too far off the path,
a correction beyond the safety envelope, a DPM alarm) stops the robot on the path and
ends the job with :class:`dpc.errors.AbortError` (exit 5) after the path's entry and
every frame up to the stop were reported.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import TYPE_CHECKING, Any

import numpy as np

from dpc.errors import AbortError, DeviceError, RecipeError
from dpc.part import PartSpec
from dpc.pathfollow.device import PathFollower
from dpc.pathfollow.geometry import PosePath, SpeedProfile, TimedPath
from dpc.pathfollow.loop import PathLoop, PathOutcome, PathSettings
from dpc.pathfollow.params import FollowPathParams, build_path
from dpc.report.paths import PathResult, summarize_path
from dpc.spatial import invert, make_transform
from dpc.steps.base import Planned, StepBase, StepIssue
from dpc.steps.context import JobContext

if TYPE_CHECKING:
    from dpc.recipe.schema import Recipe
    from dpc.steps.base import Step

CHECK_SPACING_MM = 2.0
"""Reach is checked at path poses this far apart (mm)."""


def _refuse(msg: str, hint: str | None = None) -> RecipeError:
    return RecipeError(msg, hint=hint)


def check_robot(p: FollowPathParams, robot: object) -> PathFollower:
    """The robot must follow paths (:class:`PathFollower`) at the step's speed and
    acceleration; ``dpc validate`` runs this on the devices built in check mode."""
    if not isinstance(robot, PathFollower):
        raise _refuse(
            f"the robot ({type(robot).__name__}) cannot follow paths with modal "
            "corrections (no dpc.pathfollow.device.PathFollower)",
            hint="use a robot plugin that offers path correction (the sim robot does)",
        )
    limits = robot.path_limits()
    if p.speed_mm_s > limits.max_speed_mm_s:
        raise _refuse(
            f"path {p.id!r}: speed_mm_s {p.speed_mm_s:g} mm/s is above the robot's path limit "
            f"with modal DPM ({limits.max_speed_mm_s:g} mm/s)",
            hint="lower speed_mm_s",
        )
    if p.accel_mm_s2 > limits.max_accel_mm_s2:
        raise _refuse(
            f"path {p.id!r}: accel_mm_s2 {p.accel_mm_s2:g} is above the robot's "
            f"{limits.max_accel_mm_s2:g} mm/s²",
            hint="lower accel_mm_s2",
        )
    return robot


def check_static(p: FollowPathParams, ctx: JobContext) -> tuple[PosePath, PathFollower]:
    """Everything checkable without moving or measuring: the robot (:func:`check_robot`),
    a tracked part, the path on the part. Returns the path in the part frame and the
    robot as a :class:`PathFollower`."""
    robot = check_robot(p, ctx.robot)
    if ctx.tracked_part is None:
        raise _refuse(
            "the path is defined in the part frame, but the part is not tracked",
            hint="set models.part",
        )
    try:
        path2part = build_path(p, ctx.part)
    except ValueError as exc:
        raise _refuse(f"path {p.id!r}: {exc}") from None
    return path2part, robot


def check_placed(
    p: FollowPathParams, follower: PathFollower, path2uframe: PosePath, approach2uframe: np.ndarray
) -> None:
    """The path placed in the user frame: every pose (every ``CHECK_SPACING_MM``) and the
    approach within ``workspace`` and the robot's reach; RecipeError saying where."""
    n = max(2, int(np.ceil(path2uframe.length / CHECK_SPACING_MM)) + 1)
    s = np.linspace(0.0, path2uframe.length, n)
    poses = path2uframe.poses(s)
    if p.workspace is not None:
        lo, hi = np.asarray(p.workspace.min), np.asarray(p.workspace.max)
        for si, pose in zip([-1.0, *s], [approach2uframe, *poses], strict=True):
            x = pose[:3, 3]
            if np.any(x < lo) or np.any(x > hi):
                where = "the approach pose" if si < 0 else f"s = {si:.1f} mm"
                raise _refuse(
                    f"path {p.id!r} leaves the workspace at {where}: "
                    f"[{', '.join(f'{v:.1f}' for v in x)}] mm in uframe is outside "
                    f"min {list(p.workspace.min)} / max {list(p.workspace.max)}",
                    hint="the part is not where the path fits, or the workspace is too small",
                )
    try:
        follower.check_path(
            TimedPath(path2uframe, SpeedProfile(path2uframe.length, p.speed_mm_s, p.accel_mm_s2)),
            np.concatenate([approach2uframe[None], poses]),
        )
    except DeviceError as exc:
        raise _refuse(
            f"path {p.id!r} is out of the robot's reach: {exc}",
            hint="move the part, or change the path",
        ) from None


class FollowPath(StepBase):
    """The ``follow_path`` step (see the module docstring)."""

    each_round = True
    needs_uframe = True
    params: FollowPathParams

    def check(self, recipe: Recipe, part: PartSpec, before: Sequence[Step]) -> list[StepIssue]:
        """The path must be buildable on the part (holes, continuity, orientation,
        lead-in) and the part tracked."""
        issues = []
        if recipe.models.part is None:
            issues.append(
                StepIssue(
                    "the path is defined in the part frame, but the part is not tracked",
                    "set models.part",
                )
            )
        try:
            build_path(self.params, part)
        except ValueError as exc:
            issues.append(StepIssue(f"path {self.params.id!r}: {exc}", at=("segments",)))
        return issues

    def check_devices(self, ctx: JobContext) -> None:
        """Before anything moves: the robot follows paths at this speed and acceleration
        (:func:`check_robot`), the part is tracked and the path builds on it."""
        check_static(self.params, ctx)

    def plan(self, hole_ids: Sequence[str]) -> list[Planned]:
        """One path per run (the summary's "paths followed k/n")."""
        return [Planned("path", self.params.id)]

    def run(self, ctx: JobContext) -> dict[str, Any]:
        return run_follow_path(self.params, ctx).to_json()


def run_follow_path(p: FollowPathParams, ctx: JobContext) -> PathResult:
    """Run the step (see the module docstring); returns the path's report entry, which
    has also been handed to the report. Raises AbortError when the path was stopped."""
    path2part, follower = check_static(p, ctx)
    part_model = ctx.part_model
    s = ctx.recipe.safety
    settings = PathSettings(
        tool_model=ctx.tool_model,
        part_model=part_model,
        speed_mm_s=float(p.speed_mm_s),
        accel_mm_s2=float(p.accel_mm_s2),
        tracking_timeout_s=float(s.tracking_timeout_s),
        max_step_mm=float(s.max_step_mm),
        max_step_deg=float(s.max_step_deg),
        max_total_mm=float(s.max_total_mm),
        max_total_deg=float(s.max_total_deg),
        stop_deviation_mm=float(p.stop_deviation_mm),
        start_frames=int(p.start_frames),
        still_mm=float(p.still_mm),
        still_timeout_s=float(p.still_timeout_s),
        window_s=float(p.window_s),
        gain=float(p.gain),
        correct=bool(p.correct),
        extra_lag=bool(p.extra_lag),
        off_path_lag=bool(p.off_path_lag),
    )
    uframe2sensor = ctx.need_uframe()
    assert ctx.response is not None
    loop = PathLoop(
        ctx.tracker,
        ctx.robot,
        ctx.clock,
        uframe2sensor,
        ctx.response,
        settings,
        ctx.log_cycle,
        label=p.id,
        round_=ctx.round,
    )
    part2sensor = ctx.measure([part_model], max(3, p.start_frames))[part_model]
    path2uframe = path2part.transformed(invert(uframe2sensor) @ part2sensor)
    start = path2uframe.poses(0.0)
    back = make_transform(translation_mm=(0.0, 0.0, -float(p.approach_mm)))
    approach = start @ back
    check_placed(p, follower, path2uframe, approach)
    ctx.message(
        f"path {p.id}: {path2part.length:.1f} mm at {p.speed_mm_s:g} mm/s"
        + ("" if p.correct else " (uncorrected)")
    )
    ctx.robot.move_to(approach)
    if p.approach_mm > 0:
        ctx.robot.move_tool(invert(back))
    outcome = loop.run(path2part, part2sensor)
    if outcome.stale_plans:
        ctx.warn(
            f"path {p.id}: no tracker frame for longer than the latency and three frame "
            f"periods {outcome.stale_plans} time(s): the offsets planned from the last one "
            "waited for the next (a stalled tracker or PC)"
        )
    result = _result(p, path2part, outcome, ctx.round)
    if ctx.report is not None:
        ctx.report.add_path(result, outcome.samples)
    if outcome.status != "completed":
        raise AbortError(f"round {ctx.round} path {p.id}: {outcome.reason}")
    if p.approach_mm > 0:
        ctx.robot.move_tool(back)
    dev = result.deviation_true_mm or result.deviation_measured_mm or {}
    ctx.message(
        f"path {p.id}: {result.status}, deviation rms {dev.get('rms', float('nan')):.3f} mm "
        f"max {dev.get('max', float('nan')):.3f} mm"
    )
    return result


def _result(
    p: FollowPathParams, path2part: PosePath, outcome: PathOutcome, round_: int
) -> PathResult:
    res = summarize_path(
        outcome.samples,
        round_=round_,
        path_id=p.id,
        status=outcome.status,
        reason=outcome.reason,
        length_mm=path2part.length,
        speed_mm_s=float(p.speed_mm_s),
        lead_in_mm=float(p.lead_in_mm),
        tolerance_mm=float(p.tolerance_mm),
        orientation_tolerance_deg=float(p.orientation_tolerance_deg),
    )
    res.corrected = bool(p.correct)
    res.duration_s = None if outcome.duration_s is None else round(outcome.duration_s, 4)
    res.max_offset_mm = round(outcome.max_offset_mm, 4)
    if outcome.initial_error is not None:
        res.initial_error = {k: round(v, 5) for k, v in outcome.initial_error.as_dict().items()}
    return res
