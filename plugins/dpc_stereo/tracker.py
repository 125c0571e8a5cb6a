"""The ``stereo`` tracker: a calibrated camera pair seeing retro-reflective
targets, from an image sequence (e.g. the samples) or two live cameras
(``cv2.VideoCapture``). Satisfies :class:`dpc.devices.Tracker`; its sensor frame
is the left camera frame (mm). Each read gives a :class:`dpc.records.Measurement`
with the pose of every configured model that was found (visibility: the model is
in ``poses``), the exposure timestamp and the fit residual per model; the full
result of the last frame (pose covariances, targets used, why a model was not
found) is in :attr:`StereoTracker.last`.

Recipe use (paths are relative to the working directory)::

    devices:
      tracker:
        plugin: stereo
        config:
          calibration: samples/stereo/converging/calib.yml
          models: {tool: samples/stereo/converging/models/tool.yaml,
                   cube: samples/stereo/converging/models/cube.yaml}
          images: {left: "samples/stereo/converging/pairs/*_left.png",
                   right: "samples/stereo/converging/pairs/*_right.png", loop: true}
"""

from __future__ import annotations

import glob
from pathlib import Path
from typing import Any

from pydantic import BaseModel, ConfigDict, Field, model_validator

from dpc.errors import ConfigError, TrackingLost
from dpc.records import Measurement

__all__ = [
    "CameraSource",
    "ImageSource",
    "StereoTracker",
    "StereoTrackerConfig",
    "make_stereo_tracker",
]


class ImageSource(BaseModel):
    """Image pairs from files, in sorted order."""

    model_config = ConfigDict(extra="forbid")

    left: str | list[str] = Field(
        ..., description="left images: a glob pattern, a directory, or a list of files"
    )
    right: str | list[str] = Field(
        ..., description="right images, as many as left, in the same order"
    )
    timestamps: str | None = Field(
        None,
        description="text file with one exposure time (s) per pair (first column); default: index / rate_hz",
    )
    loop: bool = Field(
        False, description="start again after the last pair (otherwise tracking is lost)"
    )
    realtime: bool = Field(
        False,
        description="deliver pairs at rate_hz on a real job clock (else as fast as read, stamped "
        "when read); a simulated clock always advances to each pair's time",
    )


class CameraSource(BaseModel):
    """Two live cameras opened with ``cv2.VideoCapture``."""

    model_config = ConfigDict(extra="forbid")

    left: int | str = Field(..., description="left camera: device index or URL / pipeline string")
    right: int | str = Field(..., description="right camera")
    width: int | None = Field(None, gt=0, description="requested frame width (px)")
    height: int | None = Field(None, gt=0, description="requested frame height (px)")
    backend: str | None = Field(None, description="cv2.CAP_* backend name, e.g. CAP_V4L2")


class StereoTrackerConfig(BaseModel):
    """The stereo tracker: calibration, target models and an image source."""

    model_config = ConfigDict(extra="forbid")

    calibration: str = Field(
        ...,
        description="stereo calibration file (FileStorage YAML: M1 D1 M2 D2 R T image_size, mm), relative to the recipe's folder",
    )
    models: dict[str, str] = Field(
        ..., min_length=1, description="model name → model file (YAML, mm)"
    )
    images: ImageSource | None = Field(None, description="read image pairs from files")
    cameras: CameraSource | None = Field(None, description="read two live cameras")
    rate_hz: float = Field(29.0, gt=0, le=1000, description="nominal frame rate (Hz)")
    latency_s: float = Field(
        0.0,
        ge=0,
        description="delay from exposure to delivery to subtract from the timestamp (cameras)",
    )
    threshold: float | None = Field(
        None, description="absolute blob threshold (DN); default: automatic"
    )
    min_contrast: float = Field(
        25.0, gt=0, description="automatic threshold: at least this above the background (DN)"
    )
    epipolar_tol_px: float = Field(
        1.0, gt=0, description="largest distance from the epipolar line (px)"
    )
    distance_tolerance_mm: float = Field(
        0.3, gt=0, description="tolerance of target-to-target distances (mm)"
    )
    max_residual_mm: float = Field(
        0.5, gt=0, description="largest RMS rigid-fit residual of a found model (mm)"
    )
    min_targets: int = Field(4, ge=4, description="fewest targets of a model seen in both images")
    threads: int = Field(
        2, ge=1, le=2, description="detect the two images in parallel (2) or in turn (1)"
    )

    opencv_threads: int | None = Field(
        1,
        ge=0,
        description="cv2.setNumThreads for the process (None: OpenCV's default); OpenCV's "
        "worker threads do not speed up the small per-target work and cost a core",
    )

    @model_validator(mode="after")
    def _one_source(self) -> StereoTrackerConfig:
        if (self.images is None) == (self.cameras is None):
            raise ValueError(
                "give exactly one source: images: {left, right} or cameras: {left, right}"
            )
        return self


def _expand(spec: str | list[str], what: str) -> list[str]:
    if isinstance(spec, list):
        return [str(s) for s in spec]
    p = Path(spec)
    if p.is_dir():
        files = sorted(
            str(f)
            for f in p.iterdir()
            if f.suffix.lower() in (".png", ".tif", ".tiff", ".bmp", ".jpg", ".pgm")
        )
    else:
        files = sorted(glob.glob(spec))
    if not files:
        raise ConfigError(f"stereo tracker: {what} images {spec!r} match no file")
    return files


class StereoTracker:
    """See the module docstring."""

    def __init__(self, config: StereoTrackerConfig, clock: Any, log: Any = None) -> None:
        from .calibfile import load_calibration
        from .matching import MatchParams
        from .model import LocateParams, TargetModel, load_model
        from .pipeline import StereoLocator
        from .targets import DetectionParams

        if config.opencv_threads is not None:
            import cv2

            cv2.setNumThreads(config.opencv_threads)
        self.config = config
        self.clock = clock
        self.rate_hz = config.rate_hz
        self.latency_s = config.latency_s
        self.log = log
        cal = load_calibration(config.calibration)
        models = []
        for name, path in config.models.items():
            m = load_model(path)
            models.append(
                TargetModel(name, m.points, m.diameter, m.normals, m.offset2targets, m.source)
            )
        self.locator = StereoLocator(
            cal,
            models,
            DetectionParams(threshold=config.threshold, min_contrast=config.min_contrast),
            MatchParams(epipolar_tol_px=config.epipolar_tol_px),
            LocateParams(
                distance_tolerance_mm=config.distance_tolerance_mm,
                max_residual_mm=config.max_residual_mm,
                min_targets=config.min_targets,
            ),
            threads=config.threads,
        )
        self.last = None
        """The :class:`dpc_stereo.pipeline.FrameResult` of the last frame read."""
        self._files: tuple[list[str], list[str]] | None = None
        self._stamps: list[float] | None = None
        if config.images is not None:
            left = _expand(config.images.left, "left")
            right = _expand(config.images.right, "right")
            if len(left) != len(right):
                raise ConfigError(
                    f"stereo tracker: {len(left)} left images but {len(right)} right images"
                )
            self._files = (left, right)
            if config.images.timestamps:
                self._stamps = _read_stamps(config.images.timestamps, len(left))
        self._caps: list[Any] = []
        self._index = 0
        self._t0 = 0.0
        self._connected = False

    # -- ModelCatalog ----------------------------------------------------------------

    def models(self) -> list[str]:
        """The target models of the config (``models:`` keys): what it can locate."""
        return list(self.config.models)

    # -- Tracker ---------------------------------------------------------------------

    def connect(self) -> None:
        if self._connected:
            return
        self._t0 = self.clock.now()
        self._index = 0
        if self.config.cameras is not None:
            self._open_cameras()
        self._connected = True

    def read(self, timeout_s: float) -> Measurement:
        if not self._connected:
            self.connect()
        if self._files is not None:
            left, right, stamp = self._next_files()
        else:
            left, right, stamp = self._grab(timeout_s)
        result = self.locator.process(left, right)
        self.last = result
        poses = {name: p.pose for name, p in result.poses.items()}
        residual = {name: p.residual_mm for name, p in result.poses.items()}
        return Measurement(
            timestamp=stamp, poses=poses, received=self.clock.now(), residual_mm=residual
        )

    def close(self) -> None:
        for cap in self._caps:
            try:
                cap.release()
            except Exception:  # pragma: no cover - a driver that fails to release
                pass
        self._caps = []
        self.locator.close()
        self._connected = False

    # -- sources ---------------------------------------------------------------------

    def _next_files(self):
        from .pipeline import load_image

        assert self._files is not None and self.config.images is not None
        n = len(self._files[0])
        if self._index >= n:
            if not self.config.images.loop:
                raise TrackingLost(f"stereo tracker: the image sequence ended after {n} pairs")
            self._index = 0
            self._t0 += n / self.rate_hz
        k = self._index
        self._index += 1
        due = self._t0 + k / self.rate_hz
        if self.config.images.realtime or getattr(self.clock, "simulated", False):
            # a simulated clock advances to the pair's time at no wall-clock cost, so a
            # frame is never stamped ahead of the clock that receives it
            self.clock.sleep_until(due)
            stamp = due
        else:  # as fast as read on a real clock: the pair is exposed when it is read
            stamp = self.clock.now() - self.latency_s
        if self._stamps is not None:
            stamp = self._stamps[k]
        return load_image(self._files[0][k]), load_image(self._files[1][k]), stamp

    def _open_cameras(self) -> None:
        import cv2

        cfg = self.config.cameras
        assert cfg is not None
        api = getattr(cv2, cfg.backend) if cfg.backend else cv2.CAP_ANY
        for which, dev in (("left", cfg.left), ("right", cfg.right)):
            cap = cv2.VideoCapture(dev, api)
            if not cap.isOpened():
                self.close()
                raise ConfigError(f"stereo tracker: cannot open the {which} camera {dev!r}")
            if cfg.width:
                cap.set(cv2.CAP_PROP_FRAME_WIDTH, cfg.width)
            if cfg.height:
                cap.set(cv2.CAP_PROP_FRAME_HEIGHT, cfg.height)
            self._caps.append(cap)

    def _grab(self, timeout_s: float):
        import cv2

        deadline = self.clock.now() + timeout_s
        while True:
            # grab both first (close in time), then decode
            t = self.clock.now()
            ok = all(cap.grab() for cap in self._caps)
            if ok:
                frames = [cap.retrieve()[1] for cap in self._caps]
                if all(f is not None for f in frames):
                    grey = [
                        cv2.cvtColor(f, cv2.COLOR_BGR2GRAY) if f.ndim == 3 else f for f in frames
                    ]
                    return grey[0], grey[1], t - self.latency_s
            if self.clock.now() >= deadline:
                raise TrackingLost(
                    f"stereo tracker: no frame from the cameras within {timeout_s:.3f} s"
                )
            self.clock.sleep(0.001)


def _read_stamps(path: str, n: int) -> list[float]:
    p = Path(path)
    try:
        lines = [
            ln.split(",")[0].split()[0]
            for ln in p.read_text().splitlines()
            if ln.strip() and not ln.startswith("#")
        ]
        stamps = [float(v) for v in lines]
    except (OSError, ValueError, IndexError) as exc:
        raise ConfigError(f"{path}: cannot read timestamps ({exc})") from None
    if len(stamps) < n:
        raise ConfigError(f"{path}: {len(stamps)} timestamps for {n} image pairs")
    return stamps


def make_stereo_tracker(config: StereoTrackerConfig, context: Any) -> StereoTracker:
    """Factory of the ``stereo`` tracker; file names are relative to the recipe's folder."""
    if hasattr(context, "path"):
        config = _resolved(config, lambda name: str(context.path(name)))
    return StereoTracker(config, context.clock, getattr(context, "log", None))


def _resolved(config: StereoTrackerConfig, path: Any) -> StereoTrackerConfig:
    """The config with every file name (calibration, models, images, timestamps) mapped
    through ``path``."""
    update: dict[str, Any] = {
        "calibration": path(config.calibration),
        "models": {name: path(p) for name, p in config.models.items()},
    }
    if config.images is not None:
        im = config.images

        def side(spec: str | list[str]) -> str | list[str]:
            return [path(s) for s in spec] if isinstance(spec, list) else path(spec)

        update["images"] = im.model_copy(
            update={
                "left": side(im.left),
                "right": side(im.right),
                "timestamps": path(im.timestamps) if im.timestamps else im.timestamps,
            }
        )
    return config.model_copy(update=update)
