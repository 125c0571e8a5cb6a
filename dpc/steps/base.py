"""The step protocol: what a recipe step kind is, for the job runner, the recipe
checks and the plan of a run.

A plugin registers a step kind with hook ``dpc_steps`` returning
:class:`dpc.plugin.StepType` records; ``factory(params)`` makes a :class:`Step` from
the validated params of one recipe entry. :class:`StepBase` gives every part of the
protocol but ``run`` a default. dpc's own steps (``dpc.steps.insert``, ...) are
written against this protocol and registered the same way.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from collections.abc import Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, ClassVar, Protocol, runtime_checkable

from pydantic import BaseModel

from dpc.part import PartSpec

if TYPE_CHECKING:
    from dpc.recipe.schema import Recipe
    from dpc.steps.context import JobContext


@dataclass(frozen=True)
class StepIssue:
    """A problem a step finds in the whole recipe before anything runs
    (:meth:`Step.check`): ``at`` is the key path below the step's mapping (``()``: the
    step itself; ``("depth_mm",)``), ``message`` what is wrong, ``hint`` how to fix it."""

    message: str
    hint: str | None = None
    at: tuple[str | int, ...] = ()


@dataclass(frozen=True)
class Planned:
    """A result a step records each time it runs: ``kind`` ``"hole"`` (a hole it
    corrects onto and inserts into), ``"servo"`` (a servo run) or ``"path"`` (a path
    it follows), and its id/label."""

    kind: str
    id: str


@runtime_checkable
class Step(Protocol):
    """One entry of a recipe's ``steps``, made from its validated params.

    - ``each_round``: True when it runs in every round (correcting and inserting),
      False when only in round 1 (teaching);
    - ``needs_uframe``: True when it cannot run before the user frame is known;
      ``teaches_uframe``: True when it makes it known;
    - :meth:`targets`: the holes it gives an approach target (``ctx.targets``),
      :meth:`standoff_mm` how far above the hole mouth that target is;
      :meth:`needs_targets`: the holes whose targets it uses;
    - :meth:`plan`: the results it records each time it runs (for the summary's
      denominators and the run history);
    - :meth:`check`: its own whole-recipe checks;
    - :meth:`run`: do it. What it returns reaches hook ``dpc_after_step``; a mapping
      (JSON-ready, mm and degrees) is also kept in ``report.json`` ``meta.steps``.
    """

    params: BaseModel
    each_round: bool
    needs_uframe: bool
    teaches_uframe: bool

    def targets(self, hole_ids: Sequence[str]) -> list[str]:
        """Hole ids (of the part's ``hole_ids``) this step sets targets for."""
        ...

    def needs_targets(self, hole_ids: Sequence[str]) -> list[str]:
        """Hole ids whose targets this step uses (an earlier step must set them)."""
        ...

    def standoff_mm(self, hole_id: str) -> float | None:
        """Height of the target this step sets for ``hole_id`` above its mouth (mm);
        None when it sets none."""
        ...

    def plan(self, hole_ids: Sequence[str]) -> list[Planned]:
        """The results (holes, servo runs) one run of this step records."""
        ...

    def check(self, recipe: Recipe, part: PartSpec, before: Sequence[Step]) -> list[StepIssue]:
        """Problems of this step in the whole recipe (``before``: the steps ahead of it)."""
        ...

    def run(self, ctx: JobContext) -> object:
        """Run the step (raise a :class:`dpc.errors.DpcError` for a known failure)."""
        ...


class StepBase(ABC):
    """Defaults for every part of :class:`Step` except :meth:`run`: a step that runs
    once, needs no user frame, sets no targets and records no hole. A ``holes``
    parameter (``"all"`` or a list of ids), when the params have one, is what
    :meth:`selected` returns (and what the recipe checks check against the part)."""

    each_round: ClassVar[bool] = False
    needs_uframe: ClassVar[bool] = False
    teaches_uframe: ClassVar[bool] = False

    def __init__(self, params: BaseModel) -> None:
        self.params = params

    def selected(self, hole_ids: Sequence[str]) -> list[str]:
        """The holes of the params' ``holes`` selection (all of ``hole_ids`` without one)."""
        holes: Any = getattr(self.params, "holes", "all")
        return list(hole_ids) if holes == "all" else [h for h in holes if h in hole_ids]

    def targets(self, hole_ids: Sequence[str]) -> list[str]:
        return []

    def needs_targets(self, hole_ids: Sequence[str]) -> list[str]:
        return []

    def standoff_mm(self, hole_id: str) -> float | None:
        return None

    def plan(self, hole_ids: Sequence[str]) -> list[Planned]:
        return []

    def check(self, recipe: Recipe, part: PartSpec, before: Sequence[Step]) -> list[StepIssue]:
        return []

    def check_devices(self, ctx: JobContext) -> None:
        """Optional (called when a step has it): what this step can tell against the
        built devices before anything moves — ``dpc run`` calls it for every step before
        the first one runs, ``dpc validate`` on the devices built in check mode. Raise
        :class:`dpc.errors.RecipeError` (exit 2) saying why; the default checks nothing."""
        return None

    @abstractmethod
    def run(self, ctx: JobContext) -> object:
        """Given by the subclass (see :meth:`Step.run`)."""


class TargetStep(StepBase):
    """A step that sets an approach target for each selected hole, ``standoff_mm``
    (a parameter) above its mouth (``teach_approach``, ``probe_holes``, ...)."""

    measures_holes: ClassVar[bool] = False
    """True when its targets carry the hole's measured axis without a tracked part
    (so an insert may correct the orientation)."""

    def targets(self, hole_ids: Sequence[str]) -> list[str]:
        return self.selected(hole_ids)

    def standoff_mm(self, hole_id: str) -> float | None:
        return float(self.params.standoff_mm)  # type: ignore[attr-defined]
