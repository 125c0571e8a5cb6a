"""Property tests of dpc.spatial against scipy and against its own inverses."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation

from dpc import spatial
from dpc.records import Correction

fast = settings(max_examples=50, deadline=None)

angle = st.floats(-180.0, 180.0, allow_nan=False)
coord = st.floats(-2000.0, 2000.0, allow_nan=False)


@st.composite
def rotations(draw: st.DrawFn) -> np.ndarray:
    """Uniform-ish random rotation matrices (from a normalised random quaternion)."""
    q = np.array(draw(st.lists(st.floats(-1.0, 1.0), min_size=4, max_size=4)))
    if np.linalg.norm(q) < 0.1:
        q = np.array([0.3, -0.2, 0.5, 0.7])
    return Rotation.from_quat(q / np.linalg.norm(q)).as_matrix()


@st.composite
def transforms(draw: st.DrawFn) -> np.ndarray:
    t = [draw(coord) for _ in range(3)]
    return spatial.make_transform(draw(rotations()), t)


@st.composite
def small_corrections(draw: st.DrawFn) -> Correction:
    """Corrections away from gimbal lock and the ±180° seam, so W,P,R are unique."""
    lin = st.floats(-50.0, 50.0, allow_nan=False)
    ang = st.floats(-170.0, 170.0, allow_nan=False)
    return Correction(
        draw(lin), draw(lin), draw(lin), draw(ang), draw(st.floats(-80.0, 80.0)), draw(ang)
    )


def rotation_gap_deg(A: np.ndarray, B: np.ndarray) -> float:
    """Angle (deg) of the rotation between two rotation matrices."""
    return math.degrees(Rotation.from_matrix(A @ B.T).magnitude())


# --------------------------------------------------------------------------- W,P,R


@fast
@given(angle, angle, angle)
def test_wpr_to_matrix_matches_scipy_fixed_xyz(w: float, p: float, r: float) -> None:
    expected = Rotation.from_euler("xyz", [w, p, r], degrees=True).as_matrix()
    np.testing.assert_allclose(spatial.wpr_to_matrix(w, p, r), expected, atol=1e-12)


def test_wpr_is_rz_ry_rx() -> None:
    def rot(axis: str, deg: float) -> np.ndarray:
        return Rotation.from_euler(axis, deg, degrees=True).as_matrix()

    expected = rot("z", 30.0) @ rot("y", -20.0) @ rot("x", 170.0)
    np.testing.assert_allclose(spatial.wpr_to_matrix(170.0, -20.0, 30.0), expected, atol=1e-12)


@fast
@given(rotations())
def test_matrix_to_wpr_round_trip(R: np.ndarray) -> None:
    w, p, r = spatial.matrix_to_wpr(R)
    assert -90.0 <= p <= 90.0
    assert -180.0 <= w <= 180.0 and -180.0 <= r <= 180.0
    # Within ~1e-9 rad of gimbal lock W and R come from tiny matrix entries, so the
    # round trip loses digits (up to ~1e-7 rad with spatial's 1e-9 threshold).
    tol = 1e-5 if abs(abs(p) - 90.0) < 1e-3 else 1e-9
    assert rotation_gap_deg(spatial.wpr_to_matrix(w, p, r), R) < tol


@fast
@given(angle, angle)
def test_matrix_to_wpr_round_trip_wpr_away_from_gimbal(w: float, r: float) -> None:
    w = float(np.clip(w, -179.0, 179.0))
    r = float(np.clip(r, -179.0, 179.0))
    for p in (-89.0, -45.0, 0.0, 33.0, 89.0):
        got = spatial.matrix_to_wpr(spatial.wpr_to_matrix(w, p, r))
        np.testing.assert_allclose(got, (w, p, r), atol=1e-9)


@fast
@given(angle, angle, st.sampled_from([90.0, -90.0]))
def test_matrix_to_wpr_exact_gimbal_lock(w: float, r: float, p: float) -> None:
    R = spatial.wpr_to_matrix(w, p, r)
    w2, p2, r2 = spatial.matrix_to_wpr(R)
    assert p2 == p  # exactly ±90
    assert r2 == 0.0  # eq. 3.35: R is set to 0, W carries the rotation
    assert rotation_gap_deg(spatial.wpr_to_matrix(w2, p2, r2), R) < 1e-9


@fast
@given(
    angle,
    angle,
    st.sampled_from([1.0, -1.0]),
    st.sampled_from([1e-12, 1e-9, 1e-7, 1e-6, 1e-4, 1e-2]),
)
def test_matrix_to_wpr_near_gimbal_lock_compares_rotations(
    w: float, r: float, sign: float, offset_deg: float
) -> None:
    R = spatial.wpr_to_matrix(w, sign * (90.0 - offset_deg), r)
    w2, p2, r2 = spatial.matrix_to_wpr(R)
    # The angles themselves are ill-conditioned here; the rotation must not be.
    assert rotation_gap_deg(spatial.wpr_to_matrix(w2, p2, r2), R) < 1e-5
    assert abs(abs(p2) - 90.0) <= offset_deg + 1e-9


@fast
@given(
    st.lists(st.floats(-1000.0, 1000.0), min_size=3, max_size=3),
    angle,
    st.floats(-89.0, 89.0),
    angle,
)
def test_pose_xyzwpr_round_trip(xyz: list[float], w: float, p: float, r: float) -> None:
    T = spatial.pose_from_xyzwpr([*xyz, w, p, r])
    back = spatial.xyzwpr_from_pose(T)
    np.testing.assert_allclose(back[:3], xyz)
    np.testing.assert_allclose(spatial.pose_from_xyzwpr(back), T, atol=1e-9)


# --------------------------------------------------------------------------- angle-axis


@fast
@given(rotations())
def test_angle_axis_matches_scipy_rotvec(R: np.ndarray) -> None:
    ang, axis = spatial.angle_axis(R)
    rotvec = Rotation.from_matrix(R).as_rotvec()
    assert 0.0 <= ang <= 180.0 + 1e-9  # at exactly 180° it can be 180.00000000000003
    assert math.isclose(np.linalg.norm(axis), 1.0, abs_tol=1e-12)
    _assert_same_rotvec(math.radians(ang) * axis, rotvec)
    np.testing.assert_allclose(spatial.matrix_from_angle_axis(ang, axis), R, atol=1e-12)


def _assert_same_rotvec(got: np.ndarray, expected: np.ndarray) -> None:
    """Equal rotation vectors; at a half turn ``v`` and ``−v`` are the same rotation."""
    if abs(np.linalg.norm(expected) - math.pi) < 1e-9:
        got = got if np.dot(got, expected) >= 0 else -got
    np.testing.assert_allclose(got, expected, atol=1e-9)


@given(
    st.lists(st.floats(-1.0, 1.0), min_size=3, max_size=3).filter(
        lambda v: np.linalg.norm(v) > 0.1
    ),
    st.sampled_from([1e-10, 1e-6, 1e-3, 0.05]),
)
@fast
def test_angle_axis_near_zero(axis: list[float], ang: float) -> None:
    k = np.asarray(axis) / np.linalg.norm(axis)
    R = Rotation.from_rotvec(k * math.radians(ang)).as_matrix()
    got_angle, got_axis = spatial.angle_axis(R)
    assert math.isclose(got_angle, ang, rel_tol=1e-6, abs_tol=1e-12)
    if ang >= 1e-6:
        np.testing.assert_allclose(got_axis, k, atol=1e-6)


def test_angle_axis_of_identity() -> None:
    ang, axis = spatial.angle_axis(np.eye(3))
    assert ang == 0.0
    np.testing.assert_array_equal(axis, [0.0, 0.0, 1.0])


@fast
@given(
    st.lists(st.floats(-1.0, 1.0), min_size=3, max_size=3).filter(
        lambda v: np.linalg.norm(v) > 0.1
    ),
    st.sampled_from([179.0, 179.9, 179.9999, 179.9999999]),
)
def test_angle_axis_near_180(axis: list[float], ang: float) -> None:
    k = np.asarray(axis) / np.linalg.norm(axis)
    R = Rotation.from_rotvec(k * math.radians(ang)).as_matrix()
    got_angle, got_axis = spatial.angle_axis(R)
    rotvec = Rotation.from_matrix(R).as_rotvec()
    np.testing.assert_allclose(math.radians(got_angle) * got_axis, rotvec, atol=1e-12)
    assert math.isclose(got_angle, ang, abs_tol=1e-6)
    # Near 180° the axis must still be accurate (eq. 5.8 divides by sin θ ≈ 0).
    np.testing.assert_allclose(got_axis, k, atol=1e-6)


def test_angle_axis_at_180_axis_up_to_sign() -> None:
    k = np.array([1.0, 2.0, -2.0]) / 3.0
    R = Rotation.from_rotvec(k * math.pi).as_matrix()
    ang, axis = spatial.angle_axis(R)
    assert math.isclose(ang, 180.0, abs_tol=1e-9)
    assert min(np.linalg.norm(axis - k), np.linalg.norm(axis + k)) < 1e-9


def test_matrix_from_angle_axis_rejects_zero_axis() -> None:
    with pytest.raises(ValueError, match="zero vector"):
        spatial.matrix_from_angle_axis(10.0, [0.0, 0.0, 0.0])


# --------------------------------------------------------------------------- transforms


@fast
@given(transforms())
def test_invert(T: np.ndarray) -> None:
    np.testing.assert_allclose(T @ spatial.invert(T), np.eye(4), atol=1e-9)
    np.testing.assert_allclose(spatial.invert(T), np.linalg.inv(T), atol=1e-9)


@fast
@given(transforms())
def test_check_transform_accepts_rigid(T: np.ndarray) -> None:
    out = spatial.check_transform(T.tolist(), "T")
    assert out.dtype == float
    np.testing.assert_array_equal(out, T)


def _bad_transforms() -> list[tuple[object, str]]:
    nan = np.eye(4)
    nan[0, 3] = np.nan
    row = np.eye(4)
    row[3, 0] = 1.0
    scaled = np.eye(4)
    scaled[:3, :3] *= 1.01
    mirror = np.diag([1.0, 1.0, -1.0, 1.0])
    shear = np.eye(4)
    shear[0, 1] = 0.1
    return [
        (np.eye(3), "4×4"),
        (np.zeros((4, 3)), "4×4"),
        (nan, "NaN"),
        (row, "last row"),
        (scaled, "orthonormal"),
        (mirror, "det"),
        (shear, "orthonormal"),
    ]


@pytest.mark.parametrize(("bad", "message"), _bad_transforms())
def test_check_transform_rejects_bad_input(bad: object, message: str) -> None:
    with pytest.raises(ValueError, match=message) as info:
        spatial.check_transform(bad, "part2sensor")
    assert str(info.value).startswith("part2sensor:")


# --------------------------------------------------------------------------- uframe error


@fast
@given(transforms(), transforms())
def test_uframe_error_zero_for_equal_poses(
    tool2sensor: np.ndarray, uframe2sensor: np.ndarray
) -> None:
    err = spatial.uframe_error(tool2sensor, tool2sensor.copy(), uframe2sensor)
    np.testing.assert_allclose(err.as_array(), np.zeros(6), atol=1e-9)


@fast
@given(transforms(), transforms(), transforms(), st.lists(coord, min_size=3, max_size=3))
def test_uframe_error_ignores_uframe_translation(
    tool2sensor: np.ndarray,
    desired2sensor: np.ndarray,
    uframe2sensor: np.ndarray,
    shift: list[float],
) -> None:
    moved = uframe2sensor.copy()
    moved[:3, 3] += shift
    a = spatial.uframe_error(tool2sensor, desired2sensor, uframe2sensor)
    b = spatial.uframe_error(tool2sensor, desired2sensor, moved)
    np.testing.assert_allclose(a.as_array()[:3], b.as_array()[:3], atol=1e-9)
    assert rotation_gap_deg(spatial.wpr_to_matrix(*a[3:]), spatial.wpr_to_matrix(*b[3:])) < 1e-9


@fast
@given(transforms(), transforms(), transforms())
def test_uframe_error_position_is_rotated_difference(
    tool2sensor: np.ndarray, desired2sensor: np.ndarray, uframe2sensor: np.ndarray
) -> None:
    err = spatial.uframe_error(tool2sensor, desired2sensor, uframe2sensor)
    expected = uframe2sensor[:3, :3].T @ (desired2sensor[:3, 3] - tool2sensor[:3, 3])
    np.testing.assert_allclose(err.as_array()[:3], expected, atol=1e-9)


@fast
@given(transforms(), transforms(), transforms())
def test_applying_the_uframe_error_reaches_the_desired_pose(
    tool2sensor: np.ndarray, desired2sensor: np.ndarray, uframe2sensor: np.ndarray
) -> None:
    err = spatial.uframe_error(tool2sensor, desired2sensor, uframe2sensor)
    sensor2uframe = spatial.invert(uframe2sensor)
    tool2uframe = sensor2uframe @ tool2sensor
    desired2uframe = sensor2uframe @ desired2sensor
    reached = spatial.apply_correction(tool2uframe, Correction(*err))
    np.testing.assert_allclose(reached[:3, 3], desired2uframe[:3, 3], atol=1e-8)
    assert rotation_gap_deg(reached[:3, :3], desired2uframe[:3, :3]) < 1e-8


def test_uframe_error_hand_example() -> None:
    # uframe rotated 90° about Z in the sensor: sensor +X is uframe −Y.
    uframe2sensor = spatial.make_transform(spatial.wpr_to_matrix(0, 0, 90), (500.0, 0.0, 0.0))
    tool = spatial.make_transform(None, (100.0, 0.0, 0.0))
    desired = spatial.make_transform(spatial.wpr_to_matrix(0, 0, 2.0), (102.0, 0.0, 0.0))
    err = spatial.uframe_error(tool, desired, uframe2sensor)
    np.testing.assert_allclose(err.as_array(), [0.0, -2.0, 0.0, 0.0, 0.0, 2.0], atol=1e-12)


# --------------------------------------------------------------------------- corrections


@fast
@given(transforms(), transforms())
def test_correction_between_then_apply_reaches_goal(start: np.ndarray, goal: np.ndarray) -> None:
    c = spatial.correction_between(start, goal)
    reached = spatial.apply_correction(start, c)
    np.testing.assert_allclose(reached[:3, 3], goal[:3, 3], atol=1e-9)
    assert rotation_gap_deg(reached[:3, :3], goal[:3, :3]) < 1e-8


@fast
@given(transforms(), small_corrections())
def test_correction_between_inverts_apply_correction(start: np.ndarray, c: Correction) -> None:
    moved = spatial.apply_correction(start, c)
    np.testing.assert_allclose(
        spatial.correction_between(start, moved).as_array(), c.as_array(), atol=1e-7
    )


def test_apply_correction_rotates_about_the_tcp() -> None:
    start = spatial.make_transform(None, (10.0, 20.0, 30.0))
    moved = spatial.apply_correction(start, Correction(r=90.0))
    np.testing.assert_allclose(moved[:3, 3], start[:3, 3])
    np.testing.assert_allclose(moved[:3, :3], spatial.wpr_to_matrix(0, 0, 90), atol=1e-12)
    assert moved is not start and start[0, 0] == 1.0


# --------------------------------------------------------------------------- mean pose


@fast
@given(transforms(), st.integers(1, 12))
def test_mean_of_identical_poses_is_the_pose(T: np.ndarray, n: int) -> None:
    np.testing.assert_allclose(spatial.mean_pose([T] * n), T, atol=1e-9)


@fast
@given(
    transforms(),
    st.lists(
        st.tuples(
            st.lists(st.floats(-0.5, 0.5), min_size=3, max_size=3),
            st.lists(st.floats(-5.0, 5.0), min_size=3, max_size=3),
        ),
        min_size=1,
        max_size=5,
    ),
)
def test_mean_of_symmetric_perturbations_is_the_centre(
    centre: np.ndarray, perturbations: list[tuple[list[float], list[float]]]
) -> None:
    poses = []
    for rotvec, shift in perturbations:
        for sign in (1.0, -1.0):
            d = spatial.make_transform(
                Rotation.from_rotvec(sign * np.asarray(rotvec)).as_matrix(), None
            )
            T = centre @ d
            T[:3, 3] = centre[:3, 3] + sign * np.asarray(shift)
            poses.append(T)
    m = spatial.mean_pose(poses)
    np.testing.assert_allclose(m[:3, 3], centre[:3, 3], atol=1e-9)
    assert rotation_gap_deg(m[:3, :3], centre[:3, :3]) < 1e-8


def test_mean_pose_rejects_empty() -> None:
    with pytest.raises(ValueError, match="non-empty"):
        spatial.mean_pose(np.empty((0, 4, 4)))


# -- the SO(3) kernel against scipy ---------------------------------------------------

rotvecs = st.lists(st.floats(-3.1, 3.1, allow_nan=False), min_size=3, max_size=3)


@fast
@given(rotvecs)
def test_matrix_from_rotvec_matches_scipy(v: list[float]) -> None:
    expected = Rotation.from_rotvec(v).as_matrix()
    np.testing.assert_allclose(spatial.matrix_from_rotvec(v), expected, atol=1e-12)


@fast
@given(rotvecs, st.floats(1e-12, 1e-5))
def test_matrix_from_rotvec_series_near_zero(v: list[float], scale: float) -> None:
    w = np.asarray(v) * scale
    np.testing.assert_allclose(
        spatial.matrix_from_rotvec(w), Rotation.from_rotvec(w).as_matrix(), atol=1e-15
    )


@fast
@given(rotations())
def test_rotvec_from_matrix_matches_scipy(R: np.ndarray) -> None:
    _assert_same_rotvec(spatial.rotvec_from_matrix(R), Rotation.from_matrix(R).as_rotvec())


@fast
@given(rotations())
def test_quat_wxyz_is_scipy_scalar_last_rolled(R: np.ndarray) -> None:
    q = spatial.quat_wxyz_from_matrix(R)
    xyzw = Rotation.from_matrix(R).as_quat()
    xyzw = -xyzw if xyzw[3] < 0 else xyzw
    np.testing.assert_allclose(q, np.roll(xyzw, 1), atol=1e-9)
    np.testing.assert_allclose(spatial.matrix_from_quat_wxyz(q), R, atol=1e-12)
    np.testing.assert_allclose(
        spatial.matrix_from_quat_wxyz(2.5 * q), R, atol=1e-12
    )  # normalised first


def test_matrix_from_quat_rejects_zero() -> None:
    with pytest.raises(ValueError, match="zero quaternion"):
        spatial.matrix_from_quat_wxyz([0, 0, 0, 0])


@fast
@given(rotations())
def test_rotation_angle_matches_scipy_magnitude(R: np.ndarray) -> None:
    expected = math.degrees(Rotation.from_matrix(R).magnitude())
    assert spatial.rotation_angle_deg(R) == pytest.approx(expected, abs=1e-9)


@pytest.mark.parametrize("angle_deg", [1e-7, 1e-4, 179.9999, 180.0])
def test_rotation_angle_accurate_where_acos_is_not(angle_deg: float) -> None:
    R = Rotation.from_rotvec(np.radians(angle_deg) * np.array([0.6, 0.0, 0.8])).as_matrix()
    assert spatial.rotation_angle_deg(R) == pytest.approx(angle_deg, rel=1e-7)


@fast
@given(st.lists(st.floats(-1e3, 1e3, allow_nan=False), min_size=3, max_size=3), rotvecs)
def test_skew_is_cross(a: list[float], b: list[float]) -> None:
    np.testing.assert_allclose(spatial.skew(a) @ b, np.cross(a, b), atol=1e-9)


@fast
@given(st.lists(rotations(), min_size=1, max_size=6), st.data())
def test_mean_rotation_matches_scipy(Rs: list[np.ndarray], data: st.DataObject) -> None:
    w = data.draw(st.lists(st.floats(0.1, 1.0), min_size=len(Rs), max_size=len(Rs)))
    expected = Rotation.from_matrix(Rs).mean(weights=w).as_matrix()
    got = spatial.mean_rotation(Rs, w)

    def cost(M: np.ndarray) -> float:  # the chordal L2 objective both minimise
        return sum(wi * float(np.sum((M - Ri) ** 2)) for wi, Ri in zip(w, Rs, strict=True))

    # compared by the objective: for rotations spread over SO(3) the minimiser may be
    # non-unique, and then scipy and the SVD may pick different ones
    assert cost(got) <= cost(expected) + 1e-9
    assert spatial.rotation_angle_deg(got.T @ got) < 1e-6


def test_mean_rotation_of_close_rotations_matches_scipy() -> None:
    rng = np.random.default_rng(3)
    Rs = Rotation.from_rotvec(np.array([0.3, -0.2, 1.0]) + rng.normal(0, 0.05, (20, 3)))
    got = Rotation.from_matrix(spatial.mean_rotation(Rs.as_matrix()))
    assert (Rs.mean().inv() * got).magnitude() < 1e-9


@fast
@given(
    rotations(),
    st.sampled_from([0.0, 1e-6, 5e-5, 1e-3, 0.3]),
    st.integers(1, 60),
    st.integers(0, 2**31),
)
def test_nearest_rotation_of_a_mean_is_the_svd_one(
    R0: np.ndarray, sigma_rad: float, n: int, seed: int
) -> None:
    # the mean of n rotations near R0 (a filter's window of tracker frames, σ ≈ 5e-5
    # rad, takes the Newton–Schulz step; a wide spread takes the SVD)
    rng = np.random.default_rng(seed)
    Rs = Rotation.from_matrix(R0) * Rotation.from_rotvec(rng.normal(0.0, sigma_rad, (n, 3)))
    M = Rs.as_matrix().mean(axis=0)
    U, _, Vt = np.linalg.svd(M)
    svd = U @ np.diag([1.0, 1.0, np.linalg.det(U @ Vt)]) @ Vt
    np.testing.assert_allclose(spatial.nearest_rotation(M), svd, atol=1e-11)


def test_nearest_rotation_of_a_reflection_has_det_one() -> None:
    F = np.diag([1.0, 1.0, -1.0]) @ Rotation.from_rotvec([0.1, 0.2, 0.3]).as_matrix()
    R = spatial.nearest_rotation(F)
    assert np.linalg.det(R) == pytest.approx(1.0)
    np.testing.assert_allclose(R @ R.T, np.eye(3), atol=1e-12)


@fast
@given(transforms(), st.integers(3, 12), st.integers(0, 2**31))
def test_kabsch_recovers_and_matches_scipy(T: np.ndarray, n: int, seed: int) -> None:
    rng = np.random.default_rng(seed)
    P = rng.uniform(-100.0, 100.0, (n, 3))
    Q = P @ T[:3, :3].T + T[:3, 3] + rng.normal(0.0, 0.01, (n, 3))
    R, _t = spatial.kabsch(P, Q)
    ref, _ = Rotation.align_vectors(Q - Q.mean(axis=0), P - P.mean(axis=0))
    assert (ref.inv() * Rotation.from_matrix(R)).magnitude() < 1e-8
    R0, t0 = spatial.kabsch(P, P @ T[:3, :3].T + T[:3, 3])  # noise-free: exact
    np.testing.assert_allclose(R0, T[:3, :3], atol=1e-9)
    np.testing.assert_allclose(t0, T[:3, 3], atol=1e-6)


@fast
@given(rotvecs, rotvecs)
def test_rotation_between_takes_a_to_b_smallest(a: list[float], b: list[float]) -> None:
    u, v = np.asarray(a), np.asarray(b)
    if np.linalg.norm(u) < 1e-3 or np.linalg.norm(v) < 1e-3:
        return
    R = spatial.rotation_between(u, v)
    np.testing.assert_allclose(R @ (u / np.linalg.norm(u)), v / np.linalg.norm(v), atol=1e-9)
    ref, _ = Rotation.align_vectors(v[None], u[None])
    assert spatial.rotation_angle_deg(R) == pytest.approx(math.degrees(ref.magnitude()), abs=1e-6)


def test_rotation_between_opposite_is_a_half_turn() -> None:
    R = spatial.rotation_between([0, 0, 1], [0, 0, -2])
    np.testing.assert_allclose(R @ [0, 0, 1], [0, 0, -1], atol=1e-12)
    assert spatial.rotation_angle_deg(R) == pytest.approx(180.0)


@fast
@given(rotvecs, rotvecs)
def test_angle_between_matches_scipy_and_is_accurate_near_zero(
    a: list[float], b: list[float]
) -> None:
    u, v = np.asarray(a), np.asarray(b)
    if np.linalg.norm(u) < 1e-3 or np.linalg.norm(v) < 1e-3:
        return
    ref, _ = Rotation.align_vectors(v[None], u[None])
    assert spatial.angle_between_deg(u, v) == pytest.approx(math.degrees(ref.magnitude()), abs=1e-6)
    tiny = spatial.matrix_from_rotvec(np.cross(u, [0.3, 0.1, 0.9]) * 1e-9) @ u
    assert spatial.angle_between_deg(u, tiny) < 1e-6
