"""The learned-poses file: what the ``learned`` controller remembers between runs.

One JSON document, versioned, written atomically (temporary file, fsync,
``os.replace``: a crash during a write leaves the previous file; the file keeps its
mode), each read-merge-write under an exclusive lock on ``.<name>.lock`` beside it,
so concurrent writers (two jobs, a job and ``dpc learned clear``) lose nothing::

    {"format": "dpc-learned-poses", "version": 1,
     "entries": {"<robot>|<tool>|<part>@<digest>|<hole>|<mode>": {
         "robot": ..., "tool": ..., "part": ..., "hole": ..., "mode": "part" | "fixed",
         "tool2flange": [x, y, z, w, p, r] | null,  # TCP it was learned with (mm, deg)
         "uframe2sensor": [x, y, z, w, p, r],       # user frame it was learned in
         "nominal2uframe": [...],                   # where the target said the tool goes
         "corrected2uframe": [...],                 # the commanded pose that put it there
         "correction": [x, y, z, w, p, r],          # nominal → corrected, uframe (DPM)
         "updates": 3, "learned_at": "...", "updated_at": "..."}}}

Poses are Fanuc X, Y, Z (mm), W, P, R (deg). The file is never written with fewer
entries than it held: a write merges with what is on disk, and a file that cannot
be read (corrupt, another format or version) is never written at all, only
:func:`clear_entries` removes entries (the ``dpc learned clear`` command).
"""

from __future__ import annotations

import json
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from dpc.errors import ConfigError
from dpc.fileio import file_lock, lock_path_of, write_json_atomic

FORMAT = "dpc-learned-poses"
VERSION = 1
_KEYS = ("robot", "tool", "part", "hole", "mode")
MAX_FILE_CHARS = 64 * 1024 * 1024
"""A learned-poses file larger than this is refused (a few hundred bytes per hole)."""
_POSES = ("uframe2sensor", "nominal2uframe", "corrected2uframe", "correction")


class LearnedFileError(ConfigError):
    """The learned-poses file cannot be used (unreadable, corrupt, foreign)."""


@dataclass
class LoadResult:
    """What was read: ``entries`` by key id, and ``problem`` when the file is unusable
    (then it must not be written)."""

    entries: dict[str, dict[str, Any]] = field(default_factory=dict)
    problem: str | None = None
    existed: bool = False


def _six(value: Any) -> bool:
    return (
        isinstance(value, list)
        and len(value) == 6
        and all(isinstance(v, int | float) and not isinstance(v, bool) for v in value)
        and all(abs(v) < 1e9 for v in value)  # compared exactly: a huge int never overflows
    )


def check_entry(key_id: str, entry: Any) -> str | None:
    """Why ``entry`` is malformed (None if it is well formed)."""
    if not isinstance(entry, dict):
        return f"entry {key_id!r}: expected an object"
    for k in _KEYS:
        if not isinstance(entry.get(k), str) or not entry[k]:
            return f"entry {key_id!r}: {k!r} missing or not a string"
    if entry["mode"] not in ("part", "fixed"):
        return f"entry {key_id!r}: mode {entry['mode']!r} is not 'part' or 'fixed'"
    if "|".join(entry[k] for k in _KEYS) != key_id:
        return f"entry {key_id!r}: its key does not match its robot|tool|part|hole|mode"
    for k in _POSES:
        if not _six(entry.get(k)):
            return f"entry {key_id!r}: {k!r} must be [x, y, z, w, p, r] (mm, deg)"
    tcp = entry.get("tool2flange")
    if tcp is not None and not _six(tcp):
        return f"entry {key_id!r}: 'tool2flange' must be [x, y, z, w, p, r] or null"
    return None


def load(path: Path) -> LoadResult:
    """Read a learned-poses file. A missing file is an empty store; anything else
    that is not a valid version-1 file gives a ``problem`` (and no entries)."""
    if not path.exists():
        return LoadResult()
    try:
        text = path.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as exc:
        return LoadResult(problem=f"{path}: cannot read: {exc}", existed=True)
    if len(text) > MAX_FILE_CHARS:
        return LoadResult(
            problem=f"{path}: {len(text):,} characters, more than a learned-poses file holds "
            f"({MAX_FILE_CHARS:,})",
            existed=True,
        )
    try:
        data = json.loads(text)
    except json.JSONDecodeError as exc:
        return LoadResult(
            problem=f"{path}: corrupt (not JSON: {exc.msg} at line {exc.lineno})", existed=True
        )
    except (ValueError, RecursionError) as exc:  # a 5000-digit number, nesting 100k deep
        what = "nested too deep" if isinstance(exc, RecursionError) else str(exc)
        return LoadResult(problem=f"{path}: corrupt (not usable JSON: {what})", existed=True)
    if not isinstance(data, dict) or data.get("format") != FORMAT:
        return LoadResult(problem=f"{path}: not a dpc learned-poses file", existed=True)
    version = data.get("version")
    if version != VERSION:
        return LoadResult(
            problem=f"{path}: learned-poses version {version!r}, this dpc reads version {VERSION}",
            existed=True,
        )
    entries = data.get("entries")
    if not isinstance(entries, dict):
        return LoadResult(problem=f"{path}: 'entries' must be an object", existed=True)
    for key_id, entry in entries.items():
        bad = check_entry(key_id, entry)
        if bad:
            return LoadResult(problem=f"{path}: corrupt: {bad}", existed=True)
    return LoadResult(entries=dict(entries), existed=True)


def save(path: Path, changed: dict[str, dict[str, Any]]) -> None:
    """Merge ``changed`` entries into the file on disk and write it atomically.

    Raises :class:`LearnedFileError` (nothing written) when the file on disk has
    become unreadable: it is never replaced by less than it held."""
    path.parent.mkdir(parents=True, exist_ok=True)
    with file_lock(lock_path_of(path)):
        current = load(path)
        if current.problem:
            raise LearnedFileError(current.problem, hint="the file was left as it is")
        merged = {**current.entries, **changed}
        write_json_atomic(path, {"format": FORMAT, "version": VERSION, "entries": merged})


def clear_entries(path: Path, hole: str | None = None) -> int:
    """Remove every entry (or those of hole ``hole``); the number removed. The file
    must be readable: a corrupt or foreign file is refused, not overwritten."""
    if not path.exists():
        raise LearnedFileError(f"{path}: no such learned-poses file")
    with file_lock(lock_path_of(path)):
        current = load(path)
        if current.problem:
            raise LearnedFileError(
                current.problem, hint="move or delete the file by hand if it is no longer wanted"
            )
        if not current.existed:
            raise LearnedFileError(f"{path}: no such learned-poses file")
        keep = {k: e for k, e in current.entries.items() if hole is not None and e["hole"] != hole}
        removed = len(current.entries) - len(keep)
        if removed:
            write_json_atomic(path, {"format": FORMAT, "version": VERSION, "entries": keep})
    return removed


def now_iso() -> str:
    """UTC time stamp of an update (wall clock: learned poses outlive the job clock)."""
    return time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime())


def format_entries(path: Path, entries: dict[str, dict[str, Any]]) -> str:
    """The ``dpc learned show`` table: one line per learned hole."""
    lines = [f"{path}: {len(entries)} learned pose(s) (format {FORMAT} v{VERSION})"]
    if not entries:
        return lines[0]
    header = [
        "robot",
        "tool",
        "part",
        "hole",
        "mode",
        "correction x,y,z mm  w,p,r deg",
        "n",
        "updated",
    ]
    rows = []
    for e in sorted(entries.values(), key=lambda e: (e["robot"], e["part"], e["hole"], e["mode"])):
        c = e["correction"]
        corr = " ".join(f"{v:+.3f}" for v in c[:3]) + "  " + " ".join(f"{v:+.3f}" for v in c[3:])
        rows.append(
            [
                e["robot"],
                e["tool"],
                e["part"],
                e["hole"],
                e["mode"],
                corr,
                str(e.get("updates", 1)),
                str(e.get("updated_at", "?")),
            ]
        )
    widths = [max(len(r[i]) for r in [header, *rows]) for i in range(len(header))]
    for r in [header, ["-" * w for w in widths], *rows]:
        lines.append("  ".join(c.ljust(w) for c, w in zip(r, widths, strict=True)).rstrip())
    return "\n".join(lines)
