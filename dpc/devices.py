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
from dpc.errors import ConfigError, DpcError
from dpc.paths import PathPolicy
from dpc.records import Correction, Measurement, PoseError


@dataclass(frozen=True)
class ModelNames:
    """The tracker model names a recipe uses (``models:``): ``tool`` for the robot tool,
    ``part`` for the work-piece (None: the part is not tracked, e.g. probed). A tracker
    that simulates or emulates the cell names its models after these unless its config
    says otherwise, so a recipe states each name once."""

    tool: str = "tool"
    part: str | None = None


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
    response: Any = None
    """Set by the job: the cell's response model ``(RobotResponse, TrackerResponse)``
    (:mod:`dpc.response`) from the recipe's ``estimator.response``, for controllers that
    tune themselves from it; None outside a job (use the nominal preset)."""
    builder: Callable[[str, Any], Any] | None = None
    """Set by the job: ``builder(kind, ref)`` makes another device from a
    :class:`dpc.recipe.schema.PluginRef` (a wrapping controller builds its inner one)."""
    models: ModelNames = field(default_factory=ModelNames)
    """The recipe's tracker model names (``models:``; the part's defaults to its name)."""
    check: bool = False
    """True when ``dpc validate`` builds the devices for a dry run: a factory must not
    open connections, start emulators or move anything (``connect()`` is never called);
    it may read files and report what it can see (:class:`ModelCatalog`)."""
    fresh: bool = False
    """True with ``dpc run --fresh``: devices that keep state between runs (learned
    poses) neither read nor write it for this run."""

    def part_model(self) -> str:
        """The tracker model name of the part: the recipe's ``models.part``, else the
        part's name, else ``"cube"`` (no part known)."""
        if self.models.part:
            return self.models.part
        return str(getattr(self.part, "name", None) or "cube")

    paths: PathPolicy | None = None
    """Set by the job: the folders the recipe's file names may resolve into."""

    def path(self, name: str | Path, write: bool = False) -> Path:
        """A file name from a plugin config as a path: ``~`` expanded, and a relative
        name taken relative to the recipe's folder (the working directory when the
        context has no ``base_dir``), like the recipe's own ``part:`` and ``cloud:``.
        In a job the path must lie in a folder the recipe may read (``write``: write)
        — see :mod:`dpc.paths`; else :class:`dpc.errors.ConfigError`."""
        if self.paths is not None:
            return self.paths.resolve(name, what="config file", write=write)
        p = Path(name).expanduser()
        if p.is_absolute() or self.base_dir is None:
            return p
        return Path(self.base_dir) / p

    def build(self, kind: str, ref: Any) -> Any:
        """Another device of ``kind`` ("controller", ...) from a plugin reference
        ``{plugin, config}``, validated and built by the job's plugin manager."""
        if self.builder is None:
            raise ConfigError(
                f"cannot build a {kind} here: this device context has no plugin manager",
                hint="a job's context has one; in tests use dpc.testing.make_context()",
            )
        return self.builder(kind, ref)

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
class ModelCatalog(Protocol):
    """Optional tracker capability: the model names it can report, known before it
    streams (a simulated cell, an emulator, a configured model file). ``dpc validate``
    checks the recipe's ``models`` against it; a tracker that learns its models only
    from the stream (a live bridge) does not offer it."""

    def models(self) -> list[str]:
        """The names of the models this tracker can see (e.g. ``["tool", "cube"]``)."""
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


@runtime_checkable
class ExposureTruth(Protocol):
    """Optional capability of simulated trackers besides :class:`GroundTruth`: the true
    poses at a delivered frame's exposure — the ground truth of what that frame
    measured, for reports only (a mean over frames is compared with the mean of the
    truths at the same instants, not with the truth at some later instant)."""

    def true_poses_at(self, timestamp_s: float) -> dict[str, np.ndarray] | None:
        """True ``model2sensor`` (mm) of every model at the exposure of the frame
        stamped ``timestamp_s`` (s, the tracker's clock); None when that frame is not
        (or no longer) known."""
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

    def apply(self, correction: Correction, measured_at_s: float | None = None) -> None:
        """Queue an incremental offset in uframe; consumed at most the per-ITP limits.

        ``measured_at_s`` is the job clock time (s, :meth:`dpc.clock.Clock.now` scale) at
        which the tracker frame the correction was computed from was taken (None:
        unknown). A robot with a freshness gate refuses (:class:`dpc.errors.DeviceError`)
        a correction whose data is too old."""
        ...

    def pending(self) -> Correction:
        """The part of the queued offsets not yet executed."""
        ...

    def stop_tracking(self, *, force: bool = False) -> None:
        """Send the sync signal: tracking ends, the program goes on. Refuses
        (DeviceError) while offsets are pending unless ``force`` discards them."""
        ...

    def jog(self, target: JogTarget) -> None:
        """Bring the tool to a teaching target (an operator on a real robot; exact in simulation)."""
        ...

    def close(self) -> None:
        """Release the robot; idempotent."""
        ...


@runtime_checkable
class DigitalIO(Protocol):
    """Optional robot capability: digital signals of the controller, by name."""

    def io(self, signal: str) -> bool:
        """Read a digital signal (e.g. ``"DO[1]"`` on a Fanuc: the robot waits at the
        tracking point)."""
        ...


@runtime_checkable
class Identified(Protocol):
    """Optional robot capability: a stable identity of the arm or cell (e.g. the
    controller's serial number). Learned poses and response files are keyed by it."""

    @property
    def identity(self) -> str:
        """A stable id of the arm/cell, e.g. ``"fanuc:E12345"``."""
        ...


def robot_identity(robot: object) -> str | None:
    """The identity of an :class:`Identified` robot, None for one without."""
    return str(robot.identity) if isinstance(robot, Identified) else None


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
class LearnKey:
    """What a learned pose is valid for (thesis §6.1.1). ``robot`` identifies the arm,
    ``tool`` the tracked tool model, ``part``/``hole`` the target; ``mode`` is
    ``"fixed"`` (a pose in the user frame) or ``"part"`` (a correction attached to a
    target that follows a tracked part). ``tool2flange`` (TCP) and ``uframe2sensor``
    (mm) are the frames it was learned in: a learner compares them with a tolerance."""

    robot: str
    tool: str
    part: str
    hole: str
    mode: str
    tool2flange: np.ndarray | None
    uframe2sensor: np.ndarray

    @property
    def id(self) -> str:
        """The exact part of the key: ``robot|tool|part|hole|mode``."""
        return "|".join((self.robot, self.tool, self.part, self.hole, self.mode))


@dataclass(frozen=True)
class Recall:
    """A learned start: command ``start2uframe`` (mm) instead of the nominal start.

    The engine never trusts it blindly: when the first filtered error measured there
    exceeds ``max_error_mm`` / ``max_error_deg`` on any axis, the start is discarded
    and the target corrected from the nominal start (and the learner told).
    """

    start2uframe: np.ndarray
    max_error_mm: float
    max_error_deg: float
    info: dict[str, Any] = field(default_factory=dict)


@runtime_checkable
class PoseLearner(Protocol):
    """Optional controller capability: learned-pose reuse (feed-forward of the first command).

    Poses are ``tool2uframe`` (mm): ``nominal2uframe`` is where the target says the
    tool should go, ``corrected2uframe`` the commanded pose that put it there.
    """

    def recall(self, key: LearnKey, nominal2uframe: np.ndarray) -> Recall | None:
        """The learned start for ``key`` (None: nothing valid learned; say why in
        :attr:`notes`)."""
        ...

    def learn(
        self, key: LearnKey, nominal2uframe: np.ndarray, corrected2uframe: np.ndarray
    ) -> None:
        """Record the corrected commanded pose after a converged correction."""
        ...

    def reject(self, key: LearnKey, reason: str) -> None:
        """The recalled start was wrong (``reason``): do not offer it again."""
        ...

    def notes(self) -> list[str]:
        """Warnings for the report since the last call (file problems, discarded poses)."""
        ...


@dataclass(frozen=True)
class LearnedEntry:
    """One stored learned start, as :class:`LearnedPreview` shows it: the size of its
    correction of the nominal start (mm, deg), how often it was updated, when."""

    correction_mm: float
    correction_deg: float
    updates: int = 1
    updated_at: str | None = None


@dataclass(frozen=True)
class LearnedView:
    """What a learner holds for one recipe, before a run: ``entries`` by hole id
    (only those learned with the recipe's tool and part), ``other`` lines about
    entries that cannot apply (another part version, holes the part lacks),
    ``problem`` when the store is unusable, ``ignored`` when the run ignores it
    (``--fresh``), ``source`` where it is kept (a file, or None: memory)."""

    entries: dict[str, LearnedEntry] = field(default_factory=dict)
    other: list[str] = field(default_factory=list)
    problem: str | None = None
    ignored: str | None = None
    source: str | None = None


@runtime_checkable
class LearnedPreview(Protocol):
    """Optional :class:`PoseLearner` capability: say before the run what it will
    start from, so learned state is never hidden (``dpc validate``, ``dpc run``)."""

    def preview(self, tool: str, part: str, holes: list[str]) -> LearnedView:
        """The stored starts for tracker model ``tool``, part id ``part``
        (``name@digest``) and ``holes``; the match of TCP and user frame is only
        known once they are taught, at run time."""
        ...


@dataclass(frozen=True)
class HoleEstimate:
    """A hole of the part as a registrar located it (cloud frame, mm): ``center`` of
    its mouth, ``axis`` into the part (unit vector), ``measured`` True when the scan
    shows the hole itself (False: predicted from the registered part description)."""

    id: str
    center: tuple[float, float, float]
    axis: tuple[float, float, float]
    measured: bool


@dataclass(frozen=True)
class Registration:
    """Result of registering a part model to a point cloud: ``part2cloud`` (mm), the
    fit's ``rmse_mm`` and ``fitness`` (0–1), the ``ambiguity`` of the pose (None:
    not known), the ``holes`` it located, and free-form ``details`` for the report."""

    part2cloud: np.ndarray
    rmse_mm: float
    fitness: float
    ambiguity: float | None = None
    details: dict[str, Any] = field(default_factory=dict)
    holes: tuple[HoleEstimate, ...] = ()


@runtime_checkable
class Registrar(Protocol):
    """Locates a part (described by a part description) in a point cloud."""

    def register(self, cloud: Any, part: Any) -> Registration: ...


@runtime_checkable
class TrueToolPose(Protocol):
    """Optional robot capability, for the simulated cell (a *virtual cell*): where the
    robot's tool REALLY is, so that a simulated tracker can see it. A robot plugin
    offering it runs end to end in a recipe with the ``sim`` tracker and cube: an ideal
    robot returns its commanded pose, a client of an emulator the pose of the
    emulator's simulated arm (with its kinematic errors and dynamics). A real robot
    does not offer it: only a real tracker can see a real tool. The engine never uses
    it to control; simulated trackers only."""

    def true_tool2uframe(self) -> np.ndarray:
        """The true ``tool2uframe`` now (mm): the real TCP in the user frame as realised
        in the cell (the frame the sim world places at ``uframe2world``)."""
        ...


@runtime_checkable
class RobotPairing(Protocol):
    """Optional tracker capability, for ``dpc validate``: whether this tracker can see
    the tool of the job's robot at all (a simulated tracker sees only a robot in its
    simulated cell). Asked with the devices built in check mode (nothing connected)."""

    def pairing_problem(self, robot: object, robot_name: str) -> DpcError | None:
        """Why this tracker cannot see ``robot``'s tool (an error with a hint), or None."""
        ...


@dataclass(frozen=True)
class HandOver:
    """What a robot's own controller interface adds between :meth:`Robot.apply` and
    the arm's interpolator, beyond the cell's response presets (s): ``dead_time_s``, a
    pure delay (e.g. the cycles a correction waits in a streaming interface before the
    interpolator takes it: KUKA RSI's answer to one IPO datagram is used in the next
    cycle); ``filter_lag_s``, the time constant of a first-order filter the controller
    puts on every correction (ABB EGM's ``\\LpFilter`` of f Hz: 1/(2π·f))."""

    dead_time_s: float = 0.0
    filter_lag_s: float = 0.0


@runtime_checkable
class ResponseHandOver(Protocol):
    """Optional robot capability: the robot's hand-over delay and filter lag, derived
    from its configuration. The engine adds it to a response *preset* of the recipe
    (``estimator.response``: ideal | nominal | pessimistic, or none), so that the
    estimator, the controllers and the path loop predict this robot, not an ideal
    DPM; a response *file* of ``dpc identify`` was measured through the hand-over and
    is taken as it is. A robot without it hands over like the presets' DPM (none)."""

    def hand_over(self) -> HandOver:
        """This robot's hand-over (seconds, ≥ 0)."""
        ...


def robot_hand_over(robot: object) -> HandOver:
    """The hand-over of a :class:`ResponseHandOver` robot; none (zeros) for one without."""
    return robot.hand_over() if isinstance(robot, ResponseHandOver) else HandOver()
