"""``dpc validate`` as a dry run: after the recipe loaded (schema, part, plugin
configs, step order, pin against hole, envelope — :func:`dpc.recipe.loader.load_recipe`),
build the devices in check mode (:attr:`dpc.devices.DeviceContext.check`: no
connection, no emulator, nothing moves) and ask them what they can tell:

- a tracker that knows its models (:class:`dpc.devices.ModelCatalog`) must see the
  recipe's ``models.tool`` and ``models.part``;
- a controller that keeps learned poses (:class:`dpc.devices.LearnedPreview`) says
  which of the recipe's holes have a learned start, and what in its file does not
  belong to this recipe;
- the learned corrections must fit the safety envelope (``safety.max_total_mm`` /
  ``max_total_deg``): a learned start beyond it would be refused at run time;
- a tracker that can tell whether it sees the robot's tool at all
  (:class:`dpc.devices.RobotPairing`: the ``sim`` tracker sees only a robot in its
  simulated cell) must see it;
- every step's own checks against the devices (``check_devices``, the same ``dpc run``
  makes before the first step moves): e.g. the robot must follow paths (modal
  corrections) at every ``follow_path`` step's speed and acceleration
  (:func:`dpc.steps.follow_path.check_robot`).

Every problem is collected (:attr:`DryRun.issues`, with file, line and key path)
and raised together; notes and warnings are returned for the caller to print.
"""

from __future__ import annotations

import tempfile
from dataclasses import dataclass, field
from pathlib import Path

from dpc.devices import ModelCatalog, RobotPairing
from dpc.errors import DpcError
from dpc.job import Job
from dpc.manager import PluginManager
from dpc.recipe.errors import Issue, Source, raise_issues
from dpc.recipe.loader import LoadedRecipe
from dpc.steps.learned_start import learned_preview


@dataclass
class DryRun:
    """What a dry run found: ``issues`` (problems: exit 2), ``notes`` (what the
    devices said they see) and ``warnings`` (odd but allowed)."""

    issues: list[Issue] = field(default_factory=list)
    notes: list[str] = field(default_factory=list)
    warnings: list[str] = field(default_factory=list)


def dry_run(loaded: LoadedRecipe, manager: PluginManager, *, fresh: bool = False) -> DryRun:
    """Build the devices of ``loaded`` with the plugins of ``manager`` in check mode and
    check them against the recipe; raise :class:`dpc.recipe.errors.RecipeValidationError`
    with every problem, else return the notes and warnings."""
    result = DryRun(issues=list(loaded.issues))
    source = loaded.source or Source(str(loaded.path))
    recipe = loaded.recipe
    with tempfile.TemporaryDirectory(prefix="dpc-validate-") as tmp:
        job = Job(loaded, Path(tmp), manager=manager, plots=False, fresh=fresh, check=True)
        try:
            job.build_devices(connect=False)
        except DpcError as exc:
            result.issues.append(
                source.issue(("devices",), f"the devices cannot be built: {exc.message}", exc.hint)
            )
        try:
            _check_models(job, source, result)
            _check_pairing(job, source, result)
            _check_learned(job, source, result)
            _check_steps(job, source, result)
        finally:
            job.close_devices()
    if recipe.models.part is not None and recipe.models.part != loaded.part.name:
        result.notes.append(
            f"the part {loaded.part.name!r} is tracked as model {recipe.models.part!r} (models.part)"
        )
    raise_issues(result.issues)
    return result


def _check_models(job: Job, source: Source, result: DryRun) -> None:
    tracker = job.tracker
    if tracker is None:
        return
    name = job.recipe.devices.tracker.plugin
    if not isinstance(tracker, ModelCatalog):
        result.notes.append(f"tracker {name!r} learns its models from the stream (not checked)")
        return
    try:
        seen = [str(m) for m in tracker.models()]
    except Exception as exc:  # a plugin's capability that breaks is its bug: say whose
        result.warnings.append(f"tracker {name!r}: models() failed: {type(exc).__name__}: {exc}")
        return
    result.notes.append(f"tracker {name!r} sees models: {', '.join(seen) or 'none'}")
    models = job.recipe.models
    config = job.loaded.raw.get("devices", {}).get("tracker", {}).get("config") or {}
    for key, wanted in (("tool", models.tool), ("part", models.part)):
        if wanted is not None and wanted not in seen:
            # point at the tracker's own name for the model when its config gives one
            at = (
                ("devices", "tracker", "config", f"{key}_model")
                if isinstance(config, dict) and config.get(f"{key}_model")
                else ("models", key)
            )
            result.issues.append(
                source.issue(
                    at,
                    f"model {wanted!r} is not among the models tracker {name!r} sees "
                    f"({', '.join(seen) or 'none'})",
                    "name the model the same in the recipe and the tracker: leave the tracker's "
                    "model names out of its config (it takes the recipe's), or set models."
                    f"{key} to one it sees",
                )
            )


def _check_pairing(job: Job, source: Source, result: DryRun) -> None:
    tracker, robot = job.tracker, job.robot
    if not isinstance(tracker, RobotPairing) or robot is None:
        return
    devices = job.recipe.devices
    try:
        problem = tracker.pairing_problem(robot, devices.robot.plugin)
    except Exception as exc:  # a plugin's capability that breaks is its bug: say whose
        result.warnings.append(
            f"tracker {devices.tracker.plugin!r}: pairing_problem() failed: "
            f"{type(exc).__name__}: {exc}"
        )
        return
    if problem is not None:
        result.issues.append(
            source.issue(("devices", "robot", "plugin"), problem.message, problem.hint)
        )


def _check_learned(job: Job, source: Source, result: DryRun) -> None:
    lines, problems = learned_preview(job.context)
    result.notes.extend(f"learned poses: {line}" for line in lines)
    result.issues.extend(
        source.issue(
            ("controller", "config"), f"learned poses: {p}", "clear it: dpc learned clear FILE"
        )
        for p in problems
    )


def _check_steps(job: Job, source: Source, result: DryRun) -> None:
    if job.context.devices.robot is None:
        return
    job.check_steps(
        lambda index, kind, exc: result.issues.append(
            source.issue(("steps", index, kind), exc.message, exc.hint)
        )
    )
