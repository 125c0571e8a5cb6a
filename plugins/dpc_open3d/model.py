"""The reference model of a part, sampled from its description, and the symmetries
of its box. Pure numpy (no open3d): the synthetic scanner and the tests use it too.

Frames: everything here is in the part frame (box centre, axes along the edges), mm.
A hole's bore is a cylinder of the hole's diameter from the mouth centre ``depth`` mm
along the insertion axis, with a flat bottom.
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass
from functools import lru_cache

import numpy as np

from dpc.part import PartSpec, frame_from_z


@dataclass(frozen=True)
class HoleGeom:
    """A hole in arrays: mouth centre, insertion axis (unit, into the part), radius,
    depth, the face it opens on (axis index, sign of the outward normal)."""

    id: str
    center: np.ndarray
    axis: np.ndarray
    radius: float
    depth: float
    face: tuple[int, float]


def hole_geoms(part: PartSpec) -> list[HoleGeom]:
    """The holes of ``part`` as :class:`HoleGeom` (the face from the axis direction)."""
    out = []
    for h in part.holes:
        a = np.asarray(h.axis, dtype=float)
        k = int(np.argmax(np.abs(a)))
        out.append(
            HoleGeom(
                id=h.id,
                center=np.asarray(h.center, dtype=float),
                axis=a / np.linalg.norm(a),
                radius=h.diameter / 2.0,
                depth=h.depth,
                face=(k, -float(np.sign(a[k]))),
            )
        )
    return out


# --- symmetries --------------------------------------------------------------------------


@lru_cache(maxsize=64)
def _box_symmetries(size: tuple[float, float, float], tol: float) -> tuple[np.ndarray, ...]:
    out = []
    for perm in itertools.permutations(range(3)):
        for signs in itertools.product((1.0, -1.0), repeat=3):
            R = np.zeros((3, 3))
            for i, j in enumerate(perm):
                R[i, j] = signs[i]
            if np.linalg.det(R) < 0:
                continue
            if all(abs(size[i] - size[j]) <= tol for i, j in enumerate(perm)):
                out.append(R)
    # identity first, then a fixed order
    out.sort(key=lambda R: (not np.allclose(R, np.eye(3)), tuple(R.ravel())))
    return tuple(out)


def box_symmetries(
    size: tuple[float, float, float] | np.ndarray, tol: float = 0.05
) -> list[np.ndarray]:
    """The rotations (3×3, part frame) that map the box onto itself: 24 for a cube, 8
    for a square prism, 4 for a box with three different edges. Identity first."""
    return list(_box_symmetries(tuple(float(s) for s in size), float(tol)))


def hole_pattern_symmetries(
    part: PartSpec, tol_mm: float = 0.5
) -> list[tuple[np.ndarray, dict[str, str]]]:
    """Box symmetries other than the identity that map the hole pattern onto itself
    (same centres, axes and diameters), with the hole-id permutation each induces.
    A part with any is ambiguous to every scan: its holes can be told apart by id
    only up to that permutation."""
    holes = hole_geoms(part)
    out = []
    for R in box_symmetries(part.size)[1:]:
        mapping: dict[str, str] = {}
        for h in holes:
            c, a = R @ h.center, R @ h.axis
            match = next(
                (
                    g.id
                    for g in holes
                    if np.linalg.norm(g.center - c) <= tol_mm
                    and np.dot(g.axis, a) > 0.999
                    and abs(g.radius - h.radius) <= 0.05
                ),
                None,
            )
            if match is None:
                break
            mapping[h.id] = match
        else:
            out.append((R, mapping))
    return out


# --- sampling ----------------------------------------------------------------------------


@dataclass(frozen=True)
class SampledModel:
    """Points on the part surface with outward normals (into the air), part frame, and
    for each point what it lies on: ``-1`` a face, else the index of the hole (wall or
    bottom)."""

    points: np.ndarray
    normals: np.ndarray
    label: np.ndarray
    spacing_mm: float


def _face_grid(extent_u: float, extent_v: float, h: float) -> np.ndarray:
    nu = max(2, round(extent_u / h))
    nv = max(2, round(extent_v / h))
    u = (np.arange(nu) + 0.5) / nu * extent_u - extent_u / 2
    v = (np.arange(nv) + 0.5) / nv * extent_v - extent_v / 2
    uu, vv = np.meshgrid(u, v, indexing="ij")
    return np.column_stack([uu.ravel(), vv.ravel()])


def sample_model(
    part: PartSpec, spacing_mm: float, wall_spacing_mm: float | None = None
) -> SampledModel:
    """Sample the part's surface: the six faces on a regular grid of ``spacing_mm``
    (half a spacing in from the edges, mouths cut out), every bore wall and bottom at
    ``wall_spacing_mm`` (default: the same)."""
    h = float(spacing_mm)
    hw = float(wall_spacing_mm or spacing_mm)
    size = np.asarray(part.size, dtype=float)
    half = size / 2
    holes = hole_geoms(part)
    pts, nrm, lab = [], [], []
    for k in range(3):
        u_ax, v_ax = [j for j in range(3) if j != k]
        grid = _face_grid(size[u_ax], size[v_ax], h)
        for sign in (1.0, -1.0):
            p = np.zeros((len(grid), 3))
            p[:, u_ax], p[:, v_ax] = grid[:, 0], grid[:, 1]
            p[:, k] = sign * half[k]
            keep = np.ones(len(p), dtype=bool)
            for hole in holes:
                if hole.face == (k, sign):
                    keep &= np.linalg.norm(p - hole.center, axis=1) > hole.radius
            p = p[keep]
            n = np.zeros_like(p)
            n[:, k] = sign
            pts.append(p)
            nrm.append(n)
            lab.append(np.full(len(p), -1))
    for i, hole in enumerate(holes):
        R = frame_from_z(hole.axis)
        # wall
        n_theta = max(12, round(2 * np.pi * hole.radius / hw))
        n_z = max(2, round(hole.depth / hw))
        theta = np.arange(n_theta) / n_theta * 2 * np.pi
        z = (np.arange(n_z) + 0.5) / n_z * hole.depth
        tt, zz = np.meshgrid(theta, z, indexing="ij")
        radial = np.column_stack([np.cos(tt.ravel()), np.sin(tt.ravel()), np.zeros(tt.size)])
        local = radial * hole.radius
        local[:, 2] = zz.ravel()
        pts.append(local @ R.T + hole.center)
        nrm.append(-(radial @ R.T))
        lab.append(np.full(len(local), i))
        # bottom
        g = _face_grid(2 * hole.radius, 2 * hole.radius, hw)
        g = g[np.linalg.norm(g, axis=1) < hole.radius]
        local = np.column_stack([g, np.full(len(g), hole.depth)])
        pts.append(local @ R.T + hole.center)
        nrm.append(np.tile(-hole.axis, (len(g), 1)))
        lab.append(np.full(len(g), i))
    return SampledModel(
        points=np.concatenate(pts),
        normals=np.concatenate(nrm),
        label=np.concatenate(lab),
        spacing_mm=h,
    )
