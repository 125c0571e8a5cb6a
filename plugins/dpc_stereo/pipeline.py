"""One image pair → targets → 3-D points → model poses, and image loading with
the checks a user needs (missing, unreadable, wrong size)."""

from __future__ import annotations

import time
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .calibfile import StereoCalibration
from .errors import ModelNotFound, StereoInputError
from .matching import MatchParams, StereoPoints, match_and_triangulate
from .model import LocateParams, ModelPose, TargetModel, locate_model
from .targets import Blobs, DetectionParams, detect_targets

__all__ = ["FrameResult", "StereoLocator", "check_size", "load_image"]


def load_image(path: Path | str) -> np.ndarray:
    """A grey image (uint8 or uint16) from a file; StereoInputError naming the file."""
    import cv2

    p = Path(path)
    if not p.exists():
        raise StereoInputError(f"{path}: no such image file")
    if not p.is_file():
        raise StereoInputError(f"{path}: not a file")
    img = cv2.imread(str(p), cv2.IMREAD_UNCHANGED)
    if img is None or img.size == 0:
        raise StereoInputError(f"{path}: cannot read the image (not an image file, or corrupt)")
    if img.ndim == 3:
        code = cv2.COLOR_BGRA2GRAY if img.shape[2] == 4 else cv2.COLOR_BGR2GRAY
        img = cv2.cvtColor(img, code)
    if img.dtype not in (np.uint8, np.uint16):
        raise StereoInputError(f"{path}: {img.dtype} pixels; expected 8- or 16-bit grey")
    return img


def check_size(img: np.ndarray, name: str, cal: StereoCalibration) -> None:
    h, w = img.shape[:2]
    if (w, h) != tuple(cal.image_size):
        cw, ch = cal.image_size
        raise StereoInputError(
            f"{name}: image is {w}×{h} but the calibration {cal.source or ''} is for {cw}×{ch}".replace(
                "  ", " "
            ),
            hint="use the calibration made with these cameras at this resolution (binning and ROI change it)",
        )


@dataclass
class FrameResult:
    """Everything measured in one image pair."""

    blobs: tuple[Blobs, Blobs]
    points: StereoPoints
    poses: dict[str, ModelPose] = field(default_factory=dict)
    failures: dict[str, str] = field(default_factory=dict)
    """Why a model was not found (by model name)."""
    timings_ms: dict[str, float] = field(default_factory=dict)


class StereoLocator:
    """Detects, matches, triangulates and locates the models in image pairs."""

    def __init__(
        self,
        calibration: StereoCalibration,
        models: list[TargetModel] | tuple[TargetModel, ...] = (),
        detection: DetectionParams | None = None,
        matching: MatchParams | None = None,
        locate: LocateParams | None = None,
        threads: int = 1,
    ) -> None:
        self.calibration = calibration
        self.geometry = calibration.geometry()
        self.models = list(models)
        self.detection = detection or DetectionParams()
        self.matching = matching or MatchParams()
        self.locate = locate or LocateParams()
        self._pool = ThreadPoolExecutor(max_workers=2) if threads > 1 else None

    def close(self) -> None:
        if self._pool is not None:
            self._pool.shutdown(wait=False)
            self._pool = None

    def detect(self, left: np.ndarray, right: np.ndarray) -> tuple[Blobs, Blobs]:
        if self._pool is not None:
            fr = self._pool.submit(detect_targets, right, self.detection)
            bl = detect_targets(left, self.detection)
            return bl, fr.result()
        return detect_targets(left, self.detection), detect_targets(right, self.detection)

    def process(
        self, left: np.ndarray, right: np.ndarray, names: tuple[str, str] = ("left", "right")
    ) -> FrameResult:
        """Locate every model in one pair (images already loaded)."""
        if left.shape[:2] != right.shape[:2]:
            # name the image that is not the calibration's, and the other's size
            bad = 1 if tuple(left.shape[1::-1]) == tuple(self.calibration.image_size) else 0
            other = (left, right)[1 - bad]
            try:
                check_size((left, right)[bad], names[bad], self.calibration)
            except StereoInputError as exc:
                oh, ow = other.shape[:2]
                exc.message = (
                    f"{exc.message}; the two images differ in size (the other one is {ow}×{oh})"
                )
                exc.args = (exc.message,)
                raise
        check_size(left, names[0], self.calibration)
        check_size(right, names[1], self.calibration)
        t0 = time.perf_counter()
        bl, br = self.detect(left, right)
        t1 = time.perf_counter()
        pts = match_and_triangulate(bl, br, self.geometry, self.matching)
        t2 = time.perf_counter()
        result = FrameResult((bl, br), pts)
        for model in self.models:
            try:
                result.poses[model.name] = locate_model(model, pts, self.geometry, self.locate)
            except ModelNotFound as exc:
                result.failures[model.name] = exc.message
        t3 = time.perf_counter()
        result.timings_ms = {
            "detect": 1e3 * (t1 - t0),
            "match": 1e3 * (t2 - t1),
            "pose": 1e3 * (t3 - t2),
            "total": 1e3 * (t3 - t0),
        }
        return result

    def process_files(self, left: Path | str, right: Path | str) -> FrameResult:
        return self.process(load_image(left), load_image(right), (str(left), str(right)))
