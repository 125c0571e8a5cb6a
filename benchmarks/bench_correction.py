#!/usr/bin/env python3
"""Speed and accuracy figures of dpc's correction loop, run on demand.

Runs the moving-cube job (``recipes/moving_cube_pose.yaml``: teach the user frame,
the TCP and four approach poses, then correct and insert four holes of a cube that
steps between holes and drifts) for every controller over many seeds in the
simulated cell, and prints:

1. per-hole statistics pooled over the seeds: holes inserted, time to tolerance and
   to insertion, cycles, overshoot (relative and absolute, from ``log.csv``), true
   final error, measured initial error;
2. engine compute per correction cycle (``JobContext.compute_s``);
3. the simulated-time speed factor of the whole job (``report.json``);
4. a "targets" block: PASS/FAIL against the issue's targets.

Every loop runs on every dynamics preset of the simulated cell (robot and tracker:
``ideal``, ``nominal``, ``pessimistic``) side by side: dpc's loop (``kalman+predictive``:
the Kalman estimator on the commanded offsets with the cell's response model, the
delay-aware deadbeat), ``kalman+direct``, the first dpc loop (``window+deadbeat``:
short/long mean window, wait until consumed) and the thesis-faithful anchors
(``thesis+pid``, ``thesis+direct``: RMS over 10 frames, a fixed wait of 10 frames,
Tc = 10·Ts, stop at the tolerance).

    .venv/bin/python benchmarks/bench_correction.py                 # full default (16 variants × 20 seeds)
    .venv/bin/python benchmarks/bench_correction.py --quick         # smoke check: 3 seeds, dpc's loop on nominal
    .venv/bin/python benchmarks/bench_correction.py --loops thesis+pid --dynamics nominal --seeds 50
    .venv/bin/python benchmarks/bench_correction.py --set estimator.shaping=zvd --keep runs/bench

See benchmarks/README.md for what every figure means.
"""

from __future__ import annotations

import argparse
import csv
import functools
import inspect
import io
import json
import math
import multiprocessing as mp
import os
import sys
import tempfile
import time
from collections import defaultdict
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from bench_figures import _load, machine  # the same folder (run as a script)

REPO = Path(__file__).resolve().parent.parent
DEFAULT_RECIPE = REPO / "recipes" / "moving_cube_pose.yaml"
DYNAMICS = ("ideal", "nominal", "pessimistic")
WINDOW_LOOP = ("estimator.kind=window",)
THESIS_OVERRIDES = (
    "estimator.kind=window",
    "filter.kind=rms",
    "filter.window=10",
    "filter.fine_window=null",
    "wait.strategy=fixed",
    "wait.fixed_frames=10",
    "tolerance.goal_position_mm=null",
    "tolerance.goal_orientation_deg=null",
)
LOOPS: dict[str, tuple[str, tuple[str, ...]]] = {
    # name: (controller, overrides); the kalman loops get estimator.response=<dynamics>
    "kalman+predictive": ("predictive", ("estimator.kind=kalman",)),
    "kalman+direct": ("direct", ("estimator.kind=kalman",)),
    "kalman+pid(simc)": (
        "pid",
        (
            "estimator.kind=kalman",
            "controller.config.tuning=simc",
            "controller.config.measurement_delay_s=0",
            "controller.config.nominal_interval_s=0.1",
        ),
    ),
    "window+deadbeat": ("deadbeat", WINDOW_LOOP),
    "thesis+pid": ("pid", THESIS_OVERRIDES),
    "thesis+direct": ("direct", THESIS_OVERRIDES),
}
DEFAULT_LOOPS = (
    "kalman+predictive",
    "kalman+direct",
    "window+deadbeat",
    "thesis+pid",
    "thesis+direct",
)
BEST = "kalman+predictive"
POS, ORI = slice(0, 3), slice(3, 6)
AXES = ("x", "y", "z", "w", "p", "r")

# the targets
TARGET_TTI_MEDIAN_S = 1.2
TARGET_TTI_P95_S = 1.6
TARGET_PESSIMISTIC_TTI_S = 2.0
TARGET_IDEAL_TTI_S = 0.96
TARGET_FINAL_MM = 0.02
TARGET_FINAL_DEG = 0.02
TARGET_COMPUTE_MS = 0.5
TARGET_SPEED = 50.0
THESIS_PID_S = (3.0, 4.2)
THESIS_PID_OVERSHOOT_PCT = 5.0
THESIS_DIRECT_OVERSHOOT_PCT = (20.0, 80.0)


# --- what runs -------------------------------------------------------------------------


@dataclass(frozen=True)
class Variant:
    label: str
    controller: str
    overrides: tuple[str, ...]
    thesis: bool = False


@dataclass(frozen=True)
class Task:
    variant: Variant
    seed: int
    recipe: str
    user_overrides: tuple[str, ...]
    out_dir: str
    plots: bool

    @property
    def overrides(self) -> list[str]:
        # the user's --set first; the variant's own settings win
        return [
            *self.user_overrides,
            f"controller.plugin={self.variant.controller}",
            *self.variant.overrides,
        ]


@functools.cache
def _plugins() -> Any:
    """The installed plugins (one plugin manager per process)."""
    from dpc.manager import load_manager

    return load_manager()


def make_variants(loops: list[str], dynamics: list[str], mismatch: bool) -> list[Variant]:
    """Every loop on every dynamics preset (robot and tracker); a kalman loop's model is
    the preset it runs on (as `dpc identify` would give). With ``mismatch`` the best
    loop also runs on the pessimistic cell believing the nominal model."""
    out = []
    for dyn in dynamics:
        cell = (f"devices.robot.config.dynamics={dyn}", f"devices.tracker.config.dynamics={dyn}")
        for name in loops:
            controller, overrides = LOOPS[name]
            model = (f"estimator.response={dyn}",) if "kalman" in name else ()
            out.append(
                Variant(f"{dyn}:{name}", controller, (*cell, *overrides, *model), "thesis" in name)
            )
    if mismatch and "pessimistic" in dynamics and BEST in loops:
        controller, overrides = LOOPS[BEST]
        cell = (
            "devices.robot.config.dynamics=pessimistic",
            "devices.tracker.config.dynamics=pessimistic",
        )
        out.append(
            Variant(
                f"pessimistic:{BEST}@nominal-model",
                controller,
                (*cell, *overrides, "estimator.response=nominal"),
            )
        )
    return out


# --- the worker ------------------------------------------------------------------------

_PLOTS_PATCHED: bool | None = None


def _job_kwargs(plots: bool) -> dict[str, Any]:
    """How to switch the plots: through ``Job(plots=...)`` if the engine has it,
    else by giving the job module a RunReport with ``plots=`` preset (in this
    benchmark process only). Plots are drawn after the job's wall time is taken,
    so they never enter ``wall_time_s``; they cost several seconds per job."""
    import dpc.job
    from dpc.report import RunReport

    if "plots" in inspect.signature(dpc.job.Job.__init__).parameters:
        return {"plots": plots}
    dpc.job.RunReport = functools.partial(RunReport, plots=plots)  # type: ignore[misc]
    return {}


def _worker_init(recipe: str, plots: bool, warmup: bool) -> None:
    """Import the engine and plugins and run one throwaway job, so lazy imports
    (pinocchio, scipy, ...) do not land in the first measured job's wall time."""
    os.environ.setdefault("MPLBACKEND", "Agg")
    if not warmup:
        return
    from dpc.job import Job
    from dpc.recipe.loader import load_recipe
    from dpc.report import Progress

    kwargs = _job_kwargs(False)
    with tempfile.TemporaryDirectory(prefix="dpc-bench-warmup-") as tmp:
        loaded = load_recipe(recipe, [], manager=_plugins())
        Job(
            loaded,
            Path(tmp),
            seed=0,
            progress=Progress(stream=io.StringIO(), enabled=False),
            **kwargs,
            manager=_plugins(),
        ).run()
    _job_kwargs(plots)


def _expected_holes(loaded: Any) -> int:
    from dpc.recipe.schema import step_kind, step_params

    per_round = 0
    for step in loaded.recipe.steps:
        if step_kind(step) == "insert":
            sel = step_params(step).holes
            per_round += len(loaded.part.hole_ids()) if sel == "all" else len(sel)
    return per_round * loaded.recipe.rounds


def _f(text: str) -> float:
    return float(text) if text not in ("", None) else math.nan


def _read_log(path: Path) -> dict[tuple[int, str], dict[str, Any]]:
    """Per (round, hole): times, measured and true errors of the cycles that have
    an estimate, and the time of the 'converged' row."""
    from dpc.report.writer import log_column

    out: dict[tuple[int, str], dict[str, Any]] = {}
    with open(path, newline="", encoding="utf-8") as f:
        for row in csv.DictReader(f):
            key = (int(row["round"]), row["hole"])
            d = out.setdefault(
                key,
                {
                    "t": [],
                    "meas": [],
                    "true": [],
                    "converged_t": None,
                    "converged_samples": None,
                    "holds": 0,
                },
            )
            if row["state"] == "hold":
                d["holds"] += 1
            if row[log_column("err", "x")] == "":
                continue
            d["t"].append(_f(row["t_s"]))
            d["meas"].append([_f(row[log_column("err", a)]) for a in AXES])
            d["true"].append([_f(row[log_column("true", a)]) for a in AXES])
            if row["state"] == "converged" and d["converged_t"] is None:
                d["converged_t"] = _f(row["t_s"])
                d["converged_samples"] = int(row["samples"]) if row["samples"] else None
    return out


def abs_overshoot(errors: np.ndarray, tol_mm: float, tol_deg: float) -> tuple[float, float]:
    """Overshoot beyond zero in mm (max over x, y, z) and deg (max over w, p, r):
    per axis ``max over cycles of −e(t)·sign(e0)``, at least 0. As for
    ``overshoot_pct``, an axis that starts within its tolerance has none."""
    if errors.size == 0:
        return math.nan, math.nan
    tol = np.array([tol_mm] * 3 + [tol_deg] * 3)
    per_axis = np.zeros(6)
    for i in range(6):
        col = errors[:, i]
        col = col[np.isfinite(col)]
        if col.size == 0 or abs(col[0]) <= tol[i]:
            continue
        per_axis[i] = max(0.0, float(np.max(-col * np.sign(col[0]))))
    return float(per_axis[POS].max()), float(per_axis[ORI].max())


def _num(v: Any) -> float:
    return math.nan if v is None else float(v)


def _maxabs(d: dict[str, float | None] | None, axes: str) -> float:
    if not d:
        return math.nan
    vals = [abs(d[a]) for a in axes if d.get(a) is not None]
    return max(vals) if vals else math.nan


def run_task(task: Task) -> dict[str, Any]:
    """Run one job; return its figures (no raw log, that stays on disk)."""
    from dpc.job import Job
    from dpc.recipe.loader import load_recipe
    from dpc.report import Progress

    kwargs = _job_kwargs(task.plots)
    out = Path(task.out_dir)
    loaded = load_recipe(task.recipe, task.overrides, manager=_plugins())
    tol_mm, tol_deg = loaded.recipe.tolerance.position_mm, loaded.recipe.tolerance.orientation_deg
    job = Job(
        loaded,
        out,
        seed=task.seed,
        progress=Progress(stream=io.StringIO(), enabled=False),
        **kwargs,
        manager=_plugins(),
    )
    w0 = time.perf_counter()
    cpu0 = time.process_time()
    try:
        outcome = job.run()
        status, error = outcome.status, outcome.error
    except Exception as exc:  # an internal error is a figure too, not the end of the benchmark
        status, error = "internal_error", f"{type(exc).__name__}: {exc}"
    outer_wall = time.perf_counter() - w0
    cpu = time.process_time() - cpu0
    rep = json.loads((out / "report.json").read_text(encoding="utf-8"))
    logs = _read_log(out / "log.csv") if (out / "log.csv").exists() else {}
    holes = []
    for rnd in rep.get("rounds", []):
        for h in rnd["holes"]:
            lg = logs.get(
                (int(h["round"]), str(h["id"])),
                {
                    "t": [],
                    "meas": [],
                    "true": [],
                    "converged_t": None,
                    "converged_samples": None,
                    "holds": 0,
                },
            )
            meas = np.asarray(lg["meas"], dtype=float).reshape(-1, 6)
            true = np.asarray(lg["true"], dtype=float).reshape(-1, 6)
            os_mm, os_deg = abs_overshoot(meas, tol_mm, tol_deg)
            tos_mm, tos_deg = abs_overshoot(true, tol_mm, tol_deg)
            ins = h.get("insertion") or {}
            holes.append(
                {
                    "seed": task.seed,
                    "round": h["round"],
                    "hole": h["id"],
                    "status": h["status"],
                    "reason": h["reason"],
                    "time_to_tolerance_s": h["time_to_tolerance_s"],
                    "time_to_insertion_s": lg["converged_t"],
                    "decision_frames": lg["converged_samples"],
                    "first_estimate_s": lg["t"][0] if lg["t"] else None,
                    "cycles": h["cycles"],
                    "holds": lg["holds"],
                    "overshoot_pct_max": max(
                        (v for v in (h["overshoot_pct"] or {}).values() if v is not None),
                        default=0.0,
                    ),
                    "overshoot_mm": os_mm,
                    "overshoot_deg": os_deg,
                    "true_overshoot_mm": tos_mm,
                    "true_overshoot_deg": tos_deg,
                    # the definition (report.json): every axis, also one that
                    # starts inside the tolerance
                    "true_overshoot_all_mm": _num(h.get("overshoot_true_mm")),
                    "true_overshoot_all_deg": _num(h.get("overshoot_true_deg")),
                    "final_true_mm": _maxabs(h["final_error_true"], "xyz"),
                    "final_true_deg": _maxabs(h["final_error_true"], "wpr"),
                    "initial_meas_mm": _maxabs(h["initial_error_measured"], "xyz"),
                    "initial_meas_deg": _maxabs(h["initial_error_measured"], "wpr"),
                    "insertion_lateral_mm": ins.get("lateral_mm"),
                    "insertion_angle_deg": ins.get("angle_deg"),
                }
            )
    return {
        "variant": task.variant.label,
        "seed": task.seed,
        "status": status,
        "report_status": rep.get("status"),
        "error": error or rep.get("error"),
        "expected_holes": _expected_holes(loaded),
        "wall_time_s": rep.get("wall_time_s"),
        "sim_time_s": rep.get("sim_time_s"),
        "outer_wall_s": outer_wall,
        "cpu_s": cpu,
        "plots": len(rep.get("plots") or []),
        "compute_s": list(job.context.compute_s),
        "tolerance": [tol_mm, tol_deg],
        "holes": holes,
        "out_dir": str(out),
    }


# --- statistics ------------------------------------------------------------------------


def _vals(items: list[Any]) -> np.ndarray:
    arr = np.array([float(v) for v in items if v is not None], dtype=float)
    return arr[np.isfinite(arr)]


def stat(items: list[Any], q: str) -> float | None:
    arr = _vals(items)
    if arr.size == 0:
        return None
    if q == "median":
        return float(np.median(arr))
    if q == "p95":
        return float(np.percentile(arr, 95))
    if q == "max":
        return float(np.max(arr))
    if q == "min":
        return float(np.min(arr))
    raise ValueError(q)


def aggregate(jobs: list[dict[str, Any]]) -> dict[str, Any]:
    holes = [h for j in jobs for h in j["holes"]]
    col = lambda k: [h[k] for h in holes]  # noqa: E731
    tol_mm, tol_deg = jobs[0]["tolerance"]
    compute_ms = [c * 1e3 for j in jobs for c in j["compute_s"]]
    done = [
        j for j in jobs if j["status"] == "completed"
    ]  # a job that stopped early is not "the whole job"
    speed = [
        j["sim_time_s"] / j["wall_time_s"] for j in done if j["sim_time_s"] and j["wall_time_s"]
    ]
    speed_cpu = [j["sim_time_s"] / j["cpu_s"] for j in done if j["sim_time_s"] and j.get("cpu_s")]
    a: dict[str, Any] = {
        "jobs": len(jobs),
        "jobs_completed": sum(1 for j in jobs if j["status"] == "completed"),
        "job_problems": {
            str(j["seed"]): f"{j['status']}: {_one_line(j['error'])}"
            for j in jobs
            if j["status"] != "completed"
        },
        "holes_total": sum(j["expected_holes"] for j in jobs),
        "holes_run": len(holes),
        "holes_inserted": sum(1 for h in holes if h["status"] == "inserted"),
        "holes_reached_tolerance": len(_vals(col("time_to_tolerance_s"))),
        "hole_problems": {
            f"{h['seed']}/{h['hole']}": f"{h['status']}: {_one_line(h['reason'])}"
            for h in holes
            if h["status"] != "inserted"
        },
        "tolerance": {"position_mm": tol_mm, "orientation_deg": tol_deg},
        "plots_per_job": stat([j["plots"] for j in jobs], "max"),
    }
    for key in (
        "time_to_tolerance_s",
        "time_to_insertion_s",
        "cycles",
        "overshoot_pct_max",
        "overshoot_mm",
        "overshoot_deg",
        "true_overshoot_mm",
        "true_overshoot_deg",
        "true_overshoot_all_mm",
        "true_overshoot_all_deg",
        "final_true_mm",
        "final_true_deg",
        "initial_meas_mm",
        "initial_meas_deg",
        "insertion_lateral_mm",
        "insertion_angle_deg",
        "first_estimate_s",
        "decision_frames",
    ):
        a[key] = {q: stat(col(key), q) for q in ("median", "p95", "max")}
    a["overshoot_within_band"] = {
        "p95": _le(a["overshoot_mm"]["p95"], tol_mm) and _le(a["overshoot_deg"]["p95"], tol_deg),
        "max": _le(a["overshoot_mm"]["max"], tol_mm) and _le(a["overshoot_deg"]["max"], tol_deg),
    }
    a["true_overshoot_within_band"] = {
        "p95": _le(a["true_overshoot_mm"]["p95"], tol_mm)
        and _le(a["true_overshoot_deg"]["p95"], tol_deg),
        "max": _le(a["true_overshoot_mm"]["max"], tol_mm)
        and _le(a["true_overshoot_deg"]["max"], tol_deg),
    }
    a["compute_ms"] = {
        "median": stat(compute_ms, "median"),
        "p95": stat(compute_ms, "p95"),
        "max": stat(compute_ms, "max"),
        "n": len(compute_ms),
    }
    a["speed_factor"] = {
        "median": stat(speed, "median"),
        "min": stat(speed, "min"),
        "max": stat(speed, "max"),
    }
    a["speed_factor_cpu"] = {
        "median": stat(speed_cpu, "median"),
        "min": stat(speed_cpu, "min"),
    }
    a["sim_time_s"] = {"median": stat([j["sim_time_s"] for j in done], "median")}
    a["wall_time_s"] = {
        "median": stat([j["wall_time_s"] for j in done], "median"),
        "max": stat([j["wall_time_s"] for j in done], "max"),
    }
    a["outer_wall_s"] = {"median": stat([j["outer_wall_s"] for j in done], "median")}
    by_hole: dict[str, list[dict[str, Any]]] = defaultdict(list)
    for h in holes:
        by_hole[str(h["hole"])].append(h)
    a["by_hole"] = {
        hid: {
            "n": len(hs),
            "inserted": sum(1 for h in hs if h["status"] == "inserted"),
            **{
                f"{k}_{q}": stat([h[k] for h in hs], q)
                for k in (
                    "time_to_tolerance_s",
                    "cycles",
                    "first_estimate_s",
                    "initial_meas_mm",
                    "initial_meas_deg",
                    "overshoot_pct_max",
                    "final_true_mm",
                )
                for q in ("median", "p95")
            },
            "slowest": sorted(
                ((h["time_to_tolerance_s"] or math.inf, h["seed"]) for h in hs), reverse=True
            )[:3],
        }
        for hid, hs in sorted(by_hole.items())
    }
    return a


def _one_line(text: str | None) -> str:
    return " ".join(str(text).split()) if text else "-"


def _le(v: float | None, limit: float) -> bool:
    return v is not None and v <= limit + 1e-12


# --- printing --------------------------------------------------------------------------


def fmt(v: Any, digits: int = 3) -> str:
    if v is None or (isinstance(v, float) and not math.isfinite(v)):
        return "-"
    if isinstance(v, bool):
        return "yes" if v else "NO"
    if isinstance(v, int):
        return str(v)
    return f"{v:.{digits}f}"


def table(title: str, headers: list[str], rows: list[list[str]]) -> str:
    widths = [
        max(len(h), *(len(r[i]) for r in rows)) if rows else len(h) for i, h in enumerate(headers)
    ]
    line = lambda cells: "  ".join(  # noqa: E731
        c.ljust(w) if i == 0 else c.rjust(w)
        for i, (c, w) in enumerate(zip(cells, widths, strict=True))
    ).rstrip()
    out = [title, line(headers), line(["-" * w for w in widths])]
    out += [line(r) for r in rows]
    return "\n".join(out)


def report_text(
    aggs: dict[str, dict[str, Any]], variants: list[Variant], meta: dict[str, Any]
) -> str:
    parts = []
    tol_mm, tol_deg = next(iter(aggs.values()))["tolerance"].values()
    labels = [v.label for v in variants if v.label in aggs]
    legend = [
        f"variants: plain name = the recipe as shipped ({Path(meta['recipe']).name}) with controller.plugin=<name>;"
    ]
    legend.append(
        "  '<dynamics>:' = robot and tracker dynamics preset of the sim; kalman loops use that preset as "
        "their response model (estimator.response), '@nominal-model' believes nominal instead"
    )
    for name in dict.fromkeys(v.label.split(":", 1)[1].split("@")[0] for v in variants):
        if name in LOOPS:
            legend.append(
                f"  {name}: controller.plugin={LOOPS[name][0]} " + " ".join(LOOPS[name][1])
            )
    if meta["user_overrides"]:
        legend.append("  every variant also: --set " + " ".join(meta["user_overrides"]))
    legend.append(f"  code: {meta['git']}")
    legend.append(
        f"  {meta['seeds']} seeds ({meta['seed_list']}), {meta['jobs']} parallel workers, "
        f"plots {'INCLUDED' if meta['plots'] else 'disabled'}; times are simulated seconds unless 'wall'"
    )
    parts.append("\n".join(legend))

    rows = []
    for lab in labels:
        a = aggs[lab]
        rows.append(
            [
                lab,
                f"{a['holes_inserted']}/{a['holes_run']}",
                str(a["holes_total"]),
                fmt(a["time_to_tolerance_s"]["median"], 2),
                fmt(a["time_to_tolerance_s"]["p95"], 2),
                fmt(a["time_to_tolerance_s"]["max"], 2),
                fmt(a["time_to_insertion_s"]["median"], 2),
                fmt(a["time_to_insertion_s"]["p95"], 2),
                fmt(a["cycles"]["median"], 1),
                fmt(a["cycles"]["p95"], 1),
                fmt(a["cycles"]["max"], 0),
            ]
        )
    parts.append(
        table(
            "1a. holes, time to tolerance / insertion (s, simulated; per hole, pooled over seeds)",
            [
                "variant",
                "inserted/run",
                "planned",
                "t_tol med",
                "t_tol p95",
                "t_tol max",
                "t_ins med",
                "t_ins p95",
                "cycles med",
                "cycles p95",
                "cycles max",
            ],
            rows,
        )
    )

    rows = []
    for lab in labels:
        a = aggs[lab]
        rows.append(
            [
                lab,
                fmt(a["overshoot_pct_max"]["median"], 1),
                fmt(a["overshoot_pct_max"]["p95"], 1),
                fmt(a["overshoot_mm"]["p95"], 4),
                fmt(a["overshoot_deg"]["p95"], 4),
                fmt(a["overshoot_within_band"]["p95"]),
                fmt(a["overshoot_mm"]["max"], 4),
                fmt(a["overshoot_deg"]["max"], 4),
                fmt(a["true_overshoot_mm"]["p95"], 4),
                fmt(a["true_overshoot_deg"]["p95"], 4),
                fmt(a["true_overshoot_within_band"]["p95"]),
                fmt(a["true_overshoot_all_mm"]["max"], 4),
                fmt(a["true_overshoot_all_deg"]["max"], 4),
            ]
        )
    parts.append(
        table(
            f"1b. overshoot (max over axes; % of the initial error, and absolute beyond zero, band ±{tol_mm:g} mm / ±{tol_deg:g}°; "
            "true os*: every axis, report.json's overshoot_true_mm/deg, the issue's definition — the other "
            "columns skip an axis that starts inside its tolerance)",
            [
                "variant",
                "os% med",
                "os% p95",
                "os mm p95",
                "os deg p95",
                "in band",
                "os mm max",
                "os deg max",
                "true os mm p95",
                "true os deg p95",
                "true in band",
                "true os* mm max",
                "true os* deg max",
            ],
            rows,
        )
    )

    rows = []
    for lab in labels:
        a = aggs[lab]
        rows.append(
            [
                lab,
                fmt(a["initial_meas_mm"]["median"], 2),
                fmt(a["initial_meas_deg"]["median"], 2),
                fmt(a["final_true_mm"]["median"], 4),
                fmt(a["final_true_mm"]["p95"], 4),
                fmt(a["final_true_mm"]["max"], 4),
                fmt(a["final_true_deg"]["median"], 4),
                fmt(a["final_true_deg"]["p95"], 4),
                fmt(a["final_true_deg"]["max"], 4),
                fmt(a["decision_frames"]["median"], 0),
                fmt(a["insertion_lateral_mm"]["p95"], 4),
            ]
        )
    parts.append(
        table(
            "1c. error: measured initial (max |x,y,z| mm, max |w,p,r| deg) and true final",
            [
                "variant",
                "init mm med",
                "init deg med",
                "final mm med",
                "final mm p95",
                "final mm max",
                "final deg med",
                "final deg p95",
                "final deg max",
                "decision frames med",
                "pin lateral mm p95",
            ],
            rows,
        )
    )

    rows = []
    for lab in labels:
        a = aggs[lab]
        rows.append(
            [
                lab,
                str(a["compute_ms"]["n"]),
                fmt(a["compute_ms"]["median"], 3),
                fmt(a["compute_ms"]["p95"], 3),
                fmt(a["compute_ms"]["max"], 3),
            ]
        )
    parts.append(
        table(
            "2. engine compute per correction cycle (estimator + decision + controller + limits; ms CPU of the thread, JobContext.compute_s)",
            ["variant", "cycles", "median ms", "p95 ms", "max ms"],
            rows,
        )
    )

    rows = []
    for lab in labels:
        a = aggs[lab]
        rows.append(
            [
                lab,
                f"{a['jobs_completed']}/{a['jobs']}",
                fmt(a["sim_time_s"]["median"], 1),
                fmt(a["wall_time_s"]["median"], 2),
                fmt(a["wall_time_s"]["max"], 2),
                fmt(a["outer_wall_s"]["median"], 2),
                fmt(a["speed_factor"]["median"], 1),
                fmt(a["speed_factor"]["min"], 1),
                fmt(a["speed_factor_cpu"]["median"], 1),
            ]
        )
    parts.append(
        table(
            "3. whole four-hole job (teach + insert; completed jobs): simulated time / wall time (report.json), plots "
            + ("included" if meta["plots"] else "disabled"),
            [
                "variant",
                "completed",
                "sim s med",
                "wall s med",
                "wall s max",
                "Job.run wall s med",
                "speed × med",
                "speed × min",
                "speed × CPU med",
            ],
            rows,
        )
    )

    hole_ids = sorted({hid for a in aggs.values() for hid in a["by_hole"]})
    rows = []
    for lab in labels:
        bh = aggs[lab]["by_hole"]
        cells = [lab]
        for hid in hole_ids:
            b = bh.get(hid)
            cells.append(
                "-"
                if b is None
                else f"{fmt(b['time_to_tolerance_s_median'], 2)}/{fmt(b['time_to_tolerance_s_p95'], 2)}"
                f" ({fmt(b['cycles_median'], 0)}c, init {fmt(b['initial_meas_mm_median'], 1)} mm)"
            )
        rows.append(cells)
    parts.append(
        table(
            "per hole id: time to tolerance median/p95 s (median cycles, median measured initial mm)",
            ["variant", *hole_ids],
            rows,
        )
    )

    grouped: dict[tuple[str, str], list[str]] = defaultdict(list)
    for lab in labels:
        a = aggs[lab]
        for where, what in {**a["job_problems"], **a["hole_problems"]}.items():
            grouped[(where, what)].append(lab)
    if grouped:
        lines = []
        for (where, what), labs in sorted(
            grouped.items(),
            key=lambda kv: [int(x) if x.isdigit() else x for x in kv[0][0].split("/")],
        ):
            who = (
                "every variant" if len(labs) == len(labels) and len(labels) > 1 else ", ".join(labs)
            )
            lines.append(f"  seed {where} ({who}): {what}")
        parts.append("problems (jobs that stopped, holes not inserted):\n" + "\n".join(lines))
    return "\n\n".join(parts)


# --- targets ---------------------------------------------------------------------------


def check_targets(aggs: dict[str, dict[str, Any]]) -> list[dict[str, Any]]:
    out: list[dict[str, Any]] = []

    def add(name: str, ok: bool | None, figure: str) -> None:
        out.append(
            {
                "target": name,
                "result": "n/a" if ok is None else ("PASS" if ok else "FAIL"),
                "figure": figure,
            }
        )

    def inserted(a: dict[str, Any]) -> tuple[bool, str]:
        return (
            a["holes_inserted"] == a["holes_total"],
            f"{a['holes_inserted']}/{a['holes_total']}",
        )

    def true_os(a: dict[str, Any], key: str = "true_overshoot") -> tuple[bool, str]:
        """``key``: true_overshoot (axes starting outside the tolerance) or
        true_overshoot_all (every axis, report.json's, the issue's definition)."""
        tol = a["tolerance"]
        mm, deg = a[f"{key}_mm"], a[f"{key}_deg"]
        ok = _le(mm["max"], tol["position_mm"]) and _le(deg["max"], tol["orientation_deg"])
        return ok, (
            f"max {fmt(mm['max'], 4)} mm / {fmt(deg['max'], 4)}° "
            f"(p95 {fmt(mm['p95'], 4)} mm / {fmt(deg['p95'], 4)}°)"
        )

    b = aggs.get(f"nominal:{BEST}")
    if b:
        tm, tp = b["time_to_insertion_s"]["median"], b["time_to_insertion_s"]["p95"]
        add(
            f"nominal {BEST}: time_to_insert median ≤ {TARGET_TTI_MEDIAN_S:g} s",
            _le(tm, TARGET_TTI_MEDIAN_S),
            f"{fmt(tm, 3)} s",
        )
        add(
            f"nominal {BEST}: time_to_insert p95 ≤ {TARGET_TTI_P95_S:g} s",
            _le(tp, TARGET_TTI_P95_S),
            f"{fmt(tp, 3)} s",
        )
        add(f"nominal {BEST}: true overshoot inside the band on every hole", *true_os(b))
        add(
            f"nominal {BEST}: the same, every axis (report.json, the issue's definition)",
            *true_os(b, "true_overshoot_all"),
        )
        fm, fd = b["final_true_mm"]["p95"], b["final_true_deg"]["p95"]
        add(
            f"nominal {BEST}: true final error p95 ≤ {TARGET_FINAL_MM:g} mm / {TARGET_FINAL_DEG:g}°",
            _le(fm, TARGET_FINAL_MM) and _le(fd, TARGET_FINAL_DEG),
            f"{fmt(fm, 4)} mm / {fmt(fd, 4)}°",
        )
        add(f"nominal {BEST}: every hole inserted", *inserted(b))
        sp = b["speed_factor"]["median"]
        sc = b["speed_factor_cpu"]["median"]
        add(
            f"nominal {BEST}: job ≥ {TARGET_SPEED:g}× real time (median; wall, and CPU time of the job)",
            sp is not None and sp >= TARGET_SPEED,
            f"{fmt(sp, 1)}× wall ({fmt(b['wall_time_s']['median'], 2)} s for {fmt(b['sim_time_s']['median'], 1)} s simulated), "
            f"{fmt(sc, 1)}× CPU",
        )
    b = aggs.get(f"pessimistic:{BEST}")
    if b:
        ok, fig = inserted(b)
        add(f"pessimistic {BEST}: every hole inserted", ok, fig)
        tm = b["time_to_insertion_s"]["median"]
        add(
            f"pessimistic {BEST}: time_to_insert median ≤ {TARGET_PESSIMISTIC_TTI_S:g} s",
            _le(tm, TARGET_PESSIMISTIC_TTI_S),
            f"{fmt(tm, 3)} s",
        )
        add(f"pessimistic {BEST}: true overshoot inside the band", *true_os(b))
        add(
            f"pessimistic {BEST}: the same, every axis (report.json, the issue's definition)",
            *true_os(b, "true_overshoot_all"),
        )
    b = aggs.get(f"ideal:{BEST}")
    if b:
        tm = b["time_to_insertion_s"]["median"]
        add(
            f"ideal {BEST}: time_to_insert median ≤ {TARGET_IDEAL_TTI_S:g} s (today's)",
            _le(tm, TARGET_IDEAL_TTI_S),
            f"{fmt(tm, 3)} s",
        )
    p = aggs.get("nominal:thesis+pid")
    if p:
        tm = p["time_to_tolerance_s"]["median"]
        lo, hi = THESIS_PID_S
        add(
            f"nominal thesis+pid: time to tolerance {lo:g}–{hi:g} s (3.6 ± 0.6)",
            tm is not None and lo <= tm <= hi,
            f"{fmt(tm, 2)} s",
        )
        om = p["overshoot_pct_max"]["median"]
        add(
            f"nominal thesis+pid: overshoot ≤ {THESIS_PID_OVERSHOOT_PCT:g} % (median max-axis)",
            _le(om, THESIS_PID_OVERSHOOT_PCT),
            f"{fmt(om, 1)} % (p95 {fmt(p['overshoot_pct_max']['p95'], 1)} %)",
        )
    d = aggs.get("nominal:thesis+direct")
    if d:
        om = d["overshoot_pct_max"]["median"]
        lo, hi = THESIS_DIRECT_OVERSHOOT_PCT
        add(
            f"nominal thesis+direct: overshoot {lo:g}–{hi:g} % (median max-axis)",
            om is not None and lo <= om <= hi,
            f"{fmt(om, 1)} % (p95 {fmt(d['overshoot_pct_max']['p95'], 1)} %)",
        )
    pooled = {
        k: a["compute_ms"]["median"]
        for k, a in aggs.items()
        if a["compute_ms"]["median"] is not None
    }
    if pooled:
        worst = max(pooled, key=pooled.get)
        add(
            f"engine compute ≤ {TARGET_COMPUTE_MS:g} ms per cycle median (every variant)",
            all(m <= TARGET_COMPUTE_MS for m in pooled.values()),
            f"worst median {fmt(pooled[worst], 3)} ms ({worst})",
        )
    return out


def targets_text(checks: list[dict[str, Any]]) -> str:
    w = max(len(c["target"]) for c in checks)
    lines = ["4. targets"]
    lines += [f"  {c['result']:<4}  {c['target']:<{w}}  {c['figure']}" for c in checks]
    return "\n".join(lines)


# --- markdown (the READMEs' tables, rendered from a run's JSON) ------------------------


def markdown_table(record: dict[str, Any]) -> str:
    """The per-variant table the READMEs quote, from a ``--json`` record (never typed)."""

    def n(v: Any, digits: int) -> str:
        return "-" if v is None else f"{v:.{digits}f}"

    head = (
        "| variant | inserted | t_ins med / p95 (s) | t_tol med (s) | cycles med | true os p95 / max (mm) "
        "| true os* max (mm / deg) | final p95 (mm / deg) | compute med (ms CPU) | speed × CPU |"
    )
    rows = [head, "|---" * 10 + "|"]
    for label, a in record["figures"].items():
        rows.append(
            f"| {label} | {a['holes_inserted']}/{a['holes_total']} "
            f"| {n(a['time_to_insertion_s']['median'], 2)} / {n(a['time_to_insertion_s']['p95'], 2)} "
            f"| {n(a['time_to_tolerance_s']['median'], 2)} | {n(a['cycles']['median'], 1).rstrip('0').rstrip('.')} "
            f"| {n(a['true_overshoot_mm']['p95'], 3)} / {n(a['true_overshoot_mm']['max'], 3)} "
            f"| {n(a['true_overshoot_all_mm']['max'], 3)} / {n(a['true_overshoot_all_deg']['max'], 3)} "
            f"| {n(a['final_true_mm']['p95'], 4)} / {n(a['final_true_deg']['p95'], 3)} "
            f"| {n(a['compute_ms']['median'], 2)} | {n(a['speed_factor_cpu']['median'], 0)} |"
        )
    meta = record["meta"]
    return "\n".join(rows) + (
        f"\n\n{meta['seeds']} seeds ({meta['seed_list']}), {meta['jobs']} worker(s), "
        f"{meta['elapsed_s']:.0f} s, code {meta.get('git', '?')}, {meta.get('machine', '?')}, "
        f"{meta.get('load_average', '?')} at the end"
    )


# --- main ------------------------------------------------------------------------------


def parse_args(argv: list[str] | None) -> argparse.Namespace:
    ap = argparse.ArgumentParser(
        description=__doc__.split("\n\n")[0],
        formatter_class=argparse.RawDescriptionHelpFormatter,
        epilog="See benchmarks/README.md.",
    )
    ap.add_argument("--seeds", type=int, default=20, help="seeds per variant (default 20)")
    ap.add_argument("--seed-start", type=int, default=1, help="first seed (default 1: seeds 1..N)")
    ap.add_argument(
        "--loops",
        default=",".join(DEFAULT_LOOPS),
        help=f"comma-separated loops of {', '.join(LOOPS)} (default {','.join(DEFAULT_LOOPS)})",
    )
    ap.add_argument(
        "--dynamics",
        default=",".join(DYNAMICS),
        help="comma-separated sim dynamics presets (default ideal,nominal,pessimistic)",
    )
    ap.add_argument(
        "--only",
        default=None,
        help="comma-separated variant labels to keep (e.g. nominal:thesis+pid), after --loops/--dynamics",
    )
    ap.add_argument(
        "--no-mismatch",
        action="store_true",
        help=f"skip {BEST} on the pessimistic cell with the nominal model",
    )
    ap.add_argument(
        "--recipe",
        type=Path,
        default=DEFAULT_RECIPE,
        help="recipe (default recipes/moving_cube_pose.yaml)",
    )
    ap.add_argument(
        "--set",
        dest="overrides",
        action="extend",
        nargs="+",
        default=[],
        metavar="K=V",
        help="recipe override for every variant, as `dpc run --set` (repeatable; the variant's own settings win)",
    )
    ap.add_argument(
        "--json",
        type=Path,
        default=None,
        help="write every figure (and each job's) to this JSON file",
    )
    ap.add_argument("--jobs", type=int, default=2, help="parallel worker processes (default 2)")
    ap.add_argument(
        "--keep", type=Path, default=None, help="keep the per-job output directories under DIR"
    )
    ap.add_argument(
        "--plots", action="store_true", help="draw the report plots too (slow; not in wall_time_s)"
    )
    ap.add_argument(
        "--no-warmup", action="store_true", help="do not run a throwaway job in each worker first"
    )
    ap.add_argument(
        "--quick",
        action="store_true",
        help=f"smoke check: 3 seeds, {BEST} on nominal only",
    )
    ap.add_argument(
        "--markdown-from",
        type=Path,
        default=None,
        metavar="JSON",
        help="print the READMEs' per-variant table from a --json record and exit (runs nothing)",
    )
    args = ap.parse_args(argv)
    if args.quick:
        args.seeds, args.loops, args.dynamics, args.no_mismatch = 3, BEST, "nominal", True
    if args.seeds < 1 or args.jobs < 1:
        ap.error("--seeds and --jobs must be at least 1")
    return args


def main(argv: list[str] | None = None) -> int:
    args = parse_args(argv)
    if args.markdown_from is not None:
        print(markdown_table(json.loads(args.markdown_from.read_text(encoding="utf-8"))))
        return 0
    loops = [c.strip() for c in args.loops.split(",") if c.strip()]
    unknown = [c for c in loops if c not in LOOPS]
    if unknown:
        print(
            f"bench: unknown loop(s) {', '.join(unknown)}; known: {', '.join(LOOPS)}",
            file=sys.stderr,
        )
        return 2
    dynamics = [c.strip() for c in args.dynamics.split(",") if c.strip()]
    variants = make_variants(loops, dynamics, not args.no_mismatch)
    if args.only:
        keep = {c.strip() for c in args.only.split(",") if c.strip()}
        variants = [v for v in variants if v.label in keep]
    seeds = list(range(args.seed_start, args.seed_start + args.seeds))
    recipe = str(args.recipe.resolve())

    # fail fast (in the parent) on a recipe or override that does not validate
    from dpc.errors import DpcError
    from dpc.recipe.loader import load_recipe

    for v in variants:
        try:
            load_recipe(
                recipe,
                [*args.overrides, f"controller.plugin={v.controller}", *v.overrides],
                manager=_plugins(),
            )
        except DpcError as exc:
            print(f"bench: variant {v.label}: {exc.message}", file=sys.stderr)
            return 2

    tmp = None
    if args.keep is not None:
        root = args.keep.resolve()
        root.mkdir(parents=True, exist_ok=True)
    else:
        tmp = tempfile.TemporaryDirectory(prefix="dpc-bench-")
        root = Path(tmp.name)
    tasks = [
        Task(
            v,
            s,
            recipe,
            tuple(args.overrides),
            str(root / v.label.replace("/", "-") / f"seed{s}"),
            args.plots,
        )
        for s in seeds
        for v in variants  # interleaved, so load affects every variant alike
    ]
    print(
        f"bench: {len(variants)} variant(s) × {len(seeds)} seeds = {len(tasks)} jobs on {args.jobs} worker(s); "
        f"output in {root}{' (temporary)' if tmp else ''}",
        file=sys.stderr,
    )
    t0 = time.perf_counter()
    results: list[dict[str, Any]] = []
    ctx = mp.get_context("spawn")
    try:
        with ctx.Pool(
            args.jobs, initializer=_worker_init, initargs=(recipe, args.plots, not args.no_warmup)
        ) as pool:
            for i, r in enumerate(pool.imap_unordered(run_task, tasks), 1):
                results.append(r)
                ins = sum(1 for h in r["holes"] if h["status"] == "inserted")
                print(
                    f"  [{i:>3}/{len(tasks)}] {r['variant']:<14} seed {r['seed']:>3}: {r['status']}, "
                    f"{ins}/{r['expected_holes']} inserted, wall {r['wall_time_s'] or 0:.2f} s",
                    file=sys.stderr,
                )
    except KeyboardInterrupt:
        print("bench: interrupted", file=sys.stderr)
        return 130
    finally:
        if tmp is not None:
            tmp.cleanup()
    elapsed = time.perf_counter() - t0

    by_variant: dict[str, list[dict[str, Any]]] = defaultdict(list)
    for r in sorted(results, key=lambda r: (r["variant"], r["seed"])):
        by_variant[r["variant"]].append(r)
    aggs = {v.label: aggregate(by_variant[v.label]) for v in variants if by_variant[v.label]}
    meta = {
        "recipe": recipe,
        "seeds": len(seeds),
        "seed_list": f"{seeds[0]}..{seeds[-1]}",
        "jobs": args.jobs,
        "plots": args.plots,
        "user_overrides": list(args.overrides),
        "elapsed_s": elapsed,
        "cpu_count": os.cpu_count(),
        "machine": machine(),
        "load_average": _load(),
        "python": sys.version.split()[0],
        "git": _git_state(),
    }
    checks = check_targets(aggs)
    print(report_text(aggs, variants, meta))
    print()
    print(targets_text(checks))
    print(f"\nbenchmark wall time {elapsed:.1f} s for {len(tasks)} jobs ({args.jobs} workers)")

    if args.json is not None:
        data = {
            "meta": meta,
            "variants": {
                v.label: {
                    "controller": v.controller,
                    "overrides": [f"controller.plugin={v.controller}", *v.overrides],
                    "thesis": v.thesis,
                }
                for v in variants
            },
            "figures": aggs,
            "targets": checks,
            "jobs": [
                {k: v for k, v in r.items() if k != "compute_s"}
                | {"compute_ms": [c * 1e3 for c in r["compute_s"]]}
                for r in results
            ],
        }
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps(_json_safe(data), indent=2) + "\n", encoding="utf-8")
        print(f"figures written to {args.json}", file=sys.stderr)
    return 0


def _git_state() -> str:
    """The commit the figures are of, and whether the engine/plugins were modified."""
    import subprocess

    try:
        head = subprocess.run(
            ["git", "-C", str(REPO), "rev-parse", "--short", "HEAD"],
            capture_output=True,
            text=True,
            check=True,
        ).stdout.strip()
        dirty = subprocess.run(
            ["git", "-C", str(REPO), "status", "--porcelain", "--", "dpc", "plugins", "recipes"],
            capture_output=True,
            text=True,
            check=True,
        ).stdout.split("\n")
    except (OSError, subprocess.CalledProcessError):
        return "unknown (not a git checkout)"
    dirty = [line[3:] for line in dirty if line.strip()]
    return f"git {head}" + (
        f" + uncommitted changes in {', '.join(dirty)}"
        if dirty
        else " (clean dpc/, plugins/, recipes/)"
    )


def _json_safe(v: Any) -> Any:
    if isinstance(v, dict):
        return {str(k): _json_safe(x) for k, x in v.items()}
    if isinstance(v, (list, tuple)):
        return [_json_safe(x) for x in v]
    if isinstance(v, float):
        return v if math.isfinite(v) else None
    if isinstance(v, (np.floating, np.integer)):
        return _json_safe(v.item())
    return v


if __name__ == "__main__":
    sys.exit(main())
