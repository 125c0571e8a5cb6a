"""``dpc plugins``: the installed plugins, what they provide and their problems; a
reference page in Markdown; or a plugin's devices built from their default configs."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import TYPE_CHECKING

from dpc.commands.common import debug, manager, print_traceback, warn_problems

if TYPE_CHECKING:
    from dpc.manager import PluginManager


def configure(parser: argparse.ArgumentParser) -> None:
    """The description and arguments of ``dpc plugins``."""
    parser.description = (
        "List the installed plugins, their device types and commands, and the "
        "plugins that could not be used (exit 2 when there are any); or print a reference "
        "page in Markdown; or build a plugin's devices from their default configs (--check)."
    )
    docs = parser.add_mutually_exclusive_group()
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
    parser.add_argument("--out", type=Path, default=None, help="write the page to a file")


def run(args: argparse.Namespace) -> int:
    """The plugin table, commands, disabled plugins and problems (exit 2 if any); or
    a Markdown reference page."""
    from dpc.cli import _parser, _plugin_commands
    from dpc.commands import COMMANDS
    from dpc.manager import KINDS

    found = manager(args)
    if args.check:
        return _check(args, found)
    if args.config_markdown or args.index_markdown or args.hooks_markdown:
        return _markdown(args, found)
    rows = []
    for kind in KINDS:
        for name, reg in sorted(found.types(kind).items()):
            rows.append((kind, name, str(reg.provider), reg.type.description))
    width = [
        max([len(r[i]) for r in rows] + [len(h)]) for i, h in enumerate(("KIND", "NAME", "FROM"))
    ]
    print(f"{'KIND':<{width[0]}}  {'NAME':<{width[1]}}  {'FROM':<{width[2]}}  DESCRIPTION")
    for kind, name, prov, desc in rows:
        print(f"{kind:<{width[0]}}  {name:<{width[1]}}  {prov:<{width[2]}}  {desc}")
    parser = _parser(configure=())
    sub = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
    _plugin_commands(found, sub, warn=False)
    extra = [(a.dest, a.help or "") for a in sub._choices_actions if a.dest not in COMMANDS]
    if extra:
        print("\ncommands added by plugins:")
        width = max(len(name) for name, _ in extra)
        for name, help_text in extra:
            print(f"  dpc {name:<{width}}  {help_text}")
    if found.disabled:
        print(f"\ndisabled: {', '.join(found.disabled)}")
    problems = found.problems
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


def _check(args: argparse.Namespace, found: PluginManager) -> int:
    """``dpc plugins --check NAME``: build each device of one plugin from its default
    config in check mode (nothing connects); 2 if a factory raises."""
    from dpc.docgen import plugin_of
    from dpc.plugincheck import check_plugin_devices

    plugin = plugin_of(found, args.check)
    results = check_plugin_devices(found, plugin)
    failed = 0
    for r in results:
        print(f"{r.kind:<10} {r.name:<12} {r.outcome}: {r.detail}")
        if r.outcome == "FAILED":
            failed += 1
            if r.error is not None and debug(args):
                print_traceback(r.error)
    if not results:
        print(f"plugin {plugin!r} registers no device type")
    warn_problems(found)
    if failed:
        print(
            f"dpc: error: {failed} device factor{'y' if failed == 1 else 'ies'} of plugin "
            f"{plugin!r} raised" + ("" if debug(args) else " (--debug shows the tracebacks)"),
            file=sys.stderr,
        )
        return 2
    return 0


def _markdown(args: argparse.Namespace, found: PluginManager) -> int:
    """``dpc plugins --config-markdown / --index-markdown / --hooks-markdown``."""
    from dpc import docgen
    from dpc.hookref import hooks_reference_markdown
    from dpc.outputs import write_output

    if args.hooks_markdown:
        text = hooks_reference_markdown()
    elif args.index_markdown:
        text = docgen.index_markdown(found)
    else:
        text = docgen.plugin_markdown(found, args.config_markdown)
    text = text.rstrip("\n")
    if args.out:
        write_output(args.out, text + "\n")
        print(f"wrote {args.out}")
    else:
        print(text)
    warn_problems(found)
    return 0
