"""follow_path over the ``kuka_rsi`` and ``abb_egm`` loopback emulators: the path over
the command channel (fast: the emulator rebuilds the engine's path), ``dpc validate``
accepting both robots for paths and refusing a path beyond their limits, a short path
corrected in real time on each (true deviation from the sim tracker's ground truth), and
a fault mid-path: the robot stops on the path, the job ends with exit 5, the reason and
the log kept — wall-clock tests are marked ``realtime``."""

from __future__ import annotations

import gc
import json
import time
from pathlib import Path

import numpy as np
import pytest
import yaml
from conftest import assert_no_traceback
from dpc_robotlink.path_wire import PathAssembler, path_requests
from hypothesis import assume, given, settings
from hypothesis import strategies as st
from rt_robots import ROOT, manager_with, read_log, run

from dpc.errors import DeviceError
from dpc.pathfollow.geometry import (
    Arc,
    Line,
    PathGeometry,
    PosePath,
    SpeedProfile,
    TimedPath,
    ToolOrientation,
    arc_through,
)
from dpc.plugin import hookimpl
from dpc.spatial import make_transform

RECIPES = {r: ROOT / "recipes" / f"follow_path_{r}.yaml" for r in ("kuka_rsi", "abb_egm")}


def _assemble(timed: TimedPath) -> TimedPath:
    asm = PathAssembler()
    handlers = asm.commands()
    requests = path_requests(timed)
    for command, args in requests[:-1]:
        handlers[command](args)
    return asm.timed(requests[-1][1])


@pytest.mark.parametrize("mode", ["held", "tangent"])
def test_the_emulator_rebuilds_the_engines_path_from_the_motion_statements(mode):
    frame = make_transform(translation_mm=(400.0, -50.0, 120.0))
    line = Line(np.array([0.0, 0.0, 0.0]), np.array([60.0, 0.0, 0.0]))
    arc = Arc(np.array([60.0, 25.0, 0.0]), np.array([0, 0, -1.0]), 25.0, 90.0, 180.0, [1, 0, 0])
    circle = Arc(np.array([0.0, 0.0, 0.0]), [0, 0, 1.0], 40.0, 30.0, 360.0, [1, 0, 0])
    for segments in ((line, arc), (circle,)):
        path = PosePath(
            PathGeometry(segments), ToolOrientation(mode, [0, 0, -1.0], [1, 0, 0]), 5.0
        ).transformed(frame)
        timed = TimedPath(path, SpeedProfile(path.length, 20.0, 2000.0, 0.3))
        again = _assemble(timed)
        assert again.duration_s == pytest.approx(timed.duration_s, abs=1e-6)
        t = np.linspace(0.0, timed.duration_s, 301)
        a, b = timed.poses(t), again.poses(t)
        assert np.max(np.linalg.norm(a[:, :3, 3] - b[:, :3, 3], axis=1)) < 1e-4
        assert np.max(np.abs(a[:, :3, :3] - b[:, :3, :3])) < 1e-6


def test_bad_motion_statements_are_refused_with_the_reason():
    asm = PathAssembler()
    with pytest.raises(DeviceError, match="before PATH_BEGIN"):
        asm.lin(("1", "2", "3", "0", "0", "0"))
    with pytest.raises(DeviceError, match="without a path"):
        asm.timed(("20", "2000", "0.1", "CONST"))
    asm.begin(("0", "0", "0", "0", "0", "180"))
    with pytest.raises(DeviceError, match="coincide"):
        asm.lin(("0", "0", "0", "0", "0", "180"))
    with pytest.raises(DeviceError, match="on a line"):
        asm.circ(("1", "0", "0", "0", "0", "180", "2", "0", "0", "0", "0", "180", "90"))
    with pytest.raises(ValueError, match="circular angle"):
        arc_through(np.zeros(3), np.array([1.0, 1, 0]), np.array([2.0, 0, 0]), 400.0)


def test_validate_accepts_both_robots_for_paths_and_refuses_a_speed_beyond_their_limit(cli):
    for path in RECIPES.values():
        res = cli("validate", path)
        assert res.code == 0, (path, res.err)
        res = cli("validate", path, "--set", "steps[2].follow_path.speed_mm_s=400")
        assert res.code == 2 and "above the robot's path limit" in res.err, res.err
        assert_no_traceback(res.err)


# ----------------------------------------------------------------- in real time


def _quick(robot: str, tmp_path: Path, length_mm: float = 40.0) -> Path:
    """The robot's path recipe with the user frame and TCP given (no teaching) and one
    short line at 20 mm/s."""
    from dpc_sim.robot import SimRobotConfig
    from dpc_sim.world import default_sensor2world

    from dpc.spatial import invert, pose_from_xyzwpr, xyzwpr_from_pose

    data = yaml.safe_load(RECIPES[robot].read_text())
    cfg = SimRobotConfig()
    uframe2sensor = invert(default_sensor2world()) @ pose_from_xyzwpr(cfg.uframe2world)
    data["uframe"] = [round(float(v), 6) for v in xyzwpr_from_pose(uframe2sensor)]
    data["tcp"] = list(cfg.true_tcp)
    data["part"] = str(ROOT / "recipes" / "parts" / "thesis_cube.yaml")
    # the emulator shares this process (and its GIL) with the job, and the test suite the
    # machine with everything else: room for scheduling gaps
    data["devices"]["robot"]["config"] |= {"max_silence_s": 0.5, "max_tracker_age_s": 0.6}
    edge = data["steps"][2]["follow_path"]
    edge["segments"] = [{"line": {"start": [-20, 50.8, 50.8], "end": [length_mm - 20, 50.8, 50.8]}}]
    if robot == "abb_egm":
        # EGM pose mode: the emulated controller follows the PC's stream, so the stream's
        # timing on this shared process shows along the path, and at its stop (where an
        # along-path lag becomes a distance to the path's end: before the stream led the
        # path by one EGM cycle more, 0.06–0.11 mm right after the end; now ≤ 0.04 mm).
        # The test judges the truth below; the job's own verdict (measured, with the
        # tracker's noise) gets room for a loaded machine.
        edge["tolerance_mm"] = 0.15
    data["steps"] = [{"follow_path": edge}]
    path = tmp_path / f"quick_{robot}.yaml"
    path.write_text(yaml.safe_dump(data))
    return path


# EGM's stream is the path itself (pose mode) and its emulator shares this process's GIL
# with the job: under load one run in three or four deviates (2026-12-17: 1 of 3 with one
# busy process beside it, 1 of 4 on the code before; 6 of 6 pass alone), so it gets two
# reruns (pytest-rerunfailures) where the suite gives one. Its own process would fix it.
_EGM_RERUNS = pytest.mark.flaky(reruns=2, reruns_delay=2)


@pytest.mark.realtime
@pytest.mark.parametrize("robot", ["kuka_rsi", pytest.param("abb_egm", marks=_EGM_RERUNS)])
def test_a_path_is_corrected_while_moving_over_the_emulator(tmp_path, robot):
    out = tmp_path / "run"
    # late in the realtime pass this process holds every earlier test's garbage: a full
    # collection mid-path stalls the emulator's stream with the job (one GIL); a robot
    # controller's process is small, so the suite's heap is not the cell's
    gc.collect()
    gc.disable()
    try:
        job = run(_quick(robot, tmp_path), out)
    finally:
        gc.enable()
    assert (job.outcome.status, job.outcome.exit_code) == ("completed", 0), job.outcome.error
    report = json.loads((out / "report.json").read_text())
    (entry,) = report["rounds"][0]["paths"]
    assert entry["status"] == "followed", entry
    # corrected within a tenth by ground truth (the sim tracker's true poses); the arm
    # alone is 1–3 mm off (kinematic errors)
    assert entry["deviation_true_mm"]["rms"] < 0.1
    # EGM pose mode: the emulated controller follows the PC's stream, so a stall of the
    # threads this process shares (one GIL, a loaded machine) shows as a bump on the path
    assert entry["deviation_true_mm"]["max"] < (0.25 if robot == "kuka_rsi" else 0.5)
    assert entry["orientation_true_deg"]["rms"] < 0.05
    if robot == "kuka_rsi":  # the emulated arm runs the path itself: its shadow is the truth
        assert entry["uncorrected_true_mm"]["rms"] > 0.5
    else:  # EGM pose mode: the arm follows the stream, there is no uncorrected run
        assert entry["uncorrected_true_mm"] is None
    rows = [r for r in read_log(out) if r["hole"] == "top_edge"]
    assert len(rows) > 15 and {r["state"] for r in rows} >= {"correct"}
    emu = job.robot.emulator
    assert emu.cycles > 0 and not emu.stopped


class FaultMidPath:
    """Arms an emulator fault at the ``at``-th correcting frame along the path."""

    def __init__(self, kind: str, at: int = 25) -> None:
        self.kind, self.at = kind, at
        self.count = 0
        self.armed_at: float | None = None

    @hookimpl
    def dpc_on_cycle(self, cycle, job) -> None:
        if cycle.state != "correct":
            return
        self.count += 1
        if self.count == self.at:
            job.robot.emulator.inject(self.kind, after=1, message="Emergency stop")
            self.armed_at = time.monotonic()


@pytest.mark.realtime
@pytest.mark.parametrize(
    ("robot", "kind", "reason"),
    [
        ("kuka_rsi", "stop", "Emergency stop"),
        ("kuka_rsi", "drop", "no RSI datagram"),
        ("abb_egm", "stop", "motors off"),
        ("abb_egm", "drop", "no EGM datagram"),
    ],
)
def test_a_fault_mid_path_stops_the_robot_on_the_path_with_the_reason(
    tmp_path, robot, kind, reason
):
    plugin = FaultMidPath(kind)
    out = tmp_path / "run"
    job = run(_quick(robot, tmp_path, length_mm=60.0), out, manager=manager_with(plugin))
    outcome = job.outcome
    assert plugin.armed_at is not None
    assert outcome.exit_code == 5, outcome.error
    assert reason in outcome.error
    report = json.loads((out / "report.json").read_text())
    (entry,) = report["rounds"][0]["paths"]
    assert entry["status"] == "aborted" and reason in entry["reason"]
    assert (out / entry["data"]).is_file()
    rows = [r for r in read_log(out) if r["hole"] == "top_edge"]
    assert len(rows) > plugin.at and rows[-1]["state"] == "aborted"
    emu = job.robot.emulator
    (fired,) = emu.fault_times()
    # the controller stopped the path (BRAKE / EGMStop at once, or its own stop)
    stops = [e for _, e in emu.events if "path stopped" in e or "robot stopped" in e]
    assert stops, list(emu.events)
    if robot == "kuka_rsi":  # no RKorr applied after the fault (and 2 cycles)
        assert not [t for t, _ in emu.corrections if t > fired + 2 * emu.cycle_s]
    else:  # no sensor message taken after it
        assert emu.messages_in_after(fired + 2 * emu.cycle_s) == 0


@settings(max_examples=60, deadline=None)
@given(
    center=st.lists(st.floats(-500, 500), min_size=3, max_size=3),
    normal=st.lists(st.floats(-1, 1), min_size=3, max_size=3).filter(
        lambda v: np.linalg.norm(v) > 0.1
    ),
    radius=st.floats(1.0, 400.0),
    start=st.floats(-180.0, 180.0),
    sweep=st.floats(5.0, 360.0),
)
def test_the_circle_through_three_points_is_the_arc_they_came_from(
    center, normal, radius, start, sweep
):
    n, ref = np.array(normal) / np.linalg.norm(normal), np.array([1.0, 0.3, 0.2])
    assume(np.linalg.norm(np.cross(n, ref / np.linalg.norm(ref))) > 1e-3)
    arc = Arc(np.array(center), n, radius, start, sweep, ref)
    L = arc.length
    p0, p1, p2 = (
        np.asarray(arc.point(np.array([u])), dtype=float).reshape(3)
        for u in (0.0, L / 3, 2 * L / 3)
    )
    again = arc_through(p0, p1, p2, sweep)
    assert again.length == pytest.approx(L, rel=1e-6)
    u = np.linspace(0.0, L, 17)
    np.testing.assert_allclose(again.point(u), arc.point(u), atol=1e-6 * max(1.0, radius))


# ------------------------------------- the standalone emulators (`dpc emulate …`), no tracker

FAST = {"jog_s": 0.1, "settle_s": 0.02, "speed_mm_s": 2000, "joint_speed_deg_s": 400}


@pytest.fixture(params=["kuka_rsi", "abb_egm"])
def linked(request):
    """A path client and a standalone emulator of its controller on loopback, connected."""
    from dpc.clock import RealClock

    if request.param == "kuka_rsi":
        from dpc_kuka_rsi.config import KukaRsiConfig, RsiEmulatorConfig
        from dpc_kuka_rsi.emulator import make_standalone
        from dpc_kuka_rsi.path import KukaRsiPathRobot as client

        cfg, emu_cfg = (
            KukaRsiConfig(realtime=False, max_silence_s=0.3),
            RsiEmulatorConfig(robot=FAST),
        )
    else:
        from dpc_abb_egm.config import AbbEgmConfig, EgmEmulatorConfig
        from dpc_abb_egm.emulator import make_standalone
        from dpc_abb_egm.path import AbbEgmPathRobot as client

        cfg, emu_cfg = (
            AbbEgmConfig(realtime=False, max_silence_s=0.3),
            EgmEmulatorConfig(robot=FAST),
        )
    robot = client(
        cfg,
        RealClock(),
        command=("127.0.0.1", 0),
        stream=("127.0.0.1", 0),
        robot_address="127.0.0.1",
    )
    emu = make_standalone(emu_cfg, sensor_port=robot.stream_address[1])
    emu.start()
    robot.link.port = emu.command_port
    robot.connect()
    yield robot, emu
    robot.close()
    emu.stop()


def _line_from_here(robot, length_mm: float, speed: float) -> TimedPath:
    here = robot.pose()
    start = here[:3, 3]
    R = here[:3, :3]
    geometry = PathGeometry((Line(start, start + np.array([length_mm, 0.0, 0.0])),))
    path = PosePath(geometry, ToolOrientation("held", R[:, 2], R[:, 0]), 0.0)
    return TimedPath(path, SpeedProfile(length_mm, speed, 2000.0, 0.05))


@pytest.mark.realtime
def test_a_path_with_an_offset_ends_where_path_and_offset_say(linked):
    from dpc.records import Correction

    robot, _ = linked
    timed = _line_from_here(robot, 20.0, 50.0)
    robot.check_path(timed, timed.poses(np.linspace(0.0, timed.duration_s, 5)))
    t0 = robot.start_path(timed)
    assert abs(t0 - robot.clock.now()) < 0.5
    robot.apply(Correction(y=0.3, z=-0.2), measured_at_s=robot.clock.now())
    with pytest.raises(DeviceError, match="still runs"):
        robot.end_path()
    while robot.path_running():
        time.sleep(0.01)
    deadline = time.monotonic() + 2.0
    while any(abs(v) > 1e-9 for v in robot.pending()) and time.monotonic() < deadline:
        time.sleep(0.01)
    time.sleep(0.1)  # the controller's filter / the arm's queue
    robot.end_path()
    end = robot.pose()
    want = timed.pose(timed.duration_s)[:3, 3] + np.array([0.0, 0.3, -0.2])
    np.testing.assert_allclose(end[:3, 3], want, atol=5e-3)


@pytest.mark.realtime
def test_a_forced_end_stops_short_and_a_far_pose_is_out_of_reach(linked):
    robot, _ = linked
    far = make_transform(translation_mm=(5000.0, 0.0, 0.0)) @ robot.pose()
    timed = _line_from_here(robot, 40.0, 20.0)
    with pytest.raises(DeviceError, match="out of reach"):
        robot.check_path(timed, np.stack([robot.pose(), far]))
    start = robot.pose()
    robot.start_path(timed)
    time.sleep(0.6)
    robot.end_path(force=True)
    time.sleep(0.2)
    travelled = float(robot.pose()[0, 3] - start[0, 3])
    assert 2.0 < travelled < 35.0  # stopped on the way, not at the end (40 mm)
    assert not robot.path_running()
    robot.move_to(start)  # and the robot takes commands again


def test_an_error_reply_with_a_hint_stays_one_line():
    from dpc_robotlink import protocol as P

    line = P.encode_reply(
        7, False, ["out of reach: J5 beyond its limit\nhint: move the part"], code=4
    )
    assert line.count(b"\n") == 1
    reply = P.decode_reply(line.rstrip(b"\n"))
    assert (reply.seq, reply.ok, reply.code) == (
        7,
        False,
        4,
    ) and "hint: move the part" in reply.text


def test_a_blended_tangent_path_is_rebuilt_with_its_blend():
    import dataclasses

    if "blend_mm" not in {f.name for f in dataclasses.fields(PosePath)}:
        pytest.skip("this engine's paths have no corner blending")
    line = Line(np.array([0.0, 0.0, 0.0]), np.array([60.0, 0.0, 0.0]))
    arc = Arc(np.array([60.0, 25.0, 0.0]), np.array([0, 0, 1.0]), 25.0, -90.0, 90.0, [1, 0, 0])
    path = PosePath(
        PathGeometry((line, arc)),
        ToolOrientation("tangent", [0, 0, -1.0], [1, 0, 0]),
        5.0,
        blend_mm=10.0,  # type: ignore[call-arg]
    )
    timed = TimedPath(path, SpeedProfile(path.length, 20.0, 2000.0, 0.3))
    assert path_requests(timed)[-1][1][-1] == "10.000000"
    again = _assemble(timed)
    t = np.linspace(0.0, timed.duration_s, 301)
    a, b = timed.poses(t), again.poses(t)
    assert np.max(np.linalg.norm(a[:, :3, 3] - b[:, :3, 3], axis=1)) < 1e-4
    assert np.max(np.abs(a[:, :3, :3] - b[:, :3, :3])) < 1e-6


def test_a_stalled_egm_stream_holds_the_schedule_instead_of_jumping_ahead():
    from types import SimpleNamespace

    from dpc_abb_egm.path import AbbEgmPathRobot
    from dpc_robotlink.path_client import LinkedPath

    line = Line(np.array([0.0, 0.0, 0.0]), np.array([60.0, 0.0, 0.0]))
    path = PosePath(PathGeometry((line,)), ToolOrientation("held", [0, 0, -1.0], [1, 0, 0]))
    run = LinkedPath(TimedPath(path, SpeedProfile(path.length, 20.0, 200.0, 0.1)), t0_s=1.0)
    run.lead_s = 0.012
    robot = SimpleNamespace(itp_s=0.004, _last_step_s=None, path_holds=[])
    hold = AbbEgmPathRobot._hold_stalled
    t = 2.0
    for _ in range(5):  # on time: nothing held
        hold(robot, run, t)
        t += 0.004
    assert run.t0_s == 1.0 and not robot.path_holds
    before = run.schedule_s(t - 0.004)
    t += 0.1502  # the stream stalled 0.15 s: the robot held the last target
    hold(robot, run, t)
    ((where, held),) = robot.path_holds
    # 0.1542 s since the last target: 38 cycles held (whole cycles), the 39th is now
    assert held == pytest.approx(0.152) and run.t0_s == pytest.approx(1.152)
    assert where == pytest.approx(t - 0.1542)
    # the next target is one cycle on from the last, not 3 mm ahead
    assert run.schedule_s(t) - before == pytest.approx(0.004, abs=0.0021)
    hold(robot, run, t + 0.004)
    assert len(robot.path_holds) == 1
    # a gap after the schedule's end (the path over) or while stopped is no hold
    run.hold_s = run.schedule_s(t)
    hold(robot, run, t + 0.5)
    assert len(robot.path_holds) == 1
