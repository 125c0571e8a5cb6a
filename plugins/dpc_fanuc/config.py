"""Configuration schemas of the ``fanuc_dpm`` robot and its emulator (pydantic only:
imported when dpc lists plugins, so it stays light)."""

from __future__ import annotations

from typing import Any, Literal

from pydantic import BaseModel, ConfigDict, Field, model_validator

from dpc.quantities import Count, Number


class FaultSpec(BaseModel):
    """A fault the emulator injects once, when its trigger packet arrives."""

    model_config = ConfigDict(extra="forbid", allow_inf_nan=False)

    kind: Literal[
        "drop", "stall", "corrupt", "garbage", "short", "oversized", "alarm", "version", "seq_gap"
    ] = Field(
        description="drop: close the connection without answering; stall: freeze the server for "
        "duration_s, then answer; corrupt: answer with one byte flipped; garbage: answer with random "
        "bytes; short: send part of the answer, then nothing for duration_s, then close; oversized: an "
        "answer declaring 200 bytes; alarm: post the controller alarm `alarm` (tracking ends); version: "
        "answer in protocol version 2; seq_gap: skip a status sequence number"
    )
    on: Literal["offset", "any"] = Field(
        "offset", description="which packets count toward `after`: OFFSET commands or any command"
    )
    after: Count = Field(
        1, ge=1, description="fire on the n-th counted packet since the fault was armed"
    )
    duration_s: Number = Field(0.2, ge=0.0, le=10.0, description="stall / short: how long (s)")
    alarm: str = Field(
        "SRVO-001", pattern=r"^[A-Z]{3,4}-\d{3}$", description="alarm code FACI-NNN for kind alarm"
    )


class EmulatorConfig(BaseModel):
    """An in-process emulator: a controller speaking the protocol on 127.0.0.1 (an
    ephemeral port) around a simulated M-20iA placed in the job's simulated cell."""

    model_config = ConfigDict(extra="forbid", allow_inf_nan=False)

    robot: dict[str, Any] = Field(
        default_factory=dict,
        description="options of the simulated robot (the `sim` robot's config: kinematic_error_mm, "
        "jog_s, settle_s, …)",
    )
    max_offset_mm: Number = Field(
        10.0, gt=0, description="controller-side limit of one offset's position part (mm)"
    )
    max_offset_deg: Number = Field(
        2.5, gt=0, description="controller-side limit of one offset's W, P, R (deg)"
    )
    faults: list[FaultSpec] = Field(default_factory=list, description="faults to inject (tests)")
    dynamics: str | dict[str, Any] | None = Field(
        None,
        description="the simulated arm's response between the interpolator and the tool (the `sim` "
        "robot's `dynamics`: ideal, nominal, pessimistic or a mapping); overrides robot.dynamics "
        "(default: the sim robot's, ideal)",
    )

    @property
    def robot_config(self) -> dict[str, Any]:
        """The simulated robot's config, with ``dynamics`` applied."""
        extra = {} if self.dynamics is None else {"dynamics": self.dynamics}
        return {**self.robot, **extra}

    @model_validator(mode="after")
    def _check_robot(self) -> EmulatorConfig:
        from dpc_sim.robot import SimRobotConfig  # lazy: only when a recipe asks for an emulator

        SimRobotConfig(**self.robot_config)
        return self


class FanucDpmConfig(BaseModel):
    """The ``fanuc_dpm`` robot: a Fanuc R-30iA/B running the dpc KAREL server
    (``controller/dpcsrv.kl``) and TP programs, over TCP (mm, deg, s)."""

    model_config = ConfigDict(extra="forbid", allow_inf_nan=False)

    host: str = Field("127.0.0.1", description="controller address (the KAREL server's host)")
    port: Count = Field(
        59002,
        ge=1,
        le=65535,
        description="TCP port of the KAREL server ($HOSTS_CFG[n].$SERVER_PORT)",
    )
    emulator: EmulatorConfig | None = Field(
        None,
        description="start an in-process emulator (127.0.0.1, ephemeral port) around a simulated robot "
        "in the job's simulated cell; host and port are then ignored",
    )
    connect_timeout_s: Number = Field(
        2.0, gt=0, le=60, description="TCP connect and handshake timeout (s)"
    )
    connect_attempts: Count = Field(3, ge=1, le=20, description="connection attempts at connect()")
    retry_backoff_s: Number = Field(
        0.2, ge=0, le=10, description="wait between connection attempts (s), doubling"
    )
    reconnect_attempts: Count = Field(
        2,
        ge=0,
        le=20,
        description="after a link failure while idle, attempts to reconnect on the next command (never during tracking)",
    )
    reply_timeout_s: Number = Field(
        0.15,
        gt=0,
        le=5,
        description="a command not answered within this time fails the link (s; time this process was "
        "descheduled does not count). The client never has more than one command outstanding, so a "
        "stalled controller stops it sending at once; this bounds how long until the failure is reported",
    )
    heartbeat_s: Number = Field(
        0.02, gt=0, le=5, description="heartbeat period when no other command is sent (s)"
    )
    stale_link_s: Number = Field(
        0.25,
        gt=0,
        le=10,
        description="no offset is sent when the last good status is older than this (s)",
    )
    watchdog_ms: Count = Field(
        500,
        ge=10,
        le=60000,
        description="asked of the controller: with no packet for this long it discards pending offsets and closes",
    )
    max_offset_mm: Number = Field(
        8.6,
        gt=0,
        le=100,
        description="every offset's position part is clamped to this length before sending (mm); 8.6 mm is "
        "what DPM executes in 10 tracker frames (thesis eq. 6.12)",
    )
    max_offset_deg: Number = Field(
        2.0, gt=0, le=45, description="every offset's W, P, R are clamped to ± this (deg)"
    )
    max_tracker_age_s: Number = Field(
        0.2,
        gt=0,
        le=10,
        description="no offset is sent when the tracker frame it was computed from is older than this (s)",
    )
    track_backoff_mm: Number = Field(
        1.0,
        ge=0,
        le=50,
        description="the tracking routine backs off this far along tool −Z and moves back to the tracking "
        "point inside Track DPM (a zero-distance tracking move raises DPMO-005)",
    )
    poll_s: Number = Field(
        0.004, gt=0, le=1, description="status polling period while a motion runs (s)"
    )
    path_max_speed_mm_s: Number = Field(
        250.0,
        gt=0,
        le=2000,
        description="path mode (follow_path): the fastest tool speed along a path with modal DPM "
        "(mm/s); faster paths are refused before anything moves. An estimate for process paths "
        "guided by a sensor: set it to what the cell's DPM schedule 2 was qualified for",
    )
    path_max_accel_mm_s2: Number = Field(
        2000.0, gt=0, le=50_000, description="path mode: the largest path acceleration (mm/s²)"
    )
    dpm_max_total_mm: Number = Field(
        10.0,
        gt=0,
        le=100,
        description="path mode: the accumulated offset the DPM schedule of the path (DPM[2]) "
        "allows along a path (mm; the controller refuses more)",
    )
    dpm_max_total_deg: Number = Field(
        2.5, gt=0, le=45, description="path mode: as dpm_max_total_mm, for the rotation (deg)"
    )
    move_timeout_s: Number = Field(120.0, gt=0, description="longest motion (s)")
    jog_timeout_s: Number = Field(
        600.0, gt=0, description="longest an operator may take to jog to a target (s)"
    )

    @model_validator(mode="after")
    def _check(self) -> FanucDpmConfig:
        if self.emulator is not None and self.emulator.max_offset_mm < self.max_offset_mm:
            raise ValueError(
                f"emulator.max_offset_mm {self.emulator.max_offset_mm:g} is below max_offset_mm "
                f"{self.max_offset_mm:g}: the controller would reject clamped offsets"
            )
        if self.emulator is not None and self.emulator.max_offset_deg < self.max_offset_deg:
            raise ValueError(
                f"emulator.max_offset_deg {self.emulator.max_offset_deg:g} is below max_offset_deg "
                f"{self.max_offset_deg:g}"
            )
        return self
