"""The shared ``dpc emulate`` command group, for plugins that ship a device emulator.

Several plugins (the C-Track, the Fanuc DPM, third-party robots) each add one
``dpc emulate <device>`` sub-command from their ``dpc_cli_commands`` hook; whichever
runs first creates the group, the others join it::

    from dpc.emulate import emulate_subparsers

    @hookimpl
    def dpc_cli_commands(subparsers):
        p = emulate_subparsers(subparsers).add_parser("my-robot", help="...")
        p.set_defaults(handler=run_my_emulator)
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from typing import Any

__all__ = ["emulate_subparsers", "serve_until_stopped", "set_realtime"]


def serve_until_stopped(emulator: Any) -> float:
    """Wait until a started emulator stops by itself (its ``wait(timeout_s)`` returns
    True) or Ctrl-C, then stop it; returns how long it ran (s, wall clock)."""
    t0 = time.monotonic()
    try:
        while not emulator.wait(0.5):
            pass
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr)
    finally:
        emulator.stop()
    return time.monotonic() - t0


def set_realtime(priority: int = 20) -> str:
    """Real-time scheduling for this emulator process (its threads inherit it):
    SCHED_FIFO ``priority`` if permitted, else nice −10, else nothing. Says what it got."""
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(priority))
        return f"SCHED_FIFO priority {priority}"
    except (AttributeError, OSError):
        pass
    try:
        os.nice(-10)
        return "nice -10"
    except OSError:
        return "normal (no permission for real-time scheduling)"


def emulate_subparsers(subparsers: Any) -> Any:
    """The sub-parsers action of ``dpc emulate`` under the top-level ``subparsers``
    (an ``argparse`` sub-parsers action): created on first use, shared afterwards.
    ``dpc emulate`` alone prints its help and exits 2."""
    parser = subparsers.choices.get("emulate")
    if parser is None:
        parser = subparsers.add_parser(
            "emulate", help="run a device emulator (e.g. `dpc emulate fanuc-dpm --port 0`)"
        )
        parser.set_defaults(handler=lambda args: (parser.print_help(), 2)[1])
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            return action
    return parser.add_subparsers(dest="emulator", metavar="DEVICE")
