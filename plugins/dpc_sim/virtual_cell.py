"""The virtual cell: any robot plugin in the simulated cell.

The ``sim`` tracker sees the tool of the robot that sits in the job's
:class:`~dpc_sim.world.SimWorld` (``world.robot``). The ``sim`` robot and the
in-process emulators of real controllers (``fanuc_dpm``, ``abb_egm``, ``kuka_rsi``)
put their simulated arm there themselves — the M-20iA of :mod:`dpc_sim.robot`, with
the cell's kinematic errors and dynamics. Any other robot plugin joins the cell
through the optional capability :class:`dpc.devices.TrueToolPose`
(``true_tool2uframe()``): :func:`join_cell` wraps it as :class:`VirtualArm`, whose
true tool pose in the world is ``world.uframe2world · true_tool2uframe()``.

A robot offering neither cannot be seen: :func:`pairing_problem` says why and what to
do — ``dpc validate`` asks it through the tracker (:class:`dpc.devices.RobotPairing`,
with the devices built in check mode, where no emulator starts: an emulator's client
says so through :class:`EmulatedCellArm`), and :func:`join_cell` raises it before the
first step — instead of letting the job fail later with "model 'tool' not visible".

A joined robot's blocking moves (``move_to``, ``move_tool``, ``jog``) are *announced*
to the cell as they begin (:meth:`dpc_sim.world.SimWorld.announce_move`), the way the
``sim`` robot announces its own: the moving cube steps between holes
(``part_motion.step_between_holes_mm``) for it too.
"""

from __future__ import annotations

from collections.abc import Callable
from functools import wraps
from typing import Any, Protocol, runtime_checkable

import numpy as np

from dpc.devices import TrueToolPose
from dpc.errors import ConfigError
from dpc.spatial import check_transform

from .world import GrossMove, SimWorld

_ANNOUNCED_ATTR = "_dpc_sim_announced_to"
"""The robot attribute naming the cell its moves are announced to (idempotence)."""


@runtime_checkable
class EmulatedCellArm(Protocol):
    """Optional robot capability: the robot is the client of an in-process emulator whose
    simulated arm stands in the job's cell (it places itself there when the emulator
    starts). Lets a dry run, where no emulator starts, tell that the simulated tracker
    will see it."""

    def emulates_cell_arm(self) -> bool:
        """True when an in-process emulator simulates this robot's arm in the job's cell."""
        ...


class VirtualArm:
    """A robot plugin as the simulated cell sees it (``SimWorld.robot``, a
    :class:`dpc_sim.world.CellRobot`): only its true tool pose, through
    :class:`dpc.devices.TrueToolPose`."""

    def __init__(self, robot: TrueToolPose, world: SimWorld) -> None:
        self.robot = robot
        self.world = world

    @property
    def closed(self) -> bool:
        return bool(getattr(self.robot, "closed", False))

    def true_tool2world(self) -> np.ndarray:
        """The robot's true tool in the world (mm): ``uframe2world · true_tool2uframe``."""
        tool2uframe = check_transform(
            self.robot.true_tool2uframe(), f"{type(self.robot).__name__}.true_tool2uframe()"
        )
        return self.world.uframe2world @ tool2uframe


def pairing_problem(
    world: SimWorld | None, robot: Any, robot_name: str = "?"
) -> ConfigError | None:
    """Why the simulated tracker of ``world`` cannot see ``robot``'s tool, or None: it
    sees an arm already in the cell (the ``sim`` robot), a robot that offers
    :class:`dpc.devices.TrueToolPose`, or one whose in-process emulator places its arm
    there (:class:`EmulatedCellArm`)."""
    current = None if world is None else world.robot
    if current is not None and not getattr(current, "closed", False):
        return None
    if isinstance(robot, TrueToolPose):
        return None
    if isinstance(robot, EmulatedCellArm) and robot.emulates_cell_arm():
        return None
    return ConfigError(
        f"the simulated tracker cannot see the tool of robot {robot_name!r} "
        f"({type(robot).__module__}.{type(robot).__name__}): the simulated cell shows only a "
        "robot that tells it where its tool really is, and this one offers neither "
        "true_tool2uframe() (dpc.devices.TrueToolPose) nor a simulated arm placed in the cell",
        hint="implement `true_tool2uframe() -> 4×4 tool2uframe (mm)` in the robot (an ideal "
        "robot returns its commanded pose(); an emulator client the pose of its simulated "
        "arm), or give a robot that has one its in-process emulator (`emulator:` in its config), "
        "or use a real tracker with a real robot, or the `sim` robot",
    )


def join_cell(world: SimWorld, robot: Any, robot_name: str = "?") -> bool:
    """Put ``robot`` into the simulated cell ``world`` unless an arm is already there
    (the ``sim`` robot, an emulator's simulated arm), and announce its blocking moves
    to the cell (:func:`announce_moves`). True when it joined now.

    Raises :class:`dpc.errors.ConfigError` (:func:`pairing_problem`) when the cell has
    no arm and ``robot`` does not offer :class:`dpc.devices.TrueToolPose`: the
    simulated tracker could not see its tool."""
    current = world.robot
    if current is not None and not getattr(current, "closed", False):
        return False
    if not isinstance(robot, TrueToolPose):
        problem = pairing_problem(world, robot, robot_name)
        raise (
            problem
            if problem is not None
            else ConfigError(
                f"robot {robot_name!r} says an emulator simulates its arm in the cell, but none is there",
                hint="its emulator did not start: see the log above",
            )
        )
    world.robot = VirtualArm(robot, world)
    announce_moves(robot, world)
    return True


def announce_moves(robot: Any, world: SimWorld) -> None:
    """Announce every blocking move of ``robot`` (``move_to``, ``move_tool``, ``jog``:
    instance attributes shadow the class's methods) to ``world`` as it begins, as a
    :class:`dpc_sim.world.GrossMove` with the commanded poses before and after (mm; a
    jog's target is the robot's to find: its *after* is the pose it starts from) and
    ``end_s`` = ``start_s`` (how long the move lasts only the robot knows). Idempotent
    for one cell."""
    if getattr(robot, _ANNOUNCED_ATTR, None) is world:
        return

    def announcing(kind: str, method: Callable[..., Any], target: Callable[..., np.ndarray]):
        @wraps(method)
        def move(*args: Any, **kwargs: Any) -> Any:
            before = np.array(robot.pose(), dtype=float)
            t0 = world.now()
            world.announce_move(GrossMove(kind, t0, t0, before, target(before, *args, **kwargs)))
            return method(*args, **kwargs)

        return move

    targets: dict[str, Callable[..., np.ndarray]] = {
        "move_to": lambda before, tool2uframe, *a, **k: np.array(tool2uframe, dtype=float),
        "move_tool": lambda before, offset2tool, *a, **k: before @ np.asarray(offset2tool, float),
        "jog": lambda before, *a, **k: before.copy(),
    }
    for kind, target in targets.items():
        method = getattr(robot, kind, None)
        if callable(method):
            setattr(robot, kind, announcing(kind, method, target))
    setattr(robot, _ANNOUNCED_ATTR, world)


def join_job(job: Any) -> None:
    """The ``dpc_before_step`` part of the ``sim`` plugin: when the job's tracker is a
    simulated one, put the job's robot into its cell (:func:`join_cell`)."""
    from dpc.errors import DpcError

    from .tracker import SimTracker

    try:
        tracker, robot = getattr(job, "tracker", None), getattr(job, "robot", None)
    except DpcError:  # the devices are not built (yet): nothing to join
        return
    if not isinstance(tracker, SimTracker) or robot is None:
        return
    name = "?"
    recipe = getattr(job, "recipe", None)
    if recipe is not None:
        name = str(getattr(getattr(recipe.devices, "robot", None), "plugin", name))
    join_cell(tracker.world, robot, name)
