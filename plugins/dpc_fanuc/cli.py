"""``dpc emulate fanuc-dpm``: run the emulated controller until it stops by itself
(``--duration``, ``--idle-timeout``) or Ctrl-C."""

from __future__ import annotations

import argparse
import json
import logging
import re
import sys
from typing import Any

from dpc.emulate import serve_until_stopped, set_realtime
from dpc.errors import ConfigError

_FAULT = re.compile(r"^(?P<kind>[a-z_]+)(?:@(?P<after>\d+))?(?::(?P<duration>[0-9.]+))?$")


def parse_fault(text: str) -> Any:
    from pydantic import ValidationError

    from .config import FaultSpec

    m = _FAULT.match(text.strip())
    if not m:
        raise ConfigError(f"--fault {text!r}: expected KIND[@N][:SECONDS], e.g. stall@5:0.2")
    fields: dict[str, Any] = {"kind": m.group("kind")}
    if m.group("after"):
        fields["after"] = int(m.group("after"))
    if m.group("duration"):
        fields["duration_s"] = float(m.group("duration"))
    try:
        return FaultSpec(**fields)
    except ValidationError as exc:
        raise ConfigError(f"--fault {text!r}: {exc.errors()[0]['msg']}") from None


def _robot_options(items: list[str]) -> dict[str, Any]:
    import yaml  # here, not at the top: `dpc --help` imports this module

    out: dict[str, Any] = {}
    for item in items:
        key, sep, value = item.partition("=")
        if not sep or not key.strip():
            raise ConfigError(f"--robot {item!r}: expected KEY=VALUE")
        out[key.strip()] = yaml.safe_load(value)
    return out


def run_emulator(args: argparse.Namespace) -> int:
    from pydantic import ValidationError

    from dpc.net import is_loopback

    from .emulator import make_standalone

    if not is_loopback(args.host):
        raise ConfigError(
            f"--host {args.host}: the emulator binds loopback addresses only", hint="use 127.0.0.1"
        )
    faults = [parse_fault(f) for f in args.fault]
    robot = _robot_options(args.robot)
    if args.dynamics is not None:
        import yaml

        robot["dynamics"] = yaml.safe_load(args.dynamics)
    logging.basicConfig(
        level=logging.INFO, format="%(asctime)s %(name)s: %(message)s", stream=sys.stderr
    )
    try:
        emulator = make_standalone(
            seed=args.seed,
            robot=robot,
            host=args.host,
            port=args.port,
            max_offset_mm=args.max_offset_mm,
            max_offset_deg=args.max_offset_deg,
            faults=faults,
            idle_timeout_s=args.idle_timeout,
            max_runtime_s=args.duration,
        )
    except ValidationError as exc:
        first = exc.errors()[0]
        where = ".".join(str(p) for p in first["loc"])
        raise ConfigError(f"--robot: {where + ': ' if where else ''}{first['msg']}") from None
    if args.realtime:
        print(f"scheduling: {set_realtime()}", file=sys.stderr)
    emulator.start()
    print(
        f"fanuc-dpm emulator on {emulator.host}:{emulator.port} (protocol v1, ITP {emulator.itp_s * 1e3:g} ms); "
        "Ctrl-C stops it",
        flush=True,
    )
    ran_s = serve_until_stopped(emulator)
    stats = emulator.itp_stats()
    if args.stats_json:
        payload = {
            "itp": stats,
            "connections": emulator.connections,
            "commands": len(emulator.rx_log),
            "mailbox_writes": emulator.mailbox_writes,
            "mailbox_consumed": emulator.mailbox_consumed,
        }
        with open(args.stats_json, "w", encoding="utf-8") as f:
            json.dump(payload, f, indent=2)
    if "jitter_p99_ms" in stats:
        print(
            f"ran {ran_s:.1f} s, {emulator.connections} connection(s); ITP period "
            f"{stats['period_mean_ms']:.3f} ms mean, jitter p99 {stats['jitter_p99_ms']:.3f} ms"
        )
    return 0
