"""A loopback emulator of a KUKA KR C4 with RobotSensorInterface (RSI) and the dpc KRL
program (``controller/``), around the simulated arm of :mod:`dpc_sim.robot`.

What runs, in real time:

- the **IPO clock** (RSI's signal flow): while ``RSI_MOVECORR`` runs, every cycle (4 ms)
  one ``<Rob>`` datagram with the actual and set-point poses (BASE), the axes, the
  late-packet count (``Delay``) and the ``IPOC`` goes to the sensor; its ``<Sen>``
  reply must be back before the next cycle, with the ``Type`` of the config's SENTYPE
  and the same IPOC — else the cycle counts as late (the ETHERNET object's ``Delay``).
  More than ``timeout_packets`` late cycles in a row stop the signal flow with the
  pendant's *"Signal flow (running): Object ETHERNET1 returns error RSITimeout"*
  (the robot stops, RSI ends). A valid ``RKorr`` is a relative correction (``RSI_ON
  (#RELATIVE)``) in BASE or TOOL (POSCORR ``RefCorrSys``), limited by POSCORR
  (``LowerLim``/``UpperLim`` X, Y, Z of the total correction, ``MaxRotAngle``); a
  correction faster than the arm may follow (``max_mm_per_cycle``) stops the robot.
  ``<Stop>1</Stop>`` ends ``RSI_MOVECORR`` (dpc's STOP object in the RSI context);
- the **KRL program** (:class:`dpc_robotlink.server.ProgramServer`): moves, the tool,
  jogs, ``RSI_ON``/``RSI_MOVECORR`` on TRACK_START and their end on TRACK_STOP, and a
  path's ``LIN``/``CIRC`` with RSI on (:mod:`dpc_kuka_rsi.emulator_path`).

The arm is the simulated M-20iA with the cell's kinematic errors and dynamics (its
ITP is the RSI cycle); the emulator adds the network, RSI's rules and faults.
Sources: KUKA.RobotSensorInterface 3.x/4.x manuals as summarised in the plugin's
README (the ETHERNET object's Timeout, POSCORR limits, the KRL calls); the pendant
text as operators report it — check it on your software version.
"""

from __future__ import annotations

import logging
import math
import time
from collections import deque
from collections.abc import Iterable
from typing import Any

import numpy as np
from dpc_robotlink.emulation import StreamEmulator, cell_arm, standalone_arm
from dpc_robotlink.protocol import pose_args
from dpc_robotlink.realtime import recv_stamped

from dpc.errors import DeviceError
from dpc.records import Correction
from dpc.spatial import matrix_to_wpr, wpr_to_matrix
from dpc_kuka_rsi import protocol as R
from dpc_kuka_rsi.config import RsiEmulatorConfig, RsiFaultSpec
from dpc_kuka_rsi.emulator_path import RsiPathMode

log = logging.getLogger("dpc.kuka.emulator")

RSI_TIMEOUT_TEXT = "Signal flow (running): Object ETHERNET1 returns error RSITimeout"
"""What the pendant shows when the late-packet limit is exceeded (as operators report it)."""


class KukaRsiEmulator(RsiPathMode, StreamEmulator):
    """The emulated controller (see the module docstring); ``start()`` / ``stop()``."""

    NAME = "kuka-rsi"
    FAULT_TYPE = RsiFaultSpec

    def __init__(
        self,
        robot: Any,
        *,
        host: str = "127.0.0.1",
        command_port: int = 0,
        sensor: tuple[str, int] = ("127.0.0.1", 49152),
        sen_type: str = "ImFree",
        correction_frame: str = "BASE",
        timeout_packets: int = 100,
        lim_mm: float = 10.0,
        max_rot_deg: float = 2.5,
        max_mm_per_cycle: float = 0.5,
        faults: Iterable[RsiFaultSpec] = (),
        controller_id: str = "KRC4-EMULATED",
        max_runtime_s: float | None = None,
        idle_timeout_s: float | None = None,
        realtime: bool = False,
    ) -> None:
        super().__init__(
            robot,
            host=host,
            command_port=command_port,
            sensor=sensor,
            controller_id=controller_id,
            faults=faults,
            max_runtime_s=max_runtime_s,
            idle_timeout_s=idle_timeout_s,
            realtime=realtime,
            log=log,
        )
        self.sen_type = sen_type
        self.correction_frame = correction_frame
        self.timeout_packets = int(timeout_packets)
        self.lim_mm = float(lim_mm)
        self.max_rot_deg = float(max_rot_deg)
        self.max_mm_per_cycle = float(max_mm_per_cycle)
        self._ipoc = int(time.monotonic() * 1000) // 4 * 4
        self._late_run = 0
        self._total = np.zeros(3)
        self._total_rot = np.eye(3)
        self._late_until = 0.0
        self.late_total = 0
        self.late_at: deque[float] = deque(maxlen=10_000)
        """Monotonic send times of the cycles counted late (to set beside other records)."""
        self.replies = 0
        self.limit_hits = 0
        self.corrections: deque[tuple[float, tuple[float, ...]]] = deque(maxlen=200_000)

    @property
    def rsi_address(self) -> tuple[str, int]:
        """Where the robot's datagrams come from."""
        return self.stream_address

    def cycle_stats(self) -> dict[str, float]:
        return super().cycle_stats() | {
            "late": float(self.late_total),
            "replies": float(self.replies),
        }

    # -- the KRL program's RSI calls ---------------------------------------------------

    def _mode_on(self) -> None:
        """RSI_ON(#RELATIVE) / RSI_MOVECORR(): datagrams start flowing."""
        with self.lock:
            self._begin_mode("RSI_ON #RELATIVE, RSI_MOVECORR")
            self._late_run = 0
            self._total = np.zeros(3)
            self._total_rot = np.eye(3)

    def _mode_off(self) -> None:
        """TRACK_STOP: RSI_MOVECORR returns when the sensor sends <Stop>1</Stop>."""
        deadline = time.monotonic() + 1.0
        while time.monotonic() < deadline and not self._stop.is_set():
            with self.lock:
                if self.stopped:
                    raise DeviceError(self.stopped)
                done = not self.active
            if done:
                self._finish_arm()
                self._event("RSI_OFF")
                return
            time.sleep(self.cycle_s)
        raise DeviceError("RSI_MOVECORR did not end: the sensor never sent <Stop>1</Stop>")

    # -- the IPO clock -----------------------------------------------------------------

    def _one_cycle(self, deadline: float) -> None:
        self._ipoc += round(self.cycle_s * 1000)
        with self.lock:
            if not self.active:
                return
            self._cycle += 1
            self.cycles += 1
            self.cycle_times.append(time.monotonic())
            fault = self._take_fault()
            tool = self.robot.pose()
            joints = self.robot.joints()
        ipoc = self._ipoc
        now = time.monotonic()
        kind = self._fault_effects(fault, now)
        if kind == "stop":
            with self.lock:
                self._robot_stop(fault.spec.message)
            return
        if kind == "late":
            self._late_until = now + fault.spec.duration_s
        rist = pose_args(tool)
        frame = R.RobFrame(ipoc, rist, rist, tuple(float(q) for q in joints), self.late_total)
        data = R.encode_rob(frame)
        if kind == "garbage":
            data = self._rng.bytes(200)
        elif kind == "ipoc_backwards":
            data = R.encode_rob(R.RobFrame(ipoc - 40, rist, rist, frame.aipos, self.late_total))
        elif kind == "foreign":
            self._send_foreign(data)
        silent = self._silent(now)
        if not silent:
            # the sensor's window: one cycle from the datagram's send, as on a controller
            # whose clock holds (this thread waking late must not shorten it); taken
            # before the send, so that a preemption in between shortens it, never lengthens
            deadline = time.monotonic() + self.cycle_s
            self._send(data)
        reply = None if silent else self._await_reply(ipoc, deadline)
        if reply is not None and time.monotonic() < self._late_until:
            reply = None  # held back by the network: it arrives after the cycle
        with self.lock:
            if not self.active:
                return
            if reply is None:
                if silent and not self._dropped:
                    return  # the controller itself paused: nothing was expected
                self.late_total += 1
                self.late_at.append(deadline - self.cycle_s)
                self._late_run += 1
                if self._late_run > self.timeout_packets:
                    self._robot_stop(RSI_TIMEOUT_TEXT)
                return
            self._late_run = 0
            self.replies += 1
            self._correct(reply, tool)
            if reply.stop:
                self._end_mode("RSI_MOVECORR ended by <Stop>1</Stop>", finish=True)

    def _await_reply(self, ipoc: int, deadline: float) -> R.SenReply | None:
        """The sensor's reply to ``ipoc`` if it *arrived* before ``deadline`` (monotonic;
        the kernel's receive stamp, so a reply that came in time while this thread was
        kept from running still counts, and one read in time that came late does not)."""
        while True:
            left = deadline - time.monotonic()
            try:
                self._udp.settimeout(max(left, 0.0))  # 0: what has arrived already, no wait
                data, addr, arrived = recv_stamped(self._udp, R.MAX_DATAGRAM + 1)
            except OSError:  # a timeout, nothing more waiting, or the socket closed
                return None
            if addr[0] != self.sensor[0]:
                self._reject("foreign sender")
                continue
            try:
                reply = R.decode_sen(data)
            except R.RsiProtocolError as exc:
                self._reject(exc.reason)
                continue
            if reply.sen_type != self.sen_type:
                self._reject("wrong Sen Type")
                continue
            if reply.ipoc != ipoc:
                self._reject("wrong IPOC echo")
                continue
            if arrived > deadline:
                self._reject("reply after the cycle")
                return None
            return reply

    def _correct(self, reply: R.SenReply, tool: np.ndarray) -> None:
        """Apply one relative RKorr (under the lock): POSCORR limits, the arm's speed."""
        x, y, z, a, b, c = reply.rkorr
        dp = np.array([x, y, z])
        dR = wpr_to_matrix(c, b, a)
        if self.correction_frame == "TOOL":
            Rt = tool[:3, :3]
            dp, dR = Rt @ dp, Rt @ dR @ Rt.T
        step = float(np.linalg.norm(dp))
        if step > self.max_mm_per_cycle:
            self._robot_stop(
                f"correction of {step:.3f} mm in one cycle exceeds what the arm follows "
                f"({self.max_mm_per_cycle:g} mm per {self.cycle_s * 1e3:g} ms)"
            )
            return
        total = self._total + dp
        clipped = np.clip(total, -self.lim_mm, self.lim_mm)
        if not np.allclose(clipped, total):
            self.limit_hits += 1
            dp = clipped - self._total
            total = clipped
        total_rot = dR @ self._total_rot
        angle = math.degrees(math.acos(max(-1.0, min(1.0, (np.trace(total_rot) - 1) / 2))))
        if angle > self.max_rot_deg:
            self.limit_hits += 1
            dR, total_rot = np.eye(3), self._total_rot
        self._total, self._total_rot = total, total_rot
        w, p, r = matrix_to_wpr(dR)
        corr = Correction(float(dp[0]), float(dp[1]), float(dp[2]), w, p, r)
        if any(abs(v) > 0 for v in corr):
            self.robot.apply(corr)
            self.corrections.append((time.monotonic(), tuple(corr)))


# --- construction -------------------------------------------------------------------------


def _emulator_kwargs(config: RsiEmulatorConfig) -> dict[str, Any]:
    return {
        "timeout_packets": config.timeout_packets,
        "lim_mm": config.lim_mm,
        "max_rot_deg": config.max_rot_deg,
        "max_mm_per_cycle": config.max_mm_per_cycle,
        "faults": config.faults,
    }


def make_standalone(
    config: RsiEmulatorConfig,
    *,
    seed: int | None = 1,
    host: str = "127.0.0.1",
    command_port: int = 0,
    sensor_port: int = 49152,
    **kwargs: Any,
) -> KukaRsiEmulator:
    """An emulator around a fresh simulated arm in its own simulated cell (real time); not started."""
    return KukaRsiEmulator(
        standalone_arm(config.robot_config, seed),
        host=host,
        command_port=command_port,
        sensor=(host, sensor_port),
        **_emulator_kwargs(config),
        **kwargs,
    )


def start_in_process(
    config: RsiEmulatorConfig, context: Any, sensor: tuple[str, int], **kwargs: Any
) -> KukaRsiEmulator:
    """Start an emulator on 127.0.0.1 around a simulated arm placed in the job's simulated
    cell (shared through ``context``), sending RSI datagrams to ``sensor``."""
    emulator = KukaRsiEmulator(
        cell_arm(config.robot_config, context),
        sensor=sensor,
        max_runtime_s=24 * 3600.0,
        realtime=True,
        **_emulator_kwargs(config),
        **kwargs,
    )
    return emulator.start()
