"""Real-time figures of the ``kuka_rsi`` and ``abb_egm`` robots against their emulators
(loopback, the emulator in its own process as a controller would be):

- RSI: the reply time of the sensor thread (the datagram's arrival — the kernel's
  receive stamp — to the reply's send) p50/p99/p99.9/max, the share of cycles answered
  within the 4 ms cycle, the late packets the robot counted (its ``Delay``: a reply not
  arrived within one cycle of the datagram's send), and the emulator's own clock (how
  late its ticks ran, ticks it skipped), over a run of ``--seconds`` while corrections
  stream;
- EGM: the feedback-to-command time (EgmRobot in → EgmSensor out) p50/p99;
- the machine: one probe per CPU (a SCHED_FIFO 45 thread — above every thread of ours —
  sleeping to 2 ms ticks) measures how long the machine itself was gone; a late packet
  or a failed link during such a stall is counted as the machine's;
- ``--recipes``: median time to tolerance of the moving-cube recipes of fanuc_dpm,
  abb_egm and kuka_rsi on the same simulated arm.

``--load N`` runs N busy processes meanwhile (the test suite's load on this 2-core
machine); the sensor thread asks for SCHED_FIFO, the emulator runs ``--realtime``
(``--emulator-normal``: not), and the output says what each got.

    .venv/bin/python benchmarks/bench_robots.py --seconds 60            # clean 1-minute runs
    .venv/bin/python benchmarks/bench_robots.py --seconds 60 --load 2   # under load
    .venv/bin/python benchmarks/bench_robots.py --recipes
"""

from __future__ import annotations

import argparse
import json
import math
import multiprocessing as mp
import os
import socket
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
DPC = [sys.executable, "-m", "dpc.cli"]


def _free_port(kind: int) -> int:
    with socket.socket(socket.AF_INET, kind) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _burn(stop_at: float) -> None:
    x = 0
    while time.monotonic() < stop_at:
        x += 1


def _probe(cpu: int, stop_at: float, out: mp.Queue) -> None:
    """The machine's own wake-up latency on ``cpu``: a SCHED_FIFO 45 thread (above every
    thread of the robots and emulators) sleeping to absolute 2 ms ticks; puts the
    overshoot p99/max (ms) and every stall over 2 ms (start, length in s) on ``out``. A
    stall it sees is the machine's (the hypervisor taking the vCPU, the kernel), not the
    code's: nothing of ours can delay it."""
    import numpy as np

    os.sched_setaffinity(0, {cpu})
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(45))
        sched = "SCHED_FIFO 45"
    except OSError:
        sched = "normal"
    period = 0.002
    over, stalls = [], []
    k = math.floor(time.monotonic() / period) + 1
    while time.monotonic() < stop_at:
        target = k * period
        dt = target - time.monotonic()
        if dt > 0:
            time.sleep(dt)
        late = time.monotonic() - target
        over.append(late)
        if late > 0.002:
            stalls.append((target, late))
        k = max(k + 1, math.floor(time.monotonic() / period) + 1)
    o = np.asarray(over) * 1e3
    out.put(
        {
            "cpu": cpu,
            "scheduling": sched,
            "p99_ms": float(np.percentile(o, 99)),
            "max_ms": float(o.max()),
            "stalls": stalls,
        }
    )


def _stalled(t: float, stalls: list, window_s: float) -> bool:
    """A probe stall overlapping [t, t + window_s]."""
    return any(s < t + window_s and s + d > t for s, d in stalls)


def _stream(robot, seconds: float) -> None:
    """Stream a correction every tracker frame (34 ms), ±0.2 mm, for ``seconds``."""
    from dpc.records import Correction

    robot.start_tracking()
    t0 = time.monotonic()
    k = 0
    while time.monotonic() - t0 < seconds:
        sign = 1.0 if (k // 10) % 2 == 0 else -1.0
        robot.apply(Correction(x=0.02 * sign, z=-0.01 * sign), measured_at_s=robot.clock.now())
        k += 1
        time.sleep(1 / 29)
    deadline = time.monotonic() + 2.0
    while any(robot.pending()) and time.monotonic() < deadline:
        time.sleep(0.004)
    robot.stop_tracking(force=True)


EMULATOR_REALTIME = True
"""Run the emulator process under SCHED_FIFO (``--emulator-normal``: not), as a
controller's real-time tasks run: at normal priority its own clock does not hold on a
loaded 2-core machine (ticks skipped, see ``overruns``)."""

MAX_SILENCE_S = 0.4
"""The client's ``max_silence_s`` here: RSI's own patience (the emulator's
``timeout_packets`` 100 × 4 ms), so that a stall of the machine itself (the probes')
shows as the late packets it causes instead of ending the run (``--max-silence``)."""


def _emulator(
    kind: str, command_port: int, sensor_port: int, seconds: float, stats: Path
) -> subprocess.Popen:
    args = [
        *DPC,
        "emulate",
        kind,
        "--command-port",
        str(command_port),
        "--sensor-port",
        str(sensor_port),
        "--duration",
        str(seconds + 20),
        *(["--realtime"] if EMULATOR_REALTIME else []),
        "--stats-json",
        str(stats),
        "--robot",
        "jog_s=0.1",
        "--robot",
        "settle_s=0.02",
    ]
    proc = subprocess.Popen(args, stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True)
    proc.stdout.readline()  # the "… emulator: commands on …" line: it listens
    return proc


def bench_stream(kind: str, seconds: float) -> dict:
    """One streaming run of ``kind`` (``rsi`` or ``egm``) against its emulator process."""
    from dpc.clock import RealClock
    from dpc.errors import DeviceError

    if kind == "rsi":
        from dpc_kuka_rsi.client import KukaRsiRobot as client
        from dpc_kuka_rsi.config import KukaRsiConfig as config_type

        device, host_key, port_key = "kuka-rsi", "rsi_host", "rsi_port"
    else:
        from dpc_abb_egm.client import AbbEgmRobot as client
        from dpc_abb_egm.config import AbbEgmConfig as config_type

        device, host_key, port_key = "abb-egm", "egm_host", "egm_port"
    cmd, sen = _free_port(socket.SOCK_STREAM), _free_port(socket.SOCK_DGRAM)
    probes_out: mp.Queue = mp.Queue()
    probes = [
        mp.Process(target=_probe, args=(cpu, time.monotonic() + seconds + 5, probes_out))
        for cpu in sorted(os.sched_getaffinity(0))
    ]
    for p in probes:
        p.start()
    with tempfile.TemporaryDirectory() as tmp:
        stats = Path(tmp) / "stats.json"
        proc = _emulator(device, cmd, sen, seconds, stats)
        cfg = config_type(
            command_host="127.0.0.1",
            command_port=cmd,
            robot_address="127.0.0.1",
            max_silence_s=MAX_SILENCE_S,
            **{host_key: "127.0.0.1", port_key: sen},
        )
        robot = client(cfg, RealClock())
        try:
            robot.connect()
            failure: dict = {}
            try:
                t_stream = time.monotonic()
                _stream(robot, seconds)
            except DeviceError as exc:  # the link failed: the figures up to it still count
                failure = {"failed": str(exc), "failed_at": time.monotonic()}
            out = (
                failure
                | robot.reply_stats()
                | {
                    "dropped": dict(robot.dropped),
                    "scheduling": robot.scheduling,
                    "caller_scheduling": robot.caller_scheduling,
                }
            )
            if kind == "rsi":  # what the robot counted, and what was re-sent for it
                out |= {"robot_late_packets": robot.robot_delay, "requeued": robot.requeued}
        finally:
            robot.close()
            proc.terminate()
            proc.wait(10)
        emulated = json.loads(stats.read_text()) if stats.exists() else {}
    machine = [probes_out.get(timeout=60) for _ in probes]
    for p in probes:
        p.join(10)
    stalls = [st for m in machine for st in m.pop("stalls")]
    out["machine"] = {
        "probes": machine,
        "stalls_over_2ms": len(stalls),
        "stalled_ms_total": round(1e3 * sum(d for _, d in stalls), 1),
        "stalls_over_10ms": [  # (s since the stream began, ms)
            (round(t - t_stream, 3), round(1e3 * d, 1)) for t, d in sorted(stalls) if d > 0.01
        ],
    }
    out["late_during_machine_stall"] = sum(
        _stalled(t, stalls, robot.itp_s) for t in robot.late_reply_at
    )
    if emulated:
        out["emulator"] = emulated["cycles"]
        late_at = emulated.get("late_at", [])
        if "failed_at" in out:  # a stall of the machine in the silence before it?
            silence = robot.config.max_silence_s + 0.05
            out["failed_during_machine_stall"] = _stalled(
                out["failed_at"] - silence, stalls, silence
            )
        if kind == "rsi":  # a late cycle during a stall of the machine itself
            cycle = robot.itp_s
            out["emulator"]["late_during_machine_stall"] = sum(
                _stalled(t, stalls, cycle) for t in late_at
            )
        out["emulator"]["overruns_during_machine_stall"] = sum(
            n for t0, t1, n in emulated.get("overrun_at", []) if _stalled(t0, stalls, t1 - t0)
        )
        out["emulator"]["rejected"] = emulated.get("rejected", {})
    return out


def bench_recipes(seeds: list[int]) -> dict:
    out = {}
    for name in ("moving_cube_fanuc", "moving_cube_abb_egm", "moving_cube_kuka_rsi"):
        times = []
        for seed in seeds:
            with tempfile.TemporaryDirectory() as tmp:
                subprocess.run(
                    [
                        *DPC,
                        "run",
                        str(ROOT / "recipes" / f"{name}.yaml"),
                        "--seed",
                        str(seed),
                        "--out",
                        tmp,
                        "--no-plots",
                    ],
                    capture_output=True,
                    check=False,
                )
                report = json.loads((Path(tmp) / "report.json").read_text())
                holes = [h for r in report["rounds"] for h in r["holes"]]
                times += [
                    h["time_to_tolerance_s"]
                    for h in holes
                    if h.get("time_to_tolerance_s") is not None
                ]
                out.setdefault(name, {}).setdefault("inserted", 0)
                out[name]["inserted"] += sum(h["status"] == "inserted" for h in holes)
                out[name].setdefault("not_inserted", []).extend(
                    f"seed {seed} {h['id']}: {h['status']}: {h.get('reason')}"
                    for h in holes
                    if h["status"] != "inserted"
                )
                if report.get("error"):
                    out[name].setdefault("errors", []).append(f"seed {seed}: {report['error']}")
        times.sort()
        out[name]["holes"] = len(seeds) * 4
        out[name]["ttt_median_s"] = times[len(times) // 2] if times else math.nan
    return out


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=60.0, help="length of each streaming run (s)")
    ap.add_argument("--load", type=int, default=0, help="busy processes meanwhile")
    ap.add_argument("--only", choices=("rsi", "egm"), default=None)
    ap.add_argument(
        "--recipes", action="store_true", help="time to tolerance of the three recipes instead"
    )
    ap.add_argument("--seeds", type=int, default=1, help="--recipes: seeds 1..N")
    ap.add_argument("--json", default=None, help="write the figures to this file")
    ap.add_argument(
        "--emulator-normal",
        action="store_true",
        help="run the emulators at normal priority (default: --realtime, SCHED_FIFO)",
    )
    ap.add_argument(
        "--max-silence",
        type=float,
        default=0.4,
        help="the client's max_silence_s (s; default 0.4: RSI's 100 late packets)",
    )
    args = ap.parse_args()
    global EMULATOR_REALTIME, MAX_SILENCE_S
    EMULATOR_REALTIME = not args.emulator_normal
    MAX_SILENCE_S = args.max_silence
    print(f"machine: {os.cpu_count()} cores, load average {os.getloadavg()[0]:.1f}", flush=True)
    figures: dict = {}
    if args.recipes:
        figures["recipes"] = bench_recipes(list(range(1, args.seeds + 1)))
        print(json.dumps(figures, indent=2))
        return 0
    burners = [
        mp.Process(target=_burn, args=(time.monotonic() + 2 * args.seconds + 60,))
        for _ in range(args.load)
    ]
    for b in burners:
        b.start()
    try:
        for kind in ("rsi", "egm"):
            if args.only in (None, kind):
                figures[kind] = bench_stream(kind, args.seconds)
                print(f"{kind.upper()}:", json.dumps(figures[kind], indent=2), flush=True)
    finally:
        for b in burners:
            b.terminate()
    figures["load"] = args.load
    figures["loadavg_end"] = os.getloadavg()
    if args.json:
        Path(args.json).write_text(json.dumps(figures, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
