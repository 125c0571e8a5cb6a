"""Path geometry of follow_path: lines, arcs, polylines, projection, orientation, the
speed profile (hypothesis where it fits)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from dpc.pathfollow.geometry import (
    Arc,
    Line,
    PathGeometry,
    PosePath,
    SpeedProfile,
    TimedPath,
    ToolOrientation,
)
from dpc.spatial import make_transform, wpr_to_matrix

coord = st.floats(-500, 500, allow_nan=False)
point = st.tuples(coord, coord, coord).map(np.array)
unit_dir = (
    st.tuples(st.floats(-1, 1), st.floats(-1, 1), st.floats(-1, 1))
    .map(np.array)
    .filter(lambda v: np.linalg.norm(v) > 0.1)
    .map(lambda v: v / np.linalg.norm(v))
)
angles = st.tuples(st.floats(-180, 180), st.floats(-89, 89), st.floats(-180, 180))


def _perp(v: np.ndarray) -> np.ndarray:
    a = np.eye(3)[int(np.argmin(np.abs(v)))]
    w = np.cross(v, a)
    return w / np.linalg.norm(w)


@settings(max_examples=60, deadline=None)
@given(point, point.filter(lambda p: True), st.floats(0, 1), st.floats(0.01, 20))
def test_line_points_tangent_and_projection(a, b, f, off):
    if np.linalg.norm(b - a) < 1.0:
        b = a + np.array([10.0, 0.0, 0.0])
    line = Line(a, b)
    assert line.length == pytest.approx(np.linalg.norm(b - a))
    np.testing.assert_allclose(line.point(line.length), b, atol=1e-9)
    u = f * line.length
    t = line.tangent(u)
    assert np.linalg.norm(t) == pytest.approx(1.0)
    # a point off the line by `off` perpendicular to it projects back to u, at `off`
    p = line.point(u) + off * _perp(t)
    s, d = PathGeometry((line,)).project(p)
    assert s == pytest.approx(u, abs=1e-6)
    assert d == pytest.approx(off, rel=1e-9, abs=1e-9)


@settings(max_examples=60, deadline=None)
@given(
    point,
    unit_dir,
    st.floats(1, 300),
    st.floats(-180, 180),
    st.floats(1, 360) | st.floats(-360, -1),
    st.floats(0.02, 0.98),
    st.floats(-0.5, 0.5),
    st.floats(-5, 5),
)
def test_arc_points_tangents_and_projection(c, n, r, start, sweep, f, dr, dn):
    arc = Arc(c, n, r, start, sweep, _perp(n))
    assert arc.length == pytest.approx(r * math.radians(abs(sweep)))
    u = f * arc.length
    p = arc.point(u)
    assert np.linalg.norm(p - c) == pytest.approx(r, rel=1e-9)
    assert float((p - c) @ n) == pytest.approx(0.0, abs=1e-9)
    t = arc.tangent(u)
    assert np.linalg.norm(t) == pytest.approx(1.0)
    assert float(t @ (p - c)) == pytest.approx(0.0, abs=1e-6 * r)
    # the tangent points the way the arc goes
    np.testing.assert_allclose(arc.point(u + 1e-4) - p, 1e-4 * t, atol=1e-6)
    # a point moved radially by dr and along the normal by dn projects back to u
    q = p + dr * (p - c) / r + dn * n
    s, d = PathGeometry((arc,)).project(q, hint_s=u)
    assert s == pytest.approx(u, abs=1e-6 * max(1.0, r))
    assert d == pytest.approx(math.hypot(dr, dn), abs=1e-9)


def test_full_circle_seam_takes_the_hint():
    arc = Arc([0, 0, 0], [0, 0, 1], 40.0, 0.0, 360.0, [1, 0, 0])
    geom = PathGeometry((arc,))
    at_seam = arc.point(0.0) + np.array([1.0, 0.0, 0.0])
    assert geom.project(at_seam, hint_s=0.0)[0] == pytest.approx(0.0)
    assert geom.project(at_seam, hint_s=geom.length)[0] == pytest.approx(geom.length)


@settings(max_examples=40, deadline=None)
@given(point, unit_dir, unit_dir, st.floats(5, 200), st.floats(5, 100), st.floats(10, 270))
def test_polyline_line_then_arc_is_continuous(a, d, n, length, r, sweep):
    if abs(float(d @ n)) > 0.99:
        n = _perp(d)
    n = n - d * float(d @ n)
    n = n / np.linalg.norm(n)
    line = Line(a, a + length * d)
    # an arc tangent to the line at its end: centre off the end, perpendicular to d in the plane ⊥ n
    side = np.cross(n, d)
    arc = Arc(line.end + r * side, n, r, 0.0, sweep, -side)
    geom = PathGeometry((line, arc))
    assert geom.length == pytest.approx(length + arc.length)
    s = np.linspace(0, geom.length, 400)
    pts = geom.point(s)
    steps = np.linalg.norm(np.diff(pts, axis=0), axis=1)
    assert steps.max() <= (s[1] - s[0]) * (1 + 1e-6)  # no jump anywhere
    np.testing.assert_allclose(geom.tangent(length - 1e-9), geom.tangent(length + 1e-9), atol=1e-6)


def test_gaps_zero_radius_and_bad_sweeps_are_refused():
    line = Line([0, 0, 0], [10, 0, 0])
    with pytest.raises(ValueError, match=r"segments\[1\] starts 1\.000 mm away"):
        PathGeometry((line, Line([11, 0, 0], [20, 0, 0])))
    for r in (0.0, -5.0, math.nan):
        with pytest.raises(ValueError, match="radius_mm"):
            Arc([0, 0, 0], [0, 0, 1], r, 0.0, 90.0, [1, 0, 0])
    for sweep in (0.0, 361.0):
        with pytest.raises(ValueError, match="sweep_deg"):
            Arc([0, 0, 0], [0, 0, 1], 5.0, 0.0, sweep, [1, 0, 0])
    with pytest.raises(ValueError, match="coincide"):
        Line([1, 2, 3], [1, 2, 3])
    with pytest.raises(ValueError, match="parallel"):
        Arc([0, 0, 0], [0, 0, 1], 5.0, 0.0, 90.0, [0, 0, 2])


@settings(max_examples=40, deadline=None)
@given(point, angles, st.floats(0, 20))
def test_pose_path_transforms_like_its_poses(t, wpr, standoff):
    geom = PathGeometry(
        (Line([0, 0, 0], [50, 0, 0]), Arc([50, 20, 0], [0, 0, 1], 20.0, -90.0, 180.0, [1, 0, 0]))
    )
    path = PosePath(geom, ToolOrientation("held", [0, 0, -1], [1, 0, 0]), standoff)
    a2b = make_transform(wpr_to_matrix(*wpr), t)
    s = np.linspace(0, geom.length, 17)
    np.testing.assert_allclose(path.transformed(a2b).poses(s), a2b @ path.poses(s), atol=1e-9)
    # the tool point is `standoff` back from the path along the tool axis
    p = path.poses(s)
    np.testing.assert_allclose(p[:, :3, 3] + standoff * p[:, :3, 2], geom.point(s), atol=1e-9)
    # and projects back onto where it came from
    for si, pose in zip(s, p, strict=True):
        sp, d = path.project(pose[:3, 3], hint_s=si)
        assert d == pytest.approx(0.0, abs=1e-9)
        assert sp == pytest.approx(si, abs=1e-6)


def test_tangent_orientation_turns_with_the_arc():
    arc = Arc([0, 0, 0], [0, 0, 1], 40.0, 0.0, 360.0, [1, 0, 0])
    path = PosePath(PathGeometry((arc,)), ToolOrientation("tangent", [0, 0, -1], [1, 0, 0]), 0.0)
    s = np.linspace(0, arc.length, 9)
    R = path.poses(s)[:, :3, :3]
    np.testing.assert_allclose(R[:, :, 0], arc.tangent(s), atol=1e-12)
    for r in R:
        np.testing.assert_allclose(r @ r.T, np.eye(3), atol=1e-12)
        assert np.linalg.det(r) == pytest.approx(1.0)
    with pytest.raises(ValueError, match="along the tool axis"):
        PosePath(
            PathGeometry((Line([0, 0, 0], [0, 0, 10]),)),
            ToolOrientation("tangent", [0, 0, 1], [1, 0, 0]),
        )


@settings(max_examples=60, deadline=None)
@given(st.floats(1, 500), st.floats(1, 100), st.floats(50, 5000), st.floats(0, 1))
def test_speed_profile_is_smooth_bounded_and_ends_on_the_path_end(length, v, a, dwell):
    prof = SpeedProfile(length, v, a, dwell)
    T = prof.duration_s
    t = np.linspace(0, T, 4001)
    s = np.asarray(prof.s(t))
    assert s[0] == 0.0 and s[-1] == pytest.approx(length, rel=1e-9)
    assert np.all(np.diff(s) >= -1e-12)
    assert prof.s(dwell) == pytest.approx(0.0, abs=1e-12)
    speed = np.asarray(prof.speed_at(t))
    assert speed.max() <= min(v, prof.speed) * (1 + 1e-9)
    # the speed is the derivative of s, and the acceleration stays within `a`
    h = t[1] - t[0]
    np.testing.assert_allclose(np.gradient(s, h)[1:-1], speed[1:-1], atol=max(2e-3 * v, a * h))
    acc = np.diff(speed) / h
    assert np.abs(acc).max() <= a * (1 + 1e-3) + 1e-9


def test_short_path_lowers_the_speed():
    prof = SpeedProfile(1.0, 50.0, 500.0)
    assert prof.speed == pytest.approx(math.sqrt(2 * 500.0 * 1.0 / math.pi))
    assert prof.cruise_s == pytest.approx(0.0, abs=1e-12)
    timed = TimedPath(
        PosePath(
            PathGeometry((Line([0, 0, 0], [1, 0, 0]),)),
            ToolOrientation("held", [0, 0, -1], [1, 0, 0]),
        ),
        prof,
    )
    np.testing.assert_allclose(timed.pose(prof.duration_s + 1.0)[:3, 3], [1, 0, 0], atol=1e-12)
    with pytest.raises(ValueError, match="speed_mm_s"):
        SpeedProfile(10.0, 0.0, 500.0)


def test_corner_blending_ramps_the_turn_rate_of_a_tangent_tool():
    import numpy as np

    from dpc.pathfollow.geometry import Arc, Line, PathGeometry, PosePath, ToolOrientation
    from dpc.spatial import make_transform, rotation_angle_deg

    g = PathGeometry(
        (
            Line(np.array([-40.0, 40, 0]), np.array([0.0, 40, 0])),
            Arc(np.zeros(3), np.array([0, 0, 1.0]), 40.0, 90.0, -90.0, np.array([1.0, 0, 0])),
            Line(np.array([40.0, 0, 0]), np.array([40.0, -40, 0])),
        )
    )
    tool = ToolOrientation("tangent", np.array([0, 0, -1.0]), np.array([1.0, 0, 0]))
    sharp, blended = PosePath(g, tool, 5.0), PosePath(g, tool, 5.0, blend_mm=10.0)
    joins = (40.0, 40.0 + 20.0 * np.pi)
    s = np.linspace(0.0, g.length, 4001)
    a, b = sharp.poses(s), blended.poses(s)
    np.testing.assert_allclose(a[:, :3, 3], b[:, :3, 3])  # positions untouched
    off = np.array([rotation_angle_deg(x[:3, :3].T @ y[:3, :3]) for x, y in zip(a, b, strict=True)])
    far = np.all([np.abs(s - j) > 5.5 for j in joins], axis=0)
    assert off[far].max() < 1e-6  # away from the joins (and at both ends): tangent
    assert 0.1 < off.max() < 5.0  # at a join: blended
    # the heading's turn rate: a ramp over the blend, no step (sharp: 0 → 1/r at once)
    heading = np.unwrap(np.arctan2(b[:, 1, 0], b[:, 0, 0]))
    rate = np.diff(heading) / np.diff(s)
    assert np.max(np.abs(np.diff(rate))) < 3.0 * (1.0 / 40.0) / (10.0 / np.diff(s)[0])
    sharp_rate = np.diff(np.unwrap(np.arctan2(a[:, 1, 0], a[:, 0, 0]))) / np.diff(s)
    assert np.max(np.abs(np.diff(sharp_rate))) > 0.5 / 40.0
    # a rigid move of the path moves the blended poses with it
    T = make_transform(translation_mm=(10.0, -3.0, 7.0))
    T[:3, :3] = np.array([[0, -1, 0], [1, 0, 0], [0, 0, 1.0]])
    np.testing.assert_allclose(blended.transformed(T).poses(s[::40]), T @ b[::40], atol=1e-9)


def test_motion_statements_rebuild_the_path_and_name_a_bad_motion():
    from dpc.pathfollow.statements import (
        CircularMove,
        LinearMove,
        MotionError,
        motions_of,
        timed_from_motions,
    )

    line = Line(np.array([0.0, 0, 0]), np.array([30.0, 0, 0]))
    arc = Arc(np.array([30.0, 20, 0]), np.array([0, 0, 1.0]), 20, -90, 270, np.array([1.0, 0, 0]))
    for mode in ("held", "tangent"):
        path = PosePath(
            PathGeometry((line, arc)), ToolOrientation(mode, [0, 0, -1.0], [1, 0, 0]), 5.0
        )
        motions = motions_of(path, max_arc_deg=120.0)
        assert [type(m) for m in motions] == [LinearMove] + [CircularMove] * 3
        timed = TimedPath(path, SpeedProfile(path.length, 20.0, 500.0, 0.2))
        back = timed_from_motions(timed.pose(0.0), motions, 20.0, 500.0, 0.2)  # mode told
        assert back.path.orientation.mode == mode
        t = np.linspace(0.0, timed.duration_s, 200)
        np.testing.assert_allclose(back.poses(t), timed.poses(t), atol=1e-9)
    # one motion turned 1° about the tool axis: neither held nor tangent there
    bad = list(motions)
    bad[2] = CircularMove(
        bad[2].aux2frame @ make_transform(wpr_to_matrix(0.0, 0.0, 1.0)), bad[2].target2frame, None
    )
    with pytest.raises(MotionError, match="motion 3: its orientation") as info:
        timed_from_motions(timed.pose(0.0), bad, 20.0, 500.0, 0.2)
    assert info.value.index == 2
