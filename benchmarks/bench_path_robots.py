#!/usr/bin/env python3
"""follow_path on the robots behind ABB EGM and KUKA RSI (their loopback emulators, real
time) against the sim robot (simulated time), on the same simulated cell: run on demand.

Each job is the robot's path recipe (``recipes/follow_path_{kuka_rsi,abb_egm}.yaml``;
``recipes/follow_path.yaml`` for ``sim``) with the user frame and the TCP given (no
teaching, so only the robots differ): the 100 mm line over the cube's top edge and the
full circle of radius 40 mm round hole H1, at ``--speed`` mm/s, nominal dynamics of the
arm and the tracker, the path predictor told the same. Per robot and path, over the
seeds (after the 10 mm lead-in, by the sim tracker's ground truth): the true deviation
(RMS and max per run: median and worst over the seeds), the uncorrected one (the arm's
shadow: the sim robot and the KUKA emulator's arm run the path themselves; in EGM pose
mode the arm follows the stream, so there is none), the true orientation RMS, the
frames per second the path loop got, the paths judged "followed" and those stopped on
the way ("stop": the figures are of the paths that ran to their end). Real-time jobs
run one after the other (never in parallel: they share the machine with their emulator).

    .venv/bin/python benchmarks/bench_path_robots.py                  # 3 seeds, 20 mm/s, sim + kuka_rsi + abb_egm
    .venv/bin/python benchmarks/bench_path_robots.py --seeds 5 --speed 50 --robots kuka_rsi
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np
import yaml

REPO = Path(__file__).resolve().parent.parent
RECIPES = {
    "sim": REPO / "recipes" / "follow_path.yaml",
    "kuka_rsi": REPO / "recipes" / "follow_path_kuka_rsi.yaml",
    "abb_egm": REPO / "recipes" / "follow_path_abb_egm.yaml",
}


def quick_recipe(robot: str, speed: float, out: Path) -> Path:
    """The robot's path recipe with the true user frame and TCP given, the two paths."""
    from dpc_sim.robot import SimRobotConfig
    from dpc_sim.world import default_sensor2world

    from dpc.spatial import invert, pose_from_xyzwpr, xyzwpr_from_pose

    data = yaml.safe_load(RECIPES[robot].read_text())
    cfg = SimRobotConfig()
    uframe2sensor = invert(default_sensor2world()) @ pose_from_xyzwpr(cfg.uframe2world)
    data["uframe"] = [round(float(v), 6) for v in xyzwpr_from_pose(uframe2sensor)]
    data["tcp"] = list(cfg.true_tcp)
    data["part"] = str(REPO / "recipes" / "parts" / "thesis_cube.yaml")
    steps = [s for s in data["steps"] if "follow_path" in s]
    for s in steps:
        s["follow_path"]["speed_mm_s"] = speed
    data["steps"] = steps
    path = out / f"{robot}.yaml"
    path.write_text(yaml.safe_dump(data))
    return path


def run_one(robot: str, seed: int, speed: float, root: Path) -> dict[str, Any]:
    from dpc.job import Job
    from dpc.manager import PluginManager
    from dpc.recipe.loader import load_recipe

    out = root / f"{robot}-{seed}"
    out.mkdir(parents=True, exist_ok=True)
    manager = PluginManager()
    manager.load_entrypoints()
    recipe = load_recipe(quick_recipe(robot, speed, out), [f"seed={seed}"], manager=manager)
    t0 = time.perf_counter()
    outcome = Job(recipe, out / "run", manager, plots=False).run()
    wall = time.perf_counter() - t0
    report = json.loads((out / "run" / "report.json").read_text())
    paths = report["rounds"][0]["paths"] if report.get("rounds") else []
    rows = {}
    for p in paths:
        fps = None
        csv = out / "run" / p["data"]
        if csv.is_file():
            t = np.loadtxt(csv, delimiter=",", skiprows=1, usecols=0, ndmin=1)
            fps = (len(t) - 1) / float(t[-1] - t[0]) if len(t) > 1 else None
        rows[p["id"]] = p | {"fps": fps}
    return {"status": outcome.status.value, "error": outcome.error, "paths": rows, "wall_s": wall}


def _fmt(values: list[float]) -> str:
    if not values:
        return "-"
    return f"{np.median(values):.3f} / {max(values):.3f}"


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--seeds", type=int, default=3)
    ap.add_argument("--speed", type=float, default=20.0, help="tool speed (mm/s)")
    ap.add_argument("--robots", nargs="+", default=list(RECIPES), choices=list(RECIPES))
    args = ap.parse_args(argv)
    print(f"follow_path over the robots: {args.seeds} seeds, {args.speed:g} mm/s, nominal dynamics")
    results: dict[str, list[dict[str, Any]]] = {}
    with tempfile.TemporaryDirectory(prefix="bench-path-robots-") as tmp:
        for robot in args.robots:
            results[robot] = []
            for seed in range(1, args.seeds + 1):
                res = run_one(robot, seed, args.speed, Path(tmp))
                results[robot].append(res)
                print(
                    f"  {robot} seed {seed}: {res['status']} in {res['wall_s']:.1f} s"
                    + (f" ({res['error']})" if res["error"] else ""),
                    flush=True,
                )
    print()
    head = (
        f"{'robot':9} {'path':10} {'followed':5} {'stop':4} {'true RMS med/worst':19} {'true max med/worst':19} "
        f"{'uncorr RMS med':14} {'orient RMS worst':16} {'frames/s':8}"
    )
    print(head)
    print("-" * len(head))
    for robot, runs in results.items():
        for pid in ("top_edge", "circle_H1"):
            entries = [r["paths"][pid] for r in runs if pid in r["paths"]]
            # the figures of the paths that ran to their end (an aborted one stopped early)
            done = [e for e in entries if e["status"] != "aborted" and e.get("deviation_true_mm")]
            rms = [e["deviation_true_mm"]["rms"] for e in done]
            mx = [e["deviation_true_mm"]["max"] for e in done]
            unc = [e["uncorrected_true_mm"]["rms"] for e in done if e.get("uncorrected_true_mm")]
            ori = [e["orientation_true_deg"]["rms"] for e in done if e.get("orientation_true_deg")]
            fps = [e["fps"] for e in entries if e.get("fps")]
            followed = sum(e["status"] == "followed" for e in entries)
            aborted = sum(e["status"] == "aborted" for e in entries) + sum(
                pid not in r["paths"] for r in runs
            )
            print(
                f"{robot:9} {pid:10} {followed}/{len(runs):<3} {aborted:<4} {_fmt(rms):19} {_fmt(mx):19} "
                f"{(f'{np.median(unc):.3f}' if unc else '-'):14} "
                f"{(f'{max(ori):.4f}°' if ori else '-'):16} {(f'{np.median(fps):.1f}' if fps else '-'):8}"
            )
    return 0


if __name__ == "__main__":
    sys.exit(main())
