"""``dpc report RUN [RUN]``: the summary of a run, or two runs side by side."""

from __future__ import annotations

import argparse
from pathlib import Path

from dpc.errors import UsageError


def configure(parser: argparse.ArgumentParser) -> None:
    """The description and arguments of ``dpc report``."""
    parser.description = (
        "The summary of a run (teach and registration results, one table per "
        "round, totals); with two folders, both runs side by side per hole."
    )
    parser.add_argument(
        "directories",
        type=Path,
        nargs="+",
        metavar="RUN",
        help="a run's output folder (the one holding report.json); two to compare (A B)",
    )


def run(args: argparse.Namespace) -> int:
    from dpc.report.summary import format_comparison, format_summary, load_report

    dirs = args.directories
    if len(dirs) > 2:
        raise UsageError(
            f"dpc report takes one run folder, or two to compare; got {len(dirs)}",
            hint="dpc report RUN  or  dpc report RUN_A RUN_B",
        )
    if len(dirs) == 1:
        print(format_summary(load_report(dirs[0])).rstrip("\n"))
    else:
        a, b = (load_report(d) for d in dirs)
        print(format_comparison(a, b, (str(dirs[0]), str(dirs[1]))).rstrip("\n"))
    return 0
