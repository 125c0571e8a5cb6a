"""The ``kuka_rsi`` robot (a KUKA KR C4/C5 with RobotSensorInterface behind the dpc KRL
program) and ``dpc emulate kuka-rsi`` (a loopback emulator of that controller around
the simulated arm). Registered through the ``dpc`` entry-point group like any
third-party plugin. Only the config schemas are imported here."""

from __future__ import annotations

import argparse
import logging
from typing import Any

from dpc.plugin import RobotType, hookimpl

from .config import KukaRsiConfig

log = logging.getLogger("dpc.kuka")


def _make_robot(config: KukaRsiConfig, context: Any) -> Any:
    from dpc_robotlink.streaming import make_streaming_robot

    from .path import EmulatedKukaRsiPathRobot, KukaRsiPathRobot

    def start(robot: Any) -> Any:
        from .emulator import start_in_process

        return start_in_process(
            config.emulator,
            context,
            sensor=robot.rsi_address,
            sen_type=config.sen_type,
            correction_frame=config.correction_frame,
        )

    client = KukaRsiPathRobot if config.emulator is None else EmulatedKukaRsiPathRobot
    return make_streaming_robot(client, config, context, start)


@hookimpl
def dpc_robots() -> list[RobotType]:
    return [
        RobotType(
            name="kuka_rsi",
            factory=_make_robot,
            config=KukaRsiConfig,
            description="KUKA KR C4/C5 with RSI (UDP XML, 4 ms IPOC) and the dpc KRL program (EKI "
            "command channel); `emulator:` runs it against a loopback emulator",
        )
    ]


@hookimpl
def dpc_cli_commands(subparsers: Any) -> None:
    from dpc_robotlink.cli import add_common_options

    from dpc.emulate import emulate_subparsers

    sub = emulate_subparsers(subparsers)
    p = sub.add_parser(
        "kuka-rsi",
        help="emulate a KUKA controller with RSI and the dpc KRL program (loopback only)",
        description="A KR C4 with RobotSensorInterface and the dpc KRL program, emulated around the "
        "simulated arm in real time: the 4 ms IPOC clock, <Rob>/<Sen> XML, the late-packet counter that "
        "stops the robot (RSITimeout), POSCORR limits. Point a recipe's `robot: {plugin: kuka_rsi, "
        "config: {command_host: 127.0.0.1, robot_address: 127.0.0.1, rsi_host: 127.0.0.1}}` at it.",
    )
    add_common_options(
        p,
        port=54600,
        sensor_port=49152,
        sensor_port_is="the config XML's PORT",
        faults="drop, stall, garbage, ipoc_backwards, late, stop, foreign",
    )
    p.add_argument("--sen-type", default="ImFree", help="the config XML's SENTYPE (default ImFree)")
    p.add_argument(
        "--correction-frame", choices=("BASE", "TOOL"), default="BASE", help="POSCORR RefCorrSys"
    )
    p.add_argument(
        "--timeout-packets",
        type=int,
        default=100,
        help="the ETHERNET object's Timeout (late cycles)",
    )
    p.set_defaults(handler=_cmd_emulate)


def _cmd_emulate(args: argparse.Namespace) -> int:
    from .cli import run_emulator

    return run_emulator(args)
