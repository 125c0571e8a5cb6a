"""Configuration schemas of the ``udp_tracker`` (pydantic; a recipe's
``devices.tracker.config``). Every key is documented; unknown keys are errors, so a
misspelt key never silently falls back to a default. Units: mm, deg, s, Hz."""

from __future__ import annotations

from typing import Any

from dpc.net import is_loopback
from pydantic import BaseModel, ConfigDict, Field, field_validator, model_validator


class SenderFaults(BaseModel):
    """Faults the in-process sender injects (tests of the tracker's validation)."""

    model_config = ConfigDict(extra="forbid")

    nan_every: int = Field(
        0, ge=0, description="every N-th datagram carries NaN in the first body's position (0: off)"
    )
    garbage_every: int = Field(
        0,
        ge=0,
        description="every N-th datagram is replaced by bytes that are no DTrack output (0: off)",
    )
    stop_after_s: float | None = Field(
        None, gt=0, description="stop sending this long after the sender started (s); None: never"
    )


class SenderConfig(BaseModel):
    """The in-process sender (demo and tests): DTrack datagrams of the job's simulated
    cell, sent over loopback to the tracker. Needs the ``sim`` robot in the recipe."""

    model_config = ConfigDict(extra="forbid")

    rate_hz: float = Field(60.0, gt=0, le=1000, description="datagrams per second (Hz)")
    latency_s: float = Field(
        0.005, ge=0, le=0.5, description="delay from sampling the cell to sending the datagram (s)"
    )
    noise_mm: tuple[float, float, float] = Field(
        (0.01, 0.008, 0.02),
        description="σ of the position noise along the sensor X, Y, Z axes (mm)",
    )
    noise_deg: float = Field(
        0.003, ge=0, description="σ of the orientation noise about each axis (deg)"
    )
    dropout_prob: float = Field(
        0.0,
        ge=0,
        le=1,
        description="probability per datagram and body that the body is not tracked",
    )
    quality: float = Field(1.0, description="quality value sent for every tracked body")
    calibrated: int | None = Field(
        None, ge=0, description="value of the 6dcal line (None: the number of bodies)"
    )
    cell: dict[str, Any] = Field(
        default_factory=dict,
        description="config of the `sim` tracker that places the simulated part and sensor "
        "(part_pose, part_motion, sensor_pose, tool_model, part_model; see `dpc plugins`); its "
        "noise is not used",
    )
    faults: SenderFaults = Field(default_factory=SenderFaults, description="fault injection")


class UdpTrackerConfig(BaseModel):
    """A tracker reading ART DTrack ASCII output (``fr``, ``ts``, ``6dcal``, ``6d``
    lines) from UDP datagrams."""

    model_config = ConfigDict(extra="forbid")

    host: str = Field(
        "127.0.0.1",
        description="local address to receive on (the address DTrack sends to); 0.0.0.0: every interface",
    )
    port: int = Field(
        5000,
        ge=0,
        le=65535,
        description="UDP port DTrack sends to (its output setting); 0: any free port, only with `sender`",
    )
    bodies: dict[int, str] = Field(
        description="DTrack body id as on the wire (the manual: starting with 0) → dpc model name, "
        "e.g. {0: tool, 1: cube}; other bodies are ignored",
        min_length=1,
    )
    rate_hz: float = Field(
        60.0, gt=0, le=1000, description="nominal datagram rate (Hz): DTrack's frame rate / divisor"
    )
    min_quality: float = Field(
        0.0,
        description="a body with a lower quality value is invisible (DTrack reports −1 for "
        "an untracked target in the formats that list one)",
    )
    max_age_s: float = Field(
        0.25, gt=0, description="a datagram received longer ago than this is not used (s)"
    )
    latency_s: float = Field(
        0.0,
        ge=0,
        le=1.0,
        description="known delay from exposure to reception (s); subtracted from the receive "
        "time to give Measurement.timestamp",
    )
    max_range_mm: float = Field(
        20000.0, gt=0, description="a position farther than this on any axis is not a pose (mm)"
    )
    orthonormal_tol: float = Field(
        1e-3, gt=0, le=0.1, description="largest |RᵀR − I| element accepted for a rotation matrix"
    )
    receive_buffer_bytes: int | None = Field(
        None, ge=4096, description="SO_RCVBUF of the socket (None: the system's default)"
    )
    sender: SenderConfig | None = Field(
        None,
        description="demo/tests: an in-process sender of the job's simulated cell (needs the `sim` "
        "robot and `clock: real`)",
    )

    @field_validator("bodies")
    @classmethod
    def _check_bodies(cls, bodies: dict[int, str]) -> dict[int, str]:
        names: dict[str, int] = {}
        for body_id, name in bodies.items():
            if body_id < 0:
                raise ValueError(f"body id {body_id} is negative (DTrack ids start with 0)")
            if not name.strip():
                raise ValueError(f"body {body_id}: empty model name")
            if name in names:
                raise ValueError(f"model {name!r} is given to bodies {names[name]} and {body_id}")
            names[name] = body_id
        return bodies

    @model_validator(mode="after")
    def _check_port(self) -> UdpTrackerConfig:
        if self.port == 0 and self.sender is None:
            raise ValueError(
                "port 0 (any free port) only works with the in-process `sender`: give the port "
                "DTrack sends to"
            )
        if self.sender is not None and not is_loopback(self.host):
            raise ValueError(
                f"the in-process sender sends over loopback, but host is {self.host!r}: use 127.0.0.1"
            )
        return self
