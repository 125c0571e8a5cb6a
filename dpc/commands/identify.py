"""``dpc identify RECIPE``: step the robot by small DPM offsets and fit how the arm
responds (dead time, servo lag, structural mode, lost motion; docs/identify.md)."""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
from pathlib import Path

from dpc.commands.common import add_recipe_args, exit_codes_text, load, manager, seed, warn_problems
from dpc.errors import ConfigError


def configure(parser: argparse.ArgumentParser) -> None:
    """The description and arguments of ``dpc identify``."""
    parser.description = (
        "Step the robot by small DPM offsets on each axis (x, y, z, w, p, r) at the "
        "origin of the recipe's first teach_uframe step (or where it stands), watch the tool with "
        "the tracker and fit dead time, servo lag, the dominant structural mode and the lost "
        "motion, cell-wide and per axis (docs/identify.md). Exit 3 when the steps are not seen "
        "or the fit is poor (nothing written)."
    )
    parser.epilog = exit_codes_text()
    add_recipe_args(parser)
    parser.add_argument("--seed", type=seed, default=None, help="simulation seed ≥ 0")
    parser.add_argument("--json", action="store_true", help="print the result as JSON")
    parser.add_argument(
        "--out", type=Path, default=None, help="write the response file (JSON) for `response:`"
    )
    where = parser.add_mutually_exclusive_group()
    where.add_argument(
        "--here", action="store_true", help="step where the robot stands (no move first)"
    )
    where.add_argument(
        "--at",
        default=None,
        metavar="X,Y,Z,W,P,R",
        help="commanded tool pose in uframe to step at (mm, deg)",
    )
    parser.add_argument("--step-mm", type=float, default=0.3, help="linear step (mm; default 0.3)")
    parser.add_argument(
        "--step-deg", type=float, default=0.05, help="rotation step (deg; default 0.05)"
    )
    parser.add_argument("--axes", default="x,y,z,w,p,r", help="axes to step (default x,y,z,w,p,r)")


def run(args: argparse.Namespace) -> int:
    from dpc.identify import AXES, StepPlan, format_identification, identify_recipe
    from dpc.response import save_response_file

    warn_problems(manager(args))
    axes = tuple(a.strip().lower() for a in args.axes.split(",") if a.strip())
    bad = [a for a in axes if a not in AXES]
    if bad or not axes:
        raise ConfigError(
            f"--axes {args.axes}: unknown axis {', '.join(bad) or '(none)'}", hint="use x,y,z,w,p,r"
        )
    for name, value in (("--step-mm", args.step_mm), ("--step-deg", args.step_deg)):
        if not (value > 0 and value < 5):
            raise ConfigError(f"{name} {value}: expected a step in (0, 5)")
    at = None
    if args.at is not None:
        from dpc.spatial import pose_from_xyzwpr

        try:
            values = [float(v) for v in args.at.split(",")]
        except ValueError:
            values = []
        if len(values) != 6 or not all(math.isfinite(v) for v in values):
            raise ConfigError(f"--at {args.at}: expected six finite numbers X,Y,Z,W,P,R (mm, deg)")
        at = pose_from_xyzwpr(values)
    if args.out is not None and (
        args.out.is_dir() or not args.out.parent.is_dir() or not os.access(args.out.parent, os.W_OK)
    ):
        raise ConfigError(
            f"--out {args.out}: a directory, or in a missing or unwritable folder",
            hint="give a file path in a writable folder, e.g. cell.json",
        )
    loaded = load(args)
    plan = StepPlan(step_mm=args.step_mm, step_deg=args.step_deg, axes=axes)
    result = identify_recipe(
        loaded,
        plan,
        manager=manager(args),
        seed=args.seed,
        at=at,
        here=args.here,
        progress=lambda msg: print(msg, file=sys.stderr, flush=True),
    )
    if args.out is not None:
        try:
            save_response_file(result.file, args.out)
        except OSError as exc:
            raise ConfigError(f"--out {args.out}: cannot write the response file: {exc}") from None
        print(f"dpc: response file written: {args.out}", file=sys.stderr)
    if args.json:
        print(json.dumps(result.summary(), indent=2))
    else:
        print(format_identification(result))
    return 0
