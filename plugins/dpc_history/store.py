"""The history database: where it is (:func:`resolve_target`), opening it
(:class:`HistoryStore`, migrating a new one), writing journal operations
idempotently (:meth:`HistoryStore.apply`) and the queries of ``dpc history``.

A target is ``off``, a file path (SQLite), ``sqlite:///PATH`` or
``postgresql://user:password@host:port/db`` (written through psycopg 3).
"""

from __future__ import annotations

import json
import os
from collections.abc import Iterable, Iterator, Mapping
from contextlib import contextmanager
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

from sqlalchemy import Engine, create_engine, event, select, update
from sqlalchemy.dialects.postgresql import insert as pg_insert
from sqlalchemy.dialects.sqlite import insert as sqlite_insert
from sqlalchemy.engine import Connection, make_url
from sqlalchemy.exc import SQLAlchemyError

from dpc.errors import DpcError
from dpc.records import AXES

from .schema import NewerSchema, check_version, holes, migrate, runs, stored_version

ENV = "DPC_HISTORY"
OFF = ("off", "none", "no", "0")


class HistoryUnavailable(DpcError):
    """The history database cannot be opened or written (path, server, password)."""

    exit_code = 2


def default_path() -> Path:
    """The embedded default: ``history.sqlite`` in the user's data directory."""
    from platformdirs import user_data_path

    return user_data_path("dpc", appauthor=False) / "history.sqlite"


def resolve_target(option: str | None = None) -> str | None:
    """The history target: ``--history`` if given, else ``$DPC_HISTORY``, else the
    default SQLite file; None when switched off."""
    value = option if option is not None else os.environ.get(ENV)
    if value is None or not value.strip():
        return str(default_path())
    value = value.strip()
    return None if value.lower() in OFF else value


def database_url(target: str) -> str:
    """A SQLAlchemy URL for a target (a path becomes an absolute ``sqlite:///`` URL)."""
    if target.startswith(("postgresql://", "postgres://")):
        return "postgresql+psycopg://" + target.split("://", 1)[1]
    if "://" in target:
        return target
    return f"sqlite:///{Path(target).expanduser().absolute()}"


def shown(target: str) -> str:
    """The target as it may be printed (password hidden)."""
    if "://" not in target:
        return target
    try:
        return make_url(database_url(target)).render_as_string(hide_password=True)
    except Exception:  # an unparsable URL: print no part of it that may hold a password
        return target.split("://", 1)[0] + "://…"


def _hint(message: str, target: str) -> str:
    low = message.lower()
    if "password" in low or "authentication" in low:
        return "check the user name and password in the history URL"
    if "refused" in low or "could not connect" in low or "timeout" in low or "resolve" in low:
        return "is the database server running and reachable from this PC? check host and port"
    if "://" not in target:
        return (
            "make the folder writable, or set DPC_HISTORY / --history to a writable file (or 'off')"
        )
    return "check the history URL (DPC_HISTORY / --history)"


class HistoryStore:
    """An open history database (SQLAlchemy engine) at ``target``."""

    def __init__(self, target: str, *, connect_timeout_s: float = 5.0, create: bool = True):
        self.target = target
        self.where = shown(target)
        url = make_url(database_url(target))
        self.dialect = url.get_backend_name()
        try:
            if self.dialect == "sqlite":
                path = Path(url.database or "")
                if create:
                    path.parent.mkdir(parents=True, exist_ok=True)
                elif not path.is_file():
                    raise HistoryUnavailable(
                        f"no history database at {path}",
                        hint="run a job first, or set DPC_HISTORY / --history",
                    )
                self.engine = create_engine(
                    url, connect_args={"timeout": 30.0, "check_same_thread": False}
                )
                _sqlite_events(self.engine)
            elif self.dialect == "postgresql":
                self.engine = create_engine(
                    url,
                    connect_args={"connect_timeout": max(1, round(connect_timeout_s))},
                    pool_pre_ping=True,
                )
            else:
                raise HistoryUnavailable(
                    f"history {self.where}: unsupported database {self.dialect!r}",
                    hint="use a file path (SQLite) or a postgresql:// URL",
                )
            if create:
                with self.write() as conn:
                    self.found_version = migrate(conn, self.where)
            else:
                with self.read():
                    pass
        except (DpcError, NewerSchema):
            raise
        except (SQLAlchemyError, OSError) as exc:
            raise self.unavailable(exc) from None

    def unavailable(self, exc: BaseException) -> HistoryUnavailable:
        """``exc`` said as the history's problem, with what to do."""
        orig = getattr(exc, "orig", None) or exc
        msg = " ".join(str(getattr(orig, "strerror", None) or orig).split())
        return HistoryUnavailable(
            f"history database {self.where}: {msg}", hint=_hint(msg, self.target)
        )

    @contextmanager
    def write(self) -> Iterator[Connection]:
        """A write transaction (``with store.write() as conn``): committed at the end
        of the block, rolled back on an exception."""
        with self.engine.connect().execution_options(dpc_write=True) as conn, conn.begin():
            yield conn

    def read(self) -> Any:
        """A connection for queries (``with store.read() as conn``); the schema is checked."""
        conn = self.engine.connect()
        try:
            version = stored_version(conn)
            check_version(version, self.where)
            if version == 0:
                raise HistoryUnavailable(
                    f"history database {self.where} is empty (no dpc history in it)",
                    hint="run a job first, or set DPC_HISTORY / --history",
                )
        except BaseException:
            conn.close()
            raise
        return conn

    def close(self) -> None:
        self.engine.dispose()

    # -- writing ------------------------------------------------------------------------

    def _insert(self, table: Any) -> Any:
        return (pg_insert if self.dialect == "postgresql" else sqlite_insert)(table)

    def apply(self, op: Mapping[str, Any], conn: Connection | None = None) -> int:
        """Write one journal operation (``run``, ``hole`` or ``end``); writing it again
        changes nothing. Returns the rows it added or changed."""
        if conn is None:
            with self.write() as c:
                return self.apply(op, c)
        kind = op["op"]
        if kind == "run":
            row = _run_row(op["run"])
            stmt = self._insert(runs).values(**row).on_conflict_do_nothing(index_elements=["uuid"])
            return len(conn.execute(stmt.returning(runs.c.id)).all())
        if kind == "hole":
            row = _hole_row(op["run_uuid"], op["hole"])
            stmt = (
                self._insert(holes)
                .values(**row)
                .on_conflict_do_nothing(index_elements=["run_uuid", "seq"])
                .returning(holes.c.id)
            )
            return len(conn.execute(stmt).all())  # rowcount is not portable here
        if kind == "end":
            end = op["end"]
            values = {k: end.get(k) for k in _END_KEYS}
            values["finished_at"] = _when(end.get("finished_at"))
            stmt = update(runs).where(runs.c.uuid == op["run_uuid"]).values(**values)
            return conn.execute(stmt).rowcount
        raise ValueError(f"unknown history operation {kind!r}")

    def apply_all(self, ops: Iterable[Mapping[str, Any]]) -> dict[str, int]:
        """Write many operations in one transaction; counts of rows added by kind."""
        counts = {"run": 0, "hole": 0, "end": 0}
        with self.write() as conn:
            for op in ops:
                counts[op["op"]] += self.apply(op, conn)
        return counts

    # -- reading ------------------------------------------------------------------------

    def list_runs(
        self,
        recipe: str | None = None,
        status: str | None = None,
        since: datetime | None = None,
        until: datetime | None = None,
        limit: int | None = 50,
    ) -> list[dict[str, Any]]:
        """Runs, newest first, with their hole counts."""
        q = select(runs).order_by(runs.c.started_at.desc(), runs.c.id.desc())
        q = _filtered(q, recipe, status, since, until)
        if limit:
            q = q.limit(limit)
        with self.read() as conn:
            found = [_run_dict(r) for r in conn.execute(q).mappings()]
            if found:
                counts = _hole_counts(conn, [r["uuid"] for r in found])
                for r in found:
                    r["holes"], r["inserted"] = counts.get(r["uuid"], (0, 0))
        return found

    def get_run(self, ref: str) -> dict[str, Any]:
        """One run (by id, uuid or a uuid prefix of ≥ 4 characters) with its holes."""
        with self.read() as conn:
            if ref.isdigit():
                q = select(runs).where(runs.c.id == int(ref))
            else:
                q = select(runs).where(runs.c.uuid.startswith(ref, autoescape=True))
            found = list(conn.execute(q.limit(2)).mappings())
            if len(found) != 1 or (not ref.isdigit() and len(ref) < 4 and found):
                what = "no run" if not found else "more than one run"
                raise HistoryUnavailable(
                    f"history {self.where}: {what} matches {ref!r}",
                    hint="give a run id or uuid from `dpc history list`",
                )
            run = _run_dict(found[0])
            hq = select(holes).where(holes.c.run_uuid == run["uuid"]).order_by(holes.c.seq)
            run["results"] = [_hole_dict(h) for h in conn.execute(hq).mappings()]
        return run

    def hole_rows(
        self,
        recipe: str | None = None,
        hole: str | None = None,
        since: datetime | None = None,
        until: datetime | None = None,
    ) -> list[dict[str, Any]]:
        """Every recorded hole result with its run's recipe, time and tolerance,
        oldest first (the input of :mod:`dpc_history.spc` and the CSV export)."""
        cols = [
            holes.c.run_uuid,
            holes.c.round,
            holes.c.hole,
            holes.c.kind,
            holes.c.status,
            holes.c.reason,
            holes.c.time_to_tolerance_s,
            holes.c.cycles,
            *(holes.c[f"err_{a}"] for a in AXES),
            *(holes.c[f"true_{a}"] for a in AXES),
            holes.c.learned_start,
            runs.c.id.label("run_id"),
            runs.c.recipe,
            runs.c.started_at,
            runs.c.status.label("run_status"),
            runs.c.tol_mm,
            runs.c.tol_deg,
        ]
        q = select(*cols).join(runs, runs.c.uuid == holes.c.run_uuid)
        q = _filtered(q, recipe, None, since, until)
        if hole:
            q = q.where(holes.c.hole == hole)
        q = q.order_by(runs.c.started_at, holes.c.seq)
        with self.read() as conn:
            rows = conn.execute(q).all()
        keys = [c.key for c in cols]
        out = []
        for r in rows:
            d = dict(zip(keys, r, strict=True))
            d["started_at"] = _iso(d["started_at"])
            out.append(d)
        return out

    def hole_summary(
        self,
        recipe: str | None = None,
        hole: str | None = None,
        since: datetime | None = None,
        until: datetime | None = None,
        truth: bool = False,
    ) -> list[dict[str, Any]]:
        """Per (recipe, hole) over runs, aggregated in the database (one scan; no row
        leaves it): attempts, inserted, the strictest tolerances, first and last run,
        and per axis over the inserted results the count, mean and the sum of squared
        deviations from it (``ss``), of the measured (or ``truth``: true) final error.
        The input of :func:`dpc_history.spc.summary_stats`.

        ``ss`` comes from Σx² − (Σx)²/n: it loses digits only when |mean| exceeds σ by
        ~10⁶ or more, which pose errors of a few hundredths of a mm never do."""
        from sqlalchemy import case, func

        prefix = "true_" if truth else "err_"
        ok = holes.c.status == "inserted"
        cols = {a: case((ok, holes.c[prefix + a])) for a in AXES}
        q = select(
            runs.c.recipe.label("recipe"),
            holes.c.hole.label("hole"),
            func.count().label("count"),
            func.sum(case((ok, 1), else_=0)).label("inserted"),
            func.min(runs.c.tol_mm).label("tol_mm"),
            func.min(runs.c.tol_deg).label("tol_deg"),
            func.min(runs.c.started_at).label("first"),
            func.max(runs.c.started_at).label("last"),
            *(func.count(c).label(f"n_{a}") for a, c in cols.items()),
            *(func.sum(c).label(f"s_{a}") for a, c in cols.items()),
            *(func.sum(c * c).label(f"q_{a}") for a, c in cols.items()),
        ).select_from(holes.join(runs, runs.c.uuid == holes.c.run_uuid))
        q = _filtered(q, recipe, None, since, until).where(holes.c.kind == "hole")
        if hole:
            q = q.where(holes.c.hole == hole)
        q = q.group_by(runs.c.recipe, holes.c.hole).order_by(runs.c.recipe, func.min(holes.c.id))
        with self.read() as conn:
            groups = list(conn.execute(q).mappings())
        out = []
        for g in groups:
            axes = {}
            for a in AXES:
                n, total, squares = int(g[f"n_{a}"]), g[f"s_{a}"], g[f"q_{a}"]
                mean = total / n if n else None
                ss = max(0.0, squares - total * total / n) if n else None
                axes[a] = (n, mean, ss)
            out.append(
                {
                    "recipe": g["recipe"],
                    "hole": g["hole"],
                    "count": int(g["count"]),
                    "inserted": int(g["inserted"] or 0),
                    "tol_mm": g["tol_mm"],
                    "tol_deg": g["tol_deg"],
                    "first": _iso(g["first"]),
                    "last": _iso(g["last"]),
                    "axes": axes,
                }
            )
        return out


_END_KEYS = ("status", "error", "exit_code", "wall_time_s", "sim_time_s", "plots_dir")


def _sqlite_events(engine: Engine) -> None:
    """WAL (readers never wait for a writer) and ``BEGIN IMMEDIATE`` for writes, so two
    processes writing at once queue on the lock (busy timeout 30 s) instead of
    failing on a read-to-write upgrade."""

    @event.listens_for(engine, "connect")
    def _connect(dbapi_conn: Any, _record: Any) -> None:
        dbapi_conn.isolation_level = None  # SQLAlchemy's "begin" event emits BEGIN
        cur = dbapi_conn.cursor()
        try:
            cur.execute("PRAGMA journal_mode=WAL")
            # WAL + NORMAL: a commit survives a crash of dpc, not always a power cut;
            # the run folder's journal keeps a second copy of every record
            cur.execute("PRAGMA synchronous=NORMAL")
        except Exception:  # a read-only medium: stay in the default journal mode
            pass
        cur.execute("PRAGMA foreign_keys=ON")
        cur.close()

    @event.listens_for(engine, "begin")
    def _begin(conn: Connection) -> None:
        write = conn.get_execution_options().get("dpc_write", False)
        conn.exec_driver_sql("BEGIN IMMEDIATE" if write else "BEGIN")


def _filtered(q: Any, recipe: Any, status: Any, since: Any, until: Any) -> Any:
    if recipe:
        q = q.where(runs.c.recipe == recipe)
    if status:
        q = q.where(runs.c.status == status)
    if since:
        q = q.where(runs.c.started_at >= since)
    if until:
        q = q.where(runs.c.started_at < until)
    return q


def _hole_counts(conn: Connection, uuids: list[str]) -> dict[str, tuple[int, int]]:
    from sqlalchemy import case, func

    q = (
        select(
            holes.c.run_uuid,
            func.count(),
            func.sum(case((holes.c.status == "inserted", 1), else_=0)),
        )
        .where(holes.c.run_uuid.in_(uuids))
        .group_by(holes.c.run_uuid)
    )
    return {u: (int(n), int(ok or 0)) for u, n, ok in conn.execute(q)}


def _when(value: Any) -> datetime | None:
    if value is None or isinstance(value, datetime):
        return value
    t = datetime.fromisoformat(str(value))
    return t if t.tzinfo else t.replace(tzinfo=UTC)


def _iso(value: Any) -> str | None:
    if value is None:
        return None
    if isinstance(value, str):
        value = _when(value)
    if value.tzinfo is None:  # SQLite keeps no zone: stored as UTC
        value = value.replace(tzinfo=UTC)
    return value.astimezone(UTC).isoformat(timespec="milliseconds").replace("+00:00", "Z")


def _json(value: Any) -> str | None:
    return None if value is None else json.dumps(value, allow_nan=False, ensure_ascii=False)


def _run_row(run: Mapping[str, Any]) -> dict[str, Any]:
    return {
        "uuid": run["uuid"],
        "recipe": run["recipe"],
        "recipe_path": run.get("recipe_path"),
        "recipe_json": _json(run.get("recipe_resolved")),
        "devices_json": _json(run.get("devices")),
        "seed": run.get("seed"),
        "clock": run.get("clock"),
        "host": run.get("host"),
        "dpc_version": run.get("dpc_version"),
        "started_at": _when(run["started_at"]),
        "status": "running",
        "tol_mm": run.get("tol_mm"),
        "tol_deg": run.get("tol_deg"),
        "out_dir": run.get("out_dir"),
        "report_path": run.get("report_path"),
        "log_path": run.get("log_path"),
        "plots_dir": run.get("plots_dir"),
    }


def _hole_row(run_uuid: str, h: Mapping[str, Any]) -> dict[str, Any]:
    final = h.get("final_error_measured") or {}
    true = h.get("final_error_true") or {}
    over = [v for v in (h.get("overshoot_pct") or {}).values() if isinstance(v, int | float)]
    learned = h.get("learned") if isinstance(h.get("learned"), dict) else None
    detail = {
        k: h.get(k)
        for k in (
            "initial_error_measured",
            "initial_error_true",
            "overshoot_pct",
            "insertion",
            "learned",
            "warnings",
        )
    }
    insertion = h.get("insertion") or {}
    return {
        "run_uuid": run_uuid,
        "seq": int(h["seq"]),
        "round": int(h["round"]),
        "hole": str(h["id"]),
        "kind": "servo"
        if isinstance(insertion, dict) and insertion.get("kind") == "servo"
        else "hole",
        "status": h["status"],
        "reason": h.get("reason"),
        "time_to_tolerance_s": h.get("time_to_tolerance_s"),
        "cycles": h.get("cycles"),
        **{f"err_{a}": final.get(a) for a in AXES},
        **{f"true_{a}": true.get(a) for a in AXES},
        "overshoot_max_pct": max(over) if over else None,
        "learned_start": learned.get("start") if learned else None,
        "detail_json": _json(detail),
        "recorded_at": _when(h.get("recorded_at")) or datetime.now(UTC),
    }


def _run_dict(r: Mapping[str, Any]) -> dict[str, Any]:
    d = dict(r)
    for k in ("started_at", "finished_at"):
        d[k] = _iso(d[k])
    for k, name in (("recipe_json", "recipe_resolved"), ("devices_json", "devices")):
        raw = d.pop(k)
        d[name] = json.loads(raw) if raw else None
    return d


def _hole_dict(r: Mapping[str, Any]) -> dict[str, Any]:
    d = dict(r)
    d["recorded_at"] = _iso(d["recorded_at"])
    raw = d.pop("detail_json")
    d["detail"] = json.loads(raw) if raw else None
    d.pop("id", None)
    return d


def lazy_store(target: str) -> Any:
    """A function returning one read-only store of ``target``, opened on first use
    (and again after a failure), for the web server's threads."""
    import threading

    lock = threading.Lock()
    held: list[HistoryStore] = []

    def get() -> HistoryStore:
        with lock:
            if not held:
                held.append(HistoryStore(target, create=False))
            return held[0]

    return get
