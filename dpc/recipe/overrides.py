"""``--set path.to.key=value`` overrides, applied to the raw YAML data of a recipe
before it is validated (so every check sees the overridden values).

Path segments are separated by ``.``; list items are addressed by their index
(``steps.2.insert.depth_mm=25``). The value is read as a YAML scalar or flow
collection: ``true``, ``0.5``, ``[1, 2, 3]``, ``{kp: 1}``, ``null``. Missing mapping
keys are created (to set plugin config keys the file does not mention); indexing
past the end of a list or into a scalar is an error naming the override.
"""

from __future__ import annotations

import copy
from collections.abc import Sequence
from typing import Any

import yaml

from dpc.errors import RecipeError
from dpc.recipe.yamlnum import load_scalar

_EXAMPLE = "e.g. --set steps.2.insert.depth_mm=25"


def parse_override(override: str) -> tuple[list[str], Any]:
    """``'a.b.0=1.5'`` → ``(['a', 'b', '0'], 1.5)``; RecipeError if malformed."""
    label = f"--set {override}"
    path_text, sep, value_text = override.partition("=")
    path_text = path_text.strip()
    if not sep or not path_text:
        raise RecipeError(f"{label}: expected path.to.key=value", hint=_EXAMPLE)
    segments = path_text.split(".")
    if any(not s.strip() for s in segments):
        raise RecipeError(f"{label}: empty key in the path {path_text!r}", hint=_EXAMPLE)
    try:
        value = load_scalar(value_text) if value_text.strip() else None
    except yaml.YAMLError as exc:
        problem = getattr(exc, "problem", None) or str(exc).splitlines()[0]
        raise RecipeError(
            f"{label}: cannot read the value {value_text!r} as YAML: {problem}",
            hint="quote a value meant as a string, e.g. --set name='\"a: b\"'",
        ) from None
    return [s.strip() for s in segments], value


def _describe(value: Any) -> str:
    if value is None:
        return "null"
    if isinstance(value, bool):
        return "true/false"
    if isinstance(value, int | float):
        return f"a number ({value})"
    if isinstance(value, str):
        return f"a string ({value!r})"
    return type(value).__name__


def _span(items: list[Any]) -> str:
    return "0" if len(items) == 1 else f"0 to {len(items) - 1}"


def _set(data: dict[str, Any], segments: list[str], value: Any, override: str) -> tuple[Any, ...]:
    """Set one value in place; returns the data path it replaced."""
    label = f"--set {override}"
    cur: Any = data
    path: list[Any] = []
    for n, seg in enumerate(segments):
        last = n == len(segments) - 1
        where = ".".join(str(p) for p in path)
        if isinstance(cur, dict):
            key: Any = seg
            if seg not in cur and seg.lstrip("-").isdigit() and int(seg) in cur:
                key = int(seg)
            if last:
                cur[key] = value
            elif cur.get(key) is None:
                cur[key] = {}  # create missing (or empty) mappings on the way
            path.append(key)
            if not last:
                cur = cur[key]
        elif isinstance(cur, list):
            if not seg.isdigit():
                raise RecipeError(
                    f"{label}: {where} is a list; address its items by index ({_span(cur)})"
                    if cur
                    else f"{label}: {where} is an empty list",
                    hint=f"e.g. --set {'.'.join([where, '0', *segments[n + 1 :]])}=...",
                )
            index = int(seg)
            if index >= len(cur):
                items = f"{len(cur)} item{'s' if len(cur) != 1 else ''}"
                raise RecipeError(
                    f"{label}: {where} has {items}",
                    hint=f"list indices start at 0: use 0 to {len(cur) - 1}"
                    if cur
                    else "the list is empty",
                )
            path.append(index)
            if last:
                cur[index] = value
            else:
                if cur[index] is None:
                    cur[index] = {}
                cur = cur[index]
        else:
            raise RecipeError(
                f"{label}: {where} is {_describe(cur)}, not a mapping or a list",
                hint=f"set {where} itself: --set {where}=...",
            )
    return tuple(path)


def apply_overrides_tracked(
    data: dict[str, Any], overrides: Sequence[str]
) -> tuple[dict[str, Any], list[tuple[Any, ...]]]:
    """A copy of ``data`` with the overrides applied, and the data paths they set."""
    if isinstance(overrides, str):
        overrides = [overrides]
    out = copy.deepcopy(data)
    paths: list[tuple[Any, ...]] = []
    for override in overrides:
        segments, value = parse_override(override)
        paths.append(_set(out, segments, value, override))
    return out, paths


def apply_overrides(data: dict[str, Any], overrides: Sequence[str]) -> dict[str, Any]:
    """A copy of ``data`` with each ``path.to.key=value`` of ``overrides`` applied in
    order. RecipeError naming the override if a path cannot be followed."""
    return apply_overrides_tracked(data, overrides)[0]
