"""Registers dpc's built-in controllers: ``pid``, ``direct`` and ``deadbeat``.

Declared in dpc's ``pyproject.toml`` under ``[project.entry-points.dpc]`` as
``controllers = "dpc_controllers.plugin"``, exactly as a third-party plugin would be.
"""

from __future__ import annotations

from dpc.plugin import ControllerType, hookimpl
from dpc_controllers.deadbeat import DeadbeatConfig, make_deadbeat
from dpc_controllers.direct import DirectConfig, make_direct
from dpc_controllers.pid import PidConfig, make_pid


@hookimpl
def dpc_controllers() -> list[ControllerType]:
    return [
        ControllerType(
            name="pid",
            factory=make_pid,
            config=PidConfig,
            description="per-axis PID of thesis §4.2 (Table 4.2 gains); u is an offset rate "
            "integrated over the control interval; anti-windup, saturation 8.6 mm / 2°",
        ),
        ControllerType(
            name="direct",
            factory=make_direct,
            config=DirectConfig,
            description="the thesis's 'without control algorithm': the error is the offset",
        ),
        ControllerType(
            name="deadbeat",
            factory=make_deadbeat,
            config=DeadbeatConfig,
            description="adaptive deadbeat: one-step correction by an online Kalman estimate "
            "of the robot's response gain, guarded against overshoot, noise dead zone",
        ),
    ]
