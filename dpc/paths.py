"""Where a recipe may read and write files.

A recipe names files (its part, a point cloud, a recording to replay or to write, a
learned-poses file, calibrations). Relative names are taken relative to the recipe's
folder. A resolved path (``..`` and symbolic links followed) must lie in one of the
allowed folders, else it is a :class:`dpc.errors.ConfigError` naming the path:

- writing: the recipe's folder, the run folder, and folders allowed on the command
  line (``dpc run --allow-path DIR``);
- reading: the same, and the working directory.

So ``record: ../../../../x`` cannot replace a file elsewhere without the user saying so.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

from dpc.errors import ConfigError

ALLOW_HINT = "move the file into the recipe's folder, or allow its folder: dpc run --allow-path DIR"


@dataclass(frozen=True)
class PathPolicy:
    """The folders a recipe's file names may resolve into (see the module docstring)."""

    recipe_dir: Path
    run_dir: Path | None = None
    allowed: tuple[Path, ...] = field(default_factory=tuple)

    @classmethod
    def for_recipe(
        cls, recipe_path: Path, run_dir: Path | None = None, allowed: Sequence[Path] = ()
    ) -> PathPolicy:
        return cls(Path(recipe_path).parent, run_dir, tuple(Path(a) for a in allowed))

    def roots(self, write: bool) -> list[Path]:
        roots = [self.recipe_dir, *self.allowed]
        if self.run_dir is not None:
            roots.append(self.run_dir)
        if not write:
            roots.append(Path.cwd())
        return [r.expanduser().resolve() for r in roots]

    def resolve(self, name: str | Path, *, what: str = "file", write: bool = False) -> Path:
        """``name`` (``~`` expanded, relative to the recipe's folder) as a path inside an
        allowed folder; ConfigError naming ``what`` when it points elsewhere."""
        p = Path(name).expanduser()
        if not p.is_absolute():
            p = self.recipe_dir / p
        real = p.resolve()
        roots = self.roots(write)
        if not any(real.is_relative_to(r) for r in roots):
            verb = "write" if write else "read"
            raise ConfigError(
                f"{what} {str(name)!r} resolves to {real}, outside the folders a recipe may "
                f"{verb} ({', '.join(str(r) for r in dict.fromkeys(roots))})",
                hint=ALLOW_HINT,
            )
        return p


def safe_name(name: str) -> str:
    """``name`` as one folder name: no separators, no leading dots, nothing but
    letters, digits, ``.``, ``_`` and ``-`` (``../../X`` → ``X``)."""
    import re

    cleaned = re.sub(r"[^A-Za-z0-9._-]+", "_", name).strip("._-")
    return cleaned[:100] or "recipe"
