"""The dpc plugin module of ``__plugin__``: its hook implementation.

dpc loads it through the ``dpc`` entry-point group of ``pyproject.toml`` and calls
``dpc_steps()`` once to learn the step kinds it adds — exactly as dpc's own steps
(``teach_uframe``, ``insert``, ...) are registered by its built-in plugin ``steps``.
A recipe then names the step ``- __plugin__: {...}``; dpc validates that mapping
against the params model and calls ``factory(params)`` — here the step class — once
per recipe entry. (The class itself, not a function making it: the recipe reference
reads its ``each_round``.)
"""

from __future__ import annotations

from dpc.plugin import StepType, hookimpl

from .config import __Plugin__Params
from .step import __Plugin__


@hookimpl
def dpc_steps() -> list[StepType]:
    return [
        StepType(
            name="__plugin__",
            factory=__Plugin__,
            params=__Plugin__Params,
            description="__description__",
        )
    ]
