"""Real-time helpers of the streaming robots and their emulators (Linux first, portable
fallbacks): SCHED_FIFO for one thread, the garbage collector kept out of the cycle, and
datagrams received with the kernel's arrival time.

Why each exists (measured on a shared 2-core machine, see ``benchmarks/README.md``):

- a normal-priority thread woken by a datagram waits for the CPU behind every busy
  process (several ms, a 250 Hz scheduler tick at a time): :func:`set_thread_realtime`;
- CPython's full (generation 2) collection of a process that imported numpy, scipy and
  pydantic runs for 30–50 ms holding the GIL, in whichever thread allocates at that
  moment — every other thread of the process, real-time or not, waits:
  :func:`keep_gc_out_of_the_cycle` moves what exists at start-up out of the collector's
  reach (``gc.freeze()``), so a later full pass only walks what was made since;
- the time a thread *reads* a datagram is not the time it *arrived*: the kernel's
  receive time stamp (``SO_TIMESTAMPNS``) is what a deadline is judged against
  (:func:`recv_stamped`).
"""

from __future__ import annotations

import contextlib
import gc
import os
import socket
import struct
import sys
import threading
import time
from dataclasses import dataclass

_SO_TIMESTAMPNS = getattr(
    socket, "SO_TIMESTAMPNS", 35 if sys.platform.startswith("linux") else None
)
"""Linux's value (asm-generic) where Python does not name it (3.11 does not)."""

_TIMESPEC = struct.Struct("@ll")


def set_thread_realtime(priority: int = 30) -> str:
    """SCHED_FIFO ``priority`` for the calling thread when permitted; says what it got."""
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(priority))
        return f"SCHED_FIFO {priority}"
    except (AttributeError, OSError):
        return "normal scheduling (no permission for SCHED_FIFO)"


@dataclass
class ThreadScheduling:
    """What :func:`raise_thread_realtime` gave a thread (``text``), and how to undo it."""

    text: str
    tid: int | None = None
    policy: int = 0
    priority: int = 0

    def restore(self) -> None:
        """Give the thread its scheduling back (once; nothing when none was changed)."""
        if self.tid is None:
            return
        with contextlib.suppress(OSError):
            os.sched_setscheduler(self.tid, self.policy, os.sched_param(self.priority))
        self.tid = None


def raise_thread_realtime(priority: int) -> ThreadScheduling:
    """SCHED_FIFO ``priority`` for the calling thread when permitted, unless it already
    runs real-time (then it keeps its own); :meth:`ThreadScheduling.restore` undoes it."""
    try:
        policy = os.sched_getscheduler(0)
        if policy in (os.SCHED_FIFO, os.SCHED_RR):
            return ThreadScheduling(
                f"already real-time (priority {os.sched_getparam(0).sched_priority})"
            )
        before = os.sched_getparam(0).sched_priority
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(priority))
    except (AttributeError, OSError):
        return ThreadScheduling("normal scheduling (no permission for SCHED_FIFO)")
    return ThreadScheduling(f"SCHED_FIFO {priority}", threading.get_native_id(), policy, before)


def keep_gc_out_of_the_cycle() -> None:
    """Collect once now, then freeze every object that exists (``gc.freeze()``): the
    modules, classes and configuration a process holds at start-up are never walked by a
    later collection, which then lasts in proportion to what was allocated since (well
    under a millisecond for a streaming loop) instead of tens of milliseconds.
    Process-wide and idempotent in effect; frozen objects are never freed (they are the
    long-lived part of the process by then)."""
    gc.collect()
    gc.freeze()


def enable_stamps(sock: socket.socket) -> bool:
    """Ask the kernel to stamp each datagram's arrival on ``sock``; True when it will."""
    if _SO_TIMESTAMPNS is None:
        return False
    try:
        sock.setsockopt(socket.SOL_SOCKET, _SO_TIMESTAMPNS, 1)
    except OSError:
        return False
    return True


def recv_stamped(sock: socket.socket, bufsize: int) -> tuple[bytes, tuple[str, int], float]:
    """One datagram, its sender and its arrival time (``time.monotonic()`` seconds): the
    kernel's stamp when :func:`enable_stamps` was granted, else the time it was read.

    The stamp is on the wall clock; it is carried over to the monotonic clock with the
    offset of this moment, and never later than now (a wall-clock step cannot move an
    arrival into the future). Linux turns stamping on a moment after the first socket
    asks (a deferred work item); until then a datagram's stamp is its reading time —
    the conservative side."""
    data, ancdata, _flags, addr = sock.recvmsg(bufsize, socket.CMSG_SPACE(_TIMESPEC.size))
    now = time.monotonic()
    for level, kind, payload in ancdata:
        if (
            level == socket.SOL_SOCKET
            and kind == _SO_TIMESTAMPNS
            and len(payload) >= _TIMESPEC.size
        ):
            sec, nsec = _TIMESPEC.unpack_from(payload)
            arrived = sec + nsec * 1e-9 - (time.time() - now)
            if now - 1.0 < arrived <= now:
                return data, addr, arrived
            break
    return data, addr, now
