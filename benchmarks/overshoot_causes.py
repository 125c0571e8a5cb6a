#!/usr/bin/env python3
"""Why the true error of dpc's loop leaves the band: the gross move, or the loop.

Runs the moving-cube job (``recipes/moving_cube_pose.yaml``, the Kalman estimator and
the ``predictive`` controller as shipped) on one dynamics preset of the simulated cell
over N seeds, and for every hole compares

- the **true overshoot** as ``bench_correction.py`` counts it: per x, y, z axis that
  starts outside the band, the largest excursion of the true error beyond zero against
  the sign of its value at the first estimate;
- the **overshoot of the gross move's tail alone**: the same excursion of the true error
  the arm would have had if nothing had been sent (true error + the arm motion the
  estimator's response model predicts from every offset it commanded; the same chain
  the simulator runs, backlash aside), counted only up to the time by which the first
  offset can have moved the arm by 63 % (first offset + one ITP + dead time + servo
  lag). An excursion beyond the band there is the gross move's ringing crossing zero
  on an axis that started close to its target, before any correction can act: no loop
  can prevent it on that cell.

A hole out of the band whose tail alone stays inside it is the loop's own. The engine's
code is not changed: the estimator's ``_estimate``/``commanded`` are wrapped in this
process only to read what it predicts (instrumentation).

    .venv/bin/python benchmarks/overshoot_causes.py --dynamics pessimistic --seeds 20
    .venv/bin/python benchmarks/overshoot_causes.py --dynamics nominal --seeds 20 --set estimator.ringing_standoff=0
"""

from __future__ import annotations

import argparse
import io
import sys
import tempfile
from pathlib import Path
from typing import Any

import numpy as np

REPO = Path(__file__).resolve().parent.parent
TOL_MM = 0.05


def _instrument(holes: list[dict[str, Any]], seed: list[int]) -> None:
    """Wrap the Kalman estimator to record, per hole, the true error, the predicted arm
    motion at every estimate and the time of the first offset commanded."""
    import dpc.correction as correction
    import dpc.estimator as estimator
    from dpc.spatial import uframe_error

    cls = estimator.KalmanEstimator
    est_fn, cmd_fn, make_fn = cls._estimate, cls.commanded, correction.CorrectionLoop._estimator

    def _estimate(self, desired, tool, now_s):  # type: ignore[no-untyped-def]
        out = est_fn(self, desired, tool, now_s)
        rec = self.__dict__.setdefault("_causes", None)
        if rec is None:
            rec = {"seed": seed[0], "t": [], "true": [], "motion": [], "first": None}
            rec["hole"] = sum(1 for h in holes if h["seed"] == seed[0]) + 1
            self._causes = rec
            holes.append(rec)
        truth = self._truth.true_poses()
        desired_true = self.target.true_desired2sensor(truth)
        e = uframe_error(truth[self.tool_model], desired_true, self.uframe2sensor).as_array()
        rec["t"].append(now_s)
        rec["true"].append(e[:3])
        rec["motion"].append(self.predictor.motion_at(now_s)[:3].copy())
        return out

    def commanded(self, t_s, offset, **kwargs):  # type: ignore[no-untyped-def]
        rec = self.__dict__.get("_causes")
        if rec is not None and rec["first"] is None and np.any(np.asarray(offset)[:3]):
            rec["first"] = t_s
        return cmd_fn(self, t_s, offset, **kwargs)

    def make(self, target, t0):  # type: ignore[no-untyped-def]
        est = make_fn(self, target, t0)
        est._truth = self.truth
        return est

    cls._estimate = _estimate
    cls.commanded = commanded
    correction.CorrectionLoop._estimator = make


def causes(
    hole: dict[str, Any], dead_s: float, lag_s: float, itp_s: float, all_axes: bool = False
) -> tuple[float, float, float, float]:
    """(true overshoot, the tail alone's overshoot before the first offset can have moved
    the arm at all, before it can have moved it by 63 %, and over the whole hole), mm."""
    t = np.asarray(hole["t"])
    true = np.asarray(hole["true"])
    alone = true + np.asarray(hole["motion"])  # the error had nothing been sent
    first = hole["first"] if hole["first"] is not None else np.inf
    unmoved = t <= first + itp_s + dead_s
    before = t <= first + itp_s + dead_s + lag_s
    total = strict = tail = whole = 0.0
    for i in range(3):
        if (abs(true[0, i]) <= TOL_MM and not all_axes) or true[0, i] == 0.0:
            continue
        sign = np.sign(true[0, i])
        total = max(total, float(np.max(-true[:, i] * sign)))
        strict = max(strict, float(np.max(-alone[unmoved, i] * sign, initial=0.0)))
        tail = max(tail, float(np.max(-alone[before, i] * sign, initial=0.0)))
        whole = max(whole, float(np.max(-alone[:, i] * sign, initial=0.0)))
    return total, strict, tail, whole


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--dynamics", default="pessimistic", help="ideal | nominal | pessimistic")
    ap.add_argument("--seeds", type=int, default=20, help="seeds 1..N (default 20)")
    ap.add_argument(
        "--all-axes",
        action="store_true",
        help="count every axis, also one that starts inside the band (report.json's "
        "overshoot_true_mm); default: only axes that start outside it",
    )
    ap.add_argument("--set", dest="overrides", action="extend", nargs="+", default=[])
    args = ap.parse_args(argv)

    from dpc.job import Job
    from dpc.manager import load_manager
    from dpc.recipe.loader import load_recipe
    from dpc.report import Progress
    from dpc.response import ROBOT_PRESETS

    holes: list[dict[str, Any]] = []
    seed = [0]
    _instrument(holes, seed)
    manager = load_manager()
    dyn = args.dynamics
    overrides = [
        f"devices.robot.config.dynamics={dyn}",
        f"devices.tracker.config.dynamics={dyn}",
        f"estimator.response={dyn}",
        *args.overrides,
    ]
    for s in range(1, args.seeds + 1):
        seed[0] = s
        loaded = load_recipe(REPO / "recipes" / "moving_cube_pose.yaml", overrides, manager=manager)
        with tempfile.TemporaryDirectory(prefix="dpc-causes-") as tmp:
            progress = Progress(stream=io.StringIO(), enabled=False)
            Job(loaded, Path(tmp), seed=s, progress=progress, plots=False, manager=manager).run()
    resp = ROBOT_PRESETS[dyn]
    rows = [
        (h, *causes(h, resp.dead_time_s, resp.servo_lag_s, 0.008, args.all_axes)) for h in holes
    ]
    out = [r for r in rows if r[1] > TOL_MM]
    strict = [r for r in out if r[2] > TOL_MM]
    tail = [r for r in out if r[3] > TOL_MM]
    print(f"{dyn}, {args.seeds} seeds, {len(rows)} holes; --set {' '.join(args.overrides) or '-'}")
    print(f"  true overshoot out of the band (> {TOL_MM:g} mm): {len(out)} holes")
    print(
        f"    the gross move's tail alone out of the band before any offset moved the arm: {len(strict)}"
    )
    print(f"    the tail alone out of the band before the first offset can act (63 %): {len(tail)}")
    print(f"    the loop's own: {len(out) - len(tail)}")
    for h, total, unmoved, alone, whole in out:
        cause = "tail" if alone > TOL_MM else "loop"
        print(
            f"    seed {h['seed']:3d} hole #{h['hole']}: {total:.3f} mm (tail alone "
            f"{unmoved:.3f} before the arm moved, {alone:.3f} before 63 %, {whole:.3f} over "
            f"the hole) {cause}"
        )
    return 0


if __name__ == "__main__":
    sys.exit(main())
