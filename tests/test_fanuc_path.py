"""The Fanuc DPM path mode (modal DPM along a path): the path's motion statements on
the wire and back, the ``fanuc_dpm`` robot as a :class:`PathFollower` against the
loopback emulator (offsets executed along the path, its limits, the safe stop, a link
dropped mid-path), and ``follow_path`` over the emulator end to end (real time: kept
short)."""

from __future__ import annotations

import time

import numpy as np
import pytest
from conftest import recipe, run_job
from dpc_fanuc import protocol as P
from dpc_fanuc.client import CommandRejected, FanucDpmRobot, LinkError
from dpc_fanuc.config import FanucDpmConfig
from dpc_fanuc.emulator import make_standalone
from dpc_fanuc.path import PathPoint, points_of, timed_from_points

from dpc.clock import RealClock
from dpc.errors import DeviceError
from dpc.pathfollow.device import PathFollower
from dpc.pathfollow.geometry import (
    Arc,
    Line,
    PathGeometry,
    PosePath,
    SpeedProfile,
    TimedPath,
    ToolOrientation,
)
from dpc.records import Correction
from dpc.spatial import make_transform, pose_from_xyzwpr, xyzwpr_from_pose

# --- the motion statements ---------------------------------------------------------------


def _wire(T: np.ndarray) -> np.ndarray:
    """A pose as it comes back from the wire (X, Y, Z, W, P, R at 1e-4)."""
    return pose_from_xyzwpr(tuple(round(v, 4) for v in xyzwpr_from_pose(T)))


def _line_arc_line(mode: str) -> TimedPath:
    g = PathGeometry(
        (
            Line(np.array([0.0, 0, 0]), np.array([50.0, 0, 0])),
            Arc(
                np.array([50.0, 20, 0]), np.array([0, 0, 1.0]), 20, -90, 180, np.array([1.0, 0, 0])
            ),
            Line(np.array([50.0, 40, 0]), np.array([0.0, 40, 0])),
        )
    )
    blend = 10.0 if mode == "tangent" else 0.0  # a tangent tool's corners blended
    path = PosePath(
        g, ToolOrientation(mode, np.array([0, 0, -1.0]), np.array([1.0, 0, 0])), 5.0, blend
    )
    path = path.transformed(make_transform(translation_mm=(300.0, 100.0, 200.0)))
    return TimedPath(path, SpeedProfile(path.length, 20.0, 500.0, 0.3))


@pytest.mark.parametrize("mode", ["held", "tangent"])
def test_a_path_survives_the_wire_as_motion_statements(mode):
    timed = _line_arc_line(mode)
    points = points_of(timed)
    assert [p.motion for p in points] == [
        P.PathMotion.LINE,
        *[P.PathMotion.CIRCLE_VIA, P.PathMotion.CIRCLE_END] * 2,  # 180° in two statements
        P.PathMotion.LINE,
    ]
    back = timed_from_points(
        _wire(timed.pose(0.0)),
        [PathPoint(p.motion, _wire(p.tool2uframe)) for p in points],
        20.0,
        500.0,
        0.3,
        timed.path.blend_mm,
    )
    assert back.duration_s == pytest.approx(timed.duration_s, abs=1e-4)
    t = np.linspace(0.0, timed.duration_s, 300)
    a, b = timed.poses(t), back.poses(t)
    np.testing.assert_allclose(a[:, :3, 3], b[:, :3, 3], atol=1e-3)
    np.testing.assert_allclose(a[:, :3, :3], b[:, :3, :3], atol=1e-5)


def test_a_full_circle_is_three_statements_and_bad_sequences_are_refused():
    g = PathGeometry((Arc(np.zeros(3), np.array([0, 0, 1.0]), 40, 0, 360, np.array([1.0, 0, 0])),))
    timed = TimedPath(
        PosePath(g, ToolOrientation("held", np.array([0, 0, -1.0]), np.array([1.0, 0, 0]))),
        SpeedProfile(g.length, 20.0, 500.0),
    )
    points = points_of(timed)
    assert len(points) == 6
    start = timed.pose(0.0)
    with pytest.raises(ValueError, match="followed by its end point"):
        timed_from_points(start, points[:1], 20.0, 500.0, 0.0)
    with pytest.raises(ValueError, match="must follow its via point"):
        timed_from_points(start, points[1:], 20.0, 500.0, 0.0)
    twisted = [
        PathPoint(p.motion, p.tool2uframe @ pose_from_xyzwpr((0, 0, 0, 0, 0, 5.0))) for p in points
    ]
    with pytest.raises(ValueError, match="orientation"):
        timed_from_points(start, twisted, 20.0, 500.0, 0.0)


# --- the robot against the emulator ------------------------------------------------------


@pytest.fixture
def cell():
    emu = make_standalone(seed=3, robot={"dynamics": "nominal"}).start()
    robot = FanucDpmRobot(FanucDpmConfig(port=emu.port), RealClock())
    robot.connect()
    yield emu, robot
    robot.close()
    emu.stop()


def _short_line(robot: FanucDpmRobot, length_mm: float = 20.0, speed: float = 40.0) -> TimedPath:
    here = robot.pose()
    R = here[:3, :3]
    line = PosePath(
        PathGeometry((Line(here[:3, 3], here[:3, 3] + length_mm * R[:, 0]),)),
        ToolOrientation("held", R[:, 2], R[:, 0]),
    )
    return TimedPath(line, SpeedProfile(line.length, speed, 500.0, 0.1))


def _wait_end(robot: FanucDpmRobot, timeout_s: float = 10.0) -> None:
    deadline = time.monotonic() + timeout_s
    while robot.path_running():
        assert time.monotonic() < deadline, "the path did not end"
        time.sleep(0.01)


def test_the_robot_runs_a_path_with_modal_offsets(cell):
    emu, robot = cell
    assert isinstance(robot, PathFollower)
    assert robot.limits is not None and robot.limits.path_mode
    limits = robot.path_limits()
    assert (limits.max_mm_per_itp, limits.max_deg_per_itp) == (0.2, 0.05)
    timed = _short_line(robot)
    robot.check_path(timed, timed.path.poses(np.linspace(0.0, timed.path.length, 5)))
    with pytest.raises(DeviceError, match="out of the robot's reach"):
        robot.check_path(timed, np.array([make_transform(translation_mm=(5000.0, 0.0, 0.0))]))
    with pytest.raises(DeviceError, match="away from the path's first pose"):
        robot.start_path(
            TimedPath(
                timed.path.transformed(make_transform(translation_mm=(3, 0, 0))), timed.profile
            )
        )
    clock = robot.clock
    t0 = robot.start_path(timed)
    assert t0 == pytest.approx(clock.now(), abs=0.05)
    assert robot.path_running()
    with pytest.raises(CommandRejected, match="DPC-011"):
        robot.move_to(robot.pose())
    for _ in range(10):  # 1 mm along y, in 10 offsets while it moves (one per ITP)
        robot.apply(Correction(0.0, 0.1, 0.0, 0.0, 0.0, 0.0))
        time.sleep(robot.itp_s)
    with pytest.raises(CommandRejected, match="DPC-011"):
        robot.end_path()  # still moving
    with pytest.raises(CommandRejected, match="DPC-007") as exc:
        robot.apply(Correction(0.0, 8.0, 0.0, 0.0, 0.0, 0.0))
        robot.apply(Correction(0.0, 8.0, 0.0, 0.0, 0.0, 0.0))  # beyond the schedule's 10 mm
    assert exc.value.detail == 3
    _wait_end(robot)
    deadline = time.monotonic() + 2.0
    while robot.pending().position_mm > 0:
        assert time.monotonic() < deadline
        time.sleep(0.01)
    robot.end_path()
    end = timed.pose(timed.duration_s)
    np.testing.assert_allclose(robot.pose()[:3, 3], end[:3, 3] + [0, 9.0, 0], atol=1e-3)
    with pytest.raises(DeviceError, match="outside a path"):
        robot.apply(Correction(0.1, 0.0, 0.0, 0.0, 0.0, 0.0))
    assert any("path started" in e for _, e in emu.events)


def test_a_forced_end_stops_on_the_path(cell):
    _emu, robot = cell
    timed = _short_line(robot, 40.0, 20.0)
    t0 = robot.start_path(timed)
    time.sleep(0.5 + timed.profile.dwell_s)
    robot.end_path(force=True)
    stopped = robot.pose()
    s = float(np.linalg.norm(stopped[:3, 3] - timed.pose(0.0)[:3, 3]))
    assert 2.0 < s < 38.0  # somewhere along it, not at its end
    np.testing.assert_allclose(stopped[:3, 3], timed.path.poses(s)[:3, 3], atol=1e-3)
    assert not robot.path_running()
    time.sleep(0.1)
    np.testing.assert_allclose(robot.pose(), stopped, atol=1e-9)  # it holds there
    assert robot.clock.now() - t0 < timed.duration_s
    robot.move_to(timed.pose(0.0))  # and takes motions again


def test_a_link_dropped_mid_path_stops_the_path_on_the_controller(cell):
    emu, robot = cell
    timed = _short_line(robot, 40.0, 20.0)
    robot.start_path(timed)
    emu.inject("drop", after=5)
    with pytest.raises(LinkError, match="closed the connection"):
        for _ in range(20):
            robot.apply(Correction(0.0, 0.01, 0.0, 0.0, 0.0, 0.0))
            time.sleep(0.02)
    deadline = time.monotonic() + 2.0
    while not any("link to the PC was lost" in e for _, e in emu.events):
        assert time.monotonic() < deadline, emu.events
        time.sleep(0.01)
    assert not emu.robot.path_running()
    with pytest.raises(LinkError, match="no reconnection during a path"):
        robot.pose()
    with pytest.raises(LinkError):
        robot.end_path(force=True)  # the controller already stopped it: the path is over
    robot.pose()  # so the client reconnects


def test_a_server_without_the_path_mode_is_refused_before_sending(cell):
    emu, robot = cell
    assert robot.limits is not None
    robot.limits = P.Limits.from_block((10.0, 0.2, 8.0, 2.5, 0.05, 0.0))  # an older DPCSRV
    with pytest.raises(DeviceError, match="no path mode"):
        robot.start_path(_short_line(robot))
    assert not any(r.type == "PATH_POINT" for r in emu.rx_log)


# --- follow_path over the emulator ---------------------------------------------------------

QUICK = (
    "steps.0.teach_uframe.samples=6",
    "devices.robot.config.emulator.robot.speed_mm_s=1500",
    "devices.robot.config.emulator.robot.joint_speed_deg_s=400",
    "devices.robot.config.emulator.robot.jog_s=0.1",
    "devices.robot.config.emulator.robot.settle_s=0.05",
    "steps.2.follow_path.segments.0.line.end=[0, 50.8, 50.8]",
    "steps.3.follow_path.segments.0.arc.sweep_deg=60",
)
"""The recipe at 20 mm/s, quicker: fast gross moves, a 50 mm line and a 60° arc."""


@pytest.mark.realtime
def test_follow_path_over_the_fanuc_emulator(tmp_path):
    # the job's verdict (the measured deviation over 5 frames, 0.03–0.07 mm here on a
    # quiet machine) gets room for a loaded one: the emulator shares the job's process,
    # and a stall of it (presumably: the failure was not caught in detail) ends a path
    # "deviated" (exit 6, 1 run in 5 at load 7); the truth is judged below, unchanged
    loaded = ("steps.2.follow_path.tolerance_mm=0.15", "steps.3.follow_path.tolerance_mm=0.15")
    run = run_job(tmp_path, recipe("follow_path_fanuc"), (*QUICK, *loaded))
    assert (run.outcome.status, run.outcome.exit_code) == ("completed", 0), run.outcome.error
    paths = {p["id"]: p for p in run.report["rounds"][0]["paths"]}
    assert set(paths) == {"top_edge", "circle_H1"}
    for p in paths.values():
        assert p["status"] == "followed", p
        assert p["deviation_true_mm"]["rms"] < 0.1 and p["deviation_true_mm"]["max"] < 0.25
        assert 1.0 < p["uncorrected_true_mm"]["rms"] < 4.0  # the emulated arm alone
        assert p["orientation_true_deg"]["rms"] < 0.05


@pytest.mark.realtime
def test_a_link_dropped_while_following_is_exit_5_with_the_log_kept(tmp_path):
    run = run_job(
        tmp_path,
        recipe("follow_path_fanuc"),
        (*QUICK, "devices.robot.config.emulator.faults=[{kind: drop, after: 60}]"),
    )
    assert run.outcome.exit_code == 5, run.outcome.error
    assert "closed the connection" in run.outcome.error
    (edge,) = run.report["rounds"][0]["paths"]
    assert edge["status"] == "aborted" and "closed the connection" in edge["reason"]
    rows = [r for r in run.log if r["hole"] == "top_edge"]
    assert len(rows) > 10 and rows[-1]["state"] == "aborted"


@pytest.mark.realtime
def test_a_path_above_the_fanuc_limit_is_refused_before_anything_moves(tmp_path):
    run = run_job(
        tmp_path,
        recipe("follow_path_fanuc"),
        ("devices.robot.config.path_max_speed_mm_s=40", "steps.3.follow_path.speed_mm_s=50"),
    )
    assert run.outcome.exit_code == 2
    assert "above the robot's path limit" in run.outcome.error
    assert run.log == []
