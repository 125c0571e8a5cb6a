"""The controller side of the Fanuc emulator: the ITP task (the DPM consuming the
``$INI_OFS`` mailbox every 8 ms, the KAREL server writing queued offsets into it in
per-ITP pieces), the TP programs (motions, the tracking routine, jogs, the path mode)
and the controller's answers to offset, sync, path and motion commands; alarms.

The path mode (``DPC_PATH.LS``): PATH_POINT fills the path buffer, PATH_RUN rebuilds
the path from it (:func:`dpc_fanuc.path.timed_from_points`) and starts it on the
simulated robot (:meth:`dpc_sim.robot.SimRobot.start_path`: modal DPM, per ITP the
path's pose with the robot's kinematic errors and the arm's dynamics, the executed
offsets at the schedule's per-ITP limits); offsets are accepted while it is on, up to
the schedule's accumulated limit. A lost link, the watchdog or an alarm stops it at
once on the path (the robot holds; queued offsets are discarded).

:class:`DpmController` is a part of :class:`dpc_fanuc.emulator.FanucDpmEmulator`,
whose ``__init__`` sets the state it uses; the methods the server calls run under
the cell lock.
"""

from __future__ import annotations

import logging
import math
import queue
import threading
import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from dpc_sim.sharing import CellLock

from dpc.devices import JogTarget
from dpc.errors import DeviceError
from dpc.records import Correction
from dpc.spatial import invert, make_transform, pose_from_xyzwpr, rotation_angle_deg
from dpc_fanuc import protocol as P
from dpc_fanuc.path import PathPoint, check_sequence, timed_from_points

log = logging.getLogger("dpc.fanuc.emulator")

QUEUE_SIZE = 8
"""Offsets the KAREL server queues before it answers QUEUE_FULL."""


@dataclass
class PathState:
    """A path in modal DPM (DPC_PATH running): when its schedule started (base clock,
    s), when it ends, and the offsets accepted since (their sum, mm / deg) — the
    server refuses one that takes it beyond the schedule's accumulated limit."""

    t0_s: float
    end_s: float
    accepted: np.ndarray = field(default_factory=lambda: np.zeros(6))


class EmulatorStopped(Exception):
    """Raised inside a motion when the emulator stops."""


class StoppableClock:
    """Real time whose sleep (a motion in progress) ends early, raising
    :class:`EmulatorStopped`, when the emulator stops. Put under the cell lock by
    :class:`dpc_sim.sharing.ReleasingClock`, so that a motion's sleep frees the cell."""

    simulated = False

    def __init__(self, base: Any, stop: threading.Event) -> None:
        self._base = base
        self._stop = stop

    def now(self) -> float:
        """The base clock's time (s)."""
        return self._base.now()

    def sleep(self, dt_s: float) -> None:
        """Sleep ``dt_s`` seconds, or raise EmulatorStopped when the emulator stops first."""
        if dt_s > 0 and self._stop.wait(dt_s):
            raise EmulatorStopped()

    def sleep_until(self, t_s: float) -> None:
        """Sleep until base-clock time ``t_s`` (see :meth:`sleep`)."""
        self.sleep(t_s - self.now())


class DpmController:
    """The ITP task, the programs and the controller state (see the module docstring)."""

    # state, set by FanucDpmEmulator.__init__
    robot: Any
    itp_s: float
    max_offset_mm: float
    max_offset_deg: float
    ini_ofs: Correction | None
    itp_times: deque[float]
    itp_overruns: int
    mailbox_writes: int
    mailbox_consumed: int
    consumed: deque[tuple[float, Correction]]
    events: deque[tuple[float, str]]
    _lock: CellLock
    _stop: threading.Event
    _base_clock: Any
    _queue: deque[np.ndarray]
    _busy: bool
    _alarm: tuple[str, int] | None
    _programs: queue.Queue[Callable[[], None]]
    _path_points: dict[int, tuple[int, np.ndarray]]
    _path: PathState | None

    def post_alarm(self, code: str) -> None:
        """Post a controller alarm ``FACI-NNN`` now (as the controller would): the
        tracking routine stops, queued offsets are discarded."""
        with self._lock:
            self._post_alarm_locked(code)

    @property
    def alarm(self) -> str | None:
        return None if self._alarm is None else f"{self._alarm[0]}-{self._alarm[1]:03d}"

    def pending(self) -> Correction:
        with self._lock:
            return Correction(*self._pending6())

    def itp_stats(self) -> dict[str, float]:
        """ITP period statistics (ms) over the recorded ticks."""
        t = np.asarray(self.itp_times, dtype=float)
        if len(t) < 3:
            return {"ticks": float(len(t))}
        periods = np.diff(t) * 1e3
        jitter = np.abs(periods - self.itp_s * 1e3)
        return {
            "ticks": float(len(t)),
            "period_mean_ms": float(periods.mean()),
            "period_p50_ms": float(np.percentile(periods, 50)),
            "period_min_ms": float(periods.min()),
            "period_max_ms": float(periods.max()),
            "jitter_p99_ms": float(np.percentile(jitter, 99)),
            "jitter_max_ms": float(jitter.max()),
            "overruns": float(self.itp_overruns),
        }

    def _itp_loop(self) -> None:
        itp = self.itp_s
        clock = self._base_clock
        k = math.floor(clock.now() / itp) + 1
        while not self._stop.is_set():
            target = k * itp
            # coarse sleep, then a short spin for the last half millisecond
            while True:
                dt = target - clock.now()
                if dt <= 0:
                    break
                if dt > 0.0006:
                    if self._stop.wait(dt - 0.0005):
                        return
                else:
                    time.sleep(0)
            self.itp_times.append(time.monotonic())
            with self._lock:
                try:
                    self._itp_tick()
                except Exception:  # keep the ITP alive; the alarm stops everything that moves
                    log.exception("emulated ITP task failed")
                    self.ini_ofs = None
                    self._queue.clear()
                    self._alarm = (P.DPC_FACILITY, int(P.ErrorCode.FAILED))
            now = clock.now()
            k += 1
            if now > k * itp:  # overran a whole period: skip to the next grid point
                self.itp_overruns += 1
                k = math.floor(now / itp) + 1

    def _itp_tick(self) -> None:
        robot = self.robot
        if robot.closed:
            return
        if not robot.tracking and self._path is None:
            self.ini_ofs = None
            self._queue.clear()
            return
        if self.ini_ofs is not None:  # DPM reads $INI_OFS and zeroes it
            try:
                robot.apply(self.ini_ofs)
            except DeviceError as exc:  # the schedule's accumulated limit: the DPM stops
                log.warning("emulated DPM refused an offset: %s", exc.message)
                self._alarm = (P.DPC_FACILITY, int(P.ErrorCode.LIMIT))
                self._stop_path_locked("DPM refused an offset")
                return
            self.consumed.append((time.monotonic(), self.ini_ofs))
            self.mailbox_consumed += 1
            self.ini_ofs = None
        if self._queue and self.ini_ofs is None:  # the server writes only into a zeroed mailbox
            self.ini_ofs = self._next_chunk()
            self.mailbox_writes += 1

    def _next_chunk(self) -> Correction:
        """The next piece of the oldest queued offset the server writes to $INI_OFS:
        the whole remainder, or a proportional part no longer than the schedule's
        per-ITP limits (0.2 mm, 0.05°), so that the controller never gets more than it
        executes in one ITP and the remainder stays visible as pending."""
        head = self._queue[0]
        lin = float(np.linalg.norm(head[:3]))
        ang = float(np.linalg.norm(head[3:]))
        rc = self.robot.config
        f = 1.0
        if lin > rc.max_mm_per_itp:
            f = min(f, rc.max_mm_per_itp / lin)
        if ang > rc.max_deg_per_itp:
            f = min(f, rc.max_deg_per_itp / ang)
        if f >= 1.0:
            self._queue.popleft()
            return Correction.from_array(head)
        chunk = head * f
        self._queue[0] = head - chunk
        return Correction.from_array(chunk)

    def _pending6(self) -> tuple[float, ...]:
        """The net offset not yet executed: the queue, $INI_OFS and what the DPM has
        not executed yet. When these cancel (+x queued behind −x) but something is
        still to execute, it reads one unit (1e-4 mm) in X: zero means done."""
        total = np.zeros(6)
        for c in self._queue:
            total += c
        anything = bool(self._queue)
        if self.ini_ofs is not None:
            total += self.ini_ofs.as_array()
            anything = True
        if not self.robot.closed:
            rest = self.robot.pending().as_array()
            total += rest
            anything = anything or bool(np.any(rest))
        if anything and not np.any(np.abs(total) >= 0.5 / P.SCALE):
            total[0] = 1.0 / P.SCALE
        return tuple(float(v) for v in total)

    def _program_loop(self) -> None:
        while not self._stop.is_set():
            try:
                job = self._programs.get(timeout=0.05)
            except queue.Empty:
                continue
            with self._lock:
                try:
                    job()
                except EmulatorStopped:
                    return
                except DeviceError as exc:
                    from dpc_sim.kinematics import UnreachableError

                    code = "MOTN-017" if isinstance(exc, UnreachableError) else None
                    self.events.append((time.monotonic(), f"program failed: {exc.message}"))
                    log.warning("emulated program failed: %s", exc.message)
                    if code:
                        self._post_alarm_locked(code)
                    else:
                        self._alarm = (P.DPC_FACILITY, int(P.ErrorCode.FAILED))
                except Exception:  # a bug must not leave the program BUSY for ever
                    log.exception("emulated program crashed")
                    self.events.append((time.monotonic(), "program crashed"))
                    self._alarm = (P.DPC_FACILITY, int(P.ErrorCode.FAILED))
                finally:
                    self._busy = False

    def _run_program(self, job: Callable[[], None]) -> None:
        self._busy = True
        self._programs.put_nowait(job)

    def _track_routine(self, point: np.ndarray | None, backoff_mm: float) -> None:
        """DPC_TRACK.LS: back off along tool −Z, ``Track DPM[1]``, linear FINE move to
        the tracking point, DO[1] on at arrival (then the DPM holds it there)."""
        robot = self.robot
        if point is None:
            point = robot.pose()
        if backoff_mm > 0:
            robot.move_tool(make_transform(translation_mm=(0.0, 0.0, -backoff_mm)))
        current = robot.pose()
        rel = invert(current) @ point
        dist = float(np.linalg.norm(rel[:3, 3]))
        angle = rotation_angle_deg(rel[:3, :3])
        if dist < 1e-3 and angle < 1e-3:
            self._post_alarm_locked("DPMO-005")
            return
        robot.move_tool(rel)
        robot.start_tracking()

    def _post_alarm_locked(self, code: str) -> None:
        fac, _, num = code.partition("-")
        self._alarm = (fac, int(num))
        self._queue.clear()
        self.ini_ofs = None
        if not self.robot.closed and self.robot.tracking:
            self.robot.stop_tracking(force=True)
        self._stop_path_locked(f"alarm {code}")
        self.events.append((time.monotonic(), f"alarm {code}"))
        log.warning("emulated controller alarm %s", code)

    def _refusal(self) -> tuple[int, int]:
        if self._alarm is not None:
            return (P.ErrorCode.ALARM_ACTIVE, 0)
        return (P.ErrorCode.BUSY, 1 if self.robot.tracking or self._path is not None else 0)

    def _offset(self, cmd: P.Command) -> tuple[int, int] | None:
        if self._alarm is not None:
            return (P.ErrorCode.ALARM_ACTIVE, 0)
        if cmd.arg0 != P.Frame.UFRAME:
            return (P.ErrorCode.FRAME, cmd.arg0)
        if not self.robot.tracking and self._path is None:
            return (P.ErrorCode.NOT_TRACKING, 0)
        v = np.array(cmd.values, dtype=float)
        if float(np.linalg.norm(v[:3])) > self.max_offset_mm + 1e-4:
            return (P.ErrorCode.LIMIT, 1)
        if float(np.max(np.abs(v[3:]))) > self.max_offset_deg + 1e-4:
            return (P.ErrorCode.LIMIT, 2)
        if len(self._queue) >= QUEUE_SIZE:
            return (P.ErrorCode.QUEUE_FULL, QUEUE_SIZE)
        if self._path is not None:  # the schedule's accumulated limit along the path
            total = self._path.accepted + v
            rc = self.robot.config
            if (
                float(np.linalg.norm(total[:3])) > rc.dpm_max_total_mm
                or float(np.linalg.norm(total[3:])) > rc.dpm_max_total_deg
            ):
                return (P.ErrorCode.LIMIT, 3)
            self._path.accepted = total
        self._queue.append(v)
        return None

    # -- the path mode (DPC_PATH) ------------------------------------------------------

    def _path_point(self, cmd: P.Command) -> tuple[int, int] | None:
        """PATH_POINT: check the pose's reach and store it in the path buffer (point 1
        starts a new path)."""
        i = int(cmd.arg0)
        if not 1 <= i <= P.MAX_PATH_POINTS or (i > 1 and i - 1 not in self._path_points):
            return (P.ErrorCode.BAD_FIELD, 16)
        if cmd.arg1 not in P.PathMotion._value2member_map_:
            return (P.ErrorCode.BAD_FIELD, 20)
        pose = pose_from_xyzwpr(cmd.values)
        try:
            self.robot.check_path(None, pose[None])
        except DeviceError:
            return (P.ErrorCode.UNREACHABLE, i)
        if i == 1:
            self._path_points.clear()
        self._path_points[i] = (int(cmd.arg1), pose)
        return None

    def _check_pose(self, cmd: P.Command) -> tuple[int, int] | None:
        """CHECK_POSE: is the pose within reach (nothing moves)?"""
        try:
            self.robot.check_path(None, pose_from_xyzwpr(cmd.values)[None])
        except DeviceError:
            return (P.ErrorCode.UNREACHABLE, 0)
        return None

    def _path_run(self, cmd: P.Command) -> tuple[int, int] | None:
        """PATH_RUN: rebuild the path of points 1..arg0 from the current pose and start
        it on the simulated robot after the dwell (arg1 ms) with modal DPM on."""
        n, dwell_ms = int(cmd.arg0), int(cmd.arg1)
        speed, accel, blend = (float(v) for v in cmd.values[:3])
        rc = self.robot.config
        if not 1 <= n <= P.MAX_PATH_POINTS or any(
            i not in self._path_points for i in range(1, n + 1)
        ):
            return (P.ErrorCode.BAD_FIELD, 16)
        if not 0 <= dwell_ms <= 60_000:
            return (P.ErrorCode.BAD_FIELD, 20)
        if not 0.0 < speed <= rc.path_max_speed_mm_s:
            return (P.ErrorCode.LIMIT, 4)
        if not 0.0 < accel <= rc.path_max_accel_mm_s2:
            return (P.ErrorCode.LIMIT, 5)
        if not 0.0 <= blend <= 1000.0:
            return (P.ErrorCode.BAD_FIELD, 32)
        entries = [self._path_points[i] for i in range(1, n + 1)]
        if check_sequence([m for m, _ in entries]) is not None:
            return (P.ErrorCode.BAD_FIELD, 20)
        points = [PathPoint(P.PathMotion(m), pose) for m, pose in entries]
        try:
            timed = timed_from_points(
                self.robot.pose(), points, speed, accel, dwell_ms / 1000.0, blend
            )
        except ValueError as exc:
            self.events.append((time.monotonic(), f"path refused: {exc}"))
            return (P.ErrorCode.BAD_FIELD, 24)
        try:
            t0 = float(self.robot.start_path(timed))
        except DeviceError as exc:
            self.events.append((time.monotonic(), f"path refused: {exc.message}"))
            return (P.ErrorCode.FAILED, 0)
        self._queue.clear()
        self.ini_ofs = None
        self._path = PathState(t0, t0 + timed.duration_s)
        self.events.append(
            (time.monotonic(), f"path started: {n} points, {timed.path.length:.1f} mm")
        )
        return None

    def _path_end(self, force: bool) -> tuple[int, int] | None:
        """PATH_END: ``Track End`` once the path has ended and nothing is pending;
        ``force``: stop on the path now, discard the queue."""
        if self._path is None:
            return None
        if not force:
            if self.robot.path_running():
                return (P.ErrorCode.BUSY, 2)
            if self._queue or self.ini_ofs is not None or np.any(self.robot.pending().as_array()):
                return (P.ErrorCode.PENDING, 0)
            self.robot.end_path()
            self._path = None
            self.events.append((time.monotonic(), "path ended"))
            return None
        self._stop_path_locked("PATH_END FORCE")
        return None

    def _stop_path_locked(self, why: str) -> None:
        """The safe stop of a path in modal DPM: the robot holds where it is commanded
        now (on the path), queued offsets are discarded, modal DPM ends."""
        if self._path is None:
            return
        self._queue.clear()
        self.ini_ofs = None
        if not self.robot.closed:
            self.robot.end_path(force=True)
        self._path = None
        self.events.append((time.monotonic(), f"path stopped on the path: {why}"))
        log.warning("emulated controller: path stopped on the path (%s)", why)

    def path_time_ms(self) -> int | None:
        """The running path's schedule time (ms; negative before its start), None
        without a path."""
        if self._path is None:
            return None
        return round((self._base_clock.now() - self._path.t0_s) * 1000.0)

    def _sync(self, force: bool) -> tuple[int, int] | None:
        robot = self.robot
        if not robot.tracking:
            return None
        if not force and (self._queue or self.ini_ofs is not None):
            return (P.ErrorCode.PENDING, 0)
        if force:
            self._queue.clear()
            self.ini_ofs = None
        try:
            robot.stop_tracking(force=force)
        except DeviceError:
            return (P.ErrorCode.PENDING, 0)
        return None

    def _motion(self, cmd: P.Command) -> Callable[[], None] | tuple[int, int]:
        T = P.CommandType
        robot = self.robot
        target = pose_from_xyzwpr(cmd.values)
        if cmd.type == T.MOVE_TO:
            return lambda: robot.move_to(target)
        if cmd.type == T.MOVE_TOOL:
            return lambda: robot.move_tool(target)
        if cmd.type == T.SET_TCP:
            return lambda: robot.set_tcp(target)
        if cmd.arg0 == P.JogKind.TIP_ON_POINT:
            jt = JogTarget(
                kind="tip_on_point",
                description="dpc jog target",
                point_uframe=tuple(cmd.values[:3]),
                wpr_deg=tuple(cmd.values[3:]) if cmd.arg1 else None,
            )
        elif cmd.arg0 == P.JogKind.HOLE_APPROACH:
            part, _, hole = cmd.text.partition("/")
            if not part or not hole:
                return (P.ErrorCode.BAD_FIELD, 12)
            jt = JogTarget(
                kind="hole_approach",
                description="dpc jog target",
                part=part,
                hole=hole,
                standoff_mm=cmd.values[0],
            )
        else:
            return (P.ErrorCode.BAD_FIELD, 4)
        return lambda: robot.jog(jt)
