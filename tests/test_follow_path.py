"""follow_path in the simulated cell: the recipe end to end (report, plot, samples,
summary), the sim robot's modal DPM along a path, refusals before anything moves
(exit 2) and safe stops while moving (exit 5, the log kept)."""

from __future__ import annotations

import csv
import json
from pathlib import Path

import numpy as np
import pytest
from conftest import assert_no_traceback, recipe, run_job

from dpc.clock import SimClock
from dpc.devices import DeviceContext
from dpc.errors import DeviceError
from dpc.pathfollow.geometry import Line, PathGeometry, PosePath, ToolOrientation
from dpc.pathfollow.loop import PathLoop, PathSettings
from dpc.recipe.loader import load_part
from dpc.records import Correction
from dpc.report.summary import format_summary
from dpc.response import ROBOT_PRESETS, TRACKER_PRESETS
from dpc.spatial import invert, make_transform

FAST = (
    "steps[2].follow_path.speed_mm_s=50",
    "steps[3].follow_path.speed_mm_s=50",
    "steps[3].follow_path.segments[0].arc.sweep_deg=120",
)


@pytest.fixture(scope="module")
def path_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("follow_path")
    return run_job(out, recipe("follow_path"), FAST, plots=True)


def test_the_recipe_follows_both_paths_within_a_tenth(path_run):
    run = path_run
    assert (run.outcome.status, run.outcome.exit_code) == ("completed", 0), run.outcome.error
    rep = run.report
    (rnd,) = rep["rounds"]
    assert rnd["holes"] == []
    by_id = {p["id"]: p for p in rnd["paths"]}
    assert set(by_id) == {"top_edge", "circle_H1"}
    edge, circle = by_id["top_edge"], by_id["circle_H1"]
    assert edge["length_mm"] == pytest.approx(100.0)
    assert circle["length_mm"] == pytest.approx(40.0 * np.radians(120.0), rel=1e-6)
    for p in (edge, circle):
        assert p["status"] == "followed", p
        assert p["speed_mm_s"] == 50
        assert p["lead_in"] == {"from_mm": 0.0, "to_mm": 10.0}
        # corrected: within a tenth; the robot alone: 1–3 mm off (kinematic and frame errors)
        assert p["deviation_true_mm"]["rms"] < 0.1
        assert p["deviation_true_mm"]["max"] < 0.25
        assert 1.0 < p["uncorrected_true_mm"]["rms"] < 4.0
        assert p["orientation_true_deg"]["rms"] < 0.05
        assert p["deviation_measured_mm"]["rms"] < 0.1
        assert p["samples"] > 20
    assert rep["summary"]["paths"] == rep["summary"]["paths_followed"] == 2


def test_the_report_has_a_plot_and_the_samples_of_each_path(path_run):
    run = path_run
    for p in run.report["rounds"][0]["paths"]:
        assert (run.out / p["plot"]).is_file()
        assert p["plot"] in run.report["plots"]
        with open(run.out / p["data"], newline="", encoding="utf-8") as f:
            rows = list(csv.DictReader(f))
        assert len(rows) >= p["samples"]
        s = [float(r["s_mm"]) for r in rows]
        assert s == sorted(s) and s[-1] == pytest.approx(p["length_mm"])
        assert all(r["true_mm"] and r["uncorrected_mm"] for r in rows)
    # every frame is a row of log.csv too, under the path's id
    assert {r["hole"] for r in run.log} >= {"top_edge", "circle_H1"}
    text = format_summary(run.report)
    assert "top_edge" in text and "circle_H1" in text and "paths followed 2/2" in text


def test_validate_refuses_bad_paths_before_anything_moves(cli):
    path = recipe("follow_path")
    cases = {
        "steps[3].follow_path.segments[0].arc.radius_mm=0": "radius_mm",
        "steps[3].follow_path.segments[0].arc.radius_mm=-4": "radius_mm",
        "steps[3].follow_path.segments[0].arc.sweep_deg=0": "sweep_deg",
        "steps[3].follow_path.segments[0].arc.hole=H9": "hole 'H9' is not a hole of the part",
        "steps[2].follow_path.speed_mm_s=400": "above the robot's path limit",
        "steps[2].follow_path.lead_in_mm=150": "lead_in_mm 150 mm is not shorter than the path",
        "steps[2].follow_path.segments=[{line: {start: [0, 0, 0], end: [10, 0, 0]}}, "
        "{line: {start: [11, 0, 0], end: [20, 0, 0]}}]": "must be continuous",
    }
    for override, words in cases.items():
        res = cli("validate", path, "--set", override)
        assert res.code == 2, (override, res.out, res.err)
        assert words in res.err, (override, res.err)
        assert "steps[" in res.err
        assert_no_traceback(res.err)


def test_run_refuses_a_path_too_fast_before_the_first_step_moves(tmp_path):
    run = run_job(tmp_path, recipe("follow_path"), ("steps[3].follow_path.speed_mm_s=400",))
    assert run.outcome.exit_code == 2
    assert "above the robot's path limit" in run.outcome.error
    assert "steps[3] follow_path" in run.outcome.error
    assert run.log == []  # nothing ran: not even the teach steps before it
    assert "steps" not in run.report["meta"]


def test_a_path_out_of_reach_is_refused_with_exit_2_before_the_path_moves(tmp_path):
    far = "steps[2].follow_path.segments=[{line: {start: [-50, 50.8, 50.8], end: [2950, 50.8, 50.8]}}]"
    run = run_job(tmp_path, recipe("follow_path"), (far,))
    assert run.outcome.exit_code == 2
    assert "out of the robot's reach" in run.outcome.error
    assert "top_edge" not in {r["hole"] for r in run.log}  # the path never started
    assert run.report["status"] == "failed"


def test_a_stop_while_moving_is_exit_5_with_the_log_kept(tmp_path):
    # a deviation bound below what the robot starts with: the first frame on the path stops it
    run = run_job(tmp_path, recipe("follow_path"), ("steps[2].follow_path.stop_deviation_mm=0.05",))
    assert run.outcome.exit_code == 5
    assert "off the path" in run.outcome.error and "stop_deviation_mm" in run.outcome.error
    (entry,) = run.report["rounds"][0]["paths"]
    assert entry["status"] == "aborted" and "off the path" in entry["reason"]
    rows = [r for r in run.log if r["hole"] == "top_edge"]
    assert rows and rows[-1]["state"] == "aborted"
    assert (tmp_path / entry["data"]).is_file()
    # the second path was planned, never ran: the summary counts it
    assert run.report["summary"]["planned_paths"] == 2
    assert "paths followed 0/2" in format_summary(run.report)


def test_a_deviated_path_is_exit_6_and_the_summary_counts_planned_paths(tmp_path):
    # the line uncorrected (1–3 mm off, below stop_deviation_mm): it runs to its end,
    # deviated; the circle shortened to be quick
    run = run_job(
        tmp_path,
        recipe("follow_path"),
        (
            "steps[2].follow_path.correct=false",
            "steps[2].follow_path.speed_mm_s=50",
            "steps[3].follow_path.speed_mm_s=50",
            "steps[3].follow_path.segments[0].arc.sweep_deg=60",
        ),
    )
    assert (run.outcome.status, run.outcome.exit_code) == ("completed_with_failures", 6)
    statuses = {p["id"]: p["status"] for p in run.report["rounds"][0]["paths"]}
    assert statuses == {"top_edge": "deviated", "circle_H1": "followed"}
    summary = run.report["summary"]
    assert (summary["planned_paths"], summary["paths"], summary["paths_followed"]) == (2, 2, 1)
    assert run.report["meta"]["plan"]["paths_per_round"] == ["top_edge", "circle_H1"]
    assert "paths followed 1/2" in format_summary(run.report)


# -------------------------------------------------------------- the loop and the sim robot


def _cell(seed: int = 4, robot: str = "nominal"):
    from dpc_sim.robot import SimRobotConfig, make_sim_robot
    from dpc_sim.tracker import SimTrackerConfig, make_sim_tracker

    part = load_part(Path(__file__).resolve().parents[1] / "recipes" / "parts" / "thesis_cube.yaml")
    ctx = DeviceContext(clock=SimClock(), seed=seed, part=part)
    r = make_sim_robot(SimRobotConfig(dynamics=robot), ctx)
    t = make_sim_tracker(SimTrackerConfig(dynamics="nominal", dropout_prob=0.0), ctx)
    r.connect()
    t.connect()
    uframe2sensor = invert(r.world.sensor2world) @ r.uframe2world
    return r, t, ctx, uframe2sensor


EDGE = PosePath(
    PathGeometry((Line([-50, 50.8, 50.8], [-10, 50.8, 50.8]),)),
    ToolOrientation("held", [0, 0, -1], [1, 0, 0]),
    5.0,
)


def _measure_part(tracker, clock, frames: int = 10) -> np.ndarray:
    from dpc.correction import FrameGate
    from dpc.spatial import mean_pose

    gate = FrameGate(tracker, clock, ["cube"], 1.0, not_before_s=clock.now())
    return mean_pose([gate.next().pose("cube") for _ in range(frames)])


def _loop(r, t, ctx, uframe2sensor, tracker=None, **kw):
    settings = PathSettings("tool", "cube", 50.0, 500.0, tracking_timeout_s=0.3, **kw)
    rows = []
    loop = PathLoop(
        tracker or t,
        r,
        ctx.clock,
        uframe2sensor,
        (ROBOT_PRESETS["nominal"], TRACKER_PRESETS["nominal"]),
        settings,
        rows.append,
        label="edge",
    )
    part2sensor = _measure_part(t, ctx.clock)
    start = invert(uframe2sensor) @ part2sensor @ EDGE.poses(0.0)
    r.move_to(start)
    return loop, part2sensor, rows


class _Blinding:
    """A tracker that stops seeing the tool once the robot's path has run ``after_s``."""

    def __init__(self, inner, robot, after_s):
        self.inner, self.robot, self.after_s = inner, robot, after_s
        self.rate_hz = inner.rate_hz
        self.since: float | None = None

    def read(self, timeout_s):
        frame = self.inner.read(timeout_s)
        if self.since is None and self.robot.path_running():
            self.since = frame.timestamp
        if self.since is not None and frame.timestamp > self.since + self.after_s:
            frame.poses.pop("tool", None)
        return frame

    def true_poses(self):
        return self.inner.true_poses()


def test_tracking_lost_on_the_path_stops_the_robot_where_it_is():
    r, t, ctx, u2s = _cell()
    loop, part2sensor, rows = _loop(r, t, ctx, u2s)
    blind = _Blinding(t, r, 0.5)
    loop.tracker = blind
    out = loop.run(EDGE, part2sensor)
    assert out.status == "aborted" and "tracking lost" in out.reason
    assert rows[-1].state == "aborted"
    # stopped on the path, not at its end, modal DPM off, nothing pending
    assert not r.path_running()
    held = r.pose()
    ctx.clock.sleep(0.5)
    np.testing.assert_allclose(r.pose(), held, atol=1e-9)
    assert r.pending().position_mm == 0.0
    end = invert(u2s) @ part2sensor @ EDGE.poses(EDGE.length)
    assert np.linalg.norm(held[:3, 3] - end[:3, 3]) > 1.0
    r.move_tool(make_transform(translation_mm=(0, 0, -10)))  # and it can move on


def test_uncorrected_run_measures_what_the_robot_does_alone():
    r, t, ctx, u2s = _cell()
    loop, part2sensor, _ = _loop(r, t, ctx, u2s, correct=False)
    out = loop.run(EDGE, part2sensor)
    assert out.status == "completed"
    true = np.array([x.true_mm for x in out.samples if x.s_mm > 10])
    unc = np.array([x.unc_mm for x in out.samples if x.s_mm > 10])
    # without offsets the shadow response is the arm's own: the two agree
    np.testing.assert_allclose(true, unc, atol=1e-6)
    assert true.mean() > 0.5
    assert out.max_offset_mm == 0.0


def test_the_sim_robot_runs_a_path_with_modal_offsets_and_its_limits():
    r, _t, ctx, _u2s = _cell(robot="ideal")
    from dpc.pathfollow.geometry import SpeedProfile, TimedPath

    start = r.pose()
    line = PosePath(
        PathGeometry((Line(start[:3, 3], start[:3, 3] + [20.0, 0, 0]),)),
        ToolOrientation("held", start[:3, 2], start[:3, 0]),
    )
    timed = TimedPath(line, SpeedProfile(20.0, 20.0, 500.0))
    with pytest.raises(DeviceError, match="away from the path's first pose"):
        r.start_path(
            TimedPath(line.transformed(make_transform(translation_mm=(5, 0, 0))), timed.profile)
        )
    t0 = r.start_path(timed)
    assert t0 >= ctx.clock.now() and r.path_running()
    with pytest.raises(DeviceError, match="while following a path"):
        r.move_to(start)
    r.apply(Correction(0.0, 1.0, 0.0, 0.0, 0.0, 0.0))
    ctx.clock.sleep_until(t0 + 0.5 * timed.duration_s)
    cmd = r.pose()
    # half way on the schedule, plus the 1 mm offset (executed at ≤ 0.2 mm per ITP)
    np.testing.assert_allclose(
        cmd[:3, 3], timed.pose(ctx.clock.now() - t0)[:3, 3] + [0, 1, 0], atol=0.5
    )
    with pytest.raises(DeviceError, match="still runs"):
        r.end_path()
    with pytest.raises(DeviceError, match="DPM alarm"):
        r.apply(Correction(0.0, 50.0, 0.0, 0.0, 0.0, 0.0))
    ctx.clock.sleep_until(t0 + timed.duration_s + 0.1)
    np.testing.assert_allclose(r.pose()[:3, 3], start[:3, 3] + [20.0, 1.0, 0.0], atol=1e-9)
    r.end_path()
    assert not r.path_running()
    with pytest.raises(DeviceError, match="outside stationary tracking"):
        r.apply(Correction(0.1, 0.0, 0.0, 0.0, 0.0, 0.0))


SUMMARY = dict(
    round_=1,
    path_id="p",
    status="completed",
    reason=None,
    length_mm=29.0,
    speed_mm_s=10.0,
    lead_in_mm=10.0,
    tolerance_mm=0.1,
)
"""A 29 mm path at 10 mm/s, 10 mm lead-in, 0.1 mm band (for summarize_path)."""


def test_report_json_keeps_paths_beside_holes(tmp_path):
    from dpc.report import RunReport
    from dpc.report.paths import summarize_path

    rep = RunReport(tmp_path, recipe="r", seed=1, tolerance=(0.05, 0.05), plots=False)
    from dpc.pathfollow.loop import PathSample

    samples = [PathSample(0.1 * i, float(i), float(i), 0.02, 0.001) for i in range(30)]
    result = summarize_path(samples, **SUMMARY)
    rep.add_path(result, samples)
    rep.finish("completed", 1.0, 2.0)
    data = json.loads((tmp_path / "report.json").read_text())
    (p,) = data["rounds"][0]["paths"]
    assert p["status"] == "followed" and p["samples"] == 20
    assert p["deviation_true_mm"] is None and p["uncorrected_true_mm"] is None
    assert p["deviation_measured_mm"] == {"rms": 0.02, "max": 0.02}


def test_ripple_and_the_smoothed_judgement():
    from dpc.report.paths import ripple, smoothed_max

    assert ripple([0.5] * 20) == pytest.approx(0.0)
    alternating = [0.5 + (0.1 if i % 2 else -0.1) for i in range(40)]
    assert ripple(alternating) == pytest.approx(0.1 * 8 / 7)  # the 7-frame mean keeps 1/7 of it
    assert ripple([0.1, None, 0.2] * 5) is None
    # one noisy frame over the band does not fail a path; five in a row do
    assert smoothed_max([0.02] * 10 + [0.2] + [0.02] * 10) < 0.1
    assert smoothed_max([0.02] * 10 + [0.2] * 5 + [0.02] * 10) == pytest.approx(0.2)


def test_a_path_is_judged_on_its_orientation_too():
    from dpc.pathfollow.loop import PathSample
    from dpc.report.paths import summarize_path

    turned = [
        PathSample(0.1 * i, float(i), float(i), 0.02, 0.2 if 15 <= i < 22 else 0.01)
        for i in range(30)
    ]
    assert summarize_path(turned, **SUMMARY).status == "followed"  # no orientation band given
    res = summarize_path(turned, **SUMMARY, orientation_tolerance_deg=0.05)
    assert res.status == "deviated" and "orientation" in res.reason
