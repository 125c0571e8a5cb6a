"""The path of a new user with a recipe of their own (issue 18): a part named
``block`` and no model names anywhere runs in the simulated cell; the summary counts
against the holes planned; validate is a dry run; ``--set`` speaks the error
messages' path syntax; learned state is visible; the CLI is consistent."""

from __future__ import annotations

from pathlib import Path

import pytest
from conftest import ROOT, run_job

from dpc.errors import RecipeError
from dpc.report import load_report
from dpc.report.summary import format_summary

BLOCK = ROOT / "tests/recipes/valid/block_job.yaml"
FAST = ("steps.0.teach_uframe.samples=5", "steps.2.teach_approach.samples=5")


# --- 1. one name for one thing ----------------------------------------------------------


def test_part_model_name_defaults_to_the_part_name() -> None:
    from dpc.recipe.loader import load_recipe

    loaded = load_recipe(BLOCK)
    assert loaded.part.name == "block" and loaded.recipe.models.part == "block"
    # an explicit null still means "not tracked" (and teach_approach then needs one)
    with pytest.raises(RecipeError, match=r"models\.part is null"):
        load_recipe(BLOCK, ["models.part=null"])
    assert load_recipe(BLOCK, ["models.part=blk"]).recipe.models.part == "blk"


@pytest.mark.slow
def test_block_recipe_without_model_names_runs(tmp_path: Path) -> None:
    run = run_job(tmp_path / "run", BLOCK, FAST)
    assert run.outcome.exit_code == 0, run.outcome.error
    assert [h["id"] for h in run.holes] == ["B1", "B2", "B3"]
    assert all(h["status"] == "inserted" for h in run.holes)
    assert run.report["meta"]["plan"]["holes"] == 3
    assert all(h["time_total_s"] > h["time_to_tolerance_s"] for h in run.holes)


def test_sim_tracker_names_its_models_after_the_recipe() -> None:
    from dpc_sim.tracker import SimTrackerConfig, make_sim_tracker

    from dpc.clock import SimClock
    from dpc.devices import DeviceContext, ModelCatalog, ModelNames
    from dpc.part import load_part

    part = load_part(ROOT / "recipes/parts/block.yaml")
    ctx = DeviceContext(clock=SimClock(), seed=1, part=part, models=ModelNames("pin", None))
    tracker = make_sim_tracker(SimTrackerConfig(), ctx)
    assert isinstance(tracker, ModelCatalog) and tracker.models() == ["pin", "block"]
    ctx = DeviceContext(clock=SimClock(), seed=1, part=part, models=ModelNames("tool", "blk"))
    assert make_sim_tracker(SimTrackerConfig(), ctx).models() == ["tool", "blk"]


@pytest.mark.slow
def test_summary_counts_the_holes_planned(tmp_path: Path) -> None:
    """A hole that aborts the job: 0 of the 3 planned, not 0/0 (or 0/1)."""
    run = run_job(tmp_path / "run", BLOCK, [*FAST, "safety.hole_timeout_s=0.3"])
    assert run.outcome.exit_code == 5
    text = format_summary(load_report(run.out))
    assert "holes inserted 0/3" in text
    assert "  inserted 0/3" in text  # the round line too


def test_interrupted_four_hole_job_counts_four(tmp_path: Path) -> None:
    from test_report import make_result, make_rows

    from dpc.report import RunReport

    plan = {"rounds": 1, "holes_per_round": ["H1", "H2", "H3", "H4"], "holes": 4, "servo": 0}
    rep = RunReport(tmp_path, "job", 1, (0.05, 0.05), meta={"plan": plan}, plots=False)
    rep.add_hole(make_result(make_rows()))
    rep.finish("interrupted", 1.0, 2.0, "interrupted by the operator")
    text = format_summary(load_report(tmp_path))
    assert "holes inserted 1/4" in text and "  inserted 1/4" in text
