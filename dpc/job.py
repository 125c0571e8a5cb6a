"""Running a recipe: build the devices from plugins, run the steps (each a registered
:class:`dpc.steps.Step`: teach the user frame, the TCP, probe holes or teach approach
poses, insert, ...), repeat the steps that run each round for every round, and feed
the report as the job goes.

A step that fails for a known reason (a :class:`dpc.errors.DpcError`) stops the
job; what was logged stays logged and ``report.json`` says why.
"""

from __future__ import annotations

import enum
import sys
import time
from collections.abc import Callable, Mapping
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from pydantic import BaseModel

from dpc.clock import RealClock, SimClock
from dpc.devices import (
    Controller,
    DeviceContext,
    ModelNames,
    Robot,
    Tracker,
    robot_hand_over,
    robot_identity,
)
from dpc.errors import AbortError, DeviceError, DpcError
from dpc.manager import PluginManager
from dpc.part import PartSpec
from dpc.paths import PathPolicy
from dpc.plugin import PluginRef
from dpc.preload import import_run_libraries
from dpc.recipe.loader import LoadedRecipe, make_steps
from dpc.recipe.schema import step_kind
from dpc.report import HoleResult, Progress, RunReport
from dpc.report.results import HoleStatus, RunStatus
from dpc.response import (
    ROBOT_PRESETS,
    TRACKER_PRESETS,
    RobotResponse,
    TrackerResponse,
    load_response_file,
    with_hand_over,
)
from dpc.signals import Terminated
from dpc.spatial import pose_from_xyzwpr
from dpc.steps.context import JobContext, StepRecord
from dpc.steps.learned_start import learned_preview


class JobStatus(enum.StrEnum):
    """How a job ended (``report.json`` has the same but ``completed_with_failures``,
    which it reports as ``completed`` with failed holes)."""

    COMPLETED = "completed"
    COMPLETED_WITH_FAILURES = "completed_with_failures"
    ABORTED = "aborted"
    FAILED = "failed"
    INTERRUPTED = "interrupted"


@dataclass
class JobOutcome:
    """How a job ended: its :class:`JobStatus`, the error (None when completed), the
    report folder and files, the hole results and the process exit code."""

    status: JobStatus
    error: str | None
    out_dir: Path
    paths: dict[str, Path] = field(default_factory=dict)
    holes: list[HoleResult] = field(default_factory=list)
    exit_code: int = 0


class Job:
    """One run of a loaded recipe with the plugins of ``manager``."""

    def __init__(
        self,
        loaded: LoadedRecipe,
        out_dir: Path,
        manager: PluginManager,
        seed: int | None = None,
        progress: Progress | None = None,
        plots: bool = True,
        *,
        fresh: bool = False,
        check: bool = False,
        options: Mapping[str, Any] | None = None,
    ) -> None:
        self.loaded = loaded
        self.recipe = loaded.recipe
        self.part: PartSpec = loaded.part
        self.manager = manager
        self.out_dir = Path(out_dir)
        seed = seed if seed is not None else self.recipe.seed
        clock = SimClock() if self.recipe.clock == "simulated" else RealClock()
        devices = DeviceContext(
            clock=clock,
            seed=seed,
            part=self.part,
            base_dir=Path(loaded.path).parent,
            builder=self._build_ref,
            paths=PathPolicy.for_recipe(loaded.path, self.out_dir, loaded.allow_paths),
            models=ModelNames(self.recipe.models.tool, self.recipe.models.part),
            check=check,
            fresh=fresh,
        )
        self.context = JobContext(
            recipe=self.recipe,
            loaded=loaded,
            part=self.part,
            out_dir=self.out_dir,
            clock=clock,
            seed=seed,
            device_context=devices,
            call_hook=manager.call_hook,
            options=dict(options or {}),
            plots=plots,
            progress=progress or Progress(enabled=False),
            uframe2sensor=(
                pose_from_xyzwpr(self.recipe.uframe) if self.recipe.uframe is not None else None
            ),
            steps=make_steps(self.recipe, manager),
        )
        """What steps and hooks see of this job."""

    # -- building -----------------------------------------------------------------

    def _build(self, kind: str, name: str, config: BaseModel) -> Any:
        """Call the factory of plugin ``name`` with a validated config; a factory that
        fails unexpectedly is a DeviceError naming the plugin."""
        registered = self.manager.get(kind, name)
        try:
            return registered.type.factory(config, self.context.device_context)
        except DpcError:
            raise
        except Exception as exc:
            raise DeviceError(
                f"{kind} plugin {name!r} ({registered.provider}) failed to start: {type(exc).__name__}: {exc}"
            ) from exc

    def _build_ref(self, kind: str, ref: PluginRef | Mapping[str, Any] | None) -> Any:
        """A device from a ``{plugin, config}`` reference (None: the kind's default)."""
        registered, config = self.manager.resolve(kind, ref)
        return self._build(kind, registered.type.name, config)

    @property
    def robot(self) -> Robot | None:
        return self.context.devices.robot

    @property
    def tracker(self) -> Tracker | None:
        return self.context.devices.tracker

    @property
    def controller(self) -> Controller | None:
        return self.context.devices.controller

    def build_devices(self, connect: bool = True) -> None:
        """Build robot, tracker and controller from their plugins; ``connect``: also
        connect them and set the recipe's TCP (a dry run builds only)."""
        if connect:  # none imported mid-step, with a link open (a dry run stays quick)
            import_run_libraries()
        cfg = self.loaded.configs
        devices = self.context.devices
        recipe = self.recipe
        devices.robot = self._build("robot", recipe.devices.robot.plugin, cfg["robot"])
        devices.tracker = self._build("tracker", recipe.devices.tracker.plugin, cfg["tracker"])
        self.context.response = self._load_response(devices.robot)
        if self.context.report is not None:  # the model the loop predicts the cell with
            self.context.report.meta["response"] = {
                "robot": self.context.response[0].model_dump(),
                "hand_over": asdict(robot_hand_over(devices.robot)),
            }
        self.context.device_context.response = self.context.response
        devices.controller = self._build("controller", recipe.controller.plugin, cfg["controller"])
        for kind, obj, proto in (
            ("robot", devices.robot, Robot),
            ("tracker", devices.tracker, Tracker),
            ("controller", devices.controller, Controller),
        ):
            if not isinstance(obj, proto):
                raise DeviceError(
                    f"{kind} plugin returned {type(obj).__name__}, which does not satisfy dpc.devices.{proto.__name__}"
                )
        if not connect:
            return
        devices.robot.connect()
        devices.tracker.connect()
        if recipe.tcp is not None:
            self.context.tool2flange = pose_from_xyzwpr(recipe.tcp)
            devices.robot.set_tcp(self.context.tool2flange)

    def _load_response(self, robot: object) -> tuple[RobotResponse, TrackerResponse]:
        """The cell's response model from ``estimator.response``: a preset name (plus
        the robot's :class:`dpc.devices.HandOver`), a response file (relative to the
        recipe, taken as measured; ConfigError when missing, malformed or of another
        cell), or nominal (plus the hand-over) when not given."""
        ref = self.recipe.estimator.response
        if ref is None or ref in ROBOT_PRESETS:
            preset = ref or "nominal"
            hand = robot_hand_over(robot)  # a preset knows no robot's interface: add it
            robot_response = with_hand_over(
                ROBOT_PRESETS[preset], hand.dead_time_s, hand.filter_lag_s
            )
            return robot_response, TRACKER_PRESETS[preset]
        file = load_response_file(self.context.path(ref), cell=robot_identity(robot))
        return file.robot, file.tracker or TRACKER_PRESETS["nominal"]

    def close_devices(self) -> None:
        """Close tracker and robot (a failure to close is a report warning)."""
        for dev in (self.tracker, self.robot):
            if dev is not None:
                try:
                    dev.close()
                except Exception as exc:  # closing must never hide the real outcome
                    self.context.warn(f"closing {type(dev).__name__} failed: {exc}")

    # -- running --------------------------------------------------------------------

    def plan(self) -> dict[str, Any]:
        """What the job is meant to do (:meth:`dpc.steps.JobContext.plan`)."""
        return self.context.plan()

    def run(self) -> JobOutcome:
        """Run the whole recipe; never raises for known failures (see the outcome)."""
        ctx = self.context
        import_run_libraries()  # before the job's clock: its wall time is the job's own
        wall0 = time.perf_counter()
        tol = self.recipe.tolerance
        ctx.report = RunReport(
            self.out_dir,
            recipe=self.recipe.name,
            seed=ctx.seed,
            tolerance=(tol.position_mm, tol.orientation_deg),
            meta={
                "recipe_path": str(self.loaded.path),
                "controller": self.recipe.controller.plugin,
                "robot": self.recipe.devices.robot.plugin,
                "tracker": self.recipe.devices.tracker.plugin,
                "plan": ctx.plan(),
            },
            plots=ctx.plots,
        )
        status, error, exit_code = JobStatus.COMPLETED, None, 0
        try:
            self.manager.call_hook("dpc_job_started", job=ctx)
            self.build_devices()
            self.check_steps()
            self._say_learned()
            for round_ in range(1, self.recipe.rounds + 1):
                ctx.round = round_
                for index, entry in enumerate(self.recipe.steps):
                    if round_ > 1 and not ctx.steps[index].each_round:
                        continue
                    self._run_step(index, entry)
        except AbortError as exc:
            status, error, exit_code = JobStatus.ABORTED, exc.reason, exc.exit_code
        except DpcError as exc:
            status, error, exit_code = JobStatus.FAILED, str(exc), exc.exit_code
        except KeyboardInterrupt as exc:  # Ctrl-C, or SIGTERM/SIGHUP (dpc.signals.Terminated)
            status, exit_code = JobStatus.INTERRUPTED, int(getattr(exc, "exit_code", 130))
            error = str(exc) if isinstance(exc, Terminated) else "interrupted by the operator"
        except Exception as exc:
            status, error = JobStatus.FAILED, f"internal error: {type(exc).__name__}: {exc}"
            self._finish(status, error, wall0)
            self._job_finished(JobOutcome(status, error, self.out_dir, {}, list(ctx.results), 1))
            raise
        finally:
            self.close_devices()
        if status == JobStatus.COMPLETED and (
            any(h.status not in (HoleStatus.INSERTED, HoleStatus.REACHED) for h in ctx.results)
            or any(p.status != "followed" for p in ctx.report.paths)
        ):  # a hole not inserted, a path that deviated: the job ran, its goal not achieved
            status, exit_code = JobStatus.COMPLETED_WITH_FAILURES, 6
        paths = self._finish(status, error, wall0)
        outcome = JobOutcome(status, error, self.out_dir, paths, list(ctx.results), exit_code)
        self._job_finished(outcome)
        return outcome

    def _run_step(self, index: int, entry: BaseModel) -> None:
        ctx = self.context
        kind = step_kind(entry)
        ctx.step_index = index
        call_hook = self.manager.call_hook  # an exception names the plugin that raised it
        try:
            # inside the try: an interlock refusing the step is a step error like any other
            call_hook("dpc_before_step", step=entry, index=index, job=ctx)
            result = ctx.steps[index].run(ctx)
        except BaseException as exc:
            call_hook("dpc_on_step_error", step=entry, index=index, job=ctx, error=exc)
            if isinstance(exc, DpcError) and not isinstance(exc, AbortError):
                exc.add_context(f"steps[{index}] {kind}")  # same error: type, code, attributes
            raise
        kept = dict(result) if isinstance(result, Mapping) else None
        ctx.step_records.append(StepRecord(index, kind, ctx.round, kept))
        call_hook("dpc_after_step", step=entry, index=index, job=ctx, result=result)

    def check_steps(self, on_issue: Callable[[int, str, DpcError], None] | None = None) -> None:
        """Before the first step moves the robot: every step's checks against the built
        devices (:meth:`dpc.steps.StepBase.check_devices`, e.g. a path faster than the
        robot's limit). A refusal (exit 2) is raised naming the step, or handed to
        ``on_issue(index, kind, error)`` (``dpc validate`` collects them all)."""
        ctx = self.context
        for index, step in enumerate(ctx.steps):
            check = getattr(step, "check_devices", None)
            if check is None:
                continue
            kind = step_kind(self.recipe.steps[index])
            try:
                check(ctx)
            except DpcError as exc:
                if on_issue is None:
                    exc.add_context(f"steps[{index}] {kind}")
                    raise
                on_issue(index, kind, exc)

    def _job_finished(self, outcome: JobOutcome) -> None:
        """Hook ``dpc_job_finished``, plugin by plugin: one that raises is a warning."""
        for problem in self.manager.call_each(
            "dpc_job_finished", job=self.context, outcome=outcome
        ):
            print(f"dpc: warning: {problem}", file=sys.stderr)

    def _say_learned(self) -> None:
        """Say before round 1 what learned poses the controller will start from (the
        report keeps it as ``meta.learned``): state is never hidden."""
        ctx = self.context
        assert ctx.report is not None
        lines, problems = learned_preview(ctx)
        if lines:
            ctx.report.meta["learned"] = lines
        for line in lines:
            ctx.message(f"learned poses: {line}")
        for problem in problems:
            ctx.warn(f"learned poses: {problem}")

    def _finish(self, status: JobStatus, error: str | None, wall0: float) -> dict[str, Path]:
        ctx = self.context
        assert ctx.report is not None
        if ctx.report.finished:
            return {}
        if ctx.teach_info:
            ctx.report.meta["teach"] = ctx.teach_info
        if ctx.step_records:
            ctx.report.meta["steps"] = [
                {"index": r.index, "kind": r.kind, "round": r.round, "result": r.result}
                for r in ctx.step_records
            ]
        if ctx.compute_s:
            c = np.asarray(ctx.compute_s) * 1e3
            ctx.report.meta["engine_compute_ms"] = {
                "median": float(np.median(c)),
                "p95": float(np.percentile(c, 95)),
                "n": len(c),
            }
        sim = ctx.clock.now() if isinstance(ctx.clock, SimClock) else None
        report_status = (
            RunStatus.COMPLETED
            if status == JobStatus.COMPLETED_WITH_FAILURES
            else RunStatus(status)
        )
        return ctx.report.finish(report_status, time.perf_counter() - wall0, sim, error)
