"""The controller side of the Fanuc emulator: the ITP task (the DPM consuming the
``$INI_OFS`` mailbox every 8 ms, the KAREL server writing queued offsets into it in
per-ITP pieces), the TP programs (motions, the tracking routine, jogs) and the
controller's answers to offset, sync and motion commands; alarms.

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
from typing import Any

import numpy as np
from dpc_sim.sharing import CellLock

from dpc.devices import JogTarget
from dpc.errors import DeviceError
from dpc.records import Correction
from dpc.spatial import invert, make_transform, pose_from_xyzwpr, rotation_angle_deg
from dpc_fanuc import protocol as P

log = logging.getLogger("dpc.fanuc.emulator")

QUEUE_SIZE = 8
"""Offsets the KAREL server queues before it answers QUEUE_FULL."""

CATCH_UP_ITPS = 4
"""ITPs an emulated ITP task woken late runs at once (the mailbox consumed and written
again each time), so that a scheduling gap of up to 4 ITPs does not slow what DPM takes."""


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
            # a thread woken late (a loaded machine) runs the ITPs it missed, up to a few:
            # a real controller's ITP never starves, and the sender keeps its one piece
            # per ITP (else the offset queue fills: DPC-018)
            due = min(max(1, math.floor(clock.now() / itp) - k + 1), CATCH_UP_ITPS)
            with self._lock:
                try:
                    for _ in range(due):
                        self._itp_tick()
                except Exception:  # keep the ITP alive; the alarm stops everything that moves
                    log.exception("emulated ITP task failed")
                    self.ini_ofs = None
                    self._queue.clear()
                    self._alarm = (P.DPC_FACILITY, int(P.ErrorCode.FAILED))
            now = clock.now()
            k += due
            if now > k * itp:  # overran a whole period: skip to the next grid point
                self.itp_overruns += 1
                k = math.floor(now / itp) + 1

    def _itp_tick(self) -> None:
        robot = self.robot
        if robot.closed:
            return
        if not robot.tracking:
            self.ini_ofs = None
            self._queue.clear()
            return
        if self.ini_ofs is not None:  # DPM reads $INI_OFS and zeroes it
            robot.apply(self.ini_ofs)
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
        self.events.append((time.monotonic(), f"alarm {code}"))
        log.warning("emulated controller alarm %s", code)

    def _refusal(self) -> tuple[int, int]:
        if self._alarm is not None:
            return (P.ErrorCode.ALARM_ACTIVE, 0)
        return (P.ErrorCode.BUSY, 1 if self.robot.tracking else 0)

    def _offset(self, cmd: P.Command) -> tuple[int, int] | None:
        if self._alarm is not None:
            return (P.ErrorCode.ALARM_ACTIVE, 0)
        if cmd.arg0 != P.Frame.UFRAME:
            return (P.ErrorCode.FRAME, cmd.arg0)
        if not self.robot.tracking:
            return (P.ErrorCode.NOT_TRACKING, 0)
        v = cmd.values
        if math.sqrt(v[0] ** 2 + v[1] ** 2 + v[2] ** 2) > self.max_offset_mm + 1e-4:
            return (P.ErrorCode.LIMIT, 1)
        if max(abs(v[3]), abs(v[4]), abs(v[5])) > self.max_offset_deg + 1e-4:
            return (P.ErrorCode.LIMIT, 2)
        if len(self._queue) >= QUEUE_SIZE:
            return (P.ErrorCode.QUEUE_FULL, QUEUE_SIZE)
        self._queue.append(np.array(v, dtype=float))
        return None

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
