"""``dpc new-plugin NAME --kind KIND``: write a ready plugin project (dpc.scaffold)."""

from __future__ import annotations

import argparse
from pathlib import Path

from dpc.commands.common import manager
from dpc.errors import DpcError


def configure(parser: argparse.ArgumentParser) -> None:
    """The description and arguments of ``dpc new-plugin``."""
    parser.description = (
        "Write a plugin project providing one device or one recipe step: pip "
        "install -e it and `dpc plugins` lists it; its tests run dpc's conformance suite "
        "(docs/plugin-testing.md) — a step's also run the recipe it ships in the simulated cell "
        "(docs/plugins/writing-a-step.md)."
    )
    parser.add_argument(
        "name", help="package, entry-point and device (or step) name, e.g. acme_tracker"
    )
    parser.add_argument(
        "--kind",
        required=True,
        choices=("tracker", "robot", "controller", "registrar", "step"),
        help="what the plugin provides: a kind of device, or a recipe step",
    )
    parser.add_argument(
        "--dir",
        dest="directory",
        type=Path,
        default=None,
        help="the project folder to create (default ./NAME); must be new or empty",
    )


def run(args: argparse.Namespace) -> int:
    from dpc.scaffold import ScaffoldError, check_name, new_plugin

    check_name(args.name)
    try:
        taken = args.name in manager(args).types(args.kind)
    except DpcError:  # a broken installed plugin must not stop the scaffold
        taken = False
    if taken:
        raise ScaffoldError(
            f"a {args.kind} named {args.name!r} is already installed (`dpc plugins`)",
            hint=f"{'step' if args.kind == 'step' else 'device'} names are unique across "
            "plugins: pick another name",
        )
    made = new_plugin(args.name, args.kind, args.directory)
    print(f"wrote {args.kind} plugin {made.name} in {made.root}:")
    for rel in made.files:
        print(f"  {rel}")
    print(
        f"next: pip install -e {made.root}  &&  dpc plugins  &&  pytest {made.root}"
        "   (the conformance suite, docs/plugin-testing.md)"
    )
    recipes = [rel for rel in made.files if rel.startswith("recipes/")]
    for rel in recipes:
        print(f"then: dpc run {made.root / rel}   (the README's recipe, in the simulated cell)")
    return 0
