"""The C-Track emulator: a ``dpc-ctrack/1`` TCP server that streams the simulated
cell's poses at 29 Hz with the noise of thesis §3.4.

- :class:`Emulator` is the server: one thread (or the caller's, for ``dpc emulate
  ctrack``) accepts clients on a loopback address and sends every client the same
  frames; it stops by itself (``duration_s``, or ``idle_s`` without a client, or
  :meth:`Emulator.stop`).
- :class:`SimCell` is what it sees: the *true* tool and part of a ``dpc_sim`` world
  (the job's own, when a recipe runs ``tracker: ctrack`` with ``emulator:``), an
  optional dynamic-reference model, and the sensor's own motion.

The simulated cell is single-threaded by design; serving it from a thread next to
the job means the robot's state can be read while the job changes it. The cell
therefore *serialises* the robot: each of its public methods runs under one lock
(:func:`dpc_sim.sharing.serialise_robot`), which its clock releases while the robot
sleeps through a move, so the emulator sees the arm on its way and never a
half-updated state.
"""

from __future__ import annotations

import logging
import math
import select
import socket
import threading
import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from dpc_sim.sharing import cell_lock, serialise_robot

from dpc.clock import Clock, RealClock
from dpc.errors import ConfigError
from dpc.net import is_loopback
from dpc.spatial import invert, make_transform, matrix_from_rotvec, pose_from_xyzwpr

from .config import EmulatorConfig
from .noise_model import CTrackNoise
from .protocol import UNITS, ModelSample, encode_frame, encode_hello

log = logging.getLogger("dpc.ctrack.emulator")


# -- what the emulator sees -------------------------------------------------------------


class SensorMotion:
    """``sensor_t2sensor_0``: where the (moving) sensor is, relative to where it started."""

    def __init__(
        self,
        drift_mm_s: tuple[float, float, float],
        drift_deg_s: float,
        vibration_mm: float,
        vibration_hz: float,
    ) -> None:
        self.drift = np.asarray(drift_mm_s, dtype=float)
        self.drift_rad_s = math.radians(drift_deg_s)
        self.vibration_mm = vibration_mm
        self.vibration_hz = vibration_hz
        self.moving = bool(np.any(self.drift) or drift_deg_s or vibration_mm)

    def at(self, dt_s: float) -> np.ndarray:
        T = make_transform(
            matrix_from_rotvec(np.array([0.0, self.drift_rad_s * dt_s, 0.0])), self.drift * dt_s
        )
        T[0, 3] += self.vibration_mm * math.sin(2 * math.pi * self.vibration_hz * dt_s)
        return T


class SimCell:
    """The true poses the emulated C-Track sees: the tool and part of a ``dpc_sim``
    world, an optional reference model fixed in the world, through a sensor that may move.

    ``sample()`` returns ``(t, {model: model2sensor})`` at the instant it read the
    cell (under the cell lock); the sensor frame is the sensor's *current* pose.
    """

    def __init__(self, config: EmulatorConfig, context: Any) -> None:
        from dpc_sim.tracker import SimTrackerConfig, make_sim_tracker

        self.config = config
        self.clock: Clock = context.clock
        sim_cfg = SimTrackerConfig(
            rate_hz=config.rate_hz,
            latency_s=0.0,
            noise_scale=0.0,
            dropout_prob=0.0,
            tool_model=config.tool_model,
            part_model=config.part_model,
            sensor_pose=config.sensor_pose,
            part_pose=config.part_pose,
            part_motion=config.part_motion,
        )
        self._sim = make_sim_tracker(sim_cfg, context)  # sets up the world's part and sensor
        self.world = self._sim.world
        self.lock = cell_lock(self.world)
        self._t0 = self.clock.now()
        m = config.sensor_motion
        self.motion = SensorMotion(m.drift_mm_s, m.drift_deg_s, m.vibration_mm, m.vibration_hz)
        self._ref2world = pose_from_xyzwpr(config.reference.pose) if config.reference else None
        self.ref_name = config.reference.name if config.reference else None
        self.serialise()

    @property
    def models(self) -> list[str]:
        names = [str(self._sim.config.tool_model), str(self._sim.config.part_model)]
        return names + ([self.ref_name] if self.ref_name else [])

    def serialise(self) -> None:
        """Put the world's robot (if it has one yet) under the cell lock."""
        if self.world.robot is not None:
            serialise_robot(self.world.robot, self.lock)

    def _static_poses(self) -> dict[str, np.ndarray]:
        out = self._sim.true_poses()  # in the sensor frame at its start pose
        if self._ref2world is not None and self.ref_name:
            out[self.ref_name] = invert(self.world.sensor2world) @ self._ref2world
        return out

    def _to_moving(self, poses: dict[str, np.ndarray], t: float) -> dict[str, np.ndarray]:
        if not self.motion.moving:
            return poses
        s02st = invert(self.motion.at(t - self._t0))
        return {k: s02st @ v for k, v in poses.items()}

    def sample(self) -> tuple[float, dict[str, np.ndarray]]:
        self.serialise()
        with self.lock:
            t = self.clock.now()
            poses = self._static_poses()
        return t, self._to_moving(poses, t)

    def true_poses(self) -> dict[str, np.ndarray]:
        """The true poses now, in the (moving) sensor frame (mm)."""
        with self.lock:
            t = self.clock.now()
            poses = self._static_poses()
        return self._to_moving(poses, t)

    def probe(self, feature: str, count: int) -> np.ndarray:
        """Points probed on a hole rim (the sim's hand probe), in the moving sensor frame."""
        pts = self._sim.probe(feature, count)  # reads only the part: no lock (it sleeps)
        t = self.clock.now()
        if not self.motion.moving:
            return pts
        s02st = invert(self.motion.at(t - self._t0))
        return (s02st[:3, :3] @ pts.T).T + s02st[:3, 3]


# -- the server -------------------------------------------------------------------------


CLIENT_QUEUE_BYTES = 256 * 1024
"""Bytes queued for one client at most (≈ 15 s of frames at 29 Hz); lines beyond are
dropped for that client alone."""


@dataclass
class _Client:
    """One connected client: its socket (non-blocking), when it connected and the
    bytes queued for it."""

    sock: socket.socket
    since: float
    out: bytearray = field(default_factory=bytearray)
    dropped: int = 0

    def send(self) -> bool:
        """Send as much of the queue as the socket takes; False if the link failed."""
        while self.out:
            try:
                n = self.sock.send(self.out)
            except (BlockingIOError, InterruptedError):
                return True
            except OSError:
                return False
            if n <= 0:
                return False
            del self.out[:n]
        return True

    def close(self) -> None:
        try:
            self.sock.close()
        except OSError:
            pass


class Emulator:
    """Streams ``dpc-ctrack/1`` frames of a cell to TCP clients at ``rate_hz``.

    ``sample()`` → ``(t, {model: model2sensor})`` gives the true poses; the emulator
    adds the C-Track measurement model (:class:`CTrackNoise`), the fault injection of
    the config, and sends each frame ``latency_s`` after its exposure, stamped with
    the exposure time ``t`` (on ``clock``). Latency and noise colour come from the
    config's ``dynamics`` (the ``sim`` tracker's model, :mod:`dpc_sim.noise`).
    """

    def __init__(
        self,
        config: EmulatorConfig,
        sample: Callable[[], tuple[float, dict[str, np.ndarray]]],
        models: list[str],
        *,
        clock: Clock | None = None,
        rng: np.random.Generator | None = None,
        host: str = "127.0.0.1",
        port: int = 0,
        duration_s: float | None = None,
        idle_s: float | None = 30.0,
        max_frames: int | None = None,
        allow_remote: bool = False,
    ) -> None:
        if not allow_remote and not is_loopback(host):
            raise ConfigError(
                f"the emulator binds loopback addresses only, not {host!r}",
                hint="use 127.0.0.1 (the default); --allow-remote serves other hosts, "
                "on a trusted network only",
            )
        self.config = config
        self.sample = sample
        self.models = list(models)
        self.clock = clock or RealClock()
        self.host = host
        self.requested_port = port
        self.duration_s = duration_s
        self.idle_s = idle_s
        self.max_frames = max_frames
        c = config
        self.noise = CTrackNoise(
            rng if rng is not None else np.random.default_rng(),
            sigma_mm=c.noise_mm,
            sigma_deg=c.noise_deg,
            scale=c.noise_scale,
            dropout_prob=c.dropout_prob,
            dropout_frames=c.dropout_frames,
            targets=c.targets,
            residual_mm=c.residual_mm,
            correlation=c.response.noise_correlation,
        )
        self.latency_s = c.response.latency_s
        self.port: int | None = None
        self.frames_sent = 0
        self.lines_sent = 0
        self.clients_served = 0
        self.error: BaseException | None = None
        self._listener: socket.socket | None = None
        self._clients: list[_Client] = []
        self.lines_dropped = 0
        """Lines not queued for a client whose queue was full (it does not read)."""
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None

    # -- lifecycle ---------------------------------------------------------------------

    def bind(self) -> int:
        """Listen (before any client connects); returns the port."""
        if self._listener is None:
            srv = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
            srv.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
            srv.bind((self.host, self.requested_port))
            srv.listen(8)
            srv.setblocking(False)
            self._listener = srv
            self.port = srv.getsockname()[1]
        assert self.port is not None
        return self.port

    def start(self) -> int:
        """Bind and serve in a daemon thread; returns the port."""
        port = self.bind()
        if self._thread is None:
            self._thread = threading.Thread(
                target=self._run_safely, name=f"ctrack-emulator:{port}", daemon=True
            )
            self._thread.start()
        return port

    def serve(self) -> None:
        """Bind and serve in the calling thread until stopped or a bound is reached."""
        self.bind()
        self._run()

    def stop(self, timeout_s: float = 2.0) -> None:
        self._stop.set()
        if self._thread is not None and self._thread is not threading.current_thread():
            self._thread.join(timeout_s)
        self._close_all()

    @property
    def running(self) -> bool:
        return self._thread is not None and self._thread.is_alive()

    def _run_safely(self) -> None:
        try:
            self._run()
        except BaseException as exc:  # reported to the client through the tracker
            self.error = exc
            log.error("ctrack emulator stopped: %s: %s", type(exc).__name__, exc)
        finally:
            self._close_all()

    def _close_all(self) -> None:
        for client in self._clients:
            client.close()
        self._clients = []
        if self._listener is not None:
            try:
                self._listener.close()
            except OSError:
                pass
            self._listener = None

    # -- the loop ----------------------------------------------------------------------

    def _run(self) -> None:
        c = self.config
        period = 1.0 / c.rate_hz
        t_start = self.clock.now()
        last_client = t_start
        k = 0
        next_exposure = t_start
        outbox: deque[tuple[float, str]] = deque()
        while not self._stop.is_set():
            now = self.clock.now()
            if self.duration_s is not None and now - t_start >= self.duration_s:
                break
            # max_frames counts frame numbers: exposures the thread missed (a loaded
            # machine skips them) count too, else it would wait for frames never made
            if self.max_frames is not None and k >= self.max_frames and not outbox:
                break
            self._accept(now)
            if self._clients:
                last_client = now
            elif self.idle_s is not None and now - last_client > self.idle_s:
                log.info("ctrack emulator: no client for %.0f s, stopping", self.idle_s)
                break
            if c.faults.disconnect_after_s is not None:
                after = c.faults.disconnect_after_s
                for client in [cl for cl in self._clients if now - cl.since >= after]:
                    client.close()
                    self._clients.remove(client)
            if now >= next_exposure:
                stopped = (
                    c.faults.stop_after_s is not None and now - t_start >= c.faults.stop_after_s
                )
                if not stopped and (self.max_frames is None or k < self.max_frames):
                    t_exp, truth = self.sample()
                    outbox.append((t_exp + self.latency_s, self._frame_line(k, t_exp, truth)))
                k = max(
                    k + 1, int((self.clock.now() - t_start) / period) + 1
                )  # skip exposures missed
                next_exposure = t_start + k * period
            now = self.clock.now()
            while outbox and outbox[0][0] <= now:
                self._broadcast(outbox.popleft()[1], frame=True)
            wake = next_exposure if not outbox else min(next_exposure, outbox[0][0])
            self._wait(max(0.0, min(wake - self.clock.now(), 0.1)))

    def _wait(self, dt: float) -> None:
        """Sleep up to ``dt`` s, waking for a new client and flushing the queues of
        clients that can take more."""
        if self._listener is None:
            self._stop.wait(dt)
            return
        pending = [cl for cl in self._clients if cl.out]
        try:
            _, writable, _ = select.select([self._listener], [cl.sock for cl in pending], [], dt)
        except (OSError, ValueError):
            self._stop.wait(dt)
            return
        if writable:
            ready = set(writable)
            self._flush([cl for cl in pending if cl.sock in ready])

    def _accept(self, now: float) -> None:
        if self._listener is None:
            return
        while True:
            try:
                sock, _ = self._listener.accept()
            except (BlockingIOError, InterruptedError):
                return
            except OSError:
                return
            sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
            sock.setblocking(False)  # a client that does not read must not stall the others
            hello = encode_hello(
                self.config.rate_hz,
                self.models,
                device="dpc C-Track emulator",
                units=UNITS,
                frame="sensor",
            )
            client = _Client(sock, now)
            client.out += hello.encode()
            self._clients.append(client)
            self.clients_served += 1
            self._flush([client])

    def _broadcast(self, line: str, frame: bool) -> None:
        g = self.config.faults.garbage_every
        self.lines_sent += 1
        if g and self.lines_sent % g == 0:
            line = '#garbage {"t": \n'
        data = line.encode()
        for client in self._clients:
            if len(client.out) + len(data) > CLIENT_QUEUE_BYTES:
                client.dropped += 1  # whole lines only: the stream stays line-aligned
                self.lines_dropped += 1
            else:
                client.out += data
        self._flush(self._clients)
        if frame:
            self.frames_sent += 1

    def _flush(self, clients: list[_Client]) -> None:
        """Send what each client's socket takes now (never blocks); a client whose
        connection failed is closed and removed."""
        for client in clients:
            if not client.send():
                client.close()
                if client in self._clients:
                    self._clients.remove(client)

    def _frame_line(self, k: int, t: float, truth: dict[str, np.ndarray]) -> str:
        c = self.config
        samples = []
        for name in self.models:
            T = truth.get(name)
            seen = T is not None and self.noise.visible(name)
            pose = self.noise.perturb(T, name, k) if seen and T is not None else None
            samples.append(
                ModelSample(
                    name,
                    seen,
                    pose,
                    self.noise.targets_seen(name, seen),
                    self.noise.residual() if seen else None,
                )
            )
        line = encode_frame(t, samples, seq=k)
        tool_model = self.models[0] if self.models else "tool"  # the cell lists the tool first
        if c.faults.nan_every and (k + 1) % c.faults.nan_every == 0 and tool_model in truth:
            # a NaN on the wire (Python's json writes the bare token NaN)
            line = _nan_tool(line, tool_model)
        return line


def _nan_tool(line: str, tool: str) -> str:
    import json

    obj = json.loads(line)
    for m in obj["models"]:
        if m["name"] == tool and m.get("visible"):
            m["pos"][0] = math.nan
    return json.dumps(obj, separators=(",", ":")) + "\n"


def wait_for_port(host: str, port: int, timeout_s: float = 5.0) -> None:
    """Block until something listens on ``host:port`` (tests and scripts)."""
    deadline = time.monotonic() + timeout_s
    while True:
        try:
            socket.create_connection((host, port), timeout=0.2).close()
            return
        except OSError:
            if time.monotonic() > deadline:
                raise
            time.sleep(0.02)
