"""The ``udp_tracker``: a :class:`dpc.devices.Tracker` reading ART DTrack ASCII
output from UDP datagrams.

- :meth:`UdpTracker.connect` binds the socket and starts a receiver thread. The
  thread stamps each datagram with the job clock the moment it takes it off the
  socket, parses it (:func:`dpc_udp_tracker.dtrack.parse_datagram`) and keeps the
  newest valid one; a malformed datagram is counted and skipped with its reason.
- :meth:`UdpTracker.read` returns the newest datagram not returned before as a
  :class:`dpc.records.Measurement`: ``poses`` holds the configured bodies that are
  tracked, valid and of sufficient quality (``model2sensor``, mm); ``received`` is
  the receive time and ``timestamp`` the receive time minus ``latency_s`` (DTrack's
  own ``ts`` is on the tracker's clock, so it is used only for the rate estimate).
  A datagram older than ``max_age_s`` when read describes the past and is not used;
  no usable datagram within ``timeout_s`` raises :class:`dpc.errors.TrackingLost`
  saying what is known.
- Datagrams whose frame counter goes back a little (≤ 1000 frames) arrived out of
  order and are dropped; a counter that goes back further is a restart of DTrack.
"""

from __future__ import annotations

import logging
import socket
import threading
import time
from collections import deque
from dataclasses import dataclass, field
from typing import Any

from dpc.clock import Clock
from dpc.errors import DeviceError, TrackingLost
from dpc.records import Measurement

from .config import UdpTrackerConfig
from .dtrack import Datagram, Limits, MalformedDatagram, parse_datagram

REORDER_WINDOW = 1000
"""A frame counter this many frames (or fewer) behind the newest is a late datagram;
further behind, DTrack was restarted."""

_DAY_S = 86400.0


@dataclass
class TrackerStats:
    """What the tracker received. Rates are over the last 64 frames."""

    datagrams: int = 0
    """datagrams received (valid or not)"""
    frames: int = 0
    """datagrams parsed and accepted"""
    malformed: int = 0
    """datagrams skipped as not DTrack output"""
    last_malformed: str | None = None
    """the reason the last malformed datagram was skipped"""
    invalid_bodies: int = 0
    """configured bodies whose pose was refused (NaN, not a rotation, out of range, …)"""
    ignored_bodies: int = 0
    """body entries with an id not in ``bodies``"""
    out_of_order: int = 0
    """datagrams dropped because their frame counter did not increase"""
    restarts: int = 0
    """frame counter went far back: DTrack restarted"""
    frames_lost: int = 0
    """gaps in the frame counter (with an output divisor n, n − 1 per datagram)"""
    late: int = 0
    """datagrams older than ``max_age_s`` when read: not used"""
    superseded: int = 0
    """datagrams replaced by a newer one before a read took them"""
    parse_s: float = 0.0
    """total time spent parsing (s)"""
    _device_t: deque[float] = field(default_factory=lambda: deque(maxlen=64), repr=False)
    _receive_t: deque[float] = field(default_factory=lambda: deque(maxlen=64), repr=False)

    @property
    def rate_hz(self) -> float | None:
        """Measured frame rate (Hz): from DTrack's ``ts`` when the datagrams carry it,
        else from the receive times."""
        for times in (self._device_t, self._receive_t):
            if len(times) >= 2 and times[-1] > times[0]:
                return (len(times) - 1) / (times[-1] - times[0])
        return None

    @property
    def parse_us(self) -> float | None:
        """Mean parse time per datagram (µs)."""
        n = self.frames + self.malformed
        return 1e6 * self.parse_s / n if n else None

    def as_dict(self) -> dict[str, Any]:
        out = {k: v for k, v in self.__dict__.items() if not k.startswith("_")}
        out["rate_hz"] = self.rate_hz
        out["parse_us"] = self.parse_us
        return out


@dataclass(frozen=True, slots=True)
class _Frame:
    seq: int
    received: float
    datagram: Datagram


class UdpTracker:
    """DTrack ASCII output over UDP; satisfies :class:`dpc.devices.Tracker`."""

    def __init__(
        self, config: UdpTrackerConfig, clock: Clock, *, log: logging.Logger | None = None
    ) -> None:
        self.config = config
        self.clock = clock
        self.rate_hz = float(config.rate_hz)
        self.stats = TrackerStats()
        self.log = log or logging.getLogger("dpc.udp_tracker")
        self.limits = Limits(config.max_range_mm, config.orthonormal_tol)
        self.port: int | None = None
        """The bound port (the configured one, or the one the system chose for port 0)."""
        self.last_frame: Datagram | None = None
        """The datagram behind the last measurement :meth:`read` returned."""
        self._names = dict(config.bodies)
        self._sock: socket.socket | None = None
        self._thread: threading.Thread | None = None
        self._stop = threading.Event()
        self._cond = threading.Condition()
        self._latest: _Frame | None = None
        self._seq = 0
        self._returned = 0
        self._last_rx: float | None = None
        self._last_fr: int | None = None
        self._last_ts: float | None = None
        self._ts_offset = 0.0
        self._failure: str | None = None
        self._warned_ids: set[int] = set()
        self._last_warn = -1e9

    # -- Tracker ----------------------------------------------------------------------

    @property
    def address(self) -> str:
        return f"{self.config.host}:{self.port if self.port is not None else self.config.port}"

    def connect(self) -> None:
        """Bind the UDP socket and start receiving; DeviceError if the address cannot
        be bound. A second call is a no-op."""
        if self._sock is not None:
            return
        host = self.config.host
        family = socket.AF_INET6 if ":" in host else socket.AF_INET
        sock = socket.socket(family, socket.SOCK_DGRAM)
        try:
            if self.config.receive_buffer_bytes:
                sock.setsockopt(
                    socket.SOL_SOCKET, socket.SO_RCVBUF, self.config.receive_buffer_bytes
                )
            sock.bind((host, self.config.port))
        except OSError as exc:
            sock.close()
            raise DeviceError(
                f"UDP tracker: cannot receive on {host}:{self.config.port}: {exc}",
                hint="another program (or a second tracker) may use the port, or the address is "
                "not one of this computer's; match DTrack's output settings (host, port)",
            ) from None
        sock.settimeout(0.1)  # the receiver thread checks for close() this often
        self._sock = sock
        self.port = sock.getsockname()[1]
        self._stop.clear()
        self._failure = None
        self._thread = threading.Thread(
            target=self._receive_loop, args=(sock,), name=f"udp-tracker:{self.port}", daemon=True
        )
        self._thread.start()
        self.log.info("udp_tracker: receiving DTrack output on %s", self.address)

    def read(self, timeout_s: float) -> Measurement:
        """The newest datagram not returned before, as a Measurement; waits for one
        up to ``timeout_s`` (s) and then raises :class:`TrackingLost`."""
        if self._sock is None:
            self.connect()
        deadline = self.clock.now() + timeout_s
        with self._cond:
            while True:
                now = self.clock.now()
                frame = self._latest
                if frame is not None and frame.seq > self._returned:
                    self._returned = frame.seq
                    age = now - frame.received
                    if age <= self.config.max_age_s:
                        self.last_frame = frame.datagram
                        return self._measurement(frame)
                    self.stats.late += 1
                    continue
                if self._failure is not None:
                    raise DeviceError(f"UDP tracker {self.address}: {self._failure}")
                left = deadline - now
                if left <= 0:
                    raise TrackingLost(self._lost_message(timeout_s, now))
                self._cond.wait(left)

    def close(self) -> None:
        """Stop receiving and release the socket; idempotent."""
        self._stop.set()
        thread, self._thread = self._thread, None
        if thread is not None and thread is not threading.current_thread():
            thread.join(2.0)
        sock, self._sock = self._sock, None
        if sock is not None:
            sock.close()
            self.log.info("udp_tracker: closed %s; %s", self.address, _summary(self.stats))

    # -- extras ------------------------------------------------------------------------

    def visibility(self) -> dict[str, str | None]:
        """Per configured model, for the datagram of the last measurement: None if its
        pose was used, else why not. Empty before the first measurement."""
        dg = self.last_frame
        if dg is None:
            return {}
        out: dict[str, str | None] = {}
        for body_id, name in self._names.items():
            out[name] = self._problem(dg, body_id)
        return out

    # -- internals ---------------------------------------------------------------------

    def _problem(self, dg: Datagram, body_id: int) -> str | None:
        if not dg.has_6d:
            return "no 6d line in the datagram (select the 6d output in DTrack)"
        body = dg.bodies.get(body_id)
        if body is None:
            if dg.calibrated is not None and body_id >= dg.calibrated:
                return f"body {body_id} not tracked (DTrack has {dg.calibrated} calibrated bodies)"
            return f"body {body_id} not tracked"
        if body.problem is not None:
            return body.problem
        if body.quality < self.config.min_quality:
            return f"quality {body.quality:g} below min_quality {self.config.min_quality:g}"
        return None

    def _measurement(self, frame: _Frame) -> Measurement:
        dg = frame.datagram
        poses = {}
        for body_id, name in self._names.items():
            body = dg.bodies.get(body_id)
            if body is not None and body.valid and body.quality >= self.config.min_quality:
                poses[name] = body.pose()
        return Measurement(
            timestamp=frame.received - self.config.latency_s, poses=poses, received=frame.received
        )

    def _receive_loop(self, sock: socket.socket) -> None:
        while not self._stop.is_set():
            try:
                data = sock.recv(65536)
            except TimeoutError:
                continue
            except OSError as exc:
                if self._stop.is_set():
                    return
                with self._cond:
                    self._failure = f"receiving failed: {exc}"
                    self._cond.notify_all()
                return
            try:
                self.take(data, self.clock.now())
            except Exception as exc:  # the receiver outlives any datagram (counted, warned)
                with self._cond:
                    self.stats.malformed += 1
                    self.stats.last_malformed = f"{type(exc).__name__}: {exc}"[:200]
                self._warn(f"skipped a datagram that could not be processed: {exc}")

    def take(self, data: bytes, received: float) -> None:
        """Process one datagram received at clock time ``received`` (s). Called by the
        receiver thread; public for tests that feed datagrams directly."""
        t0 = time.perf_counter()
        try:
            dg: Datagram | None = parse_datagram(data, self.limits)
            reason = None
        except MalformedDatagram as exc:
            dg, reason = None, exc.reason
        parse_s = time.perf_counter() - t0
        with self._cond:
            st = self.stats
            st.datagrams += 1
            st.parse_s += parse_s
            self._last_rx = received
            if dg is None:
                st.malformed += 1
                st.last_malformed = reason
                self._warn(f"skipped a malformed datagram: {reason}")
                return
            if not self._in_order(dg):
                return
            st.frames += 1
            st._receive_t.append(received)
            if dg.timestamp_s is not None:
                st._device_t.append(self._unwrap(dg.timestamp_s))
            for body_id, body in dg.bodies.items():
                if body_id not in self._names:
                    st.ignored_bodies += 1
                    if body_id not in self._warned_ids:
                        self._warned_ids.add(body_id)
                        self.log.warning(
                            "udp_tracker: ignoring DTrack body %d (not in bodies: %s)",
                            body_id,
                            sorted(self._names),
                        )
                elif body.problem is not None:
                    st.invalid_bodies += 1
            if self._latest is not None and self._latest.seq > self._returned:
                st.superseded += 1
            self._seq += 1
            self._latest = _Frame(self._seq, received, dg)
            self._cond.notify_all()

    def _in_order(self, dg: Datagram) -> bool:
        fr, last = dg.frame, self._last_fr
        if fr is not None and last is not None:
            if fr <= last:
                if last - fr <= REORDER_WINDOW:
                    self.stats.out_of_order += 1
                    return False
                self.stats.restarts += 1
                self.stats._device_t.clear()
                self._last_ts = None
                self._ts_offset = 0.0
                self.log.warning(
                    "udp_tracker: frame counter went from %d to %d: DTrack restarted", last, fr
                )
            elif fr > last + 1:
                self.stats.frames_lost += fr - last - 1
        if fr is not None:
            self._last_fr = fr
        return True

    def _unwrap(self, ts: float) -> float:
        """DTrack's ``ts`` restarts at midnight UTC: add the days."""
        if self._last_ts is not None and ts < self._last_ts - _DAY_S / 2:
            self._ts_offset += _DAY_S
        self._last_ts = ts
        return ts + self._ts_offset

    def _warn(self, message: str) -> None:
        now = time.monotonic()
        if now - self._last_warn > 1.0:  # at most one warning a second
            self._last_warn = now
            self.log.warning("udp_tracker %s: %s", self.address, message)

    def _lost_message(self, timeout_s: float, now: float) -> str:
        st = self.stats
        parts = [f"UDP tracker {self.address}: no usable datagram within {timeout_s:g} s"]
        if self._last_rx is None:
            parts.append(
                "nothing received since connecting (is DTrack sending to this host and port, "
                "and does a firewall let UDP through?)"
            )
        else:
            parts.append(f"last datagram {now - self._last_rx:.2f} s ago")
        if st.malformed:
            parts.append(f"{st.malformed} malformed (last: {st.last_malformed})")
        if st.late:
            parts.append(f"{st.late} older than max_age_s {self.config.max_age_s:g} s")
        if st.out_of_order:
            parts.append(f"{st.out_of_order} out of order")
        return "; ".join(parts)


def _summary(st: TrackerStats) -> str:
    rate = f"{st.rate_hz:.1f} Hz" if st.rate_hz else "no rate"
    parse = f"{st.parse_us:.0f} µs/datagram" if st.parse_us else "-"
    return (
        f"{st.frames} frames ({rate}, parse {parse}), {st.malformed} malformed, "
        f"{st.invalid_bodies} invalid bodies, {st.out_of_order} out of order, {st.frames_lost} lost, "
        f"{st.late} late"
    )


def make_udp_tracker(config: UdpTrackerConfig, context: Any) -> UdpTracker:
    """Factory of the ``udp_tracker`` (a live stream: refuses a simulated clock)."""
    from dpc.errors import ConfigError

    if getattr(context.clock, "simulated", False):
        raise ConfigError(
            "the udp_tracker receives a live stream in real time, but the recipe's clock is simulated",
            hint="set `clock: real` in the recipe",
        )
    log = getattr(context, "log", None)
    log = log.getChild("udp_tracker") if log is not None else None
    if config.sender is None:
        return UdpTracker(config, context.clock, log=log)
    from .sender import make_loopback_tracker  # demo/tests only: serves the simulated cell

    return make_loopback_tracker(config, context, log=log)
