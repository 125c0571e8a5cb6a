"""The controller side of the command channel, for the emulators: what the RAPID
socket server (``abb_egm``) or the KRL program behind EKI (``kuka_rsi``) does with each
command, run on the simulated arm of :mod:`dpc_sim.robot` (serialised with
:func:`dpc_sim.sharing.serialise_robot`, so a move sleeps with the cell lock free and
the real-time channel keeps its cycle).

The emulator gives the correction mode (:class:`TrackHooks`): entering and leaving it
(``EGMActPose``/``EGMRunPose``, ``RSI_ON``/``RSI_MOVECORR``) and the controller's state.
"""

from __future__ import annotations

import contextlib
import logging
import socket
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from dpc.devices import JogTarget
from dpc.errors import DeviceError
from dpc.net import is_loopback
from dpc.spatial import invert, matrix_to_wpr

from . import protocol as P


@dataclass
class TrackHooks:
    """The emulator's correction mode: ``start()``/``stop()`` raise DeviceError to
    refuse; ``status()`` → (state, message); ``stopped()`` → the message of a robot
    stop (an error on the pendant), or None."""

    start: Callable[[], None]
    stop: Callable[[], None]
    status: Callable[[], tuple[str, str]]
    stopped: Callable[[], str | None]


class ProgramServer:
    """One connection at a time on a loopback address; every request answered by one
    reply once it is done (a move: at its FINE point)."""

    def __init__(
        self,
        robot: Any,
        *,
        hooks: TrackHooks,
        controller_id: str,
        host: str = "127.0.0.1",
        port: int = 0,
        stop: threading.Event | None = None,
        log: logging.Logger | None = None,
    ) -> None:
        if not is_loopback(host):
            from dpc.errors import ConfigError

            raise ConfigError(
                f"the emulator binds loopback addresses only, not {host!r}", hint="use 127.0.0.1"
            )
        self.robot = robot
        self.hooks = hooks
        self.controller_id = controller_id
        self.host, self.port = host, int(port)
        self._stop = stop or threading.Event()
        self.log = log or logging.getLogger("dpc.robotlink.server")
        self._srv: socket.socket | None = None
        self._conn: socket.socket | None = None
        self._thread: threading.Thread | None = None
        self.connections = 0
        self.requests = 0
        self.bad_lines = 0
        self.last_activity = time.monotonic()
        self.extra: dict[str, Callable[[tuple[str, ...]], tuple[Any, ...]]] = {}
        """More commands of the emulated program (name → handler of the arguments)."""

    def start(self) -> ProgramServer:
        srv = socket.socket(socket.AF_INET6 if ":" in self.host else socket.AF_INET)
        try:
            srv.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
            srv.bind((self.host, self.port))
            srv.listen(1)
            srv.settimeout(0.05)
        except OSError as exc:
            srv.close()
            raise DeviceError(
                f"emulator: cannot listen on {self.host}:{self.port}: {exc}"
            ) from None
        self._srv = srv
        self.port = srv.getsockname()[1]
        self._thread = threading.Thread(target=self._serve, name="emulator-program", daemon=True)
        self._thread.start()
        return self

    def stop(self) -> None:
        self._stop.set()
        if self._thread is not None and self._thread is not threading.current_thread():
            self._thread.join(5.0)
        for s in (self._conn, self._srv):
            if s is not None:
                with contextlib.suppress(OSError):
                    s.close()

    def _serve(self) -> None:
        assert self._srv is not None
        while not self._stop.is_set():
            try:
                conn, _ = self._srv.accept()
            except TimeoutError:
                continue
            except OSError:
                return
            self.connections += 1
            self._conn = conn
            try:
                self._session(conn)
            except Exception:  # the program keeps serving; the client sees the link fail
                self.log.exception("emulated controller program failed")
            finally:
                with contextlib.suppress(OSError):
                    conn.close()
                self._conn = None
                self.last_activity = time.monotonic()

    def _session(self, conn: socket.socket) -> None:
        conn.settimeout(0.05)
        buf = bytearray()
        while not self._stop.is_set():
            try:
                chunk = conn.recv(4096)
            except TimeoutError:
                continue
            if not chunk:
                return
            buf += chunk
            while b"\n" in buf:
                line, _, rest = bytes(buf).partition(b"\n")
                buf = bytearray(rest)
                try:
                    req = P.decode_request(line)
                except P.LinkProtocolError as exc:
                    self.bad_lines += 1
                    conn.sendall(P.encode_reply(0, False, [str(exc)], code=1))
                    return  # the stream cannot be trusted: close, as the programs do
                self.requests += 1
                self.last_activity = time.monotonic()
                conn.sendall(self._execute(req))
                if req.command == "BYE":
                    return
            if len(buf) > P.MAX_LINE:
                self.bad_lines += 1
                conn.sendall(P.encode_reply(0, False, ["line too long"], code=1))
                return

    def _execute(self, req: P.Request) -> bytes:
        try:
            fields = self._run(req)
        except P.LinkProtocolError as exc:
            return P.encode_reply(req.seq, False, [str(exc)], code=1)
        except DeviceError as exc:
            stopped = self.hooks.stopped()
            if stopped:
                return P.encode_reply(req.seq, False, [stopped], code=5)
            text = exc.message if hasattr(exc, "message") else str(exc)
            code = 4 if "reach" in text.lower() else 3
            return P.encode_reply(req.seq, False, [text], code=code)
        return P.encode_reply(req.seq, True, fields)

    def _run(self, req: P.Request) -> tuple[Any, ...]:
        a, robot = req.args, self.robot
        cmd = req.command
        if cmd == "HELLO":
            return (P.VERSION, self.controller_id)
        if cmd == "BYE":
            return ()
        if cmd == "STATUS":
            state, message = self.hooks.status()
            return (state, *(message.split() or ["-"]))
        stopped = self.hooks.stopped()
        if stopped and cmd not in ("POSE",):
            raise DeviceError(stopped)
        if cmd == "POSE":
            kind = a[0] if a else "TOOL"
            tool = robot.pose()
            if kind == "TOOL":
                return P.pose_args(tool)
            flange = robot.flange_pose()
            if kind == "FLANGE":
                return P.pose_args(flange)
            if kind == "TCP":
                return P.pose_args(invert(flange) @ tool)
            raise P.LinkProtocolError(f"POSE {kind[:16]}: expected TOOL, FLANGE or TCP")
        if cmd == "MOVE_TO":
            robot.move_to(P.pose_from_args(a))
        elif cmd == "MOVE_TOOL":
            robot.move_tool(P.pose_from_args(a))
        elif cmd == "SET_TCP":
            robot.set_tcp(P.pose_from_args(a))
        elif cmd == "JOG":
            robot.jog(_jog_target(a))
        elif cmd == "TRACK_START":
            self.hooks.start()
        elif cmd == "TRACK_STOP":
            self.hooks.stop()
        elif cmd in self.extra:
            return tuple(self.extra[cmd](a))
        else:
            raise DeviceError(f"{cmd}: not offered by this program")
        return ()


def _jog_target(a: tuple[str, ...]) -> JogTarget:
    if a and a[0] == "TIP":
        T = P.pose_from_args(a[1:])
        return JogTarget(
            kind="tip_on_point",
            description="touch the point with the tool tip",
            point_uframe=tuple(float(v) for v in T[:3, 3]),
            wpr_deg=matrix_to_wpr(T[:3, :3]),
        )
    if len(a) == 4 and a[0] == "APPROACH":
        return JogTarget(
            kind="hole_approach",
            description=f"the tool over hole {a[3]} of {a[2]}",
            part=a[2],
            hole=a[3],
            standoff_mm=P.number(a[1]),
        )
    raise P.LinkProtocolError("JOG TIP X Y Z A B C | JOG APPROACH standoff part hole")
