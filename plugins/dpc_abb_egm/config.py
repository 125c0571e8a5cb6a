"""Configuration schemas of the ``abb_egm`` robot and its emulator (pydantic only:
imported when dpc lists plugins, so it stays light). mm, degrees, seconds."""

from __future__ import annotations

from typing import Annotated, Literal

from dpc_robotlink.config import (
    ArmEmulatorConfig,
    Cycle,
    Deg,
    FaultFields,
    Mm,
    Seconds,
    StreamRobotConfig,
)
from pydantic import Field, model_validator

from dpc.quantities import Count, Number, plausible
from dpc_abb_egm.path_config import EgmPathFields

DPC_EGM_LP_FILTER_HZ = 20.0
"""The \\LpFilter of EGMActPose in controller/DPC_EGM.mod (Hz)."""

MmS = Annotated[Number, plausible(0.1, 10_000.0, "mm/s")]


class EgmFaultSpec(FaultFields):
    """A fault the emulated controller injects once, at its trigger cycle of EGM."""

    kind: Literal["drop", "stall", "garbage", "seq_backwards", "stop", "foreign"] = Field(
        description="drop: the robot stops sending (the link is lost); stall: no message for "
        "duration_s, then on; garbage: one datagram of random bytes; seq_backwards: a message whose "
        "seqno goes back; stop: the robot stops (motors off, MCI error; the message on the FlexPendant); "
        "foreign: a message from another address"
    )


class EgmEmulatorConfig(ArmEmulatorConfig):
    """An in-process emulator: an IRC5/OmniCore with EGM and the dpc RAPID module on
    127.0.0.1 (ephemeral ports) around a simulated arm placed in the job's simulated cell.
    The EGM numbers are those of ``EGMActPose``/``EGMRunPose`` in ``controller/DPC_EGM.mod``."""

    lp_filter_hz: Annotated[Number, plausible(0.5, 1000.0, "")] = Field(
        DPC_EGM_LP_FILTER_HZ,
        gt=0,
        description="EGMActPose \\LpFilter: cut-off of the low-pass filter on the target (Hz)",
    )
    max_speed_deviation: MmS = Field(
        25.0,
        gt=0,
        description="EGMActPose \\MaxSpeedDeviation: the fastest the correction moves the TCP (mm/s); "
        "25 mm/s is the rate of Fanuc DPM's 0.2 mm per 8 ms",
    )
    max_speed_deviation_deg: Annotated[Number, plausible(0.1, 1000.0, "deg/s")] = Field(
        6.25, gt=0, description="… and turns it (deg/s; 6.25 °/s as DPM's 0.05° per 8 ms)"
    )
    max_pos_deviation: Mm = Field(
        20.0,
        gt=0,
        description="EGMActPose \\MaxPosDeviation: a target further than this from the start stops the robot (mm)",
    )
    ramp_in_s: Annotated[Number, plausible(0.001, 10.0, "s")] = Field(
        0.05,
        ge=0,
        description="EGMRunPose \\RampInTime: the correction's gain ramps from 0 to 1 over this (s)",
    )
    convergence_mm: Mm = Field(
        0.02, gt=0, description="EGMActPose \\x \\y \\z egm_minmax: converged within ± (mm)"
    )
    convergence_deg: Deg = Field(
        0.02, gt=0, description="EGMActPose \\rx \\ry \\rz egm_minmax: converged within ± (deg)"
    )
    comm_timeout_s: Seconds = Field(
        1.0,
        gt=0,
        description="EGMActPose \\CommTimeout: no sensor message for this long stops EGM (s)",
    )
    faults: list[EgmFaultSpec] = Field(default_factory=list, description="faults to inject (tests)")


class AbbEgmConfig(StreamRobotConfig, EgmPathFields):
    """The ``abb_egm`` robot: an ABB IRC5/OmniCore running the dpc RAPID module
    (``controller/``): gross moves and the tool over the command channel (a RAPID socket
    server, TCP), pose guidance over EGM (UDP, protobuf, the PC answers each message)."""

    command_host: str = Field(
        "192.168.125.1", description="controller address of the RAPID socket server"
    )
    command_port: Count = Field(
        1025, ge=1, le=65535, description="TCP port of the RAPID socket server"
    )
    egm_host: str = Field(
        "0.0.0.0",
        description="address of this PC the EGM messages come to (the UCdevice's RemoteAddress)",
    )
    egm_port: Count = Field(
        6510, ge=1, le=65535, description="UDP port (the UCdevice's RemotePortNumber)"
    )
    robot_address: str = Field(
        "192.168.125.1",
        description="the controller's address: EGM datagrams from any other address are dropped and counted",
    )
    cycle_s: Cycle = Field(
        0.004, description="the EGM cycle (s): EGMActPose \\SampleRate 4 ms (250 Hz)"
    )
    max_mm_per_cycle: Mm = Field(
        1.0,
        gt=0,
        description="the sent target moves toward the corrected one by at most this per cycle (mm; "
        "1 mm per 4 ms = 250 mm/s): a guard in front of EGM's own \\MaxSpeedDeviation, which sets the rate",
    )
    max_deg_per_cycle: Deg = Field(
        0.25, gt=0, description="… and turns by at most this per cycle (deg)"
    )
    settle_mm: Annotated[Number, plausible(1e-5, 1.0, "mm")] = Field(
        0.0005,
        gt=0,
        description="pending() is zero when the robot's planned pose is this close to the target (mm)",
    )
    settle_deg: Annotated[Number, plausible(1e-5, 1.0, "deg")] = Field(
        0.0005, gt=0, description="… and this close in rotation (deg)"
    )
    frame: Literal["wobj"] = Field(
        "wobj",
        description="the frame of the target: the work object (EGM_FRAME_WOBJ), dpc's user frame",
    )
    lp_filter_hz: Annotated[Number, plausible(0.5, 1000.0, "")] | None = Field(
        None,
        gt=0,
        description="the \\LpFilter of EGMActPose in the RAPID module (controller/DPC_EGM.mod: 20 Hz), "
        "whose lag 1/(2π·f) is added to a response preset (see the README); null: the emulator's "
        "when `emulator:` is given, else 20",
    )
    emulator: EgmEmulatorConfig | None = Field(
        None,
        description="start an in-process emulator (127.0.0.1, ephemeral ports) around a simulated arm in "
        "the job's simulated cell; the addresses and ports are then the emulator's",
    )

    @model_validator(mode="after")
    def _check(self) -> AbbEgmConfig:
        if self.emulator is not None and self.emulator.max_pos_deviation < self.max_offset_mm:
            raise ValueError(
                f"emulator.max_pos_deviation {self.emulator.max_pos_deviation:g} mm is below max_offset_mm "
                f"{self.max_offset_mm:g}: one full correction would stop the robot"
            )
        if (
            self.emulator is not None
            and self.lp_filter_hz is not None
            and self.lp_filter_hz != self.emulator.lp_filter_hz
        ):
            raise ValueError(
                f"lp_filter_hz {self.lp_filter_hz:g} differs from emulator.lp_filter_hz "
                f"{self.emulator.lp_filter_hz:g}: the response model would not be the robot's "
                "(give it once, in emulator:)"
            )
        return self

    @property
    def egm_lp_filter_hz(self) -> float:
        """The \\LpFilter the robot filters the corrections with (Hz)."""
        if self.lp_filter_hz is not None:
            return float(self.lp_filter_hz)
        if self.emulator is not None:
            return float(self.emulator.lp_filter_hz)
        return DPC_EGM_LP_FILTER_HZ
