"""Configuration schemas of the ``kuka_rsi`` robot and its emulator (pydantic only:
imported when dpc lists plugins, so it stays light). mm, degrees, seconds."""

from __future__ import annotations

from typing import Literal

from dpc_robotlink.config import (
    ArmEmulatorConfig,
    Cycle,
    Deg,
    FaultFields,
    Mm,
    StreamRobotConfig,
)
from dpc_robotlink.path_config import PathRobotFields
from pydantic import Field, model_validator

from dpc.quantities import Count


class RsiFaultSpec(FaultFields):
    """A fault the emulated robot injects once, at its trigger cycle of RSI_MOVECORR."""

    kind: Literal["drop", "stall", "garbage", "ipoc_backwards", "late", "stop", "foreign"] = Field(
        description="drop: the robot stops sending (the link is lost); stall: no datagram for "
        "duration_s, then on; garbage: one datagram of random bytes; ipoc_backwards: a datagram "
        "whose IPOC goes back; late: the sensor's replies are held back by the network (duration_s), "
        "so they arrive late and the late-packet counter stops the robot; stop: the robot stops "
        "(an error on the pendant, RSI ends); foreign: a datagram from another address"
    )


class RsiEmulatorConfig(ArmEmulatorConfig):
    """An in-process emulator: a KR C4 with RSI and the dpc KRL program on 127.0.0.1
    (ephemeral ports) around a simulated arm placed in the job's simulated cell."""

    timeout_packets: Count = Field(
        100,
        ge=1,
        le=100_000,
        description="the ETHERNET object's Timeout: consecutive late or missing replies after which "
        "the signal flow stops with RSITimeout",
    )
    lim_mm: Mm = Field(
        10.0,
        gt=0,
        description="POSCORR LowerLimX..Z / UpperLimX..Z: largest total correction (± mm)",
    )
    max_rot_deg: Deg = Field(
        2.5, gt=0, description="POSCORR MaxRotAngle: largest total rotation correction (deg)"
    )
    max_mm_per_cycle: Mm = Field(
        0.5,
        gt=0,
        description="largest correction per cycle the arm follows (mm); more stops the robot "
        "(the drives' speed monitoring: 0.5 mm per 4 ms is 125 mm/s)",
    )
    faults: list[RsiFaultSpec] = Field(default_factory=list, description="faults to inject (tests)")


class KukaRsiConfig(StreamRobotConfig, PathRobotFields):
    """The ``kuka_rsi`` robot: a KR C4/C5 running the dpc KRL program (``controller/``):
    gross moves and the tool over the command channel (EKI, TCP), corrections over RSI
    (UDP, the PC answers every IPO cycle)."""

    command_host: str = Field(
        "192.168.1.20", description="controller address of the EKI command server"
    )
    command_port: Count = Field(
        54600, ge=1, le=65535, description="TCP port of the EKI command channel"
    )
    rsi_host: str = Field(
        "0.0.0.0",
        description="address of this PC the RSI datagrams come to (the config XML's IP_NUMBER); "
        "0.0.0.0: every interface",
    )
    rsi_port: Count = Field(49152, ge=1, le=65535, description="UDP port (the config XML's PORT)")
    robot_address: str = Field(
        "192.168.1.20",
        description="the controller's RSI address: datagrams from any other address are dropped and counted",
    )
    sen_type: str = Field(
        "ImFree",
        pattern=r"^[A-Za-z0-9_]{1,32}$",
        description="the config XML's SENTYPE, sent in <Sen Type=…>",
    )
    correction_frame: Literal["BASE", "TOOL"] = Field(
        "BASE",
        description="POSCORR RefCorrSys: the frame of RKorr (BASE: dpc's user frame; TOOL: the "
        "correction is turned into the tool frame of the robot's actual pose each cycle)",
    )
    cycle_s: Cycle = Field(0.004, description="the IPO cycle (s): 0.004 (RSI, KR C4) or 0.012")
    max_mm_per_cycle: Mm = Field(
        0.1,
        gt=0,
        description="the queued correction is sent in pieces of at most this per cycle (mm); "
        "0.1 mm per 4 ms = 25 mm/s, the rate of Fanuc DPM's 0.2 mm per 8 ms",
    )
    max_deg_per_cycle: Deg = Field(
        0.025, gt=0, description="… and at most this rotation per cycle (deg; 6.25 °/s)"
    )
    emulator: RsiEmulatorConfig | None = Field(
        None,
        description="start an in-process emulator (127.0.0.1, ephemeral ports) around a simulated arm "
        "in the job's simulated cell; the addresses and ports are then the emulator's",
    )

    @model_validator(mode="after")
    def _check(self) -> KukaRsiConfig:
        if self.emulator is not None and self.emulator.max_mm_per_cycle < self.max_mm_per_cycle:
            raise ValueError(
                f"emulator.max_mm_per_cycle {self.emulator.max_mm_per_cycle:g} is below "
                f"max_mm_per_cycle {self.max_mm_per_cycle:g}: the emulated robot would stop"
            )
        return self
