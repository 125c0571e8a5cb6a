"""The recipe schema (version 1): pydantic models with ``extra="forbid"`` and a
description on every field. ``dpc schema`` exports it as JSON Schema for editors.

A recipe names its devices (plugins and their configs), the tracker model names,
the part, frames, filter, wait strategy, tolerance, safety envelope, rounds and
the steps. Steps are single-key mappings (``- insert: {depth_mm: 20}``), a tagged
union on that key over the step kinds plugins register (hook ``dpc_steps``):
:func:`recipe_model` builds the recipe model of a registry. Units: mm and degrees
everywhere.
"""

from __future__ import annotations

import functools
from collections.abc import Iterable
from typing import Annotated, Any, Literal, Union

from pydantic import (
    BaseModel,
    BeforeValidator,
    Discriminator,
    Field,
    Tag,
    create_model,
    model_validator,
)

from dpc.part import PartSpec
from dpc.plugin import PluginRef, StepType, null_is_empty
from dpc.quantities import XYZWPR, Count, Number, StrictModel, plausible

SCHEMA_VERSION = 1

Mm = Annotated[Number, plausible(0.001, 10_000.0, "mm")]
"""A length in a cell (mm): from a micron to 10 m."""
TolMm = Annotated[Number, plausible(0.001, 20.0, "mm")]
"""A position tolerance (mm): a tracker resolves microns; beyond 20 mm no pin is guided
(whether the tolerance fits the envelope and the hole is the dry run's check)."""
TolDeg = Annotated[Number, plausible(0.001, 20.0, "deg")]
"""An orientation tolerance (deg)."""
StepMm = Annotated[Number, plausible(0.01, 500.0, "mm")]
"""A correction limit (mm)."""
StepDeg = Annotated[Number, plausible(0.001, 45.0, "deg")]
"""A correction limit (deg)."""
Timeout = Annotated[Number, plausible(0.001, 3600.0, "s")]
"""A time limit (s): at most an hour."""
Samples = Annotated[Count, Field(le=10_000)]
"""Frames or points averaged (at 29 Hz, 10 000 frames are almost 6 minutes)."""
HoleSelection = Annotated[
    Literal["all"] | Annotated[list[str], Field(min_length=1)],
    Field(
        description="'all' or a list of hole ids of the part, in the order to do them (not empty)"
    ),
]


class Strict(StrictModel):
    """A schema model: unknown keys, NaN/infinity, booleans or strings for numbers are errors."""


class Devices(Strict):
    """The devices of the cell."""

    tracker: PluginRef = Field(description="the optical tracker")
    robot: PluginRef = Field(description="the robot (offset interface)")


class Models(Strict):
    """Names of the tracker models the job uses."""

    tool: str = Field(
        "tool", description="tracker model of the robot tool; its origin is at the TCP"
    )
    part: str | None = Field(
        None,
        description="tracker model of the part; when not given, the part's name (part.name); "
        "write null when the part is not tracked (probed instead)",
    )


class FilterSpec(Strict):
    """How a window of tracker frames becomes one pose estimate."""

    kind: Literal["mean", "rms"] = Field(
        "mean",
        description="'mean' (translation mean + rotation mean, unbiased) or 'rms' (thesis eq. 3.36, biased)",
    )
    window: Count = Field(10, ge=1, le=1000, description="frames per estimate (thesis: 10)")
    fine_window: Count | None = Field(
        None,
        ge=1,
        le=1000,
        description="frames per estimate once the error is within twice the tolerance (null: same as window); "
        "a longer window near the target averages tracker noise down where it matters",
    )
    part_window: Count | None = Field(
        None,
        ge=1,
        le=1000,
        description="frames averaged for the part pose (null: same as the tool); the part window restarts "
        "when the part jumps by more than part_jump_mm",
    )
    part_jump_mm: StepMm = Field(
        0.2,
        gt=0,
        description="a part sample this far from its window mean restarts the window (mm)",
    )
    early_decision: Number = Field(
        0.0,
        ge=0,
        lt=1,
        description="confidence (e.g. 0.95) of a sequential decision on the fine window: from `window` "
        "frames on, decide as soon as the mean is inside the band, or outside it, by a Student-t "
        "margin of that one-sided confidence; 0: always fill the fine window",
    )


class WaitSpec(Strict):
    """How the loop waits after applying a correction before measuring again."""

    strategy: Literal["until_consumed", "fixed", "none"] = Field(
        "until_consumed",
        description="'until_consumed': wait until the robot executed the offset, then a fresh window "
        "(§6.2 second method); 'fixed': wait a fixed number of frames (§6.2 first method, 10·Ts); "
        "'none': control on every frame with a sliding window",
    )
    fixed_frames: Annotated[Count, Field(le=10_000)] = Field(
        10, ge=1, description="frames to wait with 'fixed' (10 ⇒ 10·Ts = 0.345 s)"
    )
    settle_frames: Annotated[Count, Field(le=1000)] = Field(
        1,
        ge=0,
        description="frames discarded after the offset is consumed (covers tracker latency)",
    )
    consume_timeout_s: Timeout = Field(
        3.0, gt=0, description="abort if an offset is not consumed in this time (s)"
    )


class EstimatorSpec(Strict):
    """How the loop turns frames into the error it decides and corrects on
    (see :mod:`dpc.estimator`)."""

    kind: Literal["window", "kalman"] = Field(
        "window",
        description="'window': a window filter over frames seen after the robot consumed the last offset "
        "(`filter`, `wait`; the thesis's loop); 'kalman': a Kalman filter on the error driven by the "
        "commanded offsets through the cell's response model, using every frame (also while the arm moves)",
    )
    response: str | None = Field(
        None,
        description="the cell's response model: a preset (ideal | nominal | pessimistic) or a response file "
        "of `dpc identify` (relative to the recipe); null: nominal",
    )
    shaping: Literal["none", "zv", "zvd", "cancel", "auto"] = Field(
        "auto",
        description="input shaping of each correction against the structural mode (kalman): 'auto': "
        "'cancel' when the ringing the estimator sees would outlast 1.5 s, else 'zv'; 'cancel' "
        "three pieces half a period apart sized to leave no ringing and to cancel the ringing the "
        "estimator sees (e.g. of the gross move); 'zv' two impulses half a period apart; 'zvd' three "
        "(robust to a mode frequency 20 % off); 'none'",
    )
    ringing_mm: float = Field(
        0.3, ge=0, description="prior 1σ of the ringing the arm may have when tracking starts (mm)"
    )
    ringing_deg: float = Field(0.05, ge=0, description="as ringing_mm, for w, p, r (deg)")
    ringing_standoff: float = Field(
        1.0,
        ge=0,
        description="each correction lands short of the target by this many times the amplitude "
        "of the ringing the arm still has, on the axes where it exceeds the goal (at most half the "
        "error): the swing does not carry the tool past zero; 0: aim at the target",
    )
    confidence: float = Field(
        0.95, gt=0.5, lt=1, description="one-sided confidence of the in-tolerance decision"
    )
    min_frames: int = Field(
        4,
        ge=1,
        description="frames before the first estimate (enough to see the ringing left by the gross move)",
    )
    noise_mm: float = Field(
        0.021,
        gt=0,
        description="1σ tracker noise of one frame's position error per uframe axis (mm)",
    )
    noise_deg: float = Field(
        0.004, gt=0, description="1σ tracker noise of one frame's orientation error per axis (deg)"
    )
    noise_correlation: float | None = Field(
        None,
        ge=0,
        lt=1,
        description="frame-to-frame correlation of the tracker noise (AR(1)); null: from the response "
        "(nominal 0.43)",
    )
    gain_sigma: float = Field(
        0.01,
        ge=0,
        description="1σ relative error of the predicted motion once settled (response gain, axis coupling)",
    )
    model_error: float = Field(
        0.15,
        ge=0,
        description="1σ error of the predicted motion still in transit, as a fraction of it",
    )
    drift_mm_s: float = Field(
        0.005,
        ge=0,
        description="how fast the target may creep unseen (mm/s; a slowly drifting part)",
    )
    arrived_fraction: float = Field(
        0.1,
        gt=0,
        description="the arm counts as arrived when the predicted motion in transit is below this "
        "fraction of the tolerance on every axis",
    )
    settle_sigma_mm: float = Field(
        0.01,
        gt=0,
        description="insert only once the settled error is known to this 1σ (mm): the final accuracy",
    )
    settle_sigma_deg: float = Field(0.01, gt=0, description="as settle_sigma_mm, for w, p, r (deg)")
    final_trim: float | None = Field(
        0.2,
        ge=0,
        lt=1,
        description="at the insertion decision, a settled error still above this fraction of the goal "
        "on any axis is trimmed once (streamed, without waiting for it to be significant: the same "
        "frames, so the same knowledge, and the tool ends on the estimate's zero instead of anywhere "
        "inside the goal), and the decision waits until the motion in transit is below that fraction "
        "of the goal (kalman); null: insert at once",
    )
    step_sigmas: float = Field(
        2.0,
        ge=0,
        description="correct an axis only when its settled error exceeds the goal and this many σ",
    )
    max_mm_per_itp: float = Field(
        0.2, gt=0, description="the robot's largest linear offset per ITP (mm; Fanuc DPM 0.2)"
    )
    max_deg_per_itp: float = Field(
        0.05, gt=0, description="the robot's largest rotation per ITP (deg)"
    )


class Tolerance(Strict):
    """When the tool is on target (per axis, in uframe)."""

    position_mm: TolMm = Field(0.05, gt=0, description="±mm on each of X, Y, Z")
    orientation_deg: TolDeg = Field(0.05, gt=0, description="±deg on each of W, P, R")
    goal_position_mm: TolMm | None = Field(
        None,
        gt=0,
        description="once inside the tolerance, keep trimming until within this (mm; null: stop at the tolerance, "
        "like the thesis)",
    )
    goal_orientation_deg: TolDeg | None = Field(
        None, gt=0, description="as goal_position_mm, for W, P, R (deg)"
    )
    max_goal_cycles: Annotated[Count, Field(le=1000)] = Field(
        3, ge=0, description="trim cycles allowed inside the tolerance before inserting anyway"
    )
    noise_margin_sigma: Annotated[Number, Field(le=10)] = Field(
        0.0,
        ge=0,
        description="require |error| + k·σ ≤ tolerance, σ the standard error of the window mean from the "
        "frames' spread (0: trust the filtered value, like the thesis)",
    )

    @model_validator(mode="after")
    def _goal_inside(self) -> Tolerance:
        for goal, tol, unit in (
            ("goal_position_mm", "position_mm", "mm"),
            ("goal_orientation_deg", "orientation_deg", "deg"),
        ):
            g, t = getattr(self, goal), getattr(self, tol)
            if g is not None and g > t:
                raise ValueError(
                    f"{goal} {g:g} {unit} is larger than {tol} {t:g} {unit}: the goal is a "
                    "trim inside the tolerance"
                )
        return self


class Safety(Strict):
    """The safety envelope: any violation aborts the hole with a reason."""

    max_step_mm: StepMm = Field(10.0, gt=0, description="largest single position correction (mm)")
    max_step_deg: StepDeg = Field(
        2.0, gt=0, description="largest single orientation correction (deg)"
    )
    max_total_mm: StepMm = Field(
        10.0, gt=0, description="largest accumulated position correction per hole (mm)"
    )
    max_total_deg: StepDeg = Field(
        2.0, gt=0, description="largest accumulated orientation correction per hole (deg)"
    )
    tracking_timeout_s: Timeout = Field(
        1.0, gt=0, description="tracking lost (no usable frame) for this long aborts the hole (s)"
    )
    hole_timeout_s: Timeout = Field(
        30.0, gt=0, description="a hole not on target after this time is aborted (s)"
    )


class Recipe(Strict):
    """A dpc recipe (schema version 1)."""

    schema_version: Literal[1] = Field(
        description="recipe format version; must come first; this dpc reads 1"
    )
    name: str = Field(description="recipe name, used in reports")
    description: str = Field("", description="free text")
    seed: Count | None = Field(
        None, ge=0, description="simulation seed, ≥ 0 (overridden by `dpc run --seed`)"
    )
    clock: Literal["simulated", "real"] = Field(
        "simulated", description="'simulated' for the simulated cell, 'real' next to a real robot"
    )
    devices: Devices
    controller: PluginRef = Field(
        description="the feedback controller (when not given: the controller an installed plugin "
        "declares the default, see `dpc plugins`)"
    )
    models: Models = Field(default_factory=Models)
    part: PartSpec | str = Field(
        description="the part description, inline or a path relative to this file"
    )
    uframe: XYZWPR | None = Field(
        None,
        description="uframe2sensor if already known (else a teach_uframe step must come first)",
    )
    tcp: XYZWPR | None = Field(
        None, description="tool2flange to set on the robot at the start, if known"
    )
    filter: FilterSpec = Field(default_factory=FilterSpec)
    wait: WaitSpec = Field(default_factory=WaitSpec)
    estimator: EstimatorSpec = Field(default_factory=EstimatorSpec)
    tolerance: Tolerance = Field(default_factory=Tolerance)
    safety: Safety = Field(default_factory=Safety)
    rounds: Count = Field(
        1,
        ge=1,
        le=100,
        description="how often the insert steps are repeated (teach steps run once)",
    )
    steps: list[BaseModel] = Field(
        min_length=1,
        description="what the job does, in order; the step kinds are those installed plugins "
        "register (`dpc plugins`)",
    )

    @model_validator(mode="after")
    def _part_model_from_part(self) -> Recipe:
        """One name for one thing: ``models.part`` not given is the part's name."""
        if "part" not in self.models.model_fields_set and isinstance(self.part, PartSpec):
            self.models.part = self.part.name
            self.models.model_fields_set.discard("part")
        return self


# --- steps ---------------------------------------------------------------------------------


def step_kind(step: BaseModel) -> str:
    """The kind (key) of a validated step, e.g. 'insert'."""
    return next(iter(type(step).model_fields))


def step_params(step: BaseModel) -> BaseModel:
    """The parameters model of a validated step."""
    return getattr(step, step_kind(step))


def _entry_model(step: StepType) -> type[BaseModel]:
    """The model of one recipe entry of a step kind: a mapping with the one key
    ``step.name`` holding its params (null or nothing: all defaults, when it has them)."""
    params = step.params
    name = params.__name__.removesuffix("Params") + "Step"
    if step.params_optional:
        field: Any = (
            Annotated[params, BeforeValidator(null_is_empty, json_schema_input_type=params | None)],
            Field(default_factory=params),
        )
    else:
        field = (params, ...)
    return create_model(name, __base__=Strict, __module__=params.__module__, **{step.name: field})


@functools.lru_cache(maxsize=16)
def _recipe_model(steps: tuple[StepType, ...], controller: str | None) -> type[Recipe]:
    kinds = {s.name: _entry_model(s) for s in steps}

    def tag(value: Any) -> str | None:
        if isinstance(value, dict) and len(value) == 1:
            key = next(iter(value))
            return key if key in kinds else None
        if isinstance(value, BaseModel):
            return next((k for k, t in kinds.items() if isinstance(value, t)), None)
        return None

    members = tuple(Annotated[model, Tag(kind)] for kind, model in kinds.items())
    entry = Annotated[
        Union[members] if len(members) > 1 else members[0],  # noqa: UP007 (built at run time)
        Discriminator(
            tag,
            custom_error_type="step_kind",
            custom_error_message="a step is a mapping with exactly one key naming its kind",
            custom_error_context={"kinds": ", ".join(kinds)},
        ),
    ]
    fields: dict[str, Any] = {
        "steps": (
            list[entry],  # type: ignore[valid-type]
            Field(min_length=1, description="what the job does, in order"),
        )
    }
    if controller is not None:
        fields["controller"] = (
            PluginRef,
            Field(
                default_factory=lambda: PluginRef(plugin=controller),
                description="the feedback controller",
            ),
        )
    return create_model(
        "Recipe", __base__=Recipe, __module__=__name__, __doc__=Recipe.__doc__, **fields
    )


def recipe_model(steps: Iterable[StepType], default_controller: str | None = None) -> type[Recipe]:
    """The recipe model whose steps are ``steps`` (the registered step types) and whose
    controller defaults to ``default_controller`` (None: a recipe must name one). The
    plugin manager builds it from what is installed:
    :meth:`dpc.manager.PluginManager.recipe_model`."""
    if not steps:
        raise ValueError("a recipe model needs at least one step type")
    return _recipe_model(tuple(steps), default_controller)
