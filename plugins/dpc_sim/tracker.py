"""The simulated optical tracker: a C-Track-like sensor seeing the TRUE tool and
part of the simulated cell at 29 Hz, with the noise of thesis §3.4, latency and
occasional loss of sight. Frames are exposed at exact simulated instants (the clock
runs a callback at each exposure), so latency and motion blur of the loop are
faithful. It also simulates a tracked hand probe (HandyProbe) and offers the
ground truth for reports.
"""

from __future__ import annotations

from collections import deque

import numpy as np
from pydantic import ConfigDict, Field

from dpc.clock import SimClock
from dpc.devices import DeviceContext
from dpc.errors import ConfigError, DpcError, TrackingLost
from dpc.quantities import Count, NonNegative, Number
from dpc.records import Measurement
from dpc.response import TrackerResponse
from dpc.spatial import invert, matrix_from_rotvec, pose_from_xyzwpr

from .noise import CorrelatedNoise, TrackerDynamicsConfig
from .part_motion import PartMotion, PartMotionConfig

XYZWPR = tuple[Number, Number, Number, Number, Number, Number]

_TRUTHS_KEPT = 2048
"""Exposures whose true poses the tracker keeps for :meth:`SimTracker.true_poses_at`
(70 s at 29 Hz: longer than any teach window)."""


class SimTrackerConfig(TrackerDynamicsConfig):
    """Simulated tracker (defaults: a Creaform C-Track as measured in thesis §3.4)."""

    model_config = ConfigDict(extra="forbid", allow_inf_nan=False)

    rate_hz: Number = Field(
        29.0, gt=0, le=1000, description="frame rate (Hz); the C-Track runs at 29 Hz"
    )
    noise_mm: tuple[NonNegative, NonNegative, NonNegative] = Field(
        (0.011, 0.009, 0.021),
        description="σ of the position noise along the sensor X, Y, Z axes (mm); §3.4 p-p 0.06/0.05/0.12",
    )
    noise_deg: Number = Field(
        0.003, ge=0, description="σ of the orientation noise about each axis (deg)"
    )
    noise_scale: Number = Field(
        1.0, ge=0, description="multiplies all noise (0: a perfect tracker)"
    )
    dropout_prob: Number = Field(
        0.002, ge=0, le=1, description="probability per frame and model that an occlusion starts"
    )
    dropout_frames: Count = Field(3, ge=1, description="mean length of an occlusion (frames)")
    never_sees: list[str] = Field(
        default_factory=list, description="models that are never visible (fault injection)"
    )
    nan_every: Count = Field(
        0,
        ge=0,
        description="every N-th frame carries NaN in the tool pose (fault injection; 0: off)",
    )
    tool_model: str | None = Field(
        None,
        description="model name of the tool (origin at the true TCP); null: the recipe's "
        "models.tool",
    )
    part_model: str | None = Field(
        None,
        description="model name of the part (origin at the part centre); null: the recipe's "
        "models.part (by default the part's name)",
    )
    sensor_pose: XYZWPR | None = Field(
        None,
        description="sensor2world [X,Y,Z,W,P,R] (mm, deg); default: 2.5 m in front of the robot, facing it",
    )
    part_pose: XYZWPR = Field(
        (1100.0, 0.0, -250.0, 0.0, 0.0, 0.0),
        description="initial part2world [X,Y,Z,W,P,R] (mm, deg)",
    )
    part_motion: PartMotionConfig = Field(
        default_factory=PartMotionConfig, description="how the part moves"
    )
    probe_noise_mm: Number = Field(0.01, ge=0, description="σ of a probed point (mm)")
    probe_time_s: Number = Field(0.5, ge=0, description="operator time per probed point (s)")


class SimTracker:
    """Simulated tracker; satisfies :class:`dpc.devices.Tracker`, ``Prober``,
    ``GroundTruth``, ``ExposureTruth``, ``ModelCatalog`` and ``RobotPairing``. ``config`` has
    its model names resolved (:func:`resolve_model_names`)."""

    def __init__(
        self, config: SimTrackerConfig, world, clock: SimClock, rng: np.random.Generator
    ) -> None:
        self.config = config
        self.world = world
        self.clock = clock
        self.rate_hz = config.rate_hz
        self.response: TrackerResponse = config.response
        self.latency_s = self.response.latency_s
        self._rng = rng
        self._noise = CorrelatedNoise(rng, self.response.noise_correlation)
        self._frames: deque[Measurement] = deque(maxlen=64)
        self._truths: dict[float, dict[str, np.ndarray]] = {}  # exposure time → truth
        self._next_index = 0
        self._t0 = clock.now()
        self._occluded: dict[str, int] = {}
        self._connected = False
        self._last_returned = -np.inf
        self._sigma_mm = np.asarray(config.noise_mm) * config.noise_scale
        self._world2sensor: tuple[np.ndarray, np.ndarray] | None = None
        self._sigma_rad = np.deg2rad(config.noise_deg) * config.noise_scale

    # -- RobotPairing ------------------------------------------------------------

    def pairing_problem(self, robot: object, robot_name: str) -> DpcError | None:
        """Why this tracker cannot see ``robot``'s tool (:mod:`dpc_sim.virtual_cell`), or None."""
        from .virtual_cell import pairing_problem

        return pairing_problem(self.world, robot, robot_name)

    # -- Tracker -------------------------------------------------------------------

    def connect(self) -> None:
        if not self._connected:
            self._connected = True
            self._t0 = self.clock.now()
            self._next_index = 0
            if self._event_driven:
                self._schedule_next()

    @property
    def _event_driven(self) -> bool:
        """With a :class:`SimClock` frames are exposed by clock events; with a real
        clock (emulators, loopback tests) they are exposed when read."""
        return isinstance(self.clock, SimClock)

    def read(self, timeout_s: float) -> Measurement:
        """The newest frame delivered since the last read; waits for the next one if
        none is new. Raises TrackingLost after ``timeout_s`` without a frame."""
        if not self._connected:
            self.connect()
        deadline = self.clock.now() + timeout_s
        while True:
            now = self.clock.now()
            fresh = [f for f in self._frames if self._last_returned < f.received <= now]
            if not self._event_driven:
                # real time: a frame delivered while nobody read, more than two periods
                # ago, is one a real tracker would have superseded by newer frames (which
                # the simulation exposes only while a reader waits): not returned
                fresh = [f for f in fresh if f.received > now - 2.0 / self.rate_hz]
            if fresh:
                frame = fresh[-1]
                self._last_returned = frame.received
                return frame
            if self._event_driven:
                t_next = self._next_delivery()
                if t_next > deadline:
                    self.clock.sleep_until(deadline)
                    raise TrackingLost(f"simulated tracker: no frame within {timeout_s:.3f} s")
                self.clock.sleep_until(t_next)
                continue
            # real time: every frame is exposed at its exposure time while a reader waits,
            # also while an earlier one is still in flight (latency longer than a frame
            # period) and also when the reader waits less than the latency (a loop that
            # streams offsets between frames) — never ahead of its time (it would show the
            # robot before the caller's move). A frame due while nobody read for more than
            # a period is lost, as one a real tracker's client did not take.
            t_exp = self._exposure_time(self._due_index(now))
            in_flight = [f.received for f in self._frames if f.received > now]
            t_del = min(in_flight) if in_flight else t_exp + self.latency_s
            if min(t_exp, t_del) > deadline:
                self.clock.sleep_until(deadline)
                raise TrackingLost(f"simulated tracker: no frame within {timeout_s:.3f} s")
            if t_exp <= t_del:
                self.clock.sleep_until(t_exp)
                self._expose()
            else:
                self.clock.sleep_until(t_del)

    def _due_index(self, now: float) -> int:
        """Real time: the index of the next frame to expose — the next one on the frame
        grid, or one whose time passed less than a period ago (the reader was busy, or
        woken late by a loaded machine: the frame is taken now and stamped now, so its
        timestamp is the instant the simulated cell was seen)."""
        late = int(np.ceil((now - self._t0) * self.rate_hz - 1.0))
        self._next_index = max(self._next_index, late)
        return self._next_index

    def close(self) -> None:
        self._connected = False

    # -- ModelCatalog --------------------------------------------------------------

    def models(self) -> list[str]:
        """The tool and the part model: what this simulated sensor sees."""
        return [str(self.config.tool_model), str(self.config.part_model)]

    # -- GroundTruth ---------------------------------------------------------------

    def true_poses(self) -> dict[str, np.ndarray]:
        """True ``model2sensor`` of the tool and the part now (mm)."""
        return self._true_poses()

    def true_poses_at(self, timestamp_s: float) -> dict[str, np.ndarray] | None:
        """True ``model2sensor`` (mm) of the tool and the part at the exposure of the
        frame stamped ``timestamp_s`` (the last ``_TRUTHS_KEPT`` frames); None if unknown."""
        return self._truths.get(timestamp_s)

    # -- Prober --------------------------------------------------------------------

    def probe(self, feature: str, count: int) -> np.ndarray:
        """``count`` points (mm, sensor frame) probed on the rim of a hole: feature
        ``"<part model>/<hole id>"``."""
        model, _, hole_id = feature.partition("/")
        if model != self.config.part_model or not hole_id:
            raise ConfigError(
                f"simulated probe: unknown feature {feature!r}",
                hint=f"use '{self.config.part_model}/<hole id>'",
            )
        part = self.world.part_spec
        hole = part.hole(hole_id)
        hole2part = part.hole2part(hole_id)
        radius = hole.diameter / 2.0
        angles = np.linspace(0.0, 2 * np.pi, count, endpoint=False) + self._rng.uniform(
            0, 2 * np.pi
        )
        angles = angles + self._rng.normal(0.0, 0.05, count)
        local = np.column_stack(
            [radius * np.cos(angles), radius * np.sin(angles), np.zeros(count), np.ones(count)]
        )
        self.clock.sleep(self.config.probe_time_s * count)
        part2sensor = invert(self.world.sensor2world) @ self.world.part2world(self.clock.now())
        pts = (part2sensor @ hole2part @ local.T).T[:, :3]
        return pts + self._rng.normal(
            0.0, self.config.probe_noise_mm * self.config.noise_scale, pts.shape
        )

    # -- internals -----------------------------------------------------------------

    def _exposure_time(self, index: int) -> float:
        return self._t0 + index / self.rate_hz

    def _next_delivery(self) -> float:
        """When the next frame not yet delivered arrives: a buffered one still in
        flight (latency longer than a frame period), else the next exposure."""
        now = self.clock.now()
        in_flight = [f.received for f in self._frames if f.received > now]
        return (
            min(in_flight) if in_flight else self._exposure_time(self._next_index) + self.latency_s
        )

    def _schedule_next(self) -> None:
        self.clock.call_at(self._exposure_time(self._next_index), self._expose)

    def _expose(self) -> None:
        if not self._connected:
            return
        t = self._exposure_time(self._next_index)
        if not self._event_driven:  # real time: taken now (a late wake-up), not on the grid
            t = max(t, self.clock.now())
        self._next_index += 1
        if self._event_driven:
            self._schedule_next()
        truth = self._true_poses()
        poses: dict[str, np.ndarray] = {}
        for name, T in truth.items():
            if self._visible(name):
                poses[name] = self._noisy(name, T, self._next_index)
        c = self.config
        if c.nan_every and self._next_index % c.nan_every == 0 and c.tool_model in poses:
            poses[c.tool_model] = np.full((4, 4), np.nan)
        frame = Measurement(timestamp=t, poses=poses, received=t + self.latency_s)
        self._frames.append(frame)
        self._truths[t] = truth
        if len(self._truths) > _TRUTHS_KEPT:
            del self._truths[next(iter(self._truths))]

    def _true_poses(self) -> dict[str, np.ndarray]:
        s2w = self.world.sensor2world
        if self._world2sensor is None or self._world2sensor[0] is not s2w:
            self._world2sensor = (s2w, invert(s2w))  # per placement (reassigned, not mutated)
        sensor2world_inv = self._world2sensor[1]
        out: dict[str, np.ndarray] = {}
        robot = self.world.robot
        if robot is not None:
            out[self.config.tool_model] = sensor2world_inv @ robot.true_tool2world()
        out[self.config.part_model] = sensor2world_inv @ self.world.part2world(self.clock.now())
        return out

    def _visible(self, model: str) -> bool:
        if model in self.config.never_sees:
            return False
        left = self._occluded.get(model, 0)
        if left > 0:
            self._occluded[model] = left - 1
            return False
        if self.config.dropout_prob and self._rng.random() < self.config.dropout_prob:
            self._occluded[model] = int(self._rng.geometric(1.0 / self.config.dropout_frames)) - 1
            return False
        return True

    def _noisy(self, name: str, T: np.ndarray, frame: int) -> np.ndarray:
        """The measured pose: AR(1) noise (white for the ideal preset) along the sensor
        axes and a small rotation pre-multiplied (marginal σ of the config)."""
        if not self._sigma_mm.any() and not self._sigma_rad:
            return T.copy()
        rv = self._noise.draw(f"{name}:rot", self._sigma_rad, frame)
        dR = matrix_from_rotvec(rv)
        out = T.copy()
        out[:3, :3] = dR @ T[:3, :3]
        out[:3, 3] = T[:3, 3] + self._noise.draw(f"{name}:pos", self._sigma_mm, frame)
        return out


def resolve_model_names(config: SimTrackerConfig, context: DeviceContext) -> SimTrackerConfig:
    """``config`` with its model names filled from the recipe (``context.models``)
    where the config leaves them null."""
    return config.model_copy(
        update={
            "tool_model": config.tool_model or context.models.tool,
            "part_model": config.part_model or context.part_model(),
        }
    )


def make_sim_tracker(config: SimTrackerConfig, context: DeviceContext) -> SimTracker:
    """Factory of the ``sim`` tracker: joins (or creates) the simulated world of the job."""
    from .world import SimWorld, default_sensor2world

    if context.part is None:
        raise ConfigError("the simulated tracker needs the recipe's part description")
    config = resolve_model_names(config, context)
    world = context.shared("dpc_sim.world", lambda: SimWorld(clock=context.clock))
    motion = PartMotion(
        config.part_motion, pose_from_xyzwpr(config.part_pose), context.rng("sim.part")
    )
    world.part_spec = context.part
    world.part2world = motion.part2world
    world.part_motion = motion
    world.on_gross_move.append(motion.on_gross_move)
    world.sensor2world = (
        pose_from_xyzwpr(config.sensor_pose) if config.sensor_pose else default_sensor2world()
    )

    def approach2world(part: str, hole: str, standoff_mm: float) -> np.ndarray:
        return motion.part2world(context.clock.now()) @ context.part.approach2part(
            hole, standoff_mm
        )

    world.approach2world = approach2world
    return SimTracker(config, world, context.clock, context.rng("sim.tracker"))
