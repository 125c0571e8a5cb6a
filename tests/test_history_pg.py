"""The run history on a REAL PostgreSQL server (Debian's ``postgresql``, a throw-away
cluster started for this module, :mod:`pg_server`): a sim recipe's run recorded and
read back, two processes writing at once, and a wrong password (the run goes on)."""

from __future__ import annotations

from pathlib import Path

import pg_server
import pytest
from conftest import ONE_HOLE, recipe, run_job
from history_writer import run_two_writers

from dpc.cli import main

pytestmark = [pytest.mark.postgres, pytest.mark.slow]


@pytest.fixture(scope="module")
def pg():
    reason = pg_server.why_not()
    if reason:
        pytest.skip(reason)
    server = pg_server.start()
    yield server
    server.stop()


def _count(url: str, sql: str) -> tuple:
    import sqlalchemy as sa

    engine = sa.create_engine(url.replace("postgresql://", "postgresql+psycopg://"))
    with engine.connect() as conn:
        row = tuple(conn.execute(sa.text(sql)).one())
    engine.dispose()
    return row


def test_run_recorded_in_postgresql(pg, tmp_path: Path, monkeypatch, capsys) -> None:
    monkeypatch.setenv("DPC_HISTORY", pg.url())
    run = run_job(tmp_path / "r", recipe("moving_cube_pose"), ONE_HOLE)
    assert run.outcome.exit_code == 0 and not run.report["warnings"], run.report["warnings"]
    uuid = run.report["meta"]["history"]["run"]
    assert _count(pg.url(), f"select status, recipe from dpc_runs where uuid = '{uuid}'") == (
        "completed",
        "moving_cube_pose",
    )
    capsys.readouterr()
    assert main(["history", "show", uuid, "--json"]) == 0
    assert '"hole": "H1"' in capsys.readouterr().out
    # import of the same run folder adds nothing
    assert main(["history", "import", str(tmp_path / "r")]) == 0
    assert "0 new run(s) and 0 new hole" in capsys.readouterr().out


def test_two_processes_write_to_postgresql(pg, tmp_path: Path) -> None:
    before = _count(pg.url(), "select count(*) from dpc_holes where run_uuid in "
                    "(select uuid from dpc_runs where recipe = 'two_writers')")[0]  # fmt: skip
    n = 10
    run_two_writers(pg.url(), tmp_path, n)
    runs = _count(
        pg.url(), "select count(*), count(distinct uuid) from dpc_runs where recipe = 'two_writers'"
    )
    assert runs == (2 * n, 2 * n)
    holes = _count(pg.url(), "select count(*) from dpc_holes where run_uuid in "
                   "(select uuid from dpc_runs where recipe = 'two_writers')")[0]  # fmt: skip
    assert holes - before == 2 * n * 4


def test_wrong_password_run_goes_on(pg, tmp_path: Path, monkeypatch, capsys) -> None:
    url = pg.url(password="not-the-password")
    monkeypatch.setenv("DPC_HISTORY", url)
    run = run_job(tmp_path / "r", recipe("moving_cube_pose"), ONE_HOLE)
    assert run.outcome.exit_code == 0
    err = capsys.readouterr().err
    said = [line for line in err.splitlines() if line.startswith("dpc: warning: history")]
    assert len(said) == 1 and "password" in said[0], err
    assert "not-the-password" not in err
    assert "check the user name and password" in err
    # nothing lost: the journal imports once the URL is right
    assert main(["history", "import", str(tmp_path / "r"), "--history", pg.url()]) == 0
    assert "1 new run(s) and 1 new hole" in capsys.readouterr().out
