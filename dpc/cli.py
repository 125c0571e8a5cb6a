"""The ``dpc`` command line.

Exit codes: 0 success; 2 invalid recipe, config or plugin (nothing ran; also
``dpc plugins`` when a plugin has a problem); 4 device failure; 5 a hole was aborted
by a safety rule; 6 the job ran but a hole was not inserted; 130 interrupted; 1
internal error (of dpc, or a plugin's lifecycle hook raised). A broken plugin does
not stop the others: ``dpc run`` / ``dpc validate`` warn, naming it, and go on
unless the recipe needs it. Heavy libraries are imported only by
the sub-commands (and plugins) that need them, so ``dpc --help`` answers at once.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING

from dpc import __version__
from dpc.errors import DpcError

if TYPE_CHECKING:
    from dpc.manager import PluginManager


def _parser(with_plugins: bool = True, run_options: bool = False) -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="dpc",
        description="Dynamic pose correction of industrial robots: run YAML recipes on real or simulated cells.",
        epilog=None
        if with_plugins
        else "Plugins add more commands (emulators, recording, registration, stereo, fk): "
        "`dpc plugins` lists them.",
    )
    p.add_argument("--version", action="version", version=f"dpc {__version__}")
    sub = p.add_subparsers(dest="command", metavar="COMMAND")

    run = sub.add_parser("run", help="run a recipe and write a report")
    run.add_argument("recipe", type=Path, help="recipe YAML file")
    run.add_argument(
        "--seed", type=_seed, default=None, help="simulation seed ≥ 0 (overrides the recipe's)"
    )
    run.add_argument(
        "--set",
        dest="overrides",
        action="append",
        default=[],
        metavar="PATH=VALUE",
        help="override a recipe value, e.g. --set controller.config.gain=0.9 (repeatable)",
    )
    run.add_argument(
        "--out", type=Path, default=None, help="report directory (default runs/<recipe>/<time>)"
    )
    run.add_argument("--quiet", action="store_true", help="no progress display")
    run.add_argument("--no-plots", action="store_true", help="skip the PNG plots (faster)")
    if run_options:  # plugins' options of `dpc run`; _cmd_run warns of their problems
        from dpc.manager import get_manager

        get_manager().call_each("dpc_run_options", parser=run)

    val = sub.add_parser("validate", help="check a recipe without running it")
    val.add_argument("recipe", type=Path)
    val.add_argument("--set", dest="overrides", action="append", default=[], metavar="PATH=VALUE")

    sch = sub.add_parser("schema", help="print the recipe JSON Schema (for editors)")
    sch.add_argument("--out", type=Path, default=None, help="write to a file instead of stdout")
    sch.add_argument(
        "--markdown", action="store_true", help="the recipe reference as Markdown (docs/recipes.md)"
    )

    plg = sub.add_parser(
        "plugins",
        help="list installed plugins, what they provide and their problems",
        description="List the installed plugins, their device types and commands, and the "
        "plugins that could not be used (exit 2 when there are any); or print a reference "
        "page in Markdown.",
    )
    docs = plg.add_mutually_exclusive_group()
    docs.add_argument(
        "--config-markdown",
        metavar="PLUGIN",
        help="the reference page of one plugin (entry-point name): its device types, their "
        "config fields, its commands (docs/plugins/PLUGIN.md)",
    )
    docs.add_argument(
        "--index-markdown",
        action="store_true",
        help="the index of the loaded plugins (docs/plugins/README.md)",
    )
    docs.add_argument(
        "--hooks-markdown", action="store_true", help="the hook reference (docs/hooks.md)"
    )
    plg.add_argument("--out", type=Path, default=None, help="write the page to a file")

    rep = sub.add_parser("report", help="print the summary table of a run")
    rep.add_argument("directory", type=Path)

    new = sub.add_parser(
        "new-plugin",
        help="write a ready plugin project (entry point, config schema, device, conformance tests)",
        description="Write a plugin project providing one device: pip install -e it and `dpc "
        "plugins` lists it; its tests run dpc's conformance suite (docs/plugin-testing.md).",
    )
    new.add_argument("name", help="package, entry-point and device name, e.g. acme_tracker")
    new.add_argument(
        "--kind", required=True, choices=("tracker", "robot", "controller", "registrar")
    )
    new.add_argument(
        "--dir",
        dest="directory",
        type=Path,
        default=None,
        help="the project folder to create (default ./NAME); must be new or empty",
    )

    if with_plugins:
        _plugin_commands(sub)
    return p


def _plugin_commands(sub: argparse._SubParsersAction, warn: bool = True) -> None:
    """Let plugins add sub-commands (hook ``dpc_cli_commands``), plugin by plugin: one
    that raises loses its commands, the others keep theirs. ``warn``: name every
    plugin with a problem on stderr."""
    from dpc.manager import get_manager

    manager = get_manager()
    manager.call_each("dpc_cli_commands", subparsers=sub)
    if warn:
        _warn_problems(manager)


def _warn_problems(manager: PluginManager) -> None:
    """One warning line (and hint) on stderr per plugin problem of ``manager``."""
    for problem in manager.problems:
        print(f"dpc: warning: {problem}", file=sys.stderr)
        print(f"  hint: {problem.hint}", file=sys.stderr)


def _seed(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a whole number, got {text!r}") from None
    if value < 0:
        raise argparse.ArgumentTypeError(f"must be ≥ 0, got {value}")
    return value


def main(argv: Sequence[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    first = next((a for a in argv if not a.startswith("-")), None)
    # built-in commands (and bare --help) answer without importing any plugin
    parser = _parser(
        with_plugins=first is not None and first not in _COMMANDS, run_options=first == "run"
    )
    args = parser.parse_args(argv)
    if args.command is None:
        parser.print_help()
        return 0
    try:
        handler = getattr(args, "handler", None) or _COMMANDS[args.command]
        return int(handler(args) or 0)
    except DpcError as exc:
        print(f"dpc: error: {exc.message}", file=sys.stderr)
        if exc.hint:
            print(f"  hint: {exc.hint}", file=sys.stderr)
        return exc.exit_code
    except KeyboardInterrupt:
        print("dpc: interrupted", file=sys.stderr)
        return 130
    except BrokenPipeError:  # `dpc schema | head`: the reader left; not an error of ours
        sys.stderr.close()
        return 0


def _cmd_run(args: argparse.Namespace) -> int:
    from dpc.job import Job
    from dpc.manager import get_manager
    from dpc.recipe.loader import load_recipe
    from dpc.report import Progress

    _warn_problems(get_manager())
    loaded = load_recipe(args.recipe, args.overrides)
    out = args.out or Path("runs") / loaded.recipe.name / time.strftime("%Y%m%d-%H%M%S")
    if out.exists() and not out.is_dir():
        raise DpcError(f"--out {out}: exists and is not a directory", hint="give a directory path")
    progress = Progress(enabled=None if not args.quiet else False)
    seed = args.seed if args.seed is not None else loaded.recipe.seed
    print(f"dpc: running {loaded.recipe.name} (seed {seed}) → {out}", file=sys.stderr)
    job = Job(
        loaded, out, seed=args.seed, progress=progress, plots=not args.no_plots, options=vars(args)
    )
    try:
        outcome = job.run()
    except DpcError:
        raise
    except Exception as exc:
        print(f"dpc: internal error: {type(exc).__name__}: {exc}", file=sys.stderr)
        print(f"  the log and report so far are in {out}; please report this bug", file=sys.stderr)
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
        print(format_summary(load_report(out)))
    return outcome.exit_code


def _cmd_validate(args: argparse.Namespace) -> int:
    from dpc.manager import get_manager
    from dpc.recipe.loader import load_recipe
    from dpc.recipe.schema import step_kind

    _warn_problems(get_manager())
    loaded = load_recipe(args.recipe, args.overrides)
    r = loaded.recipe
    kinds = ", ".join(step_kind(s) for s in r.steps)
    print(
        f"{args.recipe}: ok — recipe {r.name!r}: tracker {r.devices.tracker.plugin}, robot "
        f"{r.devices.robot.plugin}, controller {r.controller.plugin}; part {loaded.part.name} with "
        f"{len(loaded.part.holes)} holes; {r.rounds} round(s); steps: {kinds}"
    )
    return 0


def _cmd_schema(args: argparse.Namespace) -> int:
    if args.markdown:
        from dpc.recipe.reference import recipe_reference_markdown

        text = recipe_reference_markdown().rstrip("\n")
    else:
        from dpc.recipe.loader import recipe_json_schema

        text = json.dumps(recipe_json_schema(), indent=2)
    if args.out:
        args.out.write_text(text + "\n")
        print(f"wrote {args.out}")
    else:
        print(text)
    return 0


def _cmd_plugins(args: argparse.Namespace) -> int:
    """The plugin table, commands, disabled plugins and problems (exit 2 if any); or
    a Markdown reference page."""
    from dpc.manager import KINDS, get_manager

    manager = get_manager()
    if args.config_markdown or args.index_markdown or args.hooks_markdown:
        return _plugins_markdown(args, manager)
    rows = []
    for kind in KINDS:
        for name, reg in sorted(manager.types(kind).items()):
            rows.append((kind, name, str(reg.provider), reg.type.description))
    width = [
        max([len(r[i]) for r in rows] + [len(h)]) for i, h in enumerate(("KIND", "NAME", "FROM"))
    ]
    print(f"{'KIND':<{width[0]}}  {'NAME':<{width[1]}}  {'FROM':<{width[2]}}  DESCRIPTION")
    for kind, name, prov, desc in rows:
        print(f"{kind:<{width[0]}}  {name:<{width[1]}}  {prov:<{width[2]}}  {desc}")
    parser = _parser(with_plugins=False)
    sub = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
    _plugin_commands(sub, warn=False)
    extra = [(a.dest, a.help or "") for a in sub._choices_actions if a.dest not in _COMMANDS]
    if extra:
        print("\ncommands added by plugins:")
        width = max(len(name) for name, _ in extra)
        for name, help_text in extra:
            print(f"  dpc {name:<{width}}  {help_text}")
    if manager.disabled:
        print(f"\ndisabled: {', '.join(manager.disabled)}")
    problems = manager.problems
    if problems:
        print(f"\nproblems ({len(problems)}):")
        for problem in problems:
            state = "not loaded" if problem.quarantined else "loaded"
            print(
                f"  {problem.plugin} ({problem.distribution}, module {problem.provider.module})"
                f" [{state}]: {problem.what}"
            )
            print(f"    hint: {problem.hint}")
        return 2
    return 0


def _plugins_markdown(args: argparse.Namespace, manager: PluginManager) -> int:
    """``dpc plugins --config-markdown / --index-markdown / --hooks-markdown``."""
    from dpc import docgen
    from dpc.hookref import hooks_reference_markdown

    if args.hooks_markdown:
        text = hooks_reference_markdown()
    elif args.index_markdown:
        text = docgen.index_markdown(manager)
    else:
        text = docgen.plugin_markdown(manager, args.config_markdown)
    text = text.rstrip("\n")
    if args.out:
        args.out.write_text(text + "\n", encoding="utf-8")
        print(f"wrote {args.out}")
    else:
        print(text)
    _warn_problems(manager)
    return 0


def _cmd_new_plugin(args: argparse.Namespace) -> int:
    from dpc.scaffold import ScaffoldError, check_name, new_plugin

    check_name(args.name)
    try:
        from dpc.manager import get_manager

        taken = args.name in get_manager().types(args.kind)
    except DpcError:  # a broken installed plugin must not stop the scaffold
        taken = False
    if taken:
        raise ScaffoldError(
            f"a {args.kind} named {args.name!r} is already installed (`dpc plugins`)",
            hint="device names are unique across plugins: pick another name",
        )
    made = new_plugin(args.name, args.kind, args.directory)
    print(f"wrote {args.kind} plugin {made.name} in {made.root}:")
    for rel in made.files:
        print(f"  {rel}")
    print(
        f"next: pip install -e {made.root}  &&  dpc plugins  &&  pytest {made.root}"
        "   (the conformance suite, docs/plugin-testing.md)"
    )
    return 0


def _cmd_report(args: argparse.Namespace) -> int:
    from dpc.report.summary import format_summary, load_report

    print(format_summary(load_report(args.directory)))
    return 0


_COMMANDS = {
    "run": _cmd_run,
    "validate": _cmd_validate,
    "schema": _cmd_schema,
    "plugins": _cmd_plugins,
    "report": _cmd_report,
    "new-plugin": _cmd_new_plugin,
}


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
