"""What the ``abb_egm`` and ``kuka_rsi`` clients share: a robot over the command
channel (:class:`~dpc_robotlink.client.LinkedArm`) whose corrections go over a
real-time UDP stream the *controller* drives (EGM, RSI): this PC binds a socket, a
dedicated thread answers every datagram at once (SCHED_FIFO when permitted), and the
link fails — nothing more is corrected — on a datagram it cannot trust, on silence
during tracking, or on a failed command.

A subclass gives :meth:`StreamingArm._answer` (the reply to one datagram, or None to
drop it), what tracking starts from (:meth:`StreamingArm._begin_tracking`) and the
queue (``pending``/``_clear_queue``/``_queue``).
"""

from __future__ import annotations

import contextlib
import logging
import math
import socket
import sys
import threading
import time
from abc import ABCMeta, abstractmethod
from collections import deque
from typing import Any

import numpy as np

from dpc.errors import DeviceError
from dpc.records import Correction

from .client import CommandLink, LinkedArm
from .realtime import (
    ThreadScheduling,
    enable_stamps,
    keep_gc_out_of_the_cycle,
    raise_thread_realtime,
    recv_stamped,
    set_thread_realtime,
)


class StreamingArm(LinkedArm, metaclass=ABCMeta):
    """See the module docstring. ``config`` has the fields both plugins' configs share
    (command_host/port, cycle_s, max_offset_mm/deg, max_silence_s, max_tracker_age_s,
    realtime, the timeouts)."""

    NAME = "robot"
    STREAM = "stream"
    MAX_DATAGRAM = 4096
    STREAM_FIELDS = ("stream_host", "stream_port")
    """The config's fields of the address this PC receives the stream on."""
    LOGGER = "dpc.robot"

    def __init__(
        self,
        config: Any,
        clock: Any,
        *,
        command: tuple[str, int] | None = None,
        stream: tuple[str, int] | None = None,
        robot_address: str | None = None,
        emulator: Any = None,
        log: logging.Logger | None = None,
    ) -> None:
        """``command``, ``stream`` (where this PC binds) and ``robot_address`` default to
        the config's; ``emulator``: an in-process emulator to stop on close."""
        self.config = config
        self.clock = clock
        self.itp_s = float(config.cycle_s)
        self.log = log or logging.getLogger(self.LOGGER)
        host_field, port_field = self.STREAM_FIELDS
        stream = stream or (getattr(config, host_field), getattr(config, port_field))
        robot_address = robot_address or config.robot_address
        host, port = command or (config.command_host, config.command_port)
        link = CommandLink(
            self.NAME,
            host,
            port,
            connect_timeout_s=config.connect_timeout_s,
            connect_attempts=config.connect_attempts,
            reply_timeout_s=config.reply_timeout_s,
            log=self.log,
        )
        super().__init__(
            link, move_timeout_s=config.move_timeout_s, jog_timeout_s=config.jog_timeout_s
        )
        self.robot_address = robot_address
        self.emulator = emulator
        self._bind = stream
        self._udp: socket.socket | None = None
        self._state = threading.Lock()
        self._tracking = False
        self._failure: str | None = None
        self._last_rx = -math.inf
        self.dropped: dict[str, int] = {}
        self.reply_times_s: deque[float] = deque(maxlen=500_000)
        """Per reply: from the datagram's arrival (the kernel's stamp) to the reply's send (s)."""
        self.read_delays_s: deque[float] = deque(maxlen=500_000)
        """Per datagram: from its arrival to this thread reading it (s) — the wake-up."""
        self.stamped = False
        self.late_reply_at: deque[float] = deque(maxlen=10_000)
        """Arrival times (monotonic) of the datagrams answered later than the cycle."""
        self.late_replies = 0
        self.sent = 0
        self.corrections_sent = 0
        self.scheduling = "not started"
        self._run = threading.Event()
        self._thread: threading.Thread | None = None
        self._closed = False
        self._switch_interval: float | None = None
        self._caller: ThreadScheduling | None = None
        self.caller_scheduling = "not raised (realtime: false)"
        """What the thread that connected got (see :meth:`_share_the_interpreter`)."""

    # -- lifecycle -----------------------------------------------------------------------

    @property
    def stream_address(self) -> tuple[str, int]:
        """Where this PC receives the robot's datagrams (binds the socket)."""
        return self.open_stream().getsockname()

    def open_stream(self) -> socket.socket:
        """Bind the stream's socket (once; ``connect()`` does it)."""
        if self._udp is None:
            sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
            try:
                sock.bind(self._bind)
            except OSError as exc:
                sock.close()
                raise DeviceError(
                    f"{self.NAME}: cannot receive {self.STREAM} on {self._bind[0]}:{self._bind[1]}: {exc}",
                    hint="the address must be one of this PC, the port free",
                ) from None
            self.stamped = enable_stamps(sock)  # now: the kernel turns it on a moment later
            self._udp = sock
        return self._udp

    def connect(self) -> None:
        if self._closed:
            raise DeviceError(f"{self.NAME}: connect() after close()")
        self.open_stream()
        self._warm_up()
        if self.config.realtime:
            self._share_the_interpreter()
        if not self.link.open:
            self.link.connect()
        if self._thread is None:
            self._run.set()
            self._thread = threading.Thread(
                target=self._loop, name=f"{self.NAME}-stream", daemon=True
            )
            self._thread.start()

    def emulates_cell_arm(self) -> bool:
        """An in-process emulator (``emulator:`` in the config) simulates the arm in the
        job's cell (:class:`dpc_sim.virtual_cell.EmulatedCellArm`)."""
        return self.emulator is not None or getattr(self.config, "emulator", None) is not None

    def _warm_up(self) -> None:
        """Import what the first cycle needs now (scipy's rotations), not in the cycle."""
        from dpc.spatial import angle_axis

        angle_axis(np.eye(3))

    GIL_SWITCH_S = 0.0005
    """The interpreter's switch interval while the stream runs (CPython's default 5 ms is
    longer than a 4 ms cycle: the stream's thread, woken while the job's thread computes,
    would wait that long for the interpreter)."""

    CALLER_PRIORITY = 1
    """SCHED_FIFO priority of the thread that connects (the job's, which applies the
    corrections): the lowest, below the stream's thread (30)."""

    def _share_the_interpreter(self) -> None:
        """Before the stream's thread starts (see :mod:`.realtime`): the collector kept
        out of the cycle, a short switch interval, and the calling thread — the job's,
        which shares the interpreter lock with the stream's thread — at SCHED_FIFO
        :attr:`CALLER_PRIORITY` when permitted: a thread holding the lock that another
        process preempts delays the stream's thread until it runs again (measured: late
        replies of 4–65 ms under load, none with the caller real-time). All three are
        undone by :meth:`close`. A thread the caller starts meanwhile inherits its
        scheduling (as it would a process's)."""
        keep_gc_out_of_the_cycle()
        if self._switch_interval is None:
            self._switch_interval = sys.getswitchinterval()
            sys.setswitchinterval(min(self._switch_interval, self.GIL_SWITCH_S))
        if self._caller is None:
            self._caller = raise_thread_realtime(self.CALLER_PRIORITY)
            self.caller_scheduling = self._caller.text

    def close(self) -> None:
        """Stop the stream's thread, close both links and an in-process emulator; idempotent."""
        if self._closed:
            return
        self._closed = True
        with self._state:
            self._tracking = False
        self._run.clear()
        if self._thread is not None:
            self._thread.join(2.0)
        if self._udp is not None:
            with contextlib.suppress(OSError):
                self._udp.close()
        self.link.close()
        if self.emulator is not None:
            self.emulator.stop()
        if self._switch_interval is not None:
            sys.setswitchinterval(self._switch_interval)
            self._switch_interval = None
        if self._caller is not None:
            self._caller.restore()

    # -- the real-time thread --------------------------------------------------------------

    def _loop(self) -> None:
        self.scheduling = (
            set_thread_realtime() if self.config.realtime else "normal scheduling (realtime: false)"
        )
        sock = self.open_stream()
        sock.settimeout(0.01)
        cycle = self.itp_s
        while self._run.is_set():
            try:
                data, addr, t_arrived = recv_stamped(sock, self.MAX_DATAGRAM + 1)
            except TimeoutError:
                self._check_silence()
                continue
            except OSError:
                return
            self.read_delays_s.append(time.monotonic() - t_arrived)
            if addr[0] != self.robot_address:
                self._drop("foreign sender")
                continue
            reply = self._answer(data)
            if reply is None:
                continue
            try:
                sock.sendto(reply, addr)
            except OSError as exc:
                self._fail(f"cannot answer the robot: {exc}")
                continue
            dt = time.monotonic() - t_arrived
            self.reply_times_s.append(dt)
            self.sent += 1
            if dt > cycle:
                self.late_replies += 1
                self.late_reply_at.append(t_arrived)

    @abstractmethod
    def _answer(self, data: bytes) -> bytes | None:
        """The reply to one datagram from the robot's address (None: dropped)."""

    def _received(self) -> None:
        """A valid datagram came (under the state lock)."""
        self._last_rx = self.clock.now()

    def _drop(self, reason: str) -> None:
        self.dropped[reason] = self.dropped.get(reason, 0) + 1

    def _distrust(self, reason: str) -> None:
        """A datagram from the robot's own address that cannot be trusted: during
        tracking the link fails (nothing more is corrected)."""
        with self._state:
            tracking = self._tracking
        if tracking:
            self._fail(reason)

    def _check_silence(self) -> None:
        with self._state:
            tracking, last = self._tracking, self._last_rx
        now = self.clock.now()
        if tracking and self._failure is None and now - last > self.config.max_silence_s:
            self._fail(f"no {self.STREAM} datagram from the robot for {1e3 * (now - last):.0f} ms")

    def _fail(self, reason: str) -> None:
        with self._state:
            if self._failure is not None:
                return
            self._failure = reason
            self._clear_queue()
        self.log.warning("%s: link failed: %s (no correction is sent any more)", self.NAME, reason)

    def _raise_failure(self) -> None:
        reason = self._failure
        if reason is None:
            return
        message = ""
        if self.link.open:
            with contextlib.suppress(DeviceError):
                state, text = self.status()
                if state == "STOPPED":
                    message = f"; the controller says: {text!r}"
        raise DeviceError(
            f"{self.NAME}: {reason}{message}",
            hint=f"check the {self.STREAM} network (robot_address, ports) and the pendant; nothing more was sent",
        )

    # -- Robot: tracking -------------------------------------------------------------------

    def _check_idle(self, what: str) -> None:
        if self._closed:
            raise DeviceError(f"{self.NAME}: the robot is closed")
        if self._tracking:
            raise DeviceError(f"{self.NAME}: {what} during tracking", hint="stop_tracking() first")

    @abstractmethod
    def _clear_queue(self) -> None:
        """Forget every queued correction (under the state lock)."""

    @abstractmethod
    def _queue(self, lin: np.ndarray, wpr: np.ndarray) -> None:
        """Queue a clamped correction (mm, deg; under the state lock)."""

    def _begin_tracking(self) -> None:
        """Reset the stream's state for a new tracking (under the state lock)."""

    @abstractmethod
    def _tracking_ready(self) -> bool:
        """The stream delivered what tracking starts from (under the state lock)."""

    def start_tracking(self) -> None:
        """TRACK_START, then wait for the first datagram of the stream."""
        self._check_idle("start_tracking")
        self._start_stream("TRACK_START")

    def _start_stream(self, command: str, *args: Any) -> tuple[tuple[str, ...], float, float]:
        """Send ``command`` (which starts the stream: TRACK_START, a path's start), then
        wait for the first datagram; (the reply's fields, the clock times the command
        went and its reply came)."""
        with self._state:
            self._failure = None
            self._clear_queue()
            self._begin_tracking()
            self._last_rx = self.clock.now()
        t0 = self.clock.now()
        fields = self.link.call(command, *args, timeout_s=self.config.track_timeout_s)
        replied = self.clock.now()
        deadline = t0 + self.config.track_timeout_s
        while True:
            with self._state:
                if self._last_rx > t0 and self._tracking_ready():
                    self._tracking = True
                    return fields, t0, replied
            if self.clock.now() > deadline:
                raise DeviceError(
                    f"{self.NAME}: no {self.STREAM} datagram within {self.config.track_timeout_s:g} s "
                    f"of {command}",
                    hint=f"the controller must send to this PC at {self.stream_address[0]}:"
                    f"{self.stream_address[1]}",
                )
            time.sleep(0.001)

    def apply(self, correction: Correction, measured_at_s: float | None = None) -> None:
        """Queue an incremental correction (mm, deg, user frame): refused when the link
        failed, outside tracking, not finite, or from a tracker frame older than
        ``max_tracker_age_s``; clamped to ``max_offset_mm`` / ``max_offset_deg``."""
        self._raise_failure()
        if not self._tracking:
            raise DeviceError(
                f"{self.NAME}: apply() outside tracking", hint="start_tracking() first"
            )
        v = np.asarray(tuple(correction), dtype=float)
        if v.shape != (6,) or not np.all(np.isfinite(v)):
            raise DeviceError(
                f"{self.NAME}: refusing a non-finite correction {tuple(correction)!r}"
            )
        now = self.clock.now()
        c = self.config
        if measured_at_s is not None and now - measured_at_s > c.max_tracker_age_s:
            raise DeviceError(
                f"{self.NAME}: refusing a correction from a tracker frame {now - measured_at_s:.3f} s "
                f"old (max_tracker_age_s {c.max_tracker_age_s:g})"
            )
        lin, wpr = v[:3], v[3:]
        n = float(np.linalg.norm(lin))
        if n > c.max_offset_mm:
            lin = lin * (c.max_offset_mm / n)
        m = float(np.max(np.abs(wpr)))
        if m > c.max_offset_deg:
            wpr = wpr * (c.max_offset_deg / m)
        self._await_stream(now)
        with self._state:
            if self._failure is None:
                self._queue(lin, wpr)
        self._raise_failure()

    def _await_stream(self, now: float) -> None:
        """Fail the link when the stream is silent for ``max_silence_s`` — after giving
        the stream's thread a moment (a few ms) to take datagrams already waiting in the
        socket: the caller's thread may have kept it from running."""
        c = self.config
        deadline = time.monotonic() + 0.05
        while True:
            with self._state:
                silent_s = self.clock.now() - self._last_rx
            if silent_s <= c.max_silence_s or self._failure is not None:
                return
            if time.monotonic() > deadline:
                break
            time.sleep(0.002)
        with self._state:
            if self._failure is None:
                self._failure = (
                    f"no {self.STREAM} datagram from the robot for {1e3 * silent_s:.0f} ms"
                )
                self._clear_queue()

    def io(self, signal: str) -> bool:
        """``DO[1]``: on during tracking (for engines that still ask)."""
        if signal.replace(" ", "").upper() == "DO[1]":
            return self._tracking
        raise DeviceError(f"{self.NAME}: unknown signal {signal!r}", hint="signals: DO[1]")

    def reply_stats(self) -> dict[str, float]:
        """Reply times (ms) from a datagram's arrival (the kernel's stamp when granted) to
        the reply's send: p50/p99/p99.9/max, the share within the cycle, counts; and the
        read delay (arrival to this thread reading it) p99/max."""
        t = np.asarray(self.reply_times_s, dtype=float) * 1e3
        out: dict[str, float] = {
            "replies": float(len(t)),
            "late": float(self.late_replies),
            "kernel_stamps": float(self.stamped),
        }
        if len(t):
            out |= {
                "p50_ms": float(np.percentile(t, 50)),
                "p99_ms": float(np.percentile(t, 99)),
                "p999_ms": float(np.percentile(t, 99.9)),
                "max_ms": float(t.max()),
                "on_time_share": float(np.mean(t <= self.itp_s * 1e3)),
            }
        r = np.asarray(self.read_delays_s, dtype=float) * 1e3
        if len(r):
            out |= {
                "read_delay_p99_ms": float(np.percentile(r, 99)),
                "read_delay_max_ms": float(r.max()),
            }
        return out


def make_streaming_robot(
    client: type[StreamingArm], config: Any, context: Any, start_emulator: Any
) -> StreamingArm:
    """The factory both plugins use: a real-time clock is required; ``dpc validate``
    (``context.check``) and a config without ``emulator`` build the client only (nothing
    binds, connects or moves); with ``emulator`` the client binds loopback ports and
    ``start_emulator(robot)`` starts the in-process emulator that streams to it."""
    from dpc.errors import ConfigError

    if getattr(context.clock, "simulated", False):
        raise ConfigError(
            f"robot {client.NAME} answers the controller every cycle in real time: the recipe "
            "needs `clock: real`",
            hint="set `clock: real` (or use the `sim` robot in simulated time)",
        )
    if config.emulator is None or getattr(context, "check", False):
        return client(config, context.clock, log=context.log)
    robot = client(
        config,
        context.clock,
        command=("127.0.0.1", 0),
        stream=("127.0.0.1", 0),
        robot_address="127.0.0.1",
        log=context.log,
    )
    try:
        emulator = start_emulator(robot)
    except BaseException:
        robot.close()
        raise
    robot.emulator = emulator
    robot.link.port = emulator.command_port
    return robot
