"""``dpc schema``: the recipe JSON Schema (for editors), or the recipe reference."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from dpc.commands.common import manager, warn_problems


def configure(parser: argparse.ArgumentParser) -> None:
    """The description and arguments of ``dpc schema``."""
    parser.description = (
        "The JSON Schema of recipes: devices, controllers and registrars have "
        "the config schema of each installed plugin under its `plugin:` name, so an editor "
        "completes and checks plugin options."
    )
    parser.add_argument("--out", type=Path, default=None, help="write to a file instead of stdout")
    parser.add_argument(
        "--markdown", action="store_true", help="the recipe reference as Markdown (docs/recipes.md)"
    )
    parser.add_argument(
        "--no-plugins",
        action="store_true",
        help="leave plugin configs free-form (the schema of the recipe format alone)",
    )


def run(args: argparse.Namespace) -> int:
    from dpc.outputs import write_output

    if args.markdown:
        from dpc.recipe.reference import recipe_reference_markdown

        text = recipe_reference_markdown(manager(args)).rstrip("\n")
    else:
        from dpc.recipe.loader import recipe_json_schema

        plugins = not args.no_plugins
        found = manager(args)
        if plugins:
            warn_problems(found)
        text = json.dumps(recipe_json_schema(found, plugins=plugins), indent=2)
    if args.out:
        write_output(args.out, text + "\n")
        print(f"wrote {args.out}")
    else:
        print(text)
    return 0
