"""__plugin__: dpc's conformance checks for steps, the README's recipe run end to end
in dpc's simulated cell (simulated time) by ``dpc run``, and the step's own maths."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from dpc.cli import main
from dpc.errors import RecipeError
from dpc.recipe.loader import load_recipe
from dpc.spatial import pose_from_xyzwpr
from dpc.testing import check_plugin_module, check_step_type
from pydantic import ValidationError

from __plugin__ import plugin
from __plugin__.config import __Plugin__Params
from __plugin__.step import pose_error

ROOT = Path(__file__).resolve().parents[1]
RECIPE = ROOT / "recipes" / "__plugin___cube.yaml"
POSE = [100, 100, 350, 180, 0, 0]


def readme_run() -> list[str]:
    """The arguments of the README's ``dpc run`` line: what it says is what is tested."""
    lines = (ROOT / "README.md").read_text(encoding="utf-8").splitlines()
    (line,) = [ln for ln in lines if ln.startswith("dpc run ")]
    return line.split("#")[0].split()[1:]


def record():
    (rec,) = plugin.dpc_steps()
    return rec


def test_the_plugin_module_conforms():
    report = check_plugin_module(plugin)
    assert "step '__plugin__': config.descriptions" in report.passed


def test_the_step_conforms():
    report = check_step_type(
        record(),
        {"poses": [POSE]},
        bad_params=[
            {"poses": []},
            {"poses": [[100, 100, 350]]},
            {"poses": [POSE], "samples": 0},
            {"poses": [POSE], "max_error_mm": -1},
            {"poses": [POSE], "bogus": 1},
        ],
    )
    assert not report.skipped, report


def test_installed_and_found_by_dpc(dpc_manager):
    found = dpc_manager.get("step", "__plugin__")
    assert found.provider.distribution == "__dist__"


def test_the_readme_recipe_runs_in_the_simulated_cell(tmp_path, capsys, monkeypatch):
    """The README's ``dpc run recipes/__plugin___cube.yaml``, run in this process."""
    monkeypatch.chdir(ROOT)
    out = tmp_path / "run"
    assert readme_run()[:2] == ["run", "recipes/__plugin___cube.yaml"]
    code = main([*readme_run(), "--out", str(out), "--quiet"])
    assert code == 0, capsys.readouterr().err
    report = json.loads((out / "report.json").read_text())
    assert report["status"] == "completed"
    assert [h["status"] for r in report["rounds"] for h in r["holes"]] == ["inserted"]
    (ran,) = [s for s in report["meta"]["steps"] if s["kind"] == "__plugin__"]
    assert (ran["index"], ran["round"]) == (1, 1)
    poses = ran["result"]["poses"]
    assert [p["pose"] for p in poses] == [
        [100, 100, 350, 180, 0, 0],
        [300, 100, 350, 180, 0, 0],
        [200, 300, 300, 170, 10, 30],
    ]
    for p in poses:
        # the simulated arm misses commanded poses by tenths of a mm to a few mm (its
        # kinematic errors): not zero, and not metres or a frame mix-up (hundreds of mm)
        assert 0.001 < p["position_mm"] < 5.0, p
        assert p["position_mm"] == pytest.approx(float(np.linalg.norm(p["xyz_mm"])), abs=1e-3)
        assert 0.0 <= p["orientation_deg"] < 1.0, p
    assert ran["result"]["max_position_mm"] == max(p["position_mm"] for p in poses)
    assert not any("__plugin__" in w for w in report["warnings"])  # max_error_mm 2.0


def test_an_error_above_the_bound_warns_in_the_report(tmp_path, capsys):
    out = tmp_path / "run"
    args = ["run", str(RECIPE), "--out", str(out), "--no-plots", "--quiet"]
    args += ["--set", "steps[1].__plugin__.max_error_mm=0.0001"]
    assert main(args) == 0, capsys.readouterr().err
    report = json.loads((out / "report.json").read_text())
    assert any("__plugin__ (steps[1]) pose 0: position error" in w for w in report["warnings"])


@pytest.mark.parametrize(
    ("override", "message"),
    [
        ("steps[1].__plugin__.samples=0", "steps[1] → __plugin__ → samples"),
        ("steps[1].__plugin__.sampels=3", "unknown key 'sampels'"),
        ("steps[1].__plugin__.poses=[[1, 2, 3]]", "steps[1] → __plugin__ → poses"),
    ],
)
def test_bad_params_are_recipe_errors_with_their_path(dpc_manager, override, message):
    with pytest.raises(RecipeError) as info:
        load_recipe(RECIPE, [override], manager=dpc_manager)
    assert info.value.exit_code == 2
    assert message in str(info.value), str(info.value)


def test_the_step_needs_the_user_frame(dpc_manager):
    steps = "steps=[{__plugin__: {poses: [[100, 100, 350, 180, 0, 0]]}}]"
    with pytest.raises(RecipeError, match="user frame"):
        load_recipe(RECIPE, [steps], manager=dpc_manager)


def test_pose_error_in_the_user_frame():
    commanded = pose_from_xyzwpr([100, 0, 300, 180, 0, 0])
    measured = pose_from_xyzwpr([100.3, -0.4, 300, 180, 0, 0.5])
    error = pose_error(commanded, measured)
    assert error["xyz_mm"] == pytest.approx([0.3, -0.4, 0.0], abs=1e-4)
    assert error["position_mm"] == pytest.approx(0.5, abs=1e-4)
    assert error["orientation_deg"] == pytest.approx(0.5, abs=1e-3)
    assert pose_error(commanded, commanded)["position_mm"] == 0.0


def test_unknown_params_are_errors():
    with pytest.raises(ValidationError, match="bogus"):
        __Plugin__Params(poses=[POSE], bogus=1)
