#!/usr/bin/env python3
"""Timing figures of the Fanuc DPM link over loopback, run on demand.

Starts ``dpc emulate fanuc-dpm`` in a subprocess on 127.0.0.1 (as a controller would
be: its own process), connects the ``fanuc_dpm`` client, brings the robot into
stationary tracking and measures, for ``--seconds`` of streaming:

1. **command → status round trip** (client side, ``time.perf_counter`` around one
   request): GET_STATUS polls and OFFSET commands (small offsets, consumed by the
   DPM model in real time), p50 / p99 / max;
2. **emulator ITP period** (emulator side, the 8 ms task that consumes ``$INI_OFS``):
   mean, p50, min / max, jitter |period − 8 ms| p99 and max, overruns;
3. a "targets" block: round trip p99 ≤ 2 ms, ITP period 8 ms with jitter p99 ≤ 1 ms.

The machine's load average is printed with the figures: on a shared machine other
processes delay both sides. ``--realtime`` runs the emulator (and this client) with
SCHED_FIFO scheduling where permitted, as a controller's real-time tasks are.

    .venv/bin/python benchmarks/bench_fanuc.py                 # 10 s, normal scheduling
    .venv/bin/python benchmarks/bench_fanuc.py --realtime      # real-time scheduling
    .venv/bin/python benchmarks/bench_fanuc.py --seconds 3 --json fanuc.json
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parent.parent
RTT_TARGET_MS = 2.0
JITTER_TARGET_MS = 1.0


def _percentiles(values_s: list[float]) -> dict[str, float]:
    ms = np.asarray(values_s) * 1e3
    return {
        "n": len(ms),
        "p50_ms": float(np.percentile(ms, 50)),
        "p99_ms": float(np.percentile(ms, 99)),
        "max_ms": float(ms.max()),
    }


def _cpu_times() -> list[int] | None:
    """Aggregate CPU times from /proc/stat (user … steal), or None off Linux."""
    try:
        with open("/proc/stat", encoding="ascii") as f:
            return [int(v) for v in f.readline().split()[1:9]]
    except (OSError, ValueError):
        return None


def _steal_pct(before: list[int] | None, after: list[int] | None) -> float | None:
    """Share of CPU time the hypervisor took from this (virtual) machine."""
    if before is None or after is None:
        return None
    d = [b - a for a, b in zip(before, after, strict=True)]
    total = sum(d)
    return 100.0 * d[7] / total if total else None


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--seconds", type=float, default=10.0, help="streaming time (s)")
    ap.add_argument("--period-ms", type=float, default=2.0, help="time between requests (ms)")
    ap.add_argument(
        "--realtime", action="store_true", help="SCHED_FIFO for the emulator and the client"
    )
    ap.add_argument("--json", type=Path, default=None, help="also write the figures to this file")
    args = ap.parse_args(argv)

    from dpc_fanuc.client import FanucDpmRobot
    from dpc_fanuc.config import FanucDpmConfig

    from dpc.clock import RealClock
    from dpc.emulate import set_realtime
    from dpc.records import Correction
    from dpc.spatial import pose_from_xyzwpr

    load_before = os.getloadavg()
    cpu_before = _cpu_times()
    client_sched = set_realtime(10) if args.realtime else "normal"
    with tempfile.TemporaryDirectory() as tmp:
        stats_path = Path(tmp) / "stats.json"
        cmd = [
            sys.executable,
            "-m",
            "dpc.cli",
            "emulate",
            "fanuc-dpm",
            "--port",
            "0",
            "--duration",
            str(args.seconds + 60),
            "--idle-timeout",
            "5",
            "--stats-json",
            str(stats_path),
            "--robot",
            "kinematic_error_mm=0",
            "--robot",
            "settle_s=0.05",
        ]
        if args.realtime:
            cmd.append("--realtime")
        proc = subprocess.Popen(
            cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=REPO
        )
        try:
            assert proc.stdout is not None
            line = proc.stdout.readline()
            if "127.0.0.1:" not in line:
                raise SystemExit(
                    f"the emulator did not start: {line}{proc.stderr.read() if proc.stderr else ''}"
                )
            port = int(line.split("127.0.0.1:")[1].split()[0])
            robot = FanucDpmRobot(
                FanucDpmConfig(port=port, reply_timeout_s=1.0, stale_link_s=2.0), RealClock()
            )
            robot.connect()
            robot.move_to(pose_from_xyzwpr([300.0, 300.0, 250.0, 180.0, 0.0, 0.0]))
            robot.start_tracking()
            status_rtt: list[float] = []
            offset_rtt: list[float] = []
            period = args.period_ms / 1e3
            sign = 1.0
            t_end = time.monotonic() + args.seconds
            k = 0
            while time.monotonic() < t_end:
                t0 = time.perf_counter()
                if k % 4 == 3:
                    robot.apply(Correction(0.002 * sign, 0.0, 0.0))
                    offset_rtt.append(time.perf_counter() - t0)
                    sign = -sign
                else:
                    robot.pending()
                    status_rtt.append(time.perf_counter() - t0)
                k += 1
                time.sleep(max(0.0, period - (time.perf_counter() - t0)))
            while robot.pending().position_mm > 0:
                time.sleep(0.01)
            robot.stop_tracking()
            robot.close()
            _out, err = proc.communicate(timeout=30)
        finally:
            if proc.poll() is None:
                proc.kill()
                proc.communicate()
        emu = json.loads(stats_path.read_text())
    steal = _steal_pct(cpu_before, _cpu_times())
    sched = next(
        (ln.split("scheduling: ")[1] for ln in err.splitlines() if "scheduling: " in ln), "normal"
    )
    itp = emu["itp"]
    rtt_all = _percentiles(status_rtt + offset_rtt)
    figures = {
        "load_average_1min": [round(load_before[0], 2), round(os.getloadavg()[0], 2)],
        "cpus": os.cpu_count(),
        "cpu_steal_pct": steal,
        "scheduling": {"emulator": sched, "client": client_sched},
        "round_trip": {
            "all": rtt_all,
            "get_status": _percentiles(status_rtt),
            "offset": _percentiles(offset_rtt),
        },
        "itp": itp,
        "mailbox": {"writes": emu["mailbox_writes"], "consumed": emu["mailbox_consumed"]},
    }
    print(
        f"Fanuc DPM link over loopback — {args.seconds:g} s of streaming, a request every {args.period_ms:g} ms"
    )
    print(
        f"machine: {os.cpu_count()} CPUs, load average {load_before[0]:.2f} → {os.getloadavg()[0]:.2f}; "
        f"scheduling: emulator {sched}, client {client_sched}"
    )
    if steal is not None:
        print(f"CPU time taken by the hypervisor (steal) during the run: {steal:.1f} %")
    print()
    print("command → status round trip (ms)      n      p50      p99      max")
    for name, key in (("GET_STATUS", "get_status"), ("OFFSET", "offset"), ("all", "all")):
        r = figures["round_trip"][key]
        print(
            f"  {name:<35} {r['n']:>5}  {r['p50_ms']:7.3f}  {r['p99_ms']:7.3f}  {r['max_ms']:7.3f}"
        )
    print()
    print(
        f"emulator ITP task: {int(itp['ticks'])} ticks, period mean {itp['period_mean_ms']:.3f} ms, "
        f"p50 {itp['period_p50_ms']:.3f} ms, min {itp['period_min_ms']:.3f} / max {itp['period_max_ms']:.3f} ms"
    )
    print(
        f"  jitter |period − 8 ms|: p99 {itp['jitter_p99_ms']:.3f} ms, max {itp['jitter_max_ms']:.3f} ms; "
        f"overruns {int(itp['overruns'])}"
    )
    print(f"  $INI_OFS mailbox: {emu['mailbox_writes']} writes, {emu['mailbox_consumed']} consumed")
    print()
    rtt_ok = rtt_all["p99_ms"] <= RTT_TARGET_MS
    period_ok = abs(itp["period_mean_ms"] - 8.0) <= 0.1
    jitter_ok = itp["jitter_p99_ms"] <= JITTER_TARGET_MS
    print("targets")
    print(
        f"  round trip p99 ≤ {RTT_TARGET_MS:g} ms:         {'PASS' if rtt_ok else 'FAIL'} ({rtt_all['p99_ms']:.3f} ms)"
    )
    print(
        f"  ITP period 8 ms (mean):        {'PASS' if period_ok else 'FAIL'} ({itp['period_mean_ms']:.3f} ms)"
    )
    print(
        f"  ITP jitter p99 ≤ {JITTER_TARGET_MS:g} ms:         {'PASS' if jitter_ok else 'FAIL'} "
        f"({itp['jitter_p99_ms']:.3f} ms)"
    )
    figures["targets"] = {
        "round_trip_p99": rtt_ok,
        "itp_period": period_ok,
        "itp_jitter_p99": jitter_ok,
    }
    if args.json:
        args.json.write_text(json.dumps(figures, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
