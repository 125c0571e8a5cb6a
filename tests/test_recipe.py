"""Recipe loading: valid and invalid example recipes, breadcrumb errors, overrides.

``tests/recipes/valid/*.yaml`` must load; every ``tests/recipes/invalid/<name>.yaml``
must fail with exactly the text of ``<name>.expected``. Files named ``*.part.yaml``
are part descriptions that the recipes beside them refer to.

The plugin manager here is a throwaway one with small test plugins, so these tests
do not depend on dpc's built-in plugins.
"""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest
from conftest import installed
from pydantic import BaseModel, Field

from dpc.errors import RecipeError
from dpc.manager import PluginManager, Provider
from dpc.part import PartSpec
from dpc.plugin import ControllerType, EmptyConfig, RobotType, TrackerType, hookimpl
from dpc.recipe.errors import RecipeValidationError, crumb
from dpc.recipe.loader import (
    LoadedRecipe,
    load_model_file,
    load_part,
    load_recipe,
    parse_yaml,
    recipe_json_schema,
)
from dpc.recipe.overrides import apply_overrides
from dpc.recipe.schema import Recipe
from dpc.steps.insert import InsertParams

HERE = Path(__file__).parent / "recipes"
VALID = sorted(p for p in (HERE / "valid").glob("*.yaml") if not p.name.endswith(".part.yaml"))
INVALID = sorted(p for p in (HERE / "invalid").glob("*.yaml") if not p.name.endswith(".part.yaml"))


# --- a throwaway plugin manager ---------------------------------------------------------


class TrackerConfig(BaseModel, extra="forbid"):
    noise_scale: float = Field(1.0, ge=0, description="multiplies the tracker noise model")


class RobotConfig(BaseModel, extra="forbid"):
    max_mm_per_itp: float = Field(0.2, gt=0, description="largest linear offset per 8 ms ITP (mm)")


class Gains(BaseModel, extra="forbid"):
    kp: float = 0.5
    ki: float = 0.0
    kd: float = 0.0


class PidConfig(BaseModel, extra="forbid"):
    gains: dict[str, Gains] = Field(default_factory=dict)


def _factory(config, context):  # never called: loading builds no device
    raise AssertionError("a recipe load must not build devices")


class _TestPlugins:
    @hookimpl
    def dpc_trackers(self):
        return [TrackerType(name="sim", factory=_factory, config=TrackerConfig)]

    @hookimpl
    def dpc_robots(self):
        return [
            RobotType(name="sim", factory=_factory, config=RobotConfig),
            RobotType(name="fanuc_dpm", factory=_factory, config=RobotConfig),
        ]

    @hookimpl
    def dpc_controllers(self):
        return [
            ControllerType(name="pid", factory=_factory, config=PidConfig),
            ControllerType(name="direct", factory=_factory),
            ControllerType(name="deadbeat", factory=_factory, default=True),
        ]


@pytest.fixture
def manager() -> PluginManager:
    m = PluginManager()
    m.register(_TestPlugins(), Provider("t", "test", "0", "test"))
    assert m.load_module("dpc.steps.plugin", "steps") is None  # dpc's own steps
    return m


def _error(path: Path | str, manager: PluginManager, overrides: list[str] | None = None) -> str:
    with pytest.raises(RecipeError) as info:
        load_recipe(path, overrides or [], manager=manager)
    assert info.value.exit_code == 2
    return str(info.value)


# --- example recipes ------------------------------------------------------------------------


@pytest.mark.parametrize("path", VALID, ids=lambda p: p.stem)
def test_valid_recipe_loads(path: Path, manager: PluginManager) -> None:
    loaded = load_recipe(path, manager=manager)
    assert isinstance(loaded, LoadedRecipe)
    assert isinstance(loaded.recipe, Recipe)
    assert isinstance(loaded.part, PartSpec) and loaded.recipe.part is loaded.part
    assert {"tracker", "robot", "controller"} <= set(loaded.configs)
    assert loaded.raw["schema_version"] == 1


@pytest.mark.parametrize("path", INVALID, ids=lambda p: p.stem)
def test_invalid_recipe_message(path: Path, manager: PluginManager, monkeypatch) -> None:
    monkeypatch.chdir(path.parent)  # messages name files as given: relative here
    expected = path.with_suffix(".expected").read_text(encoding="utf-8").rstrip("\n")
    assert _error(path.name, manager) == expected


def test_every_invalid_recipe_has_expected_text() -> None:
    recipes = {p.stem for p in INVALID}
    expected = {p.stem for p in (HERE / "invalid").glob("*.expected")}
    assert recipes == expected
    assert len(recipes) >= 15


def test_loaded_values(manager: PluginManager) -> None:
    loaded = load_recipe(HERE / "valid" / "inline_part.yaml", manager=manager)
    assert loaded.configs["robot"] == RobotConfig(max_mm_per_itp=0.2)
    assert loaded.configs["controller"].gains["x"].kp == 0.6
    assert loaded.part.hole_ids() == ["H1", "H2", "H3", "H4"]
    assert loaded.recipe.rounds == 2

    minimal = load_recipe(HERE / "valid" / "minimal.yaml", manager=manager)
    assert minimal.recipe.steps[2].insert == InsertParams()  # `- insert:` is all defaults
    assert minimal.configs["controller"] == EmptyConfig()  # the default controller (deadbeat)

    servo = load_recipe(HERE / "valid" / "servo.yaml", manager=manager)
    assert servo.configs["steps[1].controller"].gains["x"].kp == 1.2
    assert "steps[0].controller" not in servo.configs


def test_part_file_is_relative_to_the_recipe(manager: PluginManager, tmp_path, monkeypatch) -> None:
    monkeypatch.chdir(tmp_path)  # not the recipe's folder
    loaded = load_recipe(HERE / "valid" / "part_file.yaml", manager=manager)
    assert loaded.raw["part"] == "thesis_cube.part.yaml"
    assert loaded.part == load_part(HERE / "valid" / "thesis_cube.part.yaml")


# --- exact messages, spelled out ------------------------------------------------------------


def test_deep_depth_message(manager: PluginManager, monkeypatch) -> None:
    monkeypatch.chdir(HERE / "invalid")
    assert _error("deep_depth.yaml", manager) == (
        "deep_depth.yaml:11: steps[2] → insert → depth_mm: expected a number, got 'deep'\n"
        "  hint: depth_mm: insertion depth along the tool Z axis (mm)"
    )


def test_missing_schema_version_is_checked_first(manager: PluginManager, monkeypatch) -> None:
    # moving.yaml also lacks part and steps: only the version is reported
    monkeypatch.chdir(HERE / "invalid")
    assert _error("moving.yaml", manager) == (
        "moving.yaml:1: schema_version: missing; this dpc reads schema version 1\n"
        "  hint: add `schema_version: 1` as the first key"
    )


def test_all_errors_sorted_by_line(manager: PluginManager, monkeypatch) -> None:
    monkeypatch.chdir(HERE / "invalid")
    with pytest.raises(RecipeValidationError) as info:
        load_recipe("many_errors.yaml", manager=manager)
    lines = [i.line for i in info.value.issues]
    assert lines == sorted(lines) and len(lines) == 10
    assert info.value.issues[0].headline == "many_errors.yaml:2: name: expected a string, got 2016"


def test_load_model_file_names_the_part_file(tmp_path) -> None:
    bad = tmp_path / "cube.yaml"
    bad.write_text("name: cube\nholes:\n  - id: H1\n    center: [0, 0, 50.8]\n    axis: up\n")
    with pytest.raises(RecipeError) as info:
        load_model_file(bad, PartSpec)
    assert str(info.value) == (
        f"{bad}:5: holes[0] → axis: expected 3 numbers [X, Y, Z], got 'up'\n"
        "  hint: axis: insertion direction into the part (unit vector, part frame)"
    )
    with pytest.raises(RecipeError) as info:
        load_part(tmp_path / "nowhere.yaml")
    assert str(info.value) == f"{tmp_path / 'nowhere.yaml'}: no such file"


def test_unknown_plugin_lists_installed_when_nothing_is_close(
    manager: PluginManager, tmp_path
) -> None:
    recipe = (
        (HERE / "valid" / "minimal.yaml")
        .read_text()
        .replace("robot: {plugin: sim}", "robot: {plugin: kuka}")
    )
    path = tmp_path / "r.yaml"
    path.write_text(recipe)
    assert _error(path, manager) == (
        f"{path}:7: devices → robot → plugin: unknown robot plugin 'kuka'\n"
        "  hint: installed robots: fanuc_dpm, sim; `dpc plugins` lists them"
        " (a plugin's appear once it is installed: pip install -e DIR)"
    )


# --- line map ----------------------------------------------------------------------------------


def test_line_map_records_keys_and_items() -> None:
    text = (
        "a: 1\n"
        "steps:\n"
        "  - insert:\n"
        "      depth_mm: 3\n"
        "  - probe_holes: {holes: [H1,\n"
        "      H2]}\n"
        "base: &b {x: 1, y: 2}\n"
        "derived:\n"
        "  <<: *b\n"
        "  y: 3\n"
    )
    doc = parse_yaml(text, "t.yaml")
    lines = doc.source.lines
    assert lines[("a",)] == 1
    assert lines[("steps", 0)] == 3
    assert lines[("steps", 0, "insert", "depth_mm")] == 4
    assert lines[("steps", 1, "probe_holes", "holes", 1)] == 6
    assert lines[("derived", "x")] == 7  # merged from the anchor
    assert lines[("derived", "y")] == 10  # the explicit key wins
    assert doc.data["derived"] == {"x": 1, "y": 3}
    assert doc.source.line_of(("steps", 0, "insert", "retract")) == 3  # nearest recorded


def test_breadcrumbs() -> None:
    assert crumb(("steps", 2, "insert", "depth_mm")) == "steps[2] → insert → depth_mm"
    assert crumb(("part", "holes", 0)) == "part → holes[0]"
    assert crumb(()) == ""


def test_duplicate_keys_in_nested_and_flow_mappings() -> None:
    with pytest.raises(RecipeValidationError) as info:
        parse_yaml("a:\n  b: 1\n  c: 2\n  b: 3\nd: {e: 1, e: 2}\n", "t.yaml")
    assert [str(i) for i in info.value.issues] == [
        "t.yaml:4: a: duplicate key 'b' (first at line 2)\n"
        "  hint: a key may appear once in a mapping: delete or rename one of them",
        "t.yaml:5: d: duplicate key 'e' (twice on this line)\n"
        "  hint: a key may appear once in a mapping: delete or rename one of them",
    ]


def test_unclosed_flow_sequence() -> None:
    with pytest.raises(RecipeError) as info:
        parse_yaml("uframe: [0, 0, 0\nname: x\n", "r.yaml")
    assert str(info.value) == (
        "r.yaml:2:5: expected ',' or ']', but got ':'\n"
        "  hint: close the [ ... ] opened at line 1, and separate the items with commas"
    )


# --- overrides ----------------------------------------------------------------------------

DATA = {
    "controller": {"plugin": "pid"},
    "devices": {"tracker": {"plugin": "sim", "config": None}},
    "steps": [{"teach_uframe": {}}, {"teach_approach": None}, {"insert": {"depth_mm": 20}}],
    "name": "x",
}


def test_override_nested_key_and_list_index() -> None:
    out = apply_overrides(DATA, ["steps.2.insert.depth_mm=25", "name=moving"])
    assert out["steps"][2]["insert"]["depth_mm"] == 25
    assert out["name"] == "moving"
    assert DATA["steps"][2]["insert"]["depth_mm"] == 20  # the input is not changed


def test_override_creates_missing_keys() -> None:
    out = apply_overrides(
        DATA,
        [
            "controller.config.gains.x.kp=1.2",
            "devices.tracker.config.noise_scale=0",  # config: null → a mapping
            "steps.1.teach_approach.holes=[H1, H2]",  # teach_approach: null → a mapping
        ],
    )
    assert out["controller"]["config"] == {"gains": {"x": {"kp": 1.2}}}
    assert out["devices"]["tracker"]["config"] == {"noise_scale": 0}
    assert out["steps"][1] == {"teach_approach": {"holes": ["H1", "H2"]}}


@pytest.mark.parametrize(
    ("value", "parsed"),
    [
        ("true", True),
        ("0.5", 0.5),
        ("[1,2,3]", [1, 2, 3]),
        ("null", None),
        ("deep", "deep"),
        ("{kp: 1}", {"kp": 1}),
    ],
)
def test_override_values_are_yaml(value, parsed) -> None:
    assert apply_overrides(DATA, [f"name={value}"])["name"] == parsed


@pytest.mark.parametrize(
    ("override", "message"),
    [
        (
            "steps.9.insert.depth_mm=1",
            "--set steps.9.insert.depth_mm=1: steps has 3 items\n"
            "  hint: list indices start at 0: use 0 to 2",
        ),
        (
            "name.first=1",
            "--set name.first=1: name is a string ('x'), not a mapping or a list\n"
            "  hint: set name itself: --set name=...",
        ),
        (
            "steps.last.insert=1",
            "--set steps.last.insert=1: steps is a list; address its items by index (0 to 2)\n"
            "  hint: e.g. --set steps[0].insert=...",
        ),
        (
            "depth_mm",
            "--set depth_mm: expected path.to.key=value\n"
            "  hint: e.g. --set steps[2].insert.depth_mm=25 (or steps.2.insert.depth_mm=25)",
        ),
        (
            "steps..x=1",
            "--set steps..x=1: empty key in the path 'steps..x'\n"
            "  hint: e.g. --set steps[2].insert.depth_mm=25 (or steps.2.insert.depth_mm=25)",
        ),
    ],
)
def test_override_errors(override: str, message: str) -> None:
    with pytest.raises(RecipeError) as info:
        apply_overrides(DATA, [override])
    assert str(info.value) == message


def test_overrides_are_validated_and_marked(manager: PluginManager, monkeypatch) -> None:
    monkeypatch.chdir(HERE / "valid")
    loaded = load_recipe(
        "inline_part.yaml",
        [
            "steps.3.insert.depth_mm=15",
            "controller.config.gains.x.kp=1.2",
            "devices.tracker.config.noise_scale=0",
        ],
        manager=manager,
    )
    assert loaded.recipe.steps[3].insert.depth_mm == 15
    assert loaded.configs["controller"].gains["x"].kp == 1.2
    assert loaded.configs["tracker"].noise_scale == 0
    assert loaded.raw["steps"][3]["insert"]["depth_mm"] == 15

    sets = ["steps.3.insert.depth_mm=deep", "devices.robot.config.max_mm_per_itp=-1", "rounds=0"]
    assert _error("inline_part.yaml", manager, sets) == (
        "--set steps.3.insert.depth_mm=deep: steps[3] → insert → depth_mm: "
        "expected a number, got 'deep'\n"
        "  hint: depth_mm: insertion depth along the tool Z axis (mm)\n"
        "--set devices.robot.config.max_mm_per_itp=-1: devices → robot → config → max_mm_per_itp: "
        "must be > 0, got -1\n"
        "  hint: max_mm_per_itp: largest linear offset per 8 ms ITP (mm)\n"
        "--set rounds=0: rounds: must be >= 1, got 0\n"
        "  hint: rounds: how often the insert steps are repeated (teach steps run once)"
    )


def test_file_errors_keep_their_lines_next_to_overrides(
    manager: PluginManager, monkeypatch
) -> None:
    monkeypatch.chdir(HERE / "invalid")
    assert _error("deep_depth.yaml", manager, ["steps.0.teach_uframe.samples=0"]) == (
        "deep_depth.yaml:11: steps[2] → insert → depth_mm: expected a number, got 'deep'\n"
        "  hint: depth_mm: insertion depth along the tool Z axis (mm)\n"
        "--set steps.0.teach_uframe.samples=0: steps[0] → teach_uframe → samples: must be >= 1, got 0\n"
        "  hint: samples: frames averaged per point"
    )


# --- JSON Schema and weight -------------------------------------------------------------


def test_json_schema() -> None:
    schema = recipe_json_schema(installed())
    assert schema["$schema"] == "https://json-schema.org/draft/2020-12/schema"
    assert schema["title"] == "dpc recipe (schema version 1)"
    assert "steps" in schema["required"] and "schema_version" in schema["required"]
    plugin_ref = schema["$defs"]["PluginRef"]["properties"]["config"]
    assert {"type": "object", "additionalProperties": True} in plugin_ref["anyOf"]
    json.dumps(schema)


def test_loading_imports_nothing_heavy() -> None:
    code = (
        "import sys; import dpc.recipe, dpc.recipe.loader; "
        "heavy = [m for m in ('pinocchio', 'open3d', 'cv2', 'matplotlib') if m in sys.modules]; "
        "print(heavy)"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "[]"
