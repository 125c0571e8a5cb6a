"""Test helpers: a scripted fake bridge (loopback TCP) and frame builders.

    with FakeBridge([hello_line(), (0.0, frame_line(0, 0.0)), ...]) as bridge:
        tracker = make_ctrack_tracker(CTrackConfig(port=bridge.port), context)

Each script item is a line (sent at once) or ``(delay_s, line)`` (sent ``delay_s``
after the previous line); the special item :data:`CLOSE` closes the connection
(the next client gets the rest of the script). The bridge stops by itself after
``max_s`` seconds.
"""

from __future__ import annotations

import socket
import threading
import time
from collections.abc import Iterable, Sequence
from typing import Any

import numpy as np

from dpc.spatial import pose_from_xyzwpr

from .protocol import ModelSample, encode_frame, encode_hello

CLOSE = object()
"""Script item: close the current connection."""

TOOL_XYZWPR = (100.0, -20.0, 2400.0, 179.0, 1.0, -90.0)
CUBE_XYZWPR = (0.0, 50.0, 2500.0, 0.0, 0.0, 45.0)


def hello_line(rate_hz: float = 29.0, models: Sequence[str] = ("tool", "cube"), **info: Any) -> str:
    return encode_hello(rate_hz, models, **info)


def frame_line(
    seq: int, t: float, poses: dict[str, Any] | None = None, invisible: Iterable[str] = ()
) -> str:
    """A frame with the given ``{model: [X,Y,Z,W,P,R] or 4×4}`` (default: tool and cube)."""
    poses = poses if poses is not None else {"tool": TOOL_XYZWPR, "cube": CUBE_XYZWPR}
    samples = []
    for name, p in poses.items():
        T = np.asarray(p, dtype=float)
        if T.shape != (4, 4):
            T = pose_from_xyzwpr(T)
        samples.append(ModelSample(name, True, T, 8, 0.01))
    samples += [ModelSample(n, False, targets=1) for n in invisible]
    return encode_frame(t, samples, seq=seq)


class FakeBridge:
    """A scripted ``dpc-ctrack/1`` server on 127.0.0.1 (an ephemeral port)."""

    def __init__(
        self, script: Sequence[Any], *, max_s: float = 10.0, repeat_hello: str | None = None
    ) -> None:
        self.script = list(script)
        self.max_s = max_s
        self.repeat_hello = repeat_hello
        self.connections = 0
        self.sent = 0
        self._stop = threading.Event()
        self._srv = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
        self._srv.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        self._srv.bind(("127.0.0.1", 0))
        self._srv.listen(4)
        self._srv.settimeout(0.05)
        self.port = self._srv.getsockname()[1]
        self._thread = threading.Thread(target=self._run, name="fake-ctrack-bridge", daemon=True)

    def __enter__(self) -> FakeBridge:
        self._thread.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self.stop()

    def stop(self) -> None:
        self._stop.set()
        self._thread.join(2.0)
        self._srv.close()

    def _run(self) -> None:
        t_end = time.monotonic() + self.max_s
        i = 0
        while not self._stop.is_set() and time.monotonic() < t_end:
            try:
                conn, _ = self._srv.accept()
            except (TimeoutError, OSError):
                continue
            self.connections += 1
            conn.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
            try:
                if self.repeat_hello and self.connections > 1:
                    conn.sendall(self.repeat_hello.encode())
                while i < len(self.script) and not self._stop.is_set():
                    item = self.script[i]
                    i += 1
                    if item is CLOSE:
                        break
                    delay, line = item if isinstance(item, tuple) else (0.0, item)
                    if delay > 0 and self._stop.wait(delay):
                        break
                    conn.sendall(line.encode() if isinstance(line, str) else line)
                    self.sent += 1
                else:  # script done: keep the connection open (silent) until stopped
                    while not self._stop.is_set() and time.monotonic() < t_end:
                        self._stop.wait(0.02)
            except OSError:
                pass
            finally:
                conn.close()
