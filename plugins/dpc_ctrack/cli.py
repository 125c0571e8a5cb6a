"""``dpc record``, ``dpc emulate ctrack`` and ``dpc noise``: the command handlers.
Everything heavy is imported inside the handlers."""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path
from typing import Any

from dpc.emulate import emulate_subparsers
from dpc.errors import ConfigError, DeviceError, TrackingLost, UsageError
from dpc.net import is_loopback, port_number

# -- parsers ------------------------------------------------------------------------------


def add_commands(subparsers: Any) -> None:
    rec = subparsers.add_parser(
        "record",
        help="record a tracker's frames to a self-describing JSONL file",
        description="Record the frames of a tracker (any tracker plugin; every frame of a ctrack stream, "
        "with targets and residuals) to a JSONL recording: a header line (models, units, rate), then one line per frame.",
    )
    rec.add_argument(
        "--tracker",
        default=None,
        help="tracker plugin name (e.g. ctrack, sim); default: the recipe's, else ctrack",
    )
    rec.add_argument(
        "--recipe",
        type=Path,
        default=None,
        help="take the tracker (and robot, part, clock) from a recipe",
    )
    rec.add_argument(
        "--set",
        dest="overrides",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="tracker config value, e.g. --set port=5757 or --set replay.path=x.csv (repeatable)",
    )
    rec.add_argument("--config", type=Path, default=None, help="tracker config as a YAML file")
    rec.add_argument(
        "--part", type=Path, default=None, help="part description YAML (trackers that need one)"
    )
    rec.add_argument(
        "--clock",
        choices=("real", "simulated"),
        default=None,
        help="default: the recipe's, else real",
    )
    rec.add_argument("--frames", type=int, default=None, help="stop after this many frames")
    rec.add_argument(
        "--duration", type=float, default=None, help="stop after this many seconds (clock time)"
    )
    rec.add_argument(
        "--timeout", type=float, default=2.0, help="give up when no frame comes for this long (s)"
    )
    rec.add_argument("--seed", type=int, default=0, help="simulation seed")
    rec.add_argument("--out", type=Path, required=True, help="the recording to write (.jsonl)")
    rec.set_defaults(handler=cmd_record)

    emulate = emulate_subparsers(subparsers)
    emu = emulate.add_parser(
        "ctrack",
        help="stream the simulated cell as a C-Track bridge would (dpc-ctrack/1 over TCP)",
        description="A C-Track emulator: the simulated cell (sim robot holding the tool over a hole of the cube) "
        "seen at 29 Hz with the static noise of thesis §3.4, served over TCP. Stops by itself after --duration.",
    )
    emu.add_argument(
        "--host",
        default="127.0.0.1",
        help="address to bind (default 127.0.0.1; loopback only unless --allow-remote)",
    )
    emu.add_argument(
        "--allow-remote",
        action="store_true",
        help="allow a non-loopback --host (the emulator then serves the network: a trusted one only)",
    )
    emu.add_argument(
        "--port",
        type=port_number,
        default=5757,
        help="TCP port 0..65535 (0: any free port; the port is printed)",
    )
    emu.add_argument(
        "--duration", type=float, default=600.0, help="stop after this many seconds (default 600)"
    )
    emu.add_argument("--frames", type=int, default=None, help="stop after this many frames")
    emu.add_argument("--rate", type=float, default=None, help="frame rate (Hz; default 29)")
    emu.add_argument("--seed", type=int, default=0, help="noise seed")
    emu.add_argument(
        "--config",
        type=Path,
        default=None,
        help="emulator config YAML (see dpc_ctrack.config.EmulatorConfig)",
    )
    emu.add_argument(
        "--set",
        dest="overrides",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="emulator config value, e.g. --set noise_scale=0 or --set sensor_motion.drift_mm_s=[0.1,0,0]",
    )
    emu.add_argument(
        "--dynamics",
        default=None,
        metavar="PRESET|MAPPING",
        help="the tracker's latency and noise colour: ideal (default), nominal, pessimistic, or a "
        "YAML mapping, e.g. '{preset: nominal, latency_s: 0.04}'",
    )
    emu.add_argument(
        "--robot-dynamics",
        default="ideal",
        metavar="PRESET|MAPPING",
        help="the simulated arm's response (the sim robot's dynamics): ideal (default), nominal, "
        "pessimistic, or a YAML mapping",
    )
    emu.add_argument(
        "--reference",
        action="store_true",
        help="add a dynamic-reference model 'ref' fixed in the cell",
    )
    emu.add_argument(
        "--part", type=Path, default=None, help="part description YAML (default: the thesis cube)"
    )
    emu.add_argument(
        "--hole", default=None, help="hole the tool is held over (default: the part's first)"
    )
    emu.set_defaults(handler=cmd_emulate_ctrack)

    noise = subparsers.add_parser(
        "noise",
        help="static-noise analysis of a recording (thesis §3.4): p-p, σ, RMS of N vs mean, plot",
        description="Analyse a recording of a static model like thesis §3.4: per-axis peak-to-peak and σ, "
        "the RMS-of-N filter (eq. 3.36) against a plain mean for N = 1..20, and a plot like Fig. 3.12-3.15.",
    )
    noise.add_argument(
        "recording", type=Path, help="a dpc recording (.jsonl) or, with --columns, a CSV export"
    )
    noise.add_argument("--model", default="tool", help="model to analyse (default tool)")
    noise.add_argument("--reference", default=None, help="analyse the pose relative to this model")
    noise.add_argument(
        "--columns",
        type=Path,
        default=None,
        help="column mapping YAML to read another program's CSV export",
    )
    noise.add_argument("--max-n", type=int, default=20, help="longest filter (default 20)")
    noise.add_argument(
        "--first",
        type=int,
        default=100,
        help="frames of the block analysis (default 100, as the thesis)",
    )
    noise.add_argument(
        "--plot", type=Path, default=None, help="PNG to write (default noise-<model>.png)"
    )
    noise.add_argument("--no-plot", action="store_true", help="no figure")
    noise.add_argument("--json", type=Path, default=None, help="also write the figures as JSON")
    noise.set_defaults(handler=cmd_noise)


# -- helpers ------------------------------------------------------------------------------


def _config_data(path: Path | None, overrides: list[str]) -> dict[str, Any]:
    from dpc.recipe.loader import read_yaml
    from dpc.recipe.overrides import apply_overrides

    data: dict[str, Any] = {}
    if path is not None:
        doc = read_yaml(path)
        if doc.data is not None and not isinstance(doc.data, dict):
            raise ConfigError(f"{path}: expected a mapping of config keys")
        data = dict(doc.data or {})
    return apply_overrides(data, overrides) if overrides else data


def _validate(model: Any, data: dict[str, Any], what: str) -> Any:
    from pydantic import ValidationError

    try:
        return model.model_validate(data)
    except ValidationError as exc:
        problems = "; ".join(
            f"{'.'.join(str(p) for p in e['loc']) or '(top)'}: {e['msg']}" for e in exc.errors()
        )
        raise ConfigError(f"{what}: {problems}") from None


def _default_part() -> Any:
    from dpc.part import HoleSpec, PartSpec

    d = 15.748
    return PartSpec(
        name="cube",
        holes=[
            HoleSpec(id="H1", center=(0.0, 0.0, 50.8), axis=(0, 0, -1), diameter=d, depth=25),
            HoleSpec(id="H2", center=(-50.8, 0.0, 0.0), axis=(1, 0, 0), diameter=d, depth=25),
            HoleSpec(id="H3", center=(0.0, -50.8, 0.0), axis=(0, 1, 0), diameter=d, depth=25),
            HoleSpec(id="H4", center=(0.0, 50.8, 0.0), axis=(0, -1, 0), diameter=d, depth=25),
        ],
    )


# -- dpc emulate ctrack -------------------------------------------------------------------


def build_standalone_emulator(
    config: Any,
    *,
    seed: int = 0,
    part: Any = None,
    hole: str | None = None,
    host: str = "127.0.0.1",
    port: int = 0,
    duration_s: float | None = None,
    max_frames: int | None = None,
    robot_dynamics: Any = "ideal",
    allow_remote: bool = False,
) -> Any:
    """An :class:`~dpc_ctrack.emulator.Emulator` of a stand-alone simulated cell: the
    ``sim`` robot (no settling, instant jog; its response ``robot_dynamics``, a preset or
    mapping) holding the tool 5 mm over a hole of the part. ConfigError for a hole the
    part does not have or a non-loopback host (unless ``allow_remote``)."""
    from dpc_sim.robot import SimRobotConfig, make_sim_robot

    from dpc.clock import RealClock
    from dpc.devices import DeviceContext, JogTarget

    from .emulator import Emulator, SimCell

    part = part or _default_part()
    if hole is not None and hole not in part.hole_ids():
        raise ConfigError(
            f"--hole {hole}: part {part.name!r} has no such hole",
            hint=f"its holes: {', '.join(part.hole_ids())}",
        )
    if not allow_remote and not is_loopback(host):
        raise ConfigError(
            f"--host {host}: the emulator binds loopback addresses only",
            hint="use 127.0.0.1, or --allow-remote to serve other hosts (a trusted network only)",
        )
    context = DeviceContext(clock=RealClock(), seed=seed, part=part)
    robot_cfg = _validate(
        SimRobotConfig,
        {"jog_s": 0.0, "settle_s": 0.0, "dynamics": robot_dynamics},
        "--robot-dynamics",
    )
    robot = make_sim_robot(robot_cfg, context)
    robot.connect()
    cell = SimCell(config, context)
    hole_id = hole or part.holes[0].id
    robot.jog(
        JogTarget(
            kind="hole_approach",
            description="hold the tool over a hole",
            part=part.name,
            hole=hole_id,
            standoff_mm=5.0,
        )
    )
    return Emulator(
        config,
        cell.sample,
        cell.models,
        clock=context.clock,
        rng=context.rng("ctrack.emulator"),
        host=host,
        port=port,
        duration_s=duration_s,
        idle_s=None,
        max_frames=max_frames,
        allow_remote=allow_remote,
    )


def cmd_emulate_ctrack(args: argparse.Namespace) -> int:
    import yaml  # here, not at the top: `dpc --help` imports this module

    from .config import EmulatorConfig, ReferenceModelConfig

    data = _config_data(args.config, args.overrides)
    if args.rate is not None:
        data["rate_hz"] = args.rate
    if args.dynamics is not None:
        data["dynamics"] = yaml.safe_load(args.dynamics)
    if args.reference and "reference" not in data:
        data["reference"] = ReferenceModelConfig().model_dump()
    config = _validate(EmulatorConfig, data, "emulator config")
    part = None
    if args.part is not None:
        from dpc.recipe.loader import load_part

        part = load_part(args.part)
    emu = build_standalone_emulator(
        config,
        seed=args.seed,
        part=part,
        hole=args.hole,
        host=args.host,
        port=args.port,
        duration_s=args.duration,
        max_frames=args.frames,
        allow_remote=args.allow_remote,
        robot_dynamics=yaml.safe_load(args.robot_dynamics),
    )
    try:
        port = emu.bind()
    except OSError as exc:
        raise DeviceError(f"cannot listen on {args.host}:{args.port}: {exc}") from None
    print(
        f"dpc emulate ctrack: listening on {args.host}:{port} ({config.rate_hz:g} Hz, models {', '.join(emu.models)}; "
        f"stops after {args.duration:g} s)",
        flush=True,
    )
    try:
        emu.serve()
    except KeyboardInterrupt:
        pass
    finally:
        emu.stop()
    print(
        f"dpc emulate ctrack: sent {emu.frames_sent} frames to {emu.clients_served} client(s)",
        flush=True,
    )
    return 0


# -- dpc record ---------------------------------------------------------------------------


def cmd_record(args: argparse.Namespace) -> int:
    from dpc.clock import RealClock, SimClock
    from dpc.devices import DeviceContext, Tracker

    from .recording import RecordingWriter, frame_from_measurement
    from .tracker import CTrackTracker

    manager = args.manager  # the plugin manager of this `dpc` command
    robot = None
    if args.recipe is not None:
        from dpc.recipe.loader import load_recipe

        overrides = [f"devices.tracker.config.{o}" for o in args.overrides]
        if args.tracker:
            overrides.append(f"devices.tracker.plugin={args.tracker}")
        loaded = load_recipe(args.recipe, overrides, manager=manager)
        recipe = loaded.recipe
        clock_kind = args.clock or recipe.clock
        clock = SimClock() if clock_kind == "simulated" else RealClock()
        context = DeviceContext(clock=clock, seed=args.seed, part=loaded.part)
        rref = recipe.devices.robot
        robot = manager.get("robot", rref.plugin).type.factory(loaded.configs["robot"], context)
        name, config = recipe.devices.tracker.plugin, loaded.configs["tracker"]
    else:
        name = args.tracker or "ctrack"
        reg = manager.get("tracker", name)
        config = _validate(
            reg.type.config, _config_data(args.config, args.overrides), f"tracker {name!r} config"
        )
        clock = SimClock() if args.clock == "simulated" else RealClock()
        part = None
        if args.part is not None:
            from dpc.recipe.loader import load_part

            part = load_part(args.part)
        elif name == "sim" or getattr(config, "emulator", None) is not None:
            part = _default_part()
        context = DeviceContext(clock=clock, seed=args.seed, part=part)
        if name == "sim":  # the simulated tracker sees the tool only with a robot in the cell
            from dpc_sim.robot import SimRobotConfig, make_sim_robot

            robot = make_sim_robot(SimRobotConfig(), context)
    if args.frames is None and args.duration is None:
        raise ConfigError("say how long to record", hint="give --frames N or --duration S")
    if args.out.is_dir() or not args.out.parent.is_dir():
        raise UsageError(
            f"--out {args.out}: "
            + (
                "is a folder"
                if args.out.is_dir()
                else f"the folder {args.out.parent} does not exist"
            ),
            hint="give the recording's file name (.jsonl) in an existing folder",
        )
    tracker = manager.get("tracker", name).type.factory(config, context)
    if not isinstance(tracker, Tracker):
        raise ConfigError(
            f"tracker plugin {name!r} returned {type(tracker).__name__}, not a dpc Tracker"
        )
    models = list(getattr(config, "models", None) or [])
    is_ctrack = isinstance(tracker, CTrackTracker)
    try:
        if robot is not None:
            robot.connect()
        tracker.connect()  # a tracker that cannot connect leaves no file behind
    except BaseException:
        for dev in (tracker, robot):
            if dev is not None:
                try:
                    dev.close()
                except Exception:
                    pass
        raise
    writer = RecordingWriter(
        args.out,
        rate_hz=getattr(tracker, "rate_hz", None),
        models=models,
        source=f"dpc record --tracker {name}",
        extra={"tracker": name},
    )
    if is_ctrack:
        tracker.listeners.append(writer.write)
    status = 0
    t_wall = time.monotonic()
    try:
        t0 = clock.now()
        seq = 0
        while True:
            if args.frames is not None and writer.frames >= args.frames:
                break
            if args.duration is not None and clock.now() - t0 >= args.duration:
                break
            m = tracker.read(timeout_s=args.timeout)
            if not is_ctrack and not m.stale:
                writer.write(frame_from_measurement(m, models, seq))
                seq += 1
    except TrackingLost as exc:
        print(f"dpc record: tracking lost: {exc}", file=sys.stderr)
        status = exc.exit_code
    except KeyboardInterrupt:
        print("dpc record: interrupted", file=sys.stderr)
        status = 130
    finally:
        stats = tracker.stats.as_dict() if is_ctrack else None
        for dev in (tracker, robot):
            if dev is not None:
                try:
                    dev.close()
                except Exception as exc:
                    print(f"dpc record: closing {type(dev).__name__}: {exc}", file=sys.stderr)
        writer.close(stats)
    wall = time.monotonic() - t_wall
    line = f"dpc record: {writer.frames} frames → {args.out} ({wall:.1f} s)"
    if is_ctrack:
        s = tracker.stats
        rate = f"{s.rate_hz:.2f} Hz" if s.rate_hz else "rate ?"
        lat = s.latency_s()
        lat_txt = (
            f", latency {1e3 * lat['mean']:.1f} ms mean / {1e3 * lat['p95']:.1f} ms p95"
            if lat
            else ""
        )
        line += f"; {rate}{lat_txt}; dropped lines {s.invalid_lines}, stale {s.stale_events}, reconnects {max(0, s.connects - 1)}"
    print(line)
    return status


# -- dpc noise ------------------------------------------------------------------------------


def cmd_noise(args: argparse.Namespace) -> int:
    from .analysis import analyse, format_noise, plot_noise
    from .config import ColumnMapping
    from .recording import load_recording

    columns = None
    if args.columns is not None:
        columns = _validate(ColumnMapping, _config_data(args.columns, []), f"{args.columns}")
    rec = load_recording(args.recording, columns)
    rep = analyse(rec, args.model, reference=args.reference, max_n=args.max_n, first=args.first)
    print(format_noise(rep))
    if args.json is not None:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps(rep.as_dict(), indent=1) + "\n")
        print(f"figures: {args.json}")
    if not args.no_plot:
        out = plot_noise(rec, rep, args.plot or Path(f"noise-{args.model}.png"))
        print(f"plot: {out}")
    return 0
