"""dpc.report: CSV log, report.json, metrics, plots, summary, progress."""

from __future__ import annotations

import csv
import io
import json
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from dpc.errors import DpcError
from dpc.records import AXES, Correction, PoseError
from dpc.report import (
    LOG_COLUMNS,
    CycleRecord,
    HoleResult,
    Progress,
    ReportError,
    RunReport,
    format_summary,
    has_orientation,
    ise,
    load_report,
    overshoot_pct,
    plot_filename,
    plot_hole,
    settling_time,
    summarize_hole,
    summary_stats,
    time_to_tolerance,
)

TOL = (0.05, 0.05)
PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"


def make_rows(
    round=1,
    hole="H1",
    n=20,
    e0=(2.0, -1.0, 0.5, 0.3, -0.2, 0.1),
    orient=True,
    true=True,
    overshoot=0.0,
):
    """A decaying error sequence (with an optional overshoot past zero)."""
    rows = []
    e0 = np.array(e0, dtype=float)
    if not orient:
        e0[3:] = 0.0
    for k in range(n):
        s = k / (n - 1)
        shape = (1 - s) ** 2 - overshoot * math.sin(math.pi * s) * (s > 0.3)
        err = e0 * shape
        bias = np.array([0.001] * 3 + [0.001 if orient else 0.0] * 3)
        state = "converged" if k == n - 1 else ("measure" if k == 0 else "correct")
        rows.append(
            CycleRecord(
                round=round,
                hole=hole,
                cycle=k,
                t_s=0.05 * k,
                clock_s=10.0 + 0.05 * k,
                state=state,
                error_measured=PoseError.from_array(err + bias),
                error_true=PoseError.from_array(err) if true else None,
                correction=None if k in (0, n - 1) else Correction.from_array(0.3 * err),
                pending_mm=0.01 * (n - k),
                samples=10,
            )
        )
    return rows


def make_result(rows, status="inserted", reason=None, **kw):
    r = rows[0]
    return summarize_hole(
        rows, round=r.round, hole=r.hole, status=status, tolerance=TOL, reason=reason, **kw
    )


# --------------------------------------------------------------------- metrics


def test_overshoot_none_for_monotonic_decay():
    e = np.outer(np.linspace(1, 0, 11), [1, -2, 3, 0.5, -0.5, 1])
    assert overshoot_pct(e, TOL) == dict.fromkeys(AXES, 0.0)


def test_overshoot_fifty_percent_both_signs():
    x = [2.0, 1.0, 0.0, -1.0, -0.5, 0.0]  # positive start, dips to −50 %
    y = [-1.0, 0.0, 0.5, 0.2, 0.0, 0.0]  # negative start, rises to +50 %
    e = np.zeros((6, 6))
    e[:, 0], e[:, 1] = x, y
    out = overshoot_pct(e, TOL)
    assert out["x"] == pytest.approx(50.0)
    assert out["y"] == pytest.approx(50.0)
    assert out["z"] == 0.0


def test_overshoot_zero_when_initial_within_tolerance():
    e = np.zeros((4, 6))
    e[:, 0] = [0.04, -0.04, 0.03, 0.0]  # |e0| ≤ 0.05 mm: crossing is just noise
    e[:, 3] = [0.05, -0.05, 0.0, 0.0]  # exactly at the band edge counts as within
    out = overshoot_pct(e, TOL)
    assert out["x"] == 0.0 and out["w"] == 0.0


def test_overshoot_ignores_nan_and_uses_axis_tolerance():
    e = np.full((4, 6), np.nan)
    e[:, 3] = [np.nan, 0.2, -0.02, 0.0]  # first finite w is 0.2°, overshoot 10 %
    out = overshoot_pct(e, (0.05, 0.1))
    assert out["w"] == pytest.approx(10.0)
    assert out["x"] == 0.0


def test_ise_trapezoid_and_time_to_tolerance():
    t = np.linspace(0, 1, 101)
    e = np.zeros((101, 6))
    e[:, 0] = t  # ∫ t² dt over [0, 1] = 1/3
    e[:, 4] = 2.0  # ∫ 4 dt = 4
    out = ise(t, e)
    assert out["x"] == pytest.approx(1 / 3, rel=1e-3)
    assert out["p"] == pytest.approx(4.0)
    e2 = np.zeros((5, 6))
    e2[:, 0] = [1.0, 0.5, 0.04, 0.06, 0.01]
    assert time_to_tolerance([0, 1, 2, 3, 4], e2, TOL) == 2.0
    assert settling_time([0, 1, 2, 3, 4], e2, TOL)["x"] == 4.0
    assert settling_time([0, 1, 2, 3, 4], e2, fraction=0.02)["x"] == 4.0
    assert time_to_tolerance([0, 1], np.ones((2, 6)), TOL) is None


def test_summary_stats():
    s = summary_stats([1.0, None, 3.0, 2.0, float("nan")])
    assert s["median"] == 2.0 and s["max"] == 3.0 and s["mean"] == 2.0 and s["count"] == 3
    assert 2.0 < s["p95"] <= 3.0
    assert summary_stats([])["median"] is None


def test_summarize_hole():
    rows = make_rows()
    res = make_result(rows, insertion={"lateral_mm": 0.004})
    assert res.time_to_tolerance_s == pytest.approx(rows[-1].t_s)
    assert res.cycles == len(rows) - 2
    assert res.initial_error_true["x"] == pytest.approx(2.0)
    assert res.final_error_measured["x"] == pytest.approx(0.001)
    assert set(res.overshoot_pct) == set(AXES)
    with pytest.raises(ValueError, match="status"):
        HoleResult(1, "H", "done", None, None, 0, {}, {}, None)


# ---------------------------------------------------------------------- writer


def test_csv_written_row_by_row(tmp_path):
    rep = RunReport(tmp_path / "run", recipe="r", seed=1, tolerance=TOL)
    log = tmp_path / "run" / "log.csv"
    with open(log, newline="") as f:
        assert next(csv.reader(f)) == list(LOG_COLUMNS)
    rows = make_rows(true=False)
    for k, rec in enumerate(rows[:3]):
        rep.log_cycle(rec)
        with open(log, newline="") as f:  # read while the report is still open
            data = list(csv.DictReader(f))
        assert len(data) == k + 1
    assert data[0]["state"] == "measure"
    assert data[0]["true_x_mm"] == "" and data[0]["corr_x_mm"] == ""  # None → empty cell
    assert float(data[1]["err_x_mm"]) == pytest.approx(rows[1].error_measured.x)
    assert float(data[1]["corr_r_deg"]) == pytest.approx(rows[1].correction.r)
    assert data[2]["hole"] == "H1" and data[2]["samples"] == "10"
    rep.close()
    rep.close()  # idempotent


def test_report_json_valid_after_each_hole_without_finish(tmp_path):
    out = tmp_path / "run"
    rep = RunReport(out, recipe="fixed_cube_position", seed=None, tolerance=TOL)
    assert load_report(out)["status"] == "running"  # valid before any hole
    rows = make_rows()
    for rec in rows:
        rep.log_cycle(rec)
    rep.add_hole(make_result(rows))
    # crash simulation: no finish(), no close()
    data = json.loads((out / "report.json").read_text())
    assert data["schema_version"] == 1
    assert data["status"] == "running" and data["error"] is None and data["seed"] is None
    assert data["tolerance"] == {"position_mm": 0.05, "orientation_deg": 0.05}
    assert data["log"] == "log.csv" and data["plots"] == [] and data["warnings"] == []
    hole = data["rounds"][0]["holes"][0]
    assert data["rounds"][0]["round"] == 1
    for key in ("id", "status", "reason", "time_to_tolerance_s", "cycles"):
        assert key in hole
    for key in ("overshoot_pct", "final_error_measured", "final_error_true"):
        assert set(hole[key]) == set(AXES)
    assert not list(out.glob("*.tmp"))  # atomic write left no temp file


def test_nan_and_inf_become_null(tmp_path):
    out = tmp_path / "run"
    rep = RunReport(out, recipe="r", seed=3, tolerance=TOL, meta={"bad": float("inf")})
    res = HoleResult(
        round=1,
        id="H1",
        status="failed",
        reason="tracking lost",
        time_to_tolerance_s=float("nan"),
        cycles=0,
        overshoot_pct=dict.fromkeys(AXES, float("nan")),
        final_error_measured=dict.fromkeys(AXES, np.float64("nan")),
        final_error_true=None,
        insertion={"lateral_mm": np.nan, "v": np.array([1.0, np.inf])},
    )
    rep.add_hole(res)
    rep.finish("failed", wall_time_s=1.0, sim_time_s=float("nan"), error="boom")
    text = (out / "report.json").read_text()
    assert "NaN" not in text and "Infinity" not in text
    data = json.loads(text)
    hole = data["rounds"][0]["holes"][0]
    assert hole["time_to_tolerance_s"] is None and hole["overshoot_pct"]["x"] is None
    assert hole["insertion"] == {"lateral_mm": None, "v": [1.0, None]}
    assert data["sim_time_s"] is None and data["meta"] == {"bad": None}
    assert data["status"] == "failed" and data["error"] == "boom"


def test_finish_writes_plots_and_paths(tmp_path):
    out = tmp_path / "run"
    rep = RunReport(out, recipe="moving_cube_pose", seed=7, tolerance=TOL)
    for hole in ("H1", "H2"):
        rows = make_rows(hole=hole, overshoot=0.3)
        for rec in rows:
            rep.log_cycle(rec)
        rep.add_hole(make_result(rows))
    paths = rep.finish("completed", wall_time_s=0.5, sim_time_s=5.0)
    assert paths["report"] == out / "report.json" and paths["log"] == out / "log.csv"
    for name in ("round1_holeH1", "round1_holeH2", "round1"):
        png = paths[name]
        assert png.read_bytes()[:8] == PNG_SIGNATURE and png.stat().st_size > 0
    data = load_report(out)
    assert data["status"] == "completed" and data["sim_time_s"] == 5.0
    assert "plots/round1_holeH1.png" in data["plots"]
    assert data["rounds"][0]["holes"][0]["plot"] == "plots/round1_holeH1.png"
    assert data["summary"]["inserted"] == 2
    assert rep.finish("completed", 1.0, 1.0) == paths  # second call: same result


def test_context_manager_finishes_failed_on_exception(tmp_path):
    out = tmp_path / "run"
    with pytest.raises(RuntimeError, match="robot alarm"):
        with RunReport(out, recipe="r", seed=1, tolerance=TOL, plots=False) as rep:
            rows = make_rows()
            for rec in rows[:5]:
                rep.log_cycle(rec)
            raise RuntimeError("robot alarm SRVO-050")
    data = load_report(out)
    assert data["status"] == "failed"
    assert data["error"] == "RuntimeError: robot alarm SRVO-050"
    assert len((out / "log.csv").read_text().splitlines()) == 6
    with pytest.raises(RuntimeError, match="closed"):
        rep.log_cycle(rows[0])


def test_context_manager_interrupted(tmp_path):
    with pytest.raises(KeyboardInterrupt):
        with RunReport(tmp_path, recipe="r", seed=1, tolerance=TOL, plots=False):
            raise KeyboardInterrupt
    assert load_report(tmp_path)["status"] == "interrupted"


# ----------------------------------------------------------------------- plots


def test_plot_hole_pose_and_position_only(tmp_path):
    p1 = plot_hole(make_rows(overshoot=0.5), tmp_path / "a.png", "pose", TOL, 0.9)
    rows = make_rows(orient=False, true=False)
    assert has_orientation(make_rows()) and not has_orientation(rows)
    p2 = plot_hole(rows, tmp_path / "plots" / plot_filename(2, "H/3"), "position", TOL)
    for p in (p1, p2):
        assert p.read_bytes()[:8] == PNG_SIGNATURE and p.stat().st_size > 1000
    assert p2.name == "round2_holeH_3.png"
    from matplotlib.image import imread

    assert imread(p1).shape[:2] == (800, 1400) == imread(p2).shape[:2]
    with pytest.raises(ValueError):
        plot_hole([], tmp_path / "b.png", "empty", TOL)


def test_plot_panels_share_the_run_scale_and_zoom_on_the_band(tmp_path):
    """The overview panels of every hole use the run's scale (comparable); the zoom
    panel is ±4 tolerances; corrections, the insertion and samples are drawn."""
    from dpc.report.plots import ZOOM_TOLERANCES, plot_scale

    big, small = make_rows(e0=(5.0, 0, 0, 1.0, 0, 0)), make_rows(hole="H2")
    scale = plot_scale({"H1": big, "H2": small}, [2.0])
    assert scale.t_max_s == 2.0 and scale.position_mm == pytest.approx(5.001, abs=1e-3)
    captured = {}
    import matplotlib.figure

    real_savefig = matplotlib.figure.Figure.savefig

    def spy(fig, *a, **kw):
        captured["axes"] = fig.axes
        return real_savefig(fig, *a, **kw)

    matplotlib.figure.Figure.savefig = spy
    try:
        plot_hole(
            small, tmp_path / "h2.png", "H2", TOL, 0.5, insertion_window_s=(1.0, 1.5), scale=scale
        )
    finally:
        matplotlib.figure.Figure.savefig = real_savefig
    axes = [a for a in captured["axes"] if a.get_title()]
    overview, zoom = axes[0], axes[1]
    assert overview.get_ylim()[1] >= 5.0  # the big hole's scale, not its own 2 mm
    assert zoom.get_ylim() == pytest.approx((-ZOOM_TOLERANCES * TOL[0], ZOOM_TOLERANCES * TOL[0]))
    assert overview.get_xlim()[1] >= 2.0
    line = next(ln for ln in overview.get_lines() if ln.get_marker() == "o")
    assert len(line.get_xdata()) == len(small)  # a marker at every sample


# --------------------------------------------------------------------- summary


def sample_report(tmp_path) -> Path:
    out = tmp_path / "run"
    rep = RunReport(out, recipe="fixed_cube_position", seed=42, tolerance=TOL, plots=False)
    for rnd in (1, 2):
        rows = make_rows(round=rnd, hole="H1")
        rep.add_hole(make_result(rows))
    rows = make_rows(round=2, hole="H2", n=5)
    rep.add_hole(make_result(rows[:3], status="aborted", reason="accumulated 8.7 mm > 8.6 mm"))
    rep.warn("tracker lost sight 3 times")
    rep.finish("completed", wall_time_s=2.0, sim_time_s=20.0)
    return out


def test_format_summary(tmp_path):
    text = format_summary(load_report(sample_report(tmp_path)))
    lines = text.splitlines()
    assert "recipe fixed_cube_position" in lines[0] and "seed 42" in lines[0]
    assert "status completed" in lines[0]
    assert "speed 10.0× real time" in lines[1]
    assert "round 1" in lines and "round 2" in lines
    h1 = next(line for line in lines if line.startswith("H1"))
    assert "inserted" in h1 and "0.95" in h1 and "0.001" in h1
    aborted = next(line for line in lines if line.startswith("H2"))
    assert "aborted" in aborted and aborted.endswith("accumulated 8.7 mm > 8.6 mm")
    header = next(line for line in lines if line.startswith("hole"))
    assert header.index("cycles") < header.index("reason")
    assert "holes inserted 2/3" in text and "median time to tolerance 0.95 s" in text
    assert "tracker lost sight 3 times" in text
    # the columns line up: every table row is as wide as its header up to "reason"
    col = header.index("reason")
    assert all(line[col - 2 : col] == "  " for line in lines if line.startswith("H"))


def test_load_report_missing(tmp_path):
    with pytest.raises(ReportError, match="no such directory") as e:
        load_report(tmp_path / "nope")
    assert isinstance(e.value, DpcError)
    with pytest.raises(ReportError, match=r"report\.json: no such file"):
        load_report(tmp_path)


@pytest.mark.parametrize(
    ("content", "reason"),
    [
        ('{"schema_version": 1, "rec', "not valid JSON (line 1, column"),
        ("[1, 2]", "expected a JSON object, got list"),
        ('{"recipe": "r"}', "no schema_version"),
        (
            '{"schema_version": 9, "recipe": "r", "status": "x", "rounds": []}',
            "unsupported schema_version 9",
        ),
        (
            '{"schema_version": 1, "recipe": "r", "status": "x", "rounds": [{"holes": 3}]}',
            "rounds[0]",
        ),
        ("\udcff", "cannot read"),
    ],
)
def test_load_report_malformed(tmp_path, content, reason):
    path = tmp_path / "report.json"
    if content == "\udcff":
        path.write_bytes(b"\xff\xfe\x00garbage")
    else:
        path.write_text(content)
    with pytest.raises(ReportError) as e:
        load_report(tmp_path)
    assert str(path) in e.value.message and reason in e.value.message


# -------------------------------------------------------------------- progress


def test_progress_not_a_tty_prints_only_hole_lines():
    stream = io.StringIO()
    prog = Progress(stream=stream)
    assert prog.enabled is False
    rows = make_rows(hole="H2")
    for rec in rows:
        prog.cycle(rec)
    res = make_result(rows)
    prog.hole_done(res)
    prog.close()
    line = stream.getvalue()
    assert line == (
        f"round 1 hole H2: inserted in 0.95 s ({res.cycles} cycles), true error 0.000 mm / 0.000°\n"
    )
    for rec in rows[:4]:
        prog.cycle(rec)
    prog.hole_done(make_result(rows[:4], status="aborted", reason="envelope"))
    assert stream.getvalue().splitlines()[1].startswith("round 1 hole H2: aborted after 0.15 s")
    assert stream.getvalue().endswith(": envelope\n")


def test_progress_tty_live_line_throttled():
    now = [0.0]
    stream = io.StringIO()
    prog = Progress(stream=stream, enabled=True, clock=lambda: now[0])
    rows = make_rows()
    for rec in rows:  # all at the same wall time: one redraw only
        prog.cycle(rec)
    assert stream.getvalue().count("\r\x1b[K") == 1
    now[0] = 0.2
    prog.cycle(rows[-1])
    assert stream.getvalue().count("\r\x1b[K") == 2
    prog.hole_done(make_result(rows))
    assert stream.getvalue().endswith("\n") and "hole H1: inserted" in stream.getvalue()


def test_import_is_light():
    code = "import sys, dpc.report; print('matplotlib' in sys.modules)"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "False"
