"""Checks of one pose: :func:`check_rigid_mm` for a plugin's tests, and the
``_rigid_problem`` the device checks report under their own rule names."""

from __future__ import annotations

from typing import Any

import numpy as np


def _rigid_problem(T: Any, tol: float) -> str | None:
    try:
        A = np.asarray(T, dtype=float)
    except (TypeError, ValueError) as exc:
        return f"is not a numeric array ({exc})"
    if A.shape != (4, 4):
        return f"has shape {A.shape}, expected (4, 4)"
    if not np.all(np.isfinite(A)):
        return "contains NaN or infinity"
    if not np.allclose(A[3], [0.0, 0.0, 0.0, 1.0], atol=tol):
        return f"last row is {A[3].tolist()}, expected [0, 0, 0, 1]"
    R = A[:3, :3]
    err = float(np.max(np.abs(R @ R.T - np.eye(3))))
    if err > tol:
        return f"rotation part is not orthonormal (|R·Rᵀ − I| = {err:.2e}; scaled or sheared?)"
    det = float(np.linalg.det(R))
    if det < 0:
        return f"rotation part has det {det:+.6f} (a reflection, e.g. a left-handed frame)"
    return None


def check_rigid_mm(
    T: Any,
    name: str = "pose",
    *,
    range_mm: tuple[float, float] | None = None,
    tol: float = 1e-6,
) -> np.ndarray:
    """``T`` as a float 4×4 proper rigid transform (orthonormal rotation, det +1, last
    row 0 0 0 1, finite), else AssertionError naming ``name`` and why. With
    ``range_mm = (lo, hi)`` its translation length must lie in [lo, hi] mm."""
    problem = _rigid_problem(T, tol)
    if problem:
        raise AssertionError(f"{name} {problem}")
    A = np.asarray(T, dtype=float)
    if range_mm is not None:
        d = float(np.linalg.norm(A[:3, 3]))
        lo, hi = range_mm
        if not lo <= d <= hi:
            raise AssertionError(
                f"{name} is {d:.4g} from the origin, outside the plausible {lo:g}–{hi:g} mm"
                + (" (metres instead of mm?)" if d < lo else "")
            )
    return A
