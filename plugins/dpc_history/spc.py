"""Statistical process control of the recorded holes: per hole (of one recipe) over
runs, the count, failure rate, and per axis the mean and standard deviation of the
final error and the process capability against the tolerance band ±T:

    Cp  = 2T / 6σ                 (the band over the spread)
    Cpk = (T − |μ|) / 3σ          (min(USL − μ, μ − LSL) / 3σ with USL = T, LSL = −T)

σ is the sample standard deviation (n − 1). The statistics use the holes that were
inserted (the process's output); the failure rate counts every recorded attempt.
Position axes (x, y, z) use the run's position tolerance (mm), orientation axes
(w, p, r) its orientation tolerance (deg); where runs differ, the strictest.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping
from typing import Any

import numpy as np

from dpc.records import AXES

POSITION = AXES[:3]


def capability(values: np.ndarray, tol: float) -> dict[str, float | None]:
    """Mean, σ, Cp and Cpk of ``values`` against ±``tol`` (None where undefined:
    fewer than two values, or no spread)."""
    values = values[np.isfinite(values)]
    n = int(values.size)
    mean = float(values.mean()) if n else None
    sigma = float(values.std(ddof=1)) if n > 1 else None
    cp = cpk = None
    if sigma is not None and sigma > 0 and math.isfinite(tol) and tol > 0:
        cp = 2 * tol / (6 * sigma)
        cpk = (tol - abs(mean)) / (3 * sigma)
    return {"n": n, "mean": mean, "sigma": sigma, "cp": cp, "cpk": cpk}


def hole_stats(rows: Iterable[Mapping[str, Any]], truth: bool = False) -> list[dict[str, Any]]:
    """One entry per (recipe, hole), in recipe then first-seen order. ``truth``: the
    simulator's true final error instead of the measured one."""
    prefix = "true_" if truth else "err_"
    groups: dict[tuple[str, str], list[Mapping[str, Any]]] = {}
    for row in rows:
        if row.get("kind", "hole") != "hole":
            continue
        groups.setdefault((row["recipe"], row["hole"]), []).append(row)
    out = []
    for (recipe, hole), items in sorted(groups.items(), key=lambda kv: kv[0][0]):
        ok = [r for r in items if r["status"] == "inserted"]
        tol_mm = min((r["tol_mm"] for r in items if r.get("tol_mm") is not None), default=math.nan)
        tol_deg = min(
            (r["tol_deg"] for r in items if r.get("tol_deg") is not None), default=math.nan
        )
        axes = {}
        for a in AXES:
            vals = np.array(
                [r[prefix + a] if r[prefix + a] is not None else math.nan for r in ok], dtype=float
            )
            axes[a] = capability(vals, tol_mm if a in POSITION else tol_deg)
        failed = len(items) - len(ok)
        out.append(
            {
                "recipe": recipe,
                "hole": hole,
                "count": len(items),
                "inserted": len(ok),
                "failure_rate": failed / len(items) if items else None,
                "tol_mm": tol_mm,
                "tol_deg": tol_deg,
                "error": "true" if truth else "measured",
                "axes": axes,
                "first": items[0]["started_at"],
                "last": items[-1]["started_at"],
            }
        )
    return out
