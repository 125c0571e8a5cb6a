"""Loading recipes (and the part files they name) from YAML, with line numbers.

The order of checks, each stage reporting every problem it finds:

1. the file reads and parses as YAML (``file:line:col: problem``); no key appears
   twice in one mapping; the top level is a mapping;
2. ``schema_version`` (before anything else, so an old or new recipe is named as such);
3. ``--set`` overrides are applied to the raw data;
4. the schema (:mod:`dpc.recipe.schema`), the part (inline, or a file relative to
   the recipe) and every plugin config (validated against the model the plugin
   registered) — all errors together, as breadcrumbs sorted by line;
5. checks that need the whole recipe: hole ids exist, every insert has a target,
   the user frame is known before it is needed.

The step kinds, their checks and the default controller come from the plugin
manager the caller gives (:mod:`dpc.steps` for dpc's own steps). Only PyYAML,
pydantic, :mod:`dpc.part` and the plugin modules are imported here: ``dpc validate``
must answer fast, without the heavy libraries of the simulated cell.
"""

from __future__ import annotations

import difflib
import os
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, TypeVar

import yaml
from pydantic import BaseModel, ValidationError

from dpc.errors import ConfigError, PluginError, RecipeError
from dpc.manager import DEVICE_KINDS, PluginManager
from dpc.part import THESIS_CUBE, PartSpec
from dpc.paths import PathPolicy
from dpc.recipe.errors import (
    Issue,
    Path_,
    RecipeValidationError,
    Source,
    crumb,
    did_you_mean,
    kind_of,
    raise_issues,
    show,
)
from dpc.recipe.hints import issues_from_validation_error
from dpc.recipe.overrides import apply_layers
from dpc.recipe.schema import SCHEMA_VERSION, Recipe, step_kind, step_params
from dpc.recipe.yamlnum import NumberLoader
from dpc.steps.base import Step, TargetStep

M = TypeVar("M", bound=BaseModel)

JSON_SCHEMA_DIALECT = "https://json-schema.org/draft/2020-12/schema"
_WHAT = {"PartSpec": "part description", "Recipe": "recipe"}
_MERGE_TAG = "tag:yaml.org,2002:merge"


# --- YAML with line numbers ------------------------------------------------------------


MAX_DEPTH = 64
"""Deepest nesting of mappings and lists a recipe or part file may have."""
MAX_VALUES = 100_000
"""Most values (scalars, mappings, lists) a file may hold once its aliases are expanded."""


class YamlTooLarge(yaml.YAMLError):
    """A document nested deeper than :data:`MAX_DEPTH` or holding more than
    :data:`MAX_VALUES` values with its aliases expanded (an "alias bomb")."""

    def __init__(self, problem: str, line: int, hint: str) -> None:
        super().__init__(problem)
        self.problem, self.line, self.hint = problem, line, hint


class LineLoader(NumberLoader):
    """A SafeLoader that records the line (1-based) where every mapping key and every
    sequence item starts, by data path (``('steps', 2, 'insert')`` → 23), and the
    keys that appear twice in one mapping.

    Aliases are never expanded while walking: the expanded size and the depth of the
    document are first computed on its node graph with one visit per node (refusing
    more than :data:`MAX_VALUES` values or :data:`MAX_DEPTH` levels as
    :class:`YamlTooLarge`), so the walk that follows is bounded by the same numbers."""

    def __init__(self, stream: str) -> None:
        super().__init__(stream)
        self.lines: dict[Path_, int] = {}
        self.duplicates: list[tuple[Path_, Any, int, int]] = []  # (mapping path, key, first, again)

    def construct_document(self, node: yaml.Node) -> Any:
        self.lines[()] = node.start_mark.line + 1
        _check_size(node)
        self._record(node, (), frozenset(), frozenset())
        return super().construct_document(node)

    def _record(
        self, node: yaml.Node, path: Path_, active: frozenset[int], skip: frozenset[Any]
    ) -> None:
        if id(node) in active:  # a recursive alias
            return
        active = active | {id(node)}
        if isinstance(node, yaml.MappingNode):
            seen: dict[Any, int] = {}
            merged: list[yaml.Node] = []
            for key_node, value_node in node.value:
                if key_node.tag == _MERGE_TAG:
                    merged.append(value_node)
                    continue
                key = self.construct_object(key_node, deep=True)
                try:
                    hash(key)
                except TypeError:
                    continue  # the constructor reports unhashable keys
                line = key_node.start_mark.line + 1
                if key in seen:
                    dup = (path, key, seen[key], line)
                    if dup not in self.duplicates:
                        self.duplicates.append(dup)
                    continue
                seen[key] = line
                if key in skip:
                    continue
                self.lines[(*path, key)] = line
                self._record(value_node, (*path, key), active, frozenset())
            for value_node in merged:  # `<<: *anchor`: explicit keys win
                sources = (
                    value_node.value if isinstance(value_node, yaml.SequenceNode) else [value_node]
                )
                for src in sources:
                    if isinstance(src, yaml.MappingNode):
                        self._record(src, path, active, skip | frozenset(seen))
        elif isinstance(node, yaml.SequenceNode):
            for i, item in enumerate(node.value):
                self.lines[(*path, i)] = item.start_mark.line + 1
                self._record(item, (*path, i), active, frozenset())


def _check_size(root: yaml.Node) -> None:
    """Raise :class:`YamlTooLarge` when ``root`` nests deeper than :data:`MAX_DEPTH` or
    expands (aliases and merges followed) to more than :data:`MAX_VALUES` values. Each
    node is visited once (sizes of shared nodes are memoised): linear in the file."""
    sizes: dict[int, int] = {}
    # iterative post-order walk: (node, depth, children done?)
    stack: list[tuple[yaml.Node, int, bool]] = [(root, 0, False)]
    on_path: set[int] = set()
    while stack:
        node, depth, done = stack.pop()
        key = id(node)
        if done:
            on_path.discard(key)
            children = _children(node)
            total = 1 + sum(sizes.get(id(c), 1) for c in children)
            sizes[key] = total
            if total > MAX_VALUES:
                raise YamlTooLarge(
                    f"this holds more than {MAX_VALUES:,} values once its aliases are expanded",
                    node.start_mark.line + 1,
                    "an alias (*name) repeats its anchor's whole value: use fewer nested "
                    "aliases (a recipe needs a few hundred values)",
                )
            continue
        if key in sizes or key in on_path:  # shared (memoised) or a recursive alias
            continue
        if depth > MAX_DEPTH:
            raise YamlTooLarge(
                f"nested more than {MAX_DEPTH} levels deep",
                node.start_mark.line + 1,
                "a recipe nests a few levels (steps → insert → depth_mm): flatten the data",
            )
        on_path.add(key)
        stack.append((node, depth, True))
        stack.extend((c, depth + 1, False) for c in _children(node))


def _children(node: yaml.Node) -> list[yaml.Node]:
    if isinstance(node, yaml.MappingNode):
        return [n for pair in node.value for n in pair]
    if isinstance(node, yaml.SequenceNode):
        return list(node.value)
    return []


def _yaml_hint(exc: yaml.MarkedYAMLError) -> str:
    problem = exc.problem or ""
    context = exc.context or ""
    opened = f" opened at line {exc.context_mark.line + 1}" if exc.context_mark is not None else ""
    mark = exc.problem_mark
    at_tab = (
        mark is not None
        and mark.buffer is not None
        and 0 <= mark.pointer < len(mark.buffer)
        and mark.buffer[mark.pointer] == "\t"
    )
    if at_tab or "\t" in problem or "'\\t'" in problem:
        return "indent with spaces, not tabs"
    if "mapping values are not allowed" in problem:
        return "quote a value that contains ': ' (e.g. name: 'a: b'), and check the indentation"
    if "flow sequence" in context:
        return f"close the [ ... ]{opened}, and separate the items with commas"
    if "flow mapping" in context:
        return f"close the {{ ... }}{opened}, and separate the entries with commas"
    if "quoted scalar" in context:
        return f"close the quote{opened}"
    if "block" in context or "<block end>" in problem:
        return (
            "check the indentation: the keys of one mapping (and the items of one list) "
            "start in the same column"
        )
    if "another document" in problem:
        return "a file holds a single YAML document: remove the second '---'"
    if "undefined alias" in problem:
        return "define the anchor (&name) before using the alias (*name)"
    if "cannot start any token" in problem:
        return "quote a value that starts with a special character (@, `, %, |, >)"
    if problem.startswith("an integer of"):
        return "no value in a recipe needs that many digits: write the number you mean"
    if "unhashable key" in problem:
        return "keys are plain names"
    return "check the indentation and the quoting there"


@dataclass
class YamlFile:
    """A parsed YAML file: its data and the line map (see :class:`LineLoader`)."""

    data: Any
    source: Source


def read_yaml(path: Path, display: str | None = None) -> YamlFile:
    """Read and parse one YAML file; RecipeValidationError for unreadable files,
    malformed YAML and duplicate keys."""
    name = display if display is not None else str(path)
    try:
        text = path.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise RecipeValidationError([Issue(name, None, "", "no such file")]) from None
    except (OSError, UnicodeDecodeError) as exc:
        reason = exc.strerror if isinstance(exc, OSError) and exc.strerror else str(exc)
        raise RecipeValidationError(
            [Issue(name, None, "", f"cannot read the file: {reason}")]
        ) from None
    return parse_yaml(text, name)


def parse_yaml(text: str, name: str) -> YamlFile:
    """Parse YAML text (named ``name`` in errors) into data and a line map."""
    try:
        loader = LineLoader(text)  # the reader refuses control characters here
    except yaml.YAMLError as exc:
        raise RecipeValidationError([Issue(name, None, "", f"malformed YAML: {exc}")]) from None
    try:
        data = loader.get_single_data()
    except YamlTooLarge as exc:
        raise RecipeValidationError([Issue(name, exc.line, "", exc.problem, exc.hint)]) from None
    except RecursionError:  # the parser itself recurses per level
        raise RecipeValidationError(
            [
                Issue(
                    name,
                    None,
                    "",
                    f"nested more than {MAX_DEPTH} levels deep",
                    "a recipe nests a few levels (steps → insert → depth_mm): flatten the data",
                )
            ]
        ) from None
    except yaml.MarkedYAMLError as exc:
        mark = exc.problem_mark or exc.context_mark
        problem = exc.problem or exc.context or "malformed YAML"
        line, col = (mark.line + 1, mark.column + 1) if mark is not None else (None, None)
        raise RecipeValidationError(
            [Issue(name, line, "", problem, _yaml_hint(exc), column=col)]
        ) from None
    except yaml.YAMLError as exc:
        raise RecipeValidationError([Issue(name, None, "", f"malformed YAML: {exc}")]) from None
    finally:
        loader.dispose()
    raise_issues(
        [
            Issue(
                name,
                again,
                crumb(where),
                f"duplicate key {show(key)} "
                + ("(twice on this line)" if first == again else f"(first at line {first})"),
                "a key may appear once in a mapping: delete or rename one of them",
            )
            for where, key, first, again in loader.duplicates
        ]
    )
    return YamlFile(data, Source(name, loader.lines))


_SHAPE_HINTS = {
    "recipe": "a recipe is a mapping: schema_version: 1, name: ..., devices: ..., part: ..., "
    "steps: [...]; `dpc schema` prints the format",
    "part description": "a part description is a mapping: name: ..., size: [x, y, z], holes: [...]",
}


def _top_mapping(doc: YamlFile, what: str) -> dict[str, Any]:
    name = doc.source.name
    hint = _SHAPE_HINTS.get(what)
    if doc.data is None:
        raise RecipeValidationError(
            [Issue(name, None, "", f"the file is empty; expected a {what}", hint)]
        )
    if not isinstance(doc.data, dict):
        got = kind_of(doc.data)
        message = f"expected a mapping of keys at the top level, got {got}"
        raise RecipeValidationError([Issue(name, 1, "", message, hint)])
    return doc.data


# --- generic model files ------------------------------------------------------------------


def validate_model(
    model: type[M], data: Any, source: Source, prefix: Path_ = ()
) -> tuple[M | None, list[Issue]]:
    """Validate ``data`` (found at ``prefix`` in ``source``) as ``model``."""
    try:
        return model.model_validate(data), []
    except ValidationError as exc:
        return None, issues_from_validation_error(exc, model, data, source, prefix)


def load_model_file(path: Path, model: type[M]) -> M:
    """Load one YAML file and validate it as ``model`` (a part description, …);
    RecipeError with breadcrumbs naming the file and its lines."""
    path = Path(path)
    doc = read_yaml(path)
    data = _top_mapping(doc, _WHAT.get(model.__name__, model.__name__))
    instance, issues = validate_model(model, data, doc.source)
    raise_issues(issues)
    assert instance is not None
    return instance


def read_overlay(path: Path) -> dict[str, Any]:
    """The mapping of an overlay file (``--set-file``); RecipeError naming the file."""
    doc = read_yaml(Path(path), display=str(path))
    if doc.data is None:
        return {}
    if not isinstance(doc.data, dict):
        raise RecipeError(
            f"--set-file {path}: expected a mapping of recipe keys at the top level",
            hint="an overlay is shaped like the recipe, e.g. `controller: {plugin: pid}`",
        )
    return doc.data


def load_part(path: str | Path) -> PartSpec:
    """Load and validate a part description YAML file (errors name the file)."""
    return load_model_file(Path(path), PartSpec)


# --- recipes -------------------------------------------------------------------------------


@dataclass
class LoadedRecipe:
    """A validated recipe and what was resolved while loading it."""

    recipe: Recipe
    path: Path
    part: PartSpec
    configs: dict[str, BaseModel]
    """Validated plugin configs: 'tracker', 'robot', 'controller', and
    'steps[i].controller' for servo steps that name their own controller, and
    'steps[i].registrar' for register_part steps that name their registrar."""
    raw: dict[str, Any]
    """The YAML data after ``--set`` overrides, before validation."""
    notes: list[str] = field(default_factory=list)
    """What the overrides did that the user should hear (a plugin's config dropped)."""
    issues: list[Issue] = field(default_factory=list)
    """With ``load_recipe(..., defer_checks=True)``: the whole-recipe problems
    (:func:`check_recipe`) not yet raised, for a dry run to report with its own."""
    source: Source | None = None
    """Where each key came from (file lines, ``--set``): for issues found later
    (:mod:`dpc.dryrun`)."""
    allow_paths: tuple[Path, ...] = ()
    """Folders the user allowed besides the recipe's (``--allow-path``)."""


def _check_schema_version(data: dict[str, Any], source: Source) -> None:
    if "schema_version" not in data and "holes" in data and "steps" not in data:
        raise RecipeValidationError(
            [
                Issue(
                    source.name,
                    1,
                    "",
                    "this is a part file (a part description: name, size, holes), not a recipe",
                    "a recipe names it: `part: "
                    f"{Path(source.name).name}` (relative to the recipe); `dpc schema --markdown` "
                    "shows a recipe's keys",
                )
            ]
        )
    if "schema_version" not in data:
        raise RecipeValidationError(
            [
                Issue(
                    source.name,
                    1,
                    "schema_version",
                    f"missing; this dpc reads schema version {SCHEMA_VERSION}",
                    f"add `schema_version: {SCHEMA_VERSION}` as the first key",
                )
            ]
        )
    version = data["schema_version"]
    if type(version) is int and version == SCHEMA_VERSION:
        return
    if type(version) is int and version > SCHEMA_VERSION:
        hint = "this recipe needs a newer dpc (pip install -U dpc), or rewrite it for version 1"
    elif isinstance(version, str) and version.strip() == str(SCHEMA_VERSION):
        hint = f"write the version as a number: schema_version: {SCHEMA_VERSION}"
    else:
        hint = f"write schema_version: {SCHEMA_VERSION}"
    raise RecipeValidationError(
        [
            source.issue(
                ("schema_version",),
                f"unknown version {show(version)}; this dpc reads schema version {SCHEMA_VERSION}",
                hint,
            )
        ]
    )


def _confined(
    policy: PathPolicy, value: str, source: Source, at: Path_, what: str
) -> tuple[Path | None, Issue | None]:
    """A recipe's file name resolved within the folders it may read, or the issue."""
    try:
        return policy.resolve(value.strip(), what=what), None
    except ConfigError as exc:
        return None, source.issue(at, exc.message, exc.hint)


def _step_fields(
    data: dict[str, Any], manager: PluginManager, extra_key: str
) -> list[tuple[int, str, str, Any, Any]]:
    """(step index, kind, field name, extra value, raw value) of every field of a step's
    params model declared with ``json_schema_extra={extra_key: ...}``, in the raw data."""
    found = []
    steps = data.get("steps")
    known = manager.steps()
    for i, step in enumerate(steps if isinstance(steps, list) else []):
        if not (isinstance(step, dict) and len(step) == 1):
            continue
        kind, params = next(iter(step.items()))
        if kind not in known or not isinstance(params, dict):
            continue
        for name, info in known[kind].params.model_fields.items():
            extra = info.json_schema_extra
            value = extra.get(extra_key) if isinstance(extra, dict) else None
            if value is not None:
                found.append((i, kind, name, value, params.get(name)))
    return found


def _check_files(
    data: dict[str, Any], source: Source, policy: PathPolicy, manager: PluginManager
) -> list[Issue]:
    """Every file a step names (a params field declared with
    ``json_schema_extra={"recipe_file": "what it is"}``, e.g. ``register_part``'s
    ``cloud``) exists, is readable and lies in a readable folder (so ``dpc validate``
    finds a missing scan before anything moves)."""
    issues: list[Issue] = []
    for i, kind, name, what, value in _step_fields(data, manager, "recipe_file"):
        if not isinstance(value, str) or not value.strip():
            continue  # the schema reports it
        at = ("steps", i, kind, name)
        file, issue = _confined(policy, value, source, at, str(what))
        if issue is not None:
            issues.append(issue)
            continue
        assert file is not None
        problem = None
        if not file.exists():
            problem = "no such file"
        elif not file.is_file():
            problem = "not a file"
        elif not os.access(file, os.R_OK):
            problem = "not readable"
        if problem:
            issues.append(
                source.issue(
                    at,
                    f"cannot read the {what} {value!r}: {problem}",
                    f"the path is relative to the recipe's folder (looked for {file})",
                )
            )
    return issues


def _resolve_part(
    data: dict[str, Any], source: Source, recipe_path: Path, policy: PathPolicy
) -> tuple[PartSpec | None, list[Issue]]:
    """The part of the recipe: inline, or loaded from a file relative to the recipe."""
    if "part" not in data:
        return None, []  # the schema reports it missing
    value = data["part"]
    if isinstance(value, dict):
        return validate_model(PartSpec, value, source, ("part",))
    if isinstance(value, str) and value.strip():
        file, issue = _confined(policy, value, source, ("part",), "part file")
        if issue is not None:
            return None, [issue]
        assert file is not None
        if not file.is_file():
            return None, [
                source.issue(
                    ("part",),
                    f"cannot read the part file {value!r}: "
                    + ("not a file" if file.exists() else "no such file"),
                    f"the path is relative to the recipe's folder (looked for {file})",
                )
            ]
        try:
            doc = read_yaml(file)
            part_data = _top_mapping(doc, "part description")
        except RecipeValidationError as exc:
            return None, list(exc.issues)
        return validate_model(PartSpec, part_data, doc.source)
    return None, [
        source.issue(
            ("part",),
            "expected a part description (a mapping) or the path of a part file, "
            f"got {show(value)}",
            "part: {name: cube, size: [101.6, 101.6, 101.6], holes: [...]} "
            "or part: parts/cube.yaml",
        )
    ]


def _plugin_refs(data: dict[str, Any], manager: PluginManager) -> list[tuple[Path_, str, str, Any]]:
    """(data path, kind, configs key, raw ref) of every plugin reference in the raw
    data: the devices, the controller, and the fields of step params declared with
    ``json_schema_extra={"plugin_kind": kind}`` (a servo's controller, a
    register_part's registrar) that the recipe gives."""
    refs: list[tuple[Path_, str, str, Any]] = []
    devices = data.get("devices")
    if isinstance(devices, dict):
        for kind in ("tracker", "robot"):
            if kind in devices:
                refs.append((("devices", kind), kind, kind, devices[kind]))
    refs.append(
        (("controller",), "controller", "controller", data.get("controller", _DEFAULT_PLUGIN))
    )
    for i, step_kind_, name, kind, ref in _step_fields(data, manager, "plugin_kind"):
        if kind in DEVICE_KINDS and ref is not None:  # None: the step says what it uses
            refs.append((("steps", i, step_kind_, name), str(kind), f"steps[{i}].{name}", ref))
    return refs


_DEFAULT_PLUGIN = object()
"""A plugin reference the recipe leaves out: the kind's default plugin."""


def _validate_plugins(
    data: dict[str, Any], source: Source, manager: PluginManager
) -> tuple[dict[str, BaseModel], list[Issue]]:
    configs: dict[str, BaseModel] = {}
    issues: list[Issue] = []
    for path, kind, key, ref in _plugin_refs(data, manager):
        default = ref is _DEFAULT_PLUGIN
        try:
            if default:
                ref = {"plugin": manager.default(kind)}
        except PluginError as exc:
            issues.append(
                source.issue(
                    path,
                    f"{exc.message} (the default {kind})",
                    f"name one: {path[-1]}: {{plugin: ...}}; {exc.hint}" if exc.hint else None,
                )
            )
            continue
        if not isinstance(ref, dict) or not isinstance(ref.get("plugin"), str):
            continue  # the schema reports it
        config = ref.get("config")
        if config is None:
            config = {}
        if not isinstance(config, dict):
            continue
        try:
            registered = manager.get(kind, ref["plugin"])
        except PluginError as exc:
            if default:
                issues.append(
                    source.issue(
                        path,
                        f"{exc.message} (the default {kind})",
                        f"name one: {path[-1]}: {{plugin: ...}}; {exc.hint}" if exc.hint else None,
                    )
                )
            else:
                hint = _plugin_hint(manager, kind, ref["plugin"]) or exc.hint
                issues.append(source.issue((*path, "plugin"), exc.message, hint))
            continue
        model = registered.type.config
        try:
            configs[key] = model.model_validate(config)
            issues.extend(
                _nested_plugin_issues(configs[key], config, source, (*path, "config"), manager)
            )
        except ValidationError as exc:
            issues.extend(
                issues_from_validation_error(exc, model, config, source, (*path, "config"))
            )
        except Exception as exc:  # a plugin's validator that breaks must name the plugin
            issues.append(
                source.issue(
                    (*path, "config"),
                    f"the {kind} plugin {ref['plugin']!r} failed to check its config: "
                    f"{type(exc).__name__}: {exc}",
                    f"report this to {registered.provider}",
                )
            )
    return configs, issues


def _nested_plugin_issues(
    validated: BaseModel, raw: dict[str, Any], source: Source, path: Path_, manager: PluginManager
) -> list[Issue]:
    """Check plugin references inside a plugin's config: fields declared with
    ``json_schema_extra={"plugin_kind": kind}`` (e.g. the inner controller of
    ``learned``) name a registered plugin whose own config must validate."""
    issues: list[Issue] = []
    for name, info in type(validated).model_fields.items():
        extra = info.json_schema_extra
        kind = extra.get("plugin_kind") if isinstance(extra, dict) else None
        ref = getattr(validated, name, None)
        if not isinstance(kind, str) or ref is None:
            continue
        plugin, config = getattr(ref, "plugin", None), getattr(ref, "config", None) or {}
        sub = (*path, name)
        try:
            registered = manager.get(kind, plugin)
        except PluginError as exc:
            hint = _plugin_hint(manager, kind, str(plugin)) or exc.hint
            issues.append(source.issue((*sub, "plugin"), exc.message, hint))
            continue
        model = registered.type.config
        try:
            inner = model.model_validate(config)
        except ValidationError as exc:
            issues.extend(
                issues_from_validation_error(exc, model, config, source, (*sub, "config"))
            )
            continue
        issues.extend(_nested_plugin_issues(inner, config, source, (*sub, "config"), manager))
    return issues


def _plugin_hint(manager: PluginManager, kind: str, name: str) -> str | None:
    """A close match a little more forgiving than the manager's ('fanuk' → 'fanuc_dpm')."""
    try:
        known = sorted(manager.types(kind))
    except Exception:
        return None
    close = difflib.get_close_matches(name, known, n=2, cutoff=0.5)
    if not close:
        close = [k for k in known if len(name) >= 3 and k[:3].lower() == name[:3].lower()]
    if close:
        return f"did you mean {' or '.join(repr(c) for c in close)}?"
    return (
        f"installed {kind}s: {', '.join(known) or 'none'}; `dpc plugins` lists them"
        " (a plugin's appear once it is installed: pip install -e DIR)"
    )


def load_recipe(
    path: str | Path,
    overrides: Sequence[str] = (),
    *,
    manager: PluginManager,
    set_files: Sequence[str | Path] = (),
    allow_paths: Sequence[Path] = (),
    defer_checks: bool = False,
) -> LoadedRecipe:
    """Load, validate and check a recipe file.

    :param path: the recipe YAML file; a part file it names is relative to it.
    :param overrides: ``path.to.key=value`` strings (``dpc run --set``; also
        ``steps[2].insert.depth_mm=5``), applied to the raw data before validation.
    :param set_files: overlay YAML files (``--set-file``), deep-merged before ``overrides``.
    :param defer_checks: return the problems of :func:`check_recipe` in
        ``LoadedRecipe.issues`` instead of raising them (``dpc validate`` adds its own).
    :param manager: the plugin manager whose step kinds, device types and default
        controller the recipe may use (:func:`dpc.manager.load_manager`: the installed ones).
    :param allow_paths: folders besides the recipe's (and the working directory) that
        the files the recipe names may be in (``--allow-path``, :mod:`dpc.paths`).
    :raises RecipeError: with every problem found, as breadcrumb lines.
    """
    path = Path(path)
    doc = read_yaml(path)
    data = _top_mapping(doc, "recipe")
    _check_schema_version(data, doc.source)
    overlays = [(file, read_overlay(Path(file))) for file in set_files]
    applied = apply_layers(data, overlays, list(overrides))
    data = applied.data
    source = Source(doc.source.name, doc.source.lines, applied.paths, applied.labels)

    policy = PathPolicy.for_recipe(path, allowed=allow_paths)
    part, part_issues = _resolve_part(data, source, path, policy)
    validated = dict(data)
    if part is not None:
        validated["part"] = part
    elif "part" in data:
        validated["part"] = THESIS_CUBE  # stands in for an invalid part: check the rest too
    recipe, issues = validate_model(manager.recipe_model(), validated, source)
    configs, plugin_issues = _validate_plugins(data, source, manager)
    # the recipe's own issues first (then those of a part file it names)
    raise_issues(issues + plugin_issues + part_issues)
    assert recipe is not None and part is not None

    steps = make_steps(recipe, manager)
    whole = _check_files(data, source, policy, manager) + check_recipe(recipe, part, source, steps)
    if not defer_checks:
        raise_issues(whole)
    return LoadedRecipe(
        recipe=recipe,
        path=path,
        part=part,
        configs=configs,
        raw=data,
        source=source,
        notes=applied.notes,
        issues=whole,
        allow_paths=tuple(Path(a) for a in allow_paths),
    )


# --- whole-recipe checks -------------------------------------------------------------------


def make_steps(recipe: Recipe, manager: PluginManager) -> list[Step]:
    """The :class:`dpc.steps.Step` of every entry of ``recipe.steps``, made by the
    factory of its registered step type (PluginError naming the plugin when one
    fails or makes something that is no Step)."""
    out: list[Step] = []
    for entry in recipe.steps:
        kind = step_kind(entry)
        registered = manager.get("step", kind)
        try:
            step = registered.type.factory(step_params(entry))
        except Exception as exc:
            raise PluginError(
                f"step {kind!r} of plugin {registered.provider} cannot be made from its "
                f"parameters: {type(exc).__name__}: {exc}",
                hint="a bug in that plugin: report it to its authors",
            ) from exc
        if not isinstance(step, Step):
            raise PluginError(
                f"step {kind!r} of plugin {registered.provider} made a {type(step).__name__}, "
                "which does not satisfy dpc.steps.Step",
                hint="a bug in that plugin: report it to its authors",
            )
        out.append(step)
    return out


def check_recipe(recipe: Recipe, part: PartSpec, source: Source, steps: list[Step]) -> list[Issue]:
    """Checks that need the whole recipe (its steps in order, and the part): the
    order of the steps, hole ids, one standoff per hole, each step's own checks
    (:meth:`dpc.steps.Step.check`: the pin against each hole it goes into, ...),
    the tolerance inside the safety envelope. ``steps``: the recipe's steps
    (:func:`make_steps`)."""
    issues = _check_steps(recipe, part, source, steps)
    issues.extend(_check_standoffs(recipe, part, source, steps))
    for i, (entry, step) in enumerate(zip(recipe.steps, steps, strict=True)):
        at: Path_ = ("steps", i, step_kind(entry))
        for found in step.check(recipe, part, steps[:i]):
            issues.append(source.issue((*at, *found.at), found.message, found.hint))
    issues.extend(_check_envelope(recipe, source))
    return issues


def _check_standoffs(
    recipe: Recipe, part: PartSpec, source: Source, steps: list[Step]
) -> list[Issue]:
    """One standoff per hole: every step that sets a hole's target sets it at the
    same height above the mouth (else the insertion travels the wrong distance)."""
    issues: list[Issue] = []
    ids = part.hole_ids()
    standoff: dict[str, tuple[float, Path_]] = {}
    for i, (entry, step) in enumerate(zip(recipe.steps, steps, strict=True)):
        kind = step_kind(entry)
        for h in step.targets(ids):
            value = step.standoff_mm(h)
            if value is None:
                continue
            first = standoff.get(h)
            if first is not None and abs(first[0] - value) > 1e-9:
                issues.append(
                    source.issue(
                        ("steps", i, kind, "standoff_mm"),
                        f"hole {h} gets standoff {value:g} mm here but {first[0]:g} mm in "
                        f"{crumb(first[1])}: the insertion would travel the wrong distance",
                        "give every step that targets a hole the same standoff_mm",
                    )
                )
            elif first is None:
                standoff[h] = (float(value), ("steps", i, kind))
    return issues


def _check_envelope(recipe: Recipe, source: Source) -> list[Issue]:
    """The tolerance inside the safety envelope: a band at least as wide as the
    largest allowed step or total correction can never be reached by correcting."""
    issues: list[Issue] = []
    tol, safety = recipe.tolerance, recipe.safety
    said: set[str] = set()
    for tol_key, tol_value, limit_key, limit, unit in (
        ("position_mm", tol.position_mm, "max_step_mm", safety.max_step_mm, "mm"),
        ("position_mm", tol.position_mm, "max_total_mm", safety.max_total_mm, "mm"),
        ("orientation_deg", tol.orientation_deg, "max_step_deg", safety.max_step_deg, "deg"),
        ("orientation_deg", tol.orientation_deg, "max_total_deg", safety.max_total_deg, "deg"),
    ):
        if tol_value >= limit and tol_key not in said:
            said.add(tol_key)
            issues.append(
                source.issue(
                    ("tolerance", tol_key),
                    f"±{tol_value:g} {unit} is not inside the safety envelope "
                    f"(safety.{limit_key} {limit:g} {unit})",
                    "the tolerance is the band the tool must reach (thesis: ±0.05 mm / ±0.05°); "
                    "the envelope bounds the corrections (mm, deg)",
                )
            )
    return issues


def _check_steps(recipe: Recipe, part: PartSpec, source: Source, steps: list[Step]) -> list[Issue]:
    """The order of the steps: user frame before use, targets before the steps that
    use them, holes that exist."""
    issues: list[Issue] = []
    ids = part.hole_ids()
    uframe_known = recipe.uframe is not None
    targets: set[str] = set()
    target_step_seen = False
    reported: set[str] = set()
    for i, (entry, step) in enumerate(zip(recipe.steps, steps, strict=True)):
        kind = step_kind(entry)
        params = step_params(entry)
        at: Path_ = ("steps", i, kind)
        if step.needs_uframe and not uframe_known and "uframe" not in reported:
            reported.add("uframe")
            issues.append(
                source.issue(
                    at,
                    "needs the user frame: add a teach_uframe step before it, or give uframe",
                    "uframe: [X, Y, Z, W, P, R] is uframe2sensor (mm, deg), "
                    "if known from an earlier teach",
                )
            )
        if step.teaches_uframe:
            uframe_known = True
        holes = getattr(params, "holes", "all")
        if isinstance(holes, list):
            issues.extend(_check_hole_ids(list(holes), ids, part.name, source, (*at, "holes")))
        needed = step.needs_targets(ids)
        if needed and not target_step_seen:
            if "no_target" not in reported:
                reported.add("no_target")
                issues.append(
                    source.issue(
                        at,
                        "no target: add a teach_approach or probe_holes step before it",
                        "teach_approach teaches each hole's approach pose on the tracked part; "
                        "probe_holes measures the hole centres with a hand probe",
                    )
                )
        elif needed:
            missing = [h for h in needed if h not in targets]
            if missing:
                issues.append(
                    source.issue(
                        (*at, "holes"),
                        f"no target for {', '.join(missing)}: add "
                        f"{'it' if len(missing) == 1 else 'them'} to a teach_approach "
                        "or probe_holes "
                        "step before it",
                    )
                )
        provided = step.targets(ids)
        if provided or isinstance(step, TargetStep):
            target_step_seen = True
            targets.update(provided)
    return issues


def _check_hole_ids(
    selected: list[str], ids: list[str], part_name: str, source: Source, at: Path_
) -> list[Issue]:
    issues: list[Issue] = []
    first: dict[str, int] = {}
    for j, hole in enumerate(selected):
        if hole not in ids:
            hint = did_you_mean(hole, ids) or f"holes of part {part_name!r}: {', '.join(ids)}"
            issues.append(source.issue((*at, j), f"no hole {hole!r} in part {part_name!r}", hint))
        elif hole in first:
            issues.append(
                source.issue((*at, j), f"hole {hole!r} is listed twice (also holes[{first[hole]}])")
            )
        else:
            first[hole] = j
    return issues


# --- JSON Schema -------------------------------------------------------------------------------


def recipe_json_schema(manager: PluginManager, plugins: bool = False) -> dict[str, Any]:
    """The JSON Schema of recipes (for editors and ``dpc schema``).

    ``plugins``: every ``{plugin, config}`` slot (devices, controllers, registrars,
    and plugin references inside plugin configs) becomes one alternative per
    installed plugin of that kind — ``plugin`` fixed to its name, ``config`` that
    plugin's own schema — so an editor completes and checks plugin options. Without,
    plugin configs are free-form objects."""
    schema = manager.recipe_model().model_json_schema()
    out = {
        "$schema": JSON_SCHEMA_DIALECT,
        "title": f"dpc recipe (schema version {SCHEMA_VERSION})",
        **{k: v for k, v in schema.items() if k != "title"},
    }
    if plugins:
        _add_plugin_schemas(out, manager)
    return out


_SLOTS = (
    (("Devices", "tracker"), "tracker"),
    (("Devices", "robot"), "robot"),
    (("Recipe", "controller"), "controller"),
)


def _add_plugin_schemas(schema: dict[str, Any], manager: PluginManager) -> None:
    """Replace the free-form plugin slots of ``schema`` by per-plugin alternatives."""
    defs = schema.setdefault("$defs", {})
    for kind in DEVICE_KINDS:
        variants = []
        for name, reg in sorted(manager.types(kind).items()):
            prefix = f"{kind}_{name}__"
            sub = reg.type.config.model_json_schema(ref_template="#/$defs/" + prefix + "{model}")
            for key, value in sub.pop("$defs", {}).items():
                defs[prefix + key] = value
            defs[prefix + "config"] = sub
            variants.append(
                {
                    "type": "object",
                    "title": f"{kind} {name}",
                    "description": reg.type.description,
                    "properties": {
                        "plugin": {"const": name, "description": f"{kind} plugin {name!r}"},
                        "config": {
                            "anyOf": [{"$ref": f"#/$defs/{prefix}config"}, {"type": "null"}]
                        },
                    },
                    "required": ["plugin"],
                    "additionalProperties": False,
                }
            )
        defs[f"PluginRef_{kind}"] = {
            "description": f"a {kind} plugin (`dpc plugins`) and its config",
            "oneOf": variants or [{"$ref": "#/$defs/PluginRef"}],
        }
    root = {"Recipe": schema}
    for (model, prop), kind in _SLOTS:
        owner = root.get(model) or defs.get(model)
        if owner is None or prop not in owner.get("properties", {}):
            continue
        _retarget(owner["properties"], prop, kind)
    for value in list(defs.values()):  # plugin refs inside plugin configs
        for prop, spec in (value.get("properties") or {}).items():
            kind = spec.get("plugin_kind") if isinstance(spec, dict) else None
            if isinstance(kind, str) and kind in DEVICE_KINDS:
                _retarget(value["properties"], prop, kind)


def _retarget(properties: dict[str, Any], prop: str, kind: str) -> None:
    """Point ``properties[prop]`` (a ``PluginRef``, or one or null) at the kind's union."""
    spec = properties[prop]
    target = {"$ref": f"#/$defs/PluginRef_{kind}"}
    if "anyOf" in spec:
        spec["anyOf"] = [
            target if isinstance(o, dict) and "$ref" in o else o for o in spec["anyOf"]
        ]
    else:
        spec.pop("$ref", None)
        spec.pop("allOf", None)
        spec.update(target)


__all__ = [
    "LineLoader",
    "LoadedRecipe",
    "RecipeError",
    "check_recipe",
    "load_model_file",
    "load_part",
    "load_recipe",
    "parse_yaml",
    "read_yaml",
    "recipe_json_schema",
    "validate_model",
]
