"""``follow_path`` on the ``kuka_rsi`` robot (:class:`dpc.pathfollow.device.PathFollower`):
the controller runs the path's motions itself — ``LIN`` and ``CIRC`` in BASE at the
recipe's speed, after a dwell at the start — with RSI on (``RSI_ON(#RELATIVE)``), so
every 4 ms IPO cycle the relative ``RKorr`` this PC answers with is superposed on the
interpolated path (KUKA.RobotSensorInterface: sensor corrections during programmed
motions). The corrections are the queue of :class:`~dpc_kuka_rsi.client.KukaRsiRobot`,
sent in pieces of at most ``max_mm_per_cycle`` / ``max_deg_per_cycle`` per cycle, in
BASE or TOOL (POSCORR ``RefCorrSys``); the POSCORR limits of the total correction are
the controller's. The motions go over the command channel
(:mod:`dpc_robotlink.path_wire`); ``controller/DPC_MAIN.src`` runs them
(**untested on a controller**).

The robot's schedule: the controller interpolates the motions with its own velocity
profile (``$VEL.CP``, ``$ACC.CP``), which is not the engine's raised-cosine
:class:`~dpc.pathfollow.geometry.SpeedProfile`: on a real KR C4 the tool is where the
engine expects it only at constant speed — the ramps differ along the path (corrected
as an error along the path, within the correction's rate). The emulator runs the
engine's schedule exactly.
"""

from __future__ import annotations

import math

import numpy as np
from dpc_robotlink import protocol as P
from dpc_robotlink.path_client import LinkedPath, LinkedPathFollower
from dpc_robotlink.path_wire import path_requests

from dpc.errors import DeviceError
from dpc_kuka_rsi.client import KukaRsiRobot


class KukaRsiPathRobot(LinkedPathFollower, KukaRsiRobot):
    """The ``kuka_rsi`` robot with path correction (see the module docstring)."""

    def _path_rate(self) -> tuple[float, float]:
        return float(self.config.max_mm_per_cycle), float(self.config.max_deg_per_cycle)

    def _run_path(self, run: LinkedPath) -> float:
        """The motions over the command channel, then ``PATH_RUN`` (``RSI_ON``, the
        motions start after the dwell) and the first RSI datagram."""
        requests = path_requests(run.timed)
        for command, args in requests[:-1]:
            self.link.call(command, *args)
        command, args = requests[-1]
        fields, sent, replied = self._start_stream(command, *args)
        try:
            lead = max(0.0, P.number(fields[0])) if fields else 0.0
        except P.LinkProtocolError as exc:
            raise DeviceError(f"{self.NAME}: PATH_RUN's reply: {exc}") from None
        # the controller started the motions `lead` before its schedule, some time between
        # the request and its reply: soon after the request (it acts at once, the way
        # back to this busy process is the slow part), on the IPO grid
        itp = self.itp_s
        t0 = math.ceil((sent + lead) / itp - 1e-6) * itp
        return t0 if t0 <= replied + lead + 1e-9 else replied + lead


class EmulatedKukaRsiPathRobot(KukaRsiPathRobot):
    """The robot against its in-process emulator: it also gives the emulated arm's
    ground truth for reports (:class:`dpc.pathfollow.device.PathGroundTruth`)."""

    def uncorrected2tool(self) -> np.ndarray:
        """What the emulated arm's tool would do without the path's corrections, in the
        frame of its true tool now (the sim robot's shadow response); DeviceError once
        the arm stopped the path (a robot stop the stream has not told yet: the path
        loop then leaves that sample's uncorrected figure empty)."""
        if self.emulator is None:
            raise DeviceError(f"{self.NAME}: no emulator, no ground truth")
        return self.emulator.robot.uncorrected2tool()
