"""The shipped emulator recipes run on the `nominal` cell for both devices, `ideal` is
one `--set` away (the one their header shows), and bad `dynamics` values of every
emulator's simulated side are named recipe errors (exit 2). Loading only: the runs are
in test_fanuc_job.py, test_ctrack_cli.py, test_abb_egm.py and test_kuka_rsi.py."""

from __future__ import annotations

import re
import shlex
from pathlib import Path

import pytest
from conftest import installed

from dpc.errors import RecipeError
from dpc.recipe.loader import load_recipe

ROOT = Path(__file__).resolve().parents[1]

# recipe → (the robot side's dynamics key, the tracker side's)
RECIPES = {
    "moving_cube_fanuc": (
        "devices.robot.config.emulator.dynamics",
        "devices.tracker.config.dynamics",
    ),
    "moving_cube_abb_egm": (
        "devices.robot.config.emulator.dynamics",
        "devices.tracker.config.dynamics",
    ),
    "moving_cube_kuka_rsi": (
        "devices.robot.config.emulator.dynamics",
        "devices.tracker.config.dynamics",
    ),
    "moving_cube_ctrack": (
        "devices.robot.config.dynamics",
        "devices.tracker.config.emulator.dynamics",
    ),
}


def get(data: dict, dotted: str):
    for key in dotted.split("."):
        data = data[key]
    return data


def config_of(recipe) -> dict:
    return {"devices": recipe.model_dump(mode="python")["devices"]}


@pytest.mark.parametrize("name", sorted(RECIPES))
def test_shipped_on_nominal_and_ideal_one_set_away(name):
    path = ROOT / "recipes" / f"{name}.yaml"
    robot_key, tracker_key = RECIPES[name]
    loaded = load_recipe(path, manager=installed())
    data = config_of(loaded.recipe)
    assert get(data, robot_key) == "nominal" and get(data, tracker_key) == "nominal"
    assert loaded.recipe.estimator.kind == "kalman"
    assert loaded.recipe.estimator.response == "nominal"
    # the header's ideal command line, as given
    header = path.read_text().split("schema_version")[0]
    joined = header.replace("\\\n#", " ")
    (line,) = [ln for ln in joined.splitlines() if "=ideal" in ln]
    args = shlex.split(line.lstrip("# ").split("#")[0])
    sets = [args[i + 1] for i, a in enumerate(args) if a == "--set"]
    assert {s.split("=")[0] for s in sets} == {robot_key, tracker_key, "estimator.response"}
    ideal = load_recipe(path, sets, manager=installed())
    data = config_of(ideal.recipe)
    assert get(data, robot_key) == "ideal" and get(data, tracker_key) == "ideal"


BAD = [
    ("{mode_hz: 200}", "Nyquist"),
    ("{mode_damping: 1.0}", "mode_damping"),
    ("{dead_time_s: -0.01}", "dead_time_s"),
    ("{servo_lag_s: .nan}", "servo_lag_s"),
    ("{bogus: 1}", "bogus"),
    ("fast", "unknown preset 'fast'"),
]
BAD_TRACKER = [
    ("{noise_correlation: 1.0}", "noise_correlation"),
    ("{latency_s: -0.1}", "latency_s"),
    ("{bogus: 1}", "bogus"),
    ("slow", "unknown preset 'slow'"),
]


@pytest.mark.parametrize("name", sorted(RECIPES))
@pytest.mark.parametrize(
    ("side", "value", "message"),
    [("robot", *b) for b in BAD] + [("tracker", *b) for b in BAD_TRACKER],
)
def test_bad_dynamics_are_named_recipe_errors(name, side, value, message):
    robot_key, tracker_key = RECIPES[name]
    key = robot_key if side == "robot" else tracker_key
    with pytest.raises(RecipeError) as exc:
        load_recipe(ROOT / "recipes" / f"{name}.yaml", [f"{key}={value}"], manager=installed())
    assert exc.value.exit_code == 2
    text = str(exc.value)
    assert "dynamics" in text and re.search(re.escape(message), text), text
