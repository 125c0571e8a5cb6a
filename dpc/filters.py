"""Filters over a window of pose samples: the thesis's RMS (eq. 3.36) and a proper mean.

``mean`` is :func:`dpc.spatial.mean_pose` (translation mean + chordal L2 rotation
mean): unbiased, the default. ``rms`` reproduces the thesis (§3.4): it is biased —
on samples ``μ + noise(σ)`` it converges to ``sgn(μ)·√(μ² + σ²)``, not μ, and near
zero error it does not average the noise down (docs/architecture.md, ``dpc.filters``) —
so use it only to reproduce the thesis's results.

:class:`PoseWindow` keeps the last ``length`` poses in a preallocated ring buffer for
the correction loop's hot path. Poses are 4×4 transforms in mm.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Literal

import numpy as np

from dpc.spatial import (
    make_transform,
    mean_pose,
    nearest_rotation,
    pose_from_xyzwpr,
    xyzwpr_from_pose,
    xyzwpr_values,
)

__all__ = ["FILTERS", "FilterKind", "PoseWindow", "make_window", "rms", "rms_pose"]

FilterKind = Literal["mean", "rms"]

PoseFilter = Callable[[np.ndarray], np.ndarray]
"""A filter maps an (N, 4, 4) stack of poses (mm) to one 4×4 pose."""


def rms(values: np.ndarray) -> np.ndarray:
    """Thesis eq. 3.36, component-wise over the samples (axis 0):
    ``sgn(P) · sqrt(Σ P_i² / N)``.

    ``values`` is (N,) or (N, k); the result is a scalar array or (k,). The thesis
    writes ``sgn(P_i)`` without saying which sample's sign; here it is the sign of the
    mean of each component (so a component whose mean is exactly 0 gives 0).
    """
    v = np.asarray(values, dtype=float)
    if v.ndim not in (1, 2) or len(v) == 0:
        raise ValueError(f"rms: expected a non-empty (N,) or (N, k) array, got shape {v.shape}")
    return np.sign(v.sum(axis=0)) * np.sqrt((v * v).sum(axis=0) / len(v))


def _unwrap_angles(xyzwpr: np.ndarray, ref: np.ndarray) -> np.ndarray:
    """W, P, R of each row moved to within ±180° of the reference row's angles."""
    out = np.empty_like(xyzwpr)
    out[:, :3] = xyzwpr[:, :3]
    out[:, 3:] = (xyzwpr[:, 3:] - ref[3:] + 180.0) % 360.0 + (ref[3:] - 180.0)
    return out


def _rms_xyzwpr(xyzwpr: np.ndarray, ref: np.ndarray) -> np.ndarray:
    return pose_from_xyzwpr(rms(_unwrap_angles(xyzwpr, ref)))


def rms_pose(poses: np.ndarray) -> np.ndarray:
    """Thesis RMS of a stack of poses (N, 4, 4) → 4×4 (mm): each pose as Fanuc
    ``[X, Y, Z, W, P, R]`` (mm, deg), :func:`rms` component-wise, back to a pose.

    Before the RMS the angles are unwrapped to within ±180° of the first pose's, so
    a W or R hovering at ±180° (a tool pointing down) does not flip sign between
    samples; otherwise this is eq. 3.36 as written. Not meaningful near P = ±90°
    (W and R are then ill-defined) and biased in general — see the module docstring.
    """
    stack = np.asarray(poses, dtype=float)
    if stack.ndim != 3 or stack.shape[1:] != (4, 4) or len(stack) == 0:
        raise ValueError(f"rms_pose: expected a non-empty (N, 4, 4) stack, got shape {stack.shape}")
    xyzwpr = np.array([xyzwpr_from_pose(T) for T in stack])
    return _rms_xyzwpr(xyzwpr, xyzwpr[0])


FILTERS: dict[str, PoseFilter] = {"mean": mean_pose, "rms": rms_pose}
"""Pose filters by kind: each maps an (N, 4, 4) stack of poses to one 4×4 pose."""


def _check_kind(kind: str) -> None:
    if kind not in FILTERS:
        raise ValueError(f"unknown filter kind {kind!r}; known kinds: {', '.join(sorted(FILTERS))}")


def _fast_mean(stack: np.ndarray) -> np.ndarray:
    """Same result as :func:`dpc.spatial.mean_pose` (unweighted), cheaper: the chordal
    L2 rotation mean is the rotation nearest (Frobenius) to the arithmetic mean of
    the rotation matrices (:func:`dpc.spatial.nearest_rotation`: of the mean, not the
    sum, so that close rotations take its Newton–Schulz step) — the minimiser scipy's
    quaternion method finds too."""
    M = stack.sum(axis=0) / len(stack)
    return make_transform(nearest_rotation(M[:3, :3]), M[:3, 3])


class PoseWindow:
    """The last ``length`` pose samples (4×4, mm) with their timestamps (s), filtered
    by ``kind`` (a key of :data:`FILTERS`: ``"mean"`` or ``"rms"``).

    Samples live in a preallocated ring buffer; once full, each :meth:`add` replaces
    the oldest. :meth:`add` checks shape and finiteness only (not rigidity: it is on
    the hot path of the correction loop).
    """

    __slots__ = ("_count", "_head", "_kind", "_length", "_poses", "_times", "_xyzwpr")

    def __init__(self, kind: FilterKind, length: int) -> None:
        _check_kind(kind)
        if isinstance(length, bool) or not isinstance(length, int | np.integer) or length < 1:
            raise ValueError(f"filter window length must be a positive integer, got {length!r}")
        self._kind = kind
        self._length = int(length)
        self._poses = np.empty((self._length, 4, 4))
        self._times = np.empty(self._length)
        # rms works on Fanuc XYZWPR: convert once per sample when it is added.
        self._xyzwpr = np.empty((self._length, 6)) if kind == "rms" else None
        self._head = 0  # next slot to write; the oldest sample once the window is full
        self._count = 0

    @property
    def kind(self) -> str:
        return self._kind

    @property
    def length(self) -> int:
        return self._length

    @property
    def count(self) -> int:
        """Number of samples held (≤ ``length``)."""
        return self._count

    @property
    def full(self) -> bool:
        return self._count == self._length

    def add(self, pose: np.ndarray, timestamp: float) -> None:
        """Add one pose sample (4×4, mm) taken at ``timestamp`` (s)."""
        T = np.asarray(pose, dtype=float)
        if T.shape != (4, 4):
            raise ValueError(f"PoseWindow.add: expected a 4×4 pose, got shape {T.shape}")
        if not np.isfinite(T).all():
            raise ValueError("PoseWindow.add: the pose contains NaN or infinity")
        i = self._head
        self._poses[i] = T
        self._times[i] = timestamp
        if self._xyzwpr is not None:
            self._xyzwpr[i] = xyzwpr_values(T)
        self._head = (i + 1) % self._length
        if self._count < self._length:
            self._count += 1

    def clear(self) -> None:
        """Drop every sample (e.g. after the robot moved)."""
        self._head = 0
        self._count = 0

    def _order(self) -> np.ndarray | slice:
        """Buffer indices of the samples, oldest first."""
        if self._count < self._length:
            return slice(0, self._count)
        return (np.arange(self._length) + self._head) % self._length

    @property
    def times(self) -> np.ndarray:
        """Timestamps (s) of the samples, oldest first (a copy)."""
        return self._times[self._order()].copy()

    @property
    def poses(self) -> np.ndarray:
        """The samples (count, 4, 4), oldest first (a copy)."""
        return self._poses[self._order()].copy()

    def _require(self, what: str) -> None:
        if self._count == 0:
            raise ValueError(f"PoseWindow.{what}: the window is empty; add samples first")

    def value(self) -> np.ndarray:
        """The filtered pose (4×4, mm) of the samples held; ValueError if empty."""
        self._require("value")
        n = self._count
        if self._kind == "mean":
            return _fast_mean(self._poses[:n])
        if self._kind == "rms":
            oldest = self._head if n == self._length else 0
            return _rms_xyzwpr(self._xyzwpr[:n], self._xyzwpr[oldest])
        return FILTERS[self._kind](self.poses)

    def spread_mm(self) -> np.ndarray:
        """Sample standard deviation (ddof = 1) of the translations, (3,) mm: the
        tracker noise seen in this window, for a noise-aware convergence test. With
        one sample the spread is unknown and returned as infinity; ValueError if empty.
        """
        self._require("spread_mm")
        if self._count < 2:
            return np.full(3, math.inf)
        return np.std(self._poses[: self._count, :3, 3], axis=0, ddof=1)

    def spread_deg(self) -> np.ndarray:
        """Sample standard deviation (ddof = 1) of the orientations about their mean,
        (3,) degrees (small-angle rotation vectors); infinity with one sample."""
        self._require("spread_deg")
        if self._count < 2:
            return np.full(3, math.inf)
        R = self._poses[: self._count, :3, :3]
        d = R @ R.mean(axis=0).T  # near identity: the chordal mean is close enough here
        v = 0.5 * np.stack(
            [d[:, 2, 1] - d[:, 1, 2], d[:, 0, 2] - d[:, 2, 0], d[:, 1, 0] - d[:, 0, 1]], 1
        )
        return np.degrees(np.std(v, axis=0, ddof=1))

    def __repr__(self) -> str:
        return f"PoseWindow(kind={self._kind!r}, length={self._length}, count={self._count})"


def make_window(kind: str, length: int) -> PoseWindow:
    """A :class:`PoseWindow` of ``kind`` (a key of :data:`FILTERS`); ValueError naming
    the known kinds if ``kind`` is unknown."""
    _check_kind(kind)
    return PoseWindow(kind, length)  # type: ignore[arg-type]
