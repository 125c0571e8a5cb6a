"""``dpc new-plugin``: the project it writes, its refusals, and the issue's target end
to end — from ``dpc new-plugin`` to a plugin listed by ``dpc plugins`` and passing
the conformance suite, with one command plus ``pip install`` and no edits."""

from __future__ import annotations

import os
import subprocess
import sys
import tomllib
from pathlib import Path

import pytest
from plugin_venv import make_plugin_venv, plugin_env

from dpc.scaffold import KINDS, ScaffoldError, new_plugin, render

ROOT = Path(__file__).resolve().parents[1]


def test_writes_a_project_with_the_dpc_entry_point(cli, tmp_path):
    target = tmp_path / "acme"
    result = cli("new-plugin", "acme_tracker", "--kind", "tracker", "--dir", target)
    assert result.code == 0, result.err
    assert "pip install -e" in result.out and "pytest" in result.out
    meta = tomllib.loads((target / "pyproject.toml").read_text())
    assert meta["build-system"] == {
        "requires": ["setuptools>=64"],
        "build-backend": "setuptools.build_meta",
    }
    assert meta["project"]["name"] == "acme-tracker"
    assert meta["project"]["entry-points"]["dpc"] == {"acme_tracker": "acme_tracker.plugin"}
    assert "-p dpc.testing.pytest_plugin" in meta["tool"]["pytest"]["ini_options"]["addopts"]
    for rel in (
        "README.md",
        "acme_tracker/__init__.py",
        "acme_tracker/plugin.py",
        "acme_tracker/config.py",
        "acme_tracker/tracker.py",
        "tests/test_acme_tracker.py",
    ):
        assert (target / rel).is_file(), rel
    plugin = (target / "acme_tracker/plugin.py").read_text()
    assert "@hookimpl" in plugin and "def dpc_trackers()" in plugin
    assert "from dpc.testing import" in (target / "tests/test_acme_tracker.py").read_text()


def test_the_default_folder_is_the_name(cli, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    assert cli("new-plugin", "acme_ctl", "--kind", "controller").code == 0
    assert (tmp_path / "acme_ctl" / "acme_ctl" / "controller.py").is_file()


@pytest.mark.parametrize(
    ("name", "message"),
    [
        ("9lives", "not a lower-case Python identifier"),
        ("Acme", "not a lower-case Python identifier"),
        ("acme-tracker", "not a lower-case Python identifier"),
        ("class", "Python keyword"),
        ("dpc_mine", "belong to dpc"),
        ("json", "already an importable module"),
    ],
)
def test_bad_names_are_refused_and_nothing_is_written(cli, tmp_path, name, message):
    target = tmp_path / "out"
    result = cli("new-plugin", name, "--kind", "tracker", "--dir", target)
    assert result.code == 2
    assert message in result.err and "Traceback" not in result.err
    assert not target.exists()


def test_a_registered_device_name_is_refused(cli, tmp_path):
    result = cli("new-plugin", "pid", "--kind", "controller", "--dir", tmp_path / "x")
    assert result.code == 2 and "already installed" in result.err
    result = cli("new-plugin", "insert", "--kind", "step", "--dir", tmp_path / "x")
    assert result.code == 2 and "a step named 'insert' is already installed" in result.err
    assert "step names are unique" in result.err and not (tmp_path / "x").exists()


def test_a_step_project_ships_a_recipe_of_the_simulated_cell(cli, tmp_path):
    """``--kind step``: registered by hook ``dpc_steps`` with a ``StepType`` (as dpc's own
    steps are), and a recipe that uses the step, named by the README and the output."""
    target = tmp_path / "acme_step"
    result = cli("new-plugin", "acme_step", "--kind", "step", "--dir", target)
    assert result.code == 0, result.err
    recipe = "recipes/acme_step_cube.yaml"
    assert f"dpc run {target / recipe}" in result.out
    assert f"dpc run {recipe}" in (target / "README.md").read_text()
    plugin = (target / "acme_step/plugin.py").read_text()
    assert "def dpc_steps() -> list[StepType]:" in plugin and "factory=AcmeStep," in plugin
    assert "class AcmeStep(StepBase):" in (target / "acme_step/step.py").read_text()
    assert "check_step_type" in (target / "tests/test_acme_step.py").read_text()
    import yaml

    steps = yaml.safe_load((target / recipe).read_text())["steps"]
    assert [next(iter(s)) for s in steps] == [
        "teach_uframe",
        "acme_step",
        "teach_approach",
        "insert",
    ]


def test_never_overwrites(cli, tmp_path):
    target = tmp_path / "taken"
    target.mkdir()
    (target / "keep.txt").write_text("mine")
    result = cli("new-plugin", "acme_robot", "--kind", "robot", "--dir", target)
    assert result.code == 2 and "never overwrites" in result.err
    assert sorted(p.name for p in target.iterdir()) == ["keep.txt"]
    (tmp_path / "a_file").write_text("")
    with pytest.raises(ScaffoldError, match="not a folder"):
        new_plugin("acme_robot", "robot", tmp_path / "a_file")


def test_an_unknown_kind_is_a_usage_error(cli, tmp_path):
    result = cli("new-plugin", "acme_x", "--kind", "camera", "--dir", tmp_path / "x")
    assert result.code == 2 and "invalid choice" in result.err
    with pytest.raises(ScaffoldError, match="unknown kind"):
        render("acme_x", "camera")


def test_help_stays_fast_and_lists_the_command():
    """`dpc --help` loads the plugins (it lists their commands) but none of the heavy
    libraries their devices need; a built-in command's help loads no plugin at all."""
    proc = subprocess.run(
        [sys.executable, "-X", "importtime", "-m", "dpc.cli", "--help"],
        capture_output=True,
        text=True,
        cwd=ROOT,
    )
    assert proc.returncode == 0 and "new-plugin" in proc.stdout and "    fk" in proc.stdout
    imported = {line.split("|")[-1].strip() for line in proc.stderr.splitlines()}
    heavy = {"dpc.scaffold", "dpc.testing", "scipy", "pinocchio", "open3d", "cv2", "matplotlib"}
    assert not heavy & imported
    # the built-in commands' modules load only when that command runs
    assert {m for m in imported if m.startswith("dpc.commands.")} == {"dpc.commands.common"}
    proc = subprocess.run(
        [sys.executable, "-X", "importtime", "-m", "dpc.cli", "new-plugin", "--help"],
        capture_output=True,
        text=True,
        cwd=ROOT,
    )
    imported = {line.split("|")[-1].strip() for line in proc.stderr.splitlines()}
    assert proc.returncode == 0
    assert not {"dpc.scaffold", "dpc.testing", "numpy", "pydantic", "dpc_sim"} & imported
    commands = {m for m in imported if m.startswith("dpc.commands.")}
    assert commands == {"dpc.commands.common", "dpc.commands.new_plugin"}


def test_the_generated_tests_stop_with_the_fix_when_not_installed(tmp_path):
    """``pytest`` in a project that was not ``pip install``-ed: one line saying what to
    do, not a page of failures of a plugin dpc cannot find (its conftest.py)."""
    made = new_plugin("acme_uninstalled", "controller", tmp_path / "p")
    proc = subprocess.run(
        [sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider"],
        capture_output=True,
        text=True,
        cwd=made.root,
        env={
            **{k: v for k, v in os.environ.items() if not k.startswith("PYTEST_")},
            "PYTEST_DISABLE_PLUGIN_AUTOLOAD": "1",
        },
        timeout=120,
    )
    assert proc.returncode == 4, proc.stdout + proc.stderr  # pytest's usage error
    assert "acme-uninstalled is not installed in this environment" in proc.stderr
    assert "run `pip install -e .` in this folder first" in proc.stderr
    assert "Traceback" not in proc.stderr + proc.stdout


@pytest.mark.parametrize("kind", KINDS)
def test_the_generated_code_is_lint_clean(tmp_path, kind):
    made = new_plugin(f"acme_{kind}", kind, tmp_path / kind)
    for cmd in (["check", "--no-cache", "."], ["format", "--no-cache", "--check", "."]):
        proc = subprocess.run(
            [sys.executable, "-m", "ruff", *cmd], capture_output=True, text=True, cwd=made.root
        )
        assert proc.returncode == 0, proc.stdout + proc.stderr


def test_from_new_plugin_to_listed_and_conforming(cli, tmp_path):
    """The issue's target: for every kind, ``dpc new-plugin`` then ``pip install`` (into
    a fresh venv that sees dpc), and the plugin is listed by that venv's ``dpc plugins``
    and passes its generated tests (the conformance suite; a step's also run the ``dpc
    run`` line of its README in the simulated cell) — no edits in between."""
    projects = {}
    for kind in KINDS:
        name = f"acme_{kind}"
        assert cli("new-plugin", name, "--kind", kind, "--dir", tmp_path / name).code == 0
        projects[kind] = tmp_path / name
    bin_dir = make_plugin_venv(tmp_path, *projects.values())
    env = plugin_env(DPC_PLUGIN_AUTOLOAD="1")
    # the generated tests need no pytest plugin but dpc's own (their addopts load it);
    # not autoloading the others (hypothesis, benchmark, xdist) saves ~3 s per run
    test_env = {**env, "PYTEST_DISABLE_PLUGIN_AUTOLOAD": "1"}

    runs = {
        kind: subprocess.Popen(
            [str(bin_dir / "pytest"), "-q", "-rsp", "-p", "no:cacheprovider"],
            cwd=root,
            env=test_env,
            stdout=subprocess.PIPE,
            stderr=subprocess.STDOUT,
            text=True,
        )
        for kind, root in projects.items()
    }
    listed = subprocess.run(
        [str(bin_dir / "dpc"), "plugins"], env=env, capture_output=True, text=True, timeout=120
    )
    outputs = {kind: proc.communicate(timeout=300)[0] for kind, proc in runs.items()}

    assert listed.returncode == 0, listed.stderr
    rows = [line.split() for line in listed.stdout.splitlines()]
    for kind in KINDS:
        name = f"acme_{kind}"
        row = next((r for r in rows if r[:2] == [kind, name]), None)
        assert row is not None, f"{kind} {name} not listed:\n{listed.stdout}"
        assert f"(acme-{kind}" in " ".join(row)
    for kind, proc in runs.items():
        assert proc.returncode == 0, f"{kind}:\n{outputs[kind]}"
        assert " passed" in outputs[kind] and "skipped" not in outputs[kind], outputs[kind]
    # the step's generated tests ran its README's `dpc run` line end to end
    ran = "PASSED tests/test_acme_step.py::test_the_readme_recipe_runs_in_the_simulated_cell"
    assert ran in outputs["step"], outputs["step"]
