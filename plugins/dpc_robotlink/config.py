"""Config pieces the ``abb_egm`` and ``kuka_rsi`` schemas share (pydantic only: imported
when dpc lists plugins). mm, degrees, seconds; :func:`dpc.quantities.plausible` catches
metres, radians and milliseconds with a hint."""

from __future__ import annotations

from typing import Annotated, Any

from pydantic import Field, model_validator

from dpc.quantities import Count, Number, StrictModel, plausible

Mm = Annotated[Number, plausible(0.01, 5000.0, "mm")]
Deg = Annotated[Number, plausible(0.001, 180.0, "deg")]
OffsetDeg = Annotated[Number, plausible(0.05, 45.0, "deg")]
Window = Annotated[Number, plausible(0.001, 5.0, "s")]
Seconds = Annotated[Number, plausible(0.001, 600.0, "s")]
Cycle = Annotated[Number, plausible(0.001, 0.1, "s")]


class FaultFields(StrictModel):
    """What every emulator fault has besides its ``kind``."""

    after: Count = Field(
        1, ge=1, description="fire at this cycle of the correction mode (1: the first)"
    )
    duration_s: Number = Field(0.2, ge=0.0, le=10.0, description="stall / late: how long (s)")
    message: str = Field("Emergency stop", max_length=80, description="stop: the pendant's message")


class ArmEmulatorConfig(StrictModel):
    """The simulated arm of an in-process emulator (the ``sim`` robot's config; its
    ``itp_s`` is the controller's cycle, 4 ms)."""

    robot: dict[str, Any] = Field(
        default_factory=dict,
        description="options of the simulated arm (the `sim` robot's config: kinematic_error_mm, "
        "jog_s, settle_s, dynamics …); its itp_s is the controller's cycle",
    )
    dynamics: str | dict[str, Any] | None = Field(
        None,
        description="the arm's response (the `sim` robot's `dynamics`); overrides robot.dynamics",
    )

    @property
    def robot_config(self) -> dict[str, Any]:
        """The simulated arm's config: a 4 ms ITP, per-ITP limits above the controller's own."""
        extra = {} if self.dynamics is None else {"dynamics": self.dynamics}
        # the controller's own limits (POSCORR, \MaxPosDeviation) bound a path's corrections,
        # not the sim robot's DPM schedule
        base = {
            "itp_s": 0.004,
            "max_mm_per_itp": 1.0,
            "max_deg_per_itp": 0.25,
            "dpm_max_total_mm": 1000.0,
            "dpm_max_total_deg": 90.0,
        }
        return {**base, **self.robot, **extra}

    @model_validator(mode="after")
    def _check_robot(self) -> ArmEmulatorConfig:
        from dpc_sim.robot import SimRobotConfig  # lazy: only when a recipe asks for an emulator

        SimRobotConfig(**self.robot_config)
        return self


class StreamRobotConfig(StrictModel):
    """The options every robot of :class:`dpc_robotlink.streaming.StreamingArm` has."""

    cycle_s: Cycle = Field(0.004, description="the controller's cycle (s)")
    max_offset_mm: Mm = Field(
        8.6, gt=0, description="every correction's position part is clamped to this length (mm)"
    )
    max_offset_deg: OffsetDeg = Field(
        2.0, gt=0, description="every correction's W, P, R are clamped to ± this (deg)"
    )
    max_silence_s: Window = Field(
        0.1,
        gt=0,
        description="during tracking, no datagram from the robot for this long (25 cycles) fails "
        "the link (s); the controller itself stops sooner or later (RSI Timeout, EGM \\CommTimeout)",
    )
    max_tracker_age_s: Window = Field(
        0.2,
        gt=0,
        description="no correction is taken when its tracker frame is older than this (s)",
    )
    realtime: bool = Field(
        True,
        description="real-time scheduling (SCHED_FIFO) when permitted for the stream's thread (30) "
        "and, as both share the interpreter lock, for the thread that connects and applies the "
        "corrections (1, the lowest; given back on close); else as they are (``scheduling``, "
        "``caller_scheduling`` say which)",
    )
    connect_timeout_s: Seconds = Field(2.0, gt=0, description="command channel connect timeout (s)")
    connect_attempts: Count = Field(
        3, ge=1, le=20, description="command channel connection attempts"
    )
    reply_timeout_s: Seconds = Field(
        1.0, gt=0, description="a command not answered in this time fails the link (s)"
    )
    track_timeout_s: Seconds = Field(
        1.0, gt=0, description="the stream must start within this time of TRACK_START (s)"
    )
    move_timeout_s: Seconds = Field(120.0, gt=0, description="longest motion (s)")
    jog_timeout_s: Seconds = Field(
        600.0, gt=0, description="longest an operator may take to jog (s)"
    )
