"""The ``abb_egm`` robot: a :class:`dpc.devices.Robot` for an ABB IRC5/OmniCore running
the dpc RAPID module, with Externally Guided Motion (EGM) in pose mode for the
corrections.

Two links:

- the **command channel** (:mod:`dpc_robotlink`, TCP to the RAPID socket server of
  ``controller/DPC_SERVER.mod``): poses, gross moves, the tool, jogs, TRACK_START
  (``EGMActPose`` … ``EGMRunPose \\NoWaitCond``) and TRACK_STOP (``EGMStop``);
- **EGM** (UDP, Google protobuf; the UCdevice sends to this PC): every 4 ms an
  ``EgmRobot`` with the measured (``feedBack``) and planned pose in the work object,
  ``motorState``, ``mciState``, ``rapidExecState`` and ``mciConvergenceMet``; a dedicated
  thread answers each at once with an ``EgmSensor`` whose ``planned`` pose is the
  target: it moves toward the corrected target by at most ``max_mm_per_cycle`` /
  ``max_deg_per_cycle`` per message, and the robot's EGM filters it (``\\LpFilter``,
  ``\\MaxSpeedDeviation``, ramp-in) — see the emulator.

Policy (as ``kuka_rsi``, :mod:`dpc_robotlink.streaming`): foreign, oversized, malformed
datagrams and a ``seqno`` that does not increase are dropped and counted by reason,
and during tracking one of them from the robot's address fails the link; so do
silence for ``max_silence_s``, motors off, an MCI error and RAPID stopping. After a
failure **nothing more is sent** (EGM holds the last target, then its
``\\CommTimeout`` ends EGM); ``apply``/``pending``/``stop_tracking`` raise
:class:`dpc.errors.DeviceError` with the reason. A correction from a tracker frame
older than ``max_tracker_age_s`` is refused. ``pending()`` is what the robot's planned
pose still lacks of the target (zero within ``settle_mm`` / ``settle_deg``).
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from dpc_robotlink.streaming import StreamingArm

from dpc.devices import HandOver
from dpc.errors import DeviceError
from dpc.records import Correction
from dpc.spatial import (
    angle_axis,
    apply_correction,
    correction_between,
    matrix_from_angle_axis,
)
from dpc_abb_egm import messages as M
from dpc_abb_egm.config import AbbEgmConfig


class AbbEgmRobot(StreamingArm):
    """See the module docstring. ``emulator``: an in-process emulator to stop on close."""

    NAME = "abb_egm"
    STREAM = "EGM"
    MAX_DATAGRAM = M.MAX_DATAGRAM

    STREAM_FIELDS = ("egm_host", "egm_port")
    LOGGER = "dpc.abb"

    def __init__(self, config: AbbEgmConfig, clock: Any, **links: Any) -> None:
        """``links``: see :class:`~dpc_robotlink.streaming.StreamingArm`."""
        super().__init__(config, clock, **links)
        self.config: AbbEgmConfig = config
        self._goal: np.ndarray | None = None
        """The corrected target (tool2wobj): where dpc wants the tool."""
        self._sent: np.ndarray | None = None
        """The target last sent (moves toward the goal at the per-cycle rate)."""
        self._seqno_in: int | None = None
        self._seqno_out = 0
        self.last_state: M.RobotState | None = None
        self.converged = False

    @property
    def egm_address(self) -> tuple[str, int]:
        """Where this PC receives the robot's EGM messages."""
        return self.stream_address

    def hand_over(self) -> HandOver:
        """:class:`dpc.devices.ResponseHandOver`: the ``EgmSensor`` answered to one
        ``EgmRobot`` is taken in the next EGM cycle (one ``cycle_s`` of dead time), and
        EGM's low-pass filter (``\\LpFilter`` f Hz, run once per cycle of T s) delays
        every correction by its mean delay (1−α)/α·T, α = 1 − e^(−2πfT): 6.2 ms at
        20 Hz and 4 ms (1/(2πf) = 8 ms for a continuous filter). Measured over the
        emulator: see the README."""
        T = float(self.config.cycle_s)
        alpha = 1.0 - math.exp(-2.0 * math.pi * self.config.egm_lp_filter_hz * T)
        return HandOver(dead_time_s=T, filter_lag_s=(1.0 - alpha) / alpha * T)

    def _warm_up(self) -> None:
        super()._warm_up()
        eye = np.eye(4)
        M.decode_sensor(M.encode_sensor(0, 0, eye))

    # -- the real-time thread --------------------------------------------------------------

    def _answer(self, data: bytes) -> bytes | None:
        try:
            state = M.decode_robot(data)
        except M.EgmMessageError as exc:
            self._drop(exc.reason)
            self._distrust(f"a {exc.reason} EGM datagram from the robot ({exc})")
            return None
        if self._seqno_in is not None and state.seqno <= self._seqno_in:
            self._drop("seqno not increasing")
            self._distrust(f"the robot's EGM seqno went from {self._seqno_in} to {state.seqno}")
            return None
        self._seqno_in = state.seqno
        problem = None
        if state.motors != "on":
            problem = f"the robot reports motors {state.motors}"
        elif state.mci == "error":
            problem = "the robot reports an EGM (MCI) error"
        elif state.rapid != "running":
            problem = f"the robot reports RAPID {state.rapid}"
        with self._state:
            self._received()
            self.last_state = state
            self.converged = state.converged
            tracking = self._tracking
            if self._goal is None:
                self._goal = state.planned.copy()
                self._sent = state.planned.copy()
        if problem is not None and tracking:
            self._fail(problem)
        with self._state:
            if self._failure is not None or self._sent is None:
                return None  # nothing more is sent after a failure
            if not self._tracking and not self._ready_to_send():
                return None
            target = self._step_target()
        self._seqno_out += 1
        return M.encode_sensor(self._seqno_out, state.tm_ms, target)

    def _ready_to_send(self) -> bool:
        """Before tracking is declared, hold the robot where it plans to be."""
        return self._goal is not None

    def _step_target(self) -> np.ndarray:
        """Move the sent target toward the goal by at most one cycle's rate (under the lock)."""
        assert self._sent is not None and self._goal is not None
        c = self.config
        step = correction_between(self._sent, self._goal)
        lin = np.array(step[:3])
        dist = float(np.linalg.norm(lin))
        out = self._sent.copy()
        if dist > 0:
            out[:3, 3] += lin * min(1.0, c.max_mm_per_cycle / dist)
        R_rel = self._goal[:3, :3] @ self._sent[:3, :3].T
        angle, axis = angle_axis(R_rel)
        if angle > 0:
            turn = min(angle, c.max_deg_per_cycle)
            out[:3, :3] = matrix_from_angle_axis(turn, axis) @ self._sent[:3, :3]
        if dist > 0 or angle > 0:
            self.corrections_sent += 1
        self._sent = out
        return out

    # -- the queue ---------------------------------------------------------------------------

    def _clear_queue(self) -> None:
        planned = self.last_state.planned if self.last_state is not None else None
        self._goal = None if planned is None else planned.copy()
        self._sent = None if planned is None else planned.copy()

    def _queue(self, lin: np.ndarray, wpr: np.ndarray) -> None:
        assert self._goal is not None
        self._goal = apply_correction(self._goal, Correction(*lin, *wpr))

    def _begin_tracking(self) -> None:
        self._seqno_in = None
        self._goal = None
        self._sent = None

    def _tracking_ready(self) -> bool:
        return self._goal is not None

    def pending(self) -> Correction:
        """What the robot's planned pose still lacks of the target (mm, deg, work object)."""
        self._raise_failure()
        with self._state:
            if self._goal is None or self.last_state is None:
                return Correction()
            rest = correction_between(self.last_state.planned, self._goal)
        c = self.config
        if rest.position_mm < c.settle_mm and rest.orientation_deg < c.settle_deg:
            return Correction()
        return rest

    def stop_tracking(self, *, force: bool = False) -> None:
        """TRACK_STOP (``EGMStop … EGM_STOP_HOLD``); refuses while the target is not
        reached unless ``force`` (the target then becomes where the robot plans to be)."""
        if not self._tracking:
            return
        if not force and self._failure is None and any(self.pending()):
            raise DeviceError(
                f"{self.NAME}: the robot has not reached the target yet",
                hint="wait until pending() is zero, or force",
            )
        with self._state:
            if force:
                self._clear_queue()
        try:
            if self._failure is None:
                self.link.call("TRACK_STOP", timeout_s=self.config.track_timeout_s)
        finally:
            with self._state:
                self._tracking = False
        if not force:
            self._raise_failure()
