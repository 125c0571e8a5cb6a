"""The ``dpc`` command line.

Exit codes (:data:`EXIT_CODES`, printed by ``dpc --help``): 0 success; 2 invalid
input — recipe, config, plugin, command line, a run folder that is not one (nothing
ran; also ``dpc plugins`` when a plugin has a problem); 3 a model, part, frame or
TCP could not be located or taught; 4 device failure; 5 a hole was aborted by a safety rule; 6 the job ran but
a hole was not inserted or a path deviated from its tolerance; 130 interrupted (Ctrl-C), 143 terminated (SIGTERM), 129 hung
up (SIGHUP) — the robot stopped, the links closed and the report final in each case;
1 internal error (of dpc, or a
plugin's lifecycle hook raised). ``--debug`` (or ``DPC_DEBUG=1``) prints the
traceback behind an error, e.g. of a plugin's factory. A broken plugin does
not stop the others: ``dpc run`` / ``dpc validate`` warn, naming it, and go on
unless the recipe needs it. Heavy libraries are imported only by
the sub-commands (and plugins) that need them, so ``dpc --help`` answers at once.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING

from dpc import __version__
from dpc.errors import DpcError, UsageError
from dpc.outputs import new_run_folder, write_output
from dpc.signals import Terminated, terminate_on_signals

if TYPE_CHECKING:
    from dpc.manager import PluginManager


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


def _add_recipe_args(parser: argparse.ArgumentParser) -> None:
    """The recipe and its overrides, the same for ``run`` and ``validate``."""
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


def _exit_codes_text() -> str:
    return "exit codes: " + "; ".join(f"{code} {what}" for code, what in EXIT_CODES)


def _parser(
    manager: PluginManager | None = None,
    *,
    plugin_commands: bool = True,
    run_options: bool = False,
) -> argparse.ArgumentParser:
    """The parser of ``dpc``: with ``manager``, also the commands its plugins add
    (``plugin_commands``) and their options of ``dpc run`` (``run_options``)."""
    with_plugins = manager is not None and plugin_commands
    p = argparse.ArgumentParser(
        prog="dpc",
        description="Dynamic pose correction of industrial robots: run YAML recipes on real or "
        "simulated cells.",
        epilog=_exit_codes_text()
        + (
            ""
            if with_plugins
            else ". Plugins add more commands (emulators, recording, registration, stereo, "
            "fk): `dpc --help` lists them."
        ),
    )
    p.add_argument("--version", action="version", version=f"dpc {__version__}")
    p.add_argument(
        "--debug",
        action="store_true",
        help="print the traceback behind an error (also DPC_DEBUG=1), e.g. of a plugin's factory",
    )
    sub = p.add_subparsers(dest="command", metavar="COMMAND")

    run = sub.add_parser(
        "run",
        help="run a recipe and write a report",
        description="Run a recipe: build the devices, teach, correct and insert; write "
        "report.json, log.csv and plots to the output folder.",
        epilog=_exit_codes_text(),
    )
    _add_recipe_args(run)
    run.add_argument(
        "--seed", type=_seed, default=None, help="simulation seed ≥ 0 (overrides the recipe's)"
    )
    run.add_argument(
        "--out",
        type=Path,
        default=None,
        help="output folder for report.json, log.csv and plots/ (default runs/<recipe>/<time>)",
    )
    run.add_argument(
        "--quiet",
        action="store_true",
        help="print only warnings, errors, where the report is and the holes inserted",
    )
    run.add_argument("--no-plots", action="store_true", help="skip the PNG plots (faster)")
    if run_options and manager is not None:  # plugins' options; _cmd_run warns of their problems
        manager.call_each("dpc_run_options", parser=run)

    ide = sub.add_parser(
        "identify",
        help="measure how the cell's arm responds to DPM offsets (dead time, lag, mode)",
        description="Step the robot by small DPM offsets on each axis (x, y, z, w, p, r) at the "
        "origin of the recipe's first teach_uframe step (or where it stands), watch the tool with "
        "the tracker and fit dead time, servo lag, the dominant structural mode and the lost "
        "motion, cell-wide and per axis (docs/identify.md). Exit 3 when the steps are not seen "
        "or the fit is poor (nothing written).",
        epilog=_exit_codes_text(),
    )
    _add_recipe_args(ide)
    ide.add_argument("--seed", type=_seed, default=None, help="simulation seed ≥ 0")
    ide.add_argument("--json", action="store_true", help="print the result as JSON")
    ide.add_argument(
        "--out", type=Path, default=None, help="write the response file (JSON) for `response:`"
    )
    where = ide.add_mutually_exclusive_group()
    where.add_argument(
        "--here", action="store_true", help="step where the robot stands (no move first)"
    )
    where.add_argument(
        "--at",
        default=None,
        metavar="X,Y,Z,W,P,R",
        help="commanded tool pose in uframe to step at (mm, deg)",
    )
    ide.add_argument("--step-mm", type=float, default=0.3, help="linear step (mm; default 0.3)")
    ide.add_argument(
        "--step-deg", type=float, default=0.05, help="rotation step (deg; default 0.05)"
    )
    ide.add_argument("--axes", default="x,y,z,w,p,r", help="axes to step (default x,y,z,w,p,r)")

    val = sub.add_parser(
        "validate",
        help="check a recipe as a dry run: nothing moves",
        description="Check a recipe without running it: the schema, the part, every plugin "
        "config, the order of the steps, the pin against each hole, standoffs, the tolerance "
        "against the safety envelope; then build the devices in check mode (no connection) "
        "and check what they can see (tracker models, learned poses). Every problem is "
        "reported at once (exit 2).",
        epilog=_exit_codes_text(),
    )
    _add_recipe_args(val)
    val.add_argument(
        "--print-resolved",
        action="store_true",
        help="print the recipe as it will run (defaults, part file and overrides applied), as YAML",
    )
    val.add_argument(
        "--no-devices",
        action="store_true",
        help="check the recipe only; do not build the devices (faster: no simulator imported)",
    )

    sch = sub.add_parser(
        "schema",
        help="print the recipe JSON Schema (for editors), with every plugin's config",
        description="The JSON Schema of recipes: devices, controllers and registrars have "
        "the config schema of each installed plugin under its `plugin:` name, so an editor "
        "completes and checks plugin options.",
    )
    sch.add_argument("--out", type=Path, default=None, help="write to a file instead of stdout")
    sch.add_argument(
        "--markdown", action="store_true", help="the recipe reference as Markdown (docs/recipes.md)"
    )
    sch.add_argument(
        "--no-plugins",
        action="store_true",
        help="leave plugin configs free-form (the schema of the recipe format alone)",
    )

    plg = sub.add_parser(
        "plugins",
        help="list installed plugins, what they provide and their problems",
        description="List the installed plugins, their device types and commands, and the "
        "plugins that could not be used (exit 2 when there are any); or print a reference "
        "page in Markdown; or build a plugin's devices from their default configs (--check).",
    )
    docs = plg.add_mutually_exclusive_group()
    docs.add_argument(
        "--config-markdown",
        metavar="PLUGIN",
        help="the reference page of one plugin (its entry-point name, e.g. controllers, or "
        "a device name it provides, e.g. pid): device types, config fields, commands",
    )
    docs.add_argument(
        "--index-markdown",
        action="store_true",
        help="the index of the loaded plugins (docs/plugins/README.md)",
    )
    docs.add_argument(
        "--hooks-markdown", action="store_true", help="the hook reference (docs/hooks.md)"
    )
    docs.add_argument(
        "--check",
        metavar="PLUGIN",
        help="build every device of one plugin (entry-point or device name) from its default "
        "config in check mode (nothing connects); exit 2 if a factory raises",
    )
    plg.add_argument("--out", type=Path, default=None, help="write the page to a file")

    rep = sub.add_parser(
        "report",
        help="print the summary of a run, or compare two runs",
        description="The summary of a run (teach and registration results, one table per "
        "round, totals); with two folders, both runs side by side per hole.",
    )
    rep.add_argument(
        "directories",
        type=Path,
        nargs="+",
        metavar="RUN",
        help="a run's output folder (the one holding report.json); two to compare (A B)",
    )

    new = sub.add_parser(
        "new-plugin",
        help="write a ready plugin project (entry point, config schema, device or recipe step, "
        "conformance tests)",
        description="Write a plugin project providing one device or one recipe step: pip "
        "install -e it and `dpc plugins` lists it; its tests run dpc's conformance suite "
        "(docs/plugin-testing.md) — a step's also run the recipe it ships in the simulated cell "
        "(docs/plugins/writing-a-step.md).",
    )
    new.add_argument(
        "name", help="package, entry-point and device (or step) name, e.g. acme_tracker"
    )
    new.add_argument(
        "--kind",
        required=True,
        choices=("tracker", "robot", "controller", "registrar", "step"),
        help="what the plugin provides: a kind of device, or a recipe step",
    )
    new.add_argument(
        "--dir",
        dest="directory",
        type=Path,
        default=None,
        help="the project folder to create (default ./NAME); must be new or empty",
    )

    comp = sub.add_parser(
        "completion",
        help="print a shell completion script (bash or zsh)",
        description="Print a completion script for subcommands, options, plugin names and "
        "recipe keys. bash: `source <(dpc completion bash)`; zsh: `dpc completion zsh > "
        '"${fpath[1]}/_dpc"`.',
    )
    comp.add_argument("shell", choices=("bash", "zsh"), help="the shell to complete in")

    if with_plugins:
        assert manager is not None
        _plugin_commands(manager, sub)
    return p


def _plugin_commands(
    manager: PluginManager, sub: argparse._SubParsersAction, warn: bool = True
) -> None:
    """Let plugins add sub-commands (hook ``dpc_cli_commands``), plugin by plugin: one
    that raises loses its commands, the others keep theirs. ``warn``: name every
    plugin with a problem on stderr."""
    manager.call_each("dpc_cli_commands", subparsers=sub)
    if warn:
        _warn_problems(manager)


def _manager(args: argparse.Namespace) -> PluginManager:
    """The plugin manager of this command (``args.manager``), loaded on first use:
    built-in commands that need no plugin never load one."""
    if getattr(args, "manager", None) is None:
        from dpc.manager import load_manager

        args.manager = load_manager()
    return args.manager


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


def _debug(args: argparse.Namespace | None = None) -> bool:
    """``--debug`` or ``DPC_DEBUG=1``: print the tracebacks behind errors."""
    env = os.environ.get("DPC_DEBUG", "").strip().lower()
    return bool(getattr(args, "debug", False)) or env not in ("", "0", "false", "no")


def _print_traceback(exc: BaseException) -> None:
    import traceback

    print("dpc: traceback (--debug):", file=sys.stderr)
    traceback.print_exception(exc, file=sys.stderr)


def main(argv: Sequence[str] | None = None, manager: PluginManager | None = None) -> int:
    """``dpc ARGS``: the exit code. ``manager``: the plugins to use (default: the
    installed ones, loaded when the command needs them)."""
    argv = list(sys.argv[1:] if argv is None else argv)
    first = next((a for a in argv if not a.startswith("-")), None)
    # built-in commands answer without importing any plugin; `dpc --help` (and no
    # command) lists the plugins' commands too
    builtin = first in _COMMANDS
    if manager is None and (not builtin or first == "run"):
        from dpc.manager import load_manager

        manager = load_manager()
    parser = _parser(manager, plugin_commands=not builtin, run_options=first == "run")
    args = parser.parse_args(argv)
    args.manager = manager
    if args.command is None:
        parser.print_help()
        return 0
    try:
        with terminate_on_signals():
            handler = getattr(args, "handler", None) or _COMMANDS[args.command]
            return int(handler(args) or 0)
    except DpcError as exc:
        print(f"dpc: error: {exc.message}", file=sys.stderr)
        if exc.hint:
            print(f"  hint: {exc.hint}", file=sys.stderr)
        if _debug(args):
            _print_traceback(exc)
        elif exc.__cause__ is not None:
            print("  (--debug or DPC_DEBUG=1 shows the traceback)", file=sys.stderr)
        return exc.exit_code
    except Terminated as exc:
        print(f"dpc: {exc}", file=sys.stderr)
        return exc.exit_code
    except KeyboardInterrupt:
        print("dpc: interrupted (exit 130)", file=sys.stderr)
        return 130
    except BrokenPipeError:  # `dpc schema | head`: the reader left; not an error of ours
        sys.stderr.close()
        return 0


def _load(args: argparse.Namespace, defer_checks: bool = False):
    """The recipe of ``run``/``validate`` with its overlays and overrides; the notes
    of the overrides (a plugin's config dropped) on stderr."""
    from dpc.recipe.loader import load_recipe

    loaded = load_recipe(
        args.recipe,
        args.overrides,
        manager=_manager(args),
        set_files=args.set_files,
        defer_checks=defer_checks,
        allow_paths=args.allow_paths,
    )
    for note in loaded.notes:
        print(f"dpc: note: {note}", file=sys.stderr)
    return loaded


def _say(args: argparse.Namespace, text: str) -> None:
    """A line on stderr, unless ``--quiet``."""
    if not getattr(args, "quiet", False):
        print(text, file=sys.stderr)


def _cmd_run(args: argparse.Namespace) -> int:
    from dpc.job import Job
    from dpc.report import Progress

    manager = _manager(args)
    _warn_problems(manager)
    loaded = _load(args)
    if args.out is not None and args.out.exists() and not args.out.is_dir():
        raise UsageError(
            f"--out {args.out}: exists and is not a directory", hint="give a directory path"
        )
    out = args.out or new_run_folder(Path("runs"), loaded.recipe.name)
    progress = Progress(enabled=None if not args.quiet else False, quiet=args.quiet)
    seed = args.seed if args.seed is not None else loaded.recipe.seed
    _say(args, f"dpc: running {loaded.recipe.name} (seed {seed}) → {out}")
    job = Job(
        loaded,
        out,
        manager,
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
        if _debug(args):
            _print_traceback(exc)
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


def _cmd_validate(args: argparse.Namespace) -> int:
    from dpc.recipe.schema import step_kind

    manager = _manager(args)
    _warn_problems(manager)
    loaded = _load(args, defer_checks=not args.no_devices)
    checked = None
    if not args.no_devices:
        from dpc.dryrun import dry_run

        checked = dry_run(loaded, manager, fresh=args.fresh)
    if args.print_resolved:
        from dpc.recipe.resolved import resolved_yaml

        print(resolved_yaml(loaded).rstrip("\n"))
        return 0
    r = loaded.recipe
    kinds = ", ".join(step_kind(s) for s in r.steps)
    print(
        f"{args.recipe}: ok — recipe {r.name!r}: tracker {r.devices.tracker.plugin}, robot "
        f"{r.devices.robot.plugin}, controller {r.controller.plugin}; part {loaded.part.name} "
        f"(tracker model {r.models.part or 'not tracked'}) with {len(loaded.part.holes)} holes; "
        f"{r.rounds} round(s); steps: {kinds}"
    )
    if checked is not None:
        for note in checked.notes:
            print(f"  {note}")
        for warning in checked.warnings:
            print(f"dpc: warning: {warning}", file=sys.stderr)
        print("  devices built in check mode: nothing connected, nothing moved")
    return 0


def _cmd_schema(args: argparse.Namespace) -> int:
    if args.markdown:
        from dpc.recipe.reference import recipe_reference_markdown

        text = recipe_reference_markdown(_manager(args)).rstrip("\n")
    else:
        from dpc.recipe.loader import recipe_json_schema

        plugins = not args.no_plugins
        manager = _manager(args)
        if plugins:
            _warn_problems(manager)
        text = json.dumps(recipe_json_schema(manager, plugins=plugins), indent=2)
    if args.out:
        write_output(args.out, text + "\n")
        print(f"wrote {args.out}")
    else:
        print(text)
    return 0


def _cmd_plugins(args: argparse.Namespace) -> int:
    """The plugin table, commands, disabled plugins and problems (exit 2 if any); or
    a Markdown reference page."""
    from dpc.manager import KINDS

    manager = _manager(args)
    if args.check:
        return _plugins_check(args, manager)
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
    parser = _parser()
    sub = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
    _plugin_commands(manager, sub, warn=False)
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


def _plugins_check(args: argparse.Namespace, manager: PluginManager) -> int:
    """``dpc plugins --check NAME``: build each device of one plugin from its default
    config in check mode (nothing connects); 2 if a factory raises."""
    from dpc.docgen import plugin_of
    from dpc.plugincheck import check_plugin_devices

    plugin = plugin_of(manager, args.check)
    results = check_plugin_devices(manager, plugin)
    failed = 0
    for r in results:
        print(f"{r.kind:<10} {r.name:<12} {r.outcome}: {r.detail}")
        if r.outcome == "FAILED":
            failed += 1
            if r.error is not None and _debug(args):
                _print_traceback(r.error)
    if not results:
        print(f"plugin {plugin!r} registers no device type")
    _warn_problems(manager)
    if failed:
        print(
            f"dpc: error: {failed} device factor{'y' if failed == 1 else 'ies'} of plugin "
            f"{plugin!r} raised" + ("" if _debug(args) else " (--debug shows the tracebacks)"),
            file=sys.stderr,
        )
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
        write_output(args.out, text + "\n")
        print(f"wrote {args.out}")
    else:
        print(text)
    _warn_problems(manager)
    return 0


def _cmd_new_plugin(args: argparse.Namespace) -> int:
    from dpc.scaffold import ScaffoldError, check_name, new_plugin

    check_name(args.name)
    try:
        taken = args.name in _manager(args).types(args.kind)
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


def _cmd_report(args: argparse.Namespace) -> int:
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


def _cmd_completion(args: argparse.Namespace) -> int:
    from dpc.completion import completion_script

    manager = _manager(args)
    print(completion_script(_parser(manager), args.shell, manager))
    return 0


def _cmd_identify(args: argparse.Namespace) -> int:
    import math
    import os

    from dpc.errors import ConfigError
    from dpc.identify import AXES, StepPlan, format_identification, identify_recipe
    from dpc.response import save_response_file

    _warn_problems(_manager(args))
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
    loaded = _load(args)
    plan = StepPlan(step_mm=args.step_mm, step_deg=args.step_deg, axes=axes)
    result = identify_recipe(
        loaded,
        plan,
        manager=_manager(args),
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


_COMMANDS = {
    "run": _cmd_run,
    "identify": _cmd_identify,
    "validate": _cmd_validate,
    "schema": _cmd_schema,
    "plugins": _cmd_plugins,
    "report": _cmd_report,
    "new-plugin": _cmd_new_plugin,
    "completion": _cmd_completion,
}


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
