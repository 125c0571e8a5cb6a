"""What the ``abb_egm`` and ``kuka_rsi`` emulators share: :class:`StreamEmulator` — a
simulated arm serialised for the threads that serve it (:mod:`dpc_sim.sharing`), the
controller's program on the command channel (:class:`~dpc_robotlink.server.ProgramServer`),
a UDP socket that streams to the sensor, a cycle clock on the real-time grid, faults
armed by cycle, a robot stop with its pendant message, and the arm's construction
(standalone, or placed in the job's simulated cell)."""

from __future__ import annotations

import contextlib
import logging
import math
import socket
import threading
import time
from abc import ABC, abstractmethod
from collections import deque
from collections.abc import Callable, Iterable
from dataclasses import dataclass
from typing import Any

import numpy as np
from dpc_sim.sharing import CellLock, serialise_robot

from dpc.errors import ConfigError, DeviceError
from dpc.net import is_loopback

from .realtime import enable_stamps, keep_gc_out_of_the_cycle, set_thread_realtime
from .server import ProgramServer, TrackHooks


@dataclass
class ArmedFault:
    """A fault spec (fields ``kind``, ``after``, ``duration_s``, ``message``) and when it fired."""

    spec: Any
    fired_at: float | None = None


class StreamEmulator(ABC):
    """Base of the emulators; a subclass gives ``NAME``, :meth:`_one_cycle` and the
    correction mode (:meth:`_mode_on`, :meth:`_mode_off`). State under :attr:`lock`."""

    NAME = "emulator"
    FAULT_TYPE: Any = None

    def __init__(
        self,
        robot: Any,
        *,
        host: str,
        command_port: int,
        sensor: tuple[str, int],
        controller_id: str,
        faults: Iterable[Any] = (),
        max_runtime_s: float | None = None,
        idle_timeout_s: float | None = None,
        realtime: bool = False,
        log: logging.Logger | None = None,
    ) -> None:
        if not is_loopback(host) or not is_loopback(sensor[0]):
            raise ConfigError(
                "the emulator binds and sends to loopback addresses only", hint="use 127.0.0.1"
            )
        self.host = host
        self.robot = robot
        self.cycle_s = float(robot.itp_s)
        self.sensor = sensor
        self.max_runtime_s = max_runtime_s
        self.idle_timeout_s = idle_timeout_s
        self.realtime = realtime
        """Run the cycle clock under SCHED_FIFO when permitted (a controller is real-time)."""
        self.scheduling = "not started"
        self.log = log or logging.getLogger(f"dpc.{self.NAME}")
        self.lock = CellLock()
        serialise_robot(robot, self.lock)
        self._stop = threading.Event()
        self._faults = [ArmedFault(f) for f in faults]
        self._rng = np.random.default_rng(0)
        self.active = False
        """The correction mode runs: datagrams flow."""
        self.stopped: str | None = None
        """The message of a robot stop (the pendant's), until the next TRACK_START."""
        self._cycle = 0
        self._silent_until = 0.0
        self._dropped = False
        self.cycles = 0
        self.rejected: dict[str, int] = {}
        self.cycle_times: deque[float] = deque(maxlen=200_000)
        self.wake_delays: deque[float] = deque(maxlen=200_000)
        """Per tick: how late it ran (s)."""
        self.overruns = 0
        self.overrun_at: deque[tuple[float, float, int]] = deque(maxlen=10_000)
        """Per overrun: the first tick skipped, when the clock came back (monotonic), the ticks skipped."""
        """Ticks the clock skipped (their whole period passed): the emulator's own lateness."""
        self.events: deque[tuple[float, str]] = deque(maxlen=10_000)
        self._udp = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self._udp.bind((host, 0))
        self.stamped = enable_stamps(self._udp)
        """The kernel stamps each reply's arrival (what a deadline is judged against)."""
        self._foreign: socket.socket | None = None
        self.program = ProgramServer(
            robot,
            hooks=TrackHooks(self._mode_on, self._mode_off, self._status, lambda: self.stopped),
            controller_id=controller_id,
            host=host,
            port=command_port,
            stop=self._stop,
            log=self.log,
        )
        self._threads: list[threading.Thread] = []
        self._started = 0.0

    # -- lifecycle -------------------------------------------------------------------

    @property
    def command_port(self) -> int:
        return self.program.port

    @property
    def stream_address(self) -> tuple[str, int]:
        """Where the robot's datagrams come from."""
        return self._udp.getsockname()

    def start(self) -> Any:
        with self.lock:
            self.robot.connect()
        keep_gc_out_of_the_cycle()
        self.program.start()
        self._started = time.monotonic()
        t = threading.Thread(target=self._clock_loop, name=f"{self.NAME}-cycle", daemon=True)
        self._threads.append(t)
        t.start()
        self.log.info("%s emulator: commands on %s:%d", self.NAME, self.host, self.command_port)
        return self

    def stop(self) -> None:
        """Stop every thread and close every socket; idempotent."""
        self._stop.set()
        self.program.stop()
        for t in self._threads:
            if t is not threading.current_thread():
                t.join(5.0)
        for s in (self._udp, self._foreign):
            if s is not None:
                with contextlib.suppress(OSError):
                    s.close()
        with self.lock:
            if not self.robot.closed:
                self.robot.close()

    def wait(self, timeout_s: float | None = None) -> bool:
        """Block until the emulator stops by itself (True) or ``timeout_s`` passes."""
        return self._stop.wait(timeout_s)

    def __enter__(self) -> Any:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.stop()

    # -- faults and records ----------------------------------------------------------

    def inject(self, spec: Any, **kwargs: Any) -> Any:
        """Arm a fault (a spec or its kind plus fields); it fires once, at the first cycle
        of the correction mode numbered ``after`` or later."""
        if isinstance(spec, str):
            spec = self.FAULT_TYPE(kind=spec, **kwargs)
        with self.lock:
            self._faults.append(ArmedFault(spec))
        return spec

    def fault_times(self) -> list[float]:
        """Monotonic times at which faults fired."""
        return [f.fired_at for f in self._faults if f.fired_at is not None]

    def _take_fault(self) -> ArmedFault | None:
        for f in self._faults:
            if f.fired_at is None and self._cycle >= f.spec.after:
                f.fired_at = time.monotonic()
                self._event(f"fault {f.spec.kind}")
                return f
        return None

    def _reject(self, reason: str) -> None:
        self.rejected[reason] = self.rejected.get(reason, 0) + 1

    def _event(self, text: str) -> None:
        self.events.append((time.monotonic(), text))

    def cycle_stats(self) -> dict[str, float]:
        """The cycle clock: the cycles run, their period and jitter (ms), how late the
        clock's thread woke after a tick (p99/max, ms) and the ticks it missed."""
        t = np.asarray(self.cycle_times, dtype=float)
        out = {"cycles": float(self.cycles), "overruns": float(self.overruns)}
        if len(t) > 2:
            periods = np.diff(t) * 1e3
            out |= {
                "period_mean_ms": float(periods.mean()),
                "jitter_p99_ms": float(np.percentile(np.abs(periods - self.cycle_s * 1e3), 99)),
            }
        w = np.asarray(self.wake_delays, dtype=float) * 1e3
        if len(w):
            out |= {"wake_p99_ms": float(np.percentile(w, 99)), "wake_max_ms": float(w.max())}
        return out

    # -- the program -----------------------------------------------------------------

    @abstractmethod
    def _mode_on(self) -> None:
        """Given by the subclass."""

    @abstractmethod
    def _mode_off(self) -> None:
        """Given by the subclass."""

    def _status(self) -> tuple[str, str]:
        with self.lock:
            if self.stopped:
                return "STOPPED", self.stopped
            return ("TRACKING" if self.active else "IDLE"), "-"

    def _begin_mode(self, what: str, start: Callable[[], Any] | None = None) -> Any:
        """Enter the correction mode (under the lock): the arm tracks (or ``start()``
        starts what the arm runs instead: a path), counters reset; what it returned."""
        if self.active:
            raise DeviceError(f"{what} already active")
        if self.robot.tracking:  # the last mode ended without TRACK_STOP
            self.robot.stop_tracking(force=True)
        started = (start or self.robot.start_tracking)()
        self.stopped = None
        self.active = True
        self._cycle = 0
        self._dropped = False
        self._event(what)
        return started

    def _end_mode(self, what: str, *, finish: bool = False) -> None:
        """Leave the correction mode (under the lock). ``finish``: the arm goes on with
        what it was given (:meth:`_finish_arm` ends it); else what it has not executed is
        discarded (a stop)."""
        self.active = False
        if not finish:
            with contextlib.suppress(DeviceError):
                self.robot.stop_tracking(force=True)
        self._event(what)

    def _finish_arm(self, timeout_s: float = 0.2) -> None:
        """Let the arm execute the corrections it was given, then end its tracking
        (not under the lock: the arm's interpolation periods pass meanwhile)."""
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            with self.lock:
                if not self.robot.tracking:
                    return
                if not any(self.robot.pending()):
                    self.robot.stop_tracking()
                    return
            time.sleep(self.cycle_s / 2)
        with self.lock, contextlib.suppress(DeviceError):
            self.robot.stop_tracking(force=True)

    def _robot_stop(self, message: str) -> None:
        """The robot stops (under the lock): the mode ends, the message stays on the pendant."""
        self.stopped = message
        self._end_mode(f"robot stopped: {message}")
        self.log.warning("emulated %s stopped: %s", self.NAME, message)

    # -- the cycle clock -----------------------------------------------------------------

    @abstractmethod
    def _one_cycle(self, deadline: float) -> None:
        """One cycle; ``deadline`` is the next tick (monotonic)."""

    def _clock_loop(self) -> None:
        """The cycle clock: ticks on the grid of ``cycle_s`` (monotonic), each waited for
        as an absolute deadline (a timed wait, no spinning: a spinning SCHED_FIFO thread
        keeps the CPU from everything below it, the kernel's own network work included).
        A tick reached late (the last cycle ran into its period: a reply window ends one
        cycle after its send) runs at once; a tick whose whole period passed is skipped
        and counted (:attr:`overruns`): the emulator's own lateness, told apart from the
        sensor's. How late each tick was run is kept (:attr:`wake_delays`)."""
        if self.realtime:
            self.scheduling = set_thread_realtime(40)
        cycle = self.cycle_s
        k = math.floor(time.monotonic() / cycle) + 1
        while not self._stop.is_set():
            target = k * cycle
            now = time.monotonic()
            while now < target:
                if self._stop.wait(target - now):
                    return
                now = time.monotonic()
            self.wake_delays.append(now - target)
            try:
                self._one_cycle(target + cycle)
            except Exception:  # keep the clock alive; stop the robot
                self.log.exception("emulated %s cycle failed", self.NAME)
                with self.lock:
                    self._robot_stop(f"{self.NAME}: internal error of the emulator")
            now = time.monotonic()
            k += 1
            slot = math.floor(now / cycle)
            if slot > k:  # tick k's whole period passed: run the tick of this period now
                self.overruns += slot - k
                self.overrun_at.append((k * cycle, now, slot - k))
                k = slot
            if self.max_runtime_s is not None and now - self._started > self.max_runtime_s:
                self._stop.set()
            if (
                self.idle_timeout_s is not None
                and now - self.program.last_activity > self.idle_timeout_s
                and self.program._conn is None
            ):
                self._stop.set()

    def _fault_effects(self, fault: ArmedFault | None, now: float) -> str | None:
        """The network faults every stream has (``drop``, ``stall``); the kind."""
        if fault is None:
            return None
        kind = fault.spec.kind
        if kind == "drop":
            self._dropped = True
        elif kind == "stall":
            self._silent_until = now + fault.spec.duration_s
        return kind

    def _silent(self, now: float) -> bool:
        return self._dropped or now < self._silent_until

    def _send(self, data: bytes) -> None:
        with contextlib.suppress(OSError):
            self._udp.sendto(data, self.sensor)

    def _send_foreign(self, data: bytes) -> None:
        """A datagram to the sensor from another loopback address (127.0.0.2)."""
        try:
            if self._foreign is None:
                self._foreign = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
                self._foreign.bind(("127.0.0.2", 0))
            self._foreign.sendto(data, self.sensor)
        except OSError as exc:
            self.log.warning("foreign datagram not sent: %s", exc)


def standalone_arm(robot_config: dict[str, Any], seed: int | None) -> Any:
    """A simulated arm in a simulated cell of its own (real time), for ``dpc emulate``."""
    from dpc_sim.robot import SimRobot, SimRobotConfig
    from dpc_sim.world import SimWorld

    from dpc.clock import RealClock

    world = SimWorld(clock=RealClock())
    rng = np.random.default_rng(
        np.random.SeedSequence(seed, spawn_key=[ord(c) for c in "sim.robot"])
    )
    return SimRobot(SimRobotConfig(**robot_config), world, rng)


def cell_arm(robot_config: dict[str, Any], context: Any) -> Any:
    """A simulated arm placed in the job's simulated cell (the ``sim`` tracker sees it)."""
    from dpc_sim.robot import SimRobotConfig, make_sim_robot

    return make_sim_robot(SimRobotConfig(**robot_config), context)
