"""Configuration schemas of the ``ctrack`` tracker (pydantic; every field documented,
unknown keys are errors). Units: mm, degrees, seconds."""

from __future__ import annotations

from typing import Literal

from dpc_sim.part_motion import PartMotionConfig
from pydantic import BaseModel, ConfigDict, Field, model_validator

from dpc.net import is_loopback

XYZWPR = tuple[float, float, float, float, float, float]

THESIS_PP_MM = (0.06, 0.05, 0.12)
"""Peak-to-peak static noise of the C-Track along X, Y, Z over ~1000 frames (thesis §3.4, Fig. 3.12)."""

THESIS_SIGMA_MM = (0.0092, 0.0077, 0.0185)
"""σ of Gaussian noise whose range over 1000 frames (≈ 6.5 σ) is the thesis's p-p."""


class _Strict(BaseModel):
    model_config = ConfigDict(extra="forbid")


class LimitsConfig(_Strict):
    """Plausibility checks a model must pass to be visible (else it is invisible, never wrong)."""

    max_range_mm: float = Field(
        20000.0, gt=0, description="largest absolute position coordinate (mm)"
    )
    min_targets: int = Field(
        3, ge=0, description="fewest targets a visible model may be computed from"
    )
    max_residual_mm: float = Field(
        0.25, gt=0, description="largest fit residual of a visible model (mm)"
    )


class ColumnMapping(_Strict):
    """How to read another program's CSV export (one row per model and frame — layout
    ``long`` — or one row per frame with columns per model — layout ``wide``, where
    ``{model}`` in a column name is replaced by each name of ``models``)."""

    layout: Literal["long", "wide"] = Field(
        "long", description="'long': a model-name column; 'wide': column names with {model}"
    )
    delimiter: str = Field(",", min_length=1, max_length=1, description="CSV field separator")
    time: str = Field("t", description="column of the frame time")
    time_unit: Literal["s", "ms", "us"] = Field("s", description="unit of the time column")
    model: str | None = Field(None, description="column of the model name (layout long)")
    models: list[str] = Field(
        default_factory=list, description="model names substituted for {model} (layout wide)"
    )
    x: str = Field("x", description="column of the X position")
    y: str = Field("y", description="column of the Y position")
    z: str = Field("z", description="column of the Z position")
    position_unit: Literal["mm", "m", "in"] = Field(
        "mm", description="unit of the position columns"
    )
    orientation: Literal["wpr", "quat", "euler"] = Field(
        "wpr",
        description="'wpr': Fanuc W,P,R columns; 'quat': qw,qx,qy,qz; 'euler': w,p,r columns read as scipy Euler angles `euler`",
    )
    w: str | None = Field("w", description="column of W (or the first Euler angle)")
    p: str | None = Field("p", description="column of P (or the second Euler angle)")
    r: str | None = Field("r", description="column of R (or the third Euler angle)")
    qw: str | None = Field(None, description="column of the quaternion's scalar part")
    qx: str | None = Field(None, description="column of the quaternion's x")
    qy: str | None = Field(None, description="column of the quaternion's y")
    qz: str | None = Field(None, description="column of the quaternion's z")
    euler: str = Field(
        "xyz",
        pattern="^([xyz]{3}|[XYZ]{3})$",
        description="scipy Euler sequence: lower case extrinsic, upper case intrinsic",
    )
    angle_unit: Literal["deg", "rad"] = Field("deg", description="unit of the angle columns")
    visible: str | None = Field(
        None, description="column of the visible/tracked flag (none: a row with numbers is visible)"
    )
    visible_values: list[str] = Field(
        default_factory=lambda: ["1", "true", "yes", "y", "visible", "ok", "tracked"],
        description="values of the visible column meaning visible (case-insensitive)",
    )
    targets: str | None = Field(None, description="column of the number of targets seen")
    residual: str | None = Field(None, description="column of the fit residual (mm)")
    rename: dict[str, str] = Field(
        default_factory=dict, description="model names of the export → dpc names"
    )
    rate_hz: float | None = Field(
        None, gt=0, description="frame rate (default: from the time column)"
    )

    @model_validator(mode="after")
    def _check(self) -> ColumnMapping:
        if self.layout == "long" and not self.model:
            raise ValueError("layout 'long' needs 'model': the column of the model name")
        if self.layout == "wide" and not self.models:
            raise ValueError("layout 'wide' needs 'models': the names to put in place of {model}")
        if self.orientation == "quat" and not all((self.qw, self.qx, self.qy, self.qz)):
            raise ValueError("orientation 'quat' needs the columns qw, qx, qy, qz")
        if self.orientation != "quat" and not all((self.w, self.p, self.r)):
            raise ValueError(f"orientation {self.orientation!r} needs the columns w, p, r")
        return self


class ReplayConfig(_Strict):
    """Play a recording (``dpc record`` JSONL, or a CSV export with ``columns``)."""

    path: str = Field(description="the recording file (relative to the recipe's folder)")
    timing: Literal["original", "fast"] = Field(
        "original",
        description="'original': frames at their recorded intervals on the job's clock (instant in simulated time); "
        "'fast': each read returns the next frame at once, stamped with the clock's time",
    )
    speed: float = Field(
        1.0, gt=0, description="speed factor of 'original' timing (2: twice as fast)"
    )
    loop: bool = Field(
        False, description="start again at the end (else the tracker reports tracking lost)"
    )
    columns: ColumnMapping | None = Field(
        None, description="column mapping to import another program's CSV export"
    )


class ReferenceModelConfig(_Strict):
    """A dynamic-reference model the emulator adds: targets fixed in the cell."""

    name: str = Field("ref", description="model name of the reference")
    pose: XYZWPR = Field(
        (1000.0, 300.0, -400.0, 0.0, 0.0, 0.0), description="ref2world [X,Y,Z,W,P,R] (mm, deg)"
    )


class SensorMotionConfig(_Strict):
    """The sensor itself moving (a tripod knocked, a floor vibrating): what dynamic referencing removes."""

    drift_mm_s: tuple[float, float, float] = Field(
        (0.0, 0.0, 0.0), description="sensor drift velocity in its own frame (mm/s)"
    )
    drift_deg_s: float = Field(0.0, description="sensor rotation rate about its own Y axis (deg/s)")
    vibration_mm: float = Field(
        0.0, ge=0, description="amplitude of a sinusoidal sensor vibration along X (mm)"
    )
    vibration_hz: float = Field(3.0, gt=0, description="frequency of the vibration (Hz)")


class FaultsConfig(_Strict):
    """Fault injection for tests and demos."""

    nan_every: int = Field(
        0, ge=0, description="every N-th frame carries NaN in the tool pose (0: off)"
    )
    garbage_every: int = Field(0, ge=0, description="every N-th line sent is not JSON (0: off)")
    stop_after_s: float | None = Field(
        None, gt=0, description="stop sending frames after this long (connection stays open)"
    )
    disconnect_after_s: float | None = Field(
        None, gt=0, description="close every client connection after this long"
    )


class EmulatorConfig(_Strict):
    """The C-Track emulator: the simulated cell seen at 29 Hz with the noise of thesis §3.4.

    In a recipe (``emulator:`` of the ``ctrack`` tracker) it runs in a thread of the
    job, bound to 127.0.0.1, serving the job's simulated cell (the ``sim`` robot's
    true tool and the part); the client connects to it over loopback. Needs ``clock: real``.
    """

    rate_hz: float = Field(
        29.0, gt=0, le=1000, description="frame rate (Hz); the C-Track runs at up to 29 Hz"
    )
    latency_s: float = Field(0.015, ge=0, le=1.0, description="delay from exposure to sending (s)")
    noise_mm: tuple[float, float, float] = Field(
        THESIS_SIGMA_MM,
        description="σ of the position noise along the sensor X, Y, Z (mm): §3.4 p-p 0.06/0.05/0.12 over 1000 frames",
    )
    noise_deg: float = Field(
        0.003, ge=0, description="σ of the orientation noise about each sensor axis (deg)"
    )
    noise_scale: float = Field(1.0, ge=0, description="multiplies all noise (0: a perfect tracker)")
    dropout_prob: float = Field(
        0.002, ge=0, le=1, description="probability per frame and model that an occlusion starts"
    )
    dropout_frames: int = Field(3, ge=1, description="mean length of an occlusion (frames)")
    targets: dict[str, int] = Field(
        default_factory=lambda: {"tool": 8, "cube": 18, "ref": 6},
        description="targets seen per model when visible (the thesis's cube model has 18)",
    )
    residual_mm: float = Field(
        0.015, ge=0, description="typical fit residual reported per model (mm)"
    )
    tool_model: str | None = Field(
        None,
        description="model name of the tool (origin at the true TCP); null: the recipe's models.tool",
    )
    part_model: str | None = Field(
        None,
        description="model name of the part; null: the recipe's models.part (by default the "
        "part's name)",
    )
    reference: ReferenceModelConfig | None = Field(
        None, description="add a dynamic-reference model fixed in the cell"
    )
    sensor_motion: SensorMotionConfig = Field(
        default_factory=SensorMotionConfig, description="motion of the sensor itself"
    )
    sensor_pose: XYZWPR | None = Field(
        None, description="sensor2world [X,Y,Z,W,P,R]; default: the simulated cell's"
    )
    part_pose: XYZWPR = Field(
        (1100.0, 0.0, -250.0, 0.0, 0.0, 0.0), description="initial part2world (mm, deg)"
    )
    part_motion: PartMotionConfig = Field(
        default_factory=PartMotionConfig, description="how the part moves"
    )
    faults: FaultsConfig = Field(default_factory=FaultsConfig, description="fault injection")


class CTrackConfig(_Strict):
    """Creaform C-Track through the ``dpc-ctrack/1`` stream of a bridge (or a recording)."""

    source: Literal["tcp", "replay"] = Field(
        "tcp", description="'tcp': a live stream; 'replay': a recording"
    )
    host: str = Field("127.0.0.1", description="address of the bridge (tcp)")
    port: int = Field(
        5757,
        ge=0,
        le=65535,
        description="TCP port of the bridge (0 only with an in-process emulator: any free port)",
    )
    connect_timeout_s: float = Field(2.0, gt=0, description="how long to try to connect (s)")
    reconnect_interval_s: float = Field(
        0.25, gt=0, description="pause between reconnection attempts after the stream broke (s)"
    )
    reconnect: bool = Field(
        True, description="reconnect when the connection breaks (else tracking is lost)"
    )
    rate_hz: float = Field(
        29.0, gt=0, le=1000, description="nominal frame rate (Hz); the bridge's hello overrides it"
    )
    stale_periods: float = Field(
        1.5,
        gt=0,
        le=100,
        description="no new frame for this many frame periods → a stale measurement (the engine holds)",
    )
    max_age_s: float = Field(
        0.25, gt=0, description="a frame exposed longer ago than this when it arrives is stale (s)"
    )
    device_clock: Literal["auto", "shared", "offset"] = Field(
        "auto",
        description="'shared': the bridge's t is on the job's clock (the in-process emulator); 'offset': map it "
        "with the smallest observed arrival−t; 'auto': shared with the in-process emulator, else offset",
    )
    latency_s: float = Field(
        0.0,
        ge=0,
        description="latency the stream cannot see (offset clock): subtracted from mapped exposure times (s)",
    )
    models: list[str] | None = Field(
        None, description="model names to accept (after rename); others are ignored with a warning"
    )
    rename: dict[str, str] = Field(
        default_factory=dict, description="model names of the bridge → names the recipe uses"
    )
    reference: str | None = Field(
        None,
        description="dynamic reference (thesis §3.3): express every pose relative to this model (model2ref); "
        "a frame without the reference has no visible model",
    )
    limits: LimitsConfig = Field(
        default_factory=LimitsConfig, description="plausibility checks per model"
    )
    record: str | None = Field(
        None, description="also record every frame received to this JSONL file"
    )
    replay: ReplayConfig | None = Field(None, description="the recording to play (source: replay)")
    emulator: EmulatorConfig | None = Field(
        None, description="start an in-process C-Track emulator serving the job's simulated cell"
    )

    @model_validator(mode="after")
    def _check(self) -> CTrackConfig:
        if self.source == "replay" and self.replay is None:
            raise ValueError("source 'replay' needs 'replay: {path: FILE}'")
        if self.emulator is not None:
            if self.source != "tcp":
                raise ValueError("'emulator' works with source 'tcp' only")
            if not is_loopback(self.host):
                raise ValueError(
                    f"the in-process emulator binds a loopback address only, got host {self.host!r}"
                )
        elif self.source == "tcp" and self.port == 0:
            raise ValueError(
                "port 0 (any free port) only makes sense with an in-process 'emulator'"
            )
        return self
