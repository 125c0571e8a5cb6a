#!/usr/bin/env python3
"""Learned-pose reuse (thesis §6.1.1) figures, run on demand.

For every seed, runs each scenario as a two-round job in the simulated cell with a
fresh learned-poses file and prints, pooled over seeds × holes:

- time to tolerance in round 1 (corrected from the nominal start) and round 2
  (started from the learned pose): median, p95, max, and the round-2/round-1 ratio;
- learned starts used / discarded, holes inserted;
- stale-pose safety: with injected drift (the real joint zeros creep after the
  learning round, unknown to the controller and to the taught frames), the number
  of round-2 holes whose learned start put the tool further from the target than
  its round-1 start (true errors), and how many learned starts were discarded.

Scenarios:
  fixed       recipes/fixed_cube_learned.yaml  (thesis loop: PID, RMS 10, Tc = 10·Ts)
  fixed-dpc   the same cell with dpc's loop (deadbeat, mean 4/16, sequential decision)
  moving      recipes/moving_cube_learned.yaml (deadbeat, sequential decision, drifting cube)
  stepping    moving + the cube nudged 3 mm / 0.4° at every approach (as moving_cube_pose)
  drift       moving + joint-zero creep of --drift-deg-h on J2/J3/J5 (stale learned poses)

    .venv/bin/python benchmarks/bench_learned.py                # 20 seeds, all scenarios
    .venv/bin/python benchmarks/bench_learned.py --seeds 5 --scenarios fixed moving
"""

from __future__ import annotations

import argparse
import functools
import json
import math
import multiprocessing as mp
import sys
import tempfile
from pathlib import Path
from typing import Any

import numpy as np

REPO = Path(__file__).resolve().parent.parent
SCENARIOS: dict[str, tuple[str, tuple[str, ...]]] = {
    "fixed": ("fixed_cube_learned", ()),
    "fixed-dpc": (
        "fixed_cube_learned",
        (
            "controller.config.inner.plugin=deadbeat",
            "filter.kind=mean",
            "filter.window=4",
            "filter.fine_window=16",
            "filter.early_decision=0.95",
            "wait.strategy=until_consumed",
        ),
    ),
    "moving": ("moving_cube_learned", ()),
    "stepping": (
        "moving_cube_learned",
        (
            "devices.tracker.config.part_motion.step_between_holes_mm=3.0",
            "devices.tracker.config.part_motion.step_between_holes_deg=0.4",
        ),
    ),
    "drift": ("moving_cube_learned", ()),
}


@functools.cache
def _plugins() -> Any:
    """The installed plugins (one plugin manager per process)."""
    from dpc.manager import load_manager

    return load_manager()


def _norm(err: dict[str, float] | None) -> float:
    if not err:
        return math.nan
    return float(math.sqrt(sum(err[a] ** 2 for a in ("x", "y", "z"))))


def run_one(args: tuple[str, int, float]) -> dict[str, Any]:
    """One two-round job; the per-hole figures of both rounds."""
    scenario, seed, drift = args
    from dpc.job import Job
    from dpc.recipe.loader import load_recipe

    name, overrides = SCENARIOS[scenario]
    with tempfile.TemporaryDirectory() as tmp:
        # the learned poses in the run folder: a file a recipe names must lie in the
        # recipe's folder or the run folder
        sets = [*overrides, f"controller.config.file={tmp}/run/learned.json", "rounds=2"]
        if scenario == "drift":
            sets.append(
                f"devices.robot.config.joint_drift_deg_per_h=[0,{drift},{-drift},0,{drift},0]"
            )
        loaded = load_recipe(REPO / "recipes" / f"{name}.yaml", sets, manager=_plugins())
        outcome = Job(loaded, Path(tmp) / "run", seed=seed, manager=_plugins(), plots=False).run()
        report = json.loads((Path(tmp) / "run" / "report.json").read_text())
    holes: dict[int, dict[str, dict[str, Any]]] = {}
    for rnd in report["rounds"]:
        holes[rnd["round"]] = {h["id"]: h for h in rnd["holes"]}
    rows = []
    for hole_id, h2 in holes.get(2, {}).items():
        h1 = holes[1].get(hole_id)
        if h1 is None:
            continue
        learned = h2.get("learned") or {}
        start = learned.get("start")
        r2_start = (
            _norm(learned.get("learned_start_error_true"))
            if start == "discarded"
            else _norm(h2.get("initial_error_true"))
        )
        rows.append(
            {
                "seed": seed,
                "hole": hole_id,
                "t1": h1["time_to_tolerance_s"],
                "t2": h2["time_to_tolerance_s"],
                "inserted": [h1["status"] == "inserted", h2["status"] == "inserted"],
                "start": start,
                "start1_true_mm": _norm(h1.get("initial_error_true")),
                "start2_true_mm": r2_start,
            }
        )
    return {"seed": seed, "status": outcome.status, "rows": rows}


def _stats(values: list[float | None]) -> str:
    arr = np.array([v for v in values if v is not None], dtype=float)
    if arr.size == 0:
        return "n/a"
    return (
        f"median {np.median(arr):.3f} s  p95 {np.percentile(arr, 95):.3f} s  "
        f"max {arr.max():.3f} s  (n={arr.size})"
    )


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    p.add_argument("--seeds", type=int, default=20)
    p.add_argument("--scenarios", nargs="+", default=list(SCENARIOS), choices=list(SCENARIOS))
    p.add_argument("--drift-deg-h", type=float, default=6.0, help="joint creep of 'drift' (deg/h)")
    p.add_argument("--jobs", type=int, default=2)
    p.add_argument("--json", type=Path, default=None, help="write all rows to this file")
    a = p.parse_args(argv)
    every: dict[str, list[dict[str, Any]]] = {}
    ok = True
    with mp.get_context("spawn").Pool(a.jobs) as pool:
        for scenario in a.scenarios:
            work = [(scenario, seed, a.drift_deg_h) for seed in range(a.seeds)]
            runs = pool.map(run_one, work)
            rows = [r for run in runs for r in run["rows"]]
            every[scenario] = rows
            t1 = [r["t1"] for r in rows]
            t2 = [r["t2"] for r in rows]
            m1 = np.nanmedian([v for v in t1 if v is not None])
            m2 = np.nanmedian([v for v in t2 if v is not None])
            worse = [
                r
                for r in rows
                if r["start"] in ("learned", "discarded")
                and r["start2_true_mm"] > r["start1_true_mm"]
            ]
            print(f"\n== {scenario}: {SCENARIOS[scenario][0]} {' '.join(SCENARIOS[scenario][1])}")
            print(f"  round 1 time to tolerance  {_stats(t1)}")
            print(f"  round 2 time to tolerance  {_stats(t2)}")
            print(f"  round 2 / round 1 median   {m2 / m1:.0%}")
            starts = [r["start"] for r in rows]
            print(
                f"  round 2 starts: learned {starts.count('learned')}, discarded "
                f"{starts.count('discarded')}, nominal {starts.count('nominal')} of {len(rows)}"
            )
            ins = sum(all(r["inserted"]) for r in rows)
            print(f"  holes inserted in both rounds {ins}/{len(rows)}")
            s1 = np.array([r["start1_true_mm"] for r in rows])
            s2 = np.array([r["start2_true_mm"] for r in rows])
            print(
                f"  true start error round 1 median {np.nanmedian(s1):.3f} mm, round 2 (learned or "
                f"discarded start) median {np.nanmedian(s2):.3f} mm, max {np.nanmax(s2):.3f} mm"
            )
            print(f"  learned starts further from the target than round 1's: {len(worse)}")
            if scenario in ("fixed", "fixed-dpc", "moving"):
                passed = m2 <= 0.5 * m1 and m2 <= 0.5
                ok &= passed
                print(
                    f"  target round 2 ≤ 50 % of round 1 and ≤ 0.5 s: {'PASS' if passed else 'FAIL'}"
                )
            if scenario == "drift":
                ok &= not worse
                print(
                    f"  target no stale start further than round 1's: {'PASS' if not worse else 'FAIL'}"
                )
    if a.json:
        a.json.write_text(json.dumps(every, indent=1))
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
