"""``dpc learned show FILE`` and ``dpc learned clear FILE [--hole ID]``."""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any


def add_commands(subparsers: Any) -> None:
    """Add the ``learned`` command group to ``dpc``."""
    p = subparsers.add_parser("learned", help="show or clear a learned-poses file")
    sub = p.add_subparsers(dest="learned_command", metavar="ACTION", required=True)
    show = sub.add_parser("show", help="list the learned poses in a file")
    show.add_argument(
        "file", type=Path, help="the learned-poses file (JSON; the recipe's controller.config.file)"
    )
    show.set_defaults(handler=_show)
    clear = sub.add_parser("clear", help="remove learned poses (all, or one hole's)")
    clear.add_argument("file", type=Path, help="the learned-poses file (JSON)")
    clear.add_argument("--hole", default=None, metavar="ID", help="only this hole's entries")
    clear.set_defaults(handler=_clear)


def _show(args: argparse.Namespace) -> int:
    from dpc_controllers import learned_store as store

    got = store.load(args.file)
    if got.problem:
        raise store.LearnedFileError(got.problem, hint="the file is left as it is")
    if not got.existed:
        raise store.LearnedFileError(f"{args.file}: no such learned-poses file")
    print(store.format_entries(args.file, got.entries))
    return 0


def _clear(args: argparse.Namespace) -> int:
    from dpc_controllers import learned_store as store

    removed = store.clear_entries(args.file, args.hole)
    what = f"hole {args.hole}" if args.hole else "all holes"
    print(f"{args.file}: removed {removed} learned pose(s) of {what}")
    return 0
