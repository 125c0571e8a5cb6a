"""A synthetic 3-D scanner: partial scans of a part, with ground truth.

The scanner sits at the origin of the cloud frame and casts a regular grid of rays
(with sub-pixel jitter) at the part; every ray is intersected exactly with the box and
its bores (cylinder wall, flat bottom), so point density falls off on faces seen at a
grazing angle and a bore shows the part of its wall and bottom the scanner can see.
Then: range noise along the ray, spheres between scanner and part that occlude it,
and outliers (uniform in the scene box, and "flying pixels" displaced along their ray).

Deterministic for a given ``numpy.random.Generator``. Pure numpy; used by the sample
generator (``samples/clouds/generate.py``), the benchmark and the tests.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from dpc.part import PartSpec
from dpc.spatial import invert, make_transform

from .model import HoleGeom, box_symmetries, hole_geoms

LABEL_OUTLIER = -2
LABEL_FACE = -1


@dataclass(frozen=True)
class Occluder:
    """A sphere in the cloud frame that blocks rays (mm)."""

    center: tuple[float, float, float]
    radius: float


@dataclass
class SyntheticScan:
    """A rendered scan: points (cloud frame, mm), what each point lies on (``-2``
    outlier, ``-1`` a face, else the hole index), the true ``part2cloud``, and per
    hole what the scanner saw of it."""

    points: np.ndarray
    label: np.ndarray
    part2cloud: np.ndarray
    noise_mm: float
    occluders: list[Occluder]
    holes: dict[str, dict[str, Any]] = field(default_factory=dict)

    def visible_holes(self) -> list[str]:
        return [h for h, v in self.holes.items() if v["visible"]]


def _camera_basis(z: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    z = z / np.linalg.norm(z)
    ref = np.array([0.0, 1.0, 0.0]) if abs(z[1]) < 0.9 else np.array([1.0, 0.0, 0.0])
    x = np.cross(ref, z)
    x /= np.linalg.norm(x)
    return x, np.cross(z, x)


def cast(
    part: PartSpec, part2cloud: np.ndarray, dirs: np.ndarray, occluders: list[Occluder] = ()
) -> tuple[np.ndarray, np.ndarray]:
    """Cast rays from the cloud origin along unit ``dirs`` (N×3, cloud frame). Returns
    the range ``t`` of the first hit on the part (inf: miss or occluded) and its label."""
    holes = hole_geoms(part)
    cloud2part = invert(part2cloud)
    o = cloud2part[:3, 3]
    d = dirs @ cloud2part[:3, :3].T
    half = np.asarray(part.size, dtype=float) / 2
    with np.errstate(divide="ignore", invalid="ignore"):
        inv = 1.0 / d
        t1 = (-half - o) * inv
        t2 = (half - o) * inv
    tlo = np.minimum(t1, t2)
    thi = np.maximum(t1, t2)
    t_in = tlo.max(axis=1)
    t_out = thi.min(axis=1)
    hit = (t_in <= t_out) & (t_in > 0)
    face_axis = tlo.argmax(axis=1)
    t = np.where(hit, t_in, np.inf)
    label = np.full(len(d), LABEL_FACE)
    p = o + d * t_in[:, None]
    for i, h in enumerate(holes):
        k, sign = h.face
        on_face = hit & (face_axis == k) & (np.sign(-d[:, k]) == sign)
        idx = np.nonzero(on_face)[0]
        if not len(idx):
            continue
        w0 = p[idx] - h.center
        in_mouth = np.linalg.norm(w0, axis=1) < h.radius
        idx, w0 = idx[in_mouth], w0[in_mouth]
        if not len(idx):
            continue
        di = d[idx]
        a = h.axis
        # radial parts of the start point and direction
        z0 = w0 @ a
        dz = di @ a
        wp = w0 - z0[:, None] * a
        dp = di - dz[:, None] * a
        A = np.einsum("ij,ij->i", dp, dp)
        B = 2 * np.einsum("ij,ij->i", wp, dp)
        C = np.einsum("ij,ij->i", wp, wp) - h.radius**2
        with np.errstate(divide="ignore", invalid="ignore"):
            s_wall = (-B + np.sqrt(np.maximum(B * B - 4 * A * C, 0.0))) / (2 * A)
            s_bottom = (h.depth - z0) / dz
        s_wall = np.where(A > 1e-12, s_wall, np.inf)
        s = np.minimum(s_wall, s_bottom)
        t[idx] = t_in[idx] + s
        label[idx] = i
    if occluders:
        for occ in occluders:
            c = np.asarray(occ.center, dtype=float)
            b = dirs @ c
            disc = b * b - (c @ c - occ.radius**2)
            t_occ = np.where(disc > 0, b - np.sqrt(np.maximum(disc, 0)), np.inf)
            blocked = (t_occ > 0) & (t_occ < t)
            t[blocked] = np.inf
    return t, label


def render(
    part: PartSpec,
    part2cloud: np.ndarray,
    rng: np.random.Generator,
    n_points: int = 60000,
    noise_mm: float = 0.04,
    outlier_fraction: float = 0.02,
    occluders: list[Occluder] = (),
) -> SyntheticScan:
    """Scan ``part`` at ``part2cloud`` with about ``n_points`` points on the part."""
    c = part2cloud[:3, 3]
    dist = float(np.linalg.norm(c))
    r_bound = float(np.linalg.norm(part.size)) / 2
    if dist <= r_bound * 1.2:
        raise ValueError("the part is too close to the scanner")
    zc = c / dist
    xc, yc = _camera_basis(zc)
    half_tan = np.tan(np.arcsin(r_bound / dist)) * 1.05

    def rays(step: float, jitter: bool) -> np.ndarray:
        g = np.arange(-half_tan, half_tan + 1e-12, step)
        uu, vv = np.meshgrid(g, g, indexing="ij")
        u, v = uu.ravel(), vv.ravel()
        if jitter:
            u = u + rng.uniform(-0.5, 0.5, u.size) * step
            v = v + rng.uniform(-0.5, 0.5, v.size) * step
        dirs = zc + u[:, None] * xc + v[:, None] * yc
        return dirs / np.linalg.norm(dirs, axis=1, keepdims=True)

    coarse_step = 2 * half_tan / 150
    t, _ = cast(part, part2cloud, rays(coarse_step, False), occluders)
    frac = max(np.isfinite(t).mean(), 1e-3)
    step = 2 * half_tan / np.sqrt(n_points / frac)
    dirs = rays(step, True)
    t, label = cast(part, part2cloud, dirs, occluders)
    ok = np.isfinite(t)
    dirs, t, label = dirs[ok], t[ok], label[ok]
    t = t + rng.normal(0.0, noise_mm, t.size)
    pts = dirs * t[:, None]

    n_out = round(outlier_fraction * len(pts))
    if n_out:
        n_uni = n_out // 2
        lo, hi = pts.min(axis=0) - 10, pts.max(axis=0) + 10
        uni = rng.uniform(lo, hi, (n_uni, 3))
        pick = rng.integers(0, len(pts), n_out - n_uni)
        fly = (
            pts[pick]
            + dirs[pick] * (rng.uniform(2, 20, len(pick)) * rng.choice([-1, 1], len(pick)))[:, None]
        )
        pts = np.concatenate([pts, uni, fly])
        label = np.concatenate([label, np.full(n_out, LABEL_OUTLIER)])
        order = rng.permutation(len(pts))
        pts, label = pts[order], label[order]

    scan = SyntheticScan(pts, label, part2cloud.copy(), noise_mm, list(occluders))
    scan.holes = hole_visibility(part, part2cloud, label, occluders)
    return scan


def mouth_occlusion(
    part2cloud: np.ndarray, hole: HoleGeom, occluders: list[Occluder], n: int = 64
) -> float:
    """Fraction of the hole mouth hidden from the scanner by the occluders."""
    if not occluders:
        return 0.0
    from dpc.part import frame_from_z

    R = frame_from_z(hole.axis)
    ang = np.arange(n) / n * 2 * np.pi
    rad = hole.radius * np.sqrt((np.arange(n) + 0.5) / n)
    local = np.column_stack([rad * np.cos(ang * 7.0), rad * np.sin(ang * 7.0), np.zeros(n)])
    pts = (local @ R.T + hole.center) @ part2cloud[:3, :3].T + part2cloud[:3, 3]
    ranges = np.linalg.norm(pts, axis=1)
    dirs = pts / ranges[:, None]
    blocked = np.zeros(n, dtype=bool)
    for occ in occluders:
        cc = np.asarray(occ.center, dtype=float)
        b = dirs @ cc
        disc = b * b - (cc @ cc - occ.radius**2)
        t_occ = np.where(disc > 0, b - np.sqrt(np.maximum(disc, 0)), np.inf)
        blocked |= (t_occ > 0) & (t_occ < ranges)
    return float(blocked.mean())


def face_cosine(part2cloud: np.ndarray, hole: HoleGeom) -> float:
    """Cosine between the outward normal of the hole's face and the direction to the
    scanner (> 0: the face is seen)."""
    n_out = -(part2cloud[:3, :3] @ hole.axis)
    c = part2cloud[:3, :3] @ hole.center + part2cloud[:3, 3]
    return float(np.dot(n_out, -c / np.linalg.norm(c)))


def hole_visibility(
    part: PartSpec, part2cloud: np.ndarray, label: np.ndarray, occluders: list[Occluder]
) -> dict[str, dict[str, Any]]:
    out = {}
    for i, h in enumerate(hole_geoms(part)):
        cos = face_cosine(part2cloud, h)
        occ = mouth_occlusion(part2cloud, h, occluders)
        n_bore = int(np.sum(label == i))
        out[h.id] = {
            "face_cosine": round(cos, 4),
            "mouth_occluded": round(occ, 3),
            "bore_points": n_bore,
            "visible": bool(cos > 0.2 and occ < 0.2 and n_bore >= 30),
        }
    return out


def seen_hole_locations(
    part: PartSpec, part2cloud: np.ndarray, occluders: list[Occluder], min_cos: float = 0.2
) -> list[tuple[np.ndarray, float]]:
    """(centre in the cloud, radius) of the holes on faces the scanner sees well."""
    out = []
    for h in hole_geoms(part):
        if face_cosine(part2cloud, h) > min_cos and mouth_occlusion(part2cloud, h, occluders) < 0.2:
            out.append((part2cloud[:3, :3] @ h.center + part2cloud[:3, 3], h.radius))
    return out


def indistinguishable_symmetries(
    part: PartSpec, part2cloud: np.ndarray, occluders: list[Occluder] = (), tol_mm: float = 1.5
) -> list[np.ndarray]:
    """Box symmetries S (not the identity) for which ``part2cloud · S`` shows the
    scanner the same holes on the same seen faces: no scan from here can tell them
    from the truth. Faces seen at a grazing angle (cos < 0.35) are not counted as
    evidence for either, to keep the verdict conservative."""
    out = []
    for S in box_symmetries(part.size)[1:]:
        alt = part2cloud @ make_transform(S)
        a = seen_hole_locations(part, part2cloud, occluders, 0.35)
        b = seen_hole_locations(part, alt, occluders, 0.35)
        a_all = seen_hole_locations(part, part2cloud, occluders, 0.0)
        b_all = seen_hole_locations(part, alt, occluders, 0.0)

        def has(locs: list[tuple[np.ndarray, float]], c: np.ndarray, r: float) -> bool:
            return any(np.linalg.norm(c - c2) < tol_mm and abs(r - r2) < 0.3 for c2, r2 in locs)

        if all(has(b_all, c, r) for c, r in a) and all(has(a_all, c, r) for c, r in b):
            out.append(S)
    return out


def random_pose(
    rng: np.random.Generator,
    distance_mm: tuple[float, float] = (350.0, 650.0),
    cone_deg: float = 8.0,
) -> np.ndarray:
    """A uniformly random orientation at a random distance in a cone about the
    scanner's +Z axis."""
    from scipy.spatial.transform import Rotation

    R = Rotation.random(random_state=rng).as_matrix()
    th = np.deg2rad(cone_deg) * np.sqrt(rng.uniform())
    ph = rng.uniform(0, 2 * np.pi)
    direction = np.array([np.sin(th) * np.cos(ph), np.sin(th) * np.sin(ph), np.cos(th)])
    return make_transform(R, direction * rng.uniform(*distance_mm))


def random_occluders(
    part: PartSpec,
    part2cloud: np.ndarray,
    rng: np.random.Generator,
    count: int,
    size_fraction: tuple[float, float] = (0.12, 0.25),
) -> list[Occluder]:
    """Spheres between scanner and part, each shading a patch of the visible part."""
    out = []
    s = float(min(part.size))
    for _ in range(count):
        target = part2cloud[:3, 3] + rng.uniform(-0.4, 0.4, 3) * s
        frac = rng.uniform(0.5, 0.8)
        r = rng.uniform(*size_fraction) * s * frac  # shadow on the part ≈ r / frac
        out.append(Occluder(tuple((target * frac).tolist()), float(r)))
    return out


def _segment_distance(p0: np.ndarray, p1: np.ndarray, q0: np.ndarray, q1: np.ndarray) -> float:
    """Smallest distance between segments p0–p1 and q0–q1 (sampled finely)."""
    s = np.linspace(0.0, 1.0, 101)
    a = p0 + s[:, None] * (p1 - p0)
    b = q0 + s[:, None] * (q1 - q0)
    return float(np.min(np.linalg.norm(a[:, None, :] - b[None, :, :], axis=2)))


def check_bores(part: PartSpec, clearance_mm: float = 1.0) -> None:
    """ValueError if two bores of ``part`` would meet inside it (the scanner model
    treats every bore as a separate blind hole)."""
    holes = hole_geoms(part)
    for i, h in enumerate(holes):
        for g in holes[i + 1 :]:
            d = _segment_distance(
                h.center, h.center + h.axis * h.depth, g.center, g.center + g.axis * g.depth
            )
            if d < h.radius + g.radius + clearance_mm:
                raise ValueError(
                    f"part {part.name!r}: the bores of {h.id} and {g.id} meet ({d:.1f} mm apart)"
                )


def seen_holes(
    part: PartSpec, part2cloud: np.ndarray, occluders: list[Occluder], min_cos: float = 0.35
) -> list[str]:
    """Ids of the holes on faces the scanner sees well, with the mouth unoccluded."""
    return [
        h.id
        for h in hole_geoms(part)
        if face_cosine(part2cloud, h) > min_cos and mouth_occlusion(part2cloud, h, occluders) < 0.2
    ]


def make_scene(
    part: PartSpec,
    rng: np.random.Generator,
    n_points: int,
    noise_mm: float,
    holes_visible: tuple[int, int] = (2, 99),
    resolvable: bool | None = True,
    occluders: int = 1,
    outlier_fraction: float = 0.02,
    max_tries: int = 500,
) -> SyntheticScan:
    """A random scan of ``part`` with between ``holes_visible[0]`` and ``[1]`` holes
    visible (seen well and rendered with enough bore points), which a symmetric pose
    of the part could (``resolvable=False``) or could not (``True``) explain equally;
    ``None``: either."""
    check_bores(part)
    lo, hi = holes_visible
    for _ in range(max_tries):
        T = random_pose(rng)
        occ = random_occluders(part, T, rng, occluders)
        n_seen = len(seen_holes(part, T, occ))
        if not lo <= n_seen <= hi:
            continue
        if (
            resolvable is not None
            and (not indistinguishable_symmetries(part, T, occ)) != resolvable
        ):
            continue
        scan = render(
            part,
            T,
            rng,
            n_points=n_points,
            noise_mm=noise_mm,
            outlier_fraction=outlier_fraction,
            occluders=occ,
        )
        if lo <= len(scan.visible_holes()) <= hi:
            return scan
    raise RuntimeError(
        f"no scene of part {part.name!r} with {lo}–{hi} visible holes found in {max_tries} tries"
    )


def ground_truth(scan: SyntheticScan, part: PartSpec, **extra: Any) -> dict[str, Any]:
    """A JSON-able record of what a scan shows: the true pose, every hole's centre and
    axis in the cloud frame, and how the scanner saw it."""
    R, t = scan.part2cloud[:3, :3], scan.part2cloud[:3, 3]
    holes = []
    for h in hole_geoms(part):
        holes.append(
            {
                "id": h.id,
                "center": (R @ h.center + t).round(6).tolist(),
                "axis": (R @ h.axis).round(9).tolist(),
                **scan.holes[h.id],
            }
        )
    return {
        "part": part.name,
        "part2cloud": scan.part2cloud.round(9).tolist(),
        "points": len(scan.points),
        "outliers": int(np.sum(scan.label == LABEL_OUTLIER)),
        "noise_mm": round(scan.noise_mm, 4),
        "occluders": [{"center": list(o.center), "radius": o.radius} for o in scan.occluders],
        "visible_holes": scan.visible_holes(),
        "holes": holes,
        **extra,
    }


def write_ply(path: Any, points: np.ndarray) -> None:
    """A binary little-endian PLY of float32 vertices (what scanners write)."""
    from pathlib import Path

    pts = np.ascontiguousarray(points, dtype="<f4")
    header = (
        "ply\nformat binary_little_endian 1.0\ncomment dpc synthetic scan, mm\n"
        f"element vertex {len(pts)}\nproperty float x\nproperty float y\nproperty float z\nend_header\n"
    )
    Path(path).write_bytes(header.encode("ascii") + pts.tobytes())


# --- scans as integrators store them ------------------------------------------------------

WORLD_KINDS = ("moved", "merged", "clutter", "density")


def _look_from(position: np.ndarray, target: np.ndarray) -> np.ndarray:
    """scanner2world of a scanner at ``position`` looking at ``target`` (its +Z)."""
    z = target - position
    x, y = _camera_basis(z)
    return make_transform(np.column_stack([x, y, z / np.linalg.norm(z)]), position)


def _box_surface_points(
    center: np.ndarray,
    size: np.ndarray,
    R: np.ndarray,
    viewers: list[np.ndarray],
    spacing: float,
    rng: np.random.Generator,
) -> np.ndarray:
    """Points on the faces of a box (world frame) that face at least one viewer."""
    half = np.asarray(size, float) / 2
    out = []
    for k in range(3):
        for sgn in (-1.0, 1.0):
            n = R[:, k] * sgn
            c = center + n * half[k]
            if not any(float(n @ (v - c)) > 0 for v in viewers):
                continue
            u, w = [j for j in range(3) if j != k]
            m = max(int(4 * half[u] * half[w] / spacing**2), 10)
            a = rng.uniform(-half[u], half[u], m)
            b = rng.uniform(-half[w], half[w], m)
            out.append(c + a[:, None] * R[:, u] + b[:, None] * R[:, w])
    return np.concatenate(out) if out else np.zeros((0, 3))


def world_scene(
    part: PartSpec,
    rng: np.random.Generator,
    kind: str,
    n_points: int = 80000,
    noise_mm: float = 0.04,
) -> SyntheticScan:
    """A scan as an integrator stores it, in a cell frame that is not the scanner's:

    - ``moved``: one partial scan moved into the cell frame (the scanner ~0.5 m from
      the part, the part anywhere within 2 m of the cell origin);
    - ``merged``: three or four partial scans from around the part, merged (up to all
      six faces seen, the density differing between faces and overlaps);
    - ``clutter``: the part resting on a table (the table plane in the cloud around
      it), a fixture block beside it, a second object (a sphere), 10 % outliers;
    - ``density``: one scan thinned unevenly across the cloud (0.15–1× the density)
      with a patch of holes hidden by an occluder.

    The truth (``part2cloud``, hole visibility) is in the cell frame. Holes count as
    visible when some scan of the set sees them."""
    if kind not in WORLD_KINDS:
        raise ValueError(f"unknown kind {kind!r}; one of {', '.join(WORLD_KINDS)}")
    from scipy.spatial.transform import Rotation

    half = np.asarray(part.size, float) / 2
    if kind == "clutter":  # resting on a table: a face down, any yaw
        S = box_symmetries((1.0, 1.0, 1.0))[int(rng.integers(0, 24))]
        yaw = Rotation.from_euler("z", rng.uniform(0, 360), degrees=True).as_matrix()
        R = yaw @ S
        bottom = float(np.abs(R[2]) @ half)
        part2world = make_transform(
            R, np.array([rng.uniform(-800, 800), rng.uniform(-800, 800), bottom])
        )
    else:
        R = Rotation.random(random_state=rng).as_matrix()
        part2world = make_transform(R, rng.uniform(-2000, 2000, 3))
    c = part2world[:3, 3]
    n_views = {"merged": int(rng.integers(3, 5))}.get(kind, 1)
    views = []
    for _ in range(n_views):
        for _try in range(200):
            d = rng.normal(size=3)
            if kind == "clutter":
                d[2] = abs(d[2]) + 0.6  # from above the table
            d /= np.linalg.norm(d)
            if kind == "merged" and any(float(d @ v) > 0.3 for v in views):
                continue
            break
        views.append(d)
    pts_all, lab_all = [], []
    holes_seen: dict[str, dict[str, Any]] = {}
    occluders_world: list[Occluder] = []
    viewers = []
    for d in views:
        scanner2world = _look_from(c + d * rng.uniform(380, 600), c)
        viewers.append(scanner2world[:3, 3])
        world2scanner = invert(scanner2world)
        part2scanner = world2scanner @ part2world
        occ = random_occluders(part, part2scanner, rng, 1 if kind in ("density", "moved") else 0)
        scan = render(
            part,
            part2scanner,
            rng,
            n_points=n_points // n_views,
            noise_mm=noise_mm,
            outlier_fraction=0.02,
            occluders=occ,
        )
        p = scan.points @ scanner2world[:3, :3].T + scanner2world[:3, 3]
        pts_all.append(p)
        lab_all.append(scan.label)
        for h, v in scan.holes.items():
            prev = holes_seen.get(h)
            if (
                prev is None
                or (v["visible"] and not prev["visible"])
                or (v["visible"] == prev["visible"] and v["face_cosine"] > prev["face_cosine"])
            ):
                holes_seen[h] = dict(v)
        for o in occ:
            oc = scanner2world[:3, :3] @ np.asarray(o.center) + scanner2world[:3, 3]
            occluders_world.append(Occluder(tuple(oc.tolist()), o.radius))
    pts = np.concatenate(pts_all)
    label = np.concatenate(lab_all)
    if kind == "density":
        # thinned unevenly: keep probability from 1 down to 0.15 across the cloud
        g = rng.normal(size=3)
        g /= np.linalg.norm(g)
        s = (pts - c) @ g
        keep_p = 0.15 + 0.85 * (s - s.min()) / max(np.ptp(s), 1e-9)
        keep = rng.uniform(size=len(pts)) < keep_p
        pts, label = pts[keep], label[keep]
    if kind == "clutter":
        size = np.asarray(part.size, float)
        extra = []
        # the table: z = 0 around the part, minus its footprint
        m = 60000
        xy = rng.uniform(-250, 250, (m, 2)) + c[:2]
        local = (np.column_stack([xy - c[:2], np.zeros(m)])) @ R
        off = np.any(np.abs(local) > half + 0.5, axis=1)
        extra.append(np.column_stack([xy[off], rng.normal(0, noise_mm, off.sum())]))
        # a fixture block beside it, a sphere further away
        yaw = Rotation.from_euler("z", rng.uniform(0, 360), degrees=True).as_matrix()
        fdir = yaw[:, 0]
        fsize = np.array([0.5, 0.4, 0.35]) * size.max()
        fc = c + fdir * (np.linalg.norm(size) / 2 + fsize.max() / 2 + 15)
        fc[2] = fsize[2] / 2
        extra.append(_box_surface_points(fc, fsize, yaw, viewers, 1.2, rng))
        r_s = 0.3 * size.max()
        sc = c - fdir * (np.linalg.norm(size) / 2 + r_s + 25)
        sc[2] = r_s
        sd = rng.normal(size=(20000, 3))
        sd /= np.linalg.norm(sd, axis=1, keepdims=True)
        sd = sd[np.array([any(float(u @ (v - sc)) > 0 for v in viewers) for u in sd])]
        extra.append(sc + r_s * sd)
        clutter = np.concatenate(extra)
        n_out = int(0.1 * (len(pts) + len(clutter)))
        lo, hi = pts.min(axis=0) - 50, pts.max(axis=0) + 50
        outl = rng.uniform(lo, hi, (n_out, 3))
        pts = np.concatenate([pts, clutter, outl])
        label = np.concatenate(
            [label, np.full(len(clutter), LABEL_OUTLIER), np.full(n_out, LABEL_OUTLIER)]
        )
    order = rng.permutation(len(pts))
    out = SyntheticScan(pts[order], label[order], part2world, noise_mm, occluders_world)
    out.holes = holes_seen
    return out
