"""Real and simulated time behind one interface.

Every device and the engine take time from a :class:`Clock`; with :class:`SimClock`
a whole job runs in simulated time, much faster than real time and deterministic.
"""

from __future__ import annotations

import time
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
    """Simulated time: ``sleep`` advances time instantly. Starts at ``start_s``."""

    simulated = True

    def __init__(self, start_s: float = 0.0) -> None:
        self._t = float(start_s)

    def now(self) -> float:
        return self._t

    def sleep(self, dt_s: float) -> None:
        if dt_s > 0:
            self._t += dt_s

    def sleep_until(self, t_s: float) -> None:
        if t_s > self._t:
            self._t = t_s
