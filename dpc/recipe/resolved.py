"""The recipe as it will run (``dpc validate --print-resolved``): every default
filled in, the part file read in, the overlays and ``--set`` overrides applied, and
each plugin's config as its plugin validated it (with that plugin's defaults), as
YAML that loads back as a recipe."""

from __future__ import annotations

from typing import Any

import yaml
from pydantic import BaseModel

from dpc.recipe.loader import LoadedRecipe


def _config(model: BaseModel | None, fallback: Any) -> Any:
    return model.model_dump(mode="json") if isinstance(model, BaseModel) else fallback


def resolved_data(loaded: LoadedRecipe) -> dict[str, Any]:
    """The resolved recipe as plain data (mm, degrees)."""
    data = loaded.recipe.model_dump(mode="json")
    data["part"] = loaded.part.model_dump(mode="json", exclude_none=True)
    cfg = loaded.configs
    for kind in ("tracker", "robot"):
        ref = data["devices"][kind]
        ref["config"] = _config(cfg.get(kind), ref.get("config"))
    data["controller"]["config"] = _config(cfg.get("controller"), data["controller"].get("config"))
    for i, step in enumerate(data["steps"]):
        for kind, key, field in (
            ("servo", f"steps[{i}].controller", "controller"),
            ("register_part", f"steps[{i}].registrar", "registrar"),
        ):
            params = step.get(kind)
            if isinstance(params, dict) and isinstance(params.get(field), dict):
                params[field]["config"] = _config(cfg.get(key), params[field].get("config"))
    return data


def resolved_yaml(loaded: LoadedRecipe) -> str:
    """:func:`resolved_data` as YAML, headed by a comment naming the source."""
    head = f"# {loaded.path} as it will run: defaults, part file, overlays and --set applied\n"
    return head + yaml.safe_dump(
        resolved_data(loaded), sort_keys=False, allow_unicode=True, default_flow_style=None
    )
