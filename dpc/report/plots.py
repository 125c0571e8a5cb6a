"""Error-against-time plots of a hole's correction, like the thesis's Fig. 6.5–6.8
and 6.21, with the tolerance band shaded.

matplotlib is imported inside the functions (and only its Agg canvas is used, no
pyplot state, no display), so importing this module costs nothing.
"""

from __future__ import annotations

import math
import re
from collections.abc import Mapping, Sequence
from pathlib import Path

import numpy as np

from .metrics import error_arrays
from .records import CycleRecord

WIDTH_PX, HEIGHT_PX, DPI = 1000, 700, 100
COLOURS = ("tab:blue", "tab:orange", "tab:green")
SYMLOG_ABOVE = 20.0
"""Use a symmetric-log error axis when the largest error exceeds this many tolerances,
so that both the initial error and the tolerance band are readable."""


def plot_filename(round: int, hole: str) -> str:
    """``round{r}_hole{id}.png`` with characters unsafe in file names replaced."""
    safe = re.sub(r"[^A-Za-z0-9._-]+", "_", str(hole)).strip("._") or "_"
    return f"round{int(round)}_hole{safe}.png"


def _new_figure(nrows: int):
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(WIDTH_PX / DPI, HEIGHT_PX / DPI), dpi=DPI, layout="constrained")
    FigureCanvasAgg(fig)
    axes = fig.subplots(nrows, 1, sharex=True, squeeze=False)[:, 0]
    return fig, list(axes)


def _has_data(*arrays: np.ndarray) -> bool:
    return any(bool(np.any(np.isfinite(a) & (a != 0))) for a in arrays)


def has_orientation(rows: Sequence[CycleRecord]) -> bool:
    """Whether any measured or true w,p,r error is non-zero (else the job is
    position-only and :func:`plot_hole` leaves the orientation axis out)."""
    _, meas, true = error_arrays(rows)
    return _has_data(meas[:, 3:], true[:, 3:])


def _scale(ax, arrays: Sequence[np.ndarray], tol: float) -> str:
    finite = [np.abs(a[np.isfinite(a)]) for a in arrays]
    peak = max((float(f.max()) for f in finite if f.size), default=0.0)
    if not (tol > 0 and peak > SYMLOG_ABOVE * tol):
        return ""
    ax.set_yscale("symlog", linthresh=tol, linscale=1.5)
    ticks = [tol]
    decade = 10.0 ** math.ceil(math.log10(tol * 3.0))  # keep labels apart
    while decade < peak * 10.0:
        ticks.append(decade)
        decade *= 10.0
    ax.set_yticks([-t for t in reversed(ticks)] + [0.0] + ticks)
    ax.set_yticklabels([f"{-t:g}" for t in reversed(ticks)] + ["0"] + [f"{t:g}" for t in ticks])
    ax.minorticks_off()
    return " (symlog)"


def _error_axis(ax, t, meas, true, names, unit, tol, time_to_tol) -> None:
    from matplotlib.lines import Line2D
    from matplotlib.patches import Patch

    show_true = bool(np.any(np.isfinite(true)))
    scale_note = _scale(ax, [meas, true], tol)
    ax.axhspan(-tol, tol, color="tab:gray", alpha=0.2, lw=0)
    ax.axhline(0.0, color="black", lw=0.6)
    handles = []
    for i, (name, colour) in enumerate(zip(names, COLOURS, strict=True)):
        ax.plot(t, meas[:, i], color=colour, lw=1.6)
        if show_true:
            ax.plot(t, true[:, i], color=colour, lw=1.2, ls="--")
        handles.append(Line2D([], [], color=colour, lw=3, label=name))
    handles.append(Line2D([], [], color="black", lw=1.6, label="measured"))
    if show_true:
        handles.append(Line2D([], [], color="black", lw=1.2, ls="--", label="true"))
    handles.append(Patch(color="tab:gray", alpha=0.2, lw=0, label=f"±{tol:g} {unit}"))
    if time_to_tol is not None and math.isfinite(time_to_tol):
        ax.axvline(time_to_tol, color="tab:red", lw=1.0, ls=":")
        handles.append(
            Line2D(
                [], [], color="tab:red", lw=1.0, ls=":", label=f"in tolerance\n{time_to_tol:.3g} s"
            )
        )
    ax.set_ylabel(f"error ({unit}){scale_note}")
    ax.grid(True, alpha=0.3)
    ax.legend(handles=handles, loc="upper left", bbox_to_anchor=(1.01, 1.0), fontsize=9)


def plot_hole(
    rows: Sequence[CycleRecord],
    path: Path,
    title: str,
    tolerance: tuple[float, float],
    time_to_tolerance_s: float | None = None,
) -> Path:
    """Write a 1000×700 px PNG of a hole's error against ``t_s``; returns ``path``.

    Top: position error x,y,z (mm); bottom: orientation error w,p,r (deg), left out
    when every orientation error is 0 or missing (a position-only job). Measured
    error solid, true error (if known) dashed in the same colour, ±tolerance
    shaded, a dotted vertical line at ``time_to_tolerance_s``.
    """
    if not rows:
        raise ValueError(f"{title}: no cycle records to plot")
    t, meas, true = error_arrays(rows)
    with_orientation = has_orientation(rows)
    fig, axes = _new_figure(2 if with_orientation else 1)
    _error_axis(
        axes[0],
        t,
        meas[:, :3],
        true[:, :3],
        ("x", "y", "z"),
        "mm",
        float(tolerance[0]),
        time_to_tolerance_s,
    )
    axes[0].set_title("position error")
    if with_orientation:
        _error_axis(
            axes[1],
            t,
            meas[:, 3:],
            true[:, 3:],
            ("w", "p", "r"),
            "deg",
            float(tolerance[1]),
            time_to_tolerance_s,
        )
        axes[1].set_title("orientation error")
    axes[-1].set_xlabel("time since start of correction (s)")
    fig.suptitle(title)
    return _save(fig, path)


def plot_round_overview(
    rows_by_hole: Mapping[str, Sequence[CycleRecord]],
    path: Path,
    title: str,
    tolerance: tuple[float, float],
) -> Path:
    """Write a PNG comparing the holes of a round: the largest |x,y,z| (mm) and the
    largest |w,p,r| (deg) of the measured error of each hole against ``t_s``, on a
    log scale, with the tolerance as a horizontal line. Returns ``path``."""
    series = {h: error_arrays(r) for h, r in rows_by_hole.items() if r}
    if not series:
        raise ValueError(f"{title}: no cycle records to plot")
    with_orientation = any(_has_data(m[:, 3:]) for _, m, _ in series.values())
    fig, axes = _new_figure(2 if with_orientation else 1)
    parts = [(slice(0, 3), "mm", float(tolerance[0]), "max |x,y,z|")]
    if with_orientation:
        parts.append((slice(3, 6), "deg", float(tolerance[1]), "max |w,p,r|"))
    floor = min(float(tolerance[0]), float(tolerance[1])) / 100.0 or 1e-6
    for ax, (cols, unit, tol, label) in zip(axes, parts, strict=True):
        for hole, (t, meas, _true) in series.items():
            block = np.abs(meas[:, cols])
            with np.errstate(invalid="ignore"):
                peak = np.where(np.all(np.isfinite(block), axis=1), block.max(axis=1), np.nan)
            ax.plot(t, np.maximum(peak, floor), lw=1.4, label=f"hole {hole}")
        ax.axhline(tol, color="tab:red", lw=1.0, ls="--", label=f"tolerance {tol:g} {unit}")
        ax.set_yscale("log")
        ax.set_ylabel(f"{label} ({unit})")
        ax.grid(True, which="both", alpha=0.3)
        ax.legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), fontsize=9)
    axes[-1].set_xlabel("time since start of correction (s)")
    fig.suptitle(title)
    return _save(fig, path)


def _save(fig, path: Path) -> Path:
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, format="png", dpi=DPI)
    return path
