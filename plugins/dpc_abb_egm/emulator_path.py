"""The emulated IRC5 following a path the sensor streams (mixed into
:class:`dpc_abb_egm.emulator.AbbEgmEmulator`): what ``controller/DPC_EGM.mod`` does with
the path commands.

- ``REACH pose``: RAPID's ``CalcJointT`` of the pose (the simulated arm's inverse
  kinematics and joint limits; an error is "out of reach");
- ``PATH_STREAM mm/s deg/s mm``: ``EGMActPose`` with ``\\MaxSpeedDeviation`` the given
  speeds and ``\\MaxPosDeviation`` the given distance (the path's extent), then
  ``EGMRunPose \\NoWaitCond``: the EGM cycle of the emulator as for TRACK_START — the
  newest target through the low-pass filter, the ramp-in and the speed limit, each
  cycle's increment executed by the simulated arm (its 4 ms ITP, the cell's kinematic
  errors and dynamics), so the arm follows the streamed path as EGM's position
  controller would;
- ``PATH_END``: ``EGMStop … EGM_STOP_HOLD`` once the arm executed what it was given;
  ``PATH_END FORCE``: EGMStop at once, what the arm has not executed is discarded (it
  stops where it is). The path's limits hold until the next TRACK_START or path.
"""

from __future__ import annotations

import contextlib
from typing import Any

from dpc_robotlink import protocol as P
from dpc_robotlink.path_wire import reach_command

from dpc.errors import DeviceError


class EgmPathMode:
    """The path commands of the emulated RAPID module (see the module docstring)."""

    robot: Any
    program: Any
    lock: Any
    config: Any
    active: bool

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        super().__init__(*args, **kwargs)
        self._plain_config: Any = None
        self.program.extra.update(
            {
                "REACH": reach_command(self.robot),
                "PATH_STREAM": self._path_stream,
                "PATH_END": self._path_end,
            }
        )
        self.program.hooks.start = self._track_start

    def _restore(self) -> None:
        """The EGMActPose arguments of plain tracking again."""
        if self._plain_config is not None:
            self.config, self._plain_config = self._plain_config, None

    def _track_start(self) -> None:
        self._restore()
        self._mode_on()  # type: ignore[attr-defined]

    def _path_stream(self, args: tuple[str, ...]) -> tuple[()]:
        if len(args) != 3:
            raise P.LinkProtocolError("PATH_STREAM mm/s deg/s mm")
        speed, turn, extent = (P.number(a) for a in args)
        if min(speed, turn, extent) <= 0:
            raise DeviceError("PATH_STREAM: the limits must be positive")
        self._restore()
        self._plain_config = self.config
        self.config = self.config.model_copy(
            update={
                "max_speed_deviation": speed,
                "max_speed_deviation_deg": turn,
                "max_pos_deviation": extent,
            }
        )
        try:
            self._mode_on()  # type: ignore[attr-defined]
        except BaseException:
            self._restore()
            raise
        return ()

    def _path_end(self, args: tuple[str, ...]) -> tuple[()]:
        if args[:1] == ("FORCE",):
            with self.lock:
                if self.active:
                    self._end_mode("EGMStop: the path stopped")  # type: ignore[attr-defined]
                with contextlib.suppress(DeviceError):
                    self.robot.stop_tracking(force=True)
            return ()
        self._mode_off()  # type: ignore[attr-defined]
        return ()
