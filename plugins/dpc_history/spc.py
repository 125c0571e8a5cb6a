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


def capability_of(n: int, mean: float | None, ss: float | None, tol: float) -> dict[str, Any]:
    """Mean, σ, Cp and Cpk from ``n`` values' mean and sum of squared deviations ``ss``,
    against ±``tol`` (None where undefined: fewer than two values, or no spread)."""
    sigma = math.sqrt(ss / (n - 1)) if n > 1 and ss is not None else None
    cp = cpk = None
    tol_ok = tol is not None and math.isfinite(tol) and tol > 0
    if sigma is not None and tol_ok and sigma > 1e-9 * tol:  # below: rounding, no spread
        cp = 2 * tol / (6 * sigma)
        cpk = (tol - abs(mean)) / (3 * sigma)
    return {"n": n, "mean": mean if n else None, "sigma": sigma, "cp": cp, "cpk": cpk}


def capability(values: np.ndarray, tol: float) -> dict[str, Any]:
    """:func:`capability_of` the finite ``values``."""
    values = values[np.isfinite(values)]
    n = int(values.size)
    mean = float(values.mean()) if n else None
    ss = float(((values - mean) ** 2).sum()) if n else None
    return capability_of(n, mean, ss, tol)


def summary_stats(groups: Iterable[Mapping[str, Any]], truth: bool = False) -> list[dict[str, Any]]:
    """The per-hole statistics from :meth:`dpc_history.store.HistoryStore.hole_summary`."""
    out = []
    for g in groups:
        tol_mm, tol_deg = g["tol_mm"], g["tol_deg"]
        out.append(
            {
                "recipe": g["recipe"],
                "hole": g["hole"],
                "count": g["count"],
                "inserted": g["inserted"],
                "failure_rate": (g["count"] - g["inserted"]) / g["count"] if g["count"] else None,
                "tol_mm": tol_mm,
                "tol_deg": tol_deg,
                "error": "true" if truth else "measured",
                "axes": {
                    a: capability_of(*g["axes"][a], tol_mm if a in POSITION else tol_deg)
                    for a in AXES
                },
                "first": g["first"],
                "last": g["last"],
            }
        )
    return out


def hole_stats(rows: Iterable[Mapping[str, Any]], truth: bool = False) -> list[dict[str, Any]]:
    """The same statistics from hole rows (:meth:`~dpc_history.store.HistoryStore.hole_rows`),
    one entry per (recipe, hole) in recipe then first-seen order. ``truth``: the
    simulator's true final error instead of the measured one."""
    prefix = "true_" if truth else "err_"
    groups: dict[tuple[str, str], list[Mapping[str, Any]]] = {}
    for row in rows:
        if row.get("kind", "hole") == "hole":
            groups.setdefault((row["recipe"], row["hole"]), []).append(row)
    summary = []
    for (recipe, hole), items in sorted(groups.items(), key=lambda kv: kv[0][0]):
        ok = [r for r in items if r["status"] == "inserted"]
        axes = {}
        for a in AXES:
            v = np.array([math.nan if r[prefix + a] is None else r[prefix + a] for r in ok], float)
            v = v[np.isfinite(v)]
            mean = float(v.mean()) if v.size else None
            axes[a] = (int(v.size), mean, float(((v - mean) ** 2).sum()) if v.size else None)
        tols = [(r.get("tol_mm"), r.get("tol_deg")) for r in items]
        summary.append(
            {
                "recipe": recipe,
                "hole": hole,
                "count": len(items),
                "inserted": len(ok),
                "tol_mm": min((t[0] for t in tols if t[0] is not None), default=None),
                "tol_deg": min((t[1] for t in tols if t[1] is not None), default=None),
                "first": items[0]["started_at"],
                "last": items[-1]["started_at"],
                "axes": axes,
            }
        )
    return summary_stats(summary, truth)
