"""What ``dpc emulate abb-egm`` and ``dpc emulate kuka-rsi`` share (beside dpc's
``dpc.emulate.emulate_subparsers`` group): the common options, ``--fault KIND[@N][:SECONDS]`` and ``--robot KEY=VALUE``."""

from __future__ import annotations

import argparse
import re
from typing import Any

from dpc.emulate import serve_until_stopped, set_realtime
from dpc.errors import ConfigError
from dpc.net import port_number

_FAULT = re.compile(r"^(?P<kind>[a-z_]+)(?:@(?P<after>\d+))?(?::(?P<duration>[0-9.]+))?$")


def add_common_options(
    p: argparse.ArgumentParser, *, port: int, sensor_port: int, sensor_port_is: str, faults: str
) -> None:
    """Options every robot emulator has; ``sensor_port_is``: what the vendor calls the
    UDP port of the PC the robot streams to."""
    p.add_argument(
        "--host", default="127.0.0.1", help="loopback address to bind (default 127.0.0.1)"
    )
    p.add_argument(
        "--command-port",
        type=port_number,
        default=port,
        help=f"TCP port of the command channel (0: any free port; default {port})",
    )
    p.add_argument(
        "--sensor-port",
        type=port_number,
        default=sensor_port,
        help=f"UDP port of the PC the robot sends to ({sensor_port_is}; default {sensor_port})",
    )
    p.add_argument(
        "--seed", type=int, default=1, help="seed of the simulated arm's kinematic errors"
    )
    p.add_argument(
        "--duration", type=float, default=3600.0, help="stop after this many seconds (default 3600)"
    )
    p.add_argument(
        "--idle-timeout",
        type=float,
        default=600.0,
        help="stop after this many seconds without a command connection (default 600)",
    )
    p.add_argument(
        "--robot",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="simulated arm option, e.g. --robot jog_s=0.5 (repeatable)",
    )
    p.add_argument(
        "--dynamics",
        default=None,
        metavar="PRESET|MAPPING",
        help="the simulated arm's response: ideal (default), nominal, pessimistic, or a YAML mapping",
    )
    p.add_argument(
        "--fault",
        action="append",
        default=[],
        metavar="KIND[@N][:SECONDS]",
        help=f"inject a fault at the N-th cycle of the correction mode (default 1): {faults} (repeatable)",
    )
    p.add_argument(
        "--realtime",
        action="store_true",
        help="real-time scheduling (SCHED_FIFO) if permitted, else a higher priority",
    )
    p.add_argument(
        "--stats-json", default=None, metavar="PATH", help="write cycle statistics to PATH (JSON)"
    )


def parse_fault(text: str, spec_type: Any) -> Any:
    """``KIND[@N][:SECONDS]`` as a fault spec of ``spec_type`` (fields kind, after, duration_s)."""
    from pydantic import ValidationError

    m = _FAULT.match(text.strip())
    if not m:
        raise ConfigError(f"--fault {text!r}: expected KIND[@N][:SECONDS], e.g. stall@5:0.2")
    fields: dict[str, Any] = {"kind": m.group("kind")}
    if m.group("after"):
        fields["after"] = int(m.group("after"))
    if m.group("duration"):
        fields["duration_s"] = float(m.group("duration"))
    try:
        return spec_type(**fields)
    except ValidationError as exc:
        raise ConfigError(f"--fault {text!r}: {exc.errors()[0]['msg']}") from None


def robot_options(args: argparse.Namespace) -> dict[str, Any]:
    """``--robot KEY=VALUE`` and ``--dynamics`` as the simulated arm's options."""
    import yaml

    out: dict[str, Any] = {}
    for item in args.robot:
        key, sep, value = item.partition("=")
        if not sep or not key.strip():
            raise ConfigError(f"--robot {item!r}: expected KEY=VALUE")
        out[key.strip()] = yaml.safe_load(value)
    if args.dynamics is not None:
        out["dynamics"] = yaml.safe_load(args.dynamics)
    return out


def check_loopback(host: str) -> None:
    from dpc.net import is_loopback

    if not is_loopback(host):
        raise ConfigError(
            f"--host {host}: the emulator binds loopback addresses only", hint="use 127.0.0.1"
        )


def emulator_config(
    config_type: Any, args: argparse.Namespace, spec_type: Any, **fields: Any
) -> Any:
    """The emulator config from the command line (a ConfigError naming the option when wrong)."""
    from dpc_sim.robot import SimRobotConfig
    from pydantic import ValidationError

    faults = [parse_fault(f, spec_type) for f in args.fault]
    robot = robot_options(args)
    for what, build in (
        ("--robot", lambda: SimRobotConfig(**robot)),
        ("emulator option", lambda: config_type(robot=robot, faults=faults, **fields)),
    ):
        try:
            config = build()
        except ValidationError as exc:
            first = exc.errors()[0]
            where = ".".join(str(p) for p in first["loc"])
            raise ConfigError(f"{what} {where}: {first['msg']}") from None
    return config


def run_standalone(
    args: argparse.Namespace,
    label: str,
    make_standalone: Any,
    config_type: Any,
    spec_type: Any,
    config_fields: dict[str, Any],
    **emulator_options: Any,
) -> int:
    """``dpc emulate LABEL``: the emulator config from the command line (``config_fields``
    from the vendor's own options), the emulator around a standalone arm
    (``make_standalone(config, seed=…, host=…, command_port=…, sensor_port=…, …)``), served."""
    check_loopback(args.host)
    config = emulator_config(config_type, args, spec_type, **config_fields)
    emulator = make_standalone(
        config,
        seed=args.seed,
        host=args.host,
        command_port=args.command_port,
        sensor_port=args.sensor_port,
        idle_timeout_s=args.idle_timeout,
        max_runtime_s=args.duration,
        **emulator_options,
    )
    return serve(emulator, args, label)


def serve(emulator: Any, args: argparse.Namespace, label: str) -> int:
    """Run a built emulator until it stops by itself or Ctrl-C; print where it listens
    (the first line of stdout, which scripts wait for) and its statistics."""
    import json
    import logging
    import sys

    logging.basicConfig(
        level=logging.INFO, format="%(asctime)s %(name)s: %(message)s", stream=sys.stderr
    )
    print(f"scheduling: {set_realtime() if args.realtime else 'normal'}", file=sys.stderr)
    emulator.start()
    print(
        f"{label} emulator: commands on {emulator.host}:{emulator.command_port}, stream to "
        f"{emulator.sensor[0]}:{emulator.sensor[1]} every {emulator.cycle_s * 1e3:g} ms from "
        f"{emulator.stream_address[0]}:{emulator.stream_address[1]}; Ctrl-C stops it",
        flush=True,
    )
    ran_s = serve_until_stopped(emulator)
    stats = emulator.cycle_stats()
    if args.stats_json:
        payload = {
            "cycles": stats,
            "rejected": emulator.rejected,
            "events": list(emulator.events),
            "late_at": list(getattr(emulator, "late_at", ())),
            "overrun_at": list(emulator.overrun_at),
        }
        with open(args.stats_json, "w", encoding="utf-8") as f:
            json.dump(payload, f, indent=2)
    print(f"ran {ran_s:.1f} s; {int(stats['cycles'])} cycles; {json.dumps(stats)}")
    return 0
