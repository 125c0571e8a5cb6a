"""dpc's built-in sub-commands, one module each, imported only when that command runs.

:data:`COMMANDS` is the registry ``dpc`` builds its parser from: command name →
(module, one-line help). ``dpc --help`` needs only the help lines, so it imports none
of these modules; ``dpc run ...`` imports :mod:`dpc.commands.run` alone. Each module
has ``configure(parser)`` (its description, epilog and arguments) and ``run(args)``
(the exit code); heavy libraries are imported inside ``run``. Plugins add commands of
their own through hook ``dpc_cli_commands``.
"""

from __future__ import annotations

COMMANDS: dict[str, tuple[str, str]] = {
    "run": ("dpc.commands.run", "run a recipe and write a report"),
    "identify": (
        "dpc.commands.identify",
        "measure how the cell's arm responds to DPM offsets (dead time, lag, mode)",
    ),
    "validate": ("dpc.commands.validate", "check a recipe as a dry run: nothing moves"),
    "schema": (
        "dpc.commands.schema",
        "print the recipe JSON Schema (for editors), with every plugin's config",
    ),
    "plugins": (
        "dpc.commands.plugins",
        "list installed plugins, what they provide and their problems",
    ),
    "report": ("dpc.commands.report", "print the summary of a run, or compare two runs"),
    "new-plugin": (
        "dpc.commands.new_plugin",
        "write a ready plugin project (entry point, config schema, device or recipe step, "
        "conformance tests)",
    ),
    "completion": (
        "dpc.commands.completion",
        "print a shell completion script (bash or zsh)",
    ),
}
"""Built-in command name → (module with ``configure`` and ``run``, one-line help)."""

__all__ = ["COMMANDS"]
