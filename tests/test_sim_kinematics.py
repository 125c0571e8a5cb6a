"""M-20iA kinematics of the simulated robot: FK, θ mapping, IK, Jacobian, error model."""

from __future__ import annotations

import math
import subprocess
import sys

import numpy as np
import pytest
from dpc_sim.kinematics import (
    M20IA_JOINT_LIMITS_DEG,
    KinematicErrors,
    M20iAKinematics,
    UnreachableError,
    flange_xyzwpr,
    m20ia_flange_pose,
    nominal_m20ia,
    position_error_stats,
    work_area_joints,
)

from dpc.errors import DeviceError
from dpc.spatial import matrix_to_wpr, pose_from_xyzwpr

# ---------------------------------------------------------------- independent references


def _dh_link(a: float, alpha_deg: float, d: float, theta: float) -> np.ndarray:
    """Thesis eq. 4.6 written out."""
    al = math.radians(alpha_deg)
    ct, st, ca, sa = math.cos(theta), math.sin(theta), math.cos(al), math.sin(al)
    return np.array(
        [
            [ct, -st, 0.0, a],
            [st * ca, ct * ca, -sa, -sa * d],
            [st * sa, ct * sa, ca, ca * d],
            [0.0, 0.0, 0.0, 1.0],
        ]
    )


TABLE_4_1 = [(0, 0, 525), (150, -90, 0), (790, 0, 0), (250, -90, 835), (0, 90, 0), (0, -90, 100)]


def _fk_eq46(joints_deg: np.ndarray) -> np.ndarray:
    """Eq. 4.7 chain product, θ from the Fanuc joints, world = frame 0 raised by 525 mm."""
    j = np.radians(joints_deg)
    theta = [j[0], j[1] - math.pi / 2, -(j[1] + j[2]), -j[3], -j[4], -j[5]]
    T = np.eye(4)
    T[2, 3] = -525.0
    for (a, alpha, d), th in zip(TABLE_4_1, theta, strict=True):
        T = T @ _dh_link(a, alpha, d, th)
    return T


def _axis_rot(axis: np.ndarray, angle: float) -> np.ndarray:
    k = np.asarray(axis, dtype=float)
    K = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
    R = np.eye(4)
    R[:3, :3] = np.eye(3) + math.sin(angle) * K + (1 - math.cos(angle)) * K @ K
    return R


def _trans(x: float, y: float, z: float) -> np.ndarray:
    T = np.eye(4)
    T[:3, 3] = (x, y, z)
    return T


def _fk_axes(joints_deg: np.ndarray) -> np.ndarray:
    """A second, D-H-free model from the public M-20iA geometry: joint offsets from the
    previous joint (mm) and axis directions at zero (J1 +Z; J2 +Y; J3 −Y, turning by
    J2 + J3 relative to the upper arm since Fanuc's J3 is measured from the horizontal;
    J4 −X; J5 −Y; J6 −X), the flange Z along +X and X along +Z at zero."""
    j = np.radians(joints_deg)
    T = np.eye(4)
    T = T @ _axis_rot([0, 0, 1], j[0])
    T = T @ _trans(150, 0, 0) @ _axis_rot([0, 1, 0], j[1])
    T = T @ _trans(0, 0, 790) @ _axis_rot([0, -1, 0], j[1] + j[2])
    T = T @ _trans(0, 0, 250) @ _axis_rot([-1, 0, 0], j[3])
    T = T @ _trans(835, 0, 0) @ _axis_rot([0, -1, 0], j[4])
    T = T @ _trans(100, 0, 0) @ _axis_rot([-1, 0, 0], j[5])
    flange = np.eye(4)
    flange[:3, :3] = np.array([[0, 0, 1], [0, -1, 0], [1, 0, 0]], dtype=float)
    return T @ flange


ELBOW_STRETCH_DEG = math.degrees(math.atan2(835, 250))  # forearm offset angle, 73.3°


def _random_joints(rng: np.random.Generator, n: int) -> np.ndarray:
    """Joints inside the limits, away from the wrist (J5 = 0), elbow (upper arm and
    wrist centre aligned: J2 + J3 = −106.7° or 73.3°) and shoulder (wrist centre on the
    J1 axis) singularities, where IK solutions merge."""
    lo = np.array([-150, -60, -80, -180, -120, -250], dtype=float)
    hi = np.array([150, 90, 60, 180, 120, 250], dtype=float)
    out = []
    while len(out) < n:
        q = rng.uniform(lo, hi)
        s = q[1] + q[2]
        elbow = min(abs(s + 180 - ELBOW_STRETCH_DEG), abs(s - ELBOW_STRETCH_DEG))
        wrist = nominal_m20ia().frames2world(q)[3][:3, 3]
        if abs(q[4]) > 10 and elbow > 15 and math.hypot(wrist[0], wrist[1]) > 200:
            out.append(q)
    return np.array(out)


# ---------------------------------------------------------------- forward kinematics


def test_fk_at_zero_matches_the_hand_value():
    T = m20ia_flange_pose([0, 0, 0, 0, 0, 0])
    np.testing.assert_allclose(T[:3, 3], [1085.0, 0.0, 1040.0], atol=1e-9)
    np.testing.assert_allclose(T[:3, 2], [1, 0, 0], atol=1e-12)  # faceplate along +X
    np.testing.assert_allclose(T[:3, 0], [0, 0, 1], atol=1e-12)  # flange X up
    np.testing.assert_allclose(T[:3, 1], [0, -1, 0], atol=1e-12)


def test_home_pose_points_the_tool_down():
    x = flange_xyzwpr([0, 0, 0, 0, -90, 0])
    np.testing.assert_allclose(x[:3], [985.0, 0.0, 940.0], atol=1e-9)
    assert abs(abs(x[3]) - 180.0) < 1e-9 and abs(x[4]) < 1e-9 and abs(x[5]) < 1e-9


def test_fk_matches_eq_4_6_chain_product():
    rng = np.random.default_rng(0)
    for q in _random_joints(rng, 50):
        np.testing.assert_allclose(m20ia_flange_pose(q), _fk_eq46(q), atol=1e-9)


def test_theta_mapping_agrees_with_the_axis_model():
    rng = np.random.default_rng(1)
    for q in _random_joints(rng, 50):
        np.testing.assert_allclose(m20ia_flange_pose(q), _fk_axes(q), atol=1e-9)


@pytest.mark.parametrize(
    ("joint", "axis", "sign"),
    [(0, 1, +1), (1, 0, +1), (2, 2, +1)],
    ids=["J1+ turns toward +Y", "J2+ leans forward", "J3+ raises the forearm"],
)
def test_joint_directions(joint, axis, sign):
    q = np.array([0.0, 0.0, 0.0, 0.0, -90.0, 0.0])
    p0 = m20ia_flange_pose(q)[:3, 3]
    q[joint] += 5.0
    p1 = m20ia_flange_pose(q)[:3, 3]
    assert sign * (p1[axis] - p0[axis]) > 10.0


def test_j3_is_measured_from_the_horizontal():
    # J2 alone tilts the upper arm; the forearm (J3 → wrist) stays level
    kin = nominal_m20ia()
    for j2 in (-40.0, 0.0, 30.0, 70.0):
        f = kin.frames2world([0, j2, 0, 0, 0, 0])
        np.testing.assert_allclose(f[3][:3, 3] - f[2][:3, 3], [835, 0, 250], atol=1e-9)


def test_jacobian_matches_finite_differences():
    kin = nominal_m20ia()
    q = np.array([20.0, 30.0, -15.0, 40.0, -50.0, 60.0])
    J = kin.jacobian(q)
    h = 1e-6
    T0 = kin.flange2world(q)
    for i in range(6):
        dq = np.zeros(6)
        dq[i] = math.degrees(h)
        T1 = kin.flange2world(q + dq)
        np.testing.assert_allclose((T1[:3, 3] - T0[:3, 3]) / h, J[:3, i], atol=1e-3)
        dR = T1[:3, :3] @ T0[:3, :3].T
        w = np.array([dR[2, 1] - dR[1, 2], dR[0, 2] - dR[2, 0], dR[1, 0] - dR[0, 1]]) / (2 * h)
        np.testing.assert_allclose(w, J[3:, i], atol=1e-5)


# ---------------------------------------------------------------- inverse kinematics


def _pose_err(A: np.ndarray, B: np.ndarray) -> tuple[float, float]:
    dR = A[:3, :3].T @ B[:3, :3]
    ang = math.acos(max(-1.0, min(1.0, (np.trace(dR) - 1) / 2)))
    return float(np.linalg.norm(A[:3, 3] - B[:3, 3])), ang


def test_ik_round_trip_from_nearby_seeds():
    kin = nominal_m20ia()
    rng = np.random.default_rng(2)
    for q in _random_joints(rng, 60):
        T = kin.flange2world(q)
        seed = q + rng.normal(0.0, 2.0, 6)
        sol = kin.ik(T, seed, max_iter=8)
        dp, da = _pose_err(kin.flange2world(sol), T)
        assert dp < 1e-6 and da < 1e-7
        np.testing.assert_allclose(sol, q, atol=1e-5)


def test_ik_reaches_far_targets_by_continuation():
    kin = nominal_m20ia()
    target = pose_from_xyzwpr([1100, 300, -150, 180, 0, 30])
    sol = kin.ik(target, [0, 0, 0, 0, -90, 0])
    dp, da = _pose_err(kin.flange2world(sol), target)
    assert dp < 1e-6 and da < 1e-7
    assert kin.within_limits(sol)


def test_ik_raises_when_unreachable():
    kin = nominal_m20ia()
    with pytest.raises(UnreachableError, match="not reachable") as info:
        kin.ik(pose_from_xyzwpr([3500, 0, 0, 180, 0, 0]), [0, 0, 0, 0, -90, 0])
    assert isinstance(info.value, DeviceError)


def test_ik_raises_beyond_a_joint_limit():
    kin = nominal_m20ia()
    q = np.array([175.0, 10.0, -10.0, 0.0, -80.0, 0.0])  # J1 beyond ±170
    with pytest.raises(UnreachableError, match=r"J1 = 175\.00°, beyond its limit"):
        kin.ik(kin.flange2world(q), q - [2, 0, 0, 0, 0, 0])


def test_joint_limits_table():
    assert M20IA_JOINT_LIMITS_DEG == (
        (-170, 170),
        (-100, 160),
        (-185, 273),
        (-200, 200),
        (-140, 140),
        (-270, 270),
    )


# ---------------------------------------------------------------- error model


def test_work_area_grid_covers_the_work_area():
    Q = work_area_joints()
    assert Q.shape == (54, 6)
    P = np.array([m20ia_flange_pose(q)[:3, 3] for q in Q])
    for axis, (lo, hi) in enumerate([(800, 1300), (-400, 400), (-500, 0)]):
        assert P[:, axis].min() == pytest.approx(lo, abs=1e-5)
        assert P[:, axis].max() == pytest.approx(hi, abs=1e-5)
    down = [matrix_to_wpr(m20ia_flange_pose(q)[:3, :3]) for q in Q[:27]]
    assert all(abs(abs(w) - 180) < 1e-6 and abs(p) < 1e-6 for w, p, _ in down)


@pytest.mark.parametrize("seed", range(6))
def test_error_model_gives_1_to_3_mm(seed):
    err = KinematicErrors.sample(np.random.default_rng(seed), 2.0)
    assert err.stats is not None
    assert 1.0 <= err.stats.mean_mm <= 3.0
    assert err.stats.max_mm < 5.0
    # recompute independently of the stats helper
    true = err.true_kinematics()
    e = [
        np.linalg.norm(true.flange2world(q)[:3, 3] - _fk_eq46(q)[:3, 3]) for q in work_area_joints()
    ]
    assert np.mean(e) == pytest.approx(err.stats.mean_mm, rel=1e-9)
    # every kind of error is present
    for v in (err.da_mm, err.dalpha_deg, err.dd_mm, err.dzero_deg):
        assert np.all(v != 0)


def test_error_model_is_deterministic_and_scales():
    a = KinematicErrors.sample(np.random.default_rng(7), 2.0)
    b = KinematicErrors.sample(np.random.default_rng(7), 2.0)
    c = KinematicErrors.sample(np.random.default_rng(8), 2.0)
    assert a.as_dict() == b.as_dict()
    assert a.as_dict() != c.as_dict()
    zero = KinematicErrors.sample(np.random.default_rng(7), 0.0)
    assert zero.stats.max_mm == 0.0
    small = KinematicErrors.sample(np.random.default_rng(7), 0.5)
    assert small.stats.mean_mm == pytest.approx(0.5, rel=1e-3)


def test_true_robot_with_zero_offsets_only():
    kin = M20iAKinematics(joint_zero_offsets_deg=[0.01, 0, 0, 0, 0, 0])
    q = work_area_joints()[0]
    stats = position_error_stats(kin, np.array([q]))
    r = math.hypot(*m20ia_flange_pose(q)[:2, 3])
    assert stats.mean_mm == pytest.approx(r * math.radians(0.01), rel=1e-6)


def test_modules_import_without_pinocchio_where_they_must():
    code = (
        "import sys, dpc, dpc_sim.world, dpc_sim.robot;"
        "assert 'pinocchio' not in sys.modules, 'pinocchio imported'"
    )
    subprocess.run([sys.executable, "-c", code], check=True)
