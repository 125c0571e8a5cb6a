"""``dpc run RECIPE``: build the devices, teach, correct and insert; write the report."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from dpc.commands.common import (
    add_recipe_args,
    debug,
    exit_codes_text,
    load,
    manager,
    print_traceback,
    say,
    seed,
    warn_problems,
)
from dpc.errors import DpcError, UsageError


def configure(parser: argparse.ArgumentParser) -> None:
    """The description and arguments of ``dpc run`` (plugins add options of their own
    through hook ``dpc_run_options``)."""
    parser.description = (
        "Run a recipe: build the devices, teach, correct and insert; write "
        "report.json, log.csv and plots to the output folder."
    )
    parser.epilog = exit_codes_text()
    add_recipe_args(parser)
    parser.add_argument(
        "--seed", type=seed, default=None, help="simulation seed ≥ 0 (overrides the recipe's)"
    )
    parser.add_argument(
        "--out",
        type=Path,
        default=None,
        help="output folder for report.json, log.csv and plots/ (default runs/<recipe>/<time>)",
    )
    parser.add_argument(
        "--quiet",
        action="store_true",
        help="print only warnings, errors, where the report is and the holes inserted",
    )
    parser.add_argument("--no-plots", action="store_true", help="skip the PNG plots (faster)")


def run(args: argparse.Namespace) -> int:
    from dpc.job import Job
    from dpc.outputs import new_run_folder
    from dpc.report import Progress

    plugins = manager(args)
    warn_problems(plugins)
    loaded = load(args)
    if args.out is not None and args.out.exists() and not args.out.is_dir():
        raise UsageError(
            f"--out {args.out}: exists and is not a directory", hint="give a directory path"
        )
    out = args.out or new_run_folder(Path("runs"), loaded.recipe.name)
    progress = Progress(enabled=None if not args.quiet else False, quiet=args.quiet)
    run_seed = args.seed if args.seed is not None else loaded.recipe.seed
    say(args, f"dpc: running {loaded.recipe.name} (seed {run_seed}) → {out}")
    job = Job(
        loaded,
        out,
        plugins,
        seed=args.seed,
        progress=progress,
        plots=not args.no_plots,
        fresh=args.fresh,
        options={k: v for k, v in vars(args).items() if k != "manager"},
    )
    try:
        outcome = job.run()
    except DpcError:
        raise
    except Exception as exc:
        print(f"dpc: internal error: {type(exc).__name__}: {exc}", file=sys.stderr)
        print(f"  the log and report so far are in {out}; please report this bug", file=sys.stderr)
        if debug(args):
            print_traceback(exc)
        return 1
    finally:
        progress.close()
    report = out.resolve() / "report.json"
    print(f"report: {report}")
    print(f"log:    {report.parent / 'log.csv'}")
    if not args.no_plots:
        print(f"plots:  {report.parent / 'plots'}")
    if outcome.error:
        print(f"dpc: {outcome.status}: {outcome.error}", file=sys.stderr)
    from dpc.report.summary import format_summary, load_report

    if report.exists():
        text = format_summary(load_report(out))
        if args.quiet:  # the head line (recipe, seed, status), the totals and the warnings
            lines = text.splitlines()
            warn = next((i for i, ln in enumerate(lines) if ln.startswith("warnings (")), None)
            kept = [ln for ln in lines[1:warn] if ln.startswith(("holes ", "servo runs "))]
            text = "\n".join([lines[0], *kept, *(lines[warn:] if warn is not None else [])])
        print(text.rstrip("\n"))
    return outcome.exit_code
