#!/usr/bin/env python3
"""Accuracy of path correction while moving (``follow_path``, issue 16), run on demand.

Runs ``recipes/follow_path.yaml`` (teach the user frame and the TCP, then a 100 mm line
over the cube's top edge and a full circle of radius 40 mm round hole H1, both corrected
while moving) in the simulated cell over seeds, tool speeds and dynamics presets (robot
and tracker preset, the path predictor told the same preset), and prints per variant
and path, pooled over the seeds (figures after the 10 mm lead-in, by ground truth):

- the true deviation from the path (RMS and max per run: the median, p95 and worst of
  them over the seeds), the uncorrected one (what the same robot did without the
  offsets: the sim's shadow response), the true orientation error;
- where the correction was worse than uncorrected: samples, and by how much at most
  (the uncorrected path may cross the nominal one, where noise decides);
- the paths "followed" (measured deviation over 5 frames within the recipe's 0.1 mm);
- the ripple of the true deviation (its part faster than a 7-frame mean: ringing of the
  structural mode, jitter of the corrections), corrected vs uncorrected: the correction
  must not excite the mode;
- CPU time per job;

then the issue's targets (nominal dynamics): PASS/FAIL.

    .venv/bin/python benchmarks/bench_path.py              # default: 20 seeds; nominal at 10/20/50 mm/s, ideal and pessimistic at 20
    .venv/bin/python benchmarks/bench_path.py --quick      # 3 seeds, nominal at 20 and 50 mm/s
    .venv/bin/python benchmarks/bench_path.py --variants pessimistic:50 pessimistic@nominal:20 --seeds 5

A variant is ``DYNAMICS:SPEED`` or ``DYNAMICS@MODEL:SPEED`` (the cell on DYNAMICS, the
predictor assuming MODEL: a mismatched model).

``--robot fanuc`` runs ``recipes/follow_path_fanuc.yaml`` instead: the same paths with
the robot behind the Fanuc DPM protocol, against the loopback emulator around the same
simulated arm (real time: about a minute per job; default one worker):

    .venv/bin/python benchmarks/bench_path.py --robot fanuc --seeds 3 --variants nominal:20 nominal:50
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
import time
from collections import defaultdict
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path
from typing import Any

import numpy as np

REPO = Path(__file__).resolve().parent.parent
RECIPES = {
    "sim": REPO / "recipes" / "follow_path.yaml",
    "fanuc": REPO / "recipes" / "follow_path_fanuc.yaml",
}
PATH_STEPS = (2, 3)  # the follow_path steps of the recipe (--recipe: its own)
DEFAULT_VARIANTS = ("nominal:10", "nominal:20", "nominal:50", "ideal:20", "pessimistic:20")
QUICK_VARIANTS = ("nominal:20", "nominal:50")


def parse_variant(text: str) -> tuple[str, str, float]:
    """``DYNAMICS[@MODEL]:SPEED`` → (cell dynamics, model, speed mm/s)."""
    try:
        dyn, speed = text.split(":")
        cell, _, model = dyn.partition("@")
        v = float(speed)
    except ValueError:
        raise SystemExit(f"bench_path: bad variant {text!r} (DYNAMICS[@MODEL]:SPEED)") from None
    if cell not in ("ideal", "nominal", "pessimistic") or (model or cell) not in (
        "ideal",
        "nominal",
        "pessimistic",
    ):
        raise SystemExit(f"bench_path: unknown dynamics in {text!r}")
    return cell, model or cell, v


def overrides(
    cell: str,
    model: str,
    speed: float,
    robot: str = "sim",
    path_steps: tuple[int, ...] = PATH_STEPS,
) -> list[str]:
    arm = (
        "devices.robot.config.emulator.dynamics"
        if robot == "fanuc"
        else "devices.robot.config.dynamics"
    )
    out = [
        f"{arm}={cell}",
        f"devices.tracker.config.dynamics={cell}",
        f"estimator.response={model}",
    ]
    out += [f"steps[{i}].follow_path.speed_mm_s={speed:g}" for i in path_steps]
    return out


def follow_path_steps(recipe: Path) -> tuple[int, ...]:
    """The indices of a recipe's ``follow_path`` steps."""
    import yaml

    steps = yaml.safe_load(recipe.read_text(encoding="utf-8")).get("steps") or []
    return tuple(i for i, st in enumerate(steps) if isinstance(st, dict) and "follow_path" in st)


_MANAGER: Any = None


def _plugins() -> Any:
    """The installed plugins (one plugin manager per worker process)."""
    global _MANAGER
    if _MANAGER is None:
        from dpc.manager import load_manager

        _MANAGER = load_manager()
    return _MANAGER


def run_one(args: tuple[str, int, list[str], str, str]) -> dict[str, Any]:
    """One job in a worker: the report's path entries, exit code, CPU and wall time."""
    variant, seed, sets, _robot, recipe = args
    from dpc.job import Job
    from dpc.recipe.loader import load_recipe
    from dpc.report import Progress

    cpu0, wall0 = time.process_time(), time.perf_counter()
    with tempfile.TemporaryDirectory(prefix="bench-path-") as tmp:
        loaded = load_recipe(Path(recipe), sets, manager=_plugins())
        quiet = Progress(enabled=False, quiet=True)
        outcome = Job(loaded, Path(tmp), _plugins(), seed=seed, plots=False, progress=quiet).run()
        import json

        report = json.loads((Path(tmp) / "report.json").read_text(encoding="utf-8"))
    paths = [p for rnd in report["rounds"] for p in rnd.get("paths", [])]
    return {
        "variant": variant,
        "seed": seed,
        "exit": outcome.exit_code,
        "error": outcome.error,
        "paths": paths,
        "cpu_s": time.process_time() - cpu0,
        "wall_s": time.perf_counter() - wall0,
        "sim_s": report.get("sim_time_s"),
    }


def _q(values: list[float], p: float) -> float:
    return float(np.percentile(values, p)) if values else float("nan")


def summarize(results: list[dict[str, Any]]) -> dict[tuple[str, str], dict[str, Any]]:
    """Pooled figures per (variant, path id)."""
    groups: dict[tuple[str, str], list[dict[str, Any]]] = defaultdict(list)
    for r in results:
        for p in r["paths"]:
            groups[(r["variant"], p["id"])].append(p)
    out = {}
    for key, ps in groups.items():
        done = [p for p in ps if p["status"] != "aborted" and p.get("deviation_true_mm")]
        rms = [p["deviation_true_mm"]["rms"] for p in done]
        mx = [p["deviation_true_mm"]["max"] for p in done]
        unc = [p["uncorrected_true_mm"]["rms"] for p in done if p.get("uncorrected_true_mm")]
        ori = [p["orientation_true_deg"]["rms"] for p in done if p.get("orientation_true_deg")]
        ori_max = [p["orientation_true_deg"]["max"] for p in done if p.get("orientation_true_deg")]
        worse = [p["worse_than_uncorrected"] for p in done if p.get("worse_than_uncorrected")]
        rip = [p["ripple_true_mm"] for p in done if p.get("ripple_true_mm") is not None]
        rip_u = [
            p["ripple_uncorrected_mm"] for p in done if p.get("ripple_uncorrected_mm") is not None
        ]
        out[key] = {
            "runs": len(ps),
            "completed": len(done),
            "followed": sum(p["status"] == "followed" for p in ps),
            "rms_med": _q(rms, 50),
            "rms_p95": _q(rms, 95),
            "rms_worst": max(rms) if rms else float("nan"),
            "max_med": _q(mx, 50),
            "max_worst": max(mx) if mx else float("nan"),
            "unc_rms_med": _q(unc, 50),
            "unc_rms_min": min(unc) if unc else float("nan"),
            "unc_rms_max": max(unc) if unc else float("nan"),
            "ori_rms_worst": max(ori) if ori else float("nan"),
            "ori_rms_med": _q(ori, 50),
            "ori_max_worst": max(ori_max) if ori_max else float("nan"),
            "worse_samples": sum(w["samples"] for w in worse),
            "samples": sum(p["samples"] for p in done),
            "worse_excess_max": max((w["max_excess_mm"] for w in worse), default=0.0),
            "worse_runs": sum(w["samples"] > 0 for w in worse),
            "ripple_med": _q(rip, 50),
            "ripple_unc_med": _q(rip_u, 50),
        }
    return out


def print_table(stats: dict[tuple[str, str], dict[str, Any]]) -> None:
    head = (
        f"{'variant':<26} {'path':<10} {'ok':>6} {'followed':>8} {'rms med/p95/worst mm':>22} "
        f"{'max med/worst mm':>17} {'uncorr rms med [min-max]':>25} {'deg rms med/worst, max':>24} "
        f"{'worse samples (runs) max mm':>28} {'ripple corr/uncorr mm':>22}"
    )
    print(head)
    print("-" * len(head))
    for (variant, pid), s in sorted(stats.items()):
        print(
            f"{variant:<26} {pid:<10} {s['completed']:>3}/{s['runs']:<2} {s['followed']:>8} "
            f"{s['rms_med']:>7.3f}/{s['rms_p95']:.3f}/{s['rms_worst']:.3f} "
            f"{s['max_med']:>9.3f}/{s['max_worst']:.3f} "
            f"{s['unc_rms_med']:>12.2f} [{s['unc_rms_min']:.2f}-{s['unc_rms_max']:.2f}] "
            f"{s['ori_rms_med']:>11.4f}/{s['ori_rms_worst']:.4f}, {s['ori_max_worst']:.4f} "
            f"{s['worse_samples']:>9}/{s['samples']} ({s['worse_runs']}) {s['worse_excess_max']:.3f}"
            f" {s['ripple_med']:>13.4f}/{s['ripple_unc_med']:.4f}"
        )


def targets(
    stats: dict[tuple[str, str], dict[str, Any]], seeds: int
) -> list[tuple[str, bool, str]]:
    """The issue's targets on nominal dynamics: (text, pass, the figure)."""
    out = []

    def get(variant: str) -> list[dict[str, Any]]:
        return [s for (v, _), s in stats.items() if v == variant]

    for speed, rms_t, max_t in (("20", 0.10, 0.25), ("50", 0.20, None)):
        rows = get(f"nominal:{speed}")
        if not rows:
            continue
        worst = max(s["rms_worst"] for s in rows)
        out.append(
            (
                f"{speed} mm/s: true deviation RMS ≤ {rms_t} mm (every path, every seed)",
                worst <= rms_t,
                f"worst {worst:.3f} mm",
            )
        )
        if max_t is not None:
            mx = max(s["max_worst"] for s in rows)
            out.append(
                (
                    f"{speed} mm/s: true deviation max ≤ {max_t} mm",
                    mx <= max_t,
                    f"worst {mx:.3f} mm",
                )
            )
        lo = min(s["unc_rms_min"] for s in rows)
        hi = max(s["unc_rms_max"] for s in rows)
        med = float(np.median([s["unc_rms_med"] for s in rows]))
        out.append(
            (
                f"{speed} mm/s: uncorrected 1–3 mm (median of the runs' RMS)",
                1.0 <= med <= 3.0,
                f"median {med:.2f} mm, runs {lo:.2f}–{hi:.2f} mm",
            )
        )
        ok = all(s["completed"] == s["runs"] for s in rows)
        out.append(
            (
                f"{speed} mm/s: every path completed",
                ok,
                f"{sum(s['completed'] for s in rows)}/{sum(s['runs'] for s in rows)}",
            )
        )
    nominal = [s for (v, _), s in stats.items() if v.startswith("nominal:")]
    if nominal:
        ori = max(s["ori_rms_worst"] for s in nominal)
        out.append(
            (
                "orientation held within 0.05° RMS (nominal, every speed)",
                ori <= 0.05,
                f"worst {ori:.4f}°",
            )
        )
        worse = sum(s["worse_samples"] for s in nominal)
        total = sum(s["samples"] for s in nominal)
        exc = max(s["worse_excess_max"] for s in nominal)
        out.append(
            (
                "never worse than uncorrected anywhere (nominal, by ground truth)",
                worse == 0,
                f"{worse}/{total} samples worse, by at most {exc:.3f} mm",
            )
        )
    if seeds < 20:
        out.append((f"(only {seeds} seeds: the issue's targets are for 20)", False, "indicative"))
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    ap.add_argument(
        "--seeds", type=int, default=None, help="seeds per variant (default 20; --quick 3)"
    )
    ap.add_argument("--seed-start", type=int, default=1, help="first seed (default 1)")
    ap.add_argument("--variants", nargs="+", default=None, help="DYNAMICS[@MODEL]:SPEED ...")
    ap.add_argument("--quick", action="store_true", help="3 seeds, nominal at 20 and 50 mm/s")
    ap.add_argument(
        "--jobs", type=int, default=None, help="worker processes (default 2; --robot fanuc: 1)"
    )
    ap.add_argument(
        "--robot",
        choices=sorted(RECIPES),
        default="sim",
        help="sim: the sim robot (simulated time); fanuc: fanuc_dpm against the loopback "
        "emulator (real time)",
    )
    ap.add_argument(
        "--recipe",
        type=Path,
        default=None,
        help="another recipe in the simulated cell (its follow_path steps get the variants' "
        "speed), e.g. recipes/follow_path_tangent.yaml",
    )
    ap.add_argument(
        "--set",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="a recipe override for every job, e.g. --set steps[2].follow_path.extra_lag=false",
    )
    args = ap.parse_args(argv)
    if args.jobs is None:
        args.jobs = 1 if args.robot == "fanuc" else 2
    seeds = args.seeds if args.seeds is not None else (3 if args.quick else 20)
    variants = args.variants or list(QUICK_VARIANTS if args.quick else DEFAULT_VARIANTS)
    recipe = (args.recipe or RECIPES[args.robot]).resolve()
    if not recipe.is_file():
        raise SystemExit(f"bench_path: no recipe {recipe}")
    steps = follow_path_steps(recipe)
    tasks = []
    for v in variants:
        cell, model, speed = parse_variant(v)
        sets = overrides(cell, model, speed, args.robot, steps) + list(args.set)
        tasks += [
            (v, seed, sets, args.robot, str(recipe))
            for seed in range(args.seed_start, args.seed_start + seeds)
        ]
    print(
        f"bench_path: {len(variants)} variant(s) × {seeds} seed(s) = {len(tasks)} jobs, "
        f"{args.jobs} worker(s); recipe {recipe.relative_to(REPO) if recipe.is_relative_to(REPO) else recipe}; machine: {os.cpu_count()} CPU(s), "
        f"load {os.getloadavg()[0]:.1f}",
        flush=True,
    )
    t0 = time.perf_counter()
    results = []

    def done(r: dict[str, Any]) -> None:
        results.append(r)
        print(
            f"  [{len(results)}/{len(tasks)}] {r['variant']} seed {r['seed']}: exit {r['exit']}, "
            f"{r['cpu_s']:.1f} s CPU",
            file=sys.stderr,
            flush=True,
        )

    if args.jobs > 1:
        with ProcessPoolExecutor(max_workers=args.jobs) as pool:
            for r in pool.map(run_one, tasks):
                done(r)
    else:
        for t in tasks:
            done(run_one(t))
    wall = time.perf_counter() - t0
    failed = [r for r in results if r["exit"] != 0]
    for r in failed:
        print(f"  {r['variant']} seed {r['seed']}: exit {r['exit']}: {r['error']}")
    stats = summarize(results)
    print()
    print_table(stats)
    cpu = [r["cpu_s"] for r in results]
    sim = [r["sim_s"] for r in results if r["sim_s"]]
    walls = [r["wall_s"] for r in results]
    print(
        f"\nper job: CPU median {np.median(cpu):.1f} s (max {max(cpu):.1f} s), "
        + (
            f"simulated median {np.median(sim):.1f} s"
            if sim
            else f"wall median {np.median(walls):.1f} s"
        )
        + f"; all {len(tasks)} jobs in {wall:.0f} s wall"
    )
    print("\ntargets (nominal dynamics, after the 10 mm lead-in, by ground truth):")
    for text, ok, figure in targets(stats, seeds):
        print(f"  {'PASS' if ok else 'FAIL'}  {text}: {figure}")
    return 0 if not failed else 1


if __name__ == "__main__":
    sys.exit(main())
