"""A run imports no library once its devices are open (:mod:`dpc.preload`): a first
import mid-step held up the thread answering the controller for 0.44 s on a loaded
machine (a Fanuc GET_STATUS unanswered past 150 ms). Checked in a fresh interpreter
(this one has imported everything already), over the Fanuc emulator, whose simulated
arm the job does not build before its steps: a recipe that teaches a user frame and a
TCP (least squares) and inserts one hole (the estimator's response model and
statistics), and one that follows a path (the path predictor's response model)."""

from __future__ import annotations

import json
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]

SCRIPT = textwrap.dedent(
    """
    import json, sys
    from pathlib import Path
    from dpc.job import Job
    from dpc.manager import PluginManager, Provider
    from dpc.plugin import hookimpl
    from dpc.recipe.loader import load_recipe

    class Watch:
        before = None
        after = None

        @hookimpl
        def dpc_before_step(self, step, index, job):
            if self.before is None:
                self.before = set(sys.modules)

        @hookimpl
        def dpc_after_step(self, step, index, job, result):
            self.after = set(sys.modules)

    recipe, out = sys.argv[1], Path(sys.argv[2])
    manager = PluginManager()
    manager.load_entrypoints()
    watch = Watch()
    manager.register(watch, Provider("preload-test", "(test)", "", __name__))
    overrides = json.loads(sys.argv[3])
    job = Job(load_recipe(Path(recipe), overrides, manager=manager), out, manager, plots=False)
    outcome = job.run()
    new = sorted(watch.after - watch.before)
    print(json.dumps({"exit": outcome.exit_code, "error": outcome.error, "new": new}))
    """
)


HEAVY = {"scipy", "numpy", "pinocchio", "open3d", "cv2", "matplotlib"}

QUICK = [
    "steps.0.teach_uframe.samples=6",
    "devices.robot.config.emulator.robot.speed_mm_s=1500",
    "devices.robot.config.emulator.robot.joint_speed_deg_s=400",
    "devices.robot.config.emulator.robot.jog_s=0.1",
    "devices.robot.config.emulator.robot.settle_s=0.05",
    # what is checked is the imports: room for a loaded machine
    "devices.robot.config.reply_timeout_s=1.0",
]
CASES = {
    "moving_cube_fanuc": ["steps.2.teach_approach.holes=[H1]", "steps.3.insert.holes=[H1]"],
    "follow_path_fanuc": [
        "steps.2.follow_path.segments.0.line.end=[-30, 50.8, 50.8]",
        "steps.2.follow_path.tolerance_mm=0.5",
        "steps.3.follow_path.segments.0.arc.sweep_deg=30",
        "steps.3.follow_path.tolerance_mm=0.5",
    ],
}


@pytest.mark.realtime
@pytest.mark.parametrize("name", sorted(CASES))
def test_a_run_imports_no_library_once_its_devices_are_open(tmp_path, name):
    recipe = ROOT / "recipes" / f"{name}.yaml"
    overrides = json.dumps(QUICK + CASES[name])
    res = subprocess.run(
        [sys.executable, "-c", SCRIPT, str(recipe), str(tmp_path / "run"), overrides],
        capture_output=True,
        text=True,
        timeout=300,
        cwd=ROOT,
    )
    assert res.returncode == 0, res.stderr[-3000:]
    got = json.loads(res.stdout.strip().splitlines()[-1])
    assert got["exit"] == 0, got["error"]
    heavy = sorted({".".join(m.split(".")[:2]) for m in got["new"] if m.split(".")[0] in HEAVY})
    assert heavy == [], f"imported mid-run (add them to dpc.preload.RUN_LIBRARIES): {heavy}"
