#!/usr/bin/env python3
"""Figures of the run history and live view (plugin ``dpc_history``), run on demand.

1. recording: the time the history plugin takes on the job's thread per hole (its
   hooks, timed around them) and the job's wall time with and without recording
   (moving_cube_pose, simulated clock, 4 holes) — target ≤ 5 ms per hole; the loop's
   compute per cycle (engine_compute_ms) with and without — target: unchanged;
2. live view: moving_cube_ctrack (real time over loopback, 29 Hz, 4 holes) without a
   live view, then with ``--live`` and headless chromium connected: the page's display
   lag (publish → drawn) and the loop's compute per cycle — targets ≤ 200 ms and ≤ 5 %;
3. ``dpc history holes`` over 10,000 recorded runs (40,000 hole results) on SQLite,
   as a command (with Python's start-up) and in-process — target ≤ 1 s.

    .venv/bin/python benchmarks/bench_history.py            # everything (~3 min)
    .venv/bin/python benchmarks/bench_history.py --skip-live --runs 2000
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
import threading
import time
import uuid
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tests"))


def _job(recipe: str, out: Path, options: dict | None = None, overrides=()):
    from dpc.job import Job
    from dpc.recipe.loader import load_recipe

    loaded = load_recipe(ROOT / "recipes" / f"{recipe}.yaml", list(overrides))
    t0 = time.perf_counter()
    outcome = Job(loaded, out, plots=False, options=options or {}).run()
    wall = time.perf_counter() - t0
    report = json.loads((out / "report.json").read_text())
    return outcome, wall, report["meta"].get("engine_compute_ms", {})


def bench_recording(tmp: Path, repeats: int) -> None:
    from dpc_history import session as sess

    spent: list[float] = []
    holes = [0]

    def timed(fn):
        def wrapper(self, *a, **k):
            t0 = time.perf_counter()
            try:
                return fn(self, *a, **k)
            finally:
                spent.append(time.perf_counter() - t0)

        return wrapper

    orig = sess.Session.__init__, sess.Session.hole_done, sess.Session.finish
    sess.Session.__init__ = timed(orig[0])
    sess.Session.hole_done = timed(orig[1])
    sess.Session.finish = timed(orig[2])
    on, off, c_on, c_off, per_hole = [], [], [], [], []
    try:
        db = tmp / "bench.sqlite"
        _job("moving_cube_pose", tmp / "warm", {"history": str(db)})  # imports, schema
        for k in range(repeats):
            spent.clear()
            outcome, wall, comp = _job("moving_cube_pose", tmp / f"on{k}", {"history": str(db)})
            holes[0] = len(outcome.holes)
            per_hole.append(sum(spent) / holes[0])
            on.append(wall)
            c_on.append(comp["median"])
            _, wall, comp = _job("moving_cube_pose", tmp / f"off{k}", {"history": "off"})
            off.append(wall)
            c_off.append(comp["median"])
    finally:
        sess.Session.__init__, sess.Session.hole_done, sess.Session.finish = orig
    print("1. recording (moving_cube_pose, 4 holes, simulated clock, SQLite)")
    print(
        f"   plugin time on the job thread per hole: median {1e3 * statistics.median(per_hole):.2f} ms,"
        f" max {1e3 * max(per_hole):.2f} ms  (target ≤ 5 ms; includes waiting for the writer at the end)"
    )
    d = [(a - b) / holes[0] for a, b in zip(on, off, strict=True)]
    print(
        f"   job wall time: with {statistics.median(on):.3f} s, without {statistics.median(off):.3f} s"
        f" → {1e3 * statistics.median(d):+.1f} ms per hole (median of {repeats} pairs; noisy)"
    )
    print(
        f"   loop compute per cycle: with {statistics.median(c_on):.3f} ms, without "
        f"{statistics.median(c_off):.3f} ms (median of the runs' medians)"
    )
    from dpc_history import plugin

    class J:  # a job without a session: what dpc_on_cycle costs every cycle
        pass

    j, n = J(), 200_000
    t0 = time.perf_counter()
    for _ in range(n):
        plugin.dpc_on_cycle(None, j)
    print(
        f"   the plugin's dpc_on_cycle without --live: {1e9 * (time.perf_counter() - t0) / n:.0f} ns per cycle"
    )


def bench_live(tmp: Path) -> None:
    import browser

    reason = browser.why_not()
    if reason:
        print(f"2. live view: skipped: {reason}")
        return
    _, wall0, c0 = _job("moving_cube_ctrack", tmp / "ct_off", {"history": "off"})
    port_holder: dict = {}

    import socket

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    result: dict = {}

    def run() -> None:
        result["r"] = _job(
            "moving_cube_ctrack", tmp / "ct_on", {"history": "off", "live": ("127.0.0.1", port)}
        )

    th = threading.Thread(target=run, daemon=True)
    th.start()
    import urllib.request

    url = f"http://127.0.0.1:{port}/"
    for _ in range(300):
        try:
            urllib.request.urlopen(url, timeout=1).close()
            break
        except OSError:
            time.sleep(0.1)
    lag = None
    with browser.chromium() as driver:
        driver.get(url)
        while th.is_alive():
            lag = driver.execute_script("return window.dpcLag && window.dpcLag()") or lag
            time.sleep(0.5)
        th.join()
        lags = driver.execute_script("return window.dpcLive.lags")
    _, wall1, c1 = result["r"]
    del port_holder
    print("2. live view (moving_cube_ctrack: real time, 29 Hz C-Track over loopback, 4 holes)")
    if lags:
        lags = sorted(lags)
        q = lambda f: lags[min(len(lags) - 1, int(f * len(lags)))]  # noqa: E731
        print(
            f"   display lag (server publish → page drawn) over {len(lags)} updates: median "
            f"{q(0.5):.0f} ms, p95 {q(0.95):.0f} ms, max {lags[-1]:.0f} ms  (target ≤ 200 ms)"
        )
    ch = 100 * (c1["median"] - c0["median"]) / c0["median"]
    print(
        f"   loop compute per cycle: without view {c0['median']:.3f} ms (p95 {c0['p95']:.3f}), with "
        f"browser {c1['median']:.3f} ms (p95 {c1['p95']:.3f}) → {ch:+.1f} %  (target ≤ 5 %)"
    )
    print(f"   job wall time {wall0:.1f} s without, {wall1:.1f} s with")


def bench_holes(tmp: Path, n_runs: int) -> None:
    from dpc_history.store import HistoryStore
    from history_writer import ops

    db = tmp / "big.sqlite"
    store = HistoryStore(str(db))
    t0 = time.perf_counter()
    batch = []
    for k in range(n_runs):
        batch += ops(str(uuid.uuid4()), k)
        if len(batch) > 3000:
            store.apply_all(batch)
            batch = []
    store.apply_all(batch)
    fill = time.perf_counter() - t0
    from dpc_history.spc import hole_stats

    times = []
    for _ in range(3):
        t0 = time.perf_counter()
        stats = hole_stats(store.hole_rows())
        times.append(time.perf_counter() - t0)
    store.close()
    env = {**os.environ, "DPC_HISTORY": str(db)}
    cmd = []
    for _ in range(3):
        t0 = time.perf_counter()
        subprocess.run([str(ROOT / ".venv/bin/dpc"), "history", "holes"], env=env, check=True,
                       stdout=subprocess.DEVNULL)  # fmt: skip
        cmd.append(time.perf_counter() - t0)
    print(
        f"3. dpc history holes over {n_runs} runs ({4 * n_runs} hole results, SQLite; filled in {fill:.1f} s)"
    )
    print(
        f"   in-process query + statistics: best {min(times):.3f} s, median {statistics.median(times):.3f} s"
        f" ({len(stats)} holes)"
    )
    print(
        f"   the command (Python start-up, plugins, query, print): best {min(cmd):.3f} s, median "
        f"{statistics.median(cmd):.3f} s  (target ≤ 1 s)"
    )


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=10_000)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--skip-live", action="store_true")
    args = ap.parse_args()
    print(f"machine: {os.cpu_count()} cores ({_cpu()}); python {sys.version.split()[0]}")
    with tempfile.TemporaryDirectory(prefix="dpc-bench-history-") as d:
        tmp = Path(d)
        bench_recording(tmp, args.repeats)
        if not args.skip_live:
            bench_live(tmp)
        bench_holes(tmp, args.runs)
    return 0


def _cpu() -> str:
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return "unknown CPU"


if __name__ == "__main__":
    sys.exit(main())
