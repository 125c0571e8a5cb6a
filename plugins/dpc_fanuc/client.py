"""The ``fanuc_dpm`` robot: a :class:`dpc.devices.Robot` talking to the dpc KAREL
server on a Fanuc controller (or to the emulator) over TCP.

Link policy:

- **connect**: ``connect_attempts`` TCP connections with a doubling back-off, each
  followed by the HELLO handshake (protocol version, the controller's limits and ITP).
  A wrong version fails at once, and so does a controller whose offset limits are
  below the client's clamp limits (its offsets would all be refused).
- **one request at a time**: every command waits for its status (``reply_timeout_s``);
  status sequence numbers must follow each other and acknowledge the command. Any
  violation — timeout, closed connection, malformed, short or oversized packet,
  wrong version, sequence gap — *fails the link*: the socket is closed and nothing
  more is sent.
- **heartbeat**: a background thread sends HEARTBEAT when no command went out for
  ``heartbeat_s``; the controller's watchdog (``watchdog_ms``) discards pending
  offsets if the PC goes silent. A stalled controller is thus detected within
  ``heartbeat_s + reply_timeout_s`` even when the job is busy elsewhere.
- **reconnect**: after a failure while idle the next command reconnects (up to
  ``reconnect_attempts``); never during stationary tracking — then the failure is a
  :class:`dpc.errors.DeviceError` and the job step stops with its reason.
- **offsets**: every offset is checked (finite), clamped to ``max_offset_mm`` /
  ``max_offset_deg`` and sent only while tracking, when the last good status is
  younger than ``stale_link_s`` and the tracker data the offset was computed from
  (``apply(correction, measured_at_s)``, the job clock time its frame was taken) is
  younger than ``max_tracker_age_s``.
- **alarms**: a status with the ALARM bit raises :class:`ControllerAlarm` (a
  DeviceError) with the alarm code, e.g. ``DPMO-005``.
- **paths** (:class:`dpc.pathfollow.device.PathFollower`, modal DPM along a path):
  ``start_path`` sends the path's motion statements (``PATH_POINT``,
  :func:`dpc_fanuc.path.points_of`) and ``PATH_RUN``; offsets are then accepted
  until ``end_path``; the schedule's start is taken from the controller's schedule
  time in the answer. A controller whose server lacks the path mode (its HELLO
  answer's feature word) is refused before anything is sent; no reconnection while
  a path runs — the controller stops a path on the path when the link goes.
"""

from __future__ import annotations

import contextlib
import logging
import math
import re
import socket
import threading
import time
from collections import deque
from typing import Any

import numpy as np

from dpc.errors import ConfigError, DeviceError
from dpc.pathfollow.device import PathLimits
from dpc.pathfollow.geometry import TimedPath
from dpc.records import Correction
from dpc.spatial import check_transform, pose_from_xyzwpr, rotation_angle_deg, xyzwpr_from_pose
from dpc_fanuc import protocol as P
from dpc_fanuc.config import FanucDpmConfig
from dpc_fanuc.path import points_of

DEFAULT_MM_PER_ITP = 0.2
DEFAULT_DEG_PER_ITP = 0.05
"""The DPM schedule's per-ITP limits assumed before the HELLO answer gave them
(``dpc validate`` does not connect)."""

_SIGNAL = re.compile(r"^\s*(DO|DI)\s*\[\s*(\d+)\s*\]\s*$", re.IGNORECASE)


class ControllerAlarm(DeviceError):
    """The controller reports an alarm; ``code`` is ``FACI-NNN`` (e.g. ``DPMO-005``)."""

    def __init__(self, code: str, message: str, hint: str | None = None) -> None:
        super().__init__(message, hint)
        self.code = code


class CommandRejected(DeviceError):
    """The controller's server refused a command (``code`` ``DPC-NNN``); nothing was executed."""

    def __init__(self, code: str, message: str, detail: int = 0, hint: str | None = None) -> None:
        super().__init__(message, hint)
        self.code = code
        self.detail = detail


class LinkError(DeviceError):
    """The link to the controller failed (timeout, closed, protocol violation)."""


class _Timeout(Exception):
    def __init__(self, got: int) -> None:
        self.got = got


class _Closed(Exception):
    pass


class _Budget:
    """The time left for an answer, counting only time this process was running: the
    wait goes in slices, and a gap much longer than a slice (the process was
    descheduled, e.g. on a loaded machine) counts as one slice. A controller that
    really stalls is still detected after ``timeout_s``; a late wake-up of this side
    is not mistaken for it."""

    SLICE_S = 0.01
    SLACK_S = 0.03

    def __init__(self, timeout_s: float, start: float) -> None:
        self.left = timeout_s
        self._t = start

    def tick(self) -> float:
        now = time.monotonic()
        dt, self._t = now - self._t, now
        self.left -= dt if dt <= self.SLICE_S + self.SLACK_S else self.SLICE_S
        return self.left


_HINT_LINK = (
    "check the controller (alarms, the DPCSRV task) and the network; the robot holds its position"
)


class FanucDpmRobot:
    """A Fanuc robot with DPM behind the dpc KAREL server (see the module docstring)."""

    def __init__(
        self,
        config: FanucDpmConfig,
        clock: Any,
        *,
        host: str | None = None,
        port: int | None = None,
        emulator: Any = None,
        log: logging.Logger | None = None,
    ) -> None:
        self.config = config
        self.clock = clock
        self.host = host if host is not None else config.host
        self.port = int(port if port is not None else config.port)
        self.emulator = emulator
        """The in-process emulator this robot owns (stopped by :meth:`close`), if any."""
        self.log = log or logging.getLogger("dpc.fanuc")
        self.itp_s = 0.008
        self.limits: P.Limits | None = None
        self._sock: socket.socket | None = None
        self._io = threading.Lock()
        self._seq = 0
        self._status_seq = 0
        self._last_ok = -math.inf
        self._last_tx = -math.inf
        self._failure: str | None = None
        self._closed = False
        self._in_tracking = False
        self._in_path = False
        self._hb_stop = threading.Event()
        self._hb: threading.Thread | None = None
        self.last_status: P.Status | None = None
        self.sent: deque[tuple[float, str, int]] = deque(maxlen=100_000)
        """(monotonic time, command type, seq) of every command sent."""
        self.last_offset: Correction | None = None
        self.last_measured_at_s: float | None = None
        """The job clock time of the tracker data behind the last offset sent (None: not given)."""
        """The last offset sent (after clamping)."""
        self.clamped = 0
        self.reconnects = 0
        self.failures: list[str] = []

    def emulates_cell_arm(self) -> bool:
        """An in-process emulator (``emulator:`` in the config) simulates the arm in the
        job's cell (:class:`dpc_sim.virtual_cell.EmulatedCellArm`)."""
        return self.emulator is not None or self.config.emulator is not None

    # -- link --------------------------------------------------------------------------

    def connect(self) -> None:
        """Connect and handshake (``connect_attempts`` tries); start the heartbeat."""
        if self._closed:
            raise DeviceError("fanuc_dpm: connect() after close()")
        with self._io:
            if self._sock is None or self._failure is not None:
                self._open(self.config.connect_attempts)
        if self._hb is None:
            self._hb = threading.Thread(
                target=self._heartbeat, name="fanuc-dpm-heartbeat", daemon=True
            )
            self._hb.start()

    def close(self) -> None:
        """Say BYE, close the socket, stop the heartbeat (and an owned emulator); idempotent.
        The robot is left where it is (in stationary tracking it keeps waiting)."""
        if self._closed:
            return
        self._closed = True
        self._hb_stop.set()
        if self._hb is not None and self._hb is not threading.current_thread():
            self._hb.join(2.0)
        with self._io:
            if self._sock is not None and self._failure is None:
                with contextlib.suppress(Exception):
                    self._exchange(
                        P.Command(P.CommandType.BYE, self._seq + 1),
                        P.CommandType.BYE,
                        self.config.reply_timeout_s,
                    )
            self._drop_socket()
        if self.emulator is not None:
            self.emulator.stop()

    @property
    def link_ok(self) -> bool:
        return self._sock is not None and self._failure is None

    def _drop_socket(self) -> None:
        if self._sock is not None:
            with contextlib.suppress(OSError):
                self._sock.shutdown(socket.SHUT_RDWR)
            with contextlib.suppress(OSError):
                self._sock.close()
            self._sock = None

    def _fail(self, reason: str) -> LinkError:
        """Mark the link failed (nothing more is sent on it) and return the error to raise."""
        if self._failure is None:
            self._failure = reason
            self.failures.append(reason)
            self.log.error("fanuc_dpm: link failed: %s", reason)
        self._drop_socket()
        return LinkError(f"fanuc_dpm: {reason}", hint=_HINT_LINK)

    def _open(self, attempts: int) -> None:
        last: Exception | None = None
        backoff = self.config.retry_backoff_s
        for attempt in range(attempts):
            if attempt:
                time.sleep(backoff)
                backoff *= 2
            self._drop_socket()
            try:
                sock = socket.create_connection(
                    (self.host, self.port), timeout=self.config.connect_timeout_s
                )
            except OSError as exc:
                last = exc
                continue
            sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
            self._sock = sock
            self._seq = 0
            self._status_seq = 0
            self._failure = None
            try:
                st = self._exchange(
                    P.Command(P.CommandType.HELLO, 1, arg0=self.config.watchdog_ms, arg1=P.VERSION),
                    P.CommandType.HELLO,
                    self.config.connect_timeout_s,
                )
            except P.ProtocolError as exc:
                self._drop_socket()
                if exc.code == P.ErrorCode.VERSION:
                    raise LinkError(
                        f"fanuc_dpm: handshake with {self.host}:{self.port} failed: {exc.message}",
                        hint="install the DPCSRV version matching this dpc",
                    ) from None
                last = exc
                continue
            except (_Timeout, _Closed, OSError, LinkError) as exc:
                self._drop_socket()
                last = exc if not isinstance(exc, _Timeout) else TimeoutError("no HELLO answer")
                continue
            if st.has(P.State.REJECTED) and not st.has(P.State.ALARM):
                self._drop_socket()
                raise LinkError(
                    f"fanuc_dpm: the controller refused the handshake: {st.alarm} "
                    f"{P.describe(st.facility, st.code)} (its version: {st.detail})"
                )
            self._failure = None
            self.limits = P.Limits.from_block(st.pending)
            self.itp_s = self.limits.itp_s
            c = self.config
            if (
                c.max_offset_mm > self.limits.max_offset_mm + 1e-9
                or c.max_offset_deg > self.limits.max_offset_deg + 1e-9
            ):
                self._drop_socket()
                raise ConfigError(
                    f"fanuc_dpm: max_offset_mm {c.max_offset_mm:g} / max_offset_deg {c.max_offset_deg:g} exceed the "
                    f"controller's limits {self.limits.max_offset_mm:g} mm / {self.limits.max_offset_deg:g}°: "
                    "its server would refuse clamped offsets",
                    hint="lower max_offset_mm / max_offset_deg in the robot config",
                )
            if st.has(P.State.TRACKING):
                self.log.warning(
                    "fanuc_dpm: the robot is in stationary tracking from an earlier session"
                )
            if st.has(P.State.ALARM):
                self.log.warning("fanuc_dpm: controller alarm active: %s", st.alarm)
            return
        self._sock = None
        raise LinkError(
            f"fanuc_dpm: cannot connect to {self.host}:{self.port} after {attempts} attempt(s): {last}",
            hint="is the KAREL server DPCSRV running (or `dpc emulate fanuc-dpm --port "
            f"{self.port}`)?",
        )

    def _ensure_link(self) -> None:
        if self._closed:
            raise DeviceError("fanuc_dpm: the robot is closed")
        if self._sock is not None and self._failure is None:
            return
        reason = self._failure or "not connected"
        if self._in_tracking or self._in_path:
            what = "stationary tracking" if self._in_tracking else "a path"
            raise LinkError(f"fanuc_dpm: {reason}; no reconnection during {what}", hint=_HINT_LINK)
        if self.config.reconnect_attempts == 0:
            raise LinkError(f"fanuc_dpm: {reason}", hint=_HINT_LINK)
        self.log.warning("fanuc_dpm: reconnecting after: %s", reason)
        self._open(self.config.reconnect_attempts)
        self.reconnects += 1

    def _recv_exact(self, n: int, budget: _Budget) -> bytes:
        assert self._sock is not None
        buf = bytearray()
        while len(buf) < n:
            self._sock.settimeout(max(0.0, min(budget.left, _Budget.SLICE_S)))
            try:
                chunk = self._sock.recv(n - len(buf))
            except (TimeoutError, BlockingIOError):
                if budget.tick() <= 0:
                    raise _Timeout(len(buf)) from None
                continue
            budget.tick()
            if not chunk:
                raise _Closed()
            buf += chunk
        return bytes(buf)

    def _exchange(self, cmd: P.Command, ctype: P.CommandType, timeout_s: float) -> P.Status:
        """Send one command, read and validate its status (raises _Timeout, _Closed,
        OSError, ProtocolError — the callers turn them into link failures)."""
        assert self._sock is not None
        data = P.encode_command(cmd)
        now = time.monotonic()
        self.sent.append((now, ctype.name, cmd.seq))
        self._sock.sendall(data)
        self._seq = cmd.seq
        self._last_tx = now
        budget = _Budget(timeout_s, now)
        header = self._recv_exact(P.HEADER_SIZE, budget)
        P.check_header(header, P.STATUS_MAGIC, P.STATUS_SIZE)
        try:
            rest = self._recv_exact(P.STATUS_SIZE - P.HEADER_SIZE, budget)
        except _Timeout as exc:
            raise _Timeout(P.HEADER_SIZE + exc.got) from None
        st = P.decode_status(header + rest)
        if st.type == P.StatusType.FATAL:
            if ctype == P.CommandType.HELLO and st.code == P.ErrorCode.VERSION:
                raise P.ProtocolError(
                    P.ErrorCode.VERSION,
                    f"the controller refused protocol version {P.VERSION}; it speaks {st.detail}",
                )
            raise P.ProtocolError(
                P.ErrorCode(st.code)
                if st.code in P.ErrorCode._value2member_map_
                else P.ErrorCode.FAILED,
                f"the controller closed the link: {st.alarm} {P.describe(st.facility, st.code)}"
                f" (detail {st.detail})",
                fatal=True,
            )
        if st.type != P.reply_type(ctype):
            raise P.ProtocolError(
                P.ErrorCode.UNKNOWN_TYPE,
                f"answer of type {st.type.name} to a {ctype.name} command",
                fatal=True,
            )
        if st.seq != (self._status_seq + 1) & 0xFFFFFFFF:
            raise P.ProtocolError(
                P.ErrorCode.SEQUENCE,
                f"status sequence gap: expected {self._status_seq + 1}, got {st.seq}",
                fatal=True,
            )
        if st.ack != cmd.seq:
            raise P.ProtocolError(
                P.ErrorCode.SEQUENCE,
                f"status acknowledges command {st.ack}, expected {cmd.seq}",
                fatal=True,
            )
        self._status_seq = st.seq
        self._last_ok = time.monotonic()
        self.last_status = st
        return st

    def _request(
        self,
        ctype: P.CommandType,
        *,
        flags: int = 0,
        arg0: int = 0,
        arg1: int = 0,
        values: tuple[float, ...] = P.ZERO6,
        text: str = "",
        heartbeat: bool = False,
    ) -> P.Status | None:
        if heartbeat:
            if not self._io.acquire(blocking=False):
                return None
        else:
            self._io.acquire()
        try:
            if heartbeat:
                if self._sock is None or self._failure is not None or self._closed:
                    return None
            else:
                self._ensure_link()
            cmd = P.Command(
                ctype, (self._seq + 1) & 0xFFFFFFFF, flags, arg0, arg1, tuple(values), text
            )  # type: ignore[arg-type]
            P.encode_command(cmd)  # a value that cannot be sent is refused before anything goes out
            if ctype == P.CommandType.OFFSET:
                age = time.monotonic() - self._last_ok
                if age > self.config.stale_link_s:
                    raise self._fail(
                        f"link stale: no status for {age * 1e3:.0f} ms (stale_link_s {self.config.stale_link_s:g} s); "
                        "offset not sent"
                    )
            try:
                return self._exchange(cmd, ctype, self.config.reply_timeout_s)
            except _Timeout as exc:
                what = (
                    "no answer"
                    if exc.got == 0
                    else f"short packet: {exc.got} of {P.STATUS_SIZE} bytes"
                )
                raise self._fail(
                    f"{what} to {ctype.name} within {self.config.reply_timeout_s * 1e3:.0f} ms "
                    "(controller stalled?)"
                ) from None
            except _Closed:
                raise self._fail(
                    f"the controller closed the connection (during {ctype.name})"
                ) from None
            except OSError as exc:
                raise self._fail(f"socket error during {ctype.name}: {exc}") from None
            except P.ProtocolError as exc:
                raise self._fail(f"bad answer to {ctype.name}: {exc.message}") from None
        finally:
            self._io.release()

    def _call(self, ctype: P.CommandType, what: str, **kw: Any) -> P.Status:
        st = self._request(ctype, **kw)
        assert st is not None
        self._check(st, what)
        return st

    def _check(self, st: P.Status, what: str) -> None:
        if st.has(P.State.ALARM):
            code = st.alarm or "?"
            refused = " (command refused)" if st.has(P.State.REJECTED) else ""
            raise ControllerAlarm(
                code,
                f"fanuc_dpm: controller alarm {code}: {P.describe(st.facility, st.code)} — during {what}{refused}",
                hint="clear the cause and press RESET (or call reset())",
            )
        if st.has(P.State.REJECTED):
            code = st.alarm or "DPC-000"
            raise CommandRejected(
                code,
                f"fanuc_dpm: the controller rejected {what}: {code} {P.describe(st.facility, st.code)}"
                + (f" (detail {st.detail})" if st.detail else ""),
                detail=st.detail,
            )

    def _heartbeat(self) -> None:
        period = self.config.heartbeat_s
        while not self._hb_stop.wait(period / 4):
            if time.monotonic() - self._last_tx < period:
                continue
            with contextlib.suppress(DeviceError):
                self._request(P.CommandType.HEARTBEAT, heartbeat=True)

    def _wait_done(self, what: str, timeout_s: float) -> P.Status:
        deadline = time.monotonic() + timeout_s
        while True:
            st = self._call(P.CommandType.GET_STATUS, what)
            if not st.has(P.State.BUSY):
                return st
            if time.monotonic() > deadline:
                raise DeviceError(f"fanuc_dpm: {what} did not finish within {timeout_s:g} s")
            time.sleep(self.config.poll_s)

    # -- Robot Protocol ------------------------------------------------------------------

    def _pose(self, kind: P.PoseKind) -> np.ndarray:
        st = self._call(P.CommandType.GET_STATUS, "a status request", arg0=int(kind))
        if st.pose is None:
            raise DeviceError("fanuc_dpm: the controller reports no valid position (not a number)")
        return pose_from_xyzwpr(st.pose)

    def pose(self) -> np.ndarray:
        """Commanded ``tool2uframe`` including the executed offsets (mm)."""
        return self._pose(P.PoseKind.TOOL)

    def flange_pose(self) -> np.ndarray:
        """Commanded ``flange2uframe`` (mm)."""
        return self._pose(P.PoseKind.FLANGE)

    def tcp(self) -> np.ndarray:
        """The active tool frame ``tool2flange`` (mm)."""
        return self._pose(P.PoseKind.TCP)

    def _motion(self, ctype: P.CommandType, what: str, pose: np.ndarray, timeout_s: float) -> None:
        values = tuple(float(v) for v in xyzwpr_from_pose(check_transform(pose, what)))
        self._call(ctype, what, values=values)
        self._wait_done(what, timeout_s)

    def move_to(self, tool2uframe: np.ndarray) -> None:
        """Joint move (blocking, FINE) to a commanded ``tool2uframe``."""
        self._motion(P.CommandType.MOVE_TO, "move_to", tool2uframe, self.config.move_timeout_s)

    def move_tool(self, offset2tool: np.ndarray) -> None:
        """Linear move (blocking, FINE) by an offset in the tool frame (``Tool_Offset``)."""
        self._motion(P.CommandType.MOVE_TOOL, "move_tool", offset2tool, self.config.move_timeout_s)

    def set_tcp(self, tool2flange: np.ndarray) -> None:
        """Set the active tool frame."""
        self._motion(P.CommandType.SET_TCP, "set_tcp", tool2flange, self.config.move_timeout_s)

    def start_tracking(self) -> None:
        """Run the tracking routine at the current FINE point: back off
        ``track_backoff_mm``, ``Track DPM[1]``, move back, DO[1] on."""
        backoff_um = round(self.config.track_backoff_mm * 1000.0)
        self._call(
            P.CommandType.START_TRACKING,
            "start_tracking",
            flags=int(P.CommandFlag.AT_CURRENT),
            arg1=backoff_um,
        )
        st = self._wait_done("the tracking routine", self.config.move_timeout_s)
        if not st.has(P.State.TRACKING):
            raise DeviceError(
                "fanuc_dpm: the tracking routine ended without stationary tracking (DO[1] off)"
            )
        self._in_tracking = True

    def _check_fresh(self, measured_at_s: float | None) -> None:
        """Refuse an offset computed from tracker data older than ``max_tracker_age_s``
        (``measured_at_s``: the job clock time of its frame; None: unknown, e.g. the
        robot used outside a dpc job)."""
        if measured_at_s is None:
            return
        age = self.clock.now() - float(measured_at_s)
        if not math.isfinite(age):
            raise DeviceError(
                f"fanuc_dpm: the tracker data's time {measured_at_s!r} is not a number; offset not sent"
            )
        if age > self.config.max_tracker_age_s:
            raise DeviceError(
                f"fanuc_dpm: tracker data is {age * 1e3:.0f} ms old (max_tracker_age_s "
                f"{self.config.max_tracker_age_s:g} s); offset not sent"
            )

    def clamp(self, correction: Correction) -> Correction:
        """The correction clamped to ``max_offset_mm`` (position length, direction kept)
        and ``max_offset_deg`` (largest of W, P, R, proportions kept)."""
        v = np.asarray(tuple(correction), dtype=float)
        lin, ang = v[:3], v[3:]
        n = float(np.linalg.norm(lin))
        if n > self.config.max_offset_mm:
            lin = lin * (self.config.max_offset_mm / n)
        m = float(np.max(np.abs(ang)))
        if m > self.config.max_offset_deg:
            ang = ang * (self.config.max_offset_deg / m)
        return Correction.from_array(np.concatenate([lin, ang]))

    def apply(self, correction: Correction, measured_at_s: float | None = None) -> None:
        """Send an incremental uframe offset (clamped; see the module docstring for
        when it is refused instead). ``measured_at_s``: the job clock time (s) of the
        tracker frame the offset was computed from (None: unknown, not gated)."""
        v = np.asarray(tuple(correction), dtype=float)
        if v.shape != (6,) or not np.all(np.isfinite(v)):
            raise DeviceError(
                f"fanuc_dpm: refusing a non-finite offset {tuple(correction)!r}; not sent"
            )
        if not self._in_tracking and not self._in_path:
            raise DeviceError(
                "fanuc_dpm: apply() outside stationary tracking and outside a path; not sent",
                hint="call start_tracking() at the FINE point (or start_path()) first",
            )
        self._check_fresh(measured_at_s)
        clamped = self.clamp(Correction.from_array(v))
        if clamped != Correction.from_array(v):
            self.clamped += 1
            self.log.info(
                "fanuc_dpm: offset clamped to %.3f mm / %.3f°",
                clamped.position_mm,
                clamped.orientation_deg,
            )
        self._call(P.CommandType.OFFSET, "OFFSET", arg0=int(P.Frame.UFRAME), values=tuple(clamped))
        self.last_offset = clamped
        self.last_measured_at_s = measured_at_s

    def pending(self) -> Correction:
        """The offsets queued on the controller and not yet executed (mm, deg)."""
        st = self._call(P.CommandType.GET_STATUS, "a status request")
        return Correction(*st.pending)

    def stop_tracking(self, *, force: bool = False) -> None:
        """The sync signal. Refused (CommandRejected) while offsets are pending unless
        ``force`` (the controller discards them). A no-op when not tracking."""
        if not self._in_tracking:
            return
        flags = int(P.CommandFlag.FORCE) if force else 0
        self._call(P.CommandType.STOP_TRACKING, "the sync signal (stop_tracking)", flags=flags)
        self._in_tracking = False

    def io(self, signal: str) -> bool:
        """``DO[n]`` / ``DI[n]`` (n = 1..16); ``DO[1]``: the robot waits at the tracking point."""
        kind, n = self._signal(signal)
        st = self._call(P.CommandType.GET_STATUS, f"reading {signal}")
        return st.do(n) if kind == "DO" else st.di(n)

    def write_io(self, signal: str, value: bool) -> None:
        """Set a digital output ``DO[n]``, n = 2..16 (DO[1] belongs to the tracking routine)."""
        kind, n = self._signal(signal)
        if kind != "DO":
            raise DeviceError(f"fanuc_dpm: {signal} is an input; only DO[2..16] can be written")
        self._call(P.CommandType.IO_WRITE, f"writing {signal}", arg0=n, arg1=int(bool(value)))

    @staticmethod
    def _signal(signal: str) -> tuple[str, int]:
        m = _SIGNAL.match(signal)
        if not m or not 1 <= int(m.group(2)) <= 16:
            raise DeviceError(
                f"fanuc_dpm: unknown signal {signal!r}", hint="signals are DO[1..16] and DI[1..16]"
            )
        return m.group(1).upper(), int(m.group(2))

    def jog(self, target: Any) -> None:
        """Ask the operator to jog to a teaching target and wait until confirmed on the
        controller (the emulator's operator is exact)."""
        if self.emulator is not None:  # a loopback run: nobody needs to touch anything
            self.log.warning(
                "fanuc_dpm: operator (emulated, nothing to do — the loopback emulator jogs "
                "exactly): %s",
                target.description,
            )
        else:
            self.log.warning("fanuc_dpm: operator: %s", target.description)
        if target.kind == "tip_on_point":
            if target.point_uframe is None:
                raise DeviceError("fanuc_dpm: jog tip_on_point without point_uframe")
            wpr = target.wpr_deg or (0.0, 0.0, 0.0)
            values = (*target.point_uframe, *wpr)
            self._call(
                P.CommandType.JOG,
                "jog",
                arg0=int(P.JogKind.TIP_ON_POINT),
                arg1=1 if target.wpr_deg is not None else 0,
                values=values,
            )
        elif target.kind == "hole_approach":
            text = f"{target.part}/{target.hole}"
            self._call(
                P.CommandType.JOG,
                "jog",
                arg0=int(P.JogKind.HOLE_APPROACH),
                values=(target.standoff_mm, 0.0, 0.0, 0.0, 0.0, 0.0),
                text=text,
            )
        else:
            raise DeviceError(f"fanuc_dpm: unknown jog target kind {target.kind!r}")
        self._wait_done("jog", self.config.jog_timeout_s)

    def reset(self) -> None:
        """Clear the controller's alarm (the pendant's RESET)."""
        self._call(P.CommandType.RESET, "RESET")

    # -- path mode (dpc.pathfollow.device.PathFollower: modal DPM along a path) ------------

    def path_limits(self) -> PathLimits:
        """The path limits: speed, acceleration and the schedule's accumulated limit from
        the config, the per-ITP limits from the controller (before connecting: 0.2 mm,
        0.05°)."""
        c, lim = self.config, self.limits
        return PathLimits(
            max_speed_mm_s=float(c.path_max_speed_mm_s),
            max_accel_mm_s2=float(c.path_max_accel_mm_s2),
            max_mm_per_itp=lim.max_mm_per_itp if lim is not None else DEFAULT_MM_PER_ITP,
            max_deg_per_itp=lim.max_deg_per_itp if lim is not None else DEFAULT_DEG_PER_ITP,
            max_total_mm=float(c.dpm_max_total_mm),
            max_total_deg=float(c.dpm_max_total_deg),
        )

    def _require_path_mode(self) -> None:
        if self.limits is None:
            self.connect()
        assert self.limits is not None
        if not self.limits.path_mode:
            raise DeviceError(
                "fanuc_dpm: the controller's DPCSRV has no path mode (its HELLO answer's "
                "feature word lacks the path bit)",
                hint="install the DPCSRV and DPC_PATH of this dpc version (controller/)",
            )

    def check_path(self, path: TimedPath, samples: np.ndarray) -> None:
        """Ask the controller whether every pose of ``samples`` (commanded ``tool2uframe``,
        N×4×4, mm) is within reach (``CHECK_POSE``); DeviceError naming the first that is
        not. Nothing moves."""
        self._require_path_mode()
        poses = np.asarray(samples, dtype=float)
        for i, pose in enumerate(poses):
            values = tuple(float(v) for v in xyzwpr_from_pose(pose))
            try:
                self._call(P.CommandType.CHECK_POSE, "a reach check", values=values)
            except CommandRejected as exc:
                if exc.code != f"{P.DPC_FACILITY}-{int(P.ErrorCode.UNREACHABLE):03d}":
                    raise
                raise DeviceError(
                    f"fanuc_dpm: path pose {i + 1} of {len(poses)} "
                    f"({', '.join(f'{v:.1f}' for v in values[:3])} mm in uframe) is out of "
                    "the robot's reach (the controller's check)"
                ) from None

    def start_path(self, path: TimedPath) -> float:
        """Send the path's motion statements and run it (non-blocking) with modal DPM
        after its dwell; the robot must stand at its first pose. Returns the job clock
        time of the schedule's start (from the controller's schedule time)."""
        self._require_path_mode()
        try:
            points = points_of(path)
        except ValueError as exc:
            raise DeviceError(f"fanuc_dpm: {exc}") from None
        here = self.pose()
        first = path.pose(0.0)
        off = float(np.linalg.norm(here[:3, 3] - first[:3, 3]))
        turn = rotation_angle_deg(here[:3, :3].T @ first[:3, :3])
        if off > 0.5 or turn > 0.1:
            raise DeviceError(
                f"fanuc_dpm: start_path() {off:.2f} mm / {turn:.2f}° away from the path's first pose",
                hint="move to the path's first pose (FINE) before starting it",
            )
        for i, p in enumerate(points, start=1):
            values = tuple(float(v) for v in xyzwpr_from_pose(p.tool2uframe))
            try:
                self._call(
                    P.CommandType.PATH_POINT,
                    f"path point {i}",
                    arg0=i,
                    arg1=int(p.motion),
                    values=values,
                )
            except CommandRejected as exc:
                if exc.code == f"{P.DPC_FACILITY}-{int(P.ErrorCode.UNREACHABLE):03d}":
                    raise DeviceError(
                        f"fanuc_dpm: path point {i} ({', '.join(f'{v:.1f}' for v in values[:3])} "
                        "mm in uframe) is out of the robot's reach"
                    ) from None
                raise
        prof = path.profile
        t_send = self.clock.now()
        st = self._call(
            P.CommandType.PATH_RUN,
            "PATH_RUN",
            arg0=len(points),
            arg1=round(prof.dwell_s * 1000.0),
            values=(
                float(prof.speed_mm_s),
                float(prof.accel_mm_s2),
                float(path.path.blend_mm),
                0.0,
                0.0,
                0.0,
            ),
        )
        t_recv = self.clock.now()
        if not st.has(P.State.PATH):
            raise DeviceError("fanuc_dpm: PATH_RUN answered without the PATH state")
        self._in_path = True
        return 0.5 * (t_send + t_recv) - st.detail / 1000.0

    def path_running(self) -> bool:
        """True while the controller's path still moves (PATH and BUSY)."""
        if not self._in_path:
            return False
        st = self._call(P.CommandType.GET_STATUS, "a status request")
        return st.has(P.State.PATH) and st.has(P.State.BUSY)

    def end_path(self, *, force: bool = False) -> None:
        """``Track End``: refused (CommandRejected) while the path moves or offsets are
        pending unless ``force`` — the safe stop: the robot holds on the path, queued
        offsets are discarded. After a failed forced stop the path counts as ended (the
        controller stops a path itself when the link goes). No-op without a path."""
        if not self._in_path:
            return
        flags = int(P.CommandFlag.FORCE) if force else 0
        try:
            self._call(P.CommandType.PATH_END, "PATH_END", flags=flags)
        except DeviceError:
            if force:
                self._in_path = False
            raise
        self._in_path = False


class EmulatedFanucDpmRobot(FanucDpmRobot):
    """A ``fanuc_dpm`` robot whose controller is an in-process loopback emulator: also
    the simulated arm's ground truth of a running path
    (:class:`dpc.pathfollow.device.PathGroundTruth`, for reports only)."""

    def uncorrected2tool(self) -> np.ndarray:
        """What the emulator's simulated robot would have done without the path's offsets,
        in the frame of its true tool now (see :meth:`dpc_sim.robot.SimRobot.uncorrected2tool`)."""
        return self.emulator.robot.uncorrected2tool()
