"""The one SE(3)/SO(3) kernel of dpc: rigid transforms, Fanuc W,P,R, rotation
vectors, quaternions, angle-axis, the skew matrix, the rigid (Kabsch) fit, rotation
and pose means, and the uframe pose error.

Conventions (docs/architecture.md, "Frames and units"): 4×4 homogeneous transforms
named ``a2b`` map frame-a coordinates to frame-b coordinates; translations in mm;
angles in degrees at every public interface, except rotation vectors, which are in
radians (``rotvec``, as in scipy). Fanuc W,P,R are fixed-axis X-Y-Z angles,
``R = Rz(R)·Ry(P)·Rx(W)`` (thesis eq. 3.33), the same as
``scipy Rotation.from_euler("xyz", [w, p, r])``. Quaternions are **scalar first**,
``(w, x, y, z)`` (the C-Track's order); scipy's are scalar last — the ``quat_wxyz``
functions convert explicitly. Functions called per tracker frame (rotation vector ↔
matrix, rotation angle) are closed forms on Python floats, several times faster
than a scipy ``Rotation`` round trip for one rotation; each is tested against scipy.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from dpc.records import Correction, PoseError

_GIMBAL_EPS = 1e-9
_EYE4 = np.eye(4)


def make_transform(
    rotation: np.ndarray | None = None, translation_mm: Sequence[float] | None = None
) -> np.ndarray:
    """A 4×4 transform from a 3×3 rotation and a translation (mm)."""
    T = _EYE4.copy()  # a copy of a constant: a third of np.eye's cost
    if rotation is not None:
        T[:3, :3] = rotation
    if translation_mm is not None:
        T[:3, 3] = translation_mm
    return T


def skew(v: Sequence[float] | np.ndarray) -> np.ndarray:
    """Cross-product matrix ``[v]×`` of a 3-vector: ``skew(a) @ b == cross(a, b)``."""
    x, y, z = (float(c) for c in v)
    return np.array([[0.0, -z, y], [z, 0.0, -x], [-y, x, 0.0]])


def matrix_from_rotvec(rotvec_rad: Sequence[float] | np.ndarray) -> np.ndarray:
    """Rotation matrix of a rotation vector (axis × angle, radians): Rodrigues'
    formula in closed form, with its series near 0 (same as scipy ``from_rotvec``)."""
    x, y, z = (float(c) for c in rotvec_rad)
    th2 = x * x + y * y + z * z
    if th2 < 1e-12:  # series: sin θ/θ and (1 − cos θ)/θ² to O(θ⁴)
        s = 1.0 - th2 / 6.0
        c = 0.5 - th2 / 24.0
    else:
        th = math.sqrt(th2)
        s = math.sin(th) / th
        c = (1.0 - math.cos(th)) / th2
    return np.array(
        [
            [1.0 - c * (y * y + z * z), c * x * y - s * z, c * x * z + s * y],
            [c * x * y + s * z, 1.0 - c * (x * x + z * z), c * y * z - s * x],
            [c * x * z - s * y, c * y * z + s * x, 1.0 - c * (x * x + y * y)],
        ]
    )


def quat_wxyz_from_matrix(R: np.ndarray) -> np.ndarray:
    """Unit quaternion ``(w, x, y, z)`` (scalar first, ``w ≥ 0``) of a rotation
    matrix, by Shepperd's method (stable at every angle)."""
    r = np.asarray(R, dtype=float)
    tr = r[0, 0] + r[1, 1] + r[2, 2]
    if tr > 0.0:
        s = 2.0 * math.sqrt(tr + 1.0)
        q = [0.25 * s, (r[2, 1] - r[1, 2]) / s, (r[0, 2] - r[2, 0]) / s, (r[1, 0] - r[0, 1]) / s]
    else:
        i = int(np.argmax([r[0, 0], r[1, 1], r[2, 2]]))
        j, k = (i + 1) % 3, (i + 2) % 3
        s = 2.0 * math.sqrt(max(1.0 + r[i, i] - r[j, j] - r[k, k], 0.0))
        q = [0.0, 0.0, 0.0, 0.0]
        q[0] = (r[k, j] - r[j, k]) / s
        q[1 + i] = 0.25 * s
        q[1 + j] = (r[j, i] + r[i, j]) / s
        q[1 + k] = (r[k, i] + r[i, k]) / s
    out = np.array(q)
    out /= np.linalg.norm(out)
    return -out if out[0] < 0.0 else out


def matrix_from_quat_wxyz(q: Sequence[float] | np.ndarray) -> np.ndarray:
    """Rotation matrix of a quaternion ``(w, x, y, z)`` (scalar first); it is
    normalised first, and must not be zero."""
    w, x, y, z = (float(c) for c in q)
    n = math.sqrt(w * w + x * x + y * y + z * z)
    if n == 0.0:
        raise ValueError("quaternion: the zero quaternion is not a rotation")
    w, x, y, z = w / n, x / n, y / n, z / n
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
            [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
            [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
        ]
    )


def rotvec_from_matrix(R: np.ndarray) -> np.ndarray:
    """Rotation vector (radians, angle in [0, π]) of a rotation matrix, through the
    quaternion, so it stays accurate near 0 and π (same as scipy ``as_rotvec``)."""
    w, x, y, z = quat_wxyz_from_matrix(R)
    n = math.sqrt(x * x + y * y + z * z)
    if n < 1e-300:
        return np.zeros(3)
    return np.array([x, y, z]) * (2.0 * math.atan2(n, w) / n)


def rotation_angle_deg(R: np.ndarray) -> float:
    """Angle (degrees, in [0, 180]) of a rotation matrix: ``atan2(sin θ, cos θ)``
    with ``2 sin θ`` the norm of the skew part and ``2 cos θ = tr R − 1``; accurate
    near 0° and 180°, unlike ``acos((tr R − 1)/2)``."""
    r = np.asarray(R, dtype=float)
    sx, sy, sz = r[2, 1] - r[1, 2], r[0, 2] - r[2, 0], r[1, 0] - r[0, 1]
    s = 0.5 * math.sqrt(sx * sx + sy * sy + sz * sz)
    c = 0.5 * (r[0, 0] + r[1, 1] + r[2, 2] - 1.0)
    return math.degrees(math.atan2(s, c))


_NEAR_ORTHOGONAL = 1e-6
"""``nearest_rotation`` takes its Newton–Schulz step when every entry of ``MᵀM − I``
is within this: the step's error is ≈ 1.5·(this/2)² ≈ 4e-13 (rad), below what any
caller resolves; the mean of tracker rotations (σ ≈ 5e-5 rad) is ≈ 1e-9 from
orthogonal."""


def nearest_rotation(M: np.ndarray) -> np.ndarray:
    """The rotation nearest (Frobenius) to a 3×3 matrix, by SVD with ``det = +1``.

    A nearly orthogonal ``M`` with ``det > 0`` (a mean of close rotations: a filter's
    running sum, once per tracker frame) takes one Newton–Schulz step of the polar
    decomposition instead, ``M·(3I − MᵀM)/2`` — the same rotation to ≈ 1e-12 at a
    fraction of an SVD's cost."""
    M = np.asarray(M, dtype=float)
    rows = near_orthogonal_step(M.tolist())
    if rows is not None:
        return np.array(rows)
    U, _, Vt = np.linalg.svd(M)
    R = U @ Vt
    if np.linalg.det(R) < 0:
        U[:, 2] = -U[:, 2]
        R = U @ Vt
    return R


def near_orthogonal_step(rows: list[list[float]]) -> list[list[float]] | None:
    """:func:`nearest_rotation`'s Newton–Schulz step on the rows of a 3×3 matrix (Python
    floats), or None where it does not apply (not nearly orthogonal, or ``det ≤ 0``)."""
    (a, b, c), (d, e, f), (h, i, j) = rows
    # the Gram matrix MᵀM (symmetric), on Python floats: cheaper than numpy at 3×3
    g00, g11, g22 = a * a + d * d + h * h, b * b + e * e + i * i, c * c + f * f + j * j
    g01, g02, g12 = a * b + d * e + h * i, a * c + d * f + h * j, b * c + e * f + i * j
    eps = _NEAR_ORTHOGONAL
    if not (
        max(abs(g00 - 1.0), abs(g11 - 1.0), abs(g22 - 1.0), abs(g01), abs(g02), abs(g12)) <= eps
        and a * (e * j - f * i) - b * (d * j - f * h) + c * (d * i - e * h) > 0
    ):
        return None
    k00, k11, k22 = 1.5 - 0.5 * g00, 1.5 - 0.5 * g11, 1.5 - 0.5 * g22
    k01, k02, k12 = -0.5 * g01, -0.5 * g02, -0.5 * g12
    return [
        [
            x * k00 + y * k01 + z * k02,
            x * k01 + y * k11 + z * k12,
            x * k02 + y * k12 + z * k22,
        ]
        for x, y, z in rows
    ]


def mean_rotation(
    rotations: Sequence[np.ndarray] | np.ndarray, weights: Sequence[float] | None = None
) -> np.ndarray:
    """Chordal L2 mean of (N, 3, 3) rotations, optionally weighted: the rotation
    nearest to their (weighted) arithmetic mean — the minimiser scipy's
    ``Rotation.mean`` finds through quaternions, cheaper for small N."""
    Rs = np.asarray(rotations, dtype=float)
    if Rs.ndim != 3 or Rs.shape[1:] != (3, 3) or len(Rs) == 0:
        raise ValueError(f"mean_rotation: expected a non-empty (N, 3, 3) stack, got {Rs.shape}")
    if weights is None:
        S = Rs.sum(axis=0) / len(Rs)
    else:
        w = np.asarray(weights, dtype=float)
        total = float(w.sum())
        # the mean, not the sum, so that close rotations take the Newton–Schulz step
        S = np.einsum("n,nij->ij", w, Rs) / (total if total > 0 else 1.0)
    return nearest_rotation(S)


def angle_between_deg(u: Sequence[float] | np.ndarray, v: Sequence[float] | np.ndarray) -> float:
    """Angle between two vectors (degrees, in [0, 180]) as ``atan2(|u×v|, u·v)``:
    accurate at every angle, unlike ``acos`` of the dot product near 0° and 180°."""
    a = np.asarray(u, dtype=float)
    b = np.asarray(v, dtype=float)
    return math.degrees(math.atan2(float(np.linalg.norm(np.cross(a, b))), float(np.dot(a, b))))


def rotation_between(
    a: Sequence[float] | np.ndarray, b: Sequence[float] | np.ndarray
) -> np.ndarray:
    """The smallest rotation taking direction ``a`` to direction ``b`` (both non-zero;
    normalised here). Opposite directions: a half turn about an axis normal to ``a``."""
    u = np.asarray(a, dtype=float)
    v = np.asarray(b, dtype=float)
    nu, nv = float(np.linalg.norm(u)), float(np.linalg.norm(v))
    if nu == 0.0 or nv == 0.0:
        raise ValueError("rotation_between: the directions must not be zero vectors")
    u, v = u / nu, v / nv
    axis = np.cross(u, v)
    s, c = float(np.linalg.norm(axis)), float(np.dot(u, v))
    if s < 1e-12:
        if c > 0.0:
            return np.eye(3)
        p = np.array([1.0, 0.0, 0.0]) if abs(u[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
        axis = np.cross(u, p)
        return matrix_from_rotvec(axis / np.linalg.norm(axis) * math.pi)
    return matrix_from_rotvec(axis / s * math.atan2(s, c))


def kabsch(model_points: np.ndarray, measured_points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Least-squares rigid fit (Kabsch, SVD): rotation ``R`` and translation ``t`` (mm)
    with ``measured ≈ R · model + t`` for (N, 3) corresponding points, N ≥ 3 not
    collinear (unchecked here: :func:`dpc.frames.rigid_fit` checks and reports)."""
    P = np.asarray(model_points, dtype=float)
    Q = np.asarray(measured_points, dtype=float)
    pc, qc = P.mean(axis=0), Q.mean(axis=0)
    R = nearest_rotation((Q - qc).T @ (P - pc))
    return R, qc - R @ pc


def invert(T: np.ndarray) -> np.ndarray:
    """Inverse of a rigid transform (``a2b`` → ``b2a``), exact for rigid matrices."""
    R = T[:3, :3]
    out = np.eye(4)
    out[:3, :3] = R.T
    out[:3, 3] = -R.T @ T[:3, 3]
    return out


def check_transform(T: np.ndarray, name: str = "transform", tol: float = 1e-6) -> np.ndarray:
    """Return ``T`` as a float 4×4 array, or raise ValueError naming ``name`` and why
    it is not a proper rigid transform (shape, finiteness, orthonormality, det = +1)."""
    A = np.asarray(T, dtype=float)
    if A.shape != (4, 4):
        raise ValueError(f"{name}: expected a 4×4 matrix, got shape {A.shape}")
    if not np.isfinite(A).all():
        raise ValueError(f"{name}: contains NaN or infinity")
    # np.allclose's rule (|a − b| ≤ atol + 1e-5·|b|) written out: allclose costs ~20 µs
    last = np.abs(A[3] - _LAST_ROW) - _LAST_ROW_RTOL
    if last.max() > tol:
        raise ValueError(f"{name}: last row must be [0, 0, 0, 1], got {A[3].tolist()}")
    R = A[:3, :3]
    off = np.abs(R @ R.T - _EYE3) - _EYE3_RTOL
    if off.max() > tol or np.linalg.det(R) < 0:
        raise ValueError(f"{name}: rotation part is not orthonormal with det +1")
    return A


_LAST_ROW = np.array([0.0, 0.0, 0.0, 1.0])
_LAST_ROW_RTOL = 1e-5 * _LAST_ROW
_EYE3 = np.eye(3)
_EYE3_RTOL = 1e-5 * _EYE3


def wpr_to_matrix(w_deg: float, p_deg: float, r_deg: float) -> np.ndarray:
    """Rotation matrix of Fanuc W,P,R (degrees): ``Rz(r)·Ry(p)·Rx(w)`` (eq. 3.33)."""
    w, p, r = math.radians(w_deg), math.radians(p_deg), math.radians(r_deg)
    cw, sw, cp, sp, cr, sr = (
        math.cos(w),
        math.sin(w),
        math.cos(p),
        math.sin(p),
        math.cos(r),
        math.sin(r),
    )
    return np.array(
        [
            [cr * cp, cr * sp * sw - sr * cw, cr * sp * cw + sr * sw],
            [sr * cp, sr * sp * sw + cr * cw, sr * sp * cw - cr * sw],
            [-sp, cp * sw, cp * cw],
        ]
    )


def matrix_to_wpr(R: np.ndarray) -> tuple[float, float, float]:
    """Fanuc W,P,R (degrees) of a rotation matrix (eq. 3.34).

    At P = ±90° (gimbal lock) only W∓R is defined; like the thesis (eq. 3.35) R is
    set to 0 and W carries the whole rotation about the X/Z axis.
    """
    return _wpr_of(np.asarray(R, dtype=float)[:3, :3])


def _wpr_of(R: np.ndarray) -> tuple[float, float, float]:
    """:func:`matrix_to_wpr` of a float array (at least 3×3)."""
    (r11, r12, _), (r21, r22, _), (r31, r32, r33) = R[:3, :3].tolist()
    return _wpr_of_entries(r11, r12, r21, r22, r31, r32, r33)


def _wpr_of_entries(
    r11: float, r12: float, r21: float, r22: float, r31: float, r32: float, r33: float
) -> tuple[float, float, float]:
    r31 = min(max(r31, -1.0), 1.0)
    cp = math.hypot(r11, r21)
    if cp < _GIMBAL_EPS:
        p = -math.copysign(math.pi / 2, r31)
        w = -math.copysign(1.0, r31) * math.atan2(r12, r22)
        return math.degrees(w), math.degrees(p), 0.0
    p = math.atan2(-r31, cp)
    r = math.atan2(r21, r11)
    w = math.atan2(r32, r33)
    return math.degrees(w), math.degrees(p), math.degrees(r)


def pose_from_xyzwpr(xyzwpr: Sequence[float]) -> np.ndarray:
    """4×4 transform from a Fanuc position ``[X, Y, Z, W, P, R]`` (mm, deg)."""
    x, y, z, w, p, r = (float(v) for v in xyzwpr)
    return make_transform(wpr_to_matrix(w, p, r), (x, y, z))


def xyzwpr_from_pose(T: np.ndarray) -> np.ndarray:
    """Fanuc position ``[X, Y, Z, W, P, R]`` (mm, deg) of a 4×4 transform."""
    return np.array(xyzwpr_values(T))


def xyzwpr_values(T: np.ndarray) -> tuple[float, float, float, float, float, float]:
    """:func:`xyzwpr_from_pose` as six Python floats (one conversion of the matrix)."""
    (r11, r12, _, x), (r21, r22, _, y), (r31, r32, r33, z) = np.asarray(T, dtype=float)[:3].tolist()
    w, p, r = _wpr_of_entries(r11, r12, r21, r22, r31, r32, r33)
    return x, y, z, w, p, r


def angle_axis(R: np.ndarray) -> tuple[float, np.ndarray]:
    """Equivalent angle (degrees, in [0, 180]) and unit axis of a rotation (eq. 5.7–5.8).

    Computed through the quaternion, so it stays accurate near 0° and 180° where
    eq. 5.8 divides by sin θ. At 0° the axis is arbitrary and returned as +Z.
    """
    rotvec = rotvec_from_matrix(R)
    angle = float(np.linalg.norm(rotvec))
    if angle < 1e-15:
        return 0.0, np.array([0.0, 0.0, 1.0])
    return math.degrees(angle), rotvec / angle


def matrix_from_angle_axis(angle_deg: float, axis: Sequence[float]) -> np.ndarray:
    """Rotation matrix of an angle (degrees) about an axis (eq. 5.9); the axis is normalised."""
    k = np.asarray(axis, dtype=float)
    n = np.linalg.norm(k)
    if n == 0.0:
        raise ValueError("angle-axis: the axis must not be the zero vector")
    return matrix_from_rotvec(k / n * math.radians(angle_deg))


def uframe_error(
    tool2sensor: np.ndarray, desired2sensor: np.ndarray, uframe2sensor: np.ndarray
) -> PoseError:
    """Pose error of the tool in the robot user frame (thesis eq. 5.5, 6.9–6.11).

    Position: the sensor-frame difference vector ``p_des − p_cur`` rotated into uframe
    (rotation only: a difference vector is not translated). Orientation: the rotation
    ``R_corr = R_des · R_curᵀ`` with both rotations expressed in uframe, as Fanuc W,P,R;
    pre-multiplying the current orientation by it gives the desired one.
    """
    return PoseError(*_uframe_error_values(tool2sensor, desired2sensor, uframe2sensor))


def uframe_error_array(
    tool2sensor: np.ndarray, desired2sensor: np.ndarray, uframe2sensor: np.ndarray
) -> np.ndarray:
    """:func:`uframe_error` as a float array of six (mm ×3, deg ×3), the same numbers
    without the record in between (the estimators' per-frame path)."""
    return np.array(_uframe_error_values(tool2sensor, desired2sensor, uframe2sensor))


def _uframe_error_values(
    tool2sensor: np.ndarray, desired2sensor: np.ndarray, uframe2sensor: np.ndarray
) -> tuple[float, float, float, float, float, float]:
    """The six numbers of :func:`uframe_error`, on Python floats: at 3×3, numpy's
    products of strided views cost more than the arithmetic (≈ 10 µs against ≈ 4 µs;
    the same to rounding, ~1e-16 relative)."""
    return uframe_error_rows(tool2sensor.tolist(), desired2sensor.tolist(), uframe2sensor.tolist())


def uframe_error_rows(
    tool2sensor: list[list[float]],
    desired2sensor: list[list[float]],
    uframe2sensor: list[list[float]],
) -> tuple[float, float, float, float, float, float]:
    """:func:`uframe_error`'s six numbers for transforms given as rows of Python floats
    (``T.tolist()``: at least the first three rows; a caller keeping a constant frame
    as rows saves converting it per frame)."""
    (t00, t01, t02, t03), (t10, t11, t12, t13), (t20, t21, t22, t23) = tool2sensor[:3]
    (d00, d01, d02, d03), (d10, d11, d12, d13), (d20, d21, d22, d23) = desired2sensor[:3]
    (u00, u01, u02, _), (u10, u11, u12, _), (u20, u21, u22, _) = uframe2sensor[:3]
    # R_uᵀ·(p_des − p_cur)
    e0, e1, e2 = d03 - t03, d13 - t13, d23 - t23
    dx = e0 * u00 + e1 * u10 + e2 * u20
    dy = e0 * u01 + e1 * u11 + e2 * u21
    dz = e0 * u02 + e1 * u12 + e2 * u22
    # (R_uᵀ·R_des)·(R_uᵀ·R_cur)ᵀ = R_uᵀ·C·R_u with C = R_des·R_curᵀ
    c00 = d00 * t00 + d01 * t01 + d02 * t02
    c01 = d00 * t10 + d01 * t11 + d02 * t12
    c02 = d00 * t20 + d01 * t21 + d02 * t22
    c10 = d10 * t00 + d11 * t01 + d12 * t02
    c11 = d10 * t10 + d11 * t11 + d12 * t12
    c12 = d10 * t20 + d11 * t21 + d12 * t22
    c20 = d20 * t00 + d21 * t01 + d22 * t02
    c21 = d20 * t10 + d21 * t11 + d22 * t12
    c22 = d20 * t20 + d21 * t21 + d22 * t22
    n00 = u00 * c00 + u10 * c10 + u20 * c20  # N = R_uᵀ·C
    n01 = u00 * c01 + u10 * c11 + u20 * c21
    n02 = u00 * c02 + u10 * c12 + u20 * c22
    n10 = u01 * c00 + u11 * c10 + u21 * c20
    n11 = u01 * c01 + u11 * c11 + u21 * c21
    n12 = u01 * c02 + u11 * c12 + u21 * c22
    n20 = u02 * c00 + u12 * c10 + u22 * c20
    n21 = u02 * c01 + u12 * c11 + u22 * c21
    n22 = u02 * c02 + u12 * c12 + u22 * c22
    w, p, r = _wpr_of_entries(
        n00 * u00 + n01 * u10 + n02 * u20,  # (N·R_u): the entries W, P, R are read from
        n00 * u01 + n01 * u11 + n02 * u21,
        n10 * u00 + n11 * u10 + n12 * u20,
        n10 * u01 + n11 * u11 + n12 * u21,
        n20 * u00 + n21 * u10 + n22 * u20,
        n20 * u01 + n21 * u11 + n22 * u21,
        n20 * u02 + n21 * u12 + n22 * u22,
    )
    return dx, dy, dz, w, p, r


def apply_correction(tool2uframe: np.ndarray, correction: Correction) -> np.ndarray:
    """The pose after a uframe correction (DPM semantics): position added, rotation
    pre-multiplied about the TCP (the position does not move with the rotation)."""
    out = tool2uframe.copy()
    out[:3, 3] = tool2uframe[:3, 3] + (correction.x, correction.y, correction.z)
    out[:3, :3] = wpr_to_matrix(correction.w, correction.p, correction.r) @ tool2uframe[:3, :3]
    return out


def correction_between(start2uframe: np.ndarray, goal2uframe: np.ndarray) -> Correction:
    """The uframe correction that takes pose ``start`` to pose ``goal`` (inverse of
    :func:`apply_correction`)."""
    dp = goal2uframe[:3, 3] - start2uframe[:3, 3]
    w, p, r = matrix_to_wpr(goal2uframe[:3, :3] @ start2uframe[:3, :3].T)
    return Correction(float(dp[0]), float(dp[1]), float(dp[2]), w, p, r)


def mean_pose(
    poses: Sequence[np.ndarray] | np.ndarray, weights: Sequence[float] | None = None
) -> np.ndarray:
    """Mean of rigid transforms: arithmetic mean of translations plus the chordal L2
    rotation mean (:func:`mean_rotation`, scipy ``Rotation.mean``'s), optionally weighted."""
    stack = np.asarray(poses, dtype=float)
    if stack.ndim != 3 or stack.shape[1:] != (4, 4) or len(stack) == 0:
        raise ValueError(
            f"mean_pose: expected a non-empty (N, 4, 4) stack, got shape {stack.shape}"
        )
    wts = None if weights is None else np.asarray(weights, dtype=float)
    t = np.average(stack[:, :3, 3], axis=0, weights=wts)
    return make_transform(mean_rotation(stack[:, :3, :3], wts), t)
