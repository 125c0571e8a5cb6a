"""Detection of circular retro-reflective targets in a raw (unrectified) image.

Targets are bright, nearly uniform elliptical blobs on a dark background. A blob is
found by a global threshold above the estimated background and its 8-connected
component; it is rejected when it touches the image edge, is saturated, is too
small or too large, or is not elliptical (elongated, or its outline differs from
the ellipse of its second moments: crescents, merged blobs, streaks). Its centre is
the grey-weighted centroid of the background-subtracted intensity over the
component grown by a few pixels (so the blurred skirt is included symmetrically),
with the pixels of neighbouring components excluded: sub-pixel, unbiased for any
symmetric blur, and in the distorted image (undistort the centres afterwards).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

__all__ = ["Blobs", "DetectionParams", "detect_targets"]


@dataclass(frozen=True)
class DetectionParams:
    """Target detection settings (pixels and grey levels, DN)."""

    threshold: float | None = None
    """Absolute threshold (DN); None: background + max(min_contrast, k_sigma · noise)."""
    min_contrast: float = 25.0
    k_sigma: float = 8.0
    min_area_px: int = 12
    """Smaller components are noise or specks ("too small")."""
    min_diameter_px: float = 4.0
    """Smallest minor axis (px) of an accepted target."""
    max_diameter_px: float = 250.0
    min_axis_ratio: float = 0.25
    """Minor/major axis below this: "not elliptical (elongated)" — a target seen within ≈ 75° of face-on."""
    max_outline_error_px: float = 0.3
    """Largest mean distance (px) between the thresholded outline and the ellipse of
    its second moments (pixels inside one but not the other, per unit perimeter):
    real targets stay below ≈ 0.15, merged blobs and crescents exceed 0.3."""
    saturation_level: int | None = None
    """DN counted as saturated; None: the top of the image type (255 for 8 bit)."""
    max_saturated_px: int = 2
    pad_px: int = 3
    """How far (px) the centroid window extends beyond the thresholded blob."""
    edge_margin_px: int = 1
    """A blob closer than this to the border (beyond its pad) "touches the image edge"."""


@dataclass
class Blobs:
    """Accepted targets of one image (arrays of equal length) and the rejections."""

    uv: np.ndarray
    """Sub-pixel centres (N×2, distorted pixel coordinates)."""
    axes: np.ndarray
    """Full major and minor axis lengths (N×2, px)."""
    angle_deg: np.ndarray
    area: np.ndarray
    flux: np.ndarray
    """Background-subtracted sum of grey levels."""
    peak: np.ndarray
    threshold: float = 0.0
    background: float = 0.0
    noise: float = 0.0
    rejected: list[dict] = field(default_factory=list)
    """One entry per rejected component at least ``min_area_px // 2`` large: {uv, area, reason}."""

    def __len__(self) -> int:
        return len(self.uv)

    @classmethod
    def empty(cls) -> Blobs:
        z = np.zeros((0, 2))
        return cls(z, z.copy(), np.zeros(0), np.zeros(0), np.zeros(0), np.zeros(0))


def _background(img: np.ndarray) -> tuple[float, float]:
    """Median and robust σ (MAD) of a sparse sample of the image."""
    step = max(1, int(math.sqrt(img.size / 40000)))
    sub = img[::step, ::step].ravel()
    if img.dtype == np.uint8:
        cdf = np.cumsum(np.bincount(sub, minlength=256))
        med = float(np.searchsorted(cdf, cdf[-1] / 2))
        dev = np.abs(np.arange(256) - med)
        hist = np.bincount(sub, minlength=256)
        order = np.argsort(dev, kind="stable")
        cum = np.cumsum(hist[order])
        mad = float(dev[order][np.searchsorted(cum, cum[-1] / 2)])
    else:
        subf = sub.astype(np.float32)
        med = float(np.median(subf))
        mad = float(np.median(np.abs(subf - med)))
    return med, max(1.4826 * mad, 0.5)


def _local_background(win: np.ndarray, lab: np.ndarray, noise: float, fallback: float) -> float:
    """Background level under a blob: the mean of the window's border pixels that
    belong to no blob, without the bright ones (skirts of neighbours). A mean, not a
    median: the median of integer grey levels is quantised, which biases centroids."""
    hh, ww = win.shape
    if (
        hh > 2
        and ww > 2
        and not (lab[0].any() or lab[-1].any() or lab[:, 0].any() or lab[:, -1].any())
    ):
        # fast path: no blob on the border; one pass of sums, and the robust pass
        # below only when a bright skirt is there
        total = float(win.sum(dtype=np.int64) - win[1:-1, 1:-1].sum(dtype=np.int64))
        level = total / (2 * (hh + ww) - 4)
        top = max(
            int(win[0].max()), int(win[-1].max()), int(win[:, 0].max()), int(win[:, -1].max())
        )
        if top <= level + 4 * noise + 1:
            return level
    vals = np.concatenate([win[0], win[-1], win[1:-1, 0], win[1:-1, -1]]).astype(np.float64)
    free = np.concatenate([lab[0], lab[-1], lab[1:-1, 0], lab[1:-1, -1]]) == 0
    vals = vals[free]
    if len(vals) < 4:
        return fallback
    level = float(vals.mean())
    for _ in range(2):  # drop the bright skirts of neighbours, then average again
        keep = vals <= level + 4 * noise + 1
        if not keep.any():
            break
        level = float(vals[keep].mean())
    return level


def detect_targets(image: np.ndarray, params: DetectionParams = DetectionParams()) -> Blobs:
    """Find the targets in a grey image (uint8 or uint16; colour is converted)."""
    import cv2

    img = image
    if img.ndim == 3:
        img = cv2.cvtColor(img, cv2.COLOR_BGR2GRAY)
    if img.dtype not in (np.uint8, np.uint16):
        raise ValueError(f"expected an 8- or 16-bit image, got {img.dtype}")
    H, W = img.shape
    bg, noise = _background(img)
    thr = (
        params.threshold
        if params.threshold is not None
        else bg + max(params.min_contrast, params.k_sigma * noise)
    )
    sat = (
        params.saturation_level if params.saturation_level is not None else np.iinfo(img.dtype).max
    )
    if img.dtype == np.uint8:
        _, binary = cv2.threshold(img, min(thr, 254.0), 255, cv2.THRESH_BINARY)
    else:
        binary = (img > thr).astype(np.uint8)
    # external contours are cheap to find on a mostly dark image (a full-frame
    # connected-component labelling costs ~80 ms at 5 MP); each contour's component
    # is then labelled inside its own small window
    contours, _ = cv2.findContours(binary, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_NONE)
    pad = params.pad_px
    margin = params.edge_margin_px + pad
    uv, axes, angles, areas, fluxes, peaks, rejected = [], [], [], [], [], [], []
    small = max(params.min_area_px // 2, 3)
    kernel = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * pad + 1, 2 * pad + 1))
    for contour in contours:
        x0, y0, bw, bh = cv2.boundingRect(contour)
        if bw * bh < small:
            continue
        where = [x0 + bw / 2 - 0.5, y0 + bh / 2 - 0.5]
        if x0 < margin or y0 < margin or x0 + bw > W - margin or y0 + bh > H - margin:
            if bw * bh >= params.min_area_px:
                rejected.append(
                    {"uv": where, "area": int(bw * bh), "reason": "touches the image edge"}
                )
            continue
        if max(bw, bh) > params.max_diameter_px * 1.5:
            rejected.append({"uv": where, "area": int(bw * bh), "reason": "too large"})
            continue
        xa, ya = x0 - pad, y0 - pad
        win = img[ya : y0 + bh + pad, xa : x0 + bw + pad]
        _, lab = cv2.connectedComponents(
            binary[ya : y0 + bh + pad, xa : x0 + bw + pad], connectivity=8
        )
        px, py = contour[0, 0]
        k = int(lab[py - ya, px - xa])
        comp = lab == k
        a = int(np.count_nonzero(comp))
        if a < params.min_area_px:
            if a >= small:
                rejected.append({"uv": where, "area": a, "reason": "too small"})
            continue
        if int(np.count_nonzero(win[comp] >= sat)) > params.max_saturated_px:
            rejected.append({"uv": where, "area": a, "reason": "saturated"})
            continue
        m = cv2.moments(comp.view(np.uint8), binaryImage=True)
        mx, my = m["m10"] / m["m00"], m["m01"] / m["m00"]
        cxx = m["mu20"] / m["m00"] + 1 / 12
        cyy = m["mu02"] / m["m00"] + 1 / 12
        cxy = m["mu11"] / m["m00"]
        tr, det = cxx + cyy, cxx * cyy - cxy * cxy
        disc = math.sqrt(max(tr * tr / 4 - det, 0.0))
        l1, l2 = tr / 2 + disc, max(tr / 2 - disc, 1e-9)
        major, minor = 4 * math.sqrt(l1), 4 * math.sqrt(l2)
        if minor < params.min_diameter_px:
            rejected.append({"uv": where, "area": a, "reason": "too small"})
            continue
        if major > params.max_diameter_px:
            rejected.append({"uv": where, "area": a, "reason": "too large"})
            continue
        if minor / major < params.min_axis_ratio:
            rejected.append({"uv": where, "area": a, "reason": "not elliptical (elongated)"})
            continue
        # outline vs. the moment ellipse: pixels inside one but not the other
        ex = np.arange(win.shape[1], dtype=np.float64)[None, :] - mx  # window coordinates
        ey = np.arange(win.shape[0], dtype=np.float64)[:, None] - my
        r2 = (cyy * ex * ex - 2 * cxy * ex * ey + cxx * ey * ey) / (4.0 * det)
        mismatch = int(np.count_nonzero((r2 <= 1.0) ^ comp))
        outline_px = mismatch / (math.pi * (major + minor) / 2)  # mean departure of the outline
        if outline_px > params.max_outline_error_px:
            rejected.append(
                {
                    "uv": where,
                    "area": a,
                    "reason": f"not elliptical (outline off by {outline_px:.2f} px)",
                }
            )
            continue
        # grey-weighted centroid over the grown component, neighbours excluded
        grown = cv2.dilate(comp.view(np.uint8), kernel).view(bool) & ((lab == 0) | comp)
        wts = (win.astype(np.float32) - np.float32(_local_background(win, lab, noise, bg))) * grown
        mw = cv2.moments(wts)
        total = mw["m00"]
        if total <= 0:
            rejected.append({"uv": where, "area": a, "reason": "no contrast"})
            continue
        uv.append((mw["m10"] / total + xa, mw["m01"] / total + ya))
        axes.append((major, minor))
        angles.append(math.degrees(0.5 * math.atan2(2 * cxy, cxx - cyy)))
        areas.append(a)
        fluxes.append(total)
        peaks.append(float(win[comp].max()))
    out = Blobs(
        np.array(uv, dtype=float).reshape(-1, 2),
        np.array(axes, dtype=float).reshape(-1, 2),
        np.array(angles, dtype=float),
        np.array(areas, dtype=float),
        np.array(fluxes, dtype=float),
        np.array(peaks, dtype=float),
        threshold=float(thr),
        background=bg,
        noise=noise,
        rejected=rejected,
    )
    return out
