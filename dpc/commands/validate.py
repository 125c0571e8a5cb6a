"""``dpc validate RECIPE``: check a recipe as a dry run; nothing moves."""

from __future__ import annotations

import argparse
import sys

from dpc.commands.common import add_recipe_args, exit_codes_text, load, manager, warn_problems


def configure(parser: argparse.ArgumentParser) -> None:
    """The description and arguments of ``dpc validate``."""
    parser.description = (
        "Check a recipe without running it: the schema, the part, every plugin "
        "config, the order of the steps, the pin against each hole, standoffs, the tolerance "
        "against the safety envelope; then build the devices in check mode (no connection) "
        "and check what they can see (tracker models, learned poses). Every problem is "
        "reported at once (exit 2)."
    )
    parser.epilog = exit_codes_text()
    add_recipe_args(parser)
    parser.add_argument(
        "--print-resolved",
        action="store_true",
        help="print the recipe as it will run (defaults, part file and overrides applied), as YAML",
    )
    parser.add_argument(
        "--no-devices",
        action="store_true",
        help="check the recipe only; do not build the devices (faster: no simulator imported)",
    )


def run(args: argparse.Namespace) -> int:
    from dpc.recipe.schema import step_kind

    plugins = manager(args)
    warn_problems(plugins)
    loaded = load(args, defer_checks=not args.no_devices)
    checked = None
    if not args.no_devices:
        from dpc.dryrun import dry_run

        checked = dry_run(loaded, plugins, fresh=args.fresh)
    if args.print_resolved:
        from dpc.recipe.resolved import resolved_yaml

        print(resolved_yaml(loaded).rstrip("\n"))
        return 0
    r = loaded.recipe
    kinds = ", ".join(step_kind(s) for s in r.steps)
    holes, rounds = len(loaded.part.holes), r.rounds
    print(
        f"{args.recipe}: ok — recipe {r.name!r}: tracker {r.devices.tracker.plugin}, robot "
        f"{r.devices.robot.plugin}, controller {r.controller.plugin}; part {loaded.part.name} "
        f"(tracker model {r.models.part or 'not tracked'}) with {holes} hole"
        f"{'' if holes == 1 else 's'}; {rounds} round{'' if rounds == 1 else 's'}; steps: {kinds}"
    )
    if checked is not None:
        for note in checked.notes:
            print(f"  {note}")
        for warning in checked.warnings:
            print(f"dpc: warning: {warning}", file=sys.stderr)
        print("  devices built in check mode: nothing connected, nothing moved")
    return 0
