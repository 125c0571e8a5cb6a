"""The shipped emulator recipes run on the `nominal` cell for both devices, `ideal` is
one `--set` away (the one their header shows), and bad `dynamics` values of every
emulator's simulated side are named recipe errors (exit 2). Loading only: the runs are
in test_fanuc_job.py, test_ctrack_cli.py, test_abb_egm.py and test_kuka_rsi.py."""

from __future__ import annotations

import math
import re
import shlex
import shutil
import tempfile
from pathlib import Path

import pytest
from conftest import installed

from dpc.devices import robot_hand_over
from dpc.errors import ConfigError, RecipeError
from dpc.job import Job
from dpc.recipe.loader import load_recipe
from dpc.response import (
    ROBOT_PRESETS,
    ResponseFile,
    RobotResponse,
    save_response_file,
    with_hand_over,
)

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


# the robot's hand-over beyond the presets' DPM (s): RSI answers in the next IPO cycle;
# EGM takes the answer in its next cycle and low-pass filters it (20 Hz run per 4 ms:
# mean delay (1−α)/α·T, α = 1 − e^(−2π·20·0.004))
EGM_FILTER_S = (
    math.exp(-2 * math.pi * 20 * 0.004) / (1 - math.exp(-2 * math.pi * 20 * 0.004))
) * 0.004
HAND_OVER = {
    "moving_cube_fanuc": (0.0, 0.0),
    "moving_cube_ctrack": (0.0, 0.0),
    "moving_cube_kuka_rsi": (0.004, 0.0),
    "moving_cube_abb_egm": (0.004, EGM_FILTER_S),
}


def built_response(name: str, sets: list[str] = (), folder: Path = ROOT / "recipes"):
    """The response model the job's loop gets, from the devices built in check mode."""
    loaded = load_recipe(folder / f"{name}.yaml", list(sets), manager=installed())
    with tempfile.TemporaryDirectory() as tmp:
        job = Job(loaded, Path(tmp), manager=installed(), plots=False, check=True)
        try:
            job.build_devices(connect=False)
            return job.context.response[0], robot_hand_over(job.context.devices.robot)
        finally:
            job.close_devices()


@pytest.mark.parametrize("name", sorted(RECIPES))
def test_the_response_model_has_the_robots_hand_over(name):
    dead, lag = HAND_OVER[name]
    response, hand = built_response(name)
    assert hand.dead_time_s == pytest.approx(dead) and hand.filter_lag_s == pytest.approx(lag)
    nominal = ROBOT_PRESETS["nominal"]
    assert response.dead_time_s == pytest.approx(nominal.dead_time_s + dead + lag, abs=1e-9)
    assert response.servo_lag_s == nominal.servo_lag_s and response.mode_hz == nominal.mode_hz


def test_the_egm_filter_lag_follows_lp_filter_hz():
    assert EGM_FILTER_S == pytest.approx(0.00612, abs=1e-5)
    _, slow = built_response(
        "moving_cube_abb_egm", ["devices.robot.config.emulator.lp_filter_hz=5"]
    )
    _, fast = built_response(
        "moving_cube_abb_egm", ["devices.robot.config.emulator.lp_filter_hz=200"]
    )
    assert slow.filter_lag_s > 0.025 > 0.001 > fast.filter_lag_s > 0
    with pytest.raises(
        RecipeError, match=r"lp_filter_hz 30 differs from emulator\.lp_filter_hz 20"
    ):
        built_response("moving_cube_abb_egm", ["devices.robot.config.lp_filter_hz=30"])


def test_a_response_file_is_taken_as_measured(tmp_path):
    """A file of `dpc identify` was measured through the hand-over: nothing is added."""
    measured = RobotResponse(dead_time_s=0.027, servo_lag_s=0.031, mode_hz=10.0, mode_damping=0.05)
    shutil.copytree(ROOT / "recipes" / "parts", tmp_path / "parts")
    shutil.copy(ROOT / "recipes" / "moving_cube_kuka_rsi.yaml", tmp_path)
    save_response_file(ResponseFile(robot=measured), tmp_path / "kuka.json")
    response, hand = built_response(
        "moving_cube_kuka_rsi", ["estimator.response=kuka.json"], folder=tmp_path
    )
    assert hand.dead_time_s == pytest.approx(0.004)
    assert response == measured


def test_a_hand_over_must_be_finite_and_not_negative():
    nominal = ROBOT_PRESETS["nominal"]
    assert with_hand_over(nominal, 0.0, 0.0) is nominal
    for bad in (-0.001, math.nan, math.inf):
        with pytest.raises(ConfigError, match="hand-over"):
            with_hand_over(nominal, bad, 0.0)
        with pytest.raises(ConfigError, match="hand-over"):
            with_hand_over(nominal, 0.0, bad)
