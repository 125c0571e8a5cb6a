"""``dpc emulate kuka-rsi``: run the emulated controller until it stops by itself
(``--duration``, ``--idle-timeout``) or Ctrl-C."""

from __future__ import annotations

import argparse

from dpc_robotlink.cli import run_standalone


def run_emulator(args: argparse.Namespace) -> int:
    from .config import RsiEmulatorConfig, RsiFaultSpec
    from .emulator import make_standalone

    return run_standalone(
        args,
        "kuka-rsi",
        make_standalone,
        RsiEmulatorConfig,
        RsiFaultSpec,
        {"timeout_packets": args.timeout_packets},
        sen_type=args.sen_type,
        correction_frame=args.correction_frame,
    )
