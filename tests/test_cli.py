"""Integration tests of the ``dpc`` command: real recipes in the simulated cell, in
process through :func:`dpc.cli.main` and, for exit codes and stderr, in a subprocess
``python -m dpc.cli``.

Exit codes (``dpc.cli``): 0 success; 2 invalid recipe/config/plugin with nothing run;
5 aborted by a safety rule; 6 a hole not inserted. No error may print a traceback.
"""

from __future__ import annotations

import json
import re
import subprocess
import sys
from pathlib import Path

import pytest
from conftest import (
    DATA,
    ONE_HOLE,
    PNG_MAGIC,
    TOL_MM,
    assert_no_traceback,
    check_report_schema,
    comparable,
    dpc_subprocess,
    max_abs,
    read_run,
    recipe,
)

from dpc.report import LOG_COLUMNS, load_report
from dpc.report.writer import log_column

ROOT = Path(__file__).resolve().parents[1]

MOVING = recipe("moving_cube_pose")
RECIPES = ["moving_cube_pose", "fixed_cube_position", "thesis_simulation"]


def _defect_line(path: Path) -> int:
    """The line of ``path`` marked ``# <- defect``."""
    lines = path.read_text(encoding="utf-8").splitlines()
    (line,) = [i for i, text in enumerate(lines, 1) if "# <- defect" in text]
    return line


# --- a whole run ----------------------------------------------------------------------------


@pytest.mark.slow
def test_run_moving_cube_pose_end_to_end(tmp_path: Path, job_cache) -> None:
    """``dpc run`` in a fresh interpreter: every hole inserted, report, log and plots
    written, and the very numbers of the same seed run in this process."""
    out = tmp_path / "run"
    res = dpc_subprocess("run", MOVING, "--out", out)
    assert res.code == 0, res.err
    assert_no_traceback(res.err)
    assert f"dpc: running moving_cube_pose (seed 1) → {out}" in res.err
    for hole in ("H1", "H2", "H3", "H4"):
        assert re.search(rf"^round 1 hole {hole}: inserted in [\d.]+ s", res.err, re.M), res.err
    assert f"report: {out / 'report.json'}" in res.out
    assert f"log:    {out / 'log.csv'}" in res.out
    assert "holes inserted 4/4" in res.out

    run = read_run(out)
    check_report_schema(run.report)
    assert run.report["status"] == "completed"
    assert [(h["id"], h["status"]) for h in run.holes] == [
        (f"H{i}", "inserted") for i in range(1, 5)
    ]
    assert run.header == list(LOG_COLUMNS) and len(run.log) >= 8
    # plots: one per hole and the round overview, all PNG
    plots = run.report["plots"]
    assert sorted(plots) == sorted(
        [f"plots/round1_holeH{i}.png" for i in range(1, 5)] + ["plots/round1.png"]
    )
    for h in run.holes:
        assert h["plot"] == f"plots/round1_hole{h['id']}.png"
    for rel in plots:
        data = (out / rel).read_bytes()
        assert data.startswith(PNG_MAGIC) and len(data) > 10_000, rel
    # determinism across processes (and with or without plots)
    assert comparable(run.report) == comparable(job_cache("moving_cube_pose").report)
    assert run.log == job_cache("moving_cube_pose").log


@pytest.mark.slow
def test_run_seed_and_set_take_effect(cli, tmp_path: Path, job_cache) -> None:
    out = tmp_path / "run"
    args = ["--seed", "3", "--set", "controller.plugin=pid", "--set", "tolerance.position_mm=0.1"]
    sets = [a for o in ONE_HOLE for a in ("--set", o)]
    res = cli("run", MOVING, *args, *sets, "--out", out, "--no-plots")
    assert res.code == 0, res.err
    assert "(seed 3)" in res.err
    rep = load_report(out)
    assert rep["plots"] == [] and not (out / "plots").exists()  # --no-plots
    assert "plots:" not in res.out
    assert rep["seed"] == 3
    assert rep["meta"]["controller"] == "pid"
    assert rep["tolerance"]["position_mm"] == 0.1
    assert "tolerance ±0.1 mm" in res.out  # the printed summary
    (h1,) = rep["rounds"][0]["holes"]
    assert h1["id"] == "H1" and h1["status"] == "inserted"
    assert max_abs(h1["final_error_measured"], "xyz") <= 0.1
    # another seed: another cell (the initial error does not depend on the controller)
    seed1 = job_cache("moving_cube_pose", *ONE_HOLE).hole("H1")
    assert h1["initial_error_measured"] != seed1["initial_error_measured"]


# --- bad input: nothing runs, exit 2 ----------------------------------------------------------

BAD_FILES = {
    "bad_yaml.yaml": ["expected ',' or '}'", "close the { ... } opened at line"],
    "bad_plugin.yaml": [
        "controller → plugin: unknown controller plugin 'deadbeet'",
        "did you mean 'deadbeat'?",
    ],
    "bad_key.yaml": ["unknown key 'tolerence'", "did you mean 'tolerance'?"],
    "bad_type.yaml": ["steps[2] → insert → depth_mm: expected a number, got 'deep'"],
    "bad_no_holes.yaml": ["part → holes: a part needs at least one hole"],
}


@pytest.mark.parametrize("command", ["run", "validate"])
@pytest.mark.parametrize("name", sorted(BAD_FILES))
def test_bad_recipe_is_refused_with_file_and_line(
    cli, tmp_path: Path, command: str, name: str
) -> None:
    path = DATA / name
    out = tmp_path / "out"
    res = cli(command, path, *(["--out", out] if command == "run" else []))
    assert res.code == 2, res
    assert_no_traceback(res.err)
    first = res.err.splitlines()[0]
    m = re.match(rf"dpc: error: {re.escape(str(path))}:(\d+):", first)
    assert m, first
    line = _defect_line(path)
    # a malformed YAML is found where the parser gives up: the defect's line or the next
    assert int(m.group(1)) in ({line, line + 1} if name == "bad_yaml.yaml" else {line}), first
    for phrase in BAD_FILES[name]:
        assert phrase in res.err, res.err
    assert not out.exists()  # nothing ran
    assert res.out == ""


BAD_SETS = {
    "steps.3.insert.depth_mm=deep": "--set steps.3.insert.depth_mm=deep: steps[3] → insert → depth_mm: "
    "expected a number, got 'deep'",
    "controller.plugin=nosuch": "controller → plugin: unknown controller plugin 'nosuch'",
    "filter.bogus=1": "filter: unknown key 'bogus'",
    "devices.tracker.config.noise=1": "devices → tracker → config: unknown key 'noise'",
    "steps.9.insert.depth_mm=1": "--set steps.9.insert.depth_mm=1: steps has 4 items",
    "safety.max_step_mm=-1": "safety → max_step_mm: must be > 0, got -1",
    "no_equals_sign": "--set no_equals_sign: expected path.to.key=value",
}


@pytest.mark.parametrize("override", sorted(BAD_SETS))
def test_bad_override_is_refused(cli, tmp_path: Path, override: str) -> None:
    out = tmp_path / "out"
    res = cli("run", MOVING, "--set", override, "--out", out)
    assert res.code == 2, res
    assert_no_traceback(res.err)
    assert res.err.startswith("dpc: error: ") and BAD_SETS[override] in res.err, res.err
    assert not out.exists()


def test_missing_recipe_file(cli, tmp_path: Path) -> None:
    res = cli("run", tmp_path / "nope.yaml", "--out", tmp_path / "out")
    assert res.code == 2
    assert f"dpc: error: {tmp_path / 'nope.yaml'}: no such file" in res.err
    assert not (tmp_path / "out").exists()


def test_bad_recipe_in_a_subprocess(tmp_path: Path) -> None:
    res = dpc_subprocess("run", DATA / "bad_type.yaml", "--out", tmp_path / "out")
    assert res.code == 2
    assert_no_traceback(res.err)
    line = _defect_line(DATA / "bad_type.yaml")
    assert (
        f"bad_type.yaml:{line}: steps[2] → insert → depth_mm: expected a number, got 'deep'"
        in res.err
    )
    assert not (tmp_path / "out").exists()


# --- faults while running: exit 5 / 6, the report and the log kept ------------------------------


def _check_cli_abort(res, out: Path, *phrases: str) -> dict:
    assert res.code == 5, res.err
    assert_no_traceback(res.err)
    (abort_line,) = [ln for ln in res.err.splitlines() if ln.startswith("dpc: aborted: ")]
    for phrase in phrases:
        assert phrase in abort_line, abort_line
    rep = load_report(out)
    check_report_schema(rep)
    assert rep["status"] == "aborted" and rep["error"] == abort_line.removeprefix("dpc: aborted: ")
    assert "status aborted" in res.out  # the summary is printed after an abort too
    return rep


@pytest.mark.slow
def test_tracker_blind_to_the_tool_aborts(cli, tmp_path: Path) -> None:
    out = tmp_path / "run"
    res = cli(
        "run",
        MOVING,
        "--set",
        "devices.tracker.config.never_sees=[tool]",
        "--out",
        out,
        "--quiet",
        "--no-plots",
    )
    _check_cli_abort(res, out, "tracking lost", "tool")
    run = read_run(out)
    assert run.header == list(LOG_COLUMNS) and run.log == []


@pytest.mark.slow
def test_correction_beyond_max_step_aborts(cli, tmp_path: Path) -> None:
    out = tmp_path / "run"
    sets = [a for o in (*ONE_HOLE, "safety.max_step_mm=0.5") for a in ("--set", o)]
    res = cli("run", MOVING, *sets, "--out", out, "--quiet", "--no-plots")
    rep = _check_cli_abort(res, out, "round 1 hole H1", "exceeds max_step_mm 0.5 mm")
    (h1,) = rep["rounds"][0]["holes"]
    assert h1["status"] == "aborted" and "exceeds max_step_mm 0.5 mm" in h1["reason"]
    # the estimate that asked for the refused correction is logged, nothing was sent
    run = read_run(out)
    assert [r["state"] for r in run.log] == ["aborted"]
    (row,) = run.log
    assert all(row[log_column("corr", a)] == "" for a in "xyzwpr")
    for a in "xyzwpr":
        assert float(row[log_column("err", a)]) == pytest.approx(
            h1["final_error_measured"][a], abs=1e-6
        )
    assert max_abs(h1["final_error_measured"], "xyz") > 0.5


@pytest.mark.slow
def test_abort_in_a_subprocess_keeps_log_and_plot(tmp_path: Path) -> None:
    out = tmp_path / "run"
    sets = [a for o in (*ONE_HOLE, "safety.max_step_mm=0.5") for a in ("--set", o)]
    res = dpc_subprocess("run", MOVING, *sets, "--out", out, "--quiet")
    rep = _check_cli_abort(res, out, "exceeds max_step_mm 0.5 mm")
    assert rep["plots"] == ["plots/round1_holeH1.png"]
    assert (out / rep["plots"][0]).read_bytes().startswith(PNG_MAGIC)
    assert read_run(out).log[-1]["state"] == "aborted"


@pytest.mark.slow
def test_hole_timeout_aborts(cli, tmp_path: Path) -> None:
    out = tmp_path / "run"
    sets = [a for o in (*ONE_HOLE, "safety.hole_timeout_s=0.3") for a in ("--set", o)]
    res = cli("run", MOVING, *sets, "--out", out, "--quiet", "--no-plots")
    _check_cli_abort(res, out, "not on target after 0.3 s (hole_timeout_s)")


@pytest.mark.slow
def test_nan_frames_converge_without_sending_nan(cli, tmp_path: Path) -> None:
    out = tmp_path / "run"
    sets = [a for o in (*ONE_HOLE, "devices.tracker.config.nan_every=2") for a in ("--set", o)]
    res = cli("run", MOVING, *sets, "--out", out, "--quiet", "--no-plots")
    assert res.code == 0, res.err
    run = read_run(out)
    assert any(r["state"] == "hold" for r in run.log)
    sent = [r for r in run.log if r["corr_x_mm"] != ""]
    assert sent
    for r in sent:
        assert all(r[log_column("corr", a)] not in ("", "nan", "inf", "-inf") for a in "xyzwpr"), r
    assert max_abs(run.hole("H1")["final_error_true"], "xyz") <= TOL_MM


@pytest.mark.slow
def test_hole_not_inserted_exits_6(cli, tmp_path: Path) -> None:
    out = tmp_path / "run"
    sets = [a for o in (*ONE_HOLE, "steps.3.insert.pin_diameter_mm=15.74") for a in ("--set", o)]
    res = cli("run", MOVING, *sets, "--out", out, "--quiet", "--no-plots")
    assert res.code == 6, res.err
    assert_no_traceback(res.err)
    rep = load_report(out)
    assert rep["status"] == "completed"
    (h1,) = rep["rounds"][0]["holes"]
    assert h1["status"] == "failed" and h1["reason"].startswith("collision")
    assert "holes inserted 0/1" in res.out


# --- validate, schema, plugins, report, help -----------------------------------------------------


@pytest.mark.parametrize("name", RECIPES)
def test_validate_good_recipes(cli, name: str) -> None:
    res = cli("validate", recipe(name))
    assert res.code == 0, res.err
    assert res.out.startswith(f"{recipe(name)}: ok — recipe '{name}'")
    assert res.err == ""


def test_validate_applies_overrides(cli) -> None:
    assert cli("validate", MOVING, "--set", "controller.plugin=pid").code == 0
    res = cli("validate", MOVING, "--set", "controller.plugin=pdi")
    assert res.code == 2 and "unknown controller plugin 'pdi'" in res.err


def test_schema_is_json(cli, tmp_path: Path) -> None:
    res = cli("schema")
    assert res.code == 0
    schema = json.loads(res.out)
    assert schema["$schema"].startswith("https://json-schema.org/")
    assert {"schema_version", "devices", "part", "steps", "safety", "tolerance"} <= set(
        schema["properties"]
    )
    target = tmp_path / "recipe.schema.json"
    res = cli("schema", "--out", target)
    assert res.code == 0 and str(target) in res.out
    assert json.loads(target.read_text(encoding="utf-8")) == schema


def test_plugins_lists_the_builtins_with_their_provider(cli) -> None:
    res = cli("plugins")
    assert res.code == 0, res.err
    rows = {tuple(line.split()[:3]) for line in res.out.splitlines()[1:] if line.strip()}
    assert res.out.splitlines()[0].split() == ["KIND", "NAME", "FROM", "DESCRIPTION"]
    for kind, name, plugin in [
        ("tracker", "sim", "sim"),
        ("robot", "sim", "sim"),
        ("controller", "pid", "controllers"),
        ("controller", "direct", "controllers"),
        ("controller", "deadbeat", "controllers"),
    ]:
        assert (kind, name, plugin) in rows, res.out
    for line in res.out.splitlines():
        if line.startswith("controller") and line.split()[1] in {"pid", "direct", "deadbeat"}:
            assert "controllers (dpc " in line and "module dpc_controllers.plugin" in line


def test_disabled_plugins_in_a_subprocess(tmp_path: Path) -> None:
    env = {"DPC_DISABLED_PLUGINS": "controllers"}
    res = dpc_subprocess("plugins", env=env)
    assert res.code == 0, res.err
    assert "disabled: controllers" in res.out
    assert not re.search(r"^controller\s+(pid|direct|deadbeat)\b", res.out, re.M), res.out
    assert re.search(r"^tracker\s+sim\s", res.out, re.M)
    res = dpc_subprocess("run", MOVING, "--out", tmp_path / "out", env=env)
    assert res.code == 2
    assert_no_traceback(res.err)
    assert "unknown controller plugin 'predictive'" in res.err
    assert not (tmp_path / "out").exists()


@pytest.mark.slow
def test_report_prints_the_table(cli, job_cache) -> None:
    run = job_cache("moving_cube_pose")
    res = cli("report", run.out)
    assert res.code == 0, res.err
    lines = res.out.splitlines()
    assert lines[0].startswith("recipe moving_cube_pose   seed 1   status completed")
    header = next(ln for ln in lines if ln.startswith("hole "))
    assert header.split()[:3] == ["hole", "status", "t_tol"]
    for hole in ("H1", "H2", "H3", "H4"):
        assert re.search(rf"^{hole}\s+inserted\s+[\d.]+\s+\d+", res.out, re.M), res.out
    assert "holes inserted 4/4" in res.out


def test_report_of_a_missing_directory(cli, tmp_path: Path) -> None:
    res = cli("report", tmp_path / "nowhere")
    assert res.code != 0
    assert_no_traceback(res.err)
    assert f"dpc: error: {tmp_path / 'nowhere'}: no such directory (no run report)" in res.err
    assert "hint:" in res.err
    # a directory without a report, and a damaged report
    res = cli("report", tmp_path)
    assert res.code != 0 and "report.json: no such file" in res.err
    (tmp_path / "report.json").write_text('{"schema_version": 1, "recipe": ', encoding="utf-8")
    res = cli("report", tmp_path)
    assert res.code != 0 and "not valid JSON" in res.err
    assert_no_traceback(res.err)


def test_help(cli) -> None:
    res = cli("--help")
    assert res.code == 0
    assert res.out.startswith("usage: dpc")
    for command in ("run", "validate", "schema", "plugins", "report"):
        assert re.search(rf"^\s+{command}\s", res.out, re.M), res.out
    assert cli().out == res.out  # no command: the same help
    assert cli("--version").out.startswith("dpc ")
    run_help = cli("run", "--help")
    assert run_help.code == 0 and "--seed" in run_help.out and "--set" in run_help.out
    assert cli("frobnicate").code == 2


def test_help_in_a_subprocess() -> None:
    res = dpc_subprocess("--help")
    assert res.code == 0 and res.out.startswith("usage: dpc") and res.err == ""


def test_commands_import_only_what_they_need() -> None:
    """The command registry is lazy: a built-in command imports its own module only,
    and ``dpc validate`` of a sim recipe with the default controller (devices built in
    check mode, nothing steps) imports neither scipy nor matplotlib (``python -X
    importtime`` lists every import)."""

    def imported(*args: str) -> set[str]:
        proc = subprocess.run(
            [sys.executable, "-X", "importtime", "-m", "dpc.cli", *args],
            capture_output=True,
            text=True,
            cwd=ROOT,
            timeout=180,
        )
        assert proc.returncode == 0, proc.stderr[-2000:]
        return {ln.split("|")[-1].strip() for ln in proc.stderr.splitlines() if "|" in ln}

    heavy = {"scipy", "matplotlib", "open3d", "cv2"}
    found = imported("validate", "tests/recipes/valid/minimal.yaml")  # sim devices, deadbeat
    assert not heavy & found
    assert {m for m in found if m.startswith("dpc.commands.")} == {
        "dpc.commands.common",
        "dpc.commands.validate",
    }
    found = imported("report", "--help")
    assert {m for m in found if m.startswith("dpc.commands.")} == {
        "dpc.commands.common",
        "dpc.commands.report",
    }
    assert not {"numpy", "pydantic", "dpc.manager"} & found  # no plugin loaded


# --- regressions of bugs found while writing these tests ---------------------------------------


def test_out_that_is_a_file_is_a_clear_error(cli, tmp_path: Path) -> None:
    """Was: 'dpc: internal error: DpcError: ... please report this bug', exit 1."""
    target = tmp_path / "a_file"
    target.write_text("not a directory\n", encoding="utf-8")
    res = cli("run", MOVING, "--out", target, "--quiet", "--no-plots")
    assert res.code != 0
    assert res.err.startswith("dpc: error: ") and str(target) in res.err, res.err
    assert "not a directory" in res.err
    assert_no_traceback(res.err)
    assert target.read_text(encoding="utf-8") == "not a directory\n"  # left alone


def test_negative_seed_is_invalid_input(cli, tmp_path: Path) -> None:
    """Was: accepted, then the sim plugins failed to start (exit 4, device failure)."""
    out = tmp_path / "run"
    res = cli("run", MOVING, "--seed", "-1", "--out", out, "--quiet", "--no-plots")
    assert res.code == 2, res.err
    assert "--seed" in res.err and "-1" in res.err, res.err
    assert_no_traceback(res.err)
    assert not out.exists()
