"""The job context: what a recipe step (and a lifecycle hook) may use of a running job.

A step gets one :class:`JobContext` in ``run(ctx)``; the lifecycle hooks get the same
object as their ``job`` argument. It offers the devices, the frames taught so far,
the hole targets, the job clock, a random generator per named stream, tracker
measurement, and the report sink — and nothing else of the job runner.

Units: mm and degrees; poses are 4×4 transforms named ``a2b``.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from dpc.clock import Clock
from dpc.correction import FrameGate, GateTimeout, Target
from dpc.devices import Controller, DeviceContext, ExposureTruth, GroundTruth, Robot, Tracker
from dpc.errors import AbortError, DeviceError, RecipeError
from dpc.part import PartSpec
from dpc.report.progress import Progress
from dpc.report.results import CycleRecord, HoleResult
from dpc.report.writer import RunReport
from dpc.response import RobotResponse, TrackerResponse
from dpc.spatial import mean_pose
from dpc.steps.base import Step

if TYPE_CHECKING:
    from dpc.recipe.loader import LoadedRecipe
    from dpc.recipe.schema import Recipe


HookCaller = Callable[..., None]
"""``call(hook_name, **kwargs)``: calls a lifecycle hook of every plugin."""


@dataclass
class JobDevices:
    """The devices of a job, once built (before: None)."""

    robot: Robot | None = None
    tracker: Tracker | None = None
    controller: Controller | None = None


@dataclass
class StepRecord:
    """What one step run left in ``report.json`` (``meta.steps``): its position in the
    recipe, kind, round, and the mapping its ``run`` returned (None: nothing)."""

    index: int
    kind: str
    round: int
    result: dict[str, Any] | None = None


@dataclass(eq=False)  # hooks key per-job state by it: identity, hashable
class JobContext:
    """The running job as steps and hooks see it.

    Read: ``recipe`` (validated), ``loaded`` (path, part, plugin configs), ``part``,
    ``seed``, ``options`` (values of ``dpc run`` options plugins added), ``out_dir``,
    ``clock``, ``round`` (1-based), ``step_index`` (of the step running), ``response``
    (the cell's response model). Devices: :attr:`robot`, :attr:`tracker`,
    :attr:`controller` (built before the first step). Frames: :attr:`uframe2sensor`
    (None until taught or given; :meth:`need_uframe`), :attr:`tool2flange`. Targets:
    :attr:`targets` (hole id → :class:`dpc.correction.Target`) — a step that teaches
    a hole sets its target here; a step that corrects onto it reads it.
    Report: :meth:`warn`, :meth:`message`, :meth:`teach`, :meth:`record` (a hole or
    servo run), :meth:`log_cycle`; ``report`` is the :class:`dpc.report.RunReport`
    (its ``meta`` is ``report.json``'s).
    """

    recipe: Recipe
    loaded: LoadedRecipe
    part: PartSpec
    out_dir: Path
    clock: Clock
    seed: int | None
    device_context: DeviceContext
    """What device factories get (paths, models, the per-job blackboard)."""
    call_hook: HookCaller
    options: Mapping[str, Any] = field(default_factory=dict)
    plots: bool = True
    progress: Progress = field(default_factory=lambda: Progress(enabled=False))
    report: RunReport | None = None
    devices: JobDevices = field(default_factory=JobDevices)
    uframe2sensor: np.ndarray | None = None
    """The user frame in the sensor frame (mm), once taught or given."""
    tool2flange: np.ndarray | None = None
    """The TCP set on the robot (taught or from the recipe), mm."""
    targets: dict[str, Target] = field(default_factory=dict)
    """The approach target of each hole taught so far, by hole id."""
    round: int = 1
    step_index: int = 0
    response: tuple[RobotResponse, TrackerResponse] | None = None
    results: list[HoleResult] = field(default_factory=list)
    """Every hole (and servo run) result recorded so far, in order."""
    teach_info: dict[str, Any] = field(default_factory=dict)
    """What the teach steps found (``report.json`` ``meta.teach``)."""
    step_records: list[StepRecord] = field(default_factory=list)
    compute_s: list[float] = field(default_factory=list)
    """Engine compute time (s) of each correction cycle (``meta.engine_compute_ms``)."""
    last_cycle: dict[tuple[int, str], CycleRecord] = field(default_factory=dict)
    """The last logged cycle of each (round, hole)."""
    steps: list[Step] = field(default_factory=list)
    """The recipe's steps, made from their params (``steps[i]`` is recipe step i)."""

    def plan(self) -> dict[str, Any]:
        """What the job is meant to do: the holes (servo runs, paths) of one round, in
        order, the number of rounds, and the totals over all rounds — the denominators
        of the summary, whatever stops the job."""
        ids = self.part.hole_ids()
        kinds: dict[str, list[str]] = {"hole": [], "servo": [], "path": []}
        for step in self.steps:
            for planned in step.plan(ids):
                kinds.get(planned.kind, kinds["servo"]).append(planned.id)
        rounds = self.recipe.rounds
        holes, servo, paths = kinds["hole"], kinds["servo"], kinds["path"]
        plan: dict[str, Any] = {
            "rounds": rounds,
            "holes_per_round": holes,
            "servo_per_round": servo,
            "holes": len(holes) * rounds,
            "servo": len(servo) * rounds,
        }
        if paths:
            plan["paths_per_round"] = paths
            plan["paths"] = len(paths) * rounds
        return plan

    def standoff_mm(self, hole_id: str) -> float:
        """How far above the mouth of ``hole_id`` its target is (mm): the standoff of
        the first step that sets it (0 when none does)."""
        ids = self.part.hole_ids()
        for step in self.steps:
            if hole_id in step.targets(ids):
                value = step.standoff_mm(hole_id)
                if value is not None:
                    return float(value)
        return 0.0

    # -- devices ----------------------------------------------------------------------

    @property
    def robot(self) -> Robot:
        """The job's robot (DeviceError before the devices are built)."""
        return self._device("robot", self.devices.robot)

    @property
    def tracker(self) -> Tracker:
        """The job's tracker (DeviceError before the devices are built)."""
        return self._device("tracker", self.devices.tracker)

    @property
    def controller(self) -> Controller:
        """The recipe's controller (DeviceError before the devices are built)."""
        return self._device("controller", self.devices.controller)

    @property
    def built(self) -> bool:
        """True once the robot, tracker and controller exist (from the first step on)."""
        d = self.devices
        return d.robot is not None and d.tracker is not None and d.controller is not None

    def _device(self, kind: str, obj: Any) -> Any:
        if obj is None:
            raise DeviceError(f"the job's {kind} is not built yet (it is before the first step)")
        return obj

    def build(self, kind: str, ref: Any) -> Any:
        """Another device of ``kind`` (``"controller"``, ``"registrar"``, ...) from a
        ``{plugin, config}`` reference (None: the kind's default plugin), validated
        and built by the job's plugin manager."""
        assert self.device_context.builder is not None
        return self.device_context.builder(kind, ref)

    def path(self, name: str | Path) -> Path:
        """A file a recipe names, resolved against the recipe's folder and confined to
        the folders the recipe may read (:class:`dpc.errors.ConfigError` if not)."""
        return self.device_context.path(name)

    def rng(self, stream: str) -> np.random.Generator:
        """A random generator for a named stream, deterministic from the job's seed."""
        return self.device_context.rng(stream)

    # -- names and frames ----------------------------------------------------------------

    @property
    def tool_model(self) -> str:
        """The tracker model name of the robot tool (``models.tool``)."""
        return self.recipe.models.tool

    @property
    def part_model(self) -> str:
        """The tracker model name of the part (``models.part``, else the part's name):
        what probe features and ground truth are keyed by."""
        return self.recipe.models.part or self.part.name

    @property
    def tracked_part(self) -> str | None:
        """``models.part``: the tracked part model, None when the part is not tracked."""
        return self.recipe.models.part

    def need_uframe(self) -> np.ndarray:
        """``uframe2sensor`` (mm); RecipeError when it is not known yet."""
        if self.uframe2sensor is None:
            raise RecipeError(
                "the user frame is not known", hint="add a teach_uframe step first or give `uframe`"
            )
        return self.uframe2sensor

    def holes(self, selection: Any) -> list[str]:
        """Hole ids of a ``holes:`` selection (``"all"`` or a list), in order."""
        return self.part.hole_ids() if selection == "all" else list(selection)

    # -- measuring ---------------------------------------------------------------------

    def measure(
        self, models: list[str], samples: int, stamps: list[float] | None = None
    ) -> dict[str, np.ndarray]:
        """Mean ``model2sensor`` (mm) of each model over ``samples`` frames exposed after
        this call (none from a move that just ended) in which all of them are visible
        and finite; their exposure times (s) are appended to ``stamps`` if given (for
        :meth:`truth_at`). AbortError when tracking is lost for
        ``safety.tracking_timeout_s``."""
        timeout = self.recipe.safety.tracking_timeout_s
        got: list[dict[str, np.ndarray]] = []
        # frames exposed while the robot was still moving are not used
        gate = FrameGate(self.tracker, self.clock, models, timeout, not_before_s=self.clock.now())
        while len(got) < samples:
            try:
                frame = gate.next()
            except GateTimeout as exc:
                raise AbortError(f"while measuring {', '.join(models)}: {exc.reason}") from None
            assert frame is not None
            got.append({m: frame.pose(m) for m in models})
            if stamps is not None:
                stamps.append(float(frame.timestamp))
        return {m: mean_pose([g[m] for g in got]) for m in models}

    def truth(self) -> dict[str, np.ndarray] | None:
        """The true ``model2sensor`` of every model (a simulated tracker only; None
        otherwise) — for reports, never for control."""
        tracker = self.devices.tracker
        return tracker.true_poses() if isinstance(tracker, GroundTruth) else None

    def truth_at(self, stamps: Sequence[float]) -> list[dict[str, np.ndarray]] | None:
        """The true ``model2sensor`` of every model at the exposure of each frame stamped
        in ``stamps`` (s) — the ground truth of what those frames measured (a simulated
        tracker only; None otherwise). A tracker that knows only the truth now
        (:class:`dpc.devices.GroundTruth` without :class:`dpc.devices.ExposureTruth`), or
        no longer knows a frame, gives the truth now for it. For reports, never for
        control."""
        now = self.truth()
        if now is None:
            return None
        tracker = self.devices.tracker
        if not isinstance(tracker, ExposureTruth):
            return [now for _ in stamps]
        return [tracker.true_poses_at(t) or now for t in stamps]

    # -- the report ----------------------------------------------------------------------

    def warn(self, text: str) -> None:
        """A run-level warning in ``report.json`` (repeated texts once)."""
        if self.report is not None:
            self.report.warn(text)

    def message(self, text: str) -> None:
        """A line for the operator on the progress display (not in the report)."""
        self.progress.message(text)

    def teach(self, section: str, info: Mapping[str, Any]) -> None:
        """Keep what a step found under ``report.json`` ``meta.teach[section]`` (merged
        into what is there; JSON-ready values, mm and degrees)."""
        self.teach_info.setdefault(section, {}).update(info)

    def record(self, result: HoleResult) -> None:
        """Add one hole's (or servo run's) result to the report, the progress display
        and hook ``dpc_hole_done``."""
        self.results.append(result)
        if self.report is not None:
            self.report.add_hole(result)
        self.progress.hole_done(result)
        self.call_hook("dpc_hole_done", job=self, result=result)

    def log_cycle(self, rec: CycleRecord) -> None:
        """Log one correction cycle (``log.csv``, progress, hook ``dpc_on_cycle``)."""
        self.last_cycle[(rec.round, rec.hole)] = rec
        if self.report is not None:
            self.report.log_cycle(rec)
        self.progress.cycle(rec)
        self.call_hook("dpc_on_cycle", cycle=rec, job=self)
