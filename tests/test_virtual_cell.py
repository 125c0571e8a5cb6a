"""The virtual cell: the ``sim`` tracker sees whatever robot the job uses when it
offers :class:`dpc.devices.TrueToolPose` — the robot of ``dpc new-plugin --kind robot``
runs the recipe its README shows, unchanged — and a robot offering nothing is refused
with a reason and what to do."""

from __future__ import annotations

import re
import sys
import types
from pathlib import Path

import numpy as np
import pytest

from dpc.devices import Robot, TrueToolPose
from dpc.errors import ConfigError
from dpc.job import Job
from dpc.manager import PluginManager, Provider
from dpc.recipe.loader import load_recipe
from dpc.scaffold import render

ROOT = Path(__file__).resolve().parents[1]


def scaffold_robot(tmp_path: Path, name: str = "acme_cellbot") -> tuple[types.ModuleType, str]:
    """The generated robot plugin, importable from ``tmp_path``, and its README's recipe."""
    files = render(name, "robot")
    for rel, text in files.items():
        path = tmp_path / rel
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(text)
    sys.path.insert(0, str(tmp_path))
    try:
        import importlib

        plugin = importlib.import_module(f"{name}.plugin")
        importlib.import_module(f"{name}.robot")
    finally:
        sys.path.remove(str(tmp_path))
    recipe = re.search(r"```yaml\n(.*?)```", files["README.md"], re.S).group(1)
    return plugin, recipe


def scaffold_recipe(
    tmp_path: Path, name: str, *, blind: bool = False
) -> tuple[Path, PluginManager]:
    """The generated robot's README recipe as a file beside the thesis cube, and a manager
    with the robot registered; ``blind``: the robot without ``true_tool2uframe``."""
    plugin, recipe = scaffold_robot(tmp_path / "src", name)
    if blind:  # a robot offering neither capability
        cls = "".join(part.capitalize() for part in name.split("_"))
        del getattr(sys.modules[f"{name}.robot"], cls).true_tool2uframe
    (tmp_path / "parts").mkdir()
    (tmp_path / "parts" / "thesis_cube.yaml").write_text(
        (ROOT / "recipes/parts/thesis_cube.yaml").read_text()
    )
    path = tmp_path / ("blind.yaml" if blind else f"{name}.yaml")
    path.write_text(recipe)
    return path, manager_with(plugin, name)


def manager_with(module: types.ModuleType, name: str) -> PluginManager:
    m = PluginManager()
    m.load_entrypoints()
    assert (
        m.register(module, Provider(name, name.replace("_", "-"), "0.1.0", f"{name}.plugin"))
        is None
    )
    return m


@pytest.mark.slow
def test_the_generated_robot_runs_its_readme_recipe_in_the_sim_cell(tmp_path):
    path, manager = scaffold_recipe(tmp_path, "acme_cellbot")
    job = Job(load_recipe(path, manager=manager), tmp_path / "run", manager, plots=False)
    outcome = job.run()
    assert outcome.status == "completed", outcome.error
    assert [h.status for h in outcome.holes] == ["inserted"] * 4
    assert isinstance(job.robot, TrueToolPose) and isinstance(job.robot, Robot)
    # the tracker saw the generated robot's tool, where the robot says it is
    truth = job.tracker.true_poses()["tool"]
    world = job.tracker.world
    np.testing.assert_allclose(
        truth,
        np.linalg.inv(world.sensor2world) @ world.uframe2world @ job.robot.true_tool2uframe(),
        atol=1e-9,
    )


def test_a_robot_the_tracker_cannot_see_is_refused_with_the_reason_and_a_hint(tmp_path):
    path, manager = scaffold_recipe(tmp_path, "acme_blindbot", blind=True)
    job = Job(load_recipe(path, manager=manager), tmp_path / "run", manager, plots=False)
    outcome = job.run()
    assert outcome.exit_code == 2
    assert "cannot see the tool of robot 'acme_blindbot'" in outcome.error
    assert "TrueToolPose" in outcome.error


def test_join_cell_keeps_an_arm_already_there_and_explains_a_blind_robot():
    from dpc_sim.virtual_cell import join_cell
    from dpc_sim.world import SimWorld

    from dpc.clock import SimClock

    world = SimWorld(clock=SimClock())

    class Seen:
        closed = False

        def true_tool2uframe(self):
            return np.eye(4)

    assert join_cell(world, Seen(), "seen") is True
    np.testing.assert_allclose(world.robot.true_tool2world(), world.uframe2world)
    assert join_cell(world, object(), "other") is False  # an arm is there: nothing to do
    with pytest.raises(ConfigError, match="true_tool2uframe") as info:
        join_cell(SimWorld(clock=SimClock()), object(), "blind")
    assert "real tracker" in info.value.hint


def test_dpc_validate_refuses_a_robot_the_sim_tracker_cannot_see(tmp_path, capsys):
    """``dpc validate`` tells it (exit 2, where and why, the hint) — the devices built in
    check mode, nothing run."""
    from dpc.cli import main

    path, manager = scaffold_recipe(tmp_path, "acme_blindcheck", blind=True)
    assert main(["validate", str(path)], manager=manager) == 2
    err = capsys.readouterr().err
    assert "blind.yaml:8: devices → robot → plugin" in err
    assert "cannot see the tool of robot 'acme_blindcheck'" in err
    assert "true_tool2uframe" in err  # the hint: what to do


def test_dpc_validate_accepts_a_robot_offering_its_true_tool_pose(tmp_path, capsys):
    from dpc.cli import main

    path, manager = scaffold_recipe(tmp_path, "acme_seencheck")
    assert main(["validate", str(path)], manager=manager) == 0
    assert ": ok" in capsys.readouterr().out


def test_an_emulator_client_is_seen_in_a_dry_run_where_its_emulator_does_not_start():
    from dpc_kuka_rsi.client import KukaRsiRobot
    from dpc_kuka_rsi.config import KukaRsiConfig
    from dpc_sim.virtual_cell import EmulatedCellArm, pairing_problem

    from dpc.clock import RealClock

    with_emulator = KukaRsiRobot(KukaRsiConfig(emulator={}), RealClock())
    without = KukaRsiRobot(KukaRsiConfig(), RealClock())
    try:
        assert isinstance(with_emulator, EmulatedCellArm)
        assert pairing_problem(None, with_emulator, "kuka_rsi") is None
        problem = pairing_problem(None, without, "kuka_rsi")  # a real KR C4: not in the cell
        assert problem is not None and "cannot see the tool of robot 'kuka_rsi'" in problem.message
    finally:
        with_emulator.close()
        without.close()


class _IdealRobot:
    """A robot offering its true tool pose: where it was commanded."""

    closed = False

    def __init__(self) -> None:
        self.commanded = np.eye(4)
        self.moves: list[str] = []

    def pose(self) -> np.ndarray:
        return self.commanded.copy()

    def true_tool2uframe(self) -> np.ndarray:
        return self.pose()

    def move_to(self, tool2uframe: np.ndarray) -> None:
        self.moves.append("move_to")
        self.commanded = np.array(tool2uframe, dtype=float)

    def move_tool(self, offset2tool: np.ndarray) -> None:
        self.moves.append("move_tool")
        self.commanded = self.commanded @ offset2tool

    def jog(self, target) -> None:
        self.moves.append("jog")


def test_a_true_tool_pose_robot_announces_its_moves_and_the_cube_steps_between_holes():
    from dpc_sim.part_motion import PartMotion, PartMotionConfig
    from dpc_sim.virtual_cell import join_cell
    from dpc_sim.world import SimWorld

    from dpc.clock import SimClock
    from dpc.spatial import make_transform

    world = SimWorld(clock=SimClock())
    motion = PartMotion(
        PartMotionConfig(step_between_holes_mm=2.0), np.eye(4), np.random.default_rng(3)
    )
    world.on_gross_move.append(motion.on_gross_move)
    heard = []
    world.on_gross_move.append(heard.append)
    robot = _IdealRobot()
    assert join_cell(world, robot, "ideal")
    assert join_cell(world, robot, "ideal") is False  # joined once, announced once
    target = make_transform(translation_mm=(10.0, 0.0, 5.0))
    part_before = motion.part2world(0.0)
    robot.move_to(target)
    assert robot.moves == ["move_to"]  # the robot's own move still ran
    assert [m.kind for m in heard] == ["move_to"]
    np.testing.assert_allclose(heard[0].from_tool2uframe, np.eye(4), atol=1e-12)
    np.testing.assert_allclose(heard[0].to_tool2uframe, target, atol=1e-12)
    assert motion.step_count == 1  # the cube stepped for a gross move …
    step = np.linalg.norm(motion.part2world(0.0)[:3, 3] - part_before[:3, 3])
    assert 1.0 - 1e-9 <= step <= 2.0 + 1e-9
    robot.move_tool(make_transform(translation_mm=(0.0, 0.0, 3.0)))
    robot.jog(None)
    assert [m.kind for m in heard] == ["move_to", "move_tool", "jog"]
    np.testing.assert_allclose(heard[1].to_tool2uframe[:3, 3], (10.0, 0.0, 8.0), atol=1e-12)
    assert motion.step_count == 1  # … and not for an insertion or a jog


@pytest.mark.slow
def test_the_cube_steps_between_holes_for_a_true_tool_pose_robot(tmp_path):
    """The generated robot's README recipe with a cube that steps between holes: its
    gross moves are announced, so the cube steps, as it does for the ``sim`` robot (and
    this recipe, which probes the holes once, then misses them: the cube really moved)."""
    import yaml

    path, manager = scaffold_recipe(tmp_path, "acme_movebot")
    recipe = yaml.safe_load(path.read_text())
    tracker = recipe["devices"]["tracker"]
    tracker.setdefault("config", {})["part_motion"] = {"step_between_holes_mm": 3.0}
    path.write_text(yaml.safe_dump(recipe))
    job = Job(load_recipe(path, manager=manager), tmp_path / "run", manager, plots=False)
    outcome = job.run()
    motion = job.tracker.world.part_motion
    assert motion.step_count >= 4, outcome.error  # a step at every gross move
    assert all("collision" in (h.reason or "") for h in outcome.holes), outcome.holes
