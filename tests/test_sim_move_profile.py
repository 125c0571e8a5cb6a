"""The simulated arm's gross-move time profile (`move_profile`): the cubic profile's
acceleration jumps at both ends and rings the structural mode; a jerk-limited
(minimum-jerk) move of the same duration, several periods of the mode long, ends with a
far smaller tail."""

from __future__ import annotations

import numpy as np
import pytest
from dpc_sim.robot import MOVE_PROFILES, SimRobot, SimRobotConfig
from dpc_sim.world import SimWorld

from dpc.clock import SimClock
from dpc.spatial import pose_from_xyzwpr

START = pose_from_xyzwpr([300.0, 300.0, 250.0, 180.0, 0.0, 0.0])
END = pose_from_xyzwpr([340.0, 270.0, 230.0, 180.0, 0.0, 0.0])  # 54 mm away


def tail_after_move(profile: str) -> tuple[float, float, np.ndarray]:
    """(move time, largest distance of the true tool from where it comes to rest from
    0.1 s to 0.6 s after the move, that rest position)."""
    clock = SimClock()
    robot = SimRobot(
        SimRobotConfig(
            kinematic_error_mm=0.0,
            repeatability_mm=0.0,
            settle_s=0.0,
            speed_mm_s=100.0,  # 0.54 s: five periods of the mode (a move of one period rings
            # either way — the jerk-limited profile then no less: its peak acceleration is the same)
            dynamics={"preset": "nominal", "backlash_mm": 0.0},
            move_profile=profile,
        ),
        SimWorld(clock=clock),
        np.random.default_rng(1),
    )
    robot.connect()
    robot.move_to(START)
    clock.sleep(3.0)
    t0 = clock.now()
    robot.move_to(END)
    moved_s = clock.now() - t0
    clock.sleep(0.1)  # the arm has arrived (dead time, servo lag); what rings on is the tail
    seen = []
    for _ in range(250):
        clock.sleep(0.002)
        seen.append(robot.true_tool2uframe()[:3, 3])
    clock.sleep(5.0)
    rest = robot.true_tool2uframe()[:3, 3]
    return moved_s, float(np.max(np.linalg.norm(np.array(seen) - rest, axis=1))), rest


def test_a_jerk_limited_move_leaves_a_smaller_tail_than_the_cubic_one():
    cubic_s, cubic_tail, cubic_end = tail_after_move("cubic")
    jerk_s, jerk_tail, jerk_end = tail_after_move("min_jerk")
    assert jerk_s == pytest.approx(cubic_s)  # the same duration rule
    assert cubic_tail > 0.05  # the cubic profile rings the 10 Hz mode beyond the band
    assert jerk_tail < 0.4 * cubic_tail  # measured: 0.138 → 0.032 mm
    np.testing.assert_allclose(jerk_end, cubic_end, atol=1e-4)


@pytest.mark.parametrize("name", sorted(MOVE_PROFILES))
def test_the_profiles_go_from_0_to_1_at_rest(name):
    f = MOVE_PROFILES[name]
    s = np.linspace(0.0, 1.0, 2001)
    y = np.array([f(float(v)) for v in s])
    assert y[0] == 0.0 and y[-1] == pytest.approx(1.0) and np.all(np.diff(y) >= 0)
    v = np.gradient(y, s)
    assert abs(v[1]) < 0.01 and abs(v[-2]) < 0.01  # at rest at both ends


def test_an_unknown_profile_is_a_config_error():
    with pytest.raises(ValueError, match="move_profile"):
        SimRobotConfig(move_profile="trapezoid")


@pytest.mark.parametrize("profile", sorted(MOVE_PROFILES))
def test_a_short_move_is_as_long_as_its_peak_acceleration_allows(profile):
    """25 mm at 500 mm/s would take 50 ms (a 6 g peak): the acceleration limit makes it
    √(k·25/5000) s, k the profile's peak acceleration; a 300 mm move stays speed-limited."""
    from dpc_sim.robot import PEAK_ACCEL

    clock = SimClock()
    cfg = SimRobotConfig(
        kinematic_error_mm=0.0, repeatability_mm=0.0, settle_s=0.0, move_profile=profile
    )
    robot = SimRobot(cfg, SimWorld(clock=clock), np.random.default_rng(1))
    robot.connect()
    robot.move_to(START)
    for dz, expected in (
        (25.0, np.sqrt(PEAK_ACCEL[profile] * 25.0 / cfg.accel_mm_s2)),
        (-300.0, 300.0 / cfg.speed_mm_s),
    ):
        t0 = clock.now()
        robot.move_tool(pose_from_xyzwpr([0.0, 0.0, dz, 0.0, 0.0, 0.0]))
        assert clock.now() - t0 == pytest.approx(expected, rel=0.02)
    s = np.linspace(0.0, 1.0, 20001)
    y = np.array([MOVE_PROFILES[profile](float(v)) for v in s])
    peak = np.abs(np.gradient(np.gradient(y, s), s))[50:-50].max()
    assert peak == pytest.approx(PEAK_ACCEL[profile], rel=0.01)
