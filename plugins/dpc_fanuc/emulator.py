"""A loopback emulator of a Fanuc controller running the dpc KAREL server and TP
programs (``controller/``), around the simulated M-20iA of :mod:`dpc_sim.robot`.

What runs, in real time, in three threads:

- the **server** (the KAREL program ``DPCSRV``): one connection at a time on
  127.0.0.1, the protocol of :mod:`dpc_fanuc.protocol` — HELLO first, sequence
  numbers, a watchdog; every command answered by one status. Offsets received are
  validated (frame, limits, NaN, tracking) and put in a FIFO;
- the **ITP task** (the controller's DPM): every 8 ms the mailbox ``$INI_OFS`` is
  consumed — its offset handed to the simulated robot's DPM model, which executes
  at most 0.2 mm (and 0.05°) per ITP of what is pending — and zeroed; then the
  server writes the next piece of the queued offsets into the zeroed mailbox (never
  over an unconsumed one), a piece no larger than the per-ITP limits, as the KAREL
  server does (so that what is pending stays visible to it);
- the **program** (the TP programs ``DPC_MAIN`` and its routines): motions, the
  tracking routine (back off, ``Track DPM[1]``, FINE move to the tracking point,
  DO[1] on; a zero-distance tracking move raises DPMO-005), jogs, and the path mode
  (``DPC_PATH``: the path buffer's ``L``/``C`` statements inside ``Track DPM[2]``,
  modal DPM along the path): the simulated robot runs the path itself
  (:meth:`dpc_sim.robot.SimRobot.start_path`: per ITP, its kinematic errors and the
  arm's dynamics) while the ITP task hands it the offsets of the mailbox.

The DPM rules themselves (ITP grid, per-ITP limits, incremental offsets, stationary
tracking, the sync signal) are the simulated robot's; the emulator adds the network
(:mod:`dpc_fanuc.emulator_server`), the ``$INI_OFS`` mailbox and the programs
(:mod:`dpc_fanuc.emulator_dpm`) and fault injection (:mod:`dpc_fanuc.emulator_faults`);
this module holds their lifecycle and state. The simulated robot is not thread-safe:
it is serialised under its cell's lock (:func:`dpc_sim.sharing.cell_lock`, the one
every server of the cell shares), which a motion's sleep releases.
"""

from __future__ import annotations

import contextlib
import logging
import queue
import socket
import threading
import time
from collections import deque
from collections.abc import Callable, Iterable
from typing import Any

import numpy as np
from dpc_sim.sharing import CellLock, ReleasingClock, cell_lock, serialise_robot

from dpc.errors import ConfigError, DeviceError
from dpc.net import is_loopback
from dpc.records import Correction
from dpc_fanuc.config import EmulatorConfig, FaultSpec
from dpc_fanuc.emulator_dpm import (
    QUEUE_SIZE,
    DpmController,
    EmulatorStopped,
    PathState,
    StoppableClock,
)
from dpc_fanuc.emulator_faults import ArmedFault, FaultInjection
from dpc_fanuc.emulator_server import SHORT_PACKET_TIMEOUT_S, KarelServer, RxRecord, Session

__all__ = [
    "QUEUE_SIZE",
    "SHORT_PACKET_TIMEOUT_S",
    "EmulatorStopped",
    "FanucDpmEmulator",
    "RxRecord",
    "make_standalone",
    "start_in_process",
]

log = logging.getLogger("dpc.fanuc.emulator")


class FanucDpmEmulator(KarelServer, DpmController, FaultInjection):
    """The emulated controller (see the module docstring). Use as a context manager
    or ``start()`` / ``stop()``; it also stops by itself after ``idle_timeout_s``
    without a connection or ``max_runtime_s``."""

    def __init__(
        self,
        robot: Any,
        *,
        host: str = "127.0.0.1",
        port: int = 0,
        max_offset_mm: float = 10.0,
        max_offset_deg: float = 2.5,
        faults: Iterable[FaultSpec] = (),
        idle_timeout_s: float | None = None,
        max_runtime_s: float | None = None,
        default_watchdog_s: float = 0.5,
        seed: int | None = None,
    ) -> None:
        if not is_loopback(host):
            raise ConfigError(
                f"the emulator binds loopback addresses only, not {host!r}",
                hint="use 127.0.0.1 (the default)",
            )
        self.host, self._port = host, int(port)
        self.robot = robot
        self.itp_s = float(robot.itp_s)
        self.max_offset_mm = float(max_offset_mm)
        self.max_offset_deg = float(max_offset_deg)
        self.idle_timeout_s = idle_timeout_s
        self.max_runtime_s = max_runtime_s
        self.default_watchdog_s = default_watchdog_s
        self._rng = np.random.default_rng(seed)
        self._stop = threading.Event()
        # the cell's one lock (shared with, e.g., a C-Track emulator serving the same
        # cell): every public robot method holds it, a motion's sleep releases it
        world = getattr(robot, "world", None)
        self._lock = cell_lock(world) if world is not None else CellLock()
        serialise_robot(robot, self._lock)
        self._base_clock = robot.clock
        self.clock = robot.clock
        robot.clock = ReleasingClock(StoppableClock(self._base_clock, self._stop), self._lock)
        self._faults: list[ArmedFault] = [ArmedFault(f) for f in faults]
        # controller state (under the lock)
        self.ini_ofs: Correction | None = None
        """The mailbox ``$INI_OFS`` (None: zero)."""
        self._queue: deque[np.ndarray] = deque()
        """Offsets received and not yet written to $INI_OFS (the head partly, when chunked)."""
        self._busy = False
        self._alarm: tuple[str, int] | None = None
        self._do = 0  # DO[2..16] as bits 1..15
        self._programs: queue.Queue[Callable[[], None]] = queue.Queue(maxsize=1)
        # path mode (DPC_PATH): the path buffer, and the path running in modal DPM
        self._path_points: dict[int, tuple[int, np.ndarray]] = {}
        self._path: PathState | None = None
        # records
        self.rx_log: deque[RxRecord] = deque(maxlen=200_000)
        self.itp_times: deque[float] = deque(maxlen=200_000)
        self.itp_overruns = 0
        self.mailbox_writes = 0
        self.mailbox_consumed = 0
        self.consumed: deque[tuple[float, Correction]] = deque(maxlen=100_000)
        self.rejections: deque[tuple[float, str, int]] = deque(maxlen=10_000)
        self.events: deque[tuple[float, str]] = deque(maxlen=10_000)
        self.connections = 0
        self._server: socket.socket | None = None
        self._session: Session | None = None
        self._threads: list[threading.Thread] = []
        self._started_at = 0.0
        self._last_activity = 0.0

    @property
    def port(self) -> int:
        return self._port

    def start(self) -> FanucDpmEmulator:
        srv = socket.socket(
            socket.AF_INET6 if ":" in self.host else socket.AF_INET, socket.SOCK_STREAM
        )
        try:
            srv.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
            srv.bind((self.host, self._port))
            srv.listen(1)
            srv.settimeout(0.05)
        except OSError as exc:
            srv.close()
            raise DeviceError(
                f"fanuc emulator: cannot listen on {self.host}:{self._port}: {exc}"
            ) from None
        self._server = srv
        self._port = srv.getsockname()[1]
        with self._lock:
            self.robot.connect()
        self._started_at = self._last_activity = time.monotonic()
        for name, target in (
            ("server", self._serve),
            ("itp", self._itp_loop),
            ("program", self._program_loop),
        ):
            t = threading.Thread(target=target, name=f"fanuc-emulator-{name}", daemon=True)
            self._threads.append(t)
            t.start()
        log.info("fanuc DPM emulator listening on %s:%d", self.host, self._port)
        return self

    def stop(self, timeout_s: float = 5.0) -> None:
        """Stop all threads and close every socket; idempotent."""
        self._stop.set()
        for t in self._threads:
            if t is not threading.current_thread():
                t.join(timeout_s)
        self._close_session()
        if self._server is not None:
            with contextlib.suppress(OSError):
                self._server.close()
        with self._lock:
            if not self.robot.closed:
                self.robot.close()

    @property
    def running(self) -> bool:
        return any(t.is_alive() for t in self._threads)

    def wait(self, timeout_s: float | None = None) -> bool:
        """Block until the emulator stops by itself (True) or ``timeout_s`` passes."""
        return self._stop.wait(timeout_s)

    def __enter__(self) -> FanucDpmEmulator:
        return self.start() if not self._threads else self

    def __exit__(self, *exc: object) -> None:
        self.stop()


# --- construction -------------------------------------------------------------------------


def make_standalone(
    *,
    seed: int | None = 1,
    robot: dict[str, Any] | None = None,
    host: str = "127.0.0.1",
    port: int = 0,
    **kwargs: Any,
) -> FanucDpmEmulator:
    """An emulator around a fresh simulated robot in its own simulated cell (real
    time); not started."""
    from dpc_sim.robot import SimRobot, SimRobotConfig
    from dpc_sim.world import SimWorld

    from dpc.clock import RealClock

    world = SimWorld(clock=RealClock())
    rng = np.random.default_rng(
        np.random.SeedSequence(seed, spawn_key=[ord(c) for c in "sim.robot"])
    )
    sim = SimRobot(SimRobotConfig(**(robot or {})), world, rng)
    return FanucDpmEmulator(sim, host=host, port=port, seed=seed, **kwargs)


def start_in_process(config: EmulatorConfig, context: Any) -> FanucDpmEmulator:
    """Start an emulator on 127.0.0.1 (an ephemeral port) around a simulated robot
    placed in the job's simulated cell (shared through ``context``)."""
    from dpc_sim.robot import SimRobotConfig, make_sim_robot

    sim = make_sim_robot(SimRobotConfig(**config.robot_config), context)
    emulator = FanucDpmEmulator(
        sim,
        host="127.0.0.1",
        port=0,
        max_offset_mm=config.max_offset_mm,
        max_offset_deg=config.max_offset_deg,
        faults=config.faults,
        seed=context.seed,
        max_runtime_s=24 * 3600.0,
    )
    return emulator.start()
