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
unless the recipe needs it. Each built-in sub-command is a module of :mod:`dpc.commands`
(the registry :data:`dpc.commands.COMMANDS`), imported only when that command runs;
heavy libraries are imported only by the sub-commands (and plugins) that need them,
so ``dpc --help`` and a built-in command's ``--help`` answer at once.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Collection, Sequence
from typing import TYPE_CHECKING

from dpc import __version__
from dpc.commands import COMMANDS
from dpc.commands.common import EXIT_CODES, debug, exit_codes_text, print_traceback
from dpc.commands.common import warn_problems as _warn_problems
from dpc.errors import DpcError
from dpc.signals import Terminated, terminate_on_signals

if TYPE_CHECKING:
    from types import ModuleType

    from dpc.manager import PluginManager

__all__ = ["EXIT_CODES", "main"]


def _command(name: str) -> ModuleType:
    """The module of built-in command ``name`` (imported on first use)."""
    # __import__, not importlib.import_module: `python -X importtime` reports it
    return __import__(COMMANDS[name][0], fromlist=["run"])


def _parser(
    manager: PluginManager | None = None,
    *,
    plugin_commands: bool = True,
    run_options: bool = False,
    configure: Collection[str] | None = None,
) -> argparse.ArgumentParser:
    """The parser of ``dpc``: with ``manager``, also the commands its plugins add
    (``plugin_commands``) and their options of ``dpc run`` (``run_options``).
    ``configure``: the built-in commands whose arguments are added (their modules
    imported); the others get their one-line help only. None: all of them."""
    with_plugins = manager is not None and plugin_commands
    p = argparse.ArgumentParser(
        prog="dpc",
        description="Dynamic pose correction of industrial robots: run YAML recipes on real or "
        "simulated cells.",
        epilog=exit_codes_text()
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
    for name, (_module, help_text) in COMMANDS.items():
        parser = sub.add_parser(name, help=help_text)
        if configure is None or name in configure:
            _command(name).configure(parser)
            if name == "run" and run_options and manager is not None:
                # plugins' options; `dpc run` warns of their problems
                manager.call_each("dpc_run_options", parser=parser)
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


def main(argv: Sequence[str] | None = None, manager: PluginManager | None = None) -> int:
    """``dpc ARGS``: the exit code. ``manager``: the plugins to use (default: the
    installed ones, loaded when the command needs them)."""
    argv = list(sys.argv[1:] if argv is None else argv)
    first = next((a for a in argv if not a.startswith("-")), None)
    # built-in commands answer without importing any plugin, and import their own
    # module only; `dpc --help` (and no command) lists the plugins' commands too
    builtin = first in COMMANDS
    if manager is None and (not builtin or first == "run"):
        from dpc.manager import load_manager

        manager = load_manager()
    parser = _parser(
        manager,
        plugin_commands=not builtin,
        run_options=first == "run",
        configure=(first,) if builtin else (),
    )
    args = parser.parse_args(argv)
    args.manager = manager
    if args.command is None:
        parser.print_help()
        return 0
    try:
        with terminate_on_signals():
            handler = getattr(args, "handler", None) or _command(args.command).run
            return int(handler(args) or 0)
    except DpcError as exc:
        print(f"dpc: error: {exc.message}", file=sys.stderr)
        if exc.hint:
            print(f"  hint: {exc.hint}", file=sys.stderr)
        if debug(args):
            print_traceback(exc)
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


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
