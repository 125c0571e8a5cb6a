"""Registers the run history and live view: options ``--history`` and ``--live`` of
``dpc run``, the job hooks that record every run and feed the live page, and the
commands ``dpc history`` and ``dpc serve``.

Declared in dpc's ``pyproject.toml`` under ``[project.entry-points.dpc]`` as
``history = "dpc_history.plugin"``, exactly as a third-party plugin would be.
Importing it is cheap: SQLAlchemy is imported when a job starts or a command runs.
"""

from __future__ import annotations

import argparse
import weakref
from typing import Any

from dpc.plugin import hookimpl

_sessions: weakref.WeakKeyDictionary[Any, Any] = weakref.WeakKeyDictionary()


def _listen(text: str) -> tuple[str, int]:
    from dpc_history.web import ListenError, parse_listen

    try:
        return parse_listen(text)
    except ListenError as exc:
        raise argparse.ArgumentTypeError(f"{exc.message} ({exc.hint})") from None


@hookimpl
def dpc_run_options(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--history",
        metavar="PATH|URL|off",
        default=None,
        help="where the run is recorded: a SQLite file, postgresql://user:pw@host/db, or "
        "off (default $DPC_HISTORY, else history.sqlite in the user's data folder)",
    )
    parser.add_argument(
        "--live",
        metavar="[HOST:]PORT",
        type=_listen,
        default=None,
        help="serve a live view of the run at http://HOST:PORT/ (loopback unless a host "
        "is given; port 0: any free one)",
    )


@hookimpl
def dpc_job_started(job: Any) -> None:
    from dpc_history.session import Session

    _sessions[job] = Session(job)


@hookimpl
def dpc_before_step(step: Any, index: int, job: Any) -> None:
    session = _sessions.get(job)
    if session is not None and session.hub is not None:
        session.watch_tracker()  # the devices exist now


@hookimpl
def dpc_on_cycle(cycle: Any, job: Any) -> None:
    session = _sessions.get(job)
    if session is not None and session.hub is not None:
        session.cycle(cycle)


@hookimpl
def dpc_hole_done(job: Any, result: Any) -> None:
    session = _sessions.get(job)
    if session is not None:
        session.hole_done(result)


@hookimpl
def dpc_job_finished(job: Any, outcome: Any) -> None:
    session = _sessions.pop(job, None)
    if session is not None:
        session.finish(outcome)


@hookimpl
def dpc_cli_commands(subparsers: Any) -> None:
    from dpc_history.cli import add_commands

    add_commands(subparsers)
