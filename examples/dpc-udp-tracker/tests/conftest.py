"""Helpers of the example's tests: loopback UDP ports, a datagram sender, poses."""

from __future__ import annotations

import socket
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest
from dpc.clock import RealClock

from dpc_udp_tracker.config import UdpTrackerConfig
from dpc_udp_tracker.dtrack import encode_datagram
from dpc_udp_tracker.tracker import UdpTracker

EXAMPLE = Path(__file__).resolve().parents[1]
RECIPE = EXAMPLE / "recipes" / "moving_cube_udp.yaml"
PART = EXAMPLE.parents[1] / "recipes" / "parts" / "thesis_cube.yaml"
"""The thesis cube of dpc's own recipes (the example recipe uses it too)."""


def free_udp_port() -> int:
    """A UDP port on 127.0.0.1 that nothing is bound to right now."""
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def pose(x: float, y: float, z: float, rz_deg: float = 0.0) -> np.ndarray:
    """``body2sensor`` (mm): a rotation about Z and a translation."""
    c, s = np.cos(np.radians(rz_deg)), np.sin(np.radians(rz_deg))
    T = np.eye(4)
    T[:3, :3] = [[c, -s, 0], [s, c, 0], [0, 0, 1]]
    T[:3, 3] = (x, y, z)
    return T


TOOL = pose(-180.0, -138.6, 1887.2, 30.0)
CUBE = pose(120.0, 40.0, 2100.0, -15.0)


class Sender:
    """Sends datagrams to a port on 127.0.0.1."""

    def __init__(self, port: int) -> None:
        self.port = port
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)

    def raw(self, data: bytes) -> None:
        self.sock.sendto(data, ("127.0.0.1", self.port))

    def frame(
        self,
        fr: int | None,
        bodies: list[tuple[int, float, np.ndarray]] | None = None,
        ts: float | None = None,
    ) -> None:
        if bodies is None:
            bodies = [(0, 1.0, TOOL), (1, 1.0, CUBE)]
        self.raw(encode_datagram(frame=fr, timestamp_s=ts, bodies=bodies, calibrated=2))

    def close(self) -> None:
        self.sock.close()


@pytest.fixture
def make_tracker() -> Iterator:
    """``make_tracker(**config) -> (tracker, sender)``: a connected tracker on a free
    port (bodies 0: tool, 1: cube unless given) and a sender to it; closed after."""
    made: list[tuple[UdpTracker, Sender]] = []

    def make(**config) -> tuple[UdpTracker, Sender]:
        config.setdefault("port", free_udp_port())
        config.setdefault("bodies", {0: "tool", 1: "cube"})
        tracker = UdpTracker(UdpTrackerConfig(**config), RealClock())
        tracker.connect()
        sender = Sender(tracker.port)
        made.append((tracker, sender))
        return tracker, sender

    yield make
    for tracker, sender in made:
        tracker.close()
        sender.close()
