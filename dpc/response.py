"""How a cell responds: the dynamics between "offset consumed" and "tool in place".

A robot controller reports a DPM offset as consumed when its interpolator has taken
it; the arm arrives later. Between the two sit (per axis of the tool pose in the user
frame):

- a **dead time** ``dead_time_s``: the offset is taken at the next interpolation
  period and reaches the servo one period later, plus the link write (1–2 ITP of
  8 ms on a Fanuc, plus a few ms);
- a first-order **servo lag** ``servo_lag_s`` = 1 / position-loop gain (Kv ≈ 30 s⁻¹
  gives ≈ 33 ms; feed-forward brings it towards 10 ms);
- one lightly damped **structural mode** (``mode_hz``, ``mode_damping``) excited by the
  commanded acceleration: a 20 kg-class six-axis arm has its first modes at 8–15 Hz
  with ζ ≈ 0.03–0.05 (0 Hz: no mode);
- **lost motion** (backlash) ``backlash_mm`` at the tool: 0.02–0.05 mm.

The tracker adds its own pipeline **latency** (exposure, transfer, target extraction,
model fit, API event: one to two frames at 29 Hz, 35–70 ms) and frame-to-frame
**correlated noise** (``noise_correlation``: the lag-one correlation of an AR(1) noise
process; 0 is white).

This module holds the engine's view of these numbers: the presets (``ideal``,
``nominal``, ``pessimistic``), the parser of a ``dynamics:`` recipe value (a preset
name, or a mapping that may start from a ``preset`` and override keys), and the
response file written by ``dpc identify`` and read by estimators and controllers
(``response: FILE``). The simulated cell uses the same presets as its physics, so an
estimator that assumes ``nominal`` is exactly right on a ``nominal`` sim and wrong,
as it would be on a real cell, on any other.

Units: seconds, hertz, millimetres.
"""

from __future__ import annotations

import json
import math
from collections.abc import Mapping
from pathlib import Path
from typing import Any, TypeVar

from pydantic import BaseModel, ConfigDict, Field, ValidationError

from dpc.errors import ConfigError
from dpc.quantities import Number, StrictModel

PRESET_NAMES = ("ideal", "nominal", "pessimistic")

RESPONSE_FORMAT = "dpc-response"
RESPONSE_VERSION = 1


class _Finite(StrictModel):
    model_config = ConfigDict(**StrictModel.model_config, frozen=True)


class RobotResponse(_Finite):
    """The arm's response to a commanded offset, per axis (s, Hz, mm)."""

    dead_time_s: Number = Field(
        0.0,
        ge=0.0,
        le=1.0,
        description="dead time from the offset being consumed to the servo starting to move (s)",
    )
    servo_lag_s: Number = Field(
        0.0,
        ge=0.0,
        le=1.0,
        description="first-order servo time constant = 1 / position-loop gain (s)",
    )
    mode_hz: Number = Field(
        0.0,
        ge=0.0,
        le=200.0,
        description="natural frequency of the dominant structural mode (Hz); 0: no mode",
    )
    mode_damping: Number = Field(
        0.0, ge=0.0, lt=1.0, description="damping ratio ζ of that mode (0 ≤ ζ < 1)"
    )
    backlash_mm: Number = Field(
        0.0, ge=0.0, le=1.0, description="lost motion at the tool per axis on a reversal (mm)"
    )

    @property
    def is_ideal(self) -> bool:
        """True when the arm is exactly where it was commanded the instant it is consumed."""
        return (
            self.dead_time_s == 0
            and self.servo_lag_s == 0
            and self.mode_hz == 0
            and self.backlash_mm == 0
        )


class TrackerResponse(_Finite):
    """The tracker's pipeline latency and noise colour (s, unitless)."""

    latency_s: Number = Field(
        0.015, ge=0.0, le=1.0, description="delay from exposure to delivery of a frame (s)"
    )
    noise_correlation: Number = Field(
        0.0, ge=0.0, lt=1.0, description="lag-one correlation of the frame noise (AR(1)); 0: white"
    )


ROBOT_PRESETS: dict[str, RobotResponse] = {
    "ideal": RobotResponse(),
    "nominal": RobotResponse(
        dead_time_s=0.016, servo_lag_s=0.033, mode_hz=10.0, mode_damping=0.05, backlash_mm=0.02
    ),
    "pessimistic": RobotResponse(
        dead_time_s=0.040, servo_lag_s=0.050, mode_hz=8.0, mode_damping=0.03, backlash_mm=0.04
    ),
}
"""Robot presets: ``ideal`` is the arm of the first dpc release (in place when consumed);
``nominal`` and ``pessimistic`` follow the figures in this module's docstring."""

TRACKER_PRESETS: dict[str, TrackerResponse] = {
    "ideal": TrackerResponse(latency_s=0.015, noise_correlation=0.0),
    "nominal": TrackerResponse(latency_s=0.050, noise_correlation=0.43),
    "pessimistic": TrackerResponse(latency_s=0.070, noise_correlation=0.6),
}
"""Tracker presets. ``nominal`` correlation 0.43: an AR(1) noise whose 10-frame means
wander 1.5× as much as white noise of the same σ (thesis §3.4: ≈ 0.03 mm in Z where
white noise predicts ≈ 0.02 mm)."""

M = TypeVar("M", bound=BaseModel)


def parse_dynamics(
    spec: str | Mapping[str, Any] | M, presets: Mapping[str, M], where: str = "dynamics"
) -> M:
    """A preset name, a mapping (optionally ``preset: NAME`` plus overrides) or a model
    instance → the model. Raises :class:`ConfigError` naming ``where`` and the key."""
    model_type = type(next(iter(presets.values())))
    if isinstance(spec, model_type):
        return spec
    if isinstance(spec, str):
        if spec not in presets:
            raise ConfigError(
                f"{where}: unknown preset {spec!r}",
                f"use one of {', '.join(presets)} or a mapping of {', '.join(model_type.model_fields)}",
            )
        return presets[spec]
    if not isinstance(spec, Mapping):
        raise ConfigError(
            f"{where}: expected a preset name or a mapping, got {type(spec).__name__}"
        )
    values = dict(spec)
    base_name = values.pop("preset", "ideal")
    if base_name not in presets:
        raise ConfigError(
            f"{where} → preset: unknown preset {base_name!r}", f"use one of {', '.join(presets)}"
        )
    merged = {**presets[base_name].model_dump(), **values}
    try:
        return model_type.model_validate(merged)
    except ValidationError as exc:
        first = exc.errors()[0]
        key = " → ".join(str(p) for p in first["loc"])
        raise ConfigError(
            f"{where} → {key}: {first['msg']} (got {first.get('input')!r})",
            f"keys: preset, {', '.join(model_type.model_fields)}",
        ) from None


def with_hand_over(
    response: RobotResponse, dead_time_s: float, filter_lag_s: float
) -> RobotResponse:
    """``response`` with a robot's hand-over added (s; :class:`dpc.devices.HandOver`):
    its dead time, and its first-order filter of time constant ``filter_lag_s`` as that
    much more dead time — the same mean delay; against the exact pole in series with the
    servo lag, at a 10 Hz mode its phase differs by 2° for an 8 ms filter (EGM's 20 Hz
    ``\\LpFilter``), its gain by 11 %. Raises :class:`ConfigError` for a negative or
    non-finite value."""
    for name, value in (("dead_time_s", dead_time_s), ("filter_lag_s", filter_lag_s)):
        if not math.isfinite(value) or value < 0:
            raise ConfigError(
                f"the robot's hand-over: {name} must be a finite number ≥ 0 s, got {value!r}",
                "check the robot's cycle and filter settings",
            )
    if dead_time_s == 0 and filter_lag_s == 0:
        return response
    added = float(response.dead_time_s) + dead_time_s + filter_lag_s
    return response.model_copy(update={"dead_time_s": round(added, 9)})


class ResponseFile(BaseModel):
    """What ``dpc identify`` writes and ``response: FILE`` reads (JSON)."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    format: str = Field(RESPONSE_FORMAT, description="always 'dpc-response'")
    version: int = Field(RESPONSE_VERSION, description="file format version")
    cell: str | None = Field(
        None, description="identity of the robot the response was measured on (None: any)"
    )
    robot: RobotResponse = Field(
        description="cell-wide response (the dominant axis or a fit over all)"
    )
    axes: dict[str, RobotResponse] = Field(
        default_factory=dict, description="per-axis fits (x, y, z, w, p, r), when made"
    )
    tracker: TrackerResponse | None = Field(
        None, description="tracker latency and noise colour, when measured"
    )
    fit: dict[str, Any] = Field(
        default_factory=dict, description="fit quality (residuals, step sizes, samples)"
    )


def load_response_file(path: str | Path, cell: str | None = None) -> ResponseFile:
    """Read a response file. Raises :class:`ConfigError` (file, reason, hint) when it is
    missing, malformed, of another format or version, or measured on another cell
    (``cell`` given and the file names a different one)."""
    path = Path(path)
    hint = "run `dpc identify RECIPE --out FILE` to measure one, or remove `response:` to use the nominal defaults"
    try:
        raw = json.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise ConfigError(f"{path}: response file not found", hint) from None
    except (OSError, UnicodeDecodeError, ValueError, RecursionError) as exc:
        raise ConfigError(
            f"{path}: not a readable JSON response file ({type(exc).__name__}: {exc})", hint
        ) from None
    if not isinstance(raw, dict) or raw.get("format") != RESPONSE_FORMAT:
        raise ConfigError(
            f"{path}: not a dpc response file (format is not {RESPONSE_FORMAT!r})", hint
        )
    if raw.get("version") != RESPONSE_VERSION:
        raise ConfigError(
            f"{path}: response file version {raw.get('version')!r}; this dpc reads version {RESPONSE_VERSION}",
            hint,
        )
    try:
        file = ResponseFile.model_validate(raw)
    except ValidationError as exc:
        first = exc.errors()[0]
        key = " → ".join(str(p) for p in first["loc"])
        raise ConfigError(f"{path}: {key}: {first['msg']}", hint) from None
    if cell is not None and file.cell is not None and file.cell != cell:
        raise ConfigError(
            f"{path}: measured on cell {file.cell!r}, this job's robot is {cell!r}",
            "identify this cell again (`dpc identify`), or remove `response:`",
        )
    return file


def save_response_file(file: ResponseFile, path: str | Path) -> Path:
    """Write a response file atomically (JSON, 2-space indent). Returns the path."""
    path = Path(path)
    tmp = path.with_name(f".{path.name}.tmp")
    tmp.write_text(json.dumps(file.model_dump(mode="json"), indent=2) + "\n", encoding="utf-8")
    tmp.replace(path)
    return path
