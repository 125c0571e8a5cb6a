"""Importing open3d without its web viewer.

``import open3d`` also imports ``open3d.visualization.draw_plotly``, which imports
plotly and dash at once: about 1 s of a 2 s import on the 2-core machine
(``python -X importtime``), for a viewer dpc never uses. :func:`open3d` imports the
library with stand-ins for those two packages in ``sys.modules`` and removes them
again afterwards, so a later ``import dash`` or ``import plotly`` by anyone gets the
real packages; only open3d's own ``draw_plotly`` helpers are left unusable.
"""

from __future__ import annotations

import sys
import types
from typing import Any

__all__ = ["open3d"]

_VIEWER_PACKAGES = ("dash", "plotly", "plotly.graph_objects")


class _Unavailable:
    """What open3d's viewer module gets for a dash/plotly name: fails when used."""

    def __init__(self, name: str) -> None:
        self._name = name

    def __call__(self, *args: Any, **kwargs: Any) -> Any:
        raise RuntimeError(
            f"{self._name} is not loaded (dpc imports open3d without its web viewer)"
        )

    def __getattr__(self, attr: str) -> _Unavailable:
        return _Unavailable(f"{self._name}.{attr}")


def _stand_in(name: str) -> types.ModuleType:
    mod = types.ModuleType(name)
    mod.__getattr__ = lambda attr: _Unavailable(f"{name}.{attr}")  # type: ignore[method-assign]
    return mod


def open3d() -> Any:
    """The ``open3d`` module, imported once, without plotly and dash."""
    if "open3d" in sys.modules:
        return sys.modules["open3d"]
    placed = [n for n in _VIEWER_PACKAGES if n not in sys.modules]
    for n in placed:
        sys.modules[n] = _stand_in(n)
    try:
        import open3d as o3d
    finally:
        for n in placed:
            sys.modules.pop(n, None)
    return o3d
