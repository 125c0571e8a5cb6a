"""The TCP side of the ``ctrack`` tracker: a line client with timeouts and
reconnection, and the statistics of a stream (frame rate, latency, drops).

Time is taken from the job's clock (a real clock: a live stream runs in real time);
socket waits use ``select`` with the time left until the caller's deadline, so no
call blocks longer than asked.
"""

from __future__ import annotations

import logging
import select
import socket
import time
from collections import deque
from dataclasses import dataclass, field
from typing import Any

from dpc.clock import Clock
from dpc.errors import DeviceError

from .protocol import (
    MAX_LINE_BYTES,
    Frame,
    Hello,
    Limits,
    Message,
    Other,
    ProtocolError,
    parse_line,
)

READ_BUDGET_BYTES = 1 << 20
"""Most bytes one read takes from the socket before the lines are handed over."""


class HelloError(DeviceError):
    """The bridge speaks another protocol (or version): nothing it sends can be trusted."""


class SlidingMin:
    """Minimum of the last ``n`` values in amortised O(1) (a monotonic deque)."""

    def __init__(self, n: int) -> None:
        self.n = n
        self._i = 0
        self._q: deque[tuple[int, float]] = deque()

    def add(self, v: float) -> float:
        q = self._q
        while q and q[-1][1] >= v:
            q.pop()
        q.append((self._i, v))
        if q[0][0] <= self._i - self.n:
            q.popleft()
        self._i += 1
        return q[0][1]

    def clear(self) -> None:
        self._q.clear()
        self._i = 0


@dataclass
class StreamStats:
    """What happened on a stream. Rates and latencies are over the last frames."""

    frames: int = 0
    """valid frames received"""
    invalid_lines: int = 0
    """lines dropped as malformed (not JSON, not a frame, …)"""
    out_of_order: int = 0
    """frames dropped because their time did not increase"""
    late_frames: int = 0
    """frames dropped because they were older than ``max_age_s`` on arrival"""
    seq_gaps: int = 0
    """frames the bridge numbered but that never arrived"""
    stale_events: int = 0
    """stale measurements returned (no new frame within the stale time)"""
    connects: int = 0
    disconnects: int = 0
    ignored_models: int = 0
    """model entries dropped because their name is not accepted"""
    last_problem: str | None = None
    parse_s: float = 0.0
    """total time spent parsing and validating lines (s)"""
    parsed_lines: int = 0
    _times: deque[float] = field(default_factory=lambda: deque(maxlen=64), repr=False)
    _ages: deque[float] = field(default_factory=lambda: deque(maxlen=256), repr=False)

    def add_frame(self, device_t: float) -> None:
        self.frames += 1
        self._times.append(device_t)

    def add_age(self, age_s: float) -> None:
        """Record the age on arrival (arrival − exposure) of a frame dpc used."""
        self._ages.append(age_s)

    @property
    def rate_hz(self) -> float | None:
        """Measured frame rate from the device times of the last 64 frames."""
        if len(self._times) < 2 or self._times[-1] <= self._times[0]:
            return None
        return (len(self._times) - 1) / (self._times[-1] - self._times[0])

    def latency_s(self) -> dict[str, float] | None:
        """Mean, 95th percentile and maximum of the age of the frames dpc used (the time
        from exposure until dpc read them), over the last 256."""
        if not self._ages:
            return None
        ages = sorted(self._ages)
        return {
            "mean": sum(ages) / len(ages),
            "p95": ages[min(len(ages) - 1, int(0.95 * len(ages)))],
            "max": ages[-1],
        }

    def as_dict(self) -> dict[str, Any]:
        out = {k: v for k, v in self.__dict__.items() if not k.startswith("_")}
        out["rate_hz"] = self.rate_hz
        out["latency_s"] = self.latency_s()
        out["parse_us_per_line"] = (
            1e6 * self.parse_s / self.parsed_lines if self.parsed_lines else None
        )
        return out


class TcpSource:
    """Frames from a ``dpc-ctrack/1`` bridge over TCP.

    :meth:`poll` waits (at most until a clock time) for data and returns the
    messages parsed from complete lines, each frame with ``received`` set. When
    the connection breaks it reconnects (every ``reconnect_interval_s``) inside
    later polls; the caller sees no frames meanwhile and declares them stale.
    """

    def __init__(
        self,
        host: str,
        port: int,
        clock: Clock,
        *,
        limits: Limits,
        stats: StreamStats,
        connect_timeout_s: float = 2.0,
        reconnect: bool = True,
        reconnect_interval_s: float = 0.25,
        log: logging.Logger | None = None,
    ) -> None:
        self.host, self.port = host, port
        self.clock = clock
        self.limits = limits
        self.stats = stats
        self.connect_timeout_s = connect_timeout_s
        self.reconnect = reconnect
        self.reconnect_interval_s = reconnect_interval_s
        self.log = log or logging.getLogger("dpc.ctrack")
        self.hello: Hello | None = None
        self.fatal: DeviceError | None = None
        self._sock: socket.socket | None = None
        self._buf = bytearray()
        self._discarding = False
        self._next_attempt = 0.0
        self._line_no = 0
        self._last_warn = -1e9
        self.on_connect: list[Any] = []

    @property
    def description(self) -> str:
        return f"C-Track bridge at {self.host}:{self.port}"

    @property
    def connected(self) -> bool:
        return self._sock is not None

    # -- connection ----------------------------------------------------------------

    def open(self) -> None:
        """Connect, retrying until ``connect_timeout_s``; DeviceError if impossible."""
        deadline = time.monotonic() + self.connect_timeout_s
        last: OSError | None = None
        while True:
            left = deadline - time.monotonic()
            try:
                self._connect_once(max(0.05, min(left, 1.0)))
                return
            except OSError as exc:
                last = exc
            if time.monotonic() + 0.05 >= deadline:
                break
            time.sleep(min(0.05, max(0.0, deadline - time.monotonic())))
        raise DeviceError(
            f"cannot connect to the {self.description} within {self.connect_timeout_s:g} s: {last}",
            hint=f"start the bridge next to VXelements, or an emulator: `dpc emulate ctrack --port {self.port}`",
        )

    def _connect_once(self, timeout_s: float) -> None:
        sock = socket.create_connection((self.host, self.port), timeout=timeout_s)
        sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        sock.setblocking(False)
        self._sock = sock
        self._buf.clear()
        self._discarding = False
        self._line_no = 0
        self.stats.connects += 1
        for callback in self.on_connect:
            callback()

    def _drop(self, why: str) -> None:
        if self._sock is not None:
            try:
                self._sock.close()
            except OSError:
                pass
            self._sock = None
            self.stats.disconnects += 1
            self.stats.last_problem = f"connection lost: {why}"
            self.log.warning(
                "ctrack: connection to %s lost (%s)%s",
                self.description,
                why,
                "; reconnecting" if self.reconnect else "",
            )
        self._next_attempt = self.clock.now() + self.reconnect_interval_s

    def close(self) -> None:
        if self._sock is not None:
            try:
                self._sock.close()
            except OSError:
                pass
            self._sock = None

    # -- reading -------------------------------------------------------------------

    def poll(self, until: float) -> list[Message]:
        """Messages from the lines that arrive before clock time ``until`` (returns as
        soon as at least one line is complete; ``[]`` at ``until``)."""
        while True:
            now = self.clock.now()
            if self._sock is None:
                if not self.reconnect:
                    self._sleep_until(until)
                    return []
                if now < self._next_attempt:
                    self._sleep_until(min(until, self._next_attempt))
                    if self.clock.now() >= until:
                        return []
                    continue
                try:
                    self._connect_once(max(0.01, min(until - now, 0.5)))
                    self.log.info("ctrack: reconnected to %s", self.description)
                except OSError as exc:
                    self.stats.last_problem = f"reconnect failed: {exc}"
                    self._next_attempt = self.clock.now() + self.reconnect_interval_s
                    if self.clock.now() >= until:
                        return []
                    continue
            messages = self._read_available(until)
            if messages or self._sock is None:
                if messages:
                    return messages
                continue
            wait = until - self.clock.now()
            if wait <= 0:
                return []
            try:
                ready, _, _ = select.select([self._sock], [], [], wait)
            except (OSError, ValueError) as exc:
                self._drop(str(exc))
                continue
            if not ready and self.clock.now() >= until:
                return []

    def _sleep_until(self, t: float) -> None:
        dt = t - self.clock.now()
        if dt > 0:
            time.sleep(dt)

    def _read_available(self, until: float | None = None) -> list[Message]:
        """Read what the socket has, bounded: at most :data:`READ_BUDGET_BYTES` per call
        and never past clock time ``until``; a buffer holding more than
        :data:`MAX_LINE_BYTES` without a newline is dropped as one over-long line
        (so a newline-free flood costs bounded memory and never overruns a timeout)."""
        sock = self._sock
        assert sock is not None
        out: list[Message] = []
        budget = READ_BUDGET_BYTES
        while budget > 0:
            try:
                chunk = sock.recv(65536)
            except (BlockingIOError, InterruptedError):
                break
            except OSError as exc:
                self._drop(str(exc))
                break
            if not chunk:
                self._drop("the bridge closed the connection")
                break
            budget -= len(chunk)
            self._buf += chunk
            out += self._split_lines()  # drops an over-long tail as it comes
            if len(chunk) < 65536 or (until is not None and self.clock.now() >= until):
                break
        return out

    def _split_lines(self) -> list[Message]:
        out: list[Message] = []
        buf = self._buf
        start = 0
        received = self.clock.now()
        while True:
            end = buf.find(b"\n", start)
            if end < 0:
                break
            line = bytes(buf[start:end])
            start = end + 1
            if self._discarding:  # the tail of an over-long line
                self._discarding = False
                continue
            msg = self.parse(line, received)
            if msg is not None:
                out.append(msg)
        del buf[:start]
        if len(buf) > MAX_LINE_BYTES:
            if not self._discarding:  # one over-long line counts once, however long
                self._invalid(f"line longer than {MAX_LINE_BYTES} bytes")
            buf.clear()
            self._discarding = True
        return out

    def parse(self, line: bytes, received: float) -> Message | None:
        """Parse one line (counted and timed); None for blank or invalid lines."""
        line = line.strip()
        if not line:
            return None
        self._line_no += 1
        t0 = time.perf_counter()
        try:
            msg = parse_line(line, self.limits)
        except ProtocolError as exc:
            self.stats.parse_s += time.perf_counter() - t0
            self.stats.parsed_lines += 1
            if str(exc).startswith("hello:"):
                self.fatal = HelloError(
                    f"{self.description}: {exc}",
                    hint="update the bridge or dpc so both speak the same protocol",
                )
                return None
            self._invalid(str(exc))
            return None
        self.stats.parse_s += time.perf_counter() - t0
        self.stats.parsed_lines += 1
        if isinstance(msg, Frame):
            msg.received = received
        elif isinstance(msg, Hello):
            self.hello = msg
        elif isinstance(msg, Other):
            pass
        return msg

    def _invalid(self, reason: str) -> None:
        self.stats.invalid_lines += 1
        self.stats.last_problem = f"line {self._line_no}: {reason}"
        now = time.monotonic()
        if now - self._last_warn > 1.0:  # at most one warning a second
            self._last_warn = now
            self.log.warning(
                "ctrack: dropped a line from %s: %s", self.description, self.stats.last_problem
            )
