"""``dpc completion SHELL``: a completion script for bash or zsh."""

from __future__ import annotations

import argparse

from dpc.commands.common import manager


def configure(parser: argparse.ArgumentParser) -> None:
    """The description and arguments of ``dpc completion``."""
    parser.description = (
        "Print a completion script for subcommands, options, plugin names and "
        "recipe keys. bash: `source <(dpc completion bash)`; zsh: `dpc completion zsh > "
        '"${fpath[1]}/_dpc"`.'
    )
    parser.add_argument("shell", choices=("bash", "zsh"), help="the shell to complete in")


def run(args: argparse.Namespace) -> int:
    from dpc.cli import _parser
    from dpc.completion import completion_script

    found = manager(args)
    print(completion_script(_parser(found), args.shell, found))
    return 0
