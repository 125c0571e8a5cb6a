"""``dpc new-plugin``: write a ready plugin project.

:func:`new_plugin` writes, for a NAME and a kind (a device: tracker, robot,
controller, registrar; or a recipe step), a project that installs with ``pip
install -e`` and is then listed by ``dpc plugins``: ``pyproject.toml`` with the
``dpc`` entry point (setuptools), the plugin module (``@hookimpl``), a pydantic
config (or step params) schema with descriptions, a small working device (or step),
a README, and tests that run dpc's conformance suite (:mod:`dpc.testing`) on it — a
step's tests also run the recipe it ships (``recipes/NAME_cube.yaml``) in dpc's
simulated cell. It never overwrites: an existing non-empty target folder is an
error.

The files are package data under ``dpc/scaffold/templates/``: ``common/`` (the
project files every kind shares, among them ``tests/conftest.py``, which stops the
tests with the fix when the project is not installed) and one folder per kind (``config.py``,
``device.py``, ``test_device.py``, ``recipe.md.in``; a kind's own ``plugin.py`` or
``README.md.in`` replaces the common one, and ``recipe.yaml.in`` becomes the
project's ``recipes/NAME_cube.yaml``). The Python templates are
valid Python that ruff lints (``templates/ruff.toml`` sorts imports as the generated
project will); their placeholders are identifiers replaced by name, ``__plugin__``
(the package, entry point and device name), ``__Plugin__`` (its CamelCase class
name), ``__dist__``, ``__kind__``, ``__Kind__``, ``__record__`` (``TrackerType`` …),
``__hook__`` (``dpc_trackers`` …), ``__protocol__`` (``Tracker`` …),
``__summary__`` (what the device does, after "it"), ``__description__`` (the
record's one-line description) and ``__recipe_use__`` (the kind's recipe snippet).
"""

from __future__ import annotations

import importlib.util
import keyword
import re
from dataclasses import dataclass
from importlib import resources
from pathlib import Path

from dpc.errors import DpcError

KINDS = ("tracker", "robot", "controller", "registrar", "step")
"""What a generated plugin can provide: a kind of device, or a recipe step."""

_NAME = re.compile(r"^[a-z][a-z0-9_]*$")

_KIND_NAMES: dict[str, dict[str, str]] = {
    "tracker": {
        "summary": "reports configured poses at a fixed rate on the job clock",
        "description": "constant poses of the configured models at a fixed frame rate",
        "record": "TrackerType",
        "hook": "dpc_trackers",
        "protocol": "Tracker",
    },
    "robot": {
        "summary": "is exactly where commanded and runs clamped DPM offsets at a set rate",
        "description": "an ideal robot: clamped DPM offsets executed at a limited rate",
        "record": "RobotType",
        "hook": "dpc_robots",
        "protocol": "Robot",
    },
    "controller": {
        "summary": "corrects a fixed fraction of the error (proportional control)",
        "description": "proportional: corrects a fixed fraction of the error per update",
        "record": "ControllerType",
        "hook": "dpc_controllers",
        "protocol": "Controller",
    },
    "registrar": {
        "summary": "locates a box in a point cloud by its centroid and principal axes",
        "description": "box pose from the cloud's centroid and principal axes",
        "record": "RegistrarType",
        "hook": "dpc_registrars",
        "protocol": "Registrar",
    },
    "step": {
        "summary": "measures the robot's absolute error at commanded poses",
        "description": "move to commanded poses; report the robot's absolute error (mm, deg)",
        "record": "StepType",
        "hook": "dpc_steps",
        "protocol": "Step",
    },
}
"""Per kind: what the device does (after "it"), its one-line description, and the
dpc names the templates need."""

_PLACEHOLDER = re.compile(
    r"__(plugin|Plugin|dist|kind|Kind|record|hook|protocol|summary|description|recipe_use)__"
)


class ScaffoldError(DpcError):
    """``dpc new-plugin`` cannot write the project (bad name or kind, target not empty).
    Nothing was written."""

    exit_code = 2


@dataclass(frozen=True)
class Scaffold:
    """What :func:`new_plugin` wrote: the project folder and its files (relative)."""

    root: Path
    files: tuple[str, ...]
    name: str
    kind: str
    distribution: str


def check_name(name: str) -> None:
    """Refuse a NAME that cannot be a package, an entry point and a device name at once
    (ScaffoldError)."""
    if not _NAME.match(name) or not name.isidentifier():
        raise ScaffoldError(
            f"plugin name {name!r} is not a lower-case Python identifier",
            hint="letters, digits and underscores, starting with a letter, e.g. acme_tracker",
        )
    if keyword.iskeyword(name) or keyword.issoftkeyword(name):
        raise ScaffoldError(f"plugin name {name!r} is a Python keyword", hint="pick another name")
    if name == "dpc" or name.startswith("dpc_"):
        raise ScaffoldError(
            f"plugin name {name!r}: names dpc and dpc_* belong to dpc and its built-ins",
            hint="prefix it with your company or project, e.g. acme_tracker",
        )


def _camel(name: str) -> str:
    return "".join(part[:1].upper() + part[1:] for part in name.split("_") if part)


def _templates():
    return resources.files("dpc.scaffold") / "templates"


def _template(rel: str) -> str:
    """The text of template ``rel`` (below ``dpc/scaffold/templates``)."""
    return (_templates() / rel).read_text(encoding="utf-8")


def _own_or_common(kind: str, name: str) -> str:
    """Template ``kind/name`` when the kind has its own, else ``common/name``."""
    return f"{kind}/{name}" if (_templates() / kind / name).is_file() else f"common/{name}"


def _fill(text: str, values: dict[str, str]) -> str:
    """``text`` with every placeholder ``__key__`` replaced by ``values[key]``."""
    return _PLACEHOLDER.sub(lambda m: values[m.group(1)], text)


def render(name: str, kind: str) -> dict[str, str]:
    """The files of a plugin project (relative path → text), without writing them."""
    if kind not in KINDS:
        raise ScaffoldError(f"unknown kind {kind!r}", hint=f"kinds: {', '.join(KINDS)}")
    values = {
        "plugin": name,
        "dist": name.replace("_", "-"),
        "Plugin": _camel(name),
        "kind": kind,
        "Kind": kind.capitalize(),
        **_KIND_NAMES[kind],
    }
    values["recipe_use"] = _fill(_template(f"{kind}/recipe.md.in"), values)
    files = {
        "pyproject.toml": _fill(_template("common/pyproject.toml.in"), values),
        "README.md": _fill(_template(_own_or_common(kind, "README.md.in")), values),
        f"{name}/__init__.py": _fill(_template("common/package_init.py"), values),
        f"{name}/plugin.py": _fill(_template(_own_or_common(kind, "plugin.py")), values),
        f"{name}/config.py": _fill(_template(f"{kind}/config.py"), values),
        f"{name}/{kind}.py": _fill(_template(f"{kind}/device.py"), values),
        f"tests/test_{name}.py": _fill(_template(f"{kind}/test_device.py"), values),
        "tests/conftest.py": _fill(_template("common/conftest.py"), values),
    }
    if (_templates() / kind / "recipe.yaml.in").is_file():
        files[f"recipes/{name}_cube.yaml"] = _fill(_template(f"{kind}/recipe.yaml.in"), values)
    return files


def new_plugin(name: str, kind: str, directory: str | Path | None = None) -> Scaffold:
    """Write the project of plugin ``name`` providing one ``kind`` device or step (also
    named ``name``) into ``directory`` (default ``./name``), which must not exist or be
    empty. Raises :class:`ScaffoldError` (exit code 2) before writing anything."""
    check_name(name)
    files = render(name, kind)
    root = Path(directory) if directory is not None else Path(name)
    if root.exists() and not root.is_dir():
        raise ScaffoldError(f"{root} exists and is not a folder", hint="give a new folder")
    if root.is_dir() and any(root.iterdir()):
        raise ScaffoldError(
            f"{root} exists and is not empty: dpc new-plugin never overwrites",
            hint="give a new or empty folder with --dir",
        )
    if importlib.util.find_spec(name) is not None:
        raise ScaffoldError(
            f"plugin name {name!r} is already an importable module: the plugin would shadow it",
            hint="pick a name of your own, e.g. prefixed with your company",
        )
    for rel, text in files.items():
        path = root / rel
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(text, encoding="utf-8")
    return Scaffold(root, tuple(files), name, kind, name.replace("_", "-"))


__all__ = ["KINDS", "Scaffold", "ScaffoldError", "check_name", "new_plugin", "render"]
