"""Stereo calibration from ChArUco (or chessboard) image pairs with OpenCV 5's API:
``cv2.aruco.CharucoDetector`` → ``CharucoBoard.matchImagePoints`` →
``calibrateCamera`` per camera → ``stereoCalibrate`` (extrinsics with the
intrinsics fixed, then everything refined together).

Units: the board's square size in mm, so T comes out in mm.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from .calibfile import StereoCalibration
from .errors import StereoInputError
from .pipeline import load_image
from .render import BoardSpec

__all__ = ["CalibrationReport", "calibrate_stereo", "detect_board"]

MIN_CORNERS = 8


@dataclass
class CalibrationReport:
    calibration: StereoCalibration
    rms_left: float
    rms_right: float
    rms_stereo: float
    pairs_used: list[int]
    skipped: dict[int, str] = field(default_factory=dict)
    per_view_stereo_px: list[float] = field(default_factory=list)

    def as_json(self) -> dict[str, Any]:
        return {
            "rms_left_px": self.rms_left,
            "rms_right_px": self.rms_right,
            "rms_stereo_px": self.rms_stereo,
            "pairs_used": len(self.pairs_used),
            "skipped": {str(k): v for k, v in self.skipped.items()},
            **self.calibration.summary(),
        }


def detect_board(
    img: np.ndarray, board: BoardSpec
) -> tuple[np.ndarray, np.ndarray, np.ndarray] | None:
    """Board corners in one image: (object points n×3 mm, image points n×2 px,
    corner ids n) or None when fewer than MIN_CORNERS are found."""
    import cv2

    if board.kind == "charuco":
        cb = board.charuco_board()
        params = cv2.aruco.CharucoParameters()
        det = cv2.aruco.CharucoDetector(cb, params)
        corners, ids, _, _ = det.detectBoard(img)
        if ids is None or len(ids) < MIN_CORNERS:
            return None
        obj, imgp = cb.matchImagePoints(corners, ids)
        obj = obj.reshape(-1, 3).astype(np.float64)
        return obj, _refine_charuco(img, imgp.reshape(-1, 2), obj, board), ids.ravel().astype(int)
    pattern = (board.cols - 1, board.rows - 1)
    flags = cv2.CALIB_CB_ADAPTIVE_THRESH | cv2.CALIB_CB_NORMALIZE_IMAGE | cv2.CALIB_CB_FAST_CHECK
    ok, corners = cv2.findChessboardCorners(img, pattern, flags=flags)
    if ok:
        pts = corners.reshape(-1, 2).astype(np.float64)
        grid = pts.reshape(pattern[1], pattern[0], 2)
        step = float(np.median(np.linalg.norm(np.diff(grid, axis=1), axis=2)))
        half = int(max(2, min(10, round(0.3 * step))))
        crit = (cv2.TERM_CRITERIA_EPS | cv2.TERM_CRITERIA_COUNT, 100, 1e-4)
        corners = cv2.cornerSubPix(img, corners.astype(np.float32), (half, half), (-1, -1), crit)
    else:  # the sector-based detector finds boards the classic one misses (blur, low contrast)
        ok, corners = cv2.findChessboardCornersSB(
            img, pattern, flags=cv2.CALIB_CB_ACCURACY | cv2.CALIB_CB_NORMALIZE_IMAGE
        )
    if not ok:
        return None
    imgp = corners.reshape(-1, 2).astype(np.float64)
    obj = board.object_corners()
    # the detector may start from either end of a board: orient the grid so that
    # the first row runs left-to-right and the rows top-to-bottom in the image
    grid = imgp.reshape(pattern[1], pattern[0], 2)
    row_dir = grid[0, -1] - grid[0, 0]
    col_dir = grid[-1, 0] - grid[0, 0]
    if row_dir[0] < 0 and col_dir[1] < 0:
        grid = grid[::-1, ::-1]
    imgp = grid.reshape(-1, 2)
    return obj, imgp, np.arange(len(obj))


def _refine_charuco(
    img: np.ndarray, uv: np.ndarray, obj: np.ndarray, board: BoardSpec
) -> np.ndarray:
    """Sub-pixel corners with a window that stays clear of the markers: the
    detector's own refinement window reaches the marker edges next to a corner on
    small or distant boards (0.2–1 px errors); ``cornerSubPix`` within the white
    gap between square corner and marker is unbiased."""
    import cv2

    uv = np.asarray(uv, dtype=np.float64).reshape(-1, 2)
    if len(uv) < 2:
        return uv
    # local scale: image distance of board-adjacent corners
    d_obj = np.linalg.norm(obj[:, None, :2] - obj[None, :, :2], axis=2)
    d_img = np.linalg.norm(uv[:, None] - uv[None], axis=2)
    adjacent = np.isclose(d_obj, board.square_mm)
    if not adjacent.any():
        return uv
    px_per_mm = float(np.median(d_img[adjacent])) / board.square_mm
    gap_px = 0.5 * (board.square_mm - board.marker_mm) * px_per_mm
    half = int(max(2, min(8, math.floor(0.55 * gap_px + 0.5))))
    crit = (cv2.TERM_CRITERIA_EPS | cv2.TERM_CRITERIA_COUNT, 100, 1e-4)
    pts = uv.astype(np.float32).reshape(-1, 1, 2).copy()
    return (
        cv2.cornerSubPix(img, pts, (half, half), (-1, -1), crit).reshape(-1, 2).astype(np.float64)
    )


def calibrate_stereo(
    left: list[Path | str],
    right: list[Path | str],
    board: BoardSpec,
    *,
    dist_coeffs: int = 5,
    fix_k3: bool = False,
) -> CalibrationReport:
    """Calibrate a stereo pair from corresponding left/right images of ``board``."""
    import cv2

    if len(left) != len(right):
        raise StereoInputError(
            f"calibration: {len(left)} left images but {len(right)} right images"
        )
    if len(left) < 3:
        raise StereoInputError(
            f"calibration: {len(left)} image pairs; at least 3 needed (10–20 recommended)"
        )
    size: tuple[int, int] | None = None
    first: str | None = None
    views: list[tuple[int, tuple, tuple]] = []
    skipped: dict[int, str] = {}
    for k, (lp, rp) in enumerate(zip(left, right, strict=True)):
        imgs = []
        for p in (lp, rp):
            img = load_image(p)
            s = (img.shape[1], img.shape[0])
            if size is None:
                size, first = s, str(p)
            elif s != size:
                raise StereoInputError(
                    f"{p}: image is {s[0]}×{s[1]} but {first} is {size[0]}×{size[1]}",
                    hint="all calibration images come from the same cameras at the same resolution",
                )
            if img.dtype != np.uint8:
                img = cv2.convertScaleAbs(img, alpha=255.0 / max(float(img.max()), 1.0))
            imgs.append(img)
        dl, dr = detect_board(imgs[0], board), detect_board(imgs[1], board)
        if dl is None or dr is None:
            skipped[k] = f"board not found in the {'left' if dl is None else 'right'} image"
            continue
        views.append((k, dl, dr))
    if len(views) < 3:
        raise StereoInputError(
            f"calibration: the {board.kind} board was found in only {len(views)} of {len(left)} pairs",
            hint="check the board parameters (--pattern, --squares, --square-mm, --marker-mm, --dictionary)",
        )
    assert size is not None
    flags = 0
    if dist_coeffs == 4 or fix_k3:
        flags |= cv2.CALIB_FIX_K3
    if dist_coeffs == 8:
        flags |= cv2.CALIB_RATIONAL_MODEL
    crit = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 200, 1e-12)

    def mono(which: int):
        obj = [v[1 + which][0].astype(np.float32) for v in views]
        img = [v[1 + which][1].astype(np.float32) for v in views]
        rms, K, D, _, _ = cv2.calibrateCamera(
            obj, img, size, None, None, flags=flags, criteria=crit
        )
        return float(rms), K, D

    rms_l, K1, D1 = mono(0)
    rms_r, K2, D2 = mono(1)
    obj, ipl, ipr, used = [], [], [], []
    for k, (ol, il, idl), (_, ir, idr) in views:
        common, a, b = np.intersect1d(idl, idr, return_indices=True)
        if len(common) < MIN_CORNERS:
            skipped[k] = f"only {len(common)} corners seen in both images"
            continue
        obj.append(ol[a].astype(np.float32))
        ipl.append(il[a].astype(np.float32))
        ipr.append(ir[b].astype(np.float32))
        used.append(k)
    if len(obj) < 3:
        raise StereoInputError(
            f"calibration: only {len(obj)} pairs show enough corners in both images"
        )
    _, K1, D1, K2, D2, R, T, _, _ = cv2.stereoCalibrate(
        obj, ipl, ipr, K1, D1, K2, D2, size, flags=cv2.CALIB_FIX_INTRINSIC, criteria=crit
    )
    res = cv2.stereoCalibrate(
        obj,
        ipl,
        ipr,
        K1,
        D1,
        K2,
        D2,
        size,
        R,
        T,
        flags=flags | cv2.CALIB_USE_INTRINSIC_GUESS,
        criteria=crit,
    )
    rms, K1, D1, K2, D2, R, T = res[:7]
    per_view = res[-1] if len(res) > 9 else None
    ncoef = 8 if dist_coeffs == 8 else 5
    cal = StereoCalibration(
        K1,
        np.asarray(D1).ravel()[:ncoef],
        K2,
        np.asarray(D2).ravel()[:ncoef],
        R,
        np.asarray(T).ravel(),
        size,
        extra={
            "units": "mm",
            "rms_left": rms_l,
            "rms_right": rms_r,
            "rms_stereo": float(rms),
            "pairs": float(len(used)),
            "board": f"{board.kind} {board.cols}x{board.rows} squares {board.square_mm} mm"
            + (
                f", markers {board.marker_mm} mm {board.dictionary}"
                if board.kind == "charuco"
                else ""
            ),
        },
    )
    pv = []
    if per_view is not None:
        pv = [float(math.sqrt(np.mean(np.square(v)))) for v in np.asarray(per_view)]
    return CalibrationReport(cal, rms_l, rms_r, float(rms), used, skipped, pv)
