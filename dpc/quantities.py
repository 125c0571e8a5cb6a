"""Validated physical quantities for recipe and plugin-config schemas.

One mechanism for every number a user writes:

- :class:`StrictModel` refuses unknown keys and NaN/infinity in every float of the
  model (scalars, tuple items, dict values): ``.inf`` never switches a limit off.
- :data:`Number` and :data:`Count` refuse booleans and strings (``depth_mm: true``
  is not 1 mm, ``rounds: "2"`` is not 2), like ``schema_version: '1'`` is refused.
- :func:`plausible` bounds a value to what a cell can mean, with a hint when the
  value looks like metres (for mm), radians (for degrees) or milliseconds (for s).

Units: mm, degrees and seconds, as everywhere in dpc.
"""

from __future__ import annotations

import math
from typing import Annotated, Literal

from pydantic import AfterValidator, BaseModel, ConfigDict, Field, Strict
from pydantic_core import PydanticCustomError

Unit = Literal["mm", "deg", "s", "mm/s", "deg/s", ""]

Number = Annotated[float, Strict()]
"""A float (an int is accepted); not a boolean, not a string. Finite in a StrictModel."""
Count = Annotated[int, Strict()]
"""A whole number; not a boolean, not a string, not a float."""

REACH_MM = 20_000.0
"""Largest coordinate of a pose in a cell (mm): a robot's reach is a few metres."""
TURN_DEG = 360.0
"""Largest angle of a Fanuc W, P, R (deg)."""


class StrictModel(BaseModel):
    """Base of dpc's schema models: unknown keys, NaN and infinity are errors.

    ``defer_build``: a model's validator is built when it first validates (or gives
    its JSON Schema), not when its module is imported — ``dpc --help`` and ``dpc
    plugins`` import every plugin's config models and validate none of them."""

    model_config = ConfigDict(
        extra="forbid", validate_default=True, allow_inf_nan=False, defer_build=True
    )


def _fmt(x: float) -> str:
    return f"{x:g}"


def _rescaled(value: float, unit: str) -> tuple[float, str] | None:
    """(value in dpc's unit, what the user probably wrote) for a value that looks
    like metres, radians or milliseconds."""
    if unit == "mm":
        return value * 1000.0, "metres"
    if unit == "deg":
        return math.degrees(value), "radians"
    if unit == "s":
        return value / 1000.0, "milliseconds"
    return None


def check_plausible(value: float, lo: float | None, hi: float | None, unit: str) -> float:
    """``value`` if within [lo, hi] (None: unbounded); else a PydanticCustomError of
    type ``implausible`` whose context holds a hint (metres / radians / ms)."""
    small = lo is not None and abs(value) < lo and value != 0
    large = hi is not None and abs(value) > hi
    if not (small or large):
        return value
    span = f"{_fmt(lo) if lo is not None else '0'}–{_fmt(hi) if hi is not None else '∞'}"
    u = f" {unit}" if unit else ""
    hint = f"dpc reads {unit or 'plain numbers'}; a cell needs {span}{u} here"
    guess = _rescaled(value, unit)
    if guess is not None:
        scaled, what = guess
        fits = (lo is None or abs(scaled) >= lo) and (hi is None or abs(scaled) <= hi)
        if fits and ((small and what != "milliseconds") or (large and what == "milliseconds")):
            hint = (
                f"{_fmt(value)} looks like {what}: dpc reads {unit} — write {_fmt(scaled)}"
                f"{u} for {_fmt(value)} {what}"
            )
    raise PydanticCustomError(
        "implausible",
        "{value} is implausibly {size} (expected {span}{unit})",
        {
            "value": _fmt(value),
            "size": "small" if small else "large",
            "span": span,
            "unit": u,
            "hint": hint,
        },
    )


class _Plausible:
    """The check of :func:`plausible`; ``doc_text`` is its line in generated docs."""

    def __init__(self, lo: float | None, hi: float | None, unit: str) -> None:
        self.lo, self.hi, self.unit = lo, hi, unit
        low = f"{_fmt(lo)} ≤ " if lo is not None else ""
        high = f" ≤ {_fmt(hi)}" if hi is not None else ""
        self.doc_text = (rf"plausible: {low}\|x\|{high} " + unit).rstrip()

    def __call__(self, value: float) -> float:
        return check_plausible(value, self.lo, self.hi, self.unit)


def plausible(lo: float | None, hi: float | None, unit: Unit = "") -> AfterValidator:
    """An ``Annotated`` validator bounding a number to [lo, hi] in magnitude (0 is left
    to the field's own ``gt``/``ge``)."""
    return AfterValidator(_Plausible(lo, hi, unit))


def _bounded_pose(v: tuple[float, ...]) -> tuple[float, ...]:
    for x in v[:3]:
        check_plausible(x, None, REACH_MM, "mm")
    for a in v[3:]:
        check_plausible(a, None, TURN_DEG, "deg")
    return v


def _bounded_point(v: tuple[float, ...]) -> tuple[float, ...]:
    for x in v:
        check_plausible(x, None, REACH_MM, "mm")
    return v


def _bounded_angles(v: tuple[float, ...]) -> tuple[float, ...]:
    for a in v:
        check_plausible(a, None, TURN_DEG, "deg")
    return v


XYZWPR = Annotated[
    tuple[Number, Number, Number, Number, Number, Number],
    AfterValidator(_bounded_pose),
    Field(description="a Fanuc position [X, Y, Z, W, P, R] (mm, deg)"),
]
XYZ = Annotated[
    tuple[Number, Number, Number],
    AfterValidator(_bounded_point),
    Field(description="a point [X, Y, Z] (mm)"),
]
WPR = Annotated[
    tuple[Number, Number, Number],
    AfterValidator(_bounded_angles),
    Field(description="Fanuc angles [W, P, R] (deg)"),
]
NonNegative = Annotated[Number, Field(ge=0)]
"""A number ≥ 0 (a σ, a rate of faults)."""
Vector3 = tuple[Number, Number, Number]
"""Three finite numbers (a direction, per-axis values)."""


__all__ = [
    "WPR",
    "XYZ",
    "XYZWPR",
    "Count",
    "NonNegative",
    "Number",
    "StrictModel",
    "Vector3",
    "check_plausible",
    "plausible",
]
