"""Rigid transforms, Fanuc W,P,R, angle-axis, the uframe pose error and pose means.

Conventions (DESIGN §4): 4×4 homogeneous transforms named ``a2b`` map frame-a
coordinates to frame-b coordinates; translations in mm; angles in degrees at every
public interface. Fanuc W,P,R are fixed-axis X-Y-Z angles, ``R = Rz(R)·Ry(P)·Rx(W)``
(thesis eq. 3.33), the same as ``scipy Rotation.from_euler("xyz", [w, p, r])``.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from dpc.records import Correction, PoseError

_GIMBAL_EPS = 1e-9


def _rotation():
    """scipy's Rotation, imported on first use (keeps ``import dpc`` fast for the CLI)."""
    from scipy.spatial.transform import Rotation

    return Rotation


def make_transform(
    rotation: np.ndarray | None = None, translation_mm: Sequence[float] | None = None
) -> np.ndarray:
    """A 4×4 transform from a 3×3 rotation and a translation (mm)."""
    T = np.eye(4)
    if rotation is not None:
        T[:3, :3] = rotation
    if translation_mm is not None:
        T[:3, 3] = translation_mm
    return T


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
    if not np.all(np.isfinite(A)):
        raise ValueError(f"{name}: contains NaN or infinity")
    if not np.allclose(A[3], [0.0, 0.0, 0.0, 1.0], atol=tol):
        raise ValueError(f"{name}: last row must be [0, 0, 0, 1], got {A[3].tolist()}")
    R = A[:3, :3]
    if not np.allclose(R @ R.T, np.eye(3), atol=tol) or np.linalg.det(R) < 0:
        raise ValueError(f"{name}: rotation part is not orthonormal with det +1")
    return A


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
    r31 = float(np.clip(R[2, 0], -1.0, 1.0))
    cp = math.hypot(R[0, 0], R[1, 0])
    if cp < _GIMBAL_EPS:
        p = -math.copysign(math.pi / 2, r31)
        w = -math.copysign(1.0, r31) * math.atan2(R[0, 1], R[1, 1])
        return math.degrees(w), math.degrees(p), 0.0
    p = math.atan2(-r31, cp)
    r = math.atan2(R[1, 0], R[0, 0])
    w = math.atan2(R[2, 1], R[2, 2])
    return math.degrees(w), math.degrees(p), math.degrees(r)


def pose_from_xyzwpr(xyzwpr: Sequence[float]) -> np.ndarray:
    """4×4 transform from a Fanuc position ``[X, Y, Z, W, P, R]`` (mm, deg)."""
    x, y, z, w, p, r = (float(v) for v in xyzwpr)
    return make_transform(wpr_to_matrix(w, p, r), (x, y, z))


def xyzwpr_from_pose(T: np.ndarray) -> np.ndarray:
    """Fanuc position ``[X, Y, Z, W, P, R]`` (mm, deg) of a 4×4 transform."""
    return np.array([*T[:3, 3], *matrix_to_wpr(T[:3, :3])])


def angle_axis(R: np.ndarray) -> tuple[float, np.ndarray]:
    """Equivalent angle (degrees, in [0, 180]) and unit axis of a rotation (eq. 5.7–5.8).

    Computed through the quaternion, so it stays accurate near 0° and 180° where
    eq. 5.8 divides by sin θ. At 0° the axis is arbitrary and returned as +Z.
    """
    rotvec = _rotation().from_matrix(R).as_rotvec()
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
    return _rotation().from_rotvec(k / n * math.radians(angle_deg)).as_matrix()


def rotation_angle_deg(R: np.ndarray) -> float:
    """Angle (degrees) of a rotation matrix, stable for small angles."""
    return angle_axis(R)[0]


def uframe_error(
    tool2sensor: np.ndarray, desired2sensor: np.ndarray, uframe2sensor: np.ndarray
) -> PoseError:
    """Pose error of the tool in the robot user frame (DESIGN §4, thesis eq. 5.5, 6.9–6.11).

    Position: the sensor-frame difference vector ``p_des − p_cur`` rotated into uframe
    (rotation only: a difference vector is not translated). Orientation: the rotation
    ``R_corr = R_des · R_curᵀ`` with both rotations expressed in uframe, as Fanuc W,P,R;
    pre-multiplying the current orientation by it gives the desired one.
    """
    R_s2u = uframe2sensor[:3, :3].T
    dp = R_s2u @ (desired2sensor[:3, 3] - tool2sensor[:3, 3])
    R_cur = R_s2u @ tool2sensor[:3, :3]
    R_des = R_s2u @ desired2sensor[:3, :3]
    w, p, r = matrix_to_wpr(R_des @ R_cur.T)
    return PoseError(float(dp[0]), float(dp[1]), float(dp[2]), w, p, r)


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
    rotation mean (scipy ``Rotation.mean``), optionally weighted."""
    stack = np.asarray(poses, dtype=float)
    if stack.ndim != 3 or stack.shape[1:] != (4, 4) or len(stack) == 0:
        raise ValueError(
            f"mean_pose: expected a non-empty (N, 4, 4) stack, got shape {stack.shape}"
        )
    wts = None if weights is None else np.asarray(weights, dtype=float)
    t = np.average(stack[:, :3, 3], axis=0, weights=wts)
    R = _rotation().from_matrix(stack[:, :3, :3]).mean(weights=wts).as_matrix()
    return make_transform(R, t)
