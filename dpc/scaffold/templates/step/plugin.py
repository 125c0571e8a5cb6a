"""The dpc plugin module of ``__plugin__``: its hook implementation.

dpc loads it through the ``dpc`` entry-point group of ``pyproject.toml`` and calls
``dpc_steps()`` once to learn the step kinds it adds — exactly as dpc's own steps
(``teach_uframe``, ``insert``, ...) are registered by its built-in plugin ``steps``.
A recipe then names the step ``- __plugin__: {...}``; dpc validates that mapping
against the params model and calls ``factory(params)`` once per recipe entry.
"""

from __future__ import annotations

from dpc.plugin import StepType, hookimpl

from .config import __Plugin__Params


def make_step(params: __Plugin__Params) -> object:
    """Factory: the step of one recipe entry, from its validated params."""
    from .step import __Plugin__

    return __Plugin__(params)


@hookimpl
def dpc_steps() -> list[StepType]:
    return [
        StepType(
            name="__plugin__",
            factory=make_step,
            params=__Plugin__Params,
            description="__description__",
        )
    ]
