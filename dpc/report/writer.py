"""The run report: ``log.csv`` written cycle by cycle as the run goes,
``report.json`` rewritten (atomically) after every hole, plots at the end.

An abort, a crash or Ctrl-C therefore leaves a log of every cycle that ran and a
valid ``report.json`` (``"status": "running"``) of every hole that finished.

A run owns its folder: it holds an exclusive lock on ``.dpc-run.lock`` there for its
whole life (a second run into the same folder is refused, :class:`dpc.errors.UsageError`),
and at the start removes what a previous run in that folder left that this run would
not overwrite (its plots, a temporary report file a ``kill -9`` left behind).
"""

from __future__ import annotations

import contextlib
import csv
import time
from pathlib import Path
from types import TracebackType
from typing import Any

from dpc.errors import DpcError, UsageError
from dpc.fileio import file_lock, remove_stale_temps, write_json_atomic
from dpc.records import AXES

from .metrics import summary_stats
from .paths import PathResult, path_file_stem, write_samples
from .results import RUN_STATUSES, CycleRecord, HoleResult

SCHEMA_VERSION = 1
REPORT_FILE = "report.json"
LOG_FILE = "log.csv"
PLOTS_DIR = "plots"
LOCK_FILE = ".dpc-run.lock"

AXIS_UNITS = {"x": "mm", "y": "mm", "z": "mm", "w": "deg", "p": "deg", "r": "deg"}


def log_column(prefix: str, axis: str) -> str:
    """The ``log.csv`` column of one axis, with its unit: ``("err", "x")`` →
    ``"err_x_mm"``, ``("corr", "w")`` → ``"corr_w_deg"``."""
    return f"{prefix}_{axis}_{AXIS_UNITS[axis]}"


LOG_COLUMNS: tuple[str, ...] = (
    "round",
    "hole",
    "cycle",
    "t_s",
    "clock_s",
    "state",
    "samples",
    *(log_column("err", a) for a in AXES),
    *(log_column("true", a) for a in AXES),
    *(log_column("corr", a) for a in AXES),
    "pending_mm",
)
"""The columns of ``log.csv``, each physical one named with its unit: ``t_s`` time
since the start of the hole's correction and ``clock_s`` the job clock (s);
``samples`` the tracker frames the filter used (a count); ``err_*`` the measured
error, ``true_*`` the ground truth (empty when unknown), ``corr_*`` the correction
sent (empty when none), in mm (x, y, z) and deg (w, p, r), user frame;
``pending_mm`` the offset the robot had not yet executed (mm). ``round``, ``hole``,
``cycle`` and ``state`` are the round number, hole id, cycle index and what the
cycle did."""


def _cell(value: float | int | None) -> str:
    if value is None:
        return ""
    if isinstance(value, int):
        return str(value)
    f = float(value)
    return repr(f) if f == f and f not in (float("inf"), float("-inf")) else ""


def _six(values) -> list[str]:
    return [""] * len(AXES) if values is None else [_cell(float(v)) for v in values]


def round_stats(holes: list[dict[str, Any]]) -> dict[str, Any]:
    """Figures of one round from its hole entries: holes inserted of total, servo runs
    that reached the tolerance, time to tolerance (median, p95, max, s) of both, and how many holes started
    from a learned pose (``learned_starts``) or discarded one (``learned_discarded``)."""
    from dpc.report.metrics import summary_stats

    inserted = [h for h in holes if h.get("status") == "inserted"]
    ok = [h for h in holes if h.get("status") in ("inserted", "reached")]
    starts = [h["learned"].get("start") for h in holes if isinstance(h.get("learned"), dict)]
    return {
        "holes": len(holes),
        "inserted": len(inserted),
        "reached": len(ok) - len(inserted),
        "time_to_tolerance_s": summary_stats(
            t
            for h in ok
            if isinstance(t := h.get("time_to_tolerance_s"), int | float)
            and not isinstance(t, bool)
        ),
        "learned_starts": starts.count("learned"),
        "learned_discarded": starts.count("discarded"),
    }


def error_text(exc: BaseException) -> str:
    """The text a report gives for an exception: a DpcError's own message, else
    ``Type: message``."""
    if isinstance(exc, DpcError):
        return str(exc)
    if isinstance(exc, KeyboardInterrupt):
        return "interrupted (KeyboardInterrupt)"
    msg = str(exc)
    return f"{type(exc).__name__}: {msg}" if msg else type(exc).__name__


class RunReport:
    """The report of one ``dpc run`` in ``out_dir``.

    ``log.csv`` is opened (with its header) and ``report.json`` written with status
    ``"running"`` as soon as the report is created. Call :meth:`log_cycle` every
    cycle, :meth:`add_hole` when a hole ends, :meth:`warn` for anything the reader
    should know, and :meth:`finish` at the end. Used as a context manager, an
    exception still finishes the report (status ``"failed"``, or ``"interrupted"``
    on Ctrl-C) with the error text, and is re-raised; a block left normally without
    :meth:`finish` finishes as ``"completed"``.

    ``tolerance`` is ``(mm, deg)``. ``meta`` (anything JSON-able: versions, recipe
    path, plugins) is stored under ``"meta"``. ``plots=False`` skips the plots (and
    does not keep the cycle records in memory).
    """

    def __init__(
        self,
        out_dir: Path,
        recipe: str,
        seed: int | None,
        tolerance: tuple[float, float],
        meta: dict | None = None,
        *,
        plots: bool = True,
    ) -> None:
        self.out_dir = Path(out_dir)
        self.recipe = str(recipe)
        self.seed = None if seed is None else int(seed)
        self.tolerance = (float(tolerance[0]), float(tolerance[1]))
        self.meta = dict(meta or {})
        self.make_plots = plots
        self.warnings: list[str] = []
        self.holes: list[HoleResult] = []
        self.paths: list[PathResult] = []
        self._path_samples: dict[tuple[int, str], list[Any]] = {}
        self.rows: dict[tuple[int, str], list[CycleRecord]] = {}
        self.report_path = self.out_dir / REPORT_FILE
        self.log_path = self.out_dir / LOG_FILE
        self.plots_dir = self.out_dir / PLOTS_DIR
        self._t0 = time.monotonic()
        self._status = "running"
        self._error: str | None = None
        self._wall: float | None = None
        self._sim: float | None = None
        self._plots: list[Path] = []
        self._hole_plots: dict[tuple[int, str], Path] = {}
        self._paths: dict[str, Path] | None = None
        self._lock = contextlib.ExitStack()
        try:
            self.out_dir.mkdir(parents=True, exist_ok=True)
            try:
                self._lock.enter_context(file_lock(self.out_dir / LOCK_FILE, blocking=False))
            except BlockingIOError:
                raise UsageError(
                    f"{self.out_dir}: another run is writing to this folder",
                    hint="give each run its own --out (or none: the default folder is unique)",
                ) from None
            remove_stale_temps(self.out_dir, REPORT_FILE)
            self._remove_old_plots()
            self._log = open(self.log_path, "w", newline="", encoding="utf-8")
        except OSError as e:
            self._lock.close()
            raise UsageError(
                f"{self.out_dir}: cannot write the run report: {e.strerror or e}",
                hint="choose another output directory (--out)",
            ) from e
        self._csv = csv.writer(self._log)
        self._csv.writerow(LOG_COLUMNS)
        self._log.flush()
        self._write_report()

    # ------------------------------------------------------------------ run time

    @property
    def finished(self) -> bool:
        return self._paths is not None

    @property
    def status(self) -> str:
        return self._status

    def log_cycle(self, rec: CycleRecord) -> None:
        """Append one row to ``log.csv`` and flush it."""
        if self._log.closed:
            raise RuntimeError(f"{self.log_path}: the report is closed")
        self._csv.writerow(
            [
                rec.round,
                rec.hole,
                rec.cycle,
                _cell(rec.t_s),
                _cell(rec.clock_s),
                rec.state,
                rec.samples,
                *_six(rec.error_measured),
                *_six(rec.error_true),
                *_six(rec.correction),
                _cell(rec.pending_mm),
            ]
        )
        self._log.flush()
        if self.make_plots:
            self.rows.setdefault((int(rec.round), str(rec.hole)), []).append(rec)

    def add_hole(self, result: HoleResult) -> None:
        """Record a finished hole and rewrite ``report.json`` (status ``"running"``)."""
        if self.finished:
            raise RuntimeError(f"{self.report_path}: the report is already finished")
        self.holes.append(result)
        self._write_report()

    def add_path(self, result: PathResult, samples: list[Any]) -> None:
        """Record a finished (or stopped) path with its deviation samples
        (:class:`dpc.pathfollow.loop.PathSample`): ``path_round{r}_{id}.csv`` now, its
        plot at :meth:`finish`; rewrites ``report.json``."""
        if self.finished:
            raise RuntimeError(f"{self.report_path}: the report is already finished")
        stem = path_file_stem(result.round, result.id)
        try:
            write_samples(samples, self.out_dir / f"{stem}.csv")
            result.data = f"{stem}.csv"
        except OSError as e:
            self.warnings.append(f"path {result.id}: samples not written: {e}")
        self.paths.append(result)
        if self.make_plots:
            self._path_samples[(int(result.round), str(result.id))] = list(samples)
        self._write_report()

    def warn(self, msg: str) -> None:
        """Add a run-level warning (kept in order, repeated messages once)."""
        msg = str(msg)
        if msg not in self.warnings:
            self.warnings.append(msg)
            self._write_report()

    def finish(
        self,
        status: str,
        wall_time_s: float,
        sim_time_s: float | None,
        error: str | None = None,
    ) -> dict[str, Path]:
        """Write the plots and the final ``report.json``; close the log.

        ``status`` is ``"completed"``, ``"aborted"``, ``"failed"`` or
        ``"interrupted"``. Returns the paths written: ``"report"``, ``"log"``, and
        one per plot keyed by its file stem (``"round1_holeH2"``, ``"round1"``).
        A plot that cannot be drawn becomes a warning, never a lost report.
        Calling it again returns the same paths.
        """
        if self._paths is not None:
            return dict(self._paths)
        if status not in RUN_STATUSES:
            raise ValueError(f"run status must be one of {sorted(RUN_STATUSES)}, got {status!r}")
        self._status, self._error = status, error
        self._wall, self._sim = float(wall_time_s), sim_time_s
        self._close_log()
        if self.make_plots:
            self._draw_plots()
        self._write_report()
        paths = {"report": self.report_path, "log": self.log_path}
        paths.update({p.stem: p for p in self._plots})
        self._paths = paths
        self.rows.clear()
        return dict(paths)

    def close(self) -> None:
        """Close the log (idempotent). Does not finish the report: if :meth:`finish`
        was not called, ``report.json`` keeps status ``"running"``."""
        self._close_log()

    def __enter__(self) -> RunReport:
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> bool:
        try:
            if not self.finished:
                wall = time.monotonic() - self._t0
                if exc is None:
                    self.finish("completed", wall, self._sim)
                else:
                    status = "interrupted" if isinstance(exc, KeyboardInterrupt) else "failed"
                    self.finish(status, wall, self._sim, error_text(exc))
        except Exception:
            if exc is None:
                raise
        finally:
            self.close()
        return False

    # ----------------------------------------------------------------- internals

    def _close_log(self) -> None:
        if not self._log.closed:
            self._log.flush()
            self._log.close()
        self._lock.close()  # the folder is free for the next run

    def _remove_old_plots(self) -> None:
        """A reused folder must not show a previous run's plots beside this report."""
        if self.plots_dir.is_dir():
            for png in self.plots_dir.glob("*.png"):
                png.unlink()

    def _draw_plots(self) -> None:
        from .plots import plot_filename, plot_hole, plot_round_overview, plot_scale

        results = {(h.round, str(h.id)): h for h in self.holes}
        # one scale for every hole of the run (servo runs among themselves): comparable plots
        ends = [h.insertion_window_s[1] for h in self.holes if h.insertion_window_s]
        scale = plot_scale(self.rows, ends)
        used: set[str] = set()
        by_round: dict[int, dict[str, list[CycleRecord]]] = {}
        self._draw_path_plots()
        for (rnd, hole), rows in self.rows.items():
            if not rows or (rnd, hole) in self._path_samples:
                continue
            by_round.setdefault(rnd, {})[hole] = rows
            name = plot_filename(rnd, hole)
            n = 2
            while name in used:
                name = plot_filename(rnd, f"{hole}-{n}")
                n += 1
            used.add(name)
            result = results.get((rnd, hole))
            status = result.status if result else "unfinished"
            title = f"{self.recipe} — round {rnd}, hole {hole}: {status}"
            start = (result.learned or {}).get("start") if result else None
            if start in ("learned", "discarded"):
                title += f" ({start} start)"
            try:
                path = plot_hole(
                    rows,
                    self.plots_dir / name,
                    title,
                    self.tolerance,
                    result.time_to_tolerance_s if result else None,
                    insertion_window_s=result.insertion_window_s if result else None,
                    scale=scale,
                )
            except Exception as e:  # a plot must never cost the report
                self.warnings.append(f"plot of round {rnd} hole {hole} failed: {error_text(e)}")
                continue
            self._plots.append(path)
            self._hole_plots[(rnd, hole)] = path
        for rnd, holes in sorted(by_round.items()):
            if len(holes) < 2:
                continue
            try:
                path = plot_round_overview(
                    holes,
                    self.plots_dir / f"round{rnd}.png",
                    f"{self.recipe} — round {rnd}: error of every hole",
                    self.tolerance,
                )
            except Exception as e:
                self.warnings.append(f"overview plot of round {rnd} failed: {error_text(e)}")
                continue
            self._plots.append(path)

    def _draw_path_plots(self) -> None:
        from .paths import plot_path

        for result in self.paths:
            key = (int(result.round), str(result.id))
            samples = self._path_samples.get(key)
            if not samples:
                continue
            title = (
                f"{self.recipe} — round {result.round}, path {result.id} "
                f"({result.speed_mm_s:g} mm/s): {result.status}"
            )
            try:
                png = plot_path(
                    samples,
                    result,
                    self.plots_dir / f"{path_file_stem(result.round, result.id)}.png",
                    title,
                )
            except Exception as e:  # a plot must never cost the report
                self.warnings.append(f"plot of path {result.id} failed: {error_text(e)}")
                continue
            self._plots.append(png)
            result.plot = self._rel(png)

    def _rel(self, path: Path) -> str:
        return path.relative_to(self.out_dir).as_posix()

    def to_json(self) -> dict[str, Any]:
        """The content of ``report.json`` as it stands now."""
        rounds: dict[int, list[dict[str, Any]]] = {}
        for h in self.holes:
            entry = h.to_json()
            plot = self._hole_plots.get((h.round, str(h.id)))
            if plot is not None:
                entry["plot"] = self._rel(plot)
            rounds.setdefault(int(h.round), []).append(entry)
        paths: dict[int, list[dict[str, Any]]] = {}
        for p in self.paths:
            paths.setdefault(int(p.round), []).append(p.to_json())
            rounds.setdefault(int(p.round), [])
        times = [h.time_to_tolerance_s for h in self.holes if h.status in ("inserted", "reached")]
        plan = self.meta.get("plan") if isinstance(self.meta.get("plan"), dict) else {}
        wall = self._wall if self._wall is not None else time.monotonic() - self._t0
        summary: dict[str, Any] = {
            "holes": len(self.holes),
            "inserted": sum(1 for h in self.holes if h.status == "inserted"),
            "reached": sum(1 for h in self.holes if h.status == "reached"),
            "planned_holes": plan.get("holes"),
            "planned_servo": plan.get("servo"),
            "time_to_tolerance_s": summary_stats(times),
        }
        if self.paths or plan.get("paths"):
            summary["planned_paths"] = plan.get("paths")
            summary["paths"] = len(self.paths)
            summary["paths_followed"] = sum(1 for p in self.paths if p.status == "followed")
        return {
            "schema_version": SCHEMA_VERSION,
            "recipe": self.recipe,
            "seed": self.seed,
            "wall_time_s": wall,
            "sim_time_s": self._sim,
            "status": self._status,
            "error": self._error,
            "tolerance": {"position_mm": self.tolerance[0], "orientation_deg": self.tolerance[1]},
            "warnings": list(self.warnings),
            "summary": summary,
            "rounds": [
                {"round": r, "holes": holes, "stats": round_stats(holes)}
                | ({"paths": paths[r]} if r in paths else {})
                for r, holes in sorted(rounds.items())
            ],
            "plots": [self._rel(p) for p in self._plots],
            "log": LOG_FILE,
            "meta": self.meta,
        }

    def _write_report(self) -> None:
        write_json_atomic(self.report_path, self.to_json())
