"""``dpc emulate abb-egm``: run the emulated controller until it stops by itself
(``--duration``, ``--idle-timeout``) or Ctrl-C."""

from __future__ import annotations

import argparse

from dpc_robotlink.cli import run_standalone


def run_emulator(args: argparse.Namespace) -> int:
    from .config import EgmEmulatorConfig, EgmFaultSpec
    from .emulator import make_standalone

    return run_standalone(
        args,
        "abb-egm",
        make_standalone,
        EgmEmulatorConfig,
        EgmFaultSpec,
        {
            "lp_filter_hz": args.lp_filter,
            "max_speed_deviation": args.max_speed_deviation,
            "ramp_in_s": args.ramp_in,
        },
    )
