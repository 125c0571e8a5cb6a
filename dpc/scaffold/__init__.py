"""``dpc new-plugin``: write a ready plugin project.

:func:`new_plugin` writes, for a NAME and a kind (tracker, robot, controller,
registrar), a project that installs with ``pip install -e`` and is then listed by
``dpc plugins``: ``pyproject.toml`` with the ``dpc`` entry point (setuptools), the
plugin module (``@hookimpl``), a pydantic config schema with descriptions, a small
working device, a README, and tests that run dpc's conformance suite
(:mod:`dpc.testing`) on it. It never overwrites: an existing non-empty target
folder is an error.
"""

from __future__ import annotations

import importlib.util
import keyword
import re
from dataclasses import dataclass
from pathlib import Path
from string import Template

from dpc.errors import DpcError

KINDS = ("tracker", "robot", "controller", "registrar")
"""The kinds of device a generated plugin can provide."""

_NAME = re.compile(r"^[a-z][a-z0-9_]*$")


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


def render(name: str, kind: str) -> dict[str, str]:
    """The files of a plugin project (relative path → text), without writing them."""
    from dpc.scaffold import templates as t

    if kind not in KINDS:
        raise ScaffoldError(f"unknown kind {kind!r}", hint=f"kinds: {', '.join(KINDS)}")
    spec = t.KINDS[kind]
    values = {
        "name": name,
        "dist": name.replace("_", "-"),
        "cls": _camel(name),
        "kind": kind,
        "Kind": kind.capitalize(),
        "record": spec["record"],
        "hook": spec["hook"],
        "protocol": spec["protocol"],
        "summary": spec["summary"],
        "description": spec["description"],
    }
    values["recipe_use"] = Template(spec["recipe"]).substitute(values)

    def fill(text: str) -> str:
        return Template(text).substitute(values)

    return {
        "pyproject.toml": fill(t.PYPROJECT),
        "README.md": fill(t.README),
        f"{name}/__init__.py": fill(t.INIT),
        f"{name}/plugin.py": fill(t.PLUGIN),
        f"{name}/config.py": fill(spec["config"]),
        f"{name}/{kind}.py": fill(spec["device"]),
        f"tests/test_{name}.py": fill(spec["test"]),
    }


def new_plugin(name: str, kind: str, directory: str | Path | None = None) -> Scaffold:
    """Write the project of plugin ``name`` providing one ``kind`` device (also named
    ``name``) into ``directory`` (default ``./name``), which must not exist or be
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
