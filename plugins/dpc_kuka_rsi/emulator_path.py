"""The emulated KR C4 running a path with RSI on (mixed into
:class:`dpc_kuka_rsi.emulator.KukaRsiEmulator`): what ``controller/DPC_MAIN.src`` does with
the path commands.

- ``PATH_BEGIN`` / ``PATH_LIN`` / ``PATH_CIRC`` fill the program's motion arrays
  (:class:`dpc_robotlink.path_wire.PathAssembler`); ``REACH`` is KRL's ``INVERSE`` of a
  pose (the simulated arm's inverse kinematics and joint limits);
- ``PATH_RUN``: ``RSI_ON(#RELATIVE)``, the dwell, then the motions: the simulated arm
  runs the path (:meth:`dpc_sim.robot.SimRobot.start_path`: the sim robot's own
  interpolation per 4 ms IPO cycle with the cell's kinematic errors and dynamics), and
  the IPO clock of the emulator goes on as for ``RSI_MOVECORR``: a ``<Rob>`` every cycle,
  the reply's relative ``RKorr`` within the POSCORR limits superposed on the path, the
  late-packet counter and its RSITimeout stop;
- ``PATH_END``: once the last motion ended and every correction was executed,
  ``RSI_OFF``; ``PATH_END FORCE``: ``BRAKE`` — the arm stops on the path at once, what it
  has not executed is discarded, ``RSI_OFF``. A robot stop (a fault, RSITimeout, a
  correction faster than the arm) stops the path the same way.
"""

from __future__ import annotations

import contextlib
import time
from typing import Any

import numpy as np
from dpc_robotlink.path_wire import PathAssembler, reach_command

from dpc.errors import DeviceError


class RsiPathMode:
    """The path commands of the emulated KRL program (see the module docstring)."""

    robot: Any
    program: Any
    lock: Any
    cycle_s: float
    stopped: str | None
    active: bool

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        super().__init__(*args, **kwargs)
        self._assembler = PathAssembler()
        self.program.extra.update(self._assembler.commands())
        self.program.extra.update(
            {
                "REACH": reach_command(self.robot),
                "PATH_RUN": self._path_run,
                "PATH_END": self._path_end,
            }
        )

    def _path_run(self, args: tuple[str, ...]) -> tuple[float]:
        """RSI_ON(#RELATIVE), then the path's motions; the reply: the time (s) until
        the schedule starts (its next IPO cycle)."""
        timed = self._assembler.timed(args)
        with self.lock:
            t0 = self._begin_mode(  # type: ignore[attr-defined]
                "RSI_ON #RELATIVE; the path's LIN/CIRC", lambda: self.robot.start_path(timed)
            )
            self._late_run = 0
            self._total = np.zeros(3)
            self._total_rot = np.eye(3)
            lead = max(0.0, t0 - self.robot.clock.now())
        return (round(lead, 6),)

    def _path_end(self, args: tuple[str, ...]) -> tuple[()]:
        if args[:1] == ("FORCE",):
            with self.lock:
                if self.active:
                    self._end_mode("BRAKE: the path stopped, RSI_OFF")
                else:  # the stream already ended (a robot stop): hold the arm anyway
                    with contextlib.suppress(DeviceError):
                        self.robot.end_path(force=True)
            return ()
        deadline = time.monotonic() + 2.0
        while True:
            with self.lock:
                if self.stopped:
                    raise DeviceError(self.stopped)
                if not self.robot.path_running() and not any(self.robot.pending()):
                    self.robot.end_path()
                    self._end_mode("the path's last motion ended, RSI_OFF", finish=True)
                    return ()
            if time.monotonic() > deadline:
                raise DeviceError("PATH_END: the path's motions did not end")
            time.sleep(self.cycle_s)

    def _end_mode(self, what: str, *, finish: bool = False) -> None:
        """As the base, and a stop (``finish`` false) stops a running path on the spot."""
        super()._end_mode(what, finish=finish)  # type: ignore[misc]
        if not finish:
            with contextlib.suppress(DeviceError):
                self.robot.end_path(force=True)
