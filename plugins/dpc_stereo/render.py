"""A deterministic renderer of stereo images from a known rig, for tests, samples
and benchmarks.

It draws what a pair of industrial cameras with a ring flash sees: a dark
background, circular retro-reflective targets (uniformly bright discs in 3-D,
anti-aliased exactly through the lens distortion), spurious specular blobs, a
Gaussian lens blur, shot and read noise, 8-bit quantisation; and ChArUco or
chessboard calibration boards at known poses. Everything is reproducible from a
seed, and the truth (target centres in both images, poses, what was hidden) is
returned next to the images.

Rig: the thesis's sensor frame (§3.1, Fig. 3.3) sits midway between the optical
centres; each camera is toed in by ``toe_in_deg`` about Y (0: parallel cameras),
the right one with a small extra misalignment. All 3-D output is in the left
camera frame (mm), like the tracker's.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np

from dpc.spatial import invert, make_transform, wpr_to_matrix

from .calibfile import StereoCalibration
from .geometry import Camera

__all__ = [
    "BoardSpec",
    "ImagingSpec",
    "RenderedPair",
    "RigSpec",
    "SceneTarget",
    "Spurious",
    "render_board_pair",
    "render_pair",
]


# --------------------------------------------------------------------------- rig


@dataclass(frozen=True)
class RigSpec:
    """A stereo rig. Defaults: two 5 MP (2448×2048, 3.45 µm) cameras with 16 mm
    lenses, 600 mm apart, toed in 9° each (optical axes cross at ≈ 1.9 m)."""

    image_size: tuple[int, int] = (2448, 2048)
    focal_mm: float = 16.0
    pixel_um: float = 3.45
    aspect: float = 1.0003
    """fy / fx."""
    principal_offset_px: tuple[float, float, float, float] = (3.1, -2.4, -1.7, 2.2)
    """(cx, cy) offsets from the image centre, left then right camera."""
    distortion_left: tuple[float, ...] = (-0.08, 0.12, 1.0e-4, -2.0e-4, 0.0)
    distortion_right: tuple[float, ...] = (-0.075, 0.10, -1.5e-4, 1.0e-4, 0.0)
    focal_ratio_right: float = 1.0012
    """Right focal length / left (lenses differ slightly)."""
    baseline_mm: float = 600.0
    toe_in_deg: float = 9.0
    misalign_deg: tuple[float, float, float] = (0.25, -0.15, 0.35)
    """Extra rotation of the right camera (W, P, R: about X, Y, Z), deg."""
    vertical_offset_mm: float = 0.8

    def scaled(self, factor: float) -> RigSpec:
        """The same rig with binned pixels: image size ÷ factor, same field of view."""
        w, h = self.image_size
        return replace(
            self,
            image_size=(round(w / factor), round(h / factor)),
            pixel_um=self.pixel_um * factor,
            principal_offset_px=tuple(c / factor for c in self.principal_offset_px),
        )

    @property
    def f_px(self) -> float:
        return self.focal_mm / (self.pixel_um * 1e-3)

    def camera_matrix(self, right: bool) -> np.ndarray:
        w, h = self.image_size
        f = self.f_px * (self.focal_ratio_right if right else 1.0)
        off = self.principal_offset_px[2:] if right else self.principal_offset_px[:2]
        return np.array(
            [
                [f, 0.0, (w - 1) / 2 + off[0]],
                [0.0, f * self.aspect, (h - 1) / 2 + off[1]],
                [0.0, 0.0, 1.0],
            ]
        )

    def cameras(self) -> tuple[Camera, Camera]:
        return (
            Camera(self.camera_matrix(False), np.array(self.distortion_left, dtype=float)),
            Camera(self.camera_matrix(True), np.array(self.distortion_right, dtype=float)),
        )

    def left2sensor(self) -> np.ndarray:
        th = math.radians(self.toe_in_deg)
        return make_transform(_roty(th), (-self.baseline_mm / 2, 0.0, 0.0))

    def right2sensor(self) -> np.ndarray:
        th = math.radians(self.toe_in_deg)
        R = _roty(-th) @ wpr_to_matrix(*self.misalign_deg)
        return make_transform(R, (self.baseline_mm / 2, self.vertical_offset_mm, 0.0))

    def left2right(self) -> np.ndarray:
        return invert(self.right2sensor()) @ self.left2sensor()

    def sensor2left(self) -> np.ndarray:
        return invert(self.left2sensor())

    def calibration(self) -> StereoCalibration:
        """The true calibration of this rig."""
        l, r = self.cameras()
        X = self.left2right()
        return StereoCalibration(
            l.K, l.D, r.K, r.D, X[:3, :3], X[:3, 3], self.image_size, extra={"units": "mm"}
        )


def _roty(a: float) -> np.ndarray:
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])


# --------------------------------------------------------------------------- imaging


@dataclass(frozen=True)
class ImagingSpec:
    """How the cameras turn light into 8-bit pixels."""

    background: float = 6.0
    """Mean background level (DN); retro-reflective imaging with a short flash is dark."""
    background_gradient: float = 4.0
    """Peak-to-peak smooth variation of the background across the image (DN)."""
    target_level: float = 190.0
    """Brightness of a target facing the camera at ``reference_distance_mm`` (DN)."""
    reference_distance_mm: float = 1700.0
    psf_sigma_px: float = 0.8
    """Gaussian lens/defocus blur (px)."""
    read_noise: float = 1.0
    """Read noise σ (DN)."""
    shot_gain: float = 0.04
    """Shot noise: variance = shot_gain · signal (DN²)."""
    supersample: int = 4
    level_cap: float | None = 235.0
    """Largest target level drawn (DN): 235 keeps every target below full scale;
    None lets bright targets clip at 255 (saturated cores, as a ring light gives)."""
    gain: tuple[float, float] = (1.0, 1.0)
    """Exposure × gain of the (left, right) camera relative to nominal: scales the
    whole signal (targets, blobs and background) before noise."""
    vignetting: float = 0.0
    """Ring-light fall-off of the target return toward the image corners:
    level × (1 − vignetting · r²), r = distance from the image centre / half diagonal."""
    background_bump: float = 0.0
    """Peak (DN) of a broad bright patch (a lit surface behind the targets) on the background."""
    bit_depth: int = 8
    """8, or 16 for full-range 16-bit output (the 8-bit signal × 257)."""


BOARD_IMAGING = ImagingSpec(psf_sigma_px=0.9, read_noise=0.8, shot_gain=0.03)
"""Imaging of the calibration boards (lit, so less shot noise relative to the signal)."""


# --------------------------------------------------------------------------- scene


@dataclass
class SceneTarget:
    """A circular target: centre and unit normal in the left camera frame (mm)."""

    center: np.ndarray
    normal: np.ndarray
    diameter: float
    model: str = ""
    index: int = -1
    hidden: tuple[bool, bool] = (False, False)
    """Covered in the (left, right) image."""
    brightness: float = 1.0
    motion: np.ndarray | None = None
    """Displacement of the target during the exposure (left frame, mm): the disc is
    drawn as the mean of its positions along the path; ``center`` is mid-exposure."""
    cover: tuple[tuple[float, float] | None, tuple[float, float] | None] = (None, None)
    """Per image, a straight edge covering part of the disc: (direction of the edge's
    normal in the image, deg; distance of the edge from the disc's image centre as a
    fraction of its half minor axis). Pixels beyond the edge are dark."""


@dataclass
class Spurious:
    """A spurious blob.

    kind ``specular``: a small bright disc in 3-D (``center`` in the left frame)
    seen by both cameras (elliptical in both images: a ghost 3-D point);
    ``saturated``, ``streak``, ``crescent``, ``speck``, ``blob``, ``glint`` (a
    small disc far above full scale: a specular highlight), ``edge`` (a bright line
    ``size_px`` long, 2.5 px wide: a machined edge catching the flash): drawn in one image
    (``camera`` 0 left, 1 right) at pixel ``uv`` with size ``size_px``; ``blob`` is a
    clean ellipse that passes every shape test (only matching can reject it).
    """

    kind: str
    camera: int = 0
    uv: tuple[float, float] = (0.0, 0.0)
    size_px: float = 10.0
    angle_deg: float = 0.0
    level: float = 200.0
    center: np.ndarray | None = None
    diameter: float = 3.0


@dataclass
class RenderedPair:
    left: np.ndarray
    right: np.ndarray
    truth: dict[str, Any] = field(default_factory=dict)
    """``targets``: list of {model, index, center (left frame, mm), uv (left, right:
    projected true centres or None when not drawn), blob_uv (area centroid of the
    drawn disc), axes_px (its full major and minor axes)}; ``spurious``: what was added."""


def _orthonormal(n: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    a = np.array([1.0, 0.0, 0.0]) if abs(n[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    e1 = np.cross(n, a)
    e1 /= np.linalg.norm(e1)
    return e1, np.cross(n, e1)


def _disc_coverage(
    cam: Camera,
    center: np.ndarray,
    normal: np.ndarray,
    radius: float,
    size: tuple[int, int],
    margin: int,
    ss: int,
) -> tuple[tuple[int, int], np.ndarray, np.ndarray] | None:
    """Exact anti-aliased pixel coverage of a 3-D disc (camera frame, mm) seen
    through the lens: returns ((x0, y0), coverage window, area centroid) or None
    when the disc is behind the camera, edge-on or outside the image."""
    n = normal / np.linalg.norm(normal)
    if center[2] <= 0 or float(np.dot(n, center)) >= 0:  # behind, or seen from its back
        return None
    e1, e2 = _orthonormal(n)
    phi = np.linspace(0.0, 2 * np.pi, 64, endpoint=False)
    rim = center + radius * (np.outer(np.cos(phi), e1) + np.outer(np.sin(phi), e2))
    if np.any(rim[:, 2] <= 1.0):
        return None
    uv = cam.project(rim)
    w, h = size
    x0 = math.floor(uv[:, 0].min()) - margin
    x1 = math.ceil(uv[:, 0].max()) + margin
    y0 = math.floor(uv[:, 1].min()) - margin
    y1 = math.ceil(uv[:, 1].max()) + margin
    if x1 < 0 or y1 < 0 or x0 >= w or y0 >= h or (x1 - x0) > w or (y1 - y0) > h:
        return None
    nx, ny = x1 - x0 + 1, y1 - y0 + 1
    sub = (np.arange(ss) + 0.5) / ss - 0.5
    us = (x0 + np.arange(nx)[:, None] + sub[None, :]).ravel()
    vs = (y0 + np.arange(ny)[:, None] + sub[None, :]).ravel()
    U, V = np.meshgrid(us, vs)
    xy = cam.normalize(np.column_stack([U.ravel(), V.ravel()]))
    d = np.column_stack([xy, np.ones(len(xy))])
    t = float(np.dot(n, center)) / (d @ n)
    X = d * t[:, None]
    rho = np.linalg.norm(X - center, axis=1).reshape(U.shape)
    gy, gx = np.gradient(rho)
    g = np.maximum(np.hypot(gx, gy), 1e-12)
    cov = np.clip(0.5 - (rho - radius) / g, 0.0, 1.0)
    cov = cov.reshape(ny, ss, nx, ss).mean(axis=(1, 3))
    total = cov.sum()
    if total <= 0:
        return None
    gy_i, gx_i = np.mgrid[0:ny, 0:nx]
    centroid = np.array([(cov * gx_i).sum() / total + x0, (cov * gy_i).sum() / total + y0])
    return (x0, y0), cov, centroid


def _axes(cov: np.ndarray) -> list[float]:
    """Full major and minor axes (px) of a drawn disc, from its second moments."""
    total = cov.sum()
    gy, gx = np.mgrid[0 : cov.shape[0], 0 : cov.shape[1]]
    mx, my = (cov * gx).sum() / total, (cov * gy).sum() / total
    c = np.cov(np.vstack([(gx - mx).ravel(), (gy - my).ravel()]), aweights=cov.ravel(), bias=True)
    ev = np.sort(np.linalg.eigvalsh(c))[::-1]
    return [float(4 * np.sqrt(max(ev[0], 0.0))), float(4 * np.sqrt(max(ev[1], 0.0)))]


def _paste(img: np.ndarray, origin: tuple[int, int], window: np.ndarray, level: float) -> None:
    x0, y0 = origin
    h, w = img.shape
    ny, nx = window.shape
    xa, ya = max(x0, 0), max(y0, 0)
    xb, yb = min(x0 + nx, w), min(y0 + ny, h)
    if xa >= xb or ya >= yb:
        return
    img[ya:yb, xa:xb] += level * window[ya - y0 : yb - y0, xa - x0 : xb - x0]


def _shape_coverage(
    kind: str, size_px: float, angle_deg: float, ss: int, rng: np.random.Generator
) -> np.ndarray:
    """A spurious image-space shape as a coverage window centred on its middle pixel."""
    r = size_px / 2
    half = math.ceil(r * (3.0 if kind == "streak" else 1.0)) + 3
    n = 2 * half + 1
    sub = (np.arange(ss) + 0.5) / ss - 0.5
    c = (np.arange(n)[:, None] + sub[None, :]).ravel() - half
    X, Y = np.meshgrid(c, c)
    a = math.radians(angle_deg)
    xr = X * math.cos(a) + Y * math.sin(a)
    yr = -X * math.sin(a) + Y * math.cos(a)
    if kind == "edge":  # a machined edge catching the light: a line ~2.5 px wide
        inside = (np.abs(xr) <= r) & (np.abs(yr) <= 1.25)
    elif kind == "streak":  # a long thin highlight (aspect ≈ 6)
        inside = (xr / (3.0 * r)) ** 2 + (yr / (0.5 * r)) ** 2 <= 1
    elif kind == "crescent":  # a disc with a bite out of it
        inside = (X**2 + Y**2 <= r * r) & ((xr - 0.7 * r) ** 2 + yr**2 > (0.8 * r) ** 2)
    elif kind == "blob":  # a clean ellipse, aspect 0.75
        inside = (xr / r) ** 2 + (yr / (0.75 * r)) ** 2 <= 1
    elif kind == "irregular":  # two touching discs (merged blobs)
        left_disc = (xr + 0.5 * r) ** 2 + yr**2 <= (0.5 * r) ** 2
        inside = left_disc | ((xr - 0.45 * r) ** 2 + yr**2 <= (0.55 * r) ** 2)
    else:  # saturated, speck: discs
        inside = X**2 + Y**2 <= r * r
    return inside.astype(float).reshape(n, ss, n, ss).mean(axis=(1, 3))


def _background(size: tuple[int, int], spec: ImagingSpec, rng: np.random.Generator) -> np.ndarray:
    w, h = size
    gx = rng.uniform(-1, 1)
    gy = rng.uniform(-1, 1)
    x = np.linspace(-0.5, 0.5, w, dtype=np.float32)
    y = np.linspace(-0.5, 0.5, h, dtype=np.float32)
    bg = (spec.background + spec.background_gradient * (gy * y[:, None] + gx * x[None, :])).astype(
        np.float32
    )
    if spec.background_bump > 0:  # a lit surface: a broad Gaussian patch
        bx, by = rng.uniform(-0.4, 0.4, 2)
        sx, sy = rng.uniform(0.12, 0.3, 2)
        bump = np.exp(-0.5 * ((x[None, :] - bx) / sx) ** 2) * np.exp(
            -0.5 * ((y[:, None] - by) / sy) ** 2
        )
        bg += np.float32(spec.background_bump) * bump.astype(np.float32)
    return bg


def _finish(img: np.ndarray, spec: ImagingSpec, rng: np.random.Generator) -> np.ndarray:
    """Blur, noise and quantisation to 8 bits (or full-range 16 bits): the sensor
    clips at full scale, so bright cores come out flat."""
    import cv2

    if spec.psf_sigma_px > 0:
        img = cv2.GaussianBlur(img, (0, 0), spec.psf_sigma_px, borderType=cv2.BORDER_REPLICATE)
    sigma = np.sqrt(spec.read_noise**2 + spec.shot_gain * np.maximum(img, 0.0))
    noisy = img + sigma * rng.standard_normal(img.shape, dtype=np.float32)
    if spec.bit_depth == 16:
        return np.clip(np.rint(noisy * 257.0), 0, 65535).astype(np.uint16)
    return np.clip(np.rint(noisy), 0, 255).astype(np.uint8)


def _cover_window(
    window: np.ndarray, origin: tuple[int, int], uv: np.ndarray, minor_px: float, cover
) -> np.ndarray:
    """The coverage window with the part beyond a straight edge removed (see
    ``SceneTarget.cover``), anti-aliased to the pixel."""
    ang, frac = cover
    a = math.radians(ang)
    nx, ny = math.cos(a), math.sin(a)
    ys, xs = np.mgrid[0 : window.shape[0], 0 : window.shape[1]]
    d = (xs + origin[0] - uv[0]) * nx + (ys + origin[1] - uv[1]) * ny - frac * minor_px / 2
    return window * np.clip(0.5 - d, 0.0, 1.0)


def _smear(cam, p, n, tgt, to_cam, k, size, margin, imaging, steps: int = 9):
    """Coverage of a disc moving during the exposure: the mean of its coverage at
    ``steps`` positions along ``tgt.motion`` (centred on ``p``), on one window."""
    motion = np.asarray(tgt.motion, dtype=float)
    if k == 1:
        motion = to_cam(1, np.zeros(3), motion)[1]
    parts = []
    for s in np.linspace(-0.5, 0.5, steps):
        out = _disc_coverage(
            cam, p + s * motion, n, tgt.diameter / 2, size, margin, imaging.supersample
        )
        if out is not None:
            parts.append(out)
    x0 = min(o[0][0] for o in parts)
    y0 = min(o[0][1] for o in parts)
    x1 = max(o[0][0] + o[1].shape[1] for o in parts)
    y1 = max(o[0][1] + o[1].shape[0] for o in parts)
    acc = np.zeros((y1 - y0, x1 - x0))
    for (ox, oy), cov, _ in parts:
        acc[oy - y0 : oy - y0 + cov.shape[0], ox - x0 : ox - x0 + cov.shape[1]] += cov
    return acc / len(parts), (x0, y0)


def render_pair(
    rig: RigSpec,
    targets: list[SceneTarget],
    spurious: list[Spurious] = (),
    imaging: ImagingSpec | None = None,
    seed: int = 0,
    max_view_angle_deg: float = 78.0,
) -> RenderedPair:
    """Render the two images of ``targets`` (and ``spurious`` blobs) seen by ``rig``."""
    imaging = imaging or ImagingSpec()
    rng = np.random.default_rng(seed)
    cams = rig.cameras()
    l2r = rig.left2right()
    size = rig.image_size
    margin = math.ceil(3 * imaging.psf_sigma_px) + 3
    images = [_background(size, imaging, rng), _background(size, imaging, rng)]
    truth_targets: list[dict[str, Any]] = []
    cos_max = math.cos(math.radians(max_view_angle_deg))

    def to_cam(k: int, p: np.ndarray, n: np.ndarray | None = None):
        if k == 0:
            return p, n
        pc = l2r[:3, :3] @ p + l2r[:3, 3]
        return pc, (None if n is None else l2r[:3, :3] @ n)

    for tgt in targets:
        entry: dict[str, Any] = {
            "model": tgt.model,
            "index": tgt.index,
            "center": np.asarray(tgt.center, dtype=float).tolist(),
            "uv": [None, None],
            "blob_uv": [None, None],
            "axes_px": [None, None],
            "level": [None, None],
            "covered": [None, None],
        }
        for k in (0, 1):
            p, n = to_cam(k, np.asarray(tgt.center, float), np.asarray(tgt.normal, float))
            n = n / np.linalg.norm(n)
            view = -p / np.linalg.norm(p)
            if tgt.hidden[k] or float(np.dot(n, view)) < cos_max:
                continue
            out = _disc_coverage(cams[k], p, n, tgt.diameter / 2, size, margin, imaging.supersample)
            if out is None:
                continue
            origin, cov, centroid = out
            uv = cams[k].project(p[None])[0]
            w, h = size
            if not (0 <= uv[0] <= w - 1 and 0 <= uv[1] <= h - 1):
                continue
            dist = float(np.linalg.norm(p))
            level = (
                imaging.target_level * tgt.brightness * (imaging.reference_distance_mm / dist) ** 2
            )
            level *= 0.55 + 0.45 * float(np.dot(n, view))
            if imaging.level_cap is not None:
                level = min(level, imaging.level_cap)
            if imaging.vignetting:
                r2 = ((uv[0] - (w - 1) / 2) ** 2 + (uv[1] - (h - 1) / 2) ** 2) / (
                    (w / 2) ** 2 + (h / 2) ** 2
                )
                level *= 1.0 - imaging.vignetting * r2
            axes = _axes(cov)
            if tgt.motion is not None and np.any(tgt.motion):
                cov, origin = _smear(cams[k], p, n, tgt, to_cam, k, size, margin, imaging)
            if tgt.cover[k] is not None:
                cov = _cover_window(cov, origin, uv, axes[1], tgt.cover[k])
            _paste(images[k], origin, cov, level)
            entry["uv"][k] = uv.tolist()
            entry["blob_uv"][k] = centroid.tolist()
            entry["axes_px"][k] = axes
            entry["level"][k] = level * imaging.gain[k]
            if tgt.cover[k] is not None:
                entry["covered"][k] = list(tgt.cover[k])
        truth_targets.append(entry)

    truth_spurious: list[dict[str, Any]] = []
    for sp in spurious:
        if sp.kind == "specular":
            assert sp.center is not None
            drawn = []
            for k in (0, 1):
                p, _ = to_cam(k, np.asarray(sp.center, float))
                n = -p / np.linalg.norm(p)  # a highlight faces the camera that sees it
                out = _disc_coverage(
                    cams[k], p, n, sp.diameter / 2, size, margin, imaging.supersample
                )
                if out is not None:
                    _paste(images[k], out[0], out[1], sp.level)
                    drawn.append(cams[k].project(p[None])[0].tolist())
                else:
                    drawn.append(None)
            truth_spurious.append(
                {"kind": sp.kind, "center": np.asarray(sp.center).tolist(), "uv": drawn}
            )
        else:
            cov = _shape_coverage(sp.kind, sp.size_px, sp.angle_deg, imaging.supersample, rng)
            half = cov.shape[0] // 2
            x0 = round(sp.uv[0]) - half
            y0 = round(sp.uv[1]) - half
            level = 600.0 if sp.kind == "saturated" else sp.level  # glint, edge: their own level
            _paste(images[sp.camera], (x0, y0), cov, level)
            truth_spurious.append(
                {"kind": sp.kind, "camera": sp.camera, "uv": list(sp.uv), "size_px": sp.size_px}
            )

    for k in (0, 1):
        if imaging.gain[k] != 1.0:
            images[k] *= np.float32(imaging.gain[k])
    left = _finish(images[0], imaging, rng)
    right = _finish(images[1], imaging, rng)
    return RenderedPair(left, right, {"targets": truth_targets, "spurious": truth_spurious})


# --------------------------------------------------------------------------- boards


@dataclass(frozen=True)
class BoardSpec:
    """A calibration board: ``charuco`` (squares × squares, ArUco markers in the
    white squares) or ``chessboard`` (``cols`` × ``rows`` squares, inner corners
    (cols−1) × (rows−1))."""

    kind: str = "charuco"
    cols: int = 12
    rows: int = 9
    square_mm: float = 40.0
    marker_mm: float = 30.0
    dictionary: str = "DICT_5X5_100"
    margin_mm: float = 20.0

    def charuco_board(self):
        import cv2

        d = cv2.aruco.getPredefinedDictionary(getattr(cv2.aruco, self.dictionary))
        return cv2.aruco.CharucoBoard((self.cols, self.rows), self.square_mm, self.marker_mm, d)

    def texture(self, px_per_mm: float) -> tuple[np.ndarray, float]:
        """The printed board (uint8, white margin) and its pixels per mm."""
        m = round(self.margin_mm * px_per_mm)
        sq = round(self.square_mm * px_per_mm)
        ppm = sq / self.square_mm
        w = self.cols * sq + 2 * m
        h = self.rows * sq + 2 * m
        if self.kind == "charuco":
            img = self.charuco_board().generateImage((w, h), marginSize=m, borderBits=1)
        elif self.kind == "chessboard":
            img = np.full((h, w), 255, np.uint8)
            for r in range(self.rows):
                for c in range(self.cols):
                    if (r + c) % 2 == 0:
                        img[m + r * sq : m + (r + 1) * sq, m + c * sq : m + (c + 1) * sq] = 0
        else:
            raise ValueError(f"unknown board kind {self.kind!r}")
        return img, ppm

    def object_corners(self) -> np.ndarray:
        """Inner corners on the board (mm, board frame: origin at the outer corner of
        the squares, x along columns, y along rows, z into the board)."""
        xs = np.arange(1, self.cols) * self.square_mm
        ys = np.arange(1, self.rows) * self.square_mm
        X, Y = np.meshgrid(xs, ys)
        return np.column_stack([X.ravel(), Y.ravel(), np.zeros(X.size)])

    @property
    def size_mm(self) -> tuple[float, float]:
        return self.cols * self.square_mm, self.rows * self.square_mm


class _RayCache:
    """Ideal normalized rays of every pixel centre of a camera (computed once)."""

    def __init__(self) -> None:
        self._cache: dict[tuple, np.ndarray] = {}

    def rays(self, cam: Camera, size: tuple[int, int]) -> np.ndarray:
        key = (size, tuple(cam.K.ravel()), tuple(cam.D.ravel()))
        if key not in self._cache:
            import cv2

            w, h = size
            u, v = np.meshgrid(np.arange(w, dtype=np.float64), np.arange(h, dtype=np.float64))
            pts = np.stack([u.ravel(), v.ravel()], -1).reshape(-1, 1, 2)
            crit = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 60, 1e-12)
            xy = cv2.undistortPoints(pts, cam.K, cam.D, criteria=crit).reshape(h, w, 2)
            if len(self._cache) > 3:
                self._cache.clear()
            self._cache[key] = xy
        return self._cache[key]


_RAYS = _RayCache()


def render_board(
    cam: Camera,
    size: tuple[int, int],
    board: BoardSpec,
    board2cam: np.ndarray,
    imaging: ImagingSpec,
    rng: np.random.Generator,
    texture: tuple[np.ndarray, float] | None = None,
    illumination: float = 1.0,
) -> np.ndarray:
    """One camera's image of the board at ``board2cam`` (mm), 8-bit."""
    import cv2

    tex, ppm = texture if texture is not None else board.texture(px_per_mm=8.0)
    xy = _RAYS.rays(cam, size)
    R, t = board2cam[:3, :3], board2cam[:3, 3]
    n = R[:, 2]
    denom = xy[..., 0] * n[0] + xy[..., 1] * n[1] + n[2]
    with np.errstate(divide="ignore", invalid="ignore"):
        s = float(n @ t) / denom
    X = xy[..., 0] * s, xy[..., 1] * s, s
    rel = [X[i] - t[i] for i in range(3)]
    bx = R[0, 0] * rel[0] + R[1, 0] * rel[1] + R[2, 0] * rel[2]
    by = R[0, 1] * rel[0] + R[1, 1] * rel[1] + R[2, 1] * rel[2]
    m = board.margin_mm
    mx = ((bx + m) * ppm - 0.5).astype(np.float32)
    my = ((by + m) * ppm - 0.5).astype(np.float32)
    valid = (s > 0) & np.isfinite(mx) & np.isfinite(my)
    mx[~valid] = -1e6
    my[~valid] = -1e6
    # supersample 2×2 through the local Jacobian of the pixel → texture mapping
    dmx_dv, dmx_du = np.gradient(mx)
    dmy_dv, dmy_du = np.gradient(my)
    texf = tex.astype(np.float32)
    acc = np.zeros(mx.shape, np.float32)
    sx = np.empty_like(mx)
    sy = np.empty_like(my)
    for du, dv in ((-0.25, -0.25), (0.25, -0.25), (-0.25, 0.25), (0.25, 0.25)):
        np.multiply(dmx_du, du, out=sx)
        sx += dmx_dv * np.float32(dv)
        sx += mx
        np.multiply(dmy_du, du, out=sy)
        sy += dmy_dv * np.float32(dv)
        sy += my
        acc += cv2.remap(
            texf, sx, sy, cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT, borderValue=-1.0
        )
    acc *= 0.25
    on_board = acc >= 0
    w, h = size
    img = np.full((h, w), 30.0, np.float32)
    img += 10.0 * np.linspace(-1, 1, w, dtype=np.float32)[None, :]
    black, white = 25.0, 205.0 * illumination
    img = np.where(on_board, black + (white - black) * np.clip(acc, 0, 255) / 255.0, img).astype(
        np.float32
    )
    return _finish(img, imaging, rng)


def render_board_pair(
    rig: RigSpec,
    board: BoardSpec,
    board2sensor: np.ndarray,
    imaging: ImagingSpec | None = None,
    seed: int = 0,
    texture: tuple[np.ndarray, float] | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """Both images of a board at ``board2sensor`` (thesis sensor frame, mm)."""
    imaging = imaging or BOARD_IMAGING
    rng = np.random.default_rng(seed)
    cams = rig.cameras()
    tex = (
        texture
        if texture is not None
        else board.texture(px_per_mm=max(2.0, 2.2 * rig.f_px / 1500.0))
    )
    b2l = rig.sensor2left() @ board2sensor
    b2r = rig.left2right() @ b2l
    illum = rng.uniform(0.85, 1.05)
    return (
        render_board(cams[0], rig.image_size, board, b2l, imaging, rng, tex, illum),
        render_board(cams[1], rig.image_size, board, b2r, imaging, rng, tex, illum),
    )
