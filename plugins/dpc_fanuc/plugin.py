"""The ``fanuc_dpm`` robot (a Fanuc R-30iA/B with Dynamic Path Modification behind the
dpc KAREL server) and ``dpc emulate fanuc-dpm`` (a loopback emulator of that
controller around the simulated M-20iA). Registered through the ``dpc``
entry-point group like any third-party plugin.

Only the config schemas are imported here; the client, the emulator (numpy, the
simulated robot) load when a recipe uses the robot or the command runs.
"""

from __future__ import annotations

import argparse
import logging
from typing import Any

from dpc.emulate import emulate_subparsers
from dpc.net import port_number
from dpc.plugin import RobotType, hookimpl

from .config import FanucDpmConfig

log = logging.getLogger("dpc.fanuc")


def _make_robot(config: FanucDpmConfig, context: Any) -> Any:
    from dpc.errors import ConfigError

    from .client import EmulatedFanucDpmRobot, FanucDpmRobot

    if getattr(context.clock, "simulated", False):
        raise ConfigError(
            "robot fanuc_dpm talks to a controller in real time: the recipe needs `clock: real`",
            hint="set `clock: real` (or use the `sim` robot in simulated time)",
        )
    if config.emulator is None or getattr(context, "check", False):
        # a dry run (dpc validate) builds the client only: nothing listens, nothing moves
        return FanucDpmRobot(config, context.clock, log=context.log)
    from .emulator import start_in_process

    emulator = start_in_process(config.emulator, context)
    try:
        return EmulatedFanucDpmRobot(
            config,
            context.clock,
            host="127.0.0.1",
            port=emulator.port,
            emulator=emulator,
            log=context.log,
        )
    except BaseException:
        emulator.stop()
        raise


@hookimpl
def dpc_robots() -> list[RobotType]:
    return [
        RobotType(
            name="fanuc_dpm",
            factory=_make_robot,
            config=FanucDpmConfig,
            description="Fanuc R-30iA/B with DPM (stationary tracking) via the dpc KAREL server over TCP; "
            "`emulator:` runs it against a loopback emulator",
        )
    ]


# --- dpc emulate fanuc-dpm --------------------------------------------------------------


@hookimpl
def dpc_cli_commands(subparsers: Any) -> None:
    sub = emulate_subparsers(subparsers)
    p = sub.add_parser(
        "fanuc-dpm",
        help="emulate a Fanuc controller running the dpc KAREL server (loopback only)",
        description="A Fanuc controller with DPM and the dpc KAREL server, emulated around the simulated "
        "M-20iA in real time (8 ms ITP, $INI_OFS mailbox, stationary tracking, DO[1], the sync signal). "
        "Point a recipe's `robot: {plugin: fanuc_dpm, config: {port: P}}` at it.",
    )
    p.add_argument(
        "--port",
        type=port_number,
        default=59002,
        help="TCP port 0..65535 (0: any free port; default 59002)",
    )
    p.add_argument(
        "--host", default="127.0.0.1", help="loopback address to bind (default 127.0.0.1)"
    )
    p.add_argument(
        "--seed", type=int, default=1, help="seed of the simulated robot's kinematic errors"
    )
    p.add_argument(
        "--duration", type=float, default=3600.0, help="stop after this many seconds (default 3600)"
    )
    p.add_argument(
        "--idle-timeout",
        type=float,
        default=600.0,
        help="stop after this many seconds without a connection (default 600)",
    )
    p.add_argument(
        "--max-offset-mm", type=float, default=10.0, help="controller limit of one offset (mm)"
    )
    p.add_argument(
        "--max-offset-deg", type=float, default=2.5, help="controller limit of one offset (deg)"
    )
    p.add_argument(
        "--robot",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="simulated robot option, e.g. --robot jog_s=0.5 (repeatable)",
    )
    p.add_argument(
        "--dynamics",
        default=None,
        metavar="PRESET|MAPPING",
        help="the simulated arm's response (the sim robot's dynamics): ideal (default), nominal, "
        "pessimistic, or a YAML mapping, e.g. '{preset: nominal, backlash_mm: 0}'",
    )
    p.add_argument(
        "--fault",
        action="append",
        default=[],
        metavar="KIND[@N][:SECONDS]",
        help="inject a fault at the N-th OFFSET command (default 1): drop, stall, corrupt, garbage, "
        "short, oversized, alarm, version, seq_gap; e.g. --fault stall@5:0.2 (repeatable)",
    )
    p.add_argument(
        "--realtime",
        action="store_true",
        help="run with real-time scheduling (SCHED_FIFO) if permitted, else a higher priority",
    )
    p.add_argument(
        "--stats-json",
        default=None,
        metavar="PATH",
        help="write ITP timing and connection statistics to PATH (JSON) when stopping",
    )
    p.set_defaults(handler=_cmd_emulate)


def _cmd_emulate(args: argparse.Namespace) -> int:
    from .cli import run_emulator

    return run_emulator(args)
