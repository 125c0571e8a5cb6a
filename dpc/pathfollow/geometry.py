"""Path geometry for ``follow_path``: lines, circular arcs and polylines of them, the
tool orientation along them, and the speed profile the robot runs them at.

Everything is in one frame (the part frame where a recipe defines the path; the user
frame once the job has placed it), positions in mm, angles in degrees at the public
interface, arc length ``s`` in mm from the path's start, time in s.

- :class:`Line` and :class:`Arc` are the segments; a :class:`PathGeometry` is a
  continuous chain of them (each segment starts where the previous one ends).
- :class:`ToolOrientation` gives the tool's rotation along the path: ``held`` (one
  orientation throughout) or ``tangent`` (the tool's z axis fixed, its x axis along
  the path's tangent: the tool turns with a circle).
- :class:`PosePath` is the two together with a standoff: the tool pose at every ``s``.
- :class:`SpeedProfile` is the commanded schedule ``s(t)``: a dwell at the start, a
  raised-cosine acceleration to the tool speed (no acceleration step at the ends of a
  ramp, like a jerk-limited robot profile), the constant speed, and the mirror
  deceleration; a path too short to reach the speed gets a lower one.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

CONTINUITY_MM = 0.01
"""Largest gap allowed between the end of a segment and the start of the next (mm)."""


def _cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Cross product of 3-vectors (or rows of them), without ``np.cross``'s overhead."""
    a, b = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    return np.stack(
        [
            a[..., 1] * b[..., 2] - a[..., 2] * b[..., 1],
            a[..., 2] * b[..., 0] - a[..., 0] * b[..., 2],
            a[..., 0] * b[..., 1] - a[..., 1] * b[..., 0],
        ],
        axis=-1,
    )


def _unit(v: np.ndarray, what: str) -> np.ndarray:
    v = np.asarray(v, dtype=float)
    n = float(np.linalg.norm(v))
    if not math.isfinite(n) or n < 1e-9:
        raise ValueError(f"{what}: must be a non-zero vector, got {v.tolist()}")
    return v / n


def _perpendicular(v: np.ndarray, normal: np.ndarray, what: str) -> np.ndarray:
    """``v`` made perpendicular to the unit ``normal`` and unit length."""
    w = np.asarray(v, dtype=float) - normal * float(np.dot(v, normal))
    n = float(np.linalg.norm(w))
    if n < 1e-6:
        raise ValueError(f"{what}: {np.round(v, 6).tolist()} is parallel to {normal.tolist()}")
    return w / n


@dataclass(frozen=True)
class Line:
    """A straight segment from ``start`` to ``end`` (mm)."""

    start: np.ndarray
    end: np.ndarray

    def __post_init__(self) -> None:
        object.__setattr__(self, "start", np.asarray(self.start, dtype=float))
        object.__setattr__(self, "end", np.asarray(self.end, dtype=float))
        if self.length < 1e-6:
            raise ValueError(f"line: start and end coincide ({self.start.tolist()})")

    @property
    def length(self) -> float:
        """Length (mm)."""
        return float(np.linalg.norm(self.end - self.start))

    @property
    def direction(self) -> np.ndarray:
        return (self.end - self.start) / self.length

    def point(self, u: np.ndarray) -> np.ndarray:
        """Points (N, 3) at arc lengths ``u`` (mm from this segment's start)."""
        return self.start + np.multiply.outer(np.asarray(u, dtype=float), self.direction)

    def tangent(self, u: np.ndarray) -> np.ndarray:
        """Unit tangents (N, 3) at arc lengths ``u``."""
        return np.broadcast_to(self.direction, (*np.shape(u), 3)).copy()

    def closest(self, p: np.ndarray) -> tuple[float, float]:
        """(arc length, distance) of the segment's point closest to ``p`` (mm)."""
        u = float(np.clip(np.dot(p - self.start, self.direction), 0.0, self.length))
        return u, float(np.linalg.norm(p - self.point(u)))

    def transformed(self, a2b: np.ndarray) -> Line:
        """The same segment in frame b (``a2b`` a rigid 4×4)."""
        R, t = a2b[:3, :3], a2b[:3, 3]
        return Line(R @ self.start + t, R @ self.end + t)


@dataclass(frozen=True)
class Arc:
    """A circular arc: ``center`` (mm), unit ``normal`` of its plane, ``radius_mm`` > 0,
    ``ref`` the in-plane direction of angle 0, from ``start_deg`` through ``sweep_deg``
    (positive: counter-clockwise about the normal; |sweep| ≤ 360, 360 a full circle)."""

    center: np.ndarray
    normal: np.ndarray
    radius_mm: float
    start_deg: float
    sweep_deg: float
    ref: np.ndarray

    def __post_init__(self) -> None:
        n = _unit(self.normal, "arc normal")
        object.__setattr__(self, "center", np.asarray(self.center, dtype=float))
        object.__setattr__(self, "normal", n)
        object.__setattr__(self, "ref", _perpendicular(self.ref, n, "arc ref"))
        r = float(self.radius_mm)
        if not math.isfinite(r) or r <= 0.0:
            raise ValueError(f"arc radius_mm: must be > 0, got {self.radius_mm}")
        sweep = float(self.sweep_deg)
        if not math.isfinite(sweep) or sweep == 0.0 or abs(sweep) > 360.0:
            raise ValueError(f"arc sweep_deg: must be non-zero and within ±360°, got {sweep}")
        object.__setattr__(self, "_y", _cross(n, self.ref))

    @property
    def length(self) -> float:
        return float(self.radius_mm * math.radians(abs(self.sweep_deg)))

    @property
    def _sign(self) -> float:
        return 1.0 if self.sweep_deg > 0 else -1.0

    def _angle(self, u: np.ndarray) -> np.ndarray:
        return math.radians(self.start_deg) + self._sign * np.asarray(u, dtype=float) / float(
            self.radius_mm
        )

    def point(self, u: np.ndarray) -> np.ndarray:
        a = self._angle(u)
        y = self._y
        return (
            self.center
            + self.radius_mm * np.multiply.outer(np.cos(a), self.ref)
            + self.radius_mm * np.multiply.outer(np.sin(a), y)
        )

    def tangent(self, u: np.ndarray) -> np.ndarray:
        a = self._angle(u)
        y = self._y
        return self._sign * (
            np.multiply.outer(-np.sin(a), self.ref) + np.multiply.outer(np.cos(a), y)
        )

    def closest(self, p: np.ndarray) -> tuple[float, float]:
        d = np.asarray(p, dtype=float) - self.center
        y = self._y
        x_in, y_in = float(d @ self.ref), float(d @ y)
        if math.hypot(x_in, y_in) < 1e-12:
            u = 0.0
        else:
            rel = (self._sign * (math.atan2(y_in, x_in) - math.radians(self.start_deg))) % (
                2 * math.pi
            )
            sweep = math.radians(abs(self.sweep_deg))
            if rel <= sweep:
                u = rel * self.radius_mm
            else:  # beyond the end: the nearer end point
                u = self.length if rel - sweep < 2 * math.pi - rel else 0.0
        return u, float(np.linalg.norm(p - self.point(u)))

    def transformed(self, a2b: np.ndarray) -> Arc:
        R, t = a2b[:3, :3], a2b[:3, 3]
        return Arc(
            R @ self.center + t,
            R @ self.normal,
            self.radius_mm,
            self.start_deg,
            self.sweep_deg,
            R @ self.ref,
        )


Segment = Line | Arc


@dataclass(frozen=True)
class PathGeometry:
    """A continuous chain of segments; ``s`` is the arc length from the start (mm)."""

    segments: tuple[Segment, ...]
    _ends: np.ndarray = field(init=False, repr=False)

    def __post_init__(self) -> None:
        segs = tuple(self.segments)
        if not segs:
            raise ValueError("a path needs at least one segment")
        for i in range(1, len(segs)):
            gap = float(np.linalg.norm(segs[i].point(0.0) - segs[i - 1].point(segs[i - 1].length)))
            if gap > CONTINUITY_MM:
                raise ValueError(
                    f"segments[{i}] starts {gap:.3f} mm away from the end of segments[{i - 1}] "
                    f"(at most {CONTINUITY_MM} mm: the path must be continuous)"
                )
        object.__setattr__(self, "segments", segs)
        object.__setattr__(self, "_ends", np.cumsum([s.length for s in segs]))

    @property
    def length(self) -> float:
        """Total arc length (mm)."""
        return float(self._ends[-1])

    def _locate(self, s: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        s = np.clip(np.asarray(s, dtype=float), 0.0, self.length)
        idx = np.minimum(np.searchsorted(self._ends, s, side="right"), len(self.segments) - 1)
        starts = np.concatenate([[0.0], self._ends[:-1]])
        return idx, s - starts[idx]

    def _each(self, s: np.ndarray, what: str) -> np.ndarray:
        s_arr = np.atleast_1d(np.asarray(s, dtype=float))
        idx, u = self._locate(s_arr)
        out = np.empty((len(s_arr), 3))
        for i, seg in enumerate(self.segments):
            m = idx == i
            if np.any(m):
                out[m] = getattr(seg, what)(u[m])
        return out if np.ndim(s) else out[0]

    def point(self, s: np.ndarray | float) -> np.ndarray:
        """Points at arc lengths ``s`` (clipped to the path): (3,) or (N, 3), mm."""
        return self._each(s, "point")

    def tangent(self, s: np.ndarray | float) -> np.ndarray:
        """Unit tangents at arc lengths ``s``: (3,) or (N, 3)."""
        return self._each(s, "tangent")

    def project(self, p: np.ndarray, hint_s: float | None = None) -> tuple[float, float]:
        """(arc length, distance in mm) of the path point closest to ``p``; where several
        points are (about) as close — the seam of a full circle — the one nearest
        ``hint_s`` (e.g. where the schedule says the tool should be)."""
        p = np.asarray(p, dtype=float)
        cands = []
        start = 0.0
        for seg, end in zip(self.segments, self._ends, strict=True):
            u, d = seg.closest(p)
            cands.append((start + u, d))
            if isinstance(seg, Arc) and abs(seg.sweep_deg) == 360.0:
                if u < 1e-9:
                    cands.append((float(end), d))
                elif abs(u - seg.length) < 1e-9:
                    cands.append((start, d))
            start = float(end)
        best = min(d for _, d in cands)
        near = [(s, d) for s, d in cands if d <= best + 1e-6]
        if hint_s is None or len(near) == 1:
            return near[0]
        return min(near, key=lambda c: abs(c[0] - hint_s))

    def transformed(self, a2b: np.ndarray) -> PathGeometry:
        """The path in frame b."""
        return PathGeometry(tuple(seg.transformed(a2b) for seg in self.segments))


@dataclass(frozen=True)
class ToolOrientation:
    """The tool's orientation along a path: its z axis ``tool_z`` (unit, the frame of the
    path) throughout; its x axis ``tool_x`` projected off z (``held``) or the path's
    tangent projected off z (``tangent``)."""

    mode: str
    tool_z: np.ndarray
    tool_x: np.ndarray

    def __post_init__(self) -> None:
        if self.mode not in ("held", "tangent"):
            raise ValueError(f"orientation: 'held' or 'tangent', got {self.mode!r}")
        z = _unit(self.tool_z, "tool_z")
        object.__setattr__(self, "tool_z", z)
        x = np.asarray(self.tool_x, dtype=float)
        if self.mode == "tangent" and np.linalg.norm(_cross(x, z)) < 1e-6 * np.linalg.norm(x):
            x = np.eye(3)[int(np.argmin(np.abs(z)))]  # unused along the path: any x will do
        object.__setattr__(self, "tool_x", _perpendicular(x, z, "tool_x"))
        R = np.column_stack([self.tool_x, _cross(z, self.tool_x), z])
        object.__setattr__(self, "_held", R)

    def rotations(self, tangents: np.ndarray) -> np.ndarray:
        """Tool rotations (N, 3, 3) for unit path tangents (N, 3)."""
        t = np.atleast_2d(tangents)
        z = self.tool_z
        if self.mode == "held":
            return np.repeat(self._held[None], len(t), axis=0)
        else:
            x = t - np.outer(t @ z, z)
            n = np.linalg.norm(x, axis=1)
            if np.any(n < 1e-6):
                raise ValueError(
                    "orientation 'tangent': the path runs along the tool axis somewhere, "
                    "so the tangent gives no x axis"
                )
            x = x / n[:, None]
        y = _cross(np.broadcast_to(z, x.shape), x)
        return np.stack([x, y, np.broadcast_to(z, t.shape)], axis=2)

    def transformed(self, a2b: np.ndarray) -> ToolOrientation:
        R = a2b[:3, :3]
        return ToolOrientation(self.mode, R @ self.tool_z, R @ self.tool_x)


BLEND_STEP_MM = 0.05
"""Arc-length step of the table of blended headings (mm)."""


@dataclass(frozen=True)
class PosePath:
    """Tool poses along a path: the tool point ``standoff_mm`` back from the path along
    ``-tool_z``, its rotation from ``orientation``.

    ``blend_mm`` (orientation ``tangent`` only; 0: exactly tangent): corner blending —
    the tool's heading about its axis is the moving average of the tangent's heading
    over ``blend_mm`` of arc length, so where a line meets an arc its turn rate ramps
    over ``blend_mm`` instead of stepping (a step the arm's lag turns into an
    orientation error at the join). Away from the joins (on a line, on an arc in a
    plane normal to the tool axis) and at the path's two ends the heading is the
    tangent's: the table is padded with the ends' own rates."""

    geometry: PathGeometry
    orientation: ToolOrientation
    standoff_mm: float = 0.0
    blend_mm: float = 0.0

    def __post_init__(self) -> None:
        # fail now, not half way along: every tangent gives the tool an x axis
        s = np.linspace(0.0, self.geometry.length, 64)
        self.orientation.rotations(self.geometry.tangent(s))
        if not math.isfinite(self.blend_mm) or self.blend_mm < 0.0:
            raise ValueError(f"blend_mm: must be ≥ 0, got {self.blend_mm}")
        table = None
        if self.blend_mm > 0.0 and self.orientation.mode == "tangent":
            table = self._blend_table()
        object.__setattr__(self, "_blend", table)

    def _blend_table(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """(arc lengths, blended headings rad, e1, e2): the heading of the tool's x axis
        in the plane normal to ``tool_z`` (basis e1, e2), moving-averaged."""
        L = self.geometry.length
        n = max(2, math.ceil(L / BLEND_STEP_MM) + 1)
        grid = np.linspace(0.0, L, n)
        h = grid[1] - grid[0]
        x = self.orientation.rotations(self.geometry.tangent(grid))[:, :, 0]
        z = self.orientation.tool_z
        e1 = self.orientation.tool_x
        e2 = _cross(z, e1)
        psi = np.unwrap(np.arctan2(x @ e2, x @ e1))
        m = max(1, round(self.blend_mm / h / 2.0))
        k = np.arange(1, m + 1)
        head = psi[0] - (psi[1] - psi[0]) * k[::-1]  # the ends' own rates continue
        tail = psi[-1] + (psi[-1] - psi[-2]) * k
        padded = np.concatenate([head, psi, tail])
        kernel = np.full(2 * m + 1, 1.0 / (2 * m + 1))
        return grid, np.convolve(padded, kernel, mode="valid"), e1, e2

    def _rotations(self, s_arr: np.ndarray) -> np.ndarray:
        R = self.orientation.rotations(np.atleast_2d(self.geometry.tangent(s_arr)))
        table = self._blend  # type: ignore[attr-defined]
        if table is None:
            return R
        grid, psi, e1, e2 = table
        a = np.interp(np.clip(s_arr, 0.0, grid[-1]), grid, psi)
        x = np.outer(np.cos(a), e1) + np.outer(np.sin(a), e2)
        z = np.broadcast_to(self.orientation.tool_z, x.shape)
        return np.stack([x, _cross(z, x), z], axis=2)

    @property
    def length(self) -> float:
        return self.geometry.length

    def poses(self, s: np.ndarray | float) -> np.ndarray:
        """Tool poses (4×4, or N×4×4) at arc lengths ``s`` (mm)."""
        s_arr = np.atleast_1d(np.asarray(s, dtype=float))
        pts = np.atleast_2d(self.geometry.point(s_arr))
        R = self._rotations(s_arr)
        out = np.zeros((len(s_arr), 4, 4))
        out[:, :3, :3] = R
        out[:, :3, 3] = pts - self.standoff_mm * R[:, :, 2]
        out[:, 3, 3] = 1.0
        return out if np.ndim(s) else out[0]

    def pose_on(self, segment: int, u: float) -> np.ndarray:
        """The tool pose (4×4, mm) at arc length ``u`` (mm) of segment ``segment``
        without the corner blending — at a join, that segment's end (its own tangent),
        not the next one's start: the pose a controller's motion statement ends at (it
        interpolates the orientation between them and blends corners its own way)."""
        seg = self.geometry.segments[segment]
        u_arr = np.array([float(u)])
        R = self.orientation.rotations(np.atleast_2d(seg.tangent(u_arr)))[0]
        out = np.eye(4)
        out[:3, :3] = R
        out[:3, 3] = (
            np.asarray(seg.point(u_arr), dtype=float).reshape(3) - self.standoff_mm * R[:, 2]
        )
        return out

    def project(self, tool_point: np.ndarray, hint_s: float | None = None) -> tuple[float, float]:
        """(arc length, distance mm) of the tool-path point closest to ``tool_point``.
        The tool path is the geometry offset by the standoff along the (constant) tool
        axis, so it is the geometry shifted: project the point shifted back."""
        return self.geometry.project(
            np.asarray(tool_point, dtype=float) + self.standoff_mm * self.orientation.tool_z, hint_s
        )

    def transformed(self, a2b: np.ndarray) -> PosePath:
        """The same tool poses in frame b: ``a2b @ poses(s)``."""
        return PosePath(
            self.geometry.transformed(a2b),
            self.orientation.transformed(a2b),
            self.standoff_mm,
            self.blend_mm,
        )


@dataclass(frozen=True)
class SpeedProfile:
    """The commanded schedule ``s(t)`` (mm) of a path of ``length_mm`` at ``speed_mm_s``:
    ``dwell_s`` at the start, a raised-cosine speed ramp whose peak acceleration is
    ``accel_mm_s2`` (ramp time π·v / (2·a), ramp length π·v² / (4·a)), the constant
    speed, the mirrored ramp down. When the path is shorter than the two ramps the speed
    is lowered to ``√(2·a·L/π)`` (:attr:`speed`)."""

    length_mm: float
    speed_mm_s: float
    accel_mm_s2: float
    dwell_s: float = 0.0

    def __post_init__(self) -> None:
        for name in ("length_mm", "speed_mm_s", "accel_mm_s2"):
            v = float(getattr(self, name))
            if not math.isfinite(v) or v <= 0.0:
                raise ValueError(f"{name}: must be > 0, got {v}")
        if not math.isfinite(self.dwell_s) or self.dwell_s < 0.0:
            raise ValueError(f"dwell_s: must be ≥ 0, got {self.dwell_s}")

    @property
    def speed(self) -> float:
        """The top speed reached (mm/s)."""
        v, a, L = self.speed_mm_s, self.accel_mm_s2, self.length_mm
        return min(v, math.sqrt(2.0 * a * L / math.pi))

    @property
    def ramp_s(self) -> float:
        return math.pi * self.speed / (2.0 * self.accel_mm_s2)

    @property
    def cruise_s(self) -> float:
        v = self.speed
        return max(0.0, (self.length_mm - v * self.ramp_s) / v)

    @property
    def duration_s(self) -> float:
        """Dwell + both ramps + cruise (s)."""
        return self.dwell_s + 2.0 * self.ramp_s + self.cruise_s

    def s(self, t: np.ndarray | float) -> np.ndarray | float:
        """Commanded arc length (mm) at times ``t`` since the schedule started (s)."""
        t_arr = np.asarray(t, dtype=float) - self.dwell_s
        v, Ta, Tc, L = self.speed, self.ramp_s, self.cruise_s, self.length_mm
        w = math.pi / Ta

        def ramp(tau: np.ndarray) -> np.ndarray:
            tau = np.clip(tau, 0.0, Ta)
            return 0.5 * v * (tau - np.sin(w * tau) / w)

        up = ramp(t_arr)
        cruise = v * np.clip(t_arr - Ta, 0.0, Tc)
        t_down = np.clip(t_arr - Ta - Tc, 0.0, Ta)
        down = v * t_down - ramp(t_down)
        out = np.clip(up + cruise + down, 0.0, L)
        return out if np.ndim(t) else float(out)

    def speed_at(self, t: np.ndarray | float) -> np.ndarray | float:
        """Commanded speed (mm/s) at times ``t``."""
        t_arr = np.asarray(t, dtype=float) - self.dwell_s
        v, Ta, Tc = self.speed, self.ramp_s, self.cruise_s
        w = math.pi / Ta
        up = np.where((t_arr > 0) & (t_arr < Ta), 0.5 * v * (1 - np.cos(w * t_arr)), 0.0)
        cru = np.where((t_arr >= Ta) & (t_arr <= Ta + Tc), v, 0.0)
        td = t_arr - Ta - Tc
        dn = np.where((td > 0) & (td < Ta), 0.5 * v * (1 + np.cos(w * td)), 0.0)
        out = up + cru + dn
        return out if np.ndim(t) else float(out)


@dataclass(frozen=True)
class TimedPath:
    """What a robot runs: tool poses (``tool2uframe``, mm) along ``path`` on the
    schedule ``profile``; ``pose(t)`` at ``t`` seconds after the start."""

    path: PosePath
    profile: SpeedProfile

    @property
    def duration_s(self) -> float:
        return self.profile.duration_s

    def pose(self, t_s: float) -> np.ndarray:
        """Commanded tool pose at ``t_s`` after the start (held before and after)."""
        return self.path.poses(float(self.profile.s(t_s)))

    def poses(self, t_s: np.ndarray) -> np.ndarray:
        """Commanded tool poses (N, 4, 4) at times ``t_s`` (s after the start)."""
        return self.path.poses(np.atleast_1d(self.profile.s(np.asarray(t_s, dtype=float))))


def arc_through(
    p0: np.ndarray, p1: np.ndarray, p2: np.ndarray, sweep_deg: float | None = None
) -> Arc:
    """The arc from ``p0`` through ``p1`` toward ``p2`` on the circle of the three points
    (mm), turning the way ``p0 → p1 → p2`` goes: for ``sweep_deg`` degrees (0 < sweep ≤
    360; KRL's ``CIRC aux, end, CA``), or, when None, up to ``p2`` (a circular motion
    statement that ends at its target). ValueError when the points are (nearly) on a line
    or the sweep is out of range."""
    p0, p1, p2 = (np.asarray(p, dtype=float).reshape(3) for p in (p0, p1, p2))
    a, b = p1 - p0, p2 - p0
    n = _cross(a, b)
    nn = float(n @ n)
    if nn < 1e-12 * max(float(a @ a) * float(b @ b), 1e-30) or nn < 1e-12:
        raise ValueError("the circle's three points are on a line")
    center = p0 + (float(a @ a) * _cross(b, n) + float(b @ b) * _cross(n, a)) / (2.0 * nn)
    radius = float(np.linalg.norm(p0 - center))
    normal, ref = n / math.sqrt(nn), (p0 - center) / radius
    if sweep_deg is None:
        d = p2 - center
        sweep_deg = math.degrees(math.atan2(float(d @ _cross(normal, ref)), float(d @ ref))) % 360.0
        if sweep_deg < 1e-6:
            sweep_deg = 360.0
    elif not 0.0 < float(sweep_deg) <= 360.0:
        raise ValueError(f"a circular angle must be in (0, 360]°, got {float(sweep_deg):g}")
    return Arc(center, normal, radius, 0.0, float(sweep_deg), ref)
