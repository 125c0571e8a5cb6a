"""Reading a run's ``report.json`` back and printing it as a fixed-width table
(``dpc report DIR``)."""

from __future__ import annotations

import json
import math
from collections.abc import Callable, Iterable, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from dpc.errors import DpcError
from dpc.records import AXES

from .metrics import summary_stats
from .paths import path_table
from .writer import REPORT_FILE, SCHEMA_VERSION, round_stats

POSITION_AXES = ("x", "y", "z")
ORIENTATION_AXES = ("w", "p", "r")


class ReportError(DpcError):
    """A run report is missing, unreadable or malformed: invalid input (exit 2)."""

    exit_code = 2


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


@dataclass(frozen=True)
class Column:
    """One column of the per-hole table: its header (with the unit), how to get the
    cell text from a hole entry of ``report.json``, and whether it is a number
    (right-aligned). :data:`COLUMNS` is the table; a new report field gets a column by
    adding one here."""

    header: str
    cell: Callable[[Mapping[str, Any]], str]
    number: bool = True


def _overshoot(h: Mapping[str, Any]) -> str:
    over = h.get("overshoot_pct")
    vals = [_num(v) for v in over.values()] if isinstance(over, Mapping) else []
    return _fmt(max((v for v in vals if v is not None), default=None), ".1f")


def _err_cell(key: str, axes: tuple[str, ...]) -> Callable[[Mapping[str, Any]], str]:
    return lambda h: _fmt(_max_abs(h.get(key), axes), ".3f")


def _start(h: Mapping[str, Any]) -> str:
    learned = h.get("learned")
    return str(learned.get("start", "-")) if isinstance(learned, Mapping) else "-"


COLUMNS: list[Column] = [
    Column("hole", lambda h: str(h.get("id", "?")), number=False),
    Column("status", lambda h: str(h.get("status", "?")), number=False),
    Column("t_tol s", lambda h: _fmt(h.get("time_to_tolerance_s"), ".2f")),
    Column("t_ins s", lambda h: _fmt(h.get("time_to_insert_s"), ".2f")),
    Column("total s", lambda h: _fmt(h.get("time_total_s"), ".2f")),
    Column("cycles", lambda h: _fmt(h.get("cycles"), ".0f")),
    Column("overshoot %", _overshoot),
    Column("true os mm", lambda h: _fmt(h.get("overshoot_true_mm"), ".3f")),
    Column("true os deg", lambda h: _fmt(h.get("overshoot_true_deg"), ".3f")),
    Column("meas mm", _err_cell("final_error_measured", POSITION_AXES)),
    Column("meas deg", _err_cell("final_error_measured", ORIENTATION_AXES)),
    Column("true mm", _err_cell("final_error_true", POSITION_AXES)),
    Column("true deg", _err_cell("final_error_true", ORIENTATION_AXES)),
]
"""The per-hole table of ``dpc report`` (a ``start`` column is added when a learned-pose
controller ran, and the reason last)."""

_START = Column("start", _start, number=False)
_REASON = Column("reason", lambda h: str(h.get("reason") or "-"), number=False)


def _columns(holes: list[Mapping[str, Any]]) -> list[Column]:
    cols = list(COLUMNS)
    if any(isinstance(h.get("learned"), Mapping) for h in holes):
        cols.insert(2, _START)
    return [*cols, _REASON]


def _hole_table(holes: list[Mapping[str, Any]]) -> list[str]:
    cols = _columns(holes)
    header = [c.header for c in cols]
    if holes and all(h.get("kind") == "servo" for h in holes):
        header[0] = "run"
    rows = [[c.cell(h) for c in cols] for h in holes]
    return _table(header, rows, {i for i, c in enumerate(cols) if c.number})


def plan_of(report: Mapping[str, Any]) -> dict[str, Any]:
    """The job's plan from ``meta.plan`` (holes and servo runs per round, rounds,
    totals); for a report without one, what it holds."""
    meta = report.get("meta")
    plan = meta.get("plan") if isinstance(meta, Mapping) else None
    if isinstance(plan, Mapping):
        return dict(plan)
    holes = [h for r in report.get("rounds") or [] for h in r.get("holes") or []]
    servo = [h for h in holes if _is_servo(h)]
    return {"holes": len(holes) - len(servo), "servo": len(servo), "rounds": None}


def _is_servo(h: Mapping[str, Any]) -> bool:
    ins = h.get("insertion")
    return h.get("kind") == "servo" or (isinstance(ins, Mapping) and ins.get("kind") == "servo")


def _ok(h: Mapping[str, Any]) -> bool:
    return h.get("status") in ("inserted", "reached") or (
        _is_servo(h) and h.get("status") == "inserted"  # reports written before "reached"
    )


def _round_line(holes: list[Mapping[str, Any]], plan: Mapping[str, Any]) -> str:
    """The figures of one round under its table (:func:`dpc.report.writer.round_stats`)."""
    st = round_stats([dict(h) for h in holes])
    t = st["time_to_tolerance_s"]
    parts = []
    n_holes = [h for h in holes if not _is_servo(h)]
    n_servo = [h for h in holes if _is_servo(h)]
    per_round_holes = plan.get("holes_per_round")
    per_round_servo = plan.get("servo_per_round")
    if n_holes or per_round_holes:
        total = len(per_round_holes) if isinstance(per_round_holes, list) else len(n_holes)
        parts.append(f"inserted {sum(_ok(h) for h in n_holes)}/{total}")
    if n_servo or per_round_servo:
        total = len(per_round_servo) if isinstance(per_round_servo, list) else len(n_servo)
        parts.append(f"servo runs within tolerance {sum(_ok(h) for h in n_servo)}/{total}")
    out = "  " + ", ".join(parts)
    if t["median"] is not None:
        out += f", time to tolerance median {t['median']:.2f} s (max {t['max']:.2f} s)"
    totals = [_num(h.get("time_total_s")) for h in holes]
    totals = [v for v in totals if v is not None]
    if totals:
        out += f", {_per(holes)} median {_median(totals):.2f} s"
    if any(isinstance(h.get("learned"), Mapping) for h in holes):
        out += f", learned starts {st['learned_starts']}/{st['holes']}"
        if st["learned_discarded"]:
            out += f" ({st['learned_discarded']} discarded)"
    return out


def _per(holes: list[Mapping[str, Any]]) -> str:
    servo = all(_is_servo(h) for h in holes)
    return "time per servo run" if servo else "time per hole incl. insertion"


def _median(values: list[float]) -> float:
    v = sorted(values)
    n = len(v)
    return v[n // 2] if n % 2 else 0.5 * (v[n // 2 - 1] + v[n // 2])


def _vec(values: Any, spec: str = ".3f") -> str:
    if not isinstance(values, list | tuple):
        return "-"
    return "[" + ", ".join(_fmt(v, spec) for v in values) + "]"


def teach_lines(report: Mapping[str, Any]) -> list[str]:
    """What the teach, probe and registration steps found (``meta.teach``), one line
    each: the user frame, the TCP, the taught approach poses, probed holes, the part
    registered from a scan."""
    meta = report.get("meta")
    teach = meta.get("teach") if isinstance(meta, Mapping) else None
    if not isinstance(teach, Mapping) or not teach:
        return []
    out = ["teach and registration (mm, deg)"]
    uf = teach.get("uframe")
    if isinstance(uf, Mapping):
        out.append(
            f"  user frame   uframe2sensor {_vec(uf.get('uframe2sensor'))}, "
            f"angle BA–BC {_fmt(uf.get('angle_deg'), '.3f')}°"
        )
    tcp = teach.get("tcp")
    if isinstance(tcp, Mapping):
        out.append(
            f"  TCP          tool2flange {_vec(tcp.get('tool2flange'))}, "
            f"fit rms {_fmt(tcp.get('rms_mm'), '.3f')} mm"
        )
    approach = teach.get("approach")
    if isinstance(approach, Mapping):
        for hole, v in approach.items():
            a2p = v.get("approach2part") if isinstance(v, Mapping) else None
            out.append(f"  approach {hole:<4} approach2part {_vec(a2p)}")
    probed = teach.get("probed")
    if isinstance(probed, Mapping):
        for hole, v in probed.items():
            if isinstance(v, Mapping):
                out.append(
                    f"  probed {hole:<6} centre {_vec(v.get('center'))}, "
                    f"circle fit rms {_fmt(v.get('rms_mm'), '.3f')} mm"
                )
        if "probed_part_fit_rms_mm" in teach:
            out.append(
                f"  probed holes against the part: rms {_fmt(teach['probed_part_fit_rms_mm'], '.3f')} mm"
            )
    reg = teach.get("registration")
    if isinstance(reg, Mapping):
        holes = reg.get("holes") if isinstance(reg.get("holes"), Mapping) else {}
        measured = sum(
            1 for v in holes.values() if isinstance(v, Mapping) and v.get("target") == "measured"
        )
        line = (
            f"  registration {reg.get('cloud', '?')}: part2sensor {_vec(reg.get('part2sensor'))}, "
            f"rmse {_fmt(reg.get('rmse_mm'), '.3f')} mm, fitness {_fmt(reg.get('fitness'), '.3f')}, "
            f"holes measured {measured}/{len(holes)}"
        )
        true = reg.get("true_error")
        if isinstance(true, Mapping):
            line += (
                f", true error {_fmt(true.get('position_mm'), '.3f')} mm / "
                f"{_fmt(true.get('rotation_deg'), '.3f')}°"
            )
        out.append(line)
    return out


def learned_lines(report: Mapping[str, Any]) -> list[str]:
    """What the run said about learned poses before it started (``meta.learned``)."""
    meta = report.get("meta")
    learned = meta.get("learned") if isinstance(meta, Mapping) else None
    if not isinstance(learned, list) or not learned:
        return []
    return ["learned poses (before the run)", *(f"  {line}" for line in learned)]


def format_summary(report: Mapping[str, Any]) -> str:
    """A fixed-width text summary of a report (as :func:`load_report` returns it).

    Header: recipe, seed, status, wall and simulated time and their ratio. The
    teach and registration results, the learned poses the run started with. One
    table per round (:data:`COLUMNS`): hole, status, time to tolerance, time of the
    whole hole including the insertion, cycles, largest overshoot, final measured
    and true error (largest |x,y,z| in mm and |w,p,r| in deg), reason. Footer:
    holes inserted of those planned, median times, the job's time, warnings.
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
    for block in (teach_lines(report), learned_lines(report)):
        if block:
            lines.append("")
            lines.extend(block)

    plan = plan_of(report)
    holes: list[tuple[Any, Mapping[str, Any]]] = []
    paths_all: list[Mapping[str, Any]] = []
    for rnd in report.get("rounds") or []:
        rholes = [h for h in rnd.get("holes") or [] if isinstance(h, Mapping)]
        holes.extend((rnd.get("round", "?"), h) for h in rholes)
        lines.append("")
        lines.append(f"round {rnd.get('round', '?')}")
        rpaths = [p for p in rnd.get("paths") or [] if isinstance(p, Mapping)]
        if rholes:
            lines.extend(_hole_table(rholes))
            lines.append(_round_line(rholes, plan))
        elif not rpaths:
            lines.append("  (no holes finished)")
        if rpaths:
            header, rows = path_table(rpaths)
            lines.extend(_table(header, rows, {2, 3, 4, 5, 6, 7}))
            paths_all.extend(rpaths)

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
    real = [h for _, h in holes if not _is_servo(h)]
    servo = [h for _, h in holes if _is_servo(h)]
    footer = []
    planned_holes = plan.get("holes") if isinstance(plan.get("holes"), int) else len(real)
    planned_servo = plan.get("servo") if isinstance(plan.get("servo"), int) else len(servo)
    if planned_holes or real:
        footer.append(f"holes inserted {sum(_ok(h) for h in real)}/{planned_holes}")
    if planned_servo or servo:
        footer.append(f"servo runs within tolerance {sum(_ok(h) for h in servo)}/{planned_servo}")
    stats = summary_stats(_num(h.get("time_to_tolerance_s")) for _, h in holes if _ok(h))
    planned_paths = plan.get("paths") if isinstance(plan.get("paths"), int) else len(paths_all)
    if planned_paths or paths_all:
        footer.append(
            f"paths followed {sum(p.get('status') == 'followed' for p in paths_all)}/{planned_paths}"
        )
    text = "   ".join(footer) or "nothing planned"
    if stats["median"] is not None:
        text += (
            f"   median time to tolerance {stats['median']:.2f} s"
            f" (p95 {stats['p95']:.2f} s, max {stats['max']:.2f} s)"
        )
    lines.append(text)
    totals = [v for _, h in holes if (v := _num(h.get("time_total_s"))) is not None]
    if totals:
        job = (
            f"time per hole incl. insertion median {_median(totals):.2f} s, sum {sum(totals):.2f} s"
        )
        if sim is not None:
            job += f"; whole job {sim:.2f} s (teaching and moves included)"
        lines.append(job)
    warnings = list(report.get("warnings") or [])
    for r, h in holes:
        warnings.extend(f"round {r} hole {h.get('id')}: {w}" for w in h.get("warnings") or [])
    if warnings:
        lines.append(f"warnings ({len(warnings)}):")
        lines.extend(f"  - {w}" for w in warnings)
    return "\n".join(lines) + "\n"


# ---------------------------------------------------------------------- compare


def _by_key(report: Mapping[str, Any]) -> dict[tuple[Any, str], Mapping[str, Any]]:
    return {
        (rnd.get("round"), str(h.get("id"))): h
        for rnd in report.get("rounds") or []
        for h in rnd.get("holes") or []
        if isinstance(h, Mapping)
    }


def _delta(a: Any, b: Any, spec: str) -> str:
    fa, fb = _num(a), _num(b)
    if fa is None or fb is None:
        return "-"
    return format(fb - fa, "+" + spec)


def _run_line(label: str, name: str, report: Mapping[str, Any]) -> str:
    meta = report.get("meta") if isinstance(report.get("meta"), Mapping) else {}
    devices = ", ".join(
        f"{k} {meta[k]}" for k in ("controller", "tracker", "robot") if meta.get(k) is not None
    )
    seed = report.get("seed")
    return (
        f"{label}: {name}  (recipe {report.get('recipe')}, seed {'-' if seed is None else seed}, "
        f"status {report.get('status')}" + (f"; {devices}" if devices else "") + ")"
    )


def format_comparison(a: Mapping[str, Any], b: Mapping[str, Any], names: tuple[str, str]) -> str:
    """Two runs side by side, per round and hole: status, time to tolerance, time
    of the whole hole, final true (else measured) error, and B − A of the times."""
    lines = [_run_line("A", names[0], a), _run_line("B", names[1], b)]
    ka, kb = _by_key(a), _by_key(b)
    keys = list(ka) + [k for k in kb if k not in ka]
    header = [
        "round",
        "hole",
        "status A",
        "status B",
        "t_tol A s",
        "t_tol B s",
        "Δt_tol s",
        "total A s",
        "total B s",
        "err A mm",
        "err B mm",
        "err A deg",
        "err B deg",
    ]
    rows = []

    def err(h: Mapping[str, Any] | None, axes: tuple[str, ...]) -> str:
        if h is None:
            return "-"
        e = h.get("final_error_true") or h.get("final_error_measured")
        return _fmt(_max_abs(e, axes), ".3f")

    for key in keys:
        ha, hb = ka.get(key), kb.get(key)
        get = lambda h, k: None if h is None else h.get(k)  # noqa: E731
        rows.append(
            [
                str(key[0]),
                key[1],
                str(get(ha, "status") or "-"),
                str(get(hb, "status") or "-"),
                _fmt(get(ha, "time_to_tolerance_s"), ".2f"),
                _fmt(get(hb, "time_to_tolerance_s"), ".2f"),
                _delta(get(ha, "time_to_tolerance_s"), get(hb, "time_to_tolerance_s"), ".2f"),
                _fmt(get(ha, "time_total_s"), ".2f"),
                _fmt(get(hb, "time_total_s"), ".2f"),
                err(ha, POSITION_AXES),
                err(hb, POSITION_AXES),
                err(ha, ORIENTATION_AXES),
                err(hb, ORIENTATION_AXES),
            ]
        )
    lines.append("")
    if rows:
        lines.extend(_table(header, rows, set(range(4, len(header)))))
    else:
        lines.append("(no holes in either run)")
    lines.append("(err: the final true error where the run knows it, else the measured one)")
    return "\n".join(lines) + "\n"
