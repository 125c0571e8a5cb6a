"""The live view's state and its fan-out to browsers (:class:`LiveHub`).

The job's hooks call :meth:`LiveHub.cycle` and friends from the correction loop's
thread; they only append small dicts to bounded per-browser queues and set an event,
so a slow or stalled browser loses cycles (it is then sent a fresh snapshot) and
never slows the loop. Serialising and sending happen in the browsers' own threads
(:mod:`dpc_history.web`).
"""

from __future__ import annotations

import threading
import time
from collections import deque
from typing import Any

from dpc.records import AXES


def _six(values: Any) -> list[float] | None:
    return None if values is None else [float(v) for v in values]


class Subscriber:
    """One browser's queue of events (oldest dropped when full)."""

    def __init__(self, size: int) -> None:
        self.events: deque[dict[str, Any]] = deque(maxlen=size)
        self.ready = threading.Event()
        self.dropped = 0
        self.resync = False
        self.closed = False

    def push(self, event: dict[str, Any], wake: bool = True) -> None:
        if len(self.events) == self.events.maxlen:
            self.dropped += 1
            self.resync = True
        self.events.append(event)
        if wake:
            self.ready.set()

    def take(self, timeout_s: float) -> tuple[list[dict[str, Any]], bool]:
        """The queued events and whether some were dropped (send a snapshot then)."""
        self.ready.wait(timeout_s)
        self.ready.clear()
        out = []
        while self.events:
            out.append(self.events.popleft())
        resync, self.resync = self.resync, False
        return out, resync


class LiveHub:
    """What the live page shows: the job, each hole's status, the current hole's
    error curve, the corrections sent, the tracker's rate; pushed to subscribers."""

    def __init__(self, keep_cycles: int = 1200, queue_size: int = 256) -> None:
        self.queue_size = queue_size
        self._lock = threading.Lock()
        self._subs: list[Subscriber] = []
        self.job: dict[str, Any] = {"status": "waiting"}
        self.holes: dict[str, dict[str, Any]] = {}
        self.cycles: deque[dict[str, Any]] = deque(maxlen=keep_cycles)
        self.tracker: dict[str, Any] = {
            "rate_hz": None,
            "frame_hz": None,
            "cycle_hz": None,
            "samples": None,
            "visible": [],
            "stale": False,
        }
        self._last_frame: float | None = None
        self.corrections = {"count": 0, "last": None}
        self._last_clock: float | None = None

    # -- subscribers ------------------------------------------------------------------------

    def subscribe(self) -> Subscriber:
        sub = Subscriber(self.queue_size)
        with self._lock:
            self._subs.append(sub)
        return sub

    def unsubscribe(self, sub: Subscriber) -> None:
        with self._lock:
            if sub in self._subs:
                self._subs.remove(sub)

    @property
    def subscribers(self) -> int:
        return len(self._subs)

    def close(self) -> None:
        with self._lock:
            subs, self._subs = self._subs, []
        for sub in subs:
            sub.closed = True
            sub.ready.set()

    def _publish(self, event: dict[str, Any], wake: bool = True) -> None:
        for sub in list(self._subs):
            sub.push(event, wake)

    def snapshot(self) -> dict[str, Any]:
        """Everything the page needs to draw itself from scratch."""
        with self._lock:
            return {
                "type": "snapshot",
                "job": dict(self.job),
                "holes": [dict(h) for h in self.holes.values()],
                "cycles": list(self.cycles),
                "tracker": dict(self.tracker),
                "corrections": dict(self.corrections),
                "axes": list(AXES),
                "wall": time.time(),
            }

    # -- the job's side ------------------------------------------------------------------------

    def job_started(self, info: dict[str, Any], holes: list[tuple[int, str]]) -> None:
        with self._lock:
            self.job = {**info, "status": "running", "done": 0, "total": len(holes)}
            self.holes = {
                f"{r}:{h}": {"key": f"{r}:{h}", "round": r, "id": h, "status": "pending"}
                for r, h in holes
            }
            self.tracker["rate_hz"] = info.get("rate_hz")
            event = {"type": "job", "job": dict(self.job), "holes": list(self.holes.values())}
        self._publish(event)

    def cycle(self, rec: Any) -> None:
        """One correction cycle (:class:`dpc.report.CycleRecord`); cheap, never blocks."""
        wall = time.time()
        key = f"{rec.round}:{rec.hole}"
        corr = _six(rec.correction)
        event = {
            "type": "cycle",
            "key": key,
            "round": rec.round,
            "hole": rec.hole,
            "cycle": rec.cycle,
            "t": rec.t_s,
            "state": rec.state,
            "err": _six(rec.error_measured),
            "true": _six(rec.error_true),
            "corr": corr,
            "samples": rec.samples,
            "wall": wall,
        }
        with self._lock:
            if self._last_clock is not None and rec.clock_s > self._last_clock:
                hz = 1.0 / (rec.clock_s - self._last_clock)
                old = self.tracker["cycle_hz"]
                self.tracker["cycle_hz"] = hz if old is None else 0.8 * old + 0.2 * hz
            self._last_clock = rec.clock_s
            self.tracker["samples"] = rec.samples
            self.tracker["last_wall"] = wall
            if corr is not None:
                self.corrections["count"] += 1
                self.corrections["last"] = corr
            event["tracker"] = dict(self.tracker)
            event["corrections"] = self.corrections["count"]
            hole = self.holes.setdefault(
                key, {"key": key, "round": rec.round, "id": rec.hole, "status": "pending"}
            )
            if hole["status"] == "pending":
                hole["status"] = "correcting"
                self.cycles.clear()  # the plot shows the current hole
                event["new_hole"] = True
            self.cycles.append(event)
        self._publish(event)

    def frame(self, frame: Any) -> None:
        """One tracker frame (:class:`dpc.records.Measurement`): its models seen and the
        measured frame rate; cheap, never blocks (called from the loop's thread)."""
        wall = time.time()
        visible = sorted(frame.poses)
        with self._lock:
            t = frame.timestamp
            if self._last_frame is not None and t > self._last_frame:
                hz = 1.0 / (t - self._last_frame)
                old = self.tracker["frame_hz"]
                self.tracker["frame_hz"] = hz if old is None else 0.9 * old + 0.1 * hz
            self._last_frame = t
            self.tracker.update(visible=visible, stale=bool(frame.stale), last_wall=wall)
            tracker = dict(self.tracker)
        # no wake-up: the frame is read just before the loop computes, and a sender
        # thread woken now would take the GIL in the middle of it; the senders pick
        # frames up on their own tick (web.FRAME_TICK_S) or with the next cycle
        self._publish({"type": "frame", "tracker": tracker, "wall": wall}, wake=False)

    def hole_done(self, result: Any) -> None:
        key = f"{result.round}:{result.id}"
        with self._lock:
            hole = {
                "key": key,
                "round": result.round,
                "id": result.id,
                "status": result.status,
                "reason": result.reason,
                "time_to_tolerance_s": result.time_to_tolerance_s,
                "cycles": result.cycles,
                "final": dict(result.final_error_measured or {}),
            }
            self.holes[key] = hole
            self.job["done"] = sum(
                h["status"] in ("inserted", "failed", "aborted") for h in self.holes.values()
            )
            event = {"type": "hole", "hole": hole, "done": self.job["done"]}
        self._publish(event)

    def job_finished(self, status: str, error: str | None) -> None:
        with self._lock:
            self.job.update(status=status, error=error)
            event = {"type": "end", "job": dict(self.job)}
        self._publish(event)
