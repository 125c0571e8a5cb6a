"""The ``ctrack`` tracker: a :class:`dpc.devices.Tracker` over a ``dpc-ctrack/1``
stream (TCP) or a recording (replay).

``read(timeout_s)`` returns the newest *fresh* frame as a
:class:`dpc.records.Measurement`:

- frames are checked by the protocol parser (a bad line is dropped and counted; a
  bad model is invisible, with a reason in :meth:`CTrackTracker.visibility`);
- a frame whose device time does not increase is dropped; of the frames that
  arrived together only the newest is used, and only if it is younger than
  ``max_age_s`` (a frame that waited in a buffer describes the past);
- when no fresh frame has arrived for ``stale_periods`` frame periods, ``read``
  returns a **stale** measurement (``stale=True``, no poses): the engine holds its
  corrections. A stale measurement is repeated every stale period while the stream
  is silent; once there has been no fresh frame for ``timeout_s`` (or the call has
  waited that long) ``read`` raises :class:`dpc.errors.TrackingLost` with what it
  knows (connection, last problem);
- with ``reference`` (dynamic referencing, thesis §3.3) every pose is
  ``model2ref = inv(ref2sensor) · model2sensor`` from the same frame, so the sensor
  may move; a frame without a valid reference has no visible model.
"""

from __future__ import annotations

import logging
import math
from collections.abc import Callable
from typing import Any

import numpy as np

from dpc.clock import Clock
from dpc.errors import ConfigError, TrackingLost
from dpc.records import Measurement
from dpc.spatial import invert

from .config import CTrackConfig
from .protocol import Frame, Hello, Limits, Message
from .stream import SlidingMin, StreamStats, TcpSource

FrameListener = Callable[[Frame], None]


class CTrackTracker:
    """The C-Track tracker; satisfies :class:`dpc.devices.Tracker`."""

    def __init__(
        self,
        config: CTrackConfig,
        clock: Clock,
        source: Any,
        *,
        stats: StreamStats | None = None,
        shared_clock: bool = False,
        log: logging.Logger | None = None,
    ) -> None:
        self.config = config
        self.clock = clock
        self.source = source
        self.stats = stats or StreamStats()
        self.log = log or logging.getLogger("dpc.ctrack")
        self.rate_hz = float(config.rate_hz)
        self.shared_clock = shared_clock
        self.last_frame: Frame | None = None
        """The frame behind the last fresh measurement (per-model targets, residuals, problems)."""
        self.listeners: list[FrameListener] = []
        """Called with every valid frame received (renamed, before the freshness checks)."""
        self._connected = False
        self._fresh: Frame | None = None
        self._last_event = 0.0
        self._last_fresh = 0.0
        self._returned_at = 0.0
        self._last_ts: float | None = None
        self._last_t = -math.inf
        self._last_seq: int | None = None
        self._offset = SlidingMin(256)
        self._warned: set[str] = set()
        self._accept_names = (
            set(config.models) | ({config.reference} if config.reference else set())
            if config.models
            else None
        )
        self._recorder = None
        if hasattr(source, "on_connect"):
            source.on_connect.append(self._on_connect)

    # -- Tracker ----------------------------------------------------------------------

    @property
    def latency_s(self) -> float | None:
        """Mean age of the frames used (exposure → read), if any arrived."""
        lat = self.stats.latency_s()
        return None if lat is None else lat["mean"]

    @property
    def stale_s(self) -> float:
        return self.config.stale_periods / self.rate_hz

    def connect(self) -> None:
        if self._connected:
            return
        self.source.open()
        if self.config.record:
            from .recording import RecordingWriter

            self._recorder = RecordingWriter(
                self.config.record,
                rate_hz=self.rate_hz,
                models=self.config.models or (),
                source=self.source.description,
            )
            self.listeners.append(self._recorder.write)
        self._connected = True
        self._last_event = self._last_fresh = self._returned_at = self.clock.now()

    def read(self, timeout_s: float) -> Measurement:
        if not self._connected:
            self.connect()
        start = self.clock.now()
        deadline = start + timeout_s
        if start - self._returned_at > self.stale_s:
            # the caller paused (e.g. during a robot move): tracking is lost only after
            # timeout_s of silence while it reads, not because of the pause
            self._last_fresh = max(self._last_fresh, start)
        try:
            return self._read(start, deadline, timeout_s)
        finally:
            self._returned_at = self.clock.now()

    def _read(self, start: float, deadline: float, timeout_s: float) -> Measurement:
        while True:
            self._take(self.source.poll(self.clock.now()))  # whatever has arrived
            if self.source.fatal is not None:
                raise self.source.fatal
            if self._fresh is not None:
                frame, self._fresh = self._fresh, None
                self.last_frame = frame
                return self.measurement(frame)
            now = self.clock.now()
            if getattr(self.source, "ended", False):
                raise TrackingLost(
                    f"{self.source.description}: end of the recording ({len(self.source.recording.frames)} frames)"
                )
            # silence counts only for a read long enough to judge it (≥ the stale time): a
            # loop that reads for a few ms between the offsets it streams is not "lost"
            # because the last frame came 10 ms ago — its read just ends at the deadline
            judges_silence = timeout_s >= self.stale_s
            if now >= deadline or (judges_silence and now - self._last_fresh >= timeout_s):
                raise TrackingLost(self._lost_message(timeout_s))
            stale_at = self._last_event + self.stale_s
            if now >= stale_at:
                self._last_event = now
                self.stats.stale_events += 1
                # before the first fresh frame, vouch for nothing newer than max_age_s ago:
                # a frame read later and accepted (age ≤ max_age_s) is then never stamped
                # before this measurement (its exposure may precede `now` by its latency)
                ts = self._last_ts if self._last_ts is not None else now - self.config.max_age_s
                return Measurement(timestamp=ts, poses={}, received=now, stale=True)
            lost_at = self._last_fresh + timeout_s if judges_silence else deadline
            self._take(self.source.poll(min(deadline, stale_at, lost_at)))

    def close(self) -> None:
        self.source.close()
        if self._recorder is not None:
            self._recorder.close(self.stats.as_dict())
            self.listeners.remove(self._recorder.write)
            self._recorder = None
        self._connected = False

    # -- extras ------------------------------------------------------------------------

    def visibility(self) -> dict[str, str | None]:
        """Per model of the last fresh frame (and every model the config expects):
        None if visible, else why not."""
        f = self.last_frame
        if f is None:
            return {}
        ref = self.config.reference
        ref_ok = ref is None or (ref in f.models and f.models[ref].visible)
        out: dict[str, str | None] = {}
        for name, s in f.models.items():
            if name == ref:
                continue
            if not s.visible:
                out[name] = s.problem or "not visible"
            elif not ref_ok:
                out[name] = f"reference {ref!r} not visible"
            else:
                out[name] = None
        for name in self.config.models or ():
            if name not in out and name != ref:
                out[name] = "not reported by the bridge"
        return out

    @property
    def hello(self) -> Hello | None:
        return self.source.hello

    def measurement(self, frame: Frame) -> Measurement:
        """The :class:`Measurement` of a frame (referenced if configured)."""
        ts = frame.timestamp if frame.timestamp is not None else frame.t
        ref = self.config.reference
        residual = {
            n: s.residual_mm
            for n, s in frame.models.items()
            if s.residual_mm is not None and n != ref
        }
        inv_ref = None
        if ref is not None:
            r = frame.models.get(ref)
            if r is None or not r.visible or r.pose is None:
                return Measurement(
                    timestamp=ts, poses={}, received=frame.received, residual_mm=residual
                )
            inv_ref = invert(r.pose)
        poses: dict[str, np.ndarray] = {}
        for name, s in frame.models.items():
            if name == ref or not s.visible or s.pose is None:
                continue
            poses[name] = inv_ref @ s.pose if inv_ref is not None else s.pose
        return Measurement(timestamp=ts, poses=poses, received=frame.received, residual_mm=residual)

    # -- internals ---------------------------------------------------------------------

    def _on_connect(self) -> None:
        """A (re)connection: the device clock and numbering start afresh."""
        self._last_t = -math.inf
        self._last_seq = None
        self._offset.clear()

    def _take(self, messages: list[Message]) -> None:
        newest: Frame | None = None
        for msg in messages:
            if isinstance(msg, Hello):
                if msg.rate_hz:
                    self.rate_hz = msg.rate_hz
                continue
            if not isinstance(msg, Frame):
                continue
            if msg.t <= self._last_t:
                self.stats.out_of_order += 1
                continue
            self._last_t = msg.t
            if msg.seq is not None:
                if self._last_seq is not None and msg.seq > self._last_seq + 1:
                    self.stats.seq_gaps += msg.seq - self._last_seq - 1
                self._last_seq = msg.seq
            frame = self._rename(msg)
            received = frame.received if frame.received is not None else self.clock.now()
            frame.received = received
            if self.shared_clock:
                frame.timestamp = frame.t
            else:
                frame.timestamp = (
                    frame.t + self._offset.add(received - frame.t) - self.config.latency_s
                )
            self.stats.add_frame(frame.t)
            for listener in self.listeners:
                listener(frame)
            newest = frame
        if newest is None:
            return
        assert newest.received is not None and newest.timestamp is not None
        age = newest.received - newest.timestamp
        if age > self.config.max_age_s:
            self.stats.late_frames += 1
            self.stats.last_problem = f"frame exposed {age:.3f} s before it was read (max_age_s {self.config.max_age_s:g})"
            return
        self.stats.add_age(age)
        self._fresh = newest
        self._last_event = self._last_fresh = newest.received
        self._last_ts = newest.timestamp

    def _rename(self, frame: Frame) -> Frame:
        rename = self.config.rename
        accept = self._accept_names
        if not rename and accept is None:
            return frame
        models = {}
        for name, s in frame.models.items():
            new = rename.get(name, name)
            if accept is not None and new not in accept:
                self.stats.ignored_models += 1
                if new not in self._warned:
                    self._warned.add(new)
                    self.log.warning(
                        "ctrack: ignoring model %r (not in models: %s)", new, sorted(accept)
                    )
                continue
            if new != name:
                s.name = new
            models[new] = s
        frame.models = models
        return frame

    def _lost_message(self, timeout_s: float) -> str:
        parts = [f"no fresh frame from the {self.source.description} within {timeout_s:g} s"]
        if self._last_ts is not None:
            parts.append(f"last fresh frame {self.clock.now() - self._last_fresh:.2f} s ago")
        else:
            parts.append("no fresh frame since connecting")
        if hasattr(self.source, "connected") and not self.source.connected:
            parts.append("not connected" + (" (reconnecting)" if self.config.reconnect else ""))
        if self.stats.last_problem:
            parts.append(f"last problem: {self.stats.last_problem}")
        return "; ".join(parts)


class LoopbackCTrackTracker(CTrackTracker):
    """The ``ctrack`` tracker reading an in-process emulator of the job's simulated
    cell. It also offers the cell's ground truth (:class:`dpc.devices.GroundTruth`,
    for reports only) and its hand probe (:class:`dpc.devices.Prober`), in the frame
    the measurements use."""

    def __init__(
        self,
        config: CTrackConfig,
        clock: Clock,
        source: TcpSource,
        *,
        emulator: Any,
        cell: Any,
        **kw: Any,
    ) -> None:
        super().__init__(config, clock, source, **kw)
        self.emulator = emulator
        self.cell = cell

    def models(self) -> list[str]:
        """The models the emulated cell streams (:class:`dpc.devices.ModelCatalog`)."""
        return list(self.cell.models)

    def connect(self) -> None:
        if self._connected:
            return
        self.cell.serialise()
        port = self.emulator.start()
        self.source.port = port
        super().connect()

    def read(self, timeout_s: float) -> Measurement:
        if self.emulator.error is not None:
            exc = self.emulator.error
            raise TrackingLost(
                f"the in-process C-Track emulator failed: {type(exc).__name__}: {exc}"
            )
        return super().read(timeout_s)

    def close(self) -> None:
        try:
            super().close()
        finally:
            self.emulator.stop()

    def _to_measurement_frame(
        self, poses: dict[str, np.ndarray]
    ) -> tuple[dict[str, np.ndarray], np.ndarray | None]:
        ref = self.config.reference
        names = {self.config.rename.get(k, k): v for k, v in poses.items()}
        if ref is None:
            return names, None
        if ref not in names:
            return {}, None
        inv_ref = invert(names[ref])
        return {k: inv_ref @ v for k, v in names.items() if k != ref}, inv_ref

    def true_poses(self) -> dict[str, np.ndarray]:
        """True pose of every model now, in the measurement frame (sensor or reference)."""
        return self._to_measurement_frame(self.cell.true_poses())[0]

    def probe(self, feature: str, count: int) -> np.ndarray:
        pts = self.cell.probe(feature, count)
        if self.config.reference is None:
            return pts
        _, inv_ref = self._to_measurement_frame(self.cell.true_poses())
        if inv_ref is None:
            raise TrackingLost(
                f"probing {feature}: the reference {self.config.reference!r} is not in the cell"
            )
        return (inv_ref[:3, :3] @ pts.T).T + inv_ref[:3, 3]


def _limits(config: CTrackConfig) -> Limits:
    lim = config.limits
    return Limits(lim.max_range_mm, lim.min_targets, lim.max_residual_mm)


def make_ctrack_tracker(config: CTrackConfig, context: Any) -> CTrackTracker:
    """Factory of the ``ctrack`` tracker."""
    log = getattr(context, "log", None) or logging.getLogger("dpc.ctrack")
    if config.record and hasattr(context, "path"):  # confined like every recipe path
        config = config.model_copy(update={"record": str(context.path(config.record, write=True))})
    stats = StreamStats()
    limits = _limits(config)
    if config.source == "replay":
        from .recording import ReplaySource, load_recording

        assert config.replay is not None
        path = context.path(config.replay.path) if hasattr(context, "path") else config.replay.path
        rec = load_recording(path, config.replay.columns, limits)
        r = config.replay
        source = ReplaySource(rec, context.clock, timing=r.timing, speed=r.speed, loop=r.loop)
        cfg = config.model_copy(update={"rate_hz": rec.rate_hz or config.rate_hz})
        return CTrackTracker(cfg, context.clock, source, stats=stats, shared_clock=True, log=log)
    if getattr(context.clock, "simulated", False):
        raise ConfigError(
            "the ctrack tracker's live stream runs in real time, but the recipe's clock is simulated",
            hint="set `clock: real` in the recipe, or play a recording (source: replay)",
        )
    shared = config.device_clock == "shared" or (
        config.device_clock == "auto" and config.emulator is not None
    )
    source = TcpSource(
        config.host,
        config.port,
        context.clock,
        limits=limits,
        stats=stats,
        connect_timeout_s=config.connect_timeout_s,
        reconnect=config.reconnect,
        reconnect_interval_s=config.reconnect_interval_s,
        log=log,
    )
    if config.emulator is None:
        return CTrackTracker(
            config, context.clock, source, stats=stats, shared_clock=shared, log=log
        )
    from .emulator import Emulator, SimCell

    emu_cfg = config.emulator
    if context.part is None:
        raise ConfigError("the in-process C-Track emulator needs the recipe's part description")
    cell = SimCell(emu_cfg, context)
    emulator = Emulator(
        emu_cfg,
        cell.sample,
        cell.models,
        clock=context.clock,
        rng=context.rng("ctrack.emulator"),
        host=config.host,
        port=config.port,
    )
    return LoopbackCTrackTracker(
        config,
        context.clock,
        source,
        emulator=emulator,
        cell=cell,
        stats=stats,
        shared_clock=shared,
        log=log,
    )
