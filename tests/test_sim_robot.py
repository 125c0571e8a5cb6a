"""The simulated M-20iA with DPM: Protocol, nominal vs true, DPM consumption, tracking
rules, moves, jogs, determinism and cost."""

from __future__ import annotations

import math
import time

import numpy as np
import pytest
from dpc_sim.kinematics import m20ia_flange_pose
from dpc_sim.robot import SimRobot, SimRobotConfig, make_sim_robot
from dpc_sim.world import WORLD_KEY, GrossMove, SimWorld
from pydantic import ValidationError

from dpc.clock import SimClock
from dpc.devices import DeviceContext, JogTarget, Robot
from dpc.errors import ConfigError, DeviceError
from dpc.records import Correction
from dpc.spatial import (
    apply_correction,
    invert,
    make_transform,
    matrix_to_wpr,
    pose_from_xyzwpr,
    rotation_angle_deg,
    wpr_to_matrix,
)

ABOVE_CUBE = pose_from_xyzwpr([300.0, 300.0, 250.0, 180.0, 0.0, 0.0])  # tool2uframe
"""Tool pointing down 100 mm above the default cube top (world 1100, 0, −150)."""


def make(seed: int | None = 1, **overrides) -> tuple[SimRobot, DeviceContext]:
    ctx = DeviceContext(clock=SimClock(), seed=seed)
    return make_sim_robot(SimRobotConfig(**overrides), ctx), ctx


def ideal(**overrides) -> tuple[SimRobot, DeviceContext]:
    """A robot without kinematic errors, repeatability error or TCP error."""
    kw = dict(kinematic_error_mm=0.0, repeatability_mm=0.0, true_tcp=(0, 0, 200, 0, 0, 0))
    kw.update(overrides)
    return make(**kw)


def tracking_at_cube(**overrides) -> tuple[SimRobot, DeviceContext]:
    robot, ctx = make(**overrides)
    robot.move_to(ABOVE_CUBE)
    ctx.clock.sleep_until(math.ceil(ctx.clock.now() / robot.itp_s) * robot.itp_s + 1e-6)
    robot.start_tracking()
    return robot, ctx


def tick(ctx: DeviceContext, robot: SimRobot, n: int = 1) -> None:
    ctx.clock.sleep(n * robot.itp_s)


# ---------------------------------------------------------------- shape and config


def test_satisfies_the_robot_protocol():
    robot, _ = make()
    assert isinstance(robot, Robot)
    assert robot.itp_s == 0.008


def test_config_is_strict_and_documented():
    with pytest.raises(ValidationError):
        SimRobotConfig(bogus=1)
    with pytest.raises(ValidationError, match="J2"):
        SimRobotConfig(start_joints_deg=(0, 170, 0, 0, -90, 0))
    for name, f in SimRobotConfig.model_fields.items():
        assert f.description, name
    schema = SimRobotConfig.model_json_schema()
    assert schema["additionalProperties"] is False


def test_factory_shares_the_world():
    ctx = DeviceContext(clock=SimClock(), seed=3)
    robot = make_sim_robot(SimRobotConfig(), ctx)
    world = ctx.resources[WORLD_KEY]
    assert isinstance(world, SimWorld)
    assert world.robot is robot and world.clock is ctx.clock
    np.testing.assert_allclose(world.uframe2world, pose_from_xyzwpr([800, -300, -400, 0, 0, 0]))
    with pytest.raises(ConfigError, match="already has a robot"):
        make_sim_robot(SimRobotConfig(), ctx)


def test_world_defaults():
    world = SimWorld(clock=SimClock())
    np.testing.assert_allclose(world.part2world(12.0)[:3, 3], [1100, 0, -250])
    S = world.sensor2world
    np.testing.assert_allclose(S[:3, 3], [2800, 0, 600])
    to_cube = np.array([1100, 0, -250]) - S[:3, 3]
    np.testing.assert_allclose(S[:3, 2], to_cube / np.linalg.norm(to_cube), atol=1e-12)
    np.testing.assert_allclose(S[:3, :3] @ S[:3, :3].T, np.eye(3), atol=1e-12)
    assert np.linalg.det(S[:3, :3]) == pytest.approx(1.0)


# ---------------------------------------------------------------- nominal vs true


def test_commanded_pose_is_nominal_fk_in_uframe():
    robot, _ = make()
    uf = pose_from_xyzwpr([800, -300, -400, 0, 0, 0])
    tcp = pose_from_xyzwpr([0, 0, 200, 0, 0, 0])
    F = m20ia_flange_pose([0, 0, 0, 0, -90, 0])
    np.testing.assert_allclose(robot.pose(), invert(uf) @ F @ tcp, atol=1e-9)
    np.testing.assert_allclose(robot.flange_pose(), invert(uf) @ F, atol=1e-9)


def test_ideal_robot_is_where_it_is_commanded():
    robot, _ = ideal()
    robot.move_to(ABOVE_CUBE)
    np.testing.assert_allclose(robot.true_tool2uframe(), ABOVE_CUBE, atol=1e-6)
    np.testing.assert_allclose(robot.pose(), ABOVE_CUBE, atol=1e-9)


def test_true_robot_misses_by_the_kinematic_and_tcp_error():
    robot, _ = make(repeatability_mm=0.0)
    robot.move_to(ABOVE_CUBE)
    miss = np.linalg.norm(robot.true_tool2uframe()[:3, 3] - ABOVE_CUBE[:3, 3])
    assert 0.3 < miss < 6.0
    # the true pose is the true FK at the nominal IK joints, with the true TCP
    q = robot.joints()
    np.testing.assert_allclose(
        m20ia_flange_pose(q), robot.uframe2world @ robot.flange_pose(), atol=1e-6
    )
    expected = robot.true.flange2world(q) @ robot.true_tcp
    np.testing.assert_allclose(robot.true_tool2world(), expected, atol=1e-9)


def test_repeatability_is_iso9283_rp():
    robot, _ = make(seed=5)
    other = pose_from_xyzwpr([250.0, 350.0, 300.0, 180.0, 0.0, 0.0])
    tips = []
    for _ in range(6):
        robot.move_to(other)
        robot.move_to(ABOVE_CUBE)
        tips.append(robot.true_tool2world()[:3, 3])
    tips = np.array(tips)
    assert np.linalg.norm(tips - tips.mean(axis=0), axis=1).max() > 0.005  # it scatters
    np.testing.assert_allclose(robot.pose(), ABOVE_CUBE, atol=1e-9)  # commanded is exact
    # the drawn settling errors have ISO 9283 RP = l̄ + 3·S_l = repeatability_mm
    l = np.linalg.norm([robot._draw_settle() for _ in range(20000)], axis=1)
    assert l.mean() + 3 * l.std() == pytest.approx(0.08, rel=0.02)


def test_determinism_from_the_seed():
    def run(seed):
        robot, ctx = tracking_at_cube(seed=seed)
        robot.apply(Correction(1.0, -0.5, 0.2, 0.1, 0.0, -0.2))
        tick(ctx, robot, 30)
        robot.stop_tracking()
        robot.move_tool(make_transform(translation_mm=(0, 0, 30)))
        return robot.true_tool2world(), ctx.clock.now()

    (a, ta), (b, tb), (c, _) = run(11), run(11), run(12)
    np.testing.assert_array_equal(a, b)
    assert ta == tb
    assert np.abs(a - c).max() > 1e-3


# ---------------------------------------------------------------- DPM


def test_dpm_consumes_at_most_the_linear_limit_per_itp():
    robot, ctx = tracking_at_cube()
    start = robot.pose()
    robot.apply(Correction(x=3.0))
    last = 3.0
    for k in range(1, 16):
        tick(ctx, robot)
        left = robot.pending().x
        assert left == pytest.approx(3.0 - 0.2 * k, abs=1e-12)
        assert left < last
        last = left
        assert robot.pose()[0, 3] - start[0, 3] == pytest.approx(0.2 * k, abs=1e-12)
    assert robot.pending() == Correction()
    tick(ctx, robot, 5)
    np.testing.assert_allclose(robot.pose(), apply_correction(start, Correction(x=3.0)), atol=1e-12)


def test_three_mm_takes_fifteen_itps():
    robot, ctx = tracking_at_cube()
    t0 = ctx.clock.now()
    robot.apply(Correction(x=3.0))
    ctx.clock.sleep_until(math.floor(t0 / 0.008) * 0.008 + 14 * 0.008 + 1e-6)
    assert robot.pending().x == pytest.approx(0.2, abs=1e-12)
    ctx.clock.sleep(0.008)
    assert robot.pending().position_mm == 0.0
    assert math.ceil(3.0 / 0.2) * 0.008 == pytest.approx(0.12)


def test_dpm_moves_along_the_remaining_vector():
    robot, ctx = tracking_at_cube()
    p0 = robot.pose()[:3, 3]
    robot.apply(Correction(3.0, 4.0, 0.0))
    tick(ctx, robot)
    np.testing.assert_allclose(robot.pose()[:3, 3] - p0, [0.12, 0.16, 0.0], atol=1e-12)
    np.testing.assert_allclose(robot.pending().as_array()[:3], [2.88, 3.84, 0.0], atol=1e-12)


def test_dpm_orientation_limit_and_rotation_about_the_tcp():
    robot, ctx = tracking_at_cube()
    start = robot.pose()
    robot.apply(Correction(w=1.0))
    prev = start
    for _ in range(20):
        tick(ctx, robot)
        now = robot.pose()
        step = rotation_angle_deg(now[:3, :3] @ prev[:3, :3].T)
        assert step <= 0.05 + 1e-12
        prev = now
        np.testing.assert_allclose(now[:3, 3], start[:3, 3], atol=1e-12)  # TCP does not move
    assert robot.pending().w == pytest.approx(0.0, abs=1e-12)
    np.testing.assert_allclose(robot.pose(), apply_correction(start, Correction(w=1.0)), atol=1e-12)


def test_dpm_half_way_rotation():
    robot, ctx = tracking_at_cube()
    robot.apply(Correction(p=1.0))
    tick(ctx, robot, 10)
    assert robot.pending().p == pytest.approx(0.5, abs=1e-9)


def test_offsets_are_incremental_and_queued():
    robot, ctx = tracking_at_cube()
    start = robot.pose()
    robot.apply(Correction(x=1.0, r=0.3))
    tick(ctx, robot, 2)  # 0.4 mm and 0.1° done
    robot.apply(Correction(x=1.0, y=-0.5, r=0.2))
    left = robot.pending()
    assert left.x == pytest.approx(1.6, abs=1e-12) and left.y == pytest.approx(-0.5, abs=1e-12)
    assert left.r == pytest.approx(0.4, abs=1e-9)
    tick(ctx, robot, 100)
    goal = apply_correction(
        apply_correction(start, Correction(x=1.0, r=0.3)), Correction(x=1.0, y=-0.5, r=0.2)
    )
    np.testing.assert_allclose(robot.pose(), goal, atol=1e-12)
    robot.apply(Correction(z=0.7))
    robot.apply(Correction(z=-0.7))
    assert robot.pending().position_mm == pytest.approx(0.0, abs=1e-12)


def test_true_pose_follows_the_dpm_offsets():
    robot, ctx = tracking_at_cube(repeatability_mm=0.0)
    before = robot.true_tool2world()
    robot.apply(Correction(x=2.0, z=-1.0))
    tick(ctx, robot, 20)
    moved = robot.true_tool2world()[:3, 3] - before[:3, 3]
    # the uframe is parallel to the world here; the true robot moves by about the offset
    np.testing.assert_allclose(moved, [2.0, 0.0, -1.0], atol=0.02)


# ---------------------------------------------------------------- tracking rules


def test_apply_outside_tracking_raises():
    robot, _ = make()
    with pytest.raises(DeviceError, match="outside stationary tracking"):
        robot.apply(Correction(x=0.1))
    robot.start_tracking()
    robot.stop_tracking()
    with pytest.raises(DeviceError, match="outside stationary tracking"):
        robot.apply(Correction(x=0.1))


def test_sync_signal_and_do1():
    robot, ctx = tracking_at_cube()
    assert robot.io("DO[1]") is True
    robot.apply(Correction(x=1.0))
    with pytest.raises(DeviceError, match="pending"):
        robot.stop_tracking()
    assert robot.io("DO[1]") is True
    tick(ctx, robot, 5)
    robot.stop_tracking()
    assert robot.io("DO[1]") is False
    robot.stop_tracking()  # no-op when not tracking
    with pytest.raises(DeviceError, match="unknown signal"):
        robot.io("DI[7]")


def test_forced_stop_discards_pending():
    robot, ctx = tracking_at_cube()
    start = robot.pose()
    robot.apply(Correction(x=1.0))
    tick(ctx, robot, 2)
    robot.stop_tracking(force=True)
    assert robot.pending() == Correction()
    tick(ctx, robot, 10)
    assert robot.pose()[0, 3] - start[0, 3] == pytest.approx(0.4, abs=1e-12)


def test_moves_are_refused_while_tracking():
    robot, _ = tracking_at_cube()
    for call in (
        lambda: robot.move_to(ABOVE_CUBE),
        lambda: robot.move_tool(np.eye(4)),
        lambda: robot.set_tcp(np.eye(4)),
        lambda: robot.jog(JogTarget(kind="tip_on_point", description="x", point_uframe=(0, 0, 0))),
        robot.start_tracking,
    ):
        with pytest.raises(DeviceError, match="tracking"):
            call()


def test_close_is_idempotent():
    robot, _ = make()
    robot.close()
    robot.close()
    with pytest.raises(DeviceError, match="closed"):
        robot.pose()
    robot.true_tool2world()  # ground truth stays available


# ---------------------------------------------------------------- moves and time


def test_time_only_passes_in_blocking_moves():
    robot, ctx = make(repeatability_mm=0.0)
    t0 = ctx.clock.now()
    robot.pose(), robot.joints(), robot.true_tool2world(), robot.pending()
    assert ctx.clock.now() == t0
    start = robot.pose()
    robot.move_to(ABOVE_CUBE)
    dist = np.linalg.norm(ABOVE_CUBE[:3, 3] - start[:3, 3])
    assert ctx.clock.now() - t0 == pytest.approx(max(dist / 500.0, 0.0) + 0.2)


def test_move_tool_records_the_insertion():
    robot, ctx = make()
    robot.move_to(ABOVE_CUBE)
    t0 = ctx.clock.now()
    insert = make_transform(translation_mm=(0, 0, 30))
    robot.move_tool(insert)
    rec = robot.last_move_tool
    assert rec is not None and rec.start_s == t0 and rec.end_s == pytest.approx(ctx.clock.now())
    np.testing.assert_allclose(rec.to_tool2uframe, ABOVE_CUBE @ insert, atol=1e-12)
    np.testing.assert_allclose(robot.pose(), ABOVE_CUBE @ insert, atol=1e-9)
    np.testing.assert_allclose(rec.to_true_tool2world, robot.true_tool2world(), atol=1e-9)
    travel = rec.to_true_tool2world[:3, 3] - rec.from_true_tool2world[:3, 3]
    assert np.linalg.norm(travel) == pytest.approx(30.0, abs=0.3)
    assert travel[2] < -29.0  # tool Z points down


class _SpyClock(SimClock):
    """A clock that samples the robot half-way through every sleep."""

    def __init__(self) -> None:
        super().__init__()
        self.robot: SimRobot | None = None
        self.samples: list[tuple[np.ndarray, np.ndarray]] = []

    def sleep(self, dt_s: float) -> None:
        if self.robot is not None and dt_s > 0:
            super().sleep(dt_s / 2)
            self.samples.append((self.robot.pose(), self.robot.true_tool2world()))
            super().sleep(dt_s / 2)
        else:
            super().sleep(dt_s)


def test_queries_during_a_move_see_the_arm_on_its_way():
    clock = _SpyClock()
    robot = make_sim_robot(
        SimRobotConfig(settle_s=0.0, repeatability_mm=0.0), DeviceContext(clock=clock, seed=2)
    )
    start = robot.pose()
    clock.robot = robot
    robot.move_tool(make_transform(translation_mm=(0, 0, 40)))
    cmd_mid, true_mid = clock.samples[-1]
    np.testing.assert_allclose(cmd_mid[:3, 3], start[:3, 3] + start[:3, 2] * 20, atol=1e-9)
    assert np.linalg.norm(true_mid[:3, 3] - robot.true_tool2world()[:3, 3]) == pytest.approx(
        20, abs=0.3
    )
    robot.move_to(ABOVE_CUBE)
    cmd_mid, _ = clock.samples[-1]
    assert (
        10
        < np.linalg.norm(cmd_mid[:3, 3] - ABOVE_CUBE[:3, 3])
        < np.linalg.norm(start[:3, 3] + start[:3, 2] * 40 - ABOVE_CUBE[:3, 3])
    )


def test_gross_move_hooks():
    robot, ctx = make()
    seen: list[GrossMove] = []
    robot.world.on_gross_move.append(lambda m: seen.append((m, ctx.clock.now())))
    t0 = ctx.clock.now()
    robot.move_to(ABOVE_CUBE)
    robot.move_tool(make_transform(translation_mm=(0, 0, 10)))
    (m1, when1), (m2, _) = seen
    assert m1.kind == "move_to" and m2.kind == "move_tool"
    assert when1 == m1.start_s == t0  # announced as the move begins
    assert m1.end_s == pytest.approx(m2.start_s)
    np.testing.assert_allclose(m1.to_tool2uframe, ABOVE_CUBE)


def test_set_tcp_changes_the_commanded_pose_not_the_arm():
    robot, _ = make()
    q = robot.joints()
    flange = robot.flange_pose()
    true_before = robot.true_tool2world()
    new_tcp = pose_from_xyzwpr([0.3, -0.2, 200.5, 0, 0, 0])
    robot.set_tcp(new_tcp)
    np.testing.assert_allclose(robot.joints(), q, atol=1e-9)
    np.testing.assert_allclose(robot.pose(), flange @ new_tcp, atol=1e-9)
    np.testing.assert_allclose(robot.true_tool2world(), true_before, atol=1e-9)


def test_unreachable_move_raises_without_moving():
    robot, ctx = make()
    t0 = ctx.clock.now()
    with pytest.raises(DeviceError, match="not reachable"):
        robot.move_to(pose_from_xyzwpr([3000, 0, 0, 180, 0, 0]))
    assert ctx.clock.now() == t0


# ---------------------------------------------------------------- jog


def test_jog_tip_on_point_puts_the_true_tip_on_the_point():
    robot, ctx = make(seed=4)
    t0 = ctx.clock.now()
    point = (250.0, 320.0, 180.0)
    robot.jog(
        JogTarget(
            kind="tip_on_point", description="A", point_uframe=point, wpr_deg=(180.0, 0.0, 30.0)
        )
    )
    assert ctx.clock.now() - t0 == pytest.approx(robot.config.jog_s)
    true = robot.true_tool2uframe()
    np.testing.assert_allclose(true[:3, 3], point, atol=1e-6)
    np.testing.assert_allclose(true[:3, :3], wpr_to_matrix(180.0, 0.0, 30.0), atol=1e-9)
    # the controller reports the nominal FK there, which is off by the robot's errors
    q = robot.joints()
    uf = robot.uframe2world
    np.testing.assert_allclose(
        robot.pose(), invert(uf) @ m20ia_flange_pose(q) @ robot.tcp, atol=1e-6
    )
    assert 0.2 < np.linalg.norm(robot.pose()[:3, 3] - point) < 6.0


def test_jog_keeps_the_orientation_when_none_is_given():
    robot, _ = make()
    R = robot.pose()[:3, :3].copy()
    robot.jog(JogTarget(kind="tip_on_point", description="B", point_uframe=(300.0, 250.0, 200.0)))
    np.testing.assert_allclose(robot.true_tool2uframe()[:3, :3], R, atol=1e-9)


def test_jog_hole_approach_needs_the_world():
    robot, _ = make()
    target = JogTarget(
        kind="hole_approach", description="H1", part="cube", hole="H1", standoff_mm=20.0
    )
    with pytest.raises(DeviceError, match="approach2world"):
        robot.jog(target)
    approach = pose_from_xyzwpr([1100.0, 0.0, -179.2, 180.0, 0.0, 0.0])
    calls = []

    def approach2world(part, hole, standoff):
        calls.append((part, hole, standoff))
        return approach

    robot.world.approach2world = approach2world
    robot.jog(target)
    assert calls == [("cube", "H1", 20.0)]
    np.testing.assert_allclose(robot.true_tool2world(), approach, atol=1e-6)
    with pytest.raises(DeviceError, match="unknown jog target"):
        robot.jog(JogTarget(kind="dance", description="?"))


# ---------------------------------------------------------------- cost


def test_true_pose_queries_are_cheap():
    robot, ctx = tracking_at_cube()
    n = 300
    t = time.perf_counter()
    for i in range(n):
        robot.apply(Correction(0.05, -0.02, 0.01, 0.001, 0.0, -0.002) if i % 2 else Correction())
        ctx.clock.sleep(1 / 29)
        robot.true_tool2world()
    per_frame = (time.perf_counter() - t) / n
    assert per_frame < 2e-3  # ~0.2 ms measured; leaves room for slow CI machines
    w, p, _ = matrix_to_wpr(robot.pose()[:3, :3])
    assert abs(abs(w) - 180) < 5 and abs(p) < 5
