"""A loopback emulator of an ABB IRC5/OmniCore with Externally Guided Motion (EGM) and
the dpc RAPID module (``controller/``), around the simulated arm of :mod:`dpc_sim.robot`.

What runs, in real time:

- the **EGM cycle** (``EGMActPose \\SampleRate:=4``): while ``EGMRunPose`` runs, every
  4 ms one ``EgmRobot`` (header seqno/tm, ``feedBack`` and ``planned`` pose of the TCP
  in the work object, ``motorState``, ``mciState``, ``rapidExecState``,
  ``mciConvergenceMet``) goes to the sensor (the UCdevice's remote address). The newest
  ``EgmSensor`` that arrived is the target: EGM's position controller moves the
  reference toward it through a first-order low-pass filter (``\\LpFilter`` Hz), the
  correction's gain ramping from 0 to 1 over ``\\RampInTime``, its speed limited by
  ``\\MaxSpeedDeviation`` (mm/s, and deg/s for the orientation); the increments go to
  the simulated arm (its ITP is the EGM cycle; its dynamics, kinematic errors are the
  cell's). Converged when the reference is within the ``egm_minmax`` band
  (``\\x \\y \\z \\rx \\ry \\rz``) of the target. A target further than
  ``\\MaxPosDeviation`` from where EGM started stops the robot; no sensor message for
  ``\\CommTimeout`` ends EGM;
- the **RAPID module** (:class:`dpc_robotlink.server.ProgramServer`): moves, the tool,
  jogs, EGM on TRACK_START (``EGMActPose``, ``EGMRunPose … \\NoWaitCond``) and
  ``EGMStop`` on TRACK_STOP, and EGM following a path the sensor streams
  (:mod:`dpc_abb_egm.emulator_path`).

Faults: drop, stall, garbage, a seqno going back, a robot stop (motors off, MCI error),
a message from another address. Sources: ABB's *Externally Guided Motion* application
manual (3HAC073318) for the instructions and their arguments as summarised in the
plugin's README — the filter and the ramp are modelled, not ABB's code.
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

from dpc.errors import DeviceError
from dpc.records import Correction
from dpc.spatial import angle_axis, correction_between, matrix_from_angle_axis
from dpc_abb_egm import messages as M
from dpc_abb_egm.config import EgmEmulatorConfig, EgmFaultSpec
from dpc_abb_egm.emulator_path import EgmPathMode

log = logging.getLogger("dpc.abb.emulator")


class AbbEgmEmulator(EgmPathMode, StreamEmulator):
    """The emulated controller (see the module docstring); ``start()`` / ``stop()``."""

    NAME = "abb-egm"
    FAULT_TYPE = EgmFaultSpec

    def __init__(
        self,
        robot: Any,
        config: EgmEmulatorConfig,
        *,
        host: str = "127.0.0.1",
        command_port: int = 0,
        sensor: tuple[str, int] = ("127.0.0.1", 6510),
        controller_id: str = "IRC5-EMULATED",
        max_runtime_s: float | None = None,
        idle_timeout_s: float | None = None,
        faults: Iterable[EgmFaultSpec] = (),
        realtime: bool = False,
    ) -> None:
        super().__init__(
            robot,
            host=host,
            command_port=command_port,
            sensor=sensor,
            controller_id=controller_id,
            faults=(*config.faults, *faults),
            max_runtime_s=max_runtime_s,
            idle_timeout_s=idle_timeout_s,
            realtime=realtime,
            log=log,
        )
        self.config = config
        self._udp.setblocking(False)
        self._seqno = 0
        self._t_on = 0.0
        self._start: np.ndarray | None = None
        self._target: np.ndarray | None = None
        self._filtered: np.ndarray | None = None
        self._reference: np.ndarray | None = None
        self._last_sensor = 0.0
        self.converged = False
        self.messages_in = 0
        self.sensor_times: deque[float] = deque(maxlen=200_000)

    @property
    def egm_address(self) -> tuple[str, int]:
        """Where the robot's EGM messages come from."""
        return self.stream_address

    def messages_in_after(self, t: float) -> int:
        """Sensor messages taken (while EGM ran) after monotonic time ``t``."""
        return sum(1 for s in self.sensor_times if s > t)

    def cycle_stats(self) -> dict[str, float]:
        return super().cycle_stats() | {"sensor_messages": float(self.messages_in)}

    # -- the RAPID module's EGM calls --------------------------------------------------

    def _mode_on(self) -> None:
        """EGMActPose …; EGMRunPose … \\NoWaitCond: the stream starts at the current pose."""
        with self.lock:
            self._begin_mode("EGMActPose, EGMRunPose \\NoWaitCond")
            here = self.robot.pose()
            self._t_on = self._last_sensor = time.monotonic()
            self._start, self._target = here.copy(), here.copy()
            self._filtered, self._reference = here.copy(), here.copy()
            self.converged = True

    def _mode_off(self) -> None:
        """EGMStop egmID1, EGM_STOP_HOLD."""
        with self.lock:
            if self.stopped:
                raise DeviceError(self.stopped)
            if self.active:
                self._end_mode("EGMStop EGM_STOP_HOLD", finish=True)
        self._finish_arm()

    # -- the EGM cycle -----------------------------------------------------------------

    def _one_cycle(self, deadline: float) -> None:
        self._read_sensor()
        with self.lock:
            if not self.active:
                return
            self._cycle += 1
            self.cycles += 1
            now = time.monotonic()
            self.cycle_times.append(now)
            fault = self._take_fault()
            if fault is not None and fault.spec.kind == "stop":
                self._robot_stop(fault.spec.message)
                self._send(self._robot_message(motors=False, mci="error"))
                return
            if now - self._last_sensor > self.config.comm_timeout_s:
                self._robot_stop(
                    "EGM: communication timeout (no sensor message within \\CommTimeout)"
                )
                return
            self._control(now)
            if fault is not None and fault.spec.kind == "seq_backwards":
                self._seqno -= 5
            data = self._robot_message()
        kind = self._fault_effects(fault, now)
        if kind == "garbage":
            data = self._rng.bytes(120)
        elif kind == "foreign":
            self._send_foreign(data)
        if not self._silent(now):
            self._send(data)

    def _robot_message(self, *, motors: bool = True, mci: str = "running") -> bytes:
        """The EgmRobot of this cycle (under the lock)."""
        self._seqno += 1
        tool = self.robot.pose()
        planned = self._reference if self._reference is not None else tool
        return M.encode_robot(
            self._seqno,
            int((time.monotonic() - self._started) * 1000) & 0xFFFFFFFF,
            tool,
            planned,
            motors=motors,
            mci=mci,
            rapid=self.stopped is None,
            converged=self.converged,
        )

    def _read_sensor(self) -> None:
        """Take every EgmSensor that arrived; the newest valid one is the target."""
        while True:
            try:
                data, addr = self._udp.recvfrom(M.MAX_DATAGRAM + 1)
            except (BlockingIOError, InterruptedError):
                return
            except OSError:
                return
            if addr[0] != self.sensor[0]:
                self._reject("foreign sender")
                continue
            try:
                seq, target = M.decode_sensor(data)
            except M.EgmMessageError as exc:
                self._reject(exc.reason)
                continue
            with self.lock:
                if not self.active:
                    continue
                self.messages_in += 1
                self._last_sensor = time.monotonic()
                self.sensor_times.append(self._last_sensor)
                self._sensor_seq = seq
                assert self._start is not None
                dev = float(np.linalg.norm(target[:3, 3] - self._start[:3, 3]))
                if dev > self.config.max_pos_deviation:
                    self._robot_stop(
                        f"EGM: the target is {dev:.1f} mm from the start, beyond \\MaxPosDeviation "
                        f"{self.config.max_pos_deviation:g} mm"
                    )
                    continue
                self._target = target

    def _control(self, now: float) -> None:
        """One EGM cycle of the position controller (under the lock)."""
        c, dt = self.config, self.cycle_s
        assert (
            self._target is not None and self._filtered is not None and self._reference is not None
        )
        alpha = 1.0 - math.exp(-2.0 * math.pi * c.lp_filter_hz * dt)
        toward = correction_between(self._filtered, self._target)
        f = self._filtered.copy()
        f[:3, 3] += alpha * np.array(toward[:3])
        angle, axis = angle_axis(self._target[:3, :3] @ self._filtered[:3, :3].T)
        if angle > 0:
            f[:3, :3] = matrix_from_angle_axis(alpha * angle, axis) @ self._filtered[:3, :3]
        self._filtered = f
        gain = 1.0 if c.ramp_in_s <= 0 else min(1.0, (now - self._t_on) / c.ramp_in_s)
        step = correction_between(self._reference, self._filtered)
        lin = np.array(step[:3]) * gain
        n = float(np.linalg.norm(lin))
        if n > c.max_speed_deviation * dt:
            lin *= c.max_speed_deviation * dt / n
        r_angle, r_axis = angle_axis(self._filtered[:3, :3] @ self._reference[:3, :3].T)
        turn = min(r_angle * gain, c.max_speed_deviation_deg * dt)
        new = self._reference.copy()
        new[:3, 3] += lin
        if turn > 0:
            new[:3, :3] = matrix_from_angle_axis(turn, r_axis) @ self._reference[:3, :3]
        inc = correction_between(self._reference, new)
        self._reference = new
        if inc.position_mm > 0 or inc.orientation_deg > 0:
            self.robot.apply(Correction(*inc))
        rest = correction_between(self._reference, self._target)
        self.converged = (
            max(abs(rest.x), abs(rest.y), abs(rest.z)) <= c.convergence_mm
            and rest.orientation_deg <= c.convergence_deg
        )


# --- construction -------------------------------------------------------------------------


def make_standalone(
    config: EgmEmulatorConfig,
    *,
    seed: int | None = 1,
    host: str = "127.0.0.1",
    command_port: int = 0,
    sensor_port: int = 6510,
    **kwargs: Any,
) -> AbbEgmEmulator:
    """An emulator around a fresh simulated arm in its own simulated cell (real time); not started."""
    arm = standalone_arm(config.robot_config, seed)
    return AbbEgmEmulator(
        arm, config, host=host, command_port=command_port, sensor=(host, sensor_port), **kwargs
    )


def start_in_process(
    config: EgmEmulatorConfig, context: Any, sensor: tuple[str, int]
) -> AbbEgmEmulator:
    """Start an emulator on 127.0.0.1 around a simulated arm placed in the job's simulated
    cell (shared through ``context``), sending EGM messages to ``sensor``."""
    arm = cell_arm(config.robot_config, context)
    emulator = AbbEgmEmulator(arm, config, sensor=sensor, max_runtime_s=24 * 3600.0, realtime=True)
    return emulator.start()
