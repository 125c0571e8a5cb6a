"""Recipe steps: :func:`check_step_type` — a registered step type whose params
validate, whose factory makes a :class:`dpc.steps.Step`, and whose targets, standoffs
and plan are well-formed for a part (without running it: run it in a job of the
simulated cell for that, see ``docs/plugins/writing-a-step.md``)."""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping
from typing import Any

from pydantic import BaseModel, ValidationError

from dpc.part import THESIS_CUBE, PartSpec
from dpc.plugin import StepType
from dpc.steps.base import Planned, Step
from dpc.testing._checker import ConformanceReport, _Checker
from dpc.testing.schema import check_record


def check_step_type(
    record: StepType,
    params: Mapping[str, Any] | BaseModel | None = None,
    *,
    part: PartSpec = THESIS_CUBE,
    bad_params: Iterable[Mapping[str, Any]] = (),
) -> ConformanceReport:
    """Check a step plugin's record (rules ``record.*``, ``config.*`` of its params
    model), then (rules ``step.*``): ``params`` (a mapping, default ``{}``) validate;
    ``factory(params)`` satisfies :class:`dpc.steps.Step` with boolean ``each_round``,
    ``needs_uframe``, ``teaches_uframe``; ``targets`` and ``needs_targets`` of
    ``part``'s hole ids are lists of those ids; every target's ``standoff_mm`` is a
    finite number ≥ 0 (mm); ``plan`` is a list of :class:`dpc.steps.Planned` of kind
    ``"hole"`` (of the part's holes) or ``"servo"``; each of ``bad_params`` fails with
    a ValidationError."""
    ck = _Checker(f"step {getattr(record, 'name', '?')!r}")
    ck.report.merge(check_record(record, "step"))
    with ck.rule("step.params", f"validating {params!r} as {record.params.__name__}"):
        validated = (
            params if isinstance(params, BaseModel) else record.params.model_validate(params or {})
        )
    with ck.rule("step.protocol", "in factory(params)"):
        step = record.factory(validated)
    ck.require(
        isinstance(step, Step),
        "step.protocol",
        f"factory(params) made a {type(step).__name__}, which does not satisfy dpc.steps.Step",
    )
    for flag in ("each_round", "needs_uframe", "teaches_uframe"):
        value = getattr(step, flag)
        ck.require(isinstance(value, bool), "step.protocol", f"{flag} is {value!r}, not a bool")
    ck.ok("step.protocol")
    ids = part.hole_ids()
    for what in ("targets", "needs_targets"):
        with ck.rule("step.targets", f"in {what}({ids})"):
            got = getattr(step, what)(ids)
        ck.require(
            isinstance(got, list) and all(h in ids for h in got),
            "step.targets",
            f"{what}({ids}) is {got!r}: expected a list of the part's hole ids",
        )
    for hole in step.targets(ids):
        with ck.rule("step.targets", f"in standoff_mm({hole!r})"):
            standoff = step.standoff_mm(hole)
        ck.require(
            isinstance(standoff, int | float) and math.isfinite(standoff) and standoff >= 0,
            "step.targets",
            f"standoff_mm({hole!r}) is {standoff!r}: a step that sets a target gives its "
            "height above the hole mouth, a finite number ≥ 0 (mm)",
        )
    with ck.rule("step.plan", f"in plan({ids})"):
        plan = step.plan(ids)
    ck.require(
        isinstance(plan, list)
        and all(
            isinstance(p, Planned)
            and (p.kind in ("servo", "path") or (p.kind == "hole" and p.id in ids))
            for p in plan
        ),
        "step.plan",
        f"plan({ids}) is {plan!r}: expected Planned('hole', <hole id>), Planned('servo', label) "
        "or Planned('path', id)",
    )
    bad = list(bad_params)
    if not bad:
        ck.skip("step.bad_params", "no bad_params given")
    for raw in bad:
        try:
            record.params.model_validate(dict(raw))
        except ValidationError:
            continue
        ck.fail("step.bad_params", f"{raw!r} validated: expected a ValidationError")
    if bad:
        ck.ok("step.bad_params")
    return ck.report
