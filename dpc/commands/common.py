"""What several built-in commands share: the exit-code table, the recipe arguments of
``run`` / ``validate`` / ``identify``, the plugin manager of a command, loading the
recipe, messages and tracebacks. Imports nothing heavy."""

from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from dpc.manager import PluginManager
    from dpc.recipe.loader import LoadedRecipe


EXIT_CODES = (
    (0, "success"),
    (2, "invalid input: recipe, config, plugin, command line (nothing ran)"),
    (3, "a model or part could not be located, or a response could not be identified"),
    (4, "device failure"),
    (5, "aborted by a safety rule"),
    (6, "a hole was not inserted, or a path deviated from its tolerance"),
    (130, "interrupted (Ctrl-C); the report so far is written"),
    (143, "terminated (SIGTERM), like Ctrl-C"),
    (129, "hung up (SIGHUP), like Ctrl-C"),
    (1, "internal error (a bug of dpc or of a plugin)"),
)

_SET_HELP = (
    "override one recipe value, with the path as errors print it: "
    "--set 'steps[2].insert.depth_mm=25' (or steps.2.insert.depth_mm=25); the value is "
    "YAML (0.5, true, [1, 2], {kp: 1}, null); switching a plugin "
    "(--set controller.plugin=pid) drops the old plugin's config; repeatable, applied "
    "in order after --set-file"
)


def exit_codes_text() -> str:
    """The exit codes as one line (the epilog of ``dpc --help`` and of the commands)."""
    return "exit codes: " + "; ".join(f"{code} {what}" for code, what in EXIT_CODES)


def add_recipe_args(parser: argparse.ArgumentParser) -> None:
    """The recipe and its overrides, the same for ``run``, ``validate`` and ``identify``."""
    parser.add_argument(
        "recipe",
        type=Path,
        help="recipe YAML file (schema_version 1; `dpc schema --markdown` documents the keys, "
        "mm and degrees throughout)",
    )
    parser.add_argument(
        "--set",
        dest="overrides",
        action="append",
        default=[],
        metavar="PATH=VALUE",
        help=_SET_HELP,
    )
    parser.add_argument(
        "--set-file",
        dest="set_files",
        action="append",
        default=[],
        type=Path,
        metavar="OVERLAY.yaml",
        help="a YAML file shaped like (part of) a recipe, deep-merged into it (mappings key "
        "by key, lists and values replaced), like a ROS 2 parameters file; repeatable",
    )
    parser.add_argument(
        "--fresh",
        action="store_true",
        help="ignore learned-pose files for this run (neither read nor written)",
    )
    parser.add_argument(
        "--allow-path",
        dest="allow_paths",
        action="append",
        default=[],
        type=Path,
        metavar="DIR",
        help="a folder outside the recipe's and the run's that files named in the recipe may "
        "be read from or written to (repeatable; see docs/recipes.md)",
    )


def seed(text: str) -> int:
    """``--seed``: a whole number ≥ 0 (argparse type)."""
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a whole number, got {text!r}") from None
    if value < 0:
        raise argparse.ArgumentTypeError(f"must be ≥ 0, got {value}")
    return value


def manager(args: argparse.Namespace) -> PluginManager:
    """The plugin manager of this command (``args.manager``), loaded on first use:
    built-in commands that need no plugin never load one."""
    if getattr(args, "manager", None) is None:
        from dpc.manager import load_manager

        args.manager = load_manager()
    return args.manager


def warn_problems(manager: PluginManager) -> None:
    """One warning line (and hint) on stderr per plugin problem of ``manager``."""
    for problem in manager.problems:
        print(f"dpc: warning: {problem}", file=sys.stderr)
        print(f"  hint: {problem.hint}", file=sys.stderr)


def debug(args: argparse.Namespace | None = None) -> bool:
    """``--debug`` or ``DPC_DEBUG=1``: print the tracebacks behind errors."""
    env = os.environ.get("DPC_DEBUG", "").strip().lower()
    return bool(getattr(args, "debug", False)) or env not in ("", "0", "false", "no")


def print_traceback(exc: BaseException) -> None:
    """The traceback behind ``exc`` on stderr (``--debug``)."""
    import traceback

    print("dpc: traceback (--debug):", file=sys.stderr)
    traceback.print_exception(exc, file=sys.stderr)


def load(args: argparse.Namespace, defer_checks: bool = False) -> LoadedRecipe:
    """The recipe of ``run``/``validate``/``identify`` with its overlays and overrides;
    the notes of the overrides (a plugin's config dropped) on stderr."""
    from dpc.recipe.loader import load_recipe

    loaded = load_recipe(
        args.recipe,
        args.overrides,
        manager=manager(args),
        set_files=args.set_files,
        defer_checks=defer_checks,
        allow_paths=args.allow_paths,
    )
    for note in loaded.notes:
        print(f"dpc: note: {note}", file=sys.stderr)
    return loaded


def say(args: argparse.Namespace, text: str) -> None:
    """A line on stderr, unless ``--quiet``."""
    if not getattr(args, "quiet", False):
        print(text, file=sys.stderr)
