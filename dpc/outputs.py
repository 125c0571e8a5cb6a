"""Where the CLI writes: run folders that never collide, and output files whose
failure is a named error (exit 2), never a traceback."""

from __future__ import annotations

import itertools
import time
from pathlib import Path

from dpc.errors import UsageError
from dpc.paths import safe_name

RUN_MARKERS = ("report.json", ".dpc-run.lock")
"""Files that make a folder a run folder."""


def is_run_folder(folder: Path) -> bool:
    """True if ``folder`` holds a run (a report or a run lock)."""
    return any((Path(folder) / m).exists() for m in RUN_MARKERS)


def new_run_folder(root: Path, recipe_name: str, stamp: str | None = None) -> Path:
    """Create and return a new, empty run folder ``root/<name>/<YYYYmmdd-HHMMSS>[-N]``.

    ``mkdir`` without ``exist_ok`` is atomic, so runs started in the same second (in
    parallel) each get their own folder (``-2``, ``-3``, …). ``<name>`` is the recipe
    name made safe (:func:`dpc.paths.safe_name`: ``../../X`` stays under ``root``), and
    never a folder that is itself a run folder (an earlier ``--out runs/<name>``):
    then ``<name>-2`` … is used, so a run never nests inside another run's folder."""
    root = Path(root)
    if is_run_folder(root):
        raise UsageError(
            f"{root}: is itself a run folder; runs are not written inside another run",
            hint="give a folder for this run with --out",
        )
    base = safe_name(recipe_name)
    parent = root / base
    for n in itertools.count(2):
        if not is_run_folder(parent):
            break
        parent = root / f"{base}-{n}"
    stamp = stamp or time.strftime("%Y%m%d-%H%M%S")
    try:
        parent.mkdir(parents=True, exist_ok=True)
        for n in itertools.count(1):
            folder = parent / (stamp if n == 1 else f"{stamp}-{n}")
            try:
                folder.mkdir()
                return folder
            except FileExistsError:
                continue
    except OSError as exc:
        raise UsageError(
            f"{parent}: cannot create the run folder: {exc.strerror or exc}",
            hint="run from a folder you can write to, or give --out",
        ) from None
    raise AssertionError("unreachable")  # pragma: no cover


def write_output(path: Path, text: str) -> None:
    """Write a command's output file; UsageError naming the path and the reason
    (missing folder, a folder in the way, no permission) instead of a traceback."""
    path = Path(path)
    if path.is_dir():
        raise UsageError(f"--out {path}: is a folder", hint="give a file name")
    if not path.parent.is_dir():
        raise UsageError(
            f"--out {path}: the folder {path.parent} does not exist",
            hint="create it first, or write somewhere else",
        )
    try:
        path.write_text(text, encoding="utf-8")
    except OSError as exc:
        raise UsageError(
            f"--out {path}: cannot write: {exc.strerror or exc}", hint="write somewhere else"
        ) from None
