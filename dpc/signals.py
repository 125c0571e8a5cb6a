"""SIGTERM and SIGHUP (``systemctl stop``, ``docker stop``, a closed terminal) stop a
command the way Ctrl-C does: :class:`Terminated` is a ``KeyboardInterrupt``, so the
job's handling of an interrupt runs — the robot is stopped, the links are closed and
``report.json`` is finished with status ``interrupted`` — and the process exits with
128 + the signal number (143 for SIGTERM, 129 for SIGHUP; 130 for Ctrl-C)."""

from __future__ import annotations

import contextlib
import signal
import threading
from collections.abc import Iterator
from types import FrameType

SIGNALS = (signal.SIGTERM, signal.SIGHUP)


class Terminated(KeyboardInterrupt):
    """The process received ``signum`` (SIGTERM or SIGHUP)."""

    def __init__(self, signum: int) -> None:
        super().__init__(signum)
        self.signum = int(signum)
        self.exit_code = 128 + self.signum

    def __str__(self) -> str:
        return f"terminated by {signal.Signals(self.signum).name}"


@contextlib.contextmanager
def terminate_on_signals() -> Iterator[None]:
    """Within the block (main thread only), SIGTERM and SIGHUP raise :class:`Terminated`
    once; a repeated signal during the clean-up is ignored so the report can finish."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    fired = False

    def handler(signum: int, frame: FrameType | None) -> None:
        nonlocal fired
        if fired:
            return
        fired = True
        raise Terminated(signum)

    previous = {s: signal.signal(s, handler) for s in SIGNALS}
    try:
        yield
    finally:
        for s, h in previous.items():
            signal.signal(s, h)
