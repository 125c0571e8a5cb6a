"""Device interfaces: the runtime-checkable Protocols every tracker, robot,
controller and registrar satisfies, real or simulated alike, and the context a
plugin factory receives.

Units: mm and degrees at the interface; poses as 4×4 transforms named ``a2b``.
"""

from __future__ import annotations

import logging
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Protocol, runtime_checkable

import numpy as np

from dpc.clock import Clock
from dpc.records import Correction, Measurement, PoseError


@dataclass
class DeviceContext:
    """What a plugin factory gets besides its validated config.

    ``clock`` is the job's clock (simulated or real); ``seed`` the simulation seed
    (None: not reproducible); ``resources`` a per-job blackboard through which
    cooperating plugins share one object (the simulated cell shares its world this
    way): use :meth:`shared`.
    """

    clock: Clock
    seed: int | None = None
    resources: dict[str, Any] = field(default_factory=dict)
    part: Any = None
    """The recipe's part description (:class:`dpc.part.PartSpec`), or None."""
    base_dir: Path | None = None
    """The recipe's folder: resolve relative file names of a plugin config against it."""
    log: logging.Logger = field(default_factory=lambda: logging.getLogger("dpc"))

    def shared(self, key: str, factory: Callable[[], Any]) -> Any:
        """The per-job object under ``key``, created by ``factory()`` on first use."""
        if key not in self.resources:
            self.resources[key] = factory()
        return self.resources[key]

    def rng(self, stream: str) -> np.random.Generator:
        """A random generator for a named stream, deterministic from ``seed``."""
        entropy = [self.seed] if self.seed is not None else None
        key = [ord(c) for c in stream]
        return np.random.default_rng(np.random.SeedSequence(entropy, spawn_key=key))


@runtime_checkable
class Tracker(Protocol):
    """An optical tracker giving poses of named models in its sensor frame (mm)."""

    rate_hz: float
    """Nominal frame rate (29 Hz for a C-Track)."""

    def connect(self) -> None: ...

    def read(self, timeout_s: float) -> Measurement:
        """Block until the next frame and return it; raise
        :class:`dpc.errors.TrackingLost` when none arrives within ``timeout_s``."""
        ...

    def close(self) -> None:
        """Release the device; idempotent."""
        ...


@runtime_checkable
class Prober(Protocol):
    """Optional tracker capability: a hand-held probe (HandyProbe) measured by the tracker."""

    def probe(self, feature: str, count: int) -> np.ndarray:
        """``count`` probed 3-D points (N×3, mm, sensor frame) on ``feature``
        (e.g. ``"cube/H1"``: the rim of hole H1 of model cube)."""
        ...


@runtime_checkable
class GroundTruth(Protocol):
    """Optional capability of simulated trackers: the true poses, for reports only.

    The engine never uses ground truth to control; it only reports it.
    """

    def true_poses(self) -> dict[str, np.ndarray]:
        """True ``model2sensor`` of every model now (visible or not), mm."""
        ...


@dataclass(frozen=True)
class JogTarget:
    """Where an operator is asked to jog the tool during teaching.

    ``kind`` is ``"tip_on_point"`` (the TCP touches a fixed point; ``point_uframe``
    in mm, ``wpr_deg`` the tool orientation to use) or ``"hole_approach"`` (the tool
    over the centre of ``hole`` of ``part``, its Z along the hole axis, ``standoff_mm``
    above the mouth). ``description`` is what a real robot plugin shows the operator.
    """

    kind: str
    description: str
    point_uframe: tuple[float, float, float] | None = None
    wpr_deg: tuple[float, float, float] | None = None
    part: str | None = None
    hole: str | None = None
    standoff_mm: float = 0.0


@runtime_checkable
class Robot(Protocol):
    """A robot taking incremental uframe offsets (Fanuc DPM semantics).

    Poses are ``tool2uframe`` as the robot controller believes them (its nominal
    kinematics), mm.
    """

    itp_s: float
    """Interpolation period of the offset stream (8 ms for a Fanuc)."""

    def connect(self) -> None: ...

    def pose(self) -> np.ndarray:
        """Commanded ``tool2uframe`` including the offsets applied so far."""
        ...

    def flange_pose(self) -> np.ndarray:
        """Commanded ``flange2uframe`` (what the pendant shows with tool frame 0)."""
        ...

    def move_to(self, tool2uframe: np.ndarray) -> None:
        """Move (blocking, FINE) to a commanded pose."""
        ...

    def move_tool(self, offset2tool: np.ndarray) -> None:
        """Move (blocking) by an offset in the tool frame (``Tool_Offset``), e.g. insertion along Z."""
        ...

    def set_tcp(self, tool2flange: np.ndarray) -> None:
        """Set the active tool frame (TCP)."""
        ...

    def start_tracking(self) -> None:
        """Enter stationary tracking at the current FINE point; offsets may now be applied."""
        ...

    def apply(self, correction: Correction) -> None:
        """Queue an incremental offset in uframe; consumed at most the per-ITP limits."""
        ...

    def pending(self) -> Correction:
        """The part of the queued offsets not yet executed."""
        ...

    def stop_tracking(self, *, force: bool = False) -> None:
        """Send the sync signal: tracking ends, the program goes on. Refuses
        (DeviceError) while offsets are pending unless ``force`` discards them."""
        ...

    def io(self, signal: str) -> bool:
        """Read a digital signal by name (e.g. ``"DO[1]"``: robot waits at the tracking point)."""
        ...

    def jog(self, target: JogTarget) -> None:
        """Bring the tool to a teaching target (an operator on a real robot; exact in simulation)."""
        ...

    def close(self) -> None:
        """Release the robot; idempotent."""
        ...


@runtime_checkable
class Controller(Protocol):
    """Turns a filtered uframe pose error into the next incremental correction."""

    def reset(self) -> None:
        """Forget all state (called at the start of every hole)."""
        ...

    def update(self, error: PoseError, dt_s: float) -> Correction:
        """Correction (mm, deg, uframe) for the error (mm, deg, uframe) measured
        ``dt_s`` seconds after the previous update (0 on the first)."""
        ...


@dataclass(frozen=True)
class Registration:
    """Result of registering a part model to a point cloud."""

    part2cloud: np.ndarray
    rmse_mm: float
    fitness: float
    ambiguity: float | None = None
    details: dict[str, Any] = field(default_factory=dict)


@runtime_checkable
class Registrar(Protocol):
    """Locates a part (described by a part description) in a point cloud."""

    def register(self, cloud: Any, part: Any) -> Registration: ...
