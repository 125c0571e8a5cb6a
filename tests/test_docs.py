"""Docs generated from code stay current; every hook is documented."""

from __future__ import annotations

import inspect
from pathlib import Path

from dpc import hookspecs
from dpc.recipe.reference import recipe_reference_markdown

ROOT = Path(__file__).resolve().parents[1]


def test_recipe_reference_is_current() -> None:
    committed = (ROOT / "docs" / "recipes.md").read_text()
    assert committed.rstrip("\n") == recipe_reference_markdown().rstrip("\n"), (
        "docs/recipes.md is stale: run `dpc schema --markdown --out docs/recipes.md`"
    )


def test_every_hook_has_a_docstring() -> None:
    hooks = [f for n, f in inspect.getmembers(hookspecs, inspect.isfunction) if n.startswith("dpc_")]
    assert len(hooks) >= 9
    for hook in hooks:
        assert hook.__doc__ and len(hook.__doc__.strip()) > 30, f"{hook.__name__} is undocumented"
