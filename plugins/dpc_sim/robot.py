"""The simulated Fanuc M-20iA with Dynamic Path Modification (DPM).

Two robots in one: the *controller* believes the nominal kinematics (Table 4.1) and
the nominal tool ``tcp``; the *arm* is the true kinematics (D-H and joint-zero errors,
:class:`~dpc_sim.kinematics.KinematicErrors`) carrying the true tool ``true_tcp``.

- Commanded poses are ``tool2uframe`` in the controller's terms. The joints are the
  nominal IK of the commanded flange pose ``uframe2world · tool2uframe · tcp⁻¹``.
- The true tool pose is the true forward kinematics at those joints, times the true
  TCP, plus the repeatability error drawn at the end of every gross move
  (``move_to``/``move_tool``; an isotropic normal translation whose ISO 9283 pose
  repeatability RP = l̄ + 3·S_l is ``repeatability_mm``, held until the next move —
  DPM offsets do not add to it).
- DPM (stationary tracking): ``start_tracking()`` holds the robot at its FINE point and
  sets DO[1]; ``apply(correction)`` queues an incremental uframe offset (DPM
  semantics of :func:`dpc.spatial.apply_correction`: position added, rotation
  pre-multiplied about the TCP the controller believes). Interpolation periods (ITPs)
  tick on the clock grid ``k · itp_s``; each ITP executes at most ``max_mm_per_itp``
  of the remaining linear offset, along the remaining vector, and — independently —
  at most ``max_deg_per_itp`` of the remaining rotation angle, about the remaining
  rotation's axis. ``pending()`` is what is left. ``stop_tracking()`` is the sync
  signal: it refuses while offsets are pending (the program would move on with a
  half-executed correction) unless ``force=True``, which discards them.
- Time: the robot advances the clock only in blocking moves (``move_to``,
  ``move_tool``, ``jog`` sleep for their duration); everything else brings the DPM
  state lazily up to ``clock.now()`` (whole ITPs, in closed form: no IK per ITP). The
  joints and the true pose are computed only when asked, by warm-started IK (cached
  until the commanded pose changes). During a blocking move a query (e.g. from a
  tracker callback the simulated clock runs while the robot sleeps) sees the arm on
  its way: joint interpolation for ``move_to``/``jog``, a straight tool-frame line for
  ``move_tool``, with a smooth time profile (``move_profile``: cubic, or minimum jerk as
  a jerk-limited planner), then settling at the target.

Configuration units: mm, degrees, seconds. All randomness comes from the
``sim.robot`` stream of the job's seed.
"""

from __future__ import annotations

import copy
import math
from dataclasses import dataclass
from typing import TYPE_CHECKING, Annotated, Any, Literal

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, model_validator

from dpc.devices import DeviceContext, JogTarget
from dpc.errors import ConfigError, DeviceError
from dpc.quantities import Number, plausible
from dpc.records import Correction
from dpc.response import ROBOT_PRESETS, RobotResponse, parse_dynamics
from dpc.spatial import (
    check_transform,
    invert,
    make_transform,
    matrix_from_rotvec,
    matrix_to_wpr,
    pose_from_xyzwpr,
    rotation_angle_deg,
    rotvec_from_matrix,
    wpr_to_matrix,
)
from dpc_sim.dynamics import OffsetResponse, PathResponse, ResponseChain
from dpc_sim.path_motion import PathRun
from dpc_sim.world import WORLD_KEY, GrossMove, SimWorld

if TYPE_CHECKING:
    from dpc.pathfollow.device import PathLimits
    from dpc.pathfollow.geometry import TimedPath
    from dpc_sim.kinematics import ErrorStats, KinematicErrors, M20iAKinematics

XYZWPR = Annotated[
    tuple[Number, Number, Number, Number, Number, Number],
    Field(description="[X, Y, Z, W, P, R] (mm, deg)"),
]
Joints = tuple[Number, Number, Number, Number, Number, Number]

ISO9283_RP_PER_SIGMA = 2 * math.sqrt(2 / math.pi) + 3 * math.sqrt(3 - 8 / math.pi)
"""RP / σ of an isotropic 3-D normal position error (≈ 3.616): ISO 9283's pose
repeatability l̄ + 3·S_l for l = |error|."""

_EPS_MM = 1e-9
_EPS_RAD = 1e-11
_LIMITS_DEG = (
    (-170.0, 170.0),
    (-100.0, 160.0),
    (-185.0, 273.0),
    (-200.0, 200.0),
    (-140.0, 140.0),
    (-270.0, 270.0),
)


class SimRobotConfig(BaseModel):
    """Configuration of the simulated Fanuc M-20iA with DPM (mm, deg, s)."""

    model_config = ConfigDict(extra="forbid", allow_inf_nan=False)

    kinematic_error_mm: Number = Field(
        2.0,
        ge=0.0,
        le=20.0,
        description="mean absolute flange position error (mm) of the true robot vs its nominal "
        "model over the work area; D-H and joint-zero errors are drawn from the seed and scaled "
        "to it (2 mm gives roughly 1–3 mm per pose, like an uncalibrated robot; 0: perfect robot)",
    )
    repeatability_mm: Number = Field(
        0.08,
        ge=0.0,
        description="pose repeatability RP (mm) as ISO 9283 and robot data sheets state it "
        "(mean distance + 3 standard deviations; 0.08 for the M-20iA): the random position "
        "error the robot settles with at the end of every move_to/move_tool is normal with "
        "σ = RP/3.616 per axis (not applied to DPM offsets)",
    )
    itp_s: Annotated[Number, plausible(0.0005, 1.0, "s")] = Field(
        0.008, gt=0.0, description="DPM interpolation period (s); 8 ms on a Fanuc"
    )
    max_mm_per_itp: Number = Field(
        0.2, gt=0.0, description="largest linear offset executed per ITP (mm); 0.2 mm per DPM specs"
    )
    max_deg_per_itp: Number = Field(
        0.05,
        gt=0.0,
        description="largest rotation angle executed per ITP (deg); 0.05° per 8 ms = 6.25 °/s "
        "(≈ 0.17 mm per ITP at a 200 mm tool)",
    )
    uframe2world: XYZWPR = Field(
        (800.0, -300.0, -400.0, 0.0, 0.0, 0.0),
        description="user frame placement in the world (mm, deg), as the controller has it",
    )
    tcp: XYZWPR = Field(
        (0.0, 0.0, 200.0, 0.0, 0.0, 0.0),
        description="tool frame (tool2flange) the controller believes (mm, deg)",
    )
    true_tcp: XYZWPR = Field(
        (0.35, -0.25, 200.4, 0.0, 0.0, 0.0),
        description="the real tool2flange of the mounted tool (mm, deg); differs from tcp so "
        "teaching the TCP matters",
    )
    speed_mm_s: Number = Field(500.0, gt=0.0, description="TCP speed of gross moves (mm/s)")
    speed_deg_s: Number = Field(
        90.0, gt=0.0, description="tool reorientation speed of gross moves (deg/s)"
    )
    joint_speed_deg_s: Number = Field(
        150.0, gt=0.0, description="speed of the joint that travels furthest in a move (deg/s)"
    )
    accel_mm_s2: Number = Field(
        5000.0,
        gt=0.0,
        description="peak TCP acceleration of gross moves (mm/s²): a short move takes at least "
        "√(k·distance/accel) with k the profile's peak acceleration over distance/duration² "
        "(min_jerk 5.77, cubic 6); 5000 ≈ 0.5 g, an estimate for a 20 kg-class arm (full "
        "speed in ≈ 0.3 s)",
    )
    accel_deg_s2: Number = Field(
        600.0, gt=0.0, description="peak tool reorientation acceleration of gross moves (deg/s²)"
    )
    joint_accel_deg_s2: Number = Field(
        600.0,
        gt=0.0,
        description="peak acceleration of the joint that travels furthest in a move (deg/s²); "
        "an estimate (J1 of a 20 kg-class arm reaches its 195 °/s in ≈ 0.3 s)",
    )
    move_profile: Literal["cubic", "min_jerk"] = Field(
        "min_jerk",
        description="time profile of gross moves (move_to, move_tool, jog) over their duration: "
        "cubic (3s²−2s³: the acceleration jumps at both ends, which rings the structural mode) or "
        "min_jerk (10s³−15s⁴+6s⁵: zero acceleration at both ends, as a controller's jerk-limited "
        "planner — a Fanuc's acceleration filters, KUKA's and ABB's jerk limits)",
    )
    settle_s: Number = Field(0.2, ge=0.0, description="settling time at the end of every move (s)")
    jog_s: Number = Field(
        5.0, ge=0.0, description="time an operator takes to jog to a teaching target (s)"
    )
    joint_offset_deg: Joints = Field(
        (0.0, 0.0, 0.0, 0.0, 0.0, 0.0),
        description="a change of the real joint zeros J1..J6 (deg) the controller does not know "
        "(a crash, an encoder swap): injects drift that learned poses and taught frames miss",
    )
    joint_drift_deg_per_h: Joints = Field(
        (0.0, 0.0, 0.0, 0.0, 0.0, 0.0),
        description="thermal creep of the real joint zeros J1..J6 (deg per hour of job clock)",
    )
    start_joints_deg: Joints = Field(
        (0.0, 0.0, 0.0, 0.0, -90.0, 0.0),
        description="joint angles J1..J6 (deg) at start; default: upper arm vertical, tool down",
    )
    path_max_speed_mm_s: Number = Field(
        250.0,
        gt=0.0,
        description="fastest tool speed along a path with modal DPM offsets (mm/s); an estimate "
        "for process paths (sealing, deburring) guided by a sensor",
    )
    path_max_accel_mm_s2: Number = Field(
        2000.0, gt=0.0, description="largest path acceleration the robot accepts (mm/s²)"
    )
    dpm_max_total_mm: Number = Field(
        10.0,
        gt=0.0,
        description="the DPM schedule's largest accumulated offset along a path (mm); more is "
        "a DPM alarm (the controller stops)",
    )
    dpm_max_total_deg: Number = Field(
        2.5, gt=0.0, description="as dpm_max_total_mm, for the accumulated rotation (deg)"
    )
    dynamics: str | dict[str, Any] = Field(
        "ideal",
        description="how the arm responds between the interpolator and the tool: a preset "
        "(ideal: in place the instant an offset is consumed; nominal: 16 ms dead time, 33 ms "
        "servo lag, a 10 Hz mode with ζ 0.05, 0.02 mm backlash; pessimistic: 40 ms, 50 ms, "
        "8 Hz / 0.03, 0.04 mm) or a mapping of dead_time_s, servo_lag_s, mode_hz, "
        "mode_damping, backlash_mm that may start from `preset: NAME`",
    )

    @property
    def response(self) -> RobotResponse:
        """The arm's response model (:class:`dpc.response.RobotResponse`) of ``dynamics``."""
        return parse_dynamics(self.dynamics, ROBOT_PRESETS, "dynamics")

    @model_validator(mode="after")
    def _check_dynamics(self) -> SimRobotConfig:
        try:
            response = self.response
        except ConfigError as exc:
            raise ValueError(str(exc)) from None
        nyquist = 1.0 / (2.0 * self.itp_s)
        if response.mode_hz >= nyquist:
            raise ValueError(
                f"dynamics → mode_hz: {response.mode_hz} Hz is at or above the Nyquist rate "
                f"of the {self.itp_s * 1000:g} ms ITP ({nyquist:g} Hz); the interpolator "
                "cannot excite nor the model represent it"
            )
        return self

    @model_validator(mode="after")
    def _check_joints(self) -> SimRobotConfig:
        for i, (v, (lo, hi)) in enumerate(zip(self.start_joints_deg, _LIMITS_DEG, strict=True)):
            if not lo <= v <= hi:
                raise ValueError(
                    f"start_joints_deg: J{i + 1} = {v}° is beyond its limit [{lo}°, {hi}°]"
                )
        return self


@dataclass(frozen=True)
class MoveToolRecord:
    """What the last ``move_tool`` did, for the world to judge (e.g. an insertion).

    ``offset2tool`` is the commanded tool-frame offset; poses are commanded
    ``tool2uframe`` and true ``tool2world`` at the start and the end (mm); times in s.
    """

    offset2tool: np.ndarray
    start_s: float
    end_s: float
    from_tool2uframe: np.ndarray
    to_tool2uframe: np.ndarray
    from_true_tool2world: np.ndarray
    to_true_tool2world: np.ndarray


@dataclass
class _Motion:
    kind: str
    t0: float
    t_arrive: float
    cmd0: np.ndarray
    cmd1: np.ndarray
    q0: np.ndarray
    q1: np.ndarray
    settle0: np.ndarray
    settle1: np.ndarray
    linear: bool
    path: PathResponse | None = None


def _smooth(s: float) -> float:
    """The cubic time profile 3s² − 2s³: its acceleration jumps to ±6/T² at both ends."""
    s = min(max(s, 0.0), 1.0)
    return s * s * (3.0 - 2.0 * s)


def _min_jerk(s: float) -> float:
    """The minimum-jerk (quintic) time profile 10s³ − 15s⁴ + 6s⁵: velocity and
    acceleration are zero at both ends, the jerk bounded — a jerk-limited planner."""
    s = min(max(s, 0.0), 1.0)
    return s * s * s * (10.0 + s * (-15.0 + 6.0 * s))


MOVE_PROFILES = {"cubic": _smooth, "min_jerk": _min_jerk}
"""The gross moves' time profiles (path parameter 0 → 1 over elapsed / duration)."""

PEAK_ACCEL = {"cubic": 6.0, "min_jerk": 10.0 / math.sqrt(3.0)}
"""Peak acceleration of each profile over distance / duration² (cubic: 6 at both ends;
minimum jerk: 10/√3 at t = T/2 ± T/(2√3))."""


class SimRobot:
    """A simulated M-20iA satisfying :class:`dpc.devices.Robot` (see the module docstring)."""

    def __init__(
        self,
        config: SimRobotConfig,
        world: SimWorld,
        rng: np.random.Generator,
        *,
        errors: KinematicErrors | None = None,
    ) -> None:
        from dpc_sim.kinematics import KinematicErrors, M20iAKinematics

        self.config = config
        self._profile = MOVE_PROFILES[config.move_profile]
        self.world = world
        self.clock = world.clock
        self.itp_s = float(config.itp_s)
        self._rng = rng
        self._max_mm = float(config.max_mm_per_itp)
        self._max_rad = math.radians(config.max_deg_per_itp)

        self.nominal: M20iAKinematics = M20iAKinematics()
        self.errors: KinematicErrors = (
            errors if errors is not None else KinematicErrors.sample(rng, config.kinematic_error_mm)
        )
        self.true: M20iAKinematics = self.errors.true_kinematics()

        self.uframe2world = pose_from_xyzwpr(config.uframe2world)
        self._world2uframe = invert(self.uframe2world)
        world.uframe2world = self.uframe2world.copy()
        self._tcp = pose_from_xyzwpr(config.tcp)
        self._tcp_inv = invert(self._tcp)
        self._true_tcp = pose_from_xyzwpr(config.true_tcp)

        shift = np.asarray(config.joint_offset_deg, dtype=float)
        rate = np.asarray(config.joint_drift_deg_per_h, dtype=float) / 3600.0
        drifting = bool(shift.any() or rate.any())
        self._joint_shift: np.ndarray | None = shift if drifting else None
        self._joint_rate: np.ndarray | None = rate if drifting else None
        self._q = np.asarray(config.start_joints_deg, dtype=float)
        self._cmd = self._world2uframe @ self.nominal.flange2world(self._q) @ self._tcp
        self._q_valid = True
        self._true_flange: np.ndarray | None = None
        self._settle = np.zeros(3)

        self._tracking = False
        self._rem_lin = np.zeros(3)
        self._rem_rot = np.zeros(3)  # rotation vector (rad), uframe
        self._tick = self._tick_at(self.clock.now())
        self._motion: _Motion | None = None
        self.response: RobotResponse = config.response
        self._chain: ResponseChain | None = None
        self._offsets: OffsetResponse | None = None
        self._tails: list[PathResponse] = []
        if not self.response.is_ideal:
            self._chain = ResponseChain(self.response, self.itp_s)
            self._offsets = OffsetResponse(self._chain, self.clock.now())
        self._path: PathRun | None = None
        self._closed = False
        self.connected = False
        self.last_move_tool: MoveToolRecord | None = None
        world.robot = self

    # ------------------------------------------------------------------ Robot Protocol

    def connect(self) -> None:
        if self._closed:
            raise DeviceError("simulated robot: connect() after close()")
        self.connected = True

    def close(self) -> None:
        """Release the robot; idempotent. Ground-truth queries keep working."""
        self._closed = True
        self._tracking = False
        self.connected = False

    def pose(self) -> np.ndarray:
        """Commanded ``tool2uframe`` (mm) including the DPM offsets executed so far."""
        self._check_open()
        return self._commanded_now().copy()

    def flange_pose(self) -> np.ndarray:
        """Commanded ``flange2uframe`` (mm): the nominal FK of the joints, in uframe."""
        self._check_open()
        return self._commanded_now() @ self._tcp_inv

    def move_to(self, tool2uframe: np.ndarray) -> None:
        """Joint move (blocking, FINE) to a commanded ``tool2uframe``; sleeps for
        ``max(distance/speed_mm_s, angle/speed_deg_s, joint travel/joint_speed_deg_s)
        + settle_s``. Of the two wrist configurations the least wound is taken. Raises
        :class:`~dpc_sim.kinematics.UnreachableError` (a DeviceError) before moving."""
        self._check_idle("move_to")
        target = check_transform(tool2uframe, "move_to: tool2uframe")
        q0 = self.joints()
        q1 = self.nominal.ik_unwound(self.uframe2world @ target @ self._tcp_inv, q0)
        self._run_motion("move_to", target, q1, self._draw_settle(), linear=False)

    def move_tool(self, offset2tool: np.ndarray) -> None:
        """Linear move (blocking, FINE) by an offset in the tool frame (``Tool_Offset``);
        ``last_move_tool`` records it with the true poses before and after."""
        self._check_idle("move_tool")
        offset = check_transform(offset2tool, "move_tool: offset2tool")
        cmd0 = self._commanded_now().copy()
        true0 = self.true_tool2world()
        target = cmd0 @ offset
        q0 = self.joints()
        q1 = self.nominal.ik(self.uframe2world @ target @ self._tcp_inv, q0)
        settle1 = self._draw_settle()
        true1 = self._true_flange_at(q1, settle1) @ self._true_tcp
        t0 = self.clock.now()
        duration = self._duration(cmd0, target, q0, q1) + self.config.settle_s
        self.last_move_tool = MoveToolRecord(
            offset.copy(), t0, t0 + duration, cmd0, target.copy(), true0, true1
        )
        self._run_motion("move_tool", target, q1, settle1, linear=True)

    def set_tcp(self, tool2flange: np.ndarray) -> None:
        """Set the tool frame the controller uses; the arm does not move, the commanded
        ``tool2uframe`` changes accordingly."""
        self._check_idle("set_tcp")
        tcp = check_transform(tool2flange, "set_tcp: tool2flange")
        flange = self._commanded_now() @ self._tcp_inv
        self._tcp = tcp.copy()
        self._tcp_inv = invert(tcp)
        self._cmd = flange @ self._tcp

    @property
    def tcp(self) -> np.ndarray:
        """The tool frame (tool2flange) the controller uses."""
        return self._tcp.copy()

    @property
    def true_tcp(self) -> np.ndarray:
        """The real tool2flange of the mounted tool."""
        return self._true_tcp.copy()

    def start_tracking(self) -> None:
        """Enter stationary tracking at the current FINE point: DO[1] on, offsets accepted."""
        self._check_idle("start_tracking")
        self.advance_to(self.clock.now())
        self._rem_lin = np.zeros(3)
        self._rem_rot = np.zeros(3)
        self._tracking = True

    def apply(self, correction: Correction, measured_at_s: float | None = None) -> None:
        """Queue an incremental uframe offset (mm, deg); DeviceError outside tracking.
        ``measured_at_s`` (when the data behind it was measured) is not used: the
        simulated controller has no freshness gate."""
        self._check_open()
        if not self._tracking and self._path is None:
            raise DeviceError(
                "simulated robot: apply() outside stationary tracking (DO[1] is off) and "
                "outside a path with modal DPM",
                hint="call start_tracking() at the FINE point (or start_path()) before "
                "streaming offsets",
            )
        c = np.asarray(tuple(correction), dtype=float)
        if c.shape != (6,) or not np.all(np.isfinite(c)):
            raise ValueError(f"apply: expected six finite numbers (mm, deg), got {correction!r}")
        self.advance_to(self.clock.now())
        if self._path is not None:
            self._path.check_total(self._rem_lin + c[:3], self._rem_rot, c)
        self._rem_lin = self._rem_lin + c[:3]
        if c[3] != 0.0 or c[4] != 0.0 or c[5] != 0.0:
            R = wpr_to_matrix(c[3], c[4], c[5]) @ matrix_from_rotvec(self._rem_rot)
            self._rem_rot = rotvec_from_matrix(R)

    def pending(self) -> Correction:
        """The queued offset not yet executed (mm, deg, uframe)."""
        self._check_open()
        self.advance_to(self.clock.now())
        w, p, r = matrix_to_wpr(matrix_from_rotvec(self._rem_rot))
        lin = self._rem_lin
        return Correction(float(lin[0]), float(lin[1]), float(lin[2]), w, p, r)

    def stop_tracking(self, *, force: bool = False) -> None:
        """The sync signal: DO[1] off, tracking ends. Refuses (DeviceError) while offsets
        are pending; ``force=True`` discards them. A no-op when not tracking."""
        self._check_open()
        if not self._tracking:
            return
        self.advance_to(self.clock.now())
        if self._has_pending() and not force:
            p = self.pending()
            raise DeviceError(
                f"simulated robot: sync signal while offsets are pending ({p.position_mm:.3f} mm, "
                f"{math.degrees(float(np.linalg.norm(self._rem_rot))):.4f}°)",
                hint="wait until pending() is zero, or stop_tracking(force=True) to discard them",
            )
        self._rem_lin = np.zeros(3)
        self._rem_rot = np.zeros(3)
        self._tracking = False

    def io(self, signal: str) -> bool:
        """Digital signals: ``DO[1]`` is on while the robot waits at the tracking point."""
        self._check_open()
        name = signal.replace(" ", "").upper()
        if name == "DO[1]":
            return self._tracking
        raise DeviceError(
            f"simulated robot: unknown signal {signal!r}", hint="the simulated robot has DO[1]"
        )

    def jog(self, target: JogTarget) -> None:
        """Jog exactly to a teaching target (an ideal operator watching the real tool).

        ``tip_on_point``: the TRUE tool tip at ``uframe2world · point_uframe`` with tool
        orientation ``wpr_deg`` in the uframe (default: the current commanded one).
        ``hole_approach``: the TRUE tool at ``world.approach2world(part, hole, standoff_mm)``.
        The true IK gives the joints; the commanded pose is the nominal FK there. No
        repeatability error (the operator jogs until it is right). Sleeps ``jog_s``.
        """
        self._check_idle("jog")
        if target.kind == "tip_on_point":
            if target.point_uframe is None:
                raise DeviceError("jog tip_on_point: point_uframe is missing")
            if target.wpr_deg is None:
                R_u = self._commanded_now()[:3, :3]
            else:
                R_u = wpr_to_matrix(*target.wpr_deg)
            tool2world = self.uframe2world @ make_transform(R_u, target.point_uframe)
        elif target.kind == "hole_approach":
            if self.world.approach2world is None:
                raise DeviceError(
                    f"jog hole_approach ({target.part}/{target.hole}): the simulated world has no "
                    "approach2world",
                    hint="the simulated part model must set SimWorld.approach2world",
                )
            if target.part is None or target.hole is None:
                raise DeviceError("jog hole_approach: part and hole are required")
            tool2world = check_transform(
                self.world.approach2world(target.part, target.hole, target.standoff_mm),
                "approach2world",
            )
        else:
            raise DeviceError(
                f"simulated robot: unknown jog target kind {target.kind!r}",
                hint="kinds: tip_on_point, hole_approach",
            )
        q1 = self.true.ik_unwound(tool2world @ invert(self._true_tcp), self.joints())
        if self._joint_shift is not None:  # the real joint zeros moved: the operator sees it
            q1 = q1 - (
                self._joint_shift + self._joint_rate * (self.clock.now() + self.config.jog_s)
            )
        cmd1 = self._world2uframe @ self.nominal.flange2world(q1) @ self._tcp
        self._run_motion("jog", cmd1, q1, np.zeros(3), linear=False, duration_s=self.config.jog_s)

    # ------------------------------------------------------------------ paths (modal DPM)

    def path_limits(self) -> PathLimits:
        """Limits for paths with modal DPM (:class:`dpc.pathfollow.device.PathLimits`)."""
        from dpc.pathfollow.device import PathLimits

        c = self.config
        return PathLimits(
            max_speed_mm_s=float(c.path_max_speed_mm_s),
            max_accel_mm_s2=float(c.path_max_accel_mm_s2),
            max_mm_per_itp=self._max_mm,
            max_deg_per_itp=float(c.max_deg_per_itp),
            max_total_mm=float(c.dpm_max_total_mm),
            max_total_deg=float(c.dpm_max_total_deg),
        )

    def check_path(self, path: TimedPath, samples: np.ndarray) -> None:
        """DeviceError naming the first commanded ``tool2uframe`` of ``samples`` (N×4×4)
        the arm cannot reach (inverse kinematics, joint limits), walking from the current
        joints; the robot does not move."""
        self._check_open()
        q = self.joints()
        for i, pose in enumerate(np.asarray(samples, dtype=float)):
            try:
                q = self.nominal.ik(self.uframe2world @ pose @ self._tcp_inv, q)
            except DeviceError as exc:
                raise DeviceError(
                    f"simulated robot: path pose {i + 1} of {len(samples)} "
                    f"({', '.join(f'{v:.1f}' for v in pose[:3, 3])} mm in uframe) is out of "
                    f"reach: {exc}",
                    hint=exc.hint,
                ) from None

    def start_path(self, path: TimedPath) -> float:
        """Start the path (non-blocking) with modal DPM on, from the next ITP; the robot
        must stand at its first pose. Returns the clock time of the schedule's start."""
        self._check_idle("start_path")
        self.advance_to(self.clock.now())
        first = path.pose(0.0)
        off = float(np.linalg.norm(first[:3, 3] - self._cmd[:3, 3]))
        turn = math.degrees(
            float(np.linalg.norm(rotvec_from_matrix(first[:3, :3] @ self._cmd[:3, :3].T)))
        )
        if off > 0.5 or turn > 0.1:
            raise DeviceError(
                f"simulated robot: start_path() {off:.2f} mm / {turn:.2f}° away from the path's "
                "first pose",
                hint="move to the path's first pose (FINE) before starting it",
            )
        self._rem_lin = np.zeros(3)
        self._rem_rot = np.zeros(3)
        base = np.zeros(6) if self._offsets is None else self._offsets.commanded
        # the arm without this path's offsets: the same response from the same state
        shadow = None if self._offsets is None else copy.deepcopy(self._offsets)
        c = self.config
        self._path = PathRun(
            path,
            self._tick + 1,
            self.itp_s,
            float(c.dpm_max_total_mm),
            float(c.dpm_max_total_deg),
            base,
            shadow,
        )
        return self._path.t0_s

    def path_running(self) -> bool:
        """True until the path's schedule has commanded its last pose."""
        self._check_open()
        run = self._path
        if run is None:
            return False
        return self.clock.now() < run.end_s

    def end_path(self, *, force: bool = False) -> None:
        """Leave modal DPM. Refuses (DeviceError) while the path runs or offsets are
        pending unless ``force``: then the robot holds at the pose commanded now (the
        path stops where it is) and the queued offsets are discarded. No-op without a path."""
        self._check_open()
        run = self._path
        if run is None:
            return
        self.advance_to(self.clock.now())
        if not force:
            if self.path_running():
                raise DeviceError(
                    "simulated robot: end_path() while the path still runs",
                    hint="wait for its end, or end_path(force=True) to stop on the path",
                )
            if self._has_pending():
                p = self.pending()
                raise DeviceError(
                    f"simulated robot: end_path() while offsets are pending ({p.position_mm:.3f} mm)",
                    hint="wait until pending() is zero, or end_path(force=True) to discard them",
                )
        self._rem_lin = np.zeros(3)
        self._rem_rot = np.zeros(3)
        self._path = None

    def uncorrected2tool(self) -> np.ndarray:
        """Ground truth (reports only): the true pose the tool would have now without the
        running path's offsets (the path's own commanded pose through the true kinematics
        and the arm's response to the path alone), in the frame of the true tool now."""
        self._check_open()
        run = self._path
        if run is None:
            raise DeviceError("simulated robot: uncorrected2tool() outside a path")
        self.advance_to(self.clock.now())
        pose = run.timed.pose(float(run.schedule_times(np.array([self._tick]))[0]))
        q = self.nominal.ik(self.uframe2world @ pose @ self._tcp_inv, self.joints())
        T = self._true_flange_at(q, self._settle)
        if run.shadow is not None:
            T = self._displaced(T, run.shadow.deviation(self.clock.now()) + self._tails_now())
        return invert(self.true_tool2world()) @ T @ self._true_tcp

    def _advance_path(self, first: int, n: int) -> None:
        """Interpolate the path and the modal offsets for ITPs ``first..n``."""
        run = self._path
        assert run is not None
        ks = np.arange(first, n + 1)
        poses = run.timed.poses(run.schedule_times(ks))
        rows = run.path_rows(poses)
        j = np.arange(1, len(ks) + 1, dtype=float)
        lin = np.zeros((len(ks), 3))
        rv = np.zeros((len(ks), 3))
        dist = float(np.linalg.norm(self._rem_lin))
        ang = float(np.linalg.norm(self._rem_rot))
        if dist > 0.0:
            lin = np.outer(np.minimum(j * self._max_mm, dist) / dist, self._rem_lin)
        if ang > 0.0:
            rv = np.outer(np.minimum(j * self._max_rad, ang) / ang, self._rem_rot)
        if self._offsets is not None:
            off = np.hstack([run.off_lin + lin, run.off_rv_deg + np.degrees(rv)])
            self._offsets.push(first, run.base + rows + off)
            assert run.shadow is not None
            run.shadow.push(first, run.base + rows)
        self._rem_lin = self._rem_lin - lin[-1]
        self._rem_rot = self._rem_rot - rv[-1]
        run.off_lin = run.off_lin + lin[-1]
        run.off_rv_deg = run.off_rv_deg + np.degrees(rv[-1])
        run.off_R = matrix_from_rotvec(rv[-1]) @ run.off_R
        last = poses[-1]
        self._cmd = make_transform(run.off_R @ last[:3, :3], last[:3, 3] + run.off_lin)
        self._q_valid = False
        self._true_flange = None

    # ------------------------------------------------------------------ simulation API

    def advance_to(self, t_s: float) -> None:
        """Execute the DPM interpolation periods up to clock time ``t_s`` (whole ITPs)."""
        n = self._tick_at(t_s)
        k = n - self._tick
        if k <= 0:
            return
        first = self._tick + 1
        self._tick = n
        if self._path is not None:
            self._advance_path(first, n)
            return
        if not self._tracking:
            return
        dist = float(np.linalg.norm(self._rem_lin))
        ang = float(np.linalg.norm(self._rem_rot))
        if self._offsets is not None and (dist > 0.0 or ang > 0.0):
            self._push_offsets(first, k, dist, ang)
        moved = False
        if dist > 0.0:
            s = k * self._max_mm
            if s >= dist:
                step = self._rem_lin
                self._rem_lin = np.zeros(3)
            else:
                step = self._rem_lin * (s / dist)
                self._rem_lin = self._rem_lin - step
            self._cmd[:3, 3] += step
            moved = True
        if ang > 0.0:
            phi = k * self._max_rad
            if phi >= ang:
                rv = self._rem_rot
                self._rem_rot = np.zeros(3)
            else:
                rv = self._rem_rot * (phi / ang)
                self._rem_rot = self._rem_rot - rv
            self._cmd[:3, :3] = matrix_from_rotvec(rv) @ self._cmd[:3, :3]
            moved = True
        if moved:
            self._q_valid = False
            self._true_flange = None

    def _push_offsets(self, first: int, k: int, dist: float, ang: float) -> None:
        """Feed the arm's response the commanded offset of each of the ``k`` ITPs from
        ITP ``first`` on (the interpolator's output, before it is executed above)."""
        m = 1
        if dist > 0.0:
            m = max(m, math.ceil(dist / self._max_mm - 1e-12))
        if ang > 0.0:
            m = max(m, math.ceil(ang / self._max_rad - 1e-12))
        j = np.arange(1, min(k, m) + 1, dtype=float)
        rows = np.repeat(self._offsets.commanded[None, :], len(j), axis=0)
        if dist > 0.0:
            rows[:, :3] += np.outer(np.minimum(j * self._max_mm, dist) / dist, self._rem_lin)
        if ang > 0.0:
            frac = np.minimum(j * self._max_rad, ang) / ang
            rows[:, 3:] += np.outer(frac, np.degrees(self._rem_rot))
        self._offsets.push(first, rows)

    def joints(self) -> np.ndarray:
        """Current joint angles J1..J6 (deg): nominal IK of the commanded pose."""
        self.advance_to(self.clock.now())
        m = self._moving()
        if m is not None:
            return self._motion_state(m, need_cmd=False)[1]
        if not self._q_valid:
            flange2world = self.uframe2world @ self._cmd @ self._tcp_inv
            self._q = self.nominal.ik(flange2world, self._q)
            self._q_valid = True
            self._true_flange = None
        return self._q.copy()

    def true_flange2world(self) -> np.ndarray:
        """The real flange pose in the world now (mm): true kinematics + repeatability error."""
        m = self._moving()
        if m is not None:
            _, q, settle = self._motion_state(m, need_cmd=False)
            T = self._true_flange_at(q, settle)
        else:
            q = self.joints()
            if self._true_flange is None or (
                self._joint_rate is not None and self._joint_rate.any()
            ):
                self._true_flange = self._true_flange_at(q, self._settle)
            T = self._true_flange.copy()
        return T if self._offsets is None else self._with_response(T)

    def true_tool2world(self) -> np.ndarray:
        """The real tool (true TCP) pose in the world now (mm), for the simulated tracker."""
        return self.true_flange2world() @ self._true_tcp

    def true_tool2uframe(self) -> np.ndarray:
        """The real tool pose in the user frame as realised in the cell (mm)."""
        return self._world2uframe @ self.true_tool2world()

    @property
    def identity(self) -> str:
        """Which arm this is, for learned poses: the simulated M-20iA with these kinematic
        errors (a serial number on a real robot). Another seed is another robot."""
        import hashlib
        import json

        text = json.dumps(self.errors.as_dict(), sort_keys=True)
        return f"sim-m20ia-{hashlib.sha256(text.encode()).hexdigest()[:10]}"

    @property
    def tracking(self) -> bool:
        """True during stationary tracking (DO[1] on)."""
        return self._tracking

    @property
    def closed(self) -> bool:
        return self._closed

    @property
    def error_stats(self) -> ErrorStats | None:
        """Absolute flange position error statistics of this robot over the work area."""
        return self.errors.stats

    # ------------------------------------------------------------------ internals

    def _tick_at(self, t_s: float) -> int:
        return math.floor(t_s / self.itp_s + 1e-9)

    def _has_pending(self) -> bool:
        return (
            float(np.linalg.norm(self._rem_lin)) > _EPS_MM
            or float(np.linalg.norm(self._rem_rot)) > _EPS_RAD
        )

    def _check_open(self) -> None:
        if self._closed:
            raise DeviceError("simulated robot is closed")

    def _check_idle(self, what: str) -> None:
        self._check_open()
        if self._tracking:
            raise DeviceError(
                f"simulated robot: {what}() during stationary tracking",
                hint="send the sync signal (stop_tracking()) first",
            )
        if self._moving() is not None:
            raise DeviceError(f"simulated robot: {what}() while a move is in progress")
        if self._path is not None:
            raise DeviceError(
                f"simulated robot: {what}() while following a path with modal DPM",
                hint="end the path (end_path()) first",
            )

    def _moving(self) -> _Motion | None:
        m = self._motion
        if m is not None and self.clock.now() < m.t_arrive:
            return m
        return None

    def _commanded_now(self) -> np.ndarray:
        self.advance_to(self.clock.now())
        m = self._moving()
        if m is not None:
            cmd = self._motion_state(m)[0]
            assert cmd is not None
            return cmd
        return self._cmd

    def _motion_state(
        self, m: _Motion, *, need_cmd: bool = True
    ) -> tuple[np.ndarray | None, np.ndarray, np.ndarray]:
        """(commanded tool2uframe, the arm's joints, settle error) of a move in progress;
        the commanded pose of a joint move is only computed when ``need_cmd``. The arm is
        at the path parameter of its response (lagging, overshooting), the command at the
        commanded profile."""
        span = m.t_arrive - m.t0
        s = self._profile((self.clock.now() - m.t0) / span) if span > 0 else 1.0
        a = m.path.fraction(self.clock.now()) if m.path is not None else s
        settle = m.settle0 + a * (m.settle1 - m.settle0)
        if not m.linear:
            q = m.q0 + a * (m.q1 - m.q0)
            cmd = None
            if need_cmd:
                qc = q if a == s else m.q0 + s * (m.q1 - m.q0)
                cmd = self._world2uframe @ self.nominal.flange2world(qc) @ self._tcp
            return cmd, q, settle
        cmd = self._linear_path(m, s)
        arm = cmd if a == s else self._linear_path(m, a)
        q = self.nominal.ik(self.uframe2world @ arm @ self._tcp_inv, m.q0 + a * (m.q1 - m.q0))
        return cmd, q, settle

    @staticmethod
    def _linear_path(m: _Motion, s: float) -> np.ndarray:
        """The tool2uframe at path parameter ``s`` of a linear move (may exceed 0..1)."""
        rel = rotvec_from_matrix(m.cmd1[:3, :3] @ m.cmd0[:3, :3].T)
        return make_transform(
            matrix_from_rotvec(rel * s) @ m.cmd0[:3, :3],
            m.cmd0[:3, 3] + s * (m.cmd1[:3, 3] - m.cmd0[:3, 3]),
        )

    def _end_tangent(self, m: _Motion) -> np.ndarray:
        """d(tool2uframe)/ds at the end of a move as [mm, mm, mm, deg, deg, deg]
        (position of the tool point; rotation vector of the pre-multiplied rotation)."""
        if m.linear:
            a, b, h = m.cmd0, m.cmd1, 1.0
        else:
            h = 1e-4
            qh = m.q1 - h * (m.q1 - m.q0)
            a = self._world2uframe @ self.nominal.flange2world(qh) @ self._tcp
            b = m.cmd1
        rv = rotvec_from_matrix(b[:3, :3] @ a[:3, :3].T)
        return np.concatenate([b[:3, 3] - a[:3, 3], np.degrees(rv)]) / h

    def _with_response(self, flange2world: np.ndarray) -> np.ndarray:
        """The true flange displaced by the arm's response: the deviation of the DPM
        offsets and the tails of past gross moves, applied about the tool point."""
        assert self._offsets is not None
        return self._displaced(
            flange2world, self._offsets.deviation(self.clock.now()) + self._tails_now()
        )

    def _tails_now(self) -> np.ndarray:
        now = self.clock.now()
        e = np.zeros(6)
        for tail in self._tails:
            e = e + tail.tail(now)
        return e

    def _displaced(self, flange2world: np.ndarray, e: np.ndarray) -> np.ndarray:
        """``flange2world`` displaced by a response deviation ``e`` (uframe: mm, deg),
        the rotation about the tool point."""
        if not (np.abs(e) > 1e-12).any():
            return flange2world
        tool2uframe = self._world2uframe @ flange2world @ self._true_tcp
        R = matrix_from_rotvec(np.radians(e[3:]))
        p = tool2uframe[:3, 3]
        delta2uframe = make_transform(R, p + e[:3] - R @ p)
        return self.uframe2world @ delta2uframe @ self._world2uframe @ flange2world

    def _true_flange_at(self, q: np.ndarray, settle: np.ndarray) -> np.ndarray:
        if self._joint_shift is not None:
            q = q + self._joint_shift + self._joint_rate * self.clock.now()
        T = self.true.flange2world(q)
        T[:3, 3] += settle
        return T

    def _draw_settle(self) -> np.ndarray:
        """The settling error of one move (mm): isotropic normal with ISO 9283 RP =
        ``repeatability_mm``. The distance l = σ·χ₃ has mean 1.596σ and standard
        deviation 0.673σ, so RP = l̄ + 3·S_l = 3.616σ."""
        return self._rng.normal(size=3) * (self.config.repeatability_mm / ISO9283_RP_PER_SIGMA)

    def _duration(
        self, cmd0: np.ndarray, cmd1: np.ndarray, q0: np.ndarray, q1: np.ndarray
    ) -> float:
        """Motion time (s) of a move: the slowest of TCP travel, tool reorientation and
        the furthest-travelling joint, each limited by its speed and, for a short move,
        by its peak acceleration under the time profile (``accel_*``)."""
        c = self.config
        dist = float(np.linalg.norm(cmd1[:3, 3] - cmd0[:3, 3]))
        ang = rotation_angle_deg(cmd1[:3, :3] @ cmd0[:3, :3].T)
        joint = float(np.max(np.abs(q1 - q0)))
        k = PEAK_ACCEL[c.move_profile]
        return max(
            dist / c.speed_mm_s,
            ang / c.speed_deg_s,
            joint / c.joint_speed_deg_s,
            math.sqrt(k * dist / c.accel_mm_s2),
            math.sqrt(k * ang / c.accel_deg_s2),
            math.sqrt(k * joint / c.joint_accel_deg_s2),
        )

    def _run_motion(
        self,
        kind: str,
        cmd1: np.ndarray,
        q1: np.ndarray,
        settle1: np.ndarray,
        *,
        linear: bool,
        duration_s: float | None = None,
    ) -> None:
        self.advance_to(self.clock.now())
        cmd0 = self._cmd.copy()
        q0 = self.joints()
        motion_s = self._duration(cmd0, cmd1, q0, q1) if duration_s is None else duration_s
        t0 = self.clock.now()
        m = _Motion(
            kind,
            t0,
            t0 + motion_s,
            cmd0,
            cmd1.copy(),
            q0,
            q1.copy(),
            self._settle.copy(),
            settle1,
            linear,
        )
        if self._chain is not None and self._offsets is not None:
            keep_s = self._chain.settle_time_s()
            self._tails = [p for p in self._tails if t0 - p.t_arrive_s < keep_s]
            m.path = PathResponse(self._chain, t0, m.t_arrive, self._profile, self._end_tangent(m))
            self._tails.append(m.path)
            self._offsets.rebase(self._tick_at(t0), engage_sign=np.sign(m.path.end_tangent[:3]))
        # the final state holds from arrival on; queries before it see the motion
        self._motion = m
        self._cmd = cmd1.copy()
        self._q = q1.copy()
        self._q_valid = True
        self._true_flange = None
        self._settle = settle1.copy()
        end_s = m.t_arrive + (self.config.settle_s if duration_s is None else 0.0)
        self.world.announce_move(GrossMove(kind, t0, end_s, cmd0, cmd1.copy()))
        try:
            self.clock.sleep(end_s - t0)
        finally:
            self._motion = None
            self._tick = self._tick_at(self.clock.now())


def make_sim_robot(config: SimRobotConfig, context: DeviceContext) -> SimRobot:
    """Factory of the ``sim`` robot: joins (or creates) the job's :class:`SimWorld`."""
    world = context.shared(WORLD_KEY, lambda: SimWorld(clock=context.clock))
    if world.robot is not None and not world.robot.closed:
        raise ConfigError(
            "the simulated cell already has a robot", hint="use one sim robot per job"
        )
    return SimRobot(config, world, context.rng("sim.robot"))
