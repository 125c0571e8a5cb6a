"""The SPC chart of one hole: its final error per axis over the recorded runs, with
the tolerance band (matplotlib, Agg: no display needed)."""

from __future__ import annotations

from pathlib import Path
from typing import Any

from dpc.records import AXES


def plot_series(data: dict[str, Any], out: Path) -> Path:
    """Draw :func:`dpc_history.queries.series` ``data`` to the PNG ``out``."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    points = data["points"]
    n = list(range(1, len(points) + 1))
    fig, axes = plt.subplots(2, 1, figsize=(9, 6), sharex=True)
    for ax, names, tol, unit in (
        (axes[0], AXES[:3], data["tol_mm"], "mm"),
        (axes[1], AXES[3:], data["tol_deg"], "deg"),
    ):
        if tol:
            ax.axhspan(-tol, tol, color="tab:green", alpha=0.12, label=f"±{tol:g} {unit}")
        for a in names:
            ys = [p["error"][a] if p["error"][a] is not None else float("nan") for p in points]
            ax.plot(n, ys, marker="o", ms=3, lw=1, label=a)
        bad = [i for i, p in zip(n, points, strict=True) if p["status"] != "inserted"]
        for i in bad:
            ax.axvline(i, color="tab:red", alpha=0.3, lw=1)
        ax.set_ylabel(f"final {data['error']} error ({unit})")
        ax.legend(loc="upper right", fontsize=8, ncol=4)
        ax.grid(alpha=0.3)
    axes[1].set_xlabel(
        f"run (oldest first: {points[0]['started_at'][:10]} … {points[-1]['started_at'][:10]}; "
        "red: not inserted)"
    )
    fig.suptitle(f"{data['recipe']} hole {data['hole']}: final error over {len(points)} runs")
    fig.tight_layout()
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=100)
    plt.close(fig)
    return out
