"""The recipe's own hints on top of the generic pydantic wording
(:mod:`dpc.recipe.pydantic_issues`): step kinds, the schema version, numbers written
with units, the ``[X, Y, Z, W, P, R]`` labels of pose tuples, and a part's hole
checks pointed at the hole's line. :func:`issues_from_validation_error` is the
translation with these hints, for recipes, parts and plugin configs alike."""

from __future__ import annotations

import re
from typing import Any

from pydantic import BaseModel, ValidationError

from dpc.recipe.errors import Issue, Source, crumb, did_you_mean, show, show_number
from dpc.recipe.model_paths import Path_
from dpc.recipe.pydantic_issues import Hints, Translation, translate, value_at

__all__ = ["RECIPE_HINTS", "UNITS_HINT", "issues_from_validation_error", "tuple_label"]

UNITS_HINT = "write plain numbers; units are mm and degrees"

_UNIT_RE = re.compile(
    r"^\s*[-+]?(\d+(\.\d*)?|\.\d+)([eE][-+]?\d+)?\s*"
    r"(mm|millimet(er|re)s?|cm|m|in|inch(es)?|deg|degrees?|°|rad|radians?|s|sec|seconds?|ms)\s*$"
)
_HOLE_MSG_RE = re.compile(r"^holes\[(\d+)\] \(([^)]*)\): (.*)$", re.DOTALL)
_HOLE_FIELDS = (
    ("centre", "center"),
    ("axis", "axis"),
    ("depth", "depth"),
    ("diameter", "diameter"),
    ("rim", "diameter"),
    ("duplicate hole id", "id"),
)
_OVERLAP_RE = re.compile(r"^holes (\S+) and (\S+) overlap")
_STEP_HINT = "indent the parameters under the kind: `- {kind}: {{{key}: ...}}`"


def issues_from_validation_error(
    exc: ValidationError,
    model: type[BaseModel],
    data: Any,
    source: Source,
    prefix: Path_ = (),
) -> list[Issue]:
    """Turn every error of ``exc`` (validating ``data`` as ``model``) into an Issue,
    with the recipe's hints; ``prefix`` is where ``data`` sits in the file of ``source``."""
    return translate(exc, model, data, source, prefix, RECIPE_HINTS)


def tuple_label(n: int, path: Path_) -> str:
    """``[X, Y, Z, W, P, R] (mm, deg)`` and friends, for the tuple at ``path``."""
    name = next((k for k in reversed(path) if isinstance(k, str)), "")
    if n == 6:
        return "[X, Y, Z, W, P, R] (mm, deg)"
    if n == 3:
        if name == "orientations":
            return "[W, P, R] (deg)"
        if name == "axis":
            return "[X, Y, Z]"
        return "[X, Y, Z] (mm)"
    return ""


def _collapse_steps(model: type[BaseModel], loc: Path_) -> Path_:
    """``('steps', 2, 'insert', 'insert', ...)`` → ``('steps', 2, 'insert', ...)``: the
    step union's tag repeats the step's key (for a model with ``steps``, the recipe)."""
    if (
        "steps" in model.model_fields
        and len(loc) >= 4
        and loc[0] == "steps"
        and isinstance(loc[1], int)
        and loc[2] == loc[3]
    ):
        return loc[:3] + loc[4:]
    return loc


# --- rules: each words one error type, or returns None to leave it to the generic table ---


def _step_kind(tr: Translation) -> Issue:
    """The step union's own error (an unknown, empty or doubled step kind)."""
    source, full, value = tr.source, tr.full, tr.value
    kinds = [k.strip() for k in str(tr.raw.ctx.get("kinds", "")).split(",") if k.strip()]
    listing = (
        f"step kinds: {', '.join(kinds)}; `dpc plugins` lists them"
        " (a plugin's appear once it is installed: pip install -e DIR)"
    )
    if isinstance(value, dict):
        keys = list(value)
        if not keys:
            return source.issue(full, "empty step", listing)
        if len(keys) == 1:
            return source.issue(
                full, f"unknown step kind {show(keys[0])}", did_you_mean(keys[0], kinds) or listing
            )
        named = [k for k in keys if k in kinds]
        shown = ", ".join(show(k) for k in keys)
        message = f"a step has one key naming its kind, got {len(keys)}: {shown}"
        if len(named) == 1:
            other = next(k for k in keys if k != named[0])
            return source.issue(full, message, _STEP_HINT.format(kind=named[0], key=other))
        return source.issue(full, message, listing)
    if isinstance(value, str) and value in kinds:
        return source.issue(
            full,
            f"expected a mapping, got the string {show(value)}",
            f"write `- {value}:` with its parameters indented below it, or `- {value}: {{}}`",
        )
    return source.issue(
        full,
        f"expected a step (a mapping with one key naming its kind), got {show(value)}",
        listing,
    )


def _schema_version(tr: Translation) -> Issue | None:
    if tr.full != ("schema_version",):
        return None
    value = tr.value
    if isinstance(value, int) and not isinstance(value, bool) and value > 1:
        hint = "this recipe needs a newer dpc (pip install -U dpc), or rewrite it for version 1"
    else:
        hint = "write schema_version: 1 as the first key"
    return tr.at(f"unknown version {show(value)}; this dpc reads schema version 1", hint)


def _number_with_unit(tr: Translation) -> Issue | None:
    value = tr.value
    if not (isinstance(value, str) and _UNIT_RE.match(value)):
        return None
    hint = UNITS_HINT
    if tr.path and isinstance(tr.path[-1], str) and tr.path[-1].endswith("_s"):
        hint = "write plain numbers; times are in seconds"
    what = "a number" if tr.type.startswith("float") else "an integer"
    return tr.at(f"expected {what}, got {show(value)}", hint)


def _part_check(tr: Translation) -> Issue | None:
    """PartSpec's model checks name a hole in the text (``holes[1] (H2): ...``):
    point at that hole's line, with a hint for a centre off its face or a tilted axis."""
    text, path, prefix, source = tr.error_text, tr.path, tr.prefix, tr.source
    holes = value_at(tr.data, (*path, "holes"))
    if not isinstance(holes, list):
        return None
    m = _HOLE_MSG_RE.match(text)
    if m:
        hole_path = (*prefix, *path, "holes", int(m.group(1)))
        message = m.group(3)
        hint = _part_hint(message, value_at(tr.data, (*path, "size")))
        key = next((k for word, k in _HOLE_FIELDS if message.startswith(word)), None)
        line_path = hole_path if key is None else (*hole_path, key)
        where = f"{crumb(hole_path)} ({m.group(2)})"
        return source.issue(line_path, message, hint, where=where)
    m = _OVERLAP_RE.match(text)
    if m:
        ids = [h.get("id") if isinstance(h, dict) else None for h in holes]
        idx = ids.index(m.group(2)) if m.group(2) in ids else None
        line_path = (*prefix, *path, "holes") + ((idx,) if idx is not None else ())
        return source.issue(
            line_path,
            text,
            "move the holes apart or make them smaller",
            where=crumb((*prefix, *path, "holes")),
        )
    return None


def _no_holes(tr: Translation) -> Issue | None:
    if tr.error_text != "a part needs at least one hole":
        return None
    return tr.source.issue(
        (*tr.prefix, *tr.path, "holes"),
        tr.error_text,
        "add a hole, e.g. holes: [{id: H1, center: [0, 0, 50.8], axis: [0, 0, -1]}]",
    )


def _part_rules(tr: Translation) -> Issue | None:
    return _part_check(tr) or _no_holes(tr)


def _part_hint(message: str, size: Any) -> str | None:
    if "is not on a face" in message:
        try:
            half = ", ".join(
                f"±{show_number(round(float(s) / 2, 4))}" for s in (size or (101.6, 101.6, 101.6))
            )
        except (TypeError, ValueError):
            return None
        return (
            f"a centre on a face has one coordinate at ± half the edge length: x, y, z = {half} mm"
        )
    if "is not normal to its face" in message:
        return "the axis points into the part along the normal of the face the centre is on"
    return None


RECIPE_HINTS = Hints(
    rules={
        "step_kind": _step_kind,
        "literal_error": _schema_version,
        **dict.fromkeys(
            ("float_parsing", "float_type", "int_parsing", "int_type", "int_from_float"),
            _number_with_unit,
        ),
        **dict.fromkeys(("value_error", "assertion_error"), _part_rules),
    },
    tuple_label=tuple_label,
    rewrite_loc=_collapse_steps,
)
"""The recipe's hints (recipes, parts, plugin configs)."""
