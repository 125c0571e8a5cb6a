#!/usr/bin/env python3
"""Speed and timing figures of the ``ctrack`` tracker, run on demand (not a test).

1. parse + validate (``dpc_ctrack.protocol.parse_line``) per frame with 1, 3 and 6
   models — the issue's target: ≤ 0.2 ms per frame;
2. the whole client path per frame without the socket: splitting the received bytes
   into lines, parsing, the tracker's checks (order, numbering, clock mapping, age,
   statistics) and building the Measurement (with and without a dynamic reference);
3. the same end to end over loopback TCP: a local sender pushes frames as fast as it
   can and the tracker reads them (sender and reader share the process, so this is
   an upper bound);
4. stale-data detection on loopback: a bridge goes silent; the delay from the last
   frame to the first stale measurement — target: within 2 frame periods;
5. the in-process emulator at 29 Hz: measured rate and the age of the frames used.

The machine may be shared: every timing is the best of several repeats (the cost
without interference) and the median.

    .venv/bin/python benchmarks/bench_ctrack.py            # everything (~20 s)
    .venv/bin/python benchmarks/bench_ctrack.py --quick    # fewer repeats
"""

from __future__ import annotations

import argparse
import statistics
import time

import numpy as np
from dpc_ctrack.config import CTrackConfig, EmulatorConfig
from dpc_ctrack.protocol import DEFAULT_LIMITS, ModelSample, encode_frame, parse_line
from dpc_ctrack.stream import StreamStats, TcpSource
from dpc_ctrack.testing import FakeBridge, frame_line, hello_line
from dpc_ctrack.tracker import CTrackTracker, make_ctrack_tracker

from dpc.clock import RealClock
from dpc.devices import DeviceContext
from dpc.spatial import pose_from_xyzwpr

PERIOD = 1.0 / 29.0
NAMES = ["tool", "cube", "ref", "probe", "m5", "m6"]


def lines_for(n_models: int, count: int, seed: int = 0) -> list[bytes]:
    rng = np.random.default_rng(seed)
    out = []
    for k in range(count):
        samples = []
        for i in range(n_models):
            xyzwpr = [
                *rng.uniform(-500, 500, 2),
                rng.uniform(1500, 3000),
                *rng.uniform(-170, 170, 1),
                rng.uniform(-80, 80),
                rng.uniform(-170, 170),
            ]
            samples.append(ModelSample(NAMES[i], True, pose_from_xyzwpr(xyzwpr), 8, 0.012))
        out.append(encode_frame(100.0 + k * PERIOD, samples, seq=k).encode())
    return out


def timed(fn, repeats: int) -> tuple[float, float]:
    runs = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        n = fn()
        runs.append((time.perf_counter() - t0) / n)
    return min(runs), statistics.median(runs)


def bench_parse(repeats: int) -> dict[int, tuple[float, float, int]]:
    out = {}
    for n_models in (1, 3, 6):
        lines = lines_for(n_models, 2000)

        def run(lines=lines) -> int:
            for line in lines:
                parse_line(line)
            return len(lines)

        best, med = timed(run, repeats)
        out[n_models] = (best, med, len(lines[0]))
    return out


class _NoSource:
    description = "benchmark"
    hello = None
    fatal = None


def bench_client_path(repeats: int, reference: str | None) -> tuple[float, float]:
    lines = lines_for(3, 2000)
    clock = RealClock()
    results = []
    for _ in range(repeats):
        stats = StreamStats()
        src = TcpSource("127.0.0.1", 1, clock, limits=DEFAULT_LIMITS, stats=stats)
        tr = CTrackTracker(CTrackConfig(reference=reference), clock, _NoSource(), stats=stats)
        t_dev = 0.0
        t0 = time.perf_counter()
        for line in lines:
            src._buf += line
            msgs = src._split_lines()
            for m in msgs:  # the device clock must increase
                t_dev += PERIOD
                m.t = t_dev
            tr._take(msgs)
            if tr._fresh is not None:
                tr.measurement(tr._fresh)
                tr._fresh = None
        results.append((time.perf_counter() - t0) / len(lines))
    return min(results), statistics.median(results)


def bench_loopback(n_frames: int) -> tuple[float, int]:
    lines = [ln.decode() for ln in lines_for(3, 200)]
    script = [hello_line(models=NAMES[:3])]
    for k in range(n_frames):
        line = lines[k % len(lines)]
        # renumber and re-time so that every frame is new
        script.append(
            line.replace('"seq":' + line.split('"seq":')[1].split(",")[0], f'"seq":{k}', 1).replace(
                '"t":' + line.split('"t":')[1].split(",")[0], f'"t":{k * 1e-4:.6f}', 1
            )
        )
    with FakeBridge(script, max_s=60.0) as bridge:
        tr = make_ctrack_tracker(
            CTrackConfig(port=bridge.port, max_age_s=30.0, stale_periods=100),
            DeviceContext(clock=RealClock()),
        )
        tr.connect()
        t0 = time.perf_counter()
        while tr.stats.frames < n_frames:
            tr.read(2.0)
        dt = time.perf_counter() - t0
        tr.close()
    return dt / n_frames, tr.stats.frames


def bench_stale(trials: int) -> list[float]:
    delays = []
    for _ in range(trials):
        script = [hello_line()] + [
            (PERIOD if k else 0.0, frame_line(k, k * PERIOD)) for k in range(6)
        ]
        with FakeBridge(script) as bridge:
            tr = make_ctrack_tracker(
                CTrackConfig(port=bridge.port), DeviceContext(clock=RealClock())
            )
            tr.connect()
            last = None
            while True:
                m = tr.read(1.0)
                if not m.stale:
                    last = m
                elif last is not None and tr.stats.frames >= 6:
                    delays.append(m.received - last.received)
                    break
            tr.close()
    return delays


def bench_emulator(seconds: float) -> tuple[float | None, dict | None]:
    clock = RealClock()
    from dpc_ctrack.emulator import Emulator

    T = pose_from_xyzwpr((100, -20, 2400, 179, 1, -90))
    emu = Emulator(
        EmulatorConfig(dropout_prob=0.0),
        lambda: (clock.now(), {"tool": T}),
        ["tool"],
        clock=clock,
        duration_s=seconds + 5,
    )
    port = emu.start()
    tr = make_ctrack_tracker(
        CTrackConfig(port=port, device_clock="shared"), DeviceContext(clock=clock)
    )
    tr.connect()
    t_end = clock.now() + seconds
    while clock.now() < t_end:
        tr.read(1.0)
    tr.close()
    emu.stop()
    return tr.stats.rate_hz, tr.stats.latency_s()


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description="ctrack tracker figures")
    p.add_argument("--quick", action="store_true")
    args = p.parse_args(argv)
    reps = 3 if args.quick else 7
    print("ctrack tracker benchmark")
    print("\n1. parse + validate per frame (protocol.parse_line): best / median of", reps)
    parse = bench_parse(reps)
    for n, (best, med, size) in parse.items():
        print(f"   {n} model(s), {size} B/line: {best * 1e6:7.1f} µs / {med * 1e6:7.1f} µs")
    print("\n2. client path per frame, no socket (lines → parse → checks → Measurement), 3 models")
    plain = bench_client_path(reps, None)
    refd = bench_client_path(reps, "ref")
    print(f"   sensor frame:            {plain[0] * 1e6:7.1f} µs / {plain[1] * 1e6:7.1f} µs")
    print(f"   relative to 'ref':       {refd[0] * 1e6:7.1f} µs / {refd[1] * 1e6:7.1f} µs")
    n_loop = 1500 if args.quick else 5000
    per, got = bench_loopback(n_loop)
    print(
        f"\n3. loopback TCP end to end (sender in the same process): {per * 1e6:.1f} µs per frame over {got} frames"
    )
    trials = 8 if args.quick else 20
    delays = np.array(bench_stale(trials)) * 1e3
    print(
        f"\n4. stale detection on loopback ({trials} silences, stale_periods 1.5, period {PERIOD * 1e3:.1f} ms):"
    )
    print(
        f"   delay after the last frame: min {delays.min():.1f}  median {np.median(delays):.1f}  max {delays.max():.1f} ms"
        f"  (2 periods = {2 * PERIOD * 1e3:.1f} ms)"
    )
    rate, lat = bench_emulator(2.0 if args.quick else 4.0)
    print(
        f"\n5. in-process emulator: rate {rate:.2f} Hz; age of the frames used (exposure → read, "
        f"incl. the emulated 15 ms latency): mean {lat['mean'] * 1e3:.1f}  p95 {lat['p95'] * 1e3:.1f}  max {lat['max'] * 1e3:.1f} ms"
    )
    ok_parse = parse[3][0] <= 2e-4
    ok_client = plain[0] <= 2e-4
    ok_stale = bool(np.median(delays) <= 2 * PERIOD * 1e3)
    print("\ntargets")
    print(
        f"   parse + validate ≤ 0.2 ms per frame (3 models, best): {'PASS' if ok_parse else 'FAIL'} ({parse[3][0] * 1e3:.3f} ms)"
    )
    print(
        f"   whole client path ≤ 0.2 ms per frame (3 models, best): {'PASS' if ok_client else 'FAIL'} ({plain[0] * 1e3:.3f} ms)"
    )
    print(
        f"   stale within 2 frame periods (median; max {delays.max():.1f} ms): {'PASS' if ok_stale else 'FAIL'}"
    )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
