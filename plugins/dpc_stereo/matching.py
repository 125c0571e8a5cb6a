"""Epipolar matching of target centres between the left and right images, and
their triangulation.

Centres are undistorted to ideal normalized coordinates first, so the epipolar
geometry is exact for any calibrated pair (the essential matrix ``E = [T]× R``).
A left/right pair is a candidate when the right centre lies within
``epipolar_tol_px`` of the left centre's epipolar line, the triangulated point is
in front of both cameras within the working depth, its reprojection error is
small, and the physical target size implied by the blob size and depth agrees in
both images.

Ambiguities are resolved, not guessed: the candidates form a bipartite graph, and
only a connected component with a single edge is an unambiguous match. Every
hypothesis of a component with more edges is kept, flagged with its group, for a
later stage that knows more (the model's geometry) to decide; one that cannot
decide drops them.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .geometry import StereoGeometry
from .targets import Blobs

__all__ = ["MatchParams", "StereoPoints", "match_and_triangulate"]


@dataclass(frozen=True)
class MatchParams:
    epipolar_tol_px: float = 1.0
    """Largest distance (px) of a right centre from the epipolar line of a left one."""
    min_depth_mm: float = 200.0
    max_depth_mm: float = 20000.0
    max_reprojection_px: float = 1.0
    size_tolerance: float = 0.4
    """Largest relative difference of the target diameters implied by the two blobs."""
    sigma_px: float = 0.05
    """Image noise assumed for the point uncertainty (px)."""


@dataclass
class StereoPoints:
    """Triangulated target candidates (left camera frame, mm)."""

    X: np.ndarray
    """K×3 points."""
    left: np.ndarray
    """Index of each point's blob in the left image."""
    right: np.ndarray
    group: np.ndarray
    """−1 for an unambiguous match, else the id of its ambiguity group (hypotheses
    of one group share blobs; at most one of them is real)."""
    xl: np.ndarray
    """Ideal normalized left coordinates (K×2)."""
    xr: np.ndarray
    reprojection_px: np.ndarray
    diameter_mm: np.ndarray
    """Target diameter implied by the blob sizes and the depth (rough: ±20 %)."""
    sigma_mm: np.ndarray
    """Largest standard deviation of each point (mm) for ``sigma_px`` image noise."""
    blobs: tuple[Blobs, Blobs] | None = None
    unmatched: tuple[list[int], list[int]] = field(default_factory=lambda: ([], []))

    def __len__(self) -> int:
        return len(self.X)

    @property
    def unique(self) -> np.ndarray:
        return self.group < 0

    def conflicts(self) -> np.ndarray:
        """K×K: True where two candidates share a blob (both cannot be real)."""
        same_l = self.left[:, None] == self.left[None, :]
        same_r = self.right[:, None] == self.right[None, :]
        c = same_l | same_r
        np.fill_diagonal(c, False)
        return c


def _components(edges: list[tuple[int, int]]) -> list[list[int]]:
    """Connected components of a bipartite graph given as (left, right) edges: lists of edge indices."""
    parent: dict[tuple[str, int], tuple[str, int]] = {}

    def find(x):
        while parent.setdefault(x, x) != x:
            parent[x] = parent[parent[x]]
            x = parent[x]
        return x

    for a, b in edges:
        ra, rb = find(("l", a)), find(("r", b))
        if ra != rb:
            parent[ra] = rb
    groups: dict[tuple[str, int], list[int]] = {}
    for k, (a, _) in enumerate(edges):
        groups.setdefault(find(("l", a)), []).append(k)
    return list(groups.values())


def match_and_triangulate(
    left: Blobs, right: Blobs, geom: StereoGeometry, params: MatchParams = MatchParams()
) -> StereoPoints:
    """Match the blobs of the two images and triangulate every candidate."""
    xl = geom.left.normalize(left.uv) if len(left) else np.zeros((0, 2))
    xr = geom.right.normalize(right.uv) if len(right) else np.zeros((0, 2))
    empty = StereoPoints(
        np.zeros((0, 3)),
        np.zeros(0, int),
        np.zeros(0, int),
        np.zeros(0, int),
        np.zeros((0, 2)),
        np.zeros((0, 2)),
        np.zeros(0),
        np.zeros(0),
        np.zeros(0),
        (left, right),
        (list(range(len(left))), list(range(len(right)))),
    )
    if len(xl) == 0 or len(xr) == 0:
        return empty
    dist = geom.epipolar_distance_px(xl, xr)
    il, ir = np.nonzero(dist <= params.epipolar_tol_px)
    if len(il) == 0:
        return empty
    X, rep = geom.triangulate(xl[il], xr[ir])
    Zr = geom.to_right(X)[:, 2]
    ok = (
        (X[:, 2] >= params.min_depth_mm)
        & (X[:, 2] <= params.max_depth_mm)
        & (Zr > params.min_depth_mm)
    )
    ok &= rep <= params.max_reprojection_px
    rng_l = np.linalg.norm(X, axis=1)
    rng_r = np.linalg.norm(X - geom.right_center, axis=1)
    d_l = left.axes[il, 0] * rng_l / geom.left.f_mean
    d_r = right.axes[ir, 0] * rng_r / geom.right.f_mean
    diam = 0.5 * (d_l + d_r)
    ok &= np.abs(d_l - d_r) <= params.size_tolerance * diam
    il, ir, X, rep, diam = il[ok], ir[ok], X[ok], rep[ok], diam[ok]
    if len(il) == 0:
        return empty
    edges = list(zip(il.tolist(), ir.tolist(), strict=True))
    group = np.full(len(edges), -1)
    gid = 0
    for comp in _components(edges):
        if len(comp) > 1:
            group[comp] = gid
            gid += 1
    cov = geom.point_covariance(X, params.sigma_px)
    sigma = np.sqrt(np.linalg.eigvalsh(cov)[:, -1])
    used_l, used_r = set(il.tolist()), set(ir.tolist())
    return StereoPoints(
        X,
        il,
        ir,
        group,
        xl[il],
        xr[ir],
        rep,
        diam,
        sigma,
        (left, right),
        (
            [i for i in range(len(left)) if i not in used_l],
            [i for i in range(len(right)) if i not in used_r],
        ),
    )
