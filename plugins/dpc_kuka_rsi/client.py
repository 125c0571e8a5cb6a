"""The ``kuka_rsi`` robot: a :class:`dpc.devices.Robot` for a KUKA KR C4/C5 running the
dpc KRL program, with RobotSensorInterface (RSI) for the corrections.

Two links:

- the **command channel** (:mod:`dpc_robotlink`, TCP to the EKI server of the KRL
  program): poses, gross moves, the tool, jogs, TRACK_START (``RSI_ON(#RELATIVE)``,
  ``RSI_MOVECORR()``) and TRACK_STOP;
- **RSI** (UDP, this PC is the server the config XML names): a dedicated thread
  answers every ``<Rob>`` datagram at once, inside the IPO cycle, with a ``<Sen>``
  carrying the next piece of the queued correction as ``RKorr`` (relative, at most
  ``max_mm_per_cycle`` / ``max_deg_per_cycle`` per cycle, in BASE or TOOL) and the
  echoed ``IPOC``. With ``realtime`` it runs under SCHED_FIFO when permitted.

Policy:

- datagrams from another address than ``robot_address`` are **dropped and counted**
  (:attr:`KukaRsiRobot.dropped`, by reason); so are oversized, malformed or foreign
  ones and an IPOC that does not increase — and one of these from the robot's own
  address during tracking **fails the link** (the controller's stream cannot be trusted);
- **late-packet accounting**: the robot's ``Delay`` (late cycles so far) growing by n
  means it used none of our last n replies (RKorr has HOLDON 0): their pieces go back
  to the queue, so a late cycle delays the correction but loses none of it;
- once the link failed — such a datagram, no datagram for ``max_silence_s``
  (a dropped link, a stalled or stopped robot, the late-packet limit), a failed
  command — **no correction is sent** any more: every reply carries a zero RKorr and
  ``apply``/``pending``/``stop_tracking`` raise :class:`dpc.errors.DeviceError` with
  the reason (and the controller's message when the command channel can tell);
- a correction is refused when not finite, outside tracking, or when the tracker
  frame it was computed from is older than ``max_tracker_age_s`` (``measured_at_s``);
  it is clamped to ``max_offset_mm`` / ``max_offset_deg`` before it is queued;
- replies later than the cycle are counted (:attr:`KukaRsiRobot.late_replies`), and so
  are the robot's own late-packet count (``Delay``) and the reply times.
"""

from __future__ import annotations

from collections import deque
from typing import Any

import numpy as np
from dpc_robotlink.streaming import StreamingArm

from dpc.devices import HandOver
from dpc.errors import DeviceError
from dpc.records import Correction
from dpc.spatial import angle_axis, matrix_from_angle_axis, matrix_to_wpr, wpr_to_matrix
from dpc_kuka_rsi import protocol as R
from dpc_kuka_rsi.config import KukaRsiConfig


class KukaRsiRobot(StreamingArm):
    """See the module docstring. ``emulator``: an in-process emulator to stop on close."""

    NAME = "kuka_rsi"
    STREAM = "RSI"
    MAX_DATAGRAM = R.MAX_DATAGRAM

    STREAM_FIELDS = ("rsi_host", "rsi_port")
    LOGGER = "dpc.kuka"

    def __init__(self, config: KukaRsiConfig, clock: Any, **links: Any) -> None:
        """``links``: see :class:`~dpc_robotlink.streaming.StreamingArm`."""
        super().__init__(config, clock, **links)
        self.config: KukaRsiConfig = config
        self._pending_lin = np.zeros(3)
        self._pending_rot = np.eye(3)
        self._stop_flag = False
        self._last_ipoc: int | None = None
        self.last_frame: R.RobFrame | None = None
        self.robot_delay = 0
        self.requeued = 0
        self._sent_pieces: deque[tuple[np.ndarray, np.ndarray]] = deque(maxlen=64)
        self._last_piece = (np.zeros(3), np.eye(3))

    @property
    def rsi_address(self) -> tuple[str, int]:
        """Where this PC receives the robot's datagrams."""
        return self.stream_address

    # -- the real-time thread --------------------------------------------------------------

    def _answer(self, data: bytes) -> bytes | None:
        """The reply to one datagram (None: dropped)."""
        try:
            frame = R.decode_rob(data)
        except R.RsiProtocolError as exc:
            self._drop(exc.reason)
            self._distrust(f"a {exc.reason} datagram from the robot ({exc})")
            return None
        if self._last_ipoc is not None and frame.ipoc <= self._last_ipoc:
            self._drop("IPOC not increasing")
            self._distrust(f"the robot's IPOC went from {self._last_ipoc} to {frame.ipoc}")
            return None
        self._last_ipoc = frame.ipoc
        with self._state:
            self._received()
            self.last_frame = frame
            self._requeue_late(frame.delay)
            rkorr, stop = self._next_piece(frame)
            self._sent_pieces.append(self._last_piece)
        try:
            return R.encode_sen(R.SenReply(frame.ipoc, rkorr, self.config.sen_type, stop=stop))
        except ValueError as exc:
            self._fail(str(exc))
            return R.encode_sen(R.SenReply(frame.ipoc, (0.0,) * 6, self.config.sen_type, stop=stop))

    def _requeue_late(self, delay: int) -> None:
        """Late-packet accounting (under the state lock): the robot's ``Delay`` grew by
        n since the last datagram, so it used none of our last n replies (a late reply
        is discarded; RKorr has HOLDON 0): their pieces go back to the queue."""
        grown = delay - self.robot_delay
        self.robot_delay = delay
        if grown <= 0 or not self._tracking or self._failure is not None:
            return
        for _ in range(min(grown, len(self._sent_pieces))):
            lin, rot = self._sent_pieces.pop()
            self._pending_lin = self._pending_lin + lin
            self._pending_rot = rot @ self._pending_rot
            if np.any(lin) or not np.allclose(rot, np.eye(3)):
                self.requeued += 1

    def _next_piece(self, frame: R.RobFrame) -> tuple[tuple[float, ...], bool]:
        """The RKorr of this cycle (under the state lock): the next piece of the queue."""
        if self._failure is not None or not self._tracking:
            self._last_piece = (np.zeros(3), np.eye(3))
            return (0.0,) * 6, self._stop_flag
        c = self.config
        lin = self._pending_lin
        dist = float(np.linalg.norm(lin))
        step = lin if dist <= c.max_mm_per_cycle else lin * (c.max_mm_per_cycle / dist)
        self._pending_lin = lin - step
        angle, axis = angle_axis(self._pending_rot)
        if angle > 0.0:
            turn = min(angle, c.max_deg_per_cycle)
            dR = matrix_from_angle_axis(turn, axis)
            self._pending_rot = np.eye(3) if turn >= angle else dR.T @ self._pending_rot
        else:
            dR = np.eye(3)
        self._last_piece = (step.copy(), dR.copy())
        if c.correction_frame == "TOOL":
            _, _, _, a, b, cc = frame.rist
            Rt = wpr_to_matrix(cc, b, a)
            step, dR = Rt.T @ step, Rt.T @ dR @ Rt
        w, p, r = matrix_to_wpr(dR)
        if dist > 0.0 or angle > 0.0:
            self.corrections_sent += 1
        return (float(step[0]), float(step[1]), float(step[2]), r, p, w), self._stop_flag

    # -- the queue ---------------------------------------------------------------------------

    def _clear_queue(self) -> None:
        self._pending_lin = np.zeros(3)
        self._pending_rot = np.eye(3)

    def _queue(self, lin: np.ndarray, wpr: np.ndarray) -> None:
        self._pending_lin = self._pending_lin + lin
        self._pending_rot = wpr_to_matrix(*wpr) @ self._pending_rot

    def _begin_tracking(self) -> None:
        self._stop_flag = False
        self._last_ipoc = None
        self._sent_pieces.clear()

    def _tracking_ready(self) -> bool:
        return self.last_frame is not None

    def hand_over(self) -> HandOver:
        """:class:`dpc.devices.ResponseHandOver`: a piece of the correction goes out in
        the answer to the next ``<Rob>`` datagram, and RSI's signal flow uses that
        ``RKorr`` in the IPO cycle after it — one ``cycle_s`` of dead time more than
        the presets' DPM (measured over the emulator: 4 ms, see the README)."""
        return HandOver(dead_time_s=float(self.config.cycle_s))

    def pending(self) -> Correction:
        """The queued correction not yet sent (mm, deg, user frame)."""
        self._raise_failure()
        with self._state:
            w, p, r = matrix_to_wpr(self._pending_rot)
            x, y, z = (float(v) for v in self._pending_lin)
        return Correction(x, y, z, w, p, r)

    def stop_tracking(self, *, force: bool = False) -> None:
        """Send <Stop>1</Stop> and TRACK_STOP; refuses while corrections are queued
        unless ``force`` discards them. A no-op when not tracking."""
        if not self._tracking:
            return
        with self._state:
            left = (
                float(np.linalg.norm(self._pending_lin)) > 1e-9
                or angle_axis(self._pending_rot)[0] > 1e-9
            )
            if left and not force and self._failure is None:
                raise DeviceError(
                    f"{self.NAME}: corrections still queued",
                    hint="wait until pending() is zero, or force",
                )
            self._pending_lin = np.zeros(3)
            self._pending_rot = np.eye(3)
            self._stop_flag = True
        try:
            if self._failure is None:
                self.link.call("TRACK_STOP", timeout_s=self.config.track_timeout_s + 0.5)
        finally:
            with self._state:
                self._tracking = False
                self._stop_flag = False
        if not force:
            self._raise_failure()
