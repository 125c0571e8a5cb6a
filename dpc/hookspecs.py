"""Hook specifications: every hook a dpc plugin may implement.

Implement a hook by defining a function of the same name and (a subset of) the
same parameters in your plugin module and decorating it with
:data:`dpc.plugin.hookimpl`. Every hook is called for all plugins that implement it.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

import pluggy

if TYPE_CHECKING:
    from dpc.plugin import ControllerType, RegistrarType, RobotType, TrackerType

hookspec = pluggy.HookspecMarker("dpc")


# ---------------------------------------------------------------------------
# Registration hooks: called once when the plugin manager is built.
# ---------------------------------------------------------------------------


@hookspec
def dpc_trackers() -> list[TrackerType]:
    """Register trackers.

    :return: a list of :class:`dpc.plugin.TrackerType` records (name, factory,
        config schema, description). Names must be unique across all plugins.
    """


@hookspec
def dpc_robots() -> list[RobotType]:
    """Register robots.

    :return: a list of :class:`dpc.plugin.RobotType` records.
    """


@hookspec
def dpc_controllers() -> list[ControllerType]:
    """Register feedback controllers.

    :return: a list of :class:`dpc.plugin.ControllerType` records.
    """


@hookspec
def dpc_registrars() -> list[RegistrarType]:
    """Register point-cloud part registrars.

    :return: a list of :class:`dpc.plugin.RegistrarType` records.
    """


# ---------------------------------------------------------------------------
# Lifecycle hooks: called by the job runner while a recipe runs. They observe;
# an exception raised in one aborts the step (use it for safety interlocks).
# ---------------------------------------------------------------------------


@hookspec
def dpc_before_step(step: Any, index: int, job: Any) -> None:
    """Called before recipe step ``index`` (0-based) runs.

    :param step: the validated step model (e.g. ``InsertStep``).
    :param index: position of the step in the recipe's ``steps`` list.
    :param job: the running :class:`dpc.job.Job` (recipe, devices, report).
    """


@hookspec
def dpc_after_step(step: Any, index: int, job: Any, result: Any) -> None:
    """Called after a step finished without raising.

    :param result: what the step returned (per-hole results for ``insert``).
    """


@hookspec
def dpc_on_step_error(step: Any, index: int, job: Any, error: BaseException) -> None:
    """Called when a step raised; the job stops after this hook.

    :param error: the exception (a :class:`dpc.errors.DpcError` for known failures).
    """


@hookspec
def dpc_on_cycle(cycle: Any, job: Any) -> None:
    """Called after every correction cycle with its :class:`dpc.report.CycleRecord`
    (time, measured and true error, correction, state). Keep it fast: it runs in the
    correction loop.
    """


# ---------------------------------------------------------------------------
# Command-line hooks: called when the ``dpc`` command builds its parser.
# ---------------------------------------------------------------------------


@hookspec
def dpc_cli_commands(subparsers: Any) -> None:
    """Add sub-commands to ``dpc``.

    :param subparsers: the ``argparse`` sub-parsers action; add a parser with
        ``p = subparsers.add_parser("name", help=...)`` and give it a handler with
        ``p.set_defaults(handler=func)``, where ``func(args) -> int`` returns the exit
        code. Import heavy libraries inside ``func``, not at module level, so that
        ``dpc --help`` stays fast.
    """
