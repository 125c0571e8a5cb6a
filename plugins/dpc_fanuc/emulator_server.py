"""The server side of the Fanuc emulator (the KAREL program ``DPCSRV``): one
connection at a time, packet framing, HELLO first and sequence numbers, the
watchdog, each command dispatched to the controller and answered by one status.

:class:`KarelServer` is a part of :class:`dpc_fanuc.emulator.FanucDpmEmulator`,
whose ``__init__`` sets the state it uses (and whose controller part,
:class:`dpc_fanuc.emulator_dpm.DpmController`, answers the commands).
"""

from __future__ import annotations

import contextlib
import logging
import socket
import threading
import time
from collections import deque
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from dpc.records import Correction
from dpc.spatial import pose_from_xyzwpr, xyzwpr_from_pose
from dpc_fanuc import protocol as P
from dpc_fanuc.emulator_faults import ArmedFault, damage_status

log = logging.getLogger("dpc.fanuc.emulator")

SHORT_PACKET_TIMEOUT_S = 0.1
"""A partial command packet older than this is a fatal LENGTH error."""


@dataclass
class Session:
    """One PC connection: its socket, sequence numbers, watchdog and receive buffer."""

    conn: socket.socket
    ident: int
    watchdog_s: float
    last_rx: float
    hello: bool = False
    cmd_seq: int = 0
    status_seq: int = 0
    offsets: int = 0
    commands: int = 0
    buffer: bytearray = field(default_factory=bytearray)
    partial_since: float | None = None
    closed: bool = False


@dataclass(frozen=True)
class RxRecord:
    """A packet the server received: monotonic time, connection, type name, seq."""

    t: float
    conn: int
    type: str
    seq: int


class KarelServer:
    """The server loop and the protocol (see the module docstring)."""

    # state, set by FanucDpmEmulator.__init__
    robot: Any
    itp_s: float
    max_offset_mm: float
    max_offset_deg: float
    idle_timeout_s: float | None
    max_runtime_s: float | None
    default_watchdog_s: float
    ini_ofs: Correction | None
    rx_log: deque[RxRecord]
    rejections: deque[tuple[float, str, int]]
    events: deque[tuple[float, str]]
    connections: int
    _lock: Any
    _stop: threading.Event
    _rng: np.random.Generator
    _queue: deque[np.ndarray]
    _busy: bool
    _alarm: tuple[str, int] | None
    _path: Any
    _do: int
    _server: socket.socket | None
    _session: Session | None
    _started_at: float
    _last_activity: float

    def _serve(self) -> None:
        assert self._server is not None
        try:
            while not self._stop.is_set():
                now = time.monotonic()
                if self.max_runtime_s is not None and now - self._started_at > self.max_runtime_s:
                    self.events.append((now, "max runtime reached"))
                    break
                if (
                    self.idle_timeout_s is not None
                    and now - self._last_activity > self.idle_timeout_s
                ):
                    self.events.append((now, "idle timeout"))
                    break
                try:
                    conn, _ = self._server.accept()
                except TimeoutError:
                    continue
                except OSError:
                    break
                self._handle(conn)
                self._last_activity = time.monotonic()
        finally:
            self._stop.set()

    def _close_session(self) -> None:
        s = self._session
        if s is not None and not s.closed:
            s.closed = True
            with contextlib.suppress(OSError):
                s.conn.shutdown(socket.SHUT_RDWR)
            with contextlib.suppress(OSError):
                s.conn.close()

    def _handle(self, conn: socket.socket) -> None:
        conn.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        conn.settimeout(0.005)
        self.connections += 1
        s = Session(conn, self.connections, self.default_watchdog_s, time.monotonic())
        self._session = s
        last_loop = time.monotonic()
        try:
            while not self._stop.is_set() and not s.closed:
                try:
                    data = conn.recv(4096)
                except TimeoutError:
                    data = None
                except OSError:
                    break
                now = time.monotonic()
                self._last_activity = now
                gap = now - last_loop
                last_loop = now
                if gap > 0.05:  # this thread was not running: the watchdog counts running time only
                    s.last_rx += gap
                    if s.partial_since is not None:
                        s.partial_since += gap
                if data is None:
                    if now - s.last_rx > s.watchdog_s:
                        self._watchdog(s)
                        break
                    if (
                        s.partial_since is not None
                        and now - s.partial_since > SHORT_PACKET_TIMEOUT_S
                    ):
                        n = len(s.buffer)
                        self._fatal(
                            s,
                            P.ProtocolError(
                                P.ErrorCode.LENGTH,
                                f"short packet: {n} of {P.COMMAND_SIZE} bytes",
                                detail=P.COMMAND_SIZE,
                                fatal=True,
                            ),
                        )
                        break
                    continue
                if not data:
                    break  # the PC closed
                s.last_rx = now
                s.buffer += data
                self._drain(s)
        finally:
            with self._lock:  # the KAREL server zeroes $INI_OFS and its queue on disconnect
                self._queue.clear()
                self.ini_ofs = None
                # and stops a path in modal DPM on the path: no uncorrected motion on
                self._stop_path_locked("the link to the PC was lost")
            self._close_session()

    def _drain(self, s: Session) -> None:
        while not s.closed and len(s.buffer) >= P.HEADER_SIZE:
            try:
                P.check_header(bytes(s.buffer[: P.HEADER_SIZE]), P.COMMAND_MAGIC, P.COMMAND_SIZE)
            except P.ProtocolError as exc:
                self._fatal(s, exc)
                return
            if len(s.buffer) < P.COMMAND_SIZE:
                break
            packet = bytes(s.buffer[: P.COMMAND_SIZE])
            del s.buffer[: P.COMMAND_SIZE]
            try:
                self._process(s, packet)
            except Exception:  # never die on a packet: answer FATAL and drop this link
                log.exception("emulator: failed to process a packet")
                self._fatal(s, P.ProtocolError(P.ErrorCode.FAILED, "internal error", fatal=True))
        s.partial_since = (s.partial_since or time.monotonic()) if s.buffer else None

    def _watchdog(self, s: Session) -> None:
        with self._lock:
            self._queue.clear()
            self.ini_ofs = None
        self.events.append(
            (time.monotonic(), f"watchdog: no packet for {s.watchdog_s * 1e3:.0f} ms")
        )
        log.warning(
            "emulator watchdog: no packet for %.0f ms; offsets discarded, link closed",
            s.watchdog_s * 1e3,
        )
        self._send_status(s, P.StatusType.FATAL, 0, reject=(P.ErrorCode.WATCHDOG, 0))

    def _fatal(self, s: Session, exc: P.ProtocolError) -> None:
        self.rejections.append((time.monotonic(), exc.code.name, exc.detail))
        log.warning("emulator: rejected a packet: %s; closing the link", exc.message)
        self._send_status(s, P.StatusType.FATAL, exc.seq, reject=(exc.code, exc.detail))
        self._close_session()

    def _process(self, s: Session, packet: bytes) -> None:
        ptype = int.from_bytes(packet[6:8], "big")
        seq = int.from_bytes(packet[12:16], "big")
        try:
            cmd = P.decode_command(packet)
            error = None
        except P.ProtocolError as exc:
            if exc.fatal:
                self._fatal(s, exc)
                return
            cmd, error = None, exc
        ctype = P.CommandType(ptype)
        self.rx_log.append(RxRecord(time.monotonic(), s.ident, ctype.name, seq))
        # sequence: HELLO first, then +1 for every command
        if not s.hello:
            if ctype != P.CommandType.HELLO:
                self._fatal(
                    s, P.ProtocolError(P.ErrorCode.NO_HELLO, "first packet is not HELLO", seq=seq)
                )
                return
        elif seq != (s.cmd_seq + 1) & 0xFFFFFFFF:
            self._fatal(
                s,
                P.ProtocolError(
                    P.ErrorCode.SEQUENCE,
                    f"sequence gap: expected {s.cmd_seq + 1}, got {seq}",
                    detail=s.cmd_seq + 1,
                    seq=seq,
                ),
            )
            return
        s.cmd_seq = seq
        if error is not None:
            self.rejections.append((time.monotonic(), error.code.name, error.detail))
            self._send_status(s, P.reply_type(ctype), seq, reject=(error.code, error.detail))
            return
        assert cmd is not None
        s.commands += 1
        if ctype == P.CommandType.OFFSET:
            s.offsets += 1
        fault = self._take_fault(s, ctype)
        if fault is not None:
            kind = fault.spec.kind
            if kind == "drop":
                self._close_session()
                return
            if kind == "stall":
                if self._stop.wait(fault.spec.duration_s):
                    return
            if kind == "alarm":
                self.post_alarm(fault.spec.alarm)
        self._dispatch(s, cmd, fault)

    def _dispatch(self, s: Session, cmd: P.Command, fault: ArmedFault | None) -> None:
        T = P.CommandType
        reject: tuple[int, int] | None = None
        pose_kind = P.PoseKind.TOOL
        limits = None
        close_after = False
        with self._lock:
            moving_ok = not self._busy and self._alarm is None and self._path is None
            if cmd.type == T.HELLO:
                s.hello = True
                s.watchdog_s = (
                    min(max(cmd.arg0, 10), 60_000) / 1000.0 if cmd.arg0 > 0 else s.watchdog_s
                )
                rc = self.robot.config
                limits = P.limits_block(
                    self.max_offset_mm,
                    self.max_offset_deg,
                    rc.max_mm_per_itp,
                    rc.max_deg_per_itp,
                    self.itp_s,
                    P.FEATURE_PATH,
                )
            elif cmd.type == T.GET_STATUS:
                if cmd.arg0 not in P.PoseKind._value2member_map_:
                    reject = (P.ErrorCode.BAD_FIELD, 16)
                else:
                    pose_kind = P.PoseKind(cmd.arg0)
            elif cmd.type == T.OFFSET:
                reject = self._offset(cmd)
            elif cmd.type == T.START_TRACKING:
                if not moving_ok or self.robot.tracking:
                    reject = self._refusal()
                else:
                    point = (
                        None
                        if cmd.flags & P.CommandFlag.AT_CURRENT
                        else pose_from_xyzwpr(cmd.values)
                    )
                    backoff = cmd.arg1 / 1000.0
                    if backoff < 0 or backoff > 50:
                        reject = (P.ErrorCode.BAD_FIELD, 20)
                    else:
                        self._run_program(lambda: self._track_routine(point, backoff))
            elif cmd.type == T.STOP_TRACKING:
                reject = self._sync(bool(cmd.flags & P.CommandFlag.FORCE))
            elif cmd.type in (T.MOVE_TO, T.MOVE_TOOL, T.SET_TCP, T.JOG):
                if not moving_ok or self.robot.tracking:
                    reject = self._refusal()
                else:
                    job = self._motion(cmd)
                    if isinstance(job, tuple):
                        reject = job
                    else:
                        self._run_program(job)
            elif cmd.type == T.IO_WRITE:
                if not 2 <= cmd.arg0 <= 16 or cmd.arg1 not in (0, 1):
                    reject = (P.ErrorCode.BAD_FIELD, 16 if not 2 <= cmd.arg0 <= 16 else 20)
                elif cmd.arg1:
                    self._do |= 1 << (cmd.arg0 - 1)
                else:
                    self._do &= ~(1 << (cmd.arg0 - 1))
            elif cmd.type in (T.PATH_POINT, T.PATH_RUN):
                if not moving_ok or self.robot.tracking:
                    reject = self._refusal()
                elif cmd.type == T.PATH_POINT:
                    reject = self._path_point(cmd)
                else:
                    reject = self._path_run(cmd)
            elif cmd.type == T.PATH_END:
                reject = self._path_end(bool(cmd.flags & P.CommandFlag.FORCE))
            elif cmd.type == T.CHECK_POSE:
                reject = self._check_pose(cmd)
            elif cmd.type == T.RESET:
                if self._alarm is not None:
                    self.events.append((time.monotonic(), f"reset {self.alarm}"))
                self._alarm = None
            elif cmd.type == T.BYE:
                close_after = True
        if reject is not None:
            self.rejections.append((time.monotonic(), P.ErrorCode(reject[0]).name, reject[1]))
        self._send_status(
            s,
            P.reply_type(cmd.type),
            cmd.seq,
            reject=reject,
            pose_kind=pose_kind,
            limits=limits,
            fault=fault,
        )
        if close_after:
            self._close_session()

    def _snapshot(self, pose_kind: P.PoseKind) -> dict[str, Any]:
        robot = self.robot
        tracking = bool(robot.tracking) and not robot.closed
        pose: tuple[float, ...] | None
        if robot.closed:
            pose, pending = None, P.ZERO6
        else:
            if pose_kind == P.PoseKind.TOOL:
                T = robot.pose()
            elif pose_kind == P.PoseKind.FLANGE:
                T = robot.flange_pose()
            else:
                T = robot.tcp
            pose = tuple(float(v) for v in xyzwpr_from_pose(T))
            pending = self._pending6()
        state = P.State.NONE
        if tracking:
            state |= P.State.TRACKING
        if any(pending):
            state |= P.State.PENDING
        if self._busy or (self._path is not None and not robot.closed and robot.path_running()):
            state |= P.State.BUSY
        if self._path is not None:
            state |= P.State.PATH
        io = (1 if tracking else 0) | self._do
        return {"pose": pose, "pending": pending, "state": state, "io": io}

    def _send_status(
        self,
        s: Session,
        stype: P.StatusType,
        ack: int,
        *,
        reject: tuple[int, int] | None = None,
        pose_kind: P.PoseKind = P.PoseKind.TOOL,
        limits: tuple[float, ...] | None = None,
        fault: ArmedFault | None = None,
    ) -> None:
        if s.closed:
            return
        with self._lock:
            snap = self._snapshot(pose_kind)
            alarm = self._alarm
            path_ms = self.path_time_ms()
        state = snap["state"]
        facility, code, detail = "", 0, 0 if path_ms is None else path_ms
        if reject is not None or stype == P.StatusType.FATAL:
            state |= P.State.REJECTED
            facility, code, detail = (
                P.DPC_FACILITY,
                int(reject[0]) if reject else 0,
                reject[1] if reject else 0,
            )
        if alarm is not None:
            state |= P.State.ALARM
            facility, code = alarm
            detail = int(reject[0]) if reject else 0
        s.status_seq += 1
        kind = fault.spec.kind if fault is not None else None
        if kind == "seq_gap":
            s.status_seq += 1
        st = P.Status(
            stype,
            s.status_seq,
            ack,
            int(state),
            snap["io"],
            snap["pose"],
            limits if limits is not None else snap["pending"],
            int(pose_kind),
            facility,
            code,
            detail,
        )
        data = damage_status(P.encode_status(st), kind, self._rng)
        try:
            s.conn.sendall(data)
        except OSError:
            self._close_session()
            return
        if kind == "short" and fault is not None:
            self._stop.wait(fault.spec.duration_s)
            self._close_session()
