"""The history's tables (SQLAlchemy Core) and its versioned migrations.

The schema version lives in table ``dpc_schema`` (one row). :func:`migrate` brings a
database up to :data:`SCHEMA_VERSION` under a lock (SQLite: ``BEGIN IMMEDIATE``;
PostgreSQL: a transaction-level advisory lock), so two processes opening a new
database at once create it once; a database of a newer version is refused
(:class:`NewerSchema`) and left untouched.
"""

from __future__ import annotations

from collections.abc import Callable

from sqlalchemy import (
    Column,
    DateTime,
    Float,
    ForeignKey,
    Index,
    Integer,
    MetaData,
    String,
    Table,
    Text,
    UniqueConstraint,
    func,
    inspect,
    select,
    text,
)
from sqlalchemy.engine import Connection

from dpc.errors import DpcError
from dpc.records import AXES

SCHEMA_VERSION = 1
"""The version this dpc writes; a database of a higher one is not written."""

_PG_LOCK_KEY = 1_904_019  # pg_advisory_xact_lock key of dpc's migrations

metadata = MetaData()

schema_info = Table("dpc_schema", metadata, Column("version", Integer, nullable=False))

runs = Table(
    "dpc_runs",
    metadata,
    Column("id", Integer, primary_key=True, autoincrement=True),
    Column("uuid", String(36), nullable=False, unique=True),
    Column("recipe", String(200), nullable=False, index=True),
    Column("recipe_path", Text),
    Column("recipe_json", Text, doc="the resolved recipe (after --set), JSON"),
    Column("devices_json", Text, doc="tracker, robot, controller: plugin and validated config"),
    Column("seed", Integer),
    Column("clock", String(16)),
    Column("host", String(255)),
    Column("dpc_version", String(40)),
    Column("started_at", DateTime(timezone=True), nullable=False, index=True),
    Column("finished_at", DateTime(timezone=True)),
    Column("status", String(32), nullable=False, index=True),
    Column("error", Text),
    Column("exit_code", Integer),
    Column("tol_mm", Float),
    Column("tol_deg", Float),
    Column("out_dir", Text),
    Column("report_path", Text),
    Column("log_path", Text),
    Column("plots_dir", Text),
    Column("wall_time_s", Float),
    Column("sim_time_s", Float),
)

holes = Table(
    "dpc_holes",
    metadata,
    Column("id", Integer, primary_key=True, autoincrement=True),
    Column("run_uuid", String(36), ForeignKey("dpc_runs.uuid"), nullable=False),
    Column("seq", Integer, nullable=False, doc="order of the result in its run, from 0"),
    Column("round", Integer, nullable=False),
    Column("hole", String(100), nullable=False),
    Column("kind", String(16), nullable=False, doc="'hole' or 'servo' (a path)"),
    Column("status", String(16), nullable=False),
    Column("reason", Text),
    Column("time_to_tolerance_s", Float),
    Column("cycles", Integer),
    *(Column(f"err_{a}", Float) for a in AXES),
    *(Column(f"true_{a}", Float) for a in AXES),
    Column("overshoot_max_pct", Float),
    Column("learned_start", String(16)),
    Column("detail_json", Text, doc="initial errors, overshoot, insertion, learned, warnings"),
    Column("recorded_at", DateTime(timezone=True), nullable=False),
    UniqueConstraint("run_uuid", "seq", name="uq_dpc_holes_run_seq"),
    Index("ix_dpc_holes_hole", "hole"),
    Index("ix_dpc_holes_run", "run_uuid"),
)


class NewerSchema(DpcError):
    """The database was written by a newer dpc (schema version above ours)."""

    exit_code = 2


def _v1(conn: Connection) -> None:
    runs.create(conn)
    holes.create(conn)


MIGRATIONS: dict[int, Callable[[Connection], None]] = {1: _v1}
"""Migration to version N (from N−1); add one per schema change, never edit one."""


def stored_version(conn: Connection) -> int:
    """The schema version of the database (0: empty)."""
    if not inspect(conn).has_table(schema_info.name):
        return 0
    return int(conn.execute(select(func.max(schema_info.c.version))).scalar() or 0)


def check_version(version: int, where: str) -> None:
    if version > SCHEMA_VERSION:
        raise NewerSchema(
            f"history database {where} has schema version {version}, newer than this "
            f"dpc's {SCHEMA_VERSION}: not written",
            hint="upgrade dpc on this PC (a newer dpc migrated the database), or set "
            "DPC_HISTORY / --history to another database",
        )


def migrate(conn: Connection, where: str) -> int:
    """Bring the database (in ``conn``'s open write transaction) to
    :data:`SCHEMA_VERSION`; returns the version it had."""
    if conn.dialect.name == "postgresql":
        conn.execute(text("SELECT pg_advisory_xact_lock(:k)"), {"k": _PG_LOCK_KEY})
    version = stored_version(conn)
    check_version(version, where)
    if version == 0:
        schema_info.create(conn)
        conn.execute(schema_info.insert().values(version=0))
    for target in range(version + 1, SCHEMA_VERSION + 1):
        MIGRATIONS[target](conn)
        conn.execute(schema_info.update().values(version=target))
    return version
