"""The run history (plugin ``dpc_history``): real sim recipe runs recorded in SQLite,
``dpc history`` verbs, CSV, Cp/Cpk against a hand computation, two writing processes,
and the bad inputs (newer schema, unwritable path, server down); the live view's
server (escaping, loopback, no commands, dropping for slow browsers)."""

from __future__ import annotations

import csv
import io
import json
import socket
import sqlite3
import threading
import time
import urllib.error
import urllib.request
from pathlib import Path

import numpy as np
import pytest
from conftest import ONE_HOLE, recipe, run_job
from history_writer import run_two_writers
from pg_server import free_port

from dpc.cli import main

AXES = ("x", "y", "z", "w", "p", "r")


def cli_json(capsys, *argv: str):
    capsys.readouterr()
    assert main(list(argv)) == 0
    return json.loads(capsys.readouterr().out)


# --- statistics ------------------------------------------------------------------------------


def test_cp_cpk_against_a_hand_computation(tmp_path: Path) -> None:
    from dpc_history.spc import capability, hole_stats

    x = np.array([0.01, 0.02, 0.03, 0.00, -0.01])
    # by hand: mean 0.01; squared deviations 0, 1e-4, 4e-4, 1e-4, 4e-4 → s² = 1e-3/4
    sigma = (1e-3 / 4) ** 0.5  # 0.0158114
    c = capability(x, 0.05)
    assert c["n"] == 5
    assert c["mean"] == pytest.approx(0.01)
    assert c["sigma"] == pytest.approx(sigma)
    assert c["cp"] == pytest.approx(0.1 / (6 * 0.0158114), rel=1e-5)  # 1.05409
    assert c["cpk"] == pytest.approx((0.05 - 0.01) / (3 * 0.0158114), rel=1e-5)  # 0.84327
    assert capability(np.array([0.01]), 0.05)["cp"] is None  # one value: no spread
    rows = [
        {"recipe": "r", "hole": "H1", "kind": "hole", "status": "inserted", "tol_mm": 0.05,
         "tol_deg": 0.1, "started_at": str(i), **{f"err_{a}": float(v) for a in AXES}}
        for i, v in enumerate(x)
    ] + [{"recipe": "r", "hole": "H1", "kind": "hole", "status": "failed", "tol_mm": 0.05,
          "tol_deg": 0.1, "started_at": "9", **{f"err_{a}": 5.0 for a in AXES}}]  # fmt: skip
    (s,) = hole_stats(rows)
    assert s["count"] == 6 and s["inserted"] == 5
    assert s["failure_rate"] == pytest.approx(1 / 6)
    assert s["axes"]["x"]["cpk"] == pytest.approx(0.843274, rel=1e-5)  # the failed one left out
    assert s["axes"]["w"]["cp"] == pytest.approx(0.2 / (6 * sigma))  # orientation: ±0.1°
    # the database's one-scan aggregation gives the same figures
    from dpc_history.spc import summary_stats
    from dpc_history.store import HistoryStore

    store = HistoryStore(str(tmp_path / "spc.sqlite"))
    ops = [{"op": "run", "run": {"uuid": f"u{i}", "recipe": "r", "started_at": f"2026-01-0{i + 1}",
            "tol_mm": 0.05, "tol_deg": 0.1}} for i in range(6)]  # fmt: skip
    for i, row in enumerate(rows):
        errors = {a: row[f"err_{a}"] for a in AXES}
        ops.append({"op": "hole", "run_uuid": f"u{i}", "hole": {"seq": 0, "round": 1, "id": "H1",
                    "status": row["status"], "final_error_measured": errors}})  # fmt: skip
    store.apply_all(ops)
    (db,) = summary_stats(store.hole_summary())
    for a in AXES:
        for k in ("n", "mean", "sigma", "cp", "cpk"):
            assert db["axes"][a][k] == pytest.approx(s["axes"][a][k], rel=1e-9), (a, k)
    assert (db["count"], db["inserted"], db["failure_rate"]) == (6, 5, pytest.approx(1 / 6))


# --- real runs recorded --------------------------------------------------------------------------


@pytest.mark.slow
def test_sim_runs_recorded_and_queried(tmp_path: Path, monkeypatch, capsys) -> None:
    db = tmp_path / "h.sqlite"
    monkeypatch.setenv("DPC_HISTORY", str(db))
    full = run_job(tmp_path / "a", recipe("moving_cube_pose"))
    one = run_job(tmp_path / "b", recipe("moving_cube_pose"), ONE_HOLE, seed=3)
    assert full.outcome.exit_code == 0 and one.outcome.exit_code == 0
    assert not full.report["warnings"], full.report["warnings"]
    runs = cli_json(capsys, "history", "list", "--json")
    assert [r["out_dir"] for r in runs] == [str(tmp_path / "b"), str(tmp_path / "a")]
    assert [(r["holes"], r["inserted"], r["status"]) for r in runs] == [
        (1, 1, "completed"),
        (4, 4, "completed"),
    ]
    assert runs[0]["seed"] == 3
    shown = cli_json(capsys, "history", "show", runs[1]["uuid"][:8], "--json")
    assert shown["recipe_resolved"]["name"] == "moving_cube_pose"
    assert shown["devices"]["controller"] == full.report["meta"]["controller"]
    assert shown["log_path"] == str(tmp_path / "a" / "log.csv")
    for h, rep in zip(shown["results"], full.holes, strict=True):
        assert (h["hole"], h["status"], h["round"]) == (rep["id"], rep["status"], rep["round"])
        for a in AXES:
            assert h[f"err_{a}"] == pytest.approx(rep["final_error_measured"][a], abs=1e-9)
            assert h[f"true_{a}"] == pytest.approx(rep["final_error_true"][a], abs=1e-9)
        assert h["time_to_tolerance_s"] == pytest.approx(rep["time_to_tolerance_s"])
    stats = {s["hole"]: s for s in cli_json(capsys, "history", "holes", "--json")}
    assert stats["H1"]["count"] == 2 and stats["H2"]["count"] == 1
    h1 = [full.hole("H1")["final_error_measured"]["x"], one.hole("H1")["final_error_measured"]["x"]]
    assert stats["H1"]["axes"]["x"]["mean"] == pytest.approx(np.mean(h1), abs=1e-9)
    assert stats["H1"]["axes"]["x"]["sigma"] == pytest.approx(np.std(h1, ddof=1), abs=1e-9)
    filtered = cli_json(capsys, "history", "list", "--json", "--recipe", "nope")
    assert filtered == []
    # CSV export: one row per hole result
    capsys.readouterr()
    assert main(["history", "export"]) == 0
    rows = list(csv.DictReader(io.StringIO(capsys.readouterr().out)))
    assert len(rows) == 5 and {r["hole"] for r in rows} == {"H1", "H2", "H3", "H4"}
    assert float(rows[0]["err_x"]) == pytest.approx(full.hole("H1")["final_error_measured"]["x"])
    # the run folder's journal imports again without duplicating anything
    assert (tmp_path / "a" / "history.jsonl").is_file()
    counts = cli_json(capsys, "history", "import", str(tmp_path / "a"), "--json")
    assert (counts["runs"], counts["holes"]) == (0, 0)
    assert len(cli_json(capsys, "history", "list", "--json")) == 2
    png = tmp_path / "h1.png"
    assert main(["history", "plot", "H1", "--recipe", "moving_cube_pose", "--out", str(png)]) == 0
    assert png.read_bytes()[:4] == b"\x89PNG"


def test_history_verbs_bad_input(tmp_path: Path, capsys) -> None:
    missing = tmp_path / "none.sqlite"
    assert main(["history", "list", "--history", str(missing)]) == 2
    err = capsys.readouterr().err
    assert "no history database" in err and "hint:" in err and "Traceback" not in err
    assert main(["history", "list", "--history", "off"]) == 2
    assert main(["history", "import", str(tmp_path), "--history", str(missing)]) == 2
    assert "no history.jsonl" in capsys.readouterr().err


def test_two_processes_write_at_once_nothing_lost_or_duplicated(tmp_path: Path) -> None:
    db = tmp_path / "shared.sqlite"
    n = 15
    run_two_writers(str(db), tmp_path, n)
    con = sqlite3.connect(db)
    assert con.execute("select count(*), count(distinct uuid) from dpc_runs").fetchone() == (
        2 * n,
        2 * n,
    )
    assert con.execute("select count(*) from dpc_holes").fetchone() == (2 * n * 4,)
    assert con.execute("select count(*) from dpc_runs where status != 'completed'").fetchone() == (
        0,
    )
    con.close()


# --- bad input: the run goes on, says so once, loses nothing ------------------------------------


def _warnings(err: str) -> list[str]:
    return [line for line in err.splitlines() if line.startswith("dpc: warning: history")]


def _journal_ops(run_dir: Path) -> list[str]:
    lines = (run_dir / "history.jsonl").read_text().splitlines()
    return [json.loads(line)["op"] for line in lines]


@pytest.mark.slow
def test_newer_schema_database_run_goes_on(tmp_path: Path, monkeypatch, capsys) -> None:
    from dpc_history.store import HistoryStore

    db = tmp_path / "new.sqlite"
    HistoryStore(str(db)).close()
    con = sqlite3.connect(db)
    con.execute("update dpc_schema set version = 99")
    con.commit()
    con.close()
    monkeypatch.setenv("DPC_HISTORY", str(db))
    run = run_job(tmp_path / "r", recipe("moving_cube_pose"), ONE_HOLE)
    assert run.outcome.exit_code == 0 and run.outcome.status == "completed"
    said = _warnings(capsys.readouterr().err)
    assert len(said) == 1 and "schema version 99" in said[0] and "history.jsonl" in said[0]
    assert any("schema version 99" in w for w in run.report["warnings"])
    assert _journal_ops(tmp_path / "r") == ["run", "hole", "end"]
    con = sqlite3.connect(db)  # untouched
    assert con.execute("select version from dpc_schema").fetchone() == (99,)
    assert con.execute("select count(*) from dpc_runs").fetchone() == (0,)
    con.close()


@pytest.mark.slow
def test_unwritable_history_path_run_goes_on_then_import(
    tmp_path: Path, monkeypatch, capsys
) -> None:
    blocker = tmp_path / "a-file"
    blocker.write_text("not a folder")
    monkeypatch.setenv("DPC_HISTORY", str(blocker / "sub" / "h.sqlite"))  # even root cannot
    run = run_job(tmp_path / "r", recipe("moving_cube_pose"), ONE_HOLE)
    assert run.outcome.exit_code == 0
    said = _warnings(capsys.readouterr().err)
    assert len(said) == 1 and str(blocker) in said[0]
    assert _journal_ops(tmp_path / "r") == ["run", "hole", "end"]
    good = tmp_path / "good.sqlite"
    counts = cli_json(
        capsys, "history", "import", str(tmp_path / "r"), "--history", str(good), "--json"
    )
    assert (counts["runs"], counts["holes"]) == (1, 1)
    (listed,) = cli_json(capsys, "history", "list", "--history", str(good), "--json")
    assert listed["status"] == "completed" and listed["inserted"] == 1


@pytest.mark.slow
def test_database_server_down_run_goes_on(tmp_path: Path, capsys) -> None:
    url = f"postgresql://dpc:secret@127.0.0.1:{free_port()}/dpc"
    out = tmp_path / "r"
    code = main(["run", str(recipe("moving_cube_pose")), *[a for s in ONE_HOLE for a in ("--set", s)],
                 "--no-plots", "--quiet", "--out", str(out), "--history", url])  # fmt: skip
    assert code == 0
    err = capsys.readouterr().err
    said = _warnings(err)
    assert len(said) == 1, err
    assert "secret" not in err  # the password is never printed
    assert "refused" in said[0].lower() or "connect" in said[0].lower()
    assert "dpc history import" in err
    assert _journal_ops(out) == ["run", "hole", "end"]


def test_history_off(tmp_path: Path, monkeypatch) -> None:
    monkeypatch.setenv("DPC_HISTORY", "off")
    run = run_job(tmp_path / "r", recipe("moving_cube_pose"), ONE_HOLE)
    assert run.outcome.exit_code == 0
    assert not (tmp_path / "r" / "history.jsonl").exists()


# --- the live view's server ------------------------------------------------------------------------


def test_parse_listen() -> None:
    from dpc_history.web import ListenError, parse_listen

    assert parse_listen("8080") == ("127.0.0.1", 8080)
    assert parse_listen("0.0.0.0:9000") == ("0.0.0.0", 9000)
    assert parse_listen("[::1]:0") == ("::1", 0)
    for bad in ("http", "70000", "host:", "-1"):
        with pytest.raises(ListenError, match="port"):
            parse_listen(bad)


def test_run_with_a_bad_live_port_is_invalid_input(capsys) -> None:
    with pytest.raises(SystemExit) as exc:
        main(["run", str(recipe("moving_cube_pose")), "--live", "eighty"])
    assert exc.value.code == 2
    assert "--live" in capsys.readouterr().err


class FakeCycle:
    def __init__(self, i: int, hole: str = "<b>H1</b>") -> None:
        self.round, self.hole, self.cycle, self.t_s, self.clock_s = 1, hole, i, 0.1 * i, 0.1 * i
        self.state = "correct"
        self.error_measured = (0.1, 0.0, 0.0, 0.0, 0.0, float("nan"))
        self.error_true = None
        self.correction = (0.01,) * 6
        self.samples = 4


def _get(url: str, host: str | None = None, method: str = "GET"):
    req = urllib.request.Request(url, method=method)
    if host:
        req.add_header("Host", host)
    try:
        with urllib.request.urlopen(req, timeout=5) as r:
            return r.status, dict(r.headers), r.read()
    except urllib.error.HTTPError as e:
        return e.code, dict(e.headers), e.read()


def test_live_server_reads_only_and_streams(tmp_path: Path) -> None:
    from dpc_history.live import LiveHub
    from dpc_history.web import Server

    hub = LiveHub()
    hub.job_started({"recipe": "r", "tol_mm": 0.05, "tol_deg": 0.05}, [(1, "<b>H1</b>")])
    server = Server("127.0.0.1", 0, hub, None).start()
    try:
        assert server.url.startswith("http://127.0.0.1:")
        status, headers, body = _get(server.url)
        assert status == 200 and b"/app.js" in body and b"<script>" not in body
        assert "script-src 'self'" in headers["Content-Security-Policy"]
        js = _get(server.url + "app.js")[2].decode()
        assert "innerHTML" not in js and "http://" not in js and "https://" not in js  # no CDN
        for method in ("POST", "PUT", "DELETE"):
            assert _get(server.url + "events", method=method)[0] == 405
        assert _get(server.url, host="evil.example:80")[0] == 403  # DNS rebinding
        assert _get(server.url + "api/runs")[0] == 404  # no history given
        # SSE: the snapshot, then the cycles as they come
        sock = socket.create_connection(("127.0.0.1", server.port), timeout=5)
        sock.sendall(b"GET /events HTTP/1.1\r\nHost: 127.0.0.1\r\n\r\n")
        got = b""
        while b"event: snapshot" not in got or not got.endswith(b"\n\n"):
            got += sock.recv(65536)
        for i in range(3):
            hub.cycle(FakeCycle(i))
        while got.count(b"event: cycle") < 3:
            got += sock.recv(65536)
        sock.close()
        text = got.decode()
        assert "NaN" not in text  # JSON with null, never a bare NaN
        data = [json.loads(line[6:]) for line in text.splitlines() if line.startswith("data: ")]
        assert data[0]["holes"][0]["id"] == "<b>H1</b>"  # sent as data; the page writes text
        assert data[-1]["err"][5] is None and data[-1]["corr"] == [0.01] * 6
    finally:
        server.stop()


def test_a_slow_browser_loses_cycles_not_the_loop() -> None:
    from dpc_history.live import LiveHub

    hub = LiveHub(queue_size=8)
    sub = hub.subscribe()  # never reads
    t0 = time.perf_counter()
    for i in range(5000):
        hub.cycle(FakeCycle(i))
    per_cycle = (time.perf_counter() - t0) / 5000
    assert len(sub.events) == 8 and sub.dropped == 5000 - 8
    events, resync = sub.take(0)
    assert resync and len(events) == 8  # the reader is sent a fresh snapshot instead
    assert per_cycle < 0.01  # generous: ~20 µs here; the figure is in benchmarks/


def test_live_port_in_use_stops_the_job_before_it_starts(tmp_path: Path, capsys) -> None:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        s.listen()
        port = s.getsockname()[1]
        code = main(["run", str(recipe("moving_cube_pose")), "--no-plots", "--quiet",
                     "--out", str(tmp_path / "r"), "--live", str(port)])  # fmt: skip
    assert code == 2
    err = capsys.readouterr().err
    assert "cannot serve the live view" in err and "Traceback" not in err
    threading.enumerate()  # no server thread left behind is checked by the next test's ports
