"""Teaching functions of dpc.frames: exact recovery, noise, reported residuals, errors."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation

from dpc import frames, spatial
from dpc.part import frame_from_z

fast = settings(max_examples=30, deadline=None)
seeds = st.integers(0, 2**32 - 1)


def random_transform(rng: np.random.Generator, scale_mm: float = 1000.0) -> np.ndarray:
    R = Rotation.random(random_state=rng).as_matrix()
    return spatial.make_transform(R, rng.uniform(-scale_mm, scale_mm, 3))


def rotation_gap_deg(A: np.ndarray, B: np.ndarray) -> float:
    return math.degrees(Rotation.from_matrix(A @ B.T).magnitude())


def apply(T: np.ndarray, p: np.ndarray) -> np.ndarray:
    return T[:3, :3] @ p + T[:3, 3]


# --------------------------------------------------------------------------- user frame


@fast
@given(seeds, st.floats(20.0, 800.0), st.floats(20.0, 800.0))
def test_uframe_exact_recovery(seed: int, ba: float, bc: float) -> None:
    truth = random_transform(np.random.default_rng(seed))
    a = apply(truth, np.array([ba, 0.0, 0.0]))
    b = apply(truth, np.zeros(3))
    c = apply(truth, np.array([0.0, bc, 0.0]))
    res = frames.uframe_from_points(a, b, c)
    np.testing.assert_allclose(res.uframe2sensor, truth, atol=1e-9)
    assert math.isclose(res.angle_deg, 90.0, abs_tol=1e-9)
    assert math.isclose(res.orthogonality_error_deg, 0.0, abs_tol=1e-9)
    assert math.isclose(res.ba_mm, ba) and math.isclose(res.bc_mm, bc)


@fast
@given(seeds, st.floats(5.0, 175.0))
def test_uframe_non_orthogonal_c_keeps_x_and_the_plane(seed: int, angle_deg: float) -> None:
    truth = random_transform(np.random.default_rng(seed))
    th = math.radians(angle_deg)
    a = apply(truth, np.array([300.0, 0.0, 0.0]))
    b = apply(truth, np.zeros(3))
    c = apply(truth, 200.0 * np.array([math.cos(th), math.sin(th), 0.0]))
    res = frames.uframe_from_points(a, b, c)
    # X along BA exactly, Y re-made orthogonal in the ABC plane: the true frame again.
    np.testing.assert_allclose(res.uframe2sensor, truth, atol=1e-8)
    assert math.isclose(res.angle_deg, angle_deg, abs_tol=1e-9)
    assert math.isclose(res.orthogonality_error_deg, angle_deg - 90.0, abs_tol=1e-9)
    spatial.check_transform(res.uframe2sensor, tol=1e-12)


def test_uframe_reports_the_thesis_angle() -> None:
    th = math.radians(89.983)  # Fig. 5.17
    a, b = np.array([1500.0, 200.0, 30.0]), np.array([1200.0, 200.0, 30.0])
    c = b + 250.0 * np.array([math.cos(th), math.sin(th), 0.0])
    res = frames.uframe_from_points(a, b, c)
    assert math.isclose(res.angle_deg, 89.983, abs_tol=1e-9)
    assert math.isclose(res.orthogonality_error_deg, -0.017, abs_tol=1e-9)
    np.testing.assert_allclose(res.uframe2sensor[:3, :3], np.eye(3), atol=1e-12)
    np.testing.assert_allclose(res.uframe2sensor[:3, 3], b)


def test_uframe_noisy_points_give_small_errors() -> None:
    rng = np.random.default_rng(7)
    truth = random_transform(rng)
    sigma = 0.02  # mm, about the C-Track noise
    worst = 0.0
    for _ in range(50):
        a = apply(truth, np.array([400.0, 0.0, 0.0])) + rng.normal(0, sigma, 3)
        b = apply(truth, np.zeros(3)) + rng.normal(0, sigma, 3)
        c = apply(truth, np.array([0.0, 400.0, 0.0])) + rng.normal(0, sigma, 3)
        res = frames.uframe_from_points(a, b, c)
        worst = max(worst, rotation_gap_deg(res.uframe2sensor[:3, :3], truth[:3, :3]))
        assert abs(res.orthogonality_error_deg) < 0.02
        assert np.linalg.norm(res.uframe2sensor[:3, 3] - truth[:3, 3]) < 6 * sigma
    assert worst < 0.03  # ~ atan(σ√2 / 400 mm) ≈ 0.004°, with margin


@pytest.mark.parametrize(
    ("a", "b", "c", "message"),
    [
        ((0, 0, 0), (0, 0, 0), (0, 100, 0), "A and B coincide"),
        ((100, 0, 0), (0, 0, 0), (0, 0, 0), "B and C coincide"),
        ((100, 0, 0), (0, 0, 0), (100, 0, 0), "A and C coincide"),
        ((100, 0, 0), (0, 0, 0), (250, 0, 0), "collinear"),
        ((100, 0, 0), (0, 0, 0), (-250, 1e-3, 0), "collinear"),
        ((100, 0, 0), (0, 0, 0), (300, 2, 0), "collinear"),  # 0.38°, below 1°
        ((100, 0, np.nan), (0, 0, 0), (0, 100, 0), "A: contains NaN"),
        ((100, 0, 0), (0, np.inf, 0), (0, 100, 0), "B: contains NaN or infinity"),
        ((100, 0), (0, 0, 0), (0, 100, 0), "A: expected 3 coordinates"),
    ],
)
def test_uframe_degenerate_input(a: tuple, b: tuple, c: tuple, message: str) -> None:
    with pytest.raises(ValueError, match=message):
        frames.uframe_from_points(a, b, c)


# --------------------------------------------------------------------------- TCP


def tcp_poses(
    rng: np.random.Generator, tcp: np.ndarray, point: np.ndarray, n: int, tilt_deg: float
) -> np.ndarray:
    """n flange poses around a tool-down orientation, each putting the tool tip ``tcp``
    (flange frame) on ``point`` (base). Pose i is tilted by 50–100 % of ``tilt_deg``
    about axis i mod 3 of a random orthonormal basis (sign alternating every 3 poses),
    so any 3 consecutive poses spread over three different axes."""
    down = Rotation.from_euler("xyz", [180.0, 0.0, rng.uniform(-180, 180)], degrees=True)
    axes = Rotation.random(random_state=rng).as_matrix()
    poses = []
    for i in range(n):
        sign = 1.0 if (i // 3) % 2 == 0 else -1.0
        tilt = sign * math.radians(rng.uniform(0.5, 1.0) * tilt_deg)
        R = (Rotation.from_rotvec(axes[:, i % 3] * tilt) * down).as_matrix()
        poses.append(spatial.make_transform(R, point - R @ tcp))
    return np.array(poses)


@fast
@given(seeds, st.integers(3, 12))
def test_tcp_exact_recovery(seed: int, n: int) -> None:
    rng = np.random.default_rng(seed)
    tcp = rng.uniform(-100, 100, 3) + np.array([0.0, 0.0, 200.0])
    point = rng.uniform(-800, 800, 3)
    res = frames.tcp_from_flange_poses(tcp_poses(rng, tcp, point, n, tilt_deg=40.0))
    np.testing.assert_allclose(res.tool2flange[:3, 3], tcp, atol=1e-6)
    np.testing.assert_array_equal(res.tool2flange[:3, :3], np.eye(3))
    np.testing.assert_allclose(res.point_base, point, atol=1e-6)
    assert res.residuals_mm.shape == (n,)
    assert res.rms_mm < 1e-6
    assert res.spread_deg > 5.0 and math.isfinite(res.condition) and res.condition >= 1.0


def test_tcp_classic_three_points() -> None:
    # Three tool-down poses tilted by 30° about X and about Y, like a pendant three-point teach.
    tcp = np.array([5.0, -3.0, 180.0])
    point = np.array([900.0, 100.0, -300.0])
    down = Rotation.from_euler("x", 180, degrees=True)
    rots = [
        down,
        Rotation.from_euler("x", 30, degrees=True) * down,
        Rotation.from_euler("y", 30, degrees=True) * down,
    ]
    poses = [spatial.make_transform(r.as_matrix(), point - r.as_matrix() @ tcp) for r in rots]
    res = frames.tcp_from_flange_poses(poses)
    np.testing.assert_allclose(res.tool2flange[:3, 3], tcp, atol=1e-9)
    np.testing.assert_allclose(res.point_base, point, atol=1e-9)
    assert 10.0 < res.spread_deg < 30.0


def test_tcp_noisy_touches_give_small_residuals() -> None:
    rng = np.random.default_rng(3)
    tcp = np.array([12.0, -4.0, 210.0])
    point = np.array([850.0, -120.0, 40.0])
    poses = tcp_poses(rng, tcp, point, 8, tilt_deg=45.0)
    sigma = 0.05  # mm: robot repeatability + touch error
    poses[:, :3, 3] += rng.normal(0.0, sigma, (8, 3))
    res = frames.tcp_from_flange_poses(poses)
    assert 0.01 < res.rms_mm < 4 * sigma
    assert np.all(res.residuals_mm < 6 * sigma)
    bound = 6 * sigma / (math.sqrt(8) * math.sin(math.radians(res.spread_deg) / 2))
    assert np.linalg.norm(res.tool2flange[:3, 3] - tcp) < bound
    assert np.linalg.norm(res.point_base - point) < bound


def test_tcp_rejects_too_similar_orientations() -> None:
    rng = np.random.default_rng(1)
    poses = tcp_poses(rng, np.array([0.0, 0.0, 200.0]), np.zeros(3), 5, tilt_deg=2.0)
    with pytest.raises(ValueError, match=r"too similar to determine the TCP \(effective spread"):
        frames.tcp_from_flange_poses(poses)


def test_tcp_rejects_rotations_about_one_axis_only() -> None:
    # Rotating about the tool axis alone never reveals the TCP's position along it.
    tcp, point = np.array([0.0, 10.0, 150.0]), np.array([500.0, 0.0, 0.0])
    poses = []
    for deg in (0.0, 60.0, 120.0, 200.0):
        R = Rotation.from_euler("z", deg, degrees=True).as_matrix()
        poses.append(spatial.make_transform(R, point - R @ tcp))
    with pytest.raises(ValueError, match="at least two different axes"):
        frames.tcp_from_flange_poses(poses)


def test_tcp_input_errors() -> None:
    rng = np.random.default_rng(0)
    poses = tcp_poses(rng, np.array([0.0, 0.0, 100.0]), np.zeros(3), 4, tilt_deg=40.0)
    with pytest.raises(ValueError, match=r"at least 3 flange poses.*got 2"):
        frames.tcp_from_flange_poses(poses[:2])
    bad = poses.copy()
    bad[2, :3, :3] *= 1.1
    with pytest.raises(ValueError, match=r"flange2base\[2\]: rotation part is not orthonormal"):
        frames.tcp_from_flange_poses(bad)
    with pytest.raises(ValueError, match="sequence of 4×4"):
        frames.tcp_from_flange_poses(np.zeros((4, 3, 3)))


# --------------------------------------------------------------------------- approach pose


@fast
@given(seeds)
def test_approach_round_trip_and_tracking(seed: int) -> None:
    rng = np.random.default_rng(seed)
    tool2sensor, part2sensor = random_transform(rng), random_transform(rng)
    approach2part = frames.approach_from_measurement(tool2sensor, part2sensor)
    np.testing.assert_allclose(approach2part, spatial.invert(part2sensor) @ tool2sensor, atol=1e-9)
    np.testing.assert_allclose(
        frames.desired_from_approach(part2sensor, approach2part), tool2sensor, atol=1e-9
    )
    # The part moves: the desired pose follows it rigidly.
    motion = random_transform(rng, scale_mm=50.0)
    moved2sensor = motion @ part2sensor
    desired = frames.desired_from_approach(moved2sensor, approach2part)
    np.testing.assert_allclose(desired, motion @ tool2sensor, atol=1e-9)


def test_approach_rejects_non_rigid_input() -> None:
    with pytest.raises(ValueError, match="part2sensor: contains NaN"):
        frames.approach_from_measurement(np.eye(4), np.full((4, 4), np.nan))
    with pytest.raises(ValueError, match="approach2part: expected a 4×4"):
        frames.desired_from_approach(np.eye(4), np.eye(3))


# --------------------------------------------------------------------------- circle


def circle_points(
    rng: np.random.Generator,
    center: np.ndarray,
    normal: np.ndarray,
    radius: float,
    n: int,
    arc_deg: float,
) -> np.ndarray:
    R = frame_from_z(normal)
    phi = np.sort(rng.uniform(0.0, math.radians(arc_deg), n))
    local = np.column_stack([radius * np.cos(phi), radius * np.sin(phi), np.zeros(n)])
    return center + local @ R.T


@fast
@given(seeds, st.integers(4, 16), st.floats(3.0, 60.0), st.floats(60.0, 360.0))
def test_circle_exact_recovery(seed: int, n: int, radius: float, arc_deg: float) -> None:
    rng = np.random.default_rng(seed)
    center = rng.uniform(-500, 500, 3) + np.array([0.0, 0.0, 2500.0])  # in front of the tracker
    normal = rng.normal(size=3)
    normal /= np.linalg.norm(normal)
    pts = circle_points(rng, center, normal, radius, n, arc_deg)
    res = frames.circle_from_points(pts)
    np.testing.assert_allclose(res.center, center, atol=1e-6)
    assert math.isclose(res.radius_mm, radius, abs_tol=1e-6)
    expected_normal = normal if normal @ center > 0 else -normal
    np.testing.assert_allclose(res.normal, expected_normal, atol=1e-8)
    assert res.normal @ res.center > 0
    assert res.residuals_mm.shape == (n,)
    assert res.rms_mm < 1e-6 and res.planarity_mm < 1e-6


def test_circle_normal_points_away_from_the_sensor() -> None:
    # Hole on the face the sensor sees: points at z = 2000 mm, face normal towards the sensor is −Z.
    rng = np.random.default_rng(5)
    pts = circle_points(
        rng, np.array([100.0, -50.0, 2000.0]), np.array([0.0, 0.0, -1.0]), 7.874, 6, 360.0
    )
    res = frames.circle_from_points(pts)
    np.testing.assert_allclose(res.normal, [0.0, 0.0, 1.0], atol=1e-9)  # into the part
    assert math.isclose(res.radius_mm, 7.874, abs_tol=1e-9)


def test_circle_noisy_points() -> None:
    rng = np.random.default_rng(11)
    center, normal, radius = np.array([300.0, 200.0, 1800.0]), np.array([0.3, -0.2, 0.93]), 7.874
    normal /= np.linalg.norm(normal)
    sigma = 0.01
    pts = circle_points(rng, center, normal, radius, 12, 360.0) + rng.normal(0, sigma, (12, 3))
    res = frames.circle_from_points(pts)
    assert np.linalg.norm(res.center - center) < 0.02
    assert abs(res.radius_mm - radius) < 0.02
    assert 0.001 < res.rms_mm < 3 * sigma
    assert 0.001 < res.planarity_mm < 3 * sigma
    assert math.degrees(math.acos(min(1.0, res.normal @ normal))) < 0.5
    np.testing.assert_allclose(np.sqrt(np.mean(res.residuals_mm**2)), res.rms_mm, rtol=1e-12)


@pytest.mark.parametrize(
    ("points", "message"),
    [
        (np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0]]), "at least 4 probed points, got 3"),
        (np.ones((5, 3)) * 1000.0, "coincide"),
        (np.outer(np.arange(5.0), [1.0, 2.0, 3.0]) + 100.0, "collinear"),
        (np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [np.nan, 0, 0]]), "NaN"),
        (np.zeros((5, 2)), r"\(N, 3\)"),
    ],
)
def test_circle_degenerate_input(points: np.ndarray, message: str) -> None:
    with pytest.raises(ValueError, match=message):
        frames.circle_from_points(points)


# --------------------------------------------------------------------------- rigid fit


@fast
@given(seeds, st.integers(3, 12))
def test_rigid_fit_exact_recovery(seed: int, n: int) -> None:
    rng = np.random.default_rng(seed)
    truth = random_transform(rng)
    model = rng.uniform(-60.0, 60.0, (n, 3))
    measured = model @ truth[:3, :3].T + truth[:3, 3]
    res = frames.rigid_fit(model, measured)
    np.testing.assert_allclose(res.model2measured, truth, atol=1e-8)
    assert res.residuals_mm.shape == (n,) and res.rms_mm < 1e-8


def test_rigid_fit_noisy_and_degenerate() -> None:
    rng = np.random.default_rng(21)
    truth = random_transform(rng)
    model = rng.uniform(-60.0, 60.0, (8, 3))
    measured = model @ truth[:3, :3].T + truth[:3, 3] + rng.normal(0.0, 0.01, (8, 3))
    res = frames.rigid_fit(model, measured)
    assert 0.002 < res.rms_mm < 0.03
    assert np.linalg.norm(res.model2measured[:3, 3] - truth[:3, 3]) < 0.05
    line = np.outer(np.arange(4.0), [1.0, 0.0, 0.0])
    with pytest.raises(ValueError, match="collinear"):
        frames.rigid_fit(line, line)
    with pytest.raises(ValueError, match="at least 3 point pairs"):
        frames.rigid_fit(model[:2], measured[:2])
    with pytest.raises(ValueError, match="equal shape"):
        frames.rigid_fit(model, measured[:5])
