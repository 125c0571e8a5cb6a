"""The ``abb_egm`` robot (an ABB IRC5/OmniCore with Externally Guided Motion behind the
dpc RAPID module) and ``dpc emulate abb-egm`` (a loopback emulator of that controller
around the simulated arm). Registered through the ``dpc`` entry-point group like any
third-party plugin. Only the config schemas are imported here (protobuf and the
message definitions load when a recipe uses the robot)."""

from __future__ import annotations

import argparse
from typing import Any

from dpc.plugin import RobotType, hookimpl

from .config import AbbEgmConfig


def _make_robot(config: AbbEgmConfig, context: Any) -> Any:
    from dpc_robotlink.streaming import make_streaming_robot

    from .path import AbbEgmPathRobot

    def start(robot: Any) -> Any:
        from .emulator import start_in_process

        return start_in_process(config.emulator, context, sensor=robot.egm_address)

    return make_streaming_robot(AbbEgmPathRobot, config, context, start)


@hookimpl
def dpc_robots() -> list[RobotType]:
    return [
        RobotType(
            name="abb_egm",
            factory=_make_robot,
            config=AbbEgmConfig,
            description="ABB IRC5/OmniCore with EGM pose guidance in the work object (UDP protobuf, 250 Hz) "
            "and the dpc RAPID socket server; `emulator:` runs it against a loopback emulator",
        )
    ]


@hookimpl
def dpc_cli_commands(subparsers: Any) -> None:
    from dpc_robotlink.cli import add_common_options

    from dpc.emulate import emulate_subparsers

    sub = emulate_subparsers(subparsers)
    p = sub.add_parser(
        "abb-egm",
        help="emulate an ABB controller with EGM and the dpc RAPID module (loopback only)",
        description="An IRC5 with Externally Guided Motion and the dpc RAPID module, emulated around the "
        "simulated arm in real time: the 4 ms EGM cycle, EgmRobot/EgmSensor protobuf, the low-pass "
        "filter, ramp-in, convergence and the max speed deviation. Point a recipe's `robot: {plugin: "
        "abb_egm, config: {command_host: 127.0.0.1, robot_address: 127.0.0.1, egm_host: 127.0.0.1}}` at it.",
    )
    add_common_options(
        p,
        port=1025,
        sensor_port=6510,
        sensor_port_is="the UCdevice's RemotePortNumber",
        faults="drop, stall, garbage, seq_backwards, stop, foreign",
    )
    p.add_argument("--lp-filter", type=float, default=20.0, help="EGMActPose \\LpFilter (Hz)")
    p.add_argument(
        "--max-speed-deviation",
        type=float,
        default=25.0,
        help="EGMActPose \\MaxSpeedDeviation (mm/s)",
    )
    p.add_argument("--ramp-in", type=float, default=0.05, help="EGMRunPose \\RampInTime (s)")
    p.set_defaults(handler=_cmd_emulate)


def _cmd_emulate(args: argparse.Namespace) -> int:
    from .cli import run_emulator

    return run_emulator(args)
