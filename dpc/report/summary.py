"""Reading a run's ``report.json`` back and printing it as a fixed-width table
(``dpc report DIR``)."""

from __future__ import annotations

import json
import math
from collections.abc import Iterable, Mapping
from pathlib import Path
from typing import Any

from dpc.errors import DpcError
from dpc.records import AXES

from .metrics import summary_stats
from .writer import REPORT_FILE, SCHEMA_VERSION, round_stats

POSITION_AXES = ("x", "y", "z")
ORIENTATION_AXES = ("w", "p", "r")


class ReportError(DpcError):
    """A run report is missing, unreadable or malformed."""


def load_report(out_dir: Path | str) -> dict[str, Any]:
    """The parsed ``report.json`` of a run directory (or the file itself).

    Raises :class:`ReportError` (a :class:`~dpc.errors.DpcError`) naming the file
    and the reason when it is missing, unreadable, not JSON, or not a dpc report.
    """
    p = Path(out_dir)
    path = p if p.suffix == ".json" or p.is_file() else p / REPORT_FILE
    if not path.exists():
        where = f"{p}: no such directory" if not p.exists() else f"{path}: no such file"
        raise ReportError(
            f"{where} (no run report)",
            hint="give the output directory of a `dpc run` (the one holding report.json)",
        )
    try:
        text = path.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as e:
        reason = e.strerror if isinstance(e, OSError) and e.strerror else str(e)
        raise ReportError(f"{path}: cannot read the run report: {reason}") from e
    try:
        data = json.loads(text)
    except json.JSONDecodeError as e:
        raise ReportError(
            f"{path}: not valid JSON (line {e.lineno}, column {e.colno}: {e.msg})",
            hint="the file is damaged; log.csv beside it still holds every cycle",
        ) from e
    _check(path, data)
    return data


def _check(path: Path, data: Any) -> None:
    def bad(reason: str) -> ReportError:
        return ReportError(f"{path}: not a dpc run report: {reason}")

    if not isinstance(data, dict):
        raise bad(f"expected a JSON object, got {type(data).__name__}")
    if "schema_version" not in data:
        raise bad("no schema_version")
    if data["schema_version"] != SCHEMA_VERSION:
        raise ReportError(
            f"{path}: unsupported schema_version {data['schema_version']!r} "
            f"(this dpc reads {SCHEMA_VERSION})",
            hint="read it with the dpc version that wrote it",
        )
    for key in ("recipe", "status", "rounds"):
        if key not in data:
            raise bad(f"no {key!r}")
    if not isinstance(data["rounds"], list):
        raise bad("rounds: expected a list")
    for i, rnd in enumerate(data["rounds"]):
        if not isinstance(rnd, dict) or not isinstance(rnd.get("holes"), list):
            raise bad(f"rounds[{i}]: expected an object with a list of holes")
        for j, hole in enumerate(rnd["holes"]):
            if not isinstance(hole, dict) or "id" not in hole or "status" not in hole:
                raise bad(f"rounds[{i}].holes[{j}]: expected an object with id and status")


# ---------------------------------------------------------------------- format


def _num(v: Any) -> float | None:
    if isinstance(v, bool) or not isinstance(v, (int, float)):
        return None
    return float(v) if math.isfinite(v) else None


def _fmt(v: Any, spec: str) -> str:
    f = _num(v)
    return "-" if f is None else format(f, spec)


def _max_abs(errors: Any, axes: Iterable[str]) -> float | None:
    if not isinstance(errors, Mapping):
        return None
    vals = [_num(errors.get(a)) for a in axes]
    vals = [abs(v) for v in vals if v is not None]
    return max(vals) if vals else None


def _table(header: list[str], rows: list[list[str]], right: set[int]) -> list[str]:
    widths = [max(len(r[i]) for r in [header, *rows]) for i in range(len(header))]

    def line(cells: list[str]) -> str:
        out = [
            c.rjust(w) if i in right else c.ljust(w)
            for i, (c, w) in enumerate(zip(cells, widths, strict=True))
        ]
        return "  ".join(out).rstrip()

    return [line(header), line(["-" * w for w in widths]), *(line(r) for r in rows)]


_HEADER = [
    "hole",
    "status",
    "t_tol s",
    "t_ins s",
    "cycles",
    "overshoot %",
    "true os mm",
    "true os deg",
    "meas mm",
    "meas deg",
    "true mm",
    "true deg",
    "reason",
]
_RIGHT = {2, 3, 4, 5, 6, 7, 8, 9, 10}


def _hole_row(h: Mapping[str, Any]) -> list[str]:
    over = h.get("overshoot_pct")
    over_vals = [_num(v) for v in over.values()] if isinstance(over, Mapping) else []
    over_max = max((v for v in over_vals if v is not None), default=None)
    meas, true = h.get("final_error_measured"), h.get("final_error_true")
    return [
        str(h.get("id", "?")),
        str(h.get("status", "?")),
        _fmt(h.get("time_to_tolerance_s"), ".2f"),
        _fmt(h.get("time_to_insert_s"), ".2f"),
        _fmt(h.get("cycles"), ".0f"),
        _fmt(over_max, ".1f"),
        _fmt(h.get("overshoot_true_mm"), ".3f"),
        _fmt(h.get("overshoot_true_deg"), ".3f"),
        _fmt(_max_abs(meas, POSITION_AXES), ".3f"),
        _fmt(_max_abs(meas, ORIENTATION_AXES), ".3f"),
        _fmt(_max_abs(true, POSITION_AXES), ".3f"),
        _fmt(_max_abs(true, ORIENTATION_AXES), ".3f"),
        str(h.get("reason") or "-"),
    ]


def _round_line(holes: list[Mapping[str, Any]]) -> str:
    """The figures of one round under its table (:func:`dpc.report.writer.round_stats`)."""
    st = round_stats([dict(h) for h in holes])
    t = st["time_to_tolerance_s"]
    out = f"  inserted {st['inserted']}/{st['holes']}"
    if t["median"] is not None:
        out += f", time to tolerance median {t['median']:.2f} s (max {t['max']:.2f} s)"
    if any(isinstance(h.get("learned"), Mapping) for h in holes):
        out += f", learned starts {st['learned_starts']}/{st['holes']}"
        if st["learned_discarded"]:
            out += f" ({st['learned_discarded']} discarded)"
    return out


def format_summary(report: Mapping[str, Any]) -> str:
    """A fixed-width text summary of a report (as :func:`load_report` returns it).

    Header: recipe, seed, status, wall and simulated time and their ratio. One
    table per round: hole, status, time to tolerance, cycles, largest overshoot,
    final measured and true error (largest |x,y,z| in mm and |w,p,r| in deg),
    reason. Footer: holes inserted of total, median time to tolerance, warnings.
    """
    lines: list[str] = []
    seed = report.get("seed")
    lines.append(
        f"recipe {report.get('recipe', '?')}   seed {'-' if seed is None else seed}   "
        f"status {report.get('status', '?')}"
    )
    wall, sim = _num(report.get("wall_time_s")), _num(report.get("sim_time_s"))
    timing = f"wall {_fmt(wall, '.2f')} s"
    if sim is not None:
        timing += f"   sim {sim:.2f} s"
        if wall:
            timing += f"   speed {sim / wall:.1f}× real time"
    lines.append(timing)
    tol = report.get("tolerance")
    if isinstance(tol, Mapping):
        lines.append(
            f"tolerance ±{_fmt(tol.get('position_mm'), 'g')} mm / "
            f"±{_fmt(tol.get('orientation_deg'), 'g')}°"
        )
    if report.get("error"):
        lines.append(f"error: {report['error']}")

    holes: list[tuple[Any, Mapping[str, Any]]] = []
    for rnd in report.get("rounds") or []:
        rholes = [h for h in rnd.get("holes") or [] if isinstance(h, Mapping)]
        holes.extend((rnd.get("round", "?"), h) for h in rholes)
        lines.append("")
        lines.append(f"round {rnd.get('round', '?')}")
        if rholes:
            lines.extend(_table(_HEADER, [_hole_row(h) for h in rholes], _RIGHT))
            lines.append(_round_line(rholes))
        else:
            lines.append("  (no holes finished)")

    ise_rows = [
        [str(h.get("id"))] + [f"{_num(h['insertion']['ise'].get(a)) or 0.0:.4g}" for a in AXES]
        for _, h in holes
        if isinstance(h.get("insertion"), Mapping)
        and isinstance(h["insertion"].get("ise"), Mapping)
    ]
    if ise_rows:
        lines.append("")
        lines.append("integral of squared error (thesis Table 4.3; mm²·s, deg²·s)")
        lines.extend(_table(["run", *AXES], ise_rows, set(range(1, 7))))

    lines.append("")
    servo = [
        h
        for _, h in holes
        if isinstance(h.get("insertion"), Mapping) and h["insertion"].get("kind") == "servo"
    ]
    inserted = [h for _, h in holes if h.get("status") == "inserted"]
    stats = summary_stats(_num(h.get("time_to_tolerance_s")) for h in inserted)
    footer = (
        f"holes inserted {len(inserted)}/{len(holes)}"
        if not servo
        else f"servo runs within tolerance {len(inserted)}/{len(holes)}"
    )
    if stats["median"] is not None:
        footer += (
            f"   median time to tolerance {stats['median']:.2f} s"
            f" (p95 {stats['p95']:.2f} s, max {stats['max']:.2f} s)"
        )
    lines.append(footer)
    warnings = list(report.get("warnings") or [])
    for r, h in holes:
        warnings.extend(f"round {r} hole {h.get('id')}: {w}" for w in h.get("warnings") or [])
    if warnings:
        lines.append(f"warnings ({len(warnings)}):")
        lines.extend(f"  - {w}" for w in warnings)
    return "\n".join(lines) + "\n"
