"""Real and simulated time behind one interface.

Every device and the engine take time from a :class:`Clock`; with :class:`SimClock`
a whole job runs in simulated time, much faster than real time and deterministic.
"""

from __future__ import annotations

import heapq
import time
from collections.abc import Callable
from typing import Protocol, runtime_checkable


@runtime_checkable
class Clock(Protocol):
    """A monotonic clock in seconds."""

    simulated: bool

    def now(self) -> float:
        """Current time (s)."""
        ...

    def sleep(self, dt_s: float) -> None:
        """Let ``dt_s`` seconds pass (no-op for dt ≤ 0)."""
        ...

    def sleep_until(self, t_s: float) -> None:
        """Let time pass until ``now() >= t_s`` (no-op if already past)."""
        ...


class RealClock:
    """Wall-clock time (``time.monotonic``) with real sleeps."""

    simulated = False

    def __init__(self) -> None:
        self._t0 = time.monotonic()

    def now(self) -> float:
        return time.monotonic() - self._t0

    def sleep(self, dt_s: float) -> None:
        if dt_s > 0:
            time.sleep(dt_s)

    def sleep_until(self, t_s: float) -> None:
        self.sleep(t_s - self.now())


class SimClock:
    """Simulated time: ``sleep`` advances time instantly. Starts at ``start_s``.

    Simulated devices may schedule callbacks with :meth:`call_at`; sleeping past a
    callback's time first advances the clock to exactly that time and runs it, so a
    simulated tracker can sample the world at its true exposure instants while the
    engine sleeps (events run in time order; ties in scheduling order).
    """

    simulated = True

    def __init__(self, start_s: float = 0.0) -> None:
        self._t = float(start_s)
        self._events: list[tuple[float, int, Callable[[], None]]] = []
        self._counter = 0

    def now(self) -> float:
        return self._t

    def call_at(self, t_s: float, callback: Callable[[], None]) -> None:
        """Run ``callback()`` when simulated time reaches ``t_s`` (now, if already past)."""
        heapq.heappush(self._events, (max(t_s, self._t), self._counter, callback))
        self._counter += 1

    def sleep(self, dt_s: float) -> None:
        if dt_s > 0:
            self.sleep_until(self._t + dt_s)

    def sleep_until(self, t_s: float) -> None:
        while self._events and self._events[0][0] <= t_s:
            t_event, _, callback = heapq.heappop(self._events)
            self._t = max(self._t, t_event)
            callback()
        if t_s > self._t:
            self._t = t_s
